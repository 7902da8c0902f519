"""Settings of the perfect-information oracle's season search (:class:`OracleConfig`), without
torch (docs/oracle.md; the search is :func:`scmarl.control.season_search.search_season`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from scmarl.settings.checks import require_integers, require_numbers
from scmarl.settings.control import DEFAULT_MPC_STEPS_PER_DAY, MPCConfig
from scmarl.settings.env import DEFAULT_R_C

#: Fixed solver steps per day of the oracle's model (the MPC's physics model, 12 steps/day).
DEFAULT_STEPS_PER_DAY = DEFAULT_MPC_STEPS_PER_DAY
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


@dataclass(frozen=True)
class OracleConfig:
    """Settings of :func:`~scmarl.evaluation.oracle.solve_oracle` (the season search).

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
        require_numbers(self, ("event_cost", "round_threshold_fraction", "time_budget_s"))
        require_integers(
            self,
            (
                "steps_per_day",
                "greedy_grid",
                "relaxed_scp_maxiter",
                "start_scp_maxiter",
                "move_scp_maxiter",
                "final_scp_maxiter",
                "search_starts",
            ),
        )
        require_integers(self, ("max_moves", "move_window_days", "add_min_gap_days"), low=0)
        if self.greedy_grid < 2:
            raise ValueError(f"OracleConfig.greedy_grid must be >= 2, got {self.greedy_grid}")
        if any(not (math.isfinite(q) and 0 < q) for q in self.event_quanta):
            raise ValueError(f"OracleConfig.event_quanta must be > 0, got {self.event_quanta}")
        if any(int(s) != s or s == 0 for s in self.shifts):
            raise ValueError(f"OracleConfig.shifts must be non-zero integers, got {self.shifts}")
        if not isinstance(self.mpc, MPCConfig):
            raise ValueError("OracleConfig.mpc must be an MPCConfig")
