"""Growing-degree days and the crop coefficient Kc(g) (paper Appendix D; docs/model.md).

Daily growing-degree days: ``GDD = max(min(T_avg, T_cap) − T_base, 0)`` with
:data:`GDD_BASE_TEMPERATURE_C` = 5 °C and, as in the research group's code, the daily mean
temperature capped at :data:`GDD_CAP_TEMPERATURE_C` = 25 °C. The cumulative sum g starts on a
configurable day (default :data:`DEFAULT_GDD_START` = 1 May) and includes the current day:
``g_t = Σ_{s = start..t} GDD_s`` (0 before the start day).

Kc is a polynomial in g, clipped to [:data:`KC_MIN`, :data:`KC_MAX`] = [0.20, 1.25]. The
default crop is soft spring wheat (:data:`SOFT_SPRING_WHEAT`, Bennett & Harms 2011 as printed in
the paper). Its quartic is below 0.20 for g < 83 °C·d, peaks at 1.245 near g ≈ 723 °C·d (just
under the upper clip, which therefore never binds for this crop) and falls back under 0.20 at
g ≈ 1234 °C·d, so Kc sits at the lower clip from then on (mid-August in a typical Lethbridge
season).

Other crops: :class:`KcPolynomial` takes any coefficients. The same source gives a polynomial for
hard spring wheat; its coefficients were not available to this project, so no hard-spring-wheat
instance is shipped: build one with ``KcPolynomial(coefficients=(...), name="hard spring
wheat")``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import date

import torch
from torch import Tensor

#: Base temperature below which the crop does not develop [°C] (paper Appendix D).
GDD_BASE_TEMPERATURE_C = 5.0
#: The daily mean temperature is capped here before the GDD is taken [°C] (group's code).
GDD_CAP_TEMPERATURE_C = 25.0
#: Lower clip of Kc (group's code).
KC_MIN = 0.20
#: Upper clip of Kc (group's code).
KC_MAX = 1.25
#: First day (month, day) of GDD accumulation (group's code: 1 May).
DEFAULT_GDD_START = (5, 1)
#: Soft spring wheat Kc(g) coefficients c0..c4 of Σ c_k g^k (paper Appendix D).
SOFT_SPRING_WHEAT_COEFFICIENTS = (-0.0207, 0.00266, 4.7e-8, -2.0e-9, 2.70e-13)


@dataclass(frozen=True)
class KcPolynomial:
    """A crop coefficient Kc(g) = clip(Σ_k c_k g^k, kc_min, kc_max).

    Attributes:
        coefficients: c_0, c_1, ... (ascending powers of g in °C·d).
        kc_min: lower clip.
        kc_max: upper clip.
        name: crop name.
        source: citation of the coefficients.

    Examples:
        >>> SOFT_SPRING_WHEAT(torch.tensor([0.0, 300.0, 700.0, 2000.0], dtype=torch.float64))
        tensor([0.2000, 0.7297, 1.2432, 0.2000], dtype=torch.float64)
    """

    coefficients: tuple[float, ...]
    kc_min: float = KC_MIN
    kc_max: float = KC_MAX
    name: str = "crop"
    source: str = ""

    def __post_init__(self) -> None:
        coeffs = tuple(float(c) for c in self.coefficients)
        if not coeffs:
            raise ValueError("KcPolynomial needs at least one coefficient")
        object.__setattr__(self, "coefficients", coeffs)
        if not 0 <= self.kc_min < self.kc_max:
            raise ValueError(
                f"KcPolynomial clips need 0 <= kc_min < kc_max, got [{self.kc_min}, {self.kc_max}]"
            )

    def unclipped(self, g: Tensor) -> Tensor:
        """The polynomial without clipping (Horner's scheme)."""
        out = torch.zeros_like(g)
        for c in reversed(self.coefficients):
            out = out * g + c
        return out

    def __call__(self, g: Tensor) -> Tensor:
        """Kc at cumulative GDD ``g`` (any shape)."""
        if not torch.is_tensor(g):
            g = torch.as_tensor(g, dtype=torch.float64)
        if bool(torch.any(g < 0)) or not bool(torch.all(torch.isfinite(g))):
            raise ValueError("cumulative GDD must be finite and >= 0")
        return torch.clamp(self.unclipped(g), self.kc_min, self.kc_max)


#: Soft spring wheat (Bennett & Harms 2011, paper Appendix D), the default crop.
SOFT_SPRING_WHEAT = KcPolynomial(
    coefficients=SOFT_SPRING_WHEAT_COEFFICIENTS,
    name="soft spring wheat",
    source="Bennett & Harms (2011), Can. Water Resour. J. 36(2); paper Appendix D",
)
#: The crop used when none is given.
DEFAULT_CROP = SOFT_SPRING_WHEAT


def daily_gdd(
    tavg_c: Tensor,
    base_c: float = GDD_BASE_TEMPERATURE_C,
    cap_c: float | None = GDD_CAP_TEMPERATURE_C,
) -> Tensor:
    """Daily growing-degree days ``max(min(T, cap) − base, 0)`` (any shape).

    Examples:
        >>> daily_gdd(torch.tensor([-3.0, 5.0, 12.5, 30.0]))
        tensor([ 0.0000,  0.0000,  7.5000, 20.0000])
    """
    if not bool(torch.all(torch.isfinite(tavg_c))):
        raise ValueError("temperatures must be finite")
    t = tavg_c if cap_c is None else torch.clamp(tavg_c, max=cap_c)
    return torch.clamp(t - base_c, min=0.0)


def cumulative_gdd(
    tavg_c: Tensor,
    start_index: int | Tensor = 0,
    base_c: float = GDD_BASE_TEMPERATURE_C,
    cap_c: float | None = GDD_CAP_TEMPERATURE_C,
) -> Tensor:
    """Cumulative GDD along the last axis, starting at ``start_index`` (inclusive).

    Args:
        tavg_c: daily mean temperatures ``[*batch, n_days]`` [°C].
        start_index: position of the first accumulated day, an int or an integer tensor
            broadcastable to ``[*batch]``; days before it have g = 0.
        base_c: base temperature [°C].
        cap_c: temperature cap [°C] (``None``: no cap).

    Returns:
        ``[*batch, n_days]``, non-decreasing along the last axis.

    Examples:
        >>> cumulative_gdd(torch.tensor([10.0, 3.0, 30.0, 15.0]), start_index=1)
        tensor([ 0.,  0., 20., 30.])
    """
    gdd = daily_gdd(tavg_c, base_c, cap_c)
    n = gdd.shape[-1]
    day = torch.arange(n, device=gdd.device)
    start = torch.as_tensor(start_index, device=gdd.device).unsqueeze(-1)
    return torch.cumsum(torch.where(day >= start, gdd, torch.zeros_like(gdd)), dim=-1)


def gdd_start_index(
    dates: Sequence[date], start: tuple[int, int] | date = DEFAULT_GDD_START
) -> int:
    """Position of the accumulation start day in ``dates`` (0 if the series starts later).

    ``start`` is a (month, day) in the series' first year, or a date.
    """
    first = dates[0]
    day = start if isinstance(start, date) else date(first.year, *start)
    return max((day - first).days, 0)


def crop_coefficient(
    tavg_c: Tensor,
    crop: KcPolynomial = DEFAULT_CROP,
    start_index: int | Tensor = 0,
    base_c: float = GDD_BASE_TEMPERATURE_C,
    cap_c: float | None = GDD_CAP_TEMPERATURE_C,
) -> Tensor:
    """Kc per day from daily mean temperatures ``[*batch, n_days]`` via cumulative GDD.

    Examples:
        >>> kc = crop_coefficient(torch.full((153,), 15.0, dtype=torch.float64))
        >>> float(kc[0]), round(float(kc[60]), 4), float(kc[-1])
        (0.2, 1.2028, 0.2)
    """
    return crop(cumulative_gdd(tavg_c, start_index, base_c, cap_c))


def series_kc(series, crop: KcPolynomial = DEFAULT_CROP, start=DEFAULT_GDD_START, **kwargs):
    """Kc ``[n_days]`` (float64) of a :class:`~scmarl.weather.series.WeatherSeries`."""
    t = torch.tensor(series.tavg_c, dtype=torch.float64)
    return crop_coefficient(t, crop, gdd_start_index(series.dates, start), **kwargs)
