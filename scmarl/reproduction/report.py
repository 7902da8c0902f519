"""``results.json``, ``REPORT.md`` and the figures of a reproduction folder.

:func:`write_results` gathers the parts that are done (``parts/*.json``) into ``results.json``
and writes ``REPORT.md``: every table next to the paper's numbers, one verdict per claim with
the interval that decides it, and which parts are missing. A hand-written ``discussion.md`` in
the folder (the reading of the numbers) is appended to the report when present.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from scmarl.io import atomic_save_figure, atomic_write_text, json_safe
from scmarl.reproduction.beyond import BASELINE

#: Files of the reproduction folder.
RESULTS_JSON, REPORT_MD, DISCUSSION_MD = "results.json", "REPORT.md", "discussion.md"
#: Figures of the learning curves (paper Figs. 6–7): every update, and the close-up.
CURVES_FIGURE, CLOSEUP_FIGURE = "learning_curves.png", "learning_curves_closeup.png"
#: Episodes of the close-up (paper Fig. 7: the last 800 of 9,800).
CLOSEUP_EPISODES = (9000, 9800)
#: The algorithms drawn in the learning-curve figures, with their colours.
CURVE_ALGOS = {"scmarl": "tab:blue", "dmarl": "tab:orange", "centralized": "tab:green"}
#: The paper's Table 1 and Table 4 numbers: label → (total irrigation, sum of zones [m],
#: IWUE paper convention [kg/m³]).
PAPER_TABLES = {
    "scmarl": (0.785, 1.118),
    "dmarl": (0.800, 1.097),
    "scmarl+mpc": (0.774, 1.134),
    "lb-ma-mpc[majority]": (0.806, 1.067),
}
#: Figure of every scheduler's gaps to the oracle, one point per season.
ORACLE_FIGURE = "oracle_gaps.png"
#: Gaps to the oracle summarised over its seasons (report, figure, ``oracle_pooled``): gap key →
#: (label, format).
ORACLE_SUMMARY_GAPS = {
    "gap_cost_relative": ("extra cost / oracle's cost", "{:+.2f}"),
    "gap_irrigation_mm": ("irrigation [mm]", "{:+.1f}"),
    "gap_irrigation_events": ("events", "{:+.1f}"),
    "gap_iwue_paper_kg_m3": ("IWUE paper [kg/m³]", "{:+.3f}"),
    "gap_yield_kg_m2": ("yield [kg/m²]", "{:+.4f}"),
    "gap_zone_days_below_band": ("zone-days below band", "{:+.1f}"),
    "gap_band_violation": ("band violation [θ·day]", "{:+.3f}"),
}
#: Figure of the beyond part: every scheduler's relative extra cost over the oracle.
BEYOND_FIGURE = "beyond_oracle_gap.png"
#: Columns of the beyond part's oracle-gap table: summary key → (label, format).
BEYOND_COLUMNS = {
    "relative_extra_cost": ("extra cost / oracle's", "{:+.2f}"),
    "gap_irrigation_mm": ("water [mm]", "{:+.1f}"),
    "gap_irrigation_events": ("events", "{:+.1f}"),
    "gap_band_violation": ("band violation [θ·day]", "{:+.3f}"),
    "gap_yield_kg_m2": ("yield [kg/m²]", "{:+.4f}"),
}
#: The beyond part's season sets, as the report names them.
BEYOND_SEASONS = {"heldout": "Held-out station seasons", "generated": "Generated seasons"}
#: Metrics shown in the report's tables: key → (label, format).
REPORT_METRICS = {
    "irrigation_total_sum_zones_m": ("irrigation, sum of zones [m]", "{:.3f}"),
    "irrigation_mean_depth_mm": ("mean depth [mm]", "{:.1f}"),
    "iwue_paper_kg_m3": ("IWUE paper [kg/m³]", "{:.3f}"),
    "iwue_physical_kg_m3": ("IWUE physical [kg/m³]", "{:.3f}"),
    "yield_field_kg_m2": ("yield [kg/m²]", "{:.4f}"),
    "zone_days_below_band": ("zone-days below band", "{:.1f}"),
}


# ----------------------------------------------------------------------------- figures
def plot_learning_curves(curves: Mapping[str, Mapping[str, Any]], fig_dir: Path) -> list[str]:
    """Two figures: every group's episode reward vs episodes (mean ± 95 % band over training
    seeds) for each algorithm of :data:`CURVE_ALGOS` present, and the 9,000–9,800 close-up."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    groups = sorted({g for c in curves.values() for g in c if not g.startswith("zone_MZ")})
    if not groups:
        return []
    fig_dir.mkdir(parents=True, exist_ok=True)
    out = []
    for name, window in ((CURVES_FIGURE, None), (CLOSEUP_FIGURE, CLOSEUP_EPISODES)):
        fig, axes = plt.subplots(1, len(groups), figsize=(3.3 * len(groups), 3.1), squeeze=False)
        for ax, g in zip(axes[0], groups, strict=True):
            for algo, colour in CURVE_ALGOS.items():
                c = curves.get(algo, {}).get(g)
                if c is None:
                    continue
                x = np.asarray(c["episodes"], dtype=float)
                m = np.asarray(c["mean"], dtype=float)
                h = np.nan_to_num(np.asarray(c["half_width"], dtype=float))
                keep = np.ones_like(x, dtype=bool)
                if window is not None:
                    keep = (x >= window[0]) & (x <= window[1])
                label = f"{algo} ({c['seeds']} seeds)"
                ax.plot(x[keep], m[keep], color=colour, lw=1.1, label=label)
                ax.fill_between(x[keep], (m - h)[keep], (m + h)[keep], color=colour, alpha=0.25)
            ax.set_title(g, fontsize=9)
            ax.set_xlabel("episode")
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
        axes[0][0].set_ylabel("episode reward (mean, 95 % CI)")
        # one legend for the figure: a panel need not hold every algorithm
        labelled = {}
        for ax in axes[0]:
            for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
                labelled.setdefault(label, handle)
        fig.legend(
            list(labelled.values()),
            list(labelled),
            loc="upper left",
            ncol=len(labelled),
            fontsize=7,
        )
        title = "learning curves" + (
            "" if window is None else f", episodes {window[0]}–{window[1]}"
        )
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        out.append(_save_figure(fig, fig_dir / name))
    return out


