"""Training of the SCMARL agents (see :mod:`scmarl.training.trainer`).

The settings (:class:`TrainConfig`, the profiles) are imported eagerly and need no torch; the
trainer and the sweeps are served lazily on first access (PEP 562), so ``import
scmarl.training.config`` (e.g. by ``scmarl train --help``) does not import torch.
"""

from scmarl.losses.defaults import SCHEDULES
from scmarl.training.config import TRAIN_ALGORITHMS, TrainConfig, training_field
from scmarl.training.profiles import DEFAULT_PROFILE, PROFILE_NAMES, TRAINING_PROFILES

#: Names served lazily, by module (both import torch).
_LAZY = {
    "scmarl.training.sweep": ("SweepResult", "SweepRun", "plan_sweep", "run_sweep"),
    "scmarl.training.trainer": (
        "RunResult",
        "TrainedAgents",
        "load_decentralized_agents",
        "load_trained_agents",
        "make_env",
        "train",
        "train_run",
    ),
}


def __getattr__(name: str):
    for module, names in _LAZY.items():
        if name in names:
            import importlib

            return getattr(importlib.import_module(module), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "DEFAULT_PROFILE",
    "PROFILE_NAMES",
    "SCHEDULES",
    "TRAINING_PROFILES",
    "RunResult",
    "SweepResult",
    "SweepRun",
    "TrainConfig",
    "TRAIN_ALGORITHMS",
    "TrainedAgents",
    "load_decentralized_agents",
    "load_trained_agents",
    "training_field",
    "make_env",
    "plan_sweep",
    "run_sweep",
    "train",
    "train_run",
]
