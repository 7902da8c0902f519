"""Sensor logs: the daily soil-moisture readings of a field's zones, read from CSV
(docs/field_data.md).

Each management zone has one sensor reporting θ [m³/m³] averaged over the top ``depth`` metres
(:class:`~scmarl.estimation.sensor.SoilMoistureSensor`,
:attr:`~scmarl.settings.estimation.SensorConfig.depth`, 0.25 m by default). The CSV format has a
header row and one row per reading; columns in any order, names case-sensitive:

* ``date``: ISO ``YYYY-MM-DD``;
* ``time`` (optional): ``HH:MM`` or ``HH:MM:SS``; it orders and identifies readings, it does not
  weight them;
* ``zone``: a zone name of the field;
* exactly one of ``theta`` [m³/m³, in [0, 1]] or ``theta_pct`` [%, in [0, 100], divided by 100];
* ``depth_m`` (optional): the sensor's averaging depth [m]; an empty cell states none.

Several readings of one zone on one day are averaged (arithmetic mean) into that day's value.
A row repeating a (date, time, zone) with the same value is one reading exported twice and is
counted once; with a different value it is an error. Without a time, every row is a reading of
its own. A day without a reading is a gap (NaN in :attr:`SensorLog.theta`), not an error; an
empty θ cell is an error (a missing reading is a missing row). Rows need not be sorted; blank
lines are skipped.

Every problem is one :class:`ValueError` line naming the file, the 1-based line and the column
(a file that is not UTF-8 text or not CSV: the file and the line, see
:func:`scmarl.io.numbered_csv_rows`).

Examples:
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "sensors.csv")
    >>> _ = open(p, "w").write(
    ...     "date,time,zone,theta\\n"
    ...     "2022-05-02,08:00,MZ1,0.24\\n"
    ...     "2022-05-01,08:00,MZ1,0.25\\n"
    ...     "2022-05-01,20:00,MZ1,0.23\\n"
    ...     "2022-05-01,08:00,MZ2,0.26\\n"
    ... )
    >>> log = read_sensor_log(p, ["MZ1", "MZ2", "MZ3"])
    >>> [d.isoformat() for d in log.dates]
    ['2022-05-01', '2022-05-02']
    >>> log.theta.round(4).tolist()
    [[0.24, 0.26, nan], [0.24, nan, nan]]
    >>> log.counts.tolist()
    [[2, 1, 0], [1, 0, 0]]
"""

from __future__ import annotations

import bisect
import csv
import hashlib
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import date, datetime, time
from pathlib import Path

import numpy as np

from scmarl.io import atomic_write, csv_columns, csv_number, csv_records, numbered_csv_rows

__all__ = [
    "SENSOR_LOG_COLUMNS",
    "SensorLog",
    "read_sensor_log",
    "write_sensor_log",
]

#: Columns every sensor log has (plus exactly one of :data:`THETA_COLUMNS`).
REQUIRED_COLUMNS = ("date", "zone")
#: The two ways to give θ: a volume fraction [m³/m³] or a percentage [%].
THETA_COLUMNS = ("theta", "theta_pct")
#: Optional columns.
OPTIONAL_COLUMNS = ("time", "depth_m")
#: Every column a sensor log may have.
SENSOR_LOG_COLUMNS = REQUIRED_COLUMNS + THETA_COLUMNS + OPTIONAL_COLUMNS
#: Columns :func:`write_sensor_log` writes, in order.
WRITTEN_COLUMNS = ("date", "zone", "theta")
#: Relative tolerance when comparing a file's ``depth_m`` with the model's depth (a depth
#: printed with fewer digits, 0.25 vs 0.250000001, is the same sensor).
DEPTH_REL_TOL = 1e-9

_ISO_DATE = re.compile(r"\d{4}-\d{2}-\d{2}")
_CLOCK = re.compile(r"(\d{2}):(\d{2})(?::(\d{2}))?")


