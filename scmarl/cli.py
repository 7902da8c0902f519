"""The ``scmarl`` command line.

Examples::

    scmarl bench solver                 # zone-days/s of the torch solver vs per-column LSODA
    scmarl bench solver --json          # the same figures as one JSON object
    scmarl bench env --batch-sizes 1 64 # environment steps/s and its overhead over the solver
    scmarl train                        # SCMARL on the Lethbridge preset, paper defaults
    scmarl train --algo dmarl --episodes 960 --seeds 0-2
    scmarl demo                         # a season on the Lethbridge field, built-in weather
    scmarl evaluate --scheduler triggered never --seeds 5   # the 2022 Lethbridge season
    scmarl compare --runs runs --seeds 5  # the paper's Tables 1 and 4 (trains what is missing)
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence


def _bench_solver(args: argparse.Namespace) -> int:
    from scmarl.physics.benchmark import format_table, run_solver_benchmark

    rows = run_solver_benchmark(
        batch_sizes=args.batch,
        dtypes=args.dtype,
        devices=args.device,
        n_days=args.days,
        baseline_columns=args.baseline_columns,
        compile=args.compile,
        progress=not args.json,
        time_stepping=args.time_stepping,
        backend=args.backend,
    )
    if args.json:
        print(json.dumps({"solver_benchmark": rows}, indent=2))
    else:
        print(format_table(rows))
    return 0


def _bench_env(args: argparse.Namespace) -> int:
    from scmarl.envs.benchmark import run_env_benchmark

    run_env_benchmark(
        args.batch_sizes, args.steps, json=args.json, warmup=args.warmup, device=args.device
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="scmarl", description=__doc__.split("\n")[0])
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch intra-op threads (1 is fastest on a busy machine: OpenMP threads spin "
        "against other processes)",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    bench = sub.add_parser("bench", help="benchmarks that print numbers")
    bench_sub = bench.add_subparsers(dest="target", required=True)
    solver = bench_sub.add_parser("solver", help="batched Richards solver vs LSODA baseline")
    solver.add_argument("--batch", type=int, nargs="+", default=[1, 64, 1024, 4096])
    solver.add_argument(
        "--dtype", nargs="+", default=["float64", "float32"], choices=["float64", "float32"]
    )
    solver.add_argument(
        "--device",
        nargs="+",
        default=None,
        help="devices to time (default: cpu, and cuda when available)",
    )
    solver.add_argument("--days", type=int, default=6, help="simulated days per measurement")
    solver.add_argument(
        "--baseline-columns",
        type=int,
        default=3,
        help="columns run one at a time with LSODA for the baseline",
    )
    solver.add_argument(
        "--compile", action="store_true", help="fuse the residual evaluation with torch.compile"
    )
    solver.add_argument(
        "--time-stepping",
        nargs="+",
        default=["adaptive"],
        choices=["adaptive", "fixed"],
        help="time controls to time (default: adaptive, the solver's default)",
    )
    solver.add_argument(
        "--backend",
        default="auto",
        choices=["auto", "torch", "numba"],
        help="auto: the compiled integrator on the CPU, torch elsewhere",
    )
    solver.add_argument("--json", action="store_true", help="print one JSON object")
    solver.set_defaults(func=_bench_solver)
    from scmarl.envs.benchmark import DEFAULT_BATCH_SIZES, DEFAULT_STEPS, DEFAULT_WARMUP

    env = bench_sub.add_parser("env", help="environment steps/s vs the solver alone")
    env.add_argument("--batch-sizes", type=int, nargs="+", default=list(DEFAULT_BATCH_SIZES))
    env.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="timed env steps")
    env.add_argument("--warmup", type=int, default=DEFAULT_WARMUP, help="untimed env steps")
    env.add_argument("--device", default="cpu")
    env.add_argument("--json", action="store_true", help="print JSON instead of a table")
    env.set_defaults(func=_bench_env)

    from scmarl.evaluation.cli import add_evaluate_parser
    from scmarl.evaluation.compare import add_compare_parser
    from scmarl.surrogate.cli import add_surrogate_parser
    from scmarl.training.cli import add_train_parser
    from scmarl.training.sweep_cli import add_sweep_parser

    add_train_parser(sub)
    add_sweep_parser(sub)
    add_evaluate_parser(sub)
    add_surrogate_parser(sub)
    add_compare_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``scmarl`` console script."""
    args = build_parser().parse_args(argv)
    if args.threads is not None:
        import torch

        torch.set_num_threads(args.threads)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
