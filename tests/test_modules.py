"""Tests of the actor / critic factories (scmarl.modules)."""

from __future__ import annotations

import functools

import helpers
import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from scmarl.algorithms import get_algorithm
from scmarl.modules import (
    HybridDistribution,
    make_coordinator_actor,
    make_critic,
    make_zone_actor,
    zone_u_max,
)

#: The shared env of ``m`` zones, here 4 fields of 2-day episodes unless told otherwise.
make_env = functools.partial(helpers.make_env, b=4, days=2)


def test_coordinator_actor_categorical_and_mode():
    env = make_env()
    torch.manual_seed(0)
    actor = make_coordinator_actor(env)
    td = actor(env.reset())
    c, lp = td["coordinator", "action"], td["coordinator", "action_log_prob"]
    assert c.shape == (4, 1) and c.dtype == torch.int64 and set(c.unique().tolist()) <= {0, 1}
    logits = td["coordinator", "logits"]
    torch.testing.assert_close(lp, torch.log_softmax(logits, -1).gather(-1, c[..., None])[..., 0])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        det = actor(env.reset())
    assert torch.equal(det["coordinator", "action"], det["coordinator", "logits"].argmax(-1))


@pytest.mark.parametrize("augmented", [True, False])
def test_zone_actor_bound_and_log_prob_of_stored_action(augmented):
    env = make_env(b=256)
    torch.manual_seed(1)
    actor = make_zone_actor(env, "zone_2", augmented=augmented, init_scale=2.0)
    td = env.reset()
    if augmented:
        obs = td["zone_2", "observation"]
        td["zone_2", "observation_aug"] = torch.cat([obs, torch.ones_like(obs[..., :1])], -1)
    out = actor(td)
    a = out["zone_2", "action"].double()
    u = zone_u_max(env, "zone_2")
    assert a.shape == (256, 1, 1) and bool(((a >= 0) & (a <= u)).all())
    # log-density of the stored action: Gaussian of z = atanh(2a/u - 1) minus log|da/dz|.
    loc, scale = out["zone_2", "loc"].double(), out["zone_2", "scale"].double()
    y = (2 * a / u - 1).clamp(-1 + 1e-12, 1 - 1e-12)
    z = torch.atanh(y)
    expected = torch.distributions.Normal(loc, scale).log_prob(z) - torch.log(u / 2 * (1 - y**2))
    torch.testing.assert_close(
        out["zone_2", "action_log_prob"].double(), expected[..., 0], rtol=1e-3, atol=2e-2
    )
    # The density of the stored actions integrates to 1 over [0, u_max].
    dist = actor.get_dist(td)
    grid = torch.linspace(1e-7, u - 1e-7, 20001).reshape(-1, 1, 1, 1).float()
    dens = dist.log_prob(grid.expand(-1, 256, 1, 1)).exp().double()  # [G, 256, 1]
    mass = torch.trapezoid(dens, grid.double().reshape(-1), dim=0)
    torch.testing.assert_close(mass, torch.ones_like(mass), atol=2e-2, rtol=0)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        det = actor(td.clone())
    mode = u * (torch.tanh(det["zone_2", "loc"].double()) + 1) / 2
    torch.testing.assert_close(det["zone_2", "action"].double(), mode, rtol=1e-5, atol=1e-7)


def test_critic_shapes():
    env = make_env()
    assert make_critic(env, "zone_1")(env.reset())["zone_1", "state_value"].shape == (4, 1, 1)


@pytest.mark.parametrize("m", [1, 5])
@pytest.mark.parametrize("algo", ["scmarl", "dmarl", "centralized"])
def test_agents_any_field_size_drive_env(m, algo):
    env = make_env(m=m, b=2)
    agents = get_algorithm(algo).make_agents(env)
    td = env.rollout(2, agents.policy)
    assert td["next", "diagnostics", "irrigation_mm"].shape == (2, 2, m)
    if algo == "scmarl":
        assert td["zone_1", "observation_aug"].shape[-1] == 25
    if algo == "centralized":
        joint = td["coordinator", "joint_action"]
        assert joint.shape == (2, 2, 1, 1 + m)
        torch.testing.assert_close(td[f"zone_{m}", "action"][..., 0], joint[..., -1])


def test_hybrid_distribution_log_prob_is_sum():
    logits, loc, scale = torch.randn(7, 2), torch.randn(7, 3), torch.rand(7, 3) + 0.5
    high = torch.tensor([0.03, 0.02, 0.01])
    dist = HybridDistribution(logits, loc, scale, high)
    x = dist.sample()
    assert x.shape == (7, 4) and bool(((x[:, 1:] >= 0) & (x[:, 1:] <= high)).all())
    expected = dist.decision.log_prob(x[:, 0].long()) + dist.amounts.log_prob(x[:, 1:])
    torch.testing.assert_close(dist.log_prob(x), expected)
    assert torch.equal(dist.deterministic_sample[:, 0].long(), logits.argmax(-1))


def test_bad_algo():
    with pytest.raises(ValueError, match="unknown algorithm"):
        get_algorithm("qmix").make_agents(make_env())
