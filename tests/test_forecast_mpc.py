"""The receding-horizon forecast MPC (scmarl.schedulers.forecast_mpc; docs/oracle.md, "The
forecast MPC"): constraints, the oracle's search on a perfect forecast, a missing forecast,
the registry."""

from __future__ import annotations

from dataclasses import replace
from datetime import date

import numpy as np
import pytest
import torch

from scmarl.control.season_model import SeasonZoneModel
from scmarl.control.season_search import schedule_cost, search_season
from scmarl.evaluation.season import SeasonRunner, theta_offset_heads
from scmarl.field import Field
from scmarl.schedulers.context import SchedulerContext
from scmarl.schedulers.forecast_mpc import (
    IDLE_NAME,
    WARM_START_NAME,
    ForecastMPCScheduler,
    shifted_plan,
)
from scmarl.schedulers.registry import FORECAST, build_scheduler, scheduler_entry
from scmarl.settings.forecast_mpc import ForecastMPCConfig
from scmarl.settings.oracle import OracleConfig
from scmarl.settings.season import ActualFieldConfig, SeasonConfig
from scmarl.settings.weather import ForecastNoise
from scmarl.weather.series import WeatherSeries

#: A small per-day budget bounded by the move count, not the clock (deterministic results).
FAST = OracleConfig(
    greedy_grid=5,
    relaxed_scp_maxiter=3,
    start_scp_maxiter=3,
    move_scp_maxiter=2,
    final_scp_maxiter=3,
    event_quanta=(1.0,),
    max_moves=4,
    time_budget_s=600.0,
)
#: Planning horizon of the tests [days].
HORIZON = 6
#: θ offset of the dry start: every zone starts about 0.01 below ν_lo, so the first days
#: need water.
DRY_OFFSET = -0.04
#: No forecast noise at all.
PERFECT_FORECAST = ForecastNoise(0.0, 0.0, 0.0, 0.0, 0.0)


def _dry_heads() -> torch.Tensor:
    f = Field.lethbridge()
    return theta_offset_heads(f.initial_heads(), f.soil_parameters(), DRY_OFFSET)


def _scheduler(**kw) -> ForecastMPCScheduler:
    return ForecastMPCScheduler(ForecastMPCConfig(horizon=HORIZON, search=FAST, **kw))


def _dry_season() -> WeatherSeries:
    """A season without rain at ET0 6 mm/day: the same with or without the data folder."""
    n = 153
    return WeatherSeries.from_arrays(
        date(2022, 5, 1), np.full(n, 15.0), np.zeros(n), np.full(n, 6.0), station="dry"
    )


def test_decisions_respect_the_constraints_with_ekf_and_a_noisy_forecast():
    cfg = SeasonConfig(n_days=8, forecast_horizon=HORIZON, progress=False)  # EKF, noise on
    sched = _scheduler()
    runner = SeasonRunner(weather=_dry_season(), config=cfg)
    res = runner.run(sched, seed=3, initial_heads=_dry_heads())
    u_min, u_max = (b.numpy() for b in Field.lethbridge().irrigation_bounds_mm(torch.float64))
    presc = res.prescribed_mm  # what the scheduler asked for, before the runner's clipping
    assert res.decision.any(), "the dry start should need an irrigation"
    assert np.all(presc[~res.decision] == 0.0)
    on = presc[res.decision]
    assert np.all(on >= u_min - 1e-9) and np.all(on <= u_max + 1e-9)
    assert np.allclose(res.irrigation_mm, presc)  # nothing left for the runner to clip
    for e in sched.log:  # every day's whole plan is feasible too
        c, u = np.asarray(e["plan"], bool), np.asarray(e["plan_mm"])
        assert np.all(u[:, ~c] == 0.0)
        assert np.all((u[:, c] >= u_min[:, None] - 1e-9) & (u[:, c] <= u_max[:, None] + 1e-9))
    assert len(sched.log) == 8 and all(e["wall_s"] > 0 for e in sched.log)
    # yesterday's plan shifted by a day is one of the starts once it holds a later event
    later = [e for e in sched.log[1:] if not e["skipped"]]
    assert any(WARM_START_NAME in e["start_costs"] for e in later)


