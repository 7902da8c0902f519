"""Seasons of a reproduction: build, run (batched where possible), store, reload.

A :class:`SeasonJob` is one closed-loop season: a scheduler of the registry, the training run
its agents come from (``None`` for the rules), the noise seed and the weather. :func:`run_jobs`
runs every job whose stored result is missing (one file per season under the part's folder,
written as the season ends, so an interrupted part loses at most the seasons in flight) and
returns all results in job order. Jobs of schedulers that can be spawned (rules, agents alone)
run in one :meth:`~scmarl.evaluation.season.SeasonRunner.run_batch` per weather; the MPC
schedulers run season by season.
"""

from __future__ import annotations

import importlib.util
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from scmarl.evaluation.compare import load_stored_season, store_season
from scmarl.evaluation.metrics import season_metrics
from scmarl.evaluation.season import SeasonResult, SeasonRunner
from scmarl.schedulers.context import SchedulerContext
from scmarl.schedulers.registry import build_scheduler, scheduler_entry
from scmarl.settings.season import SeasonConfig

#: Seasons run in one batch at most (memory: every season holds its EKF covariances).
MAX_BATCH_SEASONS = 128
#: Characters kept in a stored season's file name.
_UNSAFE = re.compile(r"[^A-Za-z0-9._=-]")


@dataclass(frozen=True)
class SeasonJob:
    """One season to run.

    Attributes:
        label: the scheduler's label in the results (e.g. ``lb-ma-mpc[any]``).
        scheduler: its registry name.
        run: the training run folder its agents come from (``None``: a rule).
        training_seed: that run's seed (``None`` for a rule).
        noise_seed: the season's noise seed.
        weather_key: which weather (a key of the ``weathers`` given to :func:`run_jobs`).
        unification: LB-MA-MPC unification rule (``None``: the context's).
    """

    label: str
    scheduler: str
    run: Path | None
    training_seed: int | None
    noise_seed: int
    weather_key: str
    unification: str | None = None

    def file_name(self) -> str:
        """The stored season's file name."""
        ts = "none" if self.training_seed is None else str(self.training_seed)
        name = f"{self.weather_key}__{self.label}__train{ts}__noise{self.noise_seed}.pt"
        return _UNSAFE.sub("_", name)


def build_job_scheduler(job: SeasonJob, ctx: SchedulerContext, cache: dict) -> Any:
    """The scheduler of ``job`` (its registry name, on its training run and unification rule),
    built once per such triple and kept in ``cache``."""
    key = (job.scheduler, str(job.run), job.unification)
    if key not in cache:
        sub = ctx if job.unification is None else replace(ctx, unification=job.unification)
        algo = scheduler_entry(job.scheduler).training_algo
        if job.run is not None and algo is not None:
            sub = sub.with_run(algo, job.run)
        cache[key] = build_scheduler(job.scheduler, sub)
    return cache[key]


def run_jobs(
    jobs: Sequence[SeasonJob],
    weathers: Mapping[str, Any],
    ctx: SchedulerContext,
    store_dir: str | Path,
    *,
    config: SeasonConfig | None = None,
    progress: bool = True,
    desc: str = "seasons",
    workers: int = 1,
    address: str | None = None,
) -> list[SeasonResult]:
    """Run the jobs whose stored season is missing; return every job's result (job order).

    With ``workers`` > 1 (or a cluster ``address``) the seasons run as Ray tasks
    (:func:`run_weather_jobs`), ``workers`` at a time on a local instance: a weather's batched
    seasons in one task, so they batch as they would in one process and the stored seasons are
    the same bit for bit, and each season of a scheduler that runs alone (the MPCs) in its own.
    A task that fails leaves the other tasks' seasons stored; its error is raised once every
    task has ended.

    Args:
        jobs: the seasons.
        weathers: weather series by :attr:`SeasonJob.weather_key`.
        ctx: where the trained inputs are (runs folder, surrogate, MPC settings) and the
            field of the seasons (``ctx.field``; ``None``: Lethbridge).
        store_dir: folder of the stored seasons.
        config: season settings (default: EKF, forecast over ``ctx.horizon`` days).
        progress: a progress bar over the seasons to run.
        desc: the bar's label.
        workers: Ray tasks at a time (1: in this process, no Ray).
        address: ``"auto"`` or ``"HOST:PORT"`` of a Ray cluster to run the tasks on.

    Raises:
        RuntimeError: a weather's task failed (after the others ended).
    """
    from tqdm.auto import tqdm

    store = Path(store_dir).resolve()
    store.mkdir(parents=True, exist_ok=True)
    config = config or SeasonConfig(forecast_horizon=ctx.horizon)
    config = replace(config, progress=False)
    todo = [j for j in jobs if not (store / j.file_name()).exists()]
    bar = tqdm(total=len(todo), desc=desc, disable=not progress or not todo)
    by_weather: dict[str, list[SeasonJob]] = {}
    for j in todo:
        by_weather.setdefault(j.weather_key, []).append(j)
    cache: dict = {}
    try:
        if use_ray(workers, address, bar.write):
            tasks = _ray_tasks(by_weather, ctx, cache)
            if len(tasks) > 1:
                _run_on_ray(tasks, weathers, ctx, store, config, workers, address, bar)
                by_weather = {}
        for key, group in by_weather.items():
            run_weather_jobs(group, weathers[key], ctx, store, config, cache=cache, bar=bar)
    finally:
        bar.close()
    return [load_stored_season(store / j.file_name()) for j in jobs]


