"""Tests of the stacked zone layout: env, augmentation, actors / critics and PPO (many zones)."""

from __future__ import annotations

import functools

import helpers
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type, step_mdp
from torchrl.objectives.value import GAE

from scmarl.algorithms import get_algorithm
from scmarl.envs import (
    AUGMENTED_KEY,
    DecisionAugmentation,
    IrrigationEnv,
    IrrigationEnvConfig,
    augment_next_state,
    observation_bounds,
)
from scmarl.losses import make_group_losses, make_optimisers, ppo_update_subsampled
from scmarl.losses.ppo import clip_grad_norm_per_agent
from scmarl.modules import (
    make_centralized_actor,
    make_critic,
    make_scmarl_policy,
    make_zone_actor,
)
from scmarl.physics.solver import SolverConfig

CG, ZG = "coordinator", "zones"
# Two solver steps per day keep the tests fast; the physics is tested elsewhere.
FAST_SOLVER = SolverConfig(steps_per_day=2)
make_env = functools.partial(helpers.make_env, layout="stacked", solver=FAST_SOLVER)
make_field = helpers.make_field


def coordinator_actor(env, key="observation"):
    from torchrl.modules import ProbabilisticActor

    n = env.full_observation_spec[CG, key].shape[-1]
    torch.manual_seed(0)
    lin = nn.Linear(n, 2)
    with torch.no_grad():  # logits of order 1 so both decisions occur
        lin.weight.mul_(0.1)
    net = TensorDictModule(lin, in_keys=[(CG, key)], out_keys=[(CG, "logits")])
    return ProbabilisticActor(
        net,
        in_keys={"logits": (CG, "logits")},
        out_keys=[(CG, "action")],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
    )


class StackedAmount(nn.Module):
    """A deterministic per-zone amount in (0, u_max_i) for ``[*B, M, F]`` inputs."""

    def __init__(self, n: int, u_max: torch.Tensor):
        super().__init__()
        self.lin = nn.Linear(n, 1)
        self.register_buffer("u_max", u_max)  # [M, 1]

    def forward(self, x):
        return self.u_max * torch.sigmoid(self.lin(x))


def stacked_zone_actor(env, key=AUGMENTED_KEY) -> TensorDictModule:
    torch.manual_seed(1)
    n = env.full_observation_spec[ZG, "observation"].shape[-1] + (key == AUGMENTED_KEY)
    u_max = env.full_action_spec[ZG, "action"].space.high[0].clone()
    return TensorDictModule(StackedAmount(n, u_max), in_keys=[(ZG, key)], out_keys=[(ZG, "action")])


def actions(env: IrrigationEnv, c: torch.Tensor, a: torch.Tensor) -> TensorDict:
    """Decision c [B] and amounts a [B, M] (m/day) in the env's layout."""
    b = env.batch_size[0]
    td = TensorDict({CG: TensorDict({"action": c.reshape(b, 1)}, [b, 1])}, batch_size=[b])
    return env.set_zone_actions(td, a)


# --------------------------------------------------------------------------- specs


def test_stacked_names_configurable_and_group_map():
    config = IrrigationEnvConfig(
        episode_days=2,
        solver=FAST_SOLVER,
        zone_layout="stacked",
        coordinator_group="boss",
        stacked_group="sectors",
    )
    env = IrrigationEnv(make_field(4), batch_size=1, config=config, seed=0)
    check_env_specs(env, seed=0)
    assert env.stacked and env.zone_groups == ("sectors",)
    assert env.group_map == {"boss": ["boss"], "sectors": ["zone_1", "zone_2", "zone_3", "zone_4"]}
    td = env.rollout(2)
    assert td["next", "sectors", "reward"].shape == (1, 2, 4, 1)
    assert td["next", "boss", "reward"].shape == (1, 2, 1, 1)


