"""Simulator data for the LSTM surrogate: every zone under random but realistic irrigation.

Each trajectory is one zone column of the Richards solver driven by one season's weather and a
randomised irrigation rule, from a randomised initial state. All seasons × trajectories × zones
are the columns of one solver call per day.

Irrigation rule of one column (re-drawn per column, seeded):

* a triggered rule (with probability :data:`TRIGGER_PROBABILITY`): irrigate when the θ_RZ at
  the start of the day is below a threshold drawn uniformly in ν_lo ± :data:`TRIGGER_SPREAD`,
  by the depth refilling the root zone to a target drawn in
  [ν_hi − :data:`TARGET_SPREAD`, ν_hi + :data:`TARGET_SPREAD` / 2] times a factor drawn in
  :data:`REFILL_FACTOR_RANGE`;
* plus random events: each day with a probability drawn in [0, :data:`MAX_EVENT_PROBABILITY`],
  an amount uniform in [u_min, u_max];
* every amount is clipped to [u_min, u_max]; days without irrigation get exactly 0.

Initial state: a θ profile θ(d) = θ̄ + g·(d/D − 1/2), θ̄ uniform in
[θ_wp, ν_hi + :data:`INITIAL_WET_MARGIN`] and g uniform in ± :data:`INITIAL_GRADIENT`, kept in
[θ_r + margin, θ_s − margin], turned into heads with the inverse retention curve.

Record convention (:data:`~scmarl.surrogate.model.SURROGATE_FEATURES`): ``theta[..., 0]`` is
θ_RZ of the initial state with day 0's z_r, ``theta[..., k + 1]`` θ_RZ at the end of day k with
day k's z_r; the θ feature of day k is ``theta[..., k]`` and its target ``theta[..., k + 1]``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from datetime import date, timedelta

import torch
from torch import Tensor

from scmarl.crop.kc import series_kc
from scmarl.dynamics import FieldDynamics
from scmarl.field import Field
from scmarl.physics.hydraulics import pressure_head
from scmarl.physics.root_zone import layer_mean
from scmarl.physics.solver import DailyForcing
from scmarl.physics.units import MM_PER_M
from scmarl.settings.crop import DEFAULT_CROP_SCHEDULE, CropSchedule
from scmarl.settings.surrogate import (
    DEFAULT_DATA_END,
    DEFAULT_DATA_START,
    DEFAULT_DATA_STEPS_PER_DAY,
    DEFAULT_TRAJECTORIES,
)
from scmarl.weather.generator import WeatherGenerator
from scmarl.weather.seasons import SEASON_START, load_season
from scmarl.weather.series import WeatherSeries

#: Probability that a column uses the triggered rule.
TRIGGER_PROBABILITY = 0.8
#: Half-width of the trigger threshold around ν_lo.
TRIGGER_SPREAD = 0.03
#: Spread of the refill target around ν_hi.
TARGET_SPREAD = 0.03
#: Range of the factor on the refill depth.
REFILL_FACTOR_RANGE = (0.6, 1.3)
#: Largest daily probability of a random irrigation event.
MAX_EVENT_PROBABILITY = 0.25
#: Initial mean θ ranges up to ν_hi plus this.
INITIAL_WET_MARGIN = 0.04
#: Largest top-to-bottom θ difference of the initial profile (either sign).
INITIAL_GRADIENT = 0.04
#: Initial θ kept this far inside (θ_r, θ_s).
INITIAL_THETA_MARGIN = 0.01
#: Calendar year of generated seasons (non-leap).
GENERATED_YEAR = 2001


@dataclass
class SurrogateData:
    """Simulated trajectories, zone-major: ``S`` seasons × ``K`` trajectories = ``N`` rows.

    Attributes:
        theta: θ_RZ ``[M, N, T + 1]`` (see the module docstring for the convention).
        irrigation_mm: applied irrigation ``[M, N, T]``.
        rain_mm: rain ``[M, N, T]`` (the same for every zone).
        kc: crop coefficient ``[M, N, T]``.
        et0_mm: reference ET ``[M, N, T]``.
        root_depth: z_r ``[M, N, T]`` [m].
        season: index of each row's season ``[N]`` (into ``season_names``).
        season_names: label of each season (``"station year"`` or ``"generated i"``).
        zone_names: the zones.
        dates: the T simulated dates of the first season.
        wall_s: wall time of the simulation [s].
    """

    theta: Tensor
    irrigation_mm: Tensor
    rain_mm: Tensor
    kc: Tensor
    et0_mm: Tensor
    root_depth: Tensor
    season: Tensor
    season_names: tuple[str, ...]
    zone_names: tuple[str, ...]
    dates: tuple[date, ...]
    wall_s: float = 0.0

    @property
    def water_mm(self) -> Tensor:
        """Irrigation + rain ``[M, N, T]``."""
        return self.irrigation_mm + self.rain_mm

    @property
    def n_days(self) -> int:
        return self.irrigation_mm.shape[-1]

    def features(self) -> Tensor:
        """Daily features ``[M, N, T, 5]`` in :data:`SURROGATE_FEATURES` order."""
        return torch.stack(
            [self.theta[..., :-1], self.water_mm, self.kc, self.et0_mm, self.root_depth], -1
        )

    def select(self, seasons: list[int] | tuple[int, ...]) -> SurrogateData:
        """The rows of the given season indices."""
        keep = torch.isin(self.season, torch.as_tensor(list(seasons), dtype=self.season.dtype))
        idx = keep.nonzero().flatten()

        def pick(t):
            return t[:, idx]

        return SurrogateData(
            pick(self.theta),
            pick(self.irrigation_mm),
            pick(self.rain_mm),
            pick(self.kc),
            pick(self.et0_mm),
            pick(self.root_depth),
            self.season[idx],
            self.season_names,
            self.zone_names,
            self.dates,
            self.wall_s,
        )


def generated_seasons(n: int, seed: int) -> list[WeatherSeries]:
    """``n`` seasons (1 May – 30 Sep) of the Lethbridge :class:`WeatherGenerator`, seeded.

    Examples:
        >>> s = generated_seasons(2, 0)
        >>> len(s), len(s[0]), s[0].station
        (2, 153, 'generated')
    """
    if int(n) != n or n < 1:
        raise ValueError(f"n must be a positive integer, got {n}")
    g = WeatherGenerator().sample(int(n), torch.Generator().manual_seed(int(seed)))
    return [
        WeatherSeries.from_arrays(
            date(GENERATED_YEAR, *SEASON_START),
            g.tavg_c[i].numpy(),
            g.precip_mm[i].numpy(),
            g.et0_mm[i].numpy(),
            station="generated",
            source=f"WeatherGenerator(seed={seed})[{i}]",
        )
        for i in range(int(n))
    ]


def station_seasons(pairs) -> list[WeatherSeries]:
    """Load (station, year) seasons from the weather data folder."""
    return [load_season(st, y) for st, y in pairs]


def _season_arrays(series: WeatherSeries, start, end, schedule: CropSchedule):
    year = series.start.year
    first, last = date(year, *start), date(year, *end)
    i0, i1 = series.index_of(first), series.index_of(last)
    if i1 < i0:
        raise ValueError(f"data_end {end} is before data_start {start}")
    sl = slice(i0, i1 + 1)
    kc = series_kc(series)[sl]
    rain = torch.tensor(series.precip_mm[sl], dtype=torch.float64)
    et0 = torch.tensor(series.et0_mm[sl], dtype=torch.float64)
    doy = torch.as_tensor(series.day_of_year[sl])
    return rain, et0, kc, schedule.rooting_depth(doy), schedule.canopy(doy)


def generate_surrogate_data(
    seasons: list[WeatherSeries],
    field: Field | None = None,
    *,
    trajectories: int = DEFAULT_TRAJECTORIES,
    seed: int = 0,
    steps_per_day: int = DEFAULT_DATA_STEPS_PER_DAY,
    start: tuple[int, int] = DEFAULT_DATA_START,
    end: tuple[int, int] = DEFAULT_DATA_END,
    crop_schedule: CropSchedule = DEFAULT_CROP_SCHEDULE,
    season_names: list[str] | None = None,
    progress: bool = True,
) -> SurrogateData:
    """Simulate every zone of ``field`` over ``seasons`` under random irrigation (float64).

    Args:
        seasons: weather series (each covering ``start``..``end``; Kc from its temperatures).
        field: the field (default :meth:`Field.lethbridge`).
        trajectories: random irrigation trajectories per season (each for every zone).
        seed: seed of the initial states and irrigation draws.
        steps_per_day: solver steps per day.
        start: first simulated day (month, day).
        end: last simulated day (month, day), inclusive; every season must have the same length.
        crop_schedule: rooting depth and canopy fraction.
        season_names: labels (default ``"station year"``).
        progress: tqdm progress bar over the days.

    Returns:
        :class:`SurrogateData` with ``N = len(seasons) × trajectories`` rows.

    Raises:
        ValueError: empty or unequal seasons, bad counts.

    Examples:
        >>> d = generate_surrogate_data(generated_seasons(1, 0), trajectories=2, steps_per_day=4,
        ...                             end=(5, 17), progress=False)
        >>> d.theta.shape, d.features().shape
        (torch.Size([3, 2, 4]), torch.Size([3, 2, 3, 5]))
    """
    t_start = time.perf_counter()
    f = field or Field.lethbridge()
    if not seasons:
        raise ValueError("generate_surrogate_data needs at least one season")
    if isinstance(trajectories, bool) or int(trajectories) != trajectories or trajectories < 1:
        raise ValueError(f"trajectories must be a positive integer, got {trajectories}")
    k, m, s_n = int(trajectories), f.n_zones, len(seasons)
    arrays = [_season_arrays(s, start, end, crop_schedule) for s in seasons]
    lengths = {len(a[0]) for a in arrays}
    if len(lengths) != 1:
        raise ValueError(f"all seasons must have the same number of days, got {sorted(lengths)}")
    t_n = lengths.pop()
    rain, et0, kc, zr, fc = (torch.stack([a[i] for a in arrays]) for i in range(5))  # [S, T]
    names = season_names or [
        f"{s.station} {s.start.year}" if s.station != "generated" else f"generated {i}"
        for i, s in enumerate(seasons)
    ]
    dates = tuple(date(seasons[0].start.year, *start) + timedelta(days=i) for i in range(t_n))

    g = torch.Generator().manual_seed(int(seed))
    f64 = torch.float64
    shape = (s_n, k, m)

    def uni(lo, hi):
        return lo + (hi - lo) * torch.rand(shape, generator=g, dtype=f64)

    dyn = FieldDynamics.with_steps_per_day(f, int(steps_per_day))
    stress, nod = dyn.stress, dyn.soil_nodal
    lo_band, hi_band = f.band(f64)
    u_min, u_max = f.irrigation_bounds_mm(f64)
    theta_wp = stress[0]
    # initial profiles
    depth_frac = f.grid.depths_tensor(f64) / f.grid.depth - 0.5
    mean0 = uni(theta_wp, hi_band + INITIAL_WET_MARGIN)
    grad0 = uni(-INITIAL_GRADIENT, INITIAL_GRADIENT)
    th0 = mean0[..., None] + grad0[..., None] * depth_frac
    th0 = torch.minimum(
        torch.maximum(th0, nod.theta_r + INITIAL_THETA_MARGIN), nod.theta_s - INITIAL_THETA_MARGIN
    )
    heads = pressure_head(th0, nod.theta_r, nod.theta_s, nod.alpha, nod.n)  # [S, K, M, N]
    # irrigation rules
    trigger_on = torch.rand(shape, generator=g, dtype=f64) < TRIGGER_PROBABILITY
    threshold = uni(lo_band - TRIGGER_SPREAD, lo_band + TRIGGER_SPREAD)
    target = uni(hi_band - TARGET_SPREAD, hi_band + TARGET_SPREAD / 2)
    factor = uni(*REFILL_FACTOR_RANGE)
    p_event = uni(0.0, MAX_EVENT_PROBABILITY)

    def theta_rz(h, z):
        w = f.grid.root_zone_weights(z)  # [S, N]
        return layer_mean(dyn.theta(h), w[:, None, None, :])

    theta = torch.zeros(s_n, k, m, t_n + 1, dtype=f64)
    irr = torch.zeros(s_n, k, m, t_n, dtype=f64)
    theta[..., 0] = theta_rz(heads, zr[:, 0])
    days = range(t_n)
    if progress:
        from tqdm.auto import tqdm

        days = tqdm(days, desc="surrogate data", leave=False)
    col = (slice(None), None, None)  # [S] -> [S, 1, 1]
    for t in days:
        th_now = theta[..., t]
        refill = (target - th_now).clamp(min=0.0) * zr[:, t][col] * MM_PER_M * factor
        trig = trigger_on & (th_now < threshold)
        event = torch.rand(shape, generator=g, dtype=f64) < p_event
        amount_event = uni(u_min, u_max)
        amount = torch.where(trig, refill, torch.zeros_like(refill))
        amount = torch.where(event & ~trig, amount_event, amount)
        on = trig | event
        u = torch.where(on, torch.minimum(torch.maximum(amount, u_min), u_max), 0.0)
        irr[..., t] = u
        forcing = DailyForcing(
            rain[:, t][col], u, et0[:, t][col], kc[:, t][col], zr[:, t][col], fc[:, t][col]
        )
        heads = dyn.step(heads, forcing).heads
        theta[..., t + 1] = theta_rz(heads, zr[:, t])

    def zone_major(x):  # [S, K, M, ...] -> [M, S*K, ...]
        return x.movedim(2, 0).reshape(m, s_n * k, *x.shape[3:])

    def weather(x):  # [S, T] -> [M, S*K, T]
        return x[:, None, None, :].expand(s_n, k, m, t_n).movedim(2, 0).reshape(m, s_n * k, t_n)

    return SurrogateData(
        theta=zone_major(theta),
        irrigation_mm=zone_major(irr),
        rain_mm=weather(rain).clone(),
        kc=weather(kc).clone(),
        et0_mm=weather(et0).clone(),
        root_depth=weather(zr).clone(),
        season=torch.arange(s_n).repeat_interleave(k),
        season_names=tuple(names),
        zone_names=f.zone_names,
        dates=dates,
        wall_s=time.perf_counter() - t_start,
    )


def season_split(
    pairs: list[tuple[str, int]], validation_years: tuple[int, ...]
) -> tuple[list[tuple[str, int]], list[tuple[str, int]]]:
    """(training, validation) pairs: the validation seasons are those of ``validation_years``.

    Examples:
        >>> season_split([("a", 2020), ("a", 2021)], (2021,))
        ([('a', 2020)], [('a', 2021)])
    """
    val = [p for p in pairs if int(p[1]) in validation_years]
    train = [p for p in pairs if int(p[1]) not in validation_years]
    if not train or not val:
        raise ValueError(
            f"validation_years {validation_years} must leave both training and validation seasons"
        )
    return train, val
