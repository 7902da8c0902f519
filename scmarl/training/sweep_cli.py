"""``scmarl sweep``: many training runs on Ray (the front of :mod:`scmarl.training.sweep`).

Every ``--algo`` × combination of ``--set`` values is one configuration; every configuration ×
seed is one run, trained in ``--out/{tag}/seed_{s}`` as ``scmarl train`` would, one Ray task of
one CPU each. Settings: ``--profile`` < ``--config`` JSON < ``TrainConfig`` field flags (as in
``scmarl train``: ``--lr 3e-4``, every field but those the sweep sets itself,
:data:`~scmarl.training.config.SWEEP_MANAGED_FIELDS`) < ``--set`` values; a field may not be
both a flag and a ``--set``. ``--set FIELD=V1,V2,...`` may repeat; values are read with the
field's type (``none`` for optional fields, ``true``/``false``, ``hidden=64x64,128x128``).
``--print-config`` prints every run's resolved settings as JSON and trains nothing. See
``docs/sweep.md``.

Examples::

    scmarl sweep --algo scmarl dmarl --seeds 0-9 --out runs/sweep         # 20 runs, all CPUs
    scmarl sweep --seeds 0-2 --set lr=1e-5,3e-4 --set hidden=64x64,128x128 --workers 4
    scmarl sweep --profile paper --seeds 0-9 --out /shared/sweep --address auto   # a cluster
    scmarl sweep --seeds 0-9 --set lr=1e-5,3e-4 --out runs/sweep --dry-run        # the plan
    scmarl sweep --seeds 0-2 --episodes 640 --set lr=1e-5,3e-4 --print-config    # settings
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from functools import cache

from scmarl.cli_support import check_output_dir
from scmarl.estimates import Cost, check_cost
from scmarl.flags import FlagSpec, add_flags, given_values
from scmarl.training.cli import (
    parse_seeds,
    print_config,
    profile_defaults_shown,
    read_config_file,
    train_flag_specs,
    training_request_cost,
)
from scmarl.training.config import LOGGERS, SWEEP_MANAGED_FIELDS, TRAIN_ALGORITHMS, TRAIN_CHOICES
from scmarl.training.profiles import DEFAULT_PROFILE, PROFILE_NAMES

#: Default sweep folder.
DEFAULT_OUT = "runs/sweep"
#: Default algorithms and seeds.
DEFAULT_ALGOS, DEFAULT_SEEDS = ("scmarl",), "0"
#: Exit codes: a run failed; Ray is missing or the command line is wrong (argparse's).
EXIT_FAILED_RUNS, EXIT_USAGE = 1, 2


@cache
def sweep_flag_specs() -> tuple[FlagSpec, ...]:
    """The ``TrainConfig`` field flags of ``scmarl sweep``: those of ``scmarl train`` but the
    fields the sweep sets itself (:data:`~scmarl.training.config.SWEEP_MANAGED_FIELDS`)."""
    return tuple(s for s in train_flag_specs() if s.name not in SWEEP_MANAGED_FIELDS)


def _override(text: str) -> tuple[str, list]:
    from scmarl.training.sweep.plan import parse_override

    try:
        return parse_override(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def sweep_cost(runs: list, workers: int | None) -> Cost:
    """The estimated cost of a sweep's runs, ``workers`` (default: every CPU) at a time."""
    from scmarl.training.sweep.ray import available_cpus

    fields: dict = {}
    costs = [training_request_cost(run.config, fields) for run in runs]
    at_once = max(1, min(workers or available_cpus(), len(runs)))
    return Cost(
        sum(c.seconds for c in costs) / at_once,
        max(c.memory_bytes for c in costs) * at_once,
        f"{len(runs)} runs, {at_once} at a time, the largest of {costs[0].what}",
    )


