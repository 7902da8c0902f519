"""Forecast-aware observations (``IrrigationEnvConfig.forecast_days``; issue 25, item 1).

At K = 0 the observations are the paper's; with K > 0 every agent sees the forecast ET0, Kc
and rain of days t+1 … t+K: the true weather without noise, padded by persistence past the
weather window, noisy with the evaluation's ``ForecastNoise`` (std growing with lead) in
training, and the season's own forecast in an evaluated season.
"""

from __future__ import annotations

import dataclasses
import json
from datetime import date

import pytest
import torch
from helpers import FAST_SOLVER, LAYOUTS, make_env
from tiny import TINY_TRAIN
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from scmarl.cli import main
from scmarl.envs import FixedWeatherSource, IrrigationEnv, IrrigationEnvConfig
from scmarl.envs.observations import WEATHER_FEATURES, forecast_features
from scmarl.envs.transforms import make_observation_scaling
from scmarl.evaluation import SeasonRunner
from scmarl.physics.solver import SolverConfig
from scmarl.schedulers import RLScheduler
from scmarl.settings.season import SeasonConfig
from scmarl.settings.weather import ForecastNoise
from scmarl.training import TrainConfig, train
from scmarl.training import make_env as make_train_env
from scmarl.weather.forecast import Forecast, forecast_weather

K = 3
N = 21
W0 = len(WEATHER_FEATURES)


def _source(days: int) -> FixedWeatherSource:
    """A window of ``days`` columns whose every day differs (observed = true)."""
    t = torch.arange(days, dtype=torch.float64)
    return FixedWeatherSource.from_arrays(rain_mm=2.0 * t, et0_mm=3.0 + 0.25 * t, kc=0.5 + 0.03 * t)


def _env(days: int, columns: int, layout: str = "groups", b: int = 2, **cfg) -> IrrigationEnv:
    config = IrrigationEnvConfig(episode_days=days, solver=FAST_SOLVER, **cfg)
    return IrrigationEnv(
        batch_size=b, config=config, weather=_source(columns), seed=0, zone_layout=layout
    )


def _true(env: IrrigationEnv, cols: torch.Tensor) -> torch.Tensor:
    """The window's true (ET0, Kc, rain) of columns ``cols`` ``[B, K]`` → ``[B, K, 3]``."""
    w = env._weather
    return torch.stack([w[k].gather(1, cols) for k in WEATHER_FEATURES], -1)


def _forecast_part(obs: torch.Tensor) -> torch.Tensor:
    """The forecast block of observations ``[..., F]`` as ``[..., K, 3]``."""
    return obs[..., -W0 * K :].reshape(*obs.shape[:-1], K, W0)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_k0_is_the_papers_observation(layout):
    base = make_env(layout=layout, seed=3)
    check_env_specs(base, seed=0)
    explicit = make_env(layout=layout, seed=3, forecast_days=0, coordinator_inputs="profile")
    check_env_specs(explicit, seed=0)
    torch.manual_seed(0)
    a = base.rollout(3)
    torch.manual_seed(0)
    b = explicit.rollout(3)
    assert (a == b).all()
    # The paper's layout, rebuilt from the state: θ of every zone, then the day's observed weather.
    quiet = make_env(layout=layout, seed=3, output_noise_std=0.0)
    td = quiet.reset()
    theta = quiet.dynamics.theta(td["state", "heads"])
    wx = torch.stack([quiet.weather_at("obs_" + k) for k in WEATHER_FEATURES], -1)
    want = torch.cat([theta.flatten(1), wx], -1).float()
    assert torch.equal(td["coordinator", "observation"][:, 0], want)
    zones = quiet.zone_values(td, "observation")
    assert zones.shape == (2, 3, N + W0)
    assert torch.equal(zones, torch.cat([theta, wx.unsqueeze(1).expand(-1, 3, -1)], -1).float())


@pytest.mark.parametrize("layout", LAYOUTS)
def test_noise_free_forecast_is_the_next_k_days(layout):
    days = 4
    env = _env(days, days + 1 + K, layout, forecast_days=K, forecast_noise=None, random_start=False)
    check_env_specs(env, seed=0)
    paper = _env(days, days + 1 + K, layout, random_start=False)
    check_env_specs(paper, seed=0)
    torch.manual_seed(1)
    td = env.rollout(days)
    torch.manual_seed(1)
    ref = paper.rollout(days)
    assert td["coordinator", "observation"].shape[-1] == 3 * N + W0 * (K + 1)
    # Without forecast noise the env draws nothing more: the rest is the paper's observation.
    for g in env.layout.groups:
        obs = td[g, "observation"]
        assert torch.equal(obs[..., : -W0 * K], ref[g, "observation"])
    for t in range(days):
        day = td["state", "day"][:, t]  # [B, 1]
        cols = env._start.unsqueeze(-1) + day + torch.arange(1, K + 1)
        want = _true(env, cols).float()  # [B, K, 3]
        assert torch.equal(_forecast_part(td["coordinator", "observation"][:, t, 0]), want)
        zones = env.zone_values(td[:, t], "observation")
        assert torch.equal(_forecast_part(zones), want.unsqueeze(1).expand(-1, 3, -1, -1))


