"""Belief-state observations (``IrrigationEnvConfig.observation="belief"``; issue 25, item 2).

With ``"belief"`` the agents see the estimate of the evaluation's EKF (top-25-cm sensor, the
season's covariances and initial-estimate rule) batched over the env's fields and zones, not
the true profile; the true state, its noise and the rewards stay those of ``"state"`` (the
default, the paper's observation, unchanged). The estimate is part of the env's state, so
stepping a stored state, group resets and checkpoints carry it.
"""

from __future__ import annotations

import json

import pytest
import torch
from helpers import FAST_SOLVER, LAYOUTS
from tiny import TINY_TRAIN
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs, step_mdp

from scmarl.cli import main
from scmarl.dynamics import FieldDynamics
from scmarl.envs import STATE_KEYS, FixedWeatherSource, IrrigationEnv, IrrigationEnvConfig
from scmarl.envs.irrigation import BELIEF_DIAGNOSTICS, BELIEF_STATE_KEYS
from scmarl.envs.transforms import make_observation_scaling
from scmarl.estimation.ekf import OpenLoopEstimator, ZoneEKF
from scmarl.estimation.sensor import SoilMoistureSensor
from scmarl.physics.solver import DailyForcing
from scmarl.settings.estimation import EKFConfig, SensorConfig
from scmarl.settings.season import DEFAULT_INITIAL_HEAD_FACTOR
from scmarl.training import TrainConfig, train

B = 3
RAIN = [0.0, 6.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0]
ET0 = [5.0, 3.0, 6.0, 4.0, 5.0, 6.0, 5.0, 5.5]
KC = [0.9, 1.0, 1.1, 1.1, 1.0, 0.9, 1.0, 1.0]
ROOT = [0.30, 0.32, 0.34, 0.36, 0.38, 0.40, 0.42, 0.44]
CANOPY = [0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.8]
#: What the agents (and so the filter's model) observe: not the truth.
OBS_RAIN = [0.0, 5.0, 1.0, 0.0, 2.5, 0.0, 0.0, 0.0]
OBS_ET0 = [1.1 * v for v in ET0]
OBS_KC = [0.95 * v for v in KC]
#: Weather columns the filter's model reads each day (the env's keys).
MODEL_KEYS = ("obs_rain_mm", "obs_et0_mm", "obs_kc", "rooting_depth_m", "canopy_fraction")


def _env(days: int = 4, layout: str = "groups", seed: int = 0, b: int = B, **cfg):
    src = FixedWeatherSource.from_arrays(
        RAIN,
        ET0,
        KC,
        rooting_depth_m=ROOT,
        canopy_fraction=CANOPY,
        obs_rain_mm=OBS_RAIN,
        obs_et0_mm=OBS_ET0,
        obs_kc=OBS_KC,
    )
    config = IrrigationEnvConfig(episode_days=days, solver=FAST_SOLVER, **cfg)
    return IrrigationEnv(batch_size=b, weather=src, config=config, seed=seed, zone_layout=layout)


def _act(env: IrrigationEnv, td, g: torch.Generator, mm: float = 10.0):
    """c = 1 and random amounts up to ``mm`` per zone."""
    td = td.clone()
    td[env.coordinator_group, "action"] = torch.ones(td.batch_size[0], 1, dtype=torch.int64)
    amounts = torch.rand(td.batch_size[0], env.n_zones, generator=g) * mm / 1000.0
    return env.set_zone_actions(td, amounts)


def _rollout(env: IrrigationEnv, days: int, seed: int = 1):
    """Reset and ``days`` steps with random irrigation: (reset td, [step outputs])."""
    g = torch.Generator().manual_seed(seed)
    td = env.reset()
    first, steps = td.clone(), []
    for _ in range(days):
        out = env.step(_act(env, td, g))
        steps.append(out)
        td = step_mdp(out)
    return first, steps


# ------------------------------------------------------------------ the default is unchanged


