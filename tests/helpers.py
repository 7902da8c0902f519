"""Helpers shared by several test files (``from helpers import ...``; ``tests/`` is on the path).

Fixtures shared by several files are in ``tests/conftest.py`` (``field``, ``tiny_runs``).
"""

from __future__ import annotations

import dataclasses

from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
from scmarl.field import Field
from scmarl.physics.solver import SolverConfig

#: Coarse time steps keep the env tests fast; the physics is tested elsewhere.
FAST_SOLVER = SolverConfig(steps_per_day=4)


#: The zone layouts every layout-dependent test runs on.
LAYOUTS = ("groups", "stacked")


def make_field(m: int, u_max_step: float = 0.0) -> Field:
    """A field of ``m`` zones ``Z1`` … ``Zm``: the Lethbridge zones, repeated; zone i's u_max
    is ``u_max_step``·i mm below zone 1's (so zones differ in their bounds)."""
    base = Field.lethbridge()
    top = base.zones[0].u_max_mm
    zones = [
        dataclasses.replace(base.zones[i % 3], name=f"Z{i + 1}", u_max_mm=top - u_max_step * i)
        if u_max_step
        else dataclasses.replace(base.zones[i % 3], name=f"Z{i + 1}")
        for i in range(m)
    ]
    return Field(zones=tuple(zones), grid=base.grid)


def make_env(
    m: int = 3,
    b: int = 2,
    days: int = 3,
    seed: int = 0,
    *,
    layout: str = "groups",
    u_max_step: float = 0.0,
    solver=FAST_SOLVER,
    **cfg,
) -> IrrigationEnv:
    """An env of ``b`` fields of :func:`make_field` ``(m, u_max_step)`` in zone layout
    ``layout``, ``days``-day episodes, on ``solver``; ``cfg`` goes to
    :class:`~scmarl.envs.IrrigationEnvConfig`."""
    config = IrrigationEnvConfig(episode_days=days, solver=solver, **cfg)
    field = make_field(m, u_max_step)
    return IrrigationEnv(field, batch_size=b, config=config, seed=seed, zone_layout=layout)
