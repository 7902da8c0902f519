"""Sensor-log CSV files of a field's zones (scmarl.estimation.sensor_log; docs/field_data.md)."""

from __future__ import annotations

import math
import random
from datetime import date

import numpy as np
import pytest

from scmarl.estimation.sensor_log import SensorLog, read_sensor_log, write_sensor_log
from scmarl.field import Field

ZONES = Field.lethbridge().zone_names  # ("MZ1", "MZ2", "MZ3")
D1, D2, D3, D4 = (date(2022, 5, d) for d in (1, 2, 3, 4))


def write(tmp_path, text: str, name: str = "sensors.csv"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def read(tmp_path, text: str, **kwargs) -> SensorLog:
    return read_sensor_log(write(tmp_path, text), ZONES, **kwargs)


def error(tmp_path, text: str, **kwargs) -> str:
    """The one-line ValueError message of reading ``text`` (it starts with the file)."""
    p = write(tmp_path, text)
    with pytest.raises(ValueError) as info:
        read_sensor_log(p, ZONES, **kwargs)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{p}")
    return message.replace(str(p), "<file>")  # so that no check matches the test's folder name


# --- reading ----------------------------------------------------------------------------------


def test_several_readings_a_day_are_averaged(tmp_path):
    log = read(
        tmp_path,
        "date,time,zone,theta\n"
        "2022-05-01,06:00,MZ1,0.1\n"
        "2022-05-01,12:00,MZ1,0.2\n"
        "2022-05-01,18:00,MZ1,0.3\n"
        "2022-05-01,06:00,MZ2,0.25\n",
    )
    assert log.dates == (D1,)
    assert log.counts.tolist() == [[3, 1, 0]]
    assert log.theta[0, 0] == math.fsum([0.1, 0.2, 0.3]) / 3
    assert log.theta[0, 1] == 0.25
    assert np.isnan(log.theta[0, 2])
    assert log.theta.dtype == np.float64 and log.counts.dtype == np.int64


def test_readings_without_a_time_are_each_a_reading(tmp_path):
    log = read(tmp_path, "date,zone,theta\n2022-05-01,MZ2,0.2\n2022-05-01,MZ2,0.2\n")
    assert log.counts.tolist() == [[0, 2, 0]]
    assert log.theta[0, 1] == 0.2


def test_time_does_not_weight_the_mean(tmp_path):
    # Two readings in the morning and one at night: the plain mean of the three.
    log = read(
        tmp_path,
        "date,time,zone,theta\n"
        "2022-05-01,06:00,MZ1,0.20\n"
        "2022-05-01,06:30,MZ1,0.20\n"
        "2022-05-01,23:00,MZ1,0.26\n",
    )
    assert log.theta[0, 0] == pytest.approx(0.22, abs=1e-15)


def test_missing_days_are_gaps(tmp_path):
    log = read(
        tmp_path,
        "date,zone,theta\n2022-05-01,MZ2,0.21\n2022-05-02,MZ1,0.22\n2022-05-04,MZ2,0.23\n",
    )
    assert log.dates == (D1, D2, D4)
    expected = [[np.nan, 0.21, np.nan], [0.22, np.nan, np.nan], [np.nan, 0.23, np.nan]]
    np.testing.assert_array_equal(log.theta, expected)
    assert log.counts.tolist() == [[0, 1, 0], [1, 0, 0], [0, 1, 0]]
    assert np.isnan(log.on(D3)).all() and log.on(D3).shape == (3,)
    np.testing.assert_array_equal(log.on(D4), [np.nan, 0.23, np.nan])


def test_columns_follow_the_field_order_not_the_file(tmp_path):
    log = read(tmp_path, "theta,zone,date\n0.3,MZ3,2022-05-01\n0.1,MZ1,2022-05-01\n")
    assert log.zone_names == ZONES
    np.testing.assert_array_equal(log.theta, [[0.1, np.nan, 0.3]])


def test_percent_column_is_divided_by_100(tmp_path):
    log = read(
        tmp_path,
        "date,zone,theta_pct\n2022-05-01,MZ1,25.5\n2022-05-01,MZ2,0\n2022-05-01,MZ3,100\n",
    )
    assert log.theta[0].tolist() == [25.5 / 100, 0.0, 1.0]


def test_unsorted_rows_give_the_same_log_bit_for_bit(tmp_path):
    lines = [
        f"2022-05-0{d},{h:02d}:00,{z},{v!r}"
        for d in (1, 2, 3)
        for h, v in zip((6, 12, 18), (0.1, 0.2, 0.3), strict=True)
        for z in ZONES
    ]
    header = "date,time,zone,theta\n"
    in_order = read_sensor_log(write(tmp_path, header + "\n".join(lines) + "\n"), ZONES)
    shuffled = lines[:]
    random.Random(0).shuffle(shuffled)
    p = write(tmp_path, header + "\n".join(shuffled) + "\n", name="shuffled.csv")
    other = read_sensor_log(p, ZONES)
    assert other.dates == in_order.dates == (D1, D2, D3)
    assert other.theta.tobytes() == in_order.theta.tobytes()
    assert other.counts.tolist() == in_order.counts.tolist()
    assert other == in_order and other.sha256() == in_order.sha256()


def test_repeated_reading_with_the_same_value_counts_once(tmp_path):
    log = read(
        tmp_path,
        "date,time,zone,theta\n"
        "2022-05-01,08:00,MZ1,0.2\n"
        "2022-05-01,08:00:00,MZ1,0.2\n"  # the same time, written with seconds
        "2022-05-01,20:00,MZ1,0.3\n",
    )
    assert log.counts[0, 0] == 2
    assert log.theta[0, 0] == 0.25


def test_header_whitespace_bom_and_blank_lines(tmp_path):
    p = tmp_path / "bom.csv"
    p.write_bytes("\ufeff date , zone , theta \n\n2022-05-01, MZ1 ,0.2\n\n".encode())
    log = read_sensor_log(p, ZONES)
    assert log.theta[0, 0] == 0.2 and log.source == str(p)


def test_depth_that_matches_the_model_is_accepted(tmp_path):
    text = "date,zone,theta,depth_m\n2022-05-01,MZ1,0.2,0.250\n2022-05-02,MZ1,0.2,\n"
    assert len(read(tmp_path, text, depth_m=0.25).dates) == 2
    assert len(read(tmp_path, text).dates) == 2


def test_theta_bounds_are_inclusive(tmp_path):
    bounds = {z.name: (z.soil.theta_r, z.soil.theta_s) for z in Field.lethbridge().zones}
    log = read(
        tmp_path, "date,zone,theta\n2022-05-01,MZ1,0.43\n2022-05-01,MZ3,0.1\n", theta_bounds=bounds
    )
    assert log.theta[0, 0] == 0.43 and log.theta[0, 2] == 0.1


# --- errors, each with its line and column -----------------------------------------------------


@pytest.mark.parametrize(
    "text, expected",
    [
        ("date,zone,theta,foo\n2022-05-01,MZ1,0.2,x\n", ["line 1, column 4 ('foo'): unknown"]),
        ("Date,zone,theta\n2022-05-01,MZ1,0.2\n", ["line 1, column 1 ('Date'): unknown"]),
        ("date,theta\n2022-05-01,0.2\n", ["line 1, column 'zone': missing column"]),
        ("time,zone,theta\n08:00,MZ1,0.2\n", ["line 1, column 'date': missing column"]),
        ("date,zone\n2022-05-01,MZ1\n", ["line 1, column 'theta': missing column", "theta_pct"]),
        (
            "date,zone,theta,theta_pct\n2022-05-01,MZ1,0.2,20\n",
            ["line 1, column 4 ('theta_pct'): give theta or theta_pct, not both"],
        ),
        (
            "date,zone,theta,date\n2022-05-01,MZ1,0.2,2022-05-01\n",
            ["line 1, column 4 ('date'): duplicate column (also column 1)"],
        ),
    ],
)
def test_header_errors(tmp_path, text, expected):
    message = error(tmp_path, text)
    for part in expected:
        assert part in message


@pytest.mark.parametrize(
    "bad", ["2022-13-01", "2022-02-30", "20220501", "2022-5-1", "01/05/2022", ""]
)
def test_bad_date(tmp_path, bad):
    message = error(tmp_path, f"date,zone,theta\n2022-05-01,MZ1,0.2\n{bad},MZ1,0.2\n")
    assert "line 3, column 'date': not an ISO date" in message


@pytest.mark.parametrize("bad", ["8:00", "25:00", "08:60", "08:00:61", "08:00 AM", "0800", ""])
def test_bad_time(tmp_path, bad):
    message = error(tmp_path, f"date,time,zone,theta\n2022-05-01,{bad},MZ1,0.2\n")
    assert "line 2, column 'time': not a time" in message


def test_unknown_zone_lists_the_fields_zones(tmp_path):
    message = error(tmp_path, "date,zone,theta\n2022-05-01,MZ1,0.2\n2022-05-01,MZ4,0.2\n")
    assert "line 3, column 'zone': unknown zone 'MZ4'" in message
    assert "MZ1, MZ2, MZ3" in message


@pytest.mark.parametrize(
    "cell, expected",
    [
        ("abc", "'abc' is not a number"),
        ("0,2", "values but"),  # an unquoted decimal comma makes an extra cell
        ("nan", "'nan' is not finite"),
        ("inf", "'inf' is not finite"),
        ("", "empty θ"),
        ("-0.01", "outside [0, 1]"),
        ("1.5", "looks like percent: name the column theta_pct"),
        ("25", "looks like percent: name the column theta_pct"),
    ],
)
def test_bad_theta(tmp_path, cell, expected):
    message = error(tmp_path, f"date,zone,theta\n2022-05-01,MZ1,0.2\n2022-05-02,MZ1,{cell}\n")
    assert "line 3, column" in message
    assert expected in message
    if expected != "values but":
        assert "column 'theta'" in message


def test_theta_far_above_percent_has_no_percent_hint(tmp_path):
    message = error(tmp_path, "date,zone,theta\n2022-05-01,MZ1,150\n")
    assert "line 2, column 'theta'" in message and "outside [0, 1]" in message
    assert "looks like percent" not in message


@pytest.mark.parametrize("cell", ["100.5", "-1"])
def test_percent_out_of_range(tmp_path, cell):
    message = error(tmp_path, f"date,zone,theta_pct\n2022-05-01,MZ1,{cell}\n")
    assert "line 2, column 'theta_pct'" in message and "outside [0, 100]" in message


def test_theta_outside_the_zones_physical_range(tmp_path):
    bounds = {z.name: (z.soil.theta_r, z.soil.theta_s) for z in Field.lethbridge().zones}
    text = "date,zone,theta_pct\n2022-05-01,MZ1,40\n2022-05-01,MZ3,40\n"
    message = error(tmp_path, text, theta_bounds=bounds)
    assert "line 3, column 'theta_pct'" in message
    assert "zone 'MZ3'" in message and "[0.1, 0.39]" in message
    message = error(tmp_path, "date,zone,theta\n2022-05-01,MZ2,0.05\n", theta_bounds=bounds)
    assert "line 2, column 'theta'" in message and "physical range" in message


def test_theta_bounds_of_an_unknown_zone(tmp_path):
    p = write(tmp_path, "date,zone,theta\n2022-05-01,MZ1,0.2\n")
    with pytest.raises(ValueError, match="'MZ9'"):
        read_sensor_log(p, ZONES, theta_bounds={"MZ9": (0.05, 0.4)})


def test_depth_that_differs_from_the_model(tmp_path):
    text = "date,zone,theta,depth_m\n2022-05-01,MZ1,0.2,0.25\n2022-05-02,MZ1,0.2,0.3\n"
    message = error(tmp_path, text, depth_m=0.25)
    assert "line 3, column 'depth_m'" in message
    assert "0.3 m" in message and "averages θ over the top 0.25 m" in message


@pytest.mark.parametrize("cell, expected", [("deep", "not a number"), ("0", "must be > 0")])
def test_bad_depth(tmp_path, cell, expected):
    message = error(tmp_path, f"date,zone,theta,depth_m\n2022-05-01,MZ1,0.2,{cell}\n")
    assert "line 2, column 'depth_m'" in message and expected in message


def test_repeated_reading_with_a_different_value(tmp_path):
    message = error(
        tmp_path,
        "date,time,zone,theta\n"
        "2022-05-01,08:00,MZ1,0.2\n"
        "2022-05-01,08:00,MZ2,0.3\n"
        "2022-05-01,08:00,MZ1,0.21\n",
    )
    assert "line 4, column 'theta'" in message
    assert "on line 2" in message and "08:00" in message


def test_extra_cell_beyond_the_header(tmp_path):
    message = error(tmp_path, "date,zone,theta\n2022-05-01,MZ1,0.2,x\n")
    assert "line 2, column 4" in message


def test_line_numbers_count_blank_lines(tmp_path):
    message = error(tmp_path, "date,zone,theta\n\n2022-05-01,MZ1,0.2\n\n2022-05-01,MZ5,0.2\n")
    assert "line 5, column 'zone'" in message


@pytest.mark.parametrize(
    "text, expected",
    [
        ("", "empty file"),
        ("date,zone,theta\n", "no readings"),
        ("date,zone,theta\n\n\n", "no readings"),
    ],
)
def test_empty_or_header_only(tmp_path, text, expected):
    assert expected in error(tmp_path, text)


def test_not_utf8(tmp_path):
    p = tmp_path / "latin1.csv"
    p.write_bytes("date,zone,theta\n2022-05-01,MZé,0.2\n".encode("latin-1"))
    with pytest.raises(ValueError) as info:
        read_sensor_log(p, ZONES)
    assert str(p) in str(info.value) and "line 2" in str(info.value)
    assert "not UTF-8" in str(info.value)


def test_not_csv(tmp_path):
    message = error(tmp_path, 'date,zone,theta\n"2022-05-01,MZ1,0.2\n')
    assert "line 2" in message and "not a CSV" in message


def test_bad_zone_names_of_the_field(tmp_path):
    p = write(tmp_path, "date,zone,theta\n2022-05-01,MZ1,0.2\n")
    for names in ([], ["MZ1", "MZ1"], [" MZ1"], [""]):
        with pytest.raises(ValueError):
            read_sensor_log(p, names)


# --- the SensorLog ----------------------------------------------------------------------------


def log_of_three_days() -> SensorLog:
    nan = np.nan
    return SensorLog.from_array(
        [D1, D2, D4],
        ZONES,
        [[0.1 + 0.2, nan, 1 / 3], [nan, 0.25, nan], [0.2, 0.21, 0.22]],
        source="test",
    )


def test_write_read_round_trip_is_bit_exact(tmp_path):
    log = log_of_three_days()
    p = tmp_path / "sub" / "out.csv"
    write_sensor_log(p, log)
    text = p.read_text(encoding="utf-8")
    assert text.splitlines()[0] == "date,zone,theta"
    assert len(text.splitlines()) == 1 + int((~np.isnan(log.theta)).sum())
    back = read_sensor_log(p, ZONES)
    assert back.dates == log.dates
    assert back.theta.tobytes() == log.theta.tobytes()  # NaN gaps included
    assert back == log and back.sha256() == log.sha256()
    assert sorted(x.name for x in p.parent.iterdir()) == ["out.csv"]  # no temporary left


def test_round_trip_of_averaged_readings(tmp_path):
    first = read(
        tmp_path,
        "date,time,zone,theta_pct\n"
        "2022-05-01,06:00,MZ1,21.3\n2022-05-01,18:00,MZ1,22.9\n2022-05-01,07:00,MZ3,30.1\n"
        "2022-05-03,06:00,MZ2,19.7\n",
    )
    p = tmp_path / "again.csv"
    write_sensor_log(p, first)
    back = read_sensor_log(p, ZONES)
    assert back.theta.tobytes() == first.theta.tobytes() and back == first
    assert back.counts.tolist() == [[1, 0, 1], [0, 1, 0]]  # one row per cell now
    write_sensor_log(tmp_path / "third.csv", back)
    assert (tmp_path / "third.csv").read_bytes() == p.read_bytes()


def test_write_replaces_an_existing_file(tmp_path):
    p = write(tmp_path, "old content\n", name="out.csv")
    write_sensor_log(p, log_of_three_days())
    assert read_sensor_log(p, ZONES) == log_of_three_days()


def test_until(tmp_path):
    log = log_of_three_days()
    assert log.until(D4) == log
    part = log.until(D3)
    assert part.dates == (D1, D2) and part.theta.shape == (2, 3)
    assert part.theta.tobytes() == log.theta[:2].tobytes()
    assert part.counts.tolist() == log.counts[:2].tolist()
    assert np.isnan(part.on(D4)).all()
    assert log.until(D2).dates == (D1, D2)
    empty = log.until(date(2022, 4, 30))
    assert empty.dates == () and empty.theta.shape == (0, 3)


def test_sha256_is_of_the_content():
    log = log_of_three_days()
    same = SensorLog.from_array(log.dates, ZONES, log.theta.copy(), source="elsewhere")
    assert same == log and same.sha256() == log.sha256() and hash(same) == hash(log)
    changed = log.theta.copy()
    changed[1, 1] = np.nextafter(0.25, 1)
    other = SensorLog.from_array(log.dates, ZONES, changed)
    assert other != log and other.sha256() != log.sha256()
    renamed = SensorLog.from_array(log.dates, ("A", "B", "C"), log.theta)
    assert renamed.sha256() != log.sha256()
    negative_zero = SensorLog.from_array([D1], ["A"], [[-0.0]])
    assert negative_zero.sha256() == SensorLog.from_array([D1], ["A"], [[0.0]]).sha256()


def test_arrays_are_read_only():
    log = log_of_three_days()
    with pytest.raises(ValueError):
        log.theta[0, 0] = 0.5
    with pytest.raises(ValueError):
        log.counts[0, 0] = 5


def test_from_array_leaves_out_days_without_a_reading():
    log = SensorLog.from_array(
        [D1, D2, D3], ["A", "B"], [[0.2, np.nan], [np.nan, np.nan], [0.1, 0.3]]
    )
    assert log.dates == (D1, D3)
    assert log.counts.tolist() == [[1, 0], [1, 1]]


@pytest.mark.parametrize(
    "dates, names, theta, match",
    [
        ([D1, D2], ["A", "B"], [[0.2, 0.2]], "shape"),
        ([D1], ["A", "B"], [0.2, 0.2], "shape"),
        ([D2, D1], ["A"], [[0.2], [0.2]], "strictly increasing"),
        ([D1, D1], ["A"], [[0.2], [0.2]], "strictly increasing"),
        ([D1], ["A"], [[1.2]], r"\[0, 1\]"),
        ([D1], ["A"], [[np.inf]], r"\[0, 1\]"),
        ([D1], ["A"], [[-0.1]], r"\[0, 1\]"),
        ([D1], ["A", "A"], [[0.2, 0.2]], "unique"),
    ],
)
def test_from_array_validates(dates, names, theta, match):
    with pytest.raises(ValueError, match=match):
        SensorLog.from_array(dates, names, theta)


def test_constructor_checks_counts_against_gaps():
    with pytest.raises(ValueError, match="counts"):
        SensorLog(("A",), (D1,), np.array([[0.2]]), np.array([[0]]))
