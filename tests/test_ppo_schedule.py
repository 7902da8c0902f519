"""The PPO schedules ("tensorforce", "minibatch-epochs") and the named training profiles."""

from __future__ import annotations

import argparse
import json

import pytest
import torch
from torchrl.collectors import Collector

from scmarl.algorithms import get_algorithm
from scmarl.losses.ppo import (
    make_group_losses,
    make_optimisers,
    ppo_update_subsampled,
)
from scmarl.training import (
    DEFAULT_PROFILE,
    PROFILE_NAMES,
    SCHEDULES,
    TRAINING_PROFILES,
    TrainConfig,
    make_env,
    train,
)
from scmarl.training.cli import add_train_parser, config_from_args
from scmarl.training.profiles import PROFILE_FIELDS

B, DAYS = 4, 5
N = B * DAYS  # transitions of one collected batch
ID_KEY = "transition_id"


def collect(algo: str = "scmarl", reward_scale: float = 1e-3, **loss_kwargs):
    """A prepared batch [B, DAYS] with each group's transition number under ``ID_KEY``."""
    cfg = TrainConfig(algo=algo, num_envs=B, episode_days=DAYS, steps_per_day=4, seed=0)
    torch.manual_seed(0)
    env = make_env(cfg)
    agents = get_algorithm(algo).make_agents(env)
    collector = Collector(
        env,
        agents.policy,
        frames_per_batch=N,
        total_frames=N,
        auto_register_policy_transforms=False,
    )
    batch = next(iter(collector))
    collector.shutdown()
    losses = make_group_losses(agents, **loss_kwargs)
    get_algorithm(agents.algo).prepare_batch(batch, agents, losses, reward_scale=reward_scale)
    for gl in losses.values():
        shape = batch.get(gl.data_group).batch_size
        batch.set((gl.data_group, ID_KEY), torch.arange(N).reshape(shape))
    return agents, losses, batch


def test_tensorforce_steps_and_subsamples():
    _, losses, batch = collect()
    seen: dict[str, list[torch.Tensor]] = {g: [] for g in losses}
    for g, gl in losses.items():

        def record(module, inputs, g=g, dg=gl.data_group):
            seen[g].append(inputs[0].get((dg, ID_KEY)).reshape(-1).clone())

        gl.loss.register_forward_pre_hook(record)
    opts = make_optimisers(losses, lr=1e-4)
    steps, fraction = 3, 0.33
    stats = ppo_update_subsampled(
        batch,
        losses,
        opts,
        optimization_steps=steps,
        subsampling_fraction=fraction,
        generator=torch.Generator().manual_seed(0),
    )
    k = round(fraction * N)
    assert k == 7
    for g, opt in opts.items():
        # Every parameter of every group took exactly `steps` Adam steps.
        assert {int(opt.state[p]["step"]) for pg in opt.param_groups for p in pg["params"]} == {
            steps
        }
        assert len(seen[g]) == steps
        for ids in seen[g]:
            assert ids.numel() == k and ids.unique().numel() == k  # k distinct transitions
    for i in range(steps):  # all groups see the same transitions in a step
        for g in losses:
            assert torch.equal(seen[g][i], seen["coordinator"][i])
    assert not torch.equal(seen["coordinator"][0], seen["coordinator"][1])  # fresh draws
    assert {"loss_objective", "loss_critic", "entropy", "kl", "clip_fraction", "grad_norm"} <= set(
        stats["zone_1"]
    )