def plot_oracle_gaps(orc: Mapping[str, Any], fig_dir: Path) -> str | None:
    """One panel per gap of :data:`ORACLE_SUMMARY_GAPS`: each scheduler's gap to the oracle on
    every oracle season (points) and its mean over seasons (bar). ``None`` without seasons."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    values = _gap_values(orc)
    if not values:
        return None
    fig_dir.mkdir(parents=True, exist_ok=True)
    names, keys = list(values), list(ORACLE_SUMMARY_GAPS)
    fig, axes = plt.subplots(1, len(keys), figsize=(2.6 * len(keys), 3.2), squeeze=False)
    jitter = np.random.default_rng(0)
    for ax, key in zip(axes[0], keys, strict=True):
        for i, name in enumerate(names):
            vals = values[name][key]
            if not vals:
                continue
            x = i + jitter.uniform(-0.18, 0.18, len(vals))
            ax.scatter(x, vals, s=7, alpha=0.6, color=f"C{i}")
            ax.hlines(np.mean(vals), i - 0.3, i + 0.3, color="k", lw=1.5)
        ax.axhline(0.0, color="0.6", lw=0.8, ls="--")
        ax.set_xticks(range(len(names)), names, rotation=60, fontsize=7)
        ax.set_title(ORACLE_SUMMARY_GAPS[key][0], fontsize=8)
    fig.suptitle(
        f"scheduler − oracle on {len(orc)} seasons (points: seasons; bar: mean; "
        "cost: relative to the oracle's)",
        fontsize=9,
    )
    fig.tight_layout()
    return _save_figure(fig, fig_dir / ORACLE_FIGURE)


def plot_beyond(result: Mapping[str, Any], fig_dir: Path) -> str | None:
    """The beyond part's relative extra cost over the oracle: each scheduler's mean with its
    95 % interval over seasons, held-out and generated seasons side by side. ``None`` without
    seasons."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [(n, result[n]["schedulers"]) for n in ("heldout", "generated") if result.get(n)]
    panels = [(n, {k: v for k, v in s.items() if v.get("relative_extra_cost")}) for n, s in panels]
    panels = [(n, s) for n, s in panels if s]
    if not panels:
        return None
    fig_dir.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 3.6), squeeze=False)
    for ax, (name, summary) in zip(axes[0], panels, strict=True):
        labels = sorted(summary, key=lambda k: summary[k]["relative_extra_cost"]["mean"])
        for i, label in enumerate(labels):
            e = summary[label]["relative_extra_cost"]
            ax.errorbar(
                e["mean"],
                i,
                xerr=[[e["mean"] - e["low"]], [e["high"] - e["mean"]]],
                fmt="o",
                color=f"C{i}",
                capsize=3,
            )
        ax.axvline(0.0, color="0.6", lw=0.8, ls="--")
        ax.set_yticks(range(len(labels)), labels, fontsize=8)
        seasons = max(v["relative_extra_cost"]["seasons"] for v in summary.values())
        ax.set_xlabel("(cost − oracle) / oracle")
        ax.set_title(f"{name}: {seasons} seasons (mean, 95 % CI over seasons)", fontsize=9)
    fig.tight_layout()
    return _save_figure(fig, fig_dir / BEYOND_FIGURE)


