"""Per-episode training weather (paper §5.1; docs/model.md), batched and seeded.

Each episode of a batch gets

1. a season: a random historical training season (:data:`~scmarl.weather.seasons.TRAINING_SEASONS`,
   when the data folder is present) or a season drawn by the built-in
   :class:`~scmarl.weather.generator.WeatherGenerator` (see :attr:`SamplerConfig.source`);
2. a random window of ``window_days`` days plus one extra day (so an environment can show the
   next day's weather on the last step): every tensor is ``[B, window_days + 1]``;
3. rain and temperature from that season; Kc from the season's temperatures through cumulative
   GDD from the season start (1 May); rooting depth and canopy fraction from a
   :class:`~scmarl.settings.crop.CropSchedule` on the calendar day;
4. ET0 drawn i.i.d. uniformly in [:data:`ET0_UNIFORM_LOW_MM`, :data:`ET0_UNIFORM_HIGH_MM`] =
   [1.04, 9.0] mm/day as in the paper (``et0_mode="uniform"``, default) or the season's own ET0
   (``et0_mode="season"``);
5. what the agents *observe*: noisy copies of ET0, Kc and rain (:class:`ObservationNoise`); the
   simulator must use the true values.

Observation noise (the paper does not print its size; these are this project's defaults):
ET0 and rain get multiplicative log-normal noise ``x · exp(s ε − s²/2)`` with
``s = sqrt(ln(1 + r²))``, i.e. mean-unbiased with relative standard deviation ``r`` =
:data:`DEFAULT_OBS_ET0_RELATIVE_STD` (10 %) and :data:`DEFAULT_OBS_RAIN_RELATIVE_STD` (10 %);
they are never negative and a dry day is observed dry. Kc gets additive Gaussian noise of std
:data:`DEFAULT_OBS_KC_STD` (0.02), floored at 0 (Kc ≥ 0.2, so the floor is essentially never
reached).

Units are mm/day (multiply by :data:`~scmarl.weather.series.MM_PER_DAY_TO_M_PER_S` for the
solver's m/s).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import torch
from torch import Tensor

from scmarl import rng
from scmarl.crop.kc import DEFAULT_CROP, DEFAULT_GDD_START, KcPolynomial, crop_coefficient
from scmarl.io import json_safe
from scmarl.settings.crop import DEFAULT_CROP_SCHEDULE, CropSchedule
from scmarl.settings.weather import ObservationNoise
from scmarl.weather.generator import WeatherGenerator
from scmarl.weather.generator_params import WeatherGeneratorParams
from scmarl.weather.series import WeatherSeries

#: Episode length [days] (paper §5.2: 30-day horizon).
DEFAULT_WINDOW_DAYS = 30
#: Lower bound of the uniform training ET0 [mm/day] (paper §5.1).
ET0_UNIFORM_LOW_MM = 1.04
#: Upper bound of the uniform training ET0 [mm/day] (paper §5.1).
ET0_UNIFORM_HIGH_MM = 9.0
#: Season sources: ``"auto"`` (historical if the data folder is found, else generated),
#: ``"historical"``, ``"generated"``, ``"mixed"`` (generated with probability
#: ``generated_fraction``).
SOURCES = ("auto", "historical", "generated", "mixed")
#: Default season source.
DEFAULT_SOURCE = "auto"
#: Probability of a generated season under ``source="mixed"``.
DEFAULT_GENERATED_FRACTION = 0.5
#: ET0 modes: ``"uniform"`` (paper) or ``"season"`` (the season's own ET0).
ET0_MODES = ("uniform", "season")
#: Default ET0 mode.
DEFAULT_ET0_MODE = "uniform"
#: Season index reported for a generated season in :attr:`WeatherBatch.season`.
GENERATED_SEASON = -1


@dataclass(frozen=True)
class SamplerConfig:
    """Configuration of :class:`TrainingWeatherSampler`.

    Attributes:
        window_days: episode length; tensors have ``window_days + 1`` columns.
        source: one of :data:`SOURCES`.
        generated_fraction: probability of a generated season when ``source="mixed"``.
        et0_mode: ``"uniform"`` (paper) or ``"season"``.
        et0_range_mm: (low, high) of the uniform ET0 [mm/day].
        noise: observation noise.
        crop: Kc(g) polynomial.
        schedule: rooting depth and canopy fraction schedules.
    """

    window_days: int = DEFAULT_WINDOW_DAYS
    source: str = DEFAULT_SOURCE
    generated_fraction: float = DEFAULT_GENERATED_FRACTION
    et0_mode: str = DEFAULT_ET0_MODE
    et0_range_mm: tuple[float, float] = (ET0_UNIFORM_LOW_MM, ET0_UNIFORM_HIGH_MM)
    noise: ObservationNoise = field(default_factory=ObservationNoise)
    crop: KcPolynomial = DEFAULT_CROP
    schedule: CropSchedule = DEFAULT_CROP_SCHEDULE

    def __post_init__(self) -> None:
        if int(self.window_days) != self.window_days or self.window_days < 1:
            raise ValueError(f"window_days must be a positive integer, got {self.window_days}")
        if self.source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {self.source!r}")
        if not 0.0 <= self.generated_fraction <= 1.0:
            raise ValueError(
                f"generated_fraction must lie in [0, 1], got {self.generated_fraction}"
            )
        if self.et0_mode not in ET0_MODES:
            raise ValueError(f"et0_mode must be one of {ET0_MODES}, got {self.et0_mode!r}")
        lo, hi = self.et0_range_mm
        if not 0 <= lo < hi:
            raise ValueError(f"et0_range_mm must satisfy 0 <= low < high, got {self.et0_range_mm}")


class WeatherBatch(NamedTuple):
    """One batch of episode weather; every tensor is ``[B, window_days + 1]`` unless noted.

    Attributes:
        rain_mm: true rain [mm/day].
        et0_mm: true ET0 [mm/day].
        kc: true crop coefficient.
        rooting_depth_m: rooting depth z_r [m].
        canopy_fraction: canopy fraction f_c.
        tavg_c: daily mean temperature [°C].
        day_of_year: calendar day of year (int64).
        obs_rain_mm: rain the agents observe.
        obs_et0_mm: ET0 the agents observe.
        obs_kc: Kc the agents observe.
        season: ``[B]`` index into :attr:`TrainingWeatherSampler.season_names`, or
            :data:`GENERATED_SEASON` (−1) for a generated season (int64).
        start_index: ``[B]`` index of the window's first day within its season (int64).
    """

    rain_mm: Tensor
    et0_mm: Tensor
    kc: Tensor
    rooting_depth_m: Tensor
    canopy_fraction: Tensor
    tavg_c: Tensor
    day_of_year: Tensor
    obs_rain_mm: Tensor
    obs_et0_mm: Tensor
    obs_kc: Tensor
    season: Tensor
    start_index: Tensor


def _lognormal_factor(shape, rel_std: float, generator) -> Tensor:
    s = math.sqrt(math.log1p(rel_std * rel_std))
    return torch.exp(s * rng.randn(shape, generator) - 0.5 * s * s)


def observe(
    rain_mm: Tensor,
    et0_mm: Tensor,
    kc: Tensor,
    noise: ObservationNoise,
    generator: torch.Generator | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Noisy observations (rain, ET0, Kc) of true values (see the module docstring).

    Examples:
        >>> x = torch.ones(2, 3, dtype=torch.float64)
        >>> r, e, k = observe(x, x, x, ObservationNoise.off())
        >>> bool((r == x).all() and (e == x).all() and (k == x).all())
        True
    """
    if not noise.enabled:
        return rain_mm.clone(), et0_mm.clone(), kc.clone()
    shape = rain_mm.shape
    f_e = _lognormal_factor(shape, noise.et0_relative_std, generator).to(et0_mm)
    k_n = (noise.kc_std * rng.randn(shape, generator)).to(kc)
    f_r = _lognormal_factor(shape, noise.rain_relative_std, generator).to(rain_mm)
    return rain_mm * f_r, et0_mm * f_e, torch.clamp(kc + k_n, min=0.0)


