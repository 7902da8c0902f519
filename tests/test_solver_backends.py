"""The compiled CPU integrator against the torch code, and the adaptive time stepping's contract.

Contract (docs/physics.md, "Adaptive time stepping"): against 48 fixed steps per day, the
adaptive solver's root-zone moisture stays within 5e-4 over a 113-day season on the three
Lethbridge soils and on stress days (storms that pond, 60 dry days at high ET0); the water
balance closes to 1e-8 mm per column-day for every step size; gradients flow.
"""

from __future__ import annotations

import math

import pytest
import torch

from scmarl.crop.kc import crop_coefficient
from scmarl.estimation.sensor import root_zone_moisture
from scmarl.field import Field
from scmarl.physics.hydraulics import SoilParameters
from scmarl.physics.solver import DailyForcing, RichardsSolver, SolverConfig, numba_available
from scmarl.physics.uptake import StressParameters
from scmarl.weather.generator import WeatherGenerator

F64 = torch.float64
BALANCE_TOL_MM = 1e-8
#: Largest |Δθ_RZ| of adaptive against fixed 48-step stepping the contract allows.
ADAPTIVE_THETA_RZ_TOL = 5e-4
U_MIN_MM, U_MAX_MM = 3.888, 31.84

needs_numba = pytest.mark.skipif(not numba_available(), reason="numba is not installed")


def _field_batch(n_rep: int = 1):
    f = Field.lethbridge()
    soil = SoilParameters(*[t.repeat(n_rep) for t in f.soil_parameters()])
    stress = StressParameters(*[t.repeat(n_rep) for t in f.stress_parameters()])
    return f, soil, stress


def _stress_days() -> list[DailyForcing]:
    """A mix that exercises every branch: irrigation, a storm that ponds (runoff), bare-soil
    evaporation down to h_crit, hot dry days, rain on a wet profile."""
    return [
        DailyForcing(0.0, 25.0, 6.0, 1.1),
        DailyForcing(420.0, 0.0, 2.0, 0.9),
        DailyForcing(0.0, 0.0, 9.0, 1.2),
        DailyForcing(0.0, 0.0, 12.0, 1.25, 0.5, 0.1),
        DailyForcing(0.0, 0.0, 12.0, 1.25, 0.5, 0.1),
        DailyForcing(15.0, 10.0, 4.0, 1.0, 0.4, 0.6),
    ]


def _run_days(config: SolverConfig, heads, soil, stress, days, **kw):
    solver = RichardsSolver(Field.lethbridge().grid, config)
    outs = []
    for d in days:
        out = solver.step(heads, soil, stress, d, **kw)
        heads = out.heads
        outs.append(out)
    return outs


@needs_numba
@pytest.mark.parametrize("stepping", ["fixed", "adaptive"])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_numba_matches_torch(stepping, dtype):
    """Same heads, balance, step counts and Newton solves on every branch of the scheme."""
    f, soil, stress = _field_batch(2)
    soil = SoilParameters(*[t.to(dtype) for t in soil])
    stress = StressParameters(*[t.to(dtype) for t in stress])
    heads = torch.cat([f.initial_heads(dtype), torch.full((3, 21), -30.0, dtype=dtype)])
    days = [DailyForcing(*[torch.as_tensor(v, dtype=dtype) for v in d]) for d in _stress_days()]
    res = {}
    for backend in ("torch", "numba"):
        cfg = SolverConfig(
            time_stepping=stepping, backend=backend, h_crit=-40.0, hydraulics="closed_form"
        )
        res[backend] = _run_days(cfg, heads, soil, stress, days)
    # float32: the compiled integrator computes in float64 (with the float32 Newton
    # tolerance), the torch code in float32.
    atol, rtol = (1e-9, 0.0) if dtype == F64 else (2e-4, 2e-4)
    assert any(float(o.balance.runoff.max()) > 1.0 for o in res["torch"]), "no ponding"
    assert any(float(o.heads[:, 0].min()) <= -40.0 + 1e-6 for o in res["torch"]), "no h_crit"
    for a, b in zip(res["torch"], res["numba"], strict=True):
        assert b.heads.dtype == dtype
        torch.testing.assert_close(b.heads, a.heads, rtol=rtol, atol=atol)
        for x, y in zip(a.balance, b.balance, strict=True):
            torch.testing.assert_close(y, x, rtol=rtol, atol=atol * 1e3)
        if dtype == F64:
            assert torch.equal(a.substeps, b.substeps)
            assert torch.equal(a.newton_solves, b.newton_solves)
            assert float(b.balance.balance_error.abs().max()) <= BALANCE_TOL_MM


