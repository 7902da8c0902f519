"""Weather sources for :class:`~scmarl.envs.irrigation.IrrigationEnv`.

A weather source is anything with ``sample(batch_size, generator) -> WeatherBatch`` (the
:class:`WeatherSource` protocol), returning ``[batch_size, n_days + 1]`` tensors of true and
observed weather. Two are provided:

* :class:`~scmarl.weather.sampler.TrainingWeatherSampler` (the environment's default): random
  training windows with noisy observations (paper §5.1);
* :class:`FixedWeatherSource`: one fixed weather window (e.g. an evaluation season) returned
  for every field and every episode, for evaluation.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch
from torch import Tensor

from scmarl.crop.kc import DEFAULT_CROP, KcPolynomial, crop_coefficient
from scmarl.settings.crop import DEFAULT_CROP_SCHEDULE, CropSchedule
from scmarl.settings.weather import ObservationNoise
from scmarl.weather.sampler import WeatherBatch, observe
from scmarl.weather.series import WeatherSeries

#: Season index reported by a :class:`FixedWeatherSource` (no sampler season behind it).
FIXED_SEASON = -2


@runtime_checkable
class WeatherSource(Protocol):
    """What :class:`~scmarl.envs.irrigation.IrrigationEnv` needs from a weather source."""

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> WeatherBatch:
        """Return ``batch_size`` windows of ``[batch_size, n_days + 1]`` tensors."""
        ...


def weather_columns(source: WeatherSource) -> int | None:
    """Number of daily columns a source returns (``window_days + 1``), if it can tell."""
    if isinstance(source, FixedWeatherSource):
        return source.n_columns
    config = getattr(source, "config", None)
    window = getattr(config, "window_days", None)
    return None if window is None else int(window) + 1


class FixedWeatherSource:
    """The same weather window for every field and episode (evaluation).

    Args:
        weather: a :class:`~scmarl.weather.sampler.WeatherBatch` with one row (repeated for
            every field) or exactly as many rows as the batch that will be asked for.

    Examples:
        >>> src = FixedWeatherSource.from_arrays(rain_mm=[0.0, 5.0, 0.0], et0_mm=[4.0, 5.0, 6.0],
        ...                                      kc=[1.0, 1.0, 1.1])
        >>> b = src.sample(4)
        >>> b.rain_mm.shape, src.n_columns
        (torch.Size([4, 3]), 3)
    """

    def __init__(self, weather: WeatherBatch):
        if not isinstance(weather, WeatherBatch):
            raise ValueError(f"weather must be a WeatherBatch, got {type(weather).__name__}")
        if weather.rain_mm.dim() != 2 or weather.rain_mm.shape[1] < 2:
            raise ValueError(
                "weather tensors must be [rows, n_days + 1] with at least 2 columns; got "
                f"{tuple(weather.rain_mm.shape)}"
            )
        self.weather = weather

    @property
    def n_columns(self) -> int:
        """Daily columns of the window (episode days + 1)."""
        return int(self.weather.rain_mm.shape[1])

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> WeatherBatch:
        """Return the fixed window for ``batch_size`` fields (the generator is unused)."""
        rows = int(self.weather.rain_mm.shape[0])
        if rows == batch_size:
            return self.weather
        if rows != 1:
            raise ValueError(
                f"this FixedWeatherSource holds {rows} rows; it can serve 1 or {rows} fields, "
                f"not {batch_size}"
            )
        return WeatherBatch(
            *[t.expand(batch_size, *t.shape[1:]) for t in self.weather]  # type: ignore[arg-type]
        )

    @classmethod
    def from_arrays(
        cls,
        rain_mm,
        et0_mm,
        kc,
        *,
        rooting_depth_m=0.5,
        canopy_fraction=1.0,
        obs_rain_mm=None,
        obs_et0_mm=None,
        obs_kc=None,
        dtype: torch.dtype = torch.float64,
    ) -> FixedWeatherSource:
        """Build from per-day sequences (``[n_days + 1]`` or ``[rows, n_days + 1]``).

        The observed values default to the truth (no observation noise).
        """

        def row(x, like=None) -> Tensor:
            t = torch.as_tensor(x, dtype=dtype)
            if like is not None:
                t = t.expand_as(like) if t.dim() < like.dim() else t
            return t.unsqueeze(0) if t.dim() == 1 else t

        rain, et0, kcs = row(rain_mm), row(et0_mm), row(kc)
        shape = torch.broadcast_shapes(rain.shape, et0.shape, kcs.shape)
        rain, et0, kcs = (t.expand(shape).clone() for t in (rain, et0, kcs))
        zeros = torch.zeros(shape, dtype=dtype)
        return cls(
            WeatherBatch(
                rain_mm=rain,
                et0_mm=et0,
                kc=kcs,
                rooting_depth_m=(zeros + torch.as_tensor(rooting_depth_m, dtype=dtype)),
                canopy_fraction=(zeros + torch.as_tensor(canopy_fraction, dtype=dtype)),
                tavg_c=zeros.clone(),
                day_of_year=torch.zeros(shape, dtype=torch.int64),
                obs_rain_mm=rain if obs_rain_mm is None else row(obs_rain_mm).expand(shape),
                obs_et0_mm=et0 if obs_et0_mm is None else row(obs_et0_mm).expand(shape),
                obs_kc=kcs if obs_kc is None else row(obs_kc).expand(shape),
                season=torch.full((shape[0],), FIXED_SEASON, dtype=torch.int64),
                start_index=torch.zeros(shape[0], dtype=torch.int64),
            )
        )

    @classmethod
    def from_series(
        cls,
        series: WeatherSeries,
        *,
        start: int = 0,
        days: int | None = None,
        crop: KcPolynomial = DEFAULT_CROP,
        schedule: CropSchedule = DEFAULT_CROP_SCHEDULE,
        noise: ObservationNoise | None = None,
        generator: torch.Generator | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> FixedWeatherSource:
        """A window of a season: ``days`` episode days from index ``start`` (plus one day).

        Kc accumulates growing-degree days from the series' first day (a stored season starts
        on 1 May, the GDD start), so pass the whole season and choose the window with ``start``.
        ``noise`` (default: none) draws the observed weather once, with ``generator``.
        """
        t = series.to_tensors()
        n = len(series)
        days = n - start - 1 if days is None else int(days)
        if start < 0 or days < 1 or start + days + 1 > n:
            raise ValueError(
                f"window start={start}, days={days} (+1 look-ahead day) does not fit a series of "
                f"{n} days"
            )
        sl = slice(start, start + days + 1)
        tavg = t.tavg_c.to(torch.float64)
        kc = crop_coefficient(tavg, crop)[sl]
        rain = t.precip_mm.to(torch.float64)[sl]
        et0 = t.et0_mm.to(torch.float64)[sl]
        doy = torch.as_tensor(series.day_of_year)[sl]
        noise = noise or ObservationNoise.off()
        o_rain, o_et0, o_kc = observe(rain[None], et0[None], kc[None], noise, generator)
        to = {"dtype": dtype}
        return cls(
            WeatherBatch(
                rain_mm=rain[None].to(**to),
                et0_mm=et0[None].to(**to),
                kc=kc[None].to(**to),
                rooting_depth_m=schedule.rooting_depth(doy)[None].to(**to),
                canopy_fraction=schedule.canopy(doy)[None].to(**to),
                tavg_c=tavg[sl][None].to(**to),
                day_of_year=doy[None],
                obs_rain_mm=o_rain.to(**to),
                obs_et0_mm=o_et0.to(**to),
                obs_kc=o_kc.to(**to),
                season=torch.full((1,), FIXED_SEASON, dtype=torch.int64),
                start_index=torch.full((1,), start, dtype=torch.int64),
            )
        )