def test_perfect_information_day0_plan_is_the_oracles_search_on_the_window():
    """True state, no model noise, no forecast noise, the forecast covering the window: the
    day's model is the oracle's model of the window, so the plan is the oracle's search."""
    cfg = SeasonConfig(
        n_days=HORIZON,
        estimator="perfect",
        actual=ActualFieldConfig(noise_std=0.0),
        forecast_horizon=HORIZON,
        forecast_noise=PERFECT_FORECAST,
        progress=False,
    )
    runner = SeasonRunner(config=cfg)
    heads = _dry_heads()
    sched = _scheduler()
    day0 = SeasonRunner(config=replace(cfg, n_days=1))  # only day 0 is compared
    res = day0.run(sched, seed=0, initial_heads=heads)
    model = SeasonZoneModel.from_runner(runner, heads, steps_per_day=FAST.steps_per_day)
    found = search_season(model, FAST)
    plan = sched.log[0]
    assert not plan["skipped"] and found.decisions.any()
    assert plan["plan"] == found.decisions.astype(int).tolist()
    assert np.allclose(plan["plan_mm"], found.amounts_mt.numpy(), atol=1e-9)
    assert plan["cost"] == pytest.approx(found.cost, rel=1e-12)
    assert bool(res.decision[0]) == bool(found.decisions[0])
    assert np.allclose(res.prescribed_mm[0], found.amounts_mt[:, 0].numpy(), atol=1e-9)
    # and the plan is no worse on the model than irrigating nothing
    idle = schedule_cost(model, np.zeros(HORIZON, bool), np.zeros((HORIZON, 3)))
    assert found.cost <= idle


def test_provably_idle_days_skip_the_search_without_changing_the_decision():
    f = Field.lethbridge()
    heads = f.initial_heads()  # in the band: the first days need no water
    model = SeasonZoneModel(
        f, heads, [0.0] * 4, [3.0] * 4, [1.0] * 4, [0.5] * 4, [1.0] * 4, steps_per_day=12
    )
    found = search_season(model, FAST)
    assert not found.decisions.any()
    cfg = SeasonConfig(n_days=2, estimator="perfect", forecast_horizon=4, progress=False)
    sched = ForecastMPCScheduler(ForecastMPCConfig(horizon=4, search=FAST))
    res = SeasonRunner(config=cfg).run(sched, seed=0)
    assert sched.log[0]["skipped"] and sched.log[0]["start"] == IDLE_NAME
    assert not res.decision.any()


def test_a_missing_forecast_is_refused_with_what_to_set():
    runner = SeasonRunner(config=SeasonConfig(n_days=1, progress=False))
    with pytest.raises(ValueError, match=r"forecast_horizon=14"):
        runner.run(ForecastMPCScheduler(), seed=0)


def test_built_by_name_from_the_registry_and_run_in_the_season_loop():
    entry = scheduler_entry("forecast-mpc")
    assert entry.kind == FORECAST and entry.runs == () and entry.needs == ()
    assert entry.needs_forecast and "weather forecast" in entry.requirements()
    sched = build_scheduler("forecast-mpc")
    assert isinstance(sched, ForecastMPCScheduler) and sched.name == "forecast-mpc"
    assert sched.config.horizon == 14  # DEFAULT_HORIZON, from the context
    short = build_scheduler("forecast-mpc", SchedulerContext(horizon=3))
    assert short.config.horizon == 3
    cfg = SeasonConfig(n_days=2, forecast_horizon=3, progress=False)
    a, b = short.spawn(), short.spawn()
    results = SeasonRunner(config=cfg).run_batch([(a, 0), (b, 1)])
    assert [r.scheduler for r in results] == ["forecast-mpc"] * 2
    assert [len(s.log) for s in (a, b)] == [2, 2] and a.log is not b.log


def test_shifted_plan_and_settings():
    c, u = shifted_plan(np.array([True, True, False]), torch.tensor([[4.0, 5.0, 0.0]]), 4)
    assert c.tolist() == [True, False, False, False] and u.tolist() == [[5.0, 0.0, 0.0, 0.0]]
    with pytest.raises(ValueError, match="OracleConfig"):
        ForecastMPCConfig(search=None)
    with pytest.raises(ValueError, match="warm_start must be a bool"):
        ForecastMPCConfig(warm_start=1)