def test_forecast_is_padded_by_persistence_at_the_window_end():
    days = 3  # a window of days + 1 columns: the last forecasts run past it
    env = _env(days, days + 1, forecast_days=K, forecast_noise=None)
    check_env_specs(env, seed=0)
    td = env.rollout(days)
    nxt = td["next", "coordinator", "observation"][:, -1, 0]  # day 3 = the window's last
    last = _true(env, torch.full((2, 1), days)).float()  # [B, 1, 3]
    assert torch.equal(_forecast_part(nxt), last.expand(-1, K, -1))
    for t in range(days):  # day t: columns t+1 … t+K, those past the last one repeat it
        cols = (torch.arange(1, K + 1) + t).clamp(max=days).expand(2, K)
        want = _true(env, cols).float()
        assert torch.equal(_forecast_part(td["coordinator", "observation"][:, t, 0]), want)
    # With noise the padded days repeat the (noisy) forecast of the window's last day.
    noisy = _env(days, days + 1, forecast_days=K)
    td = noisy.reset()
    td["coordinator", "action"] = torch.zeros(2, 1, dtype=torch.int64)
    noisy.step(noisy.set_zone_actions(td, torch.zeros(2, 3)))
    fc = noisy.forecast()  # day 1: leads 1, 2 (columns 2, 3) in the window, lead 3 padded
    for k in WEATHER_FEATURES:
        assert torch.equal(fc[k][:, 2], fc[k][:, 1])


def test_forecast_features_pads_a_short_forecast():
    f = Forecast(
        torch.tensor([[0.0, 1.0, 2.0], [5.0, 6.0, 7.0]]),
        torch.tensor([[4.0, 4.5, 5.0], [3.0, 3.5, 3.6]]),
        torch.tensor([[1.0, 1.25, 1.5], [0.5, 0.75, 0.875]]),
        None,
        torch.arange(3),
    )
    out = forecast_features(f, 4)
    assert out["rain_mm"].tolist() == [[1.0, 2.0, 2.0, 2.0], [6.0, 7.0, 7.0, 7.0]]
    out = forecast_features(f, 3, available=torch.tensor([0, 1]))
    assert out["kc"].tolist() == [[1.0, 1.0, 1.0], [0.75, 0.75, 0.75]]
    assert forecast_features(f, 0)["et0_mm"].shape == (2, 0)
    with pytest.raises(ValueError, match="Kc"):
        forecast_features(f._replace(kc=None), 2)


def test_training_forecast_is_the_evaluations_noise_model():
    env = _env(3, 3 + 1 + K, forecast_days=K)
    env.reset()
    state = env.get_rng_state()
    fc = env.forecast()
    g = torch.Generator()
    g.set_state(state)
    cols = env._start.unsqueeze(-1) + torch.arange(K + 1)
    w = {k: env._weather[k].gather(1, cols) for k in ("rain_mm", "et0_mm", "kc")}
    ref = forecast_weather(
        w["rain_mm"], w["et0_mm"], 0, K + 1, kc=w["kc"], noise=ForecastNoise(), generator=g
    )
    assert torch.equal(fc["rain_mm"], ref.rain_mm[:, 1:])
    assert torch.equal(fc["et0_mm"], ref.et0_mm[:, 1:])
    assert torch.equal(fc["kc"], ref.kc[:, 1:])
    assert not torch.equal(env.forecast()["rain_mm"], fc["rain_mm"])  # a new issue each call


def test_forecast_error_std_grows_with_lead():
    k, b = 5, 4000
    noise = ForecastNoise(et0_std_per_lead_mm=0.05, kc_std_per_lead=0.01)
    days = 2
    n = days + 1 + k
    src = FixedWeatherSource.from_arrays([10.0] * n, [5.0] * n, [0.8] * n)  # rainy every day
    cfg = IrrigationEnvConfig(
        episode_days=days, solver=FAST_SOLVER, forecast_days=k, forecast_noise=noise
    )
    env = IrrigationEnv(batch_size=b, config=cfg, weather=src, seed=11)
    check_env_specs(IrrigationEnv(batch_size=2, config=cfg, weather=src, seed=0), seed=0)
    obs = env.reset()["coordinator", "observation"][:, 0, -W0 * k :].double()
    fc = obs.reshape(b, k, W0)
    truth = torch.tensor([5.0, 0.8, 10.0], dtype=torch.float64)
    err = fc - truth
    leads = torch.arange(1, k + 1, dtype=torch.float64)
    sigma = torch.tensor(
        [noise.et0_std_per_lead_mm, noise.kc_std_per_lead, noise.rain_std_per_lead_mm],
        dtype=torch.float64,
    )
    want = (leads + 1).unsqueeze(-1) * sigma  # [K, 3]: std (j + 1)·σ at lead j
    std = err.std(0)
    torch.testing.assert_close(std, want, rtol=0.06, atol=0.0)
    assert bool((std[1:] > std[:-1]).all())  # grows with lead for every feature
    torch.testing.assert_close(
        err.mean(0), torch.zeros(k, W0, dtype=torch.float64), atol=0.03, rtol=0
    )


