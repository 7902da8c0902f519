"""Receding-horizon schedulers: agents give the decisions, the per-zone MPC the amounts
(paper §6.3, Figs. 4–5, Appendix A; docs/evaluation.md).

Each day :class:`HorizonMPCScheduler`

1. rolls the agents out over the horizon (:mod:`scmarl.schedulers.horizon`) from the day's state
   estimate with the forecast weather, which gives the decision sequence c_0..c_{H−1} and the
   agents' amounts (the MPC's warm start); agents trained with ``forecast_days=K`` see on each
   rollout day the forecast of the K days after it (the season issues H + K forecast days to
   them, :attr:`HorizonMPCScheduler.forecast_horizon`);
2. fixes that sequence and solves every zone's MPC (:class:`~scmarl.control.mpc.ZoneMPC`) on a
   zone model: the LSTM surrogate (:class:`~scmarl.control.models.SurrogateZoneModel`, the
   paper's) or the Richards solver itself (:class:`~scmarl.control.models.PhysicsZoneModel`);
3. applies day 0 only (receding horizon).

The schedulers of the paper's comparison (Table 4) are

* **SCMARL + MPC**: :func:`scmarl_mpc` — the SCMARL agents' rollout gives c;
* **LB-MA-MPC**: :func:`lb_ma_mpc` — the decentralized hybrid agents' rollouts, unified by a
  heuristic (majority vote by default), give c;

and any joint policy (DMARL, centralized) can drive the MPC the same way.

Days with c_0 = 0: only day 0 is applied, and on such a day the applied amount is 0 whatever
the MPC would return for the later days, so by default the rollout stops after day 0 and no MPC
is solved (``solve_idle_days=True`` solves anyway, for plots of the plans; the applied schedule
is identical).

The surrogate's look-back window (L − 1 past days of θ_RZ, water = irrigation + rain, Kc, ET0,
z_r) is the scheduler's own record of what it saw and applied earlier in the season (the
estimated θ_RZ, the observed weather); before L − 1 days have passed the window is padded with
the first day's values (zero irrigation, the day's observed rain and weather).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor

from scmarl.schedulers.base import Decision, SchedulerInput
from scmarl.schedulers.horizon import (
    AgentRollout,
    DecentralizedRollout,
    HorizonPlan,
    HorizonWeather,
)
from scmarl.schedulers.rl import RLScheduler
from scmarl.settings.control import (
    DEFAULT_UNIFICATION,
    HorizonMPCConfig,
)


class HorizonMPCScheduler:
    """Agents' horizon rollout → decisions c → per-zone MPC amounts → apply day 0.

    Args:
        rollout: an :class:`~scmarl.schedulers.horizon.AgentRollout` or
            :class:`~scmarl.schedulers.horizon.DecentralizedRollout`.
        config: horizon, zone model and step settings.
        surrogate: the field surrogate (``scmarl.surrogate.FieldSurrogate``), needed for
            ``config.model == "surrogate"``.
        mpc_config: weights and optimiser settings of the MPC (``scmarl.control.MPCConfig``).
        name: label in outputs.

    Attributes:
        log: one dict per day with the plan (decisions, the agents' and the MPC's amounts) and
            the MPC's statistics (evaluations, cost, wall time).
    """

    def __init__(
        self,
        rollout: AgentRollout | DecentralizedRollout,
        config: HorizonMPCConfig | None = None,
        *,
        surrogate=None,
        mpc_config=None,
        name: str | None = None,
    ):
        from scmarl.control.mpc import ZoneMPC

        self.rollout = rollout
        self.config = config or HorizonMPCConfig()
        if self.config.model == "surrogate":
            if surrogate is None:
                raise ValueError('model="surrogate" needs a trained surrogate (surrogate=...)')
            names = tuple(getattr(surrogate, "zone_names", ()) or ())
            if names and names != tuple(rollout.field.zone_names):
                raise ValueError(
                    f"the surrogate models zones {names}, the field has {rollout.field.zone_names}"
                )
        if isinstance(surrogate, torch.nn.Module):
            surrogate.requires_grad_(False)  # the MPC differentiates w.r.t. inputs only
        self.surrogate = surrogate
        self.field = rollout.field
        self.mpc = ZoneMPC(self.field, mpc_config)
        self.name = name or "horizon_mpc"
        self.log: list[dict[str, Any]] = []
        self._history: list[Tensor] = []

    @property
    def forecast_horizon(self) -> int | None:
        """Forecast days (lead 0 = today) the season issues to this scheduler when its agents
        observe K > 0 forecast days: H + K, so that on the horizon's last day k = H − 1 they
        still see the real forecast of days k+1 … k+K (``None`` at K = 0: the season's
        configured ``forecast_horizon``, which the MPC needs, as before; see
        :func:`~scmarl.evaluation.season.season_forecast_horizon`)."""
        k = int(getattr(self.rollout, "forecast_days", 0) or 0)
        return int(self.config.horizon) + k if k else None

    # ------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Forget the season's history (called by the runner at the start of a season)."""
        self.log, self._history = [], []

    def decide(self, state: SchedulerInput) -> Decision:
        """The day's c and u [mm]: the MPC's day-0 amounts under the agents' decision sequence."""
        cfg = self.config
        weather = HorizonWeather.from_input(state, cfg.horizon)
        t0 = time.perf_counter()
        plan = self.rollout.plan(
            state.heads, weather, stop_if_idle=not cfg.solve_idle_days, forecast=state.forecast
        )
        t_rollout = time.perf_counter() - t0
        c0 = bool(plan.decisions[0])
        entry: dict[str, Any] = {
            "day": state.day,
            "decisions": plan.decisions[: plan.days].int().tolist(),
            "zone_decisions": plan.zone_decisions[:, : plan.days].int().tolist(),
            "agent_mm": plan.raw_amounts_mm[:, : plan.days].tolist(),
            "rollout_s": t_rollout,
        }
        u = torch.zeros(self.field.n_zones, dtype=torch.float64)
        if c0 or cfg.solve_idle_days:
            sol = self.solve(state, weather, plan)
            entry.update(
                mpc_mm=sol.u_mm.tolist(),
                mpc_cost=None if sol.cost is None else sol.cost.tolist(),
                mpc_evaluations=sol.n_evaluations,
                mpc_success=sol.success,
                mpc_s=sol.wall_s,
            )
            if c0:
                u = sol.u_mm[:, 0].detach().clone()
        self.log.append(entry)
        self.remember(state, u)
        return Decision(c0, u.to(state.theta_rz.device))

    # ------------------------------------------------------------------ pieces
    def solve(self, state: SchedulerInput, weather: HorizonWeather, plan: HorizonPlan):
        """The MPC over the rolled-out days with the plan's decisions and warm start."""
        h = plan.days
        w = weather.truncated(h)
        c = plan.decisions[:h]
        u0 = plan.raw_amounts_mm[:, :h]
        return self.mpc.solve(self.model(state, w), c, u0)

    def model(self, state: SchedulerInput, w: HorizonWeather):
        """The zone model of the day (surrogate with the look-back window, or physics)."""
        from scmarl.control.models import PhysicsZoneModel, SurrogateZoneModel

        if self.config.model == "physics":
            kw = {}
            if self.config.physics_steps_per_day is not None:
                kw["steps_per_day"] = int(self.config.physics_steps_per_day)
            return PhysicsZoneModel(
                self.field, state.heads, w.rain_mm, w.et0_mm, w.kc, w.root_depth, w.canopy, **kw
            )
        past = self.past_window(state)
        theta0 = torch.as_tensor(state.theta_rz, dtype=torch.float64)
        return SurrogateZoneModel(
            self.surrogate, past, theta0, w.rain_mm, w.kc, w.et0_mm, w.root_depth
        )

    def past_window(self, state: SchedulerInput) -> Tensor:
        """The surrogate's L − 1 look-back days ``[M, L−1, 5]`` (padded at the season start by
        :func:`scmarl.surrogate.pad_past`; before any history, with the day's own features)."""
        from scmarl.surrogate import pad_past

        lookback = int(getattr(self.surrogate, "lookback", 5))
        rows = self._history[-(lookback - 1) :] or [
            surrogate_features(state, torch.zeros(self.field.n_zones))
        ]
        return pad_past(torch.stack(rows, 1), lookback)

    def remember(self, state: SchedulerInput, u_mm: Tensor) -> None:
        """Add a day the scheduler did not decide to its look-back history: ``state`` as it
        would have seen it and the amounts ``u_mm`` [mm] applied that day (``scmarl advise``
        warms a scheduler up this way from a field's past days)."""
        self._history.append(surrogate_features(state, u_mm))

    def __repr__(self) -> str:
        return f"HorizonMPCScheduler(name={self.name!r}, model={self.config.model!r})"


