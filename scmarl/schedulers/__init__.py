"""Irrigation schedulers for the season-long evaluation: the protocol, rule-based ones,
trained RL agents (:class:`RLScheduler`) and the one registry of scheduler names
(:mod:`scmarl.schedulers.registry`).

The names are served lazily on first access (PEP 562), so importing the registry (which
``scmarl --help`` may list) imports no torch, and :class:`RLScheduler` imports torchrl
(~3 s) only when it is used.
"""

#: Names served lazily, by module.
_LAZY = {
    "scmarl.schedulers.base": ("Decision", "Scheduler", "SchedulerInput", "scheduler_name"),
    "scmarl.schedulers.rules": (
        "DEFAULT_SURPLUS_POLICY",
        "SURPLUS_POLICIES",
        "AlwaysMax",
        "FixedSchedule",
        "NeverIrrigate",
        "TriggeredScheduler",
    ),
    "scmarl.schedulers.rl": (
        "PolicyOutput",
        "RLScheduler",
        "build_observations",
        "load_rl_scheduler",
    ),
    "scmarl.schedulers.context": ("SchedulerContext",),
    "scmarl.schedulers.registry": (
        "SCHEDULERS",
        "SchedulerEntry",
        "build_scheduler",
        "register_scheduler",
        "scheduler_entry",
        "scheduler_names",
    ),
}


def __getattr__(name: str):
    for module, names in _LAZY.items():
        if name in names:
            import importlib

            return getattr(importlib.import_module(module), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "DEFAULT_SURPLUS_POLICY",
    "SCHEDULERS",
    "SURPLUS_POLICIES",
    "AlwaysMax",
    "Decision",
    "FixedSchedule",
    "NeverIrrigate",
    "PolicyOutput",
    "RLScheduler",
    "Scheduler",
    "SchedulerContext",
    "SchedulerEntry",
    "SchedulerInput",
    "TriggeredScheduler",
    "build_observations",
    "build_scheduler",
    "load_rl_scheduler",
    "register_scheduler",
    "scheduler_entry",
    "scheduler_names",
    "scheduler_name",
]
