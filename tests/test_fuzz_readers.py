"""Property-based tests of the file readers (hypothesis): weather and field CSV files.

Readers: :func:`~scmarl.weather.readers.read_tidy_csv`,
:func:`~scmarl.weather.readers.read_acis_csv` and the dispatcher
:func:`~scmarl.weather.readers.read_weather_csv` (with and without ``allow_extreme``);
:meth:`Field.from_csv <scmarl.field.Field.from_csv>` and
:meth:`Field.to_csv <scmarl.field.Field.to_csv>`.

Properties:

* a well-formed file round-trips: random values, written at a random precision (``repr`` or a
  fixed number of decimals), random quoting, line endings (``\\n``, ``\\r\\n``, ``\\r``), blank
  lines, a leading UTF-8 byte-order mark, column order (field files) and quoted text cells holding
  commas, quotes and line breaks (ACIS) read back as exactly the values written;
* a malformed file (one mutation of a well-formed one: a bad number, NaN / inf, a missing value,
  a negative or implausible value, a bad / duplicate / unsorted / missing date, a short or long
  row, a wrong, missing or extra header column, an empty file, header only, binary or NUL bytes,
  a byte-order mark inside the file, a broken quote, an oversized cell, another station, a
  duplicate or empty zone name, an invalid soil or band) raises exactly :class:`ValueError`
  (never ``UnicodeDecodeError``, ``IndexError``, ``KeyError``, ``OverflowError``, ...) whose
  message names the file, the line (where the problem has one) and the column (where it has
  one).

Example counts are bounded so the file runs in a few seconds: :data:`ROUNDTRIP_EXAMPLES` per
round-trip property and :data:`MALFORMED_EXAMPLES` per kind of malformed file
(:data:`WEATHER_MUTATIONS`, :data:`FIELD_MUTATIONS`: one parametrized test each), and
:data:`RANDOM_BYTES_EXAMPLES` arbitrary byte strings fed to every reader.
"""

from __future__ import annotations

import csv
import io
import math
import re
import tempfile
from dataclasses import dataclass
from datetime import date, timedelta
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scmarl.field import (
    CSV_OPTIONAL_COLUMNS,
    CSV_REQUIRED_COLUMNS,
    DEFAULT_U_MAX_MM,
    DEFAULT_U_MIN_MM,
    Field,
    Zone,
)
from scmarl.physics.hydraulics import VanGenuchten
from scmarl.physics.soils import SOLVER_HEAD_MIN, SOLVER_N_PER_ALPHA
from scmarl.physics.uptake import DEFAULT_ANAEROBIC_HEAD
from scmarl.weather.readers import (
    ACIS_COLUMNS,
    ACIS_CORE,
    ACIS_EXTRA_NUMERIC,
    ACIS_EXTRA_TEXT,
    EXTREME_ET0_MM,
    EXTREME_RAIN_MM,
    EXTREME_TEMPERATURE_C,
    MISSING_TOKENS,
    TIDY_COLUMNS,
    parse_acis_date,
    read_acis_csv,
    read_tidy_csv,
    read_weather_csv,
)
from scmarl.weather.series import TEMPERATURE_MAX_C, TEMPERATURE_MIN_C

#: Examples per round-trip property (each writes and reads one small file).
ROUNDTRIP_EXAMPLES = 60
#: Examples per kind of malformed file (each writes one file and reads it a few times).
MALFORMED_EXAMPLES = 15
#: Days of a generated weather file and zones of a generated field file.
MAX_DAYS = 10
MAX_ZONES = 4
#: Documented soil ranges of the generated zones (as tests/test_fuzz_solver.py).
THETA_R = (0.02, 0.12)
THETA_S = (0.35, 0.50)
ALPHA = (0.5, 10.0)  # [1/m]
N_VG = (1.15, 2.8)
KS = (0.02, 3.0)  # [m/day]
#: A cell above the csv module's default field size limit (131072 characters).
OVERSIZED_CELL = 140_000

