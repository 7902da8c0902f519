"""Tests of the per-group PPO composition (scmarl.losses)."""

from __future__ import annotations

import pytest
import torch
from torchrl.collectors import Collector

from scmarl.algorithms import get_algorithm
from scmarl.losses import evaluate_losses, make_group_losses, make_optimisers, ppo_update
from scmarl.training import TrainConfig, make_env


def collect(algo: str, b: int = 4, days: int = 5):
    cfg = TrainConfig(algo=algo, num_envs=b, episode_days=days, steps_per_day=4, seed=0)
    torch.manual_seed(0)
    env = make_env(cfg)
    agents = get_algorithm(algo).make_agents(env)
    collector = Collector(
        env,
        agents.policy,
        frames_per_batch=b * days,
        total_frames=b * days,
        auto_register_policy_transforms=False,
    )
    batch = next(iter(collector))
    collector.shutdown()
    return env, agents, batch


@pytest.mark.parametrize("algo", ["scmarl", "dmarl", "centralized"])
def test_ppo_update_changes_every_group_and_lowers_loss(algo):
    env, agents, batch = collect(algo)
    losses = make_group_losses(agents)
    get_algorithm(agents.algo).prepare_batch(batch, agents, losses, reward_scale=1e-3)
    # Every group has its own advantage (nested keys, nothing overwritten at the root).
    assert "advantage" not in batch.keys()
    for gl in losses.values():
        assert torch.isfinite(batch[gl.data_group, "advantage"]).all()
    before = {g: [p.detach().clone() for p in gl.loss.parameters()] for g, gl in losses.items()}
    before_actor = {
        g: [p.detach().clone() for p in a.parameters()] for g, a in agents.actors.items()
    }
    l0 = evaluate_losses(batch, losses)
    opts = make_optimisers(losses, lr=1e-3)
    stats = ppo_update(
        batch, losses, opts, epochs=4, minibatch_size=8, generator=torch.Generator().manual_seed(0)
    )
    l1 = evaluate_losses(batch, losses)
    for g, gl in losses.items():
        after = list(gl.loss.parameters())
        assert all(not torch.equal(a, b) for a, b in zip(after, before[g], strict=True)), g
        assert l1[g] < l0[g], (g, l0[g], l1[g])
        assert {"loss_objective", "loss_critic", "entropy", "kl", "clip_fraction"} <= set(stats[g])
        # The actor inside the joint (collector) policy is the one that was updated.
        actor = [p.detach() for p in agents.actors[g].parameters()]
        assert not torch.equal(actor[0], before_actor[g][0]), g


def test_group_keys_nested():
    env, agents, _ = collect("scmarl", b=2, days=2)
    losses = make_group_losses(agents)
    for g, gl in losses.items():
        keys = gl.loss.tensor_keys
        assert keys.advantage == (g, "advantage") and keys.value == (g, "state_value")
        assert keys.sample_log_prob == (g, "action_log_prob")
