"""``scmarl train``: the command-line front of :func:`scmarl.training.train`.

Every :class:`~scmarl.training.TrainConfig` field is a flag (``num_envs`` → ``--num-envs``,
generated from the dataclass by :mod:`scmarl.flags`; ``--envs``, ``--out`` and ``--name`` are
short spellings of ``--num-envs``, ``--out-dir`` and ``--run-name``). Settings come from a
training profile (``--profile``, see :mod:`scmarl.training.profiles`), then a ``--config`` JSON
file of ``TrainConfig`` fields, then the explicit flags, each overriding the one before;
``--print-config`` prints the resolved settings as JSON and trains nothing.

Examples::

    scmarl train                                  # SCMARL, Lethbridge, the default profile
    scmarl train --profile paper                  # every hyperparameter of the paper
    scmarl train --profile legacy                 # minibatch 64 × 20 epochs (the old trainer)
    scmarl train --schedule minibatch-epochs      # the default profile, SB3-style optimisation
    scmarl train --lr 3e-4 --optimization-steps 10 --subsampling-fraction 0.5
    scmarl train --algo dmarl --episodes 640 --envs 64 --seed 3 --steps-per-day 12
    scmarl train --hidden 128 128 --max-grad-norm none --no-normalize-advantage
    scmarl train --algo decentralized             # one hybrid agent per zone (LB-MA-MPC)
    scmarl train --seeds 0-9 --out runs/paper     # 10 sequential runs + mean ± std figure
    scmarl train --config my.json --logger wandb  # TrainConfig fields from JSON (offline W&B)
    scmarl train --config runs/scmarl_seed0/config.json --print-config   # what would run
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from functools import cache
from pathlib import Path
from typing import Any

from scmarl.cli_support import (
    SEED_RANGE,
    SEED_RANGE_TEXT,
    UserError,
    check_output_dir,
    seed_int,
)
from scmarl.estimates import Cost, check_cost, training_cost
from scmarl.flags import (
    FlagSpec,
    add_flags,
    clean_doc,
    dataclass_flag_specs,
    format_default,
    given_values,
)
from scmarl.training.config import MAX_SEEDS, TRAIN_CHOICES, TrainConfig
from scmarl.training.profiles import (
    DEFAULT_PROFILE,
    PROFILE_FIELDS,
    PROFILE_NAMES,
    TRAINING_PROFILES,
)

#: Short spellings of some ``TrainConfig`` flags, kept from earlier versions.
TRAIN_FLAG_ALIASES = {"num_envs": ("--envs",), "out_dir": ("--out",), "run_name": ("--name",)}
#: ``TrainConfig`` fields whose flags are written by hand: ``--profile`` picks the profile layer
#: (below the ``--config`` file), ``--seed`` and ``--seeds`` exclude each other.
HAND_WRITTEN_FIELDS = ("profile", "seed", "seeds")


@cache
def train_flag_specs() -> tuple[FlagSpec, ...]:
    """The generated flags of ``scmarl train``: every ``TrainConfig`` field but
    :data:`HAND_WRITTEN_FIELDS`."""
    return tuple(dataclass_flag_specs(TrainConfig, skip=HAND_WRITTEN_FIELDS))


def parse_seeds(text: str) -> list[int]:
    """``"0-9"`` → [0, …, 9]; ``"0,2,5"`` → [0, 2, 5]; ranges and lists combine."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(v) for v in part.split("-"))
                if hi < lo:
                    raise ValueError
                if hi - lo + 1 + len(seeds) > MAX_SEEDS:
                    raise argparse.ArgumentTypeError(
                        f"{text!r} lists more than {MAX_SEEDS} seeds (one run each)"
                    )
                seeds.extend(range(lo, hi + 1))
            elif part:
                seeds.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"seeds must look like 0-9 or 0,1,2; got {text!r}"
        ) from None
    if not seeds:
        raise argparse.ArgumentTypeError("no seeds given")
    lo, hi = SEED_RANGE
    if len(seeds) > MAX_SEEDS or not all(lo <= s <= hi for s in seeds):
        raise argparse.ArgumentTypeError(
            f"seeds must be at most {MAX_SEEDS} integers in {SEED_RANGE_TEXT}; got {text!r}"
        )
    return seeds