def _save_figure(fig, path: Path) -> str:
    """Write ``fig`` to ``path`` atomically (a reader never sees half a PNG) and close it."""
    return str(atomic_save_figure(fig, path, dpi=110))


def oracle_by_season(part: Mapping[str, Any]) -> dict[str, Any]:
    """The oracle part's result as ``results.json`` holds it: season → ``{"oracle": its
    summary, scheduler: its gaps, ...}``."""
    return {
        season: {"oracle": v["oracle"].get("summary", v["oracle"])} | v["schedulers"]
        for season, v in part.items()
    }


def _gap_values(orc: Mapping[str, Any]) -> dict[str, dict[str, list[float]]]:
    """scheduler → gap of :data:`ORACLE_SUMMARY_GAPS` → its value on every season that has it."""
    names = sorted({k for d in orc.values() for k in d if k != "oracle"})
    return {
        name: {
            key: [d[name][key] for d in orc.values() if d.get(name, {}).get(key) is not None]
            for key in ORACLE_SUMMARY_GAPS
        }
        for name in names
    }


def oracle_pooled(orc: Mapping[str, Any]) -> dict[str, Any]:
    """Each scheduler's gaps to the oracle over the oracle's seasons (one value per season,
    bootstrapped over seasons), and the oracle's own distance from its lower bound.

    Examples:
        >>> orc = {
        ...     "a": {"oracle": {"optimality_gap": 0.2}, "x": {"gap_irrigation_mm": 4.0}},
        ...     "b": {"oracle": {"optimality_gap": 0.4}, "x": {"gap_irrigation_mm": 4.0}},
        ... }
        >>> p = oracle_pooled(orc)
        >>> p["schedulers"]["x"]["gap_irrigation_mm"]["mean"], p["oracle"]["seasons"]
        (4.0, 2)
    """
    from scmarl.reproduction.stats import nested_bootstrap

    per = {
        name: {
            key: nested_bootstrap(vals).to_dict() | {"seasons": len(vals)}
            for key, vals in gaps.items()
            if vals
        }
        for name, gaps in _gap_values(orc).items()
    }
    gaps = [d["oracle"]["optimality_gap"] for d in orc.values()]
    gaps = [g for g in gaps if g is not None]
    own = {"seasons": len(orc)}
    if gaps:
        own["optimality_gap_mean"] = sum(gaps) / len(gaps)
        own["optimality_gap_range"] = [min(gaps), max(gaps)]
    return {"schedulers": per, "oracle": own}


# ----------------------------------------------------------------------------- results.json
def _strip_rows(part: dict | None) -> dict | None:
    if part is None:
        return None
    return {k: v for k, v in part.items() if k != "rows"}