FUZZ = settings(
    max_examples=ROUNDTRIP_EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
FUZZ_MALFORMED = settings(FUZZ, max_examples=MALFORMED_EXAMPLES)
#: Examples of arbitrary bytes fed to every reader.
RANDOM_BYTES_EXAMPLES = 150

LINE_BREAK = re.compile(r"\r\n|\r|\n")
NEWLINES = ("\n", "\r\n", "\r")
QUOTINGS = (csv.QUOTE_MINIMAL, csv.QUOTE_ALL, csv.QUOTE_NONNUMERIC)
MONTH_NAMES = (
    ("January", "Jan"),
    ("February", "Feb"),
    ("March", "Mar"),
    ("April", "Apr"),
    ("May",),
    ("June", "Jun"),
    ("July", "Jul"),
    ("August", "Aug"),
    ("September", "Sep", "Sept"),
    ("October", "Oct"),
    ("November", "Nov"),
    ("December", "Dec"),
)
#: Text that no reader takes for a number (nor for a missing value).
BAD_NUMBERS = (
    "abc",
    "1,5",
    "1.2.3",
    "--1",
    "0x10",
    "1e",
    "½",
    "12 mm",
    "+-3",
    "1e5e5",
    "٣.٤x",
    "'3'",
    "∞",
    "\ufeff1.0",
    "1.0\ufeff",
)
#: Random cell text (no NUL: a NUL byte is its own error, without a column).
TEXT = st.text(
    alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=8
)
NON_FINITE = ("inf", "-inf", "Infinity", "-INFINITY", "1e999", "-1E400", "+inf")


# ----------------------------------------------------------------------------- file helpers
@dataclass
class Table:
    """A CSV file as rows of cells plus how to write it."""

    rows: list[list[str]]
    newline: str = "\n"
    quoting: int = csv.QUOTE_MINIMAL
    bom: bool = False
    blank_after: frozenset[int] = frozenset()
    trailing_newline: bool = True

    def render(self) -> tuple[str, list[int]]:
        """The file text and the 1-based line each row starts on."""
        out, starts, line = [], [], 1
        for i, row in enumerate(self.rows):
            buf = io.StringIO()
            quoting = csv.QUOTE_MINIMAL if self.quoting == csv.QUOTE_NONNUMERIC else self.quoting
            # "\r\n" makes the writer quote cells holding either character; then the ending
            csv.writer(buf, lineterminator="\r\n", quoting=quoting).writerow(row)
            text = buf.getvalue()[:-2] + self.newline
            if i in self.blank_after:
                text += self.newline
            starts.append(line)
            line += len(LINE_BREAK.findall(text))
            out.append(text)
        text = "".join(out)
        if not self.trailing_newline and text.endswith(self.newline):
            text = text[: -len(self.newline)]
        return ("\ufeff" if self.bom else "") + text, starts


#: The folder this module writes its files in (one of pytest's, set by :func:`_fuzz_folder`).
_FOLDER: list[Path] = []


@pytest.fixture(scope="module", autouse=True)
def _fuzz_folder(tmp_path_factory):
    # A module-scoped folder: hypothesis runs many examples per test function, and a
    # function-scoped tmp_path would be shared by all of them anyway.
    _FOLDER.append(tmp_path_factory.mktemp("fuzz readers "))
    yield
    _FOLDER.pop()


def _write(data: str | bytes) -> Path:
    """``data`` in a new file ``in, put.csv`` of a new folder whose name has a space."""
    path = Path(tempfile.mkdtemp(prefix="fuzz readers ", dir=_FOLDER[-1])) / "in, put.csv"
    path.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
    return path


def _finite(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def number_text(draw, value: float) -> str:
    """``value`` written at a random precision, possibly padded with spaces."""
    style = draw(st.sampled_from(("repr", "fixed", "exp", "g")))
    if style == "repr":
        text = repr(value)
    elif style == "fixed":
        text = f"{value:.{draw(st.integers(0, 8))}f}"
    elif style == "exp":
        text = f"{value:.{draw(st.integers(1, 12))}e}"
    else:
        text = f"{value:.{draw(st.integers(1, 17))}g}"
    pad = draw(st.sampled_from(("", " ", "  ")))
    return pad + text + draw(st.sampled_from(("", " ")))


def _value(text: str) -> float:
    return float(text.strip()) + 0.0


def _is_bad_number(text: str) -> bool:
    if text.strip().lower() in MISSING_TOKENS:
        return False
    try:
        float(text.strip())
    except ValueError:
        return True
    return False


def _layout(draw, rows: list[list[str]]) -> Table:
    return Table(
        rows=rows,
        newline=draw(st.sampled_from(NEWLINES)),
        quoting=draw(st.sampled_from(QUOTINGS)),
        bom=draw(st.booleans()),
        blank_after=frozenset(draw(st.sets(st.integers(0, len(rows) - 1), max_size=2))),
        trailing_newline=draw(st.booleans()),
    )


# ----------------------------------------------------------------------------- weather files
#: Text of the ACIS flag and comment columns: commas, quotes, line breaks, accents.
CELL_TEXT = st.text(alphabet=st.sampled_from(list("abcXYZ 019,;\"'\n\r\t-+.éß°%")), max_size=8).map(
    str.strip
)
STATION = st.text(
    alphabet=st.sampled_from(list("abcdXYZ 0123,\"'-.()é")), min_size=1, max_size=20
).filter(lambda s: s == s.strip() and s)


@dataclass
class WeatherFile:
    """A generated weather file and what reading it must give."""

    kind: str  # "tidy" or "acis"
    table: Table
    dates: list[date]
    values: dict[str, list[float]]  # core variable → values
    station: str | None = None
    extra: dict[str, list] | None = None

    @property
    def date_col(self) -> int:
        return 0 if self.kind == "tidy" else ACIS_COLUMNS.index("Date (Local Standard Time)")

    def col(self, key: str) -> int:
        """Index of a core variable's column."""
        return (
            TIDY_COLUMNS.index(key) if self.kind == "tidy" else ACIS_COLUMNS.index(ACIS_CORE[key])
        )

    def label(self, j: int) -> str:
        return (TIDY_COLUMNS if self.kind == "tidy" else ACIS_COLUMNS)[j]

    @property
    def reader(self):
        return read_tidy_csv if self.kind == "tidy" else read_acis_csv


def acis_date_text(draw, d: date) -> str:
    name = draw(st.sampled_from(MONTH_NAMES[d.month - 1]))
    name = draw(st.sampled_from((name, name.lower(), name.upper())))
    day = f"{d.day:02d}" if draw(st.booleans()) else str(d.day)
    return f"{day}-{name}-{d.year}"


@st.composite
def weather_files(draw, kind: str | None = None, min_days: int = 1) -> WeatherFile:
    """A well-formed tidy or ACIS file: consecutive days, values inside every bound."""
    kind = kind or draw(st.sampled_from(("tidy", "acis")))
    n = draw(st.integers(min_days, MAX_DAYS))
    first = draw(st.dates(date(1900, 1, 1), date(2100, 12, 31)))
    dates = [first + timedelta(days=i) for i in range(n)]
    bounds = {
        "tavg_c": (TEMPERATURE_MIN_C, TEMPERATURE_MAX_C),
        "precip_mm": (0.0, EXTREME_RAIN_MM),
        "et0_mm": (0.0, EXTREME_ET0_MM),
    }
    texts = {k: [draw(number_text(draw(_finite(*b)))) for _ in dates] for k, b in bounds.items()}
    values = {k: [_value(t) for t in v] for k, v in texts.items()}
    if kind == "tidy":
        rows = [list(TIDY_COLUMNS)]
        for i, d in enumerate(dates):
            iso = d.isoformat()
            rows.append([iso, texts["tavg_c"][i], texts["precip_mm"][i], texts["et0_mm"][i]])
        return WeatherFile(kind, _layout(draw, rows), dates, values)
    station = draw(STATION)
    extra: dict[str, list] = {k: [] for k in ACIS_EXTRA_NUMERIC + ACIS_EXTRA_TEXT}
    rows = [list(ACIS_COLUMNS)]
    for i, d in enumerate(dates):
        cells = {
            "Station Name": station,
            "Date (Local Standard Time)": acis_date_text(draw, d),
            **{label: texts[key][i] for key, label in ACIS_CORE.items()},
        }
        for label in ACIS_EXTRA_NUMERIC:
            if draw(st.booleans()):
                cells[label] = draw(number_text(draw(_finite(0.0, 100.0))))
                extra[label].append(_value(cells[label]))
            else:
                cells[label] = draw(st.sampled_from(("", "NA", " m ")))
                extra[label].append(math.nan)
        for label in ACIS_EXTRA_TEXT:
            cells[label] = draw(CELL_TEXT)
            extra[label].append(cells[label].strip())
        rows.append([cells[c] for c in ACIS_COLUMNS])
    return WeatherFile(kind, _layout(draw, rows), dates, values, station=station, extra=extra)


def _assert_same_extra(got: dict, expected: dict) -> None:
    assert set(got) == set(expected)
    for key, values in expected.items():
        for a, b in zip(got[key], values, strict=True):
            assert (isinstance(a, float) and math.isnan(a) and math.isnan(b)) or a == b, key


@FUZZ
@given(wf=weather_files())
def test_weather_file_round_trips(wf):
    text, _ = wf.table.render()
    path = _write(text)
    for series in (
        wf.reader(path),
        read_weather_csv(path),
        read_weather_csv(path, allow_extreme=True),
    ):
        assert series.dates == tuple(wf.dates)
        for key, values in wf.values.items():
            assert np.array_equal(getattr(series, key), np.array(values)), key
        assert series.source == str(path)
        if wf.kind == "acis":
            assert series.station == wf.station
            _assert_same_extra(series.extra, wf.extra)


@FUZZ
@given(wf=weather_files(), data=st.data())
def test_extreme_weather_round_trips_when_allowed(wf, data):
    """Values beyond the plausibility bounds are refused (file, line, column), unless allowed."""
    i = data.draw(st.integers(0, len(wf.dates) - 1))
    key, value = data.draw(
        st.sampled_from(
            [
                ("tavg_c", _finite(EXTREME_TEMPERATURE_C + 0.01, 1e6)),
                ("tavg_c", _finite(-1e6, -EXTREME_TEMPERATURE_C - 0.01)),
                ("tavg_c", _finite(TEMPERATURE_MAX_C + 0.01, EXTREME_TEMPERATURE_C)),
                ("tavg_c", _finite(-EXTREME_TEMPERATURE_C, TEMPERATURE_MIN_C - 0.01)),
                ("precip_mm", _finite(EXTREME_RAIN_MM + 0.01, 1e9)),
                ("et0_mm", _finite(EXTREME_ET0_MM + 0.01, 1e9)),
            ]
        ).flatmap(lambda kv: st.tuples(st.just(kv[0]), kv[1]))
    )
    wf.table.rows[i + 1][wf.col(key)] = repr(value)
    text, starts = wf.table.render()
    path = _write(text)
    err = _value_error(wf.reader, path)
    _assert_names(err, path, starts[i + 1], wf.label(wf.col(key)))
    series = read_weather_csv(path, allow_extreme=True)
    assert getattr(series, key)[i] == value


# ----------------------------------------------------------------------------- error checks
LINE_RE = re.compile(r"\bline (\d+)\b")


def _value_error(read, path: Path, **kwargs) -> str:
    """The message of the ``ValueError`` (exactly that type) that ``read(path)`` raises."""
    with pytest.raises(Exception) as info:
        read(path, **kwargs)
    err = info.value
    assert type(err) is ValueError, f"{type(err).__name__}: {err}"
    return str(err)


def _assert_names(message: str, path: Path, line: int | None, column: str | None) -> None:
    assert str(path) in message, message
    if line is not None:
        found = LINE_RE.search(message)
        assert found is not None and int(found.group(1)) == line, (line, message)
    if column is not None:
        assert repr(column) in message or f"column {column}" in message, (column, message)


@dataclass
class Expect:
    """Where the error of a malformed file must point (``None``: no line / column to name)."""

    line: int | None
    column: str | None = None
    fixed_by_allow_extreme: bool = False


def _broken_bytes(draw, text: str, starts: list[int], row: int) -> tuple[bytes, int]:
    """``text`` with non-UTF-8 bytes or a NUL put somewhere on the first line of row ``row``."""
    bad = draw(st.sampled_from((b"\xff", b"\xc3\x28", b"\x80abc", b"\xed\xa0\x80", b"\x00")))
    k = starts[row] - 1  # 0-based line index
    breaks = list(LINE_BREAK.finditer(text))
    first = breaks[k - 1].end() if k > 0 else (1 if text.startswith("\ufeff") else 0)
    last = breaks[k].start() if k < len(breaks) else len(text)
    at = draw(st.integers(first, last))
    return text[:at].encode() + bad + text[at:].encode(), starts[row]


#: The mutations of a well-formed weather file (one test each).
WEATHER_MUTATIONS = (
    "bad_number",
    "non_finite",
    "missing",
    "negative",
    "out_of_range",
    "bad_date",
    "date_order",
    "short_row",
    "long_row",
    "header_cell",
    "missing_column",
    "extra_column",
    "empty",
    "header_only",
    "bytes",
    "bom_inside",
    "quote",
    "oversized",
    "station",
)


@st.composite
def malformed_weather(draw, mutation: str) -> tuple[WeatherFile, bytes, Expect]:
    """A well-formed weather file with one mutation, and where the error must point."""
    min_days = 2 if mutation == "date_order" else 1
    kind = "acis" if mutation == "station" else None
    wf = draw(weather_files(kind=kind, min_days=min_days))
    rows, n = wf.table.rows, len(wf.dates)
    i = draw(st.integers(1, n))  # the data row to break
    core = ("tavg_c", "precip_mm", "et0_mm")
    numeric = [wf.col(k) for k in core]
    if wf.kind == "acis":
        numeric += [ACIS_COLUMNS.index(c) for c in ACIS_EXTRA_NUMERIC]
    expect: Expect | None = None
    if mutation == "bad_number":
        j = draw(st.sampled_from(numeric))
        rows[i][j] = draw(st.one_of(st.sampled_from(BAD_NUMBERS), TEXT.filter(_is_bad_number)))
        expect = Expect(i, wf.label(j))
    elif mutation == "non_finite":
        j = draw(st.sampled_from(numeric))
        rows[i][j] = draw(st.sampled_from(NON_FINITE))
        expect = Expect(i, wf.label(j))
    elif mutation == "missing":
        j = wf.col(draw(st.sampled_from(core)))
        token = draw(st.sampled_from(MISSING_TOKENS))
        rows[i][j] = draw(st.sampled_from((token, token.upper(), f" {token} ")))
        expect = Expect(i, wf.label(j))
    elif mutation == "negative":
        j = wf.col(draw(st.sampled_from(("precip_mm", "et0_mm"))))
        rows[i][j] = repr(draw(_finite(-1e6, -1e-6)))
        expect = Expect(i, wf.label(j))
    elif mutation == "out_of_range":
        j = wf.col("tavg_c")
        rows[i][j] = repr(
            draw(st.one_of(_finite(TEMPERATURE_MAX_C + 1e-6, 1e9), _finite(-1e9, -40.000001)))
        )
        expect = Expect(i, wf.label(j), fixed_by_allow_extreme=True)
    elif mutation == "bad_date":
        j = wf.date_col
        if wf.kind == "tidy":
            bad = st.one_of(
                st.sampled_from(
                    ("2022-13-01", "2022-02-30", "22-05-01", "01-May-2022", "2022/05/01", "")
                ),
                TEXT,
            ).filter(lambda t: t.strip() and not _parses(date.fromisoformat, t.strip()))
        else:
            bad = st.one_of(
                st.sampled_from(
                    (
                        "31-Feb-2022",
                        "01-Mayo-2022",
                        "2022-05-01",
                        "00-May-2022",
                        "01-May-0",
                        "01-May-99999999999999999999",
                        "99999999999999999999-May-2022",
                        "x-May-2022",
                    )
                ),
                TEXT,
            ).filter(lambda t: t.strip() and not _parses(parse_acis_date, t))
        rows[i][j] = draw(bad)
        expect = Expect(i, wf.label(j))
    elif mutation == "date_order":
        how = draw(st.sampled_from(("duplicate", "swap", "gap", "backwards")))
        dates = list(wf.dates)
        k = draw(st.integers(1, n - 1))  # 0-based index of the day that breaks the run
        if how == "duplicate":
            dates[k] = dates[k - 1]
        elif how == "swap":
            dates[k - 1], dates[k] = dates[k], dates[k - 1]
        elif how == "gap":
            skip = draw(st.integers(1, 400))
            dates[k:] = [d + timedelta(days=skip) for d in dates[k:]]
        else:
            dates[k] = dates[k - 1] - timedelta(days=draw(st.integers(1, 400)))
        for r, d in enumerate(dates, start=1):
            rows[r][wf.date_col] = d.isoformat() if wf.kind == "tidy" else acis_date_text(draw, d)
        first_bad = next(r for r in range(1, n) if dates[r] != dates[r - 1] + timedelta(days=1))
        expect = Expect(first_bad + 1, wf.label(wf.date_col))
    elif mutation == "short_row":
        del rows[i][draw(st.integers(0, len(rows[i]) - 1))]
        expect = Expect(i)
    elif mutation == "long_row":
        rows[i].insert(draw(st.integers(0, len(rows[i]))), draw(st.sampled_from(("", "1", "x"))))
        expect = Expect(i)
    elif mutation == "header_cell":
        j = draw(st.integers(1, len(rows[0]) - 1))  # the first cell picks the format
        rows[0][j] = draw(TEXT.filter(lambda t: t.strip() != rows[0][j]))
        expect = Expect(0, f"{j + 1}")
    elif mutation == "missing_column":
        j = draw(st.integers(1, len(rows[0]) - 1))
        for row in rows:
            del row[j]
        expect = Expect(0)
    elif mutation == "extra_column":
        for row in rows:
            row.append(draw(st.sampled_from(("x", "", "1"))) if row is not rows[0] else "extra")
        expect = Expect(0, f"{len(rows[0])}")
    elif mutation == "empty":
        data = draw(st.sampled_from((b"", b"\xef\xbb\xbf", b"\n", b"\r\n\r\n", b" \n")))
        return wf, data, Expect(None)
    elif mutation == "header_only":
        wf.table.rows = rows[:1]
        wf.table.blank_after = frozenset(draw(st.sets(st.just(0), max_size=1)))
        expect = Expect(None)
    elif mutation == "bytes":
        text, starts = wf.table.render()
        row = draw(st.integers(0, n))
        data, line = _broken_bytes(draw, text, starts, row)
        return wf, data, Expect(line)
    elif mutation == "bom_inside":
        j = draw(st.sampled_from([*numeric[:3], wf.date_col]))
        rows[i][j] = "\ufeff" + rows[i][j].strip()
        expect = Expect(i, wf.label(j))
    elif mutation == "quote":
        j = draw(st.sampled_from(numeric[:3]))
        wf.table.quoting = csv.QUOTE_MINIMAL
        # a quote that never closes, or a character after a closing quote: the raw text
        cell = rows[i][j]
        broken = draw(st.sampled_from(('"' + cell, '"' + cell + '"x')))
        for row in rows:  # no other quote may close the broken one
            row[:] = [c.replace('"', "'") for c in row]
        rows[i][j] = "\x01QUOTE\x01"
        text, starts = wf.table.render()
        text = text.replace("\x01QUOTE\x01", broken, 1)
        return wf, text.encode(), Expect(starts[i])
    elif mutation == "oversized":
        j = draw(st.sampled_from(numeric[:3]))
        rows[i][j] = "1" * OVERSIZED_CELL
        expect = Expect(i)
    elif mutation == "station":
        j = ACIS_COLUMNS.index("Station Name")
        if n == 1:  # a second day, so that a row can differ from the first
            rows.append(list(rows[1]))
            rows[2][wf.date_col] = acis_date_text(draw, wf.dates[0] + timedelta(days=1))
        i = draw(st.integers(1, len(rows) - 1))
        rows[i][j] = draw(STATION.filter(lambda s: s != wf.station))
        if i == 1:  # the first row sets the station: the second one differs from it
            i = 2
        expect = Expect(i, "Station Name")
    text, starts = wf.table.render()
    line = None if expect.line is None else starts[expect.line]
    return wf, text.encode(), Expect(line, expect.column, expect.fixed_by_allow_extreme)


def _parses(parse, text: str) -> bool:
    try:
        parse(text)
    except ValueError:
        return False
    return True


@pytest.mark.parametrize("mutation", WEATHER_MUTATIONS)
@FUZZ_MALFORMED
@given(data=st.data())
def test_malformed_weather_file_is_a_value_error_naming_file_line_column(mutation, data):
    wf, data, expect = data.draw(malformed_weather(mutation))
    path = _write(data)
    message = _value_error(wf.reader, path)
    _assert_names(message, path, expect.line, expect.column)
    # the dispatcher names the file too, and the line (a header problem may be "unrecognised")
    message = _value_error(read_weather_csv, path)
    assert str(path) in message
    if expect.line is not None:
        assert LINE_RE.search(message), message
    if expect.fixed_by_allow_extreme:
        read_weather_csv(path, allow_extreme=True)
    else:
        _value_error(read_weather_csv, path, allow_extreme=True)


@settings(FUZZ, max_examples=RANDOM_BYTES_EXAMPLES)
@given(data=st.binary(max_size=200))
def test_random_bytes_are_a_value_error_or_a_series(data):
    """Arbitrary bytes: a series (by chance a valid file) or a ValueError naming the file."""
    path = _write(data)
    for read in (read_weather_csv, read_tidy_csv, read_acis_csv, Field.from_csv):
        try:
            read(path)
        except Exception as err:  # noqa: BLE001 - the type is what is checked
            assert type(err) is ValueError, f"{read.__name__}: {type(err).__name__}: {err}"
            assert str(path) in str(err)


# ----------------------------------------------------------------------------- field files
FIELD_COLUMNS = CSV_REQUIRED_COLUMNS + CSV_OPTIONAL_COLUMNS
ZONE_NAME = st.text(
    alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"),
    min_size=1,
    max_size=8,
).filter(lambda s: s == s.strip() and s)


@st.composite
def zone_values(draw) -> dict[str, float]:
    """Valid zone values: θr < θwp < νlo < νhi < θan < θs, 0 <= u_min <= u_max, area > 0."""
    alpha = draw(_finite(*ALPHA))
    soil = {
        "theta_r": draw(_finite(*THETA_R)),
        "theta_s": draw(_finite(*THETA_S)),
        "alpha": alpha,
        # Within the solver's validated bounds (scmarl.physics.soils): n >= 1 + 0.06 m * alpha.
        "n": draw(_finite(max(N_VG[0], 1.0 + SOLVER_N_PER_ALPHA * alpha), N_VG[1])),
        "ks": draw(_finite(*KS)),
    }
    vg = VanGenuchten(**soil)
    # theta_wp at or above theta(SOLVER_HEAD_MIN), the driest head the solver is validated at.
    lo = max(soil["theta_r"], vg.theta(SOLVER_HEAD_MIN))
    hi = vg.theta(DEFAULT_ANAEROBIC_HEAD)
    a = draw(_finite(0.05, 0.3))
    b = draw(_finite(a + 0.1, 0.6))
    c = draw(_finite(b + 0.1, 0.95))
    # either bound may be left at its default: keep both defaults compatible with the other
    u_max = draw(_finite(DEFAULT_U_MIN_MM, 100.0))
    return {
        **soil,
        "theta_wp": lo + a * (hi - lo),
        "nu_lo": lo + b * (hi - lo),
        "nu_hi": lo + c * (hi - lo),
        "area": draw(_finite(0.01, 100.0)),
        "u_max_mm": u_max,
        "u_min_mm": draw(_finite(0.0, min(u_max, DEFAULT_U_MAX_MM))),
        "initial_head": draw(_finite(-20.0, -0.01)),
    }


def _zone(name: str, values: dict[str, float]) -> Zone:
    soil = VanGenuchten(**{k: values[k] for k in ("theta_r", "theta_s", "alpha", "n", "ks")})
    rest = {k: v for k, v in values.items() if k not in ("theta_r", "theta_s", "alpha", "n", "ks")}
    return Zone(name, soil, **rest)


@dataclass
class FieldFile:
    table: Table
    header: list[str]
    field: Field | None  # what reading it must give

    def col(self, name: str) -> int:
        return self.header.index(name)


@st.composite
def field_files(draw, min_zones: int = 1) -> FieldFile:
    """A well-formed field CSV: random column order, optional columns present, empty or absent."""
    names = draw(st.lists(ZONE_NAME, min_size=min_zones, max_size=MAX_ZONES, unique=True))
    optional = draw(st.lists(st.sampled_from(CSV_OPTIONAL_COLUMNS), unique=True))
    header = draw(st.permutations([*CSV_REQUIRED_COLUMNS, *optional]))
    rows, zones = [list(header)], []
    for name in names:
        values = draw(zone_values())
        cells = {"name": name}
        read: dict[str, float] = {}
        for col in header[:]:
            if col == "name":
                continue
            if col in CSV_OPTIONAL_COLUMNS and draw(st.integers(0, 3)) == 0:
                cells[col] = draw(st.sampled_from(("", " ")))  # keeps the Zone default
                continue
            cells[col] = draw(number_text(values[col]))
            read[col] = _value(cells[col])
        try:
            zone = _zone(name, read)
        except ValueError:  # the rounding written broke a strict inequality: keep full digits
            for col in read:
                cells[col] = repr(values[col])
                read[col] = values[col]
            zone = _zone(name, read)
        zones.append(zone)
        rows.append([cells[c] for c in header])
    return FieldFile(_layout(draw, rows), list(header), Field(zones=tuple(zones)))


@FUZZ
@given(ff=field_files())
def test_field_file_round_trips(ff):
    text, _ = ff.table.render()
    path = _write(text)
    field = Field.from_csv(path)
    assert field == ff.field
    again = path.with_name("again.csv")
    field.to_csv(again)
    assert Field.from_csv(again) == field


@FUZZ
@given(m=st.integers(1, 30), seed=st.integers(0, 2**31 - 1))
def test_synthetic_field_round_trips_through_to_csv(m, seed):
    field = Field.synthetic(m, seed)
    path = _write("")
    field.to_csv(path)
    assert Field.from_csv(path) == field


@FUZZ
@given(
    name=st.one_of(
        st.text(alphabet=" \t\n\r\x0b\x85\u3000", max_size=3),
        st.builds(lambda a, b: a + b, st.sampled_from(" \t\n"), ZONE_NAME),
        st.builds(lambda a, b: a + b, ZONE_NAME, st.sampled_from(" \t\n")),
        st.builds(lambda a, b: a + "\x00" + b, ZONE_NAME, st.text(max_size=2)),
    )
)
def test_to_csv_refuses_names_it_cannot_read_back(name):
    zone = Field.lethbridge().zones[0]
    field = Field(zones=(Zone(name, zone.soil, zone.nu_lo, zone.nu_hi, zone.theta_wp),))
    with pytest.raises(ValueError, match="zone name"):
        field.to_csv(_write(""))


#: Soil / band / bound values that Zone refuses, with the column the message must name.
INVALID_ZONE_VALUES = (
    ("n", "1.0"),
    ("n", "0.5"),
    ("ks", "0"),
    ("ks", "-1"),
    ("alpha", "0"),
    ("alpha", "-3"),
    ("theta_r", "-0.1"),
    ("theta_s", "1.5"),
    ("theta_s", "0.01"),
    ("nu_lo", "0.9"),
    ("nu_hi", "0.0001"),
    ("theta_wp", "0.99"),
    ("area", "0"),
    ("area", "-2"),
    ("u_max_mm", "0"),
    ("u_min_mm", "-1"),
    ("u_min_mm", "1e6"),
)


#: The mutations of a well-formed field file (one test each).
FIELD_MUTATIONS = (
    "bad_number",
    "non_finite",
    "empty_required",
    "invalid_zone",
    "missing_column",
    "unknown_column",
    "duplicate_column",
    "duplicate_name",
    "empty_name",
    "short_row",
    "long_row",
    "empty",
    "header_only",
    "bytes",
    "quote",
    "oversized",
    "bom_inside",
)


@st.composite
def malformed_fields(draw, mutation: str) -> tuple[bytes, Expect]:
    ff = draw(field_files(min_zones=2 if mutation == "duplicate_name" else 1))
    rows, header = ff.table.rows, ff.header
    n = len(rows) - 1
    i = draw(st.integers(1, n))
    numeric = [c for c in header if c != "name"]
    expect: Expect | None = None
    if mutation == "bad_number":
        col = draw(st.sampled_from(numeric))
        rows[i][ff.col(col)] = draw(
            st.one_of(
                st.sampled_from(BAD_NUMBERS),
                TEXT.filter(lambda t: t.strip() and _is_bad_number(t)),
            )
        )
        expect = Expect(i, col)
    elif mutation == "non_finite":
        col = draw(st.sampled_from(numeric))
        rows[i][ff.col(col)] = draw(st.sampled_from((*NON_FINITE, "nan", "NaN", "-nan")))
        expect = Expect(i, col)
    elif mutation == "empty_required":
        col = draw(st.sampled_from(CSV_REQUIRED_COLUMNS[1:]))
        rows[i][ff.col(col)] = draw(st.sampled_from(("", " ", "\t")))
        expect = Expect(i, col)
    elif mutation == "invalid_zone":
        col, text = draw(st.sampled_from([v for v in INVALID_ZONE_VALUES if v[0] in header]))
        rows[i][ff.col(col)] = text
        expect = Expect(i, None)  # the message blames the column it can (see the test)
    elif mutation == "missing_column":
        col = draw(st.sampled_from(CSV_REQUIRED_COLUMNS))
        j = ff.col(col)
        for row in rows:
            del row[j]
        expect = Expect(0, col)
    elif mutation == "unknown_column":
        name = draw(TEXT.filter(lambda t: t.strip() not in FIELD_COLUMNS))
        for row in rows:
            row.append(name if row is rows[0] else "1")
        expect = Expect(0, name.strip())
    elif mutation == "duplicate_column":
        col = draw(st.sampled_from(header))
        for row in rows:
            row.append(row[ff.col(col)])
        expect = Expect(0, col)
    elif mutation == "duplicate_name":
        k = draw(st.integers(2, n))
        rows[k][ff.col("name")] = rows[k - 1][ff.col("name")]
        expect = Expect(k, "name")
    elif mutation == "empty_name":
        rows[i][ff.col("name")] = draw(st.sampled_from(("", " ", "\t")))
        expect = Expect(i, "name")
    elif mutation == "short_row":
        # cut the row after the name, before a required column (empty from there on)
        name_at = ff.col("name")
        cuts = [
            k
            for k in range(name_at + 1, len(header))
            if any(c in CSV_REQUIRED_COLUMNS for c in header[k:])
        ]
        if cuts:
            k = draw(st.sampled_from(cuts))
            rows[i] = rows[i][:k]
            first = next(c for c in header[k:] if c in CSV_REQUIRED_COLUMNS)
            expect = Expect(i, first)
        else:  # the name is the last required column: a short row is a valid one
            rows[i].append("1")
            expect = Expect(i)
    elif mutation == "long_row":
        rows[i].append(draw(st.sampled_from(("", "1", "x"))))
        expect = Expect(i)
    elif mutation == "empty":
        data = draw(st.sampled_from((b"", b"\xef\xbb\xbf")))
        return data, Expect(None)
    elif mutation == "header_only":
        ff.table.rows = rows[:1]
        expect = Expect(None)
    elif mutation == "bytes":
        text, starts = ff.table.render()
        data, line = _broken_bytes(draw, text, starts, draw(st.integers(0, n)))
        return data, Expect(line)
    elif mutation == "quote":
        col = draw(st.sampled_from(numeric))
        ff.table.quoting = csv.QUOTE_MINIMAL
        for r, row in enumerate(rows[1:], start=1):  # no other quote may close the broken one
            row[ff.col("name")] = f"Z{r}"
        cell = rows[i][ff.col(col)]
        broken = draw(st.sampled_from(('"' + cell, '"' + cell + '"x')))
        rows[i][ff.col(col)] = "\x01QUOTE\x01"
        text, starts = ff.table.render()
        return text.replace("\x01QUOTE\x01", broken, 1).encode(), Expect(starts[i])
    elif mutation == "oversized":
        rows[i][ff.col(draw(st.sampled_from(numeric)))] = "1" * OVERSIZED_CELL
        expect = Expect(i)
    elif mutation == "bom_inside":
        col = draw(st.sampled_from(numeric))
        rows[i][ff.col(col)] = "\ufeff" + (rows[i][ff.col(col)].strip() or "1")
        expect = Expect(i, col)
    text, starts = ff.table.render()
    line = None if expect.line is None else starts[expect.line]
    return text.encode(), Expect(line, expect.column)


@pytest.mark.parametrize("mutation", FIELD_MUTATIONS)
@FUZZ_MALFORMED
@given(data=st.data())
def test_malformed_field_file_is_a_value_error_naming_file_line_column(mutation, data):
    data, expect = data.draw(malformed_fields(mutation))
    path = _write(data)
    message = _value_error(Field.from_csv, path)
    _assert_names(message, path, expect.line, expect.column)


@pytest.mark.parametrize(("column", "text"), INVALID_ZONE_VALUES)
def test_invalid_zone_names_line_and_a_column(column, text):
    path = _write("")
    Field.lethbridge().to_csv(path)
    rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    rows[2][rows[0].index(column)] = text
    path.write_text("\n".join(",".join(r) for r in rows) + "\n", encoding="utf-8")
    message = _value_error(Field.from_csv, path)
    assert f"{path}, line 3, column " in message, message


# ----------------------------------------------------------------------------- regressions
def test_acis_date_beyond_a_c_long_is_a_value_error():
    """Found by fuzzing: ``int`` → ``date`` overflowed (OverflowError) for a huge day/year."""
    header = ",".join(f'"{c}"' for c in ACIS_COLUMNS)
    for bad in ("01-May-99999999999999999999", "99999999999999999999-May-2022"):
        path = _write(f'{header}\n"X","{bad}",1,,,0,,,1,,\n')
        message = _value_error(read_acis_csv, path)
        _assert_names(message, path, 2, "Date (Local Standard Time)")


def test_field_file_bytes_bom_and_oversized_cells_are_value_errors():
    """Found by fuzzing: Field.from_csv let UnicodeDecodeError and csv.Error through, and read
    a leading byte-order mark as part of the first column name."""
    good = "name,theta_r,theta_s,alpha,n,ks,nu_lo,nu_hi,theta_wp\n"
    row = "A,0.078,0.43,4.3,1.56,0.3,0.2,0.28,0.12\n"
    path = _write(b"\xff\xfe garbage")
    _assert_names(_value_error(Field.from_csv, path), path, 1, None)
    path = _write(good + row.replace("0.12", "1" * OVERSIZED_CELL))
    _assert_names(_value_error(Field.from_csv, path), path, 2, None)
    path = _write(good + row.replace("A", "A\x00"))
    _assert_names(_value_error(Field.from_csv, path), path, 2, None)
    assert Field.from_csv(_write("\ufeff" + good + row)).zone_names == ("A",)


def test_weather_rows_are_named_by_their_physical_line():
    """Found by fuzzing: after a quoted cell spanning lines, rows were named by their index."""
    header = ",".join(f'"{c}"' for c in ACIS_COLUMNS)
    ok = '"X","01-May-2022",1,,,0,,"two\nlines",1,,\n'
    bad = '"X","02-May-2022",x,,,0,,,1,,\n'
    path = _write(header + "\n" + ok + bad)
    _assert_names(_value_error(read_acis_csv, path), path, 4, "Air Temp. Avg. (°C)")


def test_unterminated_quote_and_nul_bytes_in_weather_files():
    """Found by fuzzing: an unterminated quote on the last row was read silently, and a NUL in a
    text column was kept (the docstring promises that NUL bytes are refused)."""
    header = "date,tavg_c,precip_mm,et0_mm\n"
    path = _write(header + '2022-05-01,1,0,"0\n')
    _assert_names(_value_error(read_tidy_csv, path), path, 2, None)
    acis = ",".join(f'"{c}"' for c in ACIS_COLUMNS)
    path = _write(acis + '\n"X","01-May-2022",1,,,0,,"a\x00",1,,\n')
    _assert_names(_value_error(read_weather_csv, path), path, 2, None)
    path = _write(b"")
    assert "empty file" in _value_error(read_weather_csv, path)
