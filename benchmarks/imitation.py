"""Oracle-guided SCMARL (issue 25, item 5) against paper SCMARL on generated seasons.

1. **BC run** (:func:`scmarl.training.imitation.imitate`): the paper profile's SCMARL agents
   (seed 0) cloned from the teacher (the oracle's problem on ``--windows`` generated 30-day
   training windows + 14 tail days, the forecast MPC's small budget), optionally with DAgger
   rounds (``--dagger-rounds``); the teacher's solves are cached in ``--runs``.
2. **Short PPO** (``--ppo-episodes``, 0: none): the paper profile from the BC weights
   (``TrainConfig.init_from``). The paper's budget (9,800 episodes, about an hour of this
   machine) is out of reach of a ten-minute measurement.
3. **Seasons**: ``--seasons`` seasons of the weather generator drawn with :data:`SEASONS_SEED`
   (not the reproduction's 200 generated seasons, no station season, nothing held out), each
   run in the closed loop (EKF, the season's 14-day forecast, noise seed 0) for the BC agents,
   the PPO agents, paper SCMARL seed 0 (``benchmarks/reproduction/agents/scmarl/seed_0``) and
   the triggered rule, and scored as ``benchmarks/forecast_ablation.py`` scores them: the
   schedule's cost on the oracle's objective and noise-free model, relative to the oracle's
   cost of that season. The oracle is solved here with :data:`ORACLE_BUDGET` (a cut budget: a
   full one takes 15–140 s per season on this machine), so its cost is an upper bound of the
   optimum and every relative extra cost is an *under*-estimate; the costs are also compared
   directly, BC against paper SCMARL, season by season.

Nothing is chosen on these seasons: every setting is the documented default of
:class:`~scmarl.settings.imitation.ImitationConfig` and the paper profile.

    python benchmarks/imitation.py --windows 16 --seasons 3 --out benchmarks/results
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from scmarl.io import atomic_write_text, json_safe

HERE = Path(__file__).parent
PAPER_SCMARL = HERE / "reproduction" / "agents" / "scmarl" / "seed_0"
#: Seed of the benchmark's generated seasons (not the reproduction's GENERATED_SEASONS_SEED).
SEASONS_SEED = 20_260_525
#: The oracle's budget here: the full search with its local search cut to 40 moves / 45 s.
ORACLE_MOVES, ORACLE_TIME_S = 40, 45.0


def generated_seasons(n: int) -> dict:
    """``n`` generated seasons (seed :data:`SEASONS_SEED`) dated in the paper's year."""
    from scmarl.reproduction.pipeline import generated_weathers

    return generated_weathers(n, seed=SEASONS_SEED, name="bench_generated_{k:02d}")


def season_oracle(name: str, weather, folder: Path) -> dict:
    """The oracle of one season (cached as JSON in ``folder``)."""
    from scmarl.evaluation.oracle import solve_oracle
    from scmarl.settings.oracle import OracleConfig
    from scmarl.settings.season import SeasonConfig

    path = folder / f"oracle_{name}.json"
    if path.exists():
        return json.loads(path.read_text())
    ocfg = OracleConfig(max_moves=ORACLE_MOVES, time_budget_s=ORACLE_TIME_S)
    res = solve_oracle(weather=weather, config=SeasonConfig(progress=False), oracle_config=ocfg)
    out = {
        "cost": res.cost,
        "n_events": res.n_events,
        "water_mm": res.irrigation_mean_depth_mm,
        "relaxed_cost": res.relaxed_cost,
        "moves_tried": res.moves_tried,
        "solve_s": res.timings_s["total"],
        "budget": {"max_moves": ORACLE_MOVES, "time_budget_s": ORACLE_TIME_S},
    }
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(out))
    return out