def collect_results(rep) -> dict[str, Any]:
    """The content of ``results.json`` from the parts of ``rep`` that are done."""
    from scmarl.reproduction.protocol import PAPER_ALIGNMENT, plan

    cfg = rep.cfg
    parts = {n: rep.load_part(n) for n in (p.name[:-5] for p in (rep.out / "parts").glob("*.json"))}
    res = {n: (p or {}).get("result") for n, p in parts.items()}
    seeds_done = {a: sorted(rep.finished(a)) for a in cfg.algos}
    common = sorted(set.intersection(*(set(v) for v in seeds_done.values()))) if seeds_done else []
    first_run = plan(cfg, ["scmarl"], [0])[0]  # every protocol run has the same budget
    out: dict[str, Any] = {
        "protocol": {
            "profile": "paper",
            "episodes": first_run.config.episodes,
            "episodes_trained": first_run.num_updates * first_run.config.num_envs,
            "train_overrides": cfg.train_overrides,
            "training_seeds": common,
            "planned_training_seeds": cfg.training_seeds,
            "seeds_done": seeds_done,
            "noise_seeds": cfg.noise_seeds,
            "mpc_noise_seeds": cfg.mpc_noise_seeds,
            "heldout_noise_seeds": cfg.heldout_noise_seeds,
            "generated_seasons": cfg.generated_seasons,
            "alignment_states": cfg.alignment_states,
        },
        "parts_done": sorted(n for n, p in parts.items() if p is not None),
        "training": {},
    }
    t2 = res.get("table2") or {}
    for algo in cfg.algos:
        out["training"][algo] = {"seeds_done": seeds_done[algo]} | (t2.get(algo) or {})
    out["table1"] = _strip_rows(res.get("table1"))
    out["table2"] = t2 or None
    t3 = res.get("table3")
    if t3:
        out["table3"] = {
            "alignment": {
                algo: {
                    "mean": s["u_min"]["mean"],
                    "ci95": s["u_min"]["ci95"],
                    "worst_seed": s["u_min"]["worst_seed"],
                    "worst": s["u_min"]["worst"],
                    "tolerances": s,
                }
                for algo, s in t3["alignment"].items()
            },
            "per_seed": t3["per_seed"],
            "paper": PAPER_ALIGNMENT,
            "verdict": t3.get("verdict"),
        }
    else:
        out["table3"] = None
    out["table4"] = _strip_rows(res.get("table4"))
    ho = res.get("heldout")
    out["heldout"] = (
        None
        if ho is None
        else ho["seasons"]
        | {"pooled": ho["pooled"]}
        | ({"comparison": ho["comparison"], "pair": ho["pair"]} if "comparison" in ho else {})
    )
    gen = res.get("generated")
    out["generated"] = None if gen is None else gen["schedulers"]
    orc = res.get("oracle")
    out["oracle"] = None if orc is None else oracle_by_season(orc)
    out["oracle_pooled"] = None if orc is None else oracle_pooled(out["oracle"])
    out["beyond"] = _strip_rows(res.get("beyond"))
    out["alignment_study"] = res.get("alignment")
    out["surrogate"] = res.get("surrogate")
    out["verdicts"] = verdicts(out)
    return json_safe(out, str)


def verdicts(results: Mapping[str, Any]) -> dict[str, dict]:
    """One verdict per paper claim, with the interval that decides it."""
    out: dict[str, dict] = {}
    for table, claim in (
        ("table1", "SCMARL vs DMARL"),
        ("heldout", "SCMARL vs DMARL on the held-out seasons"),
        ("table4", "SCMARL + MPC vs LB-MA-MPC"),
    ):
        t = results.get(table)
        if not t or "comparison" not in t:
            continue
        for metric, c in t["comparison"].items():
            if metric not in ("irrigation_total_sum_zones_m", "iwue_paper_kg_m3"):
                continue
            what = "less water" if c["claimed_direction"] == "negative" else "higher IWUE"
            out[f"{table}: {claim}, {what}"] = {
                "verdict": c["verdict"],
                "difference": c["difference"]["mean"],
                "ci95": c["difference"]["ci95"],
                "relative_percent": c["relative_difference_percent"],
                "win_share": c["win_share"],
                "training_seeds": len(c["training_seeds"]),
            }
    t3 = results.get("table3")
    if t3 and "scmarl" in t3["alignment"]:
        a = t3["alignment"]["scmarl"]
        out["table3: local agents align with the coordinator (98 %)"] = {
            "verdict": t3["verdict"],
            "mean": a["mean"],
            "ci95": a["ci95"],
            "worst": a["worst"],
        }
    t2 = results.get("table2")
    if t2 and "scmarl" in t2 and "dmarl" in t2:
        s, d = t2["scmarl"], t2["dmarl"]
        lo = (s["minutes_per_run"] - s["ci95_half_width"]) / (
            d["minutes_per_run"] + d["ci95_half_width"]
        )
        hi = (s["minutes_per_run"] + s["ci95_half_width"]) / max(
            d["minutes_per_run"] - d["ci95_half_width"], 1e-9
        )
        ratio = s["minutes_per_run"] / d["minutes_per_run"]
        out["table2: training costs about the same"] = {
            "verdict": "holds" if 0.9 <= lo and hi <= 1.1 else "inconclusive",
            "ratio_scmarl_over_dmarl": ratio,
            "ratio_range": [lo, hi],
            "paper_ratio": 9.2 / 8.8,
        }
    return out


