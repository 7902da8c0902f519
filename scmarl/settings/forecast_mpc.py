"""Settings of the receding-horizon forecast MPC (:class:`ForecastMPCConfig`), without torch
(docs/oracle.md, "The forecast MPC"; the scheduler is
:class:`scmarl.schedulers.forecast_mpc.ForecastMPCScheduler`).

Each day the scheduler solves the oracle's mixed-integer problem over the forecast horizon with
:func:`scmarl.control.season_search.search_season`; :data:`DEFAULT_DAILY_SEARCH` is the
oracle's :class:`~scmarl.settings.oracle.OracleConfig` with budgets cut to fit one decision per
day (the oracle's own defaults are sized for a 113-day season solved once).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from scmarl.settings.checks import require_integers
from scmarl.settings.control import DEFAULT_HORIZON
from scmarl.settings.oracle import OracleConfig

#: Candidate amounts per zone and day of the relaxation's greedy start (oracle: 17). The SCP
#: that follows refines the amounts, so a coarser grid costs little (≈ 0.2 s per day less).
DAILY_GREEDY_GRID = 9
#: Grouping starts of events of these fractions of u_max (oracle: 1.0, 0.75, 0.5): over 14 days
#: the three quanta mostly group the same event days, and each start costs one SCP.
DAILY_EVENT_QUANTA = (1.0, 0.5)
#: SCP iterations of the relaxation (oracle: 8); its amounts only seed the starts.
DAILY_RELAXED_SCP_MAXITER = 4
#: SCP iterations per starting decision set (oracle: 8).
DAILY_START_SCP_MAXITER = 4
#: SCP iterations per local-search move (oracle: 4).
DAILY_MOVE_SCP_MAXITER = 3
#: SCP iterations of the final polish (oracle: 10).
DAILY_FINAL_SCP_MAXITER = 6
#: Local-search moves per day at most (oracle: 150 over the season; a 14-day window holds
#: one to three events, so a dozen moves try every removal and ±1-day shift of them).
DAILY_MAX_MOVES = 12
#: Wall-time budget of one day's local search [s] (oracle: 180 s for the season).
DAILY_TIME_BUDGET_S = 4.0
#: The local search runs from this many of the best starts (oracle: 2).
DAILY_SEARCH_STARTS = 2
#: The per-day search: the oracle's settings (weights, R_c, 12 steps/day, rounding and
#: grouping starts, moves) with the budgets above.
DEFAULT_DAILY_SEARCH = OracleConfig(
    event_quanta=DAILY_EVENT_QUANTA,
    greedy_grid=DAILY_GREEDY_GRID,
    relaxed_scp_maxiter=DAILY_RELAXED_SCP_MAXITER,
    start_scp_maxiter=DAILY_START_SCP_MAXITER,
    move_scp_maxiter=DAILY_MOVE_SCP_MAXITER,
    final_scp_maxiter=DAILY_FINAL_SCP_MAXITER,
    max_moves=DAILY_MAX_MOVES,
    time_budget_s=DAILY_TIME_BUDGET_S,
    search_starts=DAILY_SEARCH_STARTS,
)
#: Warm-start each day's search from the previous day's plan shifted by one day.
DEFAULT_WARM_START = True
#: Skip the search on days where not irrigating over the whole horizon is provably optimal
#: (its band cost is at most the least cost of one event, R_c + R_u·Σu_min): exact, and most
#: days of a season are such days.
DEFAULT_SKIP_PROVABLY_IDLE = True


@dataclass(frozen=True)
class ForecastMPCConfig:
    """Settings of :class:`~scmarl.schedulers.forecast_mpc.ForecastMPCScheduler`.

    Attributes:
        horizon: planning horizon [days] (shortened to what the day's forecast covers).
        search: the per-day search settings (weights, R_c, model steps, budgets), an
            :class:`~scmarl.settings.oracle.OracleConfig`.
        warm_start: add the previous day's plan, shifted by one day, to the search's starts.
        skip_provably_idle: skip the search when no irrigation is provably optimal.

    Examples:
        >>> c = ForecastMPCConfig()
        >>> c.horizon, c.search.max_moves, c.search.event_cost
        (14, 12, 1000.0)
        >>> ForecastMPCConfig(horizon=0)
        Traceback (most recent call last):
        ...
        ValueError: ForecastMPCConfig.horizon must be an integer >= 1, got 0
    """

    horizon: int = DEFAULT_HORIZON
    search: OracleConfig = field(default_factory=lambda: DEFAULT_DAILY_SEARCH)
    warm_start: bool = DEFAULT_WARM_START
    skip_provably_idle: bool = DEFAULT_SKIP_PROVABLY_IDLE

    def __post_init__(self) -> None:
        require_integers(self, ("horizon",))
        if not isinstance(self.search, OracleConfig):
            raise ValueError("ForecastMPCConfig.search must be an OracleConfig")
        for name in ("warm_start", "skip_provably_idle"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"ForecastMPCConfig.{name} must be a bool")
