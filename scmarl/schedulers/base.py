"""The scheduler protocol of the season-long evaluation (paper §2; docs/evaluation.md).

Each day a scheduler receives a :class:`SchedulerInput` (the state *estimate*, today's noisy
weather observation, an optional forecast and the field) and returns a :class:`Decision`: one
field-wide binary c and an amount u_i [mm] per zone. The season runner enforces u = 0 on c = 0
days and clips u to [0, u_max] for every scheduler, so a scheduler cannot violate the problem's
constraints. RL schedulers implement the same protocol.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import date
from typing import NamedTuple, Protocol, runtime_checkable

import torch
from torch import Tensor

from scmarl.field import Field
from scmarl.weather.forecast import Forecast


@dataclass(frozen=True)
class SchedulerInput:
    """What a scheduler sees on one day.

    Attributes:
        day: index of the day in the season (0 = first day).
        date: the calendar date.
        heads: estimated heads ``[M, N]`` [m].
        theta_rz: estimated root-zone moisture θ_RZ ``[M]``.
        theta: estimated nodal water contents ``[M, N]``.
        rain_mm: today's observed (noisy) rain [mm].
        et0_mm: today's observed (noisy) ET0 [mm].
        kc: today's observed (noisy) crop coefficient.
        root_depth: rooting depth z_r [m] today.
        field: the field (bands, bounds, soils, areas).
        forecast: optional weather forecast from today (lead 0 = today), else ``None``.
        canopy_fraction: canopy fraction f_c today.
        horizon_root_depth: rooting depth ``[H]`` [m] of the forecast days (with ``forecast``).
        horizon_canopy: canopy fraction ``[H]`` of the forecast days (with ``forecast``).
    """

    day: int
    date: date
    heads: Tensor
    theta_rz: Tensor
    theta: Tensor
    rain_mm: float
    et0_mm: float
    kc: float
    root_depth: float
    field: Field
    forecast: Forecast | None = None
    canopy_fraction: float = 1.0
    horizon_root_depth: Tensor | None = None
    horizon_canopy: Tensor | None = None


class Decision(NamedTuple):
    """A day's prescription.

    Attributes:
        irrigate: the field-wide decision c.
        u_mm: irrigation amount per zone ``[M]`` [mm] (ignored and set to 0 when not irrigating).
    """

    irrigate: bool
    u_mm: Tensor


@runtime_checkable
class Scheduler(Protocol):
    """Anything with ``decide(state) -> Decision`` (and optionally ``name`` and ``reset()``,
    called by the runner at the start of each season)."""

    def decide(self, state: SchedulerInput) -> Decision:
        """The day's decision c and amounts u [mm]."""
        ...


def scheduler_name(scheduler: Scheduler) -> str:
    """``scheduler.name`` if it has one, else its class name."""
    return str(getattr(scheduler, "name", None) or type(scheduler).__name__)


def zero_amounts(state: SchedulerInput) -> Tensor:
    """Amounts ``[M]`` of a day without irrigation: zeros like ``state.theta_rz``."""
    return torch.zeros_like(state.theta_rz)


def enforce_decision(decision, m: int, u_max: Tensor) -> tuple[bool, Tensor, Tensor]:
    """(c, prescribed u, applied u) of a scheduler's decision on a field of ``m`` zones: u = 0
    exactly when c = 0, else clipped to [0, u_max] (the constraints every scheduler is held
    to, in the season-long evaluation and in ``scmarl advise``).

    Raises:
        ValueError: not a (c, u) pair, a wrong number of amounts, or non-finite amounts.

    Examples:
        >>> c, presc, u = enforce_decision(Decision(True, torch.tensor([5.0, 40.0])), 2,
        ...                                torch.tensor([31.84, 31.84], dtype=torch.float64))
        >>> c, u.tolist()
        (True, [5.0, 31.84])
    """
    try:
        c_raw, u_raw = decision
    except (TypeError, ValueError) as e:
        raise ValueError(
            f"a scheduler must return Decision(irrigate, u_mm), got {decision!r}"
        ) from e
    c = bool(c_raw)
    u = torch.as_tensor(u_raw, dtype=torch.float64, device=u_max.device).reshape(-1)
    if u.numel() == 1:
        u = u.expand(m)
    if u.shape != (m,):
        raise ValueError(f"Decision.u_mm must have one amount per zone ({m}), got {tuple(u.shape)}")
    if not bool(torch.isfinite(u).all()):
        raise ValueError(f"Decision.u_mm must be finite, got {u.tolist()}")
    applied = torch.clamp(u, min=0.0) if c else torch.zeros_like(u)
    applied = torch.minimum(applied, u_max)
    return c, u.clone(), applied
