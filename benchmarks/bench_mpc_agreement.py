"""Do the LSTM-surrogate MPC and the physics MPC agree, within what the surrogate error explains?

Usage: ``python benchmarks/bench_mpc_agreement.py --surrogate runs/surrogate/model.pt
[--days 2022-06-10 2022-07-05 ...] [--json OUT]``.

Test cases: states of the 2022 Lethbridge season under the triggered rule (true state, perfect
estimator; the look-back window is the rule's own last four days), on the given days; each with
the 14-day forecast of that day and a fixed decision sequence (``--decisions``). On each case
both MPCs solve the same problem: u_L on the surrogate, u_P on the Richards solver (12 steps/day).

The bound: u_L minimises J_L (the cost on the surrogate), so J_L(u_L) ≤ J_L(u_P), and therefore

    J_P(u_L) − J_P(u_P) ≤ [J_P(u_L) − J_L(u_L)] + [J_L(u_P) − J_P(u_P)] =: B,

i.e. the physics-cost loss of the surrogate's schedule is bounded by the cost differences that
the surrogate's prediction error causes at the two schedules. The script reports, per case, the
amounts of both (day 0 and the horizon total), the surrogate's θ_RZ error along both schedules,
the loss J_P(u_L) − J_P(u_P), the bound B, and whether loss ≤ B (up to the optimisers'
tolerances).
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import date

import torch

from scmarl.control import PhysicsZoneModel, SurrogateZoneModel, ZoneMPC
from scmarl.evaluation.season import SeasonConfig, SeasonRunner
from scmarl.schedulers.horizon import HorizonWeather
from scmarl.schedulers.mpc import surrogate_features
from scmarl.schedulers.rules import TriggeredScheduler
from scmarl.surrogate import FieldSurrogate, pad_past

#: Days whose states are the test cases (across the irrigation season).
DEFAULT_DAYS = ("2022-06-10", "2022-07-05", "2022-07-20", "2022-08-05")
#: Decision sequence of every case (14 days, 5 irrigation days).
DEFAULT_DECISIONS = "10010010010010"
#: Solver steps per day of the physics MPC.
DEFAULT_PHYSICS_STEPS = 12


class Recorder:
    """The triggered rule, keeping every day's input and applied amounts."""

    def __init__(self):
        self.rule = TriggeredScheduler()
        self.inputs, self.applied = [], []

    def reset(self):
        self.inputs, self.applied = [], []

    def decide(self, state):
        d = self.rule.decide(state)
        self.inputs.append(state)
        self.applied.append(d.u_mm if d.irrigate else torch.zeros_like(d.u_mm))
        return d


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--surrogate", required=True, help="trained FieldSurrogate (model.pt)")
    p.add_argument("--days", nargs="+", default=list(DEFAULT_DAYS))
    p.add_argument("--decisions", default=DEFAULT_DECISIONS)
    p.add_argument("--physics-steps-per-day", type=int, default=DEFAULT_PHYSICS_STEPS)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    c = torch.tensor([ch == "1" for ch in args.decisions])
    h = c.numel()
    sur = FieldSurrogate.load(args.surrogate)
    runner = SeasonRunner(
        config=SeasonConfig(estimator="perfect", forecast_horizon=h, progress=False)
    )
    rec = Recorder()
    runner.run(rec, seed=0)
    field = runner.field
    mpc = ZoneMPC(field)
    rows = []
    for text in args.days:
        t = runner.dates.index(date.fromisoformat(text))
        s = rec.inputs[t]
        w = HorizonWeather.from_input(s, h)
        hist = torch.stack([surrogate_features(rec.inputs[j], rec.applied[j]) for j in range(t)], 1)
        past = pad_past(
            hist if t > 0 else surrogate_features(s, torch.zeros(3)).unsqueeze(1), sur.lookback
        )
        lstm = SurrogateZoneModel(sur, past, s.theta_rz, w.rain_mm, w.kc, w.et0_mm, w.root_depth)
        phys = PhysicsZoneModel(
            field, s.heads, w.rain_mm, w.et0_mm, w.kc, w.root_depth, w.canopy,
            steps_per_day=args.physics_steps_per_day,
        )  # fmt: skip
        sol_l, sol_p = mpc.solve(lstm, c), mpc.solve(phys, c)
        u_l, u_p = sol_l.u_mm, sol_p.u_mm
        with torch.no_grad():
            th = {
                (mk, uk): mod.predict(u)
                for mk, mod in (("L", lstm), ("P", phys))
                for uk, u in (("L", u_l), ("P", u_p))
            }
        cost = {k: mpc.cost(v, u_l if k[1] == "L" else u_p) for k, v in th.items()}
        loss = cost["P", "L"] - cost["P", "P"]
        bound = (cost["P", "L"] - cost["L", "L"]) + (cost["L", "P"] - cost["P", "P"])
        err = torch.maximum(
            (th["L", "L"] - th["P", "L"]).abs().amax(-1),
            (th["L", "P"] - th["P", "P"]).abs().amax(-1),
        )
        tol = 1e-3 * cost["P", "P"].abs() + 1e-6
        rows.append(
            {
                "day": text,
                "u0_lstm_mm": u_l[:, 0].tolist(),
                "u0_physics_mm": u_p[:, 0].tolist(),
                "total_lstm_mm": u_l.sum(-1).tolist(),
                "total_physics_mm": u_p.sum(-1).tolist(),
                "max_theta_error": err.tolist(),
                "physics_cost_of_physics_plan": cost["P", "P"].tolist(),
                "physics_cost_of_lstm_plan": cost["P", "L"].tolist(),
                "loss": loss.tolist(),
                "bound": bound.tolist(),
                "explained": bool((loss <= bound + tol).all()),
                "wall_s": {"lstm": sol_l.wall_s, "physics": sol_p.wall_s},
            }
        )
    for r in rows:
        print(f"{r['day']}  explained={r['explained']}")
        for i, z in enumerate(field.zone_names):
            print(
                f"  {z}: u0 {r['u0_lstm_mm'][i]:6.2f} vs {r['u0_physics_mm'][i]:6.2f} mm, "
                f"total {r['total_lstm_mm'][i]:6.1f} vs {r['total_physics_mm'][i]:6.1f} mm, "
                f"max |dθ| {r['max_theta_error'][i]:.4f}, loss {r['loss'][i]:8.2f} "
                f"<= bound {r['bound'][i]:8.2f} (J_P {r['physics_cost_of_physics_plan'][i]:.1f})"
            )
        print(f"  wall: lstm {r['wall_s']['lstm']:.2f} s, physics {r['wall_s']['physics']:.1f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)
    return 0 if all(r["explained"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
