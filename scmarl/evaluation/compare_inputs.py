"""The trained inputs of a comparison: which a set of schedulers needs and lacks, and training
them (``scmarl compare`` trains what is missing before any season runs).

A scheduler's needs come from its :mod:`scmarl.schedulers.registry` entry: training runs
(algorithm names, sub-folders of the runs folder, each one run or several ``seed_*`` runs) and
``"surrogate"`` (the field surrogate file).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from scmarl.schedulers.context import SchedulerContext
from scmarl.schedulers.registry import SURROGATE, scheduler_entry


def missing_inputs(names: Sequence[str], ctx: SchedulerContext) -> list[str]:
    """The runs (algorithm names) and ``"surrogate"`` the schedulers ``names`` need and lack."""
    needed: list[str] = []
    for n in names:
        for need in scheduler_entry(n).needs:
            if need not in needed:
                needed.append(need)
    out = []
    for need in needed:
        if need == SURROGATE:
            if not ctx.surrogate_file.exists():
                out.append(need)
        elif not ctx.training_runs(need):
            out.append(need)
    return out


def ensure_inputs(
    names: Sequence[str],
    ctx: SchedulerContext,
    *,
    train_overrides: dict[str, Any] | None = None,
    surrogate_overrides: dict[str, Any] | None = None,
    allow_training: bool = True,
    log: Callable[[str], None] = print,
    surrogate_field: Any = None,
) -> None:
    """Train what the schedulers ``names`` need and ``ctx.runs_dir`` lacks (the agents first,
    then the surrogate).

    Args:
        names: scheduler names.
        ctx: where the inputs live.
        train_overrides: :class:`~scmarl.training.TrainConfig` fields for missing agents
            (default: the paper's settings; ``field_csv`` chooses their field).
        surrogate_overrides: ``SurrogateConfig`` fields for a missing surrogate.
        allow_training: if false, raise ``SystemExit`` naming the commands to run instead.
        log: where the messages go.
        surrogate_field: the field a missing surrogate models, or a function giving it once
            the agents are trained (default: Lethbridge).
    """
    missing = missing_inputs(names, ctx)
    if not missing:
        return
    missing.sort(key=lambda need: need == SURROGATE)  # the surrogate models the runs' field
    if not allow_training:
        cmds = []
        for need in missing:
            if need == SURROGATE:
                cmds.append(f"scmarl surrogate train --out {ctx.surrogate_file.parent}")
            else:
                cmds.append(f"scmarl train --algo {need} --out {ctx.runs_dir} --name {need}")
        raise SystemExit(
            f"scmarl compare: missing trained inputs in {ctx.runs_dir}: {', '.join(missing)}; "
            "train them with: " + "; ".join(cmds)
        )
    for need in missing:
        if need == SURROGATE:
            from scmarl.settings.surrogate import SurrogateConfig
            from scmarl.surrogate import train_surrogate

            cfg = SurrogateConfig(**(surrogate_overrides or {}))
            field = surrogate_field() if callable(surrogate_field) else surrogate_field
            log(
                f"[compare] no surrogate at {ctx.surrogate_file}: training one now "
                f"({cfg.layers} x {cfg.hidden} LSTM per zone, {cfg.lookback}-day look-back)"
            )
            train_surrogate(cfg, field=field, out_dir=ctx.surrogate_file.parent)
        else:
            from scmarl.training import train
            from scmarl.training.config import TrainConfig

            data = dict(train_overrides or {})
            data.update(algo=need, out_dir=str(ctx.runs_dir), run_name=need, seeds=None)
            cfg = TrainConfig.from_dict(data)
            log(
                f"[compare] no trained {need} agents in {ctx.run(need)}: training them now "
                f"({cfg.episodes} episodes, {cfg.num_envs} fields per update, "
                f"{cfg.steps_per_day or 48} solver steps/day)"
            )
            train(cfg)


__all__ = ["ensure_inputs", "missing_inputs"]
