"""Settings of the oracle-guided pretraining of the agents (:class:`ImitationConfig`), without
torch (docs/training.md, "Oracle-guided agents"; the code is :mod:`scmarl.training.imitation`).

A teacher (the oracle's mixed-integer problem, :func:`scmarl.control.season_search.search_season`,
solved with the true weather and state of a *training* window) labels the days of training
episodes; behaviour cloning fits every agent group to its decisions c and amounts u from the
observations the agents see along the teacher's schedule, optionally followed by DAgger rounds
(the BC policy's own states relabelled by the teacher solved from them). The teacher's budgets
are those of the forecast MPC's daily search
(:data:`~scmarl.settings.forecast_mpc.DEFAULT_DAILY_SEARCH`) with the local search sized for a
44-day window instead of a 14-day one: a full-season oracle budget (15–140 s per 113-day season
here) is far too slow for many windows.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from scmarl.settings.checks import require_field_types, require_integers, require_numbers
from scmarl.settings.forecast_mpc import DEFAULT_DAILY_SEARCH
from scmarl.settings.oracle import OracleConfig

#: Teacher windows of one BC run (each one training episode labelled by the teacher).
DEFAULT_WINDOWS = 16
#: Where the windows come from: the weather generator (``"generated"``), the training-role
#: station seasons (``"historical"``: :data:`scmarl.weather.seasons.TRAINING_SEASONS`, never a
#: held-out or the evaluation season) or both (``"mixed"``, half each on average).
WINDOW_SOURCES = ("generated", "historical", "mixed")
#: Default window source: the generator needs no data folder, so a BC run is the same on every
#: machine.
DEFAULT_WINDOW_SOURCE = "generated"
#: ET0 of the teacher windows: the season's own (``"season"``) or the paper's i.i.d. uniform
#: training draws (``"uniform"``). The default is the season's: with i.i.d. daily ET0 the
#: teacher's event days hinge on tomorrow's random ET0, which no observation carries, so the
#: labels would be noise to the agents; PPO fine-tuning still trains in the paper's env.
ET0_MODES = ("season", "uniform")
#: Default ET0 of the teacher windows.
DEFAULT_ET0_MODE = "season"
#: Days the teacher plans past the episode's last day: without them the teacher would stop
#: irrigating towards the episode's end (a band excursion after the window costs it nothing),
#: a label no observation explains. Only the episode's days are labels.
DEFAULT_TAIL_DAYS = 14
#: Local-search moves of one teacher solve (the forecast MPC's day: 12 over 14 days; a 44-day
#: window holds three to six events, so removals and ±1-day shifts of each fit in 24).
TEACHER_MAX_MOVES = 24
#: Wall-time budget of one teacher solve's local search [s] (forecast MPC: 4 s per day; a full
#: oracle: 180 s per season). A solve takes 5–12 s in all on a loaded 2-core machine.
TEACHER_TIME_BUDGET_S = 6.0
#: The teacher's search: the forecast MPC's per-day search settings (weights, R_c, 12 model
#: steps per day, starts, SCP budgets) with :data:`TEACHER_MAX_MOVES` and
#: :data:`TEACHER_TIME_BUDGET_S`.
DEFAULT_TEACHER_SEARCH = dataclasses.replace(
    DEFAULT_DAILY_SEARCH, max_moves=TEACHER_MAX_MOVES, time_budget_s=TEACHER_TIME_BUDGET_S
)
#: Passes over the demonstrations of behaviour cloning.
DEFAULT_BC_EPOCHS = 300
#: Adam learning rate of behaviour cloning (PPO's paper rate 1e-5 would need 100× the epochs).
DEFAULT_BC_LR = 1e-3
#: Demonstrations (days) per BC minibatch.
DEFAULT_BC_BATCH_SIZE = 128
#: What zone agents that see c (SCMARL) learn on the teacher's c = 0 days: ``"zero"``, to
#: prescribe nothing (nothing is applied on those days, and their reward charges R_u per
#: prescribed metre, so 0 is the best prescription), or ``"mask"``, no label. Zone agents that
#: do not see c (DMARL, the centralized agent's amounts) are always fitted on c = 1 days only:
#: they cannot tell the days apart, and only c = 1 amounts are applied.
IDLE_ZONE_TARGETS = ("zero", "mask")
#: Default target of the zones on c = 0 days.
DEFAULT_IDLE_ZONE_TARGET = "zero"
#: Fraction of u_max an amount label keeps from the bounds of the zones' squashed Gaussian
#: (its log-density is infinite at 0 and u_max).
AMOUNT_LABEL_MARGIN = 1e-3
#: DAgger rounds after BC (0: off). Each round rolls the BC policy in every window and
#: relabels :data:`DEFAULT_DAGGER_STATES` of its days with the teacher solved from the true
#: state reached there: one teacher solve per relabelled day, so a round costs about
#: ``windows × dagger_states`` solves (≈ 5 s each on the rest of the window, here). Off by
#: default: one round of 2 states per window cost 175 s for 16 windows and did not help
#: (docs/training.md, "Oracle-guided agents").
DEFAULT_DAGGER_ROUNDS = 0
#: Days of each window relabelled per DAgger round (drawn at random among the days the BC
#: policy's rollout visits).
DEFAULT_DAGGER_STATES = 4
#: Sub-folder of the output folder holding the teacher's cache (one JSON file per solved window,
#: named by the window's content hash), shared by the BC runs written there.
TEACHER_CACHE_DIR = "teacher_cache"


@dataclass(frozen=True)
class ImitationConfig:
    """Settings of :func:`scmarl.training.imitation.imitate` (the agents' settings are a
    :class:`~scmarl.training.TrainConfig`).

    Attributes:
        windows: teacher windows (training episodes) labelled by the teacher.
        window_source: ``"generated"``, ``"historical"`` (training-role station seasons) or
            ``"mixed"``.
        stations: training-role station seasons to draw the windows from, ``"station:year"``
            each (e.g. ``"lethbridge_cda:2018"``; empty: every training season); any other
            role, the held-out seasons above all, is refused.
        et0_mode: ``"season"`` or ``"uniform"`` ET0 in the windows.
        window_seed: seed of the windows' draw (``None``: the run's seed).
        tail_days: days the teacher plans past the episode.
        teacher_max_moves: local-search moves of a teacher solve.
        teacher_time_budget_s: wall time of a teacher solve's local search [s].
        bc_epochs: passes over the demonstrations.
        bc_lr: Adam learning rate of behaviour cloning.
        bc_batch_size: demonstrations per minibatch.
        idle_zone_target: ``"zero"`` or ``"mask"`` (zones that see c, on c = 0 days).
        dagger_rounds: DAgger rounds after BC (0: off).
        dagger_states: days per window relabelled in each DAgger round.
        cache_dir: the teacher's cache folder (``None``: ``OUT/teacher_cache``).

    Examples:
        >>> c = ImitationConfig()
        >>> c.windows, c.teacher_search().max_moves, c.teacher_search().event_cost
        (16, 24, 1000.0)
        >>> ImitationConfig(window_source="held_out")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: ImitationConfig.window_source must be one of (...), got 'held_out'
    """

    windows: int = DEFAULT_WINDOWS
    window_source: str = DEFAULT_WINDOW_SOURCE
    stations: tuple[str, ...] = ()
    et0_mode: str = DEFAULT_ET0_MODE
    window_seed: int | None = None
    tail_days: int = DEFAULT_TAIL_DAYS
    teacher_max_moves: int = TEACHER_MAX_MOVES
    teacher_time_budget_s: float = TEACHER_TIME_BUDGET_S
    bc_epochs: int = DEFAULT_BC_EPOCHS
    bc_lr: float = DEFAULT_BC_LR
    bc_batch_size: int = DEFAULT_BC_BATCH_SIZE
    idle_zone_target: str = DEFAULT_IDLE_ZONE_TARGET
    dagger_rounds: int = DEFAULT_DAGGER_ROUNDS
    dagger_states: int = DEFAULT_DAGGER_STATES
    cache_dir: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "stations", tuple(self.stations))
        require_field_types(self)
        require_integers(self, ("windows", "bc_epochs", "bc_batch_size", "dagger_states"))
        require_integers(self, ("tail_days", "teacher_max_moves", "dagger_rounds"), low=0)
        require_numbers(self, ("teacher_time_budget_s",))
        require_numbers(self, ("bc_lr",), strict=True, high=1.0)
        for name, allowed in (
            ("window_source", WINDOW_SOURCES),
            ("et0_mode", ET0_MODES),
            ("idle_zone_target", IDLE_ZONE_TARGETS),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"ImitationConfig.{name} must be one of {allowed}, got {getattr(self, name)!r}"
                )
        if self.window_seed is not None and not 0 <= self.window_seed < 2**63:
            raise ValueError(
                f"ImitationConfig.window_seed must be an integer in [0, 2**63), got "
                f"{self.window_seed}"
            )
        for s in self.stations:
            parse_station_season(s)
        if self.stations and self.window_source == "generated":
            raise ValueError(
                "ImitationConfig.stations needs window_source 'historical' or 'mixed' (the "
                "generated windows use no station)"
            )
        if self.cache_dir is not None and (not self.cache_dir or "\x00" in self.cache_dir):
            raise ValueError(
                f"ImitationConfig.cache_dir must be a folder path or None, got {self.cache_dir!r}"
            )

    def teacher_search(self) -> OracleConfig:
        """The teacher's :class:`~scmarl.settings.oracle.OracleConfig`:
        :data:`DEFAULT_TEACHER_SEARCH` with this config's budgets."""
        return dataclasses.replace(
            DEFAULT_TEACHER_SEARCH,
            max_moves=self.teacher_max_moves,
            time_budget_s=float(self.teacher_time_budget_s),
        )


def parse_station_season(text: str) -> tuple[str, int]:
    """``"lethbridge_cda:2018"`` → ``("lethbridge_cda", 2018)``.

    Raises:
        ValueError: not ``station:year``.

    Examples:
        >>> parse_station_season("lethbridge_cda:2018")
        ('lethbridge_cda', 2018)
    """
    station, sep, year = str(text).partition(":")
    if not sep or not station or not year.strip().isdigit():
        raise ValueError(f"a station season must read STATION:YEAR, got {text!r}")
    return station.strip(), int(year)
