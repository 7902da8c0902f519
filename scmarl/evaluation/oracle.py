"""A perfect-information oracle per season: the best schedule found with the whole season's
true weather and the true initial state known (docs/oracle.md).

The oracle solves, over the whole season of T days and M zones (paper Appendix A; the MPC of
docs/model.md, extended from the MPC's 14 days to the season):

    min  Σ_i J_i(u_i) + R_c·Σ_t c_t      over c_t ∈ {0, 1}, c_t·u_min,i ≤ u_i,t ≤ c_t·u_max,i

with J_i the MPC objective :func:`~scmarl.control.mpc.mpc_cost` of zone i (Q_hi, Q_lo, R_u as
:class:`~scmarl.control.mpc.ZoneMPC` uses them: squared θ_RZ excursions out of the band plus
R_u per m of water) on the zone physics model :class:`SeasonZoneModel` (the MPC's Richards
model at 12 fixed steps per day, run causally), and R_c the coordinator's price of an
irrigation event (:data:`scmarl.envs.rewards.DEFAULT_R_C`): without it every day could be an
event at no charge and the oracle would not be the field-wide coordinated schedule the
coordinator's reward asks for.

Method (:func:`solve_oracle`):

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

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch
from torch import Tensor

from scmarl.control.models import DEFAULT_MPC_STEPS_PER_DAY
from scmarl.control.mpc import MPCConfig, ZoneMPC, mpc_cost
from scmarl.dynamics import FieldDynamics
from scmarl.envs.rewards import DEFAULT_R_C
from scmarl.estimation.sensor import theta_profile
from scmarl.evaluation.season import SeasonConfig, SeasonResult, SeasonRunner
from scmarl.field import Field
from scmarl.physics.solver import DailyForcing, SolverConfig
from scmarl.physics.units import MM_PER_M
from scmarl.schedulers.base import Decision, Scheduler, SchedulerInput
from scmarl.schedulers.rules import TriggeredScheduler
from scmarl.weather.series import WeatherSeries

#: Fixed solver steps per day of the oracle's model (the MPC's physics model, 12 steps/day).
DEFAULT_STEPS_PER_DAY = DEFAULT_MPC_STEPS_PER_DAY
#: Solver backend on the CPU: the compiled column integrator (≈ 0.4 ms per column-day at 12
#: steps/day, batch-independent); elsewhere the solver's own choice.
CPU_BACKEND = "numba"
#: Price of one irrigation event, R_c (the coordinator's reward charges β_ca·R_c per event).
DEFAULT_EVENT_COST = DEFAULT_R_C
#: Rounding: a day is an event where some zone's relaxed amount exceeds this fraction of u_min.
DEFAULT_ROUND_THRESHOLD_FRACTION = 0.5
#: Grouping: relaxed water is gathered into events of these fractions of u_max (one start each).
DEFAULT_EVENT_QUANTA = (1.0, 0.75, 0.5)
#: Candidate amounts per zone and day of the greedy day-by-day start of the relaxation.
DEFAULT_GREEDY_GRID = 17
#: SCP outer iterations at most of the relaxed (every day free) problem.
DEFAULT_RELAXED_SCP_MAXITER = 8
#: SCP outer iterations at most of a starting decision set's fixed-decision problem.
DEFAULT_START_SCP_MAXITER = 8
#: SCP outer iterations at most when a local-search move is re-optimised.
DEFAULT_MOVE_SCP_MAXITER = 4
#: SCP outer iterations at most of the final polish of all amounts.
DEFAULT_FINAL_SCP_MAXITER = 10
#: Events within this many days of a move are re-optimised with it (the others stay fixed).
DEFAULT_MOVE_WINDOW_DAYS = 10
#: Shifts [days] tried for each event day in the local search.
DEFAULT_SHIFTS = (-1, 1)
#: An event is tried in the middle of every gap between events at least this long [days].
DEFAULT_ADD_MIN_GAP_DAYS = 6
#: The local search runs from this many of the best starting decision sets in turn (the
#: budgets below are shared); the best result is kept.
DEFAULT_SEARCH_STARTS = 2
#: Local-search moves (re-optimisations) at most (≈ 1–2 s each on the 113-day season).
DEFAULT_MAX_MOVES = 150
#: Wall-time budget of the local search [s] (all searches together; checked between moves).
DEFAULT_TIME_BUDGET_S = 180.0
#: Tolerance [mm] below which an amount counts as zero when schedules are checked.
AMOUNT_TOL_MM = 1e-9


@dataclass(frozen=True)
class OracleConfig:
    """Settings of :func:`solve_oracle`.

    Attributes:
        mpc: weights (Q_hi, Q_lo, R_u) and SCP settings; the ``scp_maxiter`` of each stage is
            set from the fields below.
        event_cost: R_c per irrigation event.
        steps_per_day: fixed solver steps per day of the model.
        round_threshold_fraction: rounding threshold as a fraction of u_min.
        event_quanta: event sizes of the grouping starts, as fractions of u_max.
        greedy_grid: candidate amounts per zone of the greedy start.
        relaxed_scp_maxiter: SCP iterations of the relaxation.
        start_scp_maxiter: SCP iterations per starting decision set.
        move_scp_maxiter: SCP iterations per local-search move.
        final_scp_maxiter: SCP iterations of the final polish.
        move_window_days: re-optimisation window of a move [days].
        shifts: shifts tried per event [days].
        add_min_gap_days: an event is tried in the middle of every gap between events at
            least this long [days] (0: no added events).
        search_starts: the local search runs from this many of the best starts in turn.
        max_moves: local-search moves at most, all searches together (0: no local search).
        time_budget_s: wall time of the local search at most, all searches together [s].

    Examples:
        >>> OracleConfig().event_cost, OracleConfig().shifts
        (1000.0, (-1, 1))
        >>> OracleConfig(max_moves=-1)
        Traceback (most recent call last):
        ...
        ValueError: OracleConfig.max_moves must be an integer >= 0, got -1
    """

    mpc: MPCConfig = field(default_factory=lambda: MPCConfig(method="scp", jacobian="fd"))
    event_cost: float = DEFAULT_EVENT_COST
    steps_per_day: int = DEFAULT_STEPS_PER_DAY
    round_threshold_fraction: float = DEFAULT_ROUND_THRESHOLD_FRACTION
    event_quanta: tuple[float, ...] = DEFAULT_EVENT_QUANTA
    greedy_grid: int = DEFAULT_GREEDY_GRID
    relaxed_scp_maxiter: int = DEFAULT_RELAXED_SCP_MAXITER
    start_scp_maxiter: int = DEFAULT_START_SCP_MAXITER
    move_scp_maxiter: int = DEFAULT_MOVE_SCP_MAXITER
    final_scp_maxiter: int = DEFAULT_FINAL_SCP_MAXITER
    move_window_days: int = DEFAULT_MOVE_WINDOW_DAYS
    shifts: tuple[int, ...] = DEFAULT_SHIFTS
    add_min_gap_days: int = DEFAULT_ADD_MIN_GAP_DAYS
    search_starts: int = DEFAULT_SEARCH_STARTS
    max_moves: int = DEFAULT_MAX_MOVES
    time_budget_s: float = DEFAULT_TIME_BUDGET_S

    def __post_init__(self) -> None:
        for k in ("event_cost", "round_threshold_fraction", "time_budget_s"):
            v = getattr(self, k)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"OracleConfig.{k} must be a finite number >= 0, got {v!r}")
        for k in (
            "steps_per_day",
            "greedy_grid",
            "relaxed_scp_maxiter",
            "start_scp_maxiter",
            "move_scp_maxiter",
            "final_scp_maxiter",
            "search_starts",
        ):
            v = getattr(self, k)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"OracleConfig.{k} must be an integer >= 1, got {v!r}")
        for k in ("max_moves", "move_window_days", "add_min_gap_days"):
            v = getattr(self, k)
            if not (isinstance(v, int) and v >= 0):
                raise ValueError(f"OracleConfig.{k} must be an integer >= 0, got {v!r}")
        if self.greedy_grid < 2:
            raise ValueError(f"OracleConfig.greedy_grid must be >= 2, got {self.greedy_grid}")
        if any(not (math.isfinite(q) and 0 < q) for q in self.event_quanta):
            raise ValueError(f"OracleConfig.event_quanta must be > 0, got {self.event_quanta}")
        if any(int(s) != s or s == 0 for s in self.shifts):
            raise ValueError(f"OracleConfig.shifts must be non-zero integers, got {self.shifts}")
        if not isinstance(self.mpc, MPCConfig):
            raise ValueError("OracleConfig.mpc must be an MPCConfig")


def _series(x, name: str, horizon: int | None, device) -> Tensor:
    t = torch.as_tensor(x, dtype=torch.float64, device=device)
    if t.dim() != 1 or t.shape[0] < 1 or (horizon is not None and t.shape[0] != horizon):
        want = "[T]" if horizon is None else f"[T] = [{horizon}]"
        raise ValueError(f"{name} must be a field-wide daily series {want}; got {tuple(t.shape)}")
    if not bool(torch.isfinite(t).all()) or bool((t < 0).any()):
        raise ValueError(f"{name} must be finite and >= 0")
    return t


class SeasonZoneModel:
    """The MPC's Richards zone model over a whole season, run causally (a
    :class:`~scmarl.control.models.ZoneModel`).

    The same physics as :class:`~scmarl.control.models.PhysicsZoneModel` (fixed steps per day,
    θ_RZ with day k's rooting depth) on field-wide daily weather, but :meth:`predict` exploits
    causality: θ_k depends on u_0..u_k only. A candidate that equals the first candidate of its
    zone up to day j starts from that candidate's state at day j, and the first candidate from
    the cached trajectory of the previous call up to its first difference. A forward-difference
    Jacobian (u + δ·e_j for every free day j) then costs Σ_j (T − j) column-days instead of
    T·(1 + F), and a local change late in the season only the days after it. Not differentiable
    (use the SCP method with ``jacobian="fd"``).

    Args:
        field: the field.
        heads: initial heads ``[M, N]`` [m].
        rain_mm: rain ``[T]`` [mm/day].
        et0_mm: ET0 ``[T]`` [mm/day].
        kc: crop coefficient ``[T]``.
        root_depth: rooting depth ``[T]`` [m].
        canopy: canopy fraction ``[T]``.
        steps_per_day: fixed solver steps per day.
        device: device of the tensors.

    Raises:
        ValueError: series that are not ``[T]``, negative or non-finite; bad heads.

    Examples:
        >>> f = Field.lethbridge()
        >>> m = SeasonZoneModel(f, f.initial_heads(), [0.0] * 3, [5.0] * 3, [1.0] * 3,
        ...                     [0.5] * 3, [1.0] * 3, steps_per_day=2)
        >>> u = torch.zeros(3, 2, 3, dtype=torch.float64); u[:, 1, 2] = 10.0
        >>> th = m.predict(u)
        >>> bool((th[:, 0, :2] == th[:, 1, :2]).all()), bool((th[:, 1, 2] > th[:, 0, 2]).all())
        (True, True)
    """

    def __init__(
        self,
        field: Field,
        heads: Tensor,
        rain_mm,
        et0_mm,
        kc,
        root_depth,
        canopy,
        *,
        steps_per_day: int = DEFAULT_STEPS_PER_DAY,
        device: torch.device | str | None = None,
    ):
        m, n = field.n_zones, field.grid.n_nodes
        h = torch.as_tensor(heads, dtype=torch.float64, device=device)
        if h.shape != (m, n) or not bool(torch.isfinite(h).all()):
            raise ValueError(f"heads must be finite [M, N] = [{m}, {n}]; got {tuple(h.shape)}")
        self.field, self.n_zones, self.heads, self.device = field, m, h, h.device
        self.rain_mm = _series(rain_mm, "rain_mm", None, device)
        self.horizon = int(self.rain_mm.shape[0])
        self.et0_mm = _series(et0_mm, "et0_mm", self.horizon, device)
        self.kc = _series(kc, "kc", self.horizon, device)
        self.root_depth = _series(root_depth, "root_depth", self.horizon, device)
        self.canopy = _series(canopy, "canopy", self.horizon, device)
        if bool((self.canopy > 1).any()):
            raise ValueError("canopy must lie in [0, 1]")
        zr = self.root_depth.unsqueeze(-1).expand(self.horizon, m).contiguous()
        self._weights = field.grid.root_zone_weights(zr).to(h.device)  # [T, M, N]
        backend = CPU_BACKEND if h.device.type == "cpu" else "auto"
        config = SolverConfig(steps_per_day=int(steps_per_day), backend=backend)
        self.dynamics = FieldDynamics(field, config, device=h.device)
        self.solver = self.dynamics.solver
        self._ref: tuple[Tensor, Tensor, Tensor] | None = None  # (u [M,T], heads, theta)
        #: column-days simulated so far (a cost counter)
        self.column_days = 0

    @classmethod
    def from_runner(
        cls,
        runner: SeasonRunner,
        heads: Tensor | None = None,
        *,
        steps_per_day: int = DEFAULT_STEPS_PER_DAY,
    ) -> SeasonZoneModel:
        """The model of ``runner``'s season: its true weather, Kc and crop schedule, and the
        true initial heads (``field.initial_heads()`` unless ``heads`` is given, as in
        :meth:`SeasonRunner.run`)."""
        sl = slice(runner.i0, runner.i1 + 1)
        doy = torch.as_tensor(runner.weather.day_of_year[sl])
        cs = runner.config.crop_schedule
        dev = runner.device
        h0 = runner.field.initial_heads(device=dev) if heads is None else heads
        return cls(
            runner.field,
            h0,
            runner.rain_all[sl],
            runner.et0_all[sl],
            runner.kc_all[sl],
            cs.rooting_depth(doy).to(torch.float64),
            cs.canopy(doy).to(torch.float64),
            steps_per_day=steps_per_day,
            device=dev,
        )

    def step(self, heads: Tensor, zones: Tensor, day: int, u_mm: Tensor) -> Tensor:
        """Columns ``heads [C, N]`` of zones ``zones [C]`` advanced over ``day`` with ``u_mm``
        ``[C]``."""
        c = heads.shape[0]
        self.column_days += c
        full = (c,)
        forcing = DailyForcing(
            rain_mm=self.rain_mm[day].expand(full),
            irrigation_mm=u_mm,
            et0_mm=self.et0_mm[day].expand(full),
            kc=self.kc[day].expand(full),
            root_depth=self.root_depth[day].expand(full),
            canopy_fraction=self.canopy[day].expand(full),
        )
        return self.dynamics.of_zones(zones).step(heads, forcing).heads

    def theta_rz(self, heads: Tensor, zones: Tensor, day: int) -> Tensor:
        """θ_RZ ``[C]`` of columns at the end of ``day``."""
        th = self.dynamics.of_zones(zones).theta(heads)
        return (self._weights[day, zones] * th).sum(-1)

    def predict(self, u_mm: Tensor) -> Tensor:
        """θ_RZ ``[M, T]`` or ``[M, B, T]`` at the end of each day for amounts ``u_mm`` [mm]."""
        m, horizon = self.n_zones, self.horizon
        if not isinstance(u_mm, Tensor) or u_mm.dim() not in (2, 3):
            raise ValueError("u_mm must be a tensor [M, T] or [M, B, T]")
        if u_mm.shape[0] != m or u_mm.shape[-1] != horizon:
            raise ValueError(f"u_mm must be [M, T] or [M, B, T], M = {m}, T = {horizon}")
        u = u_mm.detach().to(dtype=torch.float64, device=self.device)
        if not bool(torch.isfinite(u).all()):
            raise ValueError("u_mm must be finite")
        squeeze = u.dim() == 2
        if squeeze:
            u = u.unsqueeze(1)
        with torch.no_grad():
            th = self._predict(u)
        return th.squeeze(1) if squeeze else th

    def _predict(self, u: Tensor) -> Tensor:
        m, b, horizon = u.shape
        n = self.heads.shape[-1]
        dev = self.device
        if self._ref is None:
            ref_u = None
            ref_h = torch.empty(horizon + 1, m, n, dtype=torch.float64, device=dev)
            ref_h[0] = self.heads
            ref_th = torch.empty(m, horizon, dtype=torch.float64, device=dev)
            d0 = torch.zeros(m, dtype=torch.long, device=dev)
        else:
            ref_u, ref_h, ref_th = self._ref
            d0 = _first_difference(u[:, 0], ref_u)
        start = torch.cat([d0[:, None], _first_difference(u[:, 1:], u[:, :1])], 1)  # [M, B]
        new_h, new_th = ref_h.clone(), ref_th.clone()
        out = torch.empty(m, b, horizon, dtype=torch.float64, device=dev)
        k0 = int(start.min())
        out[:, :, :k0] = ref_th[:, None, :k0]
        heads = torch.empty(m, b, n, dtype=torch.float64, device=dev)
        zone_of = torch.arange(m, device=dev)[:, None].expand(m, b)
        for k in range(k0, horizon):
            base_now = new_h[k]  # the first candidate's heads at the start of day k
            newly = start == k
            if bool(newly.any()):
                heads[newly] = base_now[zone_of[newly]]
            active = start <= k
            zi, bi = active.nonzero(as_tuple=True)
            h = self.step(heads[zi, bi], zi, k, u[zi, bi, k])
            heads[zi, bi] = h
            day_th = torch.zeros(m, b, dtype=torch.float64, device=dev)
            day_th[zi, bi] = self.theta_rz(h, zi, k)
            base_active = active[:, 0]
            base_th = torch.where(base_active, day_th[:, 0], ref_th[:, k])
            out[:, :, k] = torch.where(active, day_th, base_th[:, None])
            new_th[:, k] = base_th
            new_h[k + 1] = torch.where(base_active[:, None], heads[:, 0], ref_h[k + 1])
        self._ref = (u[:, 0].clone(), new_h, new_th)
        return out


def _first_difference(a: Tensor, b: Tensor) -> Tensor:
    """The first day index where ``a`` and ``b`` differ along the last dimension (its length
    where they never do)."""
    ne = a != b
    idx = ne.to(torch.int8).argmax(-1)
    return torch.where(ne.any(-1), idx, torch.full_like(idx, a.shape[-1]))


class _FixedPlusModel:
    """A zone model whose amounts are ``fixed + u`` (the days outside a move's window)."""

    def __init__(self, inner: SeasonZoneModel, fixed_mt: Tensor):
        self.inner, self.fixed = inner, fixed_mt
        self.n_zones, self.horizon = inner.n_zones, inner.horizon

    def predict(self, u_mm: Tensor) -> Tensor:
        f = self.fixed if u_mm.dim() == 2 else self.fixed.unsqueeze(1)
        return self.inner.predict(u_mm + f)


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


def schedule_cost(
    model: SeasonZoneModel,
    decisions,
    amounts_mm,
    *,
    mpc_config: MPCConfig | None = None,
    event_cost: float = DEFAULT_EVENT_COST,
) -> float:
    """The oracle's objective of a schedule on ``model``: Σ_i J_i + R_c·Σ_t c_t.

    Args:
        model: the season model.
        decisions: c ``[T]`` (0/1 or bool).
        amounts_mm: u ``[T, M]`` [mm] (taken as given; zeroed where c = 0).
        mpc_config: weights (default :class:`~scmarl.control.mpc.MPCConfig`).
        event_cost: R_c.

    Raises:
        ValueError: shapes that do not match the model.
    """
    cfg = mpc_config or MPCConfig()
    c = torch.as_tensor(np.asarray(decisions), device=model.device).to(torch.bool).reshape(-1)
    u = torch.as_tensor(np.asarray(amounts_mm, dtype=np.float64), device=model.device)
    if c.shape != (model.horizon,) or u.shape != (model.horizon, model.n_zones):
        raise ValueError(
            f"decisions must be [T] = [{model.horizon}] and amounts_mm [T, M] = "
            f"[{model.horizon}, {model.n_zones}]; got {tuple(c.shape)}, {tuple(u.shape)}"
        )
    u_mt = torch.where(c[None, :], u.T, 0.0)
    lo, hi = model.field.band(torch.float64, model.device)
    th = model.predict(u_mt)
    j = mpc_cost(th, u_mt, lo, hi, cfg.q_hi, cfg.q_lo, cfg.r_u).sum()
    return float(j) + float(event_cost) * int(c.sum())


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


def _greedy_relaxed(model: SeasonZoneModel, mpc: ZoneMPC, grid: int) -> Tensor:
    """Day by day, the amount per zone in [0, u_max] that minimises the day's own cost (a grid
    search, then a finer one around the best); a warm start of the relaxation ``[M, T]``."""
    m, horizon = model.n_zones, model.horizon
    cfg = mpc.config
    u_max = mpc.u_max
    zones = torch.arange(m, device=model.device).repeat_interleave(grid)
    frac = torch.linspace(0.0, 1.0, grid, dtype=torch.float64, device=model.device)
    heads = model.heads.clone()
    out = torch.zeros(m, horizon, dtype=torch.float64, device=model.device)
    r = cfg.r_u / MM_PER_M
    lo, hi = mpc.nu_lo[zones], mpc.nu_hi[zones]
    for k in range(horizon):
        cand = (u_max[:, None] * frac[None, :]).reshape(-1)
        width = u_max / (grid - 1)
        for _ in range(2):
            h = model.step(heads[zones], zones, k, cand)
            th = model.theta_rz(h, zones, k)
            over, under = torch.clamp(th - hi, min=0.0), torch.clamp(lo - th, min=0.0)
            j = (cfg.q_hi * over**2 + cfg.q_lo * under**2 + r * cand).reshape(m, grid)
            best = cand.reshape(m, grid).gather(1, j.argmin(1, keepdim=True)).squeeze(1)
            lo_c = torch.clamp(best - width, min=0.0)
            hi_c = torch.minimum(best + width, u_max)
            cand = (lo_c[:, None] + (hi_c - lo_c)[:, None] * frac[None, :]).reshape(-1)
            width = (hi_c - lo_c) / (grid - 1)
        out[:, k] = best
        heads = model.step(heads, torch.arange(m, device=model.device), k, best)
    return out


def _group_events(relaxed_mt: Tensor, quantum_mm: Tensor, threshold_mm: Tensor) -> np.ndarray:
    """Events that gather the relaxed water: an event on the first day some zone needs more than
    ``threshold_mm``; it covers the following days until some zone's relaxed water since the
    event reaches its ``quantum_mm``; the next event is on the next day with a need."""
    u = relaxed_mt.cpu().numpy()
    q, thr = quantum_mm.cpu().numpy(), threshold_mm.cpu().numpy()
    horizon = u.shape[1]
    dec = np.zeros(horizon, dtype=bool)
    acc = None
    for k in range(horizon):
        if acc is not None:
            acc = acc + u[:, k]
            if bool((acc <= q).all()):
                continue
            acc = None
        if bool((u[:, k] > thr).any()):
            dec[k] = True
            acc = u[:, k].copy()
    return dec


class _Search:
    """The state of one oracle solve: the model, the MPCs and the best schedule so far."""

    def __init__(self, model: SeasonZoneModel, cfg: OracleConfig, device):
        self.model, self.cfg = model, cfg
        f = model.field
        self.mpc = ZoneMPC(f, cfg.mpc, device)
        self.u_min, self.u_max = self.mpc.u_min, self.mpc.u_max
        self.r = cfg.mpc.r_u / MM_PER_M

    def solver(self, maxiter: int, field: Field | None = None) -> ZoneMPC:
        c = replace(self.cfg.mpc, method="scp", jacobian="fd", scp_maxiter=int(maxiter))
        return ZoneMPC(field or self.model.field, c, self.mpc.device)

    def total(self, c: np.ndarray, u_mt: Tensor) -> float:
        th = self.model.predict(u_mt)
        return float(self.mpc.cost(th, u_mt).sum()) + self.cfg.event_cost * int(c.sum())

    def solve_fixed(self, c: np.ndarray, u0_mt: Tensor, maxiter: int) -> tuple[Tensor, float]:
        """Amounts for decisions ``c`` from ``u0`` (clipped into the bounds) and their cost."""
        if not c.any():
            z = torch.zeros_like(u0_mt)
            return z, self.total(c, z)
        sol = self.solver(maxiter).solve(self.model, torch.as_tensor(c), u0_mt)
        return sol.u_mm, float(sol.cost.sum()) + self.cfg.event_cost * int(c.sum())

    def solve_window(
        self, c: np.ndarray, u_mt: Tensor, day: int, maxiter: int
    ) -> tuple[Tensor, float]:
        """Re-optimise the events within the move window of ``day``, the others fixed."""
        horizon = c.shape[0]
        w = self.cfg.move_window_days
        win = np.zeros(horizon, dtype=bool)
        win[max(0, day - w) : min(horizon, day + w + 1)] = True
        cw = c & win
        if not cw.any():
            return u_mt, self.total(c, u_mt)
        cw_t = torch.as_tensor(cw, device=u_mt.device)
        fixed = torch.where(cw_t[None, :], 0.0, u_mt)
        sol = self.solver(maxiter).solve(_FixedPlusModel(self.model, fixed), cw_t, u_mt)
        u_new = fixed + sol.u_mm
        cost = float(sol.cost.sum()) + self.r * float(fixed.sum())
        return u_new, cost + self.cfg.event_cost * int(c.sum())


def _check_schedule(c: np.ndarray, u_mt: Tensor, u_min: Tensor, u_max: Tensor) -> None:
    u = u_mt.cpu().numpy()
    lo, hi = u_min.cpu().numpy()[:, None], u_max.cpu().numpy()[:, None]
    on = c[None, :]
    ok = np.where(on, (u >= lo - 1e-9) & (u <= hi + 1e-9), np.abs(u) <= AMOUNT_TOL_MM)
    if not ok.all():
        raise RuntimeError("internal error: the oracle's schedule breaks c·u_min ≤ u ≤ c·u_max")


def _local_search(
    s: _Search,
    c: np.ndarray,
    u: Tensor,
    cost: float,
    ocfg: OracleConfig,
    t0: float,
    counts: dict[str, int],
    seen: set[tuple],
    log,
) -> tuple[np.ndarray, Tensor, float]:
    """Passes over the moves (:func:`_moves`) of the current schedule, accepting each move that
    lowers the cost, until a pass improves nothing or the budgets (counted in ``counts`` since
    ``t0``, shared by all searches) are spent."""
    seen.add(tuple(np.flatnonzero(c)))
    improved = True
    while improved:
        improved = False
        for day, new in _moves(c, u, ocfg.shifts, ocfg.add_min_gap_days):
            if counts["tried"] >= ocfg.max_moves or time.perf_counter() - t0 > ocfg.time_budget_s:
                return c, u, cost
            if (day is not None and not c[day]) or (new is not None and c[new]):
                continue  # made invalid by a move accepted earlier in this pass
            c2, u2 = c.copy(), u.clone()
            if day is not None:  # remove (new is None) or shift an event
                c2[day] = False
                if new is not None:
                    u2[:, new] = u2[:, day]
                u2[:, day] = 0.0
            if new is not None:  # shift or add (its amounts start at u_min)
                c2[new] = True
            key = tuple(np.flatnonzero(c2))
            if key in seen:
                continue
            seen.add(key)
            counts["tried"] += 1
            where = day if new is None else new
            u2, cost2 = s.solve_window(c2, u2, where, ocfg.move_scp_maxiter)
            if cost2 < cost - 1e-9:
                counts["accepted"] += 1
                what = "removed" if new is None else ("added" if day is None else f"→ {new}")
                log(
                    f"move {counts['tried']}: day {where if day is None else day} {what}, "
                    f"cost {cost:.2f} → {cost2:.2f}"
                )
                cost, c, u, improved = cost2, c2, u2, True
    return c, u, cost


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
    f, horizon = model.field, model.horizon
    s = _Search(model, ocfg, device)
    timings: dict[str, float] = {}

    def log(msg: str) -> None:
        if verbose:
            print(f"[oracle {time.perf_counter() - t_all:7.1f} s] {msg}", flush=True)

    # 1. relaxation: every day free per zone, u in [0, u_max], no R_c
    t0 = time.perf_counter()
    relaxed_field = f.with_zones([replace(z, u_min_mm=0.0) for z in f.zones])
    u_greedy = _greedy_relaxed(model, s.mpc, ocfg.greedy_grid)
    all_days = torch.ones(horizon, dtype=torch.bool)
    rel = s.solver(ocfg.relaxed_scp_maxiter, relaxed_field).solve(model, all_days, u_greedy)
    u_rel, relaxed_cost = rel.u_mm, float(rel.cost.sum())
    timings["relaxation"] = time.perf_counter() - t0
    log(f"relaxation {relaxed_cost:.2f} ({rel.n_iterations} SCP iterations)")

    # 2. starting decision sets, each with its amounts by SCP
    t0 = time.perf_counter()
    starts: dict[str, tuple[np.ndarray, Tensor]] = {}
    thr = ocfg.round_threshold_fraction * s.u_min
    c_round = (u_rel > thr[:, None]).any(0).cpu().numpy()
    starts[f"round_{ocfg.round_threshold_fraction:g}umin"] = (c_round, u_rel)
    for q in ocfg.event_quanta:
        c_q = _group_events(u_rel, q * s.u_max, thr)
        # an event's warm start: the relaxed water it covers, clipped into the bounds later
        u0 = _gather_water(u_rel, c_q)
        starts[f"group_{q:g}umax"] = (c_q, u0)
    c_tr, u_tr, _ = simulate_scheduler(model, TriggeredScheduler(surplus="u_min"))
    starts["triggered"] = (c_tr, torch.as_tensor(u_tr.T.copy(), device=model.device))
    starts["never"] = (np.zeros(horizon, dtype=bool), torch.zeros_like(u_rel))
    start_costs: dict[str, float] = {}
    done: list[tuple[float, np.ndarray, Tensor, str]] = []
    floor = ocfg.event_cost + s.r * float(s.u_min.sum())  # least cost of one event
    for name, (c, u0) in starts.items():
        if done and floor * int(c.sum()) >= min(d[0] for d in done):
            start_costs[name] = math.inf  # cannot beat the best: skipped
            continue
        u, cost = s.solve_fixed(c, u0, ocfg.start_scp_maxiter)
        start_costs[name] = cost
        log(f"start {name}: {int(c.sum())} events, cost {cost:.2f}")
        done.append((cost, c.copy(), u, name))
    timings["starts"] = time.perf_counter() - t0
    done.sort(key=lambda d: d[0])

    # 3. local search over the decision days, from the best starts; 4. polish each result
    t0 = time.perf_counter()
    counts = {"tried": 0, "accepted": 0}
    seen: set[tuple] = set()  # decision sets already evaluated (by any search)
    t_polish = 0.0
    best: tuple[float, np.ndarray, Tensor, str] | None = None
    for cost, c, u, name in done[: ocfg.search_starts]:
        if counts["tried"] >= ocfg.max_moves or time.perf_counter() - t0 > ocfg.time_budget_s:
            break
        log(f"local search from {name} ({cost:.2f})")
        c, u, cost = _local_search(s, c, u, cost, ocfg, t0, counts, seen, log)
        tp = time.perf_counter()
        u_p, cost_p = s.solve_fixed(c, u, ocfg.final_scp_maxiter)
        if cost_p < cost:
            u, cost = u_p, cost_p
        t_polish += time.perf_counter() - tp
        log(f"from {name}: {int(c.sum())} events, cost {cost:.2f}")
        if best is None or cost < best[0]:
            best = (cost, c, u, name)
    if best is None:  # no search ran (zero budget): the best start
        best = done[0]
    cost, c, u, start_name = best
    tried, accepted = counts["tried"], counts["accepted"]
    timings["polish"] = t_polish
    timings["local_search"] = time.perf_counter() - t0 - t_polish
    log(f"final: {int(c.sum())} events, cost {cost:.2f}")

    u = torch.where(torch.as_tensor(c, device=u.device)[None, :], u, 0.0)
    _check_schedule(c, u, s.u_min, s.u_max)
    theta = model.predict(u)
    cost = s.total(c, u)
    # the oracle's own schedule is a relaxed-feasible point: the best relaxed point found
    track = cost - ocfg.event_cost * int(c.sum())
    relaxed_cost = min(relaxed_cost, track)
    timings["total"] = time.perf_counter() - t_all
    w = f.area_weights.numpy()
    amounts = u.T.cpu().numpy().copy()
    return OracleResult(
        decisions=c.copy(),
        amounts_mm=amounts,
        theta_rz=theta.T.cpu().numpy().copy(),
        cost=cost,
        relaxed_cost=relaxed_cost,
        optimality_gap=(cost - relaxed_cost) / cost if cost > 0 else 0.0,
        tracking_gap=(track - relaxed_cost) / track if track > 0 else 0.0,
        relaxed_amounts_mm=u_rel.T.cpu().numpy().copy(),
        n_events=int(c.sum()),
        irrigation_mean_depth_mm=float((amounts.sum(0) * w).sum()),
        start_costs=start_costs,
        start_name=start_name,
        moves_tried=tried,
        moves_accepted=accepted,
        timings_s=timings,
        dates=runner.dates,
        event_cost=float(ocfg.event_cost),
    )


def _gather_water(u_mt: Tensor, c: np.ndarray) -> Tensor:
    """Each day's relaxed water moved to the latest event day on or before it (the water before
    the first event to the first event) ``[M, T]``."""
    out = torch.zeros_like(u_mt)
    days = np.flatnonzero(c)
    if days.size == 0:
        return out
    owner = np.maximum(np.searchsorted(days, np.arange(c.shape[0]), side="right") - 1, 0)
    for k, d in enumerate(days[owner]):
        out[:, d] += u_mt[:, k]
    return out


def _event_order(c: np.ndarray, u_mt: Tensor) -> list[int]:
    """Event days, the smallest (summed over zones) first."""
    days = np.flatnonzero(c)
    sizes = u_mt[:, days].sum(0).cpu().numpy() if days.size else np.zeros(0)
    return [int(d) for d in days[np.argsort(sizes, kind="stable")]]


def _moves(
    c: np.ndarray, u_mt: Tensor, shifts: Sequence[int], add_min_gap: int
) -> list[tuple[int | None, int | None]]:
    """The local-search moves as (event day or ``None``, new day or ``None``): removals of each
    event (smallest first), its shifts, then an added event in the middle of every gap between
    events (and before the first, after the last) of at least ``add_min_gap`` days (0: none)."""
    horizon = c.shape[0]
    order = _event_order(c, u_mt)
    moves: list[tuple[int | None, int | None]] = [(d, None) for d in order]
    for d in order:
        for sh in shifts:
            new = d + int(sh)
            if 0 <= new < horizon and not c[new]:
                moves.append((d, new))
    if add_min_gap > 0:
        edges = [-1, *np.flatnonzero(c).tolist(), horizon]
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            if b - a - 1 >= add_min_gap:
                moves.append((None, (a + b) // 2))
    return moves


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
