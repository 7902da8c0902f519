"""Settings of the θ_RZ surrogate (:class:`SurrogateConfig`), importable without torch.

The model is :class:`scmarl.surrogate.model.FieldSurrogate` and its training
:func:`scmarl.surrogate.train.train_surrogate` (paper Appendix A; docs/model.md).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import TYPE_CHECKING

from scmarl.devices import DEVICE_CHOICES, DEVICE_PATTERN
from scmarl.settings.checks import require_numbers

if TYPE_CHECKING:
    import torch

#: Look-back window length L [days] (paper Appendix A: 5).
DEFAULT_LOOKBACK = 5
#: LSTM hidden units per layer (group's code: 400).
DEFAULT_HIDDEN = 400
#: LSTM layers (group's code: 2).
DEFAULT_LAYERS = 2
#: Add a linear path from the window's last day to the increment (speeds up training).
DEFAULT_LINEAR_SKIP = True
#: Training epochs.
DEFAULT_EPOCHS = 3
#: Adam learning rate (decayed by a cosine schedule to :data:`DEFAULT_LR_FINAL_FRACTION` of it).
DEFAULT_LR = 2e-3
#: Final learning rate as a fraction of the initial one.
DEFAULT_LR_FINAL_FRACTION = 0.05
#: Mini-batch size (training samples, each holding every zone).
DEFAULT_BATCH_SIZE = 64
#: Days unrolled open loop in the training loss after the one-step epochs.
DEFAULT_UNROLL_DAYS = 3
#: Leading epochs trained with the plain one-step loss.
DEFAULT_ONE_STEP_EPOCHS = 1
#: Random irrigation trajectories simulated per training-role season.
DEFAULT_TRAJECTORIES = 12
#: Random irrigation trajectories per held-out season (evaluation).
DEFAULT_EVAL_TRAJECTORIES = 8
#: Solver steps per day of the data generation (the solver's default).
DEFAULT_DATA_STEPS_PER_DAY = 48
#: First and last simulated day (month, day) of every season, inclusive (the paper's evaluation
#: window, §6.1.2).
DEFAULT_DATA_START = (5, 15)
DEFAULT_DATA_END = (9, 4)
#: Training-role seasons of these years are the validation set (early stopping / model choice).
DEFAULT_VALIDATION_YEARS = (2021,)
#: Stride between the start days of the validation open-loop rollouts [days].
DEFAULT_VALIDATION_STRIDE = 7
#: Weather sources: ``"auto"`` (station seasons when the data folder exists, else generated),
#: ``"stations"`` or ``"generated"``.
WEATHER_SOURCES = ("auto", "stations", "generated")
DEFAULT_WEATHER_SOURCE = "auto"
#: Open-loop horizon of the reported metrics [days].
DEFAULT_HORIZON = 14
#: Generated seasons standing in for the station seasons when the data folder is absent
#: (training, validation, held-out).
DEFAULT_GENERATED_SEASONS = (18, 2, 5)
#: Gradient-norm clipping of the training step.
DEFAULT_GRAD_CLIP = 1.0
#: Seed of the data generation, initialisation and mini-batch order.
DEFAULT_SEED = 0
#: Seed offset of the held-out trajectories (so they differ from any training draw).
HELD_OUT_SEED_OFFSET = 10_000
#: Device and floating dtype of training (the saved model can be cast with ``.double()``).
DEFAULT_DEVICE = "cpu"
DEFAULT_DTYPE = "float32"
#: Floating dtypes of training (names of torch dtypes).
DTYPES = ("float32", "float64")
#: Default output folder of ``scmarl surrogate train``.
DEFAULT_OUT_DIR = "runs/surrogate"


@dataclass(frozen=True)
class SurrogateConfig:
    """Architecture, data and training settings of the surrogate.

    Attributes:
        lookback: look-back window length L [days].
        hidden: LSTM hidden units per layer.
        layers: LSTM layers.
        linear_skip: add a linear map of the window's last (scaled) day to the LSTM's increment.
        epochs: training epochs (passes over the training windows).
        lr: initial Adam learning rate.
        lr_final_fraction: final learning rate of the cosine schedule, relative to ``lr``.
        batch_size: mini-batch size (samples; each holds every zone).
        unroll_days: days unrolled open loop in the training loss after the one-step epochs.
        one_step_epochs: leading epochs trained with the one-step loss.
        grad_clip: gradient-norm clipping threshold.
        trajectories: random irrigation trajectories per training-role season.
        eval_trajectories: random irrigation trajectories per held-out season.
        steps_per_day: solver steps per day in the data generation.
        data_start: first simulated day (month, day) of each season.
        data_end: last simulated day (month, day) of each season, inclusive.
        validation_years: training-role seasons of these years form the validation set.
        validation_stride: days between validation open-loop start days.
        weather: one of :data:`WEATHER_SOURCES`.
        horizon: open-loop horizon of the metrics [days].
        generated_seasons: (training, validation, held-out) generated seasons used when no
            weather data folder exists.
        seed: seed of data generation, initialisation and mini-batch order.
        device: training device.
        dtype: training dtype, ``"float32"`` or ``"float64"``.
        progress: show tqdm progress bars.
    """

    lookback: int = DEFAULT_LOOKBACK
    hidden: int = DEFAULT_HIDDEN
    layers: int = DEFAULT_LAYERS
    linear_skip: bool = DEFAULT_LINEAR_SKIP
    epochs: int = DEFAULT_EPOCHS
    lr: float = DEFAULT_LR
    lr_final_fraction: float = DEFAULT_LR_FINAL_FRACTION
    batch_size: int = DEFAULT_BATCH_SIZE
    unroll_days: int = DEFAULT_UNROLL_DAYS
    one_step_epochs: int = DEFAULT_ONE_STEP_EPOCHS
    grad_clip: float = DEFAULT_GRAD_CLIP
    trajectories: int = DEFAULT_TRAJECTORIES
    eval_trajectories: int = DEFAULT_EVAL_TRAJECTORIES
    steps_per_day: int = DEFAULT_DATA_STEPS_PER_DAY
    data_start: tuple[int, int] = DEFAULT_DATA_START
    data_end: tuple[int, int] = DEFAULT_DATA_END
    validation_years: tuple[int, ...] = DEFAULT_VALIDATION_YEARS
    validation_stride: int = DEFAULT_VALIDATION_STRIDE
    weather: str = DEFAULT_WEATHER_SOURCE
    horizon: int = DEFAULT_HORIZON
    generated_seasons: tuple[int, int, int] = DEFAULT_GENERATED_SEASONS
    seed: int = DEFAULT_SEED
    device: str = DEFAULT_DEVICE
    dtype: str = DEFAULT_DTYPE
    progress: bool = True

    def __post_init__(self) -> None:
        for name in (
            "lookback",
            "hidden",
            "layers",
            "epochs",
            "batch_size",
            "unroll_days",
            "trajectories",
            "eval_trajectories",
            "steps_per_day",
            "horizon",
            "validation_stride",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"SurrogateConfig.{name} must be a positive integer, got {v!r}")
        if self.lookback < 2:
            raise ValueError(f"SurrogateConfig.lookback must be >= 2, got {self.lookback}")
        require_numbers(self, ("lr", "grad_clip"), strict=True)
        if not 0 < self.lr_final_fraction <= 1:
            raise ValueError("SurrogateConfig.lr_final_fraction must lie in (0, 1]")
        if isinstance(self.one_step_epochs, bool) or not isinstance(self.one_step_epochs, int):
            raise ValueError("SurrogateConfig.one_step_epochs must be an integer >= 0")
        if self.one_step_epochs < 0:
            raise ValueError("SurrogateConfig.one_step_epochs must be an integer >= 0")
        if self.weather not in WEATHER_SOURCES:
            raise ValueError(f"SurrogateConfig.weather must be one of {WEATHER_SOURCES}")
        if self.dtype not in DTYPES:
            raise ValueError(f"SurrogateConfig.dtype must be one of {DTYPES}")
        if not isinstance(self.device, str) or not DEVICE_PATTERN.fullmatch(self.device):
            raise ValueError(
                f"SurrogateConfig.device must be {DEVICE_CHOICES}, got {self.device!r}"
            )
        object.__setattr__(self, "data_start", tuple(int(v) for v in self.data_start))
        object.__setattr__(self, "data_end", tuple(int(v) for v in self.data_end))
        object.__setattr__(self, "validation_years", tuple(int(v) for v in self.validation_years))
        gs = tuple(int(v) for v in self.generated_seasons)
        if len(gs) != 3 or min(gs) < 1:
            raise ValueError("SurrogateConfig.generated_seasons must be 3 positive integers")
        object.__setattr__(self, "generated_seasons", gs)

    @property
    def torch_dtype(self) -> torch.dtype:
        """The training dtype as a :class:`torch.dtype`."""
        import torch

        return getattr(torch, self.dtype)

    def to_dict(self) -> dict:
        """Plain dict (lists for tuples), JSON- and ``weights_only``-safe."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> SurrogateConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        known = {f.name for f in fields(cls)}
        bad = sorted(set(data) - known)
        if bad:
            raise ValueError(f"unknown SurrogateConfig fields {bad}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})
