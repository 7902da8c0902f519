"""Today's irrigation for a real field: sensor history → EKF → scheduler → advice.

The morning of day D (docs/tutorials/your_field_every_morning.md):

1. **Warm-up.** The EKF starts on the season's first day S (``config.season.start``) from the
   evaluation's initial estimate (the field's initial heads × 1.05 by default) and runs day by
   day to D. Each day t < D it predicts with the observed weather of t and the irrigation
   applied on t, then updates with the readings dated t + 1. A reading dated t is the soil on
   the morning of t, before that day's irrigation; a zone without a reading that day is a gap
   (prediction only). The irrigation applied on a past day is the irrigation log's (when one is
   given it is the whole truth: a day without an entry had none), else the advice stored for
   that day (assumed followed), else none (and the advice says so).
2. **Decision.** The scheduler sees exactly what it sees in the season-long evaluation on that
   day: the estimate, today's observed weather (rain, ET0, Kc from the temperatures), the
   rooting depth and canopy of the crop schedule, and, for schedulers that plan ahead, the
   forecast. The constraints are enforced as in the evaluation
   (:func:`~scmarl.schedulers.base.enforce_decision`).
3. **Projection.** θ_RZ of each zone over the next ``projection_days`` days, with today's
   advice and without it (no irrigation after today in both), and with the scheduler's own plan
   where it has one. Days after today use the forecast where one covers them, else no rain and
   the mean ET0 of the last ``persistence_days`` observed days; Kc is held at today's value.

Every input of a day is hashed into a chain (:attr:`Advice.state_key`): the state of the
morning of D depends on the field, the settings and the weather, readings and irrigation of
S..D. With a store (:class:`~scmarl.advice.store.AdviceStore`) the warm-up starts from the
latest stored day whose chain hash still matches, and a day asked again with the same inputs
returns the stored advice without writing.

Consistency: advising every day of a season, with the season's sensor readings and observed
weather, and following the advice, gives the schedule of the season-long evaluation on the
same inputs (``tests/test_advice.py``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from datetime import date, timedelta
from typing import Any

import numpy as np
import torch
from torch import Tensor

from scmarl.crop.kc import series_kc
from scmarl.dynamics import FieldDynamics
from scmarl.estimation.ekf import ZoneEKF
from scmarl.estimation.sensor import SoilMoistureSensor
from scmarl.estimation.sensor_log import SensorLog
from scmarl.evaluation.season import scaled_heads, season_forecast_horizon, theta_offset_heads
from scmarl.field import Field
from scmarl.physics.solver import DailyForcing
from scmarl.provenance import canonical_json, field_sha256
from scmarl.schedulers.base import Scheduler, SchedulerInput, enforce_decision, scheduler_name
from scmarl.settings.advice import AdviceConfig
from scmarl.weather.forecast import Forecast
from scmarl.weather.forecast_table import ForecastTable
from scmarl.weather.series import WeatherSeries

#: Where a projected day's weather came from (:attr:`Projection.weather_source`).
OBSERVED, FORECAST, PERSISTENCE = "observed", "forecast", "persistence"


def _sha(*parts: str) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(p.encode())
        h.update(b"\x00")
    return h.hexdigest()


def _numbers(a: np.ndarray | Tensor) -> list[float | None]:
    """Floats for JSON (exact), NaN as ``None``."""
    arr = np.asarray(a.detach().cpu() if isinstance(a, Tensor) else a, dtype=np.float64)
    return [None if not np.isfinite(v) else float(v) for v in arr.reshape(-1)]


@dataclass(frozen=True)
class Projection:
    """θ_RZ of every zone over the days from today.

    Attributes:
        dates: the projected days (today first) ``[H]``.
        with_advice: θ_RZ at the end of each day (the next morning) with today's advice
            ``[H, M]``.
        without_advice: the same without any irrigation today ``[H, M]``.
        with_plan: the same following the scheduler's own plan (``None`` if it has none).
        weather_source: per day :data:`OBSERVED`, :data:`FORECAST` or :data:`PERSISTENCE`.
    """

    dates: tuple[date, ...]
    with_advice: np.ndarray
    without_advice: np.ndarray
    with_plan: np.ndarray | None
    weather_source: tuple[str, ...]


@dataclass(frozen=True)
class WarmUp:
    """How the estimate of today was reached.

    Attributes:
        season_start: the EKF's first day.
        days: days the EKF advanced in this call (0 when today came from the store).
        resumed_from: the stored day the warm-up started from (``None``: the season start).
        reading_days: days with at least one reading, season start to today.
        gap_cells: (day, zone) cells without a reading, season start to today.
        assumed_no_irrigation: past days without an irrigation-log entry or stored advice
            (no irrigation assumed).
        no_history: no reading at all up to today: the estimate is the model run from the
            initial estimate.
        dates: the mornings the EKF passed in this call (the first one and each one it
            advanced to, today included) ``[K]``.
        theta_rz: the estimated θ_RZ of those mornings ``[K, M]``.
        theta_rz_std: its standard deviation ``[K, M]``.
    """

    season_start: date
    days: int
    resumed_from: date | None
    reading_days: int
    gap_cells: int
    assumed_no_irrigation: tuple[date, ...]
    no_history: bool
    dates: tuple[date, ...] = ()
    theta_rz: np.ndarray | None = None
    theta_rz_std: np.ndarray | None = None


@dataclass(frozen=True)
class Advice:
    """Today's advice for a field.

    Attributes:
        day: the day advised.
        field_name: the field's label.
        field_id: :func:`~scmarl.provenance.field_sha256` of the field.
        zone_names: the zones ``[M]``.
        scheduler: the scheduler's label.
        irrigate: today's field-wide decision c.
        amounts_mm: each zone's amount today ``[M]`` [mm] (0 when not irrigating).
        prescribed_mm: the amounts as the scheduler returned them, before the constraints.
        theta_rz: estimated θ_RZ this morning ``[M]``.
        theta_rz_std: its standard deviation (first order, from the EKF covariance) ``[M]``.
        band_lo, band_hi: each zone's target band ``[M]``.
        depths_m: node depths ``[N]`` [m].
        theta_profile: estimated θ per node ``[M, N]``.
        theta_profile_std: its standard deviation ``[M, N]``.
        root_depth: rooting depth today [m].
        weather: today's observed rain, ET0 and Kc.
        projection: the θ_RZ projection.
        reasons: the advice in words.
        warm_up: how the estimate was reached.
        state_key: hash chain of every input up to this morning.
        inputs_sha256: hash of everything the advice depends on.
        version: the store's version of this day (``None`` without a store).
        stored_new: whether this call wrote the stored version (``False``: asked before).
    """

    day: date
    field_name: str
    field_id: str
    zone_names: tuple[str, ...]
    scheduler: str
    irrigate: bool
    amounts_mm: np.ndarray
    prescribed_mm: np.ndarray
    theta_rz: np.ndarray
    theta_rz_std: np.ndarray
    band_lo: np.ndarray
    band_hi: np.ndarray
    depths_m: np.ndarray
    theta_profile: np.ndarray
    theta_profile_std: np.ndarray
    root_depth: float
    weather: dict[str, float]
    projection: Projection
    reasons: tuple[str, ...]
    warm_up: WarmUp
    state_key: str
    inputs_sha256: str
    version: int | None = None
    stored_new: bool | None = None

    def to_json(self) -> dict[str, Any]:
        """The advice as JSON-able data (floats exact; see :meth:`from_json`)."""
        p, w = self.projection, self.warm_up
        return {
            "day": self.day.isoformat(),
            "field_name": self.field_name,
            "field_id": self.field_id,
            "zones": list(self.zone_names),
            "scheduler": self.scheduler,
            "irrigate": self.irrigate,
            "amounts_mm": _numbers(self.amounts_mm),
            "prescribed_mm": _numbers(self.prescribed_mm),
            "theta_rz": _numbers(self.theta_rz),
            "theta_rz_std": _numbers(self.theta_rz_std),
            "band_lo": _numbers(self.band_lo),
            "band_hi": _numbers(self.band_hi),
            "depths_m": _numbers(self.depths_m),
            "theta_profile": [_numbers(r) for r in self.theta_profile],
            "theta_profile_std": [_numbers(r) for r in self.theta_profile_std],
            "root_depth_m": self.root_depth,
            "weather": dict(self.weather),
            "projection": {
                "dates": [d.isoformat() for d in p.dates],
                "with_advice": [_numbers(r) for r in p.with_advice],
                "without_advice": [_numbers(r) for r in p.without_advice],
                "with_plan": None if p.with_plan is None else [_numbers(r) for r in p.with_plan],
                "weather_source": list(p.weather_source),
            },
            "reasons": list(self.reasons),
            "warm_up": {
                "season_start": w.season_start.isoformat(),
                "days": w.days,
                "resumed_from": None if w.resumed_from is None else w.resumed_from.isoformat(),
                "reading_days": w.reading_days,
                "gap_cells": w.gap_cells,
                "assumed_no_irrigation": [d.isoformat() for d in w.assumed_no_irrigation],
                "no_history": w.no_history,
                "dates": [d.isoformat() for d in w.dates],
                "theta_rz": None if w.theta_rz is None else [_numbers(r) for r in w.theta_rz],
                "theta_rz_std": None
                if w.theta_rz_std is None
                else [_numbers(r) for r in w.theta_rz_std],
            },
            "state_key": self.state_key,
            "inputs_sha256": self.inputs_sha256,
            "version": self.version,
            "stored_new": self.stored_new,
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Advice:
        """Inverse of :meth:`to_json`."""

        def arr(v) -> np.ndarray:
            return np.array(
                [[np.nan if x is None else x for x in r] for r in v]
                if v and isinstance(v[0], list)
                else [np.nan if x is None else x for x in v],
                dtype=np.float64,
            )

        p, w = data["projection"], data["warm_up"]

        def day(s):
            return None if s is None else date.fromisoformat(s)

        return cls(
            day=date.fromisoformat(data["day"]),
            field_name=data["field_name"],
            field_id=data["field_id"],
            zone_names=tuple(data["zones"]),
            scheduler=data["scheduler"],
            irrigate=bool(data["irrigate"]),
            amounts_mm=arr(data["amounts_mm"]),
            prescribed_mm=arr(data["prescribed_mm"]),
            theta_rz=arr(data["theta_rz"]),
            theta_rz_std=arr(data["theta_rz_std"]),
            band_lo=arr(data["band_lo"]),
            band_hi=arr(data["band_hi"]),
            depths_m=arr(data["depths_m"]),
            theta_profile=arr(data["theta_profile"]),
            theta_profile_std=arr(data["theta_profile_std"]),
            root_depth=float(data["root_depth_m"]),
            weather=dict(data["weather"]),
            projection=Projection(
                dates=tuple(date.fromisoformat(d) for d in p["dates"]),
                with_advice=arr(p["with_advice"]),
                without_advice=arr(p["without_advice"]),
                with_plan=None if p["with_plan"] is None else arr(p["with_plan"]),
                weather_source=tuple(p["weather_source"]),
            ),
            reasons=tuple(data["reasons"]),
            warm_up=WarmUp(
                season_start=date.fromisoformat(w["season_start"]),
                days=int(w["days"]),
                resumed_from=day(w["resumed_from"]),
                reading_days=int(w["reading_days"]),
                gap_cells=int(w["gap_cells"]),
                assumed_no_irrigation=tuple(
                    date.fromisoformat(d) for d in w["assumed_no_irrigation"]
                ),
                no_history=bool(w["no_history"]),
                dates=tuple(date.fromisoformat(d) for d in w.get("dates", ())),
                theta_rz=None if w.get("theta_rz") is None else arr(w["theta_rz"]),
                theta_rz_std=None if w.get("theta_rz_std") is None else arr(w["theta_rz_std"]),
            ),
            state_key=data["state_key"],
            inputs_sha256=data["inputs_sha256"],
            version=data.get("version"),
            stored_new=data.get("stored_new"),
        )


def _state_bytes(key: str, x: Tensor, p: Tensor) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, key=np.array(key), x=x.detach().cpu().numpy(), P=p.detach().cpu().numpy())
    return buf.getvalue()


def _read_state(blob: bytes) -> tuple[str, np.ndarray, np.ndarray] | None:
    """(key, x, P) of a stored state, ``None`` if it is not one of ours."""
    try:
        with np.load(io.BytesIO(blob), allow_pickle=False) as z:
            return str(z["key"]), z["x"], z["P"]
    except (ValueError, OSError, KeyError):
        return None


class Advisor:
    """Advises a field day by day with one scheduler.

    Args:
        field: the field.
        scheduler: any :class:`~scmarl.schedulers.Scheduler` (a rule, trained agents, an MPC
            scheduler); ``reset()`` is called before each warm-up.
        config: :class:`~scmarl.settings.advice.AdviceConfig`.
        field_name: the field's label in outputs.
        scheduler_id: what identifies the scheduler in the inputs hash (default its name; a
            trained run adds its checkpoint's hash).
        needs_forecast: give the scheduler the forecast (schedulers that plan ahead need it;
            a scheduler that asks for forecast days itself, e.g. trained agents of a run with
            ``forecast_days`` K > 0 (``forecast_horizon`` = K + 1), gets it anyway).
        device: device of the simulation tensors.

    Examples:
        >>> from datetime import date
        >>> from scmarl.evaluation.season import load_evaluation_weather
        >>> from scmarl.schedulers import TriggeredScheduler
        >>> advisor = Advisor(Field.lethbridge(), TriggeredScheduler())
        >>> a = advisor.advise(date(2022, 5, 20), load_evaluation_weather())
        >>> a.irrigate, len(a.projection.dates), a.warm_up.no_history
        (False, 14, True)
    """

    def __init__(
        self,
        field: Field,
        scheduler: Scheduler,
        config: AdviceConfig | None = None,
        *,
        field_name: str = "field",
        scheduler_id: str | None = None,
        needs_forecast: bool = False,
        device: torch.device | str | None = None,
    ):
        self.field = field
        self.scheduler = scheduler
        self.config = config or AdviceConfig()
        self.field_name = field_name
        self.field_id = field_sha256(field)
        self.scheduler_label = scheduler_name(scheduler)
        self.scheduler_id = scheduler_id or self.scheduler_label
        self.needs_forecast = bool(needs_forecast) or bool(
            getattr(scheduler, "forecast_horizon", None)
        )
        #: Forecast days given to the scheduler: the config's, or more if it asks for more.
        self.forecast_horizon = int(
            season_forecast_horizon(self.config.forecast_horizon, scheduler)
            or self.config.forecast_horizon
        )
        self.device = device
        season = self.config.season
        self.dynamics = FieldDynamics(field, season.solver, device=device)
        self.sensor = SoilMoistureSensor(field, season.sensor, device=device)
        self._base_key = _sha(
            "scmarl-advice-v1",
            self.field_id,
            canonical_json(
                {
                    "ekf": asdict(season.ekf),
                    "sensor": asdict(season.sensor),
                    "solver": asdict(season.solver),
                    "crop": repr(season.crop_schedule),
                    "start": list(season.start),
                    "initial_estimate": [
                        season.initial_estimate,
                        season.initial_head_factor,
                        season.initial_theta_offset,
                    ],
                }
            ),
        )

    # ------------------------------------------------------------------ pieces
    def initial_estimate(self) -> Tensor:
        """The EKF's first estimate: the evaluation's rule applied to the field's initial heads."""
        s = self.config.season
        h0 = self.field.initial_heads(device=self.device)
        if s.initial_estimate == "truth":
            return h0.clone()
        if s.initial_estimate == "scaled":
            return scaled_heads(h0, s.initial_head_factor)
        soil = self.field.soil_parameters(torch.float64, self.device)
        return theta_offset_heads(h0, soil, s.initial_theta_offset)

    def season_start(self, today: date) -> date:
        return date(today.year, *self.config.season.start)

    def _crop(self, days: list[date]) -> tuple[Tensor, Tensor]:
        doy = torch.tensor([d.timetuple().tm_yday for d in days])
        cs = self.config.season.crop_schedule
        return cs.rooting_depth(doy).cpu(), cs.canopy(doy).cpu()

    def _observed(self, weather: WeatherSeries, start: date, today: date, forecast):
        """(rain, ET0, Kc) tensors of ``start..today`` from the weather (today possibly from the
        forecast's first day)."""
        if weather.start > start:
            raise ValueError(
                f"the weather ({weather.source or weather.station or 'series'}) starts on "
                f"{weather.start}, after the season start {start}: the EKF starts there"
            )
        if weather.end < today:
            weather = _extend_with_forecast(weather, today, forecast)
        kc = series_kc(weather).to(torch.float64)
        i0, i1 = weather.index_of(start), weather.index_of(today)
        sl = slice(i0, i1 + 1)
        rain = torch.tensor(weather.precip_mm[sl], dtype=torch.float64)
        et0 = torch.tensor(weather.et0_mm[sl], dtype=torch.float64)
        return rain, et0, kc[sl]

    def _forecast_missing(self, day: date) -> str:
        """Why the scheduler needs a forecast covering ``day`` (the error without one)."""
        k = int(getattr(self.scheduler, "forecast_days", 0) or 0)
        why = (
            f"observes a {k}-day weather forecast (its training run's forecast_days={k})"
            if k
            else "plans ahead"
        )
        return (
            f"scheduler {self.scheduler_label!r} {why} and needs a forecast covering {day} "
            "(--forecast FILE)"
        )

    def _forecast_input(self, forecast: ForecastTable, day: date, kc_today: float):
        if not self.needs_forecast:
            return None
        issued = forecast.latest(day)
        if issued is None:
            raise ValueError(self._forecast_missing(day))
        part = issued.starting(day, self.forecast_horizon)
        h = len(part.dates)
        return Forecast(
            rain_mm=torch.tensor(part.precip_mm, dtype=torch.float64),
            et0_mm=torch.tensor(part.et0_mm, dtype=torch.float64),
            kc=torch.full((h,), float(kc_today), dtype=torch.float64),
            tavg_c=None if part.tavg_c is None else torch.tensor(part.tavg_c, dtype=torch.float64),
            lead=torch.arange(h),
        )

    def _input(self, t, day, ekf, rain, et0, kc, zr, fcan, forecast) -> SchedulerInput:
        """What the scheduler sees on day ``t`` (``forecast=None``: a past day, remembered
        without the forecast it had)."""
        dyn = self.dynamics
        x = ekf.x
        fc = None if forecast is None else self._forecast_input(forecast, day, float(kc[t]))
        hz_zr = hz_fc = None
        if fc is not None:
            hz_days = [day + timedelta(days=k) for k in range(int(fc.rain_mm.shape[-1]))]
            hz_zr, hz_fc = (v.to(torch.float64) for v in self._crop(hz_days))
        return SchedulerInput(
            day=t,
            date=day,
            heads=x.clone(),
            theta_rz=dyn.theta_rz(x, float(zr[t])),
            theta=dyn.theta(x),
            rain_mm=float(rain[t]),
            et0_mm=float(et0[t]),
            kc=float(kc[t]),
            root_depth=float(zr[t]),
            field=self.field,
            forecast=fc,
            canopy_fraction=float(fcan[t]),
            horizon_root_depth=hz_zr,
            horizon_canopy=hz_fc,
        )

    # ------------------------------------------------------------------ the day
    def advise(
        self,
        today: date,
        weather: WeatherSeries,
        readings: SensorLog | None = None,
        forecast: ForecastTable | None = None,
        applied: Mapping[date, Any] | None = None,
        *,
        store=None,
    ) -> Advice:
        """Today's advice.

        Args:
            today: the day to advise (on or after the season start).
            weather: the observed weather, from the season start (or before) to today (or to
                yesterday when the forecast covers today).
            readings: the sensor history (readings dated after today are refused).
            forecast: forecasts (:class:`~scmarl.weather.forecast_table.ForecastTable`).
            applied: the irrigation log: day → amounts per zone [mm] actually applied; when
                given it is the whole truth (a past day without an entry had no irrigation).
                Without it the stored advice of a past day counts as applied.
            store: an :class:`~scmarl.advice.store.AdviceStore` (the field must be registered):
                the warm-up resumes from it and today's advice is recorded in it.

        Raises:
            ValueError: a day before the season start, weather that does not cover the
                season, readings of another field or after today, a missing forecast.
        """
        m = self.field.n_zones
        start = self.season_start(today)
        if today < start:
            raise ValueError(
                f"{today} is before the season start {start} (AdviceConfig.season.start)"
            )
        if readings is not None:
            if tuple(readings.zone_names) != self.field.zone_names:
                raise ValueError(
                    f"the sensor log has zones {readings.zone_names}, the field "
                    f"{self.field.zone_names}"
                )
            later = [d for d in readings.dates if d > today]
            if later:
                raise ValueError(
                    f"the sensor log has readings dated after {today} (first: {later[0]}); "
                    "a reading cannot be from the future"
                )
        rain, et0, kc = self._observed(weather, start, today, forecast)
        days = [start + timedelta(days=k) for k in range((today - start).days + 1)]
        zr, fcan = self._crop(days)
        n = len(days)

        def reading(day: date) -> np.ndarray:
            if readings is None:
                return np.full(m, np.nan)
            return np.asarray(readings.on(day), dtype=np.float64)

        # The irrigation of each past day: the log (a day without rows: none), else the stored
        # advice (assumed followed), else none (said).
        amounts: list[np.ndarray] = []
        assumed: list[date] = []
        for day in days[:-1]:
            a = None if applied is None else applied.get(day, np.zeros(m))
            if a is None and store is not None:
                rec = store.latest(self.field_id, day)
                if rec is not None:
                    a = rec.advice["amounts_mm"]
            if a is None:
                assumed.append(day)
                a = np.zeros(m)
            a = np.asarray(a, dtype=np.float64).reshape(-1)
            if a.shape != (m,) or not np.isfinite(a).all():
                raise ValueError(f"the irrigation of {day} must be {m} finite amounts, got {a}")
            amounts.append(a)
        obs = [reading(d) for d in days]
        keys = [_sha(self._base_key, canonical_json(_numbers(obs[0])))]
        for t in range(1, n):
            step = {
                "weather": [float(rain[t - 1]), float(et0[t - 1]), float(kc[t - 1])],
                "applied": _numbers(amounts[t - 1]),
                "reading": _numbers(obs[t]),
            }
            keys.append(_sha(keys[t - 1], canonical_json(step)))

        inputs = _sha(
            keys[-1],
            self.scheduler_id,
            canonical_json(
                {
                    "today": [float(rain[-1]), float(et0[-1]), float(kc[-1])],
                    "forecast": None if forecast is None else forecast.sha256(),
                    "projection": [self.config.projection_days, self.config.persistence_days],
                    "horizon": self.forecast_horizon if self.needs_forecast else None,
                }
            ),
        )
        if store is not None:  # asked before with the same inputs: the stored advice, nothing new
            rec = store.latest(self.field_id, today)
            if rec is not None and rec.inputs_sha256 == inputs:
                return _with(Advice.from_json(rec.advice), version=rec.version, stored_new=False)
        # Warm-up: from the latest stored morning whose chain hash matches (when the scheduler
        # keeps no memory of past days), else from the season start.
        remembers = hasattr(self.scheduler, "remember")
        first, ekf, resumed = 0, None, None
        if store is not None and not remembers:
            for t in range(n - 1, -1, -1):
                rec = store.latest(self.field_id, days[t])
                got = None if rec is None else _read_state(rec.state)
                if got is not None and got[0] == keys[t]:
                    ekf = ZoneEKF(
                        self.field,
                        torch.as_tensor(got[1]),
                        self.config.season.ekf,
                        self.dynamics,
                        self.sensor,
                        self.device,
                    )
                    ekf.x = torch.as_tensor(got[1], dtype=torch.float64, device=self.device)
                    ekf.P = torch.as_tensor(got[2], dtype=torch.float64, device=self.device)
                    first, resumed = t, days[t]
                    break
        if ekf is None:
            ekf = ZoneEKF(
                self.field,
                self.initial_estimate(),
                self.config.season.ekf,
                self.dynamics,
                self.sensor,
                self.device,
            )
            ekf.update(torch.as_tensor(obs[0]), skip_missing=True)
        if hasattr(self.scheduler, "reset"):
            self.scheduler.reset()
        track = [(first, *self._uncertainty(ekf, float(zr[first]), with_mean=True))]
        for t in range(first, n - 1):
            u = torch.as_tensor(amounts[t], dtype=torch.float64, device=self.device)
            if remembers:
                state = self._input(t, days[t], ekf, rain, et0, kc, zr, fcan, None)
                self.scheduler.remember(state, u)
            ekf.predict(DailyForcing(rain[t], u, et0[t], kc[t], float(zr[t]), float(fcan[t])))
            ekf.update(torch.as_tensor(obs[t + 1]), skip_missing=True)
            track.append((t + 1, *self._uncertainty(ekf, float(zr[t + 1]), with_mean=True)))

        # Today.
        t = n - 1
        if self.needs_forecast and forecast is None:
            raise ValueError(self._forecast_missing(today))
        state = self._input(t, today, ekf, rain, et0, kc, zr, fcan, forecast)
        decision = self.scheduler.decide(state)
        _, u_max = self.field.irrigation_bounds_mm(torch.float64, self.device)
        c, presc, u = enforce_decision(decision, m, u_max)
        proj = self._project(ekf.x, today, u, rain, et0, kc, weather, forecast)
        th_std, prof_std = self._uncertainty(ekf, float(zr[t]))
        lo, hi = (b.cpu().numpy() for b in self.field.band())
        seen = np.array([np.isfinite(o).any() for o in obs])
        fc_used = None
        if forecast is not None:
            issued = forecast.latest(today)
            fc_used = None if issued is None else issued.issue_date.isoformat()
        warm = WarmUp(
            season_start=start,
            days=n - 1 - first,
            resumed_from=resumed,
            reading_days=int(seen.sum()),
            gap_cells=int(sum(int(np.isnan(o).sum()) for o in obs)),
            assumed_no_irrigation=tuple(assumed),
            no_history=not bool(seen.any()),
            dates=tuple(days[k] for k, _, _, _ in track),
            theta_rz=np.stack([mean for _, mean, _, _ in track]),
            theta_rz_std=np.stack([sd for _, _, sd, _ in track]),
        )
        x = ekf.x
        advice = Advice(
            day=today,
            field_name=self.field_name,
            field_id=self.field_id,
            zone_names=self.field.zone_names,
            scheduler=self.scheduler_label,
            irrigate=c,
            amounts_mm=u.cpu().numpy(),
            prescribed_mm=presc.cpu().numpy(),
            theta_rz=self.dynamics.theta_rz(x, float(zr[t])).cpu().numpy(),
            theta_rz_std=th_std,
            band_lo=lo,
            band_hi=hi,
            depths_m=self.field.grid.depths_tensor().cpu().numpy(),
            theta_profile=self.dynamics.theta(x).cpu().numpy(),
            theta_profile_std=prof_std,
            root_depth=float(zr[t]),
            weather={
                "rain_mm": float(rain[t]),
                "et0_mm": float(et0[t]),
                "kc": float(kc[t]),
                "forecast_issued": fc_used,
            },
            projection=proj,
            reasons=(),
            warm_up=warm,
            state_key=keys[-1],
            inputs_sha256=inputs,
        )
        advice = _with(advice, reasons=tuple(explain(advice)))
        if store is None:
            return advice
        rec, created = store.record_day(
            self.field_id, today, inputs, _state_bytes(keys[-1], x, ekf.P), _stored(advice)
        )
        stored = Advice.from_json(rec.advice)
        return _with(stored, version=rec.version, stored_new=created, warm_up=advice.warm_up)

    def _uncertainty(self, ekf: ZoneEKF, zr: float, *, with_mean: bool = False) -> tuple:
        """Standard deviations of θ_RZ ``[M]`` and of θ per node ``[M, N]`` (first order);
        ``with_mean``: (θ_RZ, its sd, the nodes' sd)."""
        with torch.enable_grad():
            x = ekf.x.detach().clone().requires_grad_(True)
            (j,) = torch.autograd.grad(self.dynamics.theta_rz(x, zr).sum(), x)
            x2 = ekf.x.detach().clone().requires_grad_(True)
            (g,) = torch.autograd.grad(self.dynamics.theta(x2).sum(), x2)
        p = ekf.P
        var = torch.einsum("mn,mnk,mk->m", j, p, j).clamp(min=0.0)
        node = g.abs() * torch.diagonal(p, dim1=-2, dim2=-1).clamp(min=0.0).sqrt()
        sd, node_sd = var.sqrt().cpu().numpy(), node.cpu().numpy()
        if with_mean:
            return self.dynamics.theta_rz(ekf.x, zr).cpu().numpy(), sd, node_sd
        return sd, node_sd

    def _project(self, x, today, u, rain, et0, kc, weather, forecast) -> Projection:
        """θ_RZ over ``projection_days`` from this morning's estimate."""
        cfg, m = self.config, self.field.n_zones
        h = cfg.projection_days
        dates = [today + timedelta(days=k) for k in range(h)]
        zr, fcan = self._crop(dates)
        issued = None if forecast is None else forecast.latest(today)
        et0_persist = float(et0[-cfg.persistence_days :].mean())
        days_w, source = [], []
        for k, d in enumerate(dates):
            if k == 0:
                days_w.append((float(rain[-1]), float(et0[-1])))
                source.append(OBSERVED)
            elif issued is not None and issued.dates[0] <= d <= issued.dates[-1]:
                i = issued.dates.index(d)
                days_w.append((float(issued.precip_mm[i]), float(issued.et0_mm[i])))
                source.append(FORECAST)
            else:
                days_w.append((0.0, et0_persist))
                source.append(PERSISTENCE)
        kc_today = float(kc[-1])
        plan = _scheduler_plan(self.scheduler, m, h)
        zero = torch.zeros(m, dtype=torch.float64, device=x.device)
        runs = {"with": [u] + [zero] * (h - 1), "without": [zero] * h}
        if plan is not None:
            runs["plan"] = [torch.as_tensor(p, dtype=torch.float64) for p in plan]
        out = {}
        with torch.no_grad():
            for name, us in runs.items():
                heads, rows = x.detach(), []
                for k in range(h):
                    r, e = days_w[k]
                    f = DailyForcing(r, us[k], e, kc_today, float(zr[k]), float(fcan[k]))
                    heads = self.dynamics.step(heads, f).heads
                    rows.append(self.dynamics.theta_rz(heads, float(zr[k])).cpu().numpy())
                out[name] = np.stack(rows)
        return Projection(
            dates=tuple(dates),
            with_advice=out["with"],
            without_advice=out["without"],
            with_plan=out.get("plan"),
            weather_source=tuple(source),
        )


def _with(advice: Advice, **changes) -> Advice:
    return dataclasses.replace(advice, **changes)


def _stored(advice: Advice) -> dict[str, Any]:
    """The JSON kept in the store (without the per-call fields)."""
    d = advice.to_json()
    d.pop("version"), d.pop("stored_new")
    return d


def _scheduler_plan(scheduler, m: int, h: int) -> list[np.ndarray] | None:
    """The amounts ``[M]`` per projected day of the scheduler's own plan (MPC schedulers log
    their plan: decisions and the MPC's amounts), ``None`` if it has none."""
    log = getattr(scheduler, "log", None)
    if not log or "mpc_mm" not in log[-1]:
        return None
    entry = log[-1]
    decisions = list(entry.get("decisions", []))
    mm = np.asarray(entry["mpc_mm"], dtype=np.float64).reshape(m, -1)
    out = []
    for k in range(h):
        on = k < len(decisions) and k < mm.shape[1] and bool(decisions[k])
        out.append(mm[:, k] if on else np.zeros(m))
    return out


def _days_below(series: np.ndarray, lo: float) -> int | None:
    """Index of the first projected day whose θ_RZ is below ``lo`` (``None``: never)."""
    hits = np.nonzero(series < lo)[0]
    return int(hits[0]) if hits.size else None


def explain(advice: Advice) -> list[str]:
    """The advice in words: the decision, and for each zone where it stands and when it would
    leave its band (from the projection).

    Examples:
        >>> from scmarl.evaluation.season import load_evaluation_weather
        >>> from scmarl.schedulers import TriggeredScheduler
        >>> a = Advisor(Field.lethbridge(), TriggeredScheduler()).advise(
        ...     date(2022, 5, 20), load_evaluation_weather())
        >>> explain(a)[0]
        'No irrigation today.'
    """
    p = advice.projection
    h = len(p.dates)
    out = []
    if advice.irrigate:
        parts = [
            f"{z} {u:.1f} mm" for z, u in zip(advice.zone_names, advice.amounts_mm, strict=True)
        ]
        out.append("Irrigate today: " + ", ".join(parts) + ".")
    else:
        out.append("No irrigation today.")
    for i, z in enumerate(advice.zone_names):
        lo, hi, th = advice.band_lo[i], advice.band_hi[i], advice.theta_rz[i]
        if th < lo:
            out.append(f"{z} is below its band now (θ_RZ {th:.3f} < {lo:.3f}).")
        elif th > hi:
            out.append(f"{z} is above its band now (θ_RZ {th:.3f} > {hi:.3f}).")
        k = _days_below(p.without_advice[:, i], lo)
        k_with = _days_below(p.with_advice[:, i], lo)
        if k is None:
            out.append(f"{z} stays above its band's floor for the next {h} days without water.")
            continue
        when = "by tonight" if k == 0 else f"in {k} day{'s' if k > 1 else ''} ({p.dates[k]:%d %b})"
        msg = f"{z} will leave its band {when} without irrigation"
        if advice.irrigate and advice.amounts_mm[i] > 0:
            msg += (
                f"; with today's {advice.amounts_mm[i]:.1f} mm it stays in the band for {h} days"
                if k_with is None
                else f"; with today's {advice.amounts_mm[i]:.1f} mm it leaves on "
                f"{p.dates[k_with]:%d %b}"
            )
        out.append(msg + ".")
    w = advice.warm_up
    if w.no_history:
        out.append(
            "No sensor reading up to today: the estimate is the model run from the initial "
            "estimate (the field's initial heads), without any correction."
        )
    if w.assumed_no_irrigation:
        out.append(
            f"{len(w.assumed_no_irrigation)} past day(s) have neither an irrigation-log entry "
            "nor stored advice: no irrigation was assumed on them."
        )
    return out


def _extend_with_forecast(
    weather: WeatherSeries, today: date, forecast: ForecastTable | None
) -> WeatherSeries:
    """The weather with its missing days up to today taken from the forecast (which must give
    temperatures, for Kc)."""
    need = [weather.end + timedelta(days=k) for k in range(1, (today - weather.end).days + 1)]
    issued = None if forecast is None else forecast.latest(need[0])
    if issued is None or issued.tavg_c is None or any(d not in issued.dates for d in need):
        raise ValueError(
            f"the weather ({weather.source or weather.station or 'series'}) ends on "
            f"{weather.end}; advising {today} needs the observed weather up to today, or a "
            "forecast with temperatures covering the missing days"
        )
    idx = [issued.dates.index(d) for d in need]
    return WeatherSeries.from_arrays(
        weather.start,
        np.concatenate([weather.tavg_c, issued.tavg_c[idx]]),
        np.concatenate([weather.precip_mm, issued.precip_mm[idx]]),
        np.concatenate([weather.et0_mm, issued.et0_mm[idx]]),
        station=weather.station,
        source=f"{weather.source or weather.station} + forecast {issued.issue_date}",
    )


__all__ = ["Advice", "Advisor", "Projection", "WarmUp", "explain"]
