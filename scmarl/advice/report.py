"""The advice for people: one table on the terminal and a figure (θ_RZ history and projection
against the band, and the estimated profile, per zone), and the season so far from the store."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import date, timedelta
from pathlib import Path

import numpy as np

from scmarl.advice.advisor import Advice
from scmarl.evaluation.outputs import figure_zones


@dataclass(frozen=True)
class SeasonSoFar:
    """The stored days of a field up to a day (the latest version of each).

    Attributes:
        dates: the advised days ``[D]``.
        theta_rz: the morning estimate of each day ``[D, M]``.
        theta_rz_std: its standard deviation ``[D, M]``.
        amounts_mm: the advised amounts ``[D, M]``.
        irrigate: the decisions ``[D]``.
        band_lo, band_hi: the bands ``[M]``.
        zone_names: the zones.
    """

    dates: tuple[date, ...]
    theta_rz: np.ndarray
    theta_rz_std: np.ndarray
    amounts_mm: np.ndarray
    irrigate: np.ndarray
    band_lo: np.ndarray
    band_hi: np.ndarray
    zone_names: tuple[str, ...]

    @classmethod
    def from_advice(cls, days: Sequence[Advice]) -> SeasonSoFar:
        """From the advice of each day, oldest first (at least one)."""
        last = days[-1]
        m = len(last.zone_names)

        def stack(name: str) -> np.ndarray:
            return np.array([getattr(a, name) for a in days], dtype=np.float64).reshape(-1, m)

        return cls(
            dates=tuple(a.day for a in days),
            theta_rz=stack("theta_rz"),
            theta_rz_std=stack("theta_rz_std"),
            amounts_mm=stack("amounts_mm"),
            irrigate=np.array([a.irrigate for a in days], dtype=bool),
            band_lo=np.asarray(last.band_lo),
            band_hi=np.asarray(last.band_hi),
            zone_names=tuple(last.zone_names),
        )

    def totals(self) -> dict[str, object]:
        """Water advised per zone [mm], irrigation events, and days out of band per zone
        (a morning estimate below or above the band)."""
        below = (self.theta_rz < self.band_lo).sum(0)
        above = (self.theta_rz > self.band_hi).sum(0)
        return {
            "days": len(self.dates),
            "events": int(self.irrigate.sum()),
            "water_mm": dict(zip(self.zone_names, self.amounts_mm.sum(0).tolist(), strict=True)),
            "days_below_band": dict(zip(self.zone_names, below.tolist(), strict=True)),
            "days_above_band": dict(zip(self.zone_names, above.tolist(), strict=True)),
        }


def format_advice(advice: Advice) -> str:
    """The advice as a table with its reasons (for the terminal).

    Examples:
        >>> from scmarl.advice.advisor import Advisor
        >>> from scmarl.evaluation.season import load_evaluation_weather
        >>> from scmarl.field import Field
        >>> from scmarl.schedulers import TriggeredScheduler
        >>> a = Advisor(Field.lethbridge(), TriggeredScheduler()).advise(
        ...     date(2022, 5, 20), load_evaluation_weather())
        >>> print(format_advice(a).splitlines()[0])
        field 'field' (3 zones), 2022-05-20, scheduler triggered: no irrigation today
    """
    p = advice.projection
    what = "IRRIGATE today" if advice.irrigate else "no irrigation today"
    m = len(advice.zone_names)
    where = f"field {advice.field_name!r} ({m} zones), {advice.day}"
    lines = [f"{where}, scheduler {advice.scheduler}: {what}"]
    w = advice.weather
    lines.append(
        f"today's weather: rain {w['rain_mm']:.1f} mm, ET0 {w['et0_mm']:.2f} mm, Kc {w['kc']:.3f}"
        + (f"; forecast issued {w['forecast_issued']}" if w.get("forecast_issued") else "")
    )
    head = (
        "zone",
        "θ_RZ",
        "± sd",
        "band",
        "advice [mm]",
        f"min θ_RZ {len(p.dates)} d: with",
        "without",
    )
    rows = []
    for i, z in enumerate(advice.zone_names):
        rows.append(
            (
                z,
                f"{advice.theta_rz[i]:.3f}",
                f"{advice.theta_rz_std[i]:.3f}",
                f"{advice.band_lo[i]:.3f}–{advice.band_hi[i]:.3f}",
                f"{advice.amounts_mm[i]:.1f}",
                f"{p.with_advice[:, i].min():.3f}",
                f"{p.without_advice[:, i].min():.3f}",
            )
        )
    widths = [max(len(r[k]) for r in [head, *rows]) for k in range(len(head))]
    for r in [head, *rows]:
        lines.append("  ".join(c.ljust(widths[k]) for k, c in enumerate(r)).rstrip())
    lines += [f"- {r}" for r in advice.reasons[1:]]
    wu = advice.warm_up
    src = sorted(set(p.weather_source) - {"observed"})
    lines.append(
        f"EKF: from {wu.season_start}"
        + (f", resumed from the stored {wu.resumed_from}" if wu.resumed_from else "")
        + f"; {wu.days} day(s) advanced now; {wu.reading_days} day(s) with readings, "
        f"{wu.gap_cells} missing zone-day(s); projection weather: observed today"
        + (f", then {' and '.join(src)}" if src else "")
    )
    if advice.version is not None:
        lines.append(
            f"stored: version {advice.version} of {advice.day}"
            + (" (new)" if advice.stored_new else " (the same inputs as before: nothing written)")
        )
    return "\n".join(lines)


def advice_figure(advice: Advice, season: SeasonSoFar | None = None):
    """The figure: per zone, θ_RZ so far and over the projection against the band (left) and
    the estimated θ profile with its ±1 sd (right); a large field shows
    :data:`~scmarl.evaluation.outputs.MAX_FIGURE_ZONES` zones, evenly spaced."""
    from matplotlib.figure import Figure  # not pyplot: no global state, safe in a server thread

    shown = figure_zones(len(advice.zone_names))
    m = len(shown)
    fig = Figure(figsize=(10, 2.4 * m + 0.6))
    axes = fig.subplots(m, 2, squeeze=False, gridspec_kw={"width_ratios": [3, 1]})
    p = advice.projection
    for row, i in enumerate(shown):
        z = advice.zone_names[i]
        ax, axp = axes[row]
        ax.axhspan(
            advice.band_lo[i], advice.band_hi[i], color="tab:green", alpha=0.12, label="band"
        )
        hist = _estimates(advice, season, i)
        if hist:
            days = sorted(hist)
            mean = np.array([hist[d][0] for d in days])
            sd = np.array([hist[d][1] for d in days])
            ax.plot(days, mean, color="k", lw=1.2, label="estimate so far")
            ax.fill_between(days, mean - sd, mean + sd, color="k", alpha=0.15, lw=0)
        if season is not None:
            wet = [d for d, c in zip(season.dates, season.amounts_mm[:, i] > 0, strict=True) if c]
            if wet:
                ax.plot(
                    wet,
                    [advice.band_hi[i]] * len(wet),
                    "v",
                    color="tab:blue",
                    ms=4,
                    label="irrigation advised",
                )
        ax.errorbar(
            [advice.day],
            [advice.theta_rz[i]],
            yerr=[advice.theta_rz_std[i]],
            fmt="o",
            color="k",
            ms=4,
        )
        # Day k's end-of-day value is the next morning's, drawn from this morning's estimate.
        t = [advice.day] + [d + timedelta(days=1) for d in p.dates]

        def line(values: np.ndarray, i: int = i) -> list[float]:
            return [float(advice.theta_rz[i]), *values[:, i].tolist()]

        ax.plot(t, line(p.with_advice), color="tab:blue", label="with today's advice")
        ax.plot(t, line(p.without_advice), color="tab:red", ls="--", label="without")
        if p.with_plan is not None:
            ax.plot(t, line(p.with_plan), color="tab:purple", ls=":", label="scheduler's plan")
        ax.set_ylabel(f"{z}\nθ_RZ [m³/m³]")
        ax.grid(alpha=0.3)
        axp.plot(advice.theta_profile[i], advice.depths_m, color="k")
        axp.fill_betweenx(
            advice.depths_m,
            advice.theta_profile[i] - advice.theta_profile_std[i],
            advice.theta_profile[i] + advice.theta_profile_std[i],
            color="k",
            alpha=0.15,
            lw=0,
        )
        axp.axhline(advice.root_depth, color="tab:brown", lw=0.8, ls=":")
        axp.invert_yaxis()
        axp.set_xlabel("θ [m³/m³]")
        axp.set_ylabel("depth [m]")
        axp.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, ncol=3, loc="lower left")
    title = "irrigate" if advice.irrigate else "no irrigation"
    shown_note = (
        f"; {m} of {len(advice.zone_names)} zones shown" if m < len(advice.zone_names) else ""
    )
    fig.suptitle(f"{advice.field_name} — {advice.day}: {title} ({advice.scheduler}){shown_note}")
    fig.autofmt_xdate()
    fig.tight_layout()
    return fig


def _estimates(advice: Advice, season: SeasonSoFar | None, i: int) -> dict:
    """Morning → (θ_RZ, sd) of zone ``i``: this call's warm-up, and the stored days."""
    out = {}
    w = advice.warm_up
    if w.theta_rz is not None:
        for k, d in enumerate(w.dates):
            out[d] = (float(w.theta_rz[k, i]), float(w.theta_rz_std[k, i]))
    if season is not None:
        for k, d in enumerate(season.dates):
            out[d] = (float(season.theta_rz[k, i]), float(season.theta_rz_std[k, i]))
    return out


def save_advice_figure(advice: Advice, path: str | Path, season: SeasonSoFar | None = None) -> Path:
    """Draw :func:`advice_figure` into ``path`` (PNG, written atomically)."""
    from scmarl.io import atomic_write

    fig = advice_figure(advice, season)
    atomic_write(Path(path), lambda p: fig.savefig(p, dpi=110))
    return Path(path)
