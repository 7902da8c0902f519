"""TorchRL transforms users reach for, on the irrigation env's nested keys.

Every test starts with ``check_env_specs`` on the transformed env, then checks what the
transform does: ``RewardSum`` with the env's own ``reward_keys`` / ``reset_keys``,
``StepCounter``, and one ``ObservationNorm`` per group initialised with ``init_stats``.
"""

from __future__ import annotations

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import Compose, ObservationNorm, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs, step_mdp

from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
from scmarl.physics.solver import SolverConfig

DAYS = 3
FIELDS = 3
LAYOUTS = ("groups", "stacked")
#: Frames of random rollouts behind the ObservationNorm statistics.
STATS_FRAMES = 48
STATS_SEED = 11


def make_env(layout: str = "groups", b: int = FIELDS, seed: int = 0) -> IrrigationEnv:
    config = IrrigationEnvConfig(episode_days=DAYS, solver=SolverConfig(steps_per_day=2))
    return IrrigationEnv(batch_size=b, config=config, seed=seed, zone_layout=layout)


def groups_of(env: IrrigationEnv) -> list[str]:
    return [env.coordinator_group, *env.zone_groups]


def episode_key(group: str) -> tuple[str, str]:
    return (group, "episode_reward")


# --------------------------------------------------------------------------- reset keys
@pytest.mark.parametrize("layout", LAYOUTS)
def test_reset_keys_pair_with_reward_keys(layout):
    env = make_env(layout)
    check_env_specs(env, seed=0)
    assert len(env.reset_keys) == len(env.reward_keys) == len(groups_of(env))
    for reset, reward in zip(env.reset_keys, env.reward_keys, strict=True):
        assert reset[:-1] == reward[:-1] and reset[-1] == "_reset"
    # done_keys_groups stays aligned with reset_keys (TorchRL zips the two).
    for reset, dones in zip(env.reset_keys, env.done_keys_groups, strict=True):
        assert all(d[:-1] == reset[:-1] for d in dones)


def test_partial_reset_from_group_masks_only():
    """A mask under one group resets that field (all groups of a field reset together)."""
    env = make_env()
    check_env_specs(env, seed=0)
    td = env.reset()
    td = step_mdp(env.step(env.rand_action(td)))
    td["coordinator", "_reset"] = torch.tensor([[[False]], [[True]], [[False]]])
    td = env.reset(td)
    assert td["diagnostics", "day"].flatten().tolist() == [1, 0, 1]
    assert not any("_reset" in str(k) for k in td.keys(True))


# --------------------------------------------------------------------------- RewardSum
@pytest.mark.parametrize("layout", LAYOUTS)
def test_reward_sum_with_env_keys(layout):
    base = make_env(layout, seed=2)
    env = TransformedEnv(base, RewardSum(in_keys=base.reward_keys, reset_keys=base.reset_keys))
    check_env_specs(env, seed=0)
    groups = groups_of(base)
    # Put the fields out of phase: field 0 restarts after one day, the others carry on.
    td = env.reset()
    td = step_mdp(env.step(env.rand_action(td)))
    first = {g: td[episode_key(g)].clone() for g in groups}
    td["_reset"] = torch.tensor([[True], [False], [False]])
    # A TransformedEnv takes torchrl 0.14's rule: a state in the reset tensordict is honoured
    # unless set_state=False (the base env already ignores it unless set_state=True).
    td = env.reset(td, set_state=False)
    for g in groups:
        assert bool((td[episode_key(g)][0] == 0).all())
        torch.testing.assert_close(td[episode_key(g)][1:], first[g][1:])
    start = {g: td[episode_key(g)].clone() for g in groups}
    out = env.rollout(2 * DAYS + 1, auto_reset=False, tensordict=td, break_when_any_done=False)
    done = out["next", "done"][..., 0]  # [B, T]
    assert bool(done.any()) and not bool(done.all(0).any())  # the fields end on other days
    for g in groups:
        running = start[g]
        for t in range(out.shape[1]):
            running = running + out["next", g, "reward"][:, t]
            torch.testing.assert_close(out["next"][episode_key(g)][:, t], running)
            # The next step carries the sum on, or starts from 0 where the episode ended.
            running = torch.where(done[:, t].reshape(-1, 1, 1), 0.0, running)
            if t + 1 < out.shape[1]:
                torch.testing.assert_close(out[episode_key(g)][:, t + 1], running)


