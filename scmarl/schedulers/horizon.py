"""Horizon rollouts of trained agents (paper §6.3, Figs. 4–5; docs/evaluation.md).

The MPC schedulers need, every day, a decision sequence c_0..c_{H−1} over the prediction horizon
(H = 14). It comes from rolling the trained agents out on a *model* of the field:

* start from the state estimate of the day (the EKF's heads);
* on rollout day k the agents see the rolled-out θ profile and the *forecast* weather of lead k
  (ET0, Kc, rain; lead 0 included, so the whole horizon is forecast-driven);
* agents trained with ``forecast_days=K`` (docs/env.md) also see, on rollout day k, the forecast
  of days k+1 … k+K *of the day being rolled*: leads k+1 … k+K of the day's forecast (the
  season's forecast, lead 0 = today), padded past the forecast's last day by persistence as
  :func:`~scmarl.envs.observations.forecast_features` pads (:func:`rollout_forecast`); a
  ``"root_zone"`` coordinator sees the rolled-out θ_RZ per zone at day k's rooting depth.
  The MPC schedulers ask the season for H + K forecast days
  (:attr:`~scmarl.schedulers.mpc.HorizonMPCScheduler.forecast_horizon`), so the padding only
  happens where the forecast ends with the weather series (the season's end);
* their actions drive the field's dynamics (:class:`~scmarl.dynamics.FieldDynamics`, the step
  function of the environment the agents were trained in; by default with its adaptive
  stepping) with the forecast weather and the season's rooting depth and canopy, to the next day.

:class:`AgentRollout` rolls a joint policy (SCMARL, DMARL or centralized; one field-wide c per
day). :class:`DecentralizedRollout` rolls the decentralized hybrid agents of the LB-MA-MPC
baseline: every zone's agent acts on its own zone with its own decision c_i (each agent
"interacts with its respective environment"), and the M decision sequences are unified into one
field-wide sequence by :func:`unify_decisions`. The paper does not print its heuristic;
``"majority"`` is the default, ``"any"`` and ``"all"`` are options.

:class:`DecentralizedScheduler` is the decentralized agents without a horizon or an MPC: today's
decisions unified, each zone's own amount on an irrigation day.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from scmarl.dynamics import FieldDynamics
from scmarl.envs.observations import forecast_features
from scmarl.field import Field
from scmarl.physics.solver import DailyForcing
from scmarl.schedulers.base import Decision, SchedulerInput
from scmarl.schedulers.rl import RLScheduler
from scmarl.settings.control import (
    DEFAULT_HORIZON,
    DEFAULT_ROLLOUT_STEPS_PER_DAY,
    DEFAULT_UNIFICATION,
    UNIFICATION_RULES,
)
from scmarl.weather.forecast import Forecast


def check_unification_rule(rule: str) -> str:
    """``rule`` if it is one of :data:`UNIFICATION_RULES`, else ``ValueError``."""
    if rule not in UNIFICATION_RULES:
        raise ValueError(f"unification rule must be one of {UNIFICATION_RULES}, got {rule!r}")
    return rule


def unify_decisions(zone_decisions: Tensor, rule: str = DEFAULT_UNIFICATION) -> Tensor:
    """One field-wide decision per day from per-zone decisions ``[M, H]``.

    * ``"majority"``: irrigate when at least half of the zones ask for it (ties irrigate, so an
      even field is not biased towards drought);
    * ``"any"``: irrigate when any zone asks;
    * ``"all"``: irrigate only when every zone asks.

    Returns:
        ``[H]`` bool.

    Examples:
        >>> c = torch.tensor([[1, 0, 1, 0], [1, 1, 0, 0], [0, 0, 1, 0]])
        >>> unify_decisions(c).int().tolist()
        [1, 0, 1, 0]
        >>> unify_decisions(c, "any").int().tolist(), unify_decisions(c, "all").int().tolist()
        ([1, 1, 1, 0], [0, 0, 0, 0])
    """
    check_unification_rule(rule)
    c = torch.as_tensor(zone_decisions)
    if c.dim() != 2 or c.shape[0] < 1:
        raise ValueError(f"zone decisions must be [M, H], got {tuple(c.shape)}")
    if not bool(((c == 0) | (c == 1)).all()):
        raise ValueError("zone decisions must be 0 or 1")
    c = c.to(torch.int64)
    if rule == "any":
        return c.any(0)
    if rule == "all":
        return c.all(0)
    return 2 * c.sum(0) >= c.shape[0]


@dataclass(frozen=True)
class HorizonWeather:
    """Forcing of the prediction horizon, each ``[H]`` (float64).

    Attributes:
        rain_mm: forecast rain [mm/day].
        et0_mm: forecast ET0 [mm/day].
        kc: forecast crop coefficient.
        root_depth: rooting depth z_r [m].
        canopy: canopy fraction f_c.
    """

    rain_mm: Tensor
    et0_mm: Tensor
    kc: Tensor
    root_depth: Tensor
    canopy: Tensor

    def __post_init__(self) -> None:
        h = None
        for name in ("rain_mm", "et0_mm", "kc", "root_depth", "canopy"):
            v = torch.as_tensor(getattr(self, name), dtype=torch.float64).reshape(-1)
            if h is None:
                h = v.numel()
            if v.numel() != h or h < 1:
                raise ValueError(f"HorizonWeather.{name} must have {h} (>= 1) values")
            if not bool(torch.isfinite(v).all()):
                raise ValueError(f"HorizonWeather.{name} must be finite")
            object.__setattr__(self, name, v)

    @property
    def days(self) -> int:
        return int(self.rain_mm.numel())

    def truncated(self, days: int) -> HorizonWeather:
        """The first ``days`` days."""
        d = max(1, min(int(days), self.days))
        return HorizonWeather(
            self.rain_mm[:d], self.et0_mm[:d], self.kc[:d], self.root_depth[:d], self.canopy[:d]
        )

    def as_forecast(self) -> Forecast:
        """The horizon's weather as a :class:`~scmarl.weather.forecast.Forecast` (lead 0 = day
        0 of the horizon), the agents' forecast when a rollout is given no other."""
        lead = torch.arange(self.days)
        return Forecast(self.rain_mm, self.et0_mm, self.kc, None, lead)

    @classmethod
    def from_input(cls, state: SchedulerInput, horizon: int = DEFAULT_HORIZON) -> HorizonWeather:
        """The forecast of a day's :class:`SchedulerInput` (``SeasonConfig.forecast_horizon``
        must be set); shortened to what the forecast covers near the end of the season.

        Raises:
            ValueError: the input carries no forecast or no Kc forecast.
        """
        fc = state.forecast
        if fc is None or fc.kc is None:
            raise ValueError(
                "horizon schedulers need a weather forecast with Kc: run the season with "
                "SeasonConfig(forecast_horizon=14)"
            )
        d = min(int(horizon), int(fc.rain_mm.shape[-1]))
        zr = state.horizon_root_depth
        fcan = state.horizon_canopy
        zr = torch.full((d,), state.root_depth) if zr is None else zr[:d]
        fcan = torch.full((d,), state.canopy_fraction) if fcan is None else fcan[:d]
        return cls(fc.rain_mm[:d], fc.et0_mm[:d], fc.kc[:d], zr, fcan)


