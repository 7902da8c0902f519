"""Many training runs at once on Ray: algorithms × configuration overrides × seeds.

A sweep is a list of :class:`SweepRun` (:func:`plan_sweep`): every algorithm × combination of
override values is one *configuration*, named by a readable tag (:func:`config_tag`, e.g.
``scmarl`` or ``dmarl__lr=3e-4``), and every configuration × seed is one *run*, trained in
``out_dir/{tag}/seed_{s}`` exactly as ``scmarl train`` trains one run folder
(:func:`scmarl.training.train` with ``seed=s``, ``seeds=None``, one torch thread, no progress bar),
so its metrics are bit-identical to the sequential run's.

:func:`run_sweep` runs each run as one Ray task (``num_cpus=1``); Ray does all the scheduling,
on a local Ray instance of ``workers`` CPUs or on an existing cluster (``address``). Before
anything starts, every run folder is inspected: a run whose checkpoint is finished
(``update == num_updates``) is skipped, an interrupted one resumes from its checkpoint, and a
folder holding a run of *different* settings is refused. A failing run is reported with its
error and does not stop the others. One tqdm bar counts the updates of all runs (the line counts
of their ``metrics.jsonl``, polled every :data:`POLL_INTERVAL_S` seconds). At the end
``out_dir/sweep.json``, ``out_dir/sweep.md`` and ``out_dir/sweep_rewards.png`` summarise every
configuration: the final reward per group (mean of the last :data:`FINAL_UPDATES` updates of a
run) as mean ± 95 % t-interval over seeds, the seeds, the wall time per run and the reward
curves. ``scmarl sweep`` (:mod:`scmarl.training.sweep_cli`) is the command line; ``docs/sweep.md``
the user's guide.

Ray is an optional dependency (``pip install 'scmarl[ray]'``); this module imports it only
when a sweep starts.

Examples:
    >>> parse_override("hidden=64x64,128x128")
    ('hidden', [(64, 64), (128, 128)])
    >>> config_tag("dmarl", {"lr": 3e-4, "max_grad_norm": None})
    'dmarl__lr=3e-4__max_grad_norm=none'
    >>> mean, half = t_interval([1.0, 2.0, 3.0])
    >>> round(mean, 6), round(half, 4)
    (2.0, 2.4841)
"""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import math
import os
import re
import socket
import time
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from decimal import Decimal
from pathlib import Path
from typing import Any

from scmarl.algorithms import get_algorithm
from scmarl.flags import NONE_WORDS
from scmarl.io import atomic_write_text
from scmarl.training.config import SWEEP_MANAGED_FIELDS
from scmarl.training.profiles import DEFAULT_PROFILE
from scmarl.training.trainer import (
    CHECKPOINT_FILE,
    METRICS_FILE,
    TrainConfig,
    load_checkpoint,
)

#: Summary files written into the sweep folder.
SUMMARY_JSON, SUMMARY_MD, SUMMARY_FIGURE = "sweep.json", "sweep.md", "sweep_rewards.png"
#: Record a finished task writes into its run folder (wall time, host, resumed-from update).
RUN_RECORD_FILE = "sweep_run.json"
#: A run's folder inside the sweep folder: ``{tag}/seed_{seed}``.
RUN_DIR = "seed_{seed}"
#: Separator between the algorithm and the overrides of a configuration tag.
TAG_SEPARATOR = "__"
#: Characters kept in a tag; every other character becomes ``_``.
_TAG_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]")
#: Separators of ``--set`` values: between values, and between the layer sizes of ``hidden``.
VALUE_SEPARATOR, HIDDEN_SEPARATOR = ",", "x"
#: Spellings of the booleans in ``--set`` values (case-insensitive); ``None``'s are
#: :data:`scmarl.flags.NONE_WORDS`, the command line's.
TRUE_WORDS, FALSE_WORDS = ("true", "yes", "on", "1"), ("false", "no", "off", "0")
#: Fields that do not change a run's results: an existing run folder may differ in them.
RESULT_NEUTRAL_FIELDS = (
    "out_dir",
    "run_name",
    "seeds",
    "logger",
    "progress",
    "num_threads",
    "resume",
    "checkpoint_every",
)
#: Default training logger of the runs (as ``scmarl train``'s).
DEFAULT_LOGGER = "csv"
#: torch threads of every run (one per Ray task of one CPU).
RUN_THREADS = 1
#: CPUs a run's Ray task asks for.
TASK_CPUS = 1
#: Ray retries of a task whose worker process died; 0: reported as failed, and the next sweep
#: resumes it from its checkpoint.
TASK_MAX_RETRIES = 0
#: Seconds between two polls of the runs' metrics files (the progress bar).
POLL_INTERVAL_S = 1.0
#: A run's final reward: the mean of its last this many updates' episode rewards.
FINAL_UPDATES = 5
#: Tables write numbers of at least this power of ten (or its inverse) as ``m.mmme{k}``.
SCIENTIFIC_EXPONENT = 3
#: Panels per row of ``sweep_rewards.png``.
FIGURE_COLUMNS = 4
#: Coverage of the intervals over seeds (Student t).
CONFIDENCE = 0.95
#: Object store of a local Ray instance (the tasks exchange only small dicts).
LOCAL_OBJECT_STORE_BYTES = 128 * 2**20
#: Set while a local instance starts: Ray then binds to the loopback address instead of the
#: machine's network address (it needs nothing beyond localhost).
RAY_LOOPBACK_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
#: The constant Ray reads :data:`RAY_LOOPBACK_ENV` into.
_RAY_CLUSTER_CONSTANT = "ENABLE_RAY_CLUSTER"
#: Always set: no usage statistics are collected or sent.
RAY_PRIVACY_ENV = {"RAY_USAGE_STATS_ENABLED": "0"}
#: What to install when Ray is missing.
RAY_EXTRA_HINT = "pip install 'scmarl[ray]'"
#: Statuses of a run in a :class:`SweepResult`.
TRAINED, SKIPPED, FAILED = "trained", "skipped", "failed"
#: Key suffix of the per-group episode reward in ``metrics.jsonl``.
_REWARD_KEY = re.compile(r"^train/(?P<group>[^/]+)/episode_reward$")

