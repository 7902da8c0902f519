"""The env's state in the tensordict: carried by rollouts, branched from, reset to, and stepped
by the same dynamics as the horizon rollouts and the season's field (issue "One home")."""

from __future__ import annotations

import pytest
import torch
from helpers import FAST_SOLVER
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.envs.utils import check_env_specs, step_mdp

from scmarl.dynamics import FieldDynamics
from scmarl.envs import FixedWeatherSource, IrrigationEnv, IrrigationEnvConfig
from scmarl.evaluation.actual_field import ActualField, ActualFieldConfig
from scmarl.physics.solver import DailyForcing
from scmarl.schedulers.horizon import HorizonWeather, horizon_day

DAYS = 4
RAIN = [0.0, 6.0, 0.0, 0.0, 2.0, 0.0, 0.0]
ET0 = [5.0, 3.0, 6.0, 4.0, 5.0, 6.0, 5.0]
KC = [0.9, 1.0, 1.1, 1.1, 1.0, 0.9, 1.0]
ROOT = [0.30, 0.32, 0.34, 0.36, 0.38, 0.40, 0.42]
CANOPY = [0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8]


def make_env(*, noise: bool = True, layout: str = "groups", seed: int = 0) -> IrrigationEnv:
    src = FixedWeatherSource.from_arrays(
        RAIN, ET0, KC, rooting_depth_m=ROOT, canopy_fraction=CANOPY
    )
    std = {} if noise else {"process_noise_std": 0.0, "output_noise_std": 0.0}
    cfg = IrrigationEnvConfig(episode_days=DAYS, random_start=True, solver=FAST_SOLVER, **std)
    return IrrigationEnv(batch_size=3, weather=src, config=cfg, seed=seed, zone_layout=layout)


def wet(env: IrrigationEnv, td, mm: float):
    """``td`` with c = 1 and every zone's amount ``mm``."""
    td = td.clone()
    spec = env.full_action_spec["coordinator", "action"]
    td["coordinator", "action"] = torch.ones(spec.shape, dtype=spec.dtype)
    return env.set_zone_actions(td, torch.full((3, env.n_zones), mm / 1000.0))


@pytest.mark.parametrize("layout", ["groups", "stacked"])
def test_the_state_is_in_the_specs_and_carried_by_rollouts(layout):
    env = make_env(layout=layout)
    check_env_specs(env, seed=0)
    assert set(env.state_spec["state"].keys()) == {"heads", "day", "weather_start"}
    td = env.rollout(DAYS)
    assert td["state", "heads"].shape == (3, DAYS, env.n_zones, env.n_nodes)
    assert td["state", "heads"].dtype == torch.float64
    assert td["state", "day"][..., 0].tolist() == [list(range(DAYS))] * 3
    assert td["next", "state", "day"][..., 0].tolist() == [list(range(1, DAYS + 1))] * 3
    # each step starts from the state the previous one ended in
    torch.testing.assert_close(td["state", "heads"][:, 1:], td["next", "state", "heads"][:, :-1])
    torch.testing.assert_close(env.heads, td["next", "state", "heads"][:, -1], rtol=0, atol=0)
    # the window position is the one drawn at reset, and it indexes the window's columns
    start = td["state", "weather_start"][:, 0, 0]
    assert bool((td["state", "weather_start"] == start[:, None, None]).all())
    assert bool(((start >= 0) & (start <= len(RAIN) - 1 - DAYS)).all())
    rain = torch.tensor(RAIN, dtype=torch.float64)
    for t in range(DAYS):
        torch.testing.assert_close(td["next", "diagnostics", "rain_mm"][:, t, 0], rain[start + t])


def test_stepping_a_stored_state_again_replays_or_branches():
    env = make_env(noise=True)
    td = env.reset()
    td = step_mdp(env.step(wet(env, td, 5.0)))
    day1, rng = td.clone(), env.get_rng_state()
    first = env.step(wet(env, td, 5.0))["next"]
    env.step(wet(env, step_mdp(env.step(wet(env, td, 0.0))), 1.0))  # the env moves on
    # The same state, actions and noise draws give the same day, whatever the env did since.
    env.set_rng_state(rng)
    again = env.step(wet(env, day1, 5.0))["next"]
    for key in (("state", "heads"), ("zone_1", "observation"), ("coordinator", "reward")):
        torch.testing.assert_close(again[key], first[key], rtol=0, atol=0)
    # Without noise the branches differ by their actions only: more water, wetter columns.
    env = make_env(noise=False)
    td = step_mdp(env.step(wet(env, env.reset(), 5.0)))
    dry, full = (env.step(wet(env, td, mm))["next"] for mm in (0.0, 20.0))
    gain = full["diagnostics", "theta_rz_true"] - dry["diagnostics", "theta_rz_true"]
    assert bool((gain > 0).all())
    assert dry["state", "day"].flatten().tolist() == [2, 2, 2]
    torch.testing.assert_close(
        env.step(wet(env, td, 20.0))["next", "state", "heads"], full["state", "heads"]
    )


