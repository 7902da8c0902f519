"""Issued weather forecasts read from CSV: one row per issue day and lead (docs/field_data.md).

A forecast issued on ``issue_date`` gives, for lead ``k`` (lead 0 is the issue day itself), the
day ``issue_date + k``. The CSV format has a header row; columns in any order, names
case-sensitive:

* ``issue_date``: ISO ``YYYY-MM-DD``;
* ``lead_day``: an integer >= 0;
* ``et0_mm``: grass reference evapotranspiration [mm/day], >= 0;
* ``precip_mm``: rain [mm/day], >= 0;
* optional ``tmin_c`` and ``tmax_c`` (both or neither) and ``tavg_c`` [°C]. The daily mean is
  ``tavg_c`` when given, else (tmin + tmax) / 2.

The leads of one issue must be consecutive (they need not start at 0: a provider whose first
day is tomorrow starts at lead 1); a missing lead, a repeated (issue_date, lead_day), a negative
or non-finite amount, an empty cell and tmin > tmax are errors. Plausibility bounds are the
weather readers' (:mod:`scmarl.weather.readers`): ET0 above
:data:`~scmarl.weather.readers.EXTREME_ET0_MM`, rain above
:data:`~scmarl.weather.readers.EXTREME_RAIN_MM`, tmin / tmax beyond
±:data:`~scmarl.weather.readers.EXTREME_TEMPERATURE_C` and a daily mean outside
[:data:`~scmarl.weather.series.TEMPERATURE_MIN_C`,
:data:`~scmarl.weather.series.TEMPERATURE_MAX_C`] are refused unless ``allow_extreme=True``.
Rows need not be sorted; blank lines are skipped. Every problem is one :class:`ValueError` line
naming the file, the 1-based line and the column.

Examples:
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "forecast.csv")
    >>> _ = open(p, "w").write(
    ...     "issue_date,lead_day,et0_mm,precip_mm\\n"
    ...     "2022-05-01,0,3.1,0.0\\n2022-05-01,1,3.4,2.5\\n2022-05-01,2,3.0,0.0\\n"
    ...     "2022-05-02,0,3.5,1.0\\n2022-05-02,1,3.2,0.0\\n"
    ... )
    >>> table = read_forecast_csv(p)
    >>> f = table.latest(date(2022, 5, 3))
    >>> f.issue_date.isoformat(), f.et0_mm.tolist()
    ('2022-05-02', [3.5, 3.2])
    >>> f.starting(date(2022, 5, 3), horizon=7).precip_mm.tolist()
    [0.0]
"""

from __future__ import annotations

import bisect
import hashlib
import json
import re
from dataclasses import dataclass
from datetime import date, datetime, timedelta
from pathlib import Path

import numpy as np

from scmarl.io import csv_columns, csv_number, csv_records, numbered_csv_rows
from scmarl.weather.readers import EXTREME_ET0_MM, EXTREME_RAIN_MM, EXTREME_TEMPERATURE_C
from scmarl.weather.series import TEMPERATURE_MAX_C, TEMPERATURE_MIN_C

__all__ = [
    "FORECAST_COLUMNS",
    "ForecastTable",
    "IssuedForecast",
    "read_forecast_csv",
]

#: Columns every forecast file has.
REQUIRED_COLUMNS = ("issue_date", "lead_day", "et0_mm", "precip_mm")
#: Optional temperature columns [°C].
TEMPERATURE_COLUMNS = ("tmin_c", "tmax_c", "tavg_c")
#: Every column a forecast file may have.
FORECAST_COLUMNS = REQUIRED_COLUMNS + TEMPERATURE_COLUMNS

_ISO_DATE = re.compile(r"\d{4}-\d{2}-\d{2}")
_LEAD = re.compile(r"\d+")


