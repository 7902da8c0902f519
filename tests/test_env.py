"""Tests of the multi-group irrigation environment, its transforms and the benchmark."""

from __future__ import annotations

import pytest
import torch
from helpers import FAST_SOLVER, make_env
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type, step_mdp
from torchrl.modules import ProbabilisticActor, ValueOperator
from torchrl.objectives.value import GAE

from scmarl.envs import (
    AUGMENTED_KEY,
    DecisionAugmentation,
    FixedWeatherSource,
    IrrigationEnv,
    IrrigationEnvConfig,
    augment_next_state,
)
from scmarl.modules import make_scmarl_policy

CG = "coordinator"


def coordinator_actor(env, key="observation") -> ProbabilisticActor:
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


class Amount(nn.Module):
    def __init__(self, n: int, u_max: float):
        super().__init__()
        self.lin, self.u_max = nn.Linear(n, 1), u_max

    def forward(self, x):
        return self.u_max * torch.sigmoid(self.lin(x))


def zone_actors(env, key=AUGMENTED_KEY) -> dict:
    torch.manual_seed(1)
    out = {}
    for z in env.zone_groups:
        n = env.full_observation_spec[z, "observation"].shape[-1] + (key == AUGMENTED_KEY)
        u_max = float(env.full_action_spec[z, "action"].space.high.flatten()[0])
        out[z] = TensorDictModule(Amount(n, u_max), in_keys=[(z, key)], out_keys=[(z, "action")])
    return out


def actions(env, c, a_m):
    """A tensordict with decision c [B] and amount a_m (float) for every zone."""
    b = env.batch_size[0]
    td = TensorDict({}, batch_size=[b])
    td[CG] = TensorDict({"action": torch.as_tensor(c).reshape(b, 1)}, [b, 1])
    for z in env.zone_groups:
        td[z] = TensorDict({"action": torch.full((b, 1, 1), float(a_m))}, [b, 1])
    return td


def spec_check(env):
    check_env_specs(env, seed=0)


# --------------------------------------------------------------------------- specs


def test_group_names_configurable():
    env = make_env(m=2, b=1, coordinator_group="boss", zone_groups=("north", "south"))
    spec_check(env)
    td = env.rollout(2)
    assert ("next", "north", "reward") in td.keys(True)
    assert td["next", "boss", "reward"].shape == (1, 2, 1, 1)


# --------------------------------------------------------------------------- rewards
def test_rewards_match_spec_formulas():
    env = make_env(m=3, b=4, days=4, seed=3)
    spec_check(env)
    cfg = env.config
    lo, hi = env.field.band()
    td = env.reset()
    for day in range(4):
        c = torch.tensor([1, 0, day % 2, 1])
        a = [0.0, 0.01, 0.02, 0.03184][day]
        td = env.step(td.update(actions(env, c, a)))
        nxt = td["next"]
        diag = nxt["diagnostics"]
        rz = diag["theta_rz"]
        r_z = torch.where(
            rz < lo, -cfg.q_lo * (rz - lo).abs(), torch.where(rz > hi, -cfg.q_hi * (rz - hi), 0.0)
        )
        a_zone = torch.full_like(rz, a)
        r_zone = 1.0 * r_z + 1.0 * (-9000.0 * a_zone)
        r_coord = 0.1 * r_z.sum(-1) + 1.0 * (-1000.0 * c.double())
        for i, z in enumerate(env.zone_groups):
            got = nxt[z, "reward"].reshape(-1).double()
            torch.testing.assert_close(got, r_zone[:, i], rtol=1e-5, atol=1e-2)
        torch.testing.assert_close(
            nxt[CG, "reward"].reshape(-1).double(), r_coord, rtol=1e-5, atol=1e-2
        )
        # u_i = c·a_i: nothing applied on c = 0 days.
        u = diag["irrigation_mm"]
        assert bool((u[c == 0] == 0).all())
        torch.testing.assert_close(u[c == 1], torch.full_like(u[c == 1], 1000 * a))
        assert float(diag["balance_error"].abs().max()) < 1e-6
        td = step_mdp(td)


def test_true_theta_reward_option_and_noise_off():
    env = make_env(b=2, reward_theta="true", output_noise_std=0.0, process_noise_std=0.0)
    spec_check(env)
    td = env.rollout(2, break_when_any_done=False)
    diag = td["next", "diagnostics"]
    torch.testing.assert_close(diag["theta_rz"], diag["theta_rz_true"])


