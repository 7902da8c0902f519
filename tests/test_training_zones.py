"""End-to-end tests of training on many-zone fields (the stacked layout, synthetic / CSV fields)."""

from __future__ import annotations

import json

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from scmarl.field import Field
from scmarl.training import TrainConfig, load_trained_agents, make_env, train

M = 24


def tiny(tmp_path, **kw) -> TrainConfig:
    base = dict(
        episodes=2,
        num_envs=2,
        episode_days=2,
        steps_per_day=2,
        optimization_steps=1,
        out_dir=str(tmp_path),
        checkpoint_every=1,
        progress=False,
        logger="csv",
    )
    base.update(kw)
    return TrainConfig(**base)


@pytest.mark.parametrize("algo", ["scmarl", "dmarl"])
def test_train_checkpoint_reload_24_zones_stacked(tmp_path, algo):
    cfg = tiny(tmp_path, algo=algo, zone_layout="stacked", field_zones=M, field_seed=3)
    result = train(cfg)
    d = result.run_dir
    row = result.history[-1]
    for k in ("episode_reward", "band_violation_frac", "irrigation_mm", "loss_critic", "kl"):
        assert f"train/zones/{k}" in row and torch.isfinite(torch.tensor(row[f"train/zones/{k}"]))
    for k in ("band_violation_frac", "irrigation_mm"):
        assert f"train/field/{k}" in row
    assert "train/coordinator/episode_reward" in row
    assert not any(k.startswith("train/zone_") for k in row)
    assert (d / "logs" / "scalars" / "train" / "zones" / "episode_reward.csv").exists()
    saved = json.loads((d / "config.json").read_text())
    assert (saved["zone_layout"], saved["field_zones"], saved["field_seed"]) == ("stacked", M, 3)

    trained = load_trained_agents(d)
    assert trained.agents.stacked and trained.agents.group_sizes["zones"] == M
    ckpt = torch.load(d / "checkpoints" / "last.pt", weights_only=False)
    for k, v in trained.agents.state_dict().items():
        assert torch.equal(v, ckpt["agents"][k]), k
    env = make_env(trained.config, batch_size=2)
    assert env.base_env.field == Field.synthetic(M, 3)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a = env.rollout(2, trained.policy)
    assert a["zones", "action"].shape == (2, 2, M, 1)
    assert a["next", "diagnostics", "irrigation_mm"].shape == (2, 2, M)
    # Deterministic: the same observations give the same actions.
    again = trained.policy(a[:, 0].clone())["zones", "action"]
    assert torch.equal(again, a[:, 0]["zones", "action"])


def test_shared_zone_params_train_and_reload(tmp_path):
    cfg = tiny(tmp_path, zone_layout="stacked", field_zones=6, share_zone_params=True)
    result = train(cfg)
    trained = load_trained_agents(result.run_dir)
    assert trained.agents.share_zone_params
    n_shared = sum(p.numel() for p in trained.agents.actors["zones"].parameters())
    per_zone = tiny(tmp_path, zone_layout="stacked", field_zones=6, run_name="per_zone")
    other = load_trained_agents(train(per_zone).run_dir)
    assert sum(p.numel() for p in other.agents.actors["zones"].parameters()) == 6 * n_shared


def test_train_on_csv_field_groups_layout(tmp_path):
    Field.synthetic(2, 5).to_csv(tmp_path / "two.csv")
    cfg = tiny(tmp_path, field_csv=str(tmp_path / "two.csv"))
    row = train(cfg).history[-1]
    assert {"train/zone_1/episode_reward", "train/zone_2/episode_reward"} <= set(row)
    assert "train/zone_3/episode_reward" not in row


def test_resume_refuses_another_layout(tmp_path):
    train(tiny(tmp_path, zone_layout="stacked", field_zones=3, run_name="r"))
    with pytest.raises(ValueError, match="zone_layout"):
        train(tiny(tmp_path, episodes=4, field_zones=3, run_name="r"))


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"zone_layout": "vmapped"}, "zone_layout"),
        ({"zone_layout": "stacked", "algo": "centralized"}, "stacked"),
        ({"zone_layout": "stacked", "algo": "decentralized"}, "stacked"),
        ({"field_zones": 0}, "field_zones"),
        ({"field_zones": 3, "field_csv": "x.csv"}, "not both"),
        ({"env_kwargs": {"zone_layout": "stacked"}}, "env_kwargs"),
        ({"field_zones": 3, "zone": "MZ1"}, "unknown zone"),
    ],
)
def test_config_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**kw)


def test_config_field_choice():
    assert TrainConfig().make_field() == Field.lethbridge()
    assert TrainConfig(field_zones=5, field_seed=2).make_field() == Field.synthetic(5, 2)
    assert TrainConfig(field_zones=5, zone="Z3").make_field().zone_names == ("Z3",)
