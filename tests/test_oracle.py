"""The perfect-information oracle (scmarl.evaluation.oracle; docs/oracle.md) on a short season."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scmarl.control.models import PhysicsZoneModel
from scmarl.control.mpc import fd_jacobian
from scmarl.evaluation.metrics import season_metrics
from scmarl.evaluation.oracle import (
    GAP_KEYS,
    OracleConfig,
    ScheduleTable,
    SeasonZoneModel,
    evaluate_oracle,
    oracle_gaps,
    schedule_cost,
    simulate_scheduler,
    solve_oracle,
)
from scmarl.evaluation.season import SeasonConfig, SeasonRunner
from scmarl.schedulers import NeverIrrigate, TriggeredScheduler

#: A short season of the evaluation weather (2022 from 15 May, or the generated season).
N_DAYS = 24
#: A small local-search budget, to keep the tests fast.
FAST = OracleConfig(max_moves=8, time_budget_s=20.0)


@pytest.fixture(scope="module")
def season():
    cfg = SeasonConfig(n_days=N_DAYS, progress=False)
    runner = SeasonRunner(config=cfg)
    model = SeasonZoneModel.from_runner(runner)
    oracle = solve_oracle(config=cfg, oracle_config=FAST)
    return cfg, runner, model, oracle


def test_causal_model_matches_the_physics_zone_model(season):
    _, runner, model, _ = season
    sl = slice(runner.i0, runner.i0 + 8)
    doy = torch.as_tensor(runner.weather.day_of_year[sl])
    cs = runner.config.crop_schedule
    f = runner.field
    ref = PhysicsZoneModel(
        f,
        f.initial_heads(),
        runner.rain_all[sl],
        runner.et0_all[sl],
        runner.kc_all[sl],
        cs.rooting_depth(doy),
        cs.canopy(doy),
    )
    short = SeasonZoneModel(
        f,
        f.initial_heads(),
        runner.rain_all[sl],
        runner.et0_all[sl],
        runner.kc_all[sl],
        cs.rooting_depth(doy),
        cs.canopy(doy),
    )
    u = torch.zeros(3, 8, dtype=torch.float64)
    u[:, 2], u[1, 5] = 20.0, 8.0
    free = torch.ones(3, 8, dtype=torch.bool)
    th, g = fd_jacobian(short, u, free)
    th_ref, g_ref = fd_jacobian(ref, u, free)
    assert torch.allclose(th, th_ref, atol=1e-12, rtol=0)
    assert torch.allclose(g, g_ref, atol=1e-9, rtol=0)
    u2 = u.clone()
    u2[0, 6] = 4.0  # a late change reuses the cached trajectory up to day 6
    assert torch.allclose(short.predict(u2), ref.predict(u2), atol=1e-12, rtol=0)


def test_oracle_beats_the_rules_on_the_model(season):
    _, _, model, oracle = season
    assert np.isfinite(oracle.cost)
    costs = {}
    for name, sched in {
        "triggered": TriggeredScheduler(),
        "triggered_u_min": TriggeredScheduler(surplus="u_min"),
        "never": NeverIrrigate(),
    }.items():
        c, u, _ = simulate_scheduler(model, sched)
        costs[name] = schedule_cost(model, c, u, event_cost=oracle.event_cost)
    assert all(oracle.cost <= v + 1e-9 for v in costs.values()), (oracle.cost, costs)
    # the reported cost is the schedule's cost on the model
    again = schedule_cost(model, oracle.decisions, oracle.amounts_mm, event_cost=oracle.event_cost)
    assert again == pytest.approx(oracle.cost, rel=1e-12)


def test_relaxed_cost_bounds_the_oracle(season):
    oracle = season[3]
    assert oracle.relaxed_cost <= oracle.cost
    assert 0.0 <= oracle.optimality_gap <= 1.0
    assert 0.0 <= oracle.tracking_gap <= 1.0
    assert oracle.relaxed_amounts_mm.shape == (N_DAYS, 3)
    assert oracle.moves_tried <= FAST.max_moves
    assert oracle.moves_accepted <= oracle.moves_tried
    assert set(oracle.timings_s) >= {"relaxation", "starts", "local_search", "polish", "total"}


def test_schedule_respects_the_bounds(season):
    _, runner, _, oracle = season
    u_min, u_max = (t.numpy() for t in runner.field.irrigation_bounds_mm())
    c, u = oracle.decisions, oracle.amounts_mm
    assert c.shape == (N_DAYS,) and u.shape == (N_DAYS, 3)
    assert oracle.n_events == int(c.sum())
    on = c[:, None]
    assert np.all(u >= on * u_min - 1e-9)
    assert np.all(u <= on * u_max + 1e-9)
    assert np.all(u[~c] == 0.0)


def test_replay_applies_exactly_the_schedule(season):
    cfg, _, _, oracle = season
    results = evaluate_oracle(oracle, config=cfg, seeds=(0, 1))
    assert len(results) == 2
    for r in results:
        np.testing.assert_array_equal(r.irrigation_mm, oracle.amounts_mm)
        np.testing.assert_array_equal(r.decision, oracle.decisions)
    m_oracle = season_metrics(results[0])
    trig = SeasonRunner(config=cfg).run(TriggeredScheduler(), seed=0)
    gaps = oracle_gaps(m_oracle, season_metrics(trig))
    assert set(gaps) == set(GAP_KEYS)
    want = season_metrics(trig)["irrigation_mean_depth_mm"] - m_oracle["irrigation_mean_depth_mm"]
    assert gaps["gap_irrigation_mm"] == pytest.approx(want)


def test_schedule_table_replays_in_a_batch():
    table = ScheduleTable([[0.0, 0.0, 0.0], [5.0, 6.0, 7.0], [0.0, 0.0, 0.0]])
    cfg = SeasonConfig(n_days=3, estimator="perfect", progress=False)
    out = SeasonRunner(config=cfg).run_many([table], seeds=(0, 1))
    for r in out["oracle"]:
        np.testing.assert_array_equal(r.irrigation_mm, table.amounts_mm)
        assert r.decision.tolist() == [False, True, False]


def test_bad_inputs_raise_value_errors():
    from scmarl.field import Field

    f = Field.lethbridge()
    good = dict(et0_mm=[5.0] * 3, kc=[1.0] * 3, root_depth=[0.5] * 3, canopy=[1.0] * 3)
    with pytest.raises(ValueError, match="rain_mm"):
        SeasonZoneModel(f, f.initial_heads(), [[0.0] * 3] * 2, **good)
    with pytest.raises(ValueError, match="et0_mm"):
        SeasonZoneModel(f, f.initial_heads(), [0.0] * 3, **{**good, "et0_mm": [5.0] * 4})
    with pytest.raises(ValueError, match="heads"):
        SeasonZoneModel(f, torch.zeros(2, 3), [0.0] * 3, **good)
    with pytest.raises(ValueError, match="time_budget_s"):
        OracleConfig(time_budget_s=-1.0)
    with pytest.raises(ValueError, match="max_moves"):
        OracleConfig(max_moves=-5)
    with pytest.raises(ValueError, match="WeatherSeries"):
        solve_oracle(weather=np.zeros((10, 3)))
    with pytest.raises(ValueError, match="amounts_mm"):
        ScheduleTable(np.zeros(5))
    with pytest.raises(ValueError, match="decisions"):
        ScheduleTable(np.zeros((5, 3)), decisions=[True] * 4)
    model = SeasonZoneModel(f, f.initial_heads(), [0.0] * 3, **good)
    # The model's solver skips its own input checks: predict refuses bad amounts itself.
    for bad in (-1.0, float("nan")):
        u = torch.zeros(3, 3, dtype=torch.float64)
        u[1, 2] = bad
        with pytest.raises(ValueError, match="u_mm must be finite and >= 0"):
            model.predict(u)
    with pytest.raises(ValueError, match="decisions must be"):
        schedule_cost(model, [1, 0], np.zeros((3, 3)))