def _check_zone_names(zone_names: Sequence[str]) -> tuple[str, ...]:
    names = tuple(zone_names)
    if not names:
        raise ValueError("a sensor log needs at least one zone name")
    for n in names:
        if not isinstance(n, str) or not n or n != n.strip() or "\x00" in n:
            # The reader strips cells, so such a name could never be matched or written back.
            raise ValueError(
                f"zone name {n!r}: a sensor log needs non-empty names without surrounding "
                "whitespace or NUL characters"
            )
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"zone names must be unique, got duplicates {dupes}")
    return names


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class SensorLog:
    """Daily sensor readings of a field's zones.

    Two logs are equal when their content is: zone names, dates and θ bit for bit (a gap equals
    a gap). ``counts`` and ``source`` say where the values came from and are not compared.

    Attributes:
        zone_names: the field's zones, in field order (``M``).
        dates: sorted unique dates that have at least one reading (``D``).
        theta: ``[D, M]`` float64 daily mean θ [m³/m³]; NaN where a zone had no reading that
            day (a gap). Read-only.
        counts: ``[D, M]`` int64 number of readings averaged into each cell (0: a gap).
            Read-only.
        source: the file path, or a label.

    Examples:
        >>> log = SensorLog.from_array(
        ...     [date(2022, 5, 1), date(2022, 5, 3)], ["MZ1", "MZ2"],
        ...     [[0.25, float("nan")], [0.24, 0.27]])
        >>> log.on(date(2022, 5, 3)).tolist(), log.on(date(2022, 5, 2)).tolist()
        ([0.24, 0.27], [nan, nan])
        >>> len(log.until(date(2022, 5, 2)).dates)
        1
    """

    zone_names: tuple[str, ...]
    dates: tuple[date, ...]
    theta: np.ndarray
    counts: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        names = _check_zone_names(self.zone_names)
        dates = tuple(self.dates)
        for d in dates:
            if not isinstance(d, date) or isinstance(d, datetime):
                raise ValueError(f"sensor log dates must be datetime.date values, got {d!r}")
        for i in range(1, len(dates)):
            if not dates[i - 1] < dates[i]:
                raise ValueError(
                    f"sensor log dates must be strictly increasing: {dates[i].isoformat()} "
                    f"follows {dates[i - 1].isoformat()}"
                )
        shape = (len(dates), len(names))
        # + 0.0 turns -0.0 into 0.0, and NaNs are rewritten: one bit pattern per value.
        theta = np.array(self.theta, dtype=np.float64, copy=True).reshape(-1) + 0.0
        counts = np.array(self.counts, copy=True).reshape(-1)
        if theta.size != shape[0] * shape[1] or counts.size != theta.size:
            raise ValueError(
                f"theta and counts must have shape {shape} (dates × zones), got "
                f"{np.shape(self.theta)} and {np.shape(self.counts)}"
            )
        theta, counts = theta.reshape(shape), counts.reshape(shape)
        if counts.dtype.kind not in "iu" or (counts < 0).any():
            raise ValueError("counts must be non-negative integers")
        gap = np.isnan(theta)
        theta[gap] = np.nan
        if (gap != (counts == 0)).any():
            raise ValueError("theta must be NaN exactly where counts is 0")
        finite = theta[~gap]
        if not (np.isfinite(finite).all() and (finite >= 0).all() and (finite <= 1).all()):
            raise ValueError("theta values must lie in [0, 1] m³/m³ (NaN for a gap)")
        if shape[0] and gap.all(axis=1).any():
            day = dates[int(np.flatnonzero(gap.all(axis=1))[0])]
            raise ValueError(f"date {day.isoformat()} has no reading; leave it out")
        object.__setattr__(self, "zone_names", names)
        object.__setattr__(self, "dates", dates)
        object.__setattr__(self, "theta", _frozen(theta))
        object.__setattr__(self, "counts", _frozen(counts.astype(np.int64)))
        object.__setattr__(self, "source", str(self.source))

    @property
    def n_zones(self) -> int:
        return len(self.zone_names)

    def on(self, day: date) -> np.ndarray:
        """θ of ``day``, ``[M]`` (a copy); all NaN when the log has no row for that day."""
        i = bisect.bisect_left(self.dates, day)
        if i < len(self.dates) and self.dates[i] == day:
            return self.theta[i].copy()
        return np.full(self.n_zones, np.nan)

    def until(self, day: date) -> SensorLog:
        """The readings dated on or before ``day`` (what was known by the end of that day)."""
        n = bisect.bisect_right(self.dates, day)
        return SensorLog(
            self.zone_names, self.dates[:n], self.theta[:n], self.counts[:n], self.source
        )

    def sha256(self) -> str:
        """SHA-256 of the content (zone names, dates, θ bits) as hex; equal logs, equal hash."""
        head = json.dumps(
            {"zones": list(self.zone_names), "dates": [d.isoformat() for d in self.dates]},
            separators=(",", ":"),
        )
        h = hashlib.sha256(head.encode())
        h.update(self.theta.astype("<f8").tobytes())
        return h.hexdigest()

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SensorLog):
            return NotImplemented
        return (
            self.zone_names == other.zone_names
            and self.dates == other.dates
            and self.theta.tobytes() == other.theta.tobytes()
        )

    def __hash__(self) -> int:
        return hash(self.sha256())

    @classmethod
    def from_array(
        cls,
        dates: Sequence[date],
        zone_names: Sequence[str],
        theta: np.ndarray | Sequence[Sequence[float]],
        source: str = "",
    ) -> SensorLog:
        """A log of one reading per non-NaN cell of ``theta`` ``[T, M]``.

        Days whose row is all NaN are left out (a log lists the days that have a reading).

        Args:
            dates: ``T`` strictly increasing dates.
            zone_names: the ``M`` zones, in field order.
            theta: ``[T, M]`` θ [m³/m³] in [0, 1]; NaN for a gap.
            source: a label.

        Raises:
            ValueError: a wrong shape, dates out of order, θ outside [0, 1] or infinite.

        Examples:
            >>> log = SensorLog.from_array([date(2022, 5, 1), date(2022, 5, 2)], ["A"],
            ...                            [[float("nan")], [0.3]])
            >>> log.dates, log.counts.tolist()
            ((datetime.date(2022, 5, 2),), [[1]])
        """
        dates = tuple(dates)
        names = _check_zone_names(zone_names)
        for i in range(1, len(dates)):
            if not dates[i - 1] < dates[i]:  # all dates, also those of rows left out below
                raise ValueError(
                    f"sensor log dates must be strictly increasing: {dates[i].isoformat()} "
                    f"follows {dates[i - 1].isoformat()}"
                )
        values = np.array(theta, dtype=np.float64)
        if values.ndim != 2 or values.shape != (len(dates), len(names)):
            raise ValueError(
                f"theta must have shape {(len(dates), len(names))} (dates × zones), got "
                f"{values.shape}"
            )
        keep = ~np.isnan(values).all(axis=1)
        values = values[keep]
        kept = tuple(d for d, k in zip(dates, keep.tolist(), strict=True) if k)
        counts = (~np.isnan(values)).astype(np.int64)
        return cls(names, kept, values, counts, source)