def test_layout_config_validation():
    with pytest.raises(ValueError, match="zone_layout"):
        IrrigationEnvConfig(zone_layout="vmapped")
    with pytest.raises(ValueError, match="stacked_group"):
        IrrigationEnvConfig(zone_layout="stacked", zone_groups=("a", "b", "c"))
    with pytest.raises(ValueError, match="distinct"):
        IrrigationEnvConfig(zone_layout="stacked", stacked_group="coordinator")


# --------------------------------------------------------------------------- same physics
def test_layouts_identical_for_same_seed_and_actions():
    """Same seed and actions: identical rewards, heads, observations and diagnostics."""
    kw = dict(m=5, b=4, days=4, seed=11, u_max_step=1.0, initial_head_relative_std=0.05)
    envs = {layout: make_env(layout=layout, **kw) for layout in ("groups", "stacked")}
    for env in envs.values():
        check_env_specs(env, seed=0)
        env.set_seed(11)
    tds = {layout: env.reset() for layout, env in envs.items()}
    gen = torch.Generator().manual_seed(0)
    hi = envs["stacked"]._u_max_m.float()
    for _day in range(4):
        c = torch.randint(0, 2, (4,), generator=gen)
        a = torch.rand(4, 5, generator=gen) * hi
        out = {}
        for layout, env in envs.items():
            out[layout] = env.step(tds[layout].update(actions(env, c, a)))
        g, s = out["groups"], out["stacked"]
        eg, es = envs["groups"], envs["stacked"]
        assert torch.equal(eg._heads, es._heads)
        for td in (g, g["next"]):
            other = s if td is g else s["next"]
            assert torch.equal(td[CG, "observation"], other[CG, "observation"])
            assert torch.equal(eg.zone_values(td, "observation"), other[ZG, "observation"])
        nxt_g, nxt_s = g["next"], s["next"]
        assert torch.equal(eg.zone_values(nxt_g, "reward"), nxt_s[ZG, "reward"])
        assert torch.equal(nxt_g[CG, "reward"], nxt_s[CG, "reward"])
        for key in ("done", "terminated", "truncated"):
            assert torch.equal(nxt_g[key], nxt_s[key])
            assert torch.equal(eg.zone_values(nxt_g, key), nxt_s[ZG, key])
        diag_g, diag_s = nxt_g["diagnostics"], nxt_s["diagnostics"]
        assert set(diag_g.keys()) == set(diag_s.keys())
        for key in diag_g.keys():
            assert torch.equal(diag_g[key], diag_s[key]), key
        tds = {layout: step_mdp(td) for layout, td in out.items()}
    assert bool(tds["stacked"]["done"].all())  # the episode ran to its end


# --------------------------------------------------------------------------- augmentation
def test_augmentation_invariant_stacked():
    env = make_env(m=4, b=4, days=3, seed=2, u_max_step=1.0)
    check_env_specs(env, seed=0)
    coord = coordinator_actor(env)
    policy = make_scmarl_policy(coord, {ZG: stacked_zone_actor(env)})
    aug = policy.augmentation
    collector = Collector(
        env, policy, frames_per_batch=4 * 4, total_frames=16, auto_register_policy_transforms=False
    )
    batch = next(iter(collector))
    collector.shutdown()
    c = batch[CG, "action"][..., 0]  # [B, T]
    assert 0 < int(c.sum()) < c.numel()  # both decisions occur
    stored = batch[ZG, AUGMENTED_KEY]  # [B, T, M, 25]
    assert stored.shape == (4, 4, 4, 25)
    # Every zone's stored observation holds the c applied that day.
    assert torch.equal(aug.decision_from_augmented(stored), c.unsqueeze(-1).expand(-1, -1, 4))
    torch.testing.assert_close(stored[..., :-1], batch[ZG, "observation"])
    u = batch["next", "diagnostics", "irrigation_mm"]  # [B, T, M]
    assert bool((u[c == 0] == 0).all())
    assert bool((u[c == 1] > 0).all())
    # Successor state: c⁺ = coordinator policy on the next coordinator observation.
    augment_next_state(batch, coord, aug, exploration_type=ExplorationType.DETERMINISTIC)
    logits = coord.module[0](batch["next"].select(CG).copy())[CG, "logits"]
    c_plus = logits.argmax(-1)[..., 0]
    nxt = batch["next", ZG, AUGMENTED_KEY]
    assert torch.equal(aug.decision_from_augmented(nxt), c_plus.unsqueeze(-1).expand(-1, -1, 4))
    torch.testing.assert_close(nxt[..., :-1], batch["next", ZG, "observation"])
    # A per-zone critic on the augmented state runs through plain GAE.
    critic = TensorDictModule(nn.Linear(25, 1), in_keys=[(ZG, AUGMENTED_KEY)], out_keys=[(ZG, "v")])
    gae = GAE(gamma=0.99, lmbda=0.97, value_network=critic)
    gae.set_keys(
        reward=(ZG, "reward"),
        done=(ZG, "done"),
        terminated=(ZG, "terminated"),
        value=(ZG, "v"),
        advantage=(ZG, "advantage"),
        value_target=(ZG, "value_target"),
    )
    with torch.no_grad():
        gae(batch)
    assert batch[ZG, "advantage"].shape == (4, 4, 4, 1)
    assert bool(torch.isfinite(batch[ZG, "advantage"]).all())


