"""The one registry of schedulers: name → what the scheduler needs and how it is built.

``scmarl evaluate``, ``scmarl compare``, ``scmarl alignment`` and the library
(:func:`scmarl.evaluation.compare.run_comparison`) all choose schedulers by the names of
:data:`SCHEDULERS`. An entry is declarative: its kind, the training runs it is built from
(algorithm names, sub-folders of the runs folder), whether it needs the field surrogate, and
its builder as ``"module:function"`` (with keyword options), imported only when the scheduler
is built. So this module imports no torch and the command line can list the names for
``--help``.

Examples:
    >>> scheduler_entry("scmarl+mpc").needs
    ('scmarl', 'surrogate')
    >>> scheduler_entry("lb-ma-physics-mpc").requirements()
    "a trained 'decentralized' run and MPC settings"
    >>> scheduler_names(AGENTS)
    ('scmarl', 'dmarl', 'centralized')
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from scmarl.schedulers.context import SchedulerContext

#: Kinds of schedulers: rules need nothing; ``agents`` are the trained agents of one run (an
#: :class:`~scmarl.schedulers.rl.RLScheduler`); ``zone-agents`` are the per-zone agents of a
#: decentralized run with a unification rule; ``mpc`` schedulers take the agents' decisions and
#: the amounts of a per-zone MPC (they use the MPC settings of the context); ``forecast``
#: schedulers are built from settings alone, like the rules, but plan on the season's weather
#: forecast (``SeasonConfig.forecast_horizon``), like the MPC ones, e.g. the forecast MPC.
RULE, AGENTS, ZONE_AGENTS, MPC = "rule", "agents", "zone-agents", "mpc"
FORECAST = "forecast"
SCHEDULER_KINDS = (RULE, AGENTS, ZONE_AGENTS, MPC, FORECAST)
#: Kinds built without a training run (``runs`` may be empty).
UNTRAINED_KINDS = (RULE, FORECAST)
#: The need of a scheduler built on the field surrogate (next to the training runs' names).
SURROGATE = "surrogate"
#: Module of the built-in builders (imported when a scheduler is built).
_BUILDERS = "scmarl.schedulers.builders"


@dataclass(frozen=True)
class SchedulerEntry:
    """A registered scheduler: what it needs and how it is built.

    Attributes:
        name: the name (``--scheduler NAME``, the label in the outputs).
        kind: one of :data:`SCHEDULER_KINDS`.
        description: one line for people.
        builder: ``"module:function"`` (imported on first build) or a callable, called as
            ``builder(ctx, **options)`` with a :class:`SchedulerContext`.
        runs: training algorithms whose run folders it is built from (``ctx.run(algo)``).
        surrogate: whether it needs the field surrogate (``ctx.surrogate_file``).
        options: keyword arguments of the builder.
    """

    name: str
    kind: str
    description: str
    builder: str | Callable[..., Any]
    runs: tuple[str, ...] = ()
    surrogate: bool = False
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in SCHEDULER_KINDS:
            raise ValueError(f"kind {self.kind!r} is not one of {', '.join(SCHEDULER_KINDS)}")
        if self.kind not in UNTRAINED_KINDS and not self.runs:
            raise ValueError(f"a {self.kind!r} scheduler is built from a training run: give runs")

    @property
    def needs(self) -> tuple[str, ...]:
        """The trained inputs: the training runs' algorithms, then ``"surrogate"``."""
        return self.runs + ((SURROGATE,) if self.surrogate else ())

    @property
    def uses_mpc(self) -> bool:
        """Whether it uses the MPC settings of the context (horizon, ``MPCConfig``)."""
        return self.kind == MPC

    @property
    def needs_forecast(self) -> bool:
        """Whether it plans on the season's forecast (``SeasonConfig.forecast_horizon``),
        whatever its training run: the MPC and forecast kinds. Trained agents that observe a
        forecast (``forecast_days`` K > 0 in their run) need one too; only the built scheduler
        knows: :meth:`needs_forecast_for`."""
        return self.kind in (MPC, FORECAST)

    def needs_forecast_for(self, scheduler: Any) -> bool:
        """Whether the built ``scheduler`` of this entry needs the forecast: :attr:`needs_forecast`,
        or its agents observe K > 0 forecast days (a positive ``forecast_horizon`` attribute,
        e.g. :attr:`~scmarl.schedulers.rl.RLScheduler.forecast_horizon` of a run trained with
        ``forecast_days``).

        Examples:
            >>> class Agents:
            ...     forecast_horizon = 3
            >>> e = scheduler_entry("scmarl")
            >>> e.needs_forecast, e.needs_forecast_for(Agents()), e.needs_forecast_for(object())
            (False, True, False)
        """
        return self.needs_forecast or bool(getattr(scheduler, "forecast_horizon", None))

    @property
    def training_algo(self) -> str | None:
        """The algorithm whose training runs make this scheduler's training seeds (its first
        run; ``None`` for the rules)."""
        return self.runs[0] if self.runs else None

    def requirements(self) -> str:
        """What it needs, in words (``"nothing"`` for the rules)."""
        parts = [f"a trained {algo!r} run" for algo in self.runs]
        if self.surrogate:
            parts.append("a surrogate")
        if self.uses_mpc:
            parts.append("MPC settings")
        if self.kind == FORECAST:
            parts.append("a weather forecast (forecast_horizon)")
        if not parts:
            return "nothing"
        return ", ".join(parts[:-1]) + " and " + parts[-1] if len(parts) > 1 else parts[0]

    def builder_function(self) -> Callable[..., Any]:
        """The builder, imported if it is given as ``"module:function"``."""
        if callable(self.builder):
            return self.builder
        module, _, name = self.builder.partition(":")
        return getattr(importlib.import_module(module), name)

    def build(self, ctx: SchedulerContext | None = None) -> Any:
        """A fresh scheduler, labelled :attr:`name`, built from ``ctx`` (default: a
        :class:`SchedulerContext` with the default runs folder).

        Raises:
            FileNotFoundError: a training run or the surrogate it needs is missing.
            ValueError: a run of another algorithm.
        """
        scheduler = self.builder_function()(ctx or SchedulerContext(), **self.options)
        try:
            scheduler.name = self.name
        except AttributeError:  # a scheduler whose name is read-only keeps its own
            pass
        return scheduler