# ----------------------------------------------------------------------------- REPORT.md
def _fmt(est: Mapping[str, Any] | None, fmt: str) -> str:
    if not est:
        return "—"
    return f"{fmt.format(est['mean'])} [{fmt.format(est['low'])}, {fmt.format(est['high'])}]"


def _table_md(t: Mapping[str, Any], paper_keys=True, count: str = "seeds") -> list[str]:
    cols = list(REPORT_METRICS)
    head = f"| scheduler | {count} | " + " | ".join(REPORT_METRICS[c][0] for c in cols) + " |"
    lines = [head, "|---|---:|" + "---:|" * len(cols)]
    for name, metrics in t["schedulers"].items():
        first = next(iter(metrics.values()), None)
        if not first:
            n = "0"
        elif count == "seeds":
            n = f"{first['n_training']}×{first['n_noise']}"
        else:
            n = str(first["n_training"])
        cells = [_fmt(metrics.get(c), REPORT_METRICS[c][1]) for c in cols]
        lines.append(f"| {name} | {n} | " + " | ".join(cells) + " |")
        if paper_keys and name in PAPER_TABLES:
            p = PAPER_TABLES[name]
            cells = [f"{p[0]:.3f}", "", f"{p[1]:.3f}"] + [""] * (len(cols) - 3)
            lines.append(f"| *paper: {name}* | 10 | " + " | ".join(cells) + " |")
    return lines


def _comparison_md(t: Mapping[str, Any]) -> list[str]:
    a, b = t["pair"]
    lines = [
        "",
        f"Paired difference {a} − {b} (training seeds paired by index, noise seeds by seed):",
        "",
        "| metric | difference [95 % CI] | relative | seeds won | claim | verdict |",
        "|---|---|---:|---:|---|---|",
    ]
    for metric, c in t["comparison"].items():
        d = c["difference"]
        rel = c["relative_difference_percent"]
        claim = "lower" if c["claimed_direction"] == "negative" else "higher"
        lines.append(
            f"| {metric} | {d['mean']:.4g} [{d['low']:.4g}, {d['high']:.4g}] | "
            f"{'—' if rel is None else f'{rel:+.1f} %'} | {100 * c['win_share']:.0f} % | "
            f"{claim} | **{c['verdict']}** |"
        )
    return lines


