"""Trained RL agents as season schedulers (docs/model.md, Agents; docs/evaluation.md).

:class:`RLScheduler` wraps the agents of a training run (:func:`load_trained_agents`) behind the
:class:`~scmarl.schedulers.base.Scheduler` protocol. Each day it

1. builds the observations with the env's own builder (:func:`build_observations`, which
   wraps :func:`scmarl.envs.observations.group_observations`): the coordinator sees every
   zone's 21-node θ profile (zone 1 first, surface node first) then ET0 [mm], Kc, rain [mm];
   zone i sees its θ profile, ET0, Kc, rain. θ is the profile of the state *estimate*
   (``SchedulerInput.theta``, the EKF's in the season runner) and the weather is the day's
   *noisy* observation (``SchedulerInput``); the features are concatenated in float64 and cast
   to the env's observation dtype (float32), which gives the env's values;
2. applies the run's own observation scaling (``TrainedAgents.transform``, the very
   ``ObservationNorm`` objects the env of the run used; nothing is re-derived);
3. runs the joint policy under ``ExplorationType.DETERMINISTIC`` (the coordinator's most likely
   c, the zones' squashed-Gaussian medians ``u_max·(tanh μ + 1)/2``);
4. returns ``Decision(irrigate=c == 1, u_mm=c·a·1000)`` with the amounts clamped into the
   field's [0, u_max] (float32 round-off of the squash; the runner clips as well).

Agents trained with the env options of issue 25 read them from the run's settings
(``TrainConfig.env_kwargs``):

* ``forecast_days=K``: the observations get the forecast of days t+1 … t+K, leads 1 … K of the
  season's own noisy forecast (``SchedulerInput.forecast``, the forecast object the MPC
  schedulers get; lead 0 is today), padded by persistence past its last day
  (:func:`scmarl.envs.observations.forecast_features`). :attr:`RLScheduler.forecast_horizon`
  (K + 1) tells the season runner how many forecast days to issue even when its config asks
  for none; a day without a forecast is an error, never a silent zero.
* ``coordinator_inputs="root_zone"``: the coordinator sees θ_RZ per zone of the estimate
  (``SchedulerInput.theta_rz``, today's rooting depth) instead of the profiles.

The raw, un-switched zone prescriptions a_i [mm/day] of the last decision are kept in
:attr:`RLScheduler.last_raw_amounts_mm` (the alignment study of
:mod:`scmarl.evaluation.alignment` needs them); :meth:`RLScheduler.act_batch` evaluates many
states at once.

Algorithms: ``"scmarl"`` (zones read ``[observation, c]``), ``"dmarl"`` (zones read their
observation only; c only switches their amounts) and ``"centralized"`` (one hybrid agent on the
coordinator observation whose joint action ``[c, a_1 … a_M]`` is split into the same
``(coordinator, "action")`` / ``(zone_i, "action")`` keys by
:class:`~scmarl.modules.SplitHybridAction`); all three are read through those keys.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

import torch
from tensordict import TensorDict
from tensordict.nn import ProbabilisticTensorDictModule
from torch import Tensor
from torchrl.envs.utils import ExplorationType, set_exploration_type

from scmarl.envs.layout import ZoneLayout
from scmarl.envs.observations import (
    WEATHER_FEATURES,
    ObservationLayout,
    forecast_features,
    group_observations,
)
from scmarl.envs.transforms import ACTION_KEY, OBSERVATION_KEY
from scmarl.physics.units import MM_PER_M
from scmarl.schedulers.base import Decision, SchedulerInput
from scmarl.settings.env import (
    DEFAULT_COORDINATOR_GROUP,
    DEFAULT_COORDINATOR_INPUTS,
    IrrigationEnvConfig,
)

#: Dtype the features are assembled in before the cast (the env's physics dtype).
ASSEMBLY_DTYPE = torch.float64
#: Default observation dtype of the networks (the env's ``observation_dtype``).
DEFAULT_OBSERVATION_DTYPE = torch.float32


def build_observations(
    theta: Tensor,
    et0_mm: Tensor,
    kc: Tensor,
    rain_mm: Tensor,
    *,
    coordinator_group: str = DEFAULT_COORDINATOR_GROUP,
    zone_groups: Sequence[str] | None = None,
    zone_layout: str = "groups",
    dtype: torch.dtype = DEFAULT_OBSERVATION_DTYPE,
    device: torch.device | str | None = None,
    forecast: dict[str, Tensor] | None = None,
    coordinator_inputs: str = DEFAULT_COORDINATOR_INPUTS,
    theta_rz: Tensor | None = None,
) -> TensorDict:
    """Raw (unscaled) group observations of ``B`` states, laid out as the env lays them out.

    The layout is :func:`scmarl.envs.observations.group_observations`, the env's own builder;
    this wraps its result in a tensordict, with the features concatenated in float64
    (:data:`ASSEMBLY_DTYPE`) before the cast to ``dtype``.

    Args:
        theta: nodal water contents ``[B, M, N]`` (zone first, surface node first).
        et0_mm: ET0 ``[B]`` [mm/day].
        kc: crop coefficient ``[B]``.
        rain_mm: rain ``[B]`` [mm/day].
        coordinator_group: the coordinator's group name.
        zone_groups: the zone group names (default: the env config's,
            :meth:`~scmarl.envs.irrigation.IrrigationEnvConfig.zone_group_names`, i.e.
            ``zone_1 … zone_M``, or ``zones`` when stacked).
        zone_layout: ``"groups"`` or ``"stacked"``.
        dtype: dtype of the observations (the env's ``observation_dtype``).
        device: device of the result (default: ``theta``'s).
        forecast: the K forecast days, feature → ``[B, K]`` (``None``: K = 0).
        coordinator_inputs: ``"profile"`` or ``"root_zone"``.
        theta_rz: θ_RZ per zone ``[B, M]`` (needed for ``"root_zone"``).

    Returns:
        A tensordict ``[B]`` with ``(coordinator, "observation")`` ``[B, 1, M·N + 3]`` and
        ``(zone_i, "observation")`` ``[B, 1, N + 3]`` (groups have batch size ``[B, 1]``), or
        with the stacked layout ``(zones, "observation")`` ``[B, M, N + 3]`` (batch ``[B, M]``).
        With K forecast days 3 becomes W = 3·(K + 1); with ``"root_zone"`` the coordinator's
        M·N becomes M.

    Examples:
        >>> th = torch.full((2, 3, 21), 0.25, dtype=torch.float64)
        >>> w = torch.tensor([5.0, 6.0], dtype=torch.float64)
        >>> td = build_observations(th, w, torch.tensor([1.0, 0.9]), torch.tensor([0.0, 2.0]))
        >>> td["coordinator", "observation"].shape, td["zone_2", "observation"].shape
        (torch.Size([2, 1, 66]), torch.Size([2, 1, 24]))
        >>> td["zone_2", "observation"][1, 0, -3:].tolist()
        [6.0, 0.8999999761581421, 2.0]
        >>> build_observations(th, w, torch.ones(2), torch.zeros(2), zone_layout="stacked")[
        ...     "zones", "observation"].shape
        torch.Size([2, 3, 24])
    """
    if theta.dim() != 3:
        raise ValueError(f"theta must be [B, M, N], got {tuple(theta.shape)}")
    b, m, _ = theta.shape
    if zone_groups is None:
        zone_groups = IrrigationEnvConfig(zone_layout=zone_layout).zone_group_names(m)
    device = theta.device if device is None else torch.device(device)
    obs = group_observations(
        theta,
        et0_mm,
        kc,
        rain_mm,
        coordinator_group=coordinator_group,
        zone_groups=zone_groups,
        zone_layout=zone_layout,
        dtype=dtype,
        assembly_dtype=ASSEMBLY_DTYPE,
        device=device,
        forecast=forecast,
        coordinator_inputs=coordinator_inputs,
        theta_rz=theta_rz,
    )
    out = {
        g: TensorDict({OBSERVATION_KEY: o}, batch_size=o.shape[:2], device=device)
        for g, o in obs.items()
    }
    return TensorDict(out, batch_size=(b,), device=device)


class PolicyOutput(NamedTuple):
    """The joint policy's deterministic actions on ``B`` states.

    Attributes:
        decision: the coordinator's c ``[B]`` (int64, 0 or 1).
        raw_amounts_mm: the zones' un-switched prescriptions a_i ``[B, M]`` [mm/day] (float64).
    """

    decision: Tensor
    raw_amounts_mm: Tensor


class RLScheduler:
    """A trained SCMARL / DMARL / centralized policy as a season scheduler.

    See the module docstring for the observation, scaling and decision rules.

    Args:
        trained: agents from :func:`scmarl.training.load_trained_agents`.
        name: label in outputs (default: the run's algorithm).
        run_dir: the training run folder, recorded in the season results.

    Attributes:
        last_decision: c of the last :meth:`decide` call (``None`` before the first).
        last_raw_amounts_mm: the zones' un-switched prescriptions a_i ``[M]`` [mm/day] of the
            last :meth:`decide` call (``None`` before the first).
        last_observation: the raw (unscaled) observation tensordict of the last call.
        env_config: the run's env settings (``TrainConfig.env_kwargs``; defaults otherwise).
        observation_layout: the agents' observation sizes (forecast days, coordinator inputs).
        forecast_days: K, the forecast days after today the agents observe.

    Examples:
        >>> import tempfile
        >>> from scmarl.training import TrainConfig, train
        >>> from scmarl.field import Field
        >>> run = train(TrainConfig(episodes=2, num_envs=2, episode_days=2, steps_per_day=4,
        ...     optimization_steps=1, logger="none", progress=False,
        ...     out_dir=tempfile.mkdtemp())).run_dir
        >>> sched = RLScheduler.from_run(run, algo="scmarl")
        >>> f = Field.lethbridge()
        >>> th = f.initial_theta()
        >>> from datetime import date
        >>> s = SchedulerInput(0, date(2022, 5, 15), f.initial_heads(), th.mean(-1), th,
        ...                    0.0, 5.0, 1.0, 0.5, f)
        >>> d = sched.decide(s)
        >>> d.u_mm.shape, sched.last_raw_amounts_mm.shape
        (torch.Size([3]), torch.Size([3]))
    """

    def __init__(self, trained, *, name: str | None = None, run_dir: str | None = None):
        self.trained = trained
        self.run_dir = run_dir
        self.agents = trained.agents
        self.policy = trained.policy
        # The policy's sampling modules, whose log-probabilities a decision does not need.
        self._sampling_modules = [
            m for m in self.policy.modules() if isinstance(m, ProbabilisticTensorDictModule)
        ]
        self.transform = trained.transform
        self.algo: str = str(trained.config.algo)
        self.name = name or self.algo
        self.coordinator_group: str = self.agents.coordinator_group
        self.zone_groups: tuple[str, ...] = tuple(self.agents.zone_groups)
        layout = getattr(self.agents, "layout", None)
        self.zone_layout: str = layout.kind if isinstance(layout, ZoneLayout) else "groups"
        #: The field the agents were trained on (the run's whole field; ``None`` if unknown).
        self.field = getattr(trained, "field", None)
        self.device = torch.device(trained.config.device)
        self.observation_dtype = DEFAULT_OBSERVATION_DTYPE
        self.env_config = IrrigationEnvConfig(
            **dict(getattr(trained.config, "env_kwargs", None) or {})
        )
        m = layout.n_zones if isinstance(layout, ZoneLayout) else len(self.zone_groups)
        k = int(self.env_config.forecast_days)
        weather = len(WEATHER_FEATURES) * (k + 1)
        if self.env_config.coordinator_inputs == "profile":
            n_nodes = (_coordinator_inputs(self.policy) - weather) // m
        else:  # the coordinator's inputs do not tell N: the run's field does
            n_nodes = self.field.grid.n_nodes if self.field is not None else None
        self.n_zones, self.n_nodes = m, n_nodes
        self.observation_layout = ObservationLayout(
            m, n_nodes or 0, k, self.env_config.coordinator_inputs
        )
        self.forecast_days = k
        self.last_decision: bool | None = None
        self.last_raw_amounts_mm: Tensor | None = None
        self.last_observation: TensorDict | None = None

    @classmethod
    def from_run(
        cls,
        run_dir: str | Path,
        *,
        algo: str | None = None,
        device: str | None = None,
        name: str | None = None,
    ) -> RLScheduler:
        """Load a training run folder; with ``algo`` its algorithm must be that one.

        Raises:
            FileNotFoundError: the folder holds no ``config.json`` and checkpoint.
            ValueError: the run's algorithm is not ``algo``.
        """
        from scmarl.training.trainer import load_trained_agents

        trained = load_trained_agents(run_dir, device=device)
        if algo is not None and trained.config.algo != algo:
            raise ValueError(
                f"{run_dir} is a {trained.config.algo!r} run, not {algo!r}: use "
                f"--scheduler {trained.config.algo} for it (or a {algo!r} run folder)"
            )
        return cls(trained, name=name, run_dir=str(run_dir))

    @property
    def forecast_horizon(self) -> int | None:
        """Forecast days (lead 0 = today) the agents need from the season: K + 1, or ``None``
        when they see no forecast (the season runner issues at least this many)."""
        return self.forecast_days + 1 if self.forecast_days else None

    # ------------------------------------------------------------------ batched core
    def state_forecast(self, state: SchedulerInput) -> dict[str, Tensor] | None:
        """The K forecast days of one day's input, feature → ``[K]`` (``None`` when K = 0).

        Leads 1 … K of ``state.forecast`` (the season's forecast, lead 0 = today), padded by
        persistence past its last day (:func:`~scmarl.envs.observations.forecast_features`).

        Raises:
            ValueError: K > 0 and the input carries no forecast (or one without Kc).
        """
        if not self.forecast_days:
            return None
        if state.forecast is None:
            raise ValueError(
                f"the {self.algo} agents observe a {self.forecast_days}-day forecast "
                f"(forecast_days={self.forecast_days}) but the day's input has none: run the "
                f"season with SeasonConfig(forecast_horizon >= {self.forecast_days + 1}) (the "
                "SeasonRunner issues it for these agents)"
            )
        return forecast_features(state.forecast, self.forecast_days)

    def observations(self, state: SchedulerInput) -> TensorDict:
        """The raw (unscaled) observation tensordict ``[1]`` of one day's input."""
        theta = torch.as_tensor(state.theta)
        self._check_shape(theta.shape)
        fc = self.state_forecast(state)
        return self._build(
            theta.unsqueeze(0),
            torch.tensor([state.et0_mm], dtype=ASSEMBLY_DTYPE),
            torch.tensor([state.kc], dtype=ASSEMBLY_DTYPE),
            torch.tensor([state.rain_mm], dtype=ASSEMBLY_DTYPE),
            forecast=None if fc is None else {k: v.unsqueeze(0) for k, v in fc.items()},
            theta_rz=torch.as_tensor(state.theta_rz).reshape(1, -1),
        )

    def _build(
        self,
        theta: Tensor,
        et0_mm: Tensor,
        kc: Tensor,
        rain_mm: Tensor,
        *,
        forecast: dict[str, Tensor] | None = None,
        theta_rz: Tensor | None = None,
    ) -> TensorDict:
        """:func:`build_observations` with these agents' groups and observation options."""
        lay = self.observation_layout
        if lay.forecast_days and forecast is None:
            raise ValueError(
                f"the {self.algo} agents observe a {lay.forecast_days}-day forecast: pass "
                "forecast (feature -> [B, K])"
            )
        if lay.root_zone and theta_rz is None:
            raise ValueError(
                f"the {self.algo} coordinator observes θ_RZ per zone "
                "(coordinator_inputs='root_zone'): pass theta_rz [B, M]"
            )
        return build_observations(
            theta,
            et0_mm,
            kc,
            rain_mm,
            coordinator_group=self.coordinator_group,
            zone_groups=self.zone_groups,
            zone_layout=self.zone_layout,
            dtype=self.observation_dtype,
            device=self.device,
            forecast=forecast if lay.forecast_days else None,
            coordinator_inputs=lay.coordinator_inputs,
            theta_rz=theta_rz if lay.root_zone else None,
        )

    def scale(self, observations: TensorDict) -> TensorDict:
        """The observations as the networks saw them in training (a scaled copy)."""
        td = observations.clone()
        return self.transform(td) if self.transform is not None else td

    def act(self, observations: TensorDict) -> tuple[TensorDict, PolicyOutput]:
        """Scale raw observations and run the joint policy deterministically.

        Returns:
            The policy's output tensordict and the :class:`PolicyOutput`.
        """
        td = self.scale(observations.to(self.device))
        with (
            torch.no_grad(),
            set_exploration_type(ExplorationType.DETERMINISTIC),
            self._without_log_prob(),
        ):
            td = self.policy(td)
        b = td.batch_size[0]
        c = td.get((self.coordinator_group, ACTION_KEY)).reshape(b, -1)[:, 0].to(torch.int64)
        # Every zone group's amounts along the agent dimension (either zone layout): [B, M].
        parts = [td.get((z, ACTION_KEY)).reshape(b, -1) for z in self.zone_groups]
        a = torch.cat(parts, -1).to(ASSEMBLY_DTYPE)
        return td, PolicyOutput(c, a * MM_PER_M)

    @contextmanager
    def _without_log_prob(self) -> Iterator[None]:
        """The policy without the actions' log-probabilities (40 % of a small policy's time:
        each builds the distribution's log-density), restored after."""
        saved = [m.return_log_prob for m in self._sampling_modules]
        try:
            for m in self._sampling_modules:
                m.return_log_prob = False
            yield
        finally:
            for m, v in zip(self._sampling_modules, saved, strict=True):
                m.return_log_prob = v

    def act_batch(
        self,
        theta: Tensor,
        et0_mm: Tensor,
        kc: Tensor,
        rain_mm: Tensor,
        *,
        forecast: dict[str, Tensor] | None = None,
        theta_rz: Tensor | None = None,
        full: bool = False,
    ) -> PolicyOutput | TensorDict:
        """Deterministic c and raw a_i [mm/day] on ``B`` states (``theta`` ``[B, M, N]``).

        ``forecast`` (feature → ``[B, K]``) is needed by agents with ``forecast_days`` K > 0
        and ``theta_rz`` ``[B, M]`` by a ``"root_zone"`` coordinator (``ValueError`` else).
        With ``full`` the policy's whole output tensordict instead (logits included).
        """
        self._check_shape(theta.shape[1:])
        obs = self._build(theta, et0_mm, kc, rain_mm, forecast=forecast, theta_rz=theta_rz)
        td, out = self.act(obs)
        return td if full else out

    def decision_probability(
        self,
        theta: Tensor,
        et0_mm: Tensor,
        kc: Tensor,
        rain_mm: Tensor,
        *,
        forecast: dict[str, Tensor] | None = None,
        theta_rz: Tensor | None = None,
    ) -> Tensor:
        """The coordinator's probability of irrigating (c = 1) on ``B`` states, ``[B]``
        (arguments as :meth:`act_batch`); the deterministic c is 1 where it exceeds 0.5.

        For the centralized hybrid agent it is the probability of its c (the two-way part of its
        joint action, which it stores in the coordinator's group).

        Raises:
            ValueError: agents without two-way decision logits in the coordinator's group.

        Examples:
            >>> import tempfile
            >>> from scmarl.training import TrainConfig, train
            >>> run = train(TrainConfig(episodes=2, num_envs=2, episode_days=2, steps_per_day=4,
            ...     optimization_steps=1, logger="none", progress=False,
            ...     out_dir=tempfile.mkdtemp())).run_dir
            >>> sched = RLScheduler.from_run(run)
            >>> th = torch.full((4, 3, 21), 0.25, dtype=torch.float64)
            >>> p = sched.decision_probability(th, torch.full((4,), 5.0), torch.ones(4),
            ...                                torch.zeros(4))
            >>> p.shape, bool(((p > 0) & (p < 1)).all())
            (torch.Size([4]), True)
        """
        td = self.act_batch(
            theta, et0_mm, kc, rain_mm, forecast=forecast, theta_rz=theta_rz, full=True
        )
        logits = td.get((self.coordinator_group, "logits"), None)
        if logits is None or logits.shape[-1] != 2:
            raise ValueError(
                f"the {self.algo} agents' coordinator has no two-way decision logits: "
                "decision_probability needs the coordinator's logits of c = 0 and c = 1"
            )
        return torch.softmax(logits.reshape(theta.shape[0], 2).double(), -1)[:, 1]

    # ------------------------------------------------------------------ batches of seasons
    def spawn(self) -> RLScheduler:
        """A scheduler for another season of a batch: the same agents, its own ``last_*``."""
        return RLScheduler(self.trained, name=self.name, run_dir=self.run_dir)

    @property
    def batch_key(self) -> int:
        """Seasons whose schedulers share this key (the same loaded agents) are decided in one
        policy call (:meth:`decide_batch`)."""
        return id(self.policy)

    @staticmethod
    def decide_batch(
        schedulers: Sequence[RLScheduler], states: Sequence[SchedulerInput]
    ) -> list[Decision]:
        """:meth:`decide` of every (scheduler, state) pair in one policy call (the schedulers
        must share the same agents)."""
        first = schedulers[0]
        if any(s.policy is not first.policy for s in schedulers):
            raise ValueError("decide_batch needs schedulers of the same trained agents")
        theta = torch.stack([torch.as_tensor(st.theta) for st in states])
        first._check_shape(theta.shape[1:])

        def col(name: str) -> Tensor:
            return torch.tensor([getattr(st, name) for st in states], dtype=ASSEMBLY_DTYPE)

        forecast = None
        if first.forecast_days:
            days = [first.state_forecast(st) for st in states]
            forecast = {k: torch.stack([d[k] for d in days]) for k in WEATHER_FEATURES}
        theta_rz = torch.stack([torch.as_tensor(st.theta_rz).reshape(-1) for st in states])
        obs = first._build(
            theta, col("et0_mm"), col("kc"), col("rain_mm"), forecast=forecast, theta_rz=theta_rz
        )
        _, out = first.act(obs)
        decisions = []
        for i, (sched, st) in enumerate(zip(schedulers, states, strict=True)):
            decisions.append(
                sched._decision(out.decision[i], out.raw_amounts_mm[i], st, obs[i : i + 1])
            )
        return decisions

    # ------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Forget the last decision (called by the runner at the start of a season)."""
        self.last_decision = self.last_raw_amounts_mm = self.last_observation = None

    def decide(self, state: SchedulerInput) -> Decision:
        """The day's c and u = c·a [mm], from the state estimate and the observed weather."""
        obs = self.observations(state)
        _, out = self.act(obs)
        return self._decision(out.decision[0], out.raw_amounts_mm[0], state, obs)

    def _decision(self, c_raw: Tensor, raw: Tensor, state: SchedulerInput, obs) -> Decision:
        out_device = state.theta_rz.device
        c = bool(c_raw == 1)
        raw = raw.to(out_device)
        _, u_max = state.field.irrigation_bounds_mm(ASSEMBLY_DTYPE, out_device)
        u = torch.minimum(torch.clamp(raw, min=0.0), u_max) if c else torch.zeros_like(raw)
        self.last_decision, self.last_raw_amounts_mm, self.last_observation = c, raw, obs
        return Decision(c, u)

    def _check_shape(self, shape: Sequence[int]) -> None:
        want = (self.n_zones, self.n_nodes if self.n_nodes is not None else shape[-1])
        if tuple(shape) != want:
            raise ValueError(
                f"the {self.algo} agents were trained on {self.n_zones} zones × {self.n_nodes} "
                f"nodes, got a state of shape {tuple(shape)}"
            )

    def __repr__(self) -> str:
        return f"RLScheduler(name={self.name!r}, algo={self.algo!r}, zones={self.n_zones})"


def _coordinator_inputs(policy) -> int:
    """Input size of the policy's first actor (coordinator or centralized: M·N + W, W the
    weather features)."""
    first = policy.module[0]
    lin = next(mod for mod in first.modules() if isinstance(mod, torch.nn.Linear))
    return int(lin.in_features)


def load_rl_scheduler(
    run_dir: str | Path, algo: str | None = None, *, device: str | None = None
) -> RLScheduler:
    """:meth:`RLScheduler.from_run` (the ``scmarl evaluate --checkpoint`` loaders use it)."""
    return RLScheduler.from_run(run_dir, algo=algo, device=device)
