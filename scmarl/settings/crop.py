"""Rooting-depth and canopy-fraction schedules over the season (paper §5.1; docs/model.md).

Settings, so importable without torch: torch is imported when a schedule is evaluated.

A :class:`SeasonalRamp` is constant before its start day, linear between its start and end
days and constant after; ``SeasonalRamp.constant(v)`` is flat. Days are calendar days of year
(1 = 1 January); :func:`day_of_year` converts a (month, day) using a non-leap year, so in a leap
year a ramp falls one calendar day early, which is well inside any agronomic uncertainty.

Defaults: :data:`DEFAULT_ROOTING_DEPTH_M` = 0.50 m throughout (paper §5.1) and
:data:`DEFAULT_CANOPY_FRACTION` = 1.0 throughout (all crop water use is transpiration, as in the
group's season-long runs).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import date
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch
    from torch import Tensor

#: Rooting depth z_r [m] (paper §5.1).
DEFAULT_ROOTING_DEPTH_M = 0.50
#: Canopy fraction f_c [-] (group's code; docs/model.md).
DEFAULT_CANOPY_FRACTION = 1.0
#: Reference year for converting (month, day) to day of year (non-leap).
REFERENCE_YEAR = 2001


def day_of_year(month: int, day: int) -> int:
    """Day of year of (month, day) in a non-leap year.

    Examples:
        >>> day_of_year(5, 1), day_of_year(9, 30)
        (121, 273)
    """
    return date(REFERENCE_YEAR, month, day).timetuple().tm_yday


@dataclass(frozen=True)
class SeasonalRamp:
    """A value that is constant, or ramps linearly between two days of the year.

    Attributes:
        start_value: value on and before ``start_day``.
        end_value: value on and after ``end_day``.
        start_day: day of year where the ramp starts.
        end_day: day of year where the ramp ends (≥ ``start_day``; equal means a step).

    Examples:
        >>> import torch
        >>> r = SeasonalRamp(0.1, 0.5, day_of_year(5, 15), day_of_year(7, 1))
        >>> r(torch.tensor([100, 135, 159, 182, 250]))
        tensor([0.1000, 0.1000, 0.3043, 0.5000, 0.5000], dtype=torch.float64)
        >>> SeasonalRamp.constant(0.5)(torch.tensor([121, 273]))
        tensor([0.5000, 0.5000], dtype=torch.float64)
    """

    start_value: float
    end_value: float
    start_day: int = 1
    end_day: int = 1

    def __post_init__(self) -> None:
        for name in ("start_value", "end_value"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or v != v or v in (float("inf"), float("-inf")):
                raise ValueError(f"SeasonalRamp.{name} must be a finite number, got {v!r}")
        if not 1 <= self.start_day <= self.end_day <= 366:
            raise ValueError(
                "SeasonalRamp needs 1 <= start_day <= end_day <= 366, got "
                f"{self.start_day}, {self.end_day}"
            )

    @classmethod
    def constant(cls, value: float) -> SeasonalRamp:
        """A flat schedule."""
        return cls(float(value), float(value))

    @classmethod
    def between_dates(
        cls, start: tuple[int, int], start_value: float, end: tuple[int, int], end_value: float
    ) -> SeasonalRamp:
        """A ramp from (month, day) ``start`` to ``end``."""
        return cls(float(start_value), float(end_value), day_of_year(*start), day_of_year(*end))

    def __call__(self, doy: Tensor, dtype: torch.dtype | None = None, device=None) -> Tensor:
        """Value on each day of year in ``doy`` (any shape), float64 unless ``dtype`` says."""
        import torch

        dtype = torch.float64 if dtype is None else dtype
        doy = torch.as_tensor(doy, device=device).to(dtype)
        if self.end_day == self.start_day:
            before = torch.full_like(doy, self.start_value)
            return torch.where(doy < self.start_day, before, torch.full_like(doy, self.end_value))
        frac = torch.clamp((doy - self.start_day) / (self.end_day - self.start_day), 0.0, 1.0)
        return self.start_value + frac * (self.end_value - self.start_value)


@dataclass(frozen=True)
class CropSchedule:
    """Rooting depth and canopy fraction over the season.

    Attributes:
        rooting_depth_m: z_r schedule [m]; every value must be > 0.
        canopy_fraction: f_c schedule [-]; every value must lie in [0, 1].

    Examples:
        >>> import torch
        >>> s = CropSchedule()
        >>> s.rooting_depth(torch.tensor([121])), s.canopy(torch.tensor([121]))
        (tensor([0.5000], dtype=torch.float64), tensor([1.], dtype=torch.float64))
    """

    rooting_depth_m: SeasonalRamp = SeasonalRamp.constant(DEFAULT_ROOTING_DEPTH_M)
    canopy_fraction: SeasonalRamp = SeasonalRamp.constant(DEFAULT_CANOPY_FRACTION)

    def __post_init__(self) -> None:
        z = self.rooting_depth_m
        if min(z.start_value, z.end_value) <= 0:
            raise ValueError(f"rooting depth must be > 0 m, got {z}")
        f = self.canopy_fraction
        if not (0 <= f.start_value <= 1 and 0 <= f.end_value <= 1):
            raise ValueError(f"canopy fraction must lie in [0, 1], got {f}")

    def rooting_depth(self, doy: Tensor, dtype: torch.dtype | None = None, device=None) -> Tensor:
        """z_r [m] on each day of year."""
        return self.rooting_depth_m(doy, dtype, device)

    def canopy(self, doy: Tensor, dtype: torch.dtype | None = None, device=None) -> Tensor:
        """f_c on each day of year."""
        return self.canopy_fraction(doy, dtype, device)


#: The default schedule: constant 0.50 m rooting depth, canopy fraction 1.0.
DEFAULT_CROP_SCHEDULE = CropSchedule()
