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
#: Largest noise sizes accepted (project bounds, docs/reliability.md). Beyond them the noisy
#: weather is no longer an observation or forecast of the true one, and its ET and rain leave
#: what the solver is validated for (ET0 ≤ 20 mm/day, 500-mm storms): ``--forecast-noise.et0-std
#: -per-lead-mm 1e6`` and ``--weather-noise.kc-std 1e6`` ended in a solver failure. At these
#: bounds a 14-day forecast season and a full EKF season run.
MAX_OBS_RELATIVE_STD = 10.0
#: Largest std of the observed Kc (Kc itself lies in [0, 1.2]).
MAX_OBS_KC_STD = 1.0
#: Largest ET0 forecast std per lead [mm/day] (14 mm/day at lead 14; the default is 0.0017).
MAX_FORECAST_ET0_STD_PER_LEAD_MM = 1.0
#: Largest rain forecast std per lead on rainy days [mm] (140 mm at lead 14).
MAX_FORECAST_RAIN_STD_PER_LEAD_MM = 10.0
#: Largest Kc forecast std per lead (1.4 at lead 14).
MAX_FORECAST_KC_STD_PER_LEAD = 0.1
#: Largest temperature forecast std per lead [°C].
MAX_FORECAST_TAVG_STD_PER_LEAD_C = 10.0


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
        bound = "the largest accepted noise, docs/reliability.md"
        require_numbers(
            self, ("et0_relative_std", "rain_relative_std"), high=MAX_OBS_RELATIVE_STD, why=bound
        )
        require_numbers(self, ("kc_std",), high=MAX_OBS_KC_STD, why=bound)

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
        bounds = {
            "et0_std_per_lead_mm": MAX_FORECAST_ET0_STD_PER_LEAD_MM,
            "rain_std_per_lead_mm": MAX_FORECAST_RAIN_STD_PER_LEAD_MM,
            "kc_std_per_lead": MAX_FORECAST_KC_STD_PER_LEAD,
            "tavg_std_per_lead_c": MAX_FORECAST_TAVG_STD_PER_LEAD_C,
        }
        for name, high in bounds.items():
            require_numbers(self, (name,), high=high, why="the largest accepted forecast noise")