def _header(path: Path, line: int, header: list[str]) -> dict[str, int]:
    """Column name → index of a sensor log header; ValueError naming line and column."""
    where = f"{path}, line {line}"
    index = csv_columns(where, header, SENSOR_LOG_COLUMNS, REQUIRED_COLUMNS)
    given = [c for c in THETA_COLUMNS if c in index]
    if not given:
        raise ValueError(
            f"{where}, column 'theta': missing column (give theta in m³/m³ or theta_pct in %)"
        )
    if len(given) > 1:
        raise ValueError(
            f"{where}, column {index['theta_pct'] + 1} ('theta_pct'): give theta or theta_pct, "
            "not both"
        )
    return index


def _parse_date(text: str, where: str) -> date:
    if _ISO_DATE.fullmatch(text):
        try:
            return date.fromisoformat(text)
        except ValueError:
            pass
    raise ValueError(f"{where}, column 'date': not an ISO date (YYYY-MM-DD): {text!r}")


def _parse_time(text: str, where: str) -> time:
    m = _CLOCK.fullmatch(text)
    if m:
        try:
            return time(int(m.group(1)), int(m.group(2)), int(m.group(3) or 0))
        except ValueError:
            pass
    hint = " (leave out the column for readings without a time)" if not text else ""
    raise ValueError(f"{where}, column 'time': not a time (HH:MM or HH:MM:SS): {text!r}{hint}")


