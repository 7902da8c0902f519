"""PettingZoo view of one field: a ``ParallelEnv`` with the coordinator and one agent per zone.

Laid out as PettingZoo's own environment modules: :func:`parallel_env` builds the parallel
environment (:class:`IrrigationParallelEnv`), :func:`raw_env` its AEC conversion and :func:`env`
the AEC conversion with PettingZoo's out-of-bounds and order-enforcing wrappers.

Agents (``possible_agents``): ``"coordinator"``, ``"zone_1"`` … ``"zone_M"`` (the multi-agent
env's group names, see :class:`~scmarl.envs.irrigation.IrrigationEnvConfig`).

* **coordinator**: observation the coordinator's observation of the TorchRL env (every zone's
  θ profile, ET0, Kc, rain: ``21·M + 3`` float32, 66 for the Lethbridge field); action
  ``Discrete(2)``, the decision c; reward α_ca Σ_i r^z_i − β_ca R_c c.
* **zone_i**: observation the zone's TorchRL observation (θ_i, ET0, Kc, rain: 24 values), then
  (with ``observe_decision``, the default) one value in {0, 1}: the decision c applied on the
  **previous day** (0 after a reset); action ``Box(0, u_max_i, (1,))``, the prescription a_i in
  **m/day** as in the TorchRL env; reward α_la r^z_i − β_la R_u a_i. The applied depth is c·a_i.

Which c a zone sees. In SCMARL (paper §4.1; docs/env.md, State augmentation) a local agent at
day t sees the c that is applied on day t: the TorchRL pipeline runs the coordinator first and
appends its decision inside the policy. A parallel API takes every agent's action at once, so
that decision is not known when the zones' observations are made; the view gives the zones the
last decision that *is* known, the previous day's. This is a difference to the TorchRL env's
in-policy augmentation (a policy trained there reads today's c at the same feature position).
To reproduce SCMARL exactly with this view, decide c first and pass it to the zone policies
yourself: ``state()`` (the coordinator's observation) is everything the coordinator sees.

Episodes end by truncation after ``episode_days`` days for every agent at once (nothing
terminates); then ``agents`` is empty until the next ``reset``. ``infos`` hold, per agent, the
day and, for the zones, the applied depth and the θ_RZ of the day [mm, m³/m³]. ``reset(seed=s)``
seeds the environment's generator (weather windows and noise); without a seed the first reset
draws one, later ones continue the stream. ``render`` is not implemented (no render modes).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces

try:
    from pettingzoo import ParallelEnv
    from pettingzoo.utils import conversions, wrappers
except ImportError as err:  # pragma: no cover - depends on the installed extras
    raise ImportError(
        "scmarl.envs.pettingzoo_view needs PettingZoo: pip install pettingzoo "
        "(part of scmarl's dev extra)"
    ) from err

from scmarl.envs.gym_view import observation_box
from scmarl.envs.irrigation import DIAGNOSTICS_KEY, IrrigationEnv
from scmarl.envs.weather_source import WeatherSource
from scmarl.field import Field
from scmarl.settings.env import IrrigationEnvConfig

#: ``metadata["name"]`` of the PettingZoo view.
PARALLEL_ENV_NAME = "scmarl_irrigation_v0"
#: Decision feature a zone sees before the first decision of an episode.
INITIAL_DECISION = 0
#: Range of seeds drawn for an unseeded first reset.
_SEED_HIGH = 2**62


class IrrigationParallelEnv(ParallelEnv):
    """One field as a PettingZoo ``ParallelEnv`` (see the module docstring).

    Args:
        field: the field (default Lethbridge).
        config: the TorchRL env's config (rewards, noise, episode length, group names).
        weather: weather source (default: the training sampler).
        dtype: physics dtype.
        observe_decision: append the previous day's decision c to every zone observation
            (default); false gives the zones the TorchRL observation alone (DMARL).
        render_mode: only ``None`` (no rendering).

    Examples:
        >>> from scmarl.physics.solver import SolverConfig
        >>> env = IrrigationParallelEnv(
        ...     config=IrrigationEnvConfig(episode_days=2, solver=SolverConfig(steps_per_day=2)))
        >>> obs, infos = env.reset(seed=0)
        >>> env.agents
        ['coordinator', 'zone_1', 'zone_2', 'zone_3']
        >>> obs["coordinator"].shape, obs["zone_1"].shape, env.action_space("zone_1")
        ((66,), (25,), Box(0.0, 0.03184, (1,), float32))
        >>> amount = np.array([0.01], np.float32)
        >>> actions = {"coordinator": 1, **{z: amount for z in env.zone_agents}}
        >>> obs, rewards, terminations, truncations, infos = env.step(actions)
        >>> float(obs["zone_1"][-1]), round(infos["zone_1"]["irrigation_mm"], 3)
        (1.0, 10.0)
        >>> obs, rewards, terminations, truncations, infos = env.step(actions)
        >>> all(truncations.values()), any(terminations.values()), env.agents
        (True, False, [])
    """

    metadata = {"render_modes": [], "name": PARALLEL_ENV_NAME, "is_parallelizable": True}

    def __init__(
        self,
        field: Field | None = None,
        config: IrrigationEnvConfig | None = None,
        weather: WeatherSource | None = None,
        dtype: torch.dtype = torch.float64,
        observe_decision: bool = True,
        render_mode: str | None = None,
    ):
        if render_mode is not None:
            raise ValueError(f"no render modes are supported, got render_mode={render_mode!r}")
        self.render_mode = render_mode
        self.observe_decision = bool(observe_decision)
        self._env = IrrigationEnv(
            field, batch_size=1, config=config, weather=weather, dtype=dtype, seed=0
        )
        env = self._env
        self.coordinator = env.coordinator_group
        self.zone_agents = tuple(env.zone_agents)
        self.possible_agents = [self.coordinator, *self.zone_agents]
        self.agents: list[str] = []
        self.state_space = observation_box(env)
        u_max = env.u_max_m.to(torch.float32).numpy()
        zone_obs = self._zone_observation_box(env)
        self.observation_spaces = {self.coordinator: self.state_space}
        self.action_spaces: dict[str, spaces.Space] = {self.coordinator: spaces.Discrete(2)}
        for i, z in enumerate(self.zone_agents):
            self.observation_spaces[z] = zone_obs
            high = u_max[i : i + 1]
            self.action_spaces[z] = spaces.Box(np.zeros_like(high), high, dtype=np.float32)
        self._td = None
        self._decision = INITIAL_DECISION
        self._seeded = False

    def _zone_observation_box(self, env: IrrigationEnv) -> spaces.Box:
        """A zone's observation: the coordinator bounds of one zone's θ, the weather, c."""
        full = observation_box(env)
        n, soil = env.n_nodes, env.observation_layout.coordinator_soil_size
        theta_lo, theta_hi = np.full(n, full.low[0]), np.full(n, full.high[0])
        low = np.concatenate([theta_lo, full.low[soil:]])  # θ profile, then the weather
        high = np.concatenate([theta_hi, full.high[soil:]])
        if self.observe_decision:
            low, high = np.append(low, 0.0), np.append(high, 1.0)
        low, high = low.astype(np.float32), high.astype(np.float32)
        return spaces.Box(low, high, shape=low.shape, dtype=np.float32)

    @property
    def torchrl_env(self) -> IrrigationEnv:
        """The underlying one-field :class:`IrrigationEnv`."""
        return self._env

    def observation_space(self, agent: str) -> spaces.Space:
        """The observation space of ``agent`` (the same object on every call)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        """The action space of ``agent`` (the same object on every call)."""
        return self.action_spaces[agent]

    def state(self) -> np.ndarray:
        """The global state: the coordinator's observation (every zone's θ and the weather)."""
        if self._td is None:
            raise RuntimeError("call reset() before state()")
        return self._coordinator_obs(self._td)

    # ------------------------------------------------------------------ observations
    def _coordinator_obs(self, td) -> np.ndarray:
        x = td[self.coordinator, "observation"].reshape(-1)
        return x.detach().cpu().numpy().astype(np.float32)

    def _observations(self, td) -> dict[str, np.ndarray]:
        zones = self._env.zone_values(td, "observation")[0].detach().cpu().numpy()  # [M, 24]
        if self.observe_decision:
            c = np.full((zones.shape[0], 1), float(self._decision), dtype=zones.dtype)
            zones = np.concatenate([zones, c], -1)
        out = {self.coordinator: self._coordinator_obs(td)}
        out.update({z: zones[i].astype(np.float32) for i, z in enumerate(self.zone_agents)})
        return out

    def _infos(self, td) -> dict[str, dict[str, Any]]:
        diag = td[DIAGNOSTICS_KEY]
        day = int(diag["day"].reshape(-1)[0])
        u = diag["irrigation_mm"][0].cpu().numpy()
        rz = diag["theta_rz"][0].cpu().numpy()
        out: dict[str, dict[str, Any]] = {self.coordinator: {"day": day}}
        for i, z in enumerate(self.zone_agents):
            out[z] = {"day": day, "irrigation_mm": float(u[i]), "theta_rz": float(rz[i])}
        return out

    # ------------------------------------------------------------------ API
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode; ``seed`` re-seeds the environment's generator."""
        if seed is not None:
            self._env.set_seed(int(seed))
        elif not self._seeded:
            self._env.set_seed(int(np.random.default_rng().integers(_SEED_HIGH)))
        self._seeded = True
        self._td = self._env.reset()
        self._decision = INITIAL_DECISION
        self.agents = list(self.possible_agents)
        return self._observations(self._td), self._infos(self._td)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Advance one day with every live agent's action (``agent → action``)."""
        if not self.agents:
            raise RuntimeError("the episode is over (or never started): call reset()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise KeyError(f"actions are missing for {missing}; every agent acts each day")
        env = self._env
        c = int(np.asarray(actions[self.coordinator]).reshape(-1)[0])
        amounts = [np.asarray(actions[z], dtype=np.float64).reshape(-1) for z in self.zone_agents]
        if any(a.shape != (1,) for a in amounts):
            shapes = [a.shape for a in amounts]
            raise ValueError(f"a zone action is one amount in m/day, got shapes {shapes}")
        td = self._td.clone()
        td[self.coordinator, "action"] = torch.tensor([[c]], dtype=torch.int64)
        a = torch.tensor(np.concatenate(amounts), dtype=env.observation_dtype).unsqueeze(0)
        env.set_zone_actions(td, a)
        nxt = env.step(td)["next"]
        self._td = nxt.clone()
        self._decision = c
        zone_r = env.zone_values(nxt, "reward").reshape(-1).tolist()
        rewards = {self.coordinator: float(nxt[self.coordinator, "reward"].reshape(-1)[0])}
        rewards.update({z: float(r) for z, r in zip(self.zone_agents, zone_r, strict=True)})
        truncated = bool(nxt["truncated"].reshape(-1)[0])
        terminated = bool(nxt["terminated"].reshape(-1)[0])
        terminations = dict.fromkeys(self.agents, terminated)
        truncations = dict.fromkeys(self.agents, truncated)
        obs, infos = self._observations(nxt), self._infos(nxt)
        if truncated or terminated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def render(self) -> None:
        """No rendering (``metadata["render_modes"]`` is empty)."""
        return None

    def close(self) -> None:
        """Nothing to release."""


def parallel_env(**kwargs) -> IrrigationParallelEnv:
    """The PettingZoo ``ParallelEnv`` (keyword arguments of :class:`IrrigationParallelEnv`).

    Examples:
        >>> from pettingzoo.test import parallel_api_test
        >>> env = parallel_env(config=IrrigationEnvConfig(episode_days=2))
        >>> parallel_api_test(env, num_cycles=3)
        Passed Parallel API test
    """
    return IrrigationParallelEnv(**kwargs)


def raw_env(**kwargs):
    """The AEC conversion of :func:`parallel_env` (agents act in turn, applied together).

    Examples:
        >>> aec = raw_env(config=IrrigationEnvConfig(episode_days=2))
        >>> aec.reset(seed=0)
        >>> aec.agent_selection
        'coordinator'
    """
    return conversions.parallel_to_aec(parallel_env(**kwargs))


def env(**kwargs):
    """:func:`raw_env` with PettingZoo's out-of-bounds and order-enforcing wrappers.

    Examples:
        >>> aec = env(config=IrrigationEnvConfig(episode_days=2))
        >>> aec.reset(seed=0)
        >>> aec.num_agents
        4
    """
    aec = raw_env(**kwargs)
    aec = wrappers.AssertOutOfBoundsWrapper(aec)
    return wrappers.OrderEnforcingWrapper(aec)
