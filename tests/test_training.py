"""End-to-end tests of the trainer, checkpoints, resume, loading and the CLI."""

from __future__ import annotations

import argparse
import json

import torch
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType, set_exploration_type

from scmarl.algorithms import get_algorithm
from scmarl.losses.ppo import make_group_losses
from scmarl.training import (
    DEFAULT_PROFILE,
    TRAINING_PROFILES,
    TrainConfig,
    load_trained_agents,
    make_env,
    train,
)
from scmarl.training.cli import add_train_parser, config_from_args, parse_seeds


def tiny(tmp_path, **kw) -> TrainConfig:
    base = dict(
        episodes=8,
        num_envs=4,
        episode_days=5,
        steps_per_day=4,
        schedule="minibatch-epochs",
        epochs=2,
        minibatch_size=8,
        out_dir=str(tmp_path),
        checkpoint_every=1,
        progress=False,
        logger="csv",
    )
    base.update(kw)
    return TrainConfig(**base)


def test_end_to_end_tiny_run_writes_outputs(tmp_path):
    result = train(tiny(tmp_path))
    d = result.run_dir
    assert len(result.history) == 2  # 8 episodes / 4 fields = 2 updates
    rows = [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]
    assert [r["update"] for r in rows] == [1, 2]
    for g in ("coordinator", "zone_1", "zone_2", "zone_3"):
        for k in ("episode_reward", "loss_critic", "entropy", "kl", "clip_fraction"):
            assert f"train/{g}/{k}" in rows[-1]
        assert (d / "logs" / "scalars" / "train" / g / "episode_reward.csv").exists()
    assert "train/zone_1/band_violation_frac" in rows[-1]
    assert (d / "checkpoints" / "last.pt").exists() and (d / "reward_curves.png").stat().st_size
    assert json.loads((d / "config.json").read_text())["num_envs"] == 4
    trained = load_trained_agents(d)
    assert trained.metadata["update"] == 2
    env = make_env(trained.config, batch_size=2)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a = env.rollout(2, trained.policy)
        b = env.rollout(2, trained.policy)
    assert a["zone_1", "action"].shape == (2, 2, 1, 1)
    # Deterministic: the same observations give the same actions.
    assert torch.equal(
        trained.policy(a[:, 0].clone())["zone_1", "action"], a[:, 0]["zone_1", "action"]
    )
    assert b is not None


def test_resume_reproduces_uninterrupted_run(tmp_path):
    full = train(tiny(tmp_path, episodes=12, run_name="full"))
    train(tiny(tmp_path, episodes=8, run_name="cut"))  # stops after update 2
    resumed = train(tiny(tmp_path, episodes=12, run_name="cut"))
    assert len(resumed.history) == 3
    a, b = full.history[2], resumed.history[2]
    for k in a:
        if not k.startswith("time/"):
            assert a[k] == b[k], k


def test_multi_seed_and_centralized(tmp_path):
    result = train(tiny(tmp_path, algo="centralized", episodes=4, seeds=[0, 1], logger="none"))
    assert [r.run_dir.name for r in result.runs] == ["seed_0", "seed_1"]
    assert (result.run_dir / "reward_curves_mean_std.png").exists()
    assert "train/centralized/loss_critic" in result.runs[0].history[0]


def test_augmentation_invariant_on_training_batches():
    cfg = TrainConfig(num_envs=6, episode_days=4, steps_per_day=4, seed=3)
    torch.manual_seed(3)
    env = make_env(cfg)
    agents = get_algorithm("scmarl").make_agents(env)
    losses = make_group_losses(agents)
    collector = Collector(
        env,
        agents.policy,
        frames_per_batch=24,
        total_frames=24,
        reset_at_each_iter=True,
        auto_register_policy_transforms=False,
    )
    batch = next(iter(collector))
    collector.shutdown()
    get_algorithm(agents.algo).prepare_batch(batch, agents, losses, next_decision="mode")
    aug, cg = agents.augmentation, agents.coordinator_group
    c = batch[cg, "action"][..., 0]
    assert 0 < int(c.sum()) < c.numel()
    u = batch["next", "diagnostics", "irrigation_mm"]
    assert bool((u[c == 0] == 0).all()) and bool((u[c == 1] > 0).all())
    with torch.no_grad():
        logits = agents.actors[cg].module[0](batch["next"].select(cg).copy())[cg, "logits"]
    for z in agents.zone_groups:
        assert torch.equal(aug.decision_from_augmented(batch[z, "observation_aug"])[..., 0], c)
        nxt = aug.decision_from_augmented(batch["next", z, "observation_aug"])[..., 0]
        assert torch.equal(nxt, logits.argmax(-1)[..., 0])


def test_cli_parser_and_config(tmp_path):
    parser = argparse.ArgumentParser(prog="scmarl")
    add_train_parser(parser.add_subparsers(dest="command"))
    cfg_file = tmp_path / "c.json"
    cfg_file.write_text(json.dumps({"episode_days": 3, "steps_per_day": 4, "epochs": 1}))
    args = parser.parse_args(
        [
            "train",
            "--algo",
            "dmarl",
            "--episodes",
            "2",
            "--envs",
            "2",
            "--out",
            str(tmp_path),
            "--logger",
            "none",
            "--config",
            str(cfg_file),
            "--no-progress",
        ]
    )
    cfg = config_from_args(args)
    assert (cfg.algo, cfg.episodes, cfg.num_envs, cfg.episode_days) == ("dmarl", 2, 2, 3)
    assert args.func(args) == 0
    assert (tmp_path / "dmarl_seed0" / "checkpoints" / "last.pt").exists()
    default = config_from_args(parser.parse_args(["train"]))
    assert (default.algo, default.episodes, default.num_envs) == ("scmarl", 9800, 64)
    assert default.profile == DEFAULT_PROFILE
    assert default.lr == TRAINING_PROFILES[DEFAULT_PROFILE]["lr"]
    assert parse_seeds("0-9") == list(range(10)) and parse_seeds("1,4-5") == [1, 4, 5]
