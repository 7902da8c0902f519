"""Crop: growing-degree days, Kc(g), rooting/canopy schedules, predicted yield and IWUE.

No TorchRL dependency. See :mod:`scmarl.crop.kc`, :mod:`scmarl.settings.crop` and
:mod:`scmarl.crop.yield_model`.
"""

from scmarl.crop.kc import (
    DEFAULT_CROP,
    SOFT_SPRING_WHEAT,
    KcPolynomial,
    crop_coefficient,
    cumulative_gdd,
    daily_gdd,
    series_kc,
)
from scmarl.crop.yield_model import (
    SeasonYield,
    field_mean,
    iwue_paper,
    iwue_physical,
    predicted_yield,
    season_yield,
    seasonal_crop_et,
)
from scmarl.settings.crop import DEFAULT_CROP_SCHEDULE, CropSchedule, SeasonalRamp

__all__ = [
    "DEFAULT_CROP",
    "DEFAULT_CROP_SCHEDULE",
    "SOFT_SPRING_WHEAT",
    "CropSchedule",
    "KcPolynomial",
    "SeasonYield",
    "SeasonalRamp",
    "crop_coefficient",
    "cumulative_gdd",
    "daily_gdd",
    "field_mean",
    "iwue_paper",
    "iwue_physical",
    "predicted_yield",
    "season_yield",
    "seasonal_crop_et",
    "series_kc",
]
