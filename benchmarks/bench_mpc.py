"""Wall time of ONE per-zone MPC day (paper Appendix A) on the surrogate and the physics model.

Usage: ``python benchmarks/bench_mpc.py [--surrogate PATH] [--steps-per-day 6 12]
[--method scp|lbfgsb|both] [--json OUT]``.

Setting: the Lethbridge field (3 zones) from its initial heads, a 14-day forecast window of the
2022 evaluation season (``load_evaluation_weather`` + ``forecast_weather``, seeded), Kc from the
season's temperatures, rooting depth and canopy from the default crop schedule, and a field-wide
decision sequence with 5 irrigation days (``--decisions``). All zones are solved together, by
each ``--method`` (``scp``: sequential convex programming on batched finite-difference Jacobians;
``lbfgsb``: L-BFGS-B on autograd gradients; ``both``, the default: one row per method). "evals"
are model calls: forward+backward passes for L-BFGS-B, batched forward passes on 1 + n_free
candidates per zone for SCP. Models:

* ``surrogate``: a trained ``FieldSurrogate`` from ``--surrogate PATH`` (``model.pt``), else a
  randomly initialised default-size one (2 × 400 LSTM, same cost per evaluation; its optimum means
  nothing). Its look-back days are the 4 days before the window with θ_RZ of the initial heads.
* ``physics``: the differentiable Richards solver at each ``--steps-per-day``.

"cost" is J on the model that was optimised; "ref cost" re-scores the same amounts on the
physics model at 48 steps/day (the solver's default), so the models' solutions compare.

Torch runs single-threaded unless ``--threads`` says otherwise (the solver's many small
operations slow down by an order of magnitude with 2 threads on a 2-core machine).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from datetime import date
from pathlib import Path

import torch

from scmarl.control import MPCConfig, PhysicsZoneModel, SurrogateZoneModel, ZoneMPC
from scmarl.control.models import DEFAULT_MPC_STEPS_PER_DAY
from scmarl.control.mpc import METHODS
from scmarl.crop.kc import series_kc
from scmarl.evaluation.season import load_evaluation_weather
from scmarl.field import Field
from scmarl.physics.grid import Grid
from scmarl.settings.control import DEFAULT_HORIZON
from scmarl.settings.crop import DEFAULT_CROP_SCHEDULE
from scmarl.weather.forecast import forecast_weather

#: First day of the benchmark's forecast window (mid-season: 14 dry, hot days).
DEFAULT_START = "2022-07-20"
#: Field-wide decision sequence over the 14-day horizon (5 irrigation days).
DEFAULT_DECISIONS = "10010010010010"
#: Solver steps per day of the physics runs.
DEFAULT_STEPS = (6, DEFAULT_MPC_STEPS_PER_DAY)
#: Timed repetitions of the surrogate MPC (the median is reported; one warm-up run before).
DEFAULT_REPEATS = 3
#: Solver steps per day of the reference model that re-scores every solution ("ref cost").
REFERENCE_STEPS_PER_DAY = 48
#: Seed of the forecast noise.
DEFAULT_SEED = 0


def setup(start: str, horizon: int, seed: int) -> dict:
    """The field, the initial heads and the forecast window."""
    f = Field.lethbridge()
    w = load_evaluation_weather()
    i = w.index_of(date.fromisoformat(start))
    if i < 4:
        raise ValueError("the window must start at least 4 days into the weather series")
    rain = torch.tensor(w.precip_mm, dtype=torch.float64)
    et0 = torch.tensor(w.et0_mm, dtype=torch.float64)
    kc = series_kc(w)
    fc = forecast_weather(
        rain, et0, i, horizon, kc=kc, generator=torch.Generator().manual_seed(seed)
    )
    doy = torch.as_tensor(w.day_of_year[i - 4 : i + horizon])
    zr = DEFAULT_CROP_SCHEDULE.rooting_depth(doy)
    canopy = DEFAULT_CROP_SCHEDULE.canopy(doy)
    heads = f.initial_heads()
    soil = f.soil_parameters().nodal()
    from scmarl.physics.hydraulics import water_content

    theta = water_content(heads, soil.theta_r, soil.theta_s, soil.alpha, soil.n)
    w_rz = f.grid.root_zone_weights(zr[4:5].expand(f.n_zones))
    theta0 = (w_rz * theta).sum(-1)
    past_days = torch.stack(
        [
            theta0[:, None].expand(-1, 4),
            rain[i - 4 : i].expand(f.n_zones, -1),
            kc[i - 4 : i].expand(f.n_zones, -1),
            et0[i - 4 : i].expand(f.n_zones, -1),
            zr[:4].expand(f.n_zones, -1),
        ],
        -1,
    )  # [M, 4, 5]
    return {
        "field": f,
        "heads": heads,
        "theta0": theta0,
        "past_days": past_days,
        "rain": fc.rain_mm,
        "et0": fc.et0_mm,
        "kc": fc.kc,
        "zr": zr[4:],
        "canopy": canopy[4:],
        "source": str(w.station or w.source),
    }


def surrogate_model(s: dict, path: str | None):
    from scmarl.surrogate.model import FieldSurrogate, pad_past

    if path:
        net = FieldSurrogate.load(path)
        kind = f"trained ({Path(path).name})"
    else:
        net = FieldSurrogate(s["field"].zone_names, generator=torch.Generator().manual_seed(0))
        kind = "random init"
    net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    past = pad_past(s["past_days"], net.lookback)
    model = SurrogateZoneModel(net, past, s["theta0"], s["rain"], s["kc"], s["et0"], s["zr"])
    return model, kind, f"{net.config.layers}x{net.config.hidden}"


def run_one(mpc: ZoneMPC, model, c) -> dict:
    sol = mpc.solve(model, c)
    return {
        "u_mm": sol.u_mm.tolist(),
        "wall_s": sol.wall_s,
        "evaluations": sol.n_evaluations,
        "iterations": sol.n_iterations,
        "cost": float(sol.cost.sum()),
        "success": sol.success,
        "message": sol.message,
        "u_day0_mm": [round(v, 3) for v in sol.u_mm[:, 0].tolist()],
        "irrigation_mm": round(float(sol.u_mm.sum()), 3),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--surrogate", default=None, help="trained FieldSurrogate model.pt")
    p.add_argument("--steps-per-day", type=int, nargs="*", default=list(DEFAULT_STEPS))
    p.add_argument("--start", default=DEFAULT_START, help="first forecast day (ISO date)")
    p.add_argument("--decisions", default=DEFAULT_DECISIONS, help="0/1 string, one per day")
    p.add_argument("--maxiter", type=int, default=MPCConfig().maxiter, help="L-BFGS-B maxiter")
    p.add_argument("--method", choices=(*METHODS, "both"), default="both")
    p.add_argument("--repeats", type=int, default=DEFAULT_REPEATS)
    p.add_argument("--seed", type=int, default=DEFAULT_SEED)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--no-surrogate", action="store_true", help="skip the surrogate run")
    p.add_argument(
        "--no-check", action="store_true", help="skip the reference-physics cost of each solution"
    )
    p.add_argument("--json", default=None, help="write the rows to this JSON file")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    c = [int(ch) for ch in a.decisions]
    if set(c) - {0, 1}:
        p.error("--decisions must be a 0/1 string")
    horizon = len(c) or DEFAULT_HORIZON
    s = setup(a.start, horizon, a.seed)
    methods = METHODS if a.method == "both" else (a.method,)
    mpcs = {m: ZoneMPC(s["field"], MPCConfig(maxiter=a.maxiter, method=m)) for m in methods}
    mpc = mpcs[methods[0]]
    rows = []
    if not a.no_surrogate:
        model, kind, size = surrogate_model(s, a.surrogate)
        for meth, mp in mpcs.items():
            run_one(mp, model, c)  # warm-up
            runs = [run_one(mp, model, c) for _ in range(max(1, a.repeats))]
            r = dict(runs[len(runs) // 2])
            r["wall_s"] = statistics.median(x["wall_s"] for x in runs)
            rows.append(
                {"model": f"surrogate {size} {kind}", "method": meth, "steps_per_day": "-", **r}
            )
    for spd in a.steps_per_day:
        model = PhysicsZoneModel(
            s["field"], s["heads"], s["rain"], s["et0"], s["kc"], s["zr"], s["canopy"],
            steps_per_day=spd,
        )  # fmt: skip
        for meth, mp in mpcs.items():
            rows.append(
                {"model": "physics", "method": meth, "steps_per_day": spd, **run_one(mp, model, c)}
            )
    if not a.no_check:  # every solution's cost on the reference physics (48 steps/day)
        ref = PhysicsZoneModel(
            s["field"], s["heads"], s["rain"], s["et0"], s["kc"], s["zr"], s["canopy"],
            steps_per_day=REFERENCE_STEPS_PER_DAY,
        )  # fmt: skip
        with torch.no_grad():
            for r in rows:
                u = torch.tensor(r["u_mm"], dtype=torch.float64)
                r["cost_reference"] = float(mpc.cost(ref.predict(u), u).sum())
    n_free = sum(c) * s["field"].n_zones
    print(
        f"MPC day: Lethbridge 3 zones, H = {horizon}, {sum(c)} irrigation days ({n_free} free "
        f"variables), window from {a.start} ({s['source']}), torch threads = {a.threads}"
    )
    head = f"{'model':34} {'method':>6} {'spd':>4} {'wall [s]':>9} {'evals':>6} {'iters':>6}"
    head += f" {'s/eval':>7}"
    head += f" {'cost':>10} {'ref cost':>10} {'u [mm]':>8}  message"
    print(head)
    print("-" * len(head))
    for r in rows:
        per = r["wall_s"] / max(1, r["evaluations"])
        print(
            f"{r['model']:34} {r['method']:>6} {r['steps_per_day']!s:>4} {r['wall_s']:9.2f} "
            f"{r['evaluations']:6d} "
            f"{r['iterations']:6d} {per:7.3f} {r['cost']:10.2f} "
            f"{r.get('cost_reference', float('nan')):10.2f} {r['irrigation_mm']:8.1f}  "
            f"{r['message'][:48]}"
        )
    if a.json:
        out = {
            "setting": {
                "start": a.start,
                "decisions": a.decisions,
                "horizon": horizon,
                "threads": a.threads,
                "weather": s["source"],
                "grid_nodes": Grid().n_nodes,
            },
            "rows": rows,
        }
        Path(a.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
