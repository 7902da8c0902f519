"""The solver on other soils: the 12 USDA textures and the validated bounds (docs/physics.md,
"Soils").

* The texture set is Carsel & Parrish's, converted to 1/m and m/day.
* Every texture meets the adaptive stepping's contract (max |Δθ_RZ| ≤ 5e-4 against 48 fixed
  steps per day) on short stress scenarios, with the package's bands and with the agronomic
  ones (θ(−3.3 m), θ(−150 m)), where the uptake-feedback limit is what makes the fine textures
  meet it; both steppings agree with the independent LSODA reference.
* The solver integrates a storm-and-drought season at every bound of
  :mod:`scmarl.physics.soils`, put into every texture; the values beyond them that used to end
  in a traceback are refused by :class:`~scmarl.field.Zone`, with one line naming the zone,
  the value and the bound, before any run folder exists.

The full-length table is ``benchmarks/solver_textures.py`` (benchmarks/README.md).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

import scmarl.physics.solver as solver_module
from scmarl.cli import EXIT_USAGE, main
from scmarl.crop.kc import crop_coefficient
from scmarl.field import CSV_REQUIRED_COLUMNS, Field, Zone
from scmarl.physics.accuracy import (
    ADAPTIVE_THETA_RZ_TOL,
    adaptive_vs_fixed,
    dry_days,
    hot_pulse_days,
    run_days,
    storm_days,
)
from scmarl.physics.grid import Grid
from scmarl.physics.hydraulics import SoilParameters, VanGenuchten
from scmarl.physics.reference import simulate_column_lsoda
from scmarl.physics.root_zone import root_zone_moisture
from scmarl.physics.soils import (
    AGRONOMIC_FIELD_CAPACITY_HEAD,
    AGRONOMIC_WILTING_HEAD,
    CARSEL_PARRISH_1988,
    SOLVER_ALPHA_MAX,
    SOLVER_ALPHA_MIN,
    SOLVER_HEAD_MAX,
    SOLVER_HEAD_MIN,
    SOLVER_KS_MAX,
    SOLVER_KS_MIN,
    SOLVER_N_MAX,
    SOLVER_N_MIN,
    SOLVER_N_PER_ALPHA,
    TEXTURE_FIELD_CAPACITY_HEAD,
    TEXTURE_WILTING_HEAD,
    USDA_TEXTURES,
    solver_bound_violation,
    texture_band,
)
from scmarl.physics.solver import DailyForcing, RichardsSolver, numba_available
from scmarl.physics.uptake import DEFAULT_ANAEROBIC_HEAD, StressParameters
from scmarl.settings.solver import ADAPTIVE_FEEDBACK_LIMIT, SolverConfig
from scmarl.weather.generator import WeatherGenerator

F64 = torch.float64
GRID = Grid()
BANDS = {
    "package": (TEXTURE_FIELD_CAPACITY_HEAD, TEXTURE_WILTING_HEAD),
    "agronomic": (AGRONOMIC_FIELD_CAPACITY_HEAD, AGRONOMIC_WILTING_HEAD),
}
needs_numba = pytest.mark.skipif(not numba_available(), reason="numba is not installed")


def columns(soils: list[VanGenuchten], band: str = "package", wilting_head: float | None = None):
    """Soil and stress parameters ``[C]`` of ``soils`` with the bands of ``band``."""
    fc, wp = BANDS[band]
    fields = ("theta_r", "theta_s", "alpha", "n", "ks")
    soil = SoilParameters.from_values(*[[getattr(s, f) for s in soils] for f in fields])
    rows = []
    for s in soils:
        theta_wp, nu_lo, nu_hi = texture_band(s, fc, wp)
        if wilting_head is not None:  # the wilting point at another head, the band kept
            theta_wp = s.theta(wilting_head)
        rows.append((theta_wp, nu_lo, nu_hi, s.theta(DEFAULT_ANAEROBIC_HEAD)))
    return soil, StressParameters(*torch.tensor(rows, dtype=F64).unbind(-1))


def heads(n_columns: int, h0: float = -1.0) -> torch.Tensor:
    return torch.full((n_columns, GRID.n_nodes), h0, dtype=F64)


# ----------------------------------------------------------------------------- the soil set
def test_textures_are_carsel_parrish_in_metres_and_days():
    assert len(USDA_TEXTURES) == 12 and list(USDA_TEXTURES) == list(CARSEL_PARRISH_1988)
    for name, (tr, ts, alpha_cm, n, ks_cm_h) in CARSEL_PARRISH_1988.items():
        s = USDA_TEXTURES[name]
        assert (s.theta_r, s.theta_s, s.n) == (tr, ts, n)
        assert s.alpha == pytest.approx(alpha_cm * 100.0, rel=1e-12)  # 1/cm → 1/m
        assert s.ks == pytest.approx(ks_cm_h * 24.0 / 100.0, rel=1e-12)  # cm/h → m/day
    # HYDRUS-1D's catalogue (cm/day): sand 712.8, loam 24.96, clay 4.8.
    assert USDA_TEXTURES["sand"].ks == pytest.approx(7.128)
    assert (USDA_TEXTURES["loam"].alpha, USDA_TEXTURES["loam"].ks) == (3.6, 0.2496)
    assert USDA_TEXTURES["clay"].ks == pytest.approx(0.048)


@pytest.mark.parametrize("band", sorted(BANDS))
def test_every_texture_is_a_valid_zone_inside_the_bounds(band):
    fc, wp = BANDS[band]
    for name, soil in USDA_TEXTURES.items():
        theta_wp, nu_lo, nu_hi = texture_band(soil, fc, wp)
        Zone(name, soil, nu_lo=nu_lo, nu_hi=nu_hi, theta_wp=theta_wp)
        assert solver_bound_violation(soil, theta_wp, [-1.0]) is None
        # every texture lies above the joint n–α line with a margin of 0.04 in n
        assert soil.n - (1.0 + SOLVER_N_PER_ALPHA * soil.alpha) >= 0.04, name


def test_presets_and_the_example_field_stay_valid():
    Field.lethbridge()
    for seed in range(5):
        Field.synthetic(200, seed)  # validated zone by zone
    example = Path(__file__).resolve().parents[1] / "examples" / "own_field" / "field.csv"
    assert Field.from_csv(example).n_zones == 3


# ----------------------------------------------------------------------------- the contract
def _season(n_days: int, seed: int = 7) -> list[DailyForcing]:
    gen = WeatherGenerator().sample(1, torch.Generator().manual_seed(seed))
    kc = crop_coefficient(gen.tavg_c[0])
    sl = slice(14, 14 + n_days)
    return [
        DailyForcing(float(r), 0.0, float(e), float(k))
        for r, e, k in zip(gen.precip_mm[0, sl], gen.et0_mm[0, sl], kc[sl], strict=True)
    ]


#: Short stress scenarios: (days, irrigated by the triggered rule).
SCENARIOS = {
    "season": (_season(40), True),
    "storms": (storm_days(25, 15), False),
    "hot": (hot_pulse_days(40, 12, seed=1), False),
    "dry": (dry_days(30), False),
}


@pytest.mark.parametrize("band", sorted(BANDS))
@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_every_texture_meets_the_contract_on_stress_days(band, scenario):
    days, triggered = SCENARIOS[scenario]
    soil, stress = columns(list(USDA_TEXTURES.values()), band)
    r = adaptive_vs_fixed(
        soil, stress, heads(12), days, band=(stress.nu_lo, stress.nu_hi) if triggered else None
    )
    worst = dict(zip(USDA_TEXTURES, r.max_abs_dtheta_rz.tolist(), strict=True))
    assert max(worst.values()) <= ADAPTIVE_THETA_RZ_TOL, worst
    assert float(r.balance_error_mm.max()) <= 1e-8
    assert float(r.solves_adaptive.mean()) < float(r.solves_fixed.mean()), "nothing saved"


def test_the_feedback_limit_is_what_makes_fine_textures_meet_the_contract(monkeypatch):
    """Silty clay with the agronomic band: its 40-day season drifts to 1.8e-3 without the
    limit (the issue's failure) and stays within the contract with it."""
    soil, stress = columns([USDA_TEXTURES["silty_clay"]], "agronomic")
    band = (stress.nu_lo, stress.nu_hi)
    days = SCENARIOS["season"][0]
    with_limit = adaptive_vs_fixed(soil, stress, heads(1), days, band=band)
    monkeypatch.setattr(solver_module, "ADAPTIVE_FEEDBACK_LIMIT", 0.0)
    without = adaptive_vs_fixed(soil, stress, heads(1), days, band=band)
    assert float(without.max_abs_dtheta_rz[0]) > 2 * ADAPTIVE_THETA_RZ_TOL
    assert float(with_limit.max_abs_dtheta_rz[0]) <= ADAPTIVE_THETA_RZ_TOL


@needs_numba
def test_feedback_limit_same_on_both_backends():
    """A wet, fine profile under high ET0 (the limit binds): the torch code and the compiled
    integrator take the same steps to round-off."""
    soils = [USDA_TEXTURES[k] for k in ("silty_clay", "sandy_clay", "loam")]
    soil, stress = columns(soils, "agronomic")
    h0 = heads(3, -0.5)
    day = DailyForcing(0.0, 0.0, 12.0, 1.15)
    out = {}
    for backend in ("torch", "numba"):
        out[backend] = RichardsSolver(
            GRID, SolverConfig(backend=backend, hydraulics="closed_form")
        ).step(h0, soil, stress, day)
    torch.testing.assert_close(out["numba"].heads, out["torch"].heads, rtol=0, atol=1e-9)
    assert torch.equal(out["numba"].substeps, out["torch"].substeps)
    assert torch.equal(out["numba"].newton_solves, out["torch"].newton_solves)
    saved = solver_module.ADAPTIVE_FEEDBACK_LIMIT
    try:
        solver_module.ADAPTIVE_FEEDBACK_LIMIT = 0.0
        free = RichardsSolver(GRID).step(h0, soil, stress, day)
    finally:
        solver_module.ADAPTIVE_FEEDBACK_LIMIT = saved
    assert ADAPTIVE_FEEDBACK_LIMIT > 0
    assert int(out["numba"].substeps[0]) > int(free.substeps[0]), "the limit did not bind"
    assert bool((out["numba"].substeps <= 48).all())  # never below the nominal step


@pytest.mark.slow
def test_both_steppings_agree_with_lsoda_on_every_texture():
    """10 days of light irrigation that never switches the top boundary (LSODA's domain)."""
    soils = list(USDA_TEXTURES.values())
    soil, stress = columns(soils)
    days = [DailyForcing(0.0, 3.0 if d % 2 == 0 else 0.0, 5.0, 1.0) for d in range(10)]
    h0 = heads(12, -3.0)
    runs = {
        k: run_days(RichardsSolver(GRID, cfg), h0, soil, stress, days)[0]
        for k, cfg in (("adaptive", SolverConfig()), ("fixed", SolverConfig(time_stepping="fixed")))
    }
    for i, s in enumerate(soils):
        h, _ = simulate_column_lsoda(
            np.full(GRID.n_nodes, -3.0),
            dict(theta_r=s.theta_r, theta_s=s.theta_s, alpha=s.alpha, n=s.n, ks=s.ks),
            dict(theta_wp=float(stress.theta_wp[i]), nu_lo=float(stress.nu_lo[i]),
                 nu_hi=float(stress.nu_hi[i])),
            [dict(rain_mm=0.0, irrigation_mm=float(d.irrigation_mm), et0_mm=5.0, kc=1.0,
                  root_depth=0.5, canopy_fraction=1.0) for d in days],
        )  # fmt: skip
        one = SoilParameters(*[t[i : i + 1] for t in soil]).expand(len(days))
        ref = root_zone_moisture(torch.from_numpy(h[1:]), one, GRID, 0.5)
        for k, th in runs.items():
            assert float((th[:, i] - ref).abs().max()) <= 1e-4, (s, k)


# ----------------------------------------------------------------------------- the bounds
_A_AT_N_MIN = (SOLVER_N_MIN - 1.0) / SOLVER_N_PER_ALPHA
_N_AT_A_MAX = 1.0 + SOLVER_N_PER_ALPHA * SOLVER_ALPHA_MAX
#: Each bound (and the corners of the validated region) put into every texture.
BOUND_VARIANTS = {
    "n_min_on_the_line": dict(n=SOLVER_N_MIN, alpha=_A_AT_N_MIN),
    "n_min_alpha_min": dict(n=SOLVER_N_MIN, alpha=SOLVER_ALPHA_MIN),
    "n_max": dict(n=SOLVER_N_MAX),
    "n_max_alpha_max": dict(n=SOLVER_N_MAX, alpha=SOLVER_ALPHA_MAX),
    "n_max_alpha_min": dict(n=SOLVER_N_MAX, alpha=SOLVER_ALPHA_MIN),
    "alpha_max_on_the_line": dict(n=_N_AT_A_MAX, alpha=SOLVER_ALPHA_MAX),
    "alpha_min": dict(alpha=SOLVER_ALPHA_MIN),
    "the_line": None,  # n = max(N_MIN, 1 + SOLVER_N_PER_ALPHA·α) at each texture's α
    "ks_min": dict(ks=SOLVER_KS_MIN),
    "ks_max": dict(ks=SOLVER_KS_MAX),
    "ks_max_n_min": dict(n=SOLVER_N_MIN, alpha=_A_AT_N_MIN, ks=SOLVER_KS_MAX),
    "ks_min_n_min": dict(n=SOLVER_N_MIN, alpha=_A_AT_N_MIN, ks=SOLVER_KS_MIN),
    "ks_max_alpha_max": dict(n=_N_AT_A_MAX, alpha=SOLVER_ALPHA_MAX, ks=SOLVER_KS_MAX),
    "ks_min_alpha_max": dict(n=SOLVER_N_MAX, alpha=SOLVER_ALPHA_MAX, ks=SOLVER_KS_MIN),
}


def _variant_soils(name: str) -> list[VanGenuchten]:
    change = BOUND_VARIANTS[name]
    if change is None:
        return [
            dataclasses.replace(s, n=max(SOLVER_N_MIN, 1.0 + SOLVER_N_PER_ALPHA * s.alpha))
            for s in USDA_TEXTURES.values()
        ]
    return [dataclasses.replace(s, **change) for s in USDA_TEXTURES.values()]


def _bound_season() -> list[DailyForcing]:
    """Dry days, three 100-mm storms among hot u_max irrigation days, then a dry spell."""
    dry, storm = DailyForcing(0.0, 0.0, 6.0, 1.1), DailyForcing(100.0, 0.0, 2.0, 0.9)
    hot = DailyForcing(0.0, 31.84, 12.0, 1.2)
    return [dry] * 3 + [storm] + [hot] * 3 + [storm] + [hot] * 2 + [storm] + [dry] * 5


def _integrates(soils, days, h0=-1.0, **kw) -> None:
    soil, stress = columns(soils, **kw)
    for cfg in (SolverConfig(), SolverConfig(time_stepping="fixed")):
        h = heads(len(soils), h0)
        solver = RichardsSolver(GRID, cfg)
        for day in days:
            out = solver.step(h, soil, stress, day)
            h = out.heads
            assert float(out.balance.balance_error.abs().max()) <= 1e-8
        assert bool(torch.isfinite(h).all())


@pytest.mark.parametrize("variant", sorted(BOUND_VARIANTS))
def test_solver_integrates_a_season_at_every_bound(variant):
    soils = _variant_soils(variant)
    for s in soils:  # the variants themselves are inside the bounds
        assert solver_bound_violation(s) is None, (variant, s)
    _integrates(soils, _bound_season())


def test_solver_integrates_from_the_head_bounds():
    soils = list(USDA_TEXTURES.values())
    for h0 in (SOLVER_HEAD_MIN, SOLVER_HEAD_MAX):
        _integrates(soils, _bound_season(), h0=h0)


def test_solver_dries_to_a_wilting_point_at_the_dry_end():
    """θ_wp = θ(SOLVER_HEAD_MIN): 90 dry days at ET0 = 9 mm pull the roots' nodes towards
    −1000 m, then a storm rewets the dry profile."""
    soils = list(USDA_TEXTURES.values())
    days = [DailyForcing(0.0, 0.0, 9.0, 1.2)] * 90 + [DailyForcing(100.0, 0.0, 2.0, 0.9)]
    _integrates(soils, days, wilting_head=SOLVER_HEAD_MIN)


def test_beyond_the_dry_end_the_solver_fails():
    """Why θ_wp is bounded: a clay whose wilting point lies at −17,700 m (θ_wp = 0.20, which the
    physical checks accept) fails within 60 dry days at ET0 = 5 mm, and an initial head of
    −1e4 m (the Newton iterate bound) fails at once. The zone check refuses both."""
    clay = USDA_TEXTURES["clay"]
    soil, stress = columns([clay])
    stress = stress._replace(theta_wp=torch.tensor([0.20], dtype=F64))
    solver = RichardsSolver(GRID)
    with pytest.raises(RuntimeError, match="did not converge"):
        h = heads(1)
        for day in dry_days(60):
            h = solver.step(h, soil, stress, day).heads
    with pytest.raises(RuntimeError, match="did not converge"):
        solver.step(heads(1, -1.0e4), *columns([clay]), dry_days(1)[0])
    with pytest.raises(ValueError, match=r"theta_wp = 0\.2 is below theta\(SOLVER_HEAD_MIN"):
        Zone("clay", clay, nu_lo=0.34, nu_hi=0.37, theta_wp=0.20)
    with pytest.raises(ValueError, match=r"initial_head = -10000\.0 m is below"):
        Zone("clay", clay, nu_lo=0.34, nu_hi=0.37, theta_wp=0.32, initial_head=-1.0e4)


LOAM = USDA_TEXTURES["loam"]
LOAM_BAND = dict(nu_lo=0.21, nu_hi=0.30, theta_wp=0.116)


@pytest.mark.parametrize(
    ("change", "zone_change", "needles"),
    [
        (dict(n=1.0000001), {}, ["zone 'z'", "n = 1.0000001", "[1.05, 4.0]"]),
        (dict(n=1e6), {}, ["zone 'z'", "n = 1000000.0", "[1.05, 4.0]"]),
        (dict(n=1.02), {}, ["n = 1.02", "[1.05, 4.0]"]),
        (dict(alpha=0.05), {}, ["alpha = 0.05 1/m", "[0.1, 20.0]"]),
        (dict(alpha=50.0, n=3.0), {}, ["alpha = 50.0 1/m", "[0.1, 20.0]"]),
        (dict(alpha=10.0, n=1.3), {}, ["n = 1.3", "1 + 0.06 m × 10.0 1/m = 1.6"]),
        (dict(ks=1e12), {}, ["ks = 1000000000000.0 m/day", "[0.0001, 50.0]"]),
        (dict(ks=1e-6), {}, ["ks = 1e-06 m/day", "[0.0001, 50.0]"]),
        ({}, dict(initial_head=-1e9), ["initial_head = -1000000000.0 m", "-1000.0 m"]),
        ({}, dict(initial_head=-1e4), ["initial_head = -10000.0 m", "-1000.0 m"]),
        ({}, dict(initial_head=0.5), ["initial_head = 0.5 m", "SOLVER_HEAD_MAX = 0.0 m"]),
        ({}, dict(theta_wp=0.081), ["theta_wp = 0.081", "theta(SOLVER_HEAD_MIN = -1000.0 m)"]),
    ],
)
def test_zone_refuses_what_the_solver_cannot_run(change, zone_change, needles):
    soil = dataclasses.replace(LOAM, **change)
    with pytest.raises(ValueError) as err:
        Zone("z", soil, **{**LOAM_BAND, **zone_change})
    message = str(err.value)
    assert message.startswith("zone 'z': ") and "\n" not in message
    for needle in needles:
        assert needle in message, (needle, message)


def test_per_node_initial_heads_are_checked_node_by_node():
    profile = (-1.0,) * (GRID.n_nodes - 1) + (-2000.0,)
    with pytest.raises(ValueError, match=r"initial_head = -2000\.0 m"):
        Zone("z", LOAM, **LOAM_BAND, initial_head=profile)


def test_csv_refusal_names_file_line_and_column(tmp_path):
    path = tmp_path / "field.csv"
    row = "z1,0.078,0.43,3.6,1.56,1e12,0.21,0.30,0.116"
    path.write_text(",".join(CSV_REQUIRED_COLUMNS) + "\n" + row + "\n")
    with pytest.raises(
        ValueError, match=r"line 2, column 'ks': invalid zone 'z1': .*ks = 1000000000000\.0"
    ):
        Field.from_csv(path)


def test_cli_refuses_the_field_in_one_line_before_any_run_folder(tmp_path, capsys):
    path = tmp_path / "field.csv"
    row = "z1,0.078,0.43,3.6,1000000,0.2496,0.21,0.30,0.116"
    path.write_text(",".join(CSV_REQUIRED_COLUMNS) + "\n" + row + "\n")
    out = tmp_path / "runs"
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["train", "--field-csv", str(path), "--out-dir", str(out), "--run-name", "x"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == EXIT_USAGE
    assert len(lines) == 1 and lines[0].startswith("scmarl: error: "), lines
    assert "zone 'z1'" in lines[0] and "n = 1000000.0" in lines[0] and "[1.05, 4.0]" in lines[0]
    assert not out.exists()


def test_bound_messages_name_value_and_bound():
    assert solver_bound_violation(LOAM, 0.116, [-1.0]) is None
    assert solver_bound_violation(LOAM, heads=[math.inf]).startswith("initial_head = inf")
    msg = solver_bound_violation(dataclasses.replace(LOAM, n=9.0))
    assert msg.startswith("n = 9.0") and str(SOLVER_N_MAX) in msg
