"""Season-long closed-loop evaluation (paper §6.1.2; docs/evaluation.md).

Daily loop from ``start`` to ``end`` (default 15 May – 4 Sep; 113 days in 2022):

1. the scheduler sees the state estimate (θ_RZ and heads), today's *noisy* weather observation
   (rain, ET0, Kc; :func:`scmarl.weather.sampler.observe` with :class:`ObservationNoise`) and,
   optionally, a forecast (``SeasonConfig.forecast_horizon`` days, or the days a scheduler asks
   for with a ``forecast_horizon`` attribute, e.g. forecast-aware trained agents:
   :func:`season_forecast_horizon`), and prescribes c and u_i;
2. the runner enforces the constraints for every scheduler: u = 0 exactly on c = 0 days, u
   clipped to [0, u_max] on c = 1 days (non-finite amounts raise ``ValueError``);
3. the actual field (:class:`~scmarl.evaluation.actual_field.ActualField`, model noise 0.0007)
   advances with the *true* weather and the applied u;
4. the sensor returns the top-25-cm mean θ of the actual field plus N(0, 0.0008²);
5. the estimator predicts with the applied inputs (and, by default, the observed weather — it
   does not know the truth) and updates with the observation.

Estimators: ``"ekf"`` (:class:`~scmarl.estimation.ekf.ZoneEKF`, default), ``"open_loop"``
(the model without measurements) and ``"perfect"`` (the scheduler sees the true state). The
EKF's prediction and the actual field are advanced in one solver call.

Randomness: one seed gives four independent streams (``numpy.random.SeedSequence(seed)``):
model noise, sensor noise, weather-observation noise, forecast noise. The truth of a run with a
state-independent scheduler is therefore the same whatever the estimator.

Recorded values are end-of-day values (the state on the next morning) unless named otherwise.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import date, timedelta

import numpy as np
import torch
from torch import Tensor

from scmarl.crop.kc import series_kc
from scmarl.dynamics import FieldDynamics
from scmarl.estimation.ekf import OpenLoopEstimator, ZoneEKF
from scmarl.estimation.sensor import SoilMoistureSensor
from scmarl.evaluation.actual_field import ActualField
from scmarl.field import Field, Zone
from scmarl.physics.grid import Grid
from scmarl.physics.hydraulics import SoilParameters, VanGenuchten, pressure_head
from scmarl.physics.root_zone import theta_profile
from scmarl.physics.solver import (
    ColumnGroup,
    DailyForcing,
    WaterBalance,
    step_column_groups,
)
from scmarl.schedulers.base import Scheduler, SchedulerInput, enforce_decision, scheduler_name
from scmarl.settings.season import (
    DEFAULT_ESTIMATOR,
    DEFAULT_INITIAL_HEAD_FACTOR,
    DEFAULT_INITIAL_THETA_OFFSET,
    DEFAULT_STATION,
    DEFAULT_YEAR,
    SeasonConfig,
)
from scmarl.weather.forecast import forecast_weather
from scmarl.weather.generator import WeatherGenerator
from scmarl.weather.sampler import observe
from scmarl.weather.seasons import SEASON_START, find_weather_dir, load_season
from scmarl.weather.series import GENERATED_STATION, WeatherSeries

#: Seed of the generated season used when no weather data folder is found.
DEFAULT_GENERATED_WEATHER_SEED = 2022
#: Margin kept above θ_r when an offset initial estimate is inverted to heads.
THETA_R_MARGIN = 1e-4

_BALANCE_FIELDS = WaterBalance._fields


def load_evaluation_weather(
    station: str = DEFAULT_STATION,
    year: int = DEFAULT_YEAR,
    *,
    root=None,
    generated_seed: int = DEFAULT_GENERATED_WEATHER_SEED,
    require_data: bool = False,
) -> WeatherSeries:
    """The 1 May – 30 Sep season of ``station``/``year``; a generated Lethbridge season (seeded)
    when the data folder is absent (``series.generated``, station
    :data:`~scmarl.weather.series.GENERATED_STATION`), unless ``require_data``.

    Raises:
        FileNotFoundError: ``require_data`` and no data folder (the message says how to point at
            one).

    Examples:
        >>> s = load_evaluation_weather()
        >>> s.start.isoformat(), len(s)
        ('2022-05-01', 153)
    """
    if root is not None or find_weather_dir(required=False) is not None:
        return load_season(station, year, root=root)
    if require_data:
        find_weather_dir(required=True)  # raises, naming the folders tried and the variable
    g = WeatherGenerator().sample(1, torch.Generator().manual_seed(int(generated_seed)))
    return WeatherSeries.from_arrays(
        date(int(year), *SEASON_START),
        g.tavg_c[0].numpy(),
        g.precip_mm[0].numpy(),
        g.et0_mm[0].numpy(),
        station=GENERATED_STATION,
        source=f"WeatherGenerator(seed={generated_seed})",
    )


def scaled_heads(heads: Tensor, factor: float = DEFAULT_INITIAL_HEAD_FACTOR) -> Tensor:
    """``factor × heads`` (the group's initial EKF guess uses 1.05)."""
    return heads * factor


def theta_offset_heads(
    heads: Tensor, soil: SoilParameters, offset: float = DEFAULT_INITIAL_THETA_OFFSET
) -> Tensor:
    """Heads whose θ is θ(heads) + ``offset`` at every node (so θ_RZ is off by ``offset``),
    θ kept in [θ_r + :data:`THETA_R_MARGIN`, θ_s].

    Examples:
        >>> f = Field.lethbridge()
        >>> h = theta_offset_heads(f.initial_heads(), f.soil_parameters(), 0.04)
        >>> d = theta_profile(h, f.soil_parameters()) - f.initial_theta()
        >>> round(float(d.max()), 6), round(float(d.min()), 6)
        (0.04, 0.04)
    """
    s = soil.nodal()
    th = theta_profile(heads, soil) + offset
    clipped = torch.minimum(torch.maximum(th, s.theta_r + THETA_R_MARGIN), s.theta_s.expand_as(th))
    n = int((clipped != th).sum())
    if n:  # said, not silent: the estimate is then less far off than the offset asks
        warnings.warn(
            f"the initial θ offset {offset:+g} leaves [θ_r, θ_s] at {n} of {th.numel()} nodes; "
            "there θ is clipped to the soil's range",
            stacklevel=2,
        )
    return pressure_head(clipped, s.theta_r, s.theta_s, s.alpha, s.n)


@dataclass
class SeasonResult:
    """Daily records of one season; arrays are float64 numpy, ``T`` days × ``M`` zones.

    Attributes:
        scheduler: scheduler label.
        field: the field.
        dates: the T dates.
        decision: c per day ``[T]`` (bool).
        irrigation_mm: applied u ``[T, M]`` (0 on c = 0 days).
        theta_rz_true: true θ_RZ at the end of each day ``[T, M]``.
        theta_rz_est: estimated θ_RZ at the end of each day, after the update ``[T, M]``.
        rain_mm, et0_mm, kc: true weather ``[T]``.
        prescribed_mm: u as the scheduler returned it ``[T, M]``.
        theta_rz_seen: θ_RZ the scheduler saw at the start of each day ``[T, M]``.
        theta_rz_true_start: true θ_RZ at the start of each day ``[T, M]``.
        sensor: the (noisy) observation at the end of each day ``[T, M]``.
        rain_obs_mm, et0_obs_mm, kc_obs: what the scheduler observed ``[T]``.
        root_depth: z_r per day ``[T]`` [m].
        balance: water-balance terms of the actual field, name → ``[T, M]`` [mm].
        estimator: the estimator used.
        seed: the seed.
        weather_source: where the weather came from (:attr:`WeatherSeries.label
            <scmarl.weather.series.WeatherSeries.label>`: the station, the file name of a tidy
            file, ``generated (...)`` for a generated season).
        wall_s: wall-clock time of the run [s].
        training_run: the training run folder of a trained scheduler (``None`` for rules).
    """

    scheduler: str
    field: Field
    dates: tuple[date, ...]
    decision: np.ndarray
    irrigation_mm: np.ndarray
    theta_rz_true: np.ndarray
    theta_rz_est: np.ndarray
    rain_mm: np.ndarray
    et0_mm: np.ndarray
    kc: np.ndarray
    prescribed_mm: np.ndarray | None = None
    theta_rz_seen: np.ndarray | None = None
    theta_rz_true_start: np.ndarray | None = None
    sensor: np.ndarray | None = None
    rain_obs_mm: np.ndarray | None = None
    et0_obs_mm: np.ndarray | None = None
    kc_obs: np.ndarray | None = None
    root_depth: np.ndarray | None = None
    balance: dict[str, np.ndarray] = field(default_factory=dict)
    estimator: str = DEFAULT_ESTIMATOR
    seed: int | None = None
    weather_source: str = ""
    wall_s: float = 0.0
    training_run: str | None = None

    def __post_init__(self) -> None:
        t, m = len(self.dates), self.field.n_zones
        for name in ("irrigation_mm", "theta_rz_true", "theta_rz_est"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != (t, m):
                raise ValueError(f"SeasonResult.{name} must be [{t}, {m}], got {a.shape}")
            setattr(self, name, a)
        self.decision = np.asarray(self.decision, dtype=bool).reshape(t)
        for name in ("rain_mm", "et0_mm", "kc"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.float64).reshape(t))

    @property
    def n_days(self) -> int:
        return len(self.dates)

    def to_state(self) -> dict:
        """The result as tensors and plain data (for ``torch.save``; see :meth:`from_state`).

        Examples:
            >>> from scmarl.schedulers import TriggeredScheduler
            >>> cfg = SeasonConfig(n_days=2, estimator="perfect", progress=False)
            >>> r = SeasonRunner(config=cfg).run(TriggeredScheduler(), seed=0)
            >>> back = SeasonResult.from_state(r.to_state())
            >>> back.dates == r.dates, bool((back.theta_rz_true == r.theta_rz_true).all())
            (True, True)
        """
        state: dict = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "field":
                v = dataclasses.asdict(v)
            elif f.name == "dates":
                v = [d.isoformat() for d in v]
            elif f.name == "balance":
                v = {k: torch.from_numpy(np.asarray(a).copy()) for k, a in v.items()}
            elif isinstance(v, np.ndarray):
                v = torch.from_numpy(v.copy())
            state[f.name] = v
        return state

    @classmethod
    def from_state(cls, state: dict) -> SeasonResult:
        """Inverse of :meth:`to_state` (arrays back to float64 / bool numpy)."""
        kw = dict(state)
        fd = kw["field"]
        zones = tuple(Zone(**{**z, "soil": VanGenuchten(**z["soil"])}) for z in fd["zones"])
        kw["field"] = Field(zones=zones, grid=Grid(**fd["grid"]))
        kw["dates"] = tuple(date.fromisoformat(d) for d in kw["dates"])
        kw["balance"] = {k: t.numpy() for k, t in kw.get("balance", {}).items()}
        for k, v in kw.items():
            if isinstance(v, torch.Tensor):
                kw[k] = v.numpy()
        return cls(**kw)


class SeasonRunner:
    """Runs schedulers through a season in closed loop with the actual field and an estimator.

    Args:
        field: the field (default :meth:`Field.lethbridge`).
        weather: the season's true weather, starting on or before ``config.start``; Kc is
            computed from its temperatures (GDD from 1 May). Default
            :func:`load_evaluation_weather` (Lethbridge CDA 2022, or a generated season).
        config: :class:`SeasonConfig`.
        device: device of the simulation tensors.

    Examples:
        >>> from scmarl.schedulers import TriggeredScheduler
        >>> cfg = SeasonConfig(n_days=3, estimator="perfect", progress=False)
        >>> r = SeasonRunner(config=cfg).run(TriggeredScheduler(), seed=0)
        >>> r.n_days, r.theta_rz_true.shape
        (3, (3, 3))
    """

    def __init__(
        self,
        field: Field | None = None,
        weather: WeatherSeries | None = None,
        config: SeasonConfig | None = None,
        device: torch.device | str | None = None,
    ):
        self.field = field or Field.lethbridge()
        self.config = config or SeasonConfig()
        self.weather = weather if weather is not None else load_evaluation_weather()
        self.device = device
        w = self.weather
        year = w.start.year
        self.start = date(year, *self.config.start)
        self.end = date(year, *self.config.end)
        if self.config.n_days is not None:
            self.end = self.start + timedelta(days=int(self.config.n_days) - 1)
        self.i0, self.i1 = w.index_of(self.start), w.index_of(self.end)
        if self.i1 < self.i0:
            raise ValueError(f"end {self.end} is before start {self.start}")
        self.kc_all = series_kc(w).to(dtype=torch.float64, device=device)
        self.rain_all = torch.tensor(w.precip_mm, dtype=torch.float64, device=device)
        self.et0_all = torch.tensor(w.et0_mm, dtype=torch.float64, device=device)
        # One step function for the actual field and the estimator (and one solver call a day).
        self.dynamics = FieldDynamics(self.field, self.config.solver, device=device)

    @property
    def dates(self) -> tuple[date, ...]:
        return self.weather.dates[self.i0 : self.i1 + 1]

    def initial_estimate(self, truth: Tensor) -> Tensor:
        """The initial estimate given by ``config.initial_estimate``."""
        c = self.config
        if c.initial_estimate == "truth":
            return truth.clone()
        if c.initial_estimate == "scaled":
            return scaled_heads(truth, c.initial_head_factor)
        soil = self.field.soil_parameters(torch.float64, truth.device)
        return theta_offset_heads(truth, soil, c.initial_theta_offset)

    def run(
        self,
        scheduler: Scheduler,
        seed: int = 0,
        *,
        initial_heads: Tensor | None = None,
        initial_estimate: Tensor | None = None,
        progress: bool | None = None,
    ) -> SeasonResult:
        """One closed-loop season.

        Args:
            scheduler: anything implementing :class:`~scmarl.schedulers.Scheduler`.
            seed: seed of the four noise streams.
            initial_heads: true initial heads ``[M, N]`` (default ``field.initial_heads()``).
            initial_estimate: the estimator's initial heads (default from the config rule).
            progress: override ``config.progress``.

        Returns:
            A :class:`SeasonResult`.

        Raises:
            ValueError: a decision with a wrong shape or non-finite amounts.
        """
        return self.run_batch(
            [(scheduler, seed)],
            initial_heads=initial_heads,
            initial_estimate=initial_estimate,
            progress=progress,
        )[0]

    def run_batch(
        self,
        items: Sequence[tuple[Scheduler, int]],
        *,
        initial_heads: Tensor | None = None,
        initial_estimate: Tensor | None = None,
        progress: bool | None = None,
    ) -> list[SeasonResult]:
        """K closed-loop seasons at once: ``items`` = (scheduler, noise seed) per season.

        Each season is exactly what :meth:`run` gives for its scheduler and seed (its own noise
        streams, estimator and records); they share the solver call of every day (the actual
        fields and the estimators' predictions of all K seasons in one batch) and, where a
        scheduler class offers ``decide_batch`` (trained agents), one policy call per group of
        seasons with the same ``batch_key``.

        Args:
            items: (scheduler, seed) per season. A scheduler object may keep per-season state,
                so each season needs its own object (``scheduler.spawn()`` makes one for the
                built-in schedulers).
            initial_heads, initial_estimate, progress: as in :meth:`run`, for every season.

        Raises:
            ValueError: the same scheduler object in two items, a bad decision.
        """
        if not items:
            return []
        ids = [id(sched) for sched, _ in items]
        if len(set(ids)) != len(ids):
            raise ValueError(
                "run_batch needs one scheduler object per season (schedulers may keep "
                "per-season state); give each item its own, e.g. scheduler.spawn()"
            )
        cfg, f, dev = self.config, self.field, self.device
        m = f.n_zones
        seasons = [
            self._start_season(sched, seed, initial_heads, initial_estimate)
            for sched, seed in items
        ]
        sl = slice(self.i0, self.i1 + 1)
        rain, et0, kc = self.rain_all[sl], self.et0_all[sl], self.kc_all[sl]
        doy = torch.as_tensor(self.weather.day_of_year[sl])
        zr_all = cfg.crop_schedule.rooting_depth(doy).cpu()
        fc_all = cfg.crop_schedule.canopy(doy).cpu()
        _, u_max = f.irrigation_bounds_mm(torch.float64, dev)
        n_days = self.i1 - self.i0 + 1
        show = cfg.progress if progress is None else progress
        days = range(n_days)
        if show:
            from tqdm.auto import tqdm

            label = seasons[0].name if len(seasons) == 1 else f"{len(seasons)} seasons"
            days = tqdm(days, desc=f"season {label}", leave=False)
        dyn = self.dynamics
        for t in days:
            zr, fcan = float(zr_all[t]), float(fc_all[t])
            states = [self._scheduler_input(ss, t, zr, fcan) for ss in seasons]
            decisions = _decide_all([ss.scheduler for ss in seasons], states)
            groups, owners = [], []
            for ss, dec in zip(seasons, decisions, strict=True):
                c, u_presc, u = enforce_decision(dec, m, u_max)
                ss.decision[t] = c
                ss.rec["prescribed_mm"][t] = u_presc.cpu().numpy()
                ss.rec["irrigation_mm"][t] = u.cpu().numpy()
                true_day = DailyForcing(rain[t], u, et0[t], kc[t], zr, fcan)
                if cfg.model_weather == "observed":
                    model_day = DailyForcing(ss.rain_o[t], u, ss.et0_o[t], ss.kc_o[t], zr, fcan)
                else:
                    model_day = true_day
                if ss.est is not None:
                    groups.append(ss.est.columns(model_day))
                    owners.append((ss, "est"))
                groups.append(ColumnGroup(*ss.actual.columns(true_day)))
                owners.append((ss, "actual"))
            # One solver call for every season's estimator prediction and actual field.
            for (ss, role), out in zip(owners, step_column_groups(dyn.solver, groups), strict=True):
                if role == "est":
                    ss.est.apply_prediction(out.heads, out.jacobian)
                    continue
                ss.actual.commit(out)
                for k in _BALANCE_FIELDS:
                    ss.bal[k][t] = getattr(out.balance, k).cpu().numpy()
                y = ss.sensor.observe(ss.actual.heads, ss.g_sensor)
                ss.rec["sensor"][t] = y.cpu().numpy()
                if ss.est is not None:
                    ss.est.update(y)
                x_now = ss.actual.heads if ss.est is None else ss.est.x
                ss.rec["theta_rz_true"][t] = dyn.theta_rz(ss.actual.heads, zr).cpu().numpy()
                ss.rec["theta_rz_est"][t] = dyn.theta_rz(x_now, zr).cpu().numpy()
        return [self._result(ss, rain, et0, kc, zr_all) for ss in seasons]

    def _start_season(self, scheduler, seed, initial_heads, initial_estimate) -> _Season:
        """A season's noise streams, actual field, sensor, estimator and record arrays."""
        cfg, f, dev = self.config, self.field, self.device
        seeds = np.random.SeedSequence(int(seed)).generate_state(4)
        g_model, g_sensor, g_weather, g_fc = (torch.Generator().manual_seed(int(s)) for s in seeds)
        if hasattr(scheduler, "reset"):
            scheduler.reset()
        truth0 = f.initial_heads(device=dev) if initial_heads is None else initial_heads
        truth0 = torch.as_tensor(truth0, dtype=torch.float64, device=dev)
        actual = ActualField(f, truth0, cfg.actual, self.dynamics, g_model, dev)
        sensor = SoilMoistureSensor(f, cfg.sensor, device=dev)
        x0 = self.initial_estimate(truth0) if initial_estimate is None else initial_estimate
        x0 = torch.as_tensor(x0, dtype=torch.float64, device=dev)
        if cfg.estimator == "ekf":
            est = ZoneEKF(f, x0, cfg.ekf, self.dynamics, sensor, dev)
        elif cfg.estimator == "open_loop":
            est = OpenLoopEstimator(f, x0, self.dynamics, dev)
        else:
            est = None
        sl = slice(self.i0, self.i1 + 1)
        rain_o, et0_o, kc_o = observe(
            self.rain_all[sl], self.et0_all[sl], self.kc_all[sl], cfg.weather_noise, g_weather
        )
        n_days, m = self.i1 - self.i0 + 1, f.n_zones
        return _Season(
            scheduler=scheduler,
            name=scheduler_name(scheduler),
            seed=int(seed),
            g_sensor=g_sensor,
            g_fc=g_fc,
            actual=actual,
            sensor=sensor,
            est=est,
            rain_o=rain_o,
            et0_o=et0_o,
            kc_o=kc_o,
            rec={k: np.zeros((n_days, m)) for k in _REC_ZONE},
            bal={k: np.zeros((n_days, m)) for k in _BALANCE_FIELDS},
            decision=np.zeros(n_days, dtype=bool),
            t_start=time.perf_counter(),
        )

    def _scheduler_input(self, ss: _Season, t: int, zr: float, fcan: float) -> SchedulerInput:
        """What the scheduler of season ``ss`` sees on day ``t`` (and its records of it)."""
        cfg, dyn = self.config, self.dynamics
        x_seen = ss.actual.heads if ss.est is None else ss.est.x
        th_seen = dyn.theta_rz(x_seen, zr)
        ss.rec["theta_rz_seen"][t] = th_seen.cpu().numpy()
        ss.rec["theta_rz_true_start"][t] = dyn.theta_rz(ss.actual.heads, zr).cpu().numpy()
        forecast = hz_zr = hz_fc = None
        horizon = season_forecast_horizon(cfg.forecast_horizon, ss.scheduler)
        if horizon is not None:
            i = self.i0 + t
            hz = min(horizon, len(self.weather) - i)
            doy_hz = torch.as_tensor(self.weather.day_of_year[i : i + hz])
            hz_zr = cfg.crop_schedule.rooting_depth(doy_hz).to(torch.float64)
            hz_fc = cfg.crop_schedule.canopy(doy_hz).to(torch.float64)
            forecast = forecast_weather(
                self.rain_all,
                self.et0_all,
                i,
                hz,
                kc=self.kc_all,
                noise=cfg.forecast_noise,
                generator=ss.g_fc,
            )
        return SchedulerInput(
            day=t,
            date=self.dates[t],
            heads=x_seen.clone(),
            theta_rz=th_seen,
            theta=dyn.theta(x_seen),
            rain_mm=float(ss.rain_o[t]),
            et0_mm=float(ss.et0_o[t]),
            kc=float(ss.kc_o[t]),
            root_depth=zr,
            field=self.field,
            forecast=forecast,
            canopy_fraction=fcan,
            horizon_root_depth=hz_zr,
            horizon_canopy=hz_fc,
        )

    def _result(self, ss: _Season, rain, et0, kc, zr_all) -> SeasonResult:
        rec = ss.rec
        return SeasonResult(
            scheduler=ss.name,
            field=self.field,
            dates=self.dates,
            decision=ss.decision,
            irrigation_mm=rec["irrigation_mm"],
            theta_rz_true=rec["theta_rz_true"],
            theta_rz_est=rec["theta_rz_est"],
            rain_mm=rain.cpu().numpy(),
            et0_mm=et0.cpu().numpy(),
            kc=kc.cpu().numpy(),
            prescribed_mm=rec["prescribed_mm"],
            theta_rz_seen=rec["theta_rz_seen"],
            theta_rz_true_start=rec["theta_rz_true_start"],
            sensor=rec["sensor"],
            rain_obs_mm=ss.rain_o.cpu().numpy(),
            et0_obs_mm=ss.et0_o.cpu().numpy(),
            kc_obs=ss.kc_o.cpu().numpy(),
            root_depth=zr_all.cpu().numpy(),
            balance=ss.bal,
            estimator=self.config.estimator,
            seed=ss.seed,
            weather_source=self.weather.label,
            wall_s=time.perf_counter() - ss.t_start,
            training_run=getattr(ss.scheduler, "run_dir", None),
        )

    def run_many(
        self,
        schedulers: Sequence[Scheduler] | Callable[[], Sequence[Scheduler]],
        seeds: Sequence[int] = (0,),
        **kwargs,
    ) -> dict[str, list[SeasonResult]]:
        """Every scheduler on every seed: ``{name: [result per seed]}``.

        Schedulers with a ``spawn()`` method (the built-in ones) run all their seeds, and all
        of them, in one batch (:meth:`run_batch`); others run seed after seed.
        """
        out: dict[str, list[SeasonResult]] = {}
        batch: list[tuple[Scheduler, int]] = []
        owners: list[str] = []
        for s in schedulers() if callable(schedulers) else schedulers:
            name = scheduler_name(s)
            out[name] = []
            if hasattr(s, "spawn"):
                for seed in seeds:
                    batch.append((s.spawn(), seed))
                    owners.append(name)
            else:
                out[name] = [self.run(s, seed, **kwargs) for seed in seeds]
        for name, res in zip(owners, self.run_batch(batch, **kwargs), strict=True):
            out[name].append(res)
        return out


@dataclass
class _Season:
    """The running state of one season of a batch."""

    scheduler: Scheduler
    name: str
    seed: int
    g_sensor: torch.Generator
    g_fc: torch.Generator
    actual: ActualField
    sensor: SoilMoistureSensor
    est: ZoneEKF | OpenLoopEstimator | None
    rain_o: Tensor
    et0_o: Tensor
    kc_o: Tensor
    rec: dict[str, np.ndarray]
    bal: dict[str, np.ndarray]
    decision: np.ndarray
    t_start: float


def season_forecast_horizon(configured: int | None, scheduler: Scheduler) -> int | None:
    """Forecast days a season issues to ``scheduler`` each day (lead 0 = today; ``None``: none).

    The config's ``forecast_horizon``, or more when the scheduler asks for more through a
    ``forecast_horizon`` attribute (trained agents that observe K forecast days need K + 1,
    :attr:`~scmarl.schedulers.rl.RLScheduler.forecast_horizon`). A scheduler asking for none
    leaves the config's horizon as it is.

    Examples:
        >>> from scmarl.schedulers import TriggeredScheduler
        >>> season_forecast_horizon(None, TriggeredScheduler()), season_forecast_horizon(14, None)
        (None, 14)
        >>> class Needs4:
        ...     forecast_horizon = 4
        >>> season_forecast_horizon(None, Needs4()), season_forecast_horizon(14, Needs4())
        (4, 14)
    """
    need = getattr(scheduler, "forecast_horizon", None)
    if need is None:
        return None if configured is None else int(configured)
    return max(int(need), 0 if configured is None else int(configured))


def _decide_all(schedulers: Sequence[Scheduler], states: Sequence[SchedulerInput]) -> list:
    """Every season's decision; seasons whose schedulers share a class with ``decide_batch``
    and the same ``batch_key`` are decided in one call."""
    out: list = [None] * len(states)
    groups: dict[tuple, list[int]] = {}
    for i, sched in enumerate(schedulers):
        key = getattr(sched, "batch_key", None)
        if key is not None and hasattr(type(sched), "decide_batch"):
            groups.setdefault((type(sched), key), []).append(i)
        else:
            out[i] = sched.decide(states[i])
    for (cls, _), idx in groups.items():
        decisions = cls.decide_batch([schedulers[i] for i in idx], [states[i] for i in idx])
        for i, d in zip(idx, decisions, strict=True):
            out[i] = d
    return out


_REC_ZONE = (
    "prescribed_mm",
    "irrigation_mm",
    "theta_rz_seen",
    "theta_rz_true_start",
    "theta_rz_true",
    "theta_rz_est",
    "sensor",
)
