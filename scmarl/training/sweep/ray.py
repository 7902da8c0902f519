"""The runs of a sweep as Ray tasks (:func:`run_sweep`): a local Ray instance or a cluster,
one task of one CPU per run, progress from the runs' metrics files, failures reported per run.

Ray is an optional dependency (``pip install 'scmarl[ray]'``); it is imported when a sweep
starts.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import socket
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from scmarl.io import atomic_write_text, refuse_links
from scmarl.locks import FolderLock
from scmarl.training.config import TrainConfig
from scmarl.training.sweep.runs import (
    FAILED,
    RUN_RECORD_FILE,
    SKIPPED,
    TRAINED,
    LineCounter,
    RunOutcome,
    SweepResult,
    SweepRun,
    inspect_run,
    read_checkpoint,
    unit_runs,
)
from scmarl.training.sweep.summary import write_summary
from scmarl.training.sweep.watchdog import LOG_FILE, is_own_session, watchdog_command
from scmarl.training.trainer import CHECKPOINT_FILE, METRICS_FILE

#: CPUs a run's Ray task asks for.
TASK_CPUS = 1


#: Ray retries of a task whose worker process died; 0: reported as failed, and the next sweep
#: resumes it from its checkpoint.
TASK_MAX_RETRIES = 0


#: Seconds between two polls of the runs' metrics files (the progress bar).
POLL_INTERVAL_S = 1.0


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


def _ray_task(config_data: dict[str, Any]) -> dict[str, Any]:
    """Body of a run's Ray task: ``train(config)`` for one run folder, then its record."""
    from scmarl.training.trainer import train

    config = TrainConfig.from_dict(config_data)
    run_dir = Path(config.out_dir) / str(config.run_name)
    start = 0
    for cfg, path in unit_runs(config, run_dir):
        ckpt = read_checkpoint(path / CHECKPOINT_FILE)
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
    ``$RAY_TMPDIR``), outside the repository. A local instance started here gets a watchdog
    (:func:`start_watchdog`): should this process be killed with SIGKILL, no process of the
    instance outlives it.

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
    started = not ray.is_initialized()  # else ray.init keeps the session there is
    with _loopback(ray):
        ray.init(
            num_cpus=workers or available_cpus(),
            num_gpus=0,
            object_store_memory=LOCAL_OBJECT_STORE_BYTES,
            **common,
        )
    if started:
        start_watchdog(ray)
    return ray


@contextlib.contextmanager
def tasks_guard(ray, pending, owned: bool):
    """Around waiting for Ray tasks: an error or an interrupt cancels the tasks still in
    ``pending`` (a collection of object refs, read when it happens), and a Ray instance this
    process started (``owned``) is shut down at the end either way."""
    try:
        yield
    except BaseException:
        for ref in list(pending):
            ray.cancel(ref, force=True)
        raise
    finally:
        if owned:
            ray.shutdown()


#: The watchdog of each local Ray instance this process started (finished ones are reaped
#: when the next one starts).
_WATCHDOGS: list[subprocess.Popen] = []


def start_watchdog(ray) -> subprocess.Popen | None:
    """Start the :mod:`~scmarl.training.sweep.watchdog` of the local Ray instance this process
    has just started.

    SIGKILL of this process cannot be caught: the watchdog, a process of its own session, then
    ends what is left of the instance, and only of this instance (``ray stop`` restricted to its
    session folder). The session folder is ``os.path.join(get_temp_dir(), get_session_name())``
    of ``ray.get_runtime_context()``; the log is ``logs/scmarl_watchdog.log`` in that folder.

    Returns:
        The watchdog, or ``None`` where there is none: not on Linux (it reads ``/proc``), the
        instance was not started by this process (its session name ends with the PID of the
        process that started it), or the watchdog could not be started (logged; the sweep
        goes on without it).
    """
    if not sys.platform.startswith("linux"):
        return None
    context = ray.get_runtime_context()
    session = context.get_session_name()
    if not is_own_session(session, os.getpid()):
        return None
    folder = Path(context.get_temp_dir()) / session
    cmd = watchdog_command(os.getpid(), folder)
    _WATCHDOGS[:] = [w for w in _WATCHDOGS if w.poll() is None]
    flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
    try:  # appended, never through a link (as scmarl.io.append_text)
        with open(os.open(folder / "logs" / LOG_FILE, flags, 0o644), "ab") as log:
            proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=log,
                start_new_session=True,  # no Ctrl-C or hang-up of the terminal reaches it
            )
    except OSError as err:
        logging.getLogger(__name__).warning("no watchdog for Ray session %s: %s", session, err)
        return None
    _WATCHDOGS.append(proc)
    return proc


