"""Season outputs: ``metrics.json``, ``schedule.csv``, ``metrics_table.csv``/``.md``,
``timing.json`` and a figure like the paper's Figs 8–9 (one row per zone, one column per
scheduler: true and estimated θ_RZ with the target band shaded, irrigation and rain bars on a
second axis).

``metrics.json`` and ``schedule.csv`` hold only what the seasons computed, so the same command
and seeds give byte-identical files; the wall-clock times go to ``timing.json``."""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from scmarl.evaluation.metrics import SUMMARY_KEYS, season_metrics, summarize
from scmarl.io import atomic_save_figure

#: File names written by :func:`write_outputs`.
METRICS_FILE = "metrics.json"
SCHEDULE_FILE = "schedule.csv"
TABLE_CSV_FILE = "metrics_table.csv"
TABLE_MD_FILE = "metrics_table.md"
FIGURE_FILE = "season.png"
#: Wall-clock seconds of every season, scheduler → one value per seed (not in ``metrics.json``).
TIMING_FILE = "timing.json"
#: Figure resolution [dots per inch] and size per panel [inches].
FIGURE_DPI = 120
PANEL_SIZE_IN = (6.0, 2.6)
#: Space reserved above the panels for the shared legend [inches].
LEGEND_HEIGHT_IN = 0.35
#: Most zone rows in the season figure; a larger field shows this many, evenly spaced (first and
#: last included), and says so. Shared axes make drawing quadratic in the panels: 500 zones took
#: over 12 minutes to draw, while ``schedule.csv`` and ``metrics.json`` hold every zone anyway.
MAX_FIGURE_ZONES = 12


def figure_zones(n_zones: int, most: int = MAX_FIGURE_ZONES) -> list[int]:
    """Indices of the zones the season figure shows: all, or ``most`` evenly spaced.

    Examples:
        >>> figure_zones(3)
        [0, 1, 2]
        >>> figure_zones(500, most=4)
        [0, 166, 333, 499]
    """
    if n_zones <= most:
        return list(range(n_zones))
    return sorted({round(k * (n_zones - 1) / (most - 1)) for k in range(most)})


def _group(results) -> dict[str, list]:
    """Normalise a result, a list of results or a mapping name → result(s)."""
    from scmarl.evaluation.season import SeasonResult

    if isinstance(results, SeasonResult):
        results = [results]
    if isinstance(results, Mapping):
        items = {k: [v] if isinstance(v, SeasonResult) else list(v) for k, v in results.items()}
    else:
        items = {}
        for r in results:
            items.setdefault(r.scheduler, []).append(r)
    if not items or any(not v for v in items.values()):
        raise ValueError("write_outputs needs at least one SeasonResult per scheduler")
    return items


