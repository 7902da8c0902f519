"""Daily weather series: one station, one run of consecutive days (docs/model.md).

A :class:`WeatherSeries` holds, per day, the mean air temperature T [°C], the rain P [mm] and the
grass reference evapotranspiration ET0 [mm], plus any extra columns a reader keeps (ACIS source
flags, record completeness, comments). It is validated on construction:

* dates must be strictly consecutive (no missing day, no duplicate, no step backwards);
* every value must be a finite number (a missing value is refused unless the caller asked for the
  documented fill policy, see :data:`MISSING_POLICIES`);
* rain and ET0 must be ≥ 0 (a printed ``-0.0`` is zero and loads as ``0.0``);
* temperatures must lie in [:data:`TEMPERATURE_MIN_C`, :data:`TEMPERATURE_MAX_C`] (or the
  series' ``temperature_bounds``; the readers' ``allow_extreme=True`` accepts any finite value).

Missing values. The default policy ``"refuse"`` raises a :class:`ValueError`. The policy ``"fill"``
fills temperature and ET0 by linear interpolation in time between the nearest valid days (the
nearest valid value at either end of the series) and rain with zero; every filled cell is recorded
in :attr:`WeatherSeries.filled` and a :class:`MissingValueWarning` is issued, so a fill is never
silent. Missing *days* (a gap in the dates) are always an error.

Values are kept as read-only float64 NumPy arrays; :meth:`WeatherSeries.to_tensors` converts them
to torch tensors (float64 by default) on any device.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import date, timedelta
from pathlib import PurePath
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from scmarl.settings.weather import (  # re-exported: the missing-value policies live there
    DEFAULT_MISSING_POLICY,
    MISSING_POLICIES,
)

#: Lowest accepted daily mean air temperature [°C]. Far below any growing-season day in Alberta
#: (the data's coldest day is a few degrees below zero) yet above sensor-failure codes.
TEMPERATURE_MIN_C = -40.0
#: Highest accepted daily mean air temperature [°C]; above the Canadian record daily mean.
TEMPERATURE_MAX_C = 45.0
#: Conversion factor from mm/day to m/s (the solver's unit for ET0 and fluxes).
MM_PER_DAY_TO_M_PER_S = 1e-3 / 86400.0

#: Station name of a season drawn by the weather generator (no station behind it).
GENERATED_STATION = "generated"

#: The three core variables, in the order used throughout (attribute names).
CORE_VARIABLES = ("tavg_c", "precip_mm", "et0_mm")


class MissingValueWarning(UserWarning):
    """Issued whenever missing weather values are filled under the ``"fill"`` policy."""


@dataclass(frozen=True)
class FilledCell:
    """One value that the ``"fill"`` policy supplied.

    Attributes:
        day: date of the filled value.
        column: column label as it appears in the source (or the variable name).
        value: the value that was filled in.
        method: ``"linear"`` (interpolated in time), ``"nearest"`` (copied at a series end) or
            ``"zero"`` (rain).
        line: 1-based line number in the source file, if read from a file.
    """

    day: date
    column: str
    value: float
    method: str
    line: int | None = None


class WeatherTensors(NamedTuple):
    """A series as torch tensors, each ``[n_days]``.

    Attributes:
        tavg_c: daily mean air temperature [°C].
        precip_mm: rain [mm/day].
        et0_mm: reference evapotranspiration [mm/day].
        day_of_year: calendar day of year (1 = 1 January), integer tensor.
    """

    tavg_c: Tensor
    precip_mm: Tensor
    et0_mm: Tensor
    day_of_year: Tensor


def _where(source: str | None, index: int, day: date | None, line: int | None, column: str) -> str:
    """Location prefix of an error message."""
    parts = [source or "weather series"]
    if line is not None:
        parts.append(f"line {line}")
    else:
        parts.append(f"day index {index}" + (f" ({day.isoformat()})" if day else ""))
    parts.append(f"column {column!r}")
    return ", ".join(parts)


def check_dates(
    dates: Sequence[date],
    *,
    source: str | None = None,
    lines: Sequence[int] | None = None,
    column: str = "date",
) -> None:
    """Raise :class:`ValueError` unless ``dates`` are strictly consecutive days.

    Args:
        dates: the dates, in file order.
        source: name of the file or series, used in messages.
        lines: 1-based line number of each date (for messages), or ``None``.
        column: label of the date column, used in messages.

    Examples:
        >>> try:
        ...     check_dates([date(2022, 5, 1), date(2022, 5, 3)])
        ... except ValueError as e:
        ...     print(str(e).split(": ")[1])
        missing day(s) 2022-05-02 between 2022-05-01 and 2022-05-03
    """
    if len(dates) == 0:
        raise ValueError(f"{source or 'weather series'}: no days")
    one = timedelta(days=1)
    for i in range(1, len(dates)):
        prev, cur = dates[i - 1], dates[i]
        where = _where(source, i, cur, None if lines is None else lines[i], column)
        if cur == prev:
            raise ValueError(f"{where}: duplicate date {cur.isoformat()}")
        if cur < prev:
            raise ValueError(f"{where}: date {cur.isoformat()} comes after {prev.isoformat()}")
        if cur - prev != one:
            first, last = prev + one, cur - one
            gap = first.isoformat() if first == last else f"{first}..{last}"
            raise ValueError(
                f"{where}: missing day(s) {gap} between {prev.isoformat()} and {cur.isoformat()}"
            )


def check_values(
    name: str,
    values: np.ndarray,
    dates: Sequence[date],
    *,
    source: str | None = None,
    lines: Sequence[int] | None = None,
    column: str | None = None,
    allow_missing: bool = False,
    temperature_bounds: tuple[float, float] = (TEMPERATURE_MIN_C, TEMPERATURE_MAX_C),
) -> None:
    """Raise :class:`ValueError` at the first invalid value of one variable.

    Args:
        name: one of :data:`CORE_VARIABLES`; decides which physical check applies.
        values: float array ``[n_days]``; NaN marks a missing value.
        dates: the dates (for messages).
        source: file or series name (for messages).
        lines: 1-based line numbers (for messages), or ``None``.
        column: source column label (for messages); defaults to ``name``.
        allow_missing: if true, NaN entries are skipped (they will be filled).
        temperature_bounds: accepted [min, max] of temperature [°C].
    """
    column = column or name
    lo, hi = temperature_bounds
    for i, v in enumerate(values.tolist()):
        line = None if lines is None else lines[i]
        if math.isnan(v):
            if allow_missing:
                continue
            raise ValueError(
                f"{_where(source, i, dates[i], line, column)}: missing value (the default "
                "missing-value policy is 'refuse'; pass missing='fill', on the command line "
                "--weather-missing fill, to interpolate)"
            )
        if not math.isfinite(v):
            raise ValueError(f"{_where(source, i, dates[i], line, column)}: non-finite value {v}")
        if name == "tavg_c" and not lo <= v <= hi:
            raise ValueError(
                f"{_where(source, i, dates[i], line, column)}: temperature {v} °C outside the "
                f"plausible range [{lo}, {hi}] °C"
            )
        if name in ("precip_mm", "et0_mm") and v < 0:
            raise ValueError(
                f"{_where(source, i, dates[i], line, column)}: negative value {v} "
                f"({'rain' if name == 'precip_mm' else 'ET0'} must be >= 0)"
            )


def fill_missing(
    name: str,
    values: np.ndarray,
    dates: Sequence[date],
    *,
    lines: Sequence[int] | None = None,
    column: str | None = None,
) -> tuple[np.ndarray, list[FilledCell]]:
    """Apply the documented fill policy to one variable (NaN = missing).

    Rain is filled with zero; temperature and ET0 by linear interpolation in time between the
    nearest valid days, with the nearest valid value at either end.

    Returns:
        The filled copy and the list of filled cells.

    Examples:
        >>> d = [date(2022, 5, 1) + timedelta(days=i) for i in range(3)]
        >>> v, cells = fill_missing("tavg_c", np.array([10.0, np.nan, 14.0]), d)
        >>> v.tolist(), cells[0].method
        ([10.0, 12.0, 14.0], 'linear')
    """
    out = np.array(values, dtype=np.float64, copy=True)
    missing = np.isnan(out)
    if not missing.any():
        return out, []
    column = column or name
    idx = np.arange(out.size)
    if name == "precip_mm":
        out[missing] = 0.0
        methods = ["zero"] * int(missing.sum())
    else:
        valid = ~missing
        if not valid.any():
            raise ValueError(f"column {column!r}: every value is missing; nothing to interpolate")
        out[missing] = np.interp(idx[missing], idx[valid], out[valid])
        first, last = idx[valid][0], idx[valid][-1]
        methods = ["nearest" if (i < first or i > last) else "linear" for i in idx[missing]]
    cells = [
        FilledCell(
            day=dates[i],
            column=column,
            value=float(out[i]),
            method=m,
            line=None if lines is None else lines[i],
        )
        for i, m in zip(idx[missing].tolist(), methods, strict=True)
    ]
    return out, cells


def _readonly(values: Sequence[float] | np.ndarray, n: int, name: str) -> np.ndarray:
    arr = np.array(values, dtype=np.float64, copy=True).reshape(-1)
    if arr.size != n:
        raise ValueError(f"{name} has {arr.size} values but there are {n} dates")
    arr = arr + 0.0  # turns a printed -0.0 into 0.0
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class WeatherSeries:
    """A validated run of consecutive daily weather values.

    Attributes:
        dates: one :class:`datetime.date` per day, strictly consecutive.
        tavg_c: daily mean air temperature [°C], read-only float64 ``[n_days]``.
        precip_mm: rain [mm/day], ≥ 0.
        et0_mm: grass reference evapotranspiration ET0 [mm/day], ≥ 0.
        extra: optional extra columns (name → tuple of per-day values, numbers or strings).
        station: station name, if known.
        source: where the series came from (a file path), used in messages.
        filled: cells supplied by the ``"fill"`` missing-value policy (empty if none).
        temperature_bounds: the accepted temperature range [°C] the series was validated with
            (default [:data:`TEMPERATURE_MIN_C`, :data:`TEMPERATURE_MAX_C`]; a reader's
            ``allow_extreme=True`` widens it); kept by :meth:`between`.

    Examples:
        >>> s = WeatherSeries.from_arrays(date(2022, 5, 1), [11.0, 12.4], [0.0, 2.5], [3.4, 3.9])
        >>> len(s), s.dates[-1].isoformat(), s.day_of_year.tolist()
        (2, '2022-05-02', [121, 122])
        >>> s.to_tensors().precip_mm
        tensor([0.0000, 2.5000], dtype=torch.float64)
    """

    dates: tuple[date, ...]
    tavg_c: np.ndarray
    precip_mm: np.ndarray
    et0_mm: np.ndarray
    extra: Mapping[str, tuple] = field(default_factory=dict)
    station: str | None = None
    source: str | None = None
    filled: tuple[FilledCell, ...] = ()
    temperature_bounds: tuple[float, float] = field(
        default=(TEMPERATURE_MIN_C, TEMPERATURE_MAX_C), repr=False
    )

    def __post_init__(self) -> None:
        dates = tuple(self.dates)
        if not all(isinstance(d, date) for d in dates):
            raise ValueError(f"{self.source or 'weather series'}: dates must be datetime.date")
        object.__setattr__(self, "dates", dates)
        check_dates(dates, source=self.source)
        n = len(dates)
        for name in CORE_VARIABLES:
            arr = _readonly(getattr(self, name), n, name)
            check_values(
                name, arr, dates, source=self.source, temperature_bounds=self.temperature_bounds
            )
            object.__setattr__(self, name, arr)
        extra = {}
        for key, col in dict(self.extra).items():
            col = tuple(col)
            if len(col) != n:
                raise ValueError(f"extra column {key!r} has {len(col)} values, expected {n}")
            extra[key] = col
        object.__setattr__(self, "extra", extra)
        object.__setattr__(self, "filled", tuple(self.filled))

    @classmethod
    def from_arrays(
        cls,
        dates: Sequence[date] | date,
        tavg_c: Sequence[float] | np.ndarray,
        precip_mm: Sequence[float] | np.ndarray,
        et0_mm: Sequence[float] | np.ndarray,
        *,
        missing: str = DEFAULT_MISSING_POLICY,
        extra: Mapping[str, Sequence] | None = None,
        station: str | None = None,
        source: str | None = None,
        lines: Sequence[int] | None = None,
        columns: Mapping[str, str] | None = None,
        temperature_bounds: tuple[float, float] = (TEMPERATURE_MIN_C, TEMPERATURE_MAX_C),
    ) -> WeatherSeries:
        """Build a series from arrays, applying the missing-value policy (NaN = missing).

        Args:
            dates: the dates, or the first date (then consecutive days are generated).
            tavg_c: mean temperature [°C] per day.
            precip_mm: rain [mm] per day.
            et0_mm: ET0 [mm] per day.
            missing: ``"refuse"`` (default) or ``"fill"``; see the module docstring.
            extra: optional extra columns.
            station: station name.
            source: file or series name used in error messages.
            lines: 1-based source line per day, for error messages.
            columns: source column label per core variable, for error messages.
            temperature_bounds: accepted temperature range [°C].

        Returns:
            The validated series.
        """
        if missing not in MISSING_POLICIES:
            raise ValueError(f"missing must be one of {MISSING_POLICIES}, got {missing!r}")
        raw = {
            "tavg_c": np.asarray(tavg_c, dtype=np.float64).reshape(-1),
            "precip_mm": np.asarray(precip_mm, dtype=np.float64).reshape(-1),
            "et0_mm": np.asarray(et0_mm, dtype=np.float64).reshape(-1),
        }
        if isinstance(dates, date):
            n = raw["tavg_c"].size
            dates = [dates + timedelta(days=i) for i in range(n)]
        dates = list(dates)
        check_dates(dates, source=source, lines=lines, column=(columns or {}).get("date", "date"))
        for name, arr in raw.items():
            if arr.size != len(dates):
                raise ValueError(
                    f"{source or 'weather series'}: {name} has {arr.size} values but there are "
                    f"{len(dates)} dates"
                )
        cells: list[FilledCell] = []
        for name in CORE_VARIABLES:
            col = (columns or {}).get(name, name)
            check_values(
                name,
                raw[name],
                dates,
                source=source,
                lines=lines,
                column=col,
                allow_missing=missing == "fill",
                temperature_bounds=temperature_bounds,
            )
            if missing == "fill":
                raw[name], new = fill_missing(name, raw[name], dates, lines=lines, column=col)
                cells.extend(new)
        if cells:
            warnings.warn(
                f"{source or 'weather series'}: filled {len(cells)} missing value(s) "
                f"(first: {cells[0].column} on {cells[0].day}); see WeatherSeries.filled",
                MissingValueWarning,
                stacklevel=2,
            )
        return cls(
            dates=tuple(dates),
            tavg_c=raw["tavg_c"],
            precip_mm=raw["precip_mm"],
            et0_mm=raw["et0_mm"],
            extra=dict(extra or {}),
            station=station,
            source=source,
            filled=tuple(cells),
            temperature_bounds=tuple(temperature_bounds),
        )

    @property
    def label(self) -> str:
        """How outputs name the series: its station; a generated season says so (with its
        source); a file without a station column (tidy CSV) is named by its file name.

        Examples:
            >>> s = WeatherSeries.from_arrays(date(2022, 5, 1), [11.0], [0.0], [3.4],
            ...                               source="/data/my_weather.csv")
            >>> s.label
            'my_weather.csv'
            >>> WeatherSeries.from_arrays(date(2022, 5, 1), [11.0], [0.0], [3.4],
            ...     station=GENERATED_STATION, source="WeatherGenerator(seed=1)").label
            'generated (WeatherGenerator(seed=1))'
        """
        if self.station == GENERATED_STATION:
            return f"{GENERATED_STATION} ({self.source})" if self.source else GENERATED_STATION
        if self.station:
            return self.station
        if self.source:
            return PurePath(self.source).name
        return "weather series"

    @property
    def generated(self) -> bool:
        """Whether the series was drawn by the weather generator (:data:`GENERATED_STATION`)."""
        return self.station == GENERATED_STATION

    def __len__(self) -> int:
        return len(self.dates)

    @property
    def start(self) -> date:
        """First date."""
        return self.dates[0]

    @property
    def end(self) -> date:
        """Last date."""
        return self.dates[-1]

    @property
    def day_of_year(self) -> np.ndarray:
        """Calendar day of year of each day (1 = 1 January), int64 ``[n_days]``."""
        return np.array([d.timetuple().tm_yday for d in self.dates], dtype=np.int64)

    def index_of(self, day: date) -> int:
        """Position of ``day`` in the series (ValueError if outside)."""
        i = (day - self.start).days
        if not 0 <= i < len(self):
            raise ValueError(f"{day} is outside the series {self.start}..{self.end}")
        return i

    def between(self, first: date, last: date) -> WeatherSeries:
        """The sub-series from ``first`` to ``last`` inclusive.

        Examples:
            >>> s = WeatherSeries.from_arrays(date(2022, 5, 1), [1.0, 2.0, 3.0], [0] * 3, [1] * 3)
            >>> s.between(date(2022, 5, 2), date(2022, 5, 3)).tavg_c.tolist()
            [2.0, 3.0]
        """
        i, j = self.index_of(first), self.index_of(last)
        if j < i:
            raise ValueError(f"last ({last}) is before first ({first})")
        sl = slice(i, j + 1)
        return WeatherSeries(
            dates=self.dates[sl],
            tavg_c=self.tavg_c[sl],
            precip_mm=self.precip_mm[sl],
            et0_mm=self.et0_mm[sl],
            extra={k: v[sl] for k, v in self.extra.items()},
            station=self.station,
            source=self.source,
            filled=tuple(c for c in self.filled if first <= c.day <= last),
            temperature_bounds=self.temperature_bounds,
        )

    def to_tensors(
        self, dtype: torch.dtype = torch.float64, device: torch.device | str | None = None
    ) -> WeatherTensors:
        """The core variables as tensors ``[n_days]`` (``day_of_year`` as int64)."""
        return WeatherTensors(
            tavg_c=torch.tensor(self.tavg_c, dtype=dtype, device=device),
            precip_mm=torch.tensor(self.precip_mm, dtype=dtype, device=device),
            et0_mm=torch.tensor(self.et0_mm, dtype=dtype, device=device),
            day_of_year=torch.tensor(self.day_of_year, dtype=torch.int64, device=device),
        )

    def equal_values(self, other: WeatherSeries) -> bool:
        """True if dates and the three core variables are identical."""
        return (
            self.dates == other.dates
            and np.array_equal(self.tavg_c, other.tavg_c)
            and np.array_equal(self.precip_mm, other.precip_mm)
            and np.array_equal(self.et0_mm, other.et0_mm)
        )

    def __repr__(self) -> str:
        return (
            f"WeatherSeries(station={self.station!r}, {self.start}..{self.end}, "
            f"{len(self)} days, rain={self.precip_mm.sum():.1f} mm, "
            f"mean ET0={self.et0_mm.mean():.2f} mm/d)"
        )