def _parse_number(text: str, where: str, column: str, what: str) -> float:
    # A gap is a missing row: an empty cell is more likely a broken export.
    hint = " (a missing reading is a missing row)" if column in THETA_COLUMNS else ""
    return csv_number(text, where, column, what, hint)


def _theta(text: str, column: str, where: str) -> float:
    """A θ cell as m³/m³ (``theta_pct`` divided by 100), range-checked."""
    v = _parse_number(text, where, column, "θ")
    if column == "theta_pct":
        if not 0 <= v <= 100:
            raise ValueError(f"{where}, column 'theta_pct': θ {text} % outside [0, 100] %")
        return v / 100.0
    if not 0 <= v <= 1:
        hint = "; looks like percent: name the column theta_pct" if 1 < v <= 100 else ""
        raise ValueError(f"{where}, column 'theta': θ {text} outside [0, 1] m³/m³{hint}")
    return v


def _check_bounds(
    theta_bounds: Mapping[str, tuple[float, float]] | None, zone_names: tuple[str, ...]
) -> dict[str, tuple[float, float]]:
    out: dict[str, tuple[float, float]] = {}
    for zone, bounds in (theta_bounds or {}).items():
        if zone not in zone_names:
            raise ValueError(
                f"theta_bounds names zone {zone!r}, not a zone of the field "
                f"({', '.join(zone_names)})"
            )
        lo, hi = (float(b) for b in bounds)
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi <= 1):
            raise ValueError(
                f"theta_bounds of zone {zone!r} must be (theta_r, theta_s) with "
                f"0 <= theta_r < theta_s <= 1, got {tuple(bounds)}"
            )
        out[zone] = (lo, hi)
    return out