class HorizonPlan(NamedTuple):
    """A rollout over the horizon (``H`` days, ``M`` zones).

    Attributes:
        decisions: field-wide c ``[H]`` (bool): the agents' own (joint agents) or the unified
            one (decentralized agents).
        zone_decisions: each zone's own c_i ``[M, H]`` (bool; equal to ``decisions`` for joint
            agents).
        raw_amounts_mm: the zones' un-switched prescriptions a_i ``[M, H]`` [mm] (the MPC's
            warm start).
        applied_mm: what the rollout applied, c·a ``[M, H]`` [mm] (c_i·a_i for decentralized).
        theta_rz: rolled-out θ_RZ at the end of each day ``[M, H]``.
        days: days actually rolled out (the rollout stops after day 0 when asked to and
            c_0 = 0).
    """

    decisions: Tensor
    zone_decisions: Tensor
    raw_amounts_mm: Tensor
    applied_mm: Tensor
    theta_rz: Tensor
    days: int


def horizon_day(
    dynamics: FieldDynamics, heads: Tensor, u_mm: Tensor, w: HorizonWeather, k: int
) -> tuple[Tensor, Tensor]:
    """Heads at the end of horizon day ``k`` with the applied amounts ``u_mm [M]`` (no
    gradient), and their θ_RZ ``[M]``."""
    forcing = DailyForcing(
        w.rain_mm[k], u_mm, w.et0_mm[k], w.kc[k], float(w.root_depth[k]), float(w.canopy[k])
    )
    with torch.no_grad():
        heads = dynamics.step(heads, forcing).heads
    return heads, dynamics.theta_rz(heads, float(w.root_depth[k]))