def run_weather_jobs(
    jobs: Sequence[SeasonJob],
    weather: Any,
    ctx: SchedulerContext,
    store_dir: str | Path,
    config: SeasonConfig,
    *,
    cache: dict | None = None,
    bar: Any = None,
) -> int:
    """Run and store the seasons of ``jobs``, all on the one ``weather``: the spawnable
    schedulers' in batches of :data:`MAX_BATCH_SEASONS` (job order), the others one by one.
    Returns the number of seasons run."""
    store = Path(store_dir)
    cache = {} if cache is None else cache
    runner = SeasonRunner(field=ctx.field, weather=weather, config=config)
    built = [(j, build_job_scheduler(j, ctx, cache)) for j in jobs]
    batch = [(j, s) for j, s in built if hasattr(s, "spawn")]
    for start in range(0, len(batch), MAX_BATCH_SEASONS):
        chunk = batch[start : start + MAX_BATCH_SEASONS]
        results = runner.run_batch([(s.spawn(), j.noise_seed) for j, s in chunk])
        for (j, _), res in zip(chunk, results, strict=True):
            res.scheduler = j.label
            store_season(res, store / j.file_name())
        if bar is not None:
            bar.update(len(chunk))
    for j, s in built:
        if hasattr(s, "spawn"):
            continue
        if bar is not None:
            bar.set_postfix_str(f"{j.label} train {j.training_seed} noise {j.noise_seed}")
        res = runner.run(s, seed=j.noise_seed, progress=False)
        res.scheduler = j.label
        store_season(res, store / j.file_name())
        if bar is not None:
            bar.update(1)
    return len(jobs)


def use_ray(workers: int, address: str | None, note=print) -> bool:
    """Whether season work with ``workers`` and ``address`` goes to Ray tasks: more than one
    worker or a cluster address, and Ray installed. Without Ray a local run stays in this
    process (with a ``note``); a cluster address without Ray is an error.

    Raises:
        ImportError: an ``address`` is given and Ray is not installed.
    """
    if workers <= 1 and address is None:
        return False
    if importlib.util.find_spec("ray") is None:
        if address is not None:
            raise ImportError("a Ray cluster address needs Ray: pip install 'scmarl[ray]'")
        note(f"{workers} season workers need Ray (pip install 'scmarl[ray]'): running here")
        return False
    return True


def _weather_task(jobs, weather, ctx, store, config) -> int:
    """One weather's seasons in a Ray worker (one CPU: one torch thread)."""
    import torch

    torch.set_num_threads(1)
    return run_weather_jobs(jobs, weather, ctx, store, config)


def _absolute(ctx: SchedulerContext) -> SchedulerContext:
    """``ctx`` with absolute paths (a Ray worker need not share this process's folder)."""
    surrogate = None if ctx.surrogate_path is None else Path(ctx.surrogate_path).resolve()
    chosen = tuple((a, str(Path(p).resolve())) for a, p in ctx.chosen_runs)
    return replace(
        ctx, runs_dir=Path(ctx.runs_dir).resolve(), surrogate_path=surrogate, chosen_runs=chosen
    )


