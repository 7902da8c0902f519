"""The one reward module (:mod:`scmarl.envs.rewards`) and the one observation builder
(:mod:`scmarl.envs.observations`): the env, the Gymnasium view and the RL scheduler use them."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scmarl.envs import IrrigationEnv, IrrigationEnvConfig, IrrigationGymEnv
from scmarl.envs.observations import WEATHER_FEATURES, group_observations
from scmarl.envs.rewards import (
    band_reward,
    centralized_reward,
    coordinator_reward,
    single_agent_reward,
    zone_reward,
)
from scmarl.physics.solver import SolverConfig
from scmarl.schedulers.rl import build_observations

CONFIG = IrrigationEnvConfig(episode_days=3, solver=SolverConfig(steps_per_day=2))


def _step(layout: str, c: int):
    env = IrrigationEnv(batch_size=2, seed=3, config=CONFIG, zone_layout=layout)
    td = env.reset()
    td["coordinator", "action"] = torch.full((2, 1), c)
    amounts = torch.tensor([[0.01, 0.0, 0.02], [0.03, 0.005, 0.0]])
    env.set_zone_actions(td, amounts)
    return env, amounts, env.step(td)["next"]


@pytest.mark.parametrize("layout", ["groups", "stacked"])
@pytest.mark.parametrize("c", [0, 1])
def test_env_rewards_are_the_module_functions(layout, c):
    env, amounts, nxt = _step(layout, c)
    cfg = env.config
    lo, hi = env.field.band(torch.float64)
    band = band_reward(nxt["diagnostics", "theta_rz"], lo, hi, q_lo=cfg.q_lo, q_hi=cfg.q_hi)
    assert torch.equal(band, env.band_reward(nxt["diagnostics", "theta_rz"]))
    a = amounts.double()
    zone = zone_reward(band, a, r_u=cfg.r_u, alpha_la=cfg.alpha_la, beta_la=cfg.beta_la)
    cd = torch.full((2,), float(c), dtype=torch.float64)
    coord = coordinator_reward(band, cd, r_c=cfg.r_c, alpha_ca=cfg.alpha_ca, beta_ca=cfg.beta_ca)
    assert torch.equal(env.zone_values(nxt, "reward").reshape(2, 3), zone.float())
    assert torch.equal(nxt["coordinator", "reward"].reshape(2), coord.float())
    # The zones pay for their prescription even when c = 0 (docs/model.md).
    assert bool((zone < band).any())


def test_centralized_reward_sums_the_zone_rewards():
    rs = [torch.tensor([[-90.0]]), torch.tensor([[-10.0]]), torch.tensor([[0.0]])]
    out = centralized_reward(rs, torch.tensor([[1.0]]), r_c=1000.0, beta_ca=0.5)
    assert out.tolist() == [[-600.0]]


@pytest.mark.parametrize("c", [0, 1])
def test_gym_reward_charges_the_applied_depth(c):
    gym_env = IrrigationGymEnv(config=CONFIG)
    gym_env.reset(seed=0)
    amounts = np.array([0.01, 0.0, 0.02], dtype=np.float32)
    _, reward, _, _, info = gym_env.step({"irrigate": c, "amounts": amounts})
    cfg = CONFIG
    env = IrrigationEnv(batch_size=1, seed=0, config=CONFIG)  # the same bands and weights
    band = env.band_reward(torch.as_tensor(info["diagnostics"]["theta_rz"]))
    weights = dict(
        r_u=cfg.r_u, r_c=cfg.r_c, alpha_la=cfg.alpha_la, beta_la=cfg.beta_la, beta_ca=cfg.beta_ca
    )
    a = torch.as_tensor(amounts).double()
    applied = float(single_agent_reward(band, a, c, charge="applied", **weights))
    prescribed = float(single_agent_reward(band, a, c, charge="prescribed", **weights))
    assert reward == pytest.approx(applied, rel=1e-12)
    # Only on a c = 0 day do the two charges differ: the view does not charge the prescription.
    assert (applied == prescribed) == (c == 1)


def test_single_agent_reward_refuses_an_unknown_charge():
    with pytest.raises(ValueError, match="charge"):
        single_agent_reward(torch.zeros(2), torch.zeros(2), 1, charge="both")


@pytest.mark.parametrize("layout", ["groups", "stacked"])
def test_env_observations_are_the_builder_and_the_scheduler_the_same(layout):
    env = IrrigationEnv(batch_size=2, seed=1, config=CONFIG, zone_layout=layout)
    td = env.reset()
    g = torch.Generator().manual_seed(0)
    theta = 0.12 + 0.28 * torch.rand(2, 3, 21, generator=g, dtype=torch.float64)
    wx = [env.weather_at("obs_" + k) for k in WEATHER_FEATURES]
    kwargs = dict(coordinator_group=env.coordinator_group, zone_groups=env.zone_groups)
    obs = group_observations(theta, *wx, zone_layout=layout, **kwargs)
    sched = build_observations(theta, *wx, zone_layout=layout, **kwargs)
    default_names = build_observations(theta, *wx, zone_layout=layout)
    for grp in (env.coordinator_group, *env.zone_groups):
        spec = env.full_observation_spec[grp, "observation"]
        assert obs[grp].shape == td[grp, "observation"].shape == (2, *spec.shape[1:])
        assert torch.equal(sched[grp, "observation"], obs[grp])
        assert torch.equal(default_names[grp, "observation"], obs[grp])
    if layout == "stacked":
        flat = group_observations(theta, *wx, zone_groups=("a", "b", "c"), coordinator_group="k")
        assert torch.equal(obs["zones"], torch.cat([flat[z] for z in "abc"], 1))


def test_builder_checks_the_names_and_layout():
    theta = torch.zeros(1, 3, 21, dtype=torch.float64)
    w = torch.zeros(1, dtype=torch.float64)
    with pytest.raises(ValueError, match="zone group names"):
        group_observations(theta, w, w, w, coordinator_group="c", zone_groups=("z",))
    with pytest.raises(ValueError, match="zone_layout"):
        group_observations(
            theta, w, w, w, coordinator_group="c", zone_groups=("z",), zone_layout="vmapped"
        )
