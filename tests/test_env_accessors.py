"""The public read-only accessors and the RNG state API of ``IrrigationEnv``."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import step_mdp

from scmarl.envs import IrrigationEnv, IrrigationEnvConfig


@pytest.fixture
def env():
    return IrrigationEnv(batch_size=2, config=IrrigationEnvConfig(episode_days=4), seed=3)


def _zero_actions(env, td):
    td = env.set_zone_actions(td.clone(), torch.zeros(2, env.n_zones))
    td[env.coordinator_group, "action"] = torch.zeros(2, 1, dtype=torch.int64)
    return td


def test_rng_state_round_trip_repeats_the_draws(env):
    env.reset()
    state = env.get_rng_state()
    assert state.dtype == torch.uint8
    assert torch.equal(state, env._generator.get_state())
    first = env.reset()
    env.set_rng_state(state.clone())
    again = env.reset()
    assert (first == again).all()
    # The state a checkpoint stores restores a fresh env with another seed to the same draws.
    other = IrrigationEnv(batch_size=2, config=IrrigationEnvConfig(episode_days=4), seed=99)
    other.set_rng_state(state)
    assert (other.reset() == first).all()


def test_read_only_properties_are_copies_of_the_state(env):
    td = env.reset()
    assert torch.equal(env.u_max_m, env._u_max_m)
    assert torch.equal(env.heads, env._heads) and torch.equal(env.day, env._day)
    assert env.soil_parameters is env.dynamics.soil and env.stress_parameters is env.dynamics.stress
    for name in ("u_max_m", "heads", "day"):
        value = getattr(env, name)
        value.add_(1)
        assert not torch.equal(value, getattr(env, name)), name
        with pytest.raises(AttributeError):
            setattr(env, name, value)
    td = step_mdp(env.step(_zero_actions(env, td)))
    assert env.day.tolist() == [1, 1]
    for key in ("rain_mm", "rooting_depth_m", "obs_kc"):
        assert torch.equal(env.weather_at(key), env._weather_at(key, env._start, env._day))
        day0 = torch.zeros(2, dtype=torch.int64)
        assert torch.equal(env.weather_at(key, day0), env._weather_at(key, env._start, day0))


def test_weather_at_needs_a_reset_and_a_known_key():
    env = IrrigationEnv(config=IrrigationEnvConfig(episode_days=2), seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        env.weather_at("rain_mm")
    env.reset()
    with pytest.raises(KeyError, match="unknown weather key"):
        env.weather_at("snow_mm")