def test_full_fraction_single_step_is_one_full_batch_step():
    # No entropy bonus: the zones' entropy is a Monte-Carlo estimate whose noise would depend on
    # the order of the transitions; SGD makes the comparison sensitive to the gradient itself.
    _, losses, batch = collect(entropy_coeff=0.0)
    initial = {g: [p.detach().clone() for p in gl.loss.parameters()] for g, gl in losses.items()}

    def sgd():
        return {g: torch.optim.SGD(gl.loss.parameters(), lr=1e-2) for g, gl in losses.items()}

    opts = sgd()
    flat = batch.reshape(-1)
    total = 0.0
    for gl in losses.values():
        out = gl.loss(flat.select(gl.data_group))
        total = total + out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
    total.backward()
    for opt in opts.values():
        opt.step()
    manual = {g: [p.detach().clone() for p in gl.loss.parameters()] for g, gl in losses.items()}

    with torch.no_grad():
        for g, gl in losses.items():
            for p, p0 in zip(gl.loss.parameters(), initial[g], strict=True):
                p.copy_(p0)
    ppo_update_subsampled(
        batch,
        losses,
        sgd(),
        optimization_steps=1,
        subsampling_fraction=1.0,
        max_grad_norm=None,
        generator=torch.Generator().manual_seed(0),
    )
    for g, gl in losses.items():
        for p, m, p0 in zip(gl.loss.parameters(), manual[g], initial[g], strict=True):
            assert not torch.equal(m, p0)
            torch.testing.assert_close(p.detach(), m, rtol=1e-5, atol=1e-7)


def test_subsampled_update_validates_arguments():
    _, losses, batch = collect()
    opts = make_optimisers(losses)
    with pytest.raises(ValueError, match="optimization_steps"):
        ppo_update_subsampled(batch, losses, opts, optimization_steps=0)
    for fraction in (0.0, 1.5):
        with pytest.raises(ValueError, match="subsampling_fraction"):
            ppo_update_subsampled(batch, losses, opts, subsampling_fraction=fraction)


def test_paper_profile_values_and_critic_loss():
    cfg = TrainConfig.from_profile("paper")
    assert cfg.profile == "paper" and cfg.schedule == "tensorforce"
    assert (cfg.optimization_steps, cfg.subsampling_fraction) == (20, 0.33)
    assert (cfg.num_envs, cfg.episodes, cfg.episode_days) == (64, 9800, 30)
    assert (cfg.lr, cfg.gamma, cfg.lmbda, cfg.clip_epsilon, cfg.entropy_coeff) == (
        1e-5,
        0.99,
        0.97,
        0.25,
        0.01,
    )
    assert cfg.normalize_advantage is False and cfg.max_grad_norm is None
    assert cfg.reward_scale == 1.0 and cfg.observation_scaling is True
    # The critic loss, as the trainer builds it, is 0.5·(value − target)² (Tensorforce's).
    _, losses, batch = collect(
        reward_scale=cfg.reward_scale, critic_loss=cfg.critic_loss, critic_coeff=cfg.critic_coeff
    )
    flat = batch.reshape(-1)
    for gl in losses.values():
        td = flat.select(gl.data_group)
        with torch.no_grad():
            loss = gl.loss(td)["loss_critic"]
            value = gl.loss.critic_network(td.copy()).get((gl.data_group, "state_value"))
        target = td.get((gl.data_group, "value_target"))
        # Errors beyond 1, where smooth-L1 (0.5·x² below 1) would differ from 0.5·x².
        assert bool(((value - target).abs() > 1).any())
        torch.testing.assert_close(loss, 0.5 * ((value - target) ** 2).mean())


def test_profiles_set_the_same_fields_and_supply_the_defaults():
    assert DEFAULT_PROFILE in PROFILE_NAMES
    for name, profile in TRAINING_PROFILES.items():
        assert tuple(profile) == PROFILE_FIELDS, name
        cfg = TrainConfig.from_profile(name)
        assert cfg.schedule in SCHEDULES
        assert {f: getattr(cfg, f) for f in PROFILE_FIELDS} == profile
    default = TrainConfig()
    assert {f: getattr(default, f) for f in PROFILE_FIELDS} == TRAINING_PROFILES[DEFAULT_PROFILE]
    assert default.profile is None
    # "legacy" is the trainer's behaviour before the schedules existed.
    legacy = TrainConfig.from_profile("legacy")
    assert (legacy.schedule, legacy.minibatch_size, legacy.epochs, legacy.lr) == (
        "minibatch-epochs",
        64,
        20,
        1e-5,
    )
    assert (legacy.normalize_advantage, legacy.max_grad_norm) == (True, 1.0)
    assert (legacy.critic_loss, legacy.critic_coeff, legacy.reward_scale) == ("smooth_l1", 1.0, 1)
    fast = TrainConfig.from_profile("fast", seed=3)
    assert (fast.schedule, fast.optimization_steps, fast.lr, fast.reward_scale) == (
        "tensorforce",
        20,
        3e-4,
        1e-3,
    )
    assert fast.seed == 3 and fast.profile == "fast"


