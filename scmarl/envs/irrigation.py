"""The multi-group TorchRL irrigation environment (paper §4–§5; docs/env.md).

:class:`IrrigationEnv` simulates ``B`` independent fields of ``M`` management zones in lock-step:
every step is one day of all ``B × M`` Richards columns in a single solver call.

Groups (sub-tensordicts; names from :class:`IrrigationEnvConfig`):

* coordinator (batch ``[B, 1]``): ``observation`` ``[B, 1, 21·M + 3]`` = every zone's θ profile
  (zone 1 first, surface node first), then ET0 [mm], Kc, rain [mm]; ``action`` ``[B, 1]`` in
  {0, 1} (``Categorical(2)``); ``reward`` ``[B, 1, 1]`` = α_ca Σ_i r^z_i + β_ca(−R_c c).
* zone ``i`` (batch ``[B, 1]``): ``observation`` ``[B, 1, 21 + 3]`` = its θ profile, ET0, Kc,
  rain; ``action`` ``[B, 1, 1]`` = a_i in [0, u_max] **m/day** (``Bounded``); ``reward``
  ``[B, 1, 1]`` = α_la r^z_i + β_la(−R_u a_i). The applied irrigation is u_i = c·a_i.
* ``forecast_days=K`` appends the forecast ET0, Kc, rain of days t+1 … t+K to every
  observation (day-major after today's three values: ``3·(K + 1)`` weather features), noisy
  with the config's ``forecast_noise`` (:meth:`IrrigationEnv.forecast`);
  ``coordinator_inputs="root_zone"`` gives the coordinator θ_RZ per zone (of the observed
  profiles, today's rooting depth) instead of the profiles: ``[B, 1, M + 3·(K + 1)]``. The
  sizes are :attr:`IrrigationEnv.observation_layout`
  (:class:`~scmarl.envs.observations.ObservationLayout`).
* ``observation="belief"``: every θ profile the agents see (and a root-zone coordinator's
  θ_RZ) is the estimate of an EKF over each field's columns instead of the true state with
  output noise (see "Belief state" below); the shapes are the same.
* band reward r^z_i = −Q_lo|θ_RZ − ν_lo| below the band, −Q_hi|θ_RZ − ν_hi| above, 0 inside,
  with θ_RZ of the successor state.
* ``done`` / ``terminated`` / ``truncated``: at the root ``[B, 1]`` and in every group
  ``[B, 1, 1]`` (shaped like the group's reward, so plain GAE works). Episodes end by truncation
  after ``episode_days`` days; nothing terminates.
* reset keys (:attr:`IrrigationEnv.reset_keys`): ``(group, "_reset")`` per group, one per reward
  key, so ``RewardSum(in_keys=env.reward_keys, reset_keys=env.reset_keys)`` works; a partial
  reset may flag fields in the root ``"_reset"`` ``[B, 1]`` or in any group's mask.

Zone layouts (``IrrigationEnvConfig.zone_layout`` or the ``zone_layout`` argument):

* ``"groups"`` (default): one group per zone, as above.
* ``"stacked"``: the M zones form ONE group (``stacked_group``, default ``"zones"``) with an agent
  dimension, as in TorchRL's multi-agent examples: batch ``[B, M]``, ``observation``
  ``[B, M, 21 + 3]`` (row i = the features of ``zone_i`` in the groups layout, same order),
  ``action`` ``[B, M, 1]`` (``Bounded`` with a per-agent high u_max,i), ``reward`` and
  ``done`` / ``terminated`` / ``truncated`` ``[B, M, 1]``. The coordinator group, the root flags,
  the diagnostics and every number (physics, noise draws, rewards) are the same as in the
  groups layout for the same seed and actions. :meth:`IrrigationEnv.zone_values` and
  :meth:`IrrigationEnv.set_zone_actions` read / write per-zone entries in either layout.
* ``diagnostics`` (root, not seen by the agents), in the physics dtype: ``theta_rz`` ``[B, M]``
  (the θ_RZ the rewards used), ``theta_rz_true`` (noise-free), ``irrigation_mm`` (applied u_i),
  ``rain_mm``, ``et0_mm``, ``kc`` (true forcing of the day), the water balance ``infiltration``,
  ``runoff``, ``evaporation``, ``transpiration``, ``drainage``, ``storage_change``,
  ``balance_error`` [mm, ``[B, M]``] and ``day`` ``[B, 1]`` (days simulated in the episode).
  After a reset the balance terms and the forcing are 0 and θ_RZ is the initial state's.

State (``"state"``, root; in the observation spec, so rollouts carry it, and in the state spec,
so a step continues from the state it is given, as in torchrl's ``pendulum.py``):

* ``heads`` ``[B, M, N]`` (physics dtype): the nodal pressure heads of every column [m];
* ``day`` ``[B, 1]`` int64: days simulated in the episode (0 after a reset);
* ``weather_start`` ``[B, 1]`` int64: the column of the episode's first day in the field's weather
  window (day ``d`` of the episode uses column ``weather_start + d``);
* with ``observation="belief"`` also ``estimate`` ``[B, M, N]`` and ``estimate_cov``
  ``[B, M, N, N]`` (physics dtype): the belief filter's x̂ and P
  (:attr:`IrrigationEnv.state_entry_keys`).

A step reads the state of its input tensordict when it has one, otherwise the env's own last
state, so stepping a tensordict of an earlier day again branches from it (with the env's noise
draws and the weather windows drawn at the last reset). ``env.reset(td, set_state=True)`` starts
the episodes (or the fields flagged by a ``"_reset"`` mask) from ``td``'s state instead of the
field's initial heads, keeping the weather windows (drawn first when there are none). The
dynamics of a day are :class:`~scmarl.dynamics.FieldDynamics`, the same step function as the
season's actual field, the EKF, the horizon rollouts and the MPC's physics model.

Noise (all switchable in the config): process noise N(0, 0.0002²) on every head after each day
(after the balance has been recorded); output noise N(0, 0.0005²) on the θ the agents see; the
agents see the weather source's noisy ET0/Kc/rain while the solver uses the true values; the
forecast days (``forecast_days``) carry the evaluation's per-lead forecast noise
(``forecast_noise``, :class:`~scmarl.settings.weather.ForecastNoise`; ``None`` switches it off).

Which θ_RZ the rewards use: by default the *observed* successor profile ``y⁺ = θ(x⁺) + v``
(paper eq. (2): the reward is computed from y⁺, which carries the output noise), set
``reward_theta="true"`` for the noise-free one. Both are in the diagnostics. This holds for
``observation="belief"`` too: the rewards are of the true state, never of the estimate.

Belief state (``observation="belief"``; docs/env.md, Belief-state observations): each field
carries the evaluation's EKF (:func:`~scmarl.estimation.ekf.ekf_predict`,
:func:`~scmarl.estimation.ekf.ekf_update`: :class:`~scmarl.estimation.ekf.ZoneEKF`'s steps,
batched over the B × M columns). At reset the estimate is ``belief_initial_head_factor`` (1.05)
× the true initial heads, clipped, with P = p0·I; each step predicts it with the day's
*observed* weather and the applied irrigation (its columns share the true columns' solver call,
with their Jacobian), then updates it with the sensor reading of the true successor state: the
top-25-cm mean θ plus N(0, σ²) (``belief_sensor``, σ = 0.0008), drawn from a second generator
of the env, so the true state, its noise and the rewards are those of ``observation="state"``
for the same seed and actions. The agents see θ(x̂) (no output noise: the estimate is what they
see in the season). The estimate ``x̂`` and its covariance ``P`` are state entries
(``estimate`` ``[B, M, N]``, ``estimate_cov`` ``[B, M, N, N]``), and the diagnostics gain
``theta_rz_estimate`` (θ_RZ of x̂) and ``sensor_theta`` (the day's reading, 0 after a reset).

Dtypes: the physics (heads, solver, diagnostics) run in ``dtype`` (float64 by default, as the
solver's mass balance needs); observations, actions and rewards are in ``observation_dtype``
(float32 by default, what the networks use).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from scmarl.dynamics import FieldDynamics
from scmarl.envs.group_reset import GroupResetMixin
from scmarl.envs.layout import ZoneLayout
from scmarl.envs.observations import (
    WEATHER_FEATURES,
    ObservationLayout,
    forecast_features,
    group_observations,
)
from scmarl.envs.rewards import band_reward, coordinator_reward, zone_reward
from scmarl.envs.weather_source import WeatherSource, weather_columns
from scmarl.estimation.ekf import (
    ekf_clip,
    ekf_initial_covariance,
    ekf_predict,
    ekf_update,
)
from scmarl.estimation.sensor import SoilMoistureSensor
from scmarl.field import Field
from scmarl.physics.solver import DailyForcing, DayResult, RichardsSolver, WaterBalance
from scmarl.physics.units import MM_PER_M
from scmarl.rng import randn
from scmarl.settings.env import IrrigationEnvConfig
from scmarl.weather.forecast import Forecast, forecast_weather
from scmarl.weather.sampler import SamplerConfig, TrainingWeatherSampler, WeatherBatch

#: Root key of the diagnostics sub-tensordict.
DIAGNOSTICS_KEY = "diagnostics"
#: Water-balance diagnostics [mm], in :class:`~scmarl.physics.solver.WaterBalance` order.
BALANCE_KEYS = WaterBalance._fields
#: Root key of the env's state (heads, day, weather position): observed and fed back each step.
STATE_KEY = "state"
#: Entries of the state sub-tensordict (see :class:`IrrigationEnv`).
STATE_KEYS = ("heads", "day", "weather_start")
#: The belief filter's entries of the state (``observation="belief"``): x̂ and P.
BELIEF_STATE_KEYS = ("estimate", "estimate_cov")
#: The diagnostics ``observation="belief"`` adds: θ_RZ of the estimate, the sensor reading.
BELIEF_DIAGNOSTICS = ("theta_rz_estimate", "sensor_theta")
#: Entropy word that separates the sensor-noise generator's seed from the env's seed.
SENSOR_STREAM = 1


def _check_real_action(key: tuple[str, str], value) -> None:
    """Refuse an action that is not a tensor of real numbers (a complex tensor would lose its
    imaginary part in the cast to the physics dtype)."""
    if not isinstance(value, Tensor):
        raise ValueError(f"{key} must be a tensor, got {type(value).__name__}")
    if value.is_complex():
        raise ValueError(f"{key} must hold real numbers, got dtype {value.dtype}")


class IrrigationEnv(GroupResetMixin, EnvBase):
    """B fields of M management zones: a coordinator group and M zone groups, or one stacked.

    See the module docstring for the keys, shapes, state and noise. The state (heads, day,
    weather position) is in the tensordict: a step continues from the state it is given, and
    ``reset(td, set_state=True)`` starts from one. The weather windows are drawn at reset and
    kept in the env; the env is batch-locked.

    Args:
        field: the field (default :meth:`~scmarl.field.Field.lethbridge`).
        batch_size: number of independent fields B simulated together.
        config: rewards, noise, episode length, group names, solver settings.
        weather: weather source (default: a
            :class:`~scmarl.weather.sampler.TrainingWeatherSampler` with windows of
            ``episode_days + forecast_days`` days); for evaluation a
            :class:`~scmarl.envs.weather_source.FixedWeatherSource`.
        device: device of the physics and of every tensor in the tensordicts.
        dtype: floating dtype of the physics and diagnostics (float64 by default).
        observation_dtype: dtype of observations, actions and rewards (float32 by default).
        seed: seed of the env's own ``torch.Generator`` (default: drawn from torch's global RNG).
        zone_layout: ``"groups"`` or ``"stacked"``; overrides ``config.zone_layout`` when given.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> from scmarl.envs import FixedWeatherSource
        >>> src = FixedWeatherSource.from_arrays([0.0] * 4, [5.0] * 4, [1.0] * 4)
        >>> env = IrrigationEnv(batch_size=2, weather=src, seed=0,
        ...                     config=IrrigationEnvConfig(episode_days=3))
        >>> check_env_specs(env, seed=0)
        >>> td = env.rollout(3)
        >>> td["coordinator", "observation"].shape, td["zone_1", "observation"].shape
        (torch.Size([2, 3, 1, 66]), torch.Size([2, 3, 1, 24]))
        >>> td["next", "zone_1", "reward"].shape, bool(td["next", "truncated"][:, -1].all())
        (torch.Size([2, 3, 1, 1]), True)

        The stacked layout: one zone group with an agent dimension.

        >>> env = IrrigationEnv(batch_size=2, weather=src, seed=0, zone_layout="stacked",
        ...                     config=IrrigationEnvConfig(episode_days=3))
        >>> check_env_specs(env, seed=0)
        >>> td = env.rollout(3)
        >>> env.zone_groups, td["zones", "observation"].shape, td["zones", "action"].shape
        (('zones',), torch.Size([2, 3, 3, 24]), torch.Size([2, 3, 3, 1]))
        >>> td["next", "zones", "reward"].shape, td["next", "zones", "done"].shape
        (torch.Size([2, 3, 3, 1]), torch.Size([2, 3, 3, 1]))

        Branch from a state: step day 1 again with other actions, or start from a given state.

        >>> day1 = td[:, 1].exclude("next")
        >>> _ = day1["coordinator", "action"].fill_(1)
        >>> dry = env.step(env.set_zone_actions(day1.clone(), torch.zeros(2, 3)))
        >>> wet = env.step(env.set_zone_actions(day1.clone(), torch.full((2, 3), 0.02)))
        >>> wet["next", "state", "day"].flatten().tolist(), bool(
        ...     (wet["next", "state", "heads"] > dry["next", "state", "heads"]).any())
        ([2, 2], True)
        >>> start = env.reset(day1.clone(), set_state=True)
        >>> bool((start["state", "heads"] == day1["state", "heads"]).all())
        True
    """

    batch_locked = True

    def __init__(
        self,
        field: Field | None = None,
        batch_size: int | Sequence[int] = 1,
        config: IrrigationEnvConfig | None = None,
        weather: WeatherSource | None = None,
        device: torch.device | str | None = "cpu",
        dtype: torch.dtype = torch.float64,
        observation_dtype: torch.dtype = torch.float32,
        seed: int | None = None,
        zone_layout: str | None = None,
    ):
        bs = (batch_size,) if isinstance(batch_size, int) else tuple(batch_size)
        if len(bs) != 1 or int(bs[0]) != bs[0] or bs[0] < 1:
            raise ValueError(f"batch_size must be one positive integer, got {batch_size}")
        if not (dtype.is_floating_point and observation_dtype.is_floating_point):
            raise ValueError("dtype and observation_dtype must be floating dtypes")
        super().__init__(device=device, batch_size=torch.Size(bs))
        self.field = field or Field.lethbridge()
        config = config or IrrigationEnvConfig()
        if zone_layout is not None and zone_layout != config.zone_layout:
            config = dataclasses.replace(config, zone_layout=zone_layout)
        self.config = config
        self.dtype, self.observation_dtype = dtype, observation_dtype
        cfg = self.config
        #: How the zones map onto groups: read by the agents, losses and metrics.
        self.layout = ZoneLayout.from_config(cfg, self.field.n_zones)
        self.coordinator_group = self.layout.coordinator_group
        self.zone_layout = self.layout.kind
        self.zone_groups = self.layout.zone_groups
        self.zone_agents = self.layout.zone_agents
        #: The observation sizes (forecast days, coordinator inputs): read by the scaling.
        self.observation_layout = ObservationLayout.from_config(
            cfg, self.field.n_zones, self.field.grid.n_nodes
        )
        if weather is None:
            # K forecast days need K more days in the window (so the forecast is never padded).
            window = cfg.episode_days + cfg.forecast_days
            weather = TrainingWeatherSampler(SamplerConfig(window_days=window), dtype=dtype)
        if not callable(getattr(weather, "sample", None)):
            raise ValueError("weather must provide sample(batch_size, generator) -> WeatherBatch")
        cols = weather_columns(weather)
        if cols is not None and cols < cfg.episode_days + 1:
            raise ValueError(
                f"the weather source gives {cols} days but an episode of {cfg.episode_days} days "
                f"needs {cfg.episode_days + 1} (one look-ahead day)"
            )
        self.weather = weather
        dev = self.device
        # The one step function of the field (also the season's, the EKF's and the rollouts').
        self.dynamics = FieldDynamics(self.field, cfg.solver, dtype=dtype, device=dev)
        self._nu_lo, self._nu_hi = self.field.band(dtype, dev)
        _, u_max_mm = self.field.irrigation_bounds_mm(dtype, dev)
        self._u_max_m = u_max_mm / MM_PER_M
        self._h0 = self.field.initial_heads(dtype, dev)
        #: Whether the agents see the belief filter's estimate (``observation="belief"``).
        self.belief = cfg.observation == "belief"
        #: The entries of the ``"state"`` sub-tensordict (the belief filter's too, if any).
        self.state_entry_keys = STATE_KEYS + (BELIEF_STATE_KEYS if self.belief else ())
        # The evaluation's sensor (top-25-cm mean θ + noise): the belief filter's H.
        self._sensor = (
            SoilMoistureSensor(self.field, cfg.belief_sensor, dtype=dtype, device=dev)
            if self.belief
            else None
        )
        self._make_specs()
        self._init_state()
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    @property
    def n_zones(self) -> int:
        return self.field.n_zones

    @property
    def n_nodes(self) -> int:
        return self.field.grid.n_nodes

    @property
    def stacked(self) -> bool:
        """Whether the zones form one group with an agent dimension (``"stacked"`` layout)."""
        return self.layout.stacked

    # ------------------------------------------------------------------ read-only state
    @property
    def u_max_m(self) -> Tensor:
        """Largest irrigation amount of each zone, ``[M]`` m/day (a copy; env dtype and device).

        It is the ``high`` bound of the zone action specs (cast to ``observation_dtype``).

        Examples:
            >>> env = IrrigationEnv(config=IrrigationEnvConfig(episode_days=2), seed=0)
            >>> env.u_max_m.shape, env.u_max_m.dtype
            (torch.Size([3]), torch.float64)
        """
        return self._u_max_m.clone()

    @property
    def heads(self) -> Tensor:
        """Current nodal pressure heads of every column, ``[B, M, N]`` m (a copy)."""
        return self._heads.clone()

    @property
    def day(self) -> Tensor:
        """Current day of each field's episode, ``[B]`` int64 (0 after a reset; a copy)."""
        return self._day.clone()

    @property
    def estimate(self) -> Tensor:
        """The belief filter's current estimate x̂ ``[B, M, N]`` m (``observation="belief"``;
        a copy).

        Examples:
            >>> env = IrrigationEnv(seed=0, config=IrrigationEnvConfig(
            ...     episode_days=2, observation="belief"))
            >>> td = env.reset()
            >>> bool(torch.equal(env.estimate, 1.05 * td["state", "heads"]))
            True
        """
        if not self.belief:
            raise AttributeError("the env has no belief filter: pass observation='belief'")
        return self._est_x.clone()

    @property
    def estimate_cov(self) -> Tensor:
        """The belief filter's covariance P ``[B, M, N, N]`` m² (``observation="belief"``; a
        copy)."""
        if not self.belief:
            raise AttributeError("the env has no belief filter: pass observation='belief'")
        return self._est_p.clone()

    @property
    def solver(self) -> RichardsSolver:
        """The Richards solver of :attr:`dynamics`."""
        return self.dynamics.solver

    @property
    def soil_parameters(self):
        """The zones' :class:`~scmarl.physics.hydraulics.SoilParameters`, as the solver takes
        them (env dtype and device; shared with the env: do not modify in place)."""
        return self.dynamics.soil

    @property
    def stress_parameters(self):
        """The zones' :class:`~scmarl.physics.uptake.StressParameters`, as the solver takes
        them (env dtype and device; shared with the env: do not modify in place)."""
        return self.dynamics.stress

    def weather_at(self, key: str, day: Tensor | None = None) -> Tensor:
        """Weather ``key`` of each field's episode window on ``day`` (default: the current
        day), ``[B]`` in the env dtype.

        ``key`` is one of ``rain_mm``, ``et0_mm``, ``kc``, ``rooting_depth_m``,
        ``canopy_fraction`` (true values) or ``obs_rain_mm``, ``obs_et0_mm``, ``obs_kc`` (what
        the agents observe). The windows are drawn at reset, so call it after :meth:`reset`.

        Examples:
            >>> env = IrrigationEnv(config=IrrigationEnvConfig(episode_days=2), seed=0)
            >>> _ = env.reset()
            >>> env.weather_at("rooting_depth_m").shape
            torch.Size([1])
        """
        if self._weather is None:
            raise RuntimeError("the weather windows are drawn at reset; call reset() first")
        if key not in self._weather:
            raise KeyError(f"unknown weather key {key!r}; the env has {tuple(self._weather)}")
        return self._weather_at(key, self._start, self._day if day is None else day)

    @property
    def group_map(self) -> dict[str, list[str]]:
        """Group name → agent names (one agent per group, or the M zones of the stacked group)."""
        return self.layout.group_map

    def group_size(self, group: str) -> int:
        """Agents in ``group`` (its agent dimension): M for the stacked zone group, else 1.

        Examples:
            >>> env = IrrigationEnv(config=IrrigationEnvConfig(episode_days=2), seed=0,
            ...                     zone_layout="stacked")
            >>> env.group_size("zones"), env.group_size("coordinator")
            (3, 1)
        """
        if group not in self.layout.groups:
            raise KeyError(f"unknown group {group!r}; the env has {self.layout.groups}")
        return self.layout.group_size(group)

    def zone_values(self, tensordict: TensorDictBase, key: str) -> Tensor:
        """A per-zone entry of every zone group, stacked: ``[*batch, M, *feature]``.

        Reads ``(zone_i, key)`` ``[*batch, 1, *feature]`` of each group and concatenates them
        along the agent dimension (groups layout), or returns ``(zones, key)`` (stacked), so
        callers need not know the layout. For successor entries pass ``tensordict["next"]``.

        Args:
            tensordict: a tensordict of this env (any batch shape) holding the zone groups.
            key: the entry inside each zone group, e.g. ``"observation"`` or ``"reward"``.

        Examples:
            >>> env = IrrigationEnv(batch_size=2, seed=0,
            ...                     config=IrrigationEnvConfig(episode_days=2))
            >>> env.zone_values(env.reset(), "observation").shape
            torch.Size([2, 3, 24])
        """
        return self.layout.read(tensordict, key)

    def set_zone_actions(self, tensordict: TensorDictBase, amounts: Tensor) -> TensorDictBase:
        """Write the zone amounts ``[*batch, M]`` [m/day] into the layout's action keys.

        Examples:
            >>> env = IrrigationEnv(batch_size=2, seed=0, zone_layout="stacked",
            ...                     config=IrrigationEnvConfig(episode_days=2))
            >>> td = env.set_zone_actions(env.reset(), torch.full((2, 3), 0.01))
            >>> td["zones", "action"].shape
            torch.Size([2, 3, 1])
        """
        amounts = torch.as_tensor(amounts, device=self.device).to(self.observation_dtype)
        if amounts.shape[-1] != self.n_zones:
            raise ValueError(
                f"amounts must be [*batch, {self.n_zones}] (one per zone), got "
                f"{tuple(amounts.shape)}"
            )
        return self.layout.write(tensordict, "action", amounts.unsqueeze(-1))

    def _make_specs(self) -> None:
        """Declare every spec (unbatched; EnvBase adds the batch dimension)."""
        m, n = self.n_zones, self.n_nodes
        lay = self.observation_layout
        odt, dev = self.observation_dtype, self.device
        groups = (self.coordinator_group, *self.zone_groups)

        def group(g: str, **specs) -> Composite:
            return Composite(specs, shape=(self.group_size(g),), device=dev)

        cg = self.coordinator_group
        size = lay.coordinator_size
        obs = {cg: group(cg, observation=Unbounded((1, size), dtype=odt, device=dev))}
        for g in self.zone_groups:
            k = self.group_size(g)
            obs[g] = group(g, observation=Unbounded((k, lay.zone_size), dtype=odt, device=dev))
        pdt = self.dtype
        diag = {k: Unbounded((m,), dtype=pdt, device=dev) for k in BALANCE_KEYS}
        for k in ("theta_rz", "theta_rz_true", "irrigation_mm", "rain_mm", "et0_mm", "kc"):
            diag[k] = Unbounded((m,), dtype=pdt, device=dev)
        if self.belief:
            for k in BELIEF_DIAGNOSTICS:
                diag[k] = Unbounded((m,), dtype=pdt, device=dev)
        diag["day"] = Unbounded((1,), dtype=torch.int64, device=dev)
        obs[DIAGNOSTICS_KEY] = Composite(diag, device=dev)
        # The state is observed (so rollouts carry it) and fed back (so a step continues from
        # the state it is given), as in torchrl's pendulum.
        state = Composite(
            heads=Unbounded((m, n), dtype=pdt, device=dev),
            day=Bounded(0, self.config.episode_days, shape=(1,), dtype=torch.int64, device=dev),
            weather_start=Unbounded((1,), dtype=torch.int64, device=dev),
            device=dev,
        )
        if self.belief:  # the filter's x̂ and P: a step continues from the estimate it is given
            state["estimate"] = Unbounded((m, n), dtype=pdt, device=dev)
            state["estimate_cov"] = Unbounded((m, n, n), dtype=pdt, device=dev)
        obs[STATE_KEY] = state
        self.full_observation_spec_unbatched = Composite(obs, device=dev)

        act = {cg: group(cg, action=Categorical(2, shape=(1,), dtype=torch.int64, device=dev))}
        high = self._u_max_m.to(odt)
        for g, h in self.layout.split(high).items():
            k = self.group_size(g)
            if self.layout.is_stacked_group(g):  # a per-agent bound [M, 1]
                low, h = torch.zeros(k, 1, dtype=odt, device=dev), h.reshape(k, 1)
            else:
                low, h = 0.0, h[0]
            act[g] = group(g, action=Bounded(low, h, shape=(k, 1), dtype=odt, device=dev))
        self.full_action_spec_unbatched = Composite(act, device=dev)

        rew = {
            g: group(g, reward=Unbounded((self.group_size(g), 1), dtype=odt, device=dev))
            for g in groups
        }
        self.full_reward_spec_unbatched = Composite(rew, device=dev)

        def flags(shape) -> dict:
            return {
                k: Categorical(2, shape=shape, dtype=torch.bool, device=dev)
                for k in ("done", "terminated", "truncated")
            }

        done = flags((1,))
        for g in groups:
            done[g] = group(g, **flags((self.group_size(g), 1)))
        self.full_done_spec_unbatched = Composite(done, device=dev)
        self.full_state_spec_unbatched = Composite({STATE_KEY: state.clone()}, device=dev)

    # ------------------------------------------------------------------ state
    def _init_state(self) -> None:
        b, m, n = self.batch_size[0], self.n_zones, self.n_nodes
        z = {"dtype": self.dtype, "device": self.device}
        self._heads = self._h0.expand(b, m, n).clone()
        self._theta_obs = torch.zeros(b, m, n, **z)
        self._theta_rz = torch.zeros(b, m, **z)
        self._theta_rz_true = torch.zeros(b, m, **z)
        self._day = torch.zeros(b, dtype=torch.int64, device=self.device)
        self._start = torch.zeros(b, dtype=torch.int64, device=self.device)
        self._weather: dict[str, Tensor] | None = None
        if self.belief:
            self._est_x = ekf_clip(
                self.config.belief_initial_head_factor * self._heads, self.config.belief_ekf
            )
            self._est_p = ekf_initial_covariance(self.config.belief_ekf, (b, m), n, **z)
            self._sensor_theta = torch.zeros(b, m, **z)

    def _set_seed(self, seed: int | None) -> None:
        """Re-seed the env's generator (weather draws, noise, perturbations)."""
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self._generator = torch.Generator().manual_seed(int(seed))
        if self.belief:  # the sensor noise: its own stream, so the rest draws as without it
            entropy = [int(seed) % 2**63, SENSOR_STREAM]
            word = np.random.SeedSequence(entropy).generate_state(1, dtype=np.uint64)[0]
            self._sensor_generator = torch.Generator().manual_seed(int(word) % 2**63)

    def get_rng_state(self) -> Tensor:
        """State of the env's own generator (weather windows, noise, perturbations), a uint8
        tensor as :meth:`torch.Generator.get_state` gives it; checkpoints store it. With
        ``observation="belief"`` the sensor-noise generator's state follows it in the same
        tensor (the two states concatenated).

        Examples:
            >>> env = IrrigationEnv(config=IrrigationEnvConfig(episode_days=2), seed=0)
            >>> state = env.get_rng_state()
            >>> a = env.reset()["coordinator", "observation"]
            >>> env.set_rng_state(state)
            >>> bool((env.reset()["coordinator", "observation"] == a).all())
            True
        """
        if self.belief:
            return torch.cat([self._generator.get_state(), self._sensor_generator.get_state()])
        return self._generator.get_state()

    def set_rng_state(self, state: Tensor) -> None:
        """Restore the env's generator to ``state``, a uint8 tensor of :meth:`get_rng_state`;
        the draws that follow are those that followed when the state was taken."""
        if self.belief:
            n = int(self._generator.get_state().numel())
            if state.numel() != n + int(self._sensor_generator.get_state().numel()):
                raise ValueError(
                    "an env with observation='belief' has two generators: pass the state its "
                    f"get_rng_state() gave ({2 * n} bytes), got {state.numel()}"
                )
            self._generator.set_state(state[:n].clone())
            self._sensor_generator.set_state(state[n:].clone())
            return
        self._generator.set_state(state)

    def _randn(self, *shape: int) -> Tensor:
        """N(0, 1) draws from the env's CPU generator, moved to the env's device and dtype."""
        return randn(shape, self._generator).to(device=self.device, dtype=self.dtype)

    def _draw_weather(self, k: int) -> dict[str, Tensor]:
        batch = self.weather.sample(k, self._generator)
        if not isinstance(batch, WeatherBatch):
            raise ValueError(
                f"the weather source returned {type(batch).__name__}, not WeatherBatch"
            )
        need = self.config.episode_days + 1
        keys = (
            "rain_mm",
            "et0_mm",
            "kc",
            "rooting_depth_m",
            "canopy_fraction",
            "obs_rain_mm",
            "obs_et0_mm",
            "obs_kc",
        )
        out = {}
        for key in keys:
            t = getattr(batch, key).to(device=self.device, dtype=self.dtype)
            if t.dim() != 2 or t.shape[0] != k or t.shape[1] < need:
                raise ValueError(f"weather {key} must be [{k}, >= {need}], got {tuple(t.shape)}")
            if not bool(torch.isfinite(t).all()):
                raise ValueError(f"weather {key} holds non-finite values")
            out[key] = t
        if self.config.observe_true_weather:
            for key in ("rain_mm", "et0_mm", "kc"):
                out["obs_" + key] = out[key]
        return out

    # ------------------------------------------------------------------ helpers
    def _weather_at(
        self, key: str, start: Tensor, day: Tensor, rows: Tensor | None = None
    ) -> Tensor:
        """Weather ``key`` on day ``day`` of windows starting at ``start`` (``[B']`` each, for
        the fields ``rows``, default all)."""
        data = self._weather[key] if rows is None else self._weather[key][rows]
        return data.gather(1, (start + day).unsqueeze(-1)).squeeze(-1)

    def _observe_theta(self, heads: Tensor) -> tuple[Tensor, Tensor]:
        theta = self.dynamics.theta(heads)
        std = self.config.output_noise_std
        obs = theta + std * self._randn(*theta.shape) if std > 0 else theta
        return theta, obs

    def _observations(self) -> dict:
        """Group observations of the current state (all fields), as ``{group: {key: value}}``."""
        # The one layout shared with the RL scheduler (scmarl.envs.observations).
        wx = {k: self._weather_at("obs_" + k, self._start, self._day) for k in WEATHER_FEATURES}
        lay = self.observation_layout
        # What the agents see of the soil: the true θ with output noise, or the estimate's θ.
        seen = self.dynamics.theta(self._est_x) if self.belief else self._theta_obs
        theta_rz = None
        if lay.root_zone:  # θ_RZ of the observed profiles with today's rooting depth
            zr = self._weather_at("rooting_depth_m", self._start, self._day)
            theta_rz = self.dynamics.root_zone(seen, zr)
        obs = group_observations(
            seen,
            wx["et0_mm"],
            wx["kc"],
            wx["rain_mm"],
            coordinator_group=self.coordinator_group,
            zone_groups=self.zone_groups,
            zone_layout=self.zone_layout,
            dtype=self.observation_dtype,
            forecast=self.forecast() if lay.forecast_days else None,
            coordinator_inputs=lay.coordinator_inputs,
            theta_rz=theta_rz,
        )
        return {g: {"observation": o} for g, o in obs.items()}

    def forecast(self, noise: bool = True) -> dict[str, Tensor]:
        """The forecast of the K = ``forecast_days`` days after each field's current day.

        Issued on the current day t from the window's *true* weather: lead j (day t+j,
        j = 1 … K) carries the config's :class:`~scmarl.settings.weather.ForecastNoise` at
        lead j (std (j + 1)·σ, the evaluation's forecast model,
        :func:`~scmarl.weather.forecast.forecast_weather`), drawn afresh from the env's
        generator at every call (each day's forecast is a new issue). Days past the window's
        last column repeat the forecast of that column (persistence,
        :func:`~scmarl.envs.observations.forecast_features`). With ``noise=False`` or
        ``forecast_noise=None`` it is the true weather (padded alike) and draws nothing.

        Returns:
            ``{"et0_mm", "kc", "rain_mm"}`` → ``[B, K]`` in the env dtype.

        Examples:
            >>> from scmarl.envs import FixedWeatherSource
            >>> src = FixedWeatherSource.from_arrays([0.0, 1.0, 2.0, 3.0], [5.0] * 4, [1.0] * 4)
            >>> env = IrrigationEnv(weather=src, seed=0, config=IrrigationEnvConfig(
            ...     episode_days=3, forecast_days=2, forecast_noise=None))
            >>> _ = env.reset()
            >>> env.forecast()["rain_mm"].tolist()
            [[1.0, 2.0]]
        """
        if self._weather is None:
            raise RuntimeError("the weather windows are drawn at reset; call reset() first")
        k = int(self.config.forecast_days)
        ncol = self._weather["rain_mm"].shape[1]
        col = self._start + self._day  # [B] today's column
        leads = torch.arange(k + 1, device=self.device)
        index = (col.unsqueeze(-1) + leads).clamp(max=ncol - 1)  # [B, K + 1], lead 0 = today
        true = {key: self._weather[key].gather(1, index) for key in ("rain_mm", "et0_mm", "kc")}
        fc_noise = self.config.forecast_noise
        if noise and fc_noise is not None and k > 0:
            fc = forecast_weather(
                true["rain_mm"],
                true["et0_mm"],
                0,
                k + 1,
                kc=true["kc"],
                noise=fc_noise,
                generator=self._generator,
            )
        else:
            fc = Forecast(true["rain_mm"], true["et0_mm"], true["kc"], None, leads)
        return forecast_features(fc, k, available=ncol - 1 - col)

    def _flags(self, truncated: Tensor) -> dict:
        """Root and per-group done/terminated/truncated from a ``[B]`` truncation mask."""
        tr = truncated.reshape(-1, 1)
        false = torch.zeros_like(tr)
        out = {"done": tr.clone(), "terminated": false.clone(), "truncated": tr.clone()}
        b = tr.shape[0]
        for g in (self.coordinator_group, *self.zone_groups):
            shape = (b, self.group_size(g), 1)
            out[g] = {
                "done": tr.unsqueeze(-1).expand(shape).clone(),
                "terminated": false.unsqueeze(-1).expand(shape).clone(),
                "truncated": tr.unsqueeze(-1).expand(shape).clone(),
            }
        return out

    def band_reward(self, theta_rz: Tensor) -> Tensor:
        """The band reward r^z of θ_RZ ``[..., M]`` with this env's bands and Q weights.

        :func:`scmarl.envs.rewards.band_reward` with the field's ν_lo, ν_hi and the config's
        Q_lo, Q_hi (what the zone and coordinator rewards are made of).

        Examples:
            >>> env = IrrigationEnv(config=IrrigationEnvConfig(episode_days=2), seed=0)
            >>> lo, hi = env.field.band(torch.float64)
            >>> env.band_reward((lo + hi) / 2).tolist()
            [0.0, 0.0, 0.0]
        """
        cfg = self.config
        return band_reward(theta_rz, self._nu_lo, self._nu_hi, q_lo=cfg.q_lo, q_hi=cfg.q_hi)

    # ------------------------------------------------------------------ reset / step
    _supports_set_state = True

    def _resolve_set_state(self, set_state, tensordict, select_reset_only):
        # torchrl 0.14 honours a state found in a reset tensordict when set_state is not given
        # (with a FutureWarning); this env follows 0.15's rule already: only set_state=True
        # does, so a tensordict of the last step with a "_reset" mask gives a fresh episode.
        return super()._resolve_set_state(bool(set_state), tensordict, select_reset_only)

    def _spare_days(self) -> int:
        """Latest start of an episode in the current weather windows (0: only the first day).

        With K forecast days the K days after the episode's last one are kept for its forecast
        (never below 0: a window too short for them pads the forecast instead).
        """
        spare = self._weather["rain_mm"].shape[1] - 1 - self.config.episode_days
        k = self.config.forecast_days
        return max(spare - k, 0) if k else spare

    def _given_state(self, tensordict: TensorDictBase | None) -> tuple[Tensor, ...] | None:
        """``(heads [B, M, N], day [B], start [B])`` from ``tensordict``'s state entries, or
        ``None`` when it has none; ``ValueError`` for a partial or malformed state. With
        ``observation="belief"`` the filter's ``(estimate [B, M, N], estimate_cov
        [B, M, N, N])`` follow."""
        if tensordict is None:
            return None
        keys = self.state_entry_keys
        found = [tensordict.get((STATE_KEY, k), None) for k in keys]
        if all(v is None for v in found):
            return None
        if any(v is None for v in found):
            missing = [(STATE_KEY, k) for k, v in zip(keys, found, strict=True) if v is None]
            raise KeyError(f"the state is given in part only: missing {missing}")
        b, m, n = self.batch_size[0], self.n_zones, self.n_nodes
        heads, day, start = found[:3]
        belief = ()
        if self.belief:
            est, cov = found[3:]
            if est.numel() != b * m * n or cov.numel() != b * m * n * n:
                raise ValueError(
                    f"the state's estimate must be [{b}, {m}, {n}] and estimate_cov "
                    f"[{b}, {m}, {n}, {n}]; got {tuple(est.shape)}, {tuple(cov.shape)}"
                )
            z = {"device": self.device, "dtype": self.dtype}
            belief = (est.reshape(b, m, n).to(**z), cov.reshape(b, m, n, n).to(**z))
        if heads.numel() != b * m * n or day.numel() != b or start.numel() != b:
            raise ValueError(
                f"the state must hold heads [{b}, {m}, {n}], day [{b}, 1] and weather_start "
                f"[{b}, 1]; got {tuple(heads.shape)}, {tuple(day.shape)}, {tuple(start.shape)}"
            )
        ints = []
        for key, v in (("day", day), ("weather_start", start)):
            if v.is_floating_point() or v.is_complex() or v.dtype == torch.bool:
                raise ValueError(f"{(STATE_KEY, key)} must be an integer tensor, got {v.dtype}")
            ints.append(v.reshape(b).to(device=self.device, dtype=torch.int64))
        heads = heads.reshape(b, m, n).to(device=self.device, dtype=self.dtype)
        return heads, *ints, *belief

    def _check_state(self, heads: Tensor | None, day: Tensor, start: Tensor, *belief) -> None:
        """Refuse a state outside the episode or the weather windows (and non-finite heads,
        or a non-finite belief ``(estimate, estimate_cov)`` when given)."""
        ed, spare = self.config.episode_days, self._spare_days()
        bad = (day < 0) | (day >= ed) | (start < 0) | (start > spare)
        if bool(bad.any()):
            i = int(bad.nonzero()[0, 0])
            raise ValueError(
                f"field {i}: a state needs 0 <= day < {ed} (episode_days) and 0 <= weather_start "
                f"<= {spare} (the windows' last start); got day {int(day[i])}, weather_start "
                f"{int(start[i])}"
            )
        if heads is not None and not bool(torch.isfinite(heads).all()):
            raise ValueError("the state's heads hold NaN/inf")
        if belief and not all(bool(torch.isfinite(v).all()) for v in belief):
            raise ValueError("the state's estimate or estimate_cov hold NaN/inf")

    def _reset(
        self, tensordict: TensorDictBase | None = None, *, set_state: bool = False, **kwargs
    ) -> TensorDictBase:
        b, m = self.batch_size[0], self.n_zones
        mask = None if tensordict is None else self._complete_reset_masks(tensordict)
        given = self._given_state(tensordict) if set_state else None
        if set_state and given is None:
            raise KeyError(f"reset(set_state=True) needs the state entries {self.state_entry_keys}")
        if mask is None or self._weather is None:
            rows = torch.arange(b, device=self.device)
        else:
            rows = mask.reshape(b, -1).any(-1).nonzero().squeeze(-1)
        k = int(rows.numel())
        if k and (given is None or self._weather is None):
            # A given state keeps the windows it indexes (drawn first if there are none).
            new = self._draw_weather(k)
            if self._weather is None or k == b:
                self._weather = new
            else:
                for key, val in new.items():
                    self._weather[key][rows] = val
        if k and given is None:
            spare = self._spare_days()
            if self.config.random_start and spare > 0:
                u = torch.rand(k, generator=self._generator, dtype=torch.float64)
                start = torch.clamp((u * (spare + 1)).floor().long(), max=spare)
            else:
                start = torch.zeros(k, dtype=torch.int64)
            self._start[rows] = start.to(self.device)
            self._day[rows] = 0
            heads = self._h0.expand(k, m, self.n_nodes)
            sigma = self.config.initial_head_relative_std
            if sigma > 0:
                heads = heads * torch.exp(sigma * self._randn(k, m, 1))
            self._heads[rows] = heads
            if self.belief:  # the evaluation's initial estimate: factor × the true heads
                ekf = self.config.belief_ekf
                self._est_x[rows] = ekf_clip(self.config.belief_initial_head_factor * heads, ekf)
                self._est_p[rows] = ekf_initial_covariance(
                    ekf, (k, m), self.n_nodes, dtype=self.dtype, device=self.device
                )
        elif k:
            heads, day, start, *belief = (v[rows] for v in given)
            self._check_state(heads, day, start, *belief)
            self._heads[rows], self._day[rows], self._start[rows] = heads, day, start
            if belief:
                self._est_x[rows], self._est_p[rows] = belief
        if k and self.belief:
            self._sensor_theta[rows] = 0.0  # no reading before the first day
        if k:
            theta, obs = self._observe_theta(self._heads[rows])
            self._theta_obs[rows] = obs
            zr = self._weather_at("rooting_depth_m", self._start[rows], self._day[rows], rows)
            self._theta_rz_true[rows] = self.dynamics.root_zone(theta, zr)
            self._theta_rz[rows] = self.dynamics.root_zone(obs, zr)
        zeros = torch.zeros(b, m, dtype=self.dtype, device=self.device)
        diag = {key: zeros.clone() for key in BALANCE_KEYS}
        diag.update(
            theta_rz=self._theta_rz.clone(),
            theta_rz_true=self._theta_rz_true.clone(),
            irrigation_mm=zeros.clone(),
            rain_mm=zeros.clone(),
            et0_mm=zeros.clone(),
            kc=zeros.clone(),
            day=self._day.unsqueeze(-1).clone(),
        )
        if self.belief:
            zr_now = self._weather_at("rooting_depth_m", self._start, self._day)
            diag.update(self._belief_diagnostics(zr_now))
        out = self._observations()
        out[DIAGNOSTICS_KEY] = diag
        out[STATE_KEY] = self._state_entries()
        flags = self._flags(self._day >= self.config.episode_days)
        for g in (self.coordinator_group, *self.zone_groups):
            out[g].update(flags.pop(g))
        out.update(flags)
        return self._pack(out)

    def _state_entries(self) -> dict[str, Tensor]:
        """The current state as the ``"state"`` entries (copies: the env updates in place)."""
        out = {
            "heads": self._heads.clone(),
            "day": self._day.unsqueeze(-1).clone(),
            "weather_start": self._start.unsqueeze(-1).clone(),
        }
        if self.belief:
            out["estimate"] = self._est_x.clone()
            out["estimate_cov"] = self._est_p.clone()
        return out

    def _belief_diagnostics(self, root_depth: Tensor) -> dict[str, Tensor]:
        """θ_RZ of the estimate at ``root_depth`` ``[B]`` (that of the θ_RZ the rewards use)
        and the last sensor reading, ``[B, M]`` each."""
        theta_rz = self.dynamics.root_zone(self.dynamics.theta(self._est_x), root_depth)
        return {"theta_rz_estimate": theta_rz, "sensor_theta": self._sensor_theta.clone()}

    def _day_with_estimate(
        self, heads: Tensor, estimate: Tensor, forcing: DailyForcing, start: Tensor, day: Tensor
    ) -> tuple[DayResult, Tensor, Tensor]:
        """The true columns' day and the belief filter's model day of ``estimate`` with its
        Jacobian, in ONE solver call: ``(true day, F(x̂) [B, M, N], A [B, M, N, N])``.

        The filter's model gets the day's *observed* rain, ET0 and Kc (what the agents see: the
        evaluation's ``model_weather="observed"``), the applied irrigation and the true
        rooting depth and canopy (the crop schedule, which the season's filter knows too).
        Columns are independent in the solver, so the true day is the one the env steps without
        a filter.
        """
        b = heads.shape[0]
        obs = {k: self._weather_at("obs_" + k, start, day).unsqueeze(-1) for k in WEATHER_FEATURES}
        model = forcing._replace(rain_mm=obs["rain_mm"], et0_mm=obs["et0_mm"], kc=obs["kc"])
        parts = zip(forcing, model, strict=True)
        both = DailyForcing(*[torch.cat([t.expand(b, -1), v.expand(b, -1)]) for t, v in parts])
        mask = torch.arange(2 * b, device=self.device).ge(b).unsqueeze(-1)  # [2B, 1]: x̂ only
        out = self.dynamics.step(torch.cat([heads, estimate]), both, jacobian=mask)
        true = DayResult(
            out.heads[:b],
            WaterBalance(*[t[:b] for t in out.balance]),
            out.substeps[:b],
            None if out.newton_solves is None else out.newton_solves[:b],
            None,
        )
        return true, out.heads[b:], out.jacobian[b:]

    def _read_actions(self, tensordict: TensorDictBase) -> tuple[Tensor, Tensor]:
        """Validated (c [B], a [B, M] in m/day, physics dtype): every action is checked here."""
        cg = self.coordinator_group
        c = tensordict.get((cg, "action"), None)
        if c is None:
            raise KeyError(f"missing the coordinator action {(cg, 'action')!r}")
        _check_real_action((cg, "action"), c)
        c = c.reshape(self.batch_size[0], -1)
        if c.shape[-1] != 1:
            raise ValueError(f"{(cg, 'action')} must be [B, 1], got {tuple(c.shape)}")
        if c.is_floating_point() and not bool(torch.isfinite(c).all()):
            raise ValueError(f"{(cg, 'action')} holds NaN/inf: {c.flatten().tolist()[:8]}")
        if not bool(((c == 0) | (c == 1)).all()):
            raise ValueError(
                f"the coordinator decision c must be 0 or 1, got {c.flatten().tolist()[:8]}"
            )
        return c.squeeze(-1).to(self.dtype), self._read_amounts(tensordict)

    def _read_amounts(self, tensordict: TensorDictBase) -> Tensor:
        """Validated zone amounts ``[B, M]`` [m/day] of every zone group (physics dtype)."""
        b, parts = self.batch_size[0], {}
        for g in self.zone_groups:
            key, k = (g, "action"), self.group_size(g)
            a = tensordict.get(key, None)
            if a is None:
                raise KeyError(f"missing the zone action {key!r}")
            _check_real_action(key, a)
            if a.numel() != b * k:
                raise ValueError(f"{key} must be [B, {k}, 1], got {tuple(a.shape)}")
            a = a.reshape(b, k)
            if a.is_floating_point() and not bool(torch.isfinite(a).all()):
                raise ValueError(f"{key} holds NaN/inf: {a.flatten().tolist()[:8]}")
            parts[g] = a.to(self.dtype)
        a = self.layout.gather(parts)
        tol, hi = self.config.action_tolerance, self._u_max_m  # hi: [M]
        out = (a < -tol) | (a > hi + tol)
        if bool(out.any()) and not self.config.clip_actions:
            zones = sorted(set(out.nonzero()[:, 1].tolist()))
            keys = sorted(
                {(g, "action") for g in self.zone_groups if out[:, self.layout.zone_slice(g)].any()}
            )
            raise ValueError(
                f"{', '.join(map(str, keys))} must lie in [0, u_max] m/day per zone (u_max = "
                f"{hi[zones].tolist()[:8]} for zones {zones[:8]}); got {a[out].tolist()[:8]}. "
                "Pass IrrigationEnvConfig(clip_actions=True) to clamp."
            )
        return torch.clamp(a, min=0.0).minimum(hi)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        cfg = self.config
        c, a = self._read_actions(tensordict)
        u_mm = c.unsqueeze(-1) * a * MM_PER_M  # [B, M]
        given = self._given_state(tensordict)
        if given is None:  # no state entries: continue from the env's own last state
            heads, day, start = self._heads, self._day, self._start
            belief = (self._est_x, self._est_p) if self.belief else ()
        else:  # the state it is given: a rollout may branch from any state it passed
            heads, day, start, *belief = given
        if bool((day >= cfg.episode_days).any()):
            raise RuntimeError("step() on a field whose episode is over: reset it first")
        if given is not None:
            self._check_state(None, day, start, *belief)
        self._start = start.clone()  # never a view of the caller's tensordict
        wx = {
            k: self._weather_at(k, start, day).unsqueeze(-1)
            for k in ("rain_mm", "et0_mm", "kc", "rooting_depth_m", "canopy_fraction")
        }
        forcing = DailyForcing(
            rain_mm=wx["rain_mm"],
            irrigation_mm=u_mm,
            et0_mm=wx["et0_mm"],
            kc=wx["kc"],
            root_depth=wx["rooting_depth_m"],
            canopy_fraction=wx["canopy_fraction"],
        )
        if self.belief:  # the true day and the filter's prediction in one solver call
            result, f_x, jac = self._day_with_estimate(heads, belief[0], forcing, start, day)
        else:
            result = self.dynamics.step(heads, forcing)
        heads = result.heads
        std = cfg.process_noise_std
        if std > 0:
            heads = heads + std * self._randn(*heads.shape)
        self._heads = heads
        theta, obs = self._observe_theta(heads)
        self._theta_obs = obs
        zr = wx["rooting_depth_m"].squeeze(-1)
        self._theta_rz_true = self.dynamics.root_zone(theta, zr)
        self._theta_rz = self.dynamics.root_zone(obs, zr)
        self._day = day + 1
        if self.belief:  # predict x̂ and P, then update them with the day's sensor reading
            ekf = cfg.belief_ekf
            x, p = ekf_predict(f_x, jac, belief[1], ekf)
            y = self._sensor.observe(heads, self._sensor_generator)  # of the true state
            self._est_x, self._est_p, _ = ekf_update(x, p, y, self._sensor, ekf)
            self._sensor_theta = y

        rz_theta = self._theta_rz if cfg.reward_theta == "observed" else self._theta_rz_true
        # The rewards are written once, in scmarl.envs.rewards (the Gymnasium view and the
        # centralized trainer use the same functions).
        r_z = self.band_reward(rz_theta)  # [B, M]
        odt = self.observation_dtype
        r_zone = zone_reward(r_z, a, r_u=cfg.r_u, alpha_la=cfg.alpha_la, beta_la=cfg.beta_la)
        r_coord = coordinator_reward(
            r_z, c, r_c=cfg.r_c, alpha_ca=cfg.alpha_ca, beta_ca=cfg.beta_ca
        )

        out = self._observations()
        out[self.coordinator_group]["reward"] = r_coord.reshape(-1, 1, 1).to(odt)
        for g, r in self.layout.split(r_zone.unsqueeze(-1).to(odt), dim=1).items():
            out[g]["reward"] = r
        m = self.n_zones
        diag = {key: val for key, val in zip(BALANCE_KEYS, result.balance, strict=True)}
        diag.update(
            theta_rz=self._theta_rz.clone(),
            theta_rz_true=self._theta_rz_true.clone(),
            irrigation_mm=u_mm,
            rain_mm=wx["rain_mm"].expand(-1, m).clone(),
            et0_mm=wx["et0_mm"].expand(-1, m).clone(),
            kc=wx["kc"].expand(-1, m).clone(),
            day=self._day.unsqueeze(-1).clone(),
        )
        if self.belief:
            diag.update(self._belief_diagnostics(zr))
        out[DIAGNOSTICS_KEY] = diag
        out[STATE_KEY] = self._state_entries()
        flags = self._flags(self._day >= cfg.episode_days)
        for g in (self.coordinator_group, *self.zone_groups):
            out[g].update(flags.pop(g))
        out.update(flags)
        return self._pack(out)

    def _pack(self, out: dict) -> TensorDictBase:
        """Root tensordict ``[B]`` with group sub-tensordicts ``[B, n_agents]``."""
        b = self.batch_size[0]
        for g in (self.coordinator_group, *self.zone_groups):
            out[g] = TensorDict(out[g], batch_size=(b, self.group_size(g)), device=self.device)
        return TensorDict(out, batch_size=self.batch_size, device=self.device)