def format_report(results: Mapping[str, Any], discussion: str | None = None) -> str:
    """``REPORT.md`` from the content of ``results.json``."""
    p = results["protocol"]
    planned = len(p["planned_training_seeds"])
    lines = [
        "# Reproduction of the SCMARL paper at its own protocol",
        "",
        f"Protocol: `{p['profile']}` training profile, {p['episodes']:,} episodes per run "
        f"({p.get('episodes_trained', p['episodes']):,} in whole updates); "
        f"{planned} training seeds planned per algorithm. Intervals are 95 % bootstrap "
        "intervals over training seeds, noise seeds nested (docs/reproduction.md).",
        "",
        "Seeds in a table: training seeds × noise seeds. Wall times are of this machine "
        "(2 cores) while other runs shared it; see Table 2.",
        "",
        "Training seeds finished: "
        + ", ".join(f"{a} {len(s)}/{planned}" for a, s in p["seeds_done"].items())
        + ".",
        "",
        "Parts done: " + ", ".join(results["parts_done"]) + ".",
    ]
    v = results.get("verdicts") or {}
    if v:
        lines += ["", "## Verdicts", "", "| claim | verdict | evidence |", "|---|---|---|"]
        for claim, d in v.items():
            if "ci95" in d and "difference" in d:
                ev = (
                    f"difference {d['difference']:.4g}, CI [{d['ci95'][0]:.4g}, "
                    f"{d['ci95'][1]:.4g}], {d['relative_percent']:+.1f} %, won on "
                    f"{100 * d['win_share']:.0f} % of {d['training_seeds']} seeds"
                )
            elif "ci95" in d:
                ev = (
                    f"mean {100 * d['mean']:.1f} %, CI [{100 * d['ci95'][0]:.1f}, "
                    f"{100 * d['ci95'][1]:.1f}] %, worst seed {100 * d['worst']:.1f} %"
                )
            else:
                ev = (
                    f"SCMARL/DMARL time ratio {d['ratio_scmarl_over_dmarl']:.3f} "
                    f"(range {d['ratio_range'][0]:.3f}–{d['ratio_range'][1]:.3f}); paper "
                    f"{d['paper_ratio']:.3f}"
                )
            lines.append(f"| {claim} | **{d['verdict']}** | {ev} |")
    t1 = results.get("table1")
    if t1:
        lines += ["", "## Table 1: the 2022 Lethbridge CDA season", ""]
        lines += _table_md(t1) + _comparison_md(t1)
    t2 = results.get("table2")
    if t2:
        lines += [
            "",
            "## Table 2: training time per run",
            "",
            "| algorithm | runs timed | minutes per run [95 % CI] | paper | speed-up |",
            "|---|---:|---|---:|---:|",
        ]
        for algo, d in t2.items():
            paper = "—" if d.get("paper_hours") is None else f"{d['paper_hours']} h"
            sp = d.get("speedup_vs_paper")
            lines.append(
                f"| {algo} | {d['runs_timed']} | {d['minutes_per_run']:.2f} ± "
                f"{d['ci95_half_width']:.2f} | {paper} | {'—' if sp is None else f'{sp:.0f}×'} |"
            )
    t3 = results.get("table3")
    if t3:
        lines += [
            "",
            "## Table 3: alignment of the local agents with the coordinator",
            "",
            "| algorithm | tolerance | mean [95 % CI] | worst seed | c = 0 states aligned "
            "| on applied amounts u = c·a |",
            "|---|---|---|---|---:|---:|",
        ]
        for algo, a in t3["alignment"].items():
            for tol, s in a["tolerances"].items():
                lines.append(
                    f"| {algo} | {tol} | {100 * s['mean']:.1f} % [{100 * s['ci95'][0]:.1f}, "
                    f"{100 * s['ci95'][1]:.1f}] | {100 * s['worst']:.1f} % (seed "
                    f"{s['worst_seed']}) | {s['c0_aligned']}/{s['c0_states']} | "
                    f"{100 * s['applied_reading_mean']:.1f} % |"
                )
        lines.append(f"| *paper* | | {100 * t3['paper']:.1f} % | | | |")
    al = results.get("alignment_study")
    if al:
        lines += [
            "",
            "## Why alignment is low: retrainings with one candidate cause changed",
            "",
            "| experiment | changed | seeds | alignment at u_min | c = 0 aligned | at 1 mm |",
            "|---|---|---:|---:|---:|---:|",
        ]
        for name, e in al["experiments"].items():
            s = e.get("summary")
            if not s:
                lines.append(f"| {name} | `{json.dumps(e['changed'])}` | 0 | — | — | — |")
                continue
            u, one = s["u_min"], s.get("1 mm/day", {})
            lines.append(
                f"| {name} | `{json.dumps(e['changed'])}` | {len(e['per_seed'])} | "
                f"{100 * u['mean']:.1f} % | {u['c0_aligned']}/{u['c0_states']} | "
                f"{100 * one.get('mean', float('nan')):.1f} % |"
            )
    diag = (al or {}).get("diagnostics", {}).get("mean", {})
    if diag:
        lines += _diagnostics_md(diag)
    t4 = results.get("table4")
    if t4:
        lines += ["", "## Table 4: SCMARL + MPC vs LB-MA-MPC", ""]
        lines += _table_md(t4) + _comparison_md(t4)
    ho = results.get("heldout")
    if ho:
        lines += ["", "## Beyond the paper: held-out seasons", ""]
        lines += _pooled_md(ho["pooled"], "all held-out seasons (one value per season)")
        if ho.get("comparison"):
            lines += _comparison_md(ho) + [
                "",
                "(Here each training seed's values are its held-out seasons, one noise seed "
                "each, paired season by season.)",
            ]
        lines += ["", "<details><summary>Per season</summary>", ""]
        for season, per in ho.items():
            if season in ("pooled", "comparison", "pair"):
                continue
            lines += ["", f"**{season}**", ""]
            lines += _table_md({"schedulers": per}, paper_keys=False)
        lines += ["", "</details>"]
    gen = results.get("generated")
    if gen:
        lines += ["", "## Beyond the paper: generated seasons", ""]
        lines += _pooled_md(gen, "generated seasons (one training seed each, round robin)")
    orc = results.get("oracle")
    if orc:
        lines += ["", "## Beyond the paper: gap to a perfect-information oracle", ""]
        lines += _oracle_md(orc, results.get("oracle_pooled"))
    by = results.get("beyond")
    if by:
        lines += _beyond_md(by)
    fig = "figures/" + CURVES_FIGURE
    lines += [
        "",
        "## Learning curves",
        "",
        f"![learning curves]({fig})",
        "",
        f"![close-up](figures/{CLOSEUP_FIGURE})",
    ]
    if discussion:
        lines += ["", discussion.strip()]
    return "\n".join(lines) + "\n"