def _run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from scmarl.training import sweep
    from scmarl.training.sweep import ray as sweep_ray  # run_sweep's home (tests replace it)

    if args.address is not None and args.workers is not None:
        parser.error("--workers sizes a local Ray instance; a cluster (--address) has its own")
    if args.workers is not None and args.workers < 1:
        parser.error("--workers must be >= 1")
    grid: dict[str, list] = {}
    for name, values in args.set or []:
        if name in grid:
            parser.error(f"--set {name}=... given twice; list all values in one --set")
        grid[name] = values
    base: dict = {}
    if args.config:
        try:
            base = read_config_file(args.config)
        except ValueError as err:
            parser.error(str(err))
    flags = given_values(args, sweep_flag_specs())
    both = sorted(set(flags) & set(grid))
    if both:
        parser.error(f"{', '.join(both)}: given as a flag and as --set; use one of them")
    base.update(flags)
    try:
        runs = sweep.plan_sweep(
            args.out,
            args.algo,
            args.seeds,
            grid,
            profile=args.profile,
            base=base,
            logger=args.logger,
        )
    except ValueError as err:
        parser.error(str(err))
    if args.print_config:
        print_config({run.name: dataclasses.asdict(run.config) for run in runs})
        return 0
    if args.dry_run:
        for run in runs:
            try:
                finished, updates = sweep.inspect_run(run)
            except ValueError as err:
                parser.error(str(err))
            state = "finished" if finished else f"{updates}/{run.num_updates} updates"
            print(f"{run.name}\t{state}")
        return 0
    check_output_dir(args.out, "--out")
    check_cost(sweep_cost(runs, args.workers), "scmarl sweep", force=args.force)
    from scmarl.tracking import MEDIA_LOGGERS, check_available

    logger = runs[0].config.logger  # --logger, else the --config file's, else csv
    check_available(logger)  # before Ray starts: a missing package would fail every run
    meta = {
        "profile": runs[0].config.profile,
        "config_file": args.config,
        "algos": list(args.algo),
        "seeds": list(args.seeds),
        "grid": {k: [sweep.format_value(v) for v in vs] for k, vs in grid.items()},
        "workers": args.workers,
    }
    try:
        result = sweep_ray.run_sweep(
            runs,
            args.out,
            workers=args.workers,
            address=args.address,
            progress=not args.no_progress,
            meta=meta,
        )
    except ImportError:
        print(f"scmarl sweep needs Ray: {sweep.RAY_EXTRA_HINT}", file=sys.stderr)
        return EXIT_USAGE
    except ValueError as err:  # a run folder of other settings: nothing was started
        parser.error(str(err))
    out = result.out_dir
    print(f"summary: {out / sweep.SUMMARY_MD} ({sweep.SUMMARY_JSON})")
    if result.figure is not None:
        print(f"reward curves: {result.figure}")
    if logger in MEDIA_LOGGERS:  # the summary table and figure; csv keeps scalars only
        print(sweep.log_summary(logger, result))
    if result.failed:
        print(f"{len(result.failed)} of {len(runs)} runs failed:", file=sys.stderr)
        for o in result.failed:
            print(f"  {o.run.name}: {o.error} (run folder: {o.run.run_dir})", file=sys.stderr)
        return EXIT_FAILED_RUNS
    return 0


def add_sweep_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``sweep`` on an ``argparse`` subparsers object (handler in ``func``)."""
    p = subparsers.add_parser(
        "sweep",
        help="many training runs (algorithms × --set grid × seeds) in parallel on Ray",
        description="Train every --algo × --set combination × seed as one Ray task of one CPU, "
        "in OUT/{tag}/seed_{s}; skip finished runs, resume interrupted ones, and write "
        "OUT/sweep.json, sweep.md and sweep_rewards.png (docs/sweep.md).",
    )
    p.add_argument(
        "--algo",
        nargs="+",
        choices=TRAIN_ALGORITHMS,
        default=list(DEFAULT_ALGOS),
        metavar="ALGO",
        help=f"algorithms: {', '.join(TRAIN_ALGORITHMS)} (default: scmarl)",
    )
    p.add_argument(
        "--seeds",
        type=parse_seeds,
        default=parse_seeds(DEFAULT_SEEDS),
        help="seeds of every configuration, e.g. 0-9 or 0,3,7 (default 0)",
    )
    p.add_argument(
        "--profile",
        choices=PROFILE_NAMES,
        default=None,
        help=f"training profile (default: {DEFAULT_PROFILE}, or the --config file's profile)",
    )
    p.add_argument("--config", default=None, help="JSON file of TrainConfig fields")
    p.add_argument(
        "--set",
        action="append",
        type=_override,
        metavar="FIELD=V1,V2",
        help="TrainConfig field values to sweep (repeatable): lr=1e-5,3e-4, "
        "max_grad_norm=none,1.0, normalize_advantage=true,false, hidden=64x64,128x128",
    )
    p.add_argument(
        "--out",
        default=DEFAULT_OUT,
        help=f"sweep folder: runs in OUT/{{tag}}/seed_{{s}}, summary in OUT (default "
        f"{DEFAULT_OUT}); on a cluster, a path every node can write",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="CPUs of the local Ray instance, one run each (default: the available CPUs, "
        "at most one per run to train)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="join a running Ray cluster: auto or HOST:PORT (default: a local instance)",
    )
    p.add_argument("--logger", choices=LOGGERS, default=None, help="default: csv")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--force",
        action="store_true",
        help="start even when the estimate exceeds the machine's memory or a day of compute",
    )
    p.add_argument(
        "--dry-run", action="store_true", help="print the runs and their state; train nothing"
    )
    p.add_argument(
        "--print-config",
        action="store_true",
        help="print every run's resolved TrainConfig as JSON and exit (trains nothing)",
    )
    fields = p.add_argument_group(
        "TrainConfig fields",
        "shared by every run, below the --set values (the fields the sweep sets itself are "
        "its own flags above)",
    )
    add_flags(
        fields,
        sweep_flag_specs(),
        choices=TRAIN_CHOICES,
        shown_defaults=profile_defaults_shown(),
    )
    p.set_defaults(func=lambda args: _run(args, p))
    return p
