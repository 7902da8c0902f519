"""The coordinator's decision against the soil's wetness: P(c = 1) of trained runs on a field
whose every zone and node holds the same θ, at fixed weather.

A well-trained coordinator switches from "irrigate" to "wait" over a narrow range of θ near the
band's lower edge (ν_lo = 0.20 on the paper's field); a coordinator that learned little keeps
P(c = 1) near 0.5 and its deterministic policy (c = 1 where P > 0.5) irrigates too late or too
early. This prints, per run, the θ where P crosses 0.5, the width of the switch (θ at P = 0.1
minus θ at P = 0.9) and the curve, and writes them as JSON (docs/training.md, "The
coordinator's learning rate").

The agents see a persistence forecast of the same weather when they were trained with one, and
a root-zone coordinator the θ_RZ of the uniform profile (θ itself).

Usage::

    python benchmarks/coordinator_response.py RUN [RUN ...] [--kc 1.0] [--et0 5.0] \\
        [--json benchmarks/results/coordinator_response.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from scmarl.envs.observations import WEATHER_FEATURES
from scmarl.schedulers.rl import RLScheduler

#: Uniform θ values of the curve [m³/m³] (the paper's soils: θr 0.065–0.10, θs 0.39–0.43).
THETA_GRID = tuple(np.round(np.arange(0.10, 0.385, 0.01), 3))


def crossing(theta: np.ndarray, p: np.ndarray, level: float) -> float | None:
    """The θ where ``p`` (falling or rising with θ) first crosses ``level``, by linear
    interpolation (``None``: it never does on the grid).

    Examples:
        >>> crossing(np.array([0.1, 0.2, 0.3]), np.array([0.9, 0.6, 0.2]), 0.5)
        0.225
    """
    s = p - level
    for i in range(len(s) - 1):
        if s[i] == 0:
            return float(theta[i])
        if s[i] * s[i + 1] < 0:
            return round(float(theta[i] + (theta[i + 1] - theta[i]) * s[i] / (s[i] - s[i + 1])), 6)
    return None


def response(run: str, et0_mm: float, kc: float, rain_mm: float) -> dict:
    """P(c = 1) of one run on :data:`THETA_GRID` and where it switches."""
    s = RLScheduler.from_run(run)
    n_nodes = s.n_nodes or 21
    b, m = len(THETA_GRID), s.n_zones
    th = torch.tensor(THETA_GRID, dtype=torch.float64)
    theta = th.reshape(b, 1, 1).expand(b, m, n_nodes).clone()
    wx = {"et0_mm": et0_mm, "kc": kc, "rain_mm": rain_mm}
    forecast = None
    if s.forecast_days:
        forecast = {k: torch.full((b, s.forecast_days), wx[k]) for k in WEATHER_FEATURES}
    p = s.decision_probability(
        theta,
        torch.full((b,), et0_mm),
        torch.full((b,), kc),
        torch.full((b,), rain_mm),
        forecast=forecast,
        theta_rz=th.reshape(b, 1).expand(b, m).clone(),
    ).numpy()
    grid = np.asarray(THETA_GRID)
    hi, lo = crossing(grid, p, 0.1), crossing(grid, p, 0.9)
    return {
        "run": run,
        "config": {
            "forecast_days": s.forecast_days,
            "coordinator_inputs": s.observation_layout.coordinator_inputs,
            "coordinator_lr": getattr(s.trained.config, "coordinator_lr", None),
        },
        "theta_at_half": crossing(grid, p, 0.5),
        "switch_width": None if hi is None or lo is None else round(hi - lo, 6),
        "p_at_theta": {f"{t:.2f}": round(float(v), 4) for t, v in zip(grid, p, strict=True)},
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="training run folders (SCMARL, DMARL or centralized)")
    ap.add_argument("--et0", type=float, default=5.0, help="ET0 [mm/day] of the states")
    ap.add_argument("--kc", type=float, default=1.0, help="crop coefficient of the states")
    ap.add_argument("--rain", type=float, default=0.0, help="rain [mm/day] of the states")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    out = {
        "weather": {"et0_mm": args.et0, "kc": args.kc, "rain_mm": args.rain},
        "runs": [response(r, args.et0, args.kc, args.rain) for r in args.runs],
    }
    for r in out["runs"]:
        print(
            f"{r['run']}: P(c=1) = 0.5 at θ = {r['theta_at_half']}, switch width "
            f"{r['switch_width']} (P at θ 0.15 / 0.20 / 0.25: "
            + " / ".join(str(r["p_at_theta"][k]) for k in ("0.15", "0.20", "0.25"))
            + ")"
        )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
