"""``scmarl evaluate``, ``scmarl alignment`` and ``scmarl demo``: season-long closed-loop
evaluations and the local-agent alignment study.

Schedulers are chosen by name from :data:`RULE_SCHEDULERS` (no training needed) and, with
``--checkpoint``, from trained agents (registered by :func:`register_scheduler_loader`;
``scmarl``, ``dmarl`` and ``centralized`` are registered here, each checking that the run was
trained with that algorithm). Without ``--scheduler`` a ``--checkpoint`` adds the run's own
algorithm to the rule schedulers.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from datetime import date
from pathlib import Path

import torch

from scmarl.evaluation.metrics import season_metrics, summarize
from scmarl.evaluation.outputs import write_outputs
from scmarl.evaluation.season import (
    DEFAULT_STATION,
    DEFAULT_YEAR,
    SeasonConfig,
    SeasonRunner,
    load_evaluation_weather,
)
from scmarl.schedulers.base import Scheduler
from scmarl.schedulers.rules import NeverIrrigate, TriggeredScheduler
from scmarl.weather.readers import read_weather_csv

#: Schedulers that need no training, by CLI name.
RULE_SCHEDULERS: dict[str, Callable[[], Scheduler]] = {
    "triggered": TriggeredScheduler,
    "never": NeverIrrigate,
}
#: Loaders of trained schedulers: name → f(checkpoint_dir) -> Scheduler.
CHECKPOINT_SCHEDULERS: dict[str, Callable[[Path], Scheduler]] = {}
#: Default output folder of ``scmarl evaluate``.
DEFAULT_EVALUATE_OUT = "runs/evaluate"
#: Default output folder of ``scmarl demo``.
DEFAULT_DEMO_OUT = "runs/demo"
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


def register_scheduler_loader(name: str, loader: Callable[[Path], Scheduler]) -> None:
    """Make ``scmarl evaluate --scheduler NAME --checkpoint DIR`` available."""
    CHECKPOINT_SCHEDULERS[name] = loader


def rl_scheduler_loader(algo: str) -> Callable[[Path], Scheduler]:
    """A loader of trained ``algo`` agents (:class:`~scmarl.schedulers.rl.RLScheduler`) that
    exits with a clear message when the run folder is missing or holds another algorithm."""

    def load(checkpoint: Path) -> Scheduler:
        from scmarl.schedulers.rl import RLScheduler

        try:
            return RLScheduler.from_run(checkpoint, algo=algo)
        except (FileNotFoundError, ValueError) as err:
            raise SystemExit(f"--scheduler {algo} --checkpoint {checkpoint}: {err}") from err

    load.__name__ = f"load_{algo}"
    return load


#: Trained schedulers registered by default (the algorithms of :mod:`scmarl.training`).
RL_SCHEDULER_NAMES = ("scmarl", "dmarl", "centralized")
for _algo in RL_SCHEDULER_NAMES:
    register_scheduler_loader(_algo, rl_scheduler_loader(_algo))


def _month_day(text: str) -> tuple[int, int]:
    try:
        month, day = (int(x) for x in text.split("-"))
        date(2001, month, day)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected MM-DD, got {text!r}") from err
    return month, day


def _checkpoint_algo(checkpoint: Path) -> str | None:
    try:
        return json.loads((checkpoint / "config.json").read_text()).get("algo")
    except (OSError, ValueError):
        return None


def _run_schedulers(runs: Path, algos: list[str]) -> dict[str, list[Scheduler]]:
    """One scheduler per finished run folder of each algorithm below ``runs``."""
    out: dict[str, list[Scheduler]] = {}
    for algo in algos:
        if algo not in CHECKPOINT_SCHEDULERS:
            known = ", ".join(sorted(CHECKPOINT_SCHEDULERS))
            raise SystemExit(f"--algo {algo!r} is not a trained scheduler; available: {known}")
        dirs = find_run_dirs(runs, algo)
        if not dirs:
            raise SystemExit(f"--runs {runs}: no finished {algo!r} run folder below it")
        out[algo] = [CHECKPOINT_SCHEDULERS[algo](d) for d in dirs]
    return out


def _schedulers(names: list[str] | None, checkpoint: Path | None) -> dict[str, Scheduler]:
    available = sorted(RULE_SCHEDULERS)
    if checkpoint is not None:
        # By default only the run's own algorithm: the loaders reject the others.
        algo = _checkpoint_algo(checkpoint)
        rl = [algo] if algo in CHECKPOINT_SCHEDULERS else sorted(CHECKPOINT_SCHEDULERS)
        available += rl
    names = names or available
    out = {}
    for name in names:
        if name in RULE_SCHEDULERS:
            out[name] = RULE_SCHEDULERS[name]()
        elif name in CHECKPOINT_SCHEDULERS:
            if checkpoint is None:
                raise SystemExit(f"scheduler {name!r} needs --checkpoint DIR (a training run)")
            out[name] = CHECKPOINT_SCHEDULERS[name](checkpoint)
        else:
            known = sorted(RULE_SCHEDULERS) + sorted(CHECKPOINT_SCHEDULERS)
            raise SystemExit(f"unknown scheduler {name!r}; available: {', '.join(known)}")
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
) -> dict[str, list[dict]]:
    """Run every scheduler over ``seeds`` noise seeds, write the outputs, return the metrics.

    A name may map to several schedulers (e.g. one per training seed); its results are every
    scheduler × noise seed. Schedulers with ``spawn()`` (the built-in ones) are evaluated in
    one batch (:meth:`SeasonRunner.run_batch`), the others season after season.
    """
    runner = SeasonRunner(weather=weather, config=config, device=device)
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


def _evaluate(args: argparse.Namespace) -> int:
    torch.manual_seed(0)
    if args.weather is not None:
        weather = read_weather_csv(args.weather)
    else:
        weather = load_evaluation_weather(DEFAULT_STATION, args.year)
    config = SeasonConfig()
    if args.start:
        config = replace(config, start=args.start)
    if args.end:
        config = replace(config, end=args.end)
    if args.days:
        config = replace(config, n_days=args.days)
    checkpoint = Path(args.checkpoint) if args.checkpoint else None
    if args.runs is not None:
        if args.checkpoint is not None:
            raise SystemExit("give --runs DIR --algo A or --checkpoint DIR, not both")
        if not args.algo:
            raise SystemExit("--runs DIR needs --algo (e.g. --algo scmarl)")
        rules = [n for n in (args.scheduler or RULE_SCHEDULERS) if n not in args.algo]
        unknown = sorted(set(rules) - set(RULE_SCHEDULERS))
        if unknown:
            raise SystemExit(
                f"with --runs, --scheduler takes rules ({', '.join(sorted(RULE_SCHEDULERS))}) "
                f"and the --algo names; got {', '.join(unknown)}"
            )
        schedulers = {name: RULE_SCHEDULERS[name]() for name in rules}
        schedulers.update(_run_schedulers(Path(args.runs), args.algo))
    else:
        schedulers = _schedulers(args.scheduler, checkpoint)
    src = weather.source or weather.station
    print(
        f"season: {weather.station} {weather.start.year} ({src}); schedulers: "
        f"{', '.join(schedulers)}; seeds: {args.seeds}"
    )
    per = run_evaluation(
        schedulers,
        weather=weather,
        config=config,
        seeds=args.seeds,
        out_dir=args.out,
        device=args.device,
    )
    print(format_summary(per))
    print(f"outputs written to {args.out}/ (metrics.json, schedule.csv, season.png)")
    return 0


def _demo(args: argparse.Namespace) -> int:
    """A season on the Lethbridge field with built-in (generated) weather, no data files."""
    from scmarl.weather.generator import WeatherGenerator
    from scmarl.weather.series import WeatherSeries

    g = WeatherGenerator().sample(1, torch.Generator().manual_seed(args.seed))
    weather = WeatherSeries.from_arrays(
        date(DEFAULT_YEAR, 5, 1),
        g.tavg_c[0].numpy(),
        g.precip_mm[0].numpy(),
        g.et0_mm[0].numpy(),
        station="generated",
        source=f"WeatherGenerator(seed={args.seed})",
    )
    schedulers = {name: make() for name, make in RULE_SCHEDULERS.items()}
    print(
        "demo: the Lethbridge field (3 zones) over 15 May - 4 Sep of a generated season, "
        "closed loop with the EKF, triggered rule vs never irrigating"
    )
    per = run_evaluation(schedulers, weather=weather, out_dir=args.out)
    print(format_summary(per))
    print(f"outputs written to {args.out}/ (metrics.json, schedule.csv, season.png)")
    return 0


def _alignment(args: argparse.Namespace) -> int:
    from scmarl.evaluation.alignment import AlignmentConfig, evaluate_alignment, format_alignment
    from scmarl.schedulers.rl import RLScheduler

    torch.manual_seed(0)
    tolerances = tuple(t if t == "u_min" else float(t) for t in args.tolerance)
    try:
        scheduler = RLScheduler.from_run(Path(args.checkpoint), device=args.device)
        config = AlignmentConfig(n_states=args.n, seed=args.seed, tolerances=tolerances)
    except (FileNotFoundError, ValueError) as err:
        raise SystemExit(f"scmarl alignment: {err}") from err
    result = evaluate_alignment(scheduler, config)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
    else:
        print(format_alignment(result))
    return 0


def _tolerance(text: str) -> str:
    if text == "u_min":
        return text
    try:
        if float(text) >= 0:
            return text
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"a tolerance is 'u_min' or a number >= 0, got {text!r}")


def add_evaluate_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``scmarl evaluate``, ``scmarl alignment`` and ``scmarl demo``."""
    ev = sub.add_parser("evaluate", help="season-long closed-loop evaluation of schedulers")
    ev.add_argument(
        "--scheduler",
        nargs="+",
        default=None,
        help="scheduler names (default: every available one)",
    )
    ev.add_argument("--checkpoint", default=None, help="training run folder for RL schedulers")
    ev.add_argument(
        "--runs",
        default=None,
        help="folder of training runs: every finished run of each --algo below it is "
        "evaluated (with the --scheduler rules, default: all rules), all in one batch",
    )
    ev.add_argument(
        "--algo", nargs="+", default=None, help="algorithms to pick up from --runs (e.g. scmarl)"
    )
    src = ev.add_mutually_exclusive_group()
    src.add_argument("--weather", default=None, help="weather CSV (ACIS export or tidy)")
    src.add_argument(
        "--year",
        type=int,
        default=DEFAULT_YEAR,
        help="Lethbridge CDA season from the shared data folder (default 2022; a "
        "generated season when the folder is absent)",
    )
    ev.add_argument("--start", type=_month_day, default=None, help="first day, MM-DD (05-15)")
    ev.add_argument("--end", type=_month_day, default=None, help="last day, MM-DD (09-04)")
    ev.add_argument("--days", type=int, default=None, help="season length (overrides --end)")
    ev.add_argument("--seeds", type=int, default=1, help="noise seeds 0..N-1")
    ev.add_argument("--out", default=DEFAULT_EVALUATE_OUT)
    ev.add_argument("--device", default=None)
    ev.set_defaults(func=_evaluate)

    from scmarl.evaluation.alignment import DEFAULT_N_STATES, DEFAULT_SEED, DEFAULT_TOLERANCES

    al = sub.add_parser(
        "alignment",
        help="agreement of trained local agents with the coordinator on random states (Table 3)",
    )
    al.add_argument("--checkpoint", required=True, help="training run folder")
    al.add_argument("--n", type=int, default=DEFAULT_N_STATES, help="random states")
    al.add_argument("--seed", type=int, default=DEFAULT_SEED, help="seed of the states")
    al.add_argument(
        "--tolerance",
        type=_tolerance,
        nargs="+",
        default=[str(t) for t in DEFAULT_TOLERANCES],
        help="zero tolerances [mm/day] or 'u_min' (the first is the headline)",
    )
    al.add_argument("--json", action="store_true", help="print one JSON object")
    al.add_argument("--device", default=None)
    al.set_defaults(func=_alignment)

    demo = sub.add_parser("demo", help="a season with built-in weather (no data, no training)")
    demo.add_argument("--seed", type=int, default=0, help="seed of the generated weather")
    demo.add_argument("--out", default=DEFAULT_DEMO_OUT)
    demo.set_defaults(func=_demo)
