"""The receding-horizon forecast MPC against the triggered rule and the oracle (docs/oracle.md,
"The forecast MPC"; benchmarks/README.md, "Forecast MPC").

Per season: the perfect-information oracle (:func:`~scmarl.evaluation.oracle.solve_oracle`,
default budgets) replayed in the closed loop (:func:`~scmarl.evaluation.oracle.evaluate_oracle`),
the triggered rule and the forecast MPC, each with the EKF, the sensor, model noise and a noisy
14-day forecast (``SeasonConfig(forecast_horizon=14)``), one season per noise seed. Reported,
for each scheduler against the oracle: the cost of its applied schedule on the oracle's
objective and noise-free model (``schedule_cost``) and the relative extra cost
(cost − oracle's) / oracle's (``gap_cost_relative``, as the reproduction's oracle part), the
seasonal water, events, band-violation integral and yield, and :func:`oracle_gaps`; for the
forecast MPC also its decision time per day (median, max) and the days it searched.

Seasons: ``evaluation`` (:func:`~scmarl.evaluation.season.load_evaluation_weather`: Lethbridge
CDA 2022 where the weather data folder is found, else the generated stand-in) and
``generated-SEED`` (:class:`~scmarl.weather.generator.WeatherGenerator` seeds,
:data:`DEFAULT_GENERATED_SEEDS` by default). Held-out station seasons are never used. Results
go to ``--out`` (JSON) after each season; a season already in the file is skipped
(``--force`` recomputes it), so the parts can run separately::

    python benchmarks/forecast_mpc.py                      # all three seasons
    python benchmarks/forecast_mpc.py --season generated-11
    python benchmarks/forecast_mpc.py --n-days 20 --out /tmp/fmpc.json   # a quick look
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from datetime import date, datetime, timezone
from pathlib import Path

import torch

from scmarl.control.season_model import SeasonZoneModel
from scmarl.control.season_search import schedule_cost
from scmarl.evaluation.metrics import season_metrics
from scmarl.evaluation.oracle import evaluate_oracle, oracle_gaps, solve_oracle
from scmarl.evaluation.season import SeasonRunner, load_evaluation_weather
from scmarl.io import atomic_write_text, json_safe
from scmarl.schedulers.forecast_mpc import WARM_START_NAME, ForecastMPCScheduler
from scmarl.schedulers.rules import TriggeredScheduler
from scmarl.settings.control import DEFAULT_HORIZON
from scmarl.settings.forecast_mpc import ForecastMPCConfig
from scmarl.settings.season import DEFAULT_STATION, DEFAULT_YEAR, SeasonConfig
from scmarl.weather.generator import GENERATOR_SEASON_START, WeatherGenerator
from scmarl.weather.seasons import season_role
from scmarl.weather.series import GENERATED_STATION, WeatherSeries

#: Seeds of the generated seasons (any seeds; these two give one dry and one wetter season).
DEFAULT_GENERATED_SEEDS = (11, 23)
#: Noise seeds per season (model, sensor, weather-observation and forecast noise).
DEFAULT_NOISE_SEEDS = (0,)
#: Where the results go.
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "forecast_mpc.json"
#: The name of the evaluation season in the results.
EVALUATION = "evaluation"
#: Prefix of a generated season's name.
GENERATED_PREFIX = "generated-"
#: Metrics of the table (label, :func:`season_metrics` key).
METRICS = (
    ("water [mm]", "irrigation_mean_depth_mm"),
    ("events", "irrigation_events"),
    ("band viol.", "band_violation_integral_total"),
    ("yield [kg/m2]", "yield_field_kg_m2"),
)


def season_weather(name: str) -> WeatherSeries:
    """The weather of a season name (``evaluation`` or ``generated-SEED``).

    Raises:
        ValueError: another name, or an evaluation season that is a held-out one.
    """
    if name == EVALUATION:
        w = load_evaluation_weather()
        if not w.generated and season_role(DEFAULT_STATION, DEFAULT_YEAR) == "held_out":
            raise ValueError("the evaluation season must not be a held-out season")
        return w
    if name.startswith(GENERATED_PREFIX):
        seed = int(name.removeprefix(GENERATED_PREFIX))
        g = WeatherGenerator().sample(1, torch.Generator().manual_seed(seed))
        return WeatherSeries.from_arrays(
            date(DEFAULT_YEAR, *GENERATOR_SEASON_START),
            g.tavg_c[0].numpy(),
            g.precip_mm[0].numpy(),
            g.et0_mm[0].numpy(),
            station=GENERATED_STATION,
            source=f"WeatherGenerator(seed={seed})",
        )
    raise ValueError(f"unknown season {name!r}: use {EVALUATION} or {GENERATED_PREFIX}SEED")


def _row(model: SeasonZoneModel, res, oracle_cost: float, oracle_metrics: dict) -> dict:
    m = season_metrics(res)
    cost = schedule_cost(model, res.decision, res.irrigation_mm)
    return {
        "cost": cost,
        "gap_cost": cost - oracle_cost,
        "gap_cost_relative": (cost - oracle_cost) / oracle_cost if oracle_cost > 0 else None,
        "metrics": {key: m[key] for _, key in METRICS},
        "gaps": oracle_gaps(oracle_metrics, m),
        "wall_s": res.wall_s,
    }


def run_season(name: str, seeds, n_days: int | None, config: ForecastMPCConfig) -> dict:
    """Oracle, triggered rule and forecast MPC on one season; one row per scheduler and seed."""
    weather = season_weather(name)
    cfg = SeasonConfig(forecast_horizon=DEFAULT_HORIZON, n_days=n_days, progress=False)
    runner = SeasonRunner(weather=weather, config=cfg)
    model = SeasonZoneModel.from_runner(runner)
    t0 = time.perf_counter()
    oracle = solve_oracle(weather=weather, config=cfg)
    oracle_s = time.perf_counter() - t0
    print(f"[{name}] oracle: cost {oracle.cost:.1f}, {oracle.n_events} events, {oracle_s:.0f} s")
    replay = evaluate_oracle(oracle, weather=weather, config=cfg, seeds=tuple(seeds))
    out: dict = {
        "weather": weather.label,
        "days": len(runner.dates),
        "oracle": {
            "cost": oracle.cost,
            "n_events": oracle.n_events,
            "optimality_gap": oracle.optimality_gap,
            "tracking_gap": oracle.tracking_gap,
            "solve_s": oracle_s,
        },
        "seeds": {},
    }
    for seed, o_res in zip(seeds, replay, strict=True):
        m_oracle = season_metrics(o_res)
        rows = {"oracle": _row(model, o_res, oracle.cost, m_oracle)}
        rows["triggered"] = _row(
            model, runner.run(TriggeredScheduler(), seed), oracle.cost, m_oracle
        )
        sched = ForecastMPCScheduler(config)
        res = runner.run(sched, seed)
        rows["forecast-mpc"] = _row(model, res, oracle.cost, m_oracle)
        times = sched.decision_times_s
        searched = [e for e in sched.log if not e["skipped"]]
        rows["forecast-mpc"]["decision_s"] = {
            "median": statistics.median(times),
            "max": max(times),
            "mean": statistics.fmean(times),
            "median_searched": statistics.median([e["wall_s"] for e in searched] or [0.0]),
            "days_searched": len(searched),
            "days": len(times),
            "warm_start_won": sum(e["start"] == WARM_START_NAME for e in searched),
            # days whose decision outlasted the local search's clock budget (the clock, not
            # the move count, may then have ended the search: such results depend on the load)
            "days_over_time_budget": sum(t > config.search.time_budget_s for t in times),
        }
        out["seeds"][str(seed)] = rows
        print(f"[{name}] seed {seed}: forecast-mpc {res.wall_s:.0f} s")
    return out


def format_table(results: dict) -> str:
    """One line per season, seed and scheduler."""
    head = f"{'season':<18} {'seed':>4} {'scheduler':<13} {'cost':>9} {'gap':>7}"
    head += "".join(f" {label:>13}" for label, _ in METRICS) + f" {'s/day med/max':>14}"
    lines = [head]
    for season, doc in results.get("seasons", {}).items():
        for seed, rows in doc["seeds"].items():
            for name, r in rows.items():
                gap = r["gap_cost_relative"]
                cells = f"{season:<18} {seed:>4} {name:<13} {r['cost']:>9.0f}"
                cells += f" {'' if gap is None else f'{100 * gap:+.1f}%':>7}"
                cells += "".join(f" {r['metrics'][k]:>13.3f}" for _, k in METRICS)
                d = r.get("decision_s")
                cells += f" {d['median']:>6.2f}/{d['max']:<7.2f}" if d else ""
                lines.append(cells)
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--season",
        nargs="+",
        default=None,
        help=f"seasons (default: {EVALUATION} and "
        + " ".join(f"{GENERATED_PREFIX}{s}" for s in DEFAULT_GENERATED_SEEDS)
        + ")",
    )
    p.add_argument("--seeds", type=int, nargs="+", default=list(DEFAULT_NOISE_SEEDS))
    p.add_argument("--n-days", type=int, default=None, help="shorter seasons (a quick look)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 on a shared CPU)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="results JSON")
    p.add_argument("--force", action="store_true", help="recompute seasons already in --out")
    p.add_argument(
        "--no-warm-start",
        action="store_true",
        help="an ablation: no start from yesterday's plan (the season's name gets [cold])",
    )
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    seasons = args.season or [EVALUATION] + [
        f"{GENERATED_PREFIX}{s}" for s in DEFAULT_GENERATED_SEEDS
    ]
    results = json.loads(args.out.read_text()) if args.out.exists() else {}
    results.setdefault("seasons", {})
    config = ForecastMPCConfig(warm_start=not args.no_warm_start)
    for name in seasons:
        key = name if args.n_days is None else f"{name}[{args.n_days}d]"
        key += "[cold]" if args.no_warm_start else ""
        if key in results["seasons"] and not args.force:
            print(f"[{key}] already in {args.out}: skipped (--force recomputes)")
            continue
        t0, load0 = time.perf_counter(), os.getloadavg()
        results["seasons"][key] = run_season(name, args.seeds, args.n_days, config)
        results["seasons"][key]["wall_s"] = time.perf_counter() - t0
        results["seasons"][key]["load_average"] = {"start": load0, "end": os.getloadavg()}
        results["seasons"][key]["finished"] = datetime.now(timezone.utc).isoformat(
            timespec="seconds"
        )
        results["machine"] = {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "torch": torch.__version__,
            "threads": args.threads,
        }
        results["forecast_mpc_config"] = repr(config)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, json.dumps(json_safe(results, str), indent=1))
        print(f"[{key}] written to {args.out} ({results['seasons'][key]['wall_s']:.0f} s)")
    print(format_table(results))
    print(json.dumps(json_safe(results, str)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
