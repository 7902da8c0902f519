"""Where a scheduler's trained inputs are and the settings it is built with.

A :class:`SchedulerContext` is what every builder of :mod:`scmarl.schedulers.registry` gets:
the folder of the training runs (``runs_dir/ALGO``, one run or several below it), the
surrogate file, and the settings of the horizon (MPC) schedulers. It imports no torch, so the
command line can make one before anything heavy is loaded.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from scmarl.settings.compare import DEFAULT_RUNS_DIR
from scmarl.settings.control import DEFAULT_HORIZON, DEFAULT_UNIFICATION

#: Sub-folder of the runs folder holding the surrogate (the model file is
#: :data:`scmarl.surrogate.train.MODEL_FILE`, as ``scmarl surrogate train`` writes it).
SURROGATE_DIR = "surrogate"


def run_is_trained(path: str | Path, algo: str) -> bool:
    """Whether ``path`` is a finished training run folder of ``algo``.

    A run holds ``config.json`` and its last checkpoint; a ``"decentralized"`` run holds one
    checkpoint per zone of the training field instead.
    """
    from scmarl.algorithms import ZONE_RUN_DIR
    from scmarl.training.config import training_field
    from scmarl.training.trainer import CHECKPOINT_FILE, CONFIG_FILE

    path = Path(path)
    if not (path / CONFIG_FILE).exists():
        return False
    if algo == "decentralized":
        try:  # the zones of the run's own field (a field file, a synthetic field)
            from scmarl.training.run_field import run_field

            zones = run_field(path).zone_names
        except (OSError, ValueError):
            zones = training_field().zone_names
        return all((path / ZONE_RUN_DIR.format(name=z) / CHECKPOINT_FILE).exists() for z in zones)
    return (path / CHECKPOINT_FILE).exists()


@dataclass(frozen=True)
class SchedulerContext:
    """Where the trained inputs are and how the schedulers are built.

    Attributes:
        runs_dir: folder of the training runs and the surrogate.
        surrogate_path: the surrogate file (default ``runs_dir/surrogate/model.pt``).
        horizon: prediction horizon of the horizon schedulers [days].
        unification: LB-MA-MPC unification rule.
        physics_steps_per_day: solver steps per day of the physics MPC (``None``: default).
        device: device of the agents.
        chosen_runs: run folders chosen with :meth:`with_run`, as ``(algo, path)`` pairs.
        mpc: weights and solver settings of the per-zone MPC (``None``: ``MPCConfig()``).
        field: the field the schedulers act on, which the MPC schedulers model (``None``: the
            runs' own training field).

    Examples:
        >>> ctx = SchedulerContext(runs_dir=Path("runs")).with_run("scmarl", Path("x/seed_1"))
        >>> ctx.run("scmarl").as_posix(), ctx.run("dmarl").as_posix()
        ('x/seed_1', 'runs/dmarl')
    """

    runs_dir: Path = Path(DEFAULT_RUNS_DIR)
    surrogate_path: Path | None = None
    horizon: int = DEFAULT_HORIZON
    unification: str = DEFAULT_UNIFICATION
    physics_steps_per_day: int | None = None
    device: str | None = None
    chosen_runs: tuple[tuple[str, str], ...] = ()
    mpc: Any = None
    field: Any = None

    @property
    def surrogate_file(self) -> Path:
        """The surrogate file: ``surrogate_path``, else ``runs_dir/surrogate/model.pt``."""
        from scmarl.surrogate.train import MODEL_FILE

        return self.surrogate_path or self.runs_dir / SURROGATE_DIR / MODEL_FILE

    def run(self, algo: str) -> Path:
        """The run folder of ``algo`` the schedulers are built from: the one chosen with
        :meth:`with_run`, else ``runs_dir/algo``."""
        return Path(dict(self.chosen_runs).get(algo, self.runs_dir / algo))

    def training_runs(self, algo: str) -> list[Path]:
        """Every trained run folder of ``algo``: ``runs_dir/algo`` itself if it is one (the
        layout ``scmarl train --name ALGO`` writes), else the trained run folders below it
        (``scmarl train --seeds`` and ``scmarl sweep`` layouts, e.g. ``ALGO/seed_3``)."""
        root = self.runs_dir / algo
        if run_is_trained(root, algo):
            return [root]
        below = [*root.glob("*"), *root.glob("*/*")] if root.is_dir() else []
        return sorted(p for p in below if p.is_dir() and run_is_trained(p, algo))

    def with_run(self, algo: str, path: str | Path) -> SchedulerContext:
        """This context with ``algo``'s schedulers built from the run folder ``path``."""
        chosen = dict(self.chosen_runs) | {algo: str(path)}
        return replace(self, chosen_runs=tuple(sorted(chosen.items())))


__all__ = ["DEFAULT_RUNS_DIR", "SURROGATE_DIR", "SchedulerContext", "run_is_trained"]
