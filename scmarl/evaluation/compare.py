"""``scmarl compare`` as a library: the paper's comparison (Tables 1 and 4) from our own trained
agents, season after season, on N noise seeds.

:func:`run_comparison` runs a set of schedulers of the registry
(:mod:`scmarl.schedulers.registry`; default :data:`DEFAULT_COMPARE_SCHEDULERS`: triggered,
DMARL, SCMARL, LB-MA-MPC, SCMARL + MPC, SCMARL + physics MPC, centralized) through the
season-long closed loop (EKF, forecasts over ``ctx.horizon`` days) and
:func:`write_comparison` (:mod:`scmarl.evaluation.compare_tables`) writes

* ``comparison.md`` / ``comparison.json``: Table 1 (SCMARL vs DMARL) and Table 4 (SCMARL + MPC
  vs LB-MA-MPC) — total irrigation (sum over zones, the paper's convention, and the area-weighted
  mean depth), IWUE (paper convention and physical), mean ± std over seeds, relative differences
  and whether the paper's orderings hold — next to the paper's numbers (paper §7), and one row per
  scheduler;
* the season outputs of :func:`~scmarl.evaluation.outputs.write_outputs` (``metrics.json``,
  ``schedule.csv``, ``metrics_table.md``, the side-by-side ``season.png``) and one figure per
  table pair (``season_table1.png``, ``season_table4.png``).

Trained inputs come from one folder (a :class:`~scmarl.schedulers.context.SchedulerContext`,
``--runs``): ``scmarl/``, ``dmarl/``, ``centralized/`` and ``decentralized/`` training runs and
``surrogate/model.pt``. Each of those may be one run folder or hold several (``scmarl/seed_0``
… as ``scmarl train --seeds`` and ``scmarl sweep`` write them): every scheduler built on
trained agents is then evaluated on each training run × noise seed, and the tables average over
all of them. What a requested scheduler needs and is missing is trained first
(:func:`ensure_inputs`, :mod:`scmarl.evaluation.compare_inputs`). Every finished season is
stored in ``seasons/`` of the output folder as it ends, and a rerun picks the stored ones up
(nothing is lost when a long comparison is interrupted).

The command itself (``scmarl compare``) lives in :mod:`scmarl.evaluation.cli`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from scmarl.evaluation.compare_inputs import ensure_inputs, missing_inputs
from scmarl.evaluation.compare_tables import (  # re-exported: they used to live here
    COMPARE_METRICS,
    COMPARISON_JSON,
    COMPARISON_MD,
    PAPER_RESULTS,
    TABLE_PAIRS,
    comparison_tables,
    comparison_tracker_tables,
    format_comparison,
    relative_difference,
    write_comparison,
)
from scmarl.evaluation.metrics import season_metrics
from scmarl.evaluation.season import SeasonResult, SeasonRunner, load_evaluation_weather
from scmarl.io import PlainLoadError, atomic_write, first_line, load_plain
from scmarl.schedulers.context import SURROGATE_DIR, SchedulerContext
from scmarl.schedulers.registry import SCHEDULERS, SchedulerEntry, build_scheduler, scheduler_entry
from scmarl.settings.compare import (
    DEFAULT_COMPARE_OUT,
    DEFAULT_COMPARE_SCHEDULERS,
    DEFAULT_COMPARE_SEEDS,
    DEFAULT_RUNS_DIR,
)
from scmarl.settings.season import SeasonConfig

#: Re-exports of the names the registry replaced (:mod:`scmarl.schedulers.registry`).
CompareContext = SchedulerContext
SchedulerSpec = SchedulerEntry
COMPARE_SCHEDULERS = SCHEDULERS
#: Sub-folder of the output folder holding the finished seasons.
SEASONS_DIR = "seasons"


def scheduler_runs(name: str, ctx: SchedulerContext) -> list[Path | None]:
    """The training runs one scheduler is evaluated on: one per trained run of its agents'
    algorithm (``[None]`` for the rules)."""
    algo = scheduler_entry(name).training_algo
    if algo is None:
        return [None]
    return list(ctx.training_runs(algo))


_WORKER_CACHE: dict[str, Any] = {}


def _season_path(out_dir: Path, name: str, seed: int, run: int | None = None) -> Path:
    """Where a finished season is stored (``run``: index of the training run, for schedulers
    evaluated on several)."""
    safe = name.replace("+", "_plus_").replace("/", "_")
    tag = "" if run is None else f"_run{run}"
    return out_dir / SEASONS_DIR / f"{safe}{tag}_seed{seed}.pt"


def store_season(result: SeasonResult, path: Path) -> None:
    """Store a finished season atomically: tensors and plain data only, so that
    :func:`load_stored_season` never unpickles code."""
    state = result.to_state()
    atomic_write(path, lambda p: torch.save(state, p))


def load_stored_season(path: Path) -> SeasonResult:
    """A season stored by :func:`store_season`.

    Raises:
        ValueError: the file is not a readable stored season (the message says what to do).
    """
    try:
        return SeasonResult.from_state(load_plain(path, map_location="cpu"))
    except Exception as err:  # unreadable file, or a state without the result's fields
        if isinstance(err, PlainLoadError):
            detail = err.detail
        else:
            detail = f"{type(err).__name__}: {first_line(err)}"
        raise ValueError(
            f"{path} is not a readable stored season ({detail}); delete it and compare runs "
            "that season again"
        ) from None


def _scheduler_for(name: str, run: Path | None, ctx: SchedulerContext):
    """The scheduler ``name`` built from the training run ``run`` (cached per process)."""
    algo = scheduler_entry(name).training_algo
    sub = ctx if run is None or algo is None else ctx.with_run(algo, run)
    key = json.dumps([name, str(sub)])
    if key not in _WORKER_CACHE:
        _WORKER_CACHE[key] = build_scheduler(name, sub)
    return _WORKER_CACHE[key]


def _runner(runner_args: dict[str, Any]) -> SeasonRunner:
    key = "runner:" + json.dumps(runner_args, default=str)
    if key not in _WORKER_CACHE:
        _WORKER_CACHE[key] = SeasonRunner(**runner_args)
    return _WORKER_CACHE[key]


def _record_run(result: SeasonResult, run: str | Path | None) -> None:
    """Name the training run a season's scheduler was built from in its result (the MPC
    schedulers do not carry it themselves), so the tables count the runs each side used."""
    if run is not None and result.training_run is None:
        result.training_run = str(run)


def _run_one(
    name: str,
    seed: int,
    ctx: SchedulerContext,
    runner_args: dict[str, Any],
    out_dir: str,
    threads: int | None,
    run: str | None = None,
    run_index: int | None = None,
) -> tuple[str, int, str]:
    """Worker: one scheduler on one seed, stored under ``out_dir/seasons``."""
    if threads is not None:
        torch.set_num_threads(threads)
    sched = _scheduler_for(name, None if run is None else Path(run), ctx)
    result = _runner(runner_args).run(sched, seed=seed, progress=False)
    _record_run(result, run)
    path = _season_path(Path(out_dir), name, seed, run_index)
    store_season(result, path)
    return name, seed, str(path)


def run_comparison(
    names: Sequence[str],
    ctx: SchedulerContext,
    *,
    seeds: int = DEFAULT_COMPARE_SEEDS,
    weather=None,
    config: SeasonConfig | None = None,
    out_dir: str | Path = DEFAULT_COMPARE_OUT,
    jobs: int = 1,
    threads: int | None = 1,
    resume: bool = True,
    progress: bool = True,
    field=None,
) -> dict[str, list[SeasonResult]]:
    """Every scheduler on every training run of its agents and seeds ``0..seeds−1``; finished
    seasons are stored and reused.

    A scheduler built on trained agents is evaluated once per trained run of its algorithm
    (:meth:`SchedulerContext.training_runs`: one run folder, or one per training seed below
    it). In this process (``jobs == 1``) the seasons of the rules and of the agents alone run
    in one batch (:meth:`SeasonRunner.run_batch`); the MPC schedulers run season by season.

    Args:
        names: scheduler names of :data:`~scmarl.schedulers.registry.SCHEDULERS` (their
            inputs must exist: see :func:`ensure_inputs`).
        ctx: the trained inputs.
        seeds: number of noise seeds.
        weather: the season's weather (default: Lethbridge CDA 2022, or a generated season).
        config: season settings (default: EKF, forecast over ``ctx.horizon`` days).
        out_dir: output folder (``seasons/`` holds the finished seasons).
        jobs: worker processes (1: in this process).
        threads: torch threads per worker.
        resume: reuse stored seasons.
        progress: show a progress bar over the seasons.
        field: the field of every season (default ``ctx.field``, else Lethbridge; the command
            line passes the runs' own, :func:`~scmarl.training.run_field.evaluation_field`).

    Returns:
        name → one :class:`SeasonResult` per (training run, seed), runs first.
    """
    for n in names:
        scheduler_entry(n)  # an unknown name fails before any season
    if seeds < 1 or jobs < 1:
        raise ValueError("seeds and jobs must be >= 1")
    out = Path(out_dir)
    weather = weather if weather is not None else load_evaluation_weather()
    config = config or SeasonConfig(forecast_horizon=ctx.horizon)
    if config.forecast_horizon is None:
        config = replace(config, forecast_horizon=ctx.horizon)
    config = replace(config, progress=False)
    field = field if field is not None else ctx.field
    runner_args = {"field": field, "weather": weather, "config": config, "device": None}
    # (name, run folder, run index for the file name, seed); one run keeps the old names.
    plan = []
    for n in names:
        runs = scheduler_runs(n, ctx)
        for i, run in enumerate(runs):
            for s in range(seeds):
                plan.append((n, run, None if len(runs) == 1 else i, s))
    todo = [p for p in plan if not (resume and _season_path(out, p[0], p[3], p[2]).exists())]
    from tqdm.auto import tqdm

    bar = tqdm(total=len(todo), desc="seasons", disable=not progress or not todo)
    if jobs == 1 or len(todo) <= 1:
        if threads is not None:
            torch.set_num_threads(threads)
        batch, one_by_one = [], []
        for item in todo:
            sched = _scheduler_for(item[0], item[1], ctx)
            (batch if hasattr(sched, "spawn") else one_by_one).append((item, sched))
        if batch:
            bar.set_postfix_str(f"{len(batch)} seasons in one batch")
            results = _runner(runner_args).run_batch([(s.spawn(), it[3]) for it, s in batch])
            for (it, _), res in zip(batch, results, strict=True):
                _record_run(res, it[1])
                store_season(res, _season_path(out, it[0], it[3], it[2]))
            bar.update(len(batch))
        for (n, run, idx, s), _ in one_by_one:
            bar.set_postfix_str(f"{n} seed {s}")
            r = None if run is None else str(run)
            _run_one(n, s, ctx, runner_args, str(out), threads, r, idx)
            bar.update(1)
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
            futures = [
                pool.submit(
                    _run_one,
                    n,
                    s,
                    ctx,
                    runner_args,
                    str(out),
                    threads,
                    None if run is None else str(run),
                    idx,
                )
                for n, run, idx, s in todo
            ]
            for fut in as_completed(futures):
                n, s, _ = fut.result()
                bar.set_postfix_str(f"{n} seed {s}")
                bar.update(1)
    bar.close()
    results: dict[str, list[SeasonResult]] = {n: [] for n in names}
    for n, _, idx, s in plan:
        results[n].append(load_stored_season(_season_path(out, n, s, idx)))
    return results


__all__ = [
    "COMPARE_METRICS",
    "COMPARE_SCHEDULERS",
    "COMPARISON_JSON",
    "COMPARISON_MD",
    "DEFAULT_COMPARE_OUT",
    "DEFAULT_COMPARE_SCHEDULERS",
    "DEFAULT_COMPARE_SEEDS",
    "DEFAULT_RUNS_DIR",
    "PAPER_RESULTS",
    "SEASONS_DIR",
    "SURROGATE_DIR",
    "TABLE_PAIRS",
    "CompareContext",
    "SchedulerSpec",
    "build_scheduler",
    "comparison_tables",
    "comparison_tracker_tables",
    "ensure_inputs",
    "format_comparison",
    "missing_inputs",
    "relative_difference",
    "run_comparison",
    "scheduler_runs",
    "load_stored_season",
    "season_metrics",
    "store_season",
    "write_comparison",
]