def test_env_side_augmentation_stacked():
    base = make_env(m=3, b=3, days=3, seed=4)
    coord = coordinator_actor(base)
    aug_env = DecisionAugmentation.from_env(
        base, coordinator_policy=coord, exploration_type=ExplorationType.DETERMINISTIC
    )
    env = TransformedEnv(base, aug_env)
    check_env_specs(env, seed=0)
    policy = make_scmarl_policy(coord, {ZG: stacked_zone_actor(base)})
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(4, policy, break_when_any_done=False)
    c = td[CG, "action"][..., 0].unsqueeze(-1).expand(-1, -1, 3)
    assert torch.equal(aug_env.decision_from_augmented(td[ZG, AUGMENTED_KEY]), c)
    logits_next = coord.module[0](td["next"].select(CG).copy())[CG, "logits"]
    c_next = logits_next.argmax(-1)[..., 0].unsqueeze(-1).expand(-1, -1, 3)
    assert torch.equal(aug_env.decision_from_augmented(td["next", ZG, AUGMENTED_KEY]), c_next)


def test_observation_bounds_stacked_match_groups():
    kw = dict(m=4, b=1)
    g, s = make_env(layout="groups", **kw), make_env(layout="stacked", **kw)
    bg, bs = observation_bounds(g), observation_bounds(s)
    lo, hi = bs[ZG]
    for i, z in enumerate(g.zone_groups):
        assert torch.equal(lo[i], bg[z][0]) and torch.equal(hi[i], bg[z][1])
    assert torch.equal(bs[CG][0], bg[CG][0])


# --------------------------------------------------------------------------- actors / critics
@pytest.mark.parametrize("share", [False, True])
def test_stacked_zone_actor_bounds_and_log_prob(share):
    env = make_env(m=4, b=256, u_max_step=6.0)
    torch.manual_seed(1)
    actor = make_zone_actor(env, ZG, augmented=False, init_scale=2.0, share_params=share)
    out = actor(env.reset())
    a = out[ZG, "action"].double()  # [B, M, 1]
    u = env._u_max_m.reshape(1, 4, 1)
    assert a.shape == (256, 4, 1) and bool(((a >= 0) & (a <= u + 1e-7)).all())
    # Each zone explores its own range (not the largest zone's).
    assert bool((a.amax(0) > 0.5 * u[0]).all())
    loc, scale = out[ZG, "loc"].double(), out[ZG, "scale"].double()
    y = (2 * a / u - 1).clamp(-1 + 1e-12, 1 - 1e-12)
    expected = torch.distributions.Normal(loc, scale).log_prob(torch.atanh(y)) - torch.log(
        u / 2 * (1 - y**2)
    )
    torch.testing.assert_close(
        out[ZG, "action_log_prob"].double(), expected[..., 0], rtol=1e-3, atol=2e-2
    )
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        det = actor(env.reset())
    mode = u * (torch.tanh(det[ZG, "loc"].double()) + 1) / 2
    torch.testing.assert_close(det[ZG, "action"].double(), mode, rtol=1e-5, atol=1e-7)
    groups = make_env(m=4, b=1, layout="groups")
    single = sum(p.numel() for p in make_zone_actor(groups, "zone_1", augmented=False).parameters())
    assert sum(p.numel() for p in actor.parameters()) == single * (1 if share else 4)


