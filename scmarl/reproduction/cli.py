"""``scmarl reproduce``: the paper's experiment at its own protocol, resumable.

Examples::

    scmarl reproduce --out runs/reproduction                   # everything, 10 seeds, 2 workers
    scmarl reproduce --out runs/reproduction --parts table1 table3   # only these parts
    scmarl reproduce --out DIR --runs /shared/runs --workers 8       # runs kept elsewhere
    scmarl reproduce --out DIR --field-csv my_field.csv              # on your own field
"""

from __future__ import annotations

import argparse

from scmarl.cli_support import check_output_dir, non_negative_int, positive_int
from scmarl.estimates import Cost, check_cost, season_cost
from scmarl.training.cli import training_request_cost

#: Days of an evaluation season (15 May – 4 Sep), for the estimate.
SEASON_DAYS = 113

#: Default reproduction folder.
DEFAULT_OUT = "runs/reproduction"


def reproduction_cost(args: argparse.Namespace) -> Cost:
    """A lower estimate of the reproduction's cost: the training runs (``--workers`` at a time)
    and the closed-loop seasons; the oracle and the MPC's searches come on top."""
    from scmarl.reproduction.protocol import (
        BEYOND_METHODS,
        HELDOUT_SCHEDULERS,
        HELDOUT_SEASONS,
        PROTOCOL_ALGOS,
        PROTOCOL_PROFILE,
    )
    from scmarl.training.config import TrainConfig

    config = TrainConfig.from_profile(PROTOCOL_PROFILE, field_csv=args.field_csv)
    fields: dict = {}
    run = training_request_cost(config, fields)
    (field,) = fields.values()
    beyond = [BEYOND_METHODS[m] for m in args.beyond_methods] if "beyond" in args.parts else []
    beyond_ppo = sum(m.algo is not None and m.ppo for m in beyond)
    runs = args.seeds * len(PROTOCOL_ALGOS) + args.beyond_seeds * beyond_ppo
    at_once = max(1, min(args.workers, runs))
    per_seed = (
        args.noise_seeds * len(PROTOCOL_ALGOS)
        + args.mpc_noise_seeds * 2
        + args.heldout_noise_seeds * len(HELDOUT_SEASONS) * len(HELDOUT_SCHEDULERS)
        + max(args.generated_seasons, 0) * len(HELDOUT_SCHEDULERS)
    )
    beyond_seasons = (len(beyond) + 2) * args.beyond_seeds * args.heldout_noise_seeds * len(
        HELDOUT_SEASONS
    ) + (sum(m.generated for m in beyond) + 2) * args.beyond_generated
    seasons = season_cost(
        seasons=args.seeds * per_seed + (beyond_seasons if beyond else 0),
        days=SEASON_DAYS,
        zones=field.n_zones,
        nodes=field.grid.n_nodes,
    )
    training = Cost(
        run.seconds * runs / at_once,
        run.memory_bytes * at_once,
        f"{runs:,} training runs of {run.what}, {at_once} at a time",
    )
    return training + seasons


def _run(args: argparse.Namespace) -> int:
    from scmarl.reproduction.pipeline import reproduce
    from scmarl.reproduction.protocol import ReproduceConfig

    check_output_dir(args.out, "--out")
    if args.runs is not None:
        check_output_dir(args.runs, "--runs")
    check_cost(reproduction_cost(args), "scmarl reproduce", force=args.force)

    cfg = ReproduceConfig(
        out_dir=args.out,
        runs_dir=args.runs,
        seeds=args.seeds,
        workers=args.workers,
        season_workers=args.workers,
        address=args.address,
        noise_seeds=args.noise_seeds,
        mpc_noise_seeds=args.mpc_noise_seeds,
        heldout_noise_seeds=args.heldout_noise_seeds,
        generated_seasons=args.generated_seasons,
        alignment_states=args.alignment_states,
        parts=tuple(args.parts),
        progress=not args.no_progress,
        field_csv=args.field_csv,
        beyond_seeds=args.beyond_seeds,
        beyond_methods=tuple(args.beyond_methods),
        beyond_generated=args.beyond_generated,
    )
    results = reproduce(cfg)
    for claim, v in results["verdicts"].items():
        print(f"{claim}: {v['verdict']}")
    print(f"report: {cfg.out_path / 'REPORT.md'}")
    return 0