@needs_numba
@pytest.mark.parametrize("input_hours", [6.0, 5.25])
def test_numba_matches_torch_with_input_window_and_dirichlet(input_hours):
    """Rain/irrigation over part of the day (window end on and off the step grid) and fixed
    heads at the top or bottom."""
    f, soil, stress = _field_batch(1)
    heads = f.initial_heads()
    day = DailyForcing(20.0, 12.0, 5.0, 1.0, 0.5, 0.7)
    top = torch.tensor([math.nan, -0.5, math.nan], dtype=F64)
    bottom = torch.tensor([-2.0, math.nan, math.nan], dtype=F64)
    for stepping in ("fixed", "adaptive"):
        outs = []
        for backend in ("torch", "numba"):
            cfg = SolverConfig(
                time_stepping=stepping,
                backend=backend,
                input_hours=input_hours,
                hydraulics="closed_form",
            )
            outs.append(
                _run_days(cfg, heads, soil, stress, [day] * 3, top_head=top, bottom_head=bottom)
            )
        for a, b in zip(*outs, strict=True):
            torch.testing.assert_close(b.heads, a.heads, rtol=0, atol=1e-9)
            torch.testing.assert_close(b.balance.drainage, a.balance.drainage, rtol=0, atol=1e-7)
            assert torch.equal(a.substeps, b.substeps)


def _season_forcing(n_days: int = 113):
    """A generated Lethbridge season (15 May on): rain, ET0 and Kc from temperature."""
    gen = WeatherGenerator().sample(1, torch.Generator().manual_seed(7))
    kc = crop_coefficient(gen.tavg_c[0])
    start = 14  # the generator's seasons start on 1 May
    sl = slice(start, start + n_days)
    return gen.precip_mm[0, sl], gen.et0_mm[0, sl], kc[sl]


def _simulate(config, rain, et0, kc, irrigation=None, trigger: bool = False):
    """θ_RZ [days, 3] of the Lethbridge zones; with ``trigger`` the triggered rule irrigates
    (the schedule it chose is returned for replay on another configuration)."""
    f, soil, stress = _field_batch(1)
    solver = RichardsSolver(f.grid, config)
    lo, hi = f.band()
    h = f.initial_heads()
    thetas, schedule, worst_balance = [], [], 0.0
    for d in range(len(rain)):
        if trigger:
            th = root_zone_moisture(h, soil, f.grid, 0.5)
            u = ((hi - th) * 500.0).clamp(U_MIN_MM, U_MAX_MM) * (th < lo).any()
        else:
            u = irrigation[d] if irrigation is not None else torch.zeros(3, dtype=F64)
        out = solver.step(h, soil, stress, DailyForcing(rain[d], u, et0[d], kc[d]))
        h = out.heads
        thetas.append(root_zone_moisture(h, soil, f.grid, 0.5))
        schedule.append(u)
        worst_balance = max(worst_balance, float(out.balance.balance_error.abs().max()))
    return torch.stack(thetas), torch.stack(schedule), worst_balance


