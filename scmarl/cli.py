"""The ``scmarl`` command line.

Examples::

    scmarl bench solver                 # zone-days/s of the torch solver vs per-column LSODA
    scmarl bench solver --json          # the same figures as one JSON object
    scmarl bench env --batch-sizes 1 64 # environment steps/s and its overhead over the solver
    scmarl train                        # SCMARL on the Lethbridge preset, paper defaults
    scmarl train --algo dmarl --episodes 960 --seeds 0-2
    scmarl imitate --windows 16         # behaviour cloning of the oracle (training windows)
    scmarl train --init-from runs/bc_scmarl_seed0   # PPO from the BC agents
    scmarl demo                         # a season on the Lethbridge field, built-in weather
    scmarl evaluate --scheduler triggered never --seeds 5   # the 2022 Lethbridge season
    scmarl compare --runs runs --seeds 5  # the paper's Tables 1 and 4 (trains what is missing)
    scmarl train --lr 1e-4 --print-config # every settings field is a flag; print, run nothing
    scmarl --debug evaluate --days 0      # a user error with its traceback

Errors: a mistake in the command (a bad flag value, an unusable file or folder, settings a run
folder cannot resume with) prints one line ``scmarl: error: ...`` to stderr and exits
:data:`EXIT_USAGE` (2); ``scmarl --debug CMD ...`` prints the traceback instead. The exception
types counted as such mistakes are :data:`USER_ERRORS` (and ``SystemExit`` with a message).

Start-up: building the parsers imports no torch, torchrl, numpy, matplotlib or Ray (every
``--help`` is fast); each handler imports what it needs when it runs.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import sys
import traceback
from collections.abc import Sequence
from typing import NoReturn

from scmarl.cli_support import (
    UserError,
    device_name,
    non_negative_int,
    positive_int,
    thread_count,
)

#: Exit status of a user error (as argparse's own errors).
EXIT_USAGE = 2
#: Exit status after Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = 130
#: Exceptions of a handler reported as one line (plus ``SystemExit`` with a message).
USER_ERRORS: tuple[type[BaseException], ...] = (
    UserError,
    ValueError,
    FileNotFoundError,
    FileExistsError,
    IsADirectoryError,
    NotADirectoryError,
    PermissionError,
)

#: ``OSError`` numbers of storage the user must free or fix (a full disk, a quota, a read-only
#: file system, a file past the size limit), also reported as one line.
STORAGE_ERRNOS = frozenset(
    getattr(errno, name) for name in ("ENOSPC", "EDQUOT", "EROFS", "EFBIG") if hasattr(errno, name)
)
#: What the one line adds to a storage error.
STORAGE_HINT = (
    "; no file was left half-written (the last good checkpoint and outputs stay): free space "
    "and run the command again (training resumes from its last checkpoint)"
)


class CommandLineError(SystemExit):
    """Exit with :data:`EXIT_USAGE` after a user error was printed; ``str()`` is the message.

    Attributes:
        message: the one-line message (without the ``scmarl: error:`` prefix).
    """

    def __init__(self, message: str) -> None:
        super().__init__(EXIT_USAGE)
        self.message = message

    def __str__(self) -> str:
        return self.message


def one_line(message: str) -> str:
    """A message on one line: its lines joined by spaces, whitespace collapsed.

    Examples:
        >>> one_line("missing inputs:\\n  scmarl train\\n  scmarl surrogate train")
        'missing inputs: scmarl train scmarl surrogate train'
    """
    return " ".join(message.split())


def error_message(err: BaseException) -> str:
    """The text of a user error (an ``OSError``'s file and reason; a ``SystemExit``'s message)."""
    if isinstance(err, SystemExit):
        return one_line(str(err.code))
    if isinstance(err, OSError) and err.filename is not None and err.strerror:
        return one_line(f"{err.filename}: {err.strerror}")
    return one_line(str(err) or type(err).__name__)


def fail(message: str) -> NoReturn:
    """Print ``scmarl: error: MESSAGE`` (one line) to stderr and exit with :data:`EXIT_USAGE`."""
    message = one_line(message)
    print(f"scmarl: error: {message}", file=sys.stderr)
    raise CommandLineError(message)


class CommandLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line ``scmarl: error: ...`` (no usage block);
    its sub-command parsers are of this class too."""

    def error(self, message: str) -> NoReturn:
        fail(f"{message} (see: {self.prog} --help)")


def _bench_solver(args: argparse.Namespace) -> int:
    from scmarl.bench.solver import format_table, run_solver_benchmark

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
        hydraulics=args.hydraulics,
        solver_threads=args.solver_threads,
    )
    if args.json:
        print(json.dumps({"solver_benchmark": rows}, indent=2))
    else:
        print(format_table(rows))
    return 0


def _bench_env(args: argparse.Namespace) -> int:
    from scmarl.bench.env import run_env_benchmark

    run_env_benchmark(
        args.batch_sizes, args.steps, json=args.json, warmup=args.warmup, device=args.device
    )
    return 0


