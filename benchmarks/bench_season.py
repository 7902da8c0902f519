"""Benchmark: one full closed-loop season (default 15 May – 4 Sep 2022, 113 days, 3 zones) with
the EKF and the triggered rule (or a trained run's agents with ``--checkpoint RUN``), on CPU with
one torch thread by default.

    python benchmarks/bench_season.py [--threads 1] [--seed 0] [--out DIR] [--estimator ekf]
    python benchmarks/bench_season.py --checkpoint runs/scmarl_seed0
    python benchmarks/bench_season.py --runs RUNS --algo scmarl --seeds 5 [--sequential]

With ``--runs`` every finished run folder of ``--algo`` below RUNS is evaluated on ``--seeds``
noise seeds, all K = runs × seeds seasons in one batch (``SeasonRunner.run_batch``); with
``--sequential`` also one after the other, and the per-season results are compared.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from scmarl.evaluation import SeasonRunner, season_metrics, write_outputs
from scmarl.schedulers import NeverIrrigate, TriggeredScheduler
from scmarl.settings.season import SeasonConfig

#: Torch CPU threads for the benchmark (small batches run fastest on one thread).
DEFAULT_THREADS = 1
#: Target wall time of one season with the triggered rule [s].
TARGET_SECONDS = 60.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--threads", type=int, default=DEFAULT_THREADS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--estimator", default="ekf")
    ap.add_argument("--scheduler", choices=("triggered", "never"), default="triggered")
    ap.add_argument("--checkpoint", default=None, help="trained run folder (RL scheduler)")
    ap.add_argument("--device", default=None)
    ap.add_argument("--out", default=None, help="also write metrics/schedule/figure here")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--runs", default=None, help="folder of training runs (batched seasons)")
    ap.add_argument("--algo", default="scmarl", help="algorithm picked up from --runs")
    ap.add_argument("--seeds", type=int, default=5, help="noise seeds per run (with --runs)")
    ap.add_argument("--sequential", action="store_true", help="also time the seasons one by one")
    ap.add_argument("--json", action="store_true", help="with --runs: print one JSON object")
    args = ap.parse_args()
    if args.runs is not None:
        torch.set_num_threads(args.threads)
        batch_benchmark(args)
        return
    torch.set_num_threads(args.threads)
    cfg = SeasonConfig(estimator=args.estimator, progress=not args.no_progress)
    t0 = time.perf_counter()
    runner = SeasonRunner(config=cfg, device=args.device)
    setup = time.perf_counter() - t0
    if args.checkpoint:
        from scmarl.schedulers.rl import RLScheduler

        sched = RLScheduler.from_run(args.checkpoint)
    else:
        sched = TriggeredScheduler() if args.scheduler == "triggered" else NeverIrrigate()
    t1 = time.perf_counter()
    res = runner.run(sched, seed=args.seed)
    wall = time.perf_counter() - t1
    m = season_metrics(res)
    print(
        f"season {res.dates[0]}..{res.dates[-1]} ({res.n_days} days, {res.field.n_zones} zones, "
        f"estimator={args.estimator}, scheduler={m['scheduler']}, weather={res.weather_source}, "
        f"threads={args.threads})"
    )
    print(
        f"setup {setup:.2f} s, season {wall:.1f} s ({wall / res.n_days * 1e3:.0f} ms/day), "
        f"target < {TARGET_SECONDS:.0f} s: {'OK' if wall < TARGET_SECONDS else 'MISSED'}"
    )
    keys = (
        "irrigation_total_sum_zones_m",
        "irrigation_events",
        "iwue_paper_kg_m3",
        "days_below_band",
        "ekf_rmse_theta_rz_all",
    )
    print(json.dumps({k: m[k] for k in keys}))
    if args.out:
        print(write_outputs(res, args.out))


def batch_benchmark(args) -> None:
    """K = runs × seeds seasons of trained agents in one batch (and optionally one by one)."""
    import datetime
    import os

    import numpy as np

    from scmarl.evaluation.cli import find_run_dirs
    from scmarl.schedulers.rl import RLScheduler

    dirs = find_run_dirs(args.runs, args.algo)
    if not dirs:
        raise SystemExit(f"no finished {args.algo} run folder below {args.runs}")
    cfg = SeasonConfig(estimator=args.estimator, progress=not args.no_progress)
    runner = SeasonRunner(config=cfg, device=args.device)
    t0 = time.perf_counter()
    scheds = [RLScheduler.from_run(d) for d in dirs]
    load_s = time.perf_counter() - t0
    items = [(s.spawn(), seed) for s in scheds for seed in range(args.seeds)]
    t1 = time.perf_counter()
    batched = runner.run_batch(items)
    batch_s = time.perf_counter() - t1
    out = {
        "benchmark": "season_batch",
        "runs": len(dirs),
        "seeds": args.seeds,
        "seasons": len(items),
        "days": batched[0].n_days,
        "estimator": args.estimator,
        "load_s": load_s,
        "batch_s": batch_s,
        "batch_s_per_season": batch_s / len(items),
        "threads": args.threads,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "loadavg": os.getloadavg(),
    }
    if args.sequential:
        t2 = time.perf_counter()
        alone = [runner.run(s.spawn(), seed=seed) for s, seed in items]
        out["sequential_s"] = time.perf_counter() - t2
        out["speedup"] = out["sequential_s"] / batch_s
        out["max_abs_diff_theta_rz"] = max(
            float(np.abs(a.theta_rz_true - b.theta_rz_true).max())
            for a, b in zip(alone, batched, strict=True)
        )
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(
        f"{len(items)} seasons ({len(dirs)} {args.algo} runs × {args.seeds} seeds, "
        f"{batched[0].n_days} days, {args.estimator}) in one batch: {batch_s:.1f} s "
        f"({batch_s / len(items):.2f} s per season; loading the runs {load_s:.1f} s)"
    )
    if args.sequential:
        print(
            f"one by one: {out['sequential_s']:.1f} s ({out['speedup']:.1f}× the batch); "
            f"max |Δθ_RZ| batch vs alone {out['max_abs_diff_theta_rz']:.1e}"
        )


if __name__ == "__main__":
    main()
