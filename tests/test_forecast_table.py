"""Issued-forecast CSV files (scmarl.weather.forecast_table; docs/field_data.md)."""

from __future__ import annotations

import random
from datetime import date, timedelta

import numpy as np
import pytest

from scmarl.weather.forecast_table import ForecastTable, IssuedForecast, read_forecast_csv

HEADER = "issue_date,lead_day,et0_mm,precip_mm\n"


def day(d: int) -> date:
    return date(2022, 5, d)


def write(tmp_path, text: str, name: str = "forecast.csv"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def read(tmp_path, text: str, **kwargs) -> ForecastTable:
    return read_forecast_csv(write(tmp_path, text), **kwargs)


def error(tmp_path, text: str, **kwargs) -> str:
    """The one-line ValueError message of reading ``text`` (it starts with the file)."""
    p = write(tmp_path, text)
    with pytest.raises(ValueError) as info:
        read_forecast_csv(p, **kwargs)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{p}")
    return message.replace(str(p), "<file>")  # so that no check matches the test's folder name


def rows(issue: int, leads, et0=3.0, rain=0.0) -> list[str]:
    return [f"2022-05-{issue:02d},{k},{et0 + k / 10},{rain}" for k in leads]


# --- reading ----------------------------------------------------------------------------------


def test_read_two_issues(tmp_path):
    table = read(tmp_path, HEADER + "\n".join(rows(1, range(3)) + rows(2, range(2))) + "\n")
    assert [f.issue_date for f in table.issues] == [day(1), day(2)]
    first, second = table.issues
    assert first.dates == (day(1), day(2), day(3)) and first.horizon == 3
    assert first.et0_mm.tolist() == [3.0, 3.1, 3.2] and first.et0_mm.dtype == np.float64
    assert first.precip_mm.tolist() == [0.0, 0.0, 0.0]
    assert first.tavg_c is None
    assert second.dates == (day(2), day(3))
    assert table.source.endswith("forecast.csv")


def test_unsorted_rows_and_columns_in_any_order(tmp_path):
    lines = [",".join(reversed(r.split(","))) for r in rows(3, range(4)) + rows(1, range(5))]
    random.Random(1).shuffle(lines)
    table = read(tmp_path, "precip_mm,et0_mm,lead_day,issue_date\n" + "\n".join(lines) + "\n")
    in_order = read(tmp_path, HEADER + "\n".join(rows(1, range(5)) + rows(3, range(4))) + "\n")
    assert table == in_order and table.sha256() == in_order.sha256()
    assert table.issues[0].et0_mm.tolist() == [3.0, 3.1, 3.2, 3.3, 3.4]


def test_leads_may_start_after_the_issue_day(tmp_path):
    table = read(tmp_path, HEADER + "\n".join(rows(1, [1, 2, 3])) + "\n")
    assert table.issues[0].dates == (day(2), day(3), day(4))


def test_tavg_from_tmin_and_tmax(tmp_path):
    text = (
        "issue_date,lead_day,et0_mm,precip_mm,tmin_c,tmax_c\n"
        "2022-05-01,0,3,0,4.0,17.0\n"
        "2022-05-01,1,3,0,-2.5,10.5\n"
    )
    assert read(tmp_path, text).issues[0].tavg_c.tolist() == [10.5, 4.0]


def test_tavg_column_is_preferred(tmp_path):
    text = (
        "issue_date,lead_day,et0_mm,precip_mm,tmin_c,tmax_c,tavg_c\n2022-05-01,0,3,0,4.0,17.0,9.0\n"
    )
    assert read(tmp_path, text).issues[0].tavg_c.tolist() == [9.0]
    text = "issue_date,lead_day,et0_mm,precip_mm,tavg_c\n2022-05-01,0,3,0,12.5\n"
    assert read(tmp_path, text).issues[0].tavg_c.tolist() == [12.5]


def test_allow_extreme(tmp_path):
    text = HEADER + "2022-05-01,0,25.0,600\n"
    assert "implausible" in error(tmp_path, text)
    f = read(tmp_path, text, allow_extreme=True).issues[0]
    assert f.et0_mm.tolist() == [25.0] and f.precip_mm.tolist() == [600.0]


# --- latest and starting ----------------------------------------------------------------------


@pytest.fixture
def table(tmp_path) -> ForecastTable:
    lines = rows(1, range(7)) + rows(3, [1, 2, 3]) + rows(5, range(3))
    # issue 1 covers 1..7, issue 3 covers 4..6 (from lead 1), issue 5 covers 5..7
    return read(tmp_path, HEADER + "\n".join(lines) + "\n")


@pytest.mark.parametrize(
    "d, issued",
    [
        (day(1), day(1)),
        (day(2), day(1)),
        (day(3), day(1)),  # issue 3 does not cover its own issue day
        (day(4), day(3)),
        (day(5), day(5)),
        (day(7), day(5)),
        (day(8), None),  # nothing issued reaches day 8
        (date(2022, 4, 30), None),  # before the first issue
    ],
)
def test_latest_picks_the_latest_issue_that_covers_the_day(table, d, issued):
    got = table.latest(d)
    assert (None if got is None else got.issue_date) == issued


def test_latest_ignores_issues_after_the_day(tmp_path):
    table = read(tmp_path, HEADER + "\n".join(rows(1, range(10)) + rows(4, range(10))) + "\n")
    assert table.latest(day(3)).issue_date == day(1)
    assert table.latest(day(4)).issue_date == day(4)


def test_starting(table):
    f = table.issues[0]
    part = f.starting(day(3), horizon=2)
    assert part.issue_date == day(1) and part.dates == (day(3), day(4))
    assert part.et0_mm.tolist() == [3.2, 3.3]
    assert f.starting(day(6), horizon=10).dates == (day(6), day(7))
    assert f.starting(day(1), horizon=7) == f
    with pytest.raises(ValueError, match="outside"):
        f.starting(day(8), horizon=1)
    with pytest.raises(ValueError, match="outside"):
        table.issues[1].starting(day(3), horizon=1)  # issue 3 starts on day 4
    with pytest.raises(ValueError, match="horizon"):
        f.starting(day(1), horizon=0)


def test_starting_keeps_temperatures(tmp_path):
    text = (
        "issue_date,lead_day,et0_mm,precip_mm,tavg_c\n"
        "2022-05-01,0,3,0,10\n2022-05-01,1,3,0,11\n2022-05-01,2,3,0,12\n"
    )
    f = read(tmp_path, text).issues[0]
    assert f.starting(day(2), 5).tavg_c.tolist() == [11.0, 12.0]


# --- the dataclasses --------------------------------------------------------------------------


def test_sha256_is_of_the_content(tmp_path):
    a = read(tmp_path, HEADER + "\n".join(rows(1, range(3))) + "\n")
    b = read_forecast_csv(write(tmp_path, HEADER + "\n".join(rows(1, range(3))) + "\n", "b.csv"))
    assert a == b and a.sha256() == b.sha256() and a.source != b.source
    c = read_forecast_csv(
        write(tmp_path, HEADER + "\n".join(rows(1, range(3), rain=0.5)) + "\n", "c.csv")
    )
    assert c != a and c.sha256() != a.sha256()
    d = read_forecast_csv(write(tmp_path, HEADER + "\n".join(rows(1, [1, 2, 3])) + "\n", "d.csv"))
    assert d.sha256() != a.sha256()
    z = read_forecast_csv(write(tmp_path, HEADER + "2022-05-01,0,3.0,-0.0\n", "z.csv"))
    zero = read_forecast_csv(write(tmp_path, HEADER + "2022-05-01,0,3.0,0.0\n", "zero.csv"))
    assert z.sha256() == zero.sha256() and z == zero


def test_arrays_are_read_only(table):
    with pytest.raises(ValueError):
        table.issues[0].et0_mm[0] = 1.0


def test_issued_forecast_validates():
    with pytest.raises(ValueError, match="consecutive"):
        IssuedForecast(day(1), (day(1), day(3)), np.ones(2), np.zeros(2))
    with pytest.raises(ValueError, match="before its issue day"):
        IssuedForecast(day(2), (day(1),), np.ones(1), np.zeros(1))
    with pytest.raises(ValueError, match="values"):
        IssuedForecast(day(1), (day(1),), np.ones(2), np.zeros(1))
    with pytest.raises(ValueError, match=">= 0"):
        IssuedForecast(day(1), (day(1),), -np.ones(1), np.zeros(1))


def test_table_needs_increasing_issue_dates():
    f = IssuedForecast(day(1), (day(1),), np.ones(1), np.zeros(1))
    with pytest.raises(ValueError, match="strictly increasing"):
        ForecastTable((f, f))
    assert ForecastTable(()).latest(day(1)) is None


# --- errors, each with its line and column -----------------------------------------------------


def test_a_gap_in_leads_names_the_missing_lead(tmp_path):
    message = error(tmp_path, HEADER + "\n".join(rows(1, [0, 1, 3, 4])) + "\n")
    assert "line 4, column 'lead_day'" in message
    assert "lacks lead 2" in message


def test_a_gap_after_the_first_lead(tmp_path):
    message = error(tmp_path, HEADER + "\n".join(rows(2, [3, 1])) + "\n")
    assert "line 2, column 'lead_day'" in message and "lacks lead 2" in message


def test_duplicate_issue_and_lead(tmp_path):
    text = HEADER + "\n".join(rows(1, range(3)) + ["2022-05-01,1,3.5,0.0"]) + "\n"
    message = error(tmp_path, text)
    assert "line 5, column 'lead_day'" in message and "repeats line 3" in message


@pytest.mark.parametrize("lead", ["-1", "1.5", "x", "", "+1", "1e2"])
def test_lead_not_a_non_negative_integer(tmp_path, lead):
    message = error(tmp_path, HEADER + f"2022-05-01,0,3,0\n2022-05-01,{lead},3,0\n")
    assert "line 3, column 'lead_day'" in message and "non-negative integer" in message


def test_lead_past_the_calendar(tmp_path):
    message = error(tmp_path, HEADER + "2022-05-01,99999999,3,0\n")
    assert "line 2, column 'lead_day'" in message


@pytest.mark.parametrize("bad", ["2022-02-30", "20220501", "2022/05/01", ""])
def test_bad_issue_date(tmp_path, bad):
    message = error(tmp_path, HEADER + f"{bad},0,3,0\n")
    assert "line 2, column 'issue_date': not an ISO date" in message


@pytest.mark.parametrize(
    "header, expected",
    [
        ("issue_date,lead_day,et0_mm\n", "line 1, column 'precip_mm': missing column"),
        ("lead_day,et0_mm,precip_mm\n", "line 1, column 'issue_date': missing column"),
        ("issue_date,lead_day,et0_mm,precip_mm,wind\n", "line 1, column 5 ('wind'): unknown"),
        ("issue_date,lead_day,ET0_mm,precip_mm\n", "line 1, column 3 ('ET0_mm'): unknown"),
        (
            "issue_date,lead_day,et0_mm,precip_mm,et0_mm\n",
            "line 1, column 5 ('et0_mm'): duplicate column (also column 3)",
        ),
        (
            "issue_date,lead_day,et0_mm,precip_mm,tmin_c\n",
            "line 1, column 5 ('tmin_c'): tmin_c without tmax_c",
        ),
        (
            "issue_date,lead_day,et0_mm,precip_mm,tmax_c\n",
            "line 1, column 5 ('tmax_c'): tmax_c without tmin_c",
        ),
    ],
)
def test_header_errors(tmp_path, header, expected):
    assert expected in error(tmp_path, header + "2022-05-01,0,3,0,1\n")


@pytest.mark.parametrize(
    "cells, column, expected",
    [
        ("-0.1,0", "et0_mm", "negative amount"),
        ("3,-2", "precip_mm", "negative amount"),
        ("nan,0", "et0_mm", "not finite"),
        ("3,inf", "precip_mm", "not finite"),
        ("3,", "precip_mm", "empty value"),
        ("three,0", "et0_mm", "not a number"),
        ("21,0", "et0_mm", "implausible"),
        ("3,501", "precip_mm", "implausible"),
    ],
)
def test_bad_amounts(tmp_path, cells, column, expected):
    message = error(tmp_path, HEADER + f"2022-05-01,0,3,0\n2022-05-01,1,{cells}\n")
    assert f"line 3, column {column!r}" in message and expected in message


@pytest.mark.parametrize(
    "cells, column, expected",
    [
        ("20,10", "tmin_c", "above tmax"),
        ("-70,10", "tmin_c", "implausible"),
        ("5,61", "tmax_c", "implausible"),
        ("45,59", "tmin_c", "implausible daily mean"),
        (",10", "tmin_c", "empty value"),
    ],
)
def test_bad_temperatures(tmp_path, cells, column, expected):
    text = f"issue_date,lead_day,et0_mm,precip_mm,tmin_c,tmax_c\n2022-05-01,0,3,0,{cells}\n"
    message = error(tmp_path, text)
    assert f"line 2, column {column!r}" in message and expected in message


def test_implausible_mean_temperature(tmp_path):
    text = "issue_date,lead_day,et0_mm,precip_mm,tavg_c\n2022-05-01,0,3,0,46\n"
    assert "line 2, column 'tavg_c': implausible" in error(tmp_path, text)


def test_extra_cell_beyond_the_header(tmp_path):
    assert "line 2, column 5" in error(tmp_path, HEADER + "2022-05-01,0,3,0,9\n")


@pytest.mark.parametrize(
    "text, expected",
    [("", "empty file"), (HEADER, "no forecast rows"), (HEADER + "\n", "no forecast rows")],
)
def test_empty_or_header_only(tmp_path, text, expected):
    assert expected in error(tmp_path, text)


def test_not_utf8_or_not_csv(tmp_path):
    p = tmp_path / "latin1.csv"
    p.write_bytes((HEADER + "2022-05-01,0,3,0 °\n").encode("latin-1"))
    with pytest.raises(ValueError) as info:
        read_forecast_csv(p)
    assert str(p) in str(info.value) and "line 2" in str(info.value)
    assert "not UTF-8" in str(info.value)
    assert "not a CSV" in error(tmp_path, HEADER + '"2022-05-01,0,3,0\n')


def test_many_issues_round_numbers(tmp_path):
    # A season of daily issues, 7 leads each: latest(d) is always the issue of d itself.
    start = date(2022, 5, 1)
    lines = [
        f"{(start + timedelta(days=i)).isoformat()},{k},{3 + k},{0}"
        for i in range(30)
        for k in range(7)
    ]
    table = read(tmp_path, HEADER + "\n".join(lines) + "\n")
    assert len(table.issues) == 30
    for i in range(30):
        d = start + timedelta(days=i)
        assert table.latest(d).issue_date == d
    assert table.latest(start + timedelta(days=35)).issue_date == start + timedelta(days=29)
    assert table.latest(start + timedelta(days=36)) is None