def _imitation_flag_specs():
    """The flags of ``scmarl imitate`` from :class:`~scmarl.settings.imitation.ImitationConfig`."""
    from scmarl.flags import dataclass_flag_specs
    from scmarl.settings.imitation import ImitationConfig

    return tuple(dataclass_flag_specs(ImitationConfig))


def _imitate(args: argparse.Namespace) -> int:
    import dataclasses

    from scmarl.cli_support import check_output_dir
    from scmarl.flags import given_values
    from scmarl.settings.imitation import ImitationConfig
    from scmarl.training.cli import config_from_args, print_config

    config = config_from_args(args)
    icfg = ImitationConfig(**given_values(args, _imitation_flag_specs()))
    if args.print_config:
        print_config({"train": dataclasses.asdict(config), "imitation": dataclasses.asdict(icfg)})
        return 0
    from scmarl.training.imitation import imitate, run_folder

    check_output_dir(run_folder(config), "--out")
    result = imitate(config, icfg)
    cost = result.record["cost"]
    print(f"BC run folder: {result.run_dir}")
    print(
        f"oracle solve time {cost['oracle_solve_s']:.1f} s (teacher {cost['teacher_solve_s']:.1f} s"
        f", DAgger {cost['dagger_solve_s']:.1f} s), BC {cost['bc_s']:.1f} s"
    )
    print(f"PPO from it: scmarl train --init-from {result.run_dir} (and the same agent flags)")
    return 0


def _add_imitate_parser(sub) -> None:
    """``scmarl imitate``: the agents' ``train`` flags and the ``ImitationConfig`` flags."""
    from scmarl.cli_support import seed_int
    from scmarl.flags import add_flags
    from scmarl.settings.imitation import ET0_MODES, IDLE_ZONE_TARGETS, WINDOW_SOURCES
    from scmarl.training.cli import TRAIN_FLAG_ALIASES, profile_defaults_shown, train_flag_specs
    from scmarl.training.config import TRAIN_CHOICES
    from scmarl.training.profiles import DEFAULT_PROFILE, PROFILE_NAMES

    p = sub.add_parser(
        "imitate",
        help="pretrain agents by behaviour cloning of the oracle on training windows",
        description="Solve the oracle on training windows (never held-out seasons; cached), "
        "clone its decisions and amounts into the agents (optionally DAgger) and write a run "
        "folder that scmarl train --init-from starts PPO from (docs/training.md).",
    )
    p.add_argument(
        "--profile",
        choices=PROFILE_NAMES,
        default=None,
        help=f"training profile of the agents (default: {DEFAULT_PROFILE})",
    )
    p.add_argument("--config", default=None, help="JSON file of TrainConfig fields")
    p.add_argument(
        "--print-config", action="store_true", help="print the resolved settings and exit"
    )
    p.add_argument("--seed", type=seed_int, default=None, help="seed of the run (default 0)")
    teacher = p.add_argument_group("ImitationConfig fields", "the teacher's and BC's settings")
    add_flags(
        teacher,
        _imitation_flag_specs(),
        choices={
            "window_source": WINDOW_SOURCES,
            "et0_mode": ET0_MODES,
            "idle_zone_target": IDLE_ZONE_TARGETS,
        },
    )
    fields = p.add_argument_group("TrainConfig fields", "the agents' settings (as scmarl train)")
    add_flags(
        fields,
        train_flag_specs(),
        aliases=TRAIN_FLAG_ALIASES,
        choices=TRAIN_CHOICES,
        shown_defaults=profile_defaults_shown(),
        skip=("init_from",),
    )
    p.set_defaults(func=_imitate)


