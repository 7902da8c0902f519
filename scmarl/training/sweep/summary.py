"""The summary of a sweep: final rewards per configuration with t-intervals over seeds,
``sweep.json``, ``sweep.md``, the reward-curve figure and the tracker tables."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from scmarl.io import atomic_save_figure, atomic_write_text
from scmarl.training.sweep.runs import (
    FAILED,
    SKIPPED,
    TRAINED,
    RunOutcome,
    SweepResult,
    SweepRun,
    run_histories,
)

#: Summary files written into the sweep folder.
SUMMARY_JSON, SUMMARY_MD, SUMMARY_FIGURE = "sweep.json", "sweep.md", "sweep_rewards.png"


#: A run's final reward: the mean of its last this many updates' episode rewards.
FINAL_UPDATES = 5


#: Tables write numbers of at least this power of ten (or its inverse) as ``m.mmme{k}``.
SCIENTIFIC_EXPONENT = 3


#: Panels per row of ``sweep_rewards.png``.
FIGURE_COLUMNS = 4


#: Coverage of the intervals over seeds (Student t).
CONFIDENCE = 0.95


def t_interval(
    values: Iterable[float], confidence: float = CONFIDENCE
) -> tuple[float, float | None]:
    """Mean and half-width of the Student-t interval of the mean (``None`` for one value).

    ``half = t_{(1+confidence)/2, n-1} · s / √n`` with ``s`` the sample standard deviation.

    Examples:
        >>> mean, half = t_interval([1.0, 2.0, 3.0, 4.0, 5.0])
        >>> mean, round(half, 4)
        (3.0, 1.9632)
        >>> t_interval([7.0])
        (7.0, None)
    """
    import numpy as np
    from scipy import stats

    x = np.asarray(list(values), dtype=float)
    if x.size == 0:
        raise ValueError("no values")
    mean = float(x.mean())
    if x.size < 2:
        return mean, None
    q = float(stats.t.ppf(0.5 + confidence / 2, x.size - 1))
    return mean, q * float(x.std(ddof=1)) / math.sqrt(x.size)


def final_rewards(run: SweepRun, last: int = FINAL_UPDATES) -> dict[str, float]:
    """Group → mean episode reward of the run's last ``last`` updates (raw rewards)."""
    out = {}
    for group, rows in run_histories(run).items():
        tail = rows[-last:]
        out[group] = sum(r["reward"] for r in tail) / len(tail)
    return out


def summarize(outcomes: Sequence[RunOutcome], last: int = FINAL_UPDATES) -> list[dict[str, Any]]:
    """Per configuration (in plan order): seeds, final rewards (mean ± CI) and wall times."""
    configs: dict[str, dict[str, Any]] = {}
    for o in outcomes:
        c = configs.setdefault(
            o.run.tag,
            {
                "tag": o.run.tag,
                "algo": o.run.algo,
                "overrides": {k: _jsonable(v) for k, v in o.run.overrides.items()},
                "folder": str(o.run.run_dir.parent),
                "seeds": [],
                "failed_seeds": [],
                "_rewards": {},
                "_wall": [],
            },
        )
        if o.status == FAILED:
            c["failed_seeds"].append(o.run.seed)
            continue
        c["seeds"].append(o.run.seed)
        for group, value in final_rewards(o.run, last).items():
            c["_rewards"].setdefault(group, []).append(value)
        if o.wall_s is not None:
            c["_wall"].append(o.wall_s)
    out = []
    for c in configs.values():
        rewards = {}
        for group, values in c.pop("_rewards").items():
            mean, half = t_interval(values)
            rewards[group] = {"mean": mean, "ci95": half, "n": len(values), "values": values}
        wall = c.pop("_wall")
        c["n_seeds"] = len(c["seeds"])
        c["final_reward"] = rewards
        c["wall_s_per_run"] = {
            "mean": sum(wall) / len(wall) if wall else None,
            "values": wall,
        }
        out.append(c)
    return out


