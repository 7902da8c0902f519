"""Training of the SCMARL agents (see :mod:`scmarl.training.trainer`)."""

from scmarl.training.profiles import DEFAULT_PROFILE, PROFILE_NAMES, TRAINING_PROFILES
from scmarl.training.sweep import SweepResult, SweepRun, plan_sweep, run_sweep
from scmarl.training.trainer import (
    SCHEDULES,
    TRAIN_ALGORITHMS,
    RunResult,
    TrainConfig,
    TrainedAgents,
    load_decentralized_agents,
    load_trained_agents,
    make_env,
    train,
    train_run,
    training_field,
)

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
