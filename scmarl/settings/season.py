"""Settings of the season-long closed-loop evaluation (:class:`SeasonConfig`), without torch.

The runner is :class:`scmarl.evaluation.season.SeasonRunner` and the true field
:class:`scmarl.evaluation.actual_field.ActualField` (paper §6.1.2; docs/evaluation.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from scmarl.settings.checks import require_numbers
from scmarl.settings.crop import DEFAULT_CROP_SCHEDULE, CropSchedule
from scmarl.settings.estimation import EKFConfig, SensorConfig
from scmarl.settings.solver import MAX_HEAD_NOISE_STD, SolverConfig
from scmarl.settings.weather import ForecastNoise, ObservationNoise

#: Default station and season of the evaluation (paper §6.1.2: Lethbridge CDA, 2022).
DEFAULT_STATION = "lethbridge_cda"
DEFAULT_YEAR = 2022
#: First and last evaluation day (month, day), inclusive (paper §6.1.2).
DEFAULT_SEASON_START = (5, 15)
DEFAULT_SEASON_END = (9, 4)
#: Estimators of :class:`SeasonConfig`.
ESTIMATORS = ("ekf", "open_loop", "perfect")
DEFAULT_ESTIMATOR = "ekf"
#: Initial-estimate rules: ``"scaled"`` (factor × true heads, as the group's code starts),
#: ``"theta_offset"`` (θ + offset at every node), ``"truth"``.
INITIAL_ESTIMATES = ("scaled", "theta_offset", "truth")
DEFAULT_INITIAL_ESTIMATE = "scaled"
#: Factor on the true heads of the ``"scaled"`` initial estimate (group's code: 1.05).
DEFAULT_INITIAL_HEAD_FACTOR = 1.05
#: θ offset of the ``"theta_offset"`` initial estimate.
DEFAULT_INITIAL_THETA_OFFSET = 0.04
#: Which weather drives the estimator's model: ``"observed"`` (noisy, default) or ``"true"``.
MODEL_WEATHER = ("observed", "true")
DEFAULT_MODEL_WEATHER = "observed"
#: Model-noise std on the heads of the actual field, per node per day [m] (paper §6.1.2).
DEFAULT_MODEL_NOISE_STD = 0.0007


@dataclass(frozen=True)
class ActualFieldConfig:
    """Settings of :class:`~scmarl.evaluation.actual_field.ActualField`.

    Attributes:
        noise_std: head noise std per node per day [m]; 0 switches the noise off.
    """

    noise_std: float = DEFAULT_MODEL_NOISE_STD

    def __post_init__(self) -> None:
        why = "the solver's range of heads, docs/reliability.md"
        require_numbers(self, ("noise_std",), high=MAX_HEAD_NOISE_STD, why=why)


@dataclass(frozen=True)
class SeasonConfig:
    """Settings of a season-long evaluation.

    Attributes:
        start: first day (month, day) in the weather series' year.
        end: last day (month, day), inclusive.
        n_days: if set, the season is ``n_days`` long from ``start`` (overrides ``end``).
        estimator: one of :data:`ESTIMATORS`.
        ekf: EKF covariances and clipping.
        sensor: sensor depth and noise.
        actual: actual-field model noise.
        weather_noise: noise of the scheduler's weather observation.
        model_weather: weather driving the estimator's model, one of :data:`MODEL_WEATHER`.
        initial_estimate: rule of :data:`INITIAL_ESTIMATES` (overridden by ``run(...,
            initial_estimate=...)``).
        initial_head_factor: factor of the ``"scaled"`` rule.
        initial_theta_offset: offset of the ``"theta_offset"`` rule.
        forecast_horizon: days of forecast given to the scheduler (``None``: no forecast);
            shortened near the end of the weather series.
        forecast_noise: forecast noise sizes (default :class:`ForecastNoise`).
        crop_schedule: rooting depth and canopy fraction over the season.
        solver: numerical settings of the Richards solver (actual field and model).
        progress: show a tqdm progress bar.
    """

    start: tuple[int, int] = DEFAULT_SEASON_START
    end: tuple[int, int] = DEFAULT_SEASON_END
    n_days: int | None = None
    estimator: str = DEFAULT_ESTIMATOR
    ekf: EKFConfig = field(default_factory=EKFConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    actual: ActualFieldConfig = field(default_factory=ActualFieldConfig)
    weather_noise: ObservationNoise = field(default_factory=ObservationNoise)
    model_weather: str = DEFAULT_MODEL_WEATHER
    initial_estimate: str = DEFAULT_INITIAL_ESTIMATE
    initial_head_factor: float = DEFAULT_INITIAL_HEAD_FACTOR
    initial_theta_offset: float = DEFAULT_INITIAL_THETA_OFFSET
    forecast_horizon: int | None = None
    forecast_noise: ForecastNoise | None = None
    crop_schedule: CropSchedule = DEFAULT_CROP_SCHEDULE
    solver: SolverConfig = field(default_factory=SolverConfig)
    progress: bool = True

    def __post_init__(self) -> None:
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        if self.model_weather not in MODEL_WEATHER:
            raise ValueError(f"model_weather must be one of {MODEL_WEATHER}")
        if self.initial_estimate not in INITIAL_ESTIMATES:
            raise ValueError(f"initial_estimate must be one of {INITIAL_ESTIMATES}")
        if not (math.isfinite(self.initial_head_factor) and self.initial_head_factor > 0):
            raise ValueError("initial_head_factor must be > 0")
        if not (math.isfinite(self.initial_theta_offset) and abs(self.initial_theta_offset) < 1):
            raise ValueError(
                "initial_theta_offset must be a finite number in (-1, 1) (θ is a volume "
                f"fraction), got {self.initial_theta_offset}"
            )
        if self.n_days is not None and int(self.n_days) < 1:
            raise ValueError(f"n_days must be None or >= 1, got {self.n_days}")
        if self.forecast_horizon is not None and int(self.forecast_horizon) < 1:
            raise ValueError("forecast_horizon must be None or >= 1")
