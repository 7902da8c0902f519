"""Gymnasium view of one field for a single (centralized) agent, ``scmarl/Irrigation-v0``.

The agent sees the coordinator's observation (every zone's θ profile, ET0, Kc, rain; 66 values
for the Lethbridge field) as one flat ``Box`` and takes a hybrid action. This is the centralized
baseline's environment (paper §1; docs/model.md, Agents). Two action layouts
(``action_layout``):

* ``"dict"`` (default): ``{"irrigate": Discrete(2), "amounts": Box(0, u_max, (M,))}``.
* ``"box"``: one ``Box`` of ``1 + M`` values, for libraries without ``Dict`` action spaces
  (Stable-Baselines3): component 0 in [0, 1] is the decision, irrigate (c = 1) when it is
  at least :data:`IRRIGATE_THRESHOLD` (0.5); components 1 … M are the zone amounts, each in
  [0, u_max,i].

In both layouts the amounts are the multi-agent env's prescriptions a_i in **m/day**
(``IrrigationEnv``'s zone action, ``Bounded(0, u_max_i)``; 0.03184 m/day = 31.84 mm for the
Lethbridge zones), and the depth applied is c·a_i. Amounts outside [0, u_max,i] (by more than
``action_tolerance``) raise ``ValueError`` unless ``IrrigationEnvConfig(clip_actions=True)``;
Stable-Baselines3 clips its Gaussian samples to the ``Box`` bounds itself.

Reward (one scalar): the band rewards of all zones, the fixed cost of an irrigation event and the
cost of the water actually applied,
``Σ_i α_la r^z_i − β_la R_u Σ_i c·a_i − β_ca R_c c`` (the amounts are charged only when applied,
since one agent chooses both). It is :func:`scmarl.envs.rewards.single_agent_reward` with
``charge="applied"`` (:data:`GYM_AMOUNT_CHARGE`); the multi-agent env's zone rewards, and the
centralized trainer's reward built from them, charge the prescribed a_i instead. The per-group
rewards of the multi-agent env and the diagnostics are in ``info``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces

from scmarl.envs.irrigation import DIAGNOSTICS_KEY, IrrigationEnv
from scmarl.envs.rewards import single_agent_reward
from scmarl.envs.weather_source import WeatherSource
from scmarl.field import Field
from scmarl.physics.units import MM_PER_M
from scmarl.settings.env import IrrigationEnvConfig

#: Registered id of the Gymnasium view.
GYM_ENV_ID = "scmarl/Irrigation-v0"
#: Loose finite bounds of the observation space: θ (with sensor noise) and the weather
#: features (ET0 mm, Kc, rain mm). They only declare the space; nothing is clipped.
OBS_THETA_BOUNDS = (-1.0, 2.0)
OBS_WEATHER_BOUNDS = (0.0, 1.0e4)
#: Action layouts of the Gymnasium view: a ``Dict`` (default) or one flat ``Box``.
ACTION_LAYOUTS = ("dict", "box")
#: The default action layout.
DEFAULT_ACTION_LAYOUT = "dict"
#: Box layout: the decision component at or above this value means irrigate (c = 1).
IRRIGATE_THRESHOLD = 0.5
#: What the view's reward charges R_u for (:func:`scmarl.envs.rewards.single_agent_reward`):
#: the applied c·a_i, not the prescribed a_i the multi-agent env's zone rewards charge.
GYM_AMOUNT_CHARGE = "applied"


def observation_box(env: IrrigationEnv, extra: int = 0) -> spaces.Box:
    """The flat float32 ``Box`` of a coordinator observation (plus ``extra`` values in [0, 1]).

    θ features get :data:`OBS_THETA_BOUNDS`, the weather features :data:`OBS_WEATHER_BOUNDS`
    (loose bounds that only declare the space; nothing is clipped). ``extra`` appends features
    in [0, 1] (the PettingZoo view's decision feature).

    Args:
        env: the multi-agent env whose coordinator observation is described.
        extra: number of [0, 1] features appended.

    Examples:
        >>> env = IrrigationEnv(config=IrrigationEnvConfig(episode_days=2), seed=0)
        >>> box = observation_box(env)
        >>> box.shape, float(box.low[0]), float(box.high[-1])
        ((66,), -1.0, 10000.0)
    """
    obs_spec = env.full_observation_spec[env.coordinator_group, "observation"]
    n_theta = env.observation_layout.coordinator_soil_size  # profiles, or θ_RZ per zone
    n_obs = int(obs_spec.shape[-1])
    low = np.full(n_obs + extra, OBS_WEATHER_BOUNDS[0], dtype=np.float32)
    high = np.full(n_obs + extra, OBS_WEATHER_BOUNDS[1], dtype=np.float32)
    low[:n_theta], high[:n_theta] = OBS_THETA_BOUNDS
    low[n_obs:], high[n_obs:] = 0.0, 1.0
    return spaces.Box(low, high, shape=(n_obs + extra,), dtype=np.float32)


class IrrigationGymEnv(gymnasium.Env):
    """One field, one agent, hybrid action (see the module docstring).

    Args:
        field: the field (default Lethbridge).
        config: the multi-agent env's config (rewards, noise, episode length).
        weather: weather source (default: the training sampler).
        dtype: physics dtype.
        action_layout: ``"dict"`` (``Discrete`` decision + ``Box`` amounts) or ``"box"`` (one
            ``Box`` of 1 + M values: decision, then amounts in m/day).

    Examples:
        >>> import gymnasium
        >>> import scmarl.envs
        >>> env = gymnasium.make("scmarl/Irrigation-v0", config=IrrigationEnvConfig(episode_days=2))
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, env.action_space["amounts"].shape
        ((66,), (3,))

        The box layout (Stable-Baselines3): decision first, then the amounts [m/day].

        >>> env = gymnasium.make("scmarl/Irrigation-v0", action_layout="box",
        ...                      config=IrrigationEnvConfig(episode_days=2))
        >>> env.action_space.shape, [round(float(h), 5) for h in env.action_space.high]
        ((4,), [1.0, 0.03184, 0.03184, 0.03184])
        >>> obs, info = env.reset(seed=0)
        >>> _, _, _, _, info = env.step(np.array([1.0, 0.01, 0.0, 0.02], dtype=np.float32))
        >>> info["irrigate"], info["diagnostics"]["irrigation_mm"].round(3).tolist()
        (1, [10.0, 0.0, 20.0])
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        field: Field | None = None,
        config: IrrigationEnvConfig | None = None,
        weather: WeatherSource | None = None,
        dtype: torch.dtype = torch.float64,
        action_layout: str = DEFAULT_ACTION_LAYOUT,
    ):
        super().__init__()
        if action_layout not in ACTION_LAYOUTS:
            raise ValueError(
                f"action_layout must be one of {ACTION_LAYOUTS}, got {action_layout!r}"
            )
        self.action_layout = action_layout
        self._env = IrrigationEnv(
            field, batch_size=1, config=config, weather=weather, dtype=dtype, seed=0
        )
        env = self._env
        self.observation_space = observation_box(env)
        u_max = env.u_max_m.to(torch.float32).numpy()
        if action_layout == "box":
            low = np.zeros(1 + u_max.size, dtype=np.float32)
            high = np.concatenate([np.ones(1, dtype=np.float32), u_max])
            self.action_space = spaces.Box(low, high, shape=low.shape, dtype=np.float32)
        else:
            self.action_space = spaces.Dict(
                {
                    "irrigate": spaces.Discrete(2),
                    "amounts": spaces.Box(
                        np.zeros_like(u_max), u_max, shape=u_max.shape, dtype=np.float32
                    ),
                }
            )
        self._td = None

    def decode_action(self, action) -> tuple[int, np.ndarray]:
        """The decision c ∈ {0, 1} and the M zone amounts [m/day] of an action of either layout.

        Examples:
            >>> env = IrrigationGymEnv(config=IrrigationEnvConfig(episode_days=2),
            ...                        action_layout="box")
            >>> c, amounts = env.decode_action(np.array([0.7, 0.01, 0.02, 0.0]))
            >>> c, amounts.tolist()
            (1, [0.01, 0.02, 0.0])
        """
        m = self._env.n_zones
        if self.action_layout == "box":
            flat = np.asarray(action, dtype=np.float64).reshape(-1)
            if flat.shape != (1 + m,):
                raise ValueError(f"a box action must have 1 + {m} values, got {flat.shape}")
            if not np.isfinite(flat[0]):
                raise ValueError(f"the decision component must be finite, got {flat[0]}")
            return int(flat[0] >= IRRIGATE_THRESHOLD), flat[1:]
        c = int(action["irrigate"])
        amounts = np.asarray(action["amounts"], dtype=np.float64).reshape(-1)
        if amounts.shape != (m,):
            raise ValueError(f"amounts must have {m} values, got {amounts.shape}")
        return c, amounts

    def _obs(self, td) -> np.ndarray:
        x = td[self._env.coordinator_group, "observation"].reshape(-1)
        return x.detach().cpu().numpy().astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.set_seed(int(seed))
        elif self._td is None:
            self._env.set_seed(int(self.np_random.integers(2**62)))
        self._td = self._env.reset()
        return self._obs(self._td), {}

    def step(self, action):
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        env = self._env
        c, amounts = self.decode_action(action)
        td = self._td.clone()
        td[env.coordinator_group, "action"] = torch.tensor([[c]], dtype=torch.int64)
        env.set_zone_actions(td, torch.tensor(amounts, dtype=env.observation_dtype).unsqueeze(0))
        td = env.step(td)
        nxt = td["next"]
        cfg = env.config
        diag = nxt[DIAGNOSTICS_KEY]
        rz_key = "theta_rz" if cfg.reward_theta == "observed" else "theta_rz_true"
        r_z = env.band_reward(diag[rz_key][0])
        # The depths the env applied (c·a_i, clamped); charge="applied" is this view's
        # documented reward, where the multi-agent env charges the prescribed a_i.
        applied_m = diag["irrigation_mm"][0] / MM_PER_M
        reward = single_agent_reward(
            r_z,
            applied_m,
            c,
            charge=GYM_AMOUNT_CHARGE,
            r_u=cfg.r_u,
            r_c=cfg.r_c,
            alpha_la=cfg.alpha_la,
            beta_la=cfg.beta_la,
            beta_ca=cfg.beta_ca,
        )
        info = {
            "irrigate": c,
            # One float per group; the stacked zone group (zone_layout="stacked") gives a list.
            "group_rewards": {
                g: (
                    nxt[g, "reward"].reshape(-1).tolist()
                    if env.group_size(g) > 1
                    else float(nxt[g, "reward"].reshape(-1)[0])
                )
                for g in (env.coordinator_group, *env.zone_groups)
            },
            "diagnostics": {k: v[0].cpu().numpy() for k, v in diag.items()},
        }
        self._td = nxt.clone()
        truncated = bool(nxt["truncated"].reshape(-1)[0])
        terminated = bool(nxt["terminated"].reshape(-1)[0])
        return self._obs(nxt), float(reward), terminated, truncated, info


def register_gym_env() -> None:
    """Register :data:`GYM_ENV_ID` with Gymnasium (idempotent)."""
    if GYM_ENV_ID not in gymnasium.registry:
        gymnasium.register(id=GYM_ENV_ID, entry_point="scmarl.envs.gym_view:IrrigationGymEnv")