@pytest.mark.parametrize("layout", LAYOUTS)
def test_scaling_and_augmentation_extend_to_the_forecast(layout):
    env = _env(2, 2 + 1 + K, layout, forecast_days=K, forecast_noise=None)
    tenv = TransformedEnv(env, make_observation_scaling(env))
    check_env_specs(tenv, seed=0)
    td = tenv.reset()
    raw = env.reset()
    for g in env.layout.groups:
        scaled, x = td[g, "observation"], raw[g, "observation"]
        assert scaled.shape == x.shape
        # Each forecast day is scaled like today's weather (ET0, Kc and rain bounds).
        day = torch.tensor([12.0, 1.3, 100.0])
        want = _forecast_part(x) / day * 4 - 2
        torch.testing.assert_close(_forecast_part(scaled), want, rtol=1e-5, atol=1e-5)
    from scmarl.algorithms import get_algorithm

    agents = get_algorithm("scmarl").make_agents(tenv)
    out = agents.policy(td)
    z = env.zone_groups[0]
    assert out[z, "observation_aug"].shape[-1] == N + W0 * (K + 1) + 1


# ------------------------------------------------------------------ train and evaluate


@pytest.fixture(scope="module")
def k3_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("forecast_runs")
    cfg = TrainConfig(env_kwargs={"forecast_days": K}, out_dir=str(out), **TINY_TRAIN)
    return train(cfg).run_dir


class _Recorder:
    """A scheduler that records the forecast it is given and never irrigates."""

    def __init__(self, forecast_horizon: int | None = None):
        self.forecast_horizon = forecast_horizon
        self.forecasts: list = []

    def decide(self, state):
        from scmarl.schedulers.base import Decision, zero_amounts

        self.forecasts.append(state.forecast)
        return Decision(False, zero_amounts(state))


def _season(horizon: int | None) -> SeasonRunner:
    cfg = SeasonConfig(
        n_days=1, progress=False, forecast_horizon=horizon, solver=SolverConfig(steps_per_day=8)
    )
    return SeasonRunner(config=cfg)


@pytest.mark.parametrize("horizon", [None, 14])
def test_trained_agents_see_the_seasons_forecast(k3_run, horizon):
    sched = RLScheduler.from_run(k3_run)
    assert sched.forecast_days == K and sched.forecast_horizon == K + 1
    assert sched.observation_layout.coordinator_size == 3 * N + W0 * (K + 1)
    _season(horizon).run(sched, seed=5)
    # The forecast a planner gets in the same season (same seed): forecast_horizon K + 1
    # without a configured horizon, else the configured one.
    rec = _Recorder(None if horizon else K + 1)
    _season(horizon).run(rec, seed=5)
    fc = rec.forecasts[0]
    assert fc.rain_mm.shape[-1] == (horizon or K + 1)
    want = torch.stack(
        [getattr(fc, k)[1 : K + 1] for k in WEATHER_FEATURES], -1
    ).float()  # leads 1 … K
    for g in (sched.coordinator_group, *sched.zone_groups):
        obs = sched.last_observation[g, "observation"][0, 0]
        assert torch.equal(_forecast_part(obs), want)


def test_trained_agents_observe_like_their_env(k3_run):
    sched = RLScheduler.from_run(k3_run)
    cfg = sched.trained.config
    env = make_train_env(
        dataclasses.replace(cfg, env_kwargs=cfg.env_kwargs | {"forecast_noise": None}), 1
    )
    td = env.reset()
    base = env.base_env
    from scmarl.schedulers.base import SchedulerInput

    col = int(base._start[0] + base._day[0])
    window = {k: base._weather[k][0, col:] for k in ("rain_mm", "et0_mm", "kc")}
    lead = torch.arange(window["rain_mm"].shape[0])
    f = base.field
    theta = base._theta_obs[0].clone()
    state = SchedulerInput(
        0,
        date(2022, 5, 15),
        f.initial_heads(),
        theta.mean(-1),
        theta,
        float(base.weather_at("obs_rain_mm")[0]),
        float(base.weather_at("obs_et0_mm")[0]),
        float(base.weather_at("obs_kc")[0]),
        0.5,
        f,
        forecast=Forecast(window["rain_mm"], window["et0_mm"], window["kc"], None, lead),
    )
    sched.decide(state)
    assert sched.last_observation["coordinator", "observation"].shape[-1] == 3 * N + W0 * (K + 1)
    for g in (sched.coordinator_group, *sched.zone_groups):
        assert torch.equal(
            sched.scale(sched.last_observation)[g, "observation"], td[g, "observation"]
        )
    with pytest.raises(ValueError, match="forecast"):
        sched.decide(dataclasses.replace(state, forecast=None))


def test_cli_evaluate_issues_the_forecast_for_the_run(k3_run, tmp_path):
    out = tmp_path / "ev"
    args = ["evaluate", "--scheduler", "scmarl", "--checkpoint", str(k3_run), "--days", "2"]
    assert main([*args, "--out", str(out), "--no-progress"]) == 0
    assert "scmarl" in json.loads((out / "metrics.json").read_text())
