"""Tabulated hydraulic functions (``SolverConfig(hydraulics="tabulated")``, docs/physics.md).

* The tables reproduce the closed forms: |ΔSe| ≤ 3e-10 and |ΔK|/K ≤ 1.5e-7 over the validated
  soil range (the corners of α and n, and every USDA texture), read through the integrator's
  own node evaluation.
* They are C¹: value and slope agree on both sides of every interval end.
* In the solver: the adaptive stepping's contract (≤ 5e-4 in θ_RZ against 48 fixed steps of
  the closed forms) on every texture and on a season; the balance closes to 1e-8 mm; the
  result lies within 1e-7 of the closed forms; a batch of mixed soils gives each column its own
  soil's table; ``step_days`` equals one step per day; the autograd path and the torch backend
  keep the closed forms.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from scmarl.field import Field
from scmarl.physics.accuracy import (
    ADAPTIVE_THETA_RZ_TOL,
    adaptive_vs_fixed,
    hot_pulse_days,
    run_days,
    storm_days,
)
from scmarl.physics.hydraulics import K_SATURATION_BAND, SoilParameters
from scmarl.physics.root_zone import root_zone_moisture
from scmarl.physics.soils import (
    SOLVER_ALPHA_MAX,
    SOLVER_ALPHA_MIN,
    SOLVER_N_MAX,
    SOLVER_N_MIN,
    TEXTURE_FIELD_CAPACITY_HEAD,
    TEXTURE_WILTING_HEAD,
    USDA_TEXTURES,
    texture_band,
)
from scmarl.physics.solver import DailyForcing, RichardsSolver, numba_available
from scmarl.physics.uptake import DEFAULT_ANAEROBIC_HEAD, StressParameters
from scmarl.settings.solver import SolverConfig

pytestmark = pytest.mark.skipif(not numba_available(), reason="numba is not installed")

F64 = torch.float64
TABULATED = SolverConfig(hydraulics="tabulated")
CLOSED = SolverConfig(hydraulics="closed_form")
#: The bounds the docs state for the tables against the closed forms.
SE_TOL, K_REL_TOL = 3e-10, 1.5e-7
DERIVATIVE_TOL = 2e-7
HEAD_MIN = -1.0e4  # the solver's iterate bound (kernels.HEAD_ITERATE_BOUNDS): the table's end


def _node_pairs(alpha, n, ks, l, heads):
    """(closed, tabulated) Se, K, dθ/dh, dK/dh at ``heads`` from the integrator's evaluation."""
    from scmarl.physics import column_integrator as ci
    from scmarl.physics.hydraulic_tables import HydraulicTables

    soil = np.array([[0.05, 0.40, alpha, n, ks, l, 1e-5]])
    tables, info, _ = HydraulicTables().for_columns(soil)
    band = ci.band_values(soil[:, 4], soil[:, 3], soil[:, 5], K_SATURATION_BAND)
    pc = np.empty(ci._PC_SIZE)
    ci.column_constants(soil[0], np.array([0.1, 0.15, 0.3, 0.35]), band[0], K_SATURATION_BAND, pc)
    pct = pc.copy()
    pct[ci._PC_TAB_BASE], pct[ci._PC_TAB_N] = info[0]
    closed = np.array([ci._node_values(h, pc, tables[0], 0.0, True)[:4] for h in heads])
    tab = np.array([ci._node_values(h, pct, tables[0], 0.0, True)[:4] for h in heads])
    return closed, tab


SOILS = {
    **{name: (s.alpha, s.n, s.ks, s.l) for name, s in USDA_TEXTURES.items()},
    **{
        f"alpha={a},n={n}": (a, n, 1.0, 0.5)
        for a in (SOLVER_ALPHA_MIN, SOLVER_ALPHA_MAX)
        for n in (SOLVER_N_MIN, SOLVER_N_MAX)
    },
}