def rollout_forecast(forecast: Forecast, k: int, days: int) -> dict[str, Tensor] | None:
    """The ``days`` = K forecast days agents see on day ``k`` of a rollout, feature → ``[1, K]``
    (``None`` when K = 0).

    Leads k+1 … k+K of ``forecast`` (issued on rollout day 0, lead 0 = that day): the forecast
    of the days after the day being rolled, as if it had been issued on that day. Leads past
    the forecast's last one repeat its last lead (persistence, the rule of
    :func:`~scmarl.envs.observations.forecast_features`).

    Raises:
        ValueError: ``k`` outside the forecast, or a forecast without Kc.

    Examples:
        >>> f = Forecast(torch.tensor([0.0, 1.0, 2.0, 3.0]), torch.tensor([4.0, 5.0, 6.0, 7.0]),
        ...              torch.ones(4), None, torch.arange(4))
        >>> rollout_forecast(f, 1, 3)["rain_mm"].tolist()
        [[2.0, 3.0, 3.0]]
        >>> rollout_forecast(f, 3, 2)["et0_mm"].tolist(), rollout_forecast(f, 0, 0)
        ([[7.0, 7.0]], None)
    """
    if not days:
        return None
    shifted = shifted_forecast(forecast, k)
    return {n: v.reshape(1, -1) for n, v in forecast_features(shifted, days).items()}


def shifted_forecast(forecast: Forecast, k: int) -> Forecast:
    """``forecast`` from its lead ``k`` on, as if issued ``k`` days later (lead 0 = lead k).

    Raises:
        ValueError: ``k`` outside the forecast.
    """
    h = int(forecast.rain_mm.shape[-1])
    if not 0 <= int(k) < h:
        raise ValueError(f"rollout day {k} is outside the forecast's {h} days")
    k = int(k)

    def cut(v: Tensor | None) -> Tensor | None:
        return None if v is None else v[..., k:]

    return Forecast(
        cut(forecast.rain_mm), cut(forecast.et0_mm), cut(forecast.kc), cut(forecast.tavg_c),
        torch.arange(h - k),
    )  # fmt: skip


def agents_forecast_days(agents: Sequence[RLScheduler]) -> int:
    """The most forecast days K any of ``agents`` observes (0: none; ``forecast_days``)."""
    return max((int(getattr(a, "forecast_days", 0) or 0) for a in agents), default=0)


def _needs_theta_rz(agent: RLScheduler) -> bool:
    layout = getattr(agent, "observation_layout", None)
    return bool(getattr(layout, "root_zone", False))


def zone_actions(
    agents: Sequence[RLScheduler],
    theta: Tensor,
    et0_mm: float | Tensor,
    kc: float | Tensor,
    rain_mm: float | Tensor,
    field: Field,
    *,
    forecast: Forecast | None = None,
    theta_rz: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Decisions c_i ``[M]`` (bool) and raw amounts a_i ``[M]`` [mm] (in [0, u_max]) of one-zone
    agents, agent i on row i of ``theta [M, N]``; on ``theta``'s device.

    Args:
        forecast: the forecast issued on the day (lead 0 = the day), for agents trained with
            ``forecast_days`` K > 0: they see its leads 1 … K (padded by persistence).
        theta_rz: θ_RZ per zone ``[M]``, for agents whose coordinator inputs are
            ``"root_zone"``: agent i sees entry i.

    Raises:
        ValueError: an agent needs a forecast or θ_RZ that is not given.
    """
    cs, amounts = [], []
    w = [torch.as_tensor(v, dtype=torch.float64).reshape(1) for v in (et0_mm, kc, rain_mm)]
    for i, agent in enumerate(agents):
        kw = {}
        k = int(getattr(agent, "forecast_days", 0) or 0)
        if k:
            if forecast is None:
                raise ValueError(
                    f"the decentralized agent of zone {field.zone_names[i]} observes a {k}-day "
                    f"forecast (forecast_days={k}) but none was given: run the season with "
                    f"SeasonConfig(forecast_horizon >= {k + 1})"
                )
            kw["forecast"] = rollout_forecast(forecast, 0, k)
        if _needs_theta_rz(agent):
            if theta_rz is None:
                raise ValueError(
                    f"the decentralized agent of zone {field.zone_names[i]} observes θ_RZ "
                    "(coordinator_inputs='root_zone') but none was given"
                )
            kw["theta_rz"] = torch.as_tensor(theta_rz, dtype=torch.float64)[i].reshape(1, 1)
        act = agent.act_batch(theta[i].reshape(1, 1, -1), *w, **kw)
        cs.append(bool(act.decision[0] == 1))
        amounts.append(act.raw_amounts_mm[0, 0].to(torch.float64))
    dev = theta.device
    _, u_max = field.irrigation_bounds_mm(torch.float64, dev)
    a = torch.stack(amounts).to(dev).clamp(min=0.0)
    return torch.tensor(cs, device=dev), torch.minimum(a, u_max)


def _plan_forecast(forecast: Forecast | None, weather: HorizonWeather, k_days: int) -> Forecast:
    """The forecast a rollout's agents read their forecast days from: ``forecast`` (it must
    cover the horizon), else the horizon's own weather."""
    if forecast is None or not k_days:
        return weather.as_forecast()
    if forecast.kc is None:
        raise ValueError("the agents' forecast needs Kc")
    h = int(forecast.rain_mm.shape[-1])
    if h < weather.days:
        raise ValueError(
            f"the forecast covers {h} days, fewer than the horizon's {weather.days}: it must be "
            "the forecast the horizon's weather is taken from"
        )
    return forecast


