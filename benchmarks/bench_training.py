"""Time a short training run and report where the time goes; extrapolate to 9,800 episodes.

Splits each update into collection (environment + policy inference, the latter measured with
forward hooks on the joint policy), advantage (successor augmentation + GAE + episode metrics),
the PPO optimisation steps of the profile's schedule and the rest (logging, checkpoints);
``seconds_per_update`` is the trainer's wall time per update (its ``time/iteration_s``), with
the CSV logger and checkpoints of a default ``scmarl train``. The first update also pays the
collector / solver warm-up, so per-update figures are steady-state means over the updates after
the first; the paper-run estimate adds the first update's excess once.

Usage::

    python benchmarks/bench_training.py                      # B=64, 2 updates, default profile
    python benchmarks/bench_training.py --profile legacy     # minibatch 64 × 20 epochs
    python benchmarks/bench_training.py --envs 4 --updates 2 --steps-per-day 4 --episode-days 3 \
        --json
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import os
import platform
import tempfile
import time

import torch

from scmarl.training import DEFAULT_PROFILE, PROFILE_NAMES, TrainConfig, trainer
from scmarl.training.profiles import PAPER_EPISODES

#: Per-update time columns of the trainer's metrics rows.
TIME_KEYS = ("time/collect_s", "time/advantage_s", "time/update_s")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--profile", choices=PROFILE_NAMES, default=DEFAULT_PROFILE)
    p.add_argument("--algo", default="scmarl")
    p.add_argument("--envs", type=int, default=64, help="parallel fields B")
    p.add_argument("--updates", type=int, default=4, help="timed PPO updates")
    p.add_argument("--steps-per-day", type=int, default=None, help="solver steps (default 48)")
    p.add_argument("--episode-days", type=int, default=None, help="default: the profile's (30)")
    p.add_argument("--epochs", type=int, default=None, help="minibatch-epochs schedule only")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--compile", action="store_true", help="torch.compile the solver residual")
    p.add_argument("--device", default="cpu")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args()

    overrides = {}
    if args.episode_days is not None:
        overrides["episode_days"] = args.episode_days
    if args.epochs is not None:
        overrides["epochs"] = args.epochs
    # The run folder (CSV log, checkpoints) is the trainer's cost to time, not an output.
    scratch = tempfile.TemporaryDirectory(prefix="bench_training_")
    cfg = TrainConfig.from_profile(
        args.profile,
        algo=args.algo,
        episodes=args.envs * args.updates,
        num_envs=args.envs,
        steps_per_day=args.steps_per_day,
        compile_solver=args.compile,
        num_threads=args.threads,
        device=args.device,
        out_dir=scratch.name,
        logger="csv",
        progress=False,
        **overrides,
    )
    if args.epochs is not None and cfg.schedule != "minibatch-epochs":
        p.error(f"--epochs applies to the minibatch-epochs schedule only, not {cfg.schedule!r}")

    def sync() -> None:
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()

    policy_time = [0.0]
    policy_marks = []  # cumulative policy time at the end of each collection
    solver = {}
    build_agents, episode_metrics = trainer.build_agents, trainer.episode_metrics

    def timed_agents(config, env, *a, **kw):
        solver.update(dataclasses.asdict(env.base_env.config.solver))
        agents = build_agents(config, env, *a, **kw)
        start = {}

        def pre(module, inputs):
            sync()
            start["t"] = time.perf_counter()

        def post(module, inputs, output):
            sync()
            policy_time[0] += time.perf_counter() - start["t"]

        agents.policy.register_forward_pre_hook(pre)
        agents.policy.register_forward_hook(post)
        return agents

    def marked_metrics(*a, **kw):  # called once per update, after its collection
        policy_marks.append(policy_time[0])
        return episode_metrics(*a, **kw)

    trainer.build_agents, trainer.episode_metrics = timed_agents, marked_metrics
    try:
        t0 = time.perf_counter()
        result = trainer.train(cfg)
        wall = time.perf_counter() - t0
    finally:
        trainer.build_agents, trainer.episode_metrics = build_agents, episode_metrics
        scratch.cleanup()
    h = result.history
    policy = [b - a for a, b in zip([0.0, *policy_marks], policy_marks, strict=False)]
    # Wall time per update as the trainer lives it (logging and checkpoints included).
    totals = [r["time/iteration_s"] for r in h]
    steady = slice(1, None) if len(h) > 1 else slice(None)

    def mean(values) -> float:
        values = values[steady]
        return sum(values) / len(values)

    per_update = mean(totals)
    warmup_excess = totals[0] - per_update
    updates_per_run = math.ceil(PAPER_EPISODES / cfg.num_envs)
    schedule_args = (
        {
            "optimization_steps": cfg.optimization_steps,
            "subsampling_fraction": cfg.subsampling_fraction,
        }
        if cfg.schedule == "tensorforce"
        else {"epochs": cfg.epochs, "minibatch_size": cfg.minibatch_size}
    )
    out = {
        "benchmark": "training",
        "profile": cfg.profile,
        "schedule": cfg.schedule,
        **schedule_args,
        "algo": cfg.algo,
        "device": cfg.device,
        "num_envs": cfg.num_envs,
        "episode_days": cfg.episode_days,
        "steps_per_day": solver["steps_per_day"],
        "updates": len(h),
        "wall_s": wall,
        "seconds_per_update": per_update,
        "collection_s": mean([r["time/collect_s"] for r in h]),
        "policy_inference_s": mean(policy),
        "advantage_s": mean([r["time/advantage_s"] for r in h]),
        "ppo_s": mean([r["time/update_s"] for r in h]),
        "other_s": mean([r["time/iteration_s"] - sum(r[k] for k in TIME_KEYS) for r in h]),
        "warmup_excess_s": warmup_excess,
        "updates_per_run": updates_per_run,
        "minutes_per_paper_run": (per_update * updates_per_run + warmup_excess) / 60,
        "solver": solver,
        "machine": {
            "processor": platform.processor(),
            "machine": platform.machine(),
            "cpu_count": os.cpu_count(),
        },
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "loadavg": os.getloadavg(),
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return
    collect = sum(r["time/collect_s"] for r in h)
    parts = {
        "env_and_collector_s": collect - policy_time[0],
        "policy_inference_s": policy_time[0],
        "advantage_s": sum(r["time/advantage_s"] for r in h),
        "ppo_update_s": sum(r["time/update_s"] for r in h),
        "other_s": sum(r["time/iteration_s"] - sum(r[k] for k in TIME_KEYS) for r in h),
    }
    print(
        f"training benchmark: {cfg.algo}, profile {cfg.profile} ({cfg.schedule}), "
        f"B={cfg.num_envs}, {len(h)} updates, {cfg.device}"
    )
    for k, v in parts.items():
        print(f"  {k:22s} {v:8.2f} s  ({100 * v / sum(totals):5.1f} %)")
    print(f"  steady s/update        {per_update:8.2f} s")
    print(
        f"  {PAPER_EPISODES:,} episodes = {updates_per_run} updates at B={cfg.num_envs}: "
        f"~{out['minutes_per_paper_run']:.1f} min per run"
    )


if __name__ == "__main__":
    main()