@pytest.mark.parametrize("name", sorted(SOILS))
def test_tables_reproduce_the_closed_forms(name):
    alpha, n, ks, l = SOILS[name]
    rng = np.random.default_rng(0)
    # From the band edge x_b to the iterate bound, log-uniform; plus the band and saturation.
    h = -np.exp(rng.uniform(math.log(K_SATURATION_BAND / alpha), math.log(-HEAD_MIN), 4000))
    h = np.concatenate([h, [0.0, 0.5, -0.3 * K_SATURATION_BAND / alpha, HEAD_MIN]])
    closed, tab = _node_pairs(alpha, n, ks, l, h)
    assert np.abs(tab[:, 0] - closed[:, 0]).max() <= SE_TOL
    assert (np.abs(tab[:, 1] - closed[:, 1]) / closed[:, 1]).max() <= K_REL_TOL
    # The slopes (the Newton Jacobian's) to within DERIVATIVE_TOL of their largest value.
    for col in (2, 3):
        err = np.abs(tab[:, col] - closed[:, col]).max() / np.abs(closed[:, col]).max()
        assert err <= DERIVATIVE_TOL, (col, err)
    # The band and saturated nodes use the closed forms themselves.
    np.testing.assert_array_equal(tab[-4:-1], closed[-4:-1])


@pytest.mark.parametrize("name", ["sand", "clay", f"alpha={SOLVER_ALPHA_MAX},n={SOLVER_N_MAX}"])
def test_tables_are_c1_at_every_interval_end(name):
    """Either side of an interval end: values and slopes agree to round-off (the Hermite
    cubics share the end's value and derivative)."""
    from scmarl.physics import column_integrator as ci

    alpha, n, ks, l = SOILS[name]
    tab, base = ci.build_table(alpha, n, ks, l, K_SATURATION_BAND, alpha * -HEAD_MIN)
    ends = np.arange(base + 1, base + tab.shape[0], 97, dtype=np.int64) << (52 - ci.TABLE_BITS)
    x = ends.view(np.float64)
    below = np.nextafter(x, 0.0)
    (_, at), (_, left) = (_node_pairs(alpha, n, ks, l, -v / alpha) for v in (x, below))
    for col in range(4):
        jump = np.abs(at[:, col] - left[:, col]) / np.abs(at[:, col])
        assert jump.max() <= 1e-9, (col, jump.max())


def _texture_columns():
    soils = list(USDA_TEXTURES.values())
    fields = ("theta_r", "theta_s", "alpha", "n", "ks")
    soil = SoilParameters.from_values(*[[getattr(s, f) for s in soils] for f in fields])
    rows = []
    for s in soils:
        theta_wp, nu_lo, nu_hi = texture_band(s, TEXTURE_FIELD_CAPACITY_HEAD, TEXTURE_WILTING_HEAD)
        rows.append((theta_wp, nu_lo, nu_hi, s.theta(DEFAULT_ANAEROBIC_HEAD)))
    return soil, StressParameters(*torch.tensor(rows, dtype=F64).unbind(-1))


@pytest.mark.parametrize(
    "days", [storm_days(25, 15), hot_pulse_days(30, 12, seed=1)], ids=["storms", "hot"]
)
def test_tabulated_meets_the_adaptive_contract_on_every_texture(days):
    soil, stress = _texture_columns()
    h0 = torch.full((12, Field.lethbridge().grid.n_nodes), -1.0, dtype=F64)
    r = adaptive_vs_fixed(soil, stress, h0, days, adaptive=TABULATED)
    assert float(r.max_abs_dtheta_rz.max()) <= ADAPTIVE_THETA_RZ_TOL
    assert float(r.balance_error_mm.max()) <= 1e-8
    # And it is the closed-form adaptive solution up to the tables' error.
    grid = Field.lethbridge().grid
    closed, *_ = run_days(RichardsSolver(grid, CLOSED), h0, soil, stress, days)
    tab, *_ = run_days(RichardsSolver(grid, TABULATED), h0, soil, stress, days)
    assert float((tab - closed).abs().max()) <= 1e-7


def test_a_mixed_batch_gives_each_column_its_own_table():
    """Three soils in one batch, in a shuffled order, against each soil alone: bit for bit."""
    f = Field.lethbridge()
    soil, stress = f.soil_parameters(), f.stress_parameters()
    order = torch.tensor([2, 0, 1, 1, 2, 0])
    h = f.initial_heads()[order]
    day = DailyForcing(0.0, 20.0, 6.0, 1.1)
    solver = RichardsSolver(f.grid, TABULATED)
    batch = solver.step(h, soil.index(order), stress.index(order), day)
    for i, z in enumerate(order.tolist()):
        one = solver.step(
            h[i : i + 1], soil.index(torch.tensor([z])), stress.index(torch.tensor([z])), day
        )
        assert torch.equal(batch.heads[i], one.heads[0])


