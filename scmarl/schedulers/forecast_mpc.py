"""The receding-horizon forecast MPC: the oracle's problem over the forecast, every day
(docs/oracle.md, "The forecast MPC").

Each day :class:`ForecastMPCScheduler`

1. builds the oracle's zone model (:class:`~scmarl.control.season_model.SeasonZoneModel`, the
   MPC's Richards model at 12 fixed steps per day) over the next H = 14 days from what a
   scheduler knows: the state *estimate* (``SchedulerInput.heads``, the EKF's) and the *noisy*
   forecast (``SchedulerInput.forecast``: rain, ET0, Kc; rooting depth and canopy from
   ``horizon_root_depth`` / ``horizon_canopy``);
2. solves the oracle's mixed-integer problem on it with the oracle's own search
   (:func:`~scmarl.control.season_search.search_season`, per-day budgets of
   :data:`~scmarl.settings.forecast_mpc.DEFAULT_DAILY_SEARCH`): band excursions, R_u per water,
   R_c per event, one field-wide c per day, per-zone amounts within [c·u_min, c·u_max];
3. applies day 0 of the plan (receding horizon).

Yesterday's plan shifted by one day is one of the search's starts (``extra_starts``); a day on
which not irrigating at all over the horizon costs no more than the cheapest possible event
(R_c + R_u·Σu_min) needs no search: no schedule with an event can be cheaper (every term of
the cost is ≥ 0). It learns nothing and uses no training run: the non-learning anchor with the
same information as the agents.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch
from torch import Tensor

from scmarl.control.season_model import SeasonZoneModel
from scmarl.control.season_search import schedule_cost, search_season
from scmarl.physics.units import MM_PER_M
from scmarl.schedulers.base import Decision, SchedulerInput
from scmarl.settings.forecast_mpc import ForecastMPCConfig

#: Name of the warm start among the search's starts (``SeasonSearchResult.start_costs``).
WARM_START_NAME = "previous_plan"
#: Name of the search result of a day whose search was skipped as provably idle.
IDLE_NAME = "provably_idle"


def forecast_window(
    state: SchedulerInput, horizon: int
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """The day's forecast forcing ``[H]`` each: rain [mm], ET0 [mm], Kc, rooting depth [m],
    canopy fraction (float64, ≥ 0), H = ``horizon`` or fewer where the forecast ends.

    Raises:
        ValueError: no forecast (or none with Kc) in ``state``: the season must be run with
            ``SeasonConfig(forecast_horizon=14)`` (``--forecast-horizon 14``).
    """
    fc = state.forecast
    if fc is None or fc.kc is None:
        raise ValueError(
            "the forecast MPC needs a weather forecast with Kc: run the season with "
            "SeasonConfig(forecast_horizon=14) (scmarl evaluate --forecast-horizon 14; "
            "scmarl compare sets it from --horizon)"
        )
    d = min(int(horizon), int(fc.rain_mm.shape[-1]))

    def series(x, fallback: float) -> Tensor:
        t = torch.full((d,), float(fallback)) if x is None else torch.as_tensor(x)[:d]
        # forecast noise never makes these negative; clamped so the model's checks always pass
        return t.detach().to(dtype=torch.float64, device="cpu").clamp(min=0.0).reshape(d)

    canopy = series(state.horizon_canopy, state.canopy_fraction).clamp(max=1.0)
    return (
        series(fc.rain_mm, 0.0),
        series(fc.et0_mm, 0.0),
        series(fc.kc, 0.0),
        series(state.horizon_root_depth, state.root_depth),
        canopy,
    )


def shifted_plan(
    decisions: np.ndarray, amounts_mt: Tensor, horizon: int
) -> tuple[np.ndarray, Tensor]:
    """A plan ``(c [T], u [M, T])`` moved one day on (day 1 becomes day 0) and cut or padded
    with idle days to ``horizon`` days: the next day's warm start.

    Examples:
        >>> c, u = shifted_plan(np.array([True, False, True]), torch.tensor([[5.0, 0, 7.0]]), 3)
        >>> c.tolist(), u.tolist()
        ([False, True, False], [[0.0, 7.0, 0.0]])
    """
    m = amounts_mt.shape[0]
    c = np.zeros(horizon, dtype=bool)
    u = torch.zeros(m, horizon, dtype=torch.float64)
    k = min(horizon, decisions.shape[0] - 1)
    if k > 0:
        c[:k] = decisions[1 : k + 1]
        u[:, :k] = amounts_mt[:, 1 : k + 1].to(torch.float64).cpu()
    return c, torch.where(torch.as_tensor(c)[None, :], u, 0.0)


class ForecastMPCScheduler:
    """Receding-horizon MPC of the oracle's problem on the state estimate and the forecast.

    Args:
        config: horizon, per-day search budgets, warm start (default
            :class:`~scmarl.settings.forecast_mpc.ForecastMPCConfig`).
        name: label in outputs.

    Attributes:
        log: one dict per day: ``day``, ``horizon``, ``plan`` (c over the horizon),
            ``cost`` (the plan's cost on the day's model), ``idle_cost`` (cost of not
            irrigating), ``skipped`` (provably idle: no search), ``start`` (the start whose
            search won), ``start_costs`` (every start's cost, by name), ``moves_tried``,
            ``plan_mm`` (u ``[M][H]`` [mm]) and ``wall_s`` (the decision's wall time [s]).

    Examples:
        >>> from scmarl.evaluation.season import SeasonConfig, SeasonRunner
        >>> from scmarl.settings.oracle import OracleConfig
        >>> cfg = ForecastMPCConfig(horizon=3, search=OracleConfig(max_moves=2))
        >>> season = SeasonConfig(n_days=2, forecast_horizon=3, progress=False)
        >>> sched = ForecastMPCScheduler(cfg)
        >>> r = SeasonRunner(config=season).run(sched, seed=0)
        >>> r.n_days, [e["horizon"] for e in sched.log]
        (2, [3, 3])
    """

    def __init__(self, config: ForecastMPCConfig | None = None, *, name: str = "forecast-mpc"):
        self.config = config or ForecastMPCConfig()
        if not isinstance(self.config, ForecastMPCConfig):
            raise ValueError("config must be a ForecastMPCConfig")
        self.name = name
        self.log: list[dict[str, Any]] = []
        self._previous: tuple[np.ndarray, Tensor] | None = None

    # ------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Forget the season (the log and yesterday's plan); the runner calls it first."""
        self.log, self._previous = [], None

    def spawn(self) -> ForecastMPCScheduler:
        """A scheduler for another season of a batch: the same settings, its own state."""
        return ForecastMPCScheduler(self.config, name=self.name)

    def decide(self, state: SchedulerInput) -> Decision:
        """Day 0 of the plan that minimises the oracle's cost over the forecast horizon.

        Raises:
            ValueError: the input carries no forecast (set ``SeasonConfig.forecast_horizon``).
        """
        t0 = time.perf_counter()
        c, u, entry = self.plan(state)
        entry["wall_s"] = time.perf_counter() - t0
        self.log.append(entry)
        u0 = u[:, 0] if bool(c[0]) else torch.zeros(u.shape[0], dtype=torch.float64)
        like = torch.as_tensor(state.theta_rz)
        return Decision(bool(c[0]), u0.to(dtype=like.dtype, device=like.device).clone())

    # ------------------------------------------------------------------ pieces
    def model(self, state: SchedulerInput) -> SeasonZoneModel:
        """The day's zone model: the state estimate driven by the forecast window."""
        rain, et0, kc, zr, canopy = forecast_window(state, self.config.horizon)
        heads = torch.as_tensor(state.heads, dtype=torch.float64).detach().cpu()
        return SeasonZoneModel(
            state.field,
            heads,
            rain,
            et0,
            kc,
            zr,
            canopy,
            steps_per_day=self.config.search.steps_per_day,
        )

    def plan(self, state: SchedulerInput) -> tuple[np.ndarray, Tensor, dict[str, Any]]:
        """The day's plan over the horizon: (c ``[H]``, u ``[M, H]`` [mm], its log entry)."""
        cfg, ocfg = self.config, self.config.search
        model = self.model(state)
        h, m = model.horizon, model.n_zones
        idle_c = np.zeros(h, dtype=bool)
        idle_u = torch.zeros(h, m, dtype=torch.float64)
        idle_cost = schedule_cost(
            model, idle_c, idle_u, mpc_config=ocfg.mpc, event_cost=ocfg.event_cost
        )
        u_min, _ = state.field.irrigation_bounds_mm(torch.float64)
        cheapest_event = ocfg.event_cost + ocfg.mpc.r_u / MM_PER_M * float(u_min.sum())
        entry: dict[str, Any] = {"day": int(state.day), "horizon": h, "idle_cost": idle_cost}
        if cfg.skip_provably_idle and idle_cost <= cheapest_event:
            c, u = idle_c, idle_u.T.contiguous()
            entry.update(
                cost=idle_cost, skipped=True, start=IDLE_NAME, start_costs={}, moves_tried=0
            )
        else:
            starts = {}
            if cfg.warm_start and self._previous is not None:
                prev = shifted_plan(*self._previous, h)
                if prev[0].any():  # an idle plan is the search's own "never" start
                    starts[WARM_START_NAME] = prev
            found = search_season(model, ocfg, extra_starts=starts)
            c, u = found.decisions.copy(), found.amounts_mt.detach().cpu().to(torch.float64)
            entry.update(
                cost=found.cost,
                skipped=False,
                start=found.start_name,
                start_costs=dict(found.start_costs),
                moves_tried=found.moves_tried,
            )
        entry["plan"] = c.astype(int).tolist()
        entry["plan_mm"] = u.tolist()
        self._previous = (c, u)
        return c, u, entry

    @property
    def decision_times_s(self) -> list[float]:
        """Wall time of every decision of the season so far [s]."""
        return [float(e["wall_s"]) for e in self.log]

    def __repr__(self) -> str:
        return f"ForecastMPCScheduler(name={self.name!r}, horizon={self.config.horizon})"


__all__ = [
    "IDLE_NAME",
    "WARM_START_NAME",
    "ForecastMPCScheduler",
    "forecast_window",
    "shifted_plan",
]