@pytest.mark.parametrize("layout", LAYOUTS)
def test_state_is_the_default_and_unchanged(layout):
    env, explicit = _env(layout=layout), _env(layout=layout, observation="state")
    check_env_specs(env, seed=0)
    check_env_specs(explicit, seed=0)
    assert IrrigationEnvConfig().observation == "state" and not env.belief
    assert set(env.state_spec["state"].keys()) == set(STATE_KEYS)
    assert not set(BELIEF_DIAGNOSTICS) & set(env.observation_spec["diagnostics"].keys())
    assert env.get_rng_state().shape == torch.Generator().get_state().shape
    torch.manual_seed(0)
    a = env.rollout(4)
    torch.manual_seed(0)
    b = explicit.rollout(4)
    assert (a == b).all()
    # The agents see the true profile (plus output noise): exactly θ(heads) without it.
    quiet = _env(layout=layout, output_noise_std=0.0)
    check_env_specs(quiet, seed=0)
    td = quiet.rollout(2)
    theta = quiet.dynamics.theta(td["next", "state", "heads"]).float()
    assert torch.equal(quiet.zone_values(td["next"], "observation")[..., :21], theta)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_belief_keeps_the_true_state_noise_and_rewards(layout):
    state, belief = _env(layout=layout), _env(layout=layout, observation="belief")
    check_env_specs(state, seed=0)
    check_env_specs(belief, seed=0)  # the same draws of the env's generator as ``state``'s
    assert set(belief.state_spec["state"].keys()) == {*STATE_KEYS, *BELIEF_STATE_KEYS}
    _, a = _rollout(state, 4)
    _, b = _rollout(belief, 4)
    for sa, sb in zip(a, b, strict=True):
        for key in (
            ("next", "state", "heads"),
            ("next", "coordinator", "reward"),
            ("next", "diagnostics", "theta_rz"),  # the θ_RZ the rewards used: of the truth
            ("next", "diagnostics", "theta_rz_true"),
        ):
            assert torch.equal(sa[key], sb[key]), key
        for g in belief.zone_groups:
            assert torch.equal(sa["next", g, "reward"], sb["next", g, "reward"])
        # ... while the agents see another profile: the estimate's
        assert not torch.equal(
            sa["next", "coordinator", "observation"], sb["next", "coordinator", "observation"]
        )


# ------------------------------------------------------------------ the filter is the evaluation's


@pytest.mark.parametrize("layout", LAYOUTS)
def test_belief_is_a_zone_ekf_per_field_on_the_same_draws(layout):
    days = 5
    env = _env(days, layout, observation="belief")
    check_env_specs(env, seed=0)
    g = torch.Generator().manual_seed(1)
    td = env.reset()
    f = env.field
    dyn = FieldDynamics(f, FAST_SOLVER)
    sensor = SoilMoistureSensor(f, SensorConfig())
    heads0 = td["state", "heads"]
    # The evaluation's rule (SeasonRunner.initial_estimate, "scaled"): 1.05 × the true heads.
    ekfs = [
        ZoneEKF(f, DEFAULT_INITIAL_HEAD_FACTOR * heads0[b], EKFConfig(), dyn, sensor)
        for b in range(B)
    ]
    torch.testing.assert_close(td["state", "estimate"], 1.05 * heads0, rtol=0, atol=0)
    n_sensor = torch.Generator().get_state().numel()
    for _ in range(days):
        w = {k: env.weather_at(k) for k in MODEL_KEYS}  # today's: what the filter's model gets
        sensor_rng = env.get_rng_state()[n_sensor:].clone()
        out = env.step(_act(env, td, g))
        nxt = out["next"]
        # The reading: the sensor of the true successor state + N(0, 0.0008²) from its stream.
        gen = torch.Generator()
        gen.set_state(sensor_rng)
        want = SoilMoistureSensor(f, SensorConfig()).observe(nxt["state", "heads"], gen)
        torch.testing.assert_close(nxt["diagnostics", "sensor_theta"], want, rtol=0, atol=0)
        for b in range(B):
            u = nxt["diagnostics", "irrigation_mm"][b]
            ekfs[b].predict(
                DailyForcing(
                    w["obs_rain_mm"][b],
                    u,
                    w["obs_et0_mm"][b],
                    w["obs_kc"][b],
                    w["rooting_depth_m"][b],
                    w["canopy_fraction"][b],
                )
            )
            ekfs[b].update(nxt["diagnostics", "sensor_theta"][b])
            # The same filter to round-off (batched matrix products: ~1e-15 m).
            torch.testing.assert_close(nxt["state", "estimate"][b], ekfs[b].x, rtol=0, atol=1e-12)
            torch.testing.assert_close(
                nxt["state", "estimate_cov"][b], ekfs[b].P, rtol=1e-9, atol=1e-15
            )
        # Every zone agent sees θ of its zone's estimate, the coordinator all of them.
        seen = dyn.theta(torch.stack([e.x for e in ekfs]))
        zones = env.zone_values(nxt, "observation")[..., :21]
        torch.testing.assert_close(zones, seen.float(), rtol=0, atol=1e-6)
        coord = nxt["coordinator", "observation"][:, 0, : 3 * 21]
        torch.testing.assert_close(coord, seen.flatten(1).float(), rtol=0, atol=1e-6)
        td = step_mdp(out)


