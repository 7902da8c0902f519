"""``scmarl train``: the command-line front of :func:`scmarl.training.train`.

Settings come from a training profile (``--profile``, see :mod:`scmarl.training.profiles`),
then a ``--config`` JSON file of ``TrainConfig`` fields, then the explicit flags, each
overriding the one before.

Examples::

    scmarl train                                  # SCMARL, Lethbridge, the default profile
    scmarl train --profile paper                  # every hyperparameter of the paper
    scmarl train --profile legacy                 # minibatch 64 × 20 epochs (the old trainer)
    scmarl train --schedule minibatch-epochs      # the default profile, SB3-style optimisation
    scmarl train --lr 3e-4 --optimization-steps 10 --subsampling-fraction 0.5
    scmarl train --algo dmarl --episodes 640 --envs 64 --seed 3 --steps-per-day 12
    scmarl train --algo decentralized             # one hybrid agent per zone (LB-MA-MPC)
    scmarl train --seeds 0-9 --out runs/paper     # 10 sequential runs + mean ± std figure
    scmarl train --config my.json --logger wandb  # TrainConfig fields from JSON (offline W&B)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from scmarl.training.profiles import DEFAULT_PROFILE, PROFILE_NAMES
from scmarl.training.trainer import LOGGERS, SCHEDULES, TRAIN_ALGORITHMS, TrainConfig, train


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
                seeds.extend(range(lo, hi + 1))
            elif part:
                seeds.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"seeds must look like 0-9 or 0,1,2; got {text!r}"
        ) from None
    if not seeds:
        raise argparse.ArgumentTypeError("no seeds given")
    return seeds


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """TrainConfig: profile ← ``--config`` JSON ← explicit flags.

    The profile is ``--profile`` if given, else the JSON's ``profile`` entry (e.g. a run's
    ``config.json``) if set, else :data:`~scmarl.training.profiles.DEFAULT_PROFILE`.
    """
    data: dict = {}
    if args.config:
        data = json.loads(Path(args.config).read_text())
        if not isinstance(data, dict):
            raise ValueError(f"{args.config} must hold a JSON object of TrainConfig fields")
    profile = args.profile or data.pop("profile", None) or DEFAULT_PROFILE
    data.pop("profile", None)
    flags = {
        "algo": args.algo,
        "episodes": args.episodes,
        "seed": args.seed,
        "seeds": args.seeds,
        "num_envs": args.envs,
        "out_dir": args.out,
        "logger": args.logger,
        "device": args.device,
        "run_name": args.name,
        "schedule": args.schedule,
        "lr": args.lr,
        "optimization_steps": args.optimization_steps,
        "subsampling_fraction": args.subsampling_fraction,
        "steps_per_day": args.steps_per_day,
    }
    data.update({k: v for k, v in flags.items() if v is not None})
    if args.no_progress:
        data["progress"] = False
    return TrainConfig.from_profile(profile, **data)


def _run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    result = train(config)
    print(f"run folder: {result.run_dir}")
    if result.figure is not None:
        print(f"reward curves: {result.figure}")
    return 0


def add_train_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``train`` on an ``argparse`` subparsers object (handler in ``func``)."""
    p = subparsers.add_parser(
        "train",
        help="train SCMARL / DMARL / centralized agents with PPO",
        description=__doc__.split("\n")[0],
    )
    p.add_argument(
        "--algo",
        choices=TRAIN_ALGORITHMS,
        default=None,
        help="default: scmarl; decentralized = one hybrid agent per zone (LB-MA-MPC)",
    )
    p.add_argument(
        "--profile",
        choices=PROFILE_NAMES,
        default=None,
        help=f"training profile (default: {DEFAULT_PROFILE}, or the --config file's profile)",
    )
    p.add_argument("--episodes", type=int, default=None, help="default: 9800 (paper)")
    seeds = p.add_mutually_exclusive_group()
    seeds.add_argument("--seed", type=int, default=None, help="one run (default 0)")
    seeds.add_argument(
        "--seeds", type=parse_seeds, default=None, help="sequential runs, e.g. 0-9 or 0,3,7"
    )
    p.add_argument("--envs", type=int, default=None, help="parallel fields B (default 64)")
    p.add_argument("--out", default=None, help="parent folder of the run folders (default runs)")
    p.add_argument("--name", default=None, help="run folder name (default {algo}_seed{seed})")
    p.add_argument("--logger", choices=LOGGERS, default=None, help="default: csv")
    p.add_argument(
        "--schedule", choices=SCHEDULES, default=None, help="PPO schedule (default: the profile's)"
    )
    p.add_argument("--lr", type=float, default=None, help="learning rate (paper: 1e-5)")
    p.add_argument(
        "--optimization-steps",
        type=int,
        default=None,
        help="tensorforce schedule: optimiser steps per update (paper: 20)",
    )
    p.add_argument(
        "--subsampling-fraction",
        type=float,
        default=None,
        help="tensorforce schedule: fraction of the batch per step (paper: 0.33)",
    )
    p.add_argument(
        "--steps-per-day", type=int, default=None, help="solver steps per day (default 48)"
    )
    p.add_argument("--config", default=None, help="JSON file of TrainConfig fields")
    p.add_argument("--device", default=None, help="cpu or cuda (default cpu)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)
    return p
