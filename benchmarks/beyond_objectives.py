"""Each beyond scheduler scored on the paper's reward as well as on the oracle's objective.

The agents are trained on the paper's reward (docs/model.md, "Rewards"): a band excursion costs
Q·|θ_RZ − ν| per day, linear in the excursion. The oracle's objective (docs/oracle.md) prices it
Q·ε², squared: a 0.01 dip costs 10,000 a day in the first and 100 in the second, against
R_c = 1000 per irrigation day in both. So the two objectives disagree about shallow dips and
about how many events they are worth. This script scores every held-out season row of a
reproduction's ``beyond`` part, and the oracle's replayed schedule, on a season-long version of
the paper's reward:

    J_paper = Q_lo · Σ violation integral + R_u · Σ water [m] + R_c · events

(from the season's metrics: the band violation integral sums the excursions below and above the
band, both priced at Q_lo here; Q_hi = 1.2 Q_lo above the band, where the learned schedulers
seldom go). It prints, per scheduler, the mean over seasons of J_paper relative to the oracle's
replay, next to the oracle-objective gap of the part, and the paired difference to paper SCMARL
on both, with 95 % bootstrap intervals over seasons. Results: ``--out`` (JSON).

    python benchmarks/beyond_objectives.py benchmarks/reproduction \\
        --out benchmarks/results/beyond_objectives.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from forecast_ablation import bootstrap_mean

from scmarl.envs.rewards import DEFAULT_Q_LO, DEFAULT_R_C, DEFAULT_R_U
from scmarl.io import atomic_write_text, json_safe

BASELINE = "scmarl"


def paper_cost(m: dict) -> float:
    """J_paper of one season's metrics (see the module docstring)."""
    return (
        DEFAULT_Q_LO * m["band_violation_integral_total"]
        + DEFAULT_R_U * m["irrigation_total_sum_zones_m"]
        + DEFAULT_R_C * m["irrigation_events"]
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("folder", type=Path, help="a reproduction folder with parts/beyond.json")
    p.add_argument("--oracle-dir", type=Path, default=None, help="default FOLDER/oracle")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    part = json.loads((args.folder / "parts" / "beyond.json").read_text())["result"]
    oracle_dir = args.oracle_dir or args.folder / "oracle"
    per: dict[str, dict[str, list[tuple[float, float]]]] = {}
    oracles = {}
    for r in part["rows"]:
        key = r["weather"]
        if key not in oracles:
            path = oracle_dir / f"{key}.json"
            if not path.exists():
                continue
            oracles[key] = json.loads(path.read_text())
        o = oracles[key]
        if key.startswith("generated") or r.get("schedule_cost") is None:
            continue
        ref_paper = paper_cost(o["metrics"])
        ref_oracle = o["summary"]["cost"]
        per.setdefault(r["label"], {}).setdefault(key, []).append(
            (paper_cost(r) / ref_paper - 1.0, r["schedule_cost"] / ref_oracle - 1.0)
        )
    means = {
        lb: {k: np.mean(np.array(v), axis=0) for k, v in seasons.items()}
        for lb, seasons in per.items()
    }
    base = means[BASELINE]
    summary = {}
    for lb, seasons in sorted(means.items()):
        keys = sorted(seasons)
        a = np.array([seasons[k] for k in keys])
        row = {
            "seasons": len(keys),
            "paper_reward_gap": float(a[:, 0].mean()),
            "paper_reward_gap_ci95": bootstrap_mean(a[:, 0]),
            "oracle_objective_gap": float(a[:, 1].mean()),
            "oracle_objective_gap_ci95": bootstrap_mean(a[:, 1]),
        }
        if lb != BASELINE:
            both = [k for k in keys if k in base]
            d = np.array([seasons[k] - base[k] for k in both])
            row["minus_scmarl_paper_reward"] = float(d[:, 0].mean())
            row["minus_scmarl_paper_reward_ci95"] = bootstrap_mean(d[:, 0])
            row["minus_scmarl_oracle_objective"] = float(d[:, 1].mean())
            row["minus_scmarl_oracle_objective_ci95"] = bootstrap_mean(d[:, 1])
        summary[lb] = row
        lo, hi = row["paper_reward_gap_ci95"]
        line = (
            f"{lb:22s} paper reward {row['paper_reward_gap']:+.3f} [{lo:+.3f}, {hi:+.3f}]"
            f"  oracle objective {row['oracle_objective_gap']:+.3f}"
        )
        if "minus_scmarl_paper_reward" in row:
            lo, hi = row["minus_scmarl_paper_reward_ci95"]
            line += f"  vs SCMARL on paper reward {row['minus_scmarl_paper_reward']:+.3f} "
            line += f"[{lo:+.3f}, {hi:+.3f}]"
        print(line)
    doc = {
        "folder": str(args.folder),
        "weights": {"Q_lo": DEFAULT_Q_LO, "R_u_per_m": DEFAULT_R_U, "R_c": DEFAULT_R_C},
        "summary": summary,
    }
    if args.out is not None:
        atomic_write_text(args.out, json.dumps(json_safe(doc), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
