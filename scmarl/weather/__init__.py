"""Daily weather: series and readers, station seasons, generator, training sampler, forecasts.

No TorchRL dependency. Main entry points:

* :class:`WeatherSeries`, :func:`read_acis_csv`, :func:`read_tidy_csv`, :func:`read_weather_csv`;
* :func:`load_season`, :func:`training_seasons`, :func:`evaluation_seasons`,
  :func:`held_out_seasons`, :func:`find_weather_dir`;
* :class:`WeatherGenerator` with :data:`LETHBRIDGE_GENERATOR_PARAMS`;
* :class:`TrainingWeatherSampler`: ``sampler.sample(batch_size, generator)`` gives a
  :class:`WeatherBatch`;
* :func:`forecast_weather`.
"""

from scmarl.settings.weather import ForecastNoise, ObservationNoise
from scmarl.weather.forecast import Forecast, forecast_weather
from scmarl.weather.generator import GeneratedSeasons, WeatherGenerator, fit_weather_generator
from scmarl.weather.generator_params import WeatherGeneratorParams
from scmarl.weather.lethbridge_generator_params import LETHBRIDGE_GENERATOR_PARAMS
from scmarl.weather.readers import read_acis_csv, read_tidy_csv, read_weather_csv
from scmarl.weather.sampler import SamplerConfig, TrainingWeatherSampler, WeatherBatch
from scmarl.weather.seasons import (
    EVALUATION_SEASONS,
    HELD_OUT_SEASONS,
    TRAINING_SEASONS,
    evaluation_seasons,
    find_weather_dir,
    held_out_seasons,
    load_season,
    load_seasons,
    season_role,
    training_seasons,
)
from scmarl.weather.series import (
    MM_PER_DAY_TO_M_PER_S,
    MissingValueWarning,
    WeatherSeries,
    WeatherTensors,
)

__all__ = [
    "EVALUATION_SEASONS",
    "HELD_OUT_SEASONS",
    "LETHBRIDGE_GENERATOR_PARAMS",
    "MM_PER_DAY_TO_M_PER_S",
    "TRAINING_SEASONS",
    "Forecast",
    "ForecastNoise",
    "GeneratedSeasons",
    "MissingValueWarning",
    "ObservationNoise",
    "SamplerConfig",
    "TrainingWeatherSampler",
    "WeatherBatch",
    "WeatherGenerator",
    "WeatherGeneratorParams",
    "WeatherSeries",
    "WeatherTensors",
    "evaluation_seasons",
    "find_weather_dir",
    "fit_weather_generator",
    "forecast_weather",
    "held_out_seasons",
    "load_season",
    "load_seasons",
    "read_acis_csv",
    "read_tidy_csv",
    "read_weather_csv",
    "season_role",
    "training_seasons",
]