@pytest.mark.parametrize("layout", ["groups", "stacked"])
def test_reset_to_a_given_state_steps_like_the_shared_dynamics(layout):
    env = make_env(noise=False, layout=layout)
    td = env.reset()
    f = env.field
    heads = 1.1 * f.initial_heads().expand(3, -1, -1).clone()
    heads[1] *= 1.3
    td["state", "heads"] = heads
    td["state", "day"] = torch.tensor([[0], [2], [3]])
    td["state", "weather_start"] = torch.tensor([[0], [1], [2]])
    start = env.reset(td, set_state=True)
    torch.testing.assert_close(start["state", "heads"], heads, rtol=0, atol=0)
    assert start["diagnostics", "day"].flatten().tolist() == [0, 2, 3]
    nxt = env.step(wet(env, start, 8.0))["next"]
    # The horizon rollouts' day is the env's day: same dynamics, same numbers.
    dyn = FieldDynamics(f, FAST_SOLVER)
    for b, col in enumerate((0, 3, 5)):
        w = HorizonWeather(
            *(torch.tensor(v, dtype=torch.float64) for v in (RAIN, ET0, KC, ROOT, CANOPY))
        )
        u = torch.full((3,), 8.0, dtype=torch.float64)
        h, th = horizon_day(dyn, heads[b], u, w, col)
        # (the solver's Newton iterations converge per call: 9 columns here, 3 there)
        torch.testing.assert_close(nxt["state", "heads"][b], h)
        torch.testing.assert_close(nxt["diagnostics", "theta_rz_true"][b], th)
        # ... and the season's actual field (no model noise) on the same forcing
        act = ActualField(f, heads[b], ActualFieldConfig(noise_std=0.0), dyn)
        act.step(DailyForcing(RAIN[col], u, ET0[col], KC[col], ROOT[col], CANOPY[col]))
        torch.testing.assert_close(act.heads, h, rtol=0, atol=0)
    assert nxt["state", "day"].flatten().tolist() == [1, 3, 4]
    assert nxt["truncated"].flatten().tolist() == [False, False, True]


def test_partial_reset_to_a_state_and_a_transformed_env():
    env = TransformedEnv(make_env(noise=False), RewardSum())
    td = step_mdp(env.step(wet(env.base_env, env.reset(), 5.0)))
    given = td.clone()
    given["state", "heads"][1] *= 1.2  # the other rows keep their state (torchrl's merge)
    given["_reset"] = torch.tensor([[False], [True], [False]])
    out = env.reset(given, set_state=True)
    torch.testing.assert_close(out["state", "heads"][1], td["state", "heads"][1] * 1.2)
    torch.testing.assert_close(out["state", "heads"][[0, 2]], td["state", "heads"][[0, 2]])
    assert out["state", "day"].flatten().tolist() == [1, 1, 1]


def test_a_plain_reset_ignores_the_state_of_its_tensordict():
    env = make_env()
    td = step_mdp(env.step(wet(env, env.reset(), 5.0)))
    td["_reset"] = torch.tensor([[True], [False], [False]])
    out = env.reset(td)  # no set_state: a fresh episode for field 0
    assert out["state", "day"].flatten().tolist() == [0, 1, 1]
    torch.testing.assert_close(out["state", "heads"][0], env.field.initial_heads())


def test_bad_states_are_refused():
    env = make_env()
    td = env.reset()
    with pytest.raises(KeyError, match="in part only"):
        env.step(wet(env, td.exclude(("state", "day")), 1.0))
    with pytest.raises(KeyError, match="needs the state entries"):
        env.reset(td.exclude("state"), set_state=True)
    cases = {
        ("state", "day"): (torch.tensor([[DAYS]] * 3), "0 <= day < 4"),
        ("state", "weather_start"): (torch.tensor([[0], [9], [0]]), "field 1"),
    }
    for key, (value, msg) in cases.items():
        bad = td.clone()
        bad[key] = value
        with pytest.raises(ValueError, match=msg):
            env.reset(bad, set_state=True)
    bad = td.clone()
    bad["state", "heads"] = bad["state", "heads"] * float("nan")
    with pytest.raises(ValueError, match="NaN"):
        env.reset(bad, set_state=True)
    bad = td.clone()
    bad["state", "day"] = bad["state", "day"].double()
    with pytest.raises(ValueError, match="integer"):
        env.step(wet(env, bad, 1.0))
    bad = td.clone()
    bad["state", "weather_start"] = torch.full((3, 1), -1)
    with pytest.raises(ValueError, match="weather_start"):
        env.step(wet(env, bad, 1.0))


def test_the_state_does_not_alias_the_env():
    """A tensordict handed out keeps its values when the env later resets in place."""
    env = make_env()
    td = step_mdp(env.step(wet(env, env.reset(), 5.0)))
    kept = td.clone()
    td["_reset"] = torch.tensor([[True], [True], [False]])
    env.reset(td.exclude("state"))
    env.step(wet(env, env.reset(), 1.0))
    for key in (("state", "heads"), ("state", "weather_start"), ("state", "day")):
        torch.testing.assert_close(kept[key], td[key], rtol=0, atol=0)