def _contract(rain, et0, kc, trigger=True) -> tuple[float, float]:
    """(max |Δθ_RZ| adaptive vs fixed 48 steps, worst adaptive balance error [mm])."""
    ref, schedule, _ = _simulate(SolverConfig(time_stepping="fixed"), rain, et0, kc, None, trigger)
    ada, _, bal = _simulate(SolverConfig(), rain, et0, kc, schedule if trigger else None)
    return float((ada - ref).abs().max()), bal


def test_adaptive_matches_fixed_over_a_generated_season():
    rain, et0, kc = _season_forcing()
    err, bal = _contract(rain, et0, kc)
    assert err <= ADAPTIVE_THETA_RZ_TOL, err
    assert bal <= BALANCE_TOL_MM


def test_adaptive_matches_fixed_over_the_2022_season():
    from scmarl.crop.kc import series_kc
    from scmarl.weather.seasons import find_weather_dir, load_season

    if find_weather_dir(required=False) is None:
        pytest.skip("no weather data folder")
    s = load_season("lethbridge_cda", 2022)
    kc = series_kc(s)
    sl = slice(14, 14 + 113)  # 15 May – 4 Sep
    rain = torch.tensor(list(s.precip_mm), dtype=F64)[sl]
    et0 = torch.tensor(list(s.et0_mm), dtype=F64)[sl]
    err, bal = _contract(rain, et0, kc[sl])
    assert err <= ADAPTIVE_THETA_RZ_TOL, err
    assert bal <= BALANCE_TOL_MM


def test_adaptive_matches_fixed_on_stress_days():
    """Storms that pond, then 60 dry days at high ET0 with no irrigation."""
    n_storm, n_dry = 30, 60
    rain = torch.zeros(n_storm + n_dry, dtype=F64)
    rain[[2, 9, 20]] = torch.tensor([350.0, 450.0, 600.0], dtype=F64)
    et0 = torch.cat([torch.full((n_storm,), 3.0), torch.full((n_dry,), 9.0)]).to(F64)
    kc = torch.full_like(et0, 1.15)
    f, soil, stress = _field_batch(1)
    runoff = (
        RichardsSolver(f.grid)
        .step(f.initial_heads(), soil, stress, DailyForcing(350.0, 0.0, 3.0, 1.15))
        .balance.runoff
    )
    assert bool((runoff > 0).all()), "the storm must pond"
    err, bal = _contract(rain, et0, kc, trigger=False)
    assert err <= ADAPTIVE_THETA_RZ_TOL, err
    assert bal <= BALANCE_TOL_MM


def test_adaptive_balance_closes_at_every_step_size():
    """Longest steps of one nominal step up to a whole day; every day closes its balance."""
    f, soil, stress = _field_batch(1)
    for dt_max in (1.0 / 48, 1.0 / 6, 1.0):
        cfg = SolverConfig(dt_max=dt_max, error_tol=1e-2)
        outs = _run_days(cfg, f.initial_heads(), soil, stress, _stress_days())
        for o in outs:
            assert float(o.balance.balance_error.abs().max()) <= BALANCE_TOL_MM
        if dt_max == 1.0:
            assert int(min(o.substeps.min() for o in outs)) < 10, "steps did not grow"


def test_adaptive_takes_fewer_steps_on_smooth_days():
    f, soil, stress = _field_batch(1)
    dry = [DailyForcing(0.0, 0.0, 6.0, 1.1)] * 4
    outs = _run_days(SolverConfig(), f.initial_heads(), soil, stress, dry)
    assert int(outs[-1].substeps.max()) <= 16, outs[-1].substeps


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_adaptive_gradients(backend):
    """Autograd through an adaptive day equals finite differences (the step sequence is
    the same for the perturbed inputs), and both backends give the same Jacobian."""
    if backend == "numba" and not numba_available():
        pytest.skip("numba is not installed")
    f, soil, stress = _field_batch(1)
    solver = RichardsSolver(f.grid, SolverConfig(backend=backend))
    day = DailyForcing(0.0, 8.0, 5.0, 1.0)
    h0 = f.initial_heads()[:1]
    s1 = SoilParameters(*[t[:1] for t in soil])
    st1 = StressParameters(*[t[:1] for t in stress])

    def fn(h, irr):
        return solver.step(h, s1, st1, day._replace(irrigation_mm=irr)).heads

    irr = torch.tensor([8.0], dtype=F64, requires_grad=True)
    assert torch.autograd.gradcheck(fn, (h0.clone().requires_grad_(), irr), eps=1e-7, atol=1e-5)