def test_step_days_equals_one_tabulated_step_per_day():
    f = Field.lethbridge()
    soil, stress = f.soil_parameters(), f.stress_parameters()
    solver = RichardsSolver(f.grid, TABULATED)
    d_n = 5
    rain = torch.tensor([0.0, 40.0, 0.0, 0.0, 5.0], dtype=F64)
    irr = torch.tensor([[15.0, 0.0, 0.0, 25.0, 0.0]] * 3, dtype=F64).T
    forcing = DailyForcing(
        rain[:, None].expand(d_n, 3), irr, torch.full((d_n, 3), 6.0, dtype=F64), 1.1
    )
    start = torch.tensor([0, 1, 3])
    out = solver.step_days(f.initial_heads(), soil, stress, forcing, start)
    for c in range(3):
        h = f.initial_heads()[c : c + 1]
        for d in range(int(start[c]), d_n):
            day = DailyForcing(
                *[torch.as_tensor(t, dtype=F64).expand(d_n, 3)[d, c : c + 1] for t in forcing]
            )
            h = solver.step(
                h, soil.index(torch.tensor([c])), stress.index(torch.tensor([c])), day
            ).heads
            assert torch.equal(out[d, c], h[0])


def test_tabulated_season_stays_on_the_closed_forms():
    """A triggered 60-day season: θ_RZ within 1e-8 of the closed forms every day."""
    f = Field.lethbridge()
    soil, stress = f.soil_parameters(), f.stress_parameters()
    days = [DailyForcing(float(5.0 * (d % 9 == 0)), 0.0, 4.0 + (d % 5), 1.1) for d in range(60)]
    band = f.band()
    ref, schedule, _, _ = run_days(
        RichardsSolver(f.grid, CLOSED), f.initial_heads(), soil, stress, days, band=band
    )
    tab, _, _, bal = run_days(
        RichardsSolver(f.grid, TABULATED),
        f.initial_heads(),
        soil,
        stress,
        days,
        irrigation=schedule,
    )
    assert float(schedule.sum()) > 0, "the rule must irrigate"
    assert float((tab - ref).abs().max()) <= 1e-8
    assert float(bal.max()) <= 1e-8


def test_autograd_and_jacobians_with_tabulated():
    """Gradients replay the closed forms: with tabulated hydraulics they equal the closed-form
    gradients exactly; the compiled tangent Jacobian is that of the tabulated step."""
    f = Field.lethbridge()
    soil, stress = f.soil_parameters(), f.stress_parameters()
    day = DailyForcing(0.0, 12.0, 6.0, 1.1)
    grads = []
    for cfg in (CLOSED, TABULATED):
        h = f.initial_heads().clone().requires_grad_(True)
        out = RichardsSolver(f.grid, cfg).step(h, soil, stress, day)
        root_zone_moisture(out.heads, soil, f.grid, 0.5).sum().backward()
        grads.append(h.grad)
    assert torch.equal(grads[0], grads[1])
    jac = [
        RichardsSolver(f.grid, cfg)
        .step(f.initial_heads(), soil, stress, day, jacobian=True)
        .jacobian
        for cfg in (CLOSED, TABULATED)
    ]
    torch.testing.assert_close(jac[1], jac[0], rtol=1e-5, atol=1e-9)


def test_tables_are_the_compiled_integrators_default_and_only_its():
    assert SolverConfig().hydraulics == "tabulated"
    assert SolverConfig(backend="torch").hydraulics == "closed_form"
    assert SolverConfig(compile=True).hydraulics == "closed_form"
    with pytest.raises(ValueError, match="compiled CPU integrator"):
        SolverConfig(hydraulics="tabulated", backend="torch")
    with pytest.raises(ValueError, match="hydraulics must be one of"):
        SolverConfig(hydraulics="table")


