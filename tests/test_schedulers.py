"""Schedulers (docs/evaluation.md): the triggered rule, the test schedules, and the runner's
enforcement of u = 0 on c = 0 days for every scheduler."""

from __future__ import annotations

from datetime import date

import numpy as np
import pytest
import torch

from scmarl.evaluation import SeasonRunner
from scmarl.field import Field
from scmarl.schedulers import (
    AlwaysMax,
    Decision,
    FixedSchedule,
    NeverIrrigate,
    Scheduler,
    SchedulerInput,
    TriggeredScheduler,
)
from scmarl.settings.season import SeasonConfig

#: Closed-loop window of the triggered-rule test (the season's high-demand months).
TRIGGER_TEST_START = (7, 1)
TRIGGER_TEST_DAYS = 31


def _state(field: Field, theta_rz, root_depth: float = 0.5, day: int = 0) -> SchedulerInput:
    th = torch.as_tensor(theta_rz, dtype=torch.float64)
    return SchedulerInput(
        day,
        date(2022, 6, 1),
        field.initial_heads(),
        th,
        th[:, None].expand(-1, 21),
        0.0,
        5.0,
        1.0,
        root_depth,
        field,
    )


def test_protocol_is_satisfied():
    for s in (TriggeredScheduler(), NeverIrrigate(), AlwaysMax(), FixedSchedule()):
        assert isinstance(s, Scheduler)


def test_triggered_no_zone_below_band_means_no_irrigation(field):
    d = TriggeredScheduler().decide(_state(field, [0.21, 0.27, 0.23]))  # ν_lo exactly is inside
    assert d.irrigate is False and bool((d.u_mm == 0).all())


def test_triggered_refills_to_upper_edge_with_clipping(field):
    # MZ1 below ν_lo → field irrigates. Deficits (ν_hi − θ)·z_r: MZ1 (0.28 − 0.19)·0.5 m = 45 mm
    # → u_max 31.84; MZ2 (0.28 − 0.275)·500 = 2.5 mm → u_min 3.888; MZ3 above ν_hi → 0.
    d = TriggeredScheduler().decide(_state(field, [0.19, 0.275, 0.305]))
    assert d.irrigate is True
    assert d.u_mm.tolist() == pytest.approx([31.84, 3.888, 0.0])
    d = TriggeredScheduler(surplus="u_min").decide(_state(field, [0.19, 0.275, 0.305]))
    assert d.u_mm.tolist() == pytest.approx([31.84, 3.888, 3.888])
    # root depth scales the refill depth: (0.28 − 0.19)·0.3 m = 27 mm
    d = TriggeredScheduler().decide(_state(field, [0.19, 0.25, 0.25], root_depth=0.3))
    assert d.u_mm.tolist() == pytest.approx([27.0, 9.0, 15.0])
    with pytest.raises(ValueError, match="surplus"):
        TriggeredScheduler(surplus="bogus")


def test_simple_schedules(field):
    s = _state(field, [0.25, 0.25, 0.25], day=3)
    assert NeverIrrigate().decide(s).irrigate is False
    d = AlwaysMax().decide(s)
    assert d.irrigate and d.u_mm.tolist() == pytest.approx([31.84] * 3)
    assert FixedSchedule(days=(3,), amount_mm=(1.0, 2.0, 3.0)).decide(s).u_mm.tolist() == [1, 2, 3]
    assert FixedSchedule(days=(4,)).decide(s).irrigate is False


class _Rogue:
    """Breaks the rules on purpose: amounts on c = 0 days, negative and too large amounts."""

    name = "rogue"

    def decide(self, state: SchedulerInput) -> Decision:
        if state.day % 2 == 0:
            return Decision(False, torch.full((3,), 12.0, dtype=torch.float64))
        return Decision(True, torch.tensor([-5.0, 10.0, 500.0], dtype=torch.float64))


def test_runner_enforces_zero_on_no_irrigation_days_and_bounds(field):
    cfg = SeasonConfig(n_days=4, estimator="perfect", progress=False)
    r = SeasonRunner(field, config=cfg).run(_Rogue(), seed=0)
    assert r.decision.tolist() == [False, True, False, True]
    assert np.all(r.irrigation_mm[~r.decision] == 0.0)
    assert r.irrigation_mm[1].tolist() == [0.0, 10.0, 31.84]
    assert r.prescribed_mm[0].tolist() == [12.0] * 3  # what it asked for is still recorded
    # no irrigation reached the soil on the c = 0 day: infiltration is the rain alone
    np.testing.assert_allclose(r.balance["infiltration"][0], r.rain_mm[0], atol=1e-9)


class _Bad:
    def __init__(self, u):
        self.u = u

    def decide(self, state):
        return Decision(True, self.u)


@pytest.mark.parametrize(
    "u, match",
    [(torch.tensor([1.0, float("nan"), 1.0]), "finite"), (torch.ones(2), "one amount per zone")],
)
def test_runner_rejects_malformed_decisions(field, u, match):
    cfg = SeasonConfig(n_days=1, estimator="perfect", progress=False)
    with pytest.raises(ValueError, match=match):
        SeasonRunner(field, config=cfg).run(_Bad(u))


def test_triggered_closed_loop_keeps_zones_out_of_deficit(field):
    """Perfect state knowledge: a zone found below ν_lo in the morning is refilled that day, so it
    is never below its band two days in a row; c = 0 days carry exactly zero water."""
    cfg = SeasonConfig(
        start=TRIGGER_TEST_START, n_days=TRIGGER_TEST_DAYS, estimator="perfect", progress=False
    )
    r = SeasonRunner(field, config=cfg).run(TriggeredScheduler(), seed=1)
    lo, hi = (t.numpy() for t in field.band())
    below = r.theta_rz_true < lo
    assert r.decision.sum() >= 3
    assert not np.any(below[1:] & below[:-1]), np.argwhere(below[1:] & below[:-1])
    assert np.all(r.irrigation_mm[~r.decision] == 0.0)
    on = r.irrigation_mm[r.decision]
    assert np.all((on == 0.0) | ((on >= 3.888 - 1e-12) & (on <= 31.84 + 1e-12)))
    # the rule fires exactly on the mornings when some zone is below its band
    seen_below = (r.theta_rz_seen < lo).any(1)
    np.testing.assert_array_equal(r.decision, seen_below)
