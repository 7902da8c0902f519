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
import dataclasses
import json
from collections.abc import Callable, Mapping, Sequence
from datetime import date
from pathlib import Path

import torch

from scmarl.cli_support import check_output_dir
from scmarl.evaluation.metrics import season_metrics, summarize
from scmarl.evaluation.outputs import write_outputs
from scmarl.evaluation.parsers import (  # re-exported: they used to live here
    DEFAULT_DEMO_OUT,  # noqa: F401
    DEFAULT_EVALUATE_OUT,
    add_evaluate_parser,  # noqa: F401
    season_config_from_args,
)
from scmarl.evaluation.season import (
    DEFAULT_STATION,
    DEFAULT_YEAR,
    SeasonConfig,
    SeasonRunner,
    load_evaluation_weather,
)
from scmarl.schedulers.base import Scheduler
from scmarl.schedulers.rules import NeverIrrigate, TriggeredScheduler

#: Schedulers that need no training, by CLI name.
RULE_SCHEDULERS: dict[str, Callable[[], Scheduler]] = {
    "triggered": TriggeredScheduler,
    "never": NeverIrrigate,
}
#: Loaders of trained schedulers: name → f(checkpoint_dir) -> Scheduler.
CHECKPOINT_SCHEDULERS: dict[str, Callable[[Path], Scheduler]] = {}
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


def read_weather_file(path: str | Path, *, allow_extreme: bool = False):
    """The weather CSV given on the command line (``--weather``).

    Raises:
        FileNotFoundError: no such file.
        ValueError: an unreadable or invalid file, naming the file (and line and column).
    """
    from scmarl.weather.readers import read_weather_csv

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--weather {path}: no such file")
    return read_weather_csv(path, allow_extreme=allow_extreme)


def _evaluate(args: argparse.Namespace) -> int:
    config = season_config_from_args(args)
    if args.runs is not None:
        if args.checkpoint is not None:
            raise SystemExit("give --runs DIR --algo A or --checkpoint DIR, not both")
        if not args.algo:
            raise SystemExit("--runs DIR needs --algo (e.g. --algo scmarl)")
    if args.print_config:
        from scmarl.training.cli import print_config

        print_config(
            {
                "season": dataclasses.asdict(config),
                "weather": args.weather or {"station": DEFAULT_STATION, "year": args.year},
                "allow_extreme_weather": args.allow_extreme_weather,
                "scheduler": args.scheduler,
                "checkpoint": args.checkpoint,
                "runs": args.runs,
                "algo": args.algo,
                "seeds": args.seeds,
                "out": args.out,
                "device": args.device,
            }
        )
        return 0
    check_output_dir(args.out, "--out")
    torch.manual_seed(0)
    if args.weather is not None:
        weather = read_weather_file(args.weather, allow_extreme=args.allow_extreme_weather)
    else:
        weather = load_evaluation_weather(DEFAULT_STATION, args.year)
    checkpoint = Path(args.checkpoint) if args.checkpoint else None
    if args.runs is not None:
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
    check_output_dir(args.out, "--out")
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