@needs_numba
def test_numba_and_torch_jacobians_agree():
    f, soil, stress = _field_batch(1)
    day = DailyForcing(0.0, 20.0, 6.0, 1.1)
    jac = []
    for backend in ("torch", "numba"):
        solver = RichardsSolver(f.grid, SolverConfig(backend=backend, hydraulics="closed_form"))
        jac.append(
            torch.autograd.functional.jacobian(
                lambda h, s=solver: s.step(h, soil, stress, day).heads, f.initial_heads()
            )
        )
    torch.testing.assert_close(jac[1], jac[0], rtol=1e-8, atol=1e-10)


def test_bench_solver_cli_json(capsys):
    """`scmarl bench solver --json` keeps its layout (rows under solver_benchmark)."""
    import json

    from scmarl.cli import main

    argv = ["bench", "solver", "--batch", "2", "--dtype", "float64", "--days", "1"]
    argv += ["--baseline-columns", "1", "--time-stepping", "adaptive", "fixed", "--json"]
    argv += ["--hydraulics", "closed_form", "tabulated"]
    assert main(argv) == 0
    rows = json.loads(capsys.readouterr().out)["solver_benchmark"]
    assert [(r["time_stepping"], r["hydraulics"]) for r in rows] == [
        ("adaptive", "closed_form"),
        ("adaptive", "tabulated"),
        ("fixed", "closed_form"),
        ("fixed", "tabulated"),
    ]
    for r in rows:
        assert {"batch", "dtype", "device", "zone_days_per_s", "ratio", "backend"} <= set(r)
        assert r["batch"] == 2 and r["zone_days_per_s"] > 0 and r["ratio"] > 0


@pytest.mark.parametrize("stepping", ["fixed", "adaptive"])
def test_roots_may_dry_the_surface_below_h_crit_without_negative_evaporation(stepping):
    """A soil whose wilting point lies below h_crit (−150 m vs −100 m): the roots keep drying
    the surface node past h_crit while evaporation stays within [0, Ep] (the supply-alone
    boundary), never pulling water in; both backends agree."""
    f = Field.lethbridge()
    soil = SoilParameters.from_values(0.05, 0.45, 8.0, 2.5, 1.0)
    s = soil.nodal()
    from scmarl.physics.hydraulics import water_content

    corners = water_content(
        torch.tensor([-150.0, -4.0, -0.6, -0.1], dtype=F64), s.theta_r, s.theta_s, s.alpha, s.n
    )
    stress = StressParameters(*corners.unbind(-1))
    heads = torch.full((1, 21), -60.0, dtype=F64)
    day = DailyForcing(0.0, 0.0, 8.0, 1.1, 0.5, 0.95)  # little evaporation, strong uptake
    ep_mm = 8.0 * 1.1 * 0.05
    out = {}
    for backend in ("torch", "numba") if numba_available() else ("torch",):
        solver = RichardsSolver(
            f.grid, SolverConfig(time_stepping=stepping, backend=backend, hydraulics="closed_form")
        )
        h, days = heads, []
        for _ in range(12):
            o = solver.step(h, soil, stress, day)
            h = o.heads
            days.append(o)
        out[backend] = days
    days = out["torch"]
    assert float(days[-1].heads[0, 0]) < -100.0, "the surface should dry below h_crit"
    for o in days:
        e = float(o.balance.evaporation[0])
        assert -1e-9 <= e <= ep_mm + 1e-9, e
        assert float(o.balance.balance_error.abs().max()) <= BALANCE_TOL_MM
    if "numba" in out:
        # Heads of −150 m in very dry soil are ill-conditioned (K and C tiny): round-off of the
        # two implementations' hydraulic forms shows at ~1e-9 relative.
        for a, b in zip(out["torch"], out["numba"], strict=True):
            torch.testing.assert_close(b.heads, a.heads, rtol=1e-8, atol=1e-9)


