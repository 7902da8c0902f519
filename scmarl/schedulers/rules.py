"""Rule-based schedulers: the triggered (conventional) baseline and simple test schedules."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import torch

from scmarl.physics.units import MM_PER_M
from scmarl.schedulers.base import Decision, SchedulerInput, zero_amounts

#: Treatment of zones at or above ν_hi on an irrigation day: ``"zero"`` (default: they need no
#: water, and u_min would push them above the band) or ``"u_min"`` (every zone gets at least u_min,
#: the literal reading of "clipped to [u_min, u_max]").
SURPLUS_POLICIES = ("zero", "u_min")
#: Default surplus policy of :class:`TriggeredScheduler`.
DEFAULT_SURPLUS_POLICY = "zero"


class _Spawnable:
    """Stateless rule schedulers: a season of a batch gets its own copy (``spawn()``)."""

    def spawn(self):
        """A copy of this scheduler for another season of a batch."""
        return replace(self)


@dataclass
class TriggeredScheduler(_Spawnable):
    """Management-allowable-depletion trigger (docs/model.md, The triggered rule).

    The field is irrigated on a day when any zone's (estimated) θ_RZ is below its ν_lo. Each
    zone then gets the depth that refills its root zone to ν_hi, ``(ν_hi − θ_RZ)·z_r`` in mm,
    clipped to [u_min, u_max]; zones with no deficit (θ_RZ ≥ ν_hi) get 0 under the default
    ``surplus="zero"`` or u_min under ``surplus="u_min"``.

    Attributes:
        surplus: one of :data:`SURPLUS_POLICIES`.
        name: label in outputs.

    Examples:
        >>> from datetime import date
        >>> from scmarl.field import Field
        >>> f = Field.lethbridge()
        >>> th = torch.tensor([0.19, 0.25, 0.31], dtype=torch.float64)
        >>> s = SchedulerInput(0, date(2022, 5, 15), f.initial_heads(), th, th.expand(21, 3).T,
        ...                    0.0, 5.0, 1.0, 0.5, f)
        >>> d = TriggeredScheduler().decide(s)
        >>> d.irrigate, [round(v, 3) for v in d.u_mm.tolist()]
        (True, [31.84, 15.0, 0.0])
    """

    surplus: str = DEFAULT_SURPLUS_POLICY
    name: str = "triggered"

    def __post_init__(self) -> None:
        if self.surplus not in SURPLUS_POLICIES:
            raise ValueError(f"surplus must be one of {SURPLUS_POLICIES}, got {self.surplus!r}")

    def decide(self, state: SchedulerInput) -> Decision:
        th = state.theta_rz
        lo, hi = state.field.band(th.dtype, th.device)
        u_min, u_max = state.field.irrigation_bounds_mm(th.dtype, th.device)
        if not bool(torch.any(th < lo)):
            return Decision(False, zero_amounts(state))
        deficit = (hi - th) * state.root_depth * MM_PER_M
        u = torch.minimum(torch.maximum(deficit, u_min), u_max)
        if self.surplus == "zero":
            u = torch.where(deficit > 0, u, torch.zeros_like(u))
        return Decision(True, u)


@dataclass
class NeverIrrigate(_Spawnable):
    """Never irrigates (rain-fed reference).

    Examples:
        >>> NeverIrrigate().name
        'never'
    """

    name: str = "never"

    def decide(self, state: SchedulerInput) -> Decision:
        return Decision(False, zero_amounts(state))


@dataclass
class AlwaysMax(_Spawnable):
    """Irrigates every day with each zone's u_max (a stress test).

    Examples:
        >>> AlwaysMax().name
        'always_max'
    """

    name: str = "always_max"

    def decide(self, state: SchedulerInput) -> Decision:
        _, u_max = state.field.irrigation_bounds_mm(state.theta_rz.dtype, state.theta_rz.device)
        return Decision(True, u_max.clone())


@dataclass
class FixedSchedule(_Spawnable):
    """A fixed list of irrigation days and amounts, independent of the state.

    Attributes:
        days: season day indices (0-based) on which to irrigate.
        amount_mm: the amount on those days, a float (every zone) or one value per zone.
        name: label in outputs.

    Examples:
        >>> FixedSchedule(days=(0, 7), amount_mm=20.0).days
        (0, 7)
    """

    days: Sequence[int] = ()
    amount_mm: float | Sequence[float] = 20.0
    name: str = "fixed"

    def __post_init__(self) -> None:
        self.days = tuple(int(d) for d in self.days)
        amounts = (
            [self.amount_mm] if isinstance(self.amount_mm, int | float) else list(self.amount_mm)
        )
        if any(not (a >= 0) for a in amounts):
            raise ValueError(f"amount_mm must be >= 0, got {self.amount_mm}")

    def decide(self, state: SchedulerInput) -> Decision:
        if state.day not in self.days:
            return Decision(False, zero_amounts(state))
        u = torch.as_tensor(
            self.amount_mm, dtype=state.theta_rz.dtype, device=state.theta_rz.device
        )
        return Decision(True, u.expand_as(state.theta_rz).clone())