def add_reproduce_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``reproduce`` on an ``argparse`` subparsers object (handler in ``func``)."""
    from scmarl.reproduction.protocol import (
        BEYOND_METHODS,
        DEFAULT_ALIGNMENT_STATES,
        DEFAULT_BEYOND_GENERATED,
        DEFAULT_BEYOND_SEEDS,
        DEFAULT_GENERATED_SEASONS,
        DEFAULT_HELDOUT_NOISE_SEEDS,
        DEFAULT_MPC_NOISE_SEEDS,
        DEFAULT_NOISE_SEEDS,
        DEFAULT_TRAINING_SEEDS,
        DEFAULT_WORKERS,
        PARTS,
    )

    p = subparsers.add_parser(
        "reproduce",
        help="the paper's experiment at its own protocol (train, Tables 1-4, held-out, oracle)",
        description="Train SCMARL, DMARL, the centralized and the decentralized agents on "
        "--seeds seeds x 9,800 episodes (paper profile) and the surrogate, then compute the "
        "paper's Tables 1-4, the learning curves, held-out and generated seasons and the "
        "oracle gaps into OUT/results.json and OUT/REPORT.md. Every part is kept as it "
        "finishes; a rerun picks up from what OUT holds (docs/reproduction.md).",
    )
    p.add_argument("--out", default=DEFAULT_OUT, help=f"reproduction folder ({DEFAULT_OUT})")
    p.add_argument("--runs", default=None, help="training runs folder (default OUT/runs)")
    p.add_argument(
        "--seeds",
        type=positive_int,
        default=DEFAULT_TRAINING_SEEDS,
        help=f"training seeds 0..N-1 per algorithm (default {DEFAULT_TRAINING_SEEDS})",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=DEFAULT_WORKERS,
        help=f"Ray workers of the training and of the season parts, one weather's seasons "
        f"per task (default {DEFAULT_WORKERS}; 1: the seasons run in this process)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="a running Ray cluster ('auto' or HOST:PORT) for the training and the seasons "
        "(default: a local instance on this machine)",
    )
    p.add_argument("--noise-seeds", type=positive_int, default=DEFAULT_NOISE_SEEDS)
    p.add_argument("--mpc-noise-seeds", type=positive_int, default=DEFAULT_MPC_NOISE_SEEDS)
    p.add_argument("--heldout-noise-seeds", type=positive_int, default=DEFAULT_HELDOUT_NOISE_SEEDS)
    p.add_argument(
        "--generated-seasons",
        type=int,
        default=DEFAULT_GENERATED_SEASONS,
        help=f"generated seasons, 0 to skip (default {DEFAULT_GENERATED_SEASONS})",
    )
    p.add_argument("--alignment-states", type=positive_int, default=DEFAULT_ALIGNMENT_STATES)
    p.add_argument(
        "--beyond-seeds",
        type=positive_int,
        default=DEFAULT_BEYOND_SEEDS,
        help=f"training seeds of each beyond method (default {DEFAULT_BEYOND_SEEDS})",
    )
    p.add_argument(
        "--beyond-methods",
        nargs="+",
        choices=list(BEYOND_METHODS),
        default=list(BEYOND_METHODS),
        metavar="METHOD",
        help=f"methods of the beyond part: {', '.join(BEYOND_METHODS)} (default: all)",
    )
    p.add_argument(
        "--beyond-generated",
        type=non_negative_int,
        default=DEFAULT_BEYOND_GENERATED,
        help="generated seasons of the beyond part, each with its own oracle solve; 0: "
        f"held-out only (default {DEFAULT_BEYOND_GENERATED})",
    )
    p.add_argument(
        "--parts",
        nargs="+",
        choices=PARTS,
        default=list(PARTS),
        metavar="PART",
        help=f"parts to run, in this order: {', '.join(PARTS)} (default: all)",
    )
    p.add_argument(
        "--field-csv",
        default=None,
        metavar="FILE",
        help="field CSV of every run and season (default: the field of the runs already in "
        "RUNS, else the Lethbridge field)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument(
        "--force",
        action="store_true",
        help="start even when the estimate exceeds the machine's memory or a day of compute",
    )
    p.set_defaults(func=_run)
    return p
