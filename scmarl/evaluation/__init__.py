"""Season-long closed-loop evaluation: actual field, runner, metrics and outputs
(docs/evaluation.md).

The names are served lazily on first access (PEP 562), so importing a light submodule
(:mod:`scmarl.evaluation.parsers`, used by ``scmarl --help``) does not import torch.
"""

#: Names served lazily, by module.
_LAZY = {
    "scmarl.evaluation.actual_field": (
        "DEFAULT_MODEL_NOISE_STD",
        "ActualField",
        "ActualFieldConfig",
    ),
    "scmarl.evaluation.metrics": ("BandCounts", "season_metrics", "summarize"),
    "scmarl.evaluation.outputs": ("plot_seasons", "write_outputs"),
    "scmarl.evaluation.season": (
        "DEFAULT_SEASON_END",
        "DEFAULT_SEASON_START",
        "DEFAULT_STATION",
        "DEFAULT_YEAR",
        "SeasonConfig",
        "SeasonResult",
        "SeasonRunner",
        "load_evaluation_weather",
        "scaled_heads",
        "theta_offset_heads",
    ),
}


def __getattr__(name: str):
    for module, names in _LAZY.items():
        if name in names:
            import importlib

            return getattr(importlib.import_module(module), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
