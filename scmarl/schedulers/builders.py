"""How each scheduler of :mod:`scmarl.schedulers.registry` is built from a
:class:`~scmarl.schedulers.context.SchedulerContext`.

Every builder takes the context (and the keyword options of its registry entry) and returns a
fresh scheduler. The registry names these functions by ``"module:function"`` and imports this
module only when a scheduler is built; the heavy modules (torchrl agents, the surrogate, the
MPC) are imported inside the builders, so building a rule loads none of them.
"""

from __future__ import annotations

from typing import Any

from scmarl.schedulers.base import Scheduler
from scmarl.schedulers.context import SchedulerContext
from scmarl.schedulers.rules import NeverIrrigate, TriggeredScheduler


def triggered(ctx: SchedulerContext) -> Scheduler:
    """The MAD-triggered refill rule (needs nothing of ``ctx``)."""
    return TriggeredScheduler()


def never(ctx: SchedulerContext) -> Scheduler:
    """No irrigation (needs nothing of ``ctx``)."""
    return NeverIrrigate()


def agents(ctx: SchedulerContext, *, algo: str) -> Scheduler:
    """The trained ``algo`` agents of ``ctx.run(algo)``.

    Raises:
        FileNotFoundError: the folder is not a finished training run.
        ValueError: it is a run of another algorithm.
    """
    from scmarl.schedulers.rl import RLScheduler

    return RLScheduler.from_run(ctx.run(algo), algo=algo, device=ctx.device)


def zone_agents(ctx: SchedulerContext) -> dict[str, Any]:
    """Zone name → the trained agent of that zone, of the ``"decentralized"`` run."""
    from scmarl.schedulers.horizon import load_decentralized_schedulers

    return load_decentralized_schedulers(ctx.run("decentralized"), device=ctx.device)


def decentralized(ctx: SchedulerContext) -> Scheduler:
    """The decentralized per-zone agents and the unification rule, no MPC."""
    from scmarl.schedulers.horizon import DecentralizedScheduler

    return DecentralizedScheduler(zone_agents(ctx), rule=ctx.unification)


def load_surrogate(ctx: SchedulerContext) -> Any:
    """The field surrogate of ``ctx.surrogate_file``."""
    from scmarl.surrogate import FieldSurrogate

    return FieldSurrogate.load(ctx.surrogate_file)


def horizon_config(ctx: SchedulerContext, model: str) -> Any:
    """The :class:`~scmarl.schedulers.mpc.HorizonMPCConfig` of ``ctx`` with the model
    ``model`` (``"surrogate"`` or ``"physics"``)."""
    from scmarl.settings.control import HorizonMPCConfig

    return HorizonMPCConfig(
        horizon=ctx.horizon, model=model, physics_steps_per_day=ctx.physics_steps_per_day
    )


def agents_with_mpc(ctx: SchedulerContext, *, algo: str, model: str) -> Scheduler:
    """The ``algo`` agents' decisions with amounts from the per-zone MPC over ``model``."""
    from scmarl.schedulers.mpc import scmarl_mpc

    surrogate = load_surrogate(ctx) if model == "surrogate" else None
    return scmarl_mpc(
        agents(ctx, algo=algo),
        surrogate=surrogate,
        config=horizon_config(ctx, model),
        mpc_config=ctx.mpc,
        field=ctx.field,
    )


def lb_ma_mpc(ctx: SchedulerContext, *, model: str) -> Scheduler:
    """LB-MA-MPC: decentralized agents, the unification rule and the MPC over ``model``."""
    from scmarl.schedulers.mpc import lb_ma_mpc as make

    surrogate = load_surrogate(ctx) if model == "surrogate" else None
    return make(
        zone_agents(ctx),
        surrogate=surrogate,
        rule=ctx.unification,
        config=horizon_config(ctx, model),
        mpc_config=ctx.mpc,
        field=ctx.field,
    )


def forecast_mpc(ctx: SchedulerContext) -> Scheduler:
    """The receding-horizon forecast MPC over ``ctx.horizon`` days (no training run; the
    season must carry a forecast, ``SeasonConfig.forecast_horizon``)."""
    from scmarl.schedulers.forecast_mpc import ForecastMPCScheduler
    from scmarl.settings.forecast_mpc import ForecastMPCConfig

    return ForecastMPCScheduler(ForecastMPCConfig(horizon=int(ctx.horizon)))


__all__ = [
    "agents",
    "agents_with_mpc",
    "decentralized",
    "forecast_mpc",
    "horizon_config",
    "lb_ma_mpc",
    "load_surrogate",
    "never",
    "triggered",
    "zone_agents",
]
