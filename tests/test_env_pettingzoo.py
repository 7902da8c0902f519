"""The PettingZoo view of the irrigation environment (``scmarl.envs.pettingzoo_view``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("pettingzoo")

from gymnasium import spaces  # noqa: E402
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test  # noqa: E402

from scmarl.envs import IrrigationEnvConfig  # noqa: E402
from scmarl.envs.pettingzoo_view import (  # noqa: E402
    IrrigationParallelEnv,
    env,
    parallel_env,
    raw_env,
)
from scmarl.physics.solver import SolverConfig  # noqa: E402

DAYS = 3
CONFIG = IrrigationEnvConfig(episode_days=DAYS, solver=SolverConfig(steps_per_day=2))
ZONES = ("zone_1", "zone_2", "zone_3")
#: More cycles than an episode has days, so the API test sees the episode end.
NUM_CYCLES = 2 * DAYS


def make(**kwargs) -> IrrigationParallelEnv:
    return parallel_env(config=CONFIG, **kwargs)


def fixed_actions(c: int, amount: float) -> dict:
    return {"coordinator": c, **{z: np.array([amount], np.float32) for z in ZONES}}


def test_parallel_api_test_passes():
    parallel_api_test(make(), num_cycles=NUM_CYCLES)


def test_parallel_seed_test_passes():
    parallel_seed_test(make, num_cycles=NUM_CYCLES)


# The agents are heterogeneous by design (a Discrete coordinator, Box zones, other shapes) and
# are named after the TorchRL groups; api_test warns about both.
@pytest.mark.filterwarnings("ignore:We recommend agents to be named")
@pytest.mark.filterwarnings("ignore:.*different:UserWarning")
def test_aec_conversions_pass_api_test():
    api_test(env(config=CONFIG), num_cycles=NUM_CYCLES)
    aec = raw_env(config=CONFIG)
    aec.reset(seed=0)
    assert aec.agent_selection == "coordinator"


def test_agents_and_spaces():
    par = make()
    assert par.possible_agents == ["coordinator", *ZONES]
    assert par.action_space("coordinator") == spaces.Discrete(2)
    tenv = par.torchrl_env
    for i, z in enumerate(ZONES):
        box = par.action_space(z)
        assert box.shape == (1,) and float(box.low[0]) == 0.0
        assert float(box.high[0]) == pytest.approx(float(tenv._u_max_m[i]), rel=1e-6)
        assert par.observation_space(z).shape == (24 + 1,)
    assert par.observation_space("coordinator").shape == (66,)
    assert make(observe_decision=False).observation_space("zone_1").shape == (24,)


def test_observations_rewards_and_flags_match_torchrl_env():
    """Same seed, same actions: the view returns the TorchRL env's numbers."""
    par = make()
    obs, infos = par.reset(seed=4)
    ref = IrrigationParallelEnv(config=CONFIG).torchrl_env
    ref.set_seed(4)
    td = ref.reset()
    np.testing.assert_array_equal(obs["coordinator"], td["coordinator", "observation"][0, 0])
    np.testing.assert_array_equal(par.state(), obs["coordinator"])
    for day in range(DAYS):
        c, a = day % 2, 0.01 * (day + 1)
        obs, rew, term, trunc, infos = par.step(fixed_actions(c, a))
        td["coordinator", "action"] = torch.tensor([[c]])
        ref.set_zone_actions(td, torch.full((1, 3), a))
        nxt = ref.step(td)["next"]
        assert rew["coordinator"] == float(nxt["coordinator", "reward"])
        for z in ZONES:
            assert rew[z] == float(nxt[z, "reward"])
            np.testing.assert_array_equal(obs[z][:-1], nxt[z, "observation"][0, 0].numpy())
            # The decision feature is the c applied on the day just simulated.
            assert obs[z][-1] == c
            assert infos[z]["irrigation_mm"] == pytest.approx(1000 * c * a, rel=1e-5)
        assert not any(term.values())
        assert all(trunc.values()) == (day == DAYS - 1)
        td = nxt.clone()
    assert par.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        par.step(fixed_actions(0, 0.0))


def test_zones_see_previous_decision_starting_from_zero():
    par = make()
    obs, _ = par.reset(seed=0)
    assert all(obs[z][-1] == 0.0 for z in ZONES)
    obs, *_ = par.step(fixed_actions(1, 0.0))
    assert all(obs[z][-1] == 1.0 for z in ZONES)
    obs, *_ = par.step(fixed_actions(0, 0.0))
    assert all(obs[z][-1] == 0.0 for z in ZONES)
    obs, _ = par.reset()  # a new episode starts from c = 0 again
    assert all(obs[z][-1] == 0.0 for z in ZONES)


def test_seeding_reproduces_and_differs():
    a, b = make(), make()
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    oc, _ = b.reset(seed=8)
    np.testing.assert_array_equal(oa["coordinator"], ob["coordinator"])
    assert not np.array_equal(oa["coordinator"], oc["coordinator"])


def test_bad_actions_raise():
    par = make()
    par.reset(seed=0)
    with pytest.raises(KeyError, match="missing"):
        par.step({"coordinator": 1})
    with pytest.raises(ValueError, match="u_max"):
        par.step(fixed_actions(1, 1.0))
    with pytest.raises(ValueError, match="0 or 1"):
        par.step(fixed_actions(2, 0.0))
