"""Settings of ``scmarl advise``: today's irrigation for a real field (:class:`AdviceConfig`),
without torch. The advisor is :class:`scmarl.advice.advisor.Advisor`
(docs/tutorials/your_field_every_morning.md).

The estimator, the sensor, the solver, the crop schedule and the initial estimate are those of
the season-long evaluation (:class:`~scmarl.settings.season.SeasonConfig`), so that advising a
season day by day gives the evaluation's schedule on the same inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from scmarl.settings.checks import require_integers
from scmarl.settings.control import DEFAULT_HORIZON
from scmarl.settings.season import SeasonConfig

#: Days of the θ_RZ projection shown with the advice (the issue's "next 14 days").
DEFAULT_PROJECTION_DAYS = 14
#: Without a forecast, the projection assumes no rain and the mean ET0 of this many last
#: observed days (a persistence forecast).
DEFAULT_PERSISTENCE_DAYS = 7
#: Largest amount of a zone's irrigation-log entry [mm/day] accepted as plausible.
MAX_LOGGED_IRRIGATION_MM = 200.0


def _default_season() -> SeasonConfig:
    return SeasonConfig(progress=False)


@dataclass(frozen=True)
class AdviceConfig:
    """Settings of the daily advice.

    Attributes:
        season: the estimator, sensor, solver, crop schedule and initial estimate, and the
            season's first day ``season.start`` (the EKF starts there from the initial
            estimate); the evaluation's :class:`~scmarl.settings.season.SeasonConfig`.
        projection_days: days of the θ_RZ projection from today.
        persistence_days: last observed days whose mean ET0 the projection uses when no
            forecast covers a day.
        forecast_horizon: days of forecast given to schedulers that plan ahead (the MPC
            schedulers); they need a forecast file.
    """

    season: SeasonConfig = field(default_factory=_default_season)
    projection_days: int = DEFAULT_PROJECTION_DAYS
    persistence_days: int = DEFAULT_PERSISTENCE_DAYS
    forecast_horizon: int = DEFAULT_HORIZON

    def __post_init__(self) -> None:
        if not isinstance(self.season, SeasonConfig):
            raise ValueError(f"AdviceConfig.season must be a SeasonConfig, got {self.season!r}")
        if self.season.estimator != "ekf":
            raise ValueError(
                "AdviceConfig.season.estimator must be 'ekf': a real field has no true state "
                f"and needs its sensors, got {self.season.estimator!r}"
            )
        require_integers(self, ("projection_days", "persistence_days", "forecast_horizon"))


def check_logged_amount(value: float, where: str) -> float:
    """An irrigation-log amount [mm]: finite, ``>= 0`` and at most
    :data:`MAX_LOGGED_IRRIGATION_MM`.

    Examples:
        >>> check_logged_amount(12.5, "log.csv, line 2")
        12.5
        >>> check_logged_amount(-1.0, "log.csv, line 2")
        Traceback (most recent call last):
        ...
        ValueError: log.csv, line 2: an irrigation amount must be between 0 and 200 mm, got -1
    """
    if not (math.isfinite(value) and 0.0 <= value <= MAX_LOGGED_IRRIGATION_MM):
        raise ValueError(
            f"{where}: an irrigation amount must be between 0 and "
            f"{MAX_LOGGED_IRRIGATION_MM:g} mm, got {value:g}"
        )
    return float(value)