def season_result(scheduler, weather, oracle: dict) -> dict:
    """One closed-loop season of ``scheduler``: cost against the oracle, events, yield."""
    from scmarl.control.season_model import SeasonZoneModel
    from scmarl.control.season_search import schedule_cost
    from scmarl.evaluation.metrics import season_metrics
    from scmarl.evaluation.season import SeasonRunner
    from scmarl.settings.season import SeasonConfig

    runner = SeasonRunner(weather=weather, config=SeasonConfig(forecast_horizon=14, progress=False))
    t0 = time.perf_counter()
    res = runner.run(scheduler, seed=0)
    wall = time.perf_counter() - t0
    model = SeasonZoneModel.from_runner(runner)
    cost = float(schedule_cost(model, res.decision, res.irrigation_mm))
    m = season_metrics(res)
    return {
        "cost": cost,
        "oracle_cost": oracle["cost"],
        "relative_extra_cost": (cost - oracle["cost"]) / oracle["cost"],
        "events": m["irrigation_events"],
        "oracle_events": oracle["n_events"],
        "water_mm": m["irrigation_mean_depth_mm"],
        "yield_kg_m2": m["yield_field_kg_m2"],
        "band_violation": m["band_violation_integral_total"],
        "decision_s_per_day": wall / len(res.dates),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--windows", type=int, default=16)
    p.add_argument("--dagger-rounds", type=int, nargs="+", default=[0], help="one BC run each")
    p.add_argument("--dagger-states", type=int, default=2)
    p.add_argument("--ppo-episodes", type=int, default=0)
    p.add_argument("--seasons", type=int, default=3)
    p.add_argument("--runs", type=Path, default=Path("runs/imitation"))
    p.add_argument("--out", type=Path, default=HERE / "results")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    from scmarl.schedulers.rl import RLScheduler
    from scmarl.schedulers.rules import TriggeredScheduler
    from scmarl.settings.imitation import ImitationConfig
    from scmarl.training import TrainConfig, train
    from scmarl.training.imitation import imitate

    path = args.out / "imitation.json"
    doc: dict = {
        "machine": {"cpus": os.cpu_count(), "torch_threads": 1, "load_avg_start": os.getloadavg()},
        "settings": vars(args) | {"seasons_seed": SEASONS_SEED},
        "seasons": {},
    }
    t_all = time.perf_counter()
    schedulers, doc["bc"] = {}, {}
    for rounds in args.dagger_rounds:
        label = f"bc_dagger{rounds}" if rounds else "bc"
        config = TrainConfig.from_profile(
            "paper",
            seed=0,
            out_dir=str(args.runs),
            run_name=f"bc_scmarl_w{args.windows}_d{rounds}x{args.dagger_states}",
            progress=False,
            logger="none",
        )
        icfg = ImitationConfig(
            windows=args.windows, dagger_rounds=rounds, dagger_states=args.dagger_states
        )
        bc = imitate(config, icfg, progress=True)
        rec = bc.record
        doc["bc"][label] = {
            "run": str(bc.run_dir),
            "cost": rec["cost"],
            "teacher": {k: v for k, v in rec["teacher"].items() if k != "search"},
            "dagger": rec["dagger"],
            "metrics": rec["metrics"],
        }
        schedulers[label] = RLScheduler.from_run(bc.run_dir, name=label)
        if args.ppo_episodes > 0 and rounds == args.dagger_rounds[0]:
            ppo_cfg = dataclasses.replace(
                config,
                run_name=f"{config.run_name}_ppo{args.ppo_episodes}",
                episodes=args.ppo_episodes,
                init_from=str(bc.run_dir),
            )
            t0 = time.perf_counter()
            ppo = train(ppo_cfg)
            doc["ppo"] = {
                "run": str(ppo.run_dir),
                "episodes": args.ppo_episodes,
                "wall_s": time.perf_counter() - t0,
            }
            schedulers[f"{label}_ppo"] = RLScheduler.from_run(ppo.run_dir, name=f"{label}_ppo")
    schedulers["scmarl_paper"] = RLScheduler.from_run(PAPER_SCMARL, name="scmarl_paper")
    schedulers["triggered"] = TriggeredScheduler()
    for sname, weather in generated_seasons(args.seasons).items():
        oracle = season_oracle(sname, weather, args.runs / "oracle")
        row = {"oracle": oracle}
        for label, sched in schedulers.items():
            row[label] = season_result(sched, weather, oracle)
            print(
                f"{sname} {label}: cost {row[label]['cost']:.0f} (oracle {oracle['cost']:.0f}, "
                f"{row[label]['relative_extra_cost']:+.2f}), events {row[label]['events']}",
                flush=True,
            )
        doc["seasons"][sname] = row
        doc["wall_s"] = time.perf_counter() - t_all
        atomic_write_text(path, json.dumps(json_safe(doc, default=str), indent=1))
    summary = {}
    names = list(doc["seasons"])
    for label in schedulers:
        rel = np.array([doc["seasons"][s][label]["relative_extra_cost"] for s in names])
        summary[label] = {
            "relative_extra_cost_mean": float(rel.mean()),
            "relative_extra_cost": rel.tolist(),
            "events_mean": float(np.mean([doc["seasons"][s][label]["events"] for s in names])),
            "water_mean_mm": float(np.mean([doc["seasons"][s][label]["water_mm"] for s in names])),
            "yield_mean_kg_m2": float(
                np.mean([doc["seasons"][s][label]["yield_kg_m2"] for s in names])
            ),
        }
    ratios = {
        label: [
            doc["seasons"][s][label]["cost"] / doc["seasons"][s]["scmarl_paper"]["cost"]
            for s in names
        ]
        for label in schedulers
        if label.startswith("bc")
    }
    summary["cost_over_scmarl_paper"] = ratios
    summary["oracle_water_mean_mm"] = float(
        np.mean([doc["seasons"][s]["oracle"]["water_mm"] for s in names])
    )
    summary["oracle_events_mean"] = float(
        np.mean([doc["seasons"][s]["oracle"]["n_events"] for s in names])
    )
    doc["summary"] = summary
    doc["machine"]["load_avg_end"] = os.getloadavg()
    doc["wall_s"] = time.perf_counter() - t_all
    atomic_write_text(path, json.dumps(json_safe(doc, default=str), indent=1))
    for label in schedulers:
        s = summary[label]
        print(
            f"{label}: oracle gap {s['relative_extra_cost_mean']:+.3f}, events "
            f"{s['events_mean']:.1f} (oracle {summary['oracle_events_mean']:.1f}), yield "
            f"{s['yield_mean_kg_m2']:.4f}"
        )
    for label, ratio in ratios.items():
        print(f"{label} / paper SCMARL cost per season: {[round(r, 3) for r in ratio]}")
    print(f"written to {path} ({doc['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