def _entry(name: str, kind: str, description: str, builder: str, **kw: Any) -> SchedulerEntry:
    return SchedulerEntry(name, kind, description, f"{_BUILDERS}:{builder}", **kw)


#: The schedulers, by name (in the order of the comparison's tables).
# fmt: off
SCHEDULERS: dict[str, SchedulerEntry] = {
    e.name: e
    for e in (
        _entry("triggered", RULE, "MAD-triggered refill", "triggered"),
        _entry("never", RULE, "no irrigation", "never"),
        _entry(
            "scmarl", AGENTS, "SCMARL agents alone", "agents", runs=("scmarl",),
            options={"algo": "scmarl"},
        ),
        _entry(
            "dmarl", AGENTS, "DMARL agents alone", "agents", runs=("dmarl",),
            options={"algo": "dmarl"},
        ),
        _entry(
            "centralized", AGENTS, "one hybrid agent", "agents", runs=("centralized",),
            options={"algo": "centralized"},
        ),
        _entry(
            "decentralized", ZONE_AGENTS, "decentralized hybrid agents, no MPC",
            "decentralized", runs=("decentralized",),
        ),
        _entry(
            "lb-ma-mpc", MPC, "decentralized agents + unification + LSTM MPC", "lb_ma_mpc",
            runs=("decentralized",), surrogate=True, options={"model": "surrogate"},
        ),
        _entry(
            "lb-ma-physics-mpc", MPC, "decentralized agents + unification + physics MPC",
            "lb_ma_mpc", runs=("decentralized",), options={"model": "physics"},
        ),
        _entry(
            "scmarl+mpc", MPC, "SCMARL decisions + LSTM MPC", "agents_with_mpc",
            runs=("scmarl",), surrogate=True, options={"algo": "scmarl", "model": "surrogate"},
        ),
        _entry(
            "scmarl+physics-mpc", MPC, "SCMARL decisions + physics MPC", "agents_with_mpc",
            runs=("scmarl",), options={"algo": "scmarl", "model": "physics"},
        ),
        _entry(
            "dmarl+mpc", MPC, "DMARL decisions + LSTM MPC", "agents_with_mpc",
            runs=("dmarl",), surrogate=True, options={"algo": "dmarl", "model": "surrogate"},
        ),
        _entry(
            "forecast-mpc", FORECAST, "the oracle's problem over the forecast, every day",
            "forecast_mpc",
        ),
    )
}
# fmt: on


def register_scheduler(entry: SchedulerEntry, *, replace: bool = False) -> SchedulerEntry:
    """Add ``entry`` to :data:`SCHEDULERS` (every command then knows its name).

    Raises:
        ValueError: the name is taken and ``replace`` is false.
    """
    if entry.name in SCHEDULERS and not replace:
        raise ValueError(f"scheduler {entry.name!r} is already registered (replace=True)")
    SCHEDULERS[entry.name] = entry
    return entry


def scheduler_names(kind: str | None = None) -> tuple[str, ...]:
    """The registered names (of one kind of :data:`SCHEDULER_KINDS`), in registry order."""
    return tuple(n for n, e in SCHEDULERS.items() if kind is None or e.kind == kind)


def scheduler_entry(name: str) -> SchedulerEntry:
    """The entry of ``name``.

    Raises:
        ValueError: no scheduler of that name (the message lists the known ones).
    """
    if name not in SCHEDULERS:
        raise ValueError(f"unknown scheduler {name!r}; known: {', '.join(SCHEDULERS)}")
    return SCHEDULERS[name]


def build_scheduler(name: str, ctx: SchedulerContext | None = None) -> Any:
    """The scheduler ``name``, labelled ``name``, built from ``ctx`` (see
    :meth:`SchedulerEntry.build`).

    Raises:
        ValueError: an unknown name, or a run of another algorithm.
        FileNotFoundError: a training run or the surrogate it needs is missing.
    """
    return scheduler_entry(name).build(ctx)


__all__ = [
    "AGENTS",
    "FORECAST",
    "MPC",
    "RULE",
    "SCHEDULERS",
    "SCHEDULER_KINDS",
    "SURROGATE",
    "UNTRAINED_KINDS",
    "ZONE_AGENTS",
    "SchedulerContext",
    "SchedulerEntry",
    "build_scheduler",
    "register_scheduler",
    "scheduler_entry",
    "scheduler_names",
]