def test_cache_drops_the_least_recently_used_soil():
    from scmarl.physics import column_integrator as ci
    from scmarl.physics.hydraulic_tables import HydraulicTables

    cache = HydraulicTables(max_soils=2)
    rows = np.array([[0.05, 0.4, a, 1.5, 0.3, 0.5, 1e-5] for a in (1.0, 2.0, 3.0)])
    tables, info, table_of = cache.for_columns(rows[[2, 0, 2, 1]])
    assert len(cache._tables) == 2  # three soils seen, two kept
    for c, a in enumerate((3.0, 1.0, 3.0, 2.0)):
        tab, base = ci.build_table(a, 1.5, 0.3, 0.5, K_SATURATION_BAND, a * -HEAD_MIN)
        t = table_of[c]
        assert info[t].tolist() == [base, tab.shape[0]]
        np.testing.assert_array_equal(tables[t, : tab.shape[0]], tab)
    with pytest.raises(ValueError, match="max_soils"):
        HydraulicTables(max_soils=0)


def test_training_runs_choose_their_hydraulics():
    """TrainConfig.solver_hydraulics reaches the training env's solver; compile_solver runs the
    torch code (closed forms); a run saved before the option resumes on either."""
    import dataclasses

    from scmarl.training import TrainConfig
    from scmarl.training.config import resume_differences
    from scmarl.training.trainer import make_env

    def solver_of(cfg):
        return make_env(cfg, batch_size=1).base_env.config.solver

    small = dict(episodes=2, num_envs=1, episode_days=2, logger="none", progress=False)
    assert solver_of(TrainConfig(**small)).hydraulics == "tabulated"
    assert solver_of(TrainConfig(**small, solver_hydraulics="closed_form")).hydraulics == (
        "closed_form"
    )
    with pytest.raises(ValueError, match="solver_hydraulics must be one of"):
        TrainConfig(**small, solver_hydraulics="tables")
    saved = dataclasses.asdict(TrainConfig(**small))
    del saved["solver_hydraulics"]  # a checkpoint written before the option
    for h in ("tabulated", "closed_form"):
        assert resume_differences(saved, TrainConfig(**small, solver_hydraulics=h)) == []


@pytest.mark.parametrize("hydraulics", ["closed_form", "tabulated"])
def test_threads_over_columns_give_the_same_days_bit_for_bit(hydraulics):
    """SolverConfig(threads=2) spreads the columns of a step over two threads: heads, balance,
    substeps, solves and the EKF's tangent Jacobians equal one thread's, bit for bit, on mixed
    soils, ponding storms and dry days; gradients (the recorded steps' replay) too."""
    f = Field.lethbridge()
    idx = torch.arange(48) % 3
    soil, stress = f.soil_parameters().index(idx), f.stress_parameters().index(idx)
    h0 = f.initial_heads()[idx] * torch.linspace(0.5, 3.0, 48, dtype=F64)[:, None]
    days = [DailyForcing(0.0, 20.0, 6.0, 1.1), DailyForcing(420.0, 0.0, 2.0, 0.9)]
    days += [DailyForcing(0.0, 0.0, 9.0, 1.2)]
    runs = []
    for threads in (1, 2):
        solver = RichardsSolver(f.grid, SolverConfig(hydraulics=hydraulics, threads=threads))
        h, outs = h0, []
        for day in days:
            out = solver.step(h, soil, stress, day, jacobian=True)
            h = out.heads
            outs.append(out)
        hg = h0.clone().requires_grad_(True)
        grad = torch.autograd.grad(solver.step(hg, soil, stress, days[0]).heads.sum(), hg)[0]
        runs.append((outs, grad))
    (a, ga), (b, gb) = runs
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x.heads, y.heads) and torch.equal(x.jacobian, y.jacobian)
        assert torch.equal(x.substeps, y.substeps) and torch.equal(x.newton_solves, y.newton_solves)
        assert all(torch.equal(p, q) for p, q in zip(x.balance, y.balance, strict=True))
    assert torch.equal(ga, gb)
    assert float(a[1].balance.runoff.max()) > 0, "the storm must pond"


def test_threads_must_be_a_positive_integer():
    for bad in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match="threads must be an integer >= 1"):
            SolverConfig(threads=bad)