@pytest.mark.parametrize("share", [False, True])
def test_stacked_critic_and_parameter_counts(share):
    env = make_env(m=5, b=3)
    critic = make_critic(env, ZG, augmented=False, share_params=share)
    assert critic(env.reset())[ZG, "state_value"].shape == (3, 5, 1)
    groups = make_env(m=5, b=3, layout="groups")
    one = sum(p.numel() for p in make_critic(groups, "zone_1").parameters())
    assert sum(p.numel() for p in critic.parameters()) == one * (1 if share else 5)


def test_centralized_needs_groups_layout():
    env = make_env(m=3, b=1)
    with pytest.raises(ValueError, match="zone_layout='groups'"):
        get_algorithm("centralized").make_agents(env)
    with pytest.raises(ValueError, match="zone_layout='groups'"):
        make_centralized_actor(env)


# --------------------------------------------------------------------------- losses
def test_per_agent_clip_matches_clip_grad_norm():
    torch.manual_seed(0)
    w = nn.Parameter(torch.zeros(3, 4, 5))
    b = nn.Parameter(torch.zeros(3, 4))
    w.grad, b.grad = torch.randn(3, 4, 5), torch.randn(3, 4)
    ref = []
    for i in range(3):
        wi, bi = nn.Parameter(torch.zeros(4, 5)), nn.Parameter(torch.zeros(4))
        wi.grad, bi.grad = w.grad[i].clone(), b.grad[i].clone()
        ref.append((torch.nn.utils.clip_grad_norm_([wi, bi], 1.5), wi.grad, bi.grad))
    norms = clip_grad_norm_per_agent([w, b], 1.5, 3)
    for i, (n, gw, gb) in enumerate(ref):
        torch.testing.assert_close(norms[i], n)
        torch.testing.assert_close(w.grad[i], gw)
        torch.testing.assert_close(b.grad[i], gb)


def _to_stacked(batch: TensorDict, zone_groups, group: str = ZG) -> TensorDict:
    """A groups-layout batch [B, T] re-laid out with one stacked zone group."""
    out = batch.exclude(*zone_groups, *[("next", z) for z in zone_groups])
    dim = batch.batch_dims
    for prefix, src in (((), batch), (("next",), batch["next"])):
        keys = src[zone_groups[0]].keys(True, True)
        stacked = {k: torch.cat([src[z].get(k) for z in zone_groups], dim) for k in keys}
        shape = (*batch.batch_size, len(zone_groups))
        out.set((*prefix, group), TensorDict(stacked, batch_size=shape))
    return out


def _copy_zone_weights(groups_agents, stacked_agents, zone_groups) -> None:
    """Stacked per-zone networks ← the per-zone groups' networks (and the coordinator's)."""
    cg = groups_agents.coordinator_group
    stacked_agents.actors[cg].load_state_dict(groups_agents.actors[cg].state_dict())
    stacked_agents.critics[cg].load_state_dict(groups_agents.critics[cg].state_dict())
    pairs = [
        (
            stacked_agents.actors[ZG].module[0].module[0],
            lambda z: groups_agents.actors[z].module[0].module[0],
        ),
        (stacked_agents.critics[ZG].module, lambda z: groups_agents.critics[z].module),
    ]
    with torch.no_grad():
        for multi, single in pairs:
            for i, z in enumerate(zone_groups):
                for name, p in single(z).named_parameters():
                    multi.params.get(tuple(name.split("."))).data[i].copy_(p)


