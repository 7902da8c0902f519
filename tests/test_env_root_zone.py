"""Root-zone coordinator inputs (``IrrigationEnvConfig.coordinator_inputs``; issue 25, item 3).

With ``"root_zone"`` the coordinator sees θ_RZ per zone (of the observed profiles, at today's
rooting depth) instead of every profile: its observation grows with M, not M·N. Every algorithm
trains with it (and with forecast days), and the trained agents evaluate on the season's θ_RZ.
"""

from __future__ import annotations

import pytest
import torch
from helpers import LAYOUTS, make_env
from tiny import TINY_TRAIN
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from scmarl.envs.observations import WEATHER_FEATURES
from scmarl.envs.transforms import make_observation_scaling
from scmarl.evaluation import SeasonRunner
from scmarl.physics.root_zone import layer_mean, root_zone_moisture
from scmarl.physics.solver import SolverConfig
from scmarl.schedulers import RLScheduler
from scmarl.settings.season import SeasonConfig
from scmarl.training import TrainConfig, train

N = 21
W0 = len(WEATHER_FEATURES)
ROOT_ZONE = {"coordinator_inputs": "root_zone"}


@pytest.mark.parametrize("layout", LAYOUTS)
def test_coordinator_sees_the_solver_states_theta_rz(layout):
    env = make_env(layout=layout, days=3, output_noise_std=0.0, **ROOT_ZONE)
    check_env_specs(env, seed=0)
    td = env.rollout(3)
    soil, grid = env.field.soil_parameters(torch.float64), env.field.grid
    for t in range(3):
        heads, day = td["state", "heads"][:, t], td["state", "day"][:, t, 0]
        zr = env.weather_at("rooting_depth_m", day)  # today's rooting depth per field
        want = torch.stack(
            [root_zone_moisture(heads[b], soil, grid, float(zr[b])) for b in range(2)]
        )
        obs = td["coordinator", "observation"][:, t, 0]
        assert obs.shape == (2, 3 + W0)
        assert torch.equal(obs[:, :3], want.float())
        wx = torch.stack([env.weather_at("obs_" + k, day) for k in WEATHER_FEATURES], -1)
        assert torch.equal(obs[:, 3:], wx.float())
        # The zones keep their whole profiles.
        assert env.zone_values(td[:, t], "observation").shape == (2, 3, N + W0)


def test_theta_rz_is_of_the_observed_noisy_profiles():
    env = make_env(days=2, **ROOT_ZONE)  # output noise on
    check_env_specs(env, seed=0)
    td = env.rollout(2)
    for t in range(2):
        theta = env.zone_values(td[:, t], "observation")[..., :N].double()  # observed θ
        zr = env.weather_at("rooting_depth_m", td["state", "day"][:, t, 0])
        w = env.field.grid.root_zone_weights(zr.unsqueeze(-1).expand(2, 3))
        want = layer_mean(theta, w)
        got = td["coordinator", "observation"][:, t, 0, :3].double()
        # θ was rounded to float32 before this check averaged it: agree to float32 precision.
        torch.testing.assert_close(got, want, rtol=0, atol=1e-6)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_size_grows_with_m_not_m_times_nodes(layout):
    sizes = {}
    for m in (3, 24):
        for inputs in ("profile", "root_zone"):
            env = make_env(m=m, days=2, layout=layout, coordinator_inputs=inputs)
            if m == 3 or inputs == "root_zone":
                check_env_specs(env, seed=0)
            obs = env.reset()["coordinator", "observation"]
            assert obs.shape[-1] == env.observation_layout.coordinator_size
            sizes[m, inputs] = obs.shape[-1]
            assert env.zone_values(env.reset(), "observation").shape[-1] == N + W0
    assert sizes[3, "root_zone"] == 3 + W0 and sizes[24, "root_zone"] == 24 + W0
    assert sizes[24, "root_zone"] - sizes[3, "root_zone"] == 21  # one input per zone
    assert sizes[24, "profile"] - sizes[3, "profile"] == 21 * N  # N inputs per zone


def test_scaling_maps_theta_rz_by_the_zones_bounds():
    env = make_env(days=2, **ROOT_ZONE)
    tenv = TransformedEnv(env, make_observation_scaling(env))
    check_env_specs(tenv, seed=0)
    env.set_seed(0)
    raw = env.reset()["coordinator", "observation"][:, 0, :3].double()
    env.set_seed(0)
    scaled = tenv.reset()["coordinator", "observation"][:, 0, :3].double()
    soil = env.field.soil_parameters(torch.float64)
    want = (raw - soil.theta_r) / (soil.theta_s - soil.theta_r) * 4 - 2
    torch.testing.assert_close(scaled, want, rtol=0, atol=1e-5)
    assert bool((scaled.abs() <= 2).all())


#: (algorithm, zone layout) pairs that train: every algorithm, and the stacked layout.
TRAINED = [("scmarl", "groups"), ("dmarl", "groups"), ("centralized", "groups")]
TRAINED += [("scmarl", "stacked"), ("dmarl", "stacked")]


@pytest.mark.parametrize(("algo", "layout"), TRAINED)
def test_every_algorithm_trains_and_evaluates_with_both_options(tmp_path, algo, layout):
    env_kwargs = ROOT_ZONE | {"forecast_days": 2}
    cfg = TrainConfig(
        algo=algo, zone_layout=layout, env_kwargs=env_kwargs, out_dir=str(tmp_path), **TINY_TRAIN
    )
    run = train(cfg).run_dir
    sched = RLScheduler.from_run(run)
    assert sched.observation_layout.coordinator_size == 3 + W0 * 3
    season = SeasonConfig(n_days=1, progress=False, solver=SolverConfig(steps_per_day=8))
    result = SeasonRunner(config=season).run(sched, seed=0)
    coord = sched.last_observation[sched.coordinator_group, "observation"][0, 0]
    # The coordinator's soil inputs are the θ_RZ the scheduler saw (the estimate's).
    assert torch.equal(coord[:3], torch.as_tensor(result.theta_rz_seen[0]).float())
    zones = torch.cat(
        [
            sched.last_observation[z, "observation"].reshape(-1, N + W0 * 3)
            for z in sched.zone_groups
        ]
    )
    assert zones.shape == (3, N + W0 * 3)