def _ray_tasks(
    by_weather: Mapping[str, list[SeasonJob]], ctx: SchedulerContext, cache: dict
) -> list[tuple[str, list[SeasonJob]]]:
    """The Ray tasks of :func:`run_jobs`: each weather's batched jobs together (so they batch as
    in one process), every season of a scheduler that runs alone (the MPCs) by itself."""
    tasks = []
    for key, group in by_weather.items():
        alone = [j for j in group if not hasattr(build_job_scheduler(j, ctx, cache), "spawn")]
        batched = [j for j in group if j not in alone]
        if batched:
            tasks.append((key, batched))
        tasks.extend((key, [j]) for j in alone)
    return tasks


def _run_on_ray(tasks, weathers, ctx, store, config, workers, address, bar) -> None:
    """Every task's jobs in one Ray task; raise the first failure once all have ended."""
    import ray

    from scmarl.training.sweep.ray import init_ray, tasks_guard

    owned = not ray.is_initialized()
    if owned:
        init_ray(workers=workers, address=address)
    ctx = _absolute(ctx)
    task = ray.remote(num_cpus=1, max_retries=0)(_weather_task)
    pending = {task.remote(jobs, weathers[key], ctx, store, config): key for key, jobs in tasks}
    errors: list[str] = []
    with tasks_guard(ray, pending, owned):
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            key = pending.pop(ready[0])
            try:
                bar.update(ray.get(ready[0]))
            except ray.exceptions.RayError as err:
                errors.append(f"{key}: {str(err).strip().splitlines()[-1]}")
                bar.write(f"FAILED the seasons of {key}: {errors[-1]}")
    if errors:
        raise RuntimeError(
            f"{len(errors)} of {len(tasks)} season tasks failed (the others' seasons are "
            f"stored): {'; '.join(errors[:3])}"
        )


def zone_days_below(metrics: Mapping[str, Any]) -> float:
    """Zone-days below the band over the season (summed over zones)."""
    return float(np.sum(metrics["days_below_band"]))


#: Scalar metrics of the reproduction's tables: name → how it is read from
#: :func:`~scmarl.evaluation.metrics.season_metrics`.
TABLE_METRICS = {
    "irrigation_total_sum_zones_m": lambda m: m["irrigation_total_sum_zones_m"],
    "irrigation_mean_depth_mm": lambda m: m["irrigation_mean_depth_mm"],
    "iwue_paper_kg_m3": lambda m: m["iwue_paper_kg_m3"],
    "iwue_physical_kg_m3": lambda m: m["iwue_physical_kg_m3"],
    "yield_field_kg_m2": lambda m: m["yield_field_kg_m2"],
    "zone_days_below_band": zone_days_below,
    "band_violation_integral_total": lambda m: m["band_violation_integral_total"],
    "irrigation_events": lambda m: m["irrigation_events"],
}


def metric_rows(jobs: Sequence[SeasonJob], results: Sequence[SeasonResult]) -> list[dict]:
    """One JSON-ready row per season: the job's labels and :data:`TABLE_METRICS`."""
    rows = []
    for j, r in zip(jobs, results, strict=True):
        m = season_metrics(r)
        row = {
            "label": j.label,
            "training_seed": j.training_seed,
            "noise_seed": j.noise_seed,
            "weather": j.weather_key,
        }
        for name, read in TABLE_METRICS.items():
            v = read(m)
            row[name] = None if v is None else float(v)
        rows.append(row)
    return rows


def grouped(
    rows: Sequence[Mapping[str, Any]], label: str, metric: str, weather: str | None = None
) -> dict[int | None, list[float]]:
    """``training seed → [value per noise seed]`` of one label's metric (rows with a ``None``
    value are left out)."""
    out: dict[int | None, list[float]] = {}
    for r in rows:
        if r["label"] != label or (weather is not None and r["weather"] != weather):
            continue
        if r[metric] is None:
            continue
        out.setdefault(r["training_seed"], []).append(float(r[metric]))
    return dict(sorted(out.items(), key=lambda kv: -1 if kv[0] is None else kv[0]))


__all__ = [
    "SeasonJob",
    "TABLE_METRICS",
    "build_job_scheduler",
    "grouped",
    "metric_rows",
    "run_jobs",
    "run_weather_jobs",
    "use_ray",
]