_NONE_TYPE = type(None)


# ----------------------------------------------------------------------------- the grid
def parse_value(name: str, text: str) -> Any:
    """Parse one ``--set`` value with the type of ``TrainConfig`` field ``name``.

    ``int``, ``float``, ``str`` as written; booleans as ``true/false`` (or ``yes/no``, ``on/off``,
    ``1/0``); ``none`` / ``null`` for fields that may be ``None``; ``hidden`` as layer sizes
    joined by ``x`` (``64x64``).

    Raises:
        ValueError: unknown field, a field the sweep manages or that ``--set`` cannot express
            (``env_kwargs``: use ``--config``), or a value that does not parse.

    Examples:
        >>> parse_value("lr", "1e-5"), parse_value("max_grad_norm", "none")
        (1e-05, None)
        >>> parse_value("normalize_advantage", "False"), parse_value("hidden", "32x16")
        (False, (32, 16))
        >>> parse_value("episodes", "many")
        Traceback (most recent call last):
        ...
        ValueError: episodes=many: 'many' is not an int
    """
    tp = _field_type(name)
    text = text.strip()
    try:
        return _parse_typed(text, tp)
    except _Unsupported:
        raise ValueError(
            f"field {name!r} ({_type_name(tp)}) cannot be swept with --set; put it in the "
            "--config JSON"
        ) from None
    except ValueError as err:
        raise ValueError(f"{name}={text}: {err}") from None


def parse_override(text: str) -> tuple[str, list[Any]]:
    """``"FIELD=v1,v2,..."`` → ``(field, [v1, v2, ...])``, each value parsed by :func:`parse_value`.

    Dashes in the field name may stand for underscores (``optimization-steps=5``).

    Raises:
        ValueError: no ``=``, no value, a repeated value, or what :func:`parse_value` raises.

    Examples:
        >>> parse_override("lr=1e-5,3e-4")
        ('lr', [1e-05, 0.0003])
        >>> parse_override("schedule=tensorforce")
        ('schedule', ['tensorforce'])
    """
    name, sep, values = text.partition("=")
    name = name.strip().replace("-", "_")
    if not sep or not name:
        raise ValueError(f"expected FIELD=VALUE[,VALUE...], got {text!r}")
    tokens = [v.strip() for v in values.split(VALUE_SEPARATOR)]
    if any(not t for t in tokens):
        raise ValueError(f"{text!r}: empty value (values are separated by {VALUE_SEPARATOR!r})")
    parsed = [parse_value(name, t) for t in tokens]
    shown = [format_value(v) for v in parsed]
    if len(set(shown)) != len(shown):
        raise ValueError(f"{text!r} lists a value twice")
    return name, parsed


def format_value(value: Any) -> str:
    """A value as it appears in a configuration tag (the inverse of :func:`parse_value`).

    Floats take the shorter of their shortest decimal and scientific forms, so ``3e-4`` and
    ``0.0003`` give the same tag.

    Examples:
        >>> format_value(3e-4), format_value(1e-05), format_value(0.5), format_value(2.0)
        ('3e-4', '1e-5', '0.5', '2.0')
        >>> format_value((64, 64)), format_value(None), format_value(True)
        ('64x64', 'none', 'true')
    """
    if value is None:
        return NONE_WORDS[0]
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        plain = repr(value)
        if not math.isfinite(value):
            return plain
        sci = format(Decimal(plain).normalize(), "e").replace("e+", "e")
        return sci if len(sci) < len(plain) else plain
    if isinstance(value, (tuple, list)):
        return HIDDEN_SEPARATOR.join(str(v) for v in value)
    return str(value)


def config_tag(algo: str, overrides: Mapping[str, Any]) -> str:
    """The folder name of a configuration: ``algo`` then ``field=value`` per override.

    Characters other than letters, digits and ``. _ = + -`` become ``_``.

    Examples:
        >>> config_tag("scmarl", {})
        'scmarl'
        >>> config_tag("scmarl", {"lr": 3e-4, "schedule": "minibatch-epochs"})
        'scmarl__lr=3e-4__schedule=minibatch-epochs'
    """
    parts = [algo, *(f"{k}={format_value(v)}" for k, v in overrides.items())]
    return _TAG_UNSAFE.sub("_", TAG_SEPARATOR.join(parts))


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


