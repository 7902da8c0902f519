"""``scmarl surrogate``: train or evaluate the per-zone LSTM surrogate of θ_RZ.

Examples::

    scmarl --threads 1 surrogate train --out runs/surrogate   # default config (docs/model.md)
    scmarl surrogate train --hidden 64 --epochs 2 --trajectories 4
    scmarl surrogate evaluate --model runs/surrogate/model.pt
"""

from __future__ import annotations

import argparse
import json
from dataclasses import fields

from scmarl.surrogate.model import WEATHER_SOURCES, FieldSurrogate, SurrogateConfig
from scmarl.surrogate.train import (
    DEFAULT_OUT_DIR,
    format_metrics_table,
    train_surrogate,
)

#: SurrogateConfig fields exposed as ``--flag`` (type taken from the dataclass default).
_FLAGS = (
    "hidden",
    "layers",
    "lookback",
    "epochs",
    "lr",
    "batch_size",
    "unroll_days",
    "one_step_epochs",
    "trajectories",
    "eval_trajectories",
    "steps_per_day",
    "seed",
    "device",
    "dtype",
)


def config_from_args(args: argparse.Namespace) -> SurrogateConfig:
    """SurrogateConfig: defaults ← explicit flags."""
    data = {k: getattr(args, k) for k in _FLAGS if getattr(args, k, None) is not None}
    if getattr(args, "weather", None) is not None:
        data["weather"] = args.weather
    if getattr(args, "no_progress", False):
        data["progress"] = False
    return SurrogateConfig(**data)


def _train(args: argparse.Namespace) -> int:
    result = train_surrogate(config_from_args(args), out_dir=args.out)
    m = result.metrics
    title = f"held-out θ_RZ RMSE [m³/m³], open loop over {m['horizon_days']} days"
    print(format_metrics_table(m["held_out"], title))
    t = m["timings_s"]
    print(
        f"data {t['data']:.0f} s, training {t['training']:.0f} s, evaluation "
        f"{t['evaluation']:.0f} s; weather: {m['weather']}"
    )
    print(f"model: {result.model_path}\nmetrics: {result.metrics_path}")
    if result.figure_path is not None:
        print(f"figure: {result.figure_path}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    model = FieldSurrogate.load(args.model)
    if args.json:
        print(json.dumps({"seasons": model.seasons, "metrics": model.metrics}, indent=2))
    else:
        title = "held-out θ_RZ RMSE [m³/m³] (stored with the model)"
        print(format_metrics_table(model.metrics.get("held_out", {}), title))
        print("held-out seasons:", ", ".join(model.seasons.get("held_out", [])))
    return 0


def add_surrogate_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``surrogate`` (sub-commands ``train``, ``evaluate``) on ``subparsers``."""
    p = subparsers.add_parser(
        "surrogate", help="per-zone LSTM surrogate of θ_RZ", description=__doc__.split("\n")[0]
    )
    sub = p.add_subparsers(dest="surrogate_command", required=True)
    tr = sub.add_parser("train", help="simulate data, train, report held-out metrics")
    defaults = {f.name: f.default for f in fields(SurrogateConfig)}
    for name in _FLAGS:
        d = defaults[name]
        tr.add_argument(
            "--" + name.replace("_", "-"),
            dest=name,
            type=type(d),
            default=None,
            help=f"default {d}",
        )
    tr.add_argument("--weather", choices=WEATHER_SOURCES, default=None, help="default auto")
    tr.add_argument(
        "--out", default=DEFAULT_OUT_DIR, help=f"output folder (default {DEFAULT_OUT_DIR})"
    )
    tr.add_argument("--no-progress", action="store_true", help="no progress bars")
    tr.set_defaults(func=_train)
    ev = sub.add_parser("evaluate", help="print the stored metrics of a trained model")
    ev.add_argument("--model", required=True, help="path of model.pt")
    ev.add_argument("--json", action="store_true", help="print JSON")
    ev.set_defaults(func=_evaluate)
    return p
