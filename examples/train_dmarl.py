"""Train the DMARL ablation with plain TorchRL pieces: a tutorial that reads top to bottom.

DMARL is SCMARL (``train_scmarl.py``) without the coordinator's decision in the local agents'
observations. The coordinator still decides each day whether the field is irrigated
(c ∈ {0, 1}) and the field still receives u_i = c·a_i, but each zone agent proposes its amount
a_i ∈ [0, u_max] from its own observation only: it cannot know whether its amount will be
applied. The paper compares the two to show what the state augmentation buys.

The steps, in the order of the code below:

1. the environment: B Lethbridge fields, inputs min-max scaled to [−2, 2], rewards scaled by a
   transform for the learners;
2. one actor and one critic per agent, and the joint policy coordinator → zones (no
   augmentation);
3. one ``ClipPPOLoss`` per group, its GAE made by ``make_value_estimator``, one Adam optimiser
   per group (every key nested under the group, BenchMARL-style);
4. per update: collect B whole episodes, compute the advantages, then PPO epochs over
   minibatches drawn without replacement from a replay buffer (no successor augmentation:
   the zones never see c).

Run ``python examples/train_dmarl.py`` for a tiny budget (about a minute here); ``scmarl train
--algo dmarl --profile paper`` trains the paper's budget.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, fields

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers import SamplerWithoutReplacement
from torchrl.envs import Compose, RewardScaling, TransformedEnv
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from scmarl.envs import IrrigationEnv, IrrigationEnvConfig, make_observation_scaling
from scmarl.modules import (
    make_coordinator_actor,
    make_critic,
    make_scmarl_policy,
    make_zone_actor,
)
from scmarl.physics.solver import SolverConfig


@dataclass
class Config:
    """The tutorial's settings (the paper's PPO values where it gives them)."""

    updates: int = 3
    """PPO updates; each collects one episode per field."""
    envs: int = 8
    """Fields B simulated in parallel (episodes per update)."""
    days: int = 30
    """Days per episode (the paper's time horizon)."""
    steps_per_day: int = 4
    """Richards-solver steps per day (the paper's simulator: 48)."""
    lr: float = 1e-5
    """Adam learning rate (paper: 1e-5)."""
    epochs: int = 20
    """Passes over each update's data (paper: 20)."""
    minibatch_size: int = 64
    """Transitions per gradient step (paper: 64)."""
    gamma: float = 0.99
    """Discount factor (paper: 0.99)."""
    lmbda: float = 0.97
    """GAE λ (paper: 0.97)."""
    clip_epsilon: float = 0.25
    """PPO clip range (paper: 0.25)."""
    entropy_coeff: float = 0.01
    """Entropy bonus (paper: 0.01)."""
    max_grad_norm: float = 1.0
    """Gradient-norm clip of every optimiser step."""
    reward_scale: float = 1e-3
    """Multiplier of the learners' rewards (daily rewards are ~1e3–1e4)."""
    seed: int = 0
    """Seed of torch and of the environment."""


def main(cfg: Config) -> None:
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)

    # 1. The environment.
    env_config = IrrigationEnvConfig(
        episode_days=cfg.days, solver=SolverConfig(steps_per_day=cfg.steps_per_day)
    )
    base = IrrigationEnv(batch_size=cfg.envs, config=env_config, seed=cfg.seed)
    groups = [base.coordinator_group, *base.zone_groups]
    coordinator, zones = groups[0], groups[1:]
    scale_rewards = RewardScaling(
        loc=0.0, scale=cfg.reward_scale, in_keys=[(g, "reward") for g in groups]
    )
    env = TransformedEnv(base, Compose(make_observation_scaling(base), scale_rewards))

    # 2. One actor and one critic per agent; the zones read their own observation only.
    actors = {coordinator: make_coordinator_actor(env)}
    critics = {coordinator: make_critic(env, coordinator)}
    for z in zones:
        actors[z] = make_zone_actor(env, z, augmented=False)
        critics[z] = make_critic(env, z, augmented=False)
    policy = make_scmarl_policy(actors[coordinator], {z: actors[z] for z in zones}, augment=False)

    # 3. Per group: a PPO loss with its own GAE, and an optimiser.
    losses, optimisers = {}, {}
    for g in groups:
        loss = ClipPPOLoss(
            actors[g],
            critics[g],
            clip_epsilon=cfg.clip_epsilon,
            entropy_coeff=cfg.entropy_coeff,
            normalize_advantage=True,
        )
        loss.set_keys(
            action=(g, "action"),
            sample_log_prob=(g, "action_log_prob"),
            reward=(g, "reward"),
            value=(g, "state_value"),
            advantage=(g, "advantage"),
            value_target=(g, "value_target"),
            done=(g, "done"),
            terminated=(g, "terminated"),
        )
        loss.make_value_estimator(ValueEstimators.GAE, gamma=cfg.gamma, lmbda=cfg.lmbda)
        losses[g] = loss
        optimisers[g] = torch.optim.Adam(loss.parameters(), lr=cfg.lr)

    # 4. Collect whole episodes, then learn from them.
    frames = cfg.envs * cfg.days  # one episode per field per update
    collector = Collector(
        env,
        policy,
        frames_per_batch=frames,
        total_frames=frames * cfg.updates,
        reset_at_each_iter=True,
        auto_register_policy_transforms=False,
    )
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(frames),
        sampler=SamplerWithoutReplacement(),
        batch_size=cfg.minibatch_size,
    )
    for i, batch in enumerate(collector):
        with torch.no_grad():
            for g in groups:
                losses[g].value_estimator(batch)
        buffer.empty()
        buffer.extend(batch.reshape(-1))
        for _ in range(cfg.epochs):
            for _ in range(frames // cfg.minibatch_size):
                minibatch = buffer.sample()
                for g in groups:
                    out = losses[g](minibatch)
                    loss = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                    optimisers[g].zero_grad()
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(losses[g].parameters(), cfg.max_grad_norm)
                    optimisers[g].step()
        # Episode rewards in the paper's units (the transform scaled them for the learners).
        rewards = {
            g: float(batch["next", g, "reward"].sum(1).mean()) / cfg.reward_scale for g in groups
        }
        print(
            f"update {i + 1}: mean episode reward "
            + ", ".join(f"{g}={r:.4g}" for g, r in rewards.items())
        )
    collector.shutdown()


def parse_args() -> Config:
    """``--field value`` for every :class:`Config` field."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    for f in fields(Config):
        flag = "--" + f.name.replace("_", "-")
        parser.add_argument(flag, type=type(f.default), default=f.default)
    return Config(**vars(parser.parse_args()))


if __name__ == "__main__":
    main(parse_args())