def _empty_plan(m: int, h: int, device=None) -> dict[str, Tensor]:
    z = torch.zeros(m, h, dtype=torch.float64, device=device)
    return {
        "zone_decisions": torch.zeros(m, h, dtype=torch.bool, device=device),
        "raw": z.clone(),
        "applied": z.clone(),
        "theta": torch.full((m, h), float("nan"), dtype=torch.float64, device=device),
    }


class AgentRollout:
    """Roll a joint policy (SCMARL, DMARL, centralized) over the horizon on the Richards model.

    Args:
        agents: the trained agents as an :class:`~scmarl.schedulers.rl.RLScheduler`.
        field: the field (its zones must be the agents'; default: the agents' own training
            field, else Lethbridge).
        steps_per_day: fixed solver steps per day of the rollout model (``None``: adaptive).
        device: device of the rollout model's state.
    """

    def __init__(
        self,
        agents: RLScheduler,
        field: Field | None = None,
        steps_per_day: int | None = DEFAULT_ROLLOUT_STEPS_PER_DAY,
        device: torch.device | str | None = None,
    ):
        self.agents = agents
        self.field = field or getattr(agents, "field", None) or Field.lethbridge()
        if agents.n_zones != self.field.n_zones:
            raise ValueError(
                f"the agents control {agents.n_zones} zones, the field has {self.field.n_zones}"
            )
        self.model = FieldDynamics.with_steps_per_day(self.field, steps_per_day, device=device)

    @property
    def name(self) -> str:
        return self.agents.name

    @property
    def forecast_days(self) -> int:
        """K, the forecast days after the rolled day the agents observe (0: none)."""
        return agents_forecast_days([self.agents])

    def plan(
        self,
        heads: Tensor,
        weather: HorizonWeather,
        *,
        stop_if_idle: bool = False,
        forecast: Forecast | None = None,
    ) -> HorizonPlan:
        """Roll out from ``heads [M, N]`` over ``weather.days`` days.

        Args:
            heads: the state estimate at the start of day 0.
            weather: forecast forcing of the horizon.
            stop_if_idle: stop after day 0 when the agents do not irrigate on it (a receding-
                horizon scheduler applies day 0 only, so the rest is then irrelevant).
            forecast: the day's forecast (lead 0 = day 0; the one ``weather`` is taken from,
                possibly longer): agents with ``forecast_days`` K see its leads k+1 … k+K on
                rollout day k (:func:`rollout_forecast`). Default: ``weather`` itself.
        """
        m, h = self.field.n_zones, weather.days
        out = _empty_plan(m, h, self.model.device)
        _, u_max = self.field.irrigation_bounds_mm(torch.float64, self.model.device)
        x = torch.as_tensor(heads, dtype=torch.float64, device=self.model.device).clone()
        n_fc = self.forecast_days
        fc = _plan_forecast(forecast, weather, n_fc)
        root_zone = _needs_theta_rz(self.agents)
        days = 0
        for k in range(h):
            th = self.model.theta(x)
            kw = {}
            if n_fc:
                kw["forecast"] = rollout_forecast(fc, k, n_fc)
            if root_zone:  # θ_RZ at the start of day k, at day k's rooting depth
                kw["theta_rz"] = self.model.theta_rz(x, float(weather.root_depth[k])).unsqueeze(0)
            act = self.agents.act_batch(
                th.unsqueeze(0), weather.et0_mm[k : k + 1], weather.kc[k : k + 1],
                weather.rain_mm[k : k + 1], **kw,
            )  # fmt: skip
            c = bool(act.decision[0] == 1)
            a = act.raw_amounts_mm[0].to(device=x.device, dtype=torch.float64)
            a = torch.minimum(a.clamp(min=0.0), u_max)
            u = a if c else torch.zeros_like(a)
            out["zone_decisions"][:, k] = c
            out["raw"][:, k], out["applied"][:, k] = a, u
            x, out["theta"][:, k] = horizon_day(self.model, x, u, weather, k)
            days = k + 1
            if stop_if_idle and k == 0 and not c:
                break
        zd = out["zone_decisions"]
        return HorizonPlan(zd[0].clone(), zd, out["raw"], out["applied"], out["theta"], days)