#: Signals that end a sweep the way Ctrl-C does: its tasks are cancelled and the local Ray
#: instance it started is shut down, so no Ray process outlives it (SIGKILL cannot be caught:
#: the watchdog of :func:`start_watchdog` ends what it leaves).
TERMINATING_SIGNALS = ("SIGTERM", "SIGHUP")


@contextlib.contextmanager
def _signals_end_the_sweep():
    """While the sweep runs, :data:`TERMINATING_SIGNALS` raise ``SystemExit`` (status 128 +
    signal) in the main thread, so the ``finally`` that shuts Ray down runs."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    received: list[int] = []

    def stop(signum, frame):
        received.append(signum)
        raise SystemExit(128 + signum)

    old = {}
    for name in TERMINATING_SIGNALS:
        sig = getattr(signal, name, None)
        if sig is not None:
            old[sig] = signal.signal(sig, stop)
    try:
        yield
    except SystemExit:
        if received:  # Ray turns an interrupted wait into SystemExit(1): keep the signal's
            raise SystemExit(128 + received[0]) from None
        raise
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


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
        ValueError: a run folder holds a run with other settings, or the sweep folder holds a
            link (nothing is started).
        scmarl.locks.FolderBusyError: another sweep is writing ``out_dir``.
        ImportError: Ray is missing and some run has to be trained.

    Examples:
        >>> from scmarl.training.sweep import plan_sweep
        >>> runs = plan_sweep("runs/sweep", ["scmarl", "dmarl"], range(10))
        >>> result = run_sweep(runs, "runs/sweep", workers=4)  # doctest: +SKIP
        >>> [o.status for o in result.outcomes][:2], result.failed  # doctest: +SKIP
        (['trained', 'trained'], [])
    """
    out = Path(out_dir).resolve()
    refuse_links(out, "sweep folder")
    with FolderLock(out, "sweep folder"):  # one sweep writes a folder at a time
        return _run_sweep(runs, out, workers=workers, address=address, progress=progress, meta=meta)


def _run_sweep(
    runs: Sequence[SweepRun],
    out: Path,
    *,
    workers: int | None,
    address: str | None,
    progress: bool,
    meta: Mapping[str, Any] | None,
) -> SweepResult:
    from tqdm.auto import tqdm

    t_start = time.perf_counter()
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
    cpus = available_cpus()
    if owned and address is None and workers is not None and workers > cpus:
        # more workers than CPUs only slow each other down (and start a process each)
        bar.write(f"--workers {workers} is more than the {cpus} CPUs here: using {cpus}")
        workers = cpus
    if owned:
        init_ray(workers=workers or min(cpus, len(todo)), address=address)
    info["started_here"] = owned and address is None
    # After ray.init: Ray's core installs a SIGTERM handler of its own that aborts the driver.
    with _signals_end_the_sweep() if owned else contextlib.nullcontext():
        return _wait_for_tasks(ray, runs, todo, bar, owned, info)


def _wait_for_tasks(ray, runs, todo, bar, owned: bool, info: dict) -> dict[int, RunOutcome]:
    """Start one task per run of ``todo`` and collect the outcomes; shut down an owned Ray."""
    info["cpus"] = int(ray.cluster_resources().get("CPU", 0))
    task = ray.remote(num_cpus=TASK_CPUS, max_retries=TASK_MAX_RETRIES)(_ray_task)
    counter = LineCounter()
    metrics = {
        i: [p / METRICS_FILE for _, p in unit_runs(runs[i].config, runs[i].run_dir)] for i in todo
    }
    done_updates = sum(runs[i].num_updates for i in range(len(runs)) if i not in metrics)
    pending = {task.remote(asdict(runs[i].config)): i for i in todo}
    outcomes: dict[int, RunOutcome] = {}
    with tasks_guard(ray, pending, owned):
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
    return outcomes
