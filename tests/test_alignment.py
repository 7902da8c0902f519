"""Alignment of the local agents with the coordinator (paper §6.2, Table 3)."""

from __future__ import annotations

import math
from datetime import date

import pytest
import torch

from scmarl.evaluation.alignment import (
    DEFAULT_TOLERANCES,
    AlignmentConfig,
    alignment_counts,
    evaluate_alignment,
    format_alignment,
    resolve_tolerance,
    sample_states,
)
from scmarl.field import Field
from scmarl.schedulers import RLScheduler, SchedulerInput

#: Random states of the trained-agent tests (small: the counting is under test, not the agents).
N_TEST = 300
U_MAX_MM = 31.84


@pytest.fixture(scope="module")
def run(tiny_runs):
    """A tiny trained SCMARL run (shared with the scheduler tests, see conftest)."""
    return tiny_runs["scmarl"]


def _zone_amounts(sched: RLScheduler, c: int, amount_mm: float) -> None:
    """Make every prescription ``amount_mm`` and the decision ``c`` on every state."""
    loc = math.atanh(2 * amount_mm / U_MAX_MM - 1)  # a = u_max (tanh(loc) + 1) / 2
    nets = [sched.agents.actors[z] for z in sched.zone_groups]
    with torch.no_grad():
        lin = [m for m in sched.policy.module[0].modules() if isinstance(m, torch.nn.Linear)][-1]
        lin.weight.zero_()
        lin.bias.copy_(torch.tensor([10.0, -10.0] if c == 0 else [-10.0, 10.0]))
        for net in nets:
            z = [m for m in net.modules() if isinstance(m, torch.nn.Linear)][-1]
            z.weight.zero_()
            z.bias[0] = loc


def test_tolerance_is_strict_on_irrigation_days_and_inclusive_otherwise():
    tol = 3.888
    c = torch.tensor([1, 1, 0, 0, 1, 0])
    a = torch.tensor(
        [[tol, 9.0], [4.0, 9.0], [tol, 0.0], [tol + 1e-9, 0.0], [31.0, 31.0], [0.0, 0.0]],
        dtype=torch.float64,
    )
    r = alignment_counts(c, a, tol, "u_min")
    # row 0: a == tol on c = 1 disagrees; row 2: a == tol on c = 0 agrees; row 3 disagrees.
    assert (r.successes, r.failures, r.n) == (4, 2, 6)
    assert (r.n_irrigate, r.successes_irrigate, r.n_skip, r.successes_skip) == (3, 2, 3, 2)
    assert r.zone_disagreements == (2, 0) and math.isclose(r.fraction, 4 / 6)
    per_zone = alignment_counts(c, a, torch.tensor([1.0, 10.0], dtype=torch.float64))
    # zone 1 (tol 1): 3.888 on the c = 0 rows 2, 3; zone 2 (tol 10): 9.0 on the c = 1 rows 0, 1.
    assert per_zone.zone_disagreements == (2, 2)
    with pytest.raises(ValueError, match="must be"):
        alignment_counts(c, a[:3], tol)


def test_tolerances_resolve_to_u_min_or_a_number():
    f = Field.lethbridge()
    assert DEFAULT_TOLERANCES[0] == "u_min"
    assert resolve_tolerance("u_min", f).tolist() == f.irrigation_bounds_mm()[0].tolist()
    assert resolve_tolerance(2.0, f).tolist() == [2.0, 2.0, 2.0]
    with pytest.raises(ValueError, match="u_min"):
        resolve_tolerance("zero", f)
    with pytest.raises(ValueError, match="tolerance"):
        AlignmentConfig(tolerances=(-1.0,))


def test_random_states_are_seeded_and_physical():
    a = sample_states(config=AlignmentConfig(n_states=400, seed=3))
    b = sample_states(config=AlignmentConfig(n_states=400, seed=3))
    c = sample_states(config=AlignmentConfig(n_states=400, seed=4))
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    assert not torch.equal(a.theta, c.theta)
    s = Field.lethbridge().soil_parameters().nodal()
    assert bool(((a.theta > s.theta_r) & (a.theta < s.theta_s)).all())
    assert bool((a.theta[:, :2] < 0.20).any() and (a.theta[:, :2] > 0.28).any())  # dry and wet
    assert bool(((a.et0_mm >= 1.04) & (a.et0_mm <= 9.0)).all())
    assert bool(((a.kc >= 0.2) & (a.kc <= 1.25)).all())
    wet = a.rain_mm > 0
    assert 0.05 < float(wet.double().mean()) < 0.5 and bool((a.rain_mm[wet] >= 1.0).all())


def test_trained_agents_counts_are_consistent(run):
    sched = RLScheduler.from_run(run)
    cfg = AlignmentConfig(n_states=N_TEST, seed=7)
    r = evaluate_alignment(sched, cfg)
    again = evaluate_alignment(run, cfg)  # a run folder works too; same seed, same result
    assert r.counts == again.counts and torch.equal(r.raw_amounts_mm, again.raw_amounts_mm)
    assert [c.label for c in r.counts] == ["u_min", "1 mm/day"]
    for count in r.counts:
        assert count.successes + count.failures == N_TEST
        assert count.n_irrigate == int(r.decision.sum())
        assert count == alignment_counts(
            r.decision, r.raw_amounts_mm, count.tolerance_mm, count.label
        )
    # The batched evaluation is the scheduler's day-by-day decision on the same state.
    f = Field.lethbridge()
    k = 5
    th = r.states.theta[k]
    s = SchedulerInput(
        0,
        date(2022, 6, 1),
        r.states.heads[k],
        th.mean(-1),
        th,
        float(r.states.rain_mm[k]),
        float(r.states.et0_mm[k]),
        float(r.states.kc[k]),
        0.5,
        f,
    )
    d = sched.decide(s)
    assert d.irrigate == bool(r.decision[k])
    torch.testing.assert_close(sched.last_raw_amounts_mm, r.raw_amounts_mm[k], rtol=1e-6, atol=1e-5)
    text = format_alignment(r)
    assert f"/{N_TEST} =" in text and "paper (Table 3): 1967/2000" in text


def test_tolerance_applied_to_agent_outputs(run):
    cfg = AlignmentConfig(n_states=50, seed=0, tolerances=("u_min", 1.0))
    # Every zone prescribes 2.5 mm: above 1 mm, below u_min (3.888 mm).
    on = RLScheduler.from_run(run)
    _zone_amounts(on, c=1, amount_mm=2.5)
    r = evaluate_alignment(on, cfg)
    full = torch.full((50, 3), 2.5, dtype=torch.float64)
    torch.testing.assert_close(r.raw_amounts_mm, full, rtol=0, atol=1e-4)
    assert [(c.successes, c.n_irrigate) for c in r.counts] == [(0, 50), (50, 50)]
    off = RLScheduler.from_run(run)
    _zone_amounts(off, c=0, amount_mm=2.5)
    r = evaluate_alignment(off, cfg)
    assert [(c.successes, c.n_skip) for c in r.counts] == [(50, 50), (0, 50)]