class DecentralizedRollout:
    """Roll the decentralized hybrid agents (one per zone) and unify their decisions.

    Args:
        zone_agents: zone name → the zone's trained one-zone agent (an ``RLScheduler`` of a
            ``"centralized"`` run on that zone; see :func:`load_decentralized_schedulers`).
        field: the field; every zone needs an agent (default: the agents' training field, else
            Lethbridge).
        rule: unification rule of :func:`unify_decisions`.
        steps_per_day: fixed solver steps per day of the rollout model (``None``: adaptive).
        device: device of the rollout model's state.
    """

    def __init__(
        self,
        zone_agents: Mapping[str, RLScheduler],
        field: Field | None = None,
        rule: str = DEFAULT_UNIFICATION,
        steps_per_day: int | None = DEFAULT_ROLLOUT_STEPS_PER_DAY,
        device: torch.device | str | None = None,
    ):
        first = next(iter(zone_agents.values()), None)
        self.field = field or getattr(first, "field", None) or Field.lethbridge()
        missing = [z for z in self.field.zone_names if z not in zone_agents]
        if missing:
            raise ValueError(f"no decentralized agent for zones {missing}")
        self.agents = [zone_agents[z] for z in self.field.zone_names]
        for z, a in zip(self.field.zone_names, self.agents, strict=True):
            if a.n_zones != 1:
                raise ValueError(f"the agent of zone {z} controls {a.n_zones} zones, not 1")
        self.rule = check_unification_rule(rule)
        self.model = FieldDynamics.with_steps_per_day(self.field, steps_per_day, device=device)

    @property
    def forecast_days(self) -> int:
        """K, the most forecast days after the rolled day a zone agent observes (0: none)."""
        return agents_forecast_days(self.agents)

    def zone_actions(
        self,
        theta: Tensor,
        weather: HorizonWeather,
        k: int,
        *,
        forecast: Forecast | None = None,
        theta_rz: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Every zone agent on its own zone's profile ``theta [M, N]`` with the forcing of day
        ``k``: (c_i ``[M]`` bool, raw a_i ``[M]`` [mm]). ``forecast`` is the forecast issued
        on rollout day 0 (default: ``weather``; agents with K forecast days see its leads
        k+1 … k+K), ``theta_rz`` ``[M]`` the rolled-out θ_RZ for ``"root_zone"`` agents."""
        w = (weather.et0_mm[k], weather.kc[k], weather.rain_mm[k])
        fc = None
        n_fc = self.forecast_days
        if n_fc:
            fc = shifted_forecast(_plan_forecast(forecast, weather, n_fc), k)
        return zone_actions(self.agents, theta, *w, self.field, forecast=fc, theta_rz=theta_rz)

    def plan(
        self,
        heads: Tensor,
        weather: HorizonWeather,
        *,
        stop_if_idle: bool = False,
        forecast: Forecast | None = None,
    ) -> HorizonPlan:
        """Roll every zone's agent on its zone (its own c_i), then unify the sequences.

        With ``stop_if_idle`` the rollout stops after day 0 when the unified c_0 is 0;
        ``forecast`` as in :meth:`AgentRollout.plan`.
        """
        m, h = self.field.n_zones, weather.days
        out = _empty_plan(m, h, self.model.device)
        x = torch.as_tensor(heads, dtype=torch.float64, device=self.model.device).clone()
        root_zone = any(_needs_theta_rz(a) for a in self.agents)
        days = 0
        for k in range(h):
            tz = self.model.theta_rz(x, float(weather.root_depth[k])) if root_zone else None
            c, a = self.zone_actions(
                self.model.theta(x), weather, k, forecast=forecast, theta_rz=tz
            )
            u = torch.where(c, a, torch.zeros_like(a))
            out["zone_decisions"][:, k], out["raw"][:, k], out["applied"][:, k] = c, a, u
            x, out["theta"][:, k] = horizon_day(self.model, x, u, weather, k)
            days = k + 1
            if stop_if_idle and k == 0 and not bool(unify_decisions(c[:, None], self.rule)[0]):
                break
        unified = unify_decisions(out["zone_decisions"][:, :days], self.rule)
        decisions = torch.zeros(h, dtype=torch.bool, device=unified.device)
        decisions[:days] = unified
        return HorizonPlan(
            decisions, out["zone_decisions"], out["raw"], out["applied"], out["theta"], days
        )


class DecentralizedScheduler:
    """The decentralized hybrid agents as a daily scheduler, without horizon or MPC: today's
    zone decisions are unified (:func:`unify_decisions`) and, on an irrigation day, every zone
    gets its own agent's amount a_i clipped into [u_min, u_max] (also a zone whose agent would
    not irrigate: its a_i is then small, the hybrid agents pay R_u·a_i whatever their c_i).

    Args:
        zone_agents: zone name → one-zone agent.
        rule: unification rule.
        name: label in outputs.
    """

    def __init__(
        self,
        zone_agents: Mapping[str, RLScheduler],
        rule: str = DEFAULT_UNIFICATION,
        name: str = "decentralized",
    ):
        self.zone_agents = dict(zone_agents)
        self.rule, self.name = check_unification_rule(rule), name
        self.last_zone_decisions: Tensor | None = None

    def reset(self) -> None:
        self.last_zone_decisions = None

    @property
    def forecast_days(self) -> int:
        """K, the most forecast days after today a zone agent observes (0: none)."""
        return agents_forecast_days(list(self.zone_agents.values()))

    @property
    def forecast_horizon(self) -> int | None:
        """Forecast days (lead 0 = today) the agents need from the season: K + 1, or ``None``
        when they see no forecast (as :attr:`RLScheduler.forecast_horizon`)."""
        k = self.forecast_days
        return k + 1 if k else None

    def spawn(self) -> DecentralizedScheduler:
        """A scheduler for another season of a batch: the same agents, its own state."""
        agents = {z: a.spawn() for z, a in self.zone_agents.items()}
        return DecentralizedScheduler(agents, self.rule, self.name)

    def decide(self, state: SchedulerInput) -> Decision:
        f = state.field
        missing = [z for z in f.zone_names if z not in self.zone_agents]
        if missing:
            raise ValueError(f"no decentralized agent for zones {missing}")
        agents = [self.zone_agents[z] for z in f.zone_names]
        theta = torch.as_tensor(state.theta, dtype=torch.float64)
        k = agents_forecast_days(agents)
        if k and state.forecast is None:
            raise ValueError(
                f"the {self.name} agents observe a {k}-day forecast (forecast_days={k}) but the "
                f"day's input has none: run the season with SeasonConfig(forecast_horizon >= "
                f"{k + 1}) (the SeasonRunner issues it for these agents)"
            )
        c, a = zone_actions(
            agents, theta, state.et0_mm, state.kc, state.rain_mm, f,
            forecast=state.forecast, theta_rz=state.theta_rz,
        )  # fmt: skip
        self.last_zone_decisions = c
        irrigate = bool(unify_decisions(c[:, None], self.rule)[0])
        if not irrigate:
            return Decision(False, torch.zeros_like(a))
        u_min, u_max = f.irrigation_bounds_mm(torch.float64)
        return Decision(True, torch.minimum(torch.maximum(a, u_min), u_max))


def load_decentralized_schedulers(run_dir, device: str | None = None) -> dict[str, RLScheduler]:
    """Zone name → :class:`~scmarl.schedulers.rl.RLScheduler` of a ``"decentralized"`` run."""
    from scmarl.training.trainer import load_decentralized_agents

    return {
        z: RLScheduler(t, name=f"decentralized_{z}")
        for z, t in load_decentralized_agents(run_dir, device=device).items()
    }