# --------------------------------------------------------------------------- rollouts
def test_rollout_and_partial_resets():
    env = make_env(b=3, days=3, seed=5)
    spec_check(env)
    td = env.reset()
    td = step_mdp(env.step(td.update(actions(env, torch.tensor([1, 0, 1]), 0.005))))
    td["_reset"] = torch.tensor([[True], [False], [False]])
    before = td.clone()
    td = env.reset(td)
    assert td["diagnostics", "day"].flatten().tolist() == [0, 1, 1]
    # Fields that were not reset keep their observation.
    torch.testing.assert_close(td[CG, "observation"][1:], before[CG, "observation"][1:])
    out = env.rollout(5, auto_reset=False, tensordict=td, break_when_any_done=False)
    days = out["next", "diagnostics", "day"][..., 0]  # [B, T]
    assert days[0].tolist() == [1, 2, 3, 1, 2]
    assert days[1].tolist() == [2, 3, 1, 2, 3]
    trunc = out["next", "truncated"][..., 0]
    assert trunc[0].tolist() == [False, False, True, False, False]
    assert trunc[1].tolist() == [False, True, False, False, True]
    for g in (CG, *env.zone_groups):
        torch.testing.assert_close(out["next", g, "truncated"][..., 0, 0], trunc)
        assert not bool(out["next", g, "terminated"].any())


def test_serial_env_and_collector_random_policy():
    env = SerialEnv(2, lambda: make_env(b=2, days=2))
    spec_check(env)
    collector = Collector(
        env, None, frames_per_batch=12, total_frames=12, auto_register_policy_transforms=False
    )
    for batch in collector:
        assert batch.batch_size == (2, 2, 3)
        assert batch["next", "truncated"].any()
    collector.shutdown()
    env.close(raise_if_closed=False)


def _make_parallel_worker_env():
    return make_env(m=1, b=2, days=2)


def test_parallel_env_rollout():
    env = ParallelEnv(2, _make_parallel_worker_env)
    try:
        spec_check(env)
        td = env.rollout(3, break_when_any_done=False)
        assert td.batch_size == (2, 2, 3)
        # Workers are seeded differently.
        assert not torch.equal(td[CG, "observation"][0], td[CG, "observation"][1])
    finally:
        env.close()


# --------------------------------------------------------------------------- augmentation
def test_augmentation_invariant_on_collected_data():
    env = make_env(m=3, b=4, days=3, seed=2)
    spec_check(env)
    coord = coordinator_actor(env)
    policy = make_scmarl_policy(coord, zone_actors(env))
    aug = policy.augmentation
    collector = Collector(
        env, policy, frames_per_batch=4 * 4, total_frames=16, auto_register_policy_transforms=False
    )
    batch = next(iter(collector))
    collector.shutdown()
    c = batch[CG, "action"][..., 0]  # [B, T]
    assert 0 < int(c.sum()) < c.numel()  # both decisions occur
    for z in env.zone_groups:
        stored = batch[z, AUGMENTED_KEY]
        assert stored.shape[-1] == 25
        assert torch.equal(aug.decision_from_augmented(stored)[..., 0], c)
        torch.testing.assert_close(stored[..., :-1], batch[z, "observation"])
    u = batch["next", "diagnostics", "irrigation_mm"]
    assert bool((u[c == 0] == 0).all())
    assert bool((u[c == 1] > 0).all())
    # Successor state: c⁺ = coordinator policy on the next coordinator observation.
    augment_next_state(batch, coord, aug, exploration_type=ExplorationType.DETERMINISTIC)
    logits = coord.module[0](batch["next"].select(CG).copy())[CG, "logits"]
    c_plus = logits.argmax(-1)[..., 0]
    for z in env.zone_groups:
        nxt = batch["next", z, AUGMENTED_KEY]
        assert torch.equal(aug.decision_from_augmented(nxt)[..., 0], c_plus)
        torch.testing.assert_close(nxt[..., :-1], batch["next", z, "observation"])
    # A zone critic on the augmented state runs through plain per-group GAE.
    z = env.zone_groups[0]
    critic = ValueOperator(nn.Linear(25, 1), in_keys=[(z, AUGMENTED_KEY)], out_keys=[(z, "v")])
    gae = GAE(gamma=0.99, lmbda=0.97, value_network=critic)
    gae.set_keys(
        reward=(z, "reward"),
        done=(z, "done"),
        terminated=(z, "terminated"),
        value=(z, "v"),
        advantage=(z, "advantage"),
        value_target=(z, "value_target"),
    )
    with torch.no_grad():
        gae(batch)
    assert batch[z, "advantage"].shape == (4, 4, 1, 1)
    assert bool(torch.isfinite(batch[z, "advantage"]).all())


