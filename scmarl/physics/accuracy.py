"""The adaptive time stepping's accuracy measure and its stress scenarios (docs/physics.md).

The contract of :class:`~scmarl.settings.solver.SolverConfig`'s adaptive stepping is stated
against the paper's scheme, 48 fixed steps per day: the largest |Δθ_RZ| (root-zone moisture,
paper §4.2.3 quarter weights over 0.5 m) between the two over a run of days.
:func:`adaptive_vs_fixed` measures it for any batch of columns, either on a given forcing or with
the triggered (MAD) irrigation rule of ``tests/test_solver_backends.py``, whose schedule is
chosen on the fixed run and replayed on the adaptive one so both see the same water.

The scenarios (each a list of :class:`~scmarl.physics.solver.DailyForcing`, one per day):

* :func:`storm_days`: storms that pond (350, 450, 600 mm), then 60 dry days at ET0 = 9 mm;
* :func:`hot_pulse_days`: daily ET0 drawn in [10, 20] mm with u_max irrigation pulses on
  random days (half of them), per column;
* :func:`dry_days`: 60 dry days at ET0 = 5 mm, no water at all (the dry-end drawdown).

A generated weather season (the weather generator lives above the physics) is built by
``benchmarks/solver_textures.py`` and the tests.

Examples:
    >>> from scmarl.physics.hydraulics import SoilParameters
    >>> from scmarl.physics.uptake import StressParameters
    >>> soil = SoilParameters.from_values(0.078, 0.43, 4.3, 1.56, 0.30)
    >>> stress = StressParameters(*torch.tensor([[0.12], [0.20], [0.28], [0.41]]).double())
    >>> heads = torch.full((1, 21), -1.0, dtype=torch.float64)
    >>> r = adaptive_vs_fixed(soil, stress, heads, dry_days(3))
    >>> bool(r.max_abs_dtheta_rz[0] < 5e-4), r.theta_rz.shape
    (True, torch.Size([3, 1]))
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor

from scmarl.physics.grid import Grid
from scmarl.physics.hydraulics import SoilParameters
from scmarl.physics.root_zone import root_zone_moisture
from scmarl.physics.solver import DailyForcing, RichardsSolver
from scmarl.physics.units import MM_PER_M
from scmarl.physics.uptake import StressParameters
from scmarl.settings.solver import SolverConfig

#: The contract: largest |Δθ_RZ| of adaptive against 48 fixed steps per day [m³/m³].
ADAPTIVE_THETA_RZ_TOL = 5e-4
#: Rooting depth of the measure [m] (θ_RZ over the whole 0.5 m column).
ROOT_DEPTH = 0.5
#: Irrigation bounds of the triggered rule and the pulses [mm/day] (the Lethbridge zones').
U_MIN_MM, U_MAX_MM = 3.888, 31.84
#: Crop coefficient of the stress scenarios (mid-season wheat).
STRESS_KC = 1.15
#: :func:`storm_days`: storm days and depths [mm] (each ponds on every texture), the ET0 of the
#: 30 storm days [mm/day], and of the dry days after them.
STORM_DAYS, STORM_MM = (2, 9, 20), (350.0, 450.0, 600.0)
STORM_ET0_MM, STORM_DRY_ET0_MM = 3.0, 9.0
#: :func:`hot_pulse_days`: range of the daily ET0 [mm/day] and the chance of a u_max pulse.
HOT_ET0_MM = (10.0, 20.0)
HOT_PULSE_PROBABILITY = 0.5
#: :func:`dry_days`: ET0 of the drawdown [mm/day].
DRY_ET0_MM = 5.0


class AccuracyResult(NamedTuple):
    """Adaptive against fixed stepping over a run of days, per column.

    Attributes:
        max_abs_dtheta_rz: ``[C]`` largest |θ_RZ(adaptive) − θ_RZ(fixed)| over the days.
        theta_rz: ``[D, C]`` θ_RZ of the fixed (reference) run at the end of each day.
        solves_adaptive: ``[C]`` Newton solves per column-day, adaptive.
        solves_fixed: ``[C]`` Newton solves per column-day, fixed.
        balance_error_mm: ``[C]`` worst |balance error| of a day, adaptive [mm].
        irrigation_mm: ``[D, C]`` the irrigation both runs received [mm/day].
    """

    max_abs_dtheta_rz: Tensor
    theta_rz: Tensor
    solves_adaptive: Tensor
    solves_fixed: Tensor
    balance_error_mm: Tensor
    irrigation_mm: Tensor


def run_days(
    solver: RichardsSolver,
    heads: Tensor,
    soil: SoilParameters,
    stress: StressParameters,
    days: Sequence[DailyForcing],
    *,
    band: tuple[Tensor, Tensor] | None = None,
    irrigation: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """θ_RZ after each day, the irrigation applied, Newton solves and the worst balance error.

    Args:
        solver: the solver.
        heads: ``[C, N]`` initial heads.
        soil, stress: per-column parameters ``[C]``.
        days: the forcing, one :class:`DailyForcing` per day.
        band: ``(ν_lo, ν_hi)`` per column: irrigate by the triggered rule (a column below ν_lo
            at the start of a day gets ``(ν_hi − θ_RZ)`` × the root zone in mm, clipped to
            [:data:`U_MIN_MM`, :data:`U_MAX_MM`]) instead of the days' irrigation.
        irrigation: ``[D, C]`` irrigation to apply instead of the days' (a replayed schedule).

    Returns:
        ``(theta_rz [D, C], irrigation_mm [D, C], solves [C] per column-day,
        worst |balance error| [C] in mm)``.
    """
    grid = solver.grid
    c = heads.shape[0]
    thetas, applied = [], []
    solves = torch.zeros(c, dtype=torch.float64)
    worst = torch.zeros(c, dtype=torch.float64)
    h = heads
    for d, day in enumerate(days):
        if irrigation is not None:
            u = irrigation[d]
        elif band is not None:
            lo, hi = band
            th = root_zone_moisture(h, soil, grid, ROOT_DEPTH)
            u = ((hi - th) * ROOT_DEPTH * MM_PER_M).clamp(U_MIN_MM, U_MAX_MM) * (th < lo)
        else:
            u = torch.as_tensor(day.irrigation_mm, dtype=h.dtype).expand(c)
        out = solver.step(h, soil, stress, day._replace(irrigation_mm=u))
        h = out.heads
        thetas.append(root_zone_moisture(h, soil, grid, ROOT_DEPTH))
        applied.append(u)
        solves += out.newton_solves.to(torch.float64)
        worst = torch.maximum(worst, out.balance.balance_error.abs().to(torch.float64))
    return torch.stack(thetas), torch.stack(applied), solves / max(len(days), 1), worst


def adaptive_vs_fixed(
    soil: SoilParameters,
    stress: StressParameters,
    heads: Tensor,
    days: Sequence[DailyForcing],
    *,
    band: tuple[Tensor, Tensor] | None = None,
    grid: Grid | None = None,
    adaptive: SolverConfig | None = None,
) -> AccuracyResult:
    """The contract's measure: adaptive stepping against 48 fixed steps per day.

    Args:
        soil, stress: per-column parameters ``[C]``.
        heads: ``[C, N]`` initial heads.
        days: the forcing.
        band: ``(ν_lo, ν_hi)``: irrigate by the triggered rule (see :func:`run_days`); the
            schedule of the fixed run is replayed on the adaptive one.
        grid: the grid (default :class:`~scmarl.physics.grid.Grid`).
        adaptive: the adaptive configuration (default ``SolverConfig()``).

    Returns:
        :class:`AccuracyResult`.
    """
    grid = grid or Grid()
    fixed = RichardsSolver(grid, SolverConfig(time_stepping="fixed", hydraulics="closed_form"))
    ref, schedule, solves_f, _ = run_days(fixed, heads, soil, stress, days, band=band)
    ada_solver = RichardsSolver(grid, adaptive or SolverConfig())
    ada, _, solves_a, bal = run_days(ada_solver, heads, soil, stress, days, irrigation=schedule)
    return AccuracyResult((ada - ref).abs().amax(0), ref, solves_a, solves_f, bal, schedule)


def storm_days(n_storm: int = 30, n_dry: int = 60) -> list[DailyForcing]:
    """Storms that pond (:data:`STORM_MM` on days :data:`STORM_DAYS`), then a dry spell.

    Examples:
        >>> days = storm_days()
        >>> len(days), float(days[2].rain_mm), float(days[-1].et0_mm)
        (90, 350.0, 9.0)
    """
    days = []
    for d in range(n_storm + n_dry):
        rain = STORM_MM[STORM_DAYS.index(d)] if d in STORM_DAYS else 0.0
        et0 = STORM_ET0_MM if d < n_storm else STORM_DRY_ET0_MM
        days.append(DailyForcing(rain, 0.0, et0, STRESS_KC))
    return days


def hot_pulse_days(n_days: int, n_columns: int, seed: int = 0) -> list[DailyForcing]:
    """Hot days (ET0 uniform in :data:`HOT_ET0_MM`) with u_max pulses on random days, drawn
    per column (:data:`HOT_PULSE_PROBABILITY`); deterministic for a seed.

    Examples:
        >>> days = hot_pulse_days(5, 2, seed=1)
        >>> len(days), tuple(days[0].et0_mm.shape)
        (5, (2,))
        >>> all(10.0 <= float(v) <= 20.0 for d in days for v in d.et0_mm)
        True
    """
    g = torch.Generator().manual_seed(int(seed))
    lo, hi = HOT_ET0_MM
    et0 = lo + (hi - lo) * torch.rand(n_days, n_columns, generator=g, dtype=torch.float64)
    pulse = torch.rand(n_days, n_columns, generator=g, dtype=torch.float64)
    u = (pulse < HOT_PULSE_PROBABILITY).to(torch.float64) * U_MAX_MM
    return [DailyForcing(0.0, u[d], et0[d], STRESS_KC) for d in range(n_days)]


def dry_days(n_days: int = 60, et0_mm: float = DRY_ET0_MM) -> list[DailyForcing]:
    """``n_days`` without rain or irrigation at a constant ET0 (the dry-end drawdown).

    Examples:
        >>> len(dry_days()), float(dry_days()[0].et0_mm)
        (60, 5.0)
    """
    return [DailyForcing(0.0, 0.0, et0_mm, STRESS_KC)] * n_days
