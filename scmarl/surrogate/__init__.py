"""Per-zone LSTM surrogate of root-zone moisture (paper §6.3.4), the model of a per-zone MPC.

:class:`FieldSurrogate` stacks one LSTM per zone; :func:`generate_surrogate_data` simulates the
zones under random irrigation with the Richards solver; :func:`train_surrogate` trains and
evaluates (``scmarl surrogate train``). The names are served lazily on first access (PEP 562),
so ``import scmarl.surrogate.cli`` (``scmarl --help``) does not import torch.
"""

#: Names served lazily, by module (all import torch).
_LAZY = {
    "scmarl.surrogate.data": ("SurrogateData", "generate_surrogate_data", "generated_seasons"),
    "scmarl.surrogate.model": (
        "SURROGATE_FEATURES",
        "FieldSurrogate",
        "SurrogateConfig",
        "pad_past",
    ),
    "scmarl.surrogate.train": (
        "SURROGATE_HELD_OUT_SEASONS",
        "SurrogateTrainResult",
        "evaluate_surrogate",
        "fit_surrogate",
        "format_metrics_table",
        "sample_windows",
        "train_surrogate",
    ),
}


def __getattr__(name: str):
    for module, names in _LAZY.items():
        if name in names:
            import importlib

            return getattr(importlib.import_module(module), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
