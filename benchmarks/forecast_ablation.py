"""Forecast-aware SCMARL against paper SCMARL on the held-out seasons: the K ablation.

Trains SCMARL at the paper profile with ``forecast_days = K`` (the env option of issue 25
item 1; the training forecast is noisy with the evaluation's ``ForecastNoise``), one training
seed per K, and runs each on the held-out station seasons of the reproduction in the closed
loop (EKF, the season's own 14-day forecast, noise seed 0). K = 0 is the reproduction's own
paper-SCMARL agent of the same seed (``benchmarks/reproduction/agents/scmarl/seed_S``), so the
comparison is paired season by season. Each schedule is scored on the oracle's objective and
noise-free model and compared with the oracle's stored cost
(``benchmarks/reproduction/oracle/*.json``): the relative extra cost ``(cost − oracle) /
oracle`` that the reproduction reports.

Resumable: runs train into ``--runs`` and resume; every (K, season) result is kept in the JSON
as it finishes. The held-out seasons only report: nothing here is chosen on them.

    python benchmarks/forecast_ablation.py --k 0 3 7 14 --seed 0 --out benchmarks/results
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from scmarl.io import atomic_write_text, json_safe
from scmarl.reproduction.protocol import HELDOUT_SEASONS

HERE = Path(__file__).parent
REPRODUCTION = HERE / "reproduction"


def train_run(k: int, seed: int, runs: Path) -> Path:
    """The paper-profile SCMARL run with ``forecast_days=k`` (trained or resumed here)."""
    if k == 0:
        return REPRODUCTION / "agents" / "scmarl" / f"seed_{seed}"
    from scmarl.training import TrainConfig, train

    cfg = TrainConfig.from_profile(
        "paper",
        seed=seed,
        out_dir=str(runs),
        run_name=f"scmarl_forecast{k}_seed{seed}",
        env_kwargs={"forecast_days": k},
        progress=False,
    )
    return train(cfg).run_dir


def season_result(run: Path, season: tuple[str, int]) -> dict:
    """One held-out season of the run's agents: cost against the oracle, events, yield."""
    from scmarl.control.season_model import SeasonZoneModel
    from scmarl.control.season_search import schedule_cost
    from scmarl.evaluation.metrics import season_metrics
    from scmarl.evaluation.season import SeasonRunner, load_evaluation_weather
    from scmarl.schedulers.rl import RLScheduler
    from scmarl.settings.season import SeasonConfig

    key = f"{season[0]}_{season[1]}"
    oracle = json.loads((REPRODUCTION / "oracle" / f"{key}.json").read_text())
    runner = SeasonRunner(
        weather=load_evaluation_weather(*season), config=SeasonConfig(forecast_horizon=14)
    )
    sched = RLScheduler.from_run(run)
    t0 = time.perf_counter()
    res = runner.run(sched, seed=0)
    wall = time.perf_counter() - t0
    cost = float(
        schedule_cost(SeasonZoneModel.from_runner(runner), res.decision, res.irrigation_mm)
    )
    ref = float(oracle["summary"]["cost"])
    m = season_metrics(res)
    return {
        "cost": cost,
        "oracle_cost": ref,
        "relative_extra_cost": (cost - ref) / ref,
        "events": m["irrigation_events"],
        "oracle_events": oracle["summary"]["n_events"],
        "yield_kg_m2": m["yield_field_kg_m2"],
        "oracle_yield_kg_m2": oracle["metrics"]["yield_field_kg_m2"],
        "water_mm": m["irrigation_mean_depth_mm"],
        "decision_s_per_day": wall / len(res.dates),
    }


def bootstrap_mean(x: np.ndarray, n: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of the mean (seasons resampled)."""
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (n, len(x)))].mean(1)
    return float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


def summarise(results: dict) -> dict:
    """Per K: mean relative extra cost with interval, events, yield; paired difference to K=0."""
    out = {}
    base = results.get("0", {})
    for k, per in results.items():
        keys = sorted(per)
        rel = np.array([per[s]["relative_extra_cost"] for s in keys])
        row = {
            "seasons": len(keys),
            "relative_extra_cost": float(rel.mean()),
            "relative_extra_cost_ci95": bootstrap_mean(rel),
            "events_mean": float(np.mean([per[s]["events"] for s in keys])),
            "oracle_events_mean": float(np.mean([per[s]["oracle_events"] for s in keys])),
            "yield_mean_kg_m2": float(np.mean([per[s]["yield_kg_m2"] for s in keys])),
            "decision_s_per_day": float(np.median([per[s]["decision_s_per_day"] for s in keys])),
        }
        both = [s for s in keys if s in base]
        if k != "0" and both:
            d = np.array(
                [per[s]["relative_extra_cost"] - base[s]["relative_extra_cost"] for s in both]
            )
            row["paired_difference_to_k0"] = float(d.mean())
            row["paired_difference_to_k0_ci95"] = bootstrap_mean(d)
            row["paired_seasons"] = len(both)
        out[k] = row
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--k", type=int, nargs="+", default=[0, 3, 7, 14])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--runs", type=Path, default=HERE / "results" / "forecast_ablation_agents")
    p.add_argument("--out", type=Path, default=HERE / "results")
    p.add_argument("--seasons", type=int, default=len(HELDOUT_SEASONS))
    args = p.parse_args(argv)
    path = args.out / f"forecast_ablation_seed{args.seed}.json"
    doc = json.loads(path.read_text()) if path.exists() else {"results": {}, "training_s": {}}
    seasons = HELDOUT_SEASONS[: args.seasons]
    for k in args.k:
        t0 = time.perf_counter()
        run = train_run(k, args.seed, args.runs)
        if k != 0 and str(k) not in doc["training_s"]:
            timing = run / "timing.jsonl"
            doc["training_s"][str(k)] = sum(
                json.loads(line).get("time/iteration_s", 0.0)
                for line in timing.read_text().splitlines()
            ) or (time.perf_counter() - t0)
        per = doc["results"].setdefault(str(k), {})
        for season in tqdm(seasons, desc=f"K={k}"):
            key = f"{season[0]}_{season[1]}"
            if key in per:
                continue
            per[key] = season_result(run, season)
            doc["summary"] = summarise(doc["results"])
            atomic_write_text(path, json.dumps(json_safe(doc), indent=1))
    doc["summary"] = summarise(doc["results"])
    atomic_write_text(path, json.dumps(json_safe(doc), indent=1))
    for k, row in doc["summary"].items():
        lo, hi = row["relative_extra_cost_ci95"]
        line = f"K={k}: oracle gap {row['relative_extra_cost']:+.3f} [{lo:+.3f}, {hi:+.3f}]"
        line += f", events {row['events_mean']:.1f} (oracle {row['oracle_events_mean']:.1f})"
        if "paired_difference_to_k0" in row:
            dlo, dhi = row["paired_difference_to_k0_ci95"]
            line += f", vs K=0 {row['paired_difference_to_k0']:+.3f} [{dlo:+.3f}, {dhi:+.3f}]"
        print(line)
    print(f"written to {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