class TrainingWeatherSampler:
    """Draws per-episode weather windows for training (paper §5.1).

    Args:
        config: sampler configuration (default: 30-day windows, paper's uniform ET0, noise on,
            source ``"auto"``).
        seasons: historical seasons to draw from; default: the training seasons when the data
            folder is found (and the source needs them). All must start on the same day of the
            year and have the same length (the stored seasons: 1 May, 153 days).
        generator_params: parameters of the weather generator (default: Lethbridge fit).
        dtype: floating dtype of the batch (default float64).
        device: device of the batch.

    Examples:
        >>> s = TrainingWeatherSampler(SamplerConfig(source="generated"))
        >>> b = s.sample(8, torch.Generator().manual_seed(0))
        >>> b.rain_mm.shape, b.kc.dtype
        (torch.Size([8, 31]), torch.float64)
        >>> bool(((b.et0_mm >= 1.04) & (b.et0_mm <= 9.0)).all())
        True
    """

    def __init__(
        self,
        config: SamplerConfig | None = None,
        seasons: Sequence[WeatherSeries] | None = None,
        generator_params: WeatherGeneratorParams | None = None,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
    ):
        self.config = config or SamplerConfig()
        self.dtype, self.device = dtype, device
        source = self.config.source
        #: The data folder the training seasons were read from (``None``: given or none).
        self.data_dir: Path | None = None
        if seasons is None and source in ("auto", "historical", "mixed"):
            from scmarl.weather.seasons import TRAINING_SEASONS, find_weather_dir, load_seasons

            root = find_weather_dir(required=source != "auto")
            seasons = load_seasons(TRAINING_SEASONS, root=root) if root else None
            self.data_dir = root
        if source == "auto":
            source = "historical" if seasons else "generated"
        if source in ("historical", "mixed") and not seasons:
            raise ValueError(f"source={source!r} needs historical seasons")
        self.source = source
        self.generator = WeatherGenerator(generator_params)
        self.season_names: tuple[str, ...] = ()
        self._hist = None
        self._seasons: tuple[WeatherSeries, ...] = ()
        if seasons and source != "generated":
            self._hist = self._stack(list(seasons))
            self._seasons = tuple(seasons)
            self.season_names = tuple(f"{s.station} {s.start.year}" for s in seasons)
        n_days = self.n_days
        if self.config.window_days + 1 > n_days:
            raise ValueError(
                f"window_days + 1 = {self.config.window_days + 1} exceeds the season length "
                f"{n_days}"
            )

    def provenance(self) -> dict[str, Any]:
        """Where the training weather comes from, JSON-ready (a run's ``config.json`` records it
        as ``training_weather``).

        ``source`` is the resolved source (``"historical"``, ``"generated"`` or ``"mixed"``;
        ``"auto"`` has become one of the first two). Station seasons are listed with their
        station, year, the file they were read from and its SHA-256
        (:func:`scmarl.provenance.file_sha256`; ``None`` for a series not read from a file), and
        ``data_dir`` the data folder; generated seasons give the generator's parameters
        (``generator``); ``"mixed"`` gives both and the ``generated_fraction``.

        Examples:
            >>> rec = TrainingWeatherSampler(SamplerConfig(source="generated")).provenance()
            >>> rec["source"], rec["generator"]["n_seasons_fitted"]
            ('generated', 20)
        """
        from scmarl.provenance import file_sha256

        out: dict[str, Any] = {"source": self.source}
        if self.source in ("historical", "mixed"):
            seasons = []
            for s in self._seasons:
                path = Path(s.source) if s.source else None
                seasons.append(
                    {
                        "station": s.station,
                        "year": s.start.year,
                        "file": str(path) if path is not None else None,
                        "sha256": file_sha256(path)
                        if path is not None and path.is_file()
                        else None,
                    }
                )
            out["data_dir"] = None if self.data_dir is None else str(self.data_dir)
            out["seasons"] = seasons
        if self.source in ("generated", "mixed"):
            out["generator"] = json_safe(dataclasses.asdict(self.generator.params))
        if self.source == "mixed":
            out["generated_fraction"] = float(self.config.generated_fraction)
        return out

    def _stack(self, seasons: list[WeatherSeries]) -> dict[str, Tensor]:
        spans = {(s.start.month, s.start.day, len(s)) for s in seasons}
        if len(spans) != 1:
            raise ValueError(f"historical seasons must share start day and length, got {spans}")
        first = seasons[0].start
        if (first.month, first.day) != DEFAULT_GDD_START:
            raise ValueError(
                f"historical seasons must start on the GDD start day {DEFAULT_GDD_START} "
                f"(month, day); got {first}"
            )
        tavg = torch.stack([torch.tensor(s.tavg_c, dtype=torch.float64) for s in seasons])
        return {
            "tavg_c": tavg,
            "rain_mm": torch.stack(
                [torch.tensor(s.precip_mm, dtype=torch.float64) for s in seasons]
            ),
            "et0_mm": torch.stack([torch.tensor(s.et0_mm, dtype=torch.float64) for s in seasons]),
            "kc": crop_coefficient(tavg, self.config.crop),
            "day_of_year": torch.stack([torch.as_tensor(s.day_of_year) for s in seasons]),
        }

    @property
    def n_days(self) -> int:
        """Length of the seasons drawn from."""
        if self._hist is not None:
            return int(self._hist["tavg_c"].shape[1])
        return self.generator.n_days

    @property
    def n_historical(self) -> int:
        """Number of historical seasons available (0 if none)."""
        return 0 if self._hist is None else int(self._hist["tavg_c"].shape[0])

    def _generated(self, batch_size: int, generator) -> dict[str, Tensor]:
        g = self.generator.sample(batch_size, generator)
        return {
            "tavg_c": g.tavg_c,
            "rain_mm": g.precip_mm,
            "et0_mm": g.et0_mm,
            "kc": crop_coefficient(g.tavg_c, self.config.crop),
            "day_of_year": g.day_of_year,
        }

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> WeatherBatch:
        """Draw ``batch_size`` episode windows.

        Args:
            batch_size: number of episodes B.
            generator: randomness (same seed → identical batch); ``None`` uses torch's global
                generator.

        Returns:
            A :class:`WeatherBatch` of ``[B, window_days + 1]`` tensors.
        """
        if int(batch_size) != batch_size or batch_size < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size}")
        b = int(batch_size)
        cfg = self.config
        width = cfg.window_days + 1
        n_days = self.n_days

        # Fixed draw order: season choice, generated seasons, window start, ET0, noise.
        if self.source == "generated":
            use_gen = torch.ones(b, dtype=torch.bool)
        elif self.source == "historical":
            use_gen = torch.zeros(b, dtype=torch.bool)
        else:
            use_gen = rng.rand((b,), generator) < cfg.generated_fraction
        season = torch.full((b,), GENERATED_SEASON, dtype=torch.int64)
        if self._hist is not None:
            pick = rng.randint(self.n_historical, (b,), generator)
            season = torch.where(use_gen, season, pick)
        data = {}
        if bool(use_gen.any()):
            gen = self._generated(b, generator)
        if self._hist is not None and not bool(use_gen.all()):
            idx = torch.clamp(season, min=0)
            hist = {k: v[idx] for k, v in self._hist.items()}
        for key in ("tavg_c", "rain_mm", "et0_mm", "kc", "day_of_year"):
            if bool(use_gen.all()):
                data[key] = gen[key]
            elif not bool(use_gen.any()):
                data[key] = hist[key]
            else:
                data[key] = torch.where(use_gen.unsqueeze(-1), gen[key], hist[key])

        start = rng.randint(n_days - width + 1, (b,), generator)
        cols = start.unsqueeze(-1) + torch.arange(width)
        win = {k: torch.gather(v, 1, cols) for k, v in data.items()}
        if cfg.et0_mode == "uniform":
            lo, hi = cfg.et0_range_mm
            win["et0_mm"] = lo + (hi - lo) * rng.rand((b, width), generator)
        obs_rain, obs_et0, obs_kc = observe(
            win["rain_mm"], win["et0_mm"], win["kc"], cfg.noise, generator
        )

        to = {"dtype": self.dtype, "device": self.device}
        doy = win["day_of_year"]
        return WeatherBatch(
            rain_mm=win["rain_mm"].to(**to),
            et0_mm=win["et0_mm"].to(**to),
            kc=win["kc"].to(**to),
            rooting_depth_m=cfg.schedule.rooting_depth(doy).to(**to),
            canopy_fraction=cfg.schedule.canopy(doy).to(**to),
            tavg_c=win["tavg_c"].to(**to),
            day_of_year=doy.to(device=self.device),
            obs_rain_mm=obs_rain.to(**to),
            obs_et0_mm=obs_et0.to(**to),
            obs_kc=obs_kc.to(**to),
            season=season.to(device=self.device),
            start_index=start.to(device=self.device),
        )
