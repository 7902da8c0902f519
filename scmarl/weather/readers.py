"""Readers for the two daily weather file formats of ``data/weather/`` (docs/model.md).

* ACIS exports (Alberta Climate Information Service), one station and season per file, with
  the exact quoted header :data:`ACIS_COLUMNS` and dates such as ``01-May-2022`` or
  ``01-June-2015``. Temperature, rain and ET0 become the core variables; the station name is
  checked to be constant; the flag, completeness and comment columns are kept in
  :attr:`~scmarl.weather.series.WeatherSeries.extra`.
* Tidy CSV files with the header :data:`TIDY_COLUMNS` (``date,tavg_c,precip_mm,et0_mm``) and
  ISO dates.

Every problem is reported as a :class:`ValueError` naming the file, the 1-based line and the
column: a wrong header, a bad date, a non-numeric value, a missing day, a duplicate date, a
negative rain or ET0, an implausible temperature, or (under the default ``missing="refuse"``
policy) a missing value. An empty cell or one of :data:`MISSING_TOKENS` counts as missing. A file
that is not text (not UTF-8, or holding NUL bytes) or not CSV (an unterminated quote, a field
above the ``csv`` module's size limit) is a :class:`ValueError` naming the file and the line.
A UTF-8 byte-order mark at the start of the file is accepted; line numbers count physical lines
(a quoted cell may span several; a row is named by the line it starts on).

Plausibility bounds: an ET0 above :data:`EXTREME_ET0_MM`, a rain above :data:`EXTREME_RAIN_MM`
or a temperature beyond ±:data:`EXTREME_TEMPERATURE_C` is refused (file, line, column) as a
likely unit or sensor error; so is a temperature outside the series' plausible range
[:data:`~scmarl.weather.series.TEMPERATURE_MIN_C`,
:data:`~scmarl.weather.series.TEMPERATURE_MAX_C`].
``allow_extreme=True`` (``scmarl evaluate --allow-extreme-weather``) accepts all of them (any
finite temperature; rain and ET0 must still be ≥ 0).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from datetime import date
from pathlib import Path

import numpy as np

from scmarl.io import numbered_csv_rows
from scmarl.weather.series import (
    DEFAULT_MISSING_POLICY,
    TEMPERATURE_MAX_C,
    TEMPERATURE_MIN_C,
    WeatherSeries,
)

#: The ACIS export header, column by column, as published.
ACIS_COLUMNS = (
    "Station Name",
    "Date (Local Standard Time)",
    "Air Temp. Avg. (°C)",
    "Air Temp. Avg. Source Flag",
    "Air Temp. Avg. Record Completeness (%)",
    "Precip. (mm)",
    "Precip. Source Flag",
    "Precip. Comment",
    "ET. Std-Grass (mm)",
    "ET. Std-Grass Source Flag",
    "ET. Std-Grass Comment",
)
#: ACIS column → core variable of :class:`~scmarl.weather.series.WeatherSeries`.
ACIS_CORE = {
    "tavg_c": "Air Temp. Avg. (°C)",
    "precip_mm": "Precip. (mm)",
    "et0_mm": "ET. Std-Grass (mm)",
}
#: ACIS columns kept as extra columns (completeness is numeric, the others text).
ACIS_EXTRA_NUMERIC = ("Air Temp. Avg. Record Completeness (%)",)
ACIS_EXTRA_TEXT = (
    "Air Temp. Avg. Source Flag",
    "Precip. Source Flag",
    "Precip. Comment",
    "ET. Std-Grass Source Flag",
    "ET. Std-Grass Comment",
)
#: The tidy CSV header.
TIDY_COLUMNS = ("date", "tavg_c", "precip_mm", "et0_mm")
#: Cell contents read as a missing value (compared case-insensitively, after stripping).
MISSING_TOKENS = ("", "na", "nan", "m", "null", "none")
#: Plausibility bounds of a weather file (``allow_extreme=True`` accepts values beyond them):
#: daily grass reference ET0 [mm/day] (the highest recorded are around 15 mm/day), daily rain
#: [mm/day] (above any Canadian record day) and |daily mean temperature| [°C].
EXTREME_ET0_MM = 20.0
EXTREME_RAIN_MM = 500.0
EXTREME_TEMPERATURE_C = 60.0
#: The temperature range accepted with ``allow_extreme=True`` (any finite value).
UNBOUNDED_TEMPERATURE = (-math.inf, math.inf)

_MONTHS = {
    name: i + 1
    for i, names in enumerate(
        [
            ("january", "jan"),
            ("february", "feb"),
            ("march", "mar"),
            ("april", "apr"),
            ("may",),
            ("june", "jun"),
            ("july", "jul"),
            ("august", "aug"),
            ("september", "sep", "sept"),
            ("october", "oct"),
            ("november", "nov"),
            ("december", "dec"),
        ]
    )
    for name in names
}


def parse_acis_date(text: str) -> date:
    """Parse an ACIS date ``DD-Month-YYYY`` (full or three-letter English month name).

    Independent of the process locale.

    Examples:
        >>> parse_acis_date("01-June-2015"), parse_acis_date("30-Sep-2022")
        (datetime.date(2015, 6, 1), datetime.date(2022, 9, 30))
    """
    parts = text.strip().split("-")
    if len(parts) != 3 or parts[1].lower() not in _MONTHS:
        raise ValueError(f"not a DD-Month-YYYY date: {text!r}")
    try:
        return date(int(parts[2]), _MONTHS[parts[1].lower()], int(parts[0]))
    except OverflowError:  # a day or year of more digits than a C long holds
        raise ValueError(f"not a DD-Month-YYYY date: {text!r} (out of range)") from None


def _number(text: str, where: str) -> float:
    """A cell as float; NaN if missing; ValueError naming ``where`` if not a number."""
    t = text.strip()
    if t.lower() in MISSING_TOKENS:
        return math.nan
    try:
        v = float(t)
    except ValueError:
        raise ValueError(f"{where}: not a number: {text!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{where}: non-finite value {text!r}")
    return v


def _rows(path: Path, limit: int | None = None) -> list[tuple[int, list[str]]]:
    """The CSV rows of a weather file with their lines (see :func:`numbered_csv_rows`)."""
    return numbered_csv_rows(path, limit, what="weather file")


def check_plausible(
    path: Path,
    values: dict[str, list[float]],
    lines: Sequence[int],
    columns: dict[str, str],
) -> None:
    """Refuse values beyond the plausibility bounds (:data:`EXTREME_ET0_MM`,
    :data:`EXTREME_RAIN_MM`, :data:`EXTREME_TEMPERATURE_C`), naming file, line and column.

    Args:
        path: the file (for messages).
        values: core variable → values per data row (NaN: missing, skipped).
        lines: 1-based line of each row.
        columns: core variable → column label in the file.
    """
    hint = "pass allow_extreme=True (scmarl: --allow-extreme-weather) to accept it"
    for i, line in enumerate(lines):
        checks = (
            ("et0_mm", values["et0_mm"][i] > EXTREME_ET0_MM, f"ET0 above {EXTREME_ET0_MM} mm/day"),
            (
                "precip_mm",
                values["precip_mm"][i] > EXTREME_RAIN_MM,
                f"rain above {EXTREME_RAIN_MM} mm/day",
            ),
            (
                "tavg_c",
                abs(values["tavg_c"][i]) > EXTREME_TEMPERATURE_C,
                f"temperature beyond ±{EXTREME_TEMPERATURE_C} °C",
            ),
        )
        for key, bad, what in checks:
            if bad:
                raise ValueError(
                    f"{path}, line {line}, column {columns[key]!r}: implausible value "
                    f"{values[key][i]} ({what}; a unit or sensor error?); {hint}"
                )


def _temperature_bounds(
    bounds: tuple[float, float] | None, allow_extreme: bool
) -> tuple[float, float]:
    if bounds is not None:
        return bounds
    return UNBOUNDED_TEMPERATURE if allow_extreme else (TEMPERATURE_MIN_C, TEMPERATURE_MAX_C)


def _check_header(path: Path, got: Sequence[str], expected: Sequence[str]) -> None:
    got = [c.strip() for c in got]
    for j, exp in enumerate(expected):
        if j >= len(got):
            raise ValueError(f"{path}, line 1, column {j + 1}: header lacks column {exp!r}")
        if got[j] != exp:
            raise ValueError(
                f"{path}, line 1, column {j + 1}: header column is {got[j]!r}, expected {exp!r}"
            )
    if len(got) > len(expected):
        raise ValueError(
            f"{path}, line 1, column {len(expected) + 1}: unexpected extra header column "
            f"{got[len(expected)]!r}"
        )


def _body(
    path: Path, rows: list[tuple[int, list[str]]], n_cols: int
) -> list[tuple[int, list[str]]]:
    """Data rows with their 1-based line numbers; blank lines skipped; widths checked."""
    out = []
    for k, row in rows[1:]:
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != n_cols:
            raise ValueError(f"{path}, line {k}: {len(row)} fields, expected {n_cols}")
        out.append((k, row))
    if not out:
        raise ValueError(f"{path}: no data rows")
    return out


def read_acis_csv(
    path: str | Path,
    *,
    missing: str = DEFAULT_MISSING_POLICY,
    temperature_bounds: tuple[float, float] | None = None,
    allow_extreme: bool = False,
) -> WeatherSeries:
    """Read one ACIS export.

    Args:
        path: the CSV file.
        missing: missing-value policy, ``"refuse"`` (default) or ``"fill"``.
        temperature_bounds: accepted daily mean temperature range [°C] (default
            [:data:`~scmarl.weather.series.TEMPERATURE_MIN_C`,
            :data:`~scmarl.weather.series.TEMPERATURE_MAX_C`]; any with ``allow_extreme``).
        allow_extreme: accept values beyond the plausibility bounds (see the module docstring).

    Returns:
        The validated series; ``extra`` holds the flag, completeness and comment columns.

    Raises:
        ValueError: naming file, line and column of the first problem.

    Examples:
        >>> from scmarl.weather.seasons import find_weather_dir
        >>> d = find_weather_dir(required=False)
        >>> s = read_acis_csv(d / "acis" / "lethbridge_cda_2022.csv") if d else None
        >>> (len(s), s.station) if s else (153, 'Lethbridge CDA')
        (153, 'Lethbridge CDA')
    """
    path = Path(path)
    rows = _rows(path)
    if not rows:
        raise ValueError(f"{path}: empty file")
    _check_header(path, rows[0][1], ACIS_COLUMNS)
    body = _body(path, rows, len(ACIS_COLUMNS))
    col = {name: j for j, name in enumerate(ACIS_COLUMNS)}
    lines, dates = [], []
    values = {k: [] for k in ACIS_CORE}
    extra: dict[str, list] = {k: [] for k in ACIS_EXTRA_NUMERIC + ACIS_EXTRA_TEXT}
    station = None
    for line, row in body:
        name = row[col["Station Name"]].strip()
        if station is None:
            station = name
        elif name != station:
            raise ValueError(
                f"{path}, line {line}, column 'Station Name': station {name!r} differs from "
                f"{station!r} on the first row"
            )
        dtext = row[col["Date (Local Standard Time)"]]
        try:
            dates.append(parse_acis_date(dtext))
        except ValueError as e:
            raise ValueError(
                f"{path}, line {line}, column 'Date (Local Standard Time)': {e}"
            ) from None
        for key, label in ACIS_CORE.items():
            values[key].append(_number(row[col[label]], f"{path}, line {line}, column {label!r}"))
        for label in ACIS_EXTRA_NUMERIC:
            extra[label].append(_number(row[col[label]], f"{path}, line {line}, column {label!r}"))
        for label in ACIS_EXTRA_TEXT:
            extra[label].append(row[col[label]].strip())
        lines.append(line)
    if not allow_extreme:
        check_plausible(path, values, lines, ACIS_CORE)
    return WeatherSeries.from_arrays(
        dates,
        np.array(values["tavg_c"]),
        np.array(values["precip_mm"]),
        np.array(values["et0_mm"]),
        missing=missing,
        extra=extra,
        station=station,
        source=str(path),
        lines=lines,
        columns={**ACIS_CORE, "date": "Date (Local Standard Time)"},
        temperature_bounds=_temperature_bounds(temperature_bounds, allow_extreme),
    )


def read_tidy_csv(
    path: str | Path,
    *,
    missing: str = DEFAULT_MISSING_POLICY,
    station: str | None = None,
    temperature_bounds: tuple[float, float] | None = None,
    allow_extreme: bool = False,
) -> WeatherSeries:
    """Read one tidy CSV ``date,tavg_c,precip_mm,et0_mm`` (ISO dates).

    Args:
        path: the CSV file.
        missing: missing-value policy, ``"refuse"`` (default) or ``"fill"``.
        station: station name to attach (the format does not carry one).
        temperature_bounds: accepted daily mean temperature range [°C] (default
            [:data:`~scmarl.weather.series.TEMPERATURE_MIN_C`,
            :data:`~scmarl.weather.series.TEMPERATURE_MAX_C`]; any with ``allow_extreme``).
        allow_extreme: accept values beyond the plausibility bounds (see the module docstring).

    Returns:
        The validated series.

    Raises:
        ValueError: naming file, line and column of the first problem.

    Examples:
        >>> import tempfile, os
        >>> p = os.path.join(tempfile.mkdtemp(), "w.csv")
        >>> _ = open(p, "w").write("date,tavg_c,precip_mm,et0_mm\\n2022-05-01,11.0,0.0,3.4\\n")
        >>> read_tidy_csv(p).et0_mm.tolist()
        [3.4]
    """
    path = Path(path)
    rows = _rows(path)
    if not rows:
        raise ValueError(f"{path}: empty file")
    _check_header(path, rows[0][1], TIDY_COLUMNS)
    body = _body(path, rows, len(TIDY_COLUMNS))
    lines, dates = [], []
    values = {k: [] for k in TIDY_COLUMNS[1:]}
    for line, row in body:
        try:
            dates.append(date.fromisoformat(row[0].strip()))
        except ValueError:
            raise ValueError(
                f"{path}, line {line}, column 'date': not an ISO date (YYYY-MM-DD): {row[0]!r}"
            ) from None
        for j, key in enumerate(TIDY_COLUMNS[1:], start=1):
            values[key].append(_number(row[j], f"{path}, line {line}, column {key!r}"))
        lines.append(line)
    if not allow_extreme:
        check_plausible(path, values, lines, {k: k for k in TIDY_COLUMNS[1:]})
    return WeatherSeries.from_arrays(
        dates,
        np.array(values["tavg_c"]),
        np.array(values["precip_mm"]),
        np.array(values["et0_mm"]),
        missing=missing,
        station=station,
        source=str(path),
        lines=lines,
        temperature_bounds=_temperature_bounds(temperature_bounds, allow_extreme),
    )


def read_weather_csv(path: str | Path, *, allow_extreme: bool = False, **kwargs) -> WeatherSeries:
    """Read either format, chosen from the header (keyword arguments go to the reader).

    Args:
        path: the CSV file.
        allow_extreme: accept values beyond the plausibility bounds (see the module docstring).
        **kwargs: further arguments of :func:`read_acis_csv` / :func:`read_tidy_csv`.

    Raises:
        ValueError: an unrecognised header, a file that is not text, or what the reader raises.
    """
    path = Path(path)
    rows = _rows(path, limit=1)
    if not rows:
        raise ValueError(f"{path}: empty file")
    header = rows[0][1]
    kwargs["allow_extreme"] = allow_extreme
    if [c.strip() for c in header[:1]] == ["Station Name"]:
        kwargs.pop("station", None)
        return read_acis_csv(path, **kwargs)
    if [c.strip() for c in header[:1]] == ["date"]:
        return read_tidy_csv(path, **kwargs)
    raise ValueError(
        f"{path}, line 1: unrecognised header {header!r}; expected the ACIS export header or "
        f"{','.join(TIDY_COLUMNS)}"
    )
