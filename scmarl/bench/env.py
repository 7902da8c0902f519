"""Throughput of :class:`~scmarl.envs.irrigation.IrrigationEnv` against the bare solver.

One *env step* is one field-day with all M zones; a batch of B fields makes B env steps per
``env.step`` call. The solver-only time advances the same ``[B, M, N]`` columns with the same
forcing through :meth:`~scmarl.physics.solver.RichardsSolver.step`, so
``overhead = env time / solver time − 1`` is what the environment adds (actions, noise, θ_RZ,
rewards, tensordicts, ``step_mdp``). Both are timed in alternation, step by step, so they see
the same machine load; ``non_solver_fraction`` is the share of the env step spent outside its
own solver call (measured inside the step, so insensitive to load changes between calls).
"""

from __future__ import annotations

import argparse
import json as _json
import time
from collections.abc import Sequence

import torch
from torchrl.envs.utils import step_mdp

from scmarl.bench.defaults import ENV_BENCH_BATCH_SIZES as DEFAULT_BATCH_SIZES
from scmarl.bench.defaults import ENV_BENCH_STEPS as DEFAULT_STEPS
from scmarl.bench.defaults import ENV_BENCH_WARMUP as DEFAULT_WARMUP
from scmarl.envs.irrigation import IrrigationEnv
from scmarl.physics.solver import DailyForcing
from scmarl.physics.units import MM_PER_M
from scmarl.settings.env import IrrigationEnvConfig

#: Irrigation prescribed in the benchmark on every day, for every zone [m/day] (c = 1).
BENCH_AMOUNT_M = 0.010


def _action_td(env: IrrigationEnv, td):
    td = td.clone()
    b = env.batch_size[0]
    td[env.coordinator_group, "action"] = torch.ones(b, 1, dtype=torch.int64, device=env.device)
    amounts = torch.full(
        (b, env.n_zones), BENCH_AMOUNT_M, dtype=env.observation_dtype, device=env.device
    )
    return env.set_zone_actions(td, amounts)


def run_env_benchmark(
    batch_sizes: Sequence[int] = DEFAULT_BATCH_SIZES,
    steps: int = DEFAULT_STEPS,
    json: bool = False,
    warmup: int = DEFAULT_WARMUP,
    device: str | torch.device = "cpu",
    config: IrrigationEnvConfig | None = None,
) -> list[dict]:
    """Measure env steps/s and the solver-only time for each batch size; print a table.

    Args:
        batch_sizes: numbers of fields B.
        steps: timed ``env.step`` calls per batch size (must not exceed the episode length).
        json: print one JSON document instead of a table.
        warmup: untimed steps before timing (solver and allocator warm-up).
        device: device of the env and the solver.
        config: env config (default: the training defaults with episodes long enough).

    Returns:
        One dict per batch size: ``batch_size``, ``n_zones``, ``steps``, ``env_s``,
        ``solver_s``, ``env_steps_per_s``, ``solver_steps_per_s``, ``overhead``.
    """
    if steps < 1 or warmup < 0:
        raise ValueError("steps must be >= 1 and warmup >= 0")
    config = config or IrrigationEnvConfig(episode_days=max(steps + warmup, 1))
    if steps + warmup > config.episode_days:
        raise ValueError("steps + warmup must not exceed config.episode_days")
    rows = []
    for b in batch_sizes:
        env = IrrigationEnv(batch_size=int(b), config=config, device=device, seed=0)
        inner = [0.0]
        solver_step = env.solver.step

        def timed_step(*args, _inner=inner, _step=solver_step, **kwargs):
            t = time.perf_counter()
            out = _step(*args, **kwargs)
            _inner[0] += time.perf_counter() - t
            return out

        env.solver.step = timed_step
        td = env.reset()
        u_mm = torch.full_like(env.heads[..., 0], BENCH_AMOUNT_M * MM_PER_M)
        env_s = solver_s = 0.0
        for i in range(warmup + steps):
            # Paired timing: the solver alone on the same columns and forcing right after the
            # env step, so both see the same machine load.
            heads, day = env.heads, env.day
            wx = {
                k: env.weather_at(k, day).unsqueeze(-1)
                for k in ("rain_mm", "et0_mm", "kc", "rooting_depth_m", "canopy_fraction")
            }
            forcing = DailyForcing(
                wx["rain_mm"],
                u_mm,
                wx["et0_mm"],
                wx["kc"],
                wx["rooting_depth_m"],
                wx["canopy_fraction"],
            )
            t0 = time.perf_counter()
            td = step_mdp(env.step(_action_td(env, td)))
            t1 = time.perf_counter()
            solver_step(heads, env.soil_parameters, env.stress_parameters, forcing)
            t2 = time.perf_counter()
            if i == warmup - 1:
                inner[0] = 0.0
            if i >= warmup:
                env_s += t1 - t0
                solver_s += t2 - t1
        env.solver.step = solver_step
        non_solver_s = env_s - inner[0]
        rows.append(
            {
                "batch_size": int(b),
                "n_zones": env.n_zones,
                "steps": steps,
                "env_s": env_s,
                "solver_s": solver_s,
                "env_steps_per_s": b * steps / env_s,
                "solver_steps_per_s": b * steps / solver_s,
                "overhead": env_s / solver_s - 1.0,
                "solver_in_env_s": inner[0],
                "non_solver_s": non_solver_s,
                "non_solver_fraction": non_solver_s / env_s,
            }
        )
    if json:
        print(_json.dumps({"benchmark": "env", "device": str(device), "results": rows}, indent=2))
    else:
        print(
            f"{'B':>6} {'env steps/s':>12} {'solver steps/s':>15} {'env s':>8} "
            f"{'solver s':>9} {'overhead':>9} {'non-solver':>11}"
        )
        for r in rows:
            print(
                f"{r['batch_size']:>6} {r['env_steps_per_s']:>12.1f} "
                f"{r['solver_steps_per_s']:>15.1f} {r['env_s']:>8.3f} {r['solver_s']:>9.3f} "
                f"{100 * r['overhead']:>8.1f}% {100 * r['non_solver_fraction']:>10.1f}%"
            )
    return rows


def main(argv: Sequence[str] | None = None) -> list[dict]:
    """Command line: ``python benchmarks/bench_env.py [--batch-sizes B ...] [--steps N] [--json]``.

    Returns the rows of :func:`run_env_benchmark`.
    """
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch-sizes", type=int, nargs="+", default=list(DEFAULT_BATCH_SIZES))
    p.add_argument("--steps", type=int, default=DEFAULT_STEPS)
    p.add_argument("--warmup", type=int, default=DEFAULT_WARMUP)
    p.add_argument("--device", default="cpu")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    a = p.parse_args(argv)
    return run_env_benchmark(a.batch_sizes, a.steps, json=a.json, warmup=a.warmup, device=a.device)
