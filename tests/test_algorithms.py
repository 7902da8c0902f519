"""The algorithm registry (`scmarl/algorithms.py`) drives agents, losses, batches and runs."""

from __future__ import annotations

import json

import pytest
import torch
from tiny import TINY_RUNS, TINY_TRAIN

from scmarl.algorithms import (
    ALGORITHMS,
    CENTRAL_REWARD_KEY,
    DMARL,
    SCMARL,
    Centralized,
    Decentralized,
    get_algorithm,
    register_algorithm,
    stacked_algorithm_names,
)
from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
from scmarl.losses.ppo import make_group_losses
from scmarl.training import TRAIN_ALGORITHMS, TrainConfig, load_trained_agents, train


def test_the_registry_is_the_one_list_of_names():
    assert tuple(ALGORITHMS) == TRAIN_ALGORITHMS
    assert TRAIN_ALGORITHMS == ("scmarl", "dmarl", "centralized", "decentralized")
    assert stacked_algorithm_names() == ("scmarl", "dmarl")
    assert [ALGORITHMS[n] for n in TRAIN_ALGORITHMS] == [SCMARL, DMARL, Centralized, Decentralized]


def test_unknown_and_duplicate_names_are_refused():
    with pytest.raises(ValueError, match="unknown algorithm"):
        get_algorithm("nope")
    with pytest.raises(ValueError, match="already registered"):
        register_algorithm(DMARL)
    env = IrrigationEnv(batch_size=1, config=IrrigationEnvConfig(episode_days=2), seed=0)
    with pytest.raises(ValueError, match="no agents of its own"):
        get_algorithm("decentralized").make_agents(env)


def test_the_algorithm_holds_its_keys():
    env = IrrigationEnv(batch_size=2, config=IrrigationEnvConfig(episode_days=2), seed=0)
    central = get_algorithm("centralized").make_agents(env)
    assert central.algo == Centralized.name and not hasattr(central, "algorithm")  # no back-pointer
    assert central.action_keys == {"centralized": ("coordinator", "joint_action")}
    losses = make_group_losses(central)
    gl = losses["centralized"]
    assert gl.reward_key == CENTRAL_REWARD_KEY
    assert gl.log_prob_key == ("coordinator", "joint_action_log_prob")
    # The GAE is the loss's own value estimator, with the loss's keys.
    assert gl.gae is gl.loss.value_estimator
    assert gl.gae.tensor_keys.advantage == ("coordinator", "advantage")
    dmarl = get_algorithm("dmarl").make_agents(env)
    assert set(dmarl.reward_keys.values()) == {"reward"}
    assert (
        dmarl.augmentation is None
        and get_algorithm("scmarl").make_agents(env).augmentation is not None
    )


def test_decentralized_unit_runs(tmp_path):
    config = TrainConfig(algo="decentralized", logger="none", progress=False)
    units = Decentralized().unit_runs(config, tmp_path)
    assert [c.zone for c, _ in units] == list(config.make_field().zone_names)
    assert [c.seed for c, _ in units] == [0, 1000, 2000]
    assert {c.algo for c, _ in units} == {"centralized"}
    zoned = TrainConfig(algo="decentralized", zone=units[0][0].zone)
    with pytest.raises(ValueError, match="leave zone unset"):
        Decentralized().unit_runs(zoned, tmp_path)


class Tagged(DMARL):
    """DMARL under another name, with one metric of its own."""

    name = "tagged_dmarl"
    seen: list[str] = []

    def process_batch(self, batch, agents, **kwargs):
        Tagged.seen.append("process_batch")
        super().process_batch(batch, agents, **kwargs)

    def metrics(self, batch, agents):
        return {"train/tagged/frames_seen": float(batch.numel())}


@pytest.fixture
def tagged():
    register_algorithm(Tagged)
    Tagged.seen.clear()
    yield Tagged
    ALGORITHMS.pop(Tagged.name)


def test_a_registered_algorithm_trains_without_library_edits(tmp_path, tagged):
    """One class and one registration: TrainConfig, train, metrics and loading follow."""
    kw = TINY_RUNS | dict(out_dir=str(tmp_path))
    result = train(TrainConfig(algo=tagged.name, **kw))
    assert result.run_dir.name == f"{tagged.name}_seed0"
    assert tagged.seen == ["process_batch", "process_batch"]
    rows = [json.loads(x) for x in (result.run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [r["train/tagged/frames_seen"] for r in rows] == [6.0, 6.0]
    assert "train/zone_1/loss_objective" in rows[-1]
    trained = load_trained_agents(result.run_dir)
    assert trained.agents.algo == tagged.name
    # The same seed as DMARL: the same networks, the same training.
    reference = train(TrainConfig(algo="dmarl", **kw))
    ref = load_trained_agents(reference.run_dir).agents.state_dict()
    got = trained.agents.state_dict()
    assert ref.keys() == got.keys() and all(torch.equal(ref[k], got[k]) for k in ref)


def test_decision_values_reach_the_zones_and_survive_loading(tmp_path):
    """c enters the SCMARL zones as the configured values, in training and after loading."""
    cfg = TrainConfig(
        algo="scmarl", out_dir=str(tmp_path), decision_values=(-2.0, 2.0), **TINY_TRAIN
    )
    run = train(cfg)
    trained = load_trained_agents(run.run_dir)
    assert trained.policy.augmentation.decision_values == (-2.0, 2.0)
    env = IrrigationEnv(batch_size=4, config=IrrigationEnvConfig(episode_days=2), seed=0)
    td = trained.policy(env.reset())
    c = td["coordinator", "action"].reshape(-1).float()
    seen = td["zone_1", "observation_aug"][..., -1].reshape(-1)
    assert torch.equal(seen, torch.where(c > 0.5, 2.0, -2.0).to(seen.dtype))
    with pytest.raises(ValueError, match="must differ"):
        TrainConfig(decision_values=(1.0, 1.0))
    with pytest.raises(ValueError, match="two finite numbers"):
        TrainConfig(decision_values=(0.0, float("nan")))
