"""``scmarl evaluate``, ``scmarl compare``, ``scmarl alignment`` and ``scmarl demo``: season-long
closed-loop evaluations, the paper's comparison and the local-agent alignment study.

Schedulers are chosen by name from the one registry, :mod:`scmarl.schedulers.registry`. The
rules need nothing; ``evaluate --checkpoint DIR`` builds trained agents (``scmarl``,
``dmarl``, ``centralized``, each checking that the run was trained with that algorithm) from
one run, and a scheduler that needs more (a decentralized run, a surrogate, MPC settings) is
refused with what it needs and the ``scmarl compare`` command that runs it. Without
``--scheduler`` a ``--checkpoint`` adds the run's own algorithm to the rules.
``scmarl compare`` (:func:`compare_command`) drives :mod:`scmarl.evaluation.compare`.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import time
from collections.abc import Callable, Mapping, Sequence
from datetime import date
from pathlib import Path
from typing import Any

import torch

from scmarl.cli_support import check_output_dir
from scmarl.estimates import check_cost, season_cost
from scmarl.evaluation import compare
from scmarl.evaluation.metrics import season_metrics, summarize
from scmarl.evaluation.outputs import write_outputs
from scmarl.evaluation.parsers import (  # re-exported: they used to live here
    DEFAULT_DEMO_OUT,  # noqa: F401
    DEFAULT_EVALUATE_OUT,
    add_compare_parser,  # noqa: F401
    add_evaluate_parser,  # noqa: F401
    mpc_config_from_args,
    season_config_from_args,
)
from scmarl.evaluation.season import SeasonRunner, load_evaluation_weather
from scmarl.schedulers.base import Scheduler
from scmarl.schedulers.context import SchedulerContext
from scmarl.schedulers.registry import (
    AGENTS,
    RULE,
    UNTRAINED_KINDS,
    SchedulerEntry,
    build_scheduler,
    register_scheduler,
    scheduler_entry,
    scheduler_names,
)
from scmarl.settings.season import DEFAULT_STATION, DEFAULT_YEAR, SeasonConfig
from scmarl.settings.weather import DEFAULT_MISSING_POLICY
from scmarl.tracking import check_available
from scmarl.weather.seasons import WEATHER_DIR_ENV, find_weather_dir, weather_dir_candidates
from scmarl.weather.series import GENERATED_STATION

#: Trained schedulers built from one ``--checkpoint`` run (the registry's agents).
RL_SCHEDULER_NAMES = scheduler_names(AGENTS)
#: Re-export (the registry replaced it): schedulers that need no training, by CLI name.
RULE_SCHEDULERS: dict[str, Callable[[], Scheduler]] = {
    name: functools.partial(build_scheduler, name) for name in scheduler_names(RULE)
}
#: Zones the printed ``field:`` part names before it says "…".
SHOWN_ZONES = 6
#: Metrics printed in the summary table (label, key of :func:`season_metrics`).
TABLE_METRICS = (
    ("total irrigation, sum of zones [m]", "irrigation_total_sum_zones_m"),
    ("mean irrigation depth [mm]", "irrigation_mean_depth_mm"),
    ("irrigation events", "irrigation_events"),
    ("field yield [kg/m2]", "yield_field_kg_m2"),
    ("IWUE, paper convention [kg/m3]", "iwue_paper_kg_m3"),
    ("IWUE, physical [kg/m3]", "iwue_physical_kg_m3"),
    ("days below band, per zone", "days_below_band"),
    ("band-violation integral", "band_violation_integral_total"),
    ("EKF RMSE of theta_RZ", "ekf_rmse_theta_rz"),
)


def rl_scheduler_loader(algo: str) -> Callable[[Path], Scheduler]:
    """A loader of the registry's scheduler ``algo`` (trained agents) from one run folder that
    exits with a clear message when the folder is missing or holds another algorithm."""

    def load(checkpoint: Path) -> Scheduler:
        return _build_from_run(algo, checkpoint)

    load.__name__ = f"load_{algo}"
    return load


#: Re-export (the registry replaced it): loaders of trained schedulers, name →
#: f(checkpoint_dir) -> Scheduler.
CHECKPOINT_SCHEDULERS: dict[str, Callable[[Path], Scheduler]] = {
    name: rl_scheduler_loader(name) for name in RL_SCHEDULER_NAMES
}


def register_scheduler_loader(name: str, loader: Callable[[Path], Scheduler]) -> None:
    """Make ``scmarl evaluate --scheduler NAME --checkpoint DIR`` available (kept for old
    code: it registers trained agents of the algorithm ``name`` in the registry; new code calls
    :func:`~scmarl.schedulers.registry.register_scheduler`)."""

    def build(ctx: SchedulerContext) -> Scheduler:
        return loader(ctx.run(name))

    entry = SchedulerEntry(name, AGENTS, f"trained {name} agents", build, runs=(name,))
    register_scheduler(entry, replace=True)
    CHECKPOINT_SCHEDULERS[name] = loader


def _checkpoint_algo(checkpoint: Path) -> str | None:
    try:
        return json.loads((checkpoint / "config.json").read_text()).get("algo")
    except (OSError, ValueError):
        return None


def _build_from_run(name: str, run: Path, device: str | None = None) -> Scheduler:
    """The registry's scheduler ``name`` built from the one training run ``run``.

    Raises:
        SystemExit: it needs more than one run gives (a surrogate, MPC settings: ``scmarl
            compare`` runs it), or the run is missing or of another algorithm.
    """
    entry = scheduler_entry(name)
    if entry.kind != AGENTS:
        raise SystemExit(
            f"scheduler {name!r} needs {entry.requirements()}, more than --checkpoint "
            f"gives: run it with scmarl compare --scheduler {name}"
        )
    ctx = SchedulerContext(device=device).with_run(entry.runs[0], run)
    try:
        return entry.build(ctx)
    except (FileNotFoundError, ValueError) as err:
        raise SystemExit(f"--scheduler {name} --checkpoint {run}: {err}") from err


def _run_schedulers(runs: Path, algos: list[str]) -> dict[str, list[Scheduler]]:
    """One scheduler per finished run folder of each algorithm below ``runs``."""
    out: dict[str, list[Scheduler]] = {}
    agents = scheduler_names(AGENTS)
    for algo in algos:
        if algo not in agents:
            raise SystemExit(
                f"--algo {algo!r} is not a trained scheduler; "
                f"available: {', '.join(sorted(agents))}"
            )
        dirs = find_run_dirs(runs, algo)
        if not dirs:
            raise SystemExit(f"--runs {runs}: no finished {algo!r} run folder below it")
        out[algo] = [_build_from_run(algo, d) for d in dirs]
    return out


def _schedulers(names: list[str] | None, checkpoint: Path | None) -> dict[str, Scheduler]:
    """The schedulers of ``scmarl evaluate --scheduler NAMES [--checkpoint DIR]`` (default: the
    rules, and with a checkpoint the agents of its algorithm)."""
    available = list(scheduler_names(RULE))
    if checkpoint is not None and not checkpoint.is_dir():
        raise SystemExit(f"--checkpoint {checkpoint}: no such run folder")
    if (
        checkpoint is not None and names and all(n in available for n in names)
    ):  # rules only: the run would be ignored, silently
        raise SystemExit(
            f"--checkpoint {checkpoint} is for trained schedulers, and {', '.join(names)} "
            "use no run: drop --checkpoint, or add the run's --scheduler"
        )
    if checkpoint is not None:
        # By default only the run's own algorithm: the others refuse its run.
        agents = scheduler_names(AGENTS)
        algo = _checkpoint_algo(checkpoint)
        available += [algo] if algo in agents else sorted(agents)
    out = {}
    for name in names or available:
        try:
            entry = scheduler_entry(name)
        except ValueError:
            known = ", ".join(scheduler_names())
            raise SystemExit(f"unknown scheduler {name!r}; available: {known}") from None
        if entry.kind in UNTRAINED_KINDS:  # the rules and the forecast MPC: no run
            out[name] = entry.build()
        elif checkpoint is None:
            raise SystemExit(
                f"scheduler {name!r} needs --checkpoint DIR (a training run): it needs "
                f"{entry.requirements()}"
            )
        else:
            out[name] = _build_from_run(name, checkpoint)
    return out


def _cell(summary) -> str:
    if not isinstance(summary, dict) or summary.get("mean") is None:
        return "n/a"
    mean, std = summary["mean"], summary.get("std") or 0.0
    if isinstance(mean, list):  # per zone
        return "/".join(f"{v:.3g}" for v in mean)
    return f"{mean:.4g} ± {std:.2g}"


def format_summary(per_scheduler: dict[str, list[dict]]) -> str:
    """A text table: one row per metric, one column per scheduler (mean ± std over seeds;
    per-zone metrics as zone1/zone2/...)."""
    names = list(per_scheduler)
    summaries = {k: summarize(v) for k, v in per_scheduler.items()}
    width = max(len(label) for label, _ in TABLE_METRICS)
    lines = [f"{'metric':<{width}}  " + "  ".join(f"{n:>22}" for n in names)]
    for label, key in TABLE_METRICS:
        cells = [f"{_cell(summaries[n].get(key)):>22}" for n in names]
        lines.append(f"{label:<{width}}  " + "  ".join(cells))
    return "\n".join(lines)


def season_table(per_scheduler: Mapping[str, list[dict]]) -> tuple[list[str], list[list]]:
    """The metrics table for a tracker: one row per scheduler (the number of seasons, then the
    mean over them of each :data:`TABLE_METRICS` key; per-zone means as ``zone1/zone2/...``).

    Returns:
        The column names and the rows.
    """
    keys = [key for _, key in TABLE_METRICS]
    rows = []
    for name, metrics in per_scheduler.items():
        summary = summarize(metrics)
        row: list = [name, len(metrics)]
        for key in keys:
            mean = (summary.get(key) or {}).get("mean")
            row.append("/".join(f"{v:.4g}" for v in mean) if isinstance(mean, list) else mean)
        rows.append(row)
    return ["scheduler", "seasons", *keys], rows


def season_scalars(per_scheduler: Mapping[str, list[dict]], prefix: str) -> dict[str, float]:
    """``{prefix}/{scheduler}/{metric}`` → mean over the seasons, for every scalar metric of
    :data:`TABLE_METRICS` (a tracker's summary values)."""
    out = {}
    for name, metrics in per_scheduler.items():
        summary = summarize(metrics)
        for _, key in TABLE_METRICS:
            mean = (summary.get(key) or {}).get("mean")
            if isinstance(mean, float | int):
                out[f"{prefix}/{name}/{key}"] = float(mean)
    return out


def log_season_outputs(
    kind: str,
    out_dir: str | Path,
    per_scheduler: Mapping[str, list[dict]],
    settings: Mapping,
    *,
    job_type: str,
    tags: Sequence[str] = (),
    tables: Sequence[tuple[str, list[str], list[list]]] = (),
    figures: Sequence[tuple[str, Path]] = (),
) -> str | None:
    """Log an evaluation to the tracker ``kind`` (:mod:`scmarl.tracking`), all at step 0.

    Logged: the settings (config), ``{job_type}/{scheduler}/{metric}`` means
    (:func:`season_scalars`), the table ``{job_type}/season_metrics`` (:func:`season_table`)
    and the figure ``{job_type}/season`` (``out_dir/season.png``), then ``tables`` and
    ``figures`` (key, ...). The files go to ``out_dir/logs``.

    Returns:
        A line saying where the run is (``None`` for ``"none"``).
    """
    from scmarl.evaluation.outputs import FIGURE_FILE
    from scmarl.tracking import describe, finish, log_figure, log_scalars, log_table, make_logger

    out = Path(out_dir)
    logger = make_logger(
        kind,
        out,
        name=out.name or job_type,
        config=settings,
        job_type=job_type,
        tags=[f"scheduler={t}" for t in tags],
    )
    if logger is None:
        return None
    log_scalars(logger, season_scalars(per_scheduler, job_type), step=0)
    log_table(logger, f"{job_type}/season_metrics", *season_table(per_scheduler), step=0)
    for key, columns, rows in tables:
        log_table(logger, key, columns, rows, step=0)
    log_figure(logger, f"{job_type}/season", out / FIGURE_FILE, step=0)
    for key, path in figures:
        log_figure(logger, key, path, step=0)
    where = describe(logger)
    finish(logger)
    return where


def find_run_dirs(root: str | Path, algo: str) -> list[Path]:
    """Every finished training run folder of ``algo`` below ``root`` (itself included, two
    levels down: ``scmarl train --seeds`` parents and ``scmarl sweep`` layouts), sorted.

    A run folder holds ``config.json`` (with ``"algo": algo``) and ``checkpoints/last.pt``.
    """
    root = Path(root)
    found = []
    for cfg in [root / "config.json", *root.glob("*/config.json"), *root.glob("*/*/config.json")]:
        run = cfg.parent
        if not (run / "checkpoints" / "last.pt").exists():
            continue
        try:
            if json.loads(cfg.read_text()).get("algo") == algo:
                found.append(run)
        except (OSError, ValueError):
            continue
    return sorted(set(found))


def run_evaluation(
    schedulers: Mapping[str, Scheduler | Sequence[Scheduler]],
    *,
    weather=None,
    config: SeasonConfig | None = None,
    seeds: int = 1,
    out_dir: str | Path = DEFAULT_EVALUATE_OUT,
    device: str | None = None,
    field=None,
) -> dict[str, list[dict]]:
    """Run every scheduler over ``seeds`` noise seeds, write the outputs, return the metrics.

    A name may map to several schedulers (e.g. one per training seed); its results are every
    scheduler × noise seed. Schedulers with ``spawn()`` (the built-in ones) are evaluated in
    one batch (:meth:`SeasonRunner.run_batch`), the others season after season. ``field`` is
    the field of every season (default Lethbridge; the command line passes the runs' own,
    :func:`~scmarl.training.run_field.evaluation_field`).
    """
    runner = SeasonRunner(field=field, weather=weather, config=config, device=device)
    results: dict[str, list] = {name: [] for name in schedulers}
    items, owners, slots = [], [], {}
    for name, scheds in schedulers.items():
        group = list(scheds) if isinstance(scheds, Sequence) else [scheds]
        for sched in group:
            for seed in range(seeds):
                slot = len(results[name])
                results[name].append(None)
                if hasattr(sched, "spawn"):
                    items.append((sched.spawn(), seed))
                    owners.append((name, slot))
                else:
                    slots[(name, slot)] = (sched, seed)
    for (name, slot), res in zip(owners, runner.run_batch(items), strict=True):
        results[name][slot] = res
    for (name, slot), (sched, seed) in slots.items():
        results[name][slot] = runner.run(sched, seed=seed)
    write_outputs(results, out_dir)
    return {k: [season_metrics(r) for r in v] for k, v in results.items()}


def read_weather_file(
    path: str | Path, *, allow_extreme: bool = False, missing: str = DEFAULT_MISSING_POLICY
):
    """The weather CSV given on the command line (``--weather``).

    Args:
        path: the file.
        allow_extreme: accept values beyond the plausibility bounds.
        missing: what a gap does (``--weather-missing``: ``"refuse"`` or ``"fill"``).

    Raises:
        FileNotFoundError: no such file.
        ValueError: an unreadable or invalid file, naming the file (and line and column).
    """
    from scmarl.weather.readers import read_weather_csv

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--weather {path}: no such file")
    return read_weather_csv(path, allow_extreme=allow_extreme, missing=missing)


def weather_settings(args: argparse.Namespace) -> dict[str, Any]:
    """How ``--weather`` / ``--year`` / ``--weather-missing`` chose the season (the settings
    recorded with the outputs)."""
    missing = getattr(args, "weather_missing", DEFAULT_MISSING_POLICY)
    if args.weather is not None:
        return {"file": args.weather, "missing": missing}
    year = DEFAULT_YEAR if args.year is None else args.year
    return {"station": DEFAULT_STATION, "year": year, "year_given": args.year is not None}


def evaluation_weather(args: argparse.Namespace):
    """The season's weather of ``evaluate`` and ``compare``: the ``--weather`` file (its gaps
    as ``--weather-missing`` says), the ``--year`` season of the data folder, or the default
    season (generated when the data folder is absent).

    Raises:
        SystemExit: ``--year`` without the data folder (one line saying how to point at it).
        FileNotFoundError, ValueError: a missing or bad ``--weather`` file.
    """
    if args.weather is not None:
        return read_weather_file(
            args.weather,
            allow_extreme=args.allow_extreme_weather,
            missing=getattr(args, "weather_missing", DEFAULT_MISSING_POLICY),
        )
    if args.year is not None and find_weather_dir(required=False) is None:
        raise SystemExit(
            f"--year {args.year}: the weather data folder was not found (tried "
            f"{', '.join(str(p) for p in weather_dir_candidates())}), and a station season comes "
            f"only from it: point {WEATHER_DIR_ENV} at the folder holding acis/ and tidy/, or "
            "give a weather file with --weather FILE"
        )
    return load_evaluation_weather(
        DEFAULT_STATION, DEFAULT_YEAR if args.year is None else args.year
    )


def season_line(weather) -> str:
    """The season in words (``season: ...`` lines): a generated season says so, and why."""
    year = weather.start.year
    if weather.generated:
        return (
            f"a generated {year} season ({weather.source}; no weather data folder was found: set "
            f"{WEATHER_DIR_ENV} for the station seasons, or give --weather FILE)"
        )
    text = f"{weather.label} {year}"
    if weather.source and weather.source != weather.label:
        text += f" ({weather.source})"
    return text


def field_line(field, runs: Sequence[Path], field_csv: str | None) -> str:
    """The evaluated field in words (the printed ``field:`` part)."""
    shown = field.zone_names[:SHOWN_ZONES]
    zones = ", ".join(shown) + (" …" if field.n_zones > len(shown) else "")
    if field_csv is not None:
        where = field_csv
    elif runs:
        where = "the runs' own field" if len(runs) > 1 else f"the run's own field ({runs[0]})"
    else:
        where = "Lethbridge"
    return f"{where}, {field.n_zones} zones ({zones})"


def _evaluated_field(args: argparse.Namespace, runs: Sequence[Path]):
    """The field of an evaluation of ``runs`` (``--field-csv``, else the runs' own), checked
    (:func:`~scmarl.training.run_field.evaluation_field`)."""
    from scmarl.training.run_field import evaluation_field

    try:
        return evaluation_field(
            runs,
            getattr(args, "field_csv", None),
            other_field=getattr(args, "other_field", False),
        )
    except (FileNotFoundError, ValueError) as err:
        raise SystemExit(str(err)) from None


def _scheduler_runs(schedulers: Mapping[str, Scheduler | Sequence[Scheduler]]) -> list[Path]:
    """The training run folders the schedulers were built from, in order, once each."""
    out: list[Path] = []
    for scheds in schedulers.values():
        for s in list(scheds) if isinstance(scheds, Sequence) else [scheds]:
            run = getattr(s, "run_dir", None)
            if run is not None and Path(run) not in out:
                out.append(Path(run))
    return out


def _print_or_check(args: argparse.Namespace, settings: dict[str, Any], logger_kind: str) -> bool:
    """``--print-config``: print ``settings`` and return True. Else refuse an unusable ``--out``
    and a missing tracker package before any season runs, and return False."""
    if args.print_config:
        from scmarl.training.cli import print_config

        print_config(settings)
        return True
    check_output_dir(args.out, "--out")
    check_available(logger_kind)
    return False


def evaluate_command(args: argparse.Namespace) -> int:
    """``scmarl evaluate``: run the seasons of the named schedulers and write their outputs."""
    config = season_config_from_args(args)
    planners = [
        n
        for n in args.scheduler or ()
        if n in scheduler_names()
        and scheduler_entry(n).kind in UNTRAINED_KINDS  # the others need runs: said below
        and scheduler_entry(n).needs_forecast
    ]
    if planners and config.forecast_horizon is None:
        raise SystemExit(
            f"{', '.join(planners)} plan(s) on the weather forecast: add --forecast-horizon 14"
        )
    if args.runs is not None:
        if args.checkpoint is not None:
            raise SystemExit("give --runs DIR --algo A or --checkpoint DIR, not both")
        if not args.algo:
            raise SystemExit("--runs DIR needs --algo (e.g. --algo scmarl)")
    logger_kind = getattr(args, "logger", "none")
    settings = {
        "season": dataclasses.asdict(config),
        "weather": weather_settings(args),
        "weather_missing": getattr(args, "weather_missing", DEFAULT_MISSING_POLICY),
        "allow_extreme_weather": args.allow_extreme_weather,
        "field_csv": getattr(args, "field_csv", None),
        "other_field": getattr(args, "other_field", False),
        "scheduler": args.scheduler,
        "checkpoint": args.checkpoint,
        "runs": args.runs,
        "algo": args.algo,
        "seeds": args.seeds,
        "out": args.out,
        "device": args.device,
        "logger": logger_kind,
    }
    if _print_or_check(args, settings, logger_kind):
        return 0
    torch.manual_seed(0)
    weather = evaluation_weather(args)
    checkpoint = Path(args.checkpoint) if args.checkpoint else None
    if args.runs is not None:
        all_rules = scheduler_names(RULE)
        rules = [n for n in (args.scheduler or all_rules) if n not in args.algo]
        unknown = sorted(set(rules) - set(all_rules))
        if unknown:
            raise SystemExit(
                f"with --runs, --scheduler takes rules ({', '.join(sorted(all_rules))}) "
                f"and the --algo names; got {', '.join(unknown)}"
            )
        schedulers = {name: build_scheduler(name) for name in rules}
        schedulers.update(_run_schedulers(Path(args.runs), args.algo))
    else:
        schedulers = _schedulers(args.scheduler, checkpoint)
    runs = _scheduler_runs(schedulers)
    field = _evaluated_field(args, runs)
    count = sum(len(s) if isinstance(s, Sequence) else 1 for s in schedulers.values())
    if config.n_days is not None:
        days = config.n_days
    else:
        days = (date(DEFAULT_YEAR, *config.end) - date(DEFAULT_YEAR, *config.start)).days + 1
    cost = season_cost(
        seasons=count * args.seeds, days=days, zones=field.n_zones, nodes=field.grid.n_nodes
    )
    check_cost(cost, "scmarl evaluate", force=args.force)
    print(
        f"season: {season_line(weather)}; field: {field_line(field, runs, args.field_csv)}; "
        f"schedulers: {', '.join(schedulers)}; seeds: {args.seeds}"
    )
    per = run_evaluation(
        schedulers,
        weather=weather,
        config=config,
        seeds=args.seeds,
        out_dir=args.out,
        device=args.device,
        field=field,
    )
    print(format_summary(per))
    print(f"outputs written to {args.out}/ (metrics.json, schedule.csv, season.png)")
    where = log_season_outputs(
        logger_kind, args.out, per, settings, job_type="evaluate", tags=list(schedulers)
    )
    if where:
        print(where)
    return 0


def demo_command(args: argparse.Namespace) -> int:
    """``scmarl demo``: a season on the Lethbridge field with built-in (generated) weather, no
    data files."""
    check_output_dir(args.out, "--out")
    from scmarl.weather.generator import WeatherGenerator
    from scmarl.weather.series import WeatherSeries

    field = _evaluated_field(args, [])
    g = WeatherGenerator().sample(1, torch.Generator().manual_seed(args.seed))
    weather = WeatherSeries.from_arrays(
        date(DEFAULT_YEAR, 5, 1),
        g.tavg_c[0].numpy(),
        g.precip_mm[0].numpy(),
        g.et0_mm[0].numpy(),
        station=GENERATED_STATION,
        source=f"WeatherGenerator(seed={args.seed})",
    )
    schedulers = {name: build_scheduler(name) for name in scheduler_names(RULE)}
    where = "the Lethbridge field" if args.field_csv is None else args.field_csv
    print(
        f"demo: {where} ({field.n_zones} zones) over 15 May - 4 Sep of a generated season, "
        "closed loop with the EKF, triggered rule vs never irrigating"
    )
    per = run_evaluation(schedulers, weather=weather, out_dir=args.out, field=field)
    print(format_summary(per))
    print(f"outputs written to {args.out}/ (metrics.json, schedule.csv, season.png)")
    return 0


def alignment_command(args: argparse.Namespace) -> int:
    """``scmarl alignment``: local agents against the coordinator (paper Table 3)."""
    from scmarl.evaluation.alignment import AlignmentConfig, evaluate_alignment, format_alignment

    torch.manual_seed(0)
    tolerances = tuple(t if t == "u_min" else float(t) for t in args.tolerance)
    checkpoint = Path(args.checkpoint)
    agents = scheduler_names(AGENTS)
    algo = _checkpoint_algo(checkpoint)
    if algo is not None and algo not in agents:
        raise SystemExit(
            f"scmarl alignment: {checkpoint} is a {algo!r} run; the alignment study takes the "
            f"trained agents of one run ({', '.join(agents)})"
        )
    ctx = SchedulerContext(device=args.device)
    try:
        # An unreadable run (algo None) fails in the first agents' loader, naming what it lacks.
        name = algo or agents[0]
        scheduler = build_scheduler(name, ctx.with_run(name, checkpoint))
        config = AlignmentConfig(n_states=args.n, seed=args.seed, tolerances=tolerances)
    except (FileNotFoundError, ValueError) as err:
        raise SystemExit(f"scmarl alignment: {err}") from err
    field = _evaluated_field(args, [checkpoint])
    result = evaluate_alignment(scheduler, config, field=field)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
    else:
        print(format_alignment(result))
    return 0


def compare_command(args: argparse.Namespace) -> int:
    """``scmarl compare``: train what is missing, run the comparison, write and print it."""
    names = args.scheduler or list(compare.DEFAULT_COMPARE_SCHEDULERS)
    known = scheduler_names()
    unknown = [n for n in names if n not in known]
    if unknown:
        raise SystemExit(f"unknown scheduler(s) {unknown}; known: {', '.join(known)}")
    config = season_config_from_args(args, SeasonConfig(forecast_horizon=args.horizon))
    ctx = SchedulerContext(
        runs_dir=Path(args.runs),
        surrogate_path=Path(args.surrogate) if args.surrogate else None,
        horizon=args.horizon,
        unification=args.unification,
        physics_steps_per_day=args.physics_steps_per_day,
        device=args.device,
        mpc=mpc_config_from_args(args),
    )
    train_overrides: dict[str, Any] = {}
    if args.train_config:
        from scmarl.training.cli import read_config_file

        train_overrides = read_config_file(args.train_config, "--train-config")
    if args.train_episodes is not None:
        train_overrides["episodes"] = args.train_episodes
    if getattr(args, "field_csv", None) is not None:  # agents trained here train on it
        train_overrides.setdefault("field_csv", args.field_csv)
    logger_kind = getattr(args, "logger", "none")
    settings = {
        "schedulers": names,
        "season": dataclasses.asdict(config),
        "mpc": dataclasses.asdict(ctx.mpc) if ctx.mpc is not None else None,
        "context": {k: v for k, v in dataclasses.asdict(ctx).items() if k not in ("mpc", "field")},
        "weather": weather_settings(args),
        "weather_missing": getattr(args, "weather_missing", DEFAULT_MISSING_POLICY),
        "field_csv": getattr(args, "field_csv", None),
        "other_field": getattr(args, "other_field", False),
        "allow_extreme_weather": args.allow_extreme_weather,
        "seeds": args.seeds,
        "jobs": args.jobs,
        "train_overrides": train_overrides,
        "out": args.out,
        "logger": logger_kind,
    }
    if _print_or_check(args, settings, logger_kind):
        return 0
    # The weather and the field file first: a bad file must not wait for the training of
    # missing inputs.
    weather = evaluation_weather(args)
    if getattr(args, "field_csv", None) is not None:
        _evaluated_field(args, [])
    # through compare's module attributes, so that tests can replace the compute
    if compare.missing_inputs(names, ctx) and not args.no_train:
        check_output_dir(ctx.runs_dir, "--runs")

    def field_of_runs():
        runs = [r for n in names for r in compare.scheduler_runs(n, ctx) if r is not None]
        return runs, _evaluated_field(args, runs)

    compare.ensure_inputs(
        names,
        ctx,
        train_overrides=train_overrides,
        allow_training=not args.no_train,
        surrogate_field=lambda: field_of_runs()[1],
    )
    runs, field = field_of_runs()
    ctx = dataclasses.replace(ctx, field=field)
    title = f"{season_line(weather)}, {args.seeds} seeds"
    print(
        f"compare: {', '.join(names)} on {title}; field: "
        f"{field_line(field, runs, args.field_csv)}; trained inputs from {ctx.runs_dir}"
    )
    t0 = time.perf_counter()
    results = compare.run_comparison(
        names,
        ctx,
        seeds=args.seeds,
        weather=weather,
        config=config,
        out_dir=args.out,
        jobs=args.jobs,
        resume=not args.fresh,
        field=field,
    )
    paths = compare.write_comparison(results, args.out, title)
    print(paths["comparison_md"].read_text())
    for warning in json.loads(paths["comparison_json"].read_text()).get("warnings", []):
        print(f"warning: {warning}")
    print(f"outputs written to {args.out}/ ({time.perf_counter() - t0:.0f} s)")
    if logger_kind != "none":
        doc = json.loads(paths["comparison_json"].read_text())
        where = log_season_outputs(
            logger_kind,
            args.out,
            {n: [season_metrics(r) for r in rs] for n, rs in results.items()},
            settings,
            job_type="compare",
            tags=names,
            tables=compare.comparison_tracker_tables(doc),
            figures=[
                (f"compare/{k.replace('figure_', 'season_')}", p)
                for k, p in paths.items()
                if k.startswith("figure_")
            ],
        )
        print(where)
    return 0