def test_reward_sum_with_collector_reset_at_each_iter():
    base = make_env(seed=3)
    env = TransformedEnv(base, RewardSum(in_keys=base.reward_keys, reset_keys=base.reset_keys))
    check_env_specs(env, seed=0)
    frames = FIELDS * DAYS  # one whole episode per field per batch
    collector = Collector(
        env,
        None,
        frames_per_batch=frames,
        total_frames=2 * frames,
        reset_at_each_iter=True,
        auto_register_policy_transforms=False,
    )
    batches = 0
    for batch in collector:
        batches += 1
        assert bool(batch["next", "truncated"][:, -1].all())
        for g in groups_of(base):
            total = batch["next", g, "reward"].sum(1)
            torch.testing.assert_close(batch["next"][episode_key(g)][:, -1], total)
            assert bool((batch[episode_key(g)][:, 0] == 0).all())
    collector.shutdown()
    assert batches == 2


# --------------------------------------------------------------------------- StepCounter
@pytest.mark.parametrize("layout", LAYOUTS)
def test_step_counter_counts_and_resets(layout):
    env = TransformedEnv(make_env(layout), StepCounter())
    check_env_specs(env, seed=0)
    out = env.rollout(2 * DAYS + 1, break_when_any_done=False)
    expected = [1, 2, 3, 1, 2, 3, 1]
    for b in range(FIELDS):
        assert out["next", "step_count"][b, :, 0].tolist() == expected
        assert out["step_count"][b, :, 0].tolist() == [n - 1 for n in expected]


def test_step_counter_max_steps_truncates_every_group():
    short = DAYS - 1
    base = make_env()
    env = TransformedEnv(base, StepCounter(max_steps=short))
    check_env_specs(env, seed=0)
    out = env.rollout(3 * short, break_when_any_done=False)
    trunc = out["next", "truncated"][..., 0]
    assert trunc[0].tolist() == [False, True] * 3
    # The env restarted each field after the transform's truncation.
    assert out["next", "diagnostics", "day"][0, :, 0].tolist() == [1, 2] * 3
    for g in groups_of(base):
        for key in ("done", "truncated"):
            torch.testing.assert_close(out["next", g, key][..., 0, 0], trunc)


# --------------------------------------------------------------------------- ObservationNorm
def _random_rollouts(env, base: IrrigationEnv, frames: int):
    """The same random rollouts ``ObservationNorm.init_stats`` collects, replayed."""
    base.set_seed(STATS_SEED)
    torch.manual_seed(STATS_SEED)
    data, n = [], 0
    while n < frames:
        td = env.rollout(max_steps=frames)
        n += td.numel()
        data.append(td)
    return torch.cat(data, 0)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_observation_norm_per_group(layout):
    base = make_env(layout, b=8)
    groups = groups_of(base)
    norms = [ObservationNorm(in_keys=[(g, "observation")], standard_normal=True) for g in groups]
    env = TransformedEnv(base, Compose(*norms))
    for norm in norms:  # statistics over fields and days, one per agent and feature
        base.set_seed(STATS_SEED)
        torch.manual_seed(STATS_SEED)
        norm.init_stats(num_iter=STATS_FRAMES, reduce_dim=(0, 1), cat_dim=0)
    check_env_specs(env, seed=0)
    for g, norm in zip(groups, norms, strict=True):
        n_agents, n_obs = base.full_observation_spec[g, "observation"].shape[-2:]
        assert norm.loc.shape == norm.scale.shape == (n_agents, n_obs)
    data = _random_rollouts(env, base, STATS_FRAMES)
    for g in groups:
        x = data[g, "observation"].double()
        torch.testing.assert_close(x.mean((0, 1)), torch.zeros_like(x[0, 0]), atol=1e-4, rtol=0)
        torch.testing.assert_close(x.std((0, 1)), torch.ones_like(x[0, 0]), atol=1e-4, rtol=0)