def test_env_side_augmentation_writes_policy_decision_of_successor():
    base = make_env(m=2, b=3, days=3, seed=4)
    coord = coordinator_actor(base)
    aug_env = DecisionAugmentation.from_env(
        base, coordinator_policy=coord, exploration_type=ExplorationType.DETERMINISTIC
    )
    env = TransformedEnv(base, aug_env)
    spec_check(env)
    policy = make_scmarl_policy(coord, zone_actors(base))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(4, policy, break_when_any_done=False)
    c = td[CG, "action"][..., 0]
    logits_next = coord.module[0](td["next"].select(CG).copy())[CG, "logits"]
    for z in base.zone_groups:
        assert torch.equal(aug_env.decision_from_augmented(td[z, AUGMENTED_KEY])[..., 0], c)
        nxt = aug_env.decision_from_augmented(td["next", z, AUGMENTED_KEY])[..., 0]
        assert torch.equal(nxt, logits_next.argmax(-1)[..., 0])


def test_dmarl_policy_without_augmentation():
    env = make_env(m=2, b=2)
    spec_check(env)
    policy = make_scmarl_policy(
        coordinator_actor(env), zone_actors(env, key="observation"), augment=False
    )
    td = env.rollout(2, policy)
    assert AUGMENTED_KEY not in td["zone_1"].keys()
    assert policy.augmentation is None


def test_augmentation_errors():
    env = make_env(m=1, b=1)
    spec_check(env)
    aug = DecisionAugmentation.from_env(env)
    with pytest.raises(KeyError, match="coordinator"):
        aug(env.reset())
    with pytest.raises(RuntimeError, match="coordinator_policy"):
        check_env_specs(TransformedEnv(make_env(m=1, b=1), DecisionAugmentation.from_env(env)))


# --------------------------------------------------------------------------- seeding
def _fixed_rollout(seed: int):
    env = make_env(m=2, b=2, days=3, seed=seed)
    spec_check(env)
    env.set_seed(seed)
    td = env.reset()
    out = []
    for day in range(3):
        td = env.step(td.update(actions(env, torch.tensor([day % 2, 1]), 0.01)))
        out.append(td["next"].clone())
        td = step_mdp(td)
    return torch.stack(out, 1)


def test_same_seed_same_rollout_different_seed_differs():
    a, b, c = _fixed_rollout(7), _fixed_rollout(7), _fixed_rollout(8)
    assert (a == b).all()
    assert not torch.equal(a["diagnostics", "et0_mm"], c["diagnostics", "et0_mm"])
    diff = a[CG, "observation"][..., :42] - c[CG, "observation"][..., :42]
    assert float(diff.abs().max()) > 0


def test_fixed_weather_source_and_initial_perturbation():
    src = FixedWeatherSource.from_arrays([0.0, 2.0, 0.0, 0.0], [5.0] * 4, [1.0] * 4)
    config = IrrigationEnvConfig(
        episode_days=3, solver=FAST_SOLVER, initial_head_relative_std=0.1, output_noise_std=0.0
    )
    env = IrrigationEnv(batch_size=2, config=config, weather=src, seed=0)
    spec_check(env)
    td = env.rollout(3)
    assert td["next", "diagnostics", "rain_mm"][0, :, 0].tolist() == [0.0, 2.0, 0.0]
    # Same weather for both fields, but perturbed initial heads.
    assert not torch.equal(td[CG, "observation"][0, 0], td[CG, "observation"][1, 0])
    with pytest.raises(ValueError, match="look-ahead"):
        IrrigationEnv(config=IrrigationEnvConfig(episode_days=4), weather=src)


# --------------------------------------------------------------------------- bad actions


def test_config_validation():
    with pytest.raises(ValueError, match="reward_theta"):
        IrrigationEnvConfig(reward_theta="noisy")
    with pytest.raises(ValueError, match="episode_days"):
        IrrigationEnvConfig(episode_days=0)
    with pytest.raises(ValueError, match=">= 0"):
        IrrigationEnvConfig(q_hi=float("nan"))


# --------------------------------------------------------------------------- benchmark
def test_benchmark_runs(capsys):
    from scmarl.bench.env import run_env_benchmark

    config = IrrigationEnvConfig(episode_days=1, solver=FAST_SOLVER)
    rows = run_env_benchmark(batch_sizes=(1, 2), steps=1, warmup=0, json=True, config=config)
    assert [r["batch_size"] for r in rows] == [1, 2]
    assert all(r["env_steps_per_s"] > 0 and r["solver_s"] > 0 for r in rows)
    assert '"benchmark": "env"' in capsys.readouterr().out
