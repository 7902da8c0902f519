"""Trained runs on the 31 held-out station seasons, paired with paper SCMARL seed 0.

Each run is evaluated like ``benchmarks/forecast_ablation.py`` does: closed loop with the EKF
and the season's 14-day forecast, noise seed 0, cost on the oracle's objective against the
stored oracle. It is paired, season by season, with the reproduction's paper-SCMARL agent of
seed 0 (the K = 0 rows of ``results/forecast_ablation_seed0.json``). The default runs are the
oracle-guided agents of ``benchmarks/imitation.py`` committed in ``results/imitation_agents/``
(behaviour cloning, and PPO at the paper budget from it); ``--run LABEL=RUN_FOLDER ...`` names
others. Resumable: each season is kept in the JSON as it finishes. The held-out seasons only
report.

    python benchmarks/heldout_gaps.py          # the oracle-guided agents
    python benchmarks/heldout_gaps.py --out benchmarks/results/belief_heldout.json \
        --run belief=benchmarks/results/belief_agents/scmarl_belief_seed0
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from forecast_ablation import bootstrap_mean, season_result

from scmarl.io import atomic_write_text, json_safe
from scmarl.reproduction.protocol import HELDOUT_SEASONS

HERE = Path(__file__).parent
AGENTS = HERE / "results" / "imitation_agents"
#: Label → committed run (the default runs).
RUNS = {"bc": AGENTS / "bc_scmarl_w16_d0x2", "bc_ppo": AGENTS / "bc_scmarl_w16_d0x2_ppo9800"}


def labelled_run(text: str) -> tuple[str, Path]:
    """``LABEL=RUN_FOLDER`` → (label, folder)."""
    label, sep, folder = text.partition("=")
    if not sep or not label or not folder:
        raise argparse.ArgumentTypeError(f"expected LABEL=RUN_FOLDER, got {text!r}")
    return label, Path(folder)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=HERE / "results" / "imitation_heldout.json")
    p.add_argument("--run", type=labelled_run, nargs="+", default=None, help="LABEL=RUN_FOLDER")
    args = p.parse_args(argv)
    runs = dict(args.run) if args.run else RUNS
    doc = json.loads(args.out.read_text()) if args.out.exists() else {"results": {}}
    for label, run in runs.items():
        per = doc["results"].setdefault(label, {})
        for season in HELDOUT_SEASONS:
            key = f"{season[0]}_{season[1]}"
            if key not in per:
                per[key] = season_result(run, season)
                atomic_write_text(args.out, json.dumps(json_safe(doc), indent=1))
    base_doc = json.loads((HERE / "results" / "forecast_ablation_seed0.json").read_text())
    base = base_doc["results"]["0"]
    summary = {}
    for label, per in doc["results"].items():
        keys = sorted(per)
        rel = np.array([per[k]["relative_extra_cost"] for k in keys])
        d = np.array([per[k]["relative_extra_cost"] - base[k]["relative_extra_cost"] for k in keys])
        dy = np.array([per[k]["yield_kg_m2"] - base[k]["yield_kg_m2"] for k in keys])
        summary[label] = {
            "seasons": len(keys),
            "relative_extra_cost": float(rel.mean()),
            "relative_extra_cost_ci95": bootstrap_mean(rel),
            "events_mean": float(np.mean([per[k]["events"] for k in keys])),
            "oracle_events_mean": float(np.mean([per[k]["oracle_events"] for k in keys])),
            "minus_scmarl_seed0": float(d.mean()),
            "minus_scmarl_seed0_ci95": bootstrap_mean(d),
            "yield_minus_scmarl_seed0_kg_m2": float(dy.mean()),
            "yield_minus_scmarl_seed0_ci95": bootstrap_mean(dy),
        }
        s = summary[label]
        print(
            f"{label}: oracle gap {s['relative_extra_cost']:+.3f} "
            f"[{s['relative_extra_cost_ci95'][0]:+.3f}, {s['relative_extra_cost_ci95'][1]:+.3f}],"
            f" events {s['events_mean']:.1f} (oracle {s['oracle_events_mean']:.1f}), "
            f"vs SCMARL seed 0 {s['minus_scmarl_seed0']:+.3f}, "
            f"yield {s['yield_minus_scmarl_seed0_kg_m2']:+.4f} kg/m²"
        )
    doc["summary"] = summary
    atomic_write_text(args.out, json.dumps(json_safe(doc), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
