"""Time one PPO update and one collection at M = 3 and M = 24 zones, for both zone layouts.

For every (layout, M) it builds the trainer's pieces exactly as ``scmarl train`` does
(:func:`scmarl.training.make_env` on ``Field.synthetic(M, field_seed)``, ``make_agents``, one
``ClipPPOLoss`` + ``GAE`` + Adam per learning group), collects whole episodes of ``B`` fields with
a ``torchrl.collectors.Collector`` and times, per update,

* ``collection_s_per_update``: the collection of one batch (env + policy inference);
* ``prepare_s_per_update``: :meth:`scmarl.algorithms.Algorithm.prepare_batch` (successor
  augmentation, training rewards, GAE);
* ``optimise_s_per_update``: the PPO optimisation of the profile's schedule (``ppo_update`` or
  ``ppo_update_subsampled``);
* ``ppo_s_per_update`` = prepare + optimise: the PPO part of one update.

The first ``--warmup`` updates are run but not timed. It prints one JSON object with one row per
(layout, M), the ratio of ``ppo_s_per_update`` between the largest and the smallest M per layout,
and the machine, date and load average (timings are only comparable on a quiet machine). Target
of the stacked layout: ``ppo_s_per_update`` at M = 24 at most 2× that at M = 3.

Usage::

    python benchmarks/bench_zones.py                         # B=64, 2 timed updates, fast
    python benchmarks/bench_zones.py --envs 4 --updates 1 --steps-per-day 2 --episode-days 3
    python benchmarks/bench_zones.py --profile paper --layouts stacked \
        --env-kwargs '{"coordinator_inputs": "root_zone"}'     # θ_RZ per zone to the coordinator
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import tempfile
import time

import torch
from torchrl.collectors import Collector

from scmarl.algorithms import build_agents, get_algorithm
from scmarl.losses import ppo as ppo_lib
from scmarl.settings.env import ZONE_LAYOUTS
from scmarl.training import DEFAULT_PROFILE, PROFILE_NAMES, TrainConfig, make_env

#: Zone counts measured by default.
DEFAULT_ZONES = (3, 24)
#: Parallel fields B (the paper's batch of 64 episodes per update).
DEFAULT_ENVS = 64
#: Timed updates per (layout, M).
DEFAULT_UPDATES = 2
#: Untimed warm-up updates per (layout, M).
DEFAULT_WARMUP = 1
#: Upper bound of the stacked layout's PPO time at the largest M relative to the smallest.
TARGET_RATIO = 2.0


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _optimise(cfg: TrainConfig, batch, losses, optimisers, generator) -> dict:
    if cfg.schedule == "tensorforce":
        return ppo_lib.ppo_update_subsampled(
            batch,
            losses,
            optimisers,
            optimization_steps=cfg.optimization_steps,
            subsampling_fraction=cfg.subsampling_fraction,
            max_grad_norm=cfg.max_grad_norm,
            generator=generator,
        )
    return ppo_lib.ppo_update(
        batch,
        losses,
        optimisers,
        epochs=cfg.epochs,
        minibatch_size=cfg.minibatch_size,
        max_grad_norm=cfg.max_grad_norm,
        generator=generator,
    )


def _coordinator_width(env) -> int | None:
    """Width of the coordinator's flat observation (``None``: no coordinator group)."""
    spec = env.observation_spec
    if "coordinator" not in spec.keys():
        return None
    return int(sum(v.shape[-1] for k, v in spec["coordinator"].items(True, True)))