def test_unknown_profile_and_schedule_name_the_choices():
    with pytest.raises(ValueError) as err:
        TrainConfig.from_profile("papre")
    assert all(name in str(err.value) for name in PROFILE_NAMES)
    with pytest.raises(ValueError) as err:
        TrainConfig(profile="papre")
    assert all(name in str(err.value) for name in PROFILE_NAMES)
    with pytest.raises(ValueError) as err:
        TrainConfig.from_profile("paper", schedule="epochs")
    assert all(name in str(err.value) for name in SCHEDULES)
    for bad in ({"optimization_steps": 0}, {"subsampling_fraction": 0.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            TrainConfig(**bad)


def test_cli_precedence_profile_config_flags(tmp_path):
    parser = argparse.ArgumentParser(prog="scmarl")
    add_train_parser(parser.add_subparsers(dest="command"))
    cfg_file = tmp_path / "c.json"
    cfg_file.write_text(json.dumps({"lr": 1e-4, "optimization_steps": 5, "epochs": 3}))
    args = parser.parse_args(
        ["train", "--profile", "fast", "--config", str(cfg_file), "--optimization-steps", "7"]
    )
    cfg = config_from_args(args)
    assert cfg.profile == "fast"
    assert cfg.reward_scale == 1e-3 and cfg.critic_loss == "smooth_l1"  # the profile's
    assert cfg.lr == 1e-4 and cfg.epochs == 3  # the JSON's over the profile's
    assert cfg.optimization_steps == 7  # the flag's over the JSON's
    flags = [
        "train",
        "--schedule",
        "minibatch-epochs",
        "--lr",
        "2e-3",
        "--subsampling-fraction",
        "0.5",
        "--steps-per-day",
        "6",
    ]
    cfg = config_from_args(parser.parse_args(flags))
    assert cfg.profile == DEFAULT_PROFILE
    assert (cfg.schedule, cfg.lr, cfg.subsampling_fraction, cfg.steps_per_day) == (
        "minibatch-epochs",
        2e-3,
        0.5,
        6,
    )
    # A run's config.json names its profile: used unless --profile says otherwise.
    cfg_file.write_text(json.dumps({"profile": "legacy", "seed": 2}))
    cfg = config_from_args(parser.parse_args(["train", "--config", str(cfg_file)]))
    assert (cfg.profile, cfg.schedule, cfg.seed) == ("legacy", "minibatch-epochs", 2)
    args = parser.parse_args(["train", "--config", str(cfg_file), "--profile", "paper"])
    cfg = config_from_args(args)
    assert (cfg.profile, cfg.schedule, cfg.seed) == ("paper", "tensorforce", 2)
    with pytest.raises(SystemExit):
        parser.parse_args(["train", "--profile", "papre"])


def tiny_tensorforce(tmp_path, **kw) -> TrainConfig:
    return TrainConfig.from_profile(
        "paper",
        num_envs=B,
        episode_days=DAYS,
        steps_per_day=4,
        optimization_steps=4,
        lr=1e-3,
        out_dir=str(tmp_path),
        checkpoint_every=1,
        progress=False,
        logger="none",
        **kw,
    )


def test_tensorforce_resume_reproduces_uninterrupted_run(tmp_path):
    full = train(tiny_tensorforce(tmp_path, episodes=12, run_name="full"))
    train(tiny_tensorforce(tmp_path, episodes=8, run_name="cut"))  # stops after update 2
    resumed = train(tiny_tensorforce(tmp_path, episodes=12, run_name="cut"))
    assert len(resumed.history) == 3
    a, b = full.history[2], resumed.history[2]
    for k in a:
        if not k.startswith("time/"):
            assert a[k] == b[k], k
    saved = json.loads((resumed.run_dir / "config.json").read_text())
    assert (saved["profile"], saved["schedule"]) == ("paper", "tensorforce")
