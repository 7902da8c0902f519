"""The adaptive solver's accuracy on the 12 USDA textures (Carsel & Parrish 1988).

For every texture of :data:`scmarl.physics.soils.USDA_TEXTURES` (one column each, its band from
:func:`~scmarl.physics.soils.texture_band`) it runs the contract's measure
(:func:`scmarl.physics.accuracy.adaptive_vs_fixed`): the default adaptive time stepping
against 48 fixed steps per day, max |Δθ_RZ| over each scenario:

* ``season``: generated Lethbridge weather seasons (weather-generator seeds ``--season-seeds``,
  113 days from 15 May, Kc from temperature), irrigated by the triggered (MAD) rule; the fixed
  run's schedule is replayed on the adaptive one;
* ``storms``: storms that pond (350, 450, 600 mm), then 60 dry days at ET0 = 9 mm;
* ``hot``: ET0 drawn in [10, 20] mm/day with u_max pulses on random days (seeds
  ``--hot-seeds``, 113 days), and ``hot_triggered``: the same heat irrigated by the rule;
* ``dry``: 60 dry days at ET0 = 5 mm.

It prints one table (worst over the scenarios, and whether it meets the 5e-4 contract) and
optionally writes JSON. ``--band agronomic`` uses field capacity θ(−3.3 m) and wilting point
θ(−150 m) instead of the package's θ(−0.5 m), θ(−15 m); ``--before`` also runs the adaptive
stepping without the uptake-feedback limit (``ADAPTIVE_FEEDBACK_LIMIT = 0``, the error control
before it); ``--lsoda`` adds the independent LSODA reference (``scmarl.physics.reference``) on
a 10-day irrigation cycle that never switches the top boundary (the reference models the flux
boundary only), for both time steppings.

Usage::

    python benchmarks/solver_textures.py                    # package bands, ~30 s
    python benchmarks/solver_textures.py --band agronomic --before --json out.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence

import numpy as np
import torch

import scmarl.physics.solver as solver_module
from scmarl.crop.kc import crop_coefficient
from scmarl.physics.accuracy import (
    ADAPTIVE_THETA_RZ_TOL,
    ROOT_DEPTH,
    adaptive_vs_fixed,
    dry_days,
    hot_pulse_days,
    run_days,
    storm_days,
)
from scmarl.physics.grid import Grid
from scmarl.physics.hydraulics import SoilParameters, VanGenuchten
from scmarl.physics.reference import BoundarySwitchError, simulate_column_lsoda
from scmarl.physics.root_zone import root_zone_moisture
from scmarl.physics.soils import (
    AGRONOMIC_FIELD_CAPACITY_HEAD,
    AGRONOMIC_WILTING_HEAD,
    TEXTURE_FIELD_CAPACITY_HEAD,
    TEXTURE_WILTING_HEAD,
    USDA_TEXTURES,
    texture_band,
)
from scmarl.physics.solver import DailyForcing, RichardsSolver
from scmarl.physics.uptake import DEFAULT_ANAEROBIC_HEAD, StressParameters
from scmarl.settings.solver import ADAPTIVE_FEEDBACK_LIMIT, SolverConfig
from scmarl.weather.generator import WeatherGenerator

F64 = torch.float64
#: Band conventions: (field-capacity head, wilting head) [m].
BANDS = {
    "package": (TEXTURE_FIELD_CAPACITY_HEAD, TEXTURE_WILTING_HEAD),
    "agronomic": (AGRONOMIC_FIELD_CAPACITY_HEAD, AGRONOMIC_WILTING_HEAD),
}
#: Uniform initial head of every column [m].
INITIAL_HEAD = -1.0
#: Season length [days] and its first day in the generator's season (which starts on 1 May).
SEASON_DAYS, SEASON_START = 113, 14
#: Days of the ``hot`` scenarios.
HOT_DAYS = 113
#: The LSODA cycle: days, (irrigation [mm], ET0 [mm]) of its wet and dry days and the initial
#: head [m] (drier than the seasons' and the irrigation well below the silty clay's Ks of
#: 4.8 mm/day, so that no texture ponds).
LSODA_DAYS, LSODA_WET, LSODA_DRY, LSODA_INITIAL_HEAD = 10, (3.0, 5.0), (0.0, 5.0), -3.0


def texture_columns(
    band: str, names: Sequence[str]
) -> tuple[SoilParameters, StressParameters, list[tuple[float, float, float]]]:
    """Per-texture soil and stress parameters ``[C]`` and the bands (θ_wp, ν_lo, ν_hi)."""
    fc, wp = BANDS[band]
    soils = [USDA_TEXTURES[k] for k in names]
    fields = ("theta_r", "theta_s", "alpha", "n", "ks")
    soil = SoilParameters.from_values(*[[getattr(s, f) for s in soils] for f in fields])
    bands = [texture_band(s, fc, wp) for s in soils]
    rows = [(*b, s.theta(DEFAULT_ANAEROBIC_HEAD)) for b, s in zip(bands, soils, strict=True)]
    stress = StressParameters(*torch.tensor(rows, dtype=F64).unbind(-1))
    return soil, stress, bands


def generated_season(seed: int) -> list[DailyForcing]:
    """A generated Lethbridge season: rain, ET0 and Kc (from temperature), no irrigation."""
    gen = WeatherGenerator().sample(1, torch.Generator().manual_seed(int(seed)))
    kc = crop_coefficient(gen.tavg_c[0])
    sl = slice(SEASON_START, SEASON_START + SEASON_DAYS)
    return [
        DailyForcing(float(r), 0.0, float(e), float(k))
        for r, e, k in zip(gen.precip_mm[0, sl], gen.et0_mm[0, sl], kc[sl], strict=True)
    ]


def scenarios(n_columns: int, season_seeds, hot_seeds) -> dict[str, tuple[list, bool]]:
    """Scenario name → (days, irrigated by the triggered rule)."""
    out: dict[str, tuple[list, bool]] = {}
    for s in season_seeds:
        out[f"season{s}"] = (generated_season(s), True)
    out["storms"] = (storm_days(), False)
    for s in hot_seeds:
        out[f"hot{s}"] = (hot_pulse_days(HOT_DAYS, n_columns, s), False)
    hot = hot_pulse_days(HOT_DAYS, n_columns, max(hot_seeds, default=0) + 1)
    out["hot_triggered"] = ([d._replace(irrigation_mm=0.0) for d in hot], True)
    out["dry"] = (dry_days(), False)
    return out


def measure(soil, stress, days, triggered: bool, feedback_limit: float):
    """The contract's measure with the given uptake-feedback limit (restored afterwards)."""
    saved = solver_module.ADAPTIVE_FEEDBACK_LIMIT
    solver_module.ADAPTIVE_FEEDBACK_LIMIT = feedback_limit
    try:
        heads = torch.full((soil.shape[0], Grid().n_nodes), INITIAL_HEAD, dtype=F64)
        band = (stress.nu_lo, stress.nu_hi) if triggered else None
        return adaptive_vs_fixed(soil, stress, heads, days, band=band)
    finally:
        solver_module.ADAPTIVE_FEEDBACK_LIMIT = saved