def measure(cfg: TrainConfig, updates: int, warmup: int) -> dict:
    """Time ``warmup + updates`` collections and PPO updates of ``cfg``; steady-state means.

    Args:
        cfg: the training configuration (its field, layout, profile and ``num_envs``).
        updates: timed updates.
        warmup: untimed updates before them.

    Returns:
        Per-update seconds of collection, ``prepare_batch``, the optimisation and their sum, and
        the number of learnable parameters.
    """
    torch.manual_seed(cfg.seed)
    env = make_env(cfg)
    base = env.base_env
    algorithm = get_algorithm(cfg.algo)
    agents = build_agents(cfg, env)
    losses = ppo_lib.make_group_losses(
        agents,
        gamma=cfg.gamma,
        lmbda=cfg.lmbda,
        clip_epsilon=cfg.clip_epsilon,
        entropy_coeff=cfg.entropy_coeff,
        critic_coeff=cfg.critic_coeff,
        critic_loss=cfg.critic_loss,
        normalize_advantage=cfg.normalize_advantage,
    )
    optimisers = ppo_lib.make_optimisers(losses, lr=cfg.lr)
    generator = torch.Generator().manual_seed(cfg.seed + 1)
    frames = cfg.num_envs * cfg.episode_days
    collector = Collector(
        env,
        agents.policy,
        frames_per_batch=frames,
        total_frames=(warmup + updates) * frames,
        reset_at_each_iter=True,
        auto_register_policy_transforms=False,
    )
    rows = []
    t_collect = time.perf_counter()
    for batch in collector:
        _sync(cfg.device)
        t0 = time.perf_counter()
        algorithm.prepare_batch(
            batch,
            agents,
            losses,
            reward_scale=cfg.reward_scale,
            next_decision=cfg.next_decision,
            r_c=base.config.r_c,
            beta_ca=base.config.beta_ca,
        )
        _sync(cfg.device)
        t1 = time.perf_counter()
        _optimise(cfg, batch, losses, optimisers, generator)
        _sync(cfg.device)
        t2 = time.perf_counter()
        rows.append((t0 - t_collect, t1 - t0, t2 - t1))
        t_collect = time.perf_counter()
    collector.shutdown()
    env.close(raise_if_closed=False)
    timed = rows[warmup:] or rows

    def mean(i: int) -> float:
        return sum(r[i] for r in timed) / len(timed)

    return {
        "collection_s_per_update": mean(0),
        "prepare_s_per_update": mean(1),
        "optimise_s_per_update": mean(2),
        "ppo_s_per_update": mean(1) + mean(2),
        "parameters": sum(p.numel() for p in agents.parameters()),
        "coordinator_observation": _coordinator_width(env),
        "learning_groups": len(losses),
        "timed_updates": len(timed),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--profile", choices=PROFILE_NAMES, default=DEFAULT_PROFILE)
    p.add_argument("--algo", choices=("scmarl", "dmarl"), default="scmarl")
    p.add_argument("--envs", type=int, default=DEFAULT_ENVS, help="parallel fields B")
    p.add_argument("--updates", type=int, default=DEFAULT_UPDATES, help="timed updates")
    p.add_argument("--warmup", type=int, default=DEFAULT_WARMUP, help="untimed updates first")
    p.add_argument("--zones", type=int, nargs="+", default=list(DEFAULT_ZONES))
    p.add_argument("--layouts", nargs="+", choices=ZONE_LAYOUTS, default=list(ZONE_LAYOUTS))
    p.add_argument("--share-zone-params", action="store_true", help="stacked: one shared net")
    p.add_argument("--field-seed", type=int, default=0, help="seed of Field.synthetic")
    p.add_argument("--steps-per-day", type=int, default=None, help="solver steps (default 48)")
    p.add_argument("--episode-days", type=int, default=None, help="default: the profile's (30)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="cpu")
    p.add_argument(
        "--env-kwargs", type=json.loads, default={}, help="JSON of env options, e.g. root_zone"
    )
    args = p.parse_args()
    if args.updates < 1 or args.warmup < 0 or args.envs < 1:
        p.error("--updates and --envs must be >= 1, --warmup >= 0")
    torch.set_num_threads(args.threads)

    overrides = {}
    if args.episode_days is not None:
        overrides["episode_days"] = args.episode_days
    results = []
    cfg = None
    scratch = tempfile.TemporaryDirectory(prefix="bench_zones_")  # nothing is written there
    for layout in args.layouts:
        for m in args.zones:
            cfg = TrainConfig.from_profile(
                args.profile,
                algo=args.algo,
                num_envs=args.envs,
                episodes=args.envs * (args.warmup + args.updates),
                zone_layout=layout,
                share_zone_params=args.share_zone_params,
                field_zones=m,
                field_seed=args.field_seed,
                steps_per_day=args.steps_per_day,
                num_threads=args.threads,
                device=args.device,
                out_dir=scratch.name,
                logger="none",
                progress=False,
                env_kwargs=args.env_kwargs,
                **overrides,
            )
            results.append(
                {"layout": layout, "zones": m, **measure(cfg, args.updates, args.warmup)}
            )

    scratch.cleanup()
    lo, hi = min(args.zones), max(args.zones)
    ratios = {}
    for layout in args.layouts:
        by_m = {r["zones"]: r["ppo_s_per_update"] for r in results if r["layout"] == layout}
        if lo != hi:
            ratios[layout] = by_m[hi] / by_m[lo]
    schedule_args = (
        {
            "optimization_steps": cfg.optimization_steps,
            "subsampling_fraction": cfg.subsampling_fraction,
        }
        if cfg.schedule == "tensorforce"
        else {"epochs": cfg.epochs, "minibatch_size": cfg.minibatch_size}
    )
    out = {
        "benchmark": "zones",
        "profile": cfg.profile,
        "schedule": cfg.schedule,
        **schedule_args,
        "algo": cfg.algo,
        "share_zone_params": cfg.share_zone_params,
        "device": cfg.device,
        "threads": args.threads,
        "num_envs": cfg.num_envs,
        "episode_days": cfg.episode_days,
        "steps_per_day": cfg.steps_per_day,
        "env_kwargs": cfg.env_kwargs,
        "field": f"Field.synthetic(M, seed={args.field_seed})",
        "updates": args.updates,
        "warmup": args.warmup,
        "results": results,
        f"ppo_ratio_m{hi}_vs_m{lo}": ratios,
        "target": f"stacked ppo_s_per_update at M={hi} <= {TARGET_RATIO}x that at M={lo}",
        "target_met": (ratios["stacked"] <= TARGET_RATIO) if "stacked" in ratios else None,
        "machine": {
            "processor": platform.processor(),
            "machine": platform.machine(),
            "cpu_count": os.cpu_count(),
            "torch": torch.__version__,
        },
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "loadavg": os.getloadavg(),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