def surrogate_features(state: SchedulerInput, u_mm: Tensor) -> Tensor:
    """The surrogate's features ``[M, 5]`` of a day as a scheduler knows them: the θ_RZ it saw,
    applied u + observed rain [mm], observed Kc and ET0 [mm], rooting depth z_r [m]."""
    th = torch.as_tensor(state.theta_rz, dtype=torch.float64).cpu()
    m = th.shape[0]
    water = u_mm.to(torch.float64).cpu() + float(state.rain_mm)
    cols = [th, water] + [
        torch.full((m,), float(v), dtype=torch.float64)
        for v in (state.kc, state.et0_mm, state.root_depth)
    ]
    return torch.stack(cols, -1)


def scmarl_mpc(
    agents: RLScheduler,
    *,
    surrogate=None,
    config: HorizonMPCConfig | None = None,
    mpc_config=None,
    name: str | None = None,
    device: torch.device | str | None = None,
    field=None,
) -> HorizonMPCScheduler:
    """SCMARL + MPC: the joint agents' rollout gives c, the MPC the amounts (``device``: of the
    rollout model; ``field``: the field it models, default the agents' training field).

    ``agents`` may be any joint policy (SCMARL, DMARL, centralized). The default name is
    ``"{algo}+mpc"`` (``"{algo}+physics-mpc"`` with the physics model).

    Examples:
        >>> import tempfile
        >>> from scmarl.evaluation.season import SeasonConfig, SeasonRunner
        >>> from scmarl.training import TrainConfig, train
        >>> run = train(TrainConfig(episodes=2, num_envs=2, episode_days=2, steps_per_day=2,
        ...     optimization_steps=1, logger="none", progress=False,
        ...     out_dir=tempfile.mkdtemp())).run_dir
        >>> cfg = HorizonMPCConfig(horizon=2, model="physics", rollout_steps_per_day=2,
        ...                        physics_steps_per_day=2)
        >>> sched = scmarl_mpc(RLScheduler.from_run(run), config=cfg)
        >>> season = SeasonConfig(n_days=2, forecast_horizon=2, progress=False)
        >>> r = SeasonRunner(config=season).run(sched, seed=0)
        >>> sched.name, r.n_days, len(sched.log)
        ('scmarl+physics-mpc', 2, 2)
    """
    config = config or HorizonMPCConfig()
    rollout = AgentRollout(agents, field, steps_per_day=config.rollout_steps_per_day, device=device)
    suffix = "mpc" if config.model == "surrogate" else "physics-mpc"
    return HorizonMPCScheduler(
        rollout,
        config,
        surrogate=surrogate,
        mpc_config=mpc_config,
        name=name or f"{agents.algo}+{suffix}",
    )


def lb_ma_mpc(
    zone_agents: Mapping[str, RLScheduler],
    *,
    surrogate=None,
    rule: str = DEFAULT_UNIFICATION,
    config: HorizonMPCConfig | None = None,
    mpc_config=None,
    name: str | None = None,
    device: torch.device | str | None = None,
    field=None,
) -> HorizonMPCScheduler:
    """LB-MA-MPC: the decentralized agents' rollouts, unified by ``rule``, give c; the MPC the
    amounts (paper §6.3.1, Fig. 4; ``field``: the field it models, default the agents')."""
    config = config or HorizonMPCConfig()
    rollout = DecentralizedRollout(
        zone_agents, field, rule=rule, steps_per_day=config.rollout_steps_per_day, device=device
    )
    suffix = "" if config.model == "surrogate" else "-physics"
    return HorizonMPCScheduler(
        rollout,
        config,
        surrogate=surrogate,
        mpc_config=mpc_config,
        name=name or f"lb-ma-mpc{suffix}",
    )