def read_config_file(path: str | Path, flag: str = "--config") -> dict[str, Any]:
    """The JSON object of ``TrainConfig`` fields in ``path``.

    Raises:
        UserError: the file is missing, unreadable, not JSON or not a JSON object.
    """
    try:
        data = json.loads(Path(path).read_text())
    except OSError as err:
        raise UserError(f"{flag} {path}: {err.strerror or err}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise UserError(f"{flag} {path}: not a JSON file ({err})") from None
    except RecursionError:  # nested deeper than the decoder's recursion limit
        raise UserError(f"{flag} {path}: its JSON nests too deeply to be settings") from None
    if not isinstance(data, dict):
        raise UserError(f"{flag} {path} must hold a JSON object of TrainConfig fields")
    return data


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """TrainConfig: profile ← ``--config`` JSON ← explicit flags.

    The profile is ``--profile`` if given, else the JSON's ``profile`` entry (e.g. a run's
    ``config.json``) if set, else :data:`~scmarl.training.profiles.DEFAULT_PROFILE`.

    Raises:
        ValueError: an unreadable ``--config`` file, an unknown field or an invalid value.
    """
    data: dict = read_config_file(args.config) if getattr(args, "config", None) else {}
    profile = getattr(args, "profile", None) or data.pop("profile", None) or DEFAULT_PROFILE
    data.pop("profile", None)
    data.update(given_values(args, train_flag_specs()))
    for name in ("seed", "seeds"):
        if getattr(args, name, None) is not None:
            data[name] = getattr(args, name)
    return TrainConfig.from_profile(profile, **data)


def run_folder(config: TrainConfig) -> Path:
    """The folder :func:`~scmarl.training.train` writes (the parent folder for several seeds)."""
    default = config.algo if config.seeds else f"{config.algo}_seed{config.seed}"
    return Path(config.out_dir) / (config.run_name or default)


def print_config(data: Any) -> None:
    """Print resolved settings as JSON (tuples as lists, other objects as text)."""
    print(json.dumps(data, indent=2, default=str))


def training_request_cost(config: TrainConfig, fields: dict | None = None) -> Cost:
    """The estimated cost of ``config``'s runs (:mod:`scmarl.estimates`; all its seeds).

    ``fields`` caches the fields built, by their settings, across the runs of a sweep.
    """
    key = (config.field_csv, config.field_zones, config.field_seed, config.zone)
    fields = {} if fields is None else fields
    if key not in fields:
        fields[key] = config.make_field()
    field = fields[key]
    env = config.env_kwargs or {}
    forecast_days = env.get("forecast_days", 0) if isinstance(env, dict) else 0
    one = training_cost(
        episodes=config.episodes,
        episode_days=config.episode_days,
        num_envs=config.num_envs,
        zones=field.n_zones,
        nodes=field.grid.n_nodes,
        hidden=tuple(config.hidden),
        extra_inputs=3 * (1 + (forecast_days if isinstance(forecast_days, int) else 0)),
    )
    runs = len(config.seeds) if config.seeds else 1
    what = f"{runs} runs of {one.what}" if runs > 1 else one.what
    return Cost(one.seconds * runs, one.memory_bytes, what)


def _run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    if getattr(args, "print_config", False):
        print_config(dataclasses.asdict(config))
        return 0
    check_output_dir(run_folder(config), "--out")
    check_cost(training_request_cost(config), "scmarl train", force=args.force)
    from scmarl.training.trainer import train

    result = train(config)
    if result.trained_updates == 0:
        print(
            f"{result.run_dir} was already finished: nothing was trained (a larger --episodes "
            "continues it, --no-resume trains it again from the start)"
        )
    print(f"run folder: {result.run_dir}")
    if result.figure is not None:
        print(f"reward curves: {result.figure}")
    return 0


def profile_defaults_shown() -> dict[str, str]:
    """How ``--help`` states the defaults of the fields a profile sets."""
    values = TRAINING_PROFILES[DEFAULT_PROFILE]
    return {
        name: f"{format_default(values[name])}, the {DEFAULT_PROFILE} profile's"
        for name in PROFILE_FIELDS
    }


def add_train_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``train`` on an ``argparse`` subparsers object (handler in ``func``)."""
    p = subparsers.add_parser(
        "train",
        help="train SCMARL / DMARL / centralized agents with PPO",
        description=clean_doc(__doc__.split("\n")[0])
        + " Precedence: defaults < --profile < --config "
        "JSON < flags.",
    )
    p.add_argument(
        "--profile",
        choices=PROFILE_NAMES,
        default=None,
        help=f"training profile (default: {DEFAULT_PROFILE}, or the --config file's profile)",
    )
    p.add_argument("--config", default=None, help="JSON file of TrainConfig fields")
    p.add_argument(
        "--print-config",
        action="store_true",
        help="print the resolved TrainConfig as JSON and exit (trains nothing)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="start even when the estimate exceeds the machine's memory or a day of compute",
    )
    seeds = p.add_mutually_exclusive_group()
    seeds.add_argument("--seed", type=seed_int, default=None, help="one run (default 0)")
    seeds.add_argument(
        "--seeds", type=parse_seeds, default=None, help="sequential runs, e.g. 0-9 or 0,3,7"
    )
    fields = p.add_argument_group(
        "TrainConfig fields", "one flag per field (defaults: the dataclass's and the profile's)"
    )
    add_flags(
        fields,
        train_flag_specs(),
        aliases=TRAIN_FLAG_ALIASES,
        choices=TRAIN_CHOICES,
        shown_defaults=profile_defaults_shown(),
    )
    p.set_defaults(func=_run)
    return p
