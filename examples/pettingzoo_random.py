"""One field as a PettingZoo ``ParallelEnv``: the coordinator and a zone agent per zone.

Agents ``coordinator`` (``Discrete(2)``: irrigate today or not) and ``zone_1`` … ``zone_M``
(``Box(0, u_max)``: the amount in m/day). A zone's observation ends with the decision c
applied on the previous day (a parallel API takes every action at once, so today's c is not
known yet). This runs random agents, as PettingZoo's usage examples do; put your own policies
in ``act``. PettingZoo is in scmarl's ``dev`` extra (``pip install pettingzoo``).

Run ``python examples/pettingzoo_random.py`` (three 30-day episodes, a few seconds).
"""

from __future__ import annotations

import argparse

import torch

from scmarl.envs import IrrigationEnvConfig
from scmarl.envs.pettingzoo_view import parallel_env
from scmarl.physics.solver import SolverConfig


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--days", type=int, default=30, help="days per episode")
    p.add_argument("--steps-per-day", type=int, default=4, help="solver steps (paper: 48)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    torch.set_num_threads(1)

    config = IrrigationEnvConfig(
        episode_days=args.days, solver=SolverConfig(steps_per_day=args.steps_per_day)
    )
    env = parallel_env(config=config)
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(args.seed + i)

    def act(agent: str, observation):
        """The agent's action for its observation (random here)."""
        return env.action_space(agent).sample()

    for episode in range(args.episodes):
        observations, infos = env.reset(seed=args.seed + episode)
        returns = dict.fromkeys(env.agents, 0.0)
        water_mm = 0.0
        while env.agents:
            actions = {agent: act(agent, observations[agent]) for agent in env.agents}
            observations, rewards, terminations, truncations, infos = env.step(actions)
            for agent, reward in rewards.items():
                returns[agent] += reward
            water_mm += sum(infos[z]["irrigation_mm"] for z in env.zone_agents)
        summary = ", ".join(f"{agent}={r:.4g}" for agent, r in returns.items())
        print(f"episode {episode + 1}: returns {summary}; {water_mm:.0f} mm applied in all")
    env.close()


if __name__ == "__main__":
    main()
