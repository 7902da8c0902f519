"""A stochastic daily weather generator for 1 May – 30 Sep, batched and seeded (docs/model.md).

Model (one set of parameters per calendar month May..Sep where marked "per month"):

* **Rain occurrence**: a first-order two-state Markov chain, wet meaning rain ≥
  :data:`WET_DAY_THRESHOLD_MM` (1 mm). Per month: P(wet | dry yesterday) and P(wet | wet
  yesterday); a day's transition uses the month of that day. The first day is wet with the
  chain's stationary probability for its month.
* **Rain amount** on a wet day: ``threshold + Gamma(shape, scale)`` per month. Rain below the
  threshold (trace days) is not generated; its monthly volume is added to the wet-day mean by
  enlarging the gamma scale, so monthly totals are kept.
* **Temperature**: ``T = a0 + Σ_k [a_k cos(kω d) + b_k sin(kω d)] + δ_wet · wet + r``, with d the
  day of year, ω = 2π/365.25, and r an AR(1) anomaly ``r_t = φ r_{t−1} + σ ε_t`` started from
  its stationary distribution.
* **ET0**: ``ET0 = c0 + c_wet · wet + c_T · T + c_cos cos(ω d) + c_sin sin(ω d) + σ_{wet/dry} ε``,
  clipped at 0 (the seasonal terms stand in for the radiation cycle, which peaks before the
  temperature cycle).

:func:`fit_weather_generator` estimates every parameter from a list of
:class:`~scmarl.weather.series.WeatherSeries` (transition counts, moments of wet-day amounts,
least squares, lag-1 autocorrelation). ``scripts/fit_weather_generator.py`` runs it on the
training seasons only and prints the result, committed as
:data:`scmarl.weather.lethbridge_generator_params.LETHBRIDGE_GENERATOR_PARAMS`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import date, timedelta
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from scmarl import rng
from scmarl.weather.generator_params import WET_DAY_THRESHOLD_MM, WeatherGeneratorParams
from scmarl.weather.lethbridge_generator_params import LETHBRIDGE_GENERATOR_PARAMS
from scmarl.weather.series import WeatherSeries

#: Months modelled (May..Sep).
GENERATOR_MONTHS = (5, 6, 7, 8, 9)
#: First day (month, day) and length of a generated season.
GENERATOR_SEASON_START = (5, 1)
GENERATOR_SEASON_DAYS = 153
#: Year used for the calendar of generated seasons (non-leap: 1 May is day 121).
GENERATOR_CALENDAR_YEAR = 2001
#: Number of temperature harmonics fitted.
TEMPERATURE_HARMONICS = 2
#: Angular frequency of the annual cycle [rad/day].
ANNUAL_OMEGA = 2.0 * math.pi / 365.25


class GeneratedSeasons(NamedTuple):
    """Generated seasons, each tensor ``[n_seasons, n_days]``.

    Attributes:
        tavg_c: daily mean temperature [°C].
        precip_mm: rain [mm/day].
        et0_mm: reference ET [mm/day].
        wet: wet-day indicator (bool).
        day_of_year: calendar day of year (int64), the same for every season.
    """

    tavg_c: Tensor
    precip_mm: Tensor
    et0_mm: Tensor
    wet: Tensor
    day_of_year: Tensor


def season_calendar(
    start: tuple[int, int] = GENERATOR_SEASON_START,
    n_days: int = GENERATOR_SEASON_DAYS,
    year: int = GENERATOR_CALENDAR_YEAR,
) -> list[date]:
    """The dates of a generated season (non-leap calendar year by default)."""
    first = date(year, *start)
    return [first + timedelta(days=i) for i in range(n_days)]


def _harmonic_design(doy: np.ndarray, n_harmonics: int) -> np.ndarray:
    cols = [np.ones_like(doy, dtype=np.float64)]
    for k in range(1, n_harmonics + 1):
        cols += [np.cos(k * ANNUAL_OMEGA * doy), np.sin(k * ANNUAL_OMEGA * doy)]
    return np.stack(cols, axis=-1)


class WeatherGenerator:
    """Draws many 1 May – 30 Sep seasons at once.

    Args:
        params: model parameters; default the Lethbridge fit
            (:data:`~scmarl.weather.lethbridge_generator_params.LETHBRIDGE_GENERATOR_PARAMS`).
        n_days: season length (default 153: 1 May – 30 Sep).

    Examples:
        >>> gen = WeatherGenerator()
        >>> s = gen.sample(4, torch.Generator().manual_seed(0))
        >>> s.precip_mm.shape, s.precip_mm.dtype, bool((s.et0_mm >= 0).all())
        (torch.Size([4, 153]), torch.float64, True)
        >>> int(s.day_of_year[0, 0]), int(s.day_of_year[0, -1])
        (121, 273)
    """

    def __init__(
        self, params: WeatherGeneratorParams | None = None, n_days: int = GENERATOR_SEASON_DAYS
    ):
        if params is None:
            params = LETHBRIDGE_GENERATOR_PARAMS
        self.params = params
        dates = season_calendar(n_days=n_days)
        missing = sorted({d.month for d in dates} - set(params.months))
        if missing:
            raise ValueError(f"parameters lack months {missing} needed by a {n_days}-day season")
        self.n_days = n_days
        self._doy = np.array([d.timetuple().tm_yday for d in dates], dtype=np.float64)
        self._month_index = np.array([params.months.index(d.month) for d in dates])

    def sample(
        self,
        n_seasons: int,
        generator: torch.Generator | None = None,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
    ) -> GeneratedSeasons:
        """Draw ``n_seasons`` independent seasons.

        Args:
            n_seasons: number of seasons.
            generator: source of randomness (same seed → same seasons); ``None`` uses torch's
                global generator.
            dtype: floating dtype of the result.
            device: device of the result.
        """
        if int(n_seasons) != n_seasons or n_seasons < 1:
            raise ValueError(f"n_seasons must be a positive integer, got {n_seasons}")
        p = self.params
        n, nd = int(n_seasons), self.n_days
        f64 = torch.float64
        mi = torch.as_tensor(self._month_index)
        p01 = torch.tensor(p.p_wet_after_dry, dtype=f64)[mi]
        p11 = torch.tensor(p.p_wet_after_wet, dtype=f64)[mi]
        shape = torch.tensor(p.rain_gamma_shape, dtype=f64)[mi]
        scale = torch.tensor(p.rain_gamma_scale_mm, dtype=f64)[mi]
        doy = torch.as_tensor(self._doy, dtype=f64)

        # Draw order is fixed: occurrence, amounts, temperature, ET0.
        u = rng.rand((n, nd), generator)
        pi0 = p01[0] / (1.0 - p11[0] + p01[0])
        wet = torch.empty((n, nd), dtype=torch.bool)
        wet[:, 0] = u[:, 0] < pi0
        for t in range(1, nd):
            prob = torch.where(wet[:, t - 1], p11[t], p01[t])
            wet[:, t] = u[:, t] < prob
        amount = p.wet_threshold_mm + scale * rng.standard_gamma(shape.expand(n, nd), generator)
        precip = torch.where(wet, amount, torch.zeros_like(amount))

        design = torch.as_tensor(_harmonic_design(self._doy, len(p.temperature_mean_coeffs) // 2))
        t_mean = design @ torch.tensor(p.temperature_mean_coeffs, dtype=f64)
        eps = rng.randn((n, nd), generator)
        phi, sig = p.temperature_ar1, p.temperature_noise_std_c
        r = torch.empty((n, nd), dtype=f64)
        r[:, 0] = eps[:, 0] * sig / math.sqrt(1.0 - phi * phi)
        for t in range(1, nd):
            r[:, t] = phi * r[:, t - 1] + sig * eps[:, t]
        tavg = t_mean + p.temperature_wet_offset_c * wet.to(f64) + r

        c0, cw, ct, cc, cs = p.et0_coeffs
        et0_mean = (
            c0
            + cw * wet.to(f64)
            + ct * tavg
            + cc * torch.cos(ANNUAL_OMEGA * doy)
            + cs * torch.sin(ANNUAL_OMEGA * doy)
        )
        noise_sd = torch.where(wet, p.et0_noise_std_wet_mm, p.et0_noise_std_dry_mm)
        et0 = torch.clamp(et0_mean + noise_sd * rng.randn((n, nd), generator), min=0.0)

        to = {"dtype": dtype, "device": device}
        return GeneratedSeasons(
            tavg_c=tavg.to(**to),
            precip_mm=precip.to(**to),
            et0_mm=et0.to(**to),
            wet=wet.to(device=device),
            day_of_year=doy.to(torch.int64).expand(n, nd).to(device=device),
        )


def _stack(seasons: Sequence[WeatherSeries], months: Sequence[int]):
    """Per-day arrays of all seasons, with season boundaries and month labels."""
    if not seasons:
        raise ValueError("need at least one season to fit")
    rows = []
    for s in seasons:
        month = np.array([d.month for d in s.dates])
        keep = np.isin(month, months)
        if not keep.any():
            raise ValueError(f"{s!r} has no day in months {tuple(months)}")
        doy = s.day_of_year.astype(np.float64)
        rows.append((s.tavg_c[keep], s.precip_mm[keep], s.et0_mm[keep], month[keep], doy[keep]))
    return rows


def fit_weather_generator(
    seasons: Sequence[WeatherSeries],
    months: Sequence[int] = GENERATOR_MONTHS,
    wet_threshold_mm: float = WET_DAY_THRESHOLD_MM,
    n_harmonics: int = TEMPERATURE_HARMONICS,
    fitted_on: str = "",
) -> WeatherGeneratorParams:
    """Fit :class:`WeatherGeneratorParams` to observed seasons (NumPy; no randomness).

    Each season is used as a separate run of consecutive days (no transition or
    autocorrelation crosses two seasons).
    """
    months = tuple(int(m) for m in months)
    rows = _stack(seasons, months)
    n01 = np.zeros(len(months))
    n00 = np.zeros(len(months))
    n11 = np.zeros(len(months))
    n10 = np.zeros(len(months))
    excess = [[] for _ in months]
    rain_sum = np.zeros(len(months))
    wet_days = np.zeros(len(months))
    for _t, p, _e, month, _d in rows:
        wet = p >= wet_threshold_mm
        mi = np.array([months.index(m) for m in month])
        prev, cur, midx = wet[:-1], wet[1:], mi[1:]
        np.add.at(n01, midx[~prev & cur], 1)
        np.add.at(n00, midx[~prev & ~cur], 1)
        np.add.at(n11, midx[prev & cur], 1)
        np.add.at(n10, midx[prev & ~cur], 1)
        for k in range(len(months)):
            sel = mi == k
            excess[k].extend((p[sel & wet] - wet_threshold_mm).tolist())
            rain_sum[k] += p[sel].sum()
            wet_days[k] += (sel & wet).sum()
    if np.any(n01 + n00 == 0) or np.any(n11 + n10 == 0) or np.any(wet_days < 2):
        raise ValueError("too few days per month to fit the rain model")
    p01 = n01 / (n01 + n00)
    p11 = n11 / (n11 + n10)
    shape, scale = [], []
    for k in range(len(months)):
        x = np.asarray(excess[k])
        m, v = x.mean(), x.var(ddof=1)
        a = m * m / v
        # All rain of the month (trace days included) falls on wet days: keep monthly volume.
        mean_excess = rain_sum[k] / wet_days[k] - wet_threshold_mm
        shape.append(a)
        scale.append(mean_excess / a)

    t_all = np.concatenate([r[0] for r in rows])
    e_all = np.concatenate([r[2] for r in rows])
    wet_all = np.concatenate([(r[1] >= wet_threshold_mm).astype(np.float64) for r in rows])
    doy_all = np.concatenate([r[4] for r in rows])
    xt = np.column_stack([_harmonic_design(doy_all, n_harmonics), wet_all])
    beta_t, *_ = np.linalg.lstsq(xt, t_all, rcond=None)
    resid = t_all - xt @ beta_t
    num = den = 0.0
    start = 0
    for r in rows:
        seg = resid[start : start + r[0].size]
        start += r[0].size
        num += float(np.dot(seg[1:], seg[:-1]))
        den += float(np.dot(seg[:-1], seg[:-1]))
    phi = num / den
    innov_sd = float(np.std(resid)) * math.sqrt(max(1.0 - phi * phi, 0.0))

    xe = np.column_stack(
        [
            np.ones_like(t_all),
            wet_all,
            t_all,
            np.cos(ANNUAL_OMEGA * doy_all),
            np.sin(ANNUAL_OMEGA * doy_all),
        ]
    )
    beta_e, *_ = np.linalg.lstsq(xe, e_all, rcond=None)
    res_e = e_all - xe @ beta_e
    return WeatherGeneratorParams(
        months=months,
        p_wet_after_dry=tuple(p01.tolist()),
        p_wet_after_wet=tuple(p11.tolist()),
        rain_gamma_shape=tuple(float(a) for a in shape),
        rain_gamma_scale_mm=tuple(float(s) for s in scale),
        temperature_mean_coeffs=tuple(float(b) for b in beta_t[:-1]),
        temperature_wet_offset_c=float(beta_t[-1]),
        temperature_ar1=float(phi),
        temperature_noise_std_c=innov_sd,
        et0_coeffs=tuple(float(b) for b in beta_e),
        et0_noise_std_dry_mm=float(np.std(res_e[wet_all == 0])),
        et0_noise_std_wet_mm=float(np.std(res_e[wet_all == 1])),
        wet_threshold_mm=float(wet_threshold_mm),
        n_seasons_fitted=len(seasons),
        fitted_on=fitted_on,
    )


@dataclass(frozen=True)
class WeatherStatistics:
    """Summary statistics of a set of seasons (compared by the fitting script and tests).

    Attributes:
        months: the months of the per-month entries.
        rain_total_mm: mean rain total over the whole season [mm].
        wet_day_frequency: per month, fraction of days with rain ≥ the wet threshold.
        et0_mean_mm: per month, mean ET0 [mm/day].
        tavg_mean_c: per month, mean daily mean temperature [°C].
        n_seasons: number of seasons summarised.
    """

    months: tuple[int, ...]
    rain_total_mm: float
    wet_day_frequency: tuple[float, ...]
    et0_mean_mm: tuple[float, ...]
    tavg_mean_c: tuple[float, ...]
    n_seasons: int

    def rows(self) -> list[tuple[str, float]]:
        """(label, value) pairs in table order."""
        names = {5: "May", 6: "Jun", 7: "Jul", 8: "Aug", 9: "Sep"}
        out = [("May-Sep rain total [mm]", self.rain_total_mm)]
        for label, vals in (
            ("wet-day (>=1 mm) frequency", self.wet_day_frequency),
            ("mean ET0 [mm/d]", self.et0_mean_mm),
            ("mean temperature [C]", self.tavg_mean_c),
        ):
            out += [
                (f"{label} {names.get(m, m)}", v) for m, v in zip(self.months, vals, strict=True)
            ]
        return out


def weather_statistics(
    precip_mm: np.ndarray | Tensor,
    et0_mm: np.ndarray | Tensor,
    tavg_c: np.ndarray | Tensor,
    month_of_day: Sequence[int],
    months: Sequence[int] = GENERATOR_MONTHS,
    wet_threshold_mm: float = WET_DAY_THRESHOLD_MM,
) -> WeatherStatistics:
    """Statistics of seasons given as ``[n_seasons, n_days]`` arrays sharing one calendar."""
    p, e, t = (
        np.asarray(torch.as_tensor(x).cpu(), dtype=np.float64) for x in (precip_mm, et0_mm, tavg_c)
    )
    month = np.asarray(month_of_day)
    if p.ndim != 2 or p.shape != e.shape or p.shape != t.shape or p.shape[1] != month.size:
        raise ValueError("precip, et0 and tavg must be [n_seasons, n_days] matching month_of_day")
    sel = [month == m for m in months]
    return WeatherStatistics(
        months=tuple(months),
        rain_total_mm=float(p[:, np.isin(month, months)].sum(1).mean()),
        wet_day_frequency=tuple(float((p[:, s] >= wet_threshold_mm).mean()) for s in sel),
        et0_mean_mm=tuple(float(e[:, s].mean()) for s in sel),
        tavg_mean_c=tuple(float(t[:, s].mean()) for s in sel),
        n_seasons=p.shape[0],
    )


def observed_statistics(seasons: Sequence[WeatherSeries], **kwargs) -> WeatherStatistics:
    """:func:`weather_statistics` of observed seasons (all must share one calendar span)."""
    spans = {(s.start.month, s.start.day, len(s)) for s in seasons}
    if len(spans) != 1:
        raise ValueError(f"seasons must share start day and length, got {sorted(spans)}")
    month = [d.month for d in seasons[0].dates]
    return weather_statistics(
        np.stack([s.precip_mm for s in seasons]),
        np.stack([s.et0_mm for s in seasons]),
        np.stack([s.tavg_c for s in seasons]),
        month,
        **kwargs,
    )


def generated_statistics(seasons: GeneratedSeasons, **kwargs) -> WeatherStatistics:
    """:func:`weather_statistics` of generated seasons."""
    n_days = seasons.precip_mm.shape[-1]
    month = [d.month for d in season_calendar(n_days=n_days)]
    return weather_statistics(seasons.precip_mm, seasons.et0_mm, seasons.tavg_c, month, **kwargs)


def comparison_table(observed: WeatherStatistics, generated: WeatherStatistics) -> str:
    """A text table: statistic, observed, generated, relative error."""
    lines = [
        f"{'statistic':<34} {'observed':>10} {'generated':>10} {'rel. err':>9}",
        "-" * 66,
    ]
    for (label, o), (_, g) in zip(observed.rows(), generated.rows(), strict=True):
        rel = (g - o) / abs(o) if o != 0 else float("nan")
        lines.append(f"{label:<34} {o:>10.3f} {g:>10.3f} {rel:>+9.1%}")
    lines.append(
        f"(observed: {observed.n_seasons} seasons; generated: {generated.n_seasons} seasons)"
    )
    return "\n".join(lines)


def max_relative_error(observed: WeatherStatistics, generated: WeatherStatistics) -> float:
    """Largest |generated − observed| / |observed| over all table rows."""
    return max(
        abs(g - o) / abs(o)
        for (_, o), (_, g) in zip(observed.rows(), generated.rows(), strict=True)
    )