def _diagnostics_md(diag: Mapping[str, Any]) -> list[str]:
    """The evaluation-only alignment diagnostics (means over the studied runs)."""
    lines = [
        "",
        "Without retraining (`scmarl.evaluation.alignment_study`, mean over the studied runs): "
        "alignment at u_min under other definitions of the zones' deterministic action, and "
        "the counterfactual a(c=1) − a(c=0) on the same states.",
        "",
        "| algorithm | median | mean | mode | sample | a(c=1) − a(c=0) per zone [mm] |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for algo, d in diag.items():
        defs = (d.get("action_definitions") or {}).get("definitions") or {}
        cells = []
        for name in ("median", "mean", "mode", "sample"):
            counts = (defs.get(name) or {}).get("counts") or [{}]
            f = counts[0].get("fraction")
            cells.append("—" if f is None else f"{100 * f:.1f} %")
        diff = (d.get("c_sensitivity") or {}).get("mean_diff_mm") or {}
        shown = " / ".join(f"{v:+.2f}" for v in diff.values()) if diff else "c is not an input"
        lines.append(f"| {algo} | " + " | ".join(cells) + f" | {shown} |")
    return lines


def _pooled_md(pooled: Mapping[str, Any], what: str) -> list[str]:
    lines = [f"Mean over {what} [95 % CI]:", ""]
    return lines + _table_md({"schedulers": pooled}, paper_keys=False, count="seasons")


def _oracle_md(orc: Mapping[str, Any], pooled: Mapping[str, Any] | None) -> list[str]:
    """The gaps over all oracle seasons, the figure, and one compact table per season."""
    keys = list(ORACLE_SUMMARY_GAPS)
    lines = []
    if pooled:
        own = pooled["oracle"]
        lines += [
            f"Scheduler − oracle, mean over {own['seasons']} seasons [95 % CI over seasons]. "
            "The cost is each scheduler's applied schedule scored on the oracle's objective "
            "and noise-free model, relative to the oracle's cost.",
            "",
            "| scheduler | " + " | ".join(ORACLE_SUMMARY_GAPS[k][0] for k in keys) + " |",
            "|---|" + "---:|" * len(keys),
        ]
        for name, gaps in pooled["schedulers"].items():
            cells = [_fmt(gaps.get(k), ORACLE_SUMMARY_GAPS[k][1]) for k in keys]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        if "optimality_gap_mean" in own:
            lo, hi = own["optimality_gap_range"]
            lines += [
                "",
                "The oracle's relaxed lower bound lies "
                f"{100 * own['optimality_gap_mean']:.0f} % below its cost on average "
                f"({100 * lo:.0f}–{100 * hi:.0f} % of the cost, `optimality_gap`; "
                "docs/oracle.md explains the bound).",
            ]
        lines += ["", f"![gaps to the oracle](figures/{ORACLE_FIGURE})"]
    lines += ["", "<details><summary>Per season</summary>", ""]
    for season, d in orc.items():
        o = d["oracle"]
        lines += [
            "",
            f"**{season}**: oracle cost {o['cost']:.4g} (lower bound {o['relaxed_cost']:.4g}), "
            f"{o['n_events']} events, {o['irrigation_mean_depth_mm']:.1f} mm, "
            f"solved in {o['solve_s']:.0f} s",
            "",
        ]
        rows = {k: v for k, v in d.items() if k != "oracle"}
        if not rows:
            continue
        # every gap of the season, and how many stored schedules its cost is the mean of
        cols = sorted({k for v in rows.values() for k in v if k.startswith("gap_")})
        cols.append("cost_seasons")
        lines += ["| scheduler | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
        for name, g in rows.items():
            cells = ["—" if g.get(k) is None else f"{g[k]:.4g}" for k in cols]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines + ["", "</details>"]


def _beyond_md(by: Mapping[str, Any]) -> list[str]:
    """The beyond part: the oracle-gap table (held-out, generated), the target, the times."""
    lines = [
        "",
        "## Beyond the paper: schedulers closer to the optimum",
        "",
        "Each scheduler's applied schedules scored on the oracle's objective and noise-free "
        "model against the oracle of the same season: the extra cost relative to the "
        "oracle's, and water, events, band violation and yield as scheduler − oracle; each the "
        "mean over seasons of the mean over training seeds [95 % CI over seasons]. *vs "
        "SCMARL* is the paired difference to paper SCMARL season by season "
        '(docs/reproduction.md, "Beyond").',
    ]
    keys = list(BEYOND_COLUMNS)
    for name in ("heldout", "generated"):
        part = by.get(name)
        if not part:
            continue
        lines += [
            "",
            f"**{BEYOND_SEASONS[name]}: {len(part['seasons'].get(BASELINE, {}))} "
            f"seasons** (the oracle: {part['oracle_events_mean']:.1f} events a season)",
            "",
            "| scheduler | seeds | "
            + " | ".join(BEYOND_COLUMNS[k][0] for k in keys)
            + " | events / oracle's | vs SCMARL: cost | vs SCMARL: yield [kg/m²] |",
            "|---|---:|" + "---:|" * (len(keys) + 3),
        ]
        seeds = by.get("seeds", {})
        for label, s in part["schedulers"].items():
            cells = [_fmt(s.get(k), BEYOND_COLUMNS[k][1]) for k in keys]
            vs = s.get("minus_scmarl") or {}
            ratio = s.get("events_ratio")
            n = seeds.get(label)
            lines.append(
                f"| {label} | {'—' if not n or n == [None] else len(n)} | "
                + " | ".join(cells)
                + f" | {'—' if ratio is None else f'{ratio:.2f}'} | "
                + f"{_fmt(vs.get('relative_extra_cost'), '{:+.2f}')} | "
                + f"{_fmt(vs.get('yield_kg_m2'), '{:+.4f}')} |"
            )
        t = part.get("target") or {}
        if t:
            ok = {True: "met", False: "missed", None: "—"}
            lines += [
                "",
                f"Best learned scheduler: **{t['best_learned']}**, relative extra cost "
                f"{t['relative_extra_cost']:+.2f} (target ≤ +0.5: {ok[t['cost_met']]}); "
                f"yield vs SCMARL {_num(t['yield_minus_scmarl'], '{:+.4f}')} kg/m² "
                f"(≥ −0.002: {ok[t['yield_met']]}); events {_num(t['events_ratio'], '{:.2f}')}× "
                f"the oracle's (≤ 2: {ok[t['events_met']]}).",
            ]
    tr, dt = by.get("training") or {}, by.get("decision_time") or {}
    if tr or dt:
        lines += [
            "",
            "Training time per run [min] (BC runs count the teacher's oracle solves) and "
            "closed-loop time per day [s] (decision: that minus the triggered rule's):",
            "",
            "| scheduler | training [min] | runs timed | season [s/day] | decision [s/day] |",
            "|---|---:|---:|---:|---:|",
        ]
        for label in sorted(set(tr) | set(dt)):
            t, d = tr.get(label) or {}, dt.get(label) or {}
            lines.append(
                f"| {label} | {_num(t.get('minutes_per_run'), '{:.1f}')} | "
                f"{t.get('runs_timed', '—')} | {_num(d.get('season_s_per_day'), '{:.3f}')} | "
                f"{_num(d.get('decision_s_per_day'), '{:.3f}')} |"
            )
    if by.get("figure"):
        lines += ["", f"![oracle gaps of the beyond part](figures/{BEYOND_FIGURE})"]
    return lines


def _num(v: float | None, fmt: str) -> str:
    return "—" if v is None else fmt.format(v)


def write_results(rep) -> dict[str, Any]:
    """Write ``results.json`` and ``REPORT.md`` of ``rep``'s folder; return the results."""
    results = collect_results(rep)
    atomic_write_text(rep.out / RESULTS_JSON, json.dumps(results, indent=1))
    disc = rep.out / DISCUSSION_MD
    text = disc.read_text() if disc.exists() else None
    atomic_write_text(rep.out / REPORT_MD, format_report(results, text))
    return results


__all__ = [
    "collect_results",
    "format_report",
    "oracle_by_season",
    "oracle_pooled",
    "plot_beyond",
    "plot_learning_curves",
    "plot_oracle_gaps",
    "verdicts",
    "write_results",
]