def test_sensor_updates_shrink_the_error_the_open_loop_keeps():
    days = 6
    env = _env(days, observation="belief", b=4)
    check_env_specs(env, seed=0)
    first, steps = _rollout(env, days)
    f = env.field
    dyn = FieldDynamics(f, FAST_SOLVER)
    ols = [OpenLoopEstimator(f, first["state", "estimate"][b], dyn) for b in range(4)]
    err_ekf, err_ol = [], []
    start = first["state", "weather_start"][:, 0]
    for t, out in enumerate(steps):
        nxt = out["next"]
        cols = start + t
        zr = torch.tensor(ROOT, dtype=torch.float64)[cols]
        for b in range(4):
            c = int(cols[b])
            u = nxt["diagnostics", "irrigation_mm"][b]
            ols[b].predict(DailyForcing(OBS_RAIN[c], u, OBS_ET0[c], OBS_KC[c], ROOT[c], CANOPY[c]))
        true = nxt["diagnostics", "theta_rz_true"]
        ol = torch.stack([dyn.theta_rz(ols[b].x, float(zr[b])) for b in range(4)])
        err_ekf.append(float((nxt["diagnostics", "theta_rz_estimate"] - true).abs().mean()))
        err_ol.append(float((ol - true).abs().mean()))
    err0 = float(
        (first["diagnostics", "theta_rz_estimate"] - first["diagnostics", "theta_rz_true"])
        .abs()
        .mean()
    )
    # The estimate is not the truth: it starts 1.05 × the heads off (0.003 in θ_RZ here) ...
    assert err0 > 3e-3 and all(e > 0 for e in err_ekf)
    # ... and the readings pull it in, to a fraction of the open loop's error on every day.
    assert all(e < 0.5 * o for e, o in zip(err_ekf, err_ol, strict=True)), (err_ekf, err_ol)
    assert max(err_ekf) < 0.5 * err0 and sum(err_ekf) / days < 0.35 * err0, (err0, err_ekf)
    # P: the update shrinks the variance the prediction adds.
    p = steps[-1]["next", "state", "estimate_cov"]
    assert float(torch.diagonal(p, dim1=-2, dim2=-1).mean()) < 0.1 * EKFConfig().p0


# ------------------------------------------------------------------ resets, state, checkpoints


@pytest.mark.parametrize("layout", LAYOUTS)
def test_reset_and_group_resets_reinitialise_the_estimate(layout):
    env = _env(layout=layout, observation="belief")
    check_env_specs(env, seed=0)
    _, steps = _rollout(env, 3)
    td = step_mdp(steps[-1])
    moved = td["state", "estimate"].clone()
    assert not torch.equal(moved, 1.05 * td["state", "heads"])
    # A group's reset mask resets the whole field, estimate included; the others keep theirs.
    z = env.zone_groups[0]
    mask = torch.zeros(B, env.group_size(z), 1, dtype=torch.bool)
    mask[1] = True
    td[z, "_reset"] = mask
    out = env.reset(td)
    est, cov = out["state", "estimate"], out["state", "estimate_cov"]
    torch.testing.assert_close(est[1], 1.05 * env.field.initial_heads(), rtol=0, atol=0)
    eye = torch.eye(21, dtype=torch.float64)
    torch.testing.assert_close(cov[1], EKFConfig().p0 * eye.expand(3, 21, 21), rtol=0, atol=0)
    torch.testing.assert_close(est[[0, 2]], moved[[0, 2]], rtol=0, atol=0)
    assert out["diagnostics", "sensor_theta"][1].abs().sum() == 0
    # A full reset re-initialises every field (and the diagnostics say so).
    out = env.reset()
    torch.testing.assert_close(
        out["state", "estimate"], 1.05 * out["state", "heads"], rtol=0, atol=0
    )
    rz = env.dynamics.root_zone(
        env.dynamics.theta(out["state", "estimate"]),
        torch.tensor(ROOT)[out["state", "weather_start"][:, 0]].double(),
    )
    torch.testing.assert_close(out["diagnostics", "theta_rz_estimate"], rz)


