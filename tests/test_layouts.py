"""The env, the agents, the losses and training on both zone layouts (``"groups"``, ``"stacked"``).

Each test runs once per layout and reads the layout through the env's
:class:`~scmarl.envs.layout.ZoneLayout`, so the same assertions hold for one group per zone and
for one stacked group of M agents.
"""

from __future__ import annotations

import json

import pytest
import torch
from helpers import LAYOUTS, make_env
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from tiny import TINY_TRAIN
from torch import nn
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type
from torchrl.modules import ProbabilisticActor

from scmarl.algorithms import get_algorithm
from scmarl.envs import AUGMENTED_KEY, DecisionAugmentation, make_observation_scaling
from scmarl.envs.layout import ZoneLayout
from scmarl.field import Field
from scmarl.losses import make_group_losses, make_optimisers, ppo_update_subsampled
from scmarl.training import TrainConfig, load_trained_agents, train
from scmarl.training import make_env as make_training_env

CG = "coordinator"


def coordinator_actor(env) -> ProbabilisticActor:
    n = env.full_observation_spec[CG, "observation"].shape[-1]
    torch.manual_seed(0)
    net = TensorDictModule(nn.Linear(n, 2), in_keys=[(CG, "observation")], out_keys=[(CG, "l")])
    return ProbabilisticActor(
        net,
        in_keys={"logits": (CG, "l")},
        out_keys=[(CG, "action")],
        distribution_class=torch.distributions.Categorical,
    )


def actions(env, c, amounts) -> TensorDict:
    """Decision ``c`` ``[B]`` and per-zone ``amounts`` ``[B, M]`` [m/day] in env's layout."""
    b = env.batch_size[0]
    td = TensorDict({CG: TensorDict({"action": torch.as_tensor(c).reshape(b, 1)}, [b, 1])}, [b])
    return env.set_zone_actions(td, amounts)


# --------------------------------------------------------------------------- the env
@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("m", [1, 3, 8])
@pytest.mark.parametrize("b", [1, 16])
@pytest.mark.parametrize("transformed", [False, True])
def test_check_env_specs(layout, m, b, transformed):
    env = make_env(m=m, b=b, days=2, layout=layout, u_max_step=0.5)
    lay = env.layout
    assert isinstance(lay, ZoneLayout) and lay.kind == layout and lay.n_zones == m
    assert len(lay.zone_groups) == (1 if layout == "stacked" else m)
    if transformed:
        aug = DecisionAugmentation.from_env(env, coordinator_policy=coordinator_actor(env))
        env = TransformedEnv(env, Compose(make_observation_scaling(env), aug))
    check_env_specs(env, seed=0)
    td = env.reset()
    assert td[CG, "observation"].shape == (b, 1, 21 * m + 3)
    expected = torch.tensor([31.84 - 0.5 * i for i in range(m)], dtype=torch.float64) / 1000
    highs = []
    for g in lay.zone_groups:
        k = lay.group_size(g)
        assert td[g, "observation"].shape == (b, k, 24) and td[g].batch_size == (b, k)
        spec = env.full_action_spec[g, "action"]
        assert spec.shape == (b, k, 1)
        highs.append(spec.space.high.reshape(b, k)[0].double())
        assert env.full_reward_spec[g, "reward"].shape == (b, k, 1)
        for key in ("done", "terminated", "truncated"):
            assert env.full_done_spec[g, key].shape == (b, k, 1)
        if transformed:
            assert td[g, AUGMENTED_KEY].shape == (b, k, 25)
            assert bool((td[g, "observation"].abs() <= 2).all())
    # every zone's bound, in zone order, whichever group holds it
    torch.testing.assert_close(torch.cat(highs), expected, rtol=1e-6, atol=0)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_per_zone_values_round_trip_and_rewards_are_split_by_zone(layout):
    env = make_env(m=3, b=2, layout=layout, u_max_step=2.0)
    td = env.reset()
    amounts = torch.tensor([[0.001, 0.002, 0.003], [0.004, 0.005, 0.006]])
    td = actions(env, torch.tensor([1, 1]), amounts).update(td)
    assert torch.equal(env.zone_values(td, "action").squeeze(-1), amounts)
    out = env.step(td)["next"]
    applied = out["diagnostics", "irrigation_mm"]
    torch.testing.assert_close(applied, amounts.double() * 1000, rtol=1e-6, atol=1e-9)
    rewards = env.zone_values(out, "reward").squeeze(-1)  # [B, M], zone i's reward in column i
    assert rewards.shape == (2, 3) and bool(torch.isfinite(rewards).all())