def _frozen(values: object, n: int, name: str) -> np.ndarray:
    # + 0.0 turns -0.0 into 0.0: one bit pattern per value, for the hash.
    a = np.array(values, dtype=np.float64).reshape(-1) + 0.0
    if a.shape != (n,):
        raise ValueError(f"{name} must have {n} values (one per day), got {np.shape(values)}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class IssuedForecast:
    """One issued forecast: ``H`` consecutive days from the issue day on.

    Two forecasts are equal when their issue date, dates and values are, bit for bit.

    Attributes:
        issue_date: the day it was issued.
        dates: ``H`` consecutive days, ``issue_date + lead`` (the first lead may be above 0).
        et0_mm: ``[H]`` float64 forecast ET0 [mm/day]. Read-only.
        precip_mm: ``[H]`` float64 forecast rain [mm/day]. Read-only.
        tavg_c: ``[H]`` float64 daily mean temperature [°C] (``tavg_c``, or (tmin + tmax) / 2
            when only those were given), ``None`` when the forecast has no temperatures.

    Examples:
        >>> f = IssuedForecast(date(2022, 5, 1), (date(2022, 5, 1), date(2022, 5, 2)),
        ...                    np.array([3.0, 3.5]), np.array([0.0, 4.0]), None)
        >>> f.starting(date(2022, 5, 2), horizon=5).et0_mm.tolist()
        [3.5]
    """

    issue_date: date
    dates: tuple[date, ...]
    et0_mm: np.ndarray
    precip_mm: np.ndarray
    tavg_c: np.ndarray | None = None

    def __post_init__(self) -> None:
        dates = tuple(self.dates)
        for d in (self.issue_date, *dates):
            if not isinstance(d, date) or isinstance(d, datetime):
                raise ValueError(f"forecast dates must be datetime.date values, got {d!r}")
        if not dates:
            raise ValueError(f"forecast issued {self.issue_date.isoformat()} has no days")
        if dates[0] < self.issue_date:
            raise ValueError(
                f"forecast issued {self.issue_date.isoformat()} starts before its issue day, "
                f"on {dates[0].isoformat()}"
            )
        one = timedelta(days=1)
        for prev, cur in zip(dates, dates[1:], strict=False):
            if cur - prev != one:
                raise ValueError(
                    f"forecast issued {self.issue_date.isoformat()}: days must be consecutive, "
                    f"{cur.isoformat()} follows {prev.isoformat()}"
                )
        n = len(dates)
        et0, rain = _frozen(self.et0_mm, n, "et0_mm"), _frozen(self.precip_mm, n, "precip_mm")
        if (et0 < 0).any() or (rain < 0).any():
            raise ValueError("et0_mm and precip_mm must be >= 0")
        object.__setattr__(self, "dates", dates)
        object.__setattr__(self, "et0_mm", et0)
        object.__setattr__(self, "precip_mm", rain)
        if self.tavg_c is not None:
            object.__setattr__(self, "tavg_c", _frozen(self.tavg_c, n, "tavg_c"))

    @property
    def horizon(self) -> int:
        """Number of days ``H``."""
        return len(self.dates)

    def starting(self, day: date, horizon: int) -> IssuedForecast:
        """The part from ``day`` on, at most ``horizon`` days (fewer where the forecast ends).

        Raises:
            ValueError: ``day`` is not one of :attr:`dates`, or ``horizon`` < 1.
        """
        if int(horizon) != horizon or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        if not self.dates[0] <= day <= self.dates[-1]:
            raise ValueError(
                f"{day.isoformat()} is outside the forecast issued "
                f"{self.issue_date.isoformat()} ({self.dates[0]}..{self.dates[-1]})"
            )
        i = (day - self.dates[0]).days
        part = slice(i, i + int(horizon))
        return IssuedForecast(
            self.issue_date,
            self.dates[part],
            self.et0_mm[part],
            self.precip_mm[part],
            None if self.tavg_c is None else self.tavg_c[part],
        )

    def _content(self) -> tuple:
        tavg = None if self.tavg_c is None else self.tavg_c.tobytes()
        return (
            self.issue_date,
            self.dates,
            self.et0_mm.tobytes(),
            self.precip_mm.tobytes(),
            tavg,
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, IssuedForecast):
            return NotImplemented
        return self._content() == other._content()

    def __hash__(self) -> int:
        return hash(self._content())


@dataclass(frozen=True, eq=False)
class ForecastTable:
    """The forecasts issued over a season, by issue date.

    Two tables are equal when their issues are (``source`` is not compared).

    Attributes:
        issues: the forecasts, sorted by strictly increasing issue date.
        source: the file path, or a label.

    Examples:
        >>> def issue(d, n):
        ...     days = tuple(d + timedelta(days=k) for k in range(n))
        ...     return IssuedForecast(d, days, np.full(n, 3.0), np.zeros(n), None)
        >>> table = ForecastTable((issue(date(2022, 5, 1), 5), issue(date(2022, 5, 3), 1)))
        >>> table.latest(date(2022, 5, 3)).issue_date, table.latest(date(2022, 5, 4)).issue_date
        (datetime.date(2022, 5, 3), datetime.date(2022, 5, 1))
        >>> table.latest(date(2022, 4, 30)) is None
        True
    """

    issues: tuple[IssuedForecast, ...]
    source: str = ""

    def __post_init__(self) -> None:
        issues = tuple(self.issues)
        if not all(isinstance(f, IssuedForecast) for f in issues):
            raise ValueError("ForecastTable.issues must all be IssuedForecast instances")
        for prev, cur in zip(issues, issues[1:], strict=False):
            if not prev.issue_date < cur.issue_date:
                raise ValueError(
                    "forecast issues must have strictly increasing issue dates: "
                    f"{cur.issue_date.isoformat()} follows {prev.issue_date.isoformat()}"
                )
        object.__setattr__(self, "issues", issues)
        object.__setattr__(self, "source", str(self.source))

    @property
    def issue_dates(self) -> tuple[date, ...]:
        return tuple(f.issue_date for f in self.issues)

    def latest(self, day: date) -> IssuedForecast | None:
        """The latest issue with ``issue_date <= day`` that still covers ``day`` (``None``:
        no such issue). An issue that does not reach ``day`` (or starts after it) is passed
        over for an older one that does."""
        n = bisect.bisect_right(self.issue_dates, day)
        for f in reversed(self.issues[:n]):
            if f.dates[0] <= day <= f.dates[-1]:
                return f
        return None

    def sha256(self) -> str:
        """SHA-256 of the content (issue dates, dates, values bit for bit) as hex; equal
        tables, equal hash."""
        h = hashlib.sha256()
        for f in self.issues:
            head = {
                "issue": f.issue_date.isoformat(),
                "first": f.dates[0].isoformat(),
                "days": len(f.dates),
                "tavg": f.tavg_c is not None,
            }
            h.update(json.dumps(head, sort_keys=True, separators=(",", ":")).encode())
            for a in (f.et0_mm, f.precip_mm, f.tavg_c):
                if a is not None:
                    h.update(a.astype("<f8").tobytes())
        return h.hexdigest()

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ForecastTable):
            return NotImplemented
        return self.issues == other.issues

    def __hash__(self) -> int:
        return hash(self.issues)


