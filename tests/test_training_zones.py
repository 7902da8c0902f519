"""End-to-end tests of training on many-zone fields (the stacked layout, synthetic / CSV fields)."""

from __future__ import annotations

import pytest
from tiny import TINY_TRAIN

from scmarl.field import Field
from scmarl.training import TrainConfig, load_trained_agents, train

M = 24


def tiny(tmp_path, **kw) -> TrainConfig:
    base = TINY_TRAIN | dict(
        steps_per_day=2, out_dir=str(tmp_path), checkpoint_every=1, logger="csv"
    )
    base.update(kw)
    return TrainConfig(**base)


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