@pytest.mark.parametrize("layout", LAYOUTS)
def test_bad_actions_raise_in_one_place(layout):
    env = make_env(m=3, b=2, layout=layout, u_max_step=2.0)
    td = env.reset()
    hi = env.u_max_m.float()
    env.step(td.clone().update(actions(env, torch.tensor([1, 1]), hi.expand(2, 3).clone())))
    too_much = hi.expand(2, 3).clone()
    too_much[1, 2] = hi[0]  # zone 3's u_max is below zone 1's
    with pytest.raises(ValueError, match="zones \\[2\\]"):
        env.step(td.clone().update(actions(env, torch.tensor([1, 1]), too_much)))
    below = hi.expand(2, 3).clone()
    below[0, 1] = -0.01
    with pytest.raises(ValueError, match="u_max"):
        env.step(td.clone().update(actions(env, torch.tensor([1, 1]), below)))
    bad = hi.expand(2, 3).clone()
    bad[0, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        env.step(td.clone().update(actions(env, torch.tensor([1, 1]), bad)))
    with pytest.raises(ValueError, match="0 or 1"):
        env.step(td.clone().update(actions(env, torch.tensor([2, 1]), hi.expand(2, 3).clone())))
    wrong = td.clone().update(actions(env, torch.tensor([1, 1]), hi.expand(2, 3).clone()))
    g = env.zone_groups[-1]
    wrong[g] = TensorDict({"action": torch.zeros(2, env.group_size(g), 2)}, wrong[g].batch_size)
    with pytest.raises(ValueError, match="must be"):
        env.step(wrong)
    missing = td.clone().update(actions(env, torch.tensor([1, 1]), hi.expand(2, 3).clone()))
    del missing[g, "action"]
    with pytest.raises(KeyError, match="missing the zone action"):
        env.step(missing)
    clip = make_env(m=3, b=2, layout=layout, u_max_step=2.0, clip_actions=True)
    out = clip.step(clip.reset().update(actions(clip, torch.tensor([1, 0]), too_much)))
    u = out["next", "diagnostics", "irrigation_mm"]
    torch.testing.assert_close(u[1], torch.zeros(3, dtype=torch.float64))
    torch.testing.assert_close(u[0], 1000 * clip.u_max_m, rtol=1e-6, atol=1e-6)


def test_both_layouts_give_the_same_field():
    """Same seed, same actions: the same physics, diagnostics and per-zone rewards."""
    envs = {lay: make_env(m=4, b=2, layout=lay, u_max_step=1.0) for lay in LAYOUTS}
    amounts = torch.full((2, 4), 0.01)
    outs = {}
    for lay, env in envs.items():
        td = env.reset()
        outs[lay] = env.step(td.update(actions(env, torch.tensor([1, 0]), amounts)))["next"]
    a, b = outs["groups"], outs["stacked"]
    assert torch.equal(a["diagnostics", "theta_rz"], b["diagnostics", "theta_rz"])
    assert torch.equal(
        envs["groups"].zone_values(a, "reward"), envs["stacked"].zone_values(b, "reward")
    )
    assert torch.equal(a[CG, "reward"], b[CG, "reward"])


# --------------------------------------------------------------------------- agents and PPO
@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("algo", ["scmarl", "dmarl"])
def test_agents_read_the_layout_and_drive_the_env(layout, algo):
    env = make_env(m=6, b=2, layout=layout, u_max_step=1.0)
    agents = get_algorithm(algo).make_agents(env)
    assert agents.layout is env.layout and agents.groups == (CG, *env.zone_groups)
    assert [agents.group_sizes[g] for g in env.zone_groups] == [
        env.group_size(g) for g in env.zone_groups
    ]
    with torch.no_grad():  # as a collector gathers its data
        td = env.rollout(2, agents.policy)
    assert td["next", "diagnostics", "irrigation_mm"].shape == (2, 2, 6)
    assert env.zone_values(td, "action").shape == (2, 2, 6, 1)
    for g in env.zone_groups:
        assert (AUGMENTED_KEY in td[g].keys()) == (algo == "scmarl")
    losses = make_group_losses(agents, normalize_advantage=True)
    for g, gl in losses.items():
        assert gl.n_agents == env.group_size(g)
    get_algorithm(algo).prepare_batch(td, agents, losses, reward_scale=1e-3)
    stats = ppo_update_subsampled(td, losses, make_optimisers(losses), optimization_steps=1)
    assert set(stats) == set(agents.groups)
    assert all(torch.isfinite(torch.tensor(s["loss_objective"])) for s in stats.values())


# --------------------------------------------------------------------------- training
@pytest.mark.parametrize(("layout", "m"), [("groups", 4), ("stacked", 24)])
@pytest.mark.parametrize("algo", ["scmarl", "dmarl"])
def test_train_checkpoint_reload(tmp_path, layout, m, algo):
    settings = dict(logger="csv", steps_per_day=2, checkpoint_every=1, out_dir=str(tmp_path))
    cfg = TrainConfig(
        algo=algo, zone_layout=layout, field_zones=m, field_seed=3, **(TINY_TRAIN | settings)
    )
    result = train(cfg)
    d = result.run_dir
    row = result.history[-1]
    env = make_training_env(cfg, batch_size=2)
    lay = env.base_env.layout
    for g in lay.zone_groups:
        for k in ("episode_reward", "band_violation_frac", "irrigation_mm", "loss_critic", "kl"):
            assert torch.isfinite(torch.tensor(row[f"train/{g}/{k}"])), (g, k)
    assert "train/coordinator/episode_reward" in row and "train/field/irrigation_mm" in row
    zone_keys = {k.split("/")[1] for k in row if k.startswith("train/z")}
    assert zone_keys == set(lay.zone_groups)
    logged = d / "logs" / "scalars" / "train" / lay.zone_groups[0] / "episode_reward.csv"
    assert logged.exists()
    saved = json.loads((d / "config.json").read_text())
    assert (saved["zone_layout"], saved["field_zones"], saved["field_seed"]) == (layout, m, 3)

    trained = load_trained_agents(d)
    assert trained.agents.layout == lay
    ckpt = torch.load(d / "checkpoints" / "last.pt", weights_only=False)
    for k, v in trained.agents.state_dict().items():
        assert torch.equal(v, ckpt["agents"][k]), k
    assert env.base_env.field == Field.synthetic(m, 3)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a = env.rollout(2, trained.policy)
    assert env.base_env.zone_values(a, "action").shape == (2, 2, m, 1)
    assert a["next", "diagnostics", "irrigation_mm"].shape == (2, 2, m)
    again = trained.policy(a[:, 0].clone())  # deterministic: the same actions again
    assert torch.equal(
        env.base_env.zone_values(again, "action"), env.base_env.zone_values(a[:, 0], "action")
    )