def _header(path: Path, line: int, header: list[str]) -> dict[str, int]:
    """Column name → index of a forecast header; ValueError naming line and column."""
    where = f"{path}, line {line}"
    index = csv_columns(where, header, FORECAST_COLUMNS, REQUIRED_COLUMNS)
    for name, partner in (("tmin_c", "tmax_c"), ("tmax_c", "tmin_c")):
        if name in index and partner not in index:
            raise ValueError(
                f"{where}, column {index[name] + 1} ({name!r}): {name} without {partner}; "
                "give both, or tavg_c"
            )
    return index


def _check_plausible(values: dict[str, float], where: str, allow_extreme: bool) -> None:
    """Refuse negative amounts, tmin > tmax and (unless ``allow_extreme``) implausible values."""
    for column in ("et0_mm", "precip_mm"):
        if values[column] < 0:
            raise ValueError(f"{where}, column {column!r}: negative amount {values[column]}")
    if "tmin_c" in values and values["tmin_c"] > values["tmax_c"]:
        raise ValueError(
            f"{where}, column 'tmin_c': tmin {values['tmin_c']} °C above tmax {values['tmax_c']} °C"
        )
    if allow_extreme:
        return
    hint = "pass allow_extreme=True to accept it"
    limits = [
        ("et0_mm", values["et0_mm"] > EXTREME_ET0_MM, f"ET0 above {EXTREME_ET0_MM} mm/day"),
        ("precip_mm", values["precip_mm"] > EXTREME_RAIN_MM, f"rain above {EXTREME_RAIN_MM} mm"),
    ]
    for column in ("tmin_c", "tmax_c"):
        if column in values:
            bad = abs(values[column]) > EXTREME_TEMPERATURE_C
            limits.append((column, bad, f"temperature beyond ±{EXTREME_TEMPERATURE_C} °C"))
    if "tavg_c" in values:
        bad = not TEMPERATURE_MIN_C <= values["tavg_c"] <= TEMPERATURE_MAX_C
        limits.append(
            ("tavg_c", bad, f"mean outside [{TEMPERATURE_MIN_C}, {TEMPERATURE_MAX_C}] °C")
        )
    for column, bad, what in limits:
        if bad:
            raise ValueError(
                f"{where}, column {column!r}: implausible value {values[column]} ({what}; a "
                f"unit or sensor error?); {hint}"
            )
    if "tmin_c" in values and "tavg_c" not in values:
        mean = (values["tmin_c"] + values["tmax_c"]) / 2
        if not TEMPERATURE_MIN_C <= mean <= TEMPERATURE_MAX_C:
            raise ValueError(
                f"{where}, column 'tmin_c': implausible daily mean (tmin + tmax) / 2 = {mean} "
                f"°C (outside [{TEMPERATURE_MIN_C}, {TEMPERATURE_MAX_C}] °C); {hint}"
            )


