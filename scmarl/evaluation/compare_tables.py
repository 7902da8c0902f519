"""The comparison documents of ``scmarl compare``: the paper's Tables 1 and 4 and one row per
scheduler, as ``comparison.md`` / ``comparison.json``, with the season outputs and one figure
per paper pair, and the same tables for an experiment tracker.

:func:`comparison_tables` turns the season metrics of each scheduler into the document (mean
and std over the seasons, relative differences, the paper's numbers and whether the paper's
orderings hold); :func:`format_comparison` writes its markdown; :func:`write_comparison` writes
every file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from scmarl.evaluation.metrics import season_metrics, summarize
from scmarl.evaluation.outputs import plot_seasons, write_outputs
from scmarl.evaluation.season import SeasonResult

#: File names of the comparison document (markdown and JSON).
COMPARISON_MD, COMPARISON_JSON = "comparison.md", "comparison.json"
#: The paper's pairs (paper §7): table name → (proposed, baseline).
TABLE_PAIRS = {
    "Table 1: SCMARL alone vs DMARL": ("scmarl", "dmarl"),
    "Table 4: SCMARL + MPC vs LB-MA-MPC": ("scmarl+mpc", "lb-ma-mpc"),
}
#: The paper's 2022 results (paper §7, Tables 1 and 4; its simulator): scheduler → (total
#: irrigation, sum of zones [m], IWUE paper convention [kg/m³]).
PAPER_RESULTS = {
    "scmarl": (0.785, 1.118),
    "dmarl": (0.800, 1.097),
    "scmarl+mpc": (0.774, 1.134),
    "lb-ma-mpc": (0.806, 1.067),
}
#: Metrics of the comparison tables (key of :func:`season_metrics`, label).
COMPARE_METRICS = (
    ("irrigation_total_sum_zones_m", "total irrigation, sum of zones [m]"),
    ("irrigation_mean_depth_m", "mean irrigation depth [m]"),
    ("iwue_paper_kg_m3", "IWUE, paper convention [kg/m3]"),
    ("iwue_physical_kg_m3", "IWUE, physical [kg/m3]"),
    ("yield_field_kg_m2", "field yield [kg/m2]"),
    ("irrigation_events", "irrigation events"),
    ("band_violation_integral_total", "band-violation integral"),
)


def _stat(metrics: list[dict], key: str) -> dict[str, float | None]:
    vals = [m.get(key) for m in metrics]
    if any(v is None for v in vals):
        return {"mean": None, "std": None}
    a = np.asarray(vals, dtype=np.float64)
    return {"mean": float(a.mean()), "std": float(a.std())}


def relative_difference(a: float | None, b: float | None) -> float | None:
    """(a − b) / b in percent (``None`` when undefined).

    Examples:
        >>> round(relative_difference(0.774, 0.806), 1)
        -4.0
    """
    if a is None or b is None or b == 0:
        return None
    return 100.0 * (a - b) / b


def training_runs(metrics: list[dict]) -> int:
    """How many training runs a scheduler's seasons rest on: the distinct runs they name
    (``training_run``; 0 for a rule, whose seasons name none).

    Examples:
        >>> training_runs([{"training_run": "a"}, {"training_run": "a"}, {"training_run": "b"}])
        2
        >>> training_runs([{"training_run": None}])
        0
    """
    return len({m["training_run"] for m in metrics if m.get("training_run") is not None})


def comparison_tables(per: dict[str, list[dict]]) -> dict[str, Any]:
    """The comparison document: every scheduler's metrics (mean, std over seeds) and, for each
    paper pair present, the relative differences, the paper's values and whether the paper's
    orderings (less water, higher IWUE for the proposed scheduler) hold.

    ``warnings`` lists the pairs whose sides rest on unequal numbers of training runs (their
    means average over different numbers of runs)."""
    schedulers = {
        n: {key: _stat(ms, key) for key, _ in COMPARE_METRICS}
        | {"seeds": len(ms), "training_runs": training_runs(ms)}
        for n, ms in per.items()
    }
    tables = {}
    warnings: list[str] = []
    for title, (a, b) in TABLE_PAIRS.items():
        if a not in per or b not in per:
            continue
        sa, sb = schedulers[a], schedulers[b]
        w_a, w_b = (
            sa["irrigation_total_sum_zones_m"]["mean"],
            sb["irrigation_total_sum_zones_m"]["mean"],
        )
        i_a, i_b = sa["iwue_paper_kg_m3"]["mean"], sb["iwue_paper_kg_m3"]["mean"]
        pa, pb = PAPER_RESULTS.get(a), PAPER_RESULTS.get(b)
        if sa["training_runs"] != sb["training_runs"]:
            warnings.append(
                f"{title}: {a} rests on {sa['training_runs']} training run(s), {b} on "
                f"{sb['training_runs']}; the sides average over unequal numbers of runs"
            )
        tables[title] = {
            "proposed": a,
            "baseline": b,
            "water_rel_diff_pct": relative_difference(w_a, w_b),
            "iwue_rel_diff_pct": relative_difference(i_a, i_b),
            "less_water_holds": None if w_a is None or w_b is None else bool(w_a < w_b),
            "higher_iwue_holds": None if i_a is None or i_b is None else bool(i_a > i_b),
            "paper": None
            if pa is None or pb is None
            else {
                "proposed": {"irrigation_m": pa[0], "iwue": pa[1]},
                "baseline": {"irrigation_m": pb[0], "iwue": pb[1]},
                "water_rel_diff_pct": relative_difference(pa[0], pb[0]),
                "iwue_rel_diff_pct": relative_difference(pa[1], pb[1]),
            },
        }
    return {"schedulers": schedulers, "tables": tables, "warnings": warnings}


def _ms(s: dict[str, float | None], digits: int = 3) -> str:
    if s["mean"] is None:
        return "n/a"
    return f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f}"


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{v:+.1f} %"


def _seasons_note(s: dict[str, Any]) -> str:
    """``"6 seasons: 3 training run(s) × noise seeds"`` (a rule: the noise seeds alone)."""
    if not s["training_runs"]:
        return f"{s['seeds']} seasons (noise seeds; no training run)"
    return f"{s['seeds']} seasons: {s['training_runs']} training run(s) × noise seeds"


def format_comparison(doc: dict[str, Any], title: str = "") -> str:
    """Markdown of :func:`comparison_tables`."""
    lines = [f"# {title}".rstrip() if title else "# Scheduler comparison", ""]
    for name, t in doc["tables"].items():
        a, b = t["proposed"], t["baseline"]
        sa, sb = doc["schedulers"][a], doc["schedulers"][b]
        lines += [f"## {name}", "", f"| metric | {a} | {b} | difference | paper ({a} vs {b}) |"]
        lines.append("|---|---|---|---|---|")
        p = t["paper"]
        rows = (
            ("irrigation_total_sum_zones_m", "water_rel_diff_pct", "irrigation_m"),
            ("iwue_paper_kg_m3", "iwue_rel_diff_pct", "iwue"),
        )
        labels = dict(COMPARE_METRICS)
        for key, diff, pkey in rows:
            paper = "n/a"
            if p is not None:
                paper = f"{p['proposed'][pkey]:.3f} vs {p['baseline'][pkey]:.3f} ({_pct(p[diff])})"
            lines.append(
                f"| {labels[key]} | {_ms(sa[key])} | {_ms(sb[key])} | {_pct(t[diff])} | {paper} |"
            )
        for key in ("irrigation_mean_depth_m", "iwue_physical_kg_m3", "yield_field_kg_m2"):
            d = relative_difference(sa[key]["mean"], sb[key]["mean"])
            lines.append(f"| {labels[key]} | {_ms(sa[key])} | {_ms(sb[key])} | {_pct(d)} | |")
        hold = {True: "holds", False: "does not hold", None: "n/a"}
        lines += [
            "",
            f"Less water for {a}: {hold[t['less_water_holds']]}; higher IWUE for {a}: "
            f"{hold[t['higher_iwue_holds']]} (means over the seasons of each side: {a} "
            f"{_seasons_note(sa)}, {b} {_seasons_note(sb)}).",
            "",
        ]
        if sa["training_runs"] != sb["training_runs"]:
            lines += [
                f"**Warning**: {a} rests on {sa['training_runs']} training run(s) and {b} on "
                f"{sb['training_runs']}: the two sides average over unequal numbers of runs.",
                "",
            ]
    lines += ["## All schedulers", ""]
    keys = [k for k, _ in COMPARE_METRICS]
    labels = dict(COMPARE_METRICS)
    lines.append("| scheduler | " + " | ".join(labels[k] for k in keys) + " |")
    lines.append("|---" * (len(keys) + 1) + "|")
    for n, s in doc["schedulers"].items():
        cells = [_ms(s[k], 1 if k == "irrigation_events" else 3) for k in keys]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_comparison(
    results: dict[str, list[SeasonResult]], out_dir: str | Path, title: str = ""
) -> dict[str, Path]:
    """Season outputs plus ``comparison.md``/``.json`` and one figure per paper pair."""
    out = Path(out_dir)
    paths = write_outputs(results, out)
    per = {n: [season_metrics(r) for r in rs] for n, rs in results.items()}
    doc = comparison_tables(per)
    doc["title"] = title
    doc["summary"] = {n: summarize(ms) for n, ms in per.items()}
    paths["comparison_json"] = out / COMPARISON_JSON
    paths["comparison_json"].write_text(json.dumps(doc, indent=2, allow_nan=False))
    paths["comparison_md"] = out / COMPARISON_MD
    paths["comparison_md"].write_text(format_comparison(doc, title))
    for i, (a, b) in enumerate(TABLE_PAIRS.values()):
        if a in results and b in results:
            p = out / f"season_table{(1, 4)[i]}.png"
            plot_seasons({a: results[a][0], b: results[b][0]}, p)
            paths[f"figure_table{(1, 4)[i]}"] = p
    return paths


def comparison_tracker_tables(doc: dict[str, Any]) -> list[tuple[str, list[str], list[list]]]:
    """The tables of :func:`comparison_tables` for an experiment tracker, as
    ``(key, columns, rows)``: ``compare/schedulers`` (one row per scheduler: seasons, training
    runs, mean and std of each :data:`COMPARE_METRICS` key) and ``compare/paper_tables`` (one
    row per paper pair present: relative differences, whether the orderings hold, the
    paper's)."""
    keys = [k for k, _ in COMPARE_METRICS]
    columns = ["scheduler", "seasons", "training_runs"]
    stats = [(k, stat) for k in keys for stat in ("mean", "std")]
    columns += [f"{k}_{stat}" for k, stat in stats]
    rows = [
        [name, s["seeds"], s["training_runs"], *(s[k][stat] for k, stat in stats)]
        for name, s in doc["schedulers"].items()
    ]
    pair_columns = [
        "table",
        "proposed",
        "baseline",
        "water_rel_diff_pct",
        "iwue_rel_diff_pct",
        "less_water_holds",
        "higher_iwue_holds",
        "paper_water_rel_diff_pct",
        "paper_iwue_rel_diff_pct",
    ]
    pair_rows = []
    for title, t in doc["tables"].items():
        paper = t["paper"] or {}
        pair_rows.append(
            [title, *(t[c] for c in pair_columns[1:7])]
            + [paper.get("water_rel_diff_pct"), paper.get("iwue_rel_diff_pct")]
        )
    tables = [("compare/schedulers", columns, rows)]
    if pair_rows:  # no paper pair among the schedulers: no table
        tables.append(("compare/paper_tables", pair_columns, pair_rows))
    return tables


__all__ = [
    "COMPARE_METRICS",
    "COMPARISON_JSON",
    "COMPARISON_MD",
    "PAPER_RESULTS",
    "TABLE_PAIRS",
    "comparison_tables",
    "comparison_tracker_tables",
    "format_comparison",
    "relative_difference",
    "training_runs",
    "write_comparison",
]