def _per_day_reference(solver, heads, soil, stress, days, start):
    """step_days by hand: one step per day on the columns running that day."""
    out = torch.full((len(days), *heads.shape), math.nan, dtype=F64)
    h = heads.clone()
    for d, forcing in enumerate(days):
        run = (start <= d).nonzero().squeeze(1)
        if run.numel():
            day = DailyForcing(*[torch.as_tensor(v, dtype=F64).expand(len(start))[run]
                                 for v in forcing])  # fmt: skip
            h[run] = solver.step(h[run], soil.index(run), stress.index(run), day).heads
            out[d, run] = h[run]
    return out


@pytest.mark.parametrize("backend", [pytest.param("numba", marks=needs_numba), "torch"])
@pytest.mark.parametrize("stepping", ["fixed", "adaptive"])
def test_step_days_is_one_step_per_day_from_each_columns_start(backend, stepping):
    """Columns with their own first days and daily amounts (a storm that ponds, dry hot days):
    the multi-day call equals a step per day bit for bit, on either backend."""
    f, soil, stress = _field_batch(2)  # 6 columns, the three soils twice
    heads = torch.cat([f.initial_heads(), torch.full((3, 21), -30.0, dtype=F64)])
    start = torch.tensor([0, 2, 5, 1, 6, 3])  # 6: the column runs no day
    irr = torch.zeros(6, 6, dtype=F64)  # [D, C]
    irr[1, 0], irr[3, 1], irr[5, 2], irr[4, 3] = 25.0, 18.0, 31.0, 4.0
    days = [d._replace(irrigation_mm=irr[k]) for k, d in enumerate(_stress_days())]
    # The same days as [D, C] (or [D, 1]) fields.
    stacked = DailyForcing(
        *[torch.stack([torch.as_tensor(d[i], dtype=F64).expand(6) for d in days])
          for i in range(len(DailyForcing._fields))]
    )  # fmt: skip
    solver = RichardsSolver(
        f.grid, SolverConfig(time_stepping=stepping, backend=backend, h_crit=-40.0)
    )
    got = solver.step_days(heads, soil, stress, stacked, start)
    want = _per_day_reference(solver, heads, soil, stress, days, start)
    assert got.shape == (6, 6, 21)
    assert torch.equal(got.isnan(), want.isnan())
    assert torch.equal(got.nan_to_num(), want.nan_to_num())
    assert bool(got[:, 4].isnan().all()) and not bool(got[start[5] :, 5].isnan().any())


def test_step_days_refuses_bad_starts_and_forcing():
    f, soil, stress = _field_batch()
    solver = RichardsSolver(f.grid, SolverConfig(steps_per_day=4))
    h = f.initial_heads()
    rain = torch.zeros(4, 1, dtype=F64)
    good = DailyForcing(rain, 0.0, 5.0, 1.0)
    with pytest.raises(ValueError, match=r"start must lie in \[0, D\] = \[0, 4\]"):
        solver.step_days(h, soil, stress, good, torch.tensor([0, 5, 1]))
    with pytest.raises(ValueError, match="start must be an integer tensor"):
        solver.step_days(h, soil, stress, good, torch.tensor([0.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="do not broadcast to"):
        solver.step_days(h, soil, stress, DailyForcing(torch.zeros(4, 2), 0.0, 5.0, 1.0))
    with pytest.raises(ValueError, match="must be >= 0"):
        solver.step_days(h, soil, stress, DailyForcing(rain - 1.0, 0.0, 5.0, 1.0))