def plan_sweep(
    out_dir: str | Path,
    algos: Sequence[str] = ("scmarl",),
    seeds: Sequence[int] = (0,),
    grid: Mapping[str, Sequence[Any]] | None = None,
    *,
    profile: str | None = None,
    base: Mapping[str, Any] | None = None,
    logger: str | None = None,
) -> list[SweepRun]:
    """Expand algorithms × override combinations × seeds into runs (configuration-major).

    Each run's config follows ``scmarl train``'s precedence: the profile (``profile``, else
    ``base["profile"]``, else :data:`~scmarl.training.profiles.DEFAULT_PROFILE`) < ``base``
    (e.g. the ``--config`` JSON) < the ``grid`` values < what the sweep sets: ``algo``, ``seed``,
    ``seeds=None``, ``out_dir``/``run_name`` (``out_dir/{tag}/seed_{s}``), ``logger`` (when
    given), one torch thread, no progress bar and ``resume=True``.

    Args:
        out_dir: the sweep folder (made absolute: every worker must reach the same path).
        algos: algorithms (:data:`~scmarl.training.TRAIN_ALGORITHMS`).
        seeds: seeds of every configuration.
        grid: field → values; every combination is one configuration per algorithm.
        profile: training profile.
        base: further ``TrainConfig`` fields shared by all runs.
        logger: training logger of every run (default: ``base``'s, else ``"csv"``).

    Raises:
        ValueError: a repeated algorithm or seed, a grid field the sweep manages, an invalid
            config, or two configurations with the same tag.

    Examples:
        >>> runs = plan_sweep("/tmp/sw", ["scmarl", "dmarl"], [0, 1], {"lr": [1e-5, 3e-4]})
        >>> len(runs), runs[0].name, runs[-1].name
        (8, 'scmarl__lr=1e-5/seed_0', 'dmarl__lr=3e-4/seed_1')
        >>> runs[-1].config.lr, runs[-1].config.profile, str(runs[-1].run_dir)
        (0.0003, 'fast', '/tmp/sw/dmarl__lr=3e-4/seed_1')
    """
    out = Path(out_dir).resolve()
    grid = {k: list(v) for k, v in (grid or {}).items()}
    data = dict(base or {})
    chosen = profile or data.pop("profile", None) or DEFAULT_PROFILE
    data.pop("profile", None)
    _check_unique("algorithm", algos)
    _check_unique("seed", seeds)
    for name, values in grid.items():
        _field_type(name)  # unknown field
        if name in SWEEP_MANAGED_FIELDS:
            raise ValueError(f"{name!r} is set by the sweep itself and cannot be swept")
        if not values:
            raise ValueError(f"no values for {name!r}")
    runs, tags = [], {}
    combos = [dict(zip(grid, c, strict=True)) for c in itertools.product(*grid.values())]
    for algo in algos:
        for overrides in combos:
            tag = config_tag(algo, overrides)
            if tag in tags:
                raise ValueError(
                    f"configurations {tags[tag]} and {(algo, overrides)} share the tag {tag!r} "
                    "(a repeated value, or values that differ only in characters a tag drops)"
                )
            tags[tag] = (algo, overrides)
            for s in seeds:
                fields = {
                    **data,
                    **overrides,
                    "algo": algo,
                    "seed": int(s),
                    "seeds": None,
                    "out_dir": str(out / tag),
                    "run_name": RUN_DIR.format(seed=int(s)),
                    "num_threads": RUN_THREADS,
                    "progress": False,
                    "resume": True,
                }
                if logger is not None:
                    fields["logger"] = logger
                fields.setdefault("logger", DEFAULT_LOGGER)
                try:
                    config = TrainConfig.from_profile(chosen, **fields)
                except (TypeError, ValueError) as err:
                    raise ValueError(f"configuration {tag}: {err}") from None
                runs.append(SweepRun(tag, algo, dict(overrides), int(s), config))
    return runs


# ----------------------------------------------------------------------------- run folders
def unit_runs(config: TrainConfig, run_dir: Path) -> list[tuple[TrainConfig, Path]]:
    """The ``train_run`` calls a run consists of: itself, or one per zone (``"decentralized"``).

    Its algorithm's ``unit_runs`` (:mod:`scmarl.algorithms`), as :func:`scmarl.training.train`
    runs them for one seed (their zone seeds and folders).
    """
    return get_algorithm(config.algo).unit_runs(config, Path(run_dir))


def _checkpoint(path: Path) -> dict | None:
    if not path.exists():
        return None
    # the update and config are all a run's state needs; a finished run's agents kept alone
    # (no optimiser or RNG state, ``scmarl reproduce``'s ``agents/``) count as finished too
    return load_checkpoint(path, map_location="cpu", required=("update", "config"))