def lsoda_errors(names, soil, stress, bands) -> dict[str, dict[str, float]]:
    """Max |Δθ_RZ| of adaptive and of fixed stepping against LSODA over the irrigation cycle."""
    days = [
        DailyForcing(0.0, *(LSODA_WET if d % 2 == 0 else LSODA_DRY), 1.0) for d in range(LSODA_DAYS)
    ]
    grid = Grid()
    heads = torch.full((len(names), grid.n_nodes), LSODA_INITIAL_HEAD, dtype=F64)
    runs = {}
    for label, cfg in (
        ("adaptive", SolverConfig()),
        ("fixed", SolverConfig(time_stepping="fixed")),
    ):
        runs[label] = run_days(RichardsSolver(grid, cfg), heads, soil, stress, days)[0]
    out = {}
    for i, name in enumerate(names):
        vg: VanGenuchten = USDA_TEXTURES[name]
        wp, lo, hi = bands[i]
        forcing = [
            dict(
                rain_mm=0.0,
                irrigation_mm=float(d.irrigation_mm),
                et0_mm=float(d.et0_mm),
                kc=1.0,
                root_depth=ROOT_DEPTH,
                canopy_fraction=1.0,
            )
            for d in days
        ]
        soil_d = dict(theta_r=vg.theta_r, theta_s=vg.theta_s, alpha=vg.alpha, n=vg.n, ks=vg.ks)
        try:
            h, _ = simulate_column_lsoda(
                np.full(grid.n_nodes, LSODA_INITIAL_HEAD),
                soil_d,
                dict(theta_wp=wp, nu_lo=lo, nu_hi=hi),
                forcing,
                rtol=1e-8,
                atol=1e-10,
            )
        except BoundarySwitchError as err:  # the reference has no head boundary
            print(f"  LSODA, {name}: {err}", file=sys.stderr)
            out[name] = {k: math.nan for k in runs}
            continue
        one = SoilParameters(*[t[i : i + 1] for t in soil])
        ref = root_zone_moisture(torch.from_numpy(h[1:]), one.expand(len(days)), grid, ROOT_DEPTH)
        out[name] = {k: float((v[:, i] - ref).abs().max()) for k, v in runs.items()}
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--band", choices=sorted(BANDS), default="package")
    parser.add_argument("--textures", nargs="+", choices=list(USDA_TEXTURES), default=None)
    parser.add_argument("--season-seeds", nargs="*", type=int, default=[7, 3])
    parser.add_argument("--hot-seeds", nargs="*", type=int, default=[0, 1, 2])
    parser.add_argument(
        "--before", action="store_true", help="also run without the uptake-feedback limit"
    )
    parser.add_argument("--lsoda", action="store_true", help="add the LSODA reference")
    parser.add_argument("--json", metavar="PATH", help="write the results as JSON")
    args = parser.parse_args(argv)
    names = list(args.textures or USDA_TEXTURES)
    soil, stress, bands = texture_columns(args.band, names)
    scen = scenarios(len(names), args.season_seeds, args.hot_seeds)
    limits = {"after": ADAPTIVE_FEEDBACK_LIMIT}
    if args.before:
        limits["before"] = 0.0
    errors = {lab: {k: {} for k in names} for lab in limits}
    solves = {lab: {k: {} for k in names} for lab in limits}
    started = time.perf_counter()
    for key, (days, triggered) in scen.items():
        for lab, limit in limits.items():
            r = measure(soil, stress, days, triggered, limit)
            for i, k in enumerate(names):
                errors[lab][k][key] = float(r.max_abs_dtheta_rz[i])
                solves[lab][k][key] = (float(r.solves_adaptive[i]), float(r.solves_fixed[i]))
        print(f"  {key}: {time.perf_counter() - started:.0f} s", file=sys.stderr)
    lsoda = lsoda_errors(names, soil, stress, bands) if args.lsoda else None
    rows = []
    for i, k in enumerate(names):
        s = USDA_TEXTURES[k]
        row = {
            "texture": k,
            "theta_r": s.theta_r,
            "theta_s": s.theta_s,
            "alpha_per_m": s.alpha,
            "n": s.n,
            "ks_m_per_day": s.ks,
            "theta_wp": bands[i][0],
            "nu_lo": bands[i][1],
            "nu_hi": bands[i][2],
        }
        for lab in limits:
            worst = max(errors[lab][k].values())
            ada = np.mean([v[0] for v in solves[lab][k].values()])
            fix = np.mean([v[1] for v in solves[lab][k].values()])
            row[lab] = {
                "max_abs_dtheta_rz": errors[lab][k],
                "worst": worst,
                "meets_contract": worst <= ADAPTIVE_THETA_RZ_TOL,
                "newton_solves_per_day": {"adaptive": float(ada), "fixed": float(fix)},
            }
        if lsoda is not None:
            row["lsoda_max_abs_dtheta_rz"] = lsoda[k]
        rows.append(row)
    head = f"{'texture':16s} " + " ".join(f"{s:>13s}" for s in scen)
    head += f" {'worst':>8s} meets"
    if args.before:
        head += f" {'before':>8s}"
    if lsoda is not None:
        head += f" {'ada-LSODA':>9s} {'48-LSODA':>9s}"
    print(f"band: {args.band} (fc, wp heads {BANDS[args.band]} m); contract 5e-4 vs 48 fixed")
    print(head)
    for row in rows:
        a = row["after"]
        line = f"{row['texture']:16s} " + " ".join(
            f"{a['max_abs_dtheta_rz'][s]:13.1e}" for s in scen
        )
        line += f" {a['worst']:8.1e} {'yes' if a['meets_contract'] else 'NO':>5s}"
        if args.before:
            line += f" {row['before']['worst']:8.1e}"
        if lsoda is not None:
            lv = row["lsoda_max_abs_dtheta_rz"]
            line += f" {lv['adaptive']:9.1e} {lv['fixed']:9.1e}"
        print(line)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(
                {
                    "band": args.band,
                    "band_heads_m": BANDS[args.band],
                    "contract": ADAPTIVE_THETA_RZ_TOL,
                    "feedback_limits": limits,
                    "scenarios": list(scen),
                    "textures": rows,
                },
                f,
                indent=2,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
