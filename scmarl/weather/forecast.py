"""N-day weather forecasts with lead-dependent Gaussian noise (docs/model.md; horizon evaluation).

A forecast issued on day ``start`` covers days ``start, start + 1, ..., start + horizon − 1``;
lead ``i`` is the ``i``-th of them (lead 0 is day ``start`` itself). Each forecast value is the
truth plus zero-mean Gaussian noise whose standard deviation grows linearly with lead,
``(i + 1) · σ``, as in the research group's code:

* ET0: σ = 0.02e-9 m/s (:data:`FORECAST_ET0_STD_PER_LEAD_M_S`) = 0.02e-9 · 1000 · 86400 =
  1.728e-3 mm/day (:data:`FORECAST_ET0_STD_PER_LEAD_MM`). This is very small (0.024 mm/day at
  lead 13); it is the group's value, kept as the default and configurable. A noisy value below 0
  is set to 0.
* rain: σ = 1/14 mm (:data:`FORECAST_RAIN_STD_PER_LEAD_MM`), added on rainy days only (true
  rain > 0); the absolute value is taken and any forecast rain below
  :data:`FORECAST_RAIN_ZERO_BELOW_MM` = 0.5 mm is set to 0. Dry days stay dry.
* Kc and temperature: σ per lead :data:`FORECAST_KC_STD_PER_LEAD` and
  :data:`FORECAST_TAVG_STD_PER_LEAD_C`, both 0 by default (perfect), configurable. Kc is floored
  at 0.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from scmarl import rng
from scmarl.settings.weather import (
    DEFAULT_FORECAST_HORIZON,
    ForecastNoise,
)


class Forecast(NamedTuple):
    """A forecast; each tensor ``[*batch, horizon]``.

    Attributes:
        rain_mm: forecast rain [mm/day].
        et0_mm: forecast ET0 [mm/day].
        kc: forecast Kc, or ``None`` if no Kc was given.
        tavg_c: forecast temperature, or ``None`` if none was given.
        lead: lead index 0..horizon−1 (int64, ``[horizon]``).
    """

    rain_mm: Tensor
    et0_mm: Tensor
    kc: Tensor | None
    tavg_c: Tensor | None
    lead: Tensor


def _window(x: Tensor, start: int, horizon: int) -> Tensor:
    n = x.shape[-1]
    if not 0 <= start or start + horizon > n:
        raise ValueError(
            f"forecast days {start}..{start + horizon - 1} fall outside the series (0..{n - 1})"
        )
    return x[..., start : start + horizon]


def forecast_weather(
    rain_mm: Tensor,
    et0_mm: Tensor,
    start: int,
    horizon: int = DEFAULT_FORECAST_HORIZON,
    *,
    kc: Tensor | None = None,
    tavg_c: Tensor | None = None,
    noise: ForecastNoise | None = None,
    generator: torch.Generator | None = None,
) -> Forecast:
    """Forecast ``horizon`` days from day ``start`` of true series ``[*batch, n_days]``.

    Args:
        rain_mm: true rain [mm/day].
        et0_mm: true ET0 [mm/day].
        start: index of the first forecast day (lead 0).
        horizon: number of days.
        kc: true Kc (optional).
        tavg_c: true temperature (optional).
        noise: noise sizes (default :class:`ForecastNoise`).
        generator: randomness (same seed → same forecast).

    Examples:
        >>> rain = torch.tensor([0.0, 5.0, 0.0, 12.0], dtype=torch.float64)
        >>> f = forecast_weather(rain, torch.full((4,), 4.0, dtype=torch.float64), 0, 4,
        ...                      generator=torch.Generator().manual_seed(0))
        >>> f.rain_mm[[0, 2]].tolist(), f.lead.tolist()
        ([0.0, 0.0], [0, 1, 2, 3])
    """
    noise = noise or ForecastNoise()
    if int(horizon) != horizon or horizon < 1:
        raise ValueError(f"horizon must be a positive integer, got {horizon}")
    rain = _window(rain_mm, int(start), int(horizon))
    et0 = _window(et0_mm, int(start), int(horizon))
    lead = torch.arange(int(horizon), device=rain.device)
    scale = (lead + 1).to(rain.dtype)

    def gauss(like: Tensor) -> Tensor:
        return rng.randn(like.shape, generator, like.dtype, like.device)

    et0_f = torch.clamp(et0 + noise.et0_std_per_lead_mm * scale * gauss(et0), min=0.0)
    rainy = rain > 0
    noisy = torch.abs(rain + noise.rain_std_per_lead_mm * scale * gauss(rain))
    rain_f = torch.where(rainy, noisy, torch.zeros_like(rain))
    rain_f = torch.where(rain_f < noise.rain_zero_below_mm, torch.zeros_like(rain_f), rain_f)
    kc_f = tavg_f = None
    if kc is not None:
        k = _window(kc, int(start), int(horizon))
        kc_f = torch.clamp(k + noise.kc_std_per_lead * scale * gauss(k), min=0.0)
    if tavg_c is not None:
        t = _window(tavg_c, int(start), int(horizon))
        tavg_f = t + noise.tavg_std_per_lead_c * scale * gauss(t)
    return Forecast(rain_f, et0_f, kc_f, tavg_f, lead)
