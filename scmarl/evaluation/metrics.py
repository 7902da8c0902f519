"""Season metrics (docs/evaluation.md; paper Tables 1–4 and Appendix C).

All quantities are computed from a :class:`~scmarl.evaluation.season.SeasonResult`, with the
*true* end-of-day θ_RZ of the actual field unless named otherwise. Names carry their units and
conventions:

* irrigation: ``irrigation_per_zone_mm`` / ``_m`` (seasonal depth of each zone),
  ``irrigation_total_sum_zones_m`` / ``_mm`` (the paper's tables: the zones' depths summed),
  ``irrigation_mean_depth_m`` / ``_mm`` (area-weighted mean depth, the physical field depth);
* ``irrigation_events``: days with c = 1; ``irrigation_events_per_zone``: days with u_i > 0;
* yield (FAO-33 via :func:`scmarl.crop.season_yield`): per zone and area-weighted field mean;
* ``iwue_paper_kg_m3`` = field yield / irrigation_total_sum_zones_m, ``iwue_physical_kg_m3`` =
  field yield / irrigation_mean_depth_m (``None`` for a season without irrigation, never NaN);
* band: ``days_inside/below/above`` per zone, ``max_consecutive_days_below`` per zone and
  ``band_violation_integral`` = Σ_days [(ν_lo − θ_RZ)⁺ + (θ_RZ − ν_hi)⁺] per zone, in θ·day;
* water balance of the actual field: seasonal totals per zone [mm] (``water_balance_mm``);
* estimation: ``ekf_rmse_theta_rz`` per zone and overall (end-of-day estimate vs truth).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
import torch

from scmarl.crop.yield_model import season_yield
from scmarl.physics.units import MM_PER_M


class BandCounts(NamedTuple):
    """Days inside / below / above the band per zone, and the violation integral."""

    inside: np.ndarray
    below: np.ndarray
    above: np.ndarray
    max_consecutive_below: np.ndarray
    violation_integral: np.ndarray


def band_counts(theta_rz: np.ndarray, nu_lo: np.ndarray, nu_hi: np.ndarray) -> BandCounts:
    """Band statistics of ``theta_rz [T, M]`` (θ = ν exactly counts as inside).

    Examples:
        >>> th = np.array([[0.19], [0.25], [0.30], [0.18], [0.17]])
        >>> b = band_counts(th, np.array([0.2]), np.array([0.28]))
        >>> b.inside.tolist(), b.below.tolist(), b.above.tolist(), b.max_consecutive_below.tolist()
        ([1], [3], [1], [2])
        >>> [round(v, 4) for v in b.violation_integral.tolist()]
        [0.08]
    """
    below = theta_rz < nu_lo
    above = theta_rz > nu_hi
    inside = ~below & ~above
    run = np.zeros(theta_rz.shape[1], dtype=np.int64)
    best = np.zeros_like(run)
    for row in below:
        run = np.where(row, run + 1, 0)
        best = np.maximum(best, run)
    viol = np.clip(nu_lo - theta_rz, 0, None) + np.clip(theta_rz - nu_hi, 0, None)
    return BandCounts(
        inside.sum(0), below.sum(0), above.sum(0), best, viol.sum(0).astype(np.float64)
    )


def _f(x) -> Any:
    """JSON-safe floats (lists for arrays); non-finite values become ``None``."""
    if x is None:
        return None
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    a = np.asarray(x)
    if a.ndim == 0:
        v = a.item()
        if isinstance(v, bool | np.bool_):
            return bool(v)
        if isinstance(v, int | np.integer):
            return int(v)
        return float(v) if math.isfinite(v) else None
    return [_f(v) for v in a]


def season_metrics(result) -> dict[str, Any]:
    """All metrics of one season (docs/evaluation.md), JSON-ready (floats, lists, ``None``).

    Args:
        result: a :class:`~scmarl.evaluation.season.SeasonResult`.

    Examples:
        >>> from datetime import date, timedelta
        >>> from scmarl.field import Field
        >>> from scmarl.evaluation.season import SeasonResult
        >>> f = Field.lethbridge(); T = 4
        >>> th = np.full((T, 3), 0.25)
        >>> irr = np.zeros((T, 3)); irr[1] = [10.0, 20.0, 30.0]
        >>> r = SeasonResult("x", f, tuple(date(2022, 5, 15) + timedelta(i) for i in range(T)),
        ...                  irr.any(1), irr, th, th, np.zeros(T), np.full(T, 5.0), np.ones(T))
        >>> m = season_metrics(r)
        >>> m["irrigation_total_sum_zones_mm"], round(m["irrigation_mean_depth_mm"], 9)
        (60.0, 20.0)
        >>> m["irrigation_events"], m["irrigation_per_zone_mm"]
        (1, [10.0, 20.0, 30.0])
        >>> m["yield_field_kg_m2"], round(m["iwue_paper_kg_m3"], 4)
        (0.88, 14.6667)
    """
    f = result.field
    lo, hi = (t.numpy() for t in f.band())
    w = f.area_weights
    th_true = result.theta_rz_true
    irr = result.irrigation_mm
    sy = season_yield(
        torch.as_tensor(th_true),
        torch.as_tensor(result.kc),
        torch.as_tensor(result.et0_mm),
        f.stress_parameters(),
        w,
        torch.as_tensor(irr),
    )
    per_zone_mm = irr.sum(0)
    bc = band_counts(th_true, lo, hi)
    err = result.theta_rz_est - th_true
    rmse_zone = np.sqrt((err**2).mean(0))
    balance = {k: _f(v.sum(0)) for k, v in result.balance.items()}
    if result.balance:
        balance["rain"] = _f(np.full(f.n_zones, result.rain_mm.sum()))
        balance["irrigation"] = _f(per_zone_mm)
    return {
        "scheduler": result.scheduler,
        "estimator": result.estimator,
        "seed": result.seed,
        "training_run": getattr(result, "training_run", None),
        "weather_source": result.weather_source,
        "zones": list(f.zone_names),
        "first_day": result.dates[0].isoformat(),
        "last_day": result.dates[-1].isoformat(),
        "n_days": result.n_days,
        "irrigation_per_zone_mm": _f(per_zone_mm),
        "irrigation_per_zone_m": _f(per_zone_mm / MM_PER_M),
        "irrigation_total_sum_zones_mm": _f(per_zone_mm.sum()),
        "irrigation_total_sum_zones_m": _f(per_zone_mm.sum() / MM_PER_M),
        "irrigation_mean_depth_mm": _f(float(sy.irrigation_mean_m) * MM_PER_M),
        "irrigation_mean_depth_m": _f(sy.irrigation_mean_m),
        "irrigation_events": int(result.decision.sum()),
        "irrigation_events_per_zone": _f((irr > 0).sum(0)),
        "et_m_mm": _f(sy.et_m_mm),
        "et_c_per_zone_mm": _f(sy.et_c_mm),
        "yield_per_zone_kg_m2": _f(sy.zone_yield),
        "yield_field_kg_m2": _f(sy.field_yield),
        "iwue_paper_kg_m3": _f(sy.iwue_paper),
        "iwue_physical_kg_m3": _f(sy.iwue_physical),
        "days_inside_band": _f(bc.inside),
        "days_below_band": _f(bc.below),
        "days_above_band": _f(bc.above),
        "max_consecutive_days_below": _f(bc.max_consecutive_below),
        "band_violation_integral": _f(bc.violation_integral),
        "band_violation_integral_total": _f(bc.violation_integral.sum()),
        "water_balance_mm": balance,
        "ekf_rmse_theta_rz": _f(rmse_zone),
        "ekf_rmse_theta_rz_all": _f(np.sqrt((err**2).mean())),
    }


#: Scalar metrics tabulated by :func:`summarize` (name → how a per-zone list is reduced).
SUMMARY_KEYS = (
    "irrigation_total_sum_zones_m",
    "irrigation_mean_depth_m",
    "irrigation_events",
    "yield_field_kg_m2",
    "iwue_paper_kg_m3",
    "iwue_physical_kg_m3",
    "days_below_band",
    "days_above_band",
    "band_violation_integral_total",
    "ekf_rmse_theta_rz_all",
)


def summarize(metrics: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Mean and (population) std over seeds of every numeric metric (per-zone lists element-wise);
    a metric that is ``None`` in any seed gives ``None``.

    Examples:
        >>> summarize([{"a": 1.0, "b": [1, 3]}, {"a": 3.0, "b": [3, 5]}])
        {'a': {'mean': 2.0, 'std': 1.0}, 'b': {'mean': [2.0, 4.0], 'std': [1.0, 1.0]}}
    """
    out: dict[str, Any] = {}
    for key in metrics[0]:
        vals = [m.get(key) for m in metrics]
        if any(v is None for v in vals):
            out[key] = None if all(v is None for v in vals) else {"mean": None, "std": None}
            continue
        try:
            a = np.asarray(vals, dtype=np.float64)
        except (TypeError, ValueError):
            continue
        if a.dtype.kind != "f" or not np.isfinite(a).all():
            continue
        out[key] = {"mean": _f(a.mean(0)), "std": _f(a.std(0))}
    return out
