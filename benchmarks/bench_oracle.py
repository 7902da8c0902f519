"""Time the perfect-information oracle (docs/oracle.md) on generated seasons of the
reproduction (``generated_{k:03d}``, the weather generator: no data files), with the
reproduction's season settings and the default oracle settings.

Prints one line per season (or one JSON object): the solve's wall time, its stages, its cost
and its events. Two solves of the same season by two versions of the code give the same cost
when the change is a pure speed-up (benchmarks/README.md, "The oracle").

Usage::

    python benchmarks/bench_oracle.py --seasons 20 [21 ...] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from scmarl.evaluation.oracle import solve_oracle
from scmarl.reproduction.pipeline import generated_weathers
from scmarl.settings.control import DEFAULT_HORIZON
from scmarl.settings.season import SeasonConfig


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seasons", type=int, nargs="+", default=[20], help="generated season k")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    weathers = list(generated_weathers(max(args.seasons) + 1).items())
    config = SeasonConfig(forecast_horizon=DEFAULT_HORIZON, progress=False)
    out = []
    for k in args.seasons:
        key, weather = weathers[k]
        t0 = time.perf_counter()
        res = solve_oracle(weather=weather, config=config)
        row = {
            "season": key,
            "wall_s": round(time.perf_counter() - t0, 2),
            "stages_s": {s: round(v, 2) for s, v in res.timings_s.items()},
            "cost": res.cost,
            "n_events": res.n_events,
            "moves_tried": res.moves_tried,
        }
        out.append(row)
        if not args.json:
            print(
                f"{key}: {row['wall_s']} s, cost {row['cost']:.4f}, {row['n_events']} events, "
                f"{row['moves_tried']} moves"
            )
    if args.json:
        print(json.dumps({"torch_threads": 1, "seasons": out}, indent=2))


if __name__ == "__main__":
    main()