def read_sensor_log(
    path: str | Path,
    zone_names: Sequence[str],
    *,
    depth_m: float | None = None,
    theta_bounds: Mapping[str, tuple[float, float]] | None = None,
) -> SensorLog:
    """Read a sensor-log CSV (format: the module docstring; docs/field_data.md).

    Args:
        path: the CSV file.
        zone_names: the field's zones, in field order (``Field.zone_names``); the log's columns
            follow this order.
        depth_m: the averaging depth of the model's sensor [m]
            (:attr:`~scmarl.settings.estimation.SensorConfig.depth`); a row whose ``depth_m``
            differs is refused. ``None``: not compared.
        theta_bounds: zone → (θ_r, θ_s), the zone's physical range; a reading outside it is
            refused. Zones not named are not checked.

    Returns:
        The daily log: the readings of a zone on a day averaged, gaps NaN.

    Raises:
        ValueError: one line naming file, line and column: an unknown, missing or duplicate
            column, a bad date or time, an unknown zone, a θ that is empty, not a number, not
            finite or out of range, a depth that is not the model's, a repeated (date, time,
            zone) with a different value; an empty file or one without readings; a file that
            is not UTF-8 text or not CSV.

    Examples:
        >>> import tempfile, os
        >>> p = os.path.join(tempfile.mkdtemp(), "sensors.csv")
        >>> _ = open(p, "w").write("date,zone,theta_pct,depth_m\\n2022-05-01,MZ3,26.5,0.25\\n")
        >>> read_sensor_log(p, ["MZ1", "MZ2", "MZ3"], depth_m=0.25).on(date(2022, 5, 1)).tolist()
        [nan, nan, 0.265]
        >>> read_sensor_log(p, ["MZ1", "MZ2", "MZ3"], depth_m=0.30)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: ..., line 2, column 'depth_m': sensor depth 0.25 m differs from the model's ...
    """
    path = Path(path)
    names = _check_zone_names(zone_names)
    bounds = _check_bounds(theta_bounds, names)
    if depth_m is not None and not (math.isfinite(depth_m) and depth_m > 0):
        raise ValueError(f"depth_m must be a finite depth > 0 m, got {depth_m}")
    rows = numbered_csv_rows(path, what="sensor log")
    if not rows:
        raise ValueError(
            f"{path}: empty file; expected a header row with the columns date, zone and theta "
            "(or theta_pct), optionally time and depth_m"
        )
    header_line, header = rows[0]
    col = _header(path, header_line, header)
    theta_col = "theta" if "theta" in col else "theta_pct"
    zone_index = {n: m for m, n in enumerate(names)}
    # (date, zone index) → readings; (date, time, zone index) → (θ, line) for duplicates.
    readings: dict[tuple[date, int], list[float]] = {}
    seen: dict[tuple[date, time, int], tuple[float, int]] = {}
    for line, where, cells in csv_records(path, rows[1:], col):
        day = _parse_date(cells["date"], where)
        clock = _parse_time(cells["time"], where) if "time" in col else None
        zone = cells["zone"]
        if zone not in zone_index:
            raise ValueError(
                f"{where}, column 'zone': unknown zone {zone!r}; the field's zones are "
                f"{', '.join(names)}"
            )
        value = _theta(cells[theta_col], theta_col, where)
        if zone in bounds:
            lo, hi = bounds[zone]
            if not lo <= value <= hi:
                raise ValueError(
                    f"{where}, column {theta_col!r}: θ {value} outside zone {zone!r}'s physical "
                    f"range [theta_r, theta_s] = [{lo}, {hi}]"
                )
        if "depth_m" in col and cells["depth_m"]:
            depth = _parse_number(cells["depth_m"], where, "depth_m", "depth")
            if not depth > 0:
                raise ValueError(f"{where}, column 'depth_m': depth {depth} m must be > 0")
            if depth_m is not None and not math.isclose(depth, depth_m, rel_tol=DEPTH_REL_TOL):
                raise ValueError(
                    f"{where}, column 'depth_m': sensor depth {depth} m differs from the "
                    f"model's sensor, which averages θ over the top {depth_m} m "
                    "(SensorConfig.depth)"
                )
        m = zone_index[zone]
        if clock is not None:
            key = (day, clock, m)
            if key in seen:
                first, first_line = seen[key]
                if first != value:
                    raise ValueError(
                        f"{where}, column {theta_col!r}: zone {zone!r} on {day.isoformat()} at "
                        f"{clock.isoformat()} reads {value} here but {first} on line "
                        f"{first_line} (a repeated row with a different value)"
                    )
                continue  # the same reading exported twice
            seen[key] = (value, line)
        readings.setdefault((day, m), []).append(value)
    if not readings:
        raise ValueError(f"{path}: no readings after the header (line {header_line})")
    dates = sorted({d for d, _ in readings})
    row_of = {d: i for i, d in enumerate(dates)}
    theta = np.full((len(dates), len(names)), np.nan)
    counts = np.zeros((len(dates), len(names)), dtype=np.int64)
    for (d, m), values in readings.items():
        # fsum is exactly rounded, so the mean does not depend on the rows' order.
        theta[row_of[d], m] = math.fsum(values) / len(values)
        counts[row_of[d], m] = len(values)
    return SensorLog(names, tuple(dates), theta, counts, str(path))


def write_sensor_log(path: str | Path, log: SensorLog) -> None:
    """Write ``log`` as a sensor-log CSV (``date,zone,theta``), atomically.

    One row per non-NaN cell, by date and then field order; θ is written with ``repr``, so
    :func:`read_sensor_log` gives back the same values bit for bit (and the same gaps; every
    count is then 1). A log without dates writes the header only, which the reader refuses.

    Args:
        path: the file (its folder is created when missing).
        log: the log.

    Examples:
        >>> import tempfile, os
        >>> p = os.path.join(tempfile.mkdtemp(), "sensors.csv")
        >>> log = SensorLog.from_array([date(2022, 5, 1)], ["MZ1", "MZ2"], [[0.1 + 0.2, 0.25]])
        >>> write_sensor_log(p, log)
        >>> open(p).read().splitlines()
        ['date,zone,theta', '2022-05-01,MZ1,0.30000000000000004', '2022-05-01,MZ2,0.25']
        >>> read_sensor_log(p, ["MZ1", "MZ2"]) == log
        True
    """
    rows = [
        (d.isoformat(), zone, repr(float(log.theta[i, m])))
        for i, d in enumerate(log.dates)
        for m, zone in enumerate(log.zone_names)
        if not math.isnan(log.theta[i, m])
    ]

    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f, lineterminator="\n")
            writer.writerow(WRITTEN_COLUMNS)
            writer.writerows(rows)

    atomic_write(path, write)