def write_outputs(results, out_dir: str | Path, *, figure: bool = True) -> dict[str, Path]:
    """Write metrics, schedule, table and figure for one or several schedulers.

    Args:
        results: a :class:`SeasonResult`, a sequence of them, or a mapping scheduler name →
            result or list of results (seeds). With several seeds the schedule and the figure
            show the first; ``metrics.json`` holds every seed and the mean/std summary.
        out_dir: folder (created if missing).
        figure: also write the PNG.

    Returns:
        name → path of each file written.
    """
    groups = _group(results)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    per = {k: [season_metrics(r) for r in v] for k, v in groups.items()}
    doc = {k: {"seeds": v, "summary": summarize(v)} for k, v in per.items()}
    paths = {"metrics": out / METRICS_FILE}
    paths["metrics"].write_text(json.dumps(doc, indent=2, allow_nan=False))
    paths["timing"] = out / TIMING_FILE
    timing = {k: {"wall_s": [float(r.wall_s) for r in v]} for k, v in groups.items()}
    paths["timing"].write_text(json.dumps(timing, indent=2))
    paths["schedule"] = out / SCHEDULE_FILE
    _write_schedule({k: v[0] for k, v in groups.items()}, paths["schedule"])
    rows = _table_rows(per)
    paths["table_csv"] = out / TABLE_CSV_FILE
    with paths["table_csv"].open("w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["metric", *per])
        wr.writerows(rows)
    paths["table_md"] = out / TABLE_MD_FILE
    lines = ["| metric | " + " | ".join(per) + " |", "|---" * (len(per) + 1) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    paths["table_md"].write_text("\n".join(lines) + "\n")
    if figure:
        paths["figure"] = out / FIGURE_FILE
        plot_seasons({k: v[0] for k, v in groups.items()}, paths["figure"])
    return paths


def _fmt(vals: list) -> str:
    if any(v is None for v in vals):
        return "n/a"
    a = np.asarray(vals, dtype=np.float64)
    if len(vals) == 1:
        return f"{a[0]:.4g}"
    return f"{a.mean():.4g} ± {a.std():.2g}"


def _table_rows(per: Mapping[str, list[dict[str, Any]]]) -> list[list[str]]:
    first = next(iter(per.values()))[0]
    rows = []
    for key in SUMMARY_KEYS:
        v0 = first[key]
        if isinstance(v0, list):
            for z, zone in enumerate(first["zones"]):
                rows.append(
                    [f"{key}[{zone}]"]
                    + [_fmt([m[key][z] if m[key] else None for m in ms]) for ms in per.values()]
                )
        else:
            rows.append([key] + [_fmt([m[key] for m in ms]) for ms in per.values()])
    return rows


def _write_schedule(results: Mapping[str, Any], path: Path) -> None:
    names = list(results)
    first = results[names[0]]
    for r in results.values():
        if r.dates != first.dates:
            raise ValueError("all results in one schedule.csv must cover the same dates")
    single = len(names) == 1
    header = ["date"]
    for n in names:
        p = "" if single else f"{n}_"
        header += [f"{p}decision"] + [f"{p}{z}_mm" for z in results[n].field.zone_names]
    with path.open("w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(header)
        for t, d in enumerate(first.dates):
            row = [d.isoformat()]
            for n in names:
                r = results[n]
                row += [int(r.decision[t])] + [f"{u:.4f}" for u in r.irrigation_mm[t]]
            wr.writerow(row)


def plot_seasons(results: Mapping[str, Any] | Sequence[Any], path: str | Path) -> Path:
    """The Figs 8–9 style figure: rows = zones, columns = schedulers (Agg backend).

    A field of more than :data:`MAX_FIGURE_ZONES` zones shows that many (:func:`figure_zones`).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.dates as mdates
    import matplotlib.pyplot as plt

    if not isinstance(results, Mapping):
        results = {r.scheduler: r for r in results}
    names = list(results)
    f0 = results[names[0]].field
    shown = figure_zones(f0.n_zones)
    m = len(shown)
    fig, axes = plt.subplots(
        m,
        len(names),
        figsize=(PANEL_SIZE_IN[0] * len(names), PANEL_SIZE_IN[1] * m),
        sharex=True,
        squeeze=False,
    )
    lo, hi = (t.numpy() for t in f0.band())
    bar_max = max(
        max(float(r.irrigation_mm.max()), float(r.rain_mm.max())) for r in results.values()
    )
    for j, name in enumerate(names):
        r = results[name]
        x = np.array(r.dates, dtype="datetime64[D]")
        for row, i in enumerate(shown):
            ax = axes[row][j]
            bx = ax.twinx()
            bx.bar(x, r.rain_mm, width=0.9, color="0.6", alpha=0.6, label="rain")
            bx.bar(
                x, r.irrigation_mm[:, i], width=0.9, color="tab:blue", alpha=0.7, label="irrigation"
            )
            bx.set_ylim(0, 3.0 * max(bar_max, 1.0))
            bx.set_ylabel("mm/day", fontsize=8)
            ax.set_zorder(bx.get_zorder() + 1)
            ax.patch.set_visible(False)
            ax.axhspan(lo[i], hi[i], color="tab:green", alpha=0.15, label="target band")
            ax.plot(x, r.theta_rz_true[:, i], color="k", lw=1.4, label="true θ_RZ")
            ax.plot(
                x,
                r.theta_rz_est[:, i],
                color="tab:red",
                lw=1.0,
                ls="--",
                label=f"estimated θ_RZ ({r.estimator})",
            )
            ax.set_ylabel(f"{f0.zone_names[i]} θ_RZ [-]")
            if row == 0:
                ax.set_title(name)
            if row == 0 and j == 0:
                h1, l1 = ax.get_legend_handles_labels()
                h2, l2 = bx.get_legend_handles_labels()
                handles, labels = h1 + h2, l1 + l2
        axes[-1][j].xaxis.set_major_formatter(mdates.DateFormatter("%d %b"))
    fig.autofmt_xdate()
    top = 1.0 - LEGEND_HEIGHT_IN / fig.get_figheight()
    fig.legend(handles, labels, loc="upper center", ncol=5, fontsize=8, frameon=False)
    if m < f0.n_zones:
        note = f"{m} of {f0.n_zones} zones shown, evenly spaced; schedule.csv holds every zone"
        fig.text(0.5, 0.0, note, ha="center", va="bottom", fontsize=8)
    fig.tight_layout(rect=(0.0, 0.02 if m < f0.n_zones else 0.0, 1.0, top))
    return atomic_save_figure(fig, path, dpi=FIGURE_DPI)
