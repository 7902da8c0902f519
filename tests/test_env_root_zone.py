"""Root-zone coordinator inputs (``IrrigationEnvConfig.coordinator_inputs``; issue 25, item 3).

With ``"root_zone"`` the coordinator sees θ_RZ per zone (of the observed profiles, at today's
rooting depth) instead of every profile: its observation grows with M, not M·N. Every algorithm
trains with it (and with forecast days), and the trained agents evaluate on the season's θ_RZ.
"""

from __future__ import annotations

import dataclasses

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


def _trained_weights(tmp_path, name, **kw) -> dict[str, torch.Tensor]:
    """Learning group → its actor's and critic's parameters (one flat vector) after a run."""
    from scmarl.training.trainer import load_trained_agents

    cfg = TrainConfig(env_kwargs=ROOT_ZONE, out_dir=str(tmp_path), run_name=name, **TINY_TRAIN)
    # One update, so the zones' batch does not depend on the coordinator's new weights.
    agents = load_trained_agents(train(dataclasses.replace(cfg, **kw)).run_dir).agents
    return {
        g: torch.cat(
            [
                p.detach().double().reshape(-1)
                for net in (agents.actors[g], agents.critics[g])
                for p in net.parameters()
            ]
        )
        for g in agents.groups
    }


def test_coordinator_lr_scales_only_the_coordinators_first_adam_step(tmp_path):
    """Adam's first step moves each weight by its learning rate times a direction that does not
    depend on the rate: the coordinator's weights lie on one line through the rates' runs, and
    the zones' weights do not move with the coordinator's rate."""
    base = _trained_weights(tmp_path, "base", lr=1e-4)
    same = _trained_weights(tmp_path, "same", lr=1e-4, coordinator_lr=1e-4)
    x10 = _trained_weights(tmp_path, "x10", lr=1e-4, coordinator_lr=1e-3)
    x20 = _trained_weights(tmp_path, "x20", lr=1e-4, coordinator_lr=2e-3)
    assert base.keys() == {"coordinator", "zone_1", "zone_2", "zone_3"}
    for g in base:
        assert torch.equal(same[g], base[g]), g  # coordinator_lr = lr is the run without it
        if g != "coordinator":
            assert torch.equal(x10[g], base[g]) and torch.equal(x20[g], base[g]), g
    # w(lr) = w0 + lr·d: (w(2e-3) − w(1e-4)) / (w(1e-3) − w(1e-4)) = 19 / 9 per weight.
    d10, d20 = x10["coordinator"] - base["coordinator"], x20["coordinator"] - base["coordinator"]
    big = d10.abs() > 1e-6
    assert int(big.sum()) > 1000  # the coordinator's actor and critic did move
    assert torch.allclose(d20[big] / d10[big], torch.full_like(d10[big], 19 / 9), rtol=1e-3)


def test_coordinator_lr_is_refused_without_a_coordinator_group_and_on_resume(tmp_path):
    from scmarl.training.config import resume_differences

    with pytest.raises(ValueError, match="no coordinator group of its own"):
        train(
            TrainConfig(
                algo="centralized", coordinator_lr=1e-3, out_dir=str(tmp_path), **TINY_TRAIN
            )
        )
    saved = dataclasses.asdict(TrainConfig(coordinator_lr=2e-4))
    assert resume_differences(saved, TrainConfig(coordinator_lr=2e-4)) == []
    assert resume_differences(saved, TrainConfig()) == ["coordinator_lr: 0.0002 → None"]
    # A run saved before the option existed trained at lr: it resumes without it.
    del saved["coordinator_lr"]
    assert resume_differences(saved, TrainConfig()) == []
    with pytest.raises(ValueError, match="coordinator_lr must be a finite number"):
        TrainConfig(coordinator_lr=float("nan"))
