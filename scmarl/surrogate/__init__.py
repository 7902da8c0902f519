"""Per-zone LSTM surrogate of root-zone moisture (paper §6.3.4), the model of a per-zone MPC.

:class:`FieldSurrogate` stacks one LSTM per zone; :func:`generate_surrogate_data` simulates the
zones under random irrigation with the Richards solver; :func:`train_surrogate` trains and
evaluates (``scmarl surrogate train``).
"""

from scmarl.surrogate.data import SurrogateData, generate_surrogate_data, generated_seasons
from scmarl.surrogate.model import (
    SURROGATE_FEATURES,
    FieldSurrogate,
    SurrogateConfig,
    pad_past,
)
from scmarl.surrogate.train import (
    SURROGATE_HELD_OUT_SEASONS,
    SurrogateTrainResult,
    evaluate_surrogate,
    fit_surrogate,
    format_metrics_table,
    sample_windows,
    train_surrogate,
)

__all__ = [
    "SURROGATE_FEATURES",
    "SURROGATE_HELD_OUT_SEASONS",
    "FieldSurrogate",
    "SurrogateConfig",
    "SurrogateData",
    "SurrogateTrainResult",
    "evaluate_surrogate",
    "fit_surrogate",
    "format_metrics_table",
    "generate_surrogate_data",
    "generated_seasons",
    "pad_past",
    "sample_windows",
    "train_surrogate",
]