def _mismatch(saved: Mapping[str, Any], config: TrainConfig) -> list[str]:
    now = asdict(config)
    diffs = []
    for name, value in now.items():
        if name in RESULT_NEUTRAL_FIELDS or name not in saved:
            continue
        old = saved[name]
        if isinstance(value, tuple) and isinstance(old, (list, tuple)):
            old = tuple(old)
        if old != value:
            diffs.append(f"{name}={old!r} there, {value!r} now")
    return diffs


def inspect_run(run: SweepRun) -> tuple[bool, int]:
    """Whether ``run``'s folder holds a finished run, and the updates its checkpoints hold.

    Raises:
        ValueError: a checkpoint there was written with different settings.
    """
    finished, updates = True, 0
    for cfg, path in unit_runs(run.config, run.run_dir):
        ckpt = _checkpoint(path / CHECKPOINT_FILE)
        if ckpt is None:
            finished = False
            continue
        diffs = _mismatch(ckpt.get("config", {}), cfg)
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
                m = _REWARD_KEY.match(key)
                if m:
                    out.setdefault(prefix + m["group"], []).append(
                        {"episodes": row["episodes"], "reward": value}
                    )
    return out


class _LineCounter:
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


# ----------------------------------------------------------------------------- statistics
def t_interval(
    values: Iterable[float], confidence: float = CONFIDENCE
) -> tuple[float, float | None]:
    """Mean and half-width of the Student-t interval of the mean (``None`` for one value).

    ``half = t_{(1+confidence)/2, n-1} · s / √n`` with ``s`` the sample standard deviation.

    Examples:
        >>> mean, half = t_interval([1.0, 2.0, 3.0, 4.0, 5.0])
        >>> mean, round(half, 4)
        (3.0, 1.9632)
        >>> t_interval([7.0])
        (7.0, None)
    """
    import numpy as np
    from scipy import stats

    x = np.asarray(list(values), dtype=float)
    if x.size == 0:
        raise ValueError("no values")
    mean = float(x.mean())
    if x.size < 2:
        return mean, None
    q = float(stats.t.ppf(0.5 + confidence / 2, x.size - 1))
    return mean, q * float(x.std(ddof=1)) / math.sqrt(x.size)


def final_rewards(run: SweepRun, last: int = FINAL_UPDATES) -> dict[str, float]:
    """Group → mean episode reward of the run's last ``last`` updates (raw rewards)."""
    out = {}
    for group, rows in run_histories(run).items():
        tail = rows[-last:]
        out[group] = sum(r["reward"] for r in tail) / len(tail)
    return out


# ----------------------------------------------------------------------------- results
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


# ----------------------------------------------------------------------------- Ray
def _ray_task(config_data: dict[str, Any]) -> dict[str, Any]:
    """Body of a run's Ray task: ``train(config)`` for one run folder, then its record."""
    from scmarl.training.trainer import train

    config = TrainConfig.from_dict(config_data)
    run_dir = Path(config.out_dir) / str(config.run_name)
    start = 0
    for cfg, path in unit_runs(config, run_dir):
        ckpt = _checkpoint(path / CHECKPOINT_FILE)
        start += min(int(ckpt["update"]), cfg.num_updates) if ckpt else 0
    t0 = time.perf_counter()
    train(config)
    record = {
        "wall_s": time.perf_counter() - t0,
        "resumed_from_update": start,
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "finished_at": time.time(),
    }
    atomic_write_text(run_dir / RUN_RECORD_FILE, json.dumps(record, indent=2))
    return record


def init_ray(workers: int | None = None, address: str | None = None):
    """Start a local Ray instance of ``workers`` CPUs, or join the cluster at ``address``.

    Usage statistics are off (:data:`RAY_PRIVACY_ENV`). A local instance binds to the loopback
    address (:data:`RAY_LOOPBACK_ENV`, and the same switch in Ray's constants while it
    starts), has no dashboard and keeps its files in Ray's temporary folder (``/tmp/ray``, or
    ``$RAY_TMPDIR``), outside the repository.

    Returns:
        The ``ray`` module.

    Raises:
        ImportError: Ray is not installed (``pip install 'scmarl[ray]'``).
    """
    os.environ.update(RAY_PRIVACY_ENV)
    import ray

    common = dict(
        include_dashboard=False,
        log_to_driver=False,
        logging_level=logging.WARNING,
        ignore_reinit_error=True,
    )
    if address is not None:
        ray.init(address=address, **common)
        return ray
    with _loopback(ray):
        ray.init(
            num_cpus=workers or available_cpus(),
            num_gpus=0,
            object_store_memory=LOCAL_OBJECT_STORE_BYTES,
            **common,
        )
    return ray


