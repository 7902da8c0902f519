"""Times of ``scmarl advise``: one call, and a season of daily calls against the evaluation.

Advises every day of the evaluation season (15 May – 4 Sep, 113 days) of the built-in weather
with the MAD rule, one call per morning with the store, the readings of an evaluation of the
same season dated the next morning, and checks each day's advice against the evaluation's
schedule (it must be the same bit for bit). Prints the evaluation's time, the season of calls'
time, per-call statistics and the number of days that differ.

Usage: ``python benchmarks/advise_season.py [--days N] [--dir DIR] [--json]`` (the store goes
into a new folder under ``--dir``, default the current directory, removed at the end).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from datetime import timedelta
from pathlib import Path

import numpy as np

from scmarl.advice.advisor import Advisor
from scmarl.advice.store import AdviceStore
from scmarl.estimation.sensor_log import SensorLog
from scmarl.evaluation.season import SeasonRunner, load_evaluation_weather
from scmarl.schedulers import TriggeredScheduler
from scmarl.settings.advice import AdviceConfig
from scmarl.settings.season import SeasonConfig
from scmarl.settings.weather import ObservationNoise


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--days", type=int, default=None, help="season length (default: 15 May-4 Sep)")
    p.add_argument("--dir", default=".", help="where the temporary store folder goes")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    cfg = SeasonConfig(n_days=args.days, weather_noise=ObservationNoise.off(), progress=False)
    weather = load_evaluation_weather()
    runner = SeasonRunner(weather=weather, config=cfg)
    t0 = time.perf_counter()
    res = runner.run(TriggeredScheduler(), seed=args.seed)
    t_eval = time.perf_counter() - t0
    log = SensorLog.from_array(
        [d + timedelta(days=1) for d in res.dates], runner.field.zone_names, res.sensor
    )
    advisor = Advisor(runner.field, TriggeredScheduler(), AdviceConfig(season=cfg))
    folder = Path(tempfile.mkdtemp(prefix="advise-bench-", dir=args.dir))
    calls, differ = [], 0
    try:
        with AdviceStore(folder / "advice.sqlite") as store:
            store.register_field(
                advisor.field_id, "bench", runner.field.to_csv_text(), runner.field.zone_names
            )
            t0 = time.perf_counter()
            for t, day in enumerate(res.dates):
                c0 = time.perf_counter()
                a = advisor.advise(day, weather, log.until(day), store=store)
                calls.append(time.perf_counter() - c0)
                same = (
                    a.irrigate == bool(res.decision[t])
                    and np.array_equal(a.amounts_mm, res.irrigation_mm[t])
                    and np.array_equal(a.theta_rz, res.theta_rz_seen[t])
                )
                differ += not same
            t_season = time.perf_counter() - t0
            c0 = time.perf_counter()
            again = advisor.advise(res.dates[-1], weather, log.until(res.dates[-1]), store=store)
            t_again = time.perf_counter() - c0
            assert again.stored_new is False
            c0 = time.perf_counter()
            fresh = Advisor(runner.field, TriggeredScheduler(), AdviceConfig(season=cfg))
            fresh.advise(
                res.dates[-1],
                weather,
                log.until(res.dates[-1]),
                applied=dict(zip(res.dates, res.irrigation_mm, strict=True)),
            )
            t_replay = time.perf_counter() - c0
    finally:
        shutil.rmtree(folder)
    out = {
        "days": res.n_days,
        "irrigation_days": int(res.decision.sum()),
        "evaluation_s": round(t_eval, 3),
        "season_of_daily_calls_s": round(t_season, 3),
        "call_median_s": round(statistics.median(calls), 4),
        "call_max_s": round(max(calls), 4),
        "asked_again_s": round(t_again, 4),
        "whole_season_replay_without_store_s": round(t_replay, 3),
        "days_differing_from_evaluation": differ,
    }
    if args.json:
        print(json.dumps(out))
        return
    for k, v in out.items():
        print(f"{k:40s} {v}")


if __name__ == "__main__":
    main()
