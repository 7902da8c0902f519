"""Noise settings of the weather the agents and schedulers see, importable without torch.

:class:`ObservationNoise` is the noise of the day's observed weather
(:func:`scmarl.weather.sampler.observe`) and :class:`ForecastNoise` the per-lead noise of the
forecasts (:func:`scmarl.weather.forecast.forecast_weather`); see docs/model.md.
"""

from __future__ import annotations

from dataclasses import dataclass

from scmarl.physics.units import MM_PER_M
from scmarl.settings.checks import require_numbers

#: Accepted missing-value policies of the weather readers: ``"refuse"`` (default) raises,
#: ``"fill"`` interpolates temperature and ET0 linearly, sets rain to zero, records and warns
#: (:mod:`scmarl.weather.series`, which re-exports both; here for the torch-free parsers).
MISSING_POLICIES = ("refuse", "fill")
#: The default missing-value policy.
DEFAULT_MISSING_POLICY = "refuse"
#: Relative std of the observed ET0 (project default; the paper does not print it).
DEFAULT_OBS_ET0_RELATIVE_STD = 0.10
#: Absolute std of the observed Kc (project default).
DEFAULT_OBS_KC_STD = 0.02
#: Relative std of the observed rain (project default).
DEFAULT_OBS_RAIN_RELATIVE_STD = 0.10
#: ET0 forecast noise std per lead step [m/s] (group's code).
FORECAST_ET0_STD_PER_LEAD_M_S = 0.02e-9
#: The same in mm/day.
FORECAST_ET0_STD_PER_LEAD_MM = FORECAST_ET0_STD_PER_LEAD_M_S * MM_PER_M * 86400.0
#: Rain forecast noise std per lead step on rainy days [mm] (group's code).
FORECAST_RAIN_STD_PER_LEAD_MM = 1.0 / 14.0
#: Forecast rain below this is set to 0 [mm] (group's code).
FORECAST_RAIN_ZERO_BELOW_MM = 0.5
#: Kc forecast noise std per lead step (default: none).
FORECAST_KC_STD_PER_LEAD = 0.0
#: Temperature forecast noise std per lead step [°C] (default: none).
FORECAST_TAVG_STD_PER_LEAD_C = 0.0
#: Default horizon [days] (paper §6.3.4: 14-day prediction horizon).
DEFAULT_FORECAST_HORIZON = 14


@dataclass(frozen=True)
class ObservationNoise:
    """Size of the agents' observation noise (see the module docstring).

    Attributes:
        et0_relative_std: relative std of observed ET0.
        kc_std: absolute std of observed Kc.
        rain_relative_std: relative std of observed rain.
        enabled: if false the observations equal the truth.

    Examples:
        >>> ObservationNoise.off().enabled
        False
    """

    et0_relative_std: float = DEFAULT_OBS_ET0_RELATIVE_STD
    kc_std: float = DEFAULT_OBS_KC_STD
    rain_relative_std: float = DEFAULT_OBS_RAIN_RELATIVE_STD
    enabled: bool = True

    def __post_init__(self) -> None:
        require_numbers(self, ("et0_relative_std", "kc_std", "rain_relative_std"))

    @classmethod
    def off(cls) -> ObservationNoise:
        """No observation noise."""
        return cls(enabled=False)


@dataclass(frozen=True)
class ForecastNoise:
    """Per-lead noise sizes of :func:`forecast_weather`; std at lead i is (i + 1) × the value.

    Attributes:
        et0_std_per_lead_mm: ET0 [mm/day].
        rain_std_per_lead_mm: rain on rainy days [mm].
        rain_zero_below_mm: forecast rain below this becomes 0 [mm].
        kc_std_per_lead: Kc.
        tavg_std_per_lead_c: temperature [°C].
    """

    et0_std_per_lead_mm: float = FORECAST_ET0_STD_PER_LEAD_MM
    rain_std_per_lead_mm: float = FORECAST_RAIN_STD_PER_LEAD_MM
    rain_zero_below_mm: float = FORECAST_RAIN_ZERO_BELOW_MM
    kc_std_per_lead: float = FORECAST_KC_STD_PER_LEAD
    tavg_std_per_lead_c: float = FORECAST_TAVG_STD_PER_LEAD_C

    def __post_init__(self) -> None:
        require_numbers(self, self.__dataclass_fields__)