@contextlib.contextmanager
def _loopback(ray):
    """Ray's own switch for single-machine use (on Windows / macOS): the loopback address.

    The environment variable reaches the processes Ray starts; Ray read it into its constants
    when it was imported (torchrl imports it), so that copy is switched too while Ray starts.
    """
    saved_env = {k: os.environ.get(k) for k in RAY_LOOPBACK_ENV}
    constants = getattr(getattr(ray, "_private", None), "ray_constants", None)
    saved = getattr(constants, _RAY_CLUSTER_CONSTANT, None)
    for k, v in RAY_LOOPBACK_ENV.items():
        os.environ.setdefault(k, v)
    if saved is not None:
        setattr(constants, _RAY_CLUSTER_CONSTANT, False)
    try:
        yield
    finally:
        if saved is not None:
            setattr(constants, _RAY_CLUSTER_CONSTANT, saved)
        for k, v in saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def available_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _error_of(err: BaseException) -> tuple[str, str]:
    cause = getattr(err, "cause", None) or err
    message = " ".join(str(cause).split())
    text = f"{type(cause).__name__}: {message}" if message else type(cause).__name__
    return text, str(getattr(err, "traceback_str", None) or err)


def run_sweep(
    runs: Sequence[SweepRun],
    out_dir: str | Path,
    *,
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    meta: Mapping[str, Any] | None = None,
) -> SweepResult:
    """Train every unfinished run as one Ray task, then write the summary files.

    Finished runs are skipped without a task; interrupted ones resume from their checkpoints;
    a run that fails is reported (its error and folder: a printed line, ``sweep.json``,
    ``sweep.md``) and the others go on. When Ray is already initialised in this process, that
    session is used (and left running); otherwise :func:`init_ray` starts one and it is shut
    down at the end.

    Args:
        runs: the plan (:func:`plan_sweep`).
        out_dir: the sweep folder (the summary files go there).
        workers: CPUs of a local Ray instance (default: this machine's available CPUs, at most
            one per run to train); ignored when joining a cluster or using a session that is
            already initialised.
        address: ``"auto"`` or ``"HOST:PORT"`` of a running cluster (``None``: local).
        progress: show the tqdm bar over all runs' updates.
        meta: extra entries for ``sweep.json`` (e.g. the command line).

    Raises:
        ValueError: a run folder holds a run with other settings (nothing is started).
        ImportError: Ray is missing and some run has to be trained.

    Examples:
        >>> runs = plan_sweep("runs/sweep", ["scmarl", "dmarl"], range(10))
        >>> result = run_sweep(runs, "runs/sweep", workers=4)  # doctest: +SKIP
        >>> [o.status for o in result.outcomes][:2], result.failed  # doctest: +SKIP
        (['trained', 'trained'], [])
    """
    from tqdm.auto import tqdm

    t_start = time.perf_counter()
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    outcomes: dict[int, RunOutcome] = {}
    todo: list[int] = []
    initial = 0
    for i, run in enumerate(runs):
        finished, updates = inspect_run(run)
        if finished:
            record = _read_record(run.run_dir)
            outcomes[i] = RunOutcome(
                run, SKIPPED, record.get("wall_s"), record.get("resumed_from_update")
            )
        else:
            todo.append(i)
        initial += updates
    total = sum(run.num_updates for run in runs)
    bar = tqdm(
        total=total, initial=min(initial, total), desc="sweep", unit="update", disable=not progress
    )
    n_skipped = len(runs) - len(todo)
    if n_skipped:
        bar.write(f"{n_skipped} of {len(runs)} runs already finished: skipped")
    ray_info: dict[str, Any] = {"address": address}
    try:
        if todo:
            bar.write(f"{len(todo)} runs to train on Ray")
            outcomes.update(
                _run_tasks(runs, todo, bar, workers=workers, address=address, info=ray_info)
            )
    finally:
        bar.close()
    ordered = [outcomes[i] for i in range(len(runs))]
    wall = time.perf_counter() - t_start
    info = {**(meta or {}), "ray": ray_info}
    summary, figure = write_summary(ordered, out, wall_s=wall, meta=info)
    return SweepResult(out, ordered, summary, figure, wall)


def _read_record(run_dir: Path) -> dict[str, Any]:
    path = run_dir / RUN_RECORD_FILE
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _run_tasks(
    runs: Sequence[SweepRun],
    todo: list[int],
    bar,
    *,
    workers: int | None,
    address: str | None,
    info: dict[str, Any],
) -> dict[int, RunOutcome]:
    try:
        import ray
    except ImportError as err:
        raise ImportError(f"scmarl sweep needs Ray: {RAY_EXTRA_HINT}") from err
    owned = not ray.is_initialized()
    if owned:
        init_ray(workers=workers or min(available_cpus(), len(todo)), address=address)
    info["cpus"] = int(ray.cluster_resources().get("CPU", 0))
    info["started_here"] = owned and address is None
    task = ray.remote(num_cpus=TASK_CPUS, max_retries=TASK_MAX_RETRIES)(_ray_task)
    counter = _LineCounter()
    metrics = {
        i: [p / METRICS_FILE for _, p in unit_runs(runs[i].config, runs[i].run_dir)] for i in todo
    }
    done_updates = sum(runs[i].num_updates for i in range(len(runs)) if i not in metrics)
    pending = {task.remote(asdict(runs[i].config)): i for i in todo}
    outcomes: dict[int, RunOutcome] = {}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=len(pending), timeout=POLL_INTERVAL_S)
            for ref in ready:
                i = pending.pop(ref)
                run = runs[i]
                paths = metrics.pop(i)
                try:
                    record = ray.get(ref)
                except ray.exceptions.RayError as err:
                    message, trace = _error_of(err)
                    # Its partial updates stay counted; the rest will never come.
                    partial = min(sum(counter(p) for p in paths), run.num_updates)
                    done_updates += partial
                    bar.total -= run.num_updates - partial
                    bar.refresh()
                    outcomes[i] = RunOutcome(run, FAILED, error=message, traceback=trace)
                    bar.write(f"FAILED {run.name}: {message} (run folder: {run.run_dir})")
                    continue
                outcomes[i] = RunOutcome(
                    run, TRAINED, record["wall_s"], record["resumed_from_update"]
                )
                done_updates += run.num_updates
                bar.write(f"finished {run.name} in {record['wall_s']:.1f} s")
            running = sum(
                min(sum(counter(p) for p in paths), runs[i].num_updates)
                for i, paths in metrics.items()
            )
            bar.update(min(done_updates + running, bar.total) - bar.n)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if owned:
            ray.shutdown()
    return outcomes


