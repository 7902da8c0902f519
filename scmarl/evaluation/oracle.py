"""A perfect-information oracle per season: the best schedule found with the whole season's
true weather and the true initial state known (docs/oracle.md).

The oracle solves, over the whole season of T days and M zones (paper Appendix A; the MPC of
docs/model.md, extended from the MPC's 14 days to the season):

    min  Σ_i J_i(u_i) + R_c·Σ_t c_t      over c_t ∈ {0, 1}, c_t·u_min,i ≤ u_i,t ≤ c_t·u_max,i

with J_i the MPC objective :func:`~scmarl.control.mpc.mpc_cost` of zone i (Q_hi, Q_lo, R_u as
:class:`~scmarl.control.mpc.ZoneMPC` uses them: squared θ_RZ excursions out of the band plus
R_u per m of water) on the zone physics model
:class:`~scmarl.control.season_model.SeasonZoneModel` (the MPC's Richards model at 12 fixed
steps per day, run causally), and R_c the coordinator's price of an
irrigation event (:data:`scmarl.settings.env.DEFAULT_R_C`): without it every day could be an
event at no charge and the oracle would not be the field-wide coordinated schedule the
coordinator's reward asks for.

Method (:func:`solve_oracle`; the search itself is
:func:`scmarl.control.season_search.search_season`, this module is its season glue: the true
weather and state, the triggered rule's start, the replay and the gaps):

1. **Relaxation** — every day free per zone, u ∈ [0, u_max], no shared c, no R_c: a greedy
   day-by-day start, then the MPC's SCP over the season. Its cost ``relaxed_cost`` bounds the
   oracle's from below *if* both were global optima; the dynamics are non-convex, so it is a
   local optimum (reported as the best relaxed point found, the oracle's own schedule being one).
2. **Starting decision sets** — the relaxed amounts rounded (days where some zone's relaxed
   amount exceeds :data:`DEFAULT_ROUND_THRESHOLD_FRACTION`·u_min), grouped into events of
   :data:`DEFAULT_EVENT_QUANTA`·u_max of relaxed water, the triggered rule run on the model, and
   no irrigation at all; each gets its amounts by the fixed-decision SCP over the season.
3. **Local search** — remove an event day, shift one by :data:`DEFAULT_SHIFTS` days, or add one
   in a gap of :data:`DEFAULT_ADD_MIN_GAP_DAYS` days or more; a move's
   amounts are re-optimised by SCP on the events within :data:`DEFAULT_MOVE_WINDOW_DAYS` of it
   (the others fixed); a move is accepted when the total cost falls; budgets
   :data:`DEFAULT_MAX_MOVES` and :data:`DEFAULT_TIME_BUDGET_S`, shared by the searches from the
   :data:`DEFAULT_SEARCH_STARTS` best starts. A final SCP polishes all amounts of each.

:class:`ScheduleTable` replays a schedule in :class:`~scmarl.evaluation.season.SeasonRunner`,
:func:`evaluate_oracle` runs it through the season loop and :func:`oracle_gaps` gives each
scheduler's gap to it.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from scmarl.control.season_model import SeasonZoneModel
from scmarl.control.season_search import schedule_cost, search_season
from scmarl.evaluation.season import SeasonResult, SeasonRunner
from scmarl.field import Field
from scmarl.physics.root_zone import theta_profile
from scmarl.schedulers.base import Decision, Scheduler, SchedulerInput
from scmarl.schedulers.rules import TriggeredScheduler
from scmarl.settings.oracle import DEFAULT_EVENT_COST, OracleConfig
from scmarl.settings.season import SeasonConfig
from scmarl.weather.series import WeatherSeries

#: Names of the oracle that live with the search (:mod:`scmarl.control`) and the settings, for
#: users of this module.
__all__ = [
    "GAP_KEYS",
    "OracleConfig",
    "OracleResult",
    "ScheduleTable",
    "SeasonZoneModel",
    "evaluate_oracle",
    "oracle_gaps",
    "schedule_cost",
    "simulate_scheduler",
    "solve_oracle",
]


@dataclass
class OracleResult:
    """The oracle's schedule of one season.

    Attributes:
        decisions: c per day ``[T]`` (bool).
        amounts_mm: u ``[T, M]`` [mm] (0 on c = 0 days, within [u_min, u_max] on c = 1 days).
        theta_rz: the model's θ_RZ at the end of each day under the schedule ``[T, M]``.
        cost: Σ_i J_i + R_c·(events) of the schedule on the model.
        relaxed_cost: the relaxation's cost (best relaxed point found; see docs/oracle.md).
        optimality_gap: (cost − relaxed_cost) / cost: how far the oracle may be from optimal,
            measured against the relaxation (0 when cost is 0). It includes the events' price
            R_c·n_events, which the relaxation does not pay, so it is never small for a season
            that needs irrigation.
        tracking_gap: (cost − R_c·n_events − relaxed_cost) / (cost − R_c·n_events): the same
            without the events' price, i.e. the band and water cost that the shared decisions and
            u_min add to the relaxation (≥ 0: the oracle's schedule is a relaxed point).
        relaxed_amounts_mm: the relaxation's amounts ``[T, M]``.
        n_events: number of irrigation days.
        irrigation_mean_depth_mm: area-weighted mean seasonal depth [mm].
        start_costs: cost of each starting decision set after its SCP, name → cost.
        start_name: the start whose local search gave the schedule.
        moves_tried: local-search moves evaluated.
        moves_accepted: moves accepted.
        timings_s: wall time of each stage [s] (``relaxation``, ``starts``, ``local_search``,
            ``polish``, ``total``).
        dates: the season's dates.
        event_cost: R_c used.
    """

    decisions: np.ndarray
    amounts_mm: np.ndarray
    theta_rz: np.ndarray
    cost: float
    relaxed_cost: float
    optimality_gap: float
    tracking_gap: float
    relaxed_amounts_mm: np.ndarray
    n_events: int
    irrigation_mean_depth_mm: float
    start_costs: dict[str, float]
    start_name: str
    moves_tried: int
    moves_accepted: int
    timings_s: dict[str, float]
    dates: tuple = ()
    event_cost: float = DEFAULT_EVENT_COST

    def scheduler(self, name: str = "oracle") -> ScheduleTable:
        """The schedule as a :class:`ScheduleTable`."""
        return ScheduleTable(self.amounts_mm, self.decisions, name=name)


def simulate_scheduler(model: SeasonZoneModel, scheduler: Scheduler) -> tuple[np.ndarray, ...]:
    """A scheduler in closed loop on ``model`` with the true state and weather (no noise).

    Returns:
        (decisions ``[T]`` bool, applied amounts ``[T, M]`` [mm], θ_RZ ``[T, M]``); the runner's
        enforcement applies (u = 0 on c = 0 days, clipped to [0, u_max]).
    """
    f, m, horizon = model.field, model.n_zones, model.horizon
    zones = torch.arange(m, device=model.device)
    soil = f.soil_parameters(torch.float64, model.device)
    _, u_max = f.irrigation_bounds_mm(torch.float64, model.device)
    if hasattr(scheduler, "reset"):
        scheduler.reset()
    heads = model.heads.clone()
    dec = np.zeros(horizon, dtype=bool)
    amounts, thetas = np.zeros((horizon, m)), np.zeros((horizon, m))
    th_start = model.theta_rz(heads, zones, 0)
    for k in range(horizon):
        state = SchedulerInput(
            day=k,
            date=None,
            heads=heads.clone(),
            theta_rz=th_start,
            theta=theta_profile(heads, soil),
            rain_mm=float(model.rain_mm[k]),
            et0_mm=float(model.et0_mm[k]),
            kc=float(model.kc[k]),
            root_depth=float(model.root_depth[k]),
            field=f,
            canopy_fraction=float(model.canopy[k]),
        )
        c, u_raw = scheduler.decide(state)
        u = torch.as_tensor(u_raw, dtype=torch.float64, device=model.device).reshape(-1)
        u = u.expand(m) if u.numel() == 1 else u
        u = torch.minimum(torch.clamp(u, min=0.0), u_max) if c else torch.zeros(m).to(u)
        heads = model.step(heads, zones, k, u)
        dec[k], amounts[k] = bool(c), u.cpu().numpy()
        thetas[k] = model.theta_rz(heads, zones, k).cpu().numpy()
        if k + 1 < horizon:  # θ_RZ seen next morning: the same heads, the next day's z_r
            th_start = model.theta_rz(heads, zones, k + 1)
    return dec, amounts, thetas


def solve_oracle(
    field: Field | None = None,
    weather: WeatherSeries | None = None,
    config: SeasonConfig | None = None,
    *,
    oracle_config: OracleConfig | None = None,
    initial_heads: Tensor | None = None,
    device: torch.device | str | None = None,
    verbose: bool = False,
) -> OracleResult:
    """The perfect-information oracle of one season (see the module docstring).

    Args:
        field: the field (default :meth:`Field.lethbridge`).
        weather: the season's true weather (default
            :func:`~scmarl.evaluation.season.load_evaluation_weather`, Lethbridge CDA 2022).
        config: the season settings the schedulers are evaluated with (start, end or
            ``n_days``, crop schedule); only the season's days and crop schedule are used.
        oracle_config: the oracle's settings.
        initial_heads: true initial heads ``[M, N]`` (default ``field.initial_heads()``, as in
            :meth:`SeasonRunner.run`).
        device: device of the tensors.
        verbose: print each stage's cost and time.

    Returns:
        :class:`OracleResult`.

    Raises:
        ValueError: ``weather`` that is not a :class:`~scmarl.weather.series.WeatherSeries`, a
            season outside it, bad settings or heads.

    Examples:
        >>> cfg = SeasonConfig(n_days=3, progress=False)
        >>> res = solve_oracle(config=cfg, oracle_config=OracleConfig(max_moves=2))
        >>> res.amounts_mm.shape, res.relaxed_cost <= res.cost
        ((3, 3), True)
    """
    t_all = time.perf_counter()
    if weather is not None and not isinstance(weather, WeatherSeries):
        raise ValueError(f"weather must be a WeatherSeries, got {type(weather).__name__}")
    ocfg = oracle_config or OracleConfig()
    if not isinstance(ocfg, OracleConfig):
        raise ValueError("oracle_config must be an OracleConfig")
    runner = SeasonRunner(field, weather, config or SeasonConfig(progress=False), device)
    model = SeasonZoneModel.from_runner(runner, initial_heads, steps_per_day=ocfg.steps_per_day)

    def log(msg: str) -> None:
        if verbose:
            print(f"[oracle {time.perf_counter() - t_all:7.1f} s] {msg}", flush=True)

    # The triggered rule in closed loop on the true model: one of the search's starts.
    c_tr, u_tr, _ = simulate_scheduler(model, TriggeredScheduler(surplus="u_min"))
    triggered = (c_tr, torch.as_tensor(u_tr.T.copy(), device=model.device))
    found = search_season(model, ocfg, extra_starts={"triggered": triggered}, log=log)
    c, u, cost = found.decisions, found.amounts_mt, found.cost
    track = cost - ocfg.event_cost * int(c.sum())
    relaxed_cost = found.relaxed_cost
    timings = dict(found.timings_s, total=time.perf_counter() - t_all)
    w = model.field.area_weights.numpy()
    amounts = u.T.cpu().numpy().copy()
    return OracleResult(
        decisions=c.copy(),
        amounts_mm=amounts,
        theta_rz=found.theta_rz.T.cpu().numpy().copy(),
        cost=cost,
        relaxed_cost=relaxed_cost,
        optimality_gap=(cost - relaxed_cost) / cost if cost > 0 else 0.0,
        tracking_gap=(track - relaxed_cost) / track if track > 0 else 0.0,
        relaxed_amounts_mm=found.relaxed_amounts_mt.T.cpu().numpy().copy(),
        n_events=int(c.sum()),
        irrigation_mean_depth_mm=float((amounts.sum(0) * w).sum()),
        start_costs=found.start_costs,
        start_name=found.start_name,
        moves_tried=found.moves_tried,
        moves_accepted=found.moves_accepted,
        timings_s=timings,
        dates=runner.dates,
        event_cost=float(ocfg.event_cost),
    )


@dataclass
class ScheduleTable:
    """Replays a per-day, per-zone schedule (e.g. the oracle's) in the season loop.

    Day t of the season gets ``Decision(decisions[t], amounts_mm[t])``; days beyond the table
    get no irrigation. The schedule ignores the state, so the runner applies exactly these
    amounts when they respect its bounds ([0, u_max], 0 on c = 0 days).

    Attributes:
        amounts_mm: u ``[T, M]`` [mm].
        decisions: c ``[T]`` (default: days with some amount > 0).
        name: label in outputs.

    Examples:
        >>> s = ScheduleTable([[0.0, 0.0], [5.0, 6.0]])
        >>> s.decisions.tolist(), s.spawn() is not s
        ([False, True], True)
    """

    amounts_mm: Any
    decisions: Any = None
    name: str = "oracle"

    def __post_init__(self) -> None:
        a = np.asarray(self.amounts_mm, dtype=np.float64)
        if a.ndim != 2 or not np.isfinite(a).all() or (a < 0).any():
            raise ValueError(f"amounts_mm must be finite, >= 0 and [T, M]; got shape {a.shape}")
        d = (a > 0).any(1) if self.decisions is None else np.asarray(self.decisions)
        if d.shape != (a.shape[0],):
            raise ValueError(f"decisions must be [T] = [{a.shape[0]}]; got {d.shape}")
        self.amounts_mm, self.decisions = a, d.astype(bool)

    def spawn(self) -> ScheduleTable:
        """A copy for another season of a batch."""
        return ScheduleTable(self.amounts_mm.copy(), self.decisions.copy(), self.name)

    def decide(self, state: SchedulerInput) -> Decision:
        th = state.theta_rz
        t = int(state.day)
        if t >= self.amounts_mm.shape[0] or not self.decisions[t]:
            return Decision(False, torch.zeros_like(th))
        u = torch.as_tensor(self.amounts_mm[t], dtype=th.dtype, device=th.device)
        return Decision(True, u.clone())


#: Noise seeds of :func:`evaluate_oracle` (one season each).
DEFAULT_SEEDS = (0,)


def evaluate_oracle(
    oracle: OracleResult,
    field: Field | None = None,
    weather: WeatherSeries | None = None,
    config: SeasonConfig | None = None,
    *,
    seeds: Sequence[int] = DEFAULT_SEEDS,
    name: str = "oracle",
    device: torch.device | str | None = None,
) -> list[SeasonResult]:
    """The oracle's schedule through :class:`~scmarl.evaluation.season.SeasonRunner`, one season
    per seed, batched (use the same field, weather and :class:`SeasonConfig` as the other
    schedulers so that :func:`~scmarl.evaluation.metrics.season_metrics` compares them).

    Raises:
        ValueError: a schedule whose length is not the season's, no seeds.
    """
    if not seeds:
        raise ValueError("seeds must hold at least one seed")
    runner = SeasonRunner(field, weather, config or SeasonConfig(progress=False), device)
    if oracle.amounts_mm.shape[0] != len(runner.dates):
        raise ValueError(
            f"the oracle's schedule has {oracle.amounts_mm.shape[0]} days, the season "
            f"{len(runner.dates)}"
        )
    table = oracle.scheduler(name)
    return runner.run_batch([(table.spawn(), int(sd)) for sd in seeds], progress=False)


#: Metric keys of :func:`oracle_gaps`: gap name → the :func:`season_metrics` key it differences.
GAP_KEYS = {
    "gap_irrigation_mm": "irrigation_mean_depth_mm",
    "gap_irrigation_sum_zones_mm": "irrigation_total_sum_zones_mm",
    "gap_irrigation_events": "irrigation_events",
    "gap_yield_kg_m2": "yield_field_kg_m2",
    "gap_iwue_paper_kg_m3": "iwue_paper_kg_m3",
    "gap_iwue_physical_kg_m3": "iwue_physical_kg_m3",
    "gap_band_violation": "band_violation_integral_total",
    "gap_days_below_band": "days_below_band",
    "gap_days_above_band": "days_above_band",
}


def _scalar(v) -> float | None:
    if isinstance(v, Mapping):  # summarize(): {"mean": ..., "std": ...}
        v = v.get("mean")
    if v is None:
        return None
    if isinstance(v, list | tuple | np.ndarray):  # per zone: summed over the zones
        if any(x is None for x in v):
            return None
        return float(np.sum(np.asarray(v, dtype=np.float64)))
    return float(v)


def oracle_gaps(
    oracle_metrics: Mapping[str, Any], scheduler_metrics: Mapping[str, Any]
) -> dict[str, float | None]:
    """Each gap = scheduler − oracle, from two :func:`season_metrics` dicts (or two
    :func:`~scmarl.evaluation.metrics.summarize` dicts: their means are used).

    Keys (:data:`GAP_KEYS`): ``gap_irrigation_mm`` (area-weighted mean seasonal depth [mm]),
    ``gap_irrigation_sum_zones_mm`` (the paper's sum over zones [mm]),
    ``gap_irrigation_events`` (days with c = 1), ``gap_yield_kg_m2`` (field yield),
    ``gap_iwue_paper_kg_m3`` and ``gap_iwue_physical_kg_m3`` (IWUE in the paper's and the
    physical convention; negative: the scheduler is less efficient), ``gap_band_violation``
    (band-violation integral summed over zones [θ·day]), ``gap_days_below_band`` and
    ``gap_days_above_band`` (summed over zones). A gap is ``None`` where either value is.

    Examples:
        >>> o = {"irrigation_mean_depth_mm": 200.0, "iwue_paper_kg_m3": 1.2,
        ...      "days_below_band": [1, 0, 2]}
        >>> g = oracle_gaps(o, {"irrigation_mean_depth_mm": 250.0, "iwue_paper_kg_m3": 1.0,
        ...                     "days_below_band": [3, 1, 2]})
        >>> g["gap_irrigation_mm"], round(g["gap_iwue_paper_kg_m3"], 6), g["gap_days_below_band"]
        (50.0, -0.2, 3.0)
    """
    out: dict[str, float | None] = {}
    for gap, key in GAP_KEYS.items():
        if key not in oracle_metrics and key not in scheduler_metrics:
            continue
        a, b = _scalar(oracle_metrics.get(key)), _scalar(scheduler_metrics.get(key))
        out[gap] = None if a is None or b is None else b - a
    return out
