"""Throughput of the batched torch solver against the usual one-column LSODA method of lines.

Both integrate the same days: the Lethbridge soils cycled over the columns and a fixed,
realistic mix of irrigation, rain, dry and hot days (:data:`BENCHMARK_DAYS`). The baseline is
:func:`scmarl.physics.reference.simulate_column_lsoda` with the tolerances in
:data:`BASELINE_RTOL`/:data:`BASELINE_ATOL`, one column at a time, which is how such models are
usually run.

Examples:
    >>> rows = run_solver_benchmark(batch_sizes=(2,), dtypes=("float64",), n_days=1,
    ...                             baseline_columns=1, devices=("cpu",), progress=False)
    >>> sorted(rows[0])  # doctest: +NORMALIZE_WHITESPACE
    ['backend', 'baseline_zone_days_per_s', 'batch', 'device', 'dtype', 'hydraulics', 'ratio',
     'seconds', 'solver_threads', 'time_stepping', 'zone_days_per_s']
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from scmarl.bench.defaults import BENCHMARK_BATCH_SIZES
from scmarl.field import Field
from scmarl.physics.hydraulics import SoilParameters
from scmarl.physics.reference import simulate_column_lsoda
from scmarl.physics.solver import DailyForcing, RichardsSolver, uses_numba
from scmarl.physics.uptake import StressParameters
from scmarl.settings.solver import (
    DEFAULT_BACKEND,
    DEFAULT_HYDRAULICS,
    DEFAULT_TIME_STEPPING,
    SolverConfig,
)

#: (rain mm, irrigation mm, ET0 mm, Kc) of the benchmark days, repeated as needed.
BENCHMARK_DAYS = (
    (0.0, 20.0, 6.0, 1.0),
    (15.0, 0.0, 3.0, 1.0),
    (0.0, 0.0, 7.0, 1.1),
    (0.0, 31.84, 5.0, 1.1),
    (40.0, 0.0, 2.0, 0.9),
    (0.0, 0.0, 9.0, 1.2),
)
#: LSODA tolerances of the baseline (typical for such simulations).
BASELINE_RTOL = 1e-6
BASELINE_ATOL = 1e-9


def _days(n_days: int) -> list[tuple[float, float, float, float]]:
    return [BENCHMARK_DAYS[i % len(BENCHMARK_DAYS)] for i in range(n_days)]


def _batch(field: Field, batch: int, dtype: torch.dtype, device: str):
    m = field.n_zones
    reps = -(-batch // m)
    idx = torch.arange(batch) % m
    soil = SoilParameters(*[t[idx] for t in field.soil_parameters(dtype, device)])
    stress = StressParameters(*[t[idx] for t in field.stress_parameters(dtype, device)])
    heads = field.initial_heads(dtype, device).repeat(reps, 1)[:batch]
    return heads, soil, stress


def time_torch_solver(
    batch: int,
    dtype: torch.dtype = torch.float64,
    device: str = "cpu",
    n_days: int = 6,
    config: SolverConfig | None = None,
    field: Field | None = None,
) -> float:
    """Seconds to advance ``batch`` columns through ``n_days`` benchmark days (after one
    warm-up day, which also absorbs any compilation)."""
    field = field or Field.lethbridge()
    solver = RichardsSolver(field.grid, config or SolverConfig())
    heads, soil, stress = _batch(field, batch, dtype, device)
    days = _days(n_days)

    def forcing(d):
        r, i, e, k = d
        return DailyForcing(rain_mm=r, irrigation_mm=i, et0_mm=e, kc=k)

    heads = solver.step(heads, soil, stress, forcing(days[0])).heads  # warm-up
    if device != "cpu":
        torch.cuda.synchronize()
    start = time.perf_counter()
    for d in days:
        heads = solver.step(heads, soil, stress, forcing(d)).heads
    if device != "cpu":
        torch.cuda.synchronize()
    return time.perf_counter() - start


def time_lsoda_baseline(n_columns: int = 3, n_days: int = 6, field: Field | None = None) -> float:
    """Seconds per column-day of the one-column LSODA method-of-lines baseline."""
    field = field or Field.lethbridge()
    days = [
        dict(rain_mm=r, irrigation_mm=i, et0_mm=e, kc=k, root_depth=0.5, canopy_fraction=1.0)
        for r, i, e, k in _days(n_days)
    ]
    total = 0.0
    for c in range(n_columns):
        z = field.zones[c % field.n_zones]
        s = z.soil
        soil = dict(
            theta_r=s.theta_r, theta_s=s.theta_s, alpha=s.alpha, n=s.n, ks=s.ks, l=s.l, ss=s.ss
        )
        stress = dict(theta_wp=z.theta_wp, nu_lo=z.nu_lo, nu_hi=z.nu_hi, theta_an=z.theta_an)
        h0 = np.asarray(z.initial_head_profile(field.grid.n_nodes), dtype=float)
        start = time.perf_counter()
        simulate_column_lsoda(
            h0, soil, stress, days, depth=field.grid.depth, rtol=BASELINE_RTOL, atol=BASELINE_ATOL
        )
        total += time.perf_counter() - start
    return total / (n_columns * n_days)


def run_solver_benchmark(
    batch_sizes: Sequence[int] = BENCHMARK_BATCH_SIZES,
    dtypes: Sequence[str] = ("float64", "float32"),
    devices: Sequence[str] | None = None,
    n_days: int = 6,
    baseline_columns: int = 3,
    compile: bool = False,
    progress: bool = True,
    time_stepping: Sequence[str] = (DEFAULT_TIME_STEPPING,),
    backend: str = DEFAULT_BACKEND,
    hydraulics: Sequence[str] = (DEFAULT_HYDRAULICS,),
    solver_threads: int = 1,
) -> list[dict]:
    """Measure zone-days per second for every (device, dtype, batch) and the LSODA baseline.

    Args:
        time_stepping: the solver's time controls to time (``"adaptive"``, ``"fixed"``).
        backend: the solver's backend (``"auto"``: compiled on the CPU, torch elsewhere).
        hydraulics: how the compiled integrator evaluates Se and K (``"closed_form"``,
            ``"tabulated"``); ``"tabulated"`` is skipped where the torch code runs.
        solver_threads: the compiled integrator's threads over columns (``SolverConfig.threads``).

    Returns:
        One dict per configuration with keys ``batch, dtype, device, time_stepping, backend,
        hydraulics, seconds, zone_days_per_s, baseline_zone_days_per_s, ratio``.
    """
    if devices is None:
        devices = ("cpu", "cuda") if torch.cuda.is_available() else ("cpu",)
    per_col_day = time_lsoda_baseline(baseline_columns, n_days)
    baseline_rate = 1.0 / per_col_day
    combos = [
        (ts, hy, dev, dt, b)
        for ts in time_stepping
        for hy in hydraulics
        for dev in devices
        for dt in dtypes
        for b in batch_sizes
        if hy == "closed_form" or uses_numba(SolverConfig(backend=backend, compile=compile), dev)
    ]
    rows = []
    for ts, hy, dev, dt, b in tqdm(combos, desc="solver benchmark", disable=not progress):
        config = SolverConfig(
            compile=compile,
            time_stepping=ts,
            backend=backend,
            hydraulics=hy,
            threads=solver_threads,
        )
        seconds = time_torch_solver(b, getattr(torch, dt), dev, n_days, config)
        rate = b * n_days / seconds
        rows.append(
            dict(
                batch=b,
                dtype=dt,
                device=dev,
                time_stepping=ts,
                backend="numba" if uses_numba(config, dev) else "torch",
                hydraulics=hy,
                solver_threads=solver_threads,
                seconds=seconds,
                zone_days_per_s=rate,
                baseline_zone_days_per_s=baseline_rate,
                ratio=rate / baseline_rate,
            )
        )
    return rows


def format_table(rows: list[dict]) -> str:
    """A fixed-width text table of :func:`run_solver_benchmark` rows."""
    head = (
        f"{'stepping':<9} {'backend':<7} {'hydraulics':<11} {'device':<6} {'dtype':<8} "
        f"{'batch':>6} "
        f"{'zone-days/s':>12} {'LSODA':>8} {'ratio':>8}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['time_stepping']:<9} {r['backend']:<7} {r['hydraulics']:<11} {r['device']:<6} "
            f"{r['dtype']:<8} "
            f"{r['batch']:>6} {r['zone_days_per_s']:>12.1f} "
            f"{r['baseline_zone_days_per_s']:>8.1f} {r['ratio']:>8.1f}"
        )
    return "\n".join(lines)