def build_parser() -> argparse.ArgumentParser:
    """The ``scmarl`` parser with every sub-command (imports nothing heavy)."""
    parser = CommandLineParser(prog="scmarl", description=__doc__.split("\n")[0])
    parser.add_argument(
        "--debug",
        action="store_true",
        help="show the traceback of an error instead of the one-line message",
    )
    parser.add_argument(
        "--threads",
        type=thread_count,
        default=None,
        help="torch intra-op threads (1 is fastest on a busy machine: OpenMP threads spin "
        "against other processes)",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    bench = sub.add_parser("bench", help="benchmarks that print numbers")
    bench_sub = bench.add_subparsers(dest="target", required=True)
    solver = bench_sub.add_parser("solver", help="batched Richards solver vs LSODA baseline")
    from scmarl.bench.defaults import (
        BENCHMARK_BATCH_SIZES,
        ENV_BENCH_BATCH_SIZES,
        ENV_BENCH_STEPS,
        ENV_BENCH_WARMUP,
        SOLVER_BASELINE_COLUMNS,
        SOLVER_BENCH_DAYS,
        SOLVER_BENCH_DTYPES,
    )
    from scmarl.settings.solver import (
        BACKEND_CHOICES,
        DEFAULT_BACKEND,
        HYDRAULICS_CHOICES,
        TIME_STEPPING_CHOICES,
    )

    solver.add_argument(
        "--batch", type=positive_int, nargs="+", default=list(BENCHMARK_BATCH_SIZES)
    )
    solver.add_argument(
        "--dtype", nargs="+", default=list(SOLVER_BENCH_DTYPES), choices=SOLVER_BENCH_DTYPES
    )
    solver.add_argument(
        "--device",
        type=device_name,
        nargs="+",
        default=None,
        help="devices to time (default: cpu, and cuda when available)",
    )
    solver.add_argument(
        "--days",
        type=positive_int,
        default=SOLVER_BENCH_DAYS,
        help="simulated days per measurement",
    )
    solver.add_argument(
        "--baseline-columns",
        type=positive_int,
        default=SOLVER_BASELINE_COLUMNS,
        help="columns run one at a time with LSODA for the baseline",
    )
    solver.add_argument(
        "--compile", action="store_true", help="fuse the residual evaluation with torch.compile"
    )
    solver.add_argument(
        "--time-stepping",
        nargs="+",
        default=["adaptive"],
        choices=TIME_STEPPING_CHOICES,
        help="time controls to time (default: adaptive, the solver's default)",
    )
    solver.add_argument(
        "--backend",
        default=DEFAULT_BACKEND,
        choices=BACKEND_CHOICES,
        help="auto: the compiled integrator on the CPU, torch elsewhere",
    )
    solver.add_argument(
        "--hydraulics",
        nargs="+",
        default=["closed_form"],
        choices=HYDRAULICS_CHOICES,
        help="how the compiled integrator evaluates Se and K (tabulated: per-soil tables)",
    )
    solver.add_argument(
        "--solver-threads",
        type=positive_int,
        default=1,
        help="threads the compiled integrator spreads the columns over (SolverConfig.threads)",
    )
    solver.add_argument("--json", action="store_true", help="print one JSON object")
    solver.set_defaults(func=_bench_solver)
    env = bench_sub.add_parser("env", help="environment steps/s vs the solver alone")
    env.add_argument(
        "--batch-sizes", type=positive_int, nargs="+", default=list(ENV_BENCH_BATCH_SIZES)
    )
    env.add_argument("--steps", type=positive_int, default=ENV_BENCH_STEPS, help="timed env steps")
    env.add_argument(
        "--warmup", type=non_negative_int, default=ENV_BENCH_WARMUP, help="untimed env steps"
    )
    env.add_argument("--device", type=device_name, default="cpu")
    env.add_argument("--json", action="store_true", help="print JSON instead of a table")
    env.set_defaults(func=_bench_env)

    from scmarl.advice.cli import add_advise_parser
    from scmarl.evaluation.parsers import add_compare_parser, add_evaluate_parser
    from scmarl.reproduction.cli import add_reproduce_parser
    from scmarl.surrogate.cli import add_surrogate_parser
    from scmarl.training.cli import add_train_parser
    from scmarl.training.sweep_cli import add_sweep_parser
    from scmarl.web.cli import add_serve_parser

    add_train_parser(sub)
    _add_imitate_parser(sub)
    add_sweep_parser(sub)
    add_reproduce_parser(sub)
    add_evaluate_parser(sub)
    add_surrogate_parser(sub)
    add_compare_parser(sub)
    add_advise_parser(sub)
    add_serve_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``scmarl`` console script.

    Returns:
        The handler's exit status (0 on success).

    Raises:
        SystemExit: status :data:`EXIT_USAGE` after a user error was printed as one line
            (:class:`CommandLineError`, whose ``str()`` is the message; with ``--debug`` the
            traceback is printed instead), or as argparse raises it.
    """
    args = build_parser().parse_args(argv)
    try:
        if args.threads is not None:
            import torch

            torch.set_num_threads(args.threads)
        return int(args.func(args) or 0)
    except CommandLineError:
        raise
    except BrokenPipeError:  # `scmarl ... --print-config | head`: the reader has what it wanted
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's last flush fails quietly
        return 0
    except KeyboardInterrupt:
        if args.debug:
            raise
        print("scmarl: interrupted", file=sys.stderr)
        raise SystemExit(EXIT_INTERRUPTED) from None
    except (*USER_ERRORS, SystemExit, OSError) as err:
        if isinstance(err, SystemExit) and not isinstance(err.code, str):
            raise
        if isinstance(err, OSError) and not isinstance(err, USER_ERRORS):
            if err.errno not in STORAGE_ERRNOS:
                raise
            err = OSError(err.errno, f"{err.strerror or err}{STORAGE_HINT}", err.filename)
        if args.debug:
            traceback.print_exc()
            raise CommandLineError(error_message(err)) from err
        fail(error_message(err))


if __name__ == "__main__":
    sys.exit(main())
