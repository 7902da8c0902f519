"""The runs of a sweep and their folders: :class:`SweepRun`, what a folder holds
(:func:`inspect_run`), its histories, and the outcome of each run.

A folder that holds a run is checked by :func:`scmarl.training.config.resume_differences`, the
rule ``scmarl train --resume`` applies: the same fields may differ (the one list
:data:`~scmarl.training.config.RESUME_NEUTRAL_FIELDS`) and ``episodes`` may grow.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scmarl.algorithms import get_algorithm
from scmarl.training.checkpoint import load_checkpoint
from scmarl.training.config import TrainConfig, resume_differences
from scmarl.training.trainer import CHECKPOINT_FILE, METRICS_FILE

#: Record a finished task writes into its run folder (wall time, host, resumed-from update).
RUN_RECORD_FILE = "sweep_run.json"

#: Key suffix of the per-group episode reward in ``metrics.jsonl``.
REWARD_KEY_PATTERN = re.compile(r"^train/(?P<group>[^/]+)/episode_reward$")


#: A run's folder inside the sweep folder: ``{tag}/seed_{seed}``.
RUN_DIR = "seed_{seed}"


#: Statuses of a run in a :class:`SweepResult`.
TRAINED, SKIPPED, FAILED = "trained", "skipped", "failed"


@dataclass(frozen=True)
class SweepRun:
    """One run of a sweep.

    Attributes:
        tag: its configuration's tag (:func:`config_tag`).
        algo: the algorithm.
        overrides: the ``--set`` values of its configuration, in the order given.
        seed: the seed.
        config: the resolved :class:`TrainConfig` the run trains with (its ``out_dir`` /
            ``run_name`` give :attr:`run_dir`).
    """

    tag: str
    algo: str
    overrides: dict[str, Any]
    seed: int
    config: TrainConfig

    @property
    def run_dir(self) -> Path:
        """``out_dir/{tag}/seed_{seed}``."""
        return Path(self.config.out_dir) / str(self.config.run_name)

    @property
    def name(self) -> str:
        """``{tag}/seed_{seed}``, as progress lines and the summary name the run."""
        return f"{self.tag}/{self.config.run_name}"

    @property
    def num_updates(self) -> int:
        """PPO updates the run takes (all zones' for a ``"decentralized"`` run)."""
        return sum(cfg.num_updates for cfg, _ in unit_runs(self.config, self.run_dir))


def unit_runs(config: TrainConfig, run_dir: Path) -> list[tuple[TrainConfig, Path]]:
    """The ``train_run`` calls a run consists of: itself, or one per zone (``"decentralized"``).

    Its algorithm's ``unit_runs`` (:mod:`scmarl.algorithms`), as :func:`scmarl.training.train`
    runs them for one seed (their zone seeds and folders).
    """
    return get_algorithm(config.algo).unit_runs(config, Path(run_dir))


def read_checkpoint(path: Path) -> dict | None:
    """The checkpoint at ``path`` as a run's state (its update and config), or ``None``."""
    if not path.exists():
        return None
    # the update and config are all a run's state needs; a finished run's agents kept alone
    # (no optimiser or RNG state, ``scmarl reproduce``'s ``agents/``) count as finished too
    return load_checkpoint(path, map_location="cpu", required=("update", "config"))


def trained_wall_s(run_dir: str | Path) -> float | None:
    """Wall time [s] of a run the sweep trained in one task from update 0 (its
    :data:`RUN_RECORD_FILE`); ``None`` for a resumed run or one without a record."""
    try:
        rec = json.loads((Path(run_dir) / RUN_RECORD_FILE).read_text())
    except (OSError, ValueError):
        return None
    return float(rec["wall_s"]) if rec.get("resumed_from_update") == 0 else None


def inspect_run(run: SweepRun) -> tuple[bool, int]:
    """Whether ``run``'s folder holds a finished run, and the updates its checkpoints hold.

    Raises:
        ValueError: a checkpoint there was written with different settings.
    """
    finished, updates = True, 0
    for cfg, path in unit_runs(run.config, run.run_dir):
        ckpt = read_checkpoint(path / CHECKPOINT_FILE)
        if ckpt is None:
            finished = False
            continue
        diffs = resume_differences(ckpt.get("config", {}), cfg)
        if diffs:
            raise ValueError(
                f"{path} holds a run with other settings ({'; '.join(diffs)}); use another --out "
                "or remove that folder"
            )
        updates += min(int(ckpt["update"]), cfg.num_updates)
        finished &= int(ckpt["update"]) == cfg.num_updates
    return finished, updates


def _read_history(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def run_histories(run: SweepRun) -> dict[str, list[dict[str, Any]]]:
    """Per-group metric rows of a run folder: group → ``[{"episodes", "reward"}, ...]``.

    The groups are those of its ``train/{group}/episode_reward`` metrics; a ``"decentralized"``
    run's are prefixed by their zone folder (``zone_MZ1/centralized``).
    """
    units = unit_runs(run.config, run.run_dir)
    out: dict[str, list[dict[str, Any]]] = {}
    for _, path in units:
        prefix = f"{path.name}/" if len(units) > 1 else ""
        for row in _read_history(path / METRICS_FILE):
            for key, value in row.items():
                m = REWARD_KEY_PATTERN.match(key)
                if m:
                    out.setdefault(prefix + m["group"], []).append(
                        {"episodes": row["episodes"], "reward": value}
                    )
    return out


class LineCounter:
    """Counts the lines of growing files, reading only what was appended since the last call."""

    def __init__(self) -> None:
        self._state: dict[Path, tuple[int, int]] = {}

    def __call__(self, path: Path) -> int:
        offset, count = self._state.get(path, (0, 0))
        try:
            size = path.stat().st_size
        except OSError:
            return 0
        if size < offset:  # rewritten (a resumed run rewrites it from its checkpoint)
            offset, count = 0, 0
        if size > offset:
            with open(path, "rb") as f:
                f.seek(offset)
                chunk = f.read(size - offset)
            cut = chunk.rfind(b"\n") + 1  # count whole lines only
            count += chunk.count(b"\n")
            offset += cut
        self._state[path] = (offset, count)
        return count


@dataclass
class RunOutcome:
    """What happened to one run of a sweep.

    Attributes:
        run: the run.
        status: :data:`TRAINED` (now), :data:`SKIPPED` (finished before) or :data:`FAILED`.
        wall_s: wall time of the task that finished it (from its ``sweep_run.json`` when
            skipped; ``None`` if unknown or failed).
        resumed_from_update: updates its checkpoints held when that task started.
        error: ``"Type: message"`` of a failed run.
        traceback: the remote traceback of a failed run.
    """

    run: SweepRun
    status: str
    wall_s: float | None = None
    resumed_from_update: int | None = None
    error: str | None = None
    traceback: str | None = None


@dataclass
class SweepResult:
    """What :func:`run_sweep` returns.

    Attributes:
        out_dir: the sweep folder.
        outcomes: one per run, in plan order.
        summary: the content of ``sweep.json``.
        figure: ``sweep_rewards.png`` (``None`` when no run finished).
        wall_s: wall time of this sweep.
    """

    out_dir: Path
    outcomes: list[RunOutcome]
    summary: dict[str, Any]
    figure: Path | None
    wall_s: float

    @property
    def failed(self) -> list[RunOutcome]:
        """The failed runs."""
        return [o for o in self.outcomes if o.status == FAILED]
