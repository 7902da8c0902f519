"""The Gymnasium view of the irrigation environment (``scmarl/Irrigation-v0``)."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import scmarl.envs  # noqa: F401  (registers the env)
from scmarl.envs import GYM_ENV_ID, IrrigationEnvConfig, IrrigationGymEnv
from scmarl.physics.solver import SolverConfig

CONFIG = IrrigationEnvConfig(episode_days=3, solver=SolverConfig(steps_per_day=4))


@pytest.mark.parametrize("layout", ["dict", "box"])
def test_gymnasium_env_checker(layout):
    env = IrrigationGymEnv(config=CONFIG, action_layout=layout)
    check_env(env, skip_render_check=True)


def test_registered_and_truncates():
    env = gymnasium.make(GYM_ENV_ID, config=CONFIG)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (66,) and obs.dtype == np.float32
    truncated = False
    for _ in range(3):
        action = {"irrigate": 1, "amounts": np.full(3, 0.01, dtype=np.float32)}
        obs, reward, terminated, truncated, info = env.step(action)
        assert np.isfinite(reward) and not terminated
        np.testing.assert_allclose(info["diagnostics"]["irrigation_mm"], 10.0, rtol=1e-6)
    assert truncated
    env.close()


def test_gym_reward_is_central_sum():
    env = IrrigationGymEnv(config=CONFIG)
    env.reset(seed=1)
    _, reward, _, _, info = env.step({"irrigate": 0, "amounts": np.full(3, 0.02, np.float32)})
    rz = sum(info["group_rewards"][f"zone_{i}"] + 9000 * 0.02 for i in (1, 2, 3))
    assert reward == pytest.approx(rz, rel=1e-5, abs=1e-2)


# --------------------------------------------------------------------------- box layout (SB3)
#: Tiny episodes and a coarse solver keep the Stable-Baselines3 run to a few seconds.
SB3_CONFIG = IrrigationEnvConfig(episode_days=3, solver=SolverConfig(steps_per_day=2))
#: PPO budget of the smoke run: 4 rollouts of 64 steps.
SB3_TIMESTEPS, SB3_N_STEPS = 256, 64


def test_box_layout_space_and_decoding():
    env = gymnasium.make(GYM_ENV_ID, config=CONFIG, action_layout="box")
    u_max = IrrigationGymEnv(config=CONFIG).action_space["amounts"].high
    box = env.action_space
    assert isinstance(box, gymnasium.spaces.Box) and box.shape == (4,)
    np.testing.assert_array_equal(box.low, np.zeros(4, np.float32))
    np.testing.assert_array_equal(box.high, np.concatenate([[1.0], u_max]).astype(np.float32))
    assert isinstance(env.observation_space, gymnasium.spaces.Box)
    env.reset(seed=0)
    amounts = np.array([0.01, 0.0, 0.02], np.float32)
    # Below the threshold nothing is applied; at or above it the amounts are.
    for decision, applied in ((0.49, 0.0), (0.5, 1.0), (1.0, 1.0)):
        action = np.concatenate([[decision], amounts]).astype(np.float32)
        _, reward, _, _, info = env.step(action)
        assert info["irrigate"] == int(applied) and np.isfinite(reward)
        np.testing.assert_allclose(
            info["diagnostics"]["irrigation_mm"], 1000 * applied * amounts, rtol=1e-5
        )
    env.close()


def test_box_layout_matches_dict_layout():
    """The same day with the same seed gives the same reward in both layouts."""
    a = IrrigationGymEnv(config=CONFIG)
    b = IrrigationGymEnv(config=CONFIG, action_layout="box")
    obs_a, _ = a.reset(seed=3)
    obs_b, _ = b.reset(seed=3)
    np.testing.assert_array_equal(obs_a, obs_b)
    amounts = np.array([0.02, 0.01, 0.03], np.float32)
    ra = a.step({"irrigate": 1, "amounts": amounts})
    rb = b.step(np.concatenate([[1.0], amounts]).astype(np.float32))
    assert ra[1] == rb[1]
    np.testing.assert_array_equal(ra[0], rb[0])


def test_unknown_action_layout_raises():
    with pytest.raises(ValueError, match="action_layout"):
        IrrigationGymEnv(config=CONFIG, action_layout="tuple")


# RescaleAction builds its float32 Box from float64 bounds, which Gymnasium warns about.
@pytest.mark.filterwarnings("ignore:.*precision lowered by casting:UserWarning")
def test_stable_baselines3_ppo_trains_on_box_layout():
    sb3 = pytest.importorskip("stable_baselines3")
    from gymnasium.wrappers import RescaleAction
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    from stable_baselines3.common.logger import Logger

    env = IrrigationGymEnv(config=SB3_CONFIG, action_layout="box")
    # SB3 only recommends a [-1, 1] action Box (a warning); RescaleAction gives one.
    with pytest.warns(UserWarning, match="symmetric and normalized Box"):
        sb3_check_env(env, warn=True)
    sb3_check_env(RescaleAction(env, -1.0, 1.0), warn=True)
    model = sb3.PPO(
        "MlpPolicy", env, n_steps=SB3_N_STEPS, batch_size=32, n_epochs=2, seed=0, device="cpu"
    )
    # No log output: SB3's default logger makes a folder in the temporary directory.
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(total_timesteps=SB3_TIMESTEPS)
    assert model.num_timesteps >= SB3_TIMESTEPS
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)
    _, reward, _, _, info = env.step(action)
    assert np.isfinite(reward) and info["irrigate"] in (0, 1)