def test_a_stored_state_and_rng_state_resume_exactly():
    env = _env(5, observation="belief")
    check_env_specs(env, seed=0)
    g = torch.Generator().manual_seed(3)
    td = step_mdp(env.step(_act(env, env.reset(), g)))
    day1, rng, g_state = td.clone(), env.get_rng_state(), g.get_state()
    first = env.step(_act(env, td, g))["next"]
    env.step(_act(env, step_mdp(env.step(_act(env, env.reset(), g))), g))  # the env moves on
    env.set_rng_state(rng)
    g.set_state(g_state)
    again = env.step(_act(env, day1, g))["next"]
    for key in (
        ("state", "estimate"),
        ("state", "estimate_cov"),
        ("state", "heads"),
        ("zone_1", "observation"),
        ("diagnostics", "sensor_theta"),
    ):
        torch.testing.assert_close(again[key], first[key], rtol=0, atol=0)
    # reset(set_state=True) restores the estimate too
    start = env.reset(day1.clone(), set_state=True)
    for key in BELIEF_STATE_KEYS:
        torch.testing.assert_close(start["state", key], day1["state", key], rtol=0, atol=0)
    torch.testing.assert_close(
        start["zone_1", "observation"], day1["zone_1", "observation"], rtol=0, atol=0
    )
    with pytest.raises(KeyError, match="in part only"):
        env.step(_act(env, day1.exclude(("state", "estimate_cov")), g))
    bad = day1.clone()
    bad["state", "estimate"] = bad["state", "estimate"] * float("nan")
    with pytest.raises(ValueError, match="estimate"):
        env.reset(bad, set_state=True)
    with pytest.raises(ValueError, match="two generators"):
        env.set_rng_state(torch.Generator().get_state())


def test_belief_resumes_a_training_run_exactly(tmp_path):
    base = TINY_TRAIN | dict(
        env_kwargs={"observation": "belief"},
        out_dir=str(tmp_path),
        checkpoint_every=1,
        logger="csv",
    )
    full = train(TrainConfig(**base | dict(episodes=6, run_name="full")))
    train(TrainConfig(**base | dict(episodes=4, run_name="cut")))  # stops after update 2
    resumed = train(TrainConfig(**base | dict(episodes=6, run_name="cut")))
    a, b = full.history[2], resumed.history[2]
    assert [k for k in a if not k.startswith("time/") and a[k] != b[k]] == []


# ------------------------------------------------------------------ with the other options


@pytest.mark.parametrize("layout", LAYOUTS)
def test_root_zone_coordinator_and_forecast_see_the_estimate(layout):
    env = _env(layout=layout, observation="belief", coordinator_inputs="root_zone", forecast_days=2)
    check_env_specs(env, seed=0)
    tenv = TransformedEnv(env, make_observation_scaling(env))
    check_env_specs(tenv, seed=0)
    _, steps = _rollout(env, 2)
    nxt = steps[-1]["next"]
    zr = env.weather_at("rooting_depth_m")  # the successor day's rooting depth
    rz = env.dynamics.root_zone(env.dynamics.theta(nxt["state", "estimate"]), zr)
    torch.testing.assert_close(
        nxt["coordinator", "observation"][:, 0, :3], rz.float(), rtol=0, atol=1e-6
    )
    assert nxt["coordinator", "observation"].shape[-1] == 3 + 3 * 3
    zones = env.zone_values(nxt, "observation")
    assert zones.shape == (B, 3, 21 + 3 * 3)
    torch.testing.assert_close(
        zones[..., :21], env.dynamics.theta(nxt["state", "estimate"]).float(), rtol=0, atol=1e-6
    )


def test_config_refuses_bad_belief_settings():
    with pytest.raises(ValueError, match="observation"):
        IrrigationEnvConfig(observation="estimate")
    with pytest.raises(ValueError, match="belief_ekf"):
        IrrigationEnvConfig(belief_ekf=1.0)
    with pytest.raises(ValueError, match="belief_initial_head_factor"):
        IrrigationEnvConfig(belief_initial_head_factor=0.0)
    cfg = IrrigationEnvConfig(
        observation="belief", belief_ekf={"q": 1e-3}, belief_sensor={"noise_std": 0.002}
    )
    assert cfg.belief_ekf == EKFConfig(q=1e-3) and cfg.belief_sensor == SensorConfig(
        noise_std=0.002
    )


# ------------------------------------------------------------------ train and evaluate


@pytest.mark.parametrize("algo", ["scmarl", "dmarl"])
def test_belief_trains_and_evaluates_in_the_ekf_season(tmp_path, algo):
    cfg = TrainConfig(
        algo=algo, env_kwargs={"observation": "belief"}, out_dir=str(tmp_path), **TINY_TRAIN
    )
    run = train(cfg).run_dir
    assert json.loads((run / "config.json").read_text())["env_kwargs"] == {"observation": "belief"}
    out = tmp_path / "ev"
    args = ["evaluate", "--scheduler", algo, "--checkpoint", str(run), "--days", "2"]
    assert main([*args, "--out", str(out), "--no-progress"]) == 0
    assert algo in json.loads((out / "metrics.json").read_text())
