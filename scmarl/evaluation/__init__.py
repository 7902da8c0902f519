"""Season-long closed-loop evaluation: actual field, runner, metrics and outputs
(docs/evaluation.md)."""

from scmarl.evaluation.actual_field import (
    DEFAULT_MODEL_NOISE_STD,
    ActualField,
    ActualFieldConfig,
)
from scmarl.evaluation.metrics import BandCounts, season_metrics, summarize
from scmarl.evaluation.outputs import plot_seasons, write_outputs
from scmarl.evaluation.season import (
    DEFAULT_SEASON_END,
    DEFAULT_SEASON_START,
    DEFAULT_STATION,
    DEFAULT_YEAR,
    SeasonConfig,
    SeasonResult,
    SeasonRunner,
    load_evaluation_weather,
    scaled_heads,
    theta_offset_heads,
)

__all__ = [
    "DEFAULT_MODEL_NOISE_STD",
    "DEFAULT_SEASON_END",
    "DEFAULT_SEASON_START",
    "DEFAULT_STATION",
    "DEFAULT_YEAR",
    "ActualField",
    "ActualFieldConfig",
    "BandCounts",
    "SeasonConfig",
    "SeasonResult",
    "SeasonRunner",
    "load_evaluation_weather",
    "plot_seasons",
    "scaled_heads",
    "season_metrics",
    "summarize",
    "theta_offset_heads",
    "write_outputs",
]
