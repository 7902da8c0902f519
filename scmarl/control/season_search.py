"""The perfect-information oracle's search over a season's schedules (docs/oracle.md).

It solves, over the whole season of T days and M zones on a :class:`SeasonZoneModel`,

    min  Σ_i J_i(u_i) + R_c·Σ_t c_t      over c_t ∈ {0, 1}, c_t·u_min,i ≤ u_i,t ≤ c_t·u_max,i

with J_i the MPC objective :func:`~scmarl.control.mpc.mpc_cost` of zone i, in four stages
(:func:`search_season`): a relaxation (every day free per zone, no R_c: a greedy start, then the
MPC's SCP), starting decision sets (the relaxation rounded, grouped into events of
:data:`~scmarl.settings.oracle.DEFAULT_EVENT_QUANTA`·u_max, the caller's extra starts, no
irrigation), a local search over event days (remove, shift, add) and a final polish of the
amounts. :func:`schedule_cost` scores any schedule on the same objective. The season glue
(the true weather, the triggered start, the replay in the season loop) is
:mod:`scmarl.evaluation.oracle`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from scmarl.control.mpc import ZoneMPC, mpc_cost
from scmarl.control.season_model import FixedPlusModel, SeasonZoneModel
from scmarl.field import Field
from scmarl.physics.units import MM_PER_M
from scmarl.settings.control import MPCConfig
from scmarl.settings.oracle import DEFAULT_EVENT_COST, OracleConfig

#: Tolerance [mm] below which an amount counts as zero when schedules are checked.
AMOUNT_TOL_MM = 1e-9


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
        sol = self.solver(maxiter).solve(FixedPlusModel(self.model, fixed), cw_t, u_mt)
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


class SeasonSearchResult(NamedTuple):
    """What :func:`search_season` found.

    Attributes:
        decisions: c per day ``[T]`` (bool).
        amounts_mt: u ``[M, T]`` [mm] (0 on c = 0 days, within [u_min, u_max] on c = 1 days).
        theta_rz: the model's θ_RZ ``[M, T]`` under the schedule.
        cost: Σ_i J_i + R_c·(events) of the schedule on the model.
        relaxed_cost: the relaxation's cost (the best relaxed point found, the schedule's own
            band and water cost included).
        relaxed_amounts_mt: the relaxation's amounts ``[M, T]``.
        start_costs: cost of each starting decision set after its SCP, name → cost.
        start_name: the start whose local search gave the schedule.
        moves_tried: local-search moves evaluated.
        moves_accepted: moves accepted.
        timings_s: wall time of each stage [s] (``relaxation``, ``starts``, ``local_search``,
            ``polish``).
    """

    decisions: np.ndarray
    amounts_mt: Tensor
    theta_rz: Tensor
    cost: float
    relaxed_cost: float
    relaxed_amounts_mt: Tensor
    start_costs: dict[str, float]
    start_name: str
    moves_tried: int
    moves_accepted: int
    timings_s: dict[str, float]


def search_season(
    model: SeasonZoneModel,
    config: OracleConfig | None = None,
    *,
    extra_starts: Mapping[str, tuple[np.ndarray, Tensor]] | None = None,
    log: Callable[[str], None] | None = None,
) -> SeasonSearchResult:
    """The season's mixed-integer problem on ``model`` by relaxation, starts and local search.

    Args:
        model: the season's zone model (true weather and initial state for the oracle).
        config: the search settings.
        extra_starts: further starting decision sets, name → (c ``[T]`` bool, amounts
            ``[M, T]`` [mm]); tried after the rounded and grouped ones, before "never" (the
            oracle passes the triggered rule's closed-loop schedule).
        log: receives one line per stage.

    Raises:
        ValueError: a config that is not an :class:`OracleConfig`.

    Examples:
        >>> from scmarl.field import Field
        >>> f = Field.lethbridge()
        >>> m = SeasonZoneModel(f, f.initial_heads(), [0.0] * 4, [6.0] * 4, [1.0] * 4,
        ...                     [0.5] * 4, [1.0] * 4, steps_per_day=4)
        >>> r = search_season(m, OracleConfig(max_moves=2, steps_per_day=4))
        >>> r.amounts_mt.shape, r.relaxed_cost <= r.cost
        (torch.Size([3, 4]), True)
    """
    ocfg = config or OracleConfig()
    if not isinstance(ocfg, OracleConfig):
        raise ValueError("oracle_config must be an OracleConfig")
    log = log or (lambda msg: None)
    f, horizon = model.field, model.horizon
    s = _Search(model, ocfg, model.device)
    timings: dict[str, float] = {}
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
    starts.update(extra_starts or {})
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
    return SeasonSearchResult(
        decisions=c.copy(),
        amounts_mt=u,
        theta_rz=theta,
        cost=cost,
        relaxed_cost=relaxed_cost,
        relaxed_amounts_mt=u_rel,
        start_costs=start_costs,
        start_name=start_name,
        moves_tried=tried,
        moves_accepted=accepted,
        timings_s=timings,
    )
