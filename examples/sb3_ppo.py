"""Train Stable-Baselines3 PPO on the Gymnasium view (one centralized agent, box action layout).

``scmarl/Irrigation-v0`` with ``action_layout="box"`` gives one ``Box`` action of 1 + M values:
component 0 ≥ 0.5 irrigates (c = 1), components 1 … M are the zone amounts in m/day. The
observation is one flat ``Box`` (every zone's θ profile, ET0, Kc, rain). SB3 is in scmarl's
``dev`` extra (``pip install stable-baselines3``).

Run ``python examples/sb3_ppo.py`` (a few thousand steps, under a minute) or
``--timesteps 200000 --steps-per-day 48`` for a real run.
"""

from __future__ import annotations

import argparse

import gymnasium
import numpy as np
import torch
from stable_baselines3 import PPO

import scmarl.envs  # noqa: F401  (registers scmarl/Irrigation-v0)
from scmarl.envs import GYM_ENV_ID, IrrigationEnvConfig
from scmarl.physics.solver import SolverConfig


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--timesteps", type=int, default=4096, help="PPO environment steps")
    p.add_argument("--n-steps", type=int, default=512, help="steps per PPO rollout")
    p.add_argument("--days", type=int, default=30, help="days per episode")
    p.add_argument("--steps-per-day", type=int, default=4, help="solver steps (paper: 48)")
    p.add_argument("--eval-episodes", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    torch.set_num_threads(1)

    config = IrrigationEnvConfig(
        episode_days=args.days, solver=SolverConfig(steps_per_day=args.steps_per_day)
    )
    env = gymnasium.make(GYM_ENV_ID, config=config, action_layout="box")
    model = PPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=64, seed=args.seed, verbose=0)
    model.learn(total_timesteps=args.timesteps)

    # Evaluate the deterministic policy on a few new episodes.
    returns, irrigations = [], []
    obs, _ = env.reset(seed=args.seed + 1)
    for _ in range(args.eval_episodes):
        total, events, done = 0.0, 0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            total, events = total + reward, events + info["irrigate"]
            done = terminated or truncated
        returns.append(total)
        irrigations.append(events)
        obs, _ = env.reset()
    print(
        f"trained {model.num_timesteps} steps: mean episode reward {np.mean(returns):.4g}, "
        f"{np.mean(irrigations):.1f} irrigation days per {args.days}-day episode"
    )


if __name__ == "__main__":
    main()