# ----------------------------------------------------------------------------- summary
def summarize(outcomes: Sequence[RunOutcome], last: int = FINAL_UPDATES) -> list[dict[str, Any]]:
    """Per configuration (in plan order): seeds, final rewards (mean ± CI) and wall times."""
    configs: dict[str, dict[str, Any]] = {}
    for o in outcomes:
        c = configs.setdefault(
            o.run.tag,
            {
                "tag": o.run.tag,
                "algo": o.run.algo,
                "overrides": {k: _jsonable(v) for k, v in o.run.overrides.items()},
                "folder": str(o.run.run_dir.parent),
                "seeds": [],
                "failed_seeds": [],
                "_rewards": {},
                "_wall": [],
            },
        )
        if o.status == FAILED:
            c["failed_seeds"].append(o.run.seed)
            continue
        c["seeds"].append(o.run.seed)
        for group, value in final_rewards(o.run, last).items():
            c["_rewards"].setdefault(group, []).append(value)
        if o.wall_s is not None:
            c["_wall"].append(o.wall_s)
    out = []
    for c in configs.values():
        rewards = {}
        for group, values in c.pop("_rewards").items():
            mean, half = t_interval(values)
            rewards[group] = {"mean": mean, "ci95": half, "n": len(values), "values": values}
        wall = c.pop("_wall")
        c["n_seeds"] = len(c["seeds"])
        c["final_reward"] = rewards
        c["wall_s_per_run"] = {
            "mean": sum(wall) / len(wall) if wall else None,
            "values": wall,
        }
        out.append(c)
    return out


