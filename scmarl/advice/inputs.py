"""A field's day-by-day inputs besides the weather: readings posted to the store, merged with a
sensor-log file, and the irrigation log (what was actually applied).

Irrigation-log CSV: a header row with ``date`` (ISO), ``zone`` (a zone name of the field) and
``amount_mm`` (the depth applied that day [mm], 0–200). The log is the whole truth about the
past: a zone without a row on a day got nothing that day (so a log lists the irrigation days
only). Without a log, ``scmarl advise`` counts the advice it stored for a day as applied.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import date
from pathlib import Path

import numpy as np

from scmarl.advice.store import Reading
from scmarl.estimation.sensor_log import SensorLog
from scmarl.io import numbered_csv_rows
from scmarl.settings.advice import check_logged_amount

#: Columns of the irrigation-log CSV.
IRRIGATION_LOG_COLUMNS = ("date", "zone", "amount_mm")


def _log(sums: dict[date, np.ndarray], counts: dict[date, np.ndarray], names, source: str):
    days = sorted(sums)
    if not days:
        return None
    c = np.stack([counts[d] for d in days]).astype(np.int64)
    s = np.stack([sums[d] for d in days])
    with np.errstate(invalid="ignore", divide="ignore"):
        theta = np.where(c > 0, s / np.maximum(c, 1), np.nan)
    return SensorLog(tuple(names), tuple(days), theta, c, source)


def readings_log(
    readings: Sequence[Reading], zone_names: Sequence[str], source: str = "store"
) -> SensorLog | None:
    """The daily means of posted readings as a :class:`SensorLog` (``None``: no reading).

    Raises:
        ValueError: a reading of a zone the field does not have.

    Examples:
        >>> r = [Reading(date(2022, 6, 1), "A", 0.2), Reading(date(2022, 6, 1), "A", 0.3)]
        >>> readings_log(r, ["A", "B"]).on(date(2022, 6, 1)).tolist()
        [0.25, nan]
    """
    names = list(zone_names)
    sums: dict[date, np.ndarray] = {}
    counts: dict[date, np.ndarray] = {}
    for r in readings:
        if r.zone not in names:
            raise ValueError(f"a stored reading of zone {r.zone!r}; the field has {names}")
        i = names.index(r.zone)
        sums.setdefault(r.day, np.zeros(len(names)))[i] += r.theta
        counts.setdefault(r.day, np.zeros(len(names), dtype=np.int64))[i] += 1
    return _log(sums, counts, names, source)


def merge_logs(*logs: SensorLog | None) -> SensorLog | None:
    """One log of several (a day's value is the mean of every reading of every log).

    Examples:
        >>> a = SensorLog.from_array([date(2022, 6, 1)], ["A"], [[0.2]])
        >>> b = SensorLog.from_array([date(2022, 6, 1), date(2022, 6, 2)], ["A"], [[0.4], [0.3]])
        >>> m = merge_logs(a, None, b)
        >>> [round(v, 6) for v in m.theta[:, 0].tolist()], m.counts[:, 0].tolist()
        ([0.3, 0.3], [2, 1])
    """
    present = [g for g in logs if g is not None]
    if not present:
        return None
    if len(present) == 1:
        return present[0]
    names = present[0].zone_names
    for g in present[1:]:
        if g.zone_names != names:
            raise ValueError(f"sensor logs of different zones: {names} and {g.zone_names}")
    sums: dict[date, np.ndarray] = {}
    counts: dict[date, np.ndarray] = {}
    for g in present:
        for i, d in enumerate(g.dates):
            c = g.counts[i]
            s = np.where(c > 0, np.nan_to_num(g.theta[i]) * c, 0.0)
            sums[d] = sums.get(d, np.zeros(len(names))) + s
            counts[d] = counts.get(d, np.zeros(len(names), dtype=np.int64)) + c
    return _log(sums, counts, names, " + ".join(g.source for g in present if g.source))


def log_readings(log: SensorLog, source: str) -> list[Reading]:
    """The daily values of a log as readings to post to a store (one per non-gap cell)."""
    out = []
    for i, d in enumerate(log.dates):
        for j, z in enumerate(log.zone_names):
            if log.counts[i, j] > 0:
                out.append(Reading(d, z, float(log.theta[i, j]), source=source))
    return out


def read_irrigation_log(path: str | Path, zone_names: Sequence[str]) -> dict[date, np.ndarray]:
    """Day → the amounts ``[M]`` [mm] applied (see the module docstring).

    Raises:
        ValueError: naming the file, line and column: a missing or unknown column, a bad date,
            an unknown zone, an amount out of range, a zone listed twice on one day.

    Examples:
        >>> import tempfile, os
        >>> p = os.path.join(tempfile.mkdtemp(), "irrigation.csv")
        >>> _ = open(p, "w").write("date,zone,amount_mm\\n2022-06-01,B,12.5\\n")
        >>> read_irrigation_log(p, ["A", "B"])[date(2022, 6, 1)].tolist()
        [0.0, 12.5]
    """
    path = Path(path)
    names = list(zone_names)
    rows = numbered_csv_rows(path, what="irrigation log")
    if not rows:
        raise ValueError(
            f"{path}: empty file; expected the header {','.join(IRRIGATION_LOG_COLUMNS)}"
        )
    line, header = rows[0]
    header = [h.strip() for h in header]
    if sorted(header) != sorted(IRRIGATION_LOG_COLUMNS):
        raise ValueError(
            f"{path}, line {line}: the columns must be {', '.join(IRRIGATION_LOG_COLUMNS)}, "
            f"got {', '.join(header)}"
        )
    col = {c: header.index(c) for c in IRRIGATION_LOG_COLUMNS}
    out: dict[date, np.ndarray] = {}
    seen: dict[tuple[date, str], int] = {}
    for line, row in rows[1:]:
        if not any(c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise ValueError(f"{path}, line {line}: {len(row)} cells, the header has {len(header)}")
        where = f"{path}, line {line}"
        text = row[col["date"]].strip()
        try:
            day = date.fromisoformat(text)
        except ValueError:
            raise ValueError(f"{where}, column 'date': not an ISO date: {text!r}") from None
        zone = row[col["zone"]].strip()
        if zone not in names:
            raise ValueError(
                f"{where}, column 'zone': unknown zone {zone!r}; the field has {names}"
            )
        if (day, zone) in seen:
            raise ValueError(
                f"{where}, column 'zone': {zone} on {day} is already on line {seen[(day, zone)]}"
            )
        seen[(day, zone)] = line
        cell = row[col["amount_mm"]].strip()
        try:
            value = float(cell)
        except ValueError:
            raise ValueError(f"{where}, column 'amount_mm': not a number: {cell!r}") from None
        amount = check_logged_amount(value, f"{where}, column 'amount_mm'")
        out.setdefault(day, np.zeros(len(names)))[names.index(zone)] = amount
    return out