def test_stacked_ppo_update_equals_per_zone_groups():
    """With per-zone weights, one stacked update is the same computation as M group updates."""
    m, b, days = 3, 4, 3
    envs = {
        layout: make_env(m=m, b=b, days=days, seed=5, layout=layout)
        for layout in ("groups", "stacked")
    }
    torch.manual_seed(0)
    ag = get_algorithm("scmarl").make_agents(envs["groups"])
    sa = get_algorithm("scmarl").make_agents(envs["stacked"])
    zones = envs["groups"].zone_groups
    _copy_zone_weights(ag, sa, zones)
    collector = Collector(
        envs["groups"],
        ag.policy,
        frames_per_batch=b * days,
        total_frames=b * days,
        auto_register_policy_transforms=False,
    )
    batch_g = next(iter(collector))
    collector.shutdown()
    batch_s = _to_stacked(batch_g, zones)
    kw = dict(entropy_coeff=0.0, normalize_advantage=True)  # entropy is a sampled estimate
    lg, ls = make_group_losses(ag, **kw), make_group_losses(sa, **kw)
    for batch, agents, losses in ((batch_g, ag, lg), (batch_s, sa, ls)):
        get_algorithm(agents.algo).prepare_batch(
            batch, agents, losses, reward_scale=1e-3, next_decision="mode"
        )
    adv_g = torch.cat([batch_g[z, "advantage"] for z in zones], 2)
    torch.testing.assert_close(batch_s[ZG, "advantage"], adv_g, rtol=1e-5, atol=1e-6)
    stats = {}
    for name, batch, losses in (("g", batch_g, lg), ("s", batch_s, ls)):
        opts = make_optimisers(losses, lr=1e-3)
        stats[name] = ppo_update_subsampled(
            batch,
            losses,
            opts,
            optimization_steps=3,
            subsampling_fraction=0.5,
            max_grad_norm=0.05,  # small: clipping is active
            generator=torch.Generator().manual_seed(0),
        )
    multi = sa.actors[ZG].module[0].module[0]
    for i, z in enumerate(zones):
        for name, p in ag.actors[z].module[0].module[0].named_parameters():
            q = multi.params.get(tuple(name.split(".")))[i]
            torch.testing.assert_close(q, p, rtol=1e-4, atol=1e-6)
        for name, p in ag.critics[z].module.named_parameters():
            q = sa.critics[ZG].module.params.get(tuple(name.split(".")))[i]
            torch.testing.assert_close(q, p, rtol=1e-4, atol=1e-6)
    for p, q in zip(ag.actors[CG].parameters(), sa.actors[CG].parameters(), strict=True):
        torch.testing.assert_close(q, p, rtol=1e-4, atol=1e-6)
    # Statistics of the stacked group are the means over the zones of the groups' statistics.
    for key in ("loss_critic", "grad_norm", "kl"):
        mean = sum(stats["g"][z][key] for z in zones) / m
        assert stats["s"][ZG][key] == pytest.approx(mean, rel=1e-3, abs=1e-6), key


def test_gym_view_and_env_benchmark_accept_stacked_layout():
    import numpy as np

    from scmarl.bench.env import run_env_benchmark
    from scmarl.envs import IrrigationGymEnv

    config = IrrigationEnvConfig(episode_days=2, solver=FAST_SOLVER, zone_layout="stacked")
    gym_env = IrrigationGymEnv(field=make_field(4), config=config)
    obs, _ = gym_env.reset(seed=0)
    amounts = np.full(4, 0.01, dtype=np.float32)
    obs, reward, terminated, truncated, info = gym_env.step({"irrigate": 1, "amounts": amounts})
    assert obs.shape == (21 * 4 + 3,) and len(info["group_rewards"][ZG]) == 4
    torch.testing.assert_close(
        torch.as_tensor(info["diagnostics"]["irrigation_mm"]),
        torch.full((4,), 10.0, dtype=torch.float64),
    )
    rows = run_env_benchmark(batch_sizes=(2,), steps=1, warmup=0, config=config)
    assert rows[0]["env_steps_per_s"] > 0