def _jsonable(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def write_summary(
    outcomes: Sequence[RunOutcome],
    out_dir: str | Path,
    *,
    wall_s: float | None = None,
    meta: Mapping[str, Any] | None = None,
) -> tuple[dict[str, Any], Path | None]:
    """Write ``sweep.json``, ``sweep.md`` and ``sweep_rewards.png`` into ``out_dir``.

    Returns:
        The ``sweep.json`` content and the figure (``None`` when no run finished).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    configs = summarize(outcomes)
    runs = [
        {
            "tag": o.run.tag,
            "seed": o.run.seed,
            "run_dir": str(o.run.run_dir),
            "status": o.status,
            "wall_s": o.wall_s,
            "resumed_from_update": o.resumed_from_update,
            **({"error": o.error, "traceback": o.traceback} if o.status == FAILED else {}),
        }
        for o in outcomes
    ]
    counts = {s: sum(o.status == s for o in outcomes) for s in (TRAINED, SKIPPED, FAILED)}
    summary = {
        **dict(meta or {}),
        "out_dir": str(out),
        "wall_s": wall_s,
        "final_updates": FINAL_UPDATES,
        "confidence": CONFIDENCE,
        "counts": counts,
        "configurations": configs,
        "runs": runs,
        "failed": [
            {
                "run": r["tag"] + "/" + Path(r["run_dir"]).name,
                "run_dir": r["run_dir"],
                "error": r["error"],
            }
            for r in runs
            if r["status"] == FAILED
        ],
    }
    atomic_write_text(out / SUMMARY_JSON, json.dumps(summary, indent=2, default=str) + "\n")
    atomic_write_text(out / SUMMARY_MD, format_markdown(summary))
    figure = None
    if any(o.status != FAILED for o in outcomes):
        figure = plot_sweep_rewards(outcomes, out / SUMMARY_FIGURE)
    return summary, figure


def format_interval(mean: float | None, half: float | None) -> str:
    """``mean ± half`` for a table, both in the mean's power of ten when it is large or small.

    Examples:
        >>> format_interval(-172200.0, 16100.0), format_interval(0.25, 0.031)
        ('-1.722e5 ± 0.161e5', '0.25 ± 0.031')
        >>> format_interval(3.0, None)
        '3'
        >>> format_interval(None, None)
        '–'
    """
    if mean is None:
        return "–"
    e = math.floor(math.log10(abs(mean))) if mean and math.isfinite(mean) else 0
    if abs(e) < SCIENTIFIC_EXPONENT:
        return f"{mean:.4g}" if half is None else f"{mean:.4g} ± {half:.2g}"
    text = f"{mean / 10**e:.3f}e{e}"
    return text if half is None else f"{text} ± {half / 10**e:.3f}e{e}"


def format_markdown(summary: Mapping[str, Any]) -> str:
    """``sweep.md``: one table row per configuration, then the failed runs."""
    configs = summary["configurations"]
    groups = list(dict.fromkeys(g for c in configs for g in c["final_reward"]))
    counts = summary["counts"]
    pct = round(100 * summary["confidence"])
    lines = [
        f"# Sweep `{summary['out_dir']}`",
        "",
        f"{len(summary['runs'])} runs: {counts[TRAINED]} trained now, {counts[SKIPPED]} skipped "
        f"(finished before), {counts[FAILED]} failed."
        + (f" Wall time of this sweep: {summary['wall_s']:.1f} s." if summary["wall_s"] else ""),
        "",
        f"Final reward of a run: the mean of `train/{{group}}/episode_reward` over its last "
        f"{summary['final_updates']} updates (raw rewards); mean ± {pct} % Student-t interval "
        "over the seeds (no interval for one seed). Wall time: mean over the seeds of the task "
        "that finished each run.",
        "",
        "| configuration | seeds | " + " | ".join(groups) + " | wall s / run |",
        "|---|---:|" + "---:|" * len(groups) + "---:|",
    ]
    for c in configs:
        cells = [
            format_interval(
                c["final_reward"].get(g, {}).get("mean"),
                c["final_reward"].get(g, {}).get("ci95"),
            )
            for g in groups
        ]
        wall = c["wall_s_per_run"]["mean"]
        seeds = str(c["n_seeds"]) + (
            f" ({len(c['failed_seeds'])} failed)" if c["failed_seeds"] else ""
        )
        lines.append(
            f"| `{c['tag']}` | {seeds} | "
            + " | ".join(cells)
            + f" | {'–' if wall is None else f'{wall:.1f}'} |"
        )
    if summary["failed"]:
        lines += ["", "## Failed runs", ""]
        lines += [f"- `{f['run']}` (`{f['run_dir']}`): {f['error']}" for f in summary["failed"]]
    lines += ["", f"Reward curves: `{SUMMARY_FIGURE}`; per-run details: `{SUMMARY_JSON}`.", ""]
    return "\n".join(lines)


def summary_table(summary: Mapping[str, Any]) -> tuple[list[str], list[list[Any]]]:
    """``sweep.json``'s configurations as one table for an experiment tracker: per
    configuration its tag, algorithm, seeds, failed seeds, final reward per group (mean and
    half-width of the interval) and the mean wall time per run.

    Examples:
        >>> summary = {"configurations": [{"tag": "scmarl", "algo": "scmarl", "n_seeds": 2,
        ...     "failed_seeds": [], "wall_s_per_run": {"mean": 3.0},
        ...     "final_reward": {"zone_1": {"mean": -5.0, "ci95": 1.0}}}]}
        >>> columns, rows = summary_table(summary)
        >>> columns[4:]
        ['zone_1/final_reward', 'zone_1/final_reward_ci95', 'wall_s_per_run']
        >>> rows
        [['scmarl', 'scmarl', 2, 0, -5.0, 1.0, 3.0]]
    """
    configs = summary["configurations"]
    groups = list(dict.fromkeys(g for c in configs for g in c["final_reward"]))
    columns = ["configuration", "algo", "seeds", "failed_seeds"]
    columns += [f"{g}/final_reward{s}" for g in groups for s in ("", "_ci95")]
    rows = []
    for c in configs:
        row = [c["tag"], c["algo"], c["n_seeds"], len(c["failed_seeds"])]
        for g in groups:
            r = c["final_reward"].get(g, {})
            row += [r.get("mean"), r.get("ci95")]
        rows.append([*row, c["wall_s_per_run"]["mean"]])
    return [*columns, "wall_s_per_run"], rows


def log_summary(kind: str, result: SweepResult) -> str | None:
    """Log a sweep's summary to the tracker ``kind`` (:mod:`scmarl.tracking`): its settings
    (config), ``sweep/{tag}/{group}/final_reward`` per configuration, the table
    ``sweep/summary`` (:func:`summary_table`) and the figure ``sweep/reward_curves``, in a run
    of job type ``"sweep"`` whose files go to ``out_dir/logs`` (each training run has its own,
    grouped by configuration tag).

    Returns:
        A line saying where the run is (``None`` for ``"none"``).
    """
    from scmarl.tracking import describe, finish, log_figure, log_scalars, log_table, make_logger

    summary = result.summary
    config = {k: v for k, v in summary.items() if k not in ("configurations", "runs", "failed")}
    algos = dict.fromkeys(c["algo"] for c in summary["configurations"])
    logger = make_logger(
        kind,
        result.out_dir,
        name=f"sweep/{result.out_dir.name}",
        config=config,
        job_type="sweep",
        tags=[f"algo={a}" for a in algos],
    )
    if logger is None:
        return None
    finals = {
        f"sweep/{c['tag']}/{g}/final_reward": r["mean"]
        for c in summary["configurations"]
        for g, r in c["final_reward"].items()
        if r.get("mean") is not None
    }
    log_scalars(logger, finals, step=0)
    log_table(logger, "sweep/summary", *summary_table(summary), step=0)
    log_figure(logger, "sweep/reward_curves", result.figure, step=0)
    where = describe(logger)
    finish(logger)
    return where


def plot_sweep_rewards(outcomes: Sequence[RunOutcome], path: Path) -> Path:
    """One panel per group, one line per configuration: mean episode reward over seeds ± CI."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from scipy import stats

    curves: dict[str, dict[str, list[list[dict]]]] = {}  # group → tag → per-seed rows
    for o in outcomes:
        if o.status == FAILED:
            continue
        for group, rows in run_histories(o.run).items():
            if rows:
                curves.setdefault(group, {}).setdefault(o.run.tag, []).append(rows)
    groups = list(curves)
    tags = list(dict.fromkeys(o.run.tag for o in outcomes))
    colors = {tag: f"C{i % 10}" for i, tag in enumerate(tags)}  # the same in every panel
    ncols = max(1, min(len(groups), FIGURE_COLUMNS))
    nrows = max(1, math.ceil(len(groups) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.4 * ncols, 2.9 * nrows + 0.6), squeeze=False)
    flat = list(axes.flat)
    for ax, group in zip(flat, groups, strict=False):
        for tag, seeds in curves[group].items():
            n = min(len(rows) for rows in seeds)
            x = np.array([r["episodes"] for r in seeds[0][:n]])
            y = np.array([[r["reward"] for r in rows[:n]] for rows in seeds])
            mean = y.mean(0)
            ax.plot(x, mean, lw=1.2, label=tag, color=colors[tag])
            if len(seeds) > 1:
                q = stats.t.ppf(0.5 + CONFIDENCE / 2, len(seeds) - 1)
                half = q * y.std(0, ddof=1) / math.sqrt(len(seeds))
                ax.fill_between(x, mean - half, mean + half, alpha=0.25, color=colors[tag])
        ax.set_title(group, fontsize=9)
        ax.set_xlabel("episode")
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
    for ax in flat[len(groups) :]:
        ax.set_visible(False)
    for row in axes:
        row[0].set_ylabel("mean episode reward")
    labels: dict[str, Any] = {}  # one legend entry per configuration, whatever panel it is in
    for ax in flat:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            labels.setdefault(label, handle)
    if labels:
        fig.legend(list(labels.values()), list(labels), loc="lower center", ncol=3, fontsize=7)
    fig.suptitle(f"mean ± {round(100 * CONFIDENCE)} % CI over seeds", fontsize=10)
    legend_rows = math.ceil(len(labels) / 3)
    fig.tight_layout(
        rect=(0, min(0.4, (0.25 * legend_rows + 0.1 * bool(labels)) / fig.get_figheight()), 1, 1)
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name("tmp_" + path.name)
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path


# ----------------------------------------------------------------------------- typing helpers
class _Unsupported(Exception):
    """A field type ``--set`` cannot express."""


_FIELD_TYPES: dict[str, Any] = {}


def _field_type(name: str) -> Any:
    if not _FIELD_TYPES:
        _FIELD_TYPES.update(typing.get_type_hints(TrainConfig))
    if name not in _FIELD_TYPES:
        raise ValueError(
            f"unknown TrainConfig field {name!r}; valid: {', '.join(sorted(_FIELD_TYPES))}"
        )
    if name in SWEEP_MANAGED_FIELDS:
        raise ValueError(
            f"{name!r} is set by the sweep itself (--algo, --seeds, --out, --profile, --logger) "
            "and cannot be swept with --set"
        )
    return _FIELD_TYPES[name]


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _parse_typed(text: str, tp: Any) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if _NONE_TYPE in args and text.lower() in NONE_WORDS:
            return None
        rest = [a for a in args if a is not _NONE_TYPE]
        if len(rest) != 1:
            raise _Unsupported
        return _parse_typed(text, rest[0])
    if tp is bool:
        low = text.lower()
        if low in TRUE_WORDS or low in FALSE_WORDS:
            return low in TRUE_WORDS
        raise ValueError(f"{text!r} is not a boolean (true or false)")
    if tp is int:
        try:
            return int(text)
        except ValueError:
            raise ValueError(f"{text!r} is not an int") from None
    if tp is float:
        try:
            return float(text)
        except ValueError:
            raise ValueError(f"{text!r} is not a number") from None
    if tp is str:
        return text
    if origin is tuple and args == (int, Ellipsis):
        try:
            sizes = tuple(int(p) for p in text.split(HIDDEN_SEPARATOR))
        except ValueError:
            raise ValueError(
                f"{text!r} is not a list of layer sizes like 64{HIDDEN_SEPARATOR}64"
            ) from None
        if any(s < 1 for s in sizes):
            raise ValueError(f"{text!r}: layer sizes must be >= 1")
        return sizes
    raise _Unsupported


def _check_unique(what: str, values: Iterable[Any]) -> None:
    seen: set = set()
    for v in values:
        if v in seen:
            raise ValueError(f"{what} {v!r} is listed twice")
        seen.add(v)