def read_forecast_csv(path: str | Path, *, allow_extreme: bool = False) -> ForecastTable:
    """Read a forecast CSV (format: the module docstring; docs/field_data.md).

    Args:
        path: the CSV file.
        allow_extreme: accept values beyond the plausibility bounds (amounts must still be
            >= 0 and finite).

    Returns:
        The issues, by issue date; each with its days in lead order.

    Raises:
        ValueError: one line naming file, line and column: a missing, unknown or duplicate
            column, a bad date, a lead that is not a non-negative integer, a repeated
            (issue_date, lead_day), a missing lead within an issue, an empty, non-numeric,
            non-finite, negative or implausible value, tmin above tmax; an empty file or one
            without rows; a file that is not UTF-8 text or not CSV.

    Examples:
        >>> import tempfile, os
        >>> p = os.path.join(tempfile.mkdtemp(), "forecast.csv")
        >>> _ = open(p, "w").write(
        ...     "issue_date,lead_day,et0_mm,precip_mm,tmin_c,tmax_c\\n"
        ...     "2022-05-01,2,3.0,0.0,4,16\\n2022-05-01,0,3.1,0.0,5,17\\n")
        >>> read_forecast_csv(p)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: ..., line 2, column 'lead_day': issue 2022-05-01 lacks lead 1 ...
    """
    path = Path(path)
    rows = numbered_csv_rows(path, what="forecast file")
    if not rows:
        raise ValueError(
            f"{path}: empty file; expected a header row with the columns "
            f"{', '.join(REQUIRED_COLUMNS)}, optionally {', '.join(TEMPERATURE_COLUMNS)}"
        )
    header_line, header = rows[0]
    col = _header(path, header_line, header)
    numeric = [c for c in FORECAST_COLUMNS[2:] if c in col]
    # issue date → lead → (values, line)
    issues: dict[date, dict[int, tuple[dict[str, float], int]]] = {}
    for line, where, cells in csv_records(path, rows[1:], col):
        text = cells["issue_date"]
        try:
            if not _ISO_DATE.fullmatch(text):
                raise ValueError
            issued = date.fromisoformat(text)
        except ValueError:
            raise ValueError(
                f"{where}, column 'issue_date': not an ISO date (YYYY-MM-DD): {text!r}"
            ) from None
        text = cells["lead_day"]
        if not _LEAD.fullmatch(text):
            raise ValueError(
                f"{where}, column 'lead_day': lead must be a non-negative integer, got {text!r}"
            )
        lead = int(text)
        try:
            issued + timedelta(days=lead)
        except OverflowError:
            raise ValueError(
                f"{where}, column 'lead_day': lead {lead} days is past the last date"
            ) from None
        values = {c: csv_number(cells[c], where, c) for c in numeric}
        _check_plausible(values, where, allow_extreme)
        leads = issues.setdefault(issued, {})
        if lead in leads:
            raise ValueError(
                f"{where}, column 'lead_day': issue {issued.isoformat()} lead {lead} repeats "
                f"line {leads[lead][1]}"
            )
        leads[lead] = (values, line)
    if not issues:
        raise ValueError(f"{path}: no forecast rows after the header (line {header_line})")
    out = []
    for issued in sorted(issues):
        leads = issues[issued]
        order = sorted(leads)
        for prev, cur in zip(order, order[1:], strict=False):
            if cur != prev + 1:
                raise ValueError(
                    f"{path}, line {leads[cur][1]}, column 'lead_day': issue "
                    f"{issued.isoformat()} lacks lead {prev + 1} (leads must be consecutive; "
                    f"lead {prev} is on line {leads[prev][1]}, lead {cur} here)"
                )
        rows_in_order = [leads[k][0] for k in order]
        if "tavg_c" in col:
            tavg = [v["tavg_c"] for v in rows_in_order]
        elif "tmin_c" in col:
            tavg = [(v["tmin_c"] + v["tmax_c"]) / 2 for v in rows_in_order]
        else:
            tavg = None
        out.append(
            IssuedForecast(
                issued,
                tuple(issued + timedelta(days=k) for k in order),
                np.array([v["et0_mm"] for v in rows_in_order]),
                np.array([v["precip_mm"] for v in rows_in_order]),
                None if tavg is None else np.array(tavg),
            )
        )
    return ForecastTable(tuple(out), str(path))