def _jsonable(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def write_summary(
    outcomes: Sequence[RunOutcome],
    out_dir: str | Path,
    *,
    wall_s: float | None = None,
    meta: Mapping[str, Any] | None = None,
) -> tuple[dict[str, Any], Path | None]:
    """Write ``sweep.json``, ``sweep.md`` and ``sweep_rewards.png`` into ``out_dir``.

    Returns:
        The ``sweep.json`` content and the figure (``None`` when no run finished).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    configs = summarize(outcomes)
    runs = [
        {
            "tag": o.run.tag,
            "seed": o.run.seed,
            "run_dir": str(o.run.run_dir),
            "status": o.status,
            "wall_s": o.wall_s,
            "resumed_from_update": o.resumed_from_update,
            **({"error": o.error, "traceback": o.traceback} if o.status == FAILED else {}),
        }
        for o in outcomes
    ]
    counts = {s: sum(o.status == s for o in outcomes) for s in (TRAINED, SKIPPED, FAILED)}
    summary = {
        **dict(meta or {}),
        "out_dir": str(out),
        "wall_s": wall_s,
        "final_updates": FINAL_UPDATES,
        "confidence": CONFIDENCE,
        "counts": counts,
        "configurations": configs,
        "runs": runs,
        "failed": [
            {
                "run": r["tag"] + "/" + Path(r["run_dir"]).name,
                "run_dir": r["run_dir"],
                "error": r["error"],
            }
            for r in runs
            if r["status"] == FAILED
        ],
    }
    atomic_write_text(out / SUMMARY_JSON, json.dumps(summary, indent=2, default=str) + "\n")
    atomic_write_text(out / SUMMARY_MD, format_markdown(summary))
    figure = None
    if any(o.status != FAILED for o in outcomes):
        figure = plot_sweep_rewards(outcomes, out / SUMMARY_FIGURE)
    return summary, figure


def format_interval(mean: float | None, half: float | None) -> str:
    """``mean ± half`` for a table, both in the mean's power of ten when it is large or small.

    Examples:
        >>> format_interval(-172200.0, 16100.0), format_interval(0.25, 0.031)
        ('-1.722e5 ± 0.161e5', '0.25 ± 0.031')
        >>> format_interval(3.0, None)
        '3'
        >>> format_interval(None, None)
        '–'
    """
    if mean is None:
        return "–"
    e = math.floor(math.log10(abs(mean))) if mean and math.isfinite(mean) else 0
    if abs(e) < SCIENTIFIC_EXPONENT:
        return f"{mean:.4g}" if half is None else f"{mean:.4g} ± {half:.2g}"
    text = f"{mean / 10**e:.3f}e{e}"
    return text if half is None else f"{text} ± {half / 10**e:.3f}e{e}"


def format_markdown(summary: Mapping[str, Any]) -> str:
    """``sweep.md``: one table row per configuration, then the failed runs."""
    configs = summary["configurations"]
    groups = list(dict.fromkeys(g for c in configs for g in c["final_reward"]))
    counts = summary["counts"]
    pct = round(100 * summary["confidence"])
    lines = [
        f"# Sweep `{summary['out_dir']}`",
        "",
        f"{len(summary['runs'])} runs: {counts[TRAINED]} trained now, {counts[SKIPPED]} skipped "
        f"(finished before), {counts[FAILED]} failed."
        + (f" Wall time of this sweep: {summary['wall_s']:.1f} s." if summary["wall_s"] else ""),
        "",
        f"Final reward of a run: the mean of `train/{{group}}/episode_reward` over its last "
        f"{summary['final_updates']} updates (raw rewards); mean ± {pct} % Student-t interval "
        "over the seeds (no interval for one seed). Wall time: mean over the seeds of the task "
        "that finished each run.",
        "",
        "| configuration | seeds | " + " | ".join(groups) + " | wall s / run |",
        "|---|---:|" + "---:|" * len(groups) + "---:|",
    ]
    for c in configs:
        cells = [
            format_interval(
                c["final_reward"].get(g, {}).get("mean"),
                c["final_reward"].get(g, {}).get("ci95"),
            )
            for g in groups
        ]
        wall = c["wall_s_per_run"]["mean"]
        seeds = str(c["n_seeds"]) + (
            f" ({len(c['failed_seeds'])} failed)" if c["failed_seeds"] else ""
        )
        lines.append(
            f"| `{c['tag']}` | {seeds} | "
            + " | ".join(cells)
            + f" | {'–' if wall is None else f'{wall:.1f}'} |"
        )
    if summary["failed"]:
        lines += ["", "## Failed runs", ""]
        lines += [f"- `{f['run']}` (`{f['run_dir']}`): {f['error']}" for f in summary["failed"]]
    lines += ["", f"Reward curves: `{SUMMARY_FIGURE}`; per-run details: `{SUMMARY_JSON}`.", ""]
    return "\n".join(lines)


def summary_table(summary: Mapping[str, Any]) -> tuple[list[str], list[list[Any]]]:
    """``sweep.json``'s configurations as one table for an experiment tracker: per
    configuration its tag, algorithm, seeds, failed seeds, final reward per group (mean and
    half-width of the interval) and the mean wall time per run.

    Examples:
        >>> summary = {"configurations": [{"tag": "scmarl", "algo": "scmarl", "n_seeds": 2,
        ...     "failed_seeds": [], "wall_s_per_run": {"mean": 3.0},
        ...     "final_reward": {"zone_1": {"mean": -5.0, "ci95": 1.0}}}]}
        >>> columns, rows = summary_table(summary)
        >>> columns[4:]
        ['zone_1/final_reward', 'zone_1/final_reward_ci95', 'wall_s_per_run']
        >>> rows
        [['scmarl', 'scmarl', 2, 0, -5.0, 1.0, 3.0]]
    """
    configs = summary["configurations"]
    groups = list(dict.fromkeys(g for c in configs for g in c["final_reward"]))
    columns = ["configuration", "algo", "seeds", "failed_seeds"]
    columns += [f"{g}/final_reward{s}" for g in groups for s in ("", "_ci95")]
    rows = []
    for c in configs:
        row = [c["tag"], c["algo"], c["n_seeds"], len(c["failed_seeds"])]
        for g in groups:
            r = c["final_reward"].get(g, {})
            row += [r.get("mean"), r.get("ci95")]
        rows.append([*row, c["wall_s_per_run"]["mean"]])
    return [*columns, "wall_s_per_run"], rows


def log_summary(kind: str, result: SweepResult) -> str | None:
    """Log a sweep's summary to the tracker ``kind`` (:mod:`scmarl.tracking`): its settings
    (config), ``sweep/{tag}/{group}/final_reward`` per configuration, the table
    ``sweep/summary`` (:func:`summary_table`) and the figure ``sweep/reward_curves``, in a run
    of job type ``"sweep"`` whose files go to ``out_dir/logs`` (each training run has its own,
    grouped by configuration tag).

    Returns:
        A line saying where the run is (``None`` for ``"none"``).
    """
    from scmarl.tracking import describe, finish, log_figure, log_scalars, log_table, make_logger

    summary = result.summary
    config = {k: v for k, v in summary.items() if k not in ("configurations", "runs", "failed")}
    algos = dict.fromkeys(c["algo"] for c in summary["configurations"])
    logger = make_logger(
        kind,
        result.out_dir,
        name=f"sweep/{result.out_dir.name}",
        config=config,
        job_type="sweep",
        tags=[f"algo={a}" for a in algos],
    )
    if logger is None:
        return None
    finals = {
        f"sweep/{c['tag']}/{g}/final_reward": r["mean"]
        for c in summary["configurations"]
        for g, r in c["final_reward"].items()
        if r.get("mean") is not None
    }
    log_scalars(logger, finals, step=0)
    log_table(logger, "sweep/summary", *summary_table(summary), step=0)
    log_figure(logger, "sweep/reward_curves", result.figure, step=0)
    where = describe(logger)
    finish(logger)
    return where


def plot_sweep_rewards(outcomes: Sequence[RunOutcome], path: Path) -> Path:
    """One panel per group, one line per configuration: mean episode reward over seeds ± CI."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from scipy import stats

    curves: dict[str, dict[str, list[list[dict]]]] = {}  # group → tag → per-seed rows
    for o in outcomes:
        if o.status == FAILED:
            continue
        for group, rows in run_histories(o.run).items():
            if rows:
                curves.setdefault(group, {}).setdefault(o.run.tag, []).append(rows)
    groups = list(curves)
    tags = list(dict.fromkeys(o.run.tag for o in outcomes))
    colors = {tag: f"C{i % 10}" for i, tag in enumerate(tags)}  # the same in every panel
    ncols = max(1, min(len(groups), FIGURE_COLUMNS))
    nrows = max(1, math.ceil(len(groups) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.4 * ncols, 2.9 * nrows + 0.6), squeeze=False)
    flat = list(axes.flat)
    for ax, group in zip(flat, groups, strict=False):
        for tag, seeds in curves[group].items():
            n = min(len(rows) for rows in seeds)
            x = np.array([r["episodes"] for r in seeds[0][:n]])
            y = np.array([[r["reward"] for r in rows[:n]] for rows in seeds])
            mean = y.mean(0)
            ax.plot(x, mean, lw=1.2, label=tag, color=colors[tag])
            if len(seeds) > 1:
                q = stats.t.ppf(0.5 + CONFIDENCE / 2, len(seeds) - 1)
                half = q * y.std(0, ddof=1) / math.sqrt(len(seeds))
                ax.fill_between(x, mean - half, mean + half, alpha=0.25, color=colors[tag])
        ax.set_title(group, fontsize=9)
        ax.set_xlabel("episode")
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
    for ax in flat[len(groups) :]:
        ax.set_visible(False)
    for row in axes:
        row[0].set_ylabel("mean episode reward")
    labels: dict[str, Any] = {}  # one legend entry per configuration, whatever panel it is in
    for ax in flat:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            labels.setdefault(label, handle)
    if labels:
        fig.legend(list(labels.values()), list(labels), loc="lower center", ncol=3, fontsize=7)
    fig.suptitle(f"mean ± {round(100 * CONFIDENCE)} % CI over seeds", fontsize=10)
    legend_rows = math.ceil(len(labels) / 3)
    fig.tight_layout(
        rect=(0, min(0.4, (0.25 * legend_rows + 0.1 * bool(labels)) / fig.get_figheight()), 1, 1)
    )
    return atomic_save_figure(fig, path, dpi=110)
