"""The advice store (scmarl/advice/store.py): versions, idempotent days, two writers at once,
SIGKILL mid-write, and the locations and files it refuses. Every file lives under tmp_path."""

from __future__ import annotations

import hashlib
import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from contextlib import closing
from datetime import date, datetime, timedelta
from pathlib import Path

import pytest

from scmarl.advice.store import (
    DEFAULT_STORE,
    SCHEMA_VERSION,
    AdviceStore,
    DayRecord,
    Reading,
    StoreError,
    resolve_location,
)

REPO = Path(__file__).resolve().parents[1]
FIELD = hashlib.sha256(b"north field").hexdigest()
DAY = date(2026, 6, 1)


def sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


@pytest.fixture
def store(tmp_path):
    with AdviceStore(tmp_path / "advice.sqlite") as s:
        s.register_field(FIELD, "north", "zone,soil\nz1,loam\nz2,clay\n", ["z1", "z2"])
        yield s


def raw(path: Path) -> closing[sqlite3.Connection]:
    """A plain SQLite connection, to look at the file without the store's code (closed at
    the end of its ``with``)."""
    return closing(sqlite3.connect(str(path), isolation_level=None))


def day_rows(path: Path) -> list[tuple]:
    with raw(path) as conn:
        return conn.execute("SELECT day, version, inputs_sha256 FROM days ORDER BY id").fetchall()


def child_env() -> dict:
    return os.environ | {"PYTHONPATH": str(REPO)}


# -- same inputs, new inputs ---------------------------------------------------------------


def test_same_inputs_twice_writes_nothing_and_returns_the_stored_advice(store):
    first, created = store.record_day(FIELD, DAY, sha("a"), b"ekf-1", {"z1_mm": 12.5, "z2_mm": 0})
    assert created and first.version == 1
    rows = day_rows(store.path)
    # data_version moves when another connection commits a change to the file.
    with raw(store.path) as watcher:
        before = watcher.execute("PRAGMA data_version").fetchone()[0]
        again, created = store.record_day(FIELD, DAY, sha("a"), b"other", {"z1_mm": 99.0})
        after = watcher.execute("PRAGMA data_version").fetchone()[0]
    assert created is False and before == after
    assert day_rows(store.path) == rows
    assert again == first and again.advice == {"z1_mm": 12.5, "z2_mm": 0}
    assert again.state == b"ekf-1"
    assert store.latest(FIELD, DAY) == first


def test_new_inputs_make_a_new_version_and_keep_the_old(store):
    v1, _ = store.record_day(FIELD, DAY, sha("a"), b"s1", {"mm": 10.0})
    v2, created = store.record_day(FIELD, DAY, sha("b"), b"s2", {"mm": 7.5})
    assert created and (v1.version, v2.version) == (1, 2)
    assert store.versions(FIELD, DAY) == [v1, v2]
    assert store.latest(FIELD, DAY) == v2
    # Back to the first inputs: the latest differs, so a third version (history is kept).
    v3, created = store.record_day(FIELD, DAY, sha("a"), b"s1", {"mm": 10.0})
    assert created and v3.version == 3 and v3.advice == v1.advice
    reopened = AdviceStore(store.path)
    assert [r.version for r in reopened.versions(FIELD, DAY)] == [1, 2, 3]
    assert reopened.versions(FIELD, DAY)[0] == v1
    reopened.close()


def test_record_is_the_json_round_trip_and_typed(store):
    record, _ = store.record_day(FIELD, DAY, sha("a"), bytearray(b"\x00\xff"), {"t": (1, 2)})
    assert isinstance(record, DayRecord)
    assert record.advice == {"t": [1, 2]} and record.state == b"\x00\xff"
    assert record.field_id == FIELD and record.day == DAY and record.inputs_sha256 == sha("a")
    assert datetime.fromisoformat(record.created_at).utcoffset() == timedelta(0)
    assert "state" not in repr(record)  # a megabyte of state is not printed
    with raw(store.path) as conn:
        day, advice, state = conn.execute("SELECT day, advice, state FROM days").fetchone()
    assert (day, advice, state) == ("2026-06-01", '{"t":[1,2]}', b"\x00\xff")


def test_history_is_the_latest_version_of_each_day(store):
    for i, inputs in enumerate(["a", "b", "c"]):
        store.record_day(FIELD, DAY + timedelta(i), sha(inputs), b"", {"i": i})
    store.record_day(FIELD, DAY + timedelta(1), sha("b2"), b"", {"i": 11})
    history = store.history(FIELD)
    assert [(r.day, r.version, r.advice["i"]) for r in history] == [
        (DAY, 1, 0),
        (DAY + timedelta(1), 2, 11),
        (DAY + timedelta(2), 1, 2),
    ]
    assert [r.day for r in store.history(FIELD, until=DAY + timedelta(1))] == [
        DAY,
        DAY + timedelta(1),
    ]
    assert store.history(sha("other field")) == []
    assert store.latest(FIELD, DAY + timedelta(9)) is None


def test_fields_are_registered_once(store):
    store.register_field(FIELD, "north", "zone,soil\nz1,loam\nz2,clay\n", ["z1", "z2"])
    assert store.field(FIELD)["zone_names"] == ["z1", "z2"]
    assert [f["name"] for f in store.fields()] == ["north"]
    assert store.field(sha("nothing")) is None
    with pytest.raises(StoreError, match="another CSV text"):
        store.register_field(FIELD, "north", "zone,soil\nz1,sand\n", ["z1", "z2"])
    with pytest.raises(StoreError, match="another zone names"):
        store.register_field(FIELD, "north", "zone,soil\nz1,loam\nz2,clay\n", ["z1"])
    store.register_field(FIELD, "north-2026", "zone,soil\nz1,loam\nz2,clay\n", ["z1", "z2"])
    assert store.field(FIELD)["name"] == "north"  # the first name stays
    store.register_field(sha("south"), "south", "zone\nz\n", ("z",))
    assert [f["name"] for f in store.fields()] == ["north", "south"]


# -- readings ------------------------------------------------------------------------------


def test_readings_skip_exact_duplicates_and_filter_by_day(store):
    day2 = DAY + timedelta(1)
    readings = [
        Reading(day2, "z1", 0.20, "06:00", "probe"),
        Reading(DAY, "z2", 0.31),
        Reading(DAY, "z1", 0.25, "06:00", "probe"),
        Reading(DAY, "z1", 0.25, "06:00", "probe"),  # the same twice in one post
    ]
    assert store.add_readings(FIELD, readings) == 3
    # Posted again, with one new reading: the same with another source or time is new.
    again = [*readings, Reading(DAY, "z2", 0.31, source="web"), Reading(DAY, "z2", 0.31)]
    assert store.add_readings(FIELD, again) == 1
    assert store.readings(FIELD) == [
        Reading(DAY, "z2", 0.31),
        Reading(DAY, "z2", 0.31, source="web"),
        Reading(DAY, "z1", 0.25, "06:00", "probe"),
        Reading(day2, "z1", 0.20, "06:00", "probe"),
    ]
    assert len(store.readings(FIELD, until=DAY)) == 3
    assert store.add_readings(FIELD, []) == 0


def test_readings_are_all_or_nothing(store):
    good = Reading(DAY, "z1", 0.2)
    with pytest.raises(ValueError, match=r"zones that field .* does not have: \['z9'\]"):
        store.add_readings(FIELD, [good, Reading(DAY, "z9", 0.2)])
    with pytest.raises(ValueError, match="Reading objects"):
        store.add_readings(FIELD, [good, {"day": DAY}])
    assert store.readings(FIELD) == []


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(day="2026-06-01"), "Reading.day must be a datetime.date"),
        (dict(day=datetime(2026, 6, 1, 6)), "Reading.day must be a datetime.date"),
        (dict(zone=""), "Reading.zone"),
        (dict(theta=1.5), r"in \[0, 1\]"),
        (dict(theta=float("nan")), r"in \[0, 1\]"),
        (dict(theta=True), "must be a number"),
        (dict(theta="0.2"), "must be a number"),
        (dict(time=""), "Reading.time"),
        (dict(source=None), "Reading.source"),
    ],
)
def test_bad_readings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Reading(**(dict(day=DAY, zone="z1", theta=0.2) | kwargs))


# -- arguments -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(day="2026-06-01"), "day must be a datetime.date"),
        (dict(day=datetime(2026, 6, 1)), "day must be a datetime.date"),
        (dict(inputs_sha256="abc"), "inputs_sha256 must be a SHA-256"),
        (dict(inputs_sha256=sha("a").upper()), "64 lowercase hex"),
        (dict(field_id=None), "field_id must be a SHA-256"),
        (dict(state="text"), "state must be bytes"),
        (dict(advice=[1]), "advice must be a dict"),
        (dict(advice={"mm": float("nan")}), "advice must be JSON"),
        (dict(advice={"when": date(2026, 6, 1)}), "advice must be JSON"),
    ],
)
def test_bad_arguments_are_value_errors(store, change, message):
    args = dict(field_id=FIELD, day=DAY, inputs_sha256=sha("a"), state=b"", advice={})
    with pytest.raises(ValueError, match=message):
        store.record_day(**(args | change))
    assert day_rows(store.path) == []


def test_an_unregistered_field_is_refused(store):
    other = sha("unregistered")
    with pytest.raises(StoreError, match=f"field {other} is not registered.*register_field"):
        store.record_day(other, DAY, sha("a"), b"", {})
    with pytest.raises(StoreError, match="is not registered"):
        store.add_readings(other, [Reading(DAY, "z1", 0.2)])
    assert day_rows(store.path) == [] and store.readings(other) == []


def test_a_closed_store_says_so(tmp_path):
    s = AdviceStore(tmp_path / "a.sqlite")
    s.close()
    s.close()
    with pytest.raises(ValueError, match="is closed"):
        s.latest(FIELD, DAY)


def test_a_busy_store_is_one_clear_error(store):
    with raw(store.path) as other:
        other.execute("BEGIN IMMEDIATE")  # another process holds the write lock
        busy = AdviceStore(store.path, timeout_s=0.2)
        with pytest.raises(
            StoreError,
            match=r"is busy: another process kept it locked for 0\.[2-9] s .*timeout_s=0.2\)",
        ):
            busy.record_day(FIELD, DAY, sha("a"), b"", {})
        other.execute("ROLLBACK")
    assert busy.record_day(FIELD, DAY, sha("a"), b"", {})[1]
    busy.close()
    with pytest.raises(ValueError, match="timeout_s"):
        AdviceStore(store.path, timeout_s=0)


# -- locations -----------------------------------------------------------------------------


def test_default_and_url_locations(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with AdviceStore() as s:
        assert s.path == tmp_path / DEFAULT_STORE and s.path.is_file()
    assert resolve_location(f"sqlite://{tmp_path}/a.sqlite") == tmp_path / "a.sqlite"
    assert resolve_location(f"sqlite:///{tmp_path}/a.sqlite") == tmp_path / "a.sqlite"
    assert resolve_location("sqlite:sub/a.sqlite") == tmp_path / "sub" / "a.sqlite"
    assert resolve_location("sqlite:a%20b.sqlite") == tmp_path / "a b.sqlite"
    assert resolve_location(f"sqlite://localhost{tmp_path}/a.sqlite") == tmp_path / "a.sqlite"
    assert resolve_location("odd?name.sqlite") == tmp_path / "odd?name.sqlite"  # a plain path
    assert resolve_location(tmp_path / "p.sqlite") == tmp_path / "p.sqlite"
    with AdviceStore("sqlite:rel.sqlite") as s:
        assert s.path == tmp_path / "rel.sqlite"


@pytest.mark.parametrize(
    "location",
    ["postgres://me:secret@db.example/advice", "postgresql://h/db", "http://example/x", "mysql:x"],
)
def test_other_schemes_are_refused(location, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="only SQLite is supported") as err:
        AdviceStore(location)
    assert "secret" not in str(err.value)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "location, message",
    [
        ("sqlite://dbhost/advice.sqlite", "names a host"),
        ("sqlite:///x.sqlite?mode=ro", "query or a fragment"),
        ("sqlite:", "names no file"),
        ("sqlite:///", "names no file"),
        ("sqlite::memory:", "names no file"),
        ("  ", "location is empty"),
    ],
)
def test_bad_sqlite_urls_are_refused(location, message):
    with pytest.raises(StoreError, match=message):
        resolve_location(location)


def test_a_missing_folder_is_not_created(tmp_path):
    target = tmp_path / "absent" / "advice.sqlite"
    with pytest.raises(StoreError, match=f"its folder {tmp_path / 'absent'} does not exist"):
        AdviceStore(target)
    assert not target.parent.exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(StoreError, match="is not a folder"):
        AdviceStore(tmp_path / "file" / "advice.sqlite")
    with pytest.raises(StoreError, match="is a folder"):
        AdviceStore(tmp_path)


def test_links_are_refused(tmp_path):
    real = tmp_path / "real.sqlite"
    AdviceStore(real).close()
    link = tmp_path / "link.sqlite"
    link.symlink_to(real)
    with pytest.raises(StoreError, match=f"{link} is a link"):
        AdviceStore(link)
    dangling = tmp_path / "dangling.sqlite"
    dangling.symlink_to(tmp_path / "elsewhere.sqlite")
    with pytest.raises(StoreError, match="is a link"):
        AdviceStore(dangling)
    assert not (tmp_path / "elsewhere.sqlite").exists()
    # A link where SQLite keeps its log would be written through too.
    (tmp_path / "fresh.sqlite-wal").symlink_to(tmp_path / "elsewhere-wal")
    with pytest.raises(StoreError, match="fresh.sqlite-wal is a link"):
        AdviceStore(tmp_path / "fresh.sqlite")
    assert not (tmp_path / "fresh.sqlite").exists()


def test_a_file_that_is_not_a_database_is_named(tmp_path):
    path = tmp_path / "notes.sqlite"
    text = "zone,theta\nz1,0.2\n" * 100
    path.write_text(text)
    with pytest.raises(StoreError, match=f"{path} is not an SQLite database") as err:
        AdviceStore(path)
    assert "\n" not in str(err.value)
    assert path.read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.sqlite"]


def test_another_programs_database_is_refused(tmp_path):
    path = tmp_path / "other.sqlite"
    with raw(path) as conn:
        conn.execute("CREATE TABLE t (x)")
    with pytest.raises(StoreError, match=f"{path} is an SQLite database but not an scmarl"):
        AdviceStore(path)


def test_another_schema_version_is_refused(tmp_path):
    path = tmp_path / "advice.sqlite"
    AdviceStore(path).close()
    with raw(path) as conn:
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    with pytest.raises(StoreError, match=f"{path} is an advice store of schema version 2.*newer"):
        AdviceStore(path)


def test_the_store_is_wal_with_full_sync(store):
    conn = store._connection()
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    assert store.integrity_check() == "ok"


# -- two processes -------------------------------------------------------------------------

WRITER = r"""
import hashlib, json, sys, time
from datetime import date, timedelta
from pathlib import Path
from scmarl.advice.store import AdviceStore

path, who, go, field_id = sys.argv[1], sys.argv[2], Path(sys.argv[3]), sys.argv[4]
days, versions, races = map(int, sys.argv[5:8])
sha = lambda text: hashlib.sha256(text.encode()).hexdigest()
Path(f"{go}.{who}").touch()
while not go.exists():  # both start at once, the store's creation included
    time.sleep(0.0005)
store = AdviceStore(path, timeout_s=120)
store.register_field(field_id, "north", "zone\nz1\n", ["z1"])
Path(f"{go}.{who}.open").touch()
while not all(Path(f"{go}.{w}.open").exists() for w in "ab"):  # and write at once
    time.sleep(0.0005)
created = {"own": 0, "race": 0, "start": time.time()}
for i in range(days):
    if i < races:  # both record the same (day, inputs): one of them stores it
        _, c = store.record_day(field_id, date(2027, 1, 1) + timedelta(i), sha(f"race{i}"),
                                b"race", {"race": i})
        created["race"] += c
    for v in range(versions):
        _, c = store.record_day(field_id, date(2026, 5, 1) + timedelta(i), sha(f"{who}{i}.{v}"),
                                bytes(2000), {"who": who, "v": v})
        created["own"] += c
created["end"] = time.time()
store.close()
print(json.dumps(created))
"""


def run_two_writers(tmp_path: Path, days: int, versions: int, races: int) -> list[dict]:
    go = tmp_path / "go"
    path = tmp_path / "advice.sqlite"
    args = [str(path), "", str(go), FIELD, str(days), str(versions), str(races)]
    procs = []
    for who in ("a", "b"):
        args[1] = who
        procs.append(
            subprocess.Popen(
                [sys.executable, "-c", WRITER, *args],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                cwd=tmp_path,
                env=child_env(),
            )
        )
    deadline = time.monotonic() + 60
    while not all(Path(f"{go}.{w}").exists() for w in "ab"):
        assert time.monotonic() < deadline and all(p.poll() is None for p in procs)
        time.sleep(0.005)
    go.touch()
    results = []
    for p in procs:
        out, err = p.communicate(timeout=180)
        assert p.returncode == 0, err
        results.append(json.loads(out))
    return results


def test_two_processes_at_once_cannot_corrupt_the_store(tmp_path):
    days, versions, races = 30, 5, 30
    results = run_two_writers(tmp_path, days, versions, races)
    path = tmp_path / "advice.sqlite"
    with raw(path) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert conn.execute("SELECT count(*) FROM fields").fetchone()[0] == 1
        per_day = conn.execute(
            "SELECT day, group_concat(version) FROM (SELECT day, version FROM days "
            "ORDER BY day, version) GROUP BY day"
        ).fetchall()
        race_rows = conn.execute("SELECT count(*) FROM days WHERE day >= '2027'").fetchone()[0]
    # Each writer's own inputs are new every time: every call stored a version.
    assert [r["own"] for r in results] == [days * versions] * 2
    own = [v for d, v in per_day if d < "2027"]
    assert own == [",".join(str(v) for v in range(1, 2 * versions + 1))] * days
    # The same (day, inputs) from both: exactly one row per day, made by exactly one of them.
    assert race_rows == races and sum(r["race"] for r in results) == races
    # They did write at the same time.
    assert max(r["start"] for r in results) < min(r["end"] for r in results)
    assert [v for d, v in per_day if d >= "2027"] == ["1"] * races
    with AdviceStore(path) as s:
        assert s.integrity_check() == "ok"
        assert {r.advice["who"] for r in s.versions(FIELD, date(2026, 5, 1))} == {"a", "b"}


# -- SIGKILL mid-write ---------------------------------------------------------------------

KILLED = r"""
import hashlib, os, sys
from datetime import date, timedelta
from scmarl.advice.store import AdviceStore

path, field_id, size = sys.argv[1], sys.argv[2], int(sys.argv[3])
store = AdviceStore(path)
i = 0
while True:
    state = os.urandom(size)
    digest = hashlib.sha256(state).hexdigest()
    record, _ = store.record_day(field_id, date(2026, 5, 1) + timedelta(i % 5), digest, state,
                                 {"sha256": digest, "length": size})
    print(record.day.isoformat(), record.version, flush=True)  # committed
    i += 1
"""


def check_complete_rows(path: Path) -> int:
    """Integrity, and every row whole: its state matches the length and hash in its advice,
    its versions run 1..k. Returns the number of rows."""
    with raw(path) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        rows = conn.execute(
            "SELECT day, version, inputs_sha256, state, advice FROM days ORDER BY day, version"
        ).fetchall()
    versions: dict[str, list[int]] = {}
    for day, version, inputs, state, advice in rows:
        advice = json.loads(advice)
        assert len(state) == advice["length"]
        assert hashlib.sha256(state).hexdigest() == advice["sha256"] == inputs
        versions.setdefault(day, []).append(version)
    assert all(v == list(range(1, len(v) + 1)) for v in versions.values())
    return len(rows)


def test_sigkill_mid_write_leaves_only_whole_rows(tmp_path):
    path = tmp_path / "advice.sqlite"
    with AdviceStore(path) as s:
        s.register_field(FIELD, "north", "zone\nz1\n", ["z1"])
    rng = random.Random(20260601)
    total = 0
    for _ in range(4):
        proc = subprocess.Popen(
            [sys.executable, "-c", KILLED, str(path), FIELD, str(1 << 20)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=tmp_path,
            env=child_env(),
        )
        assert proc.stdout.readline(), proc.stderr.read()  # it is writing
        time.sleep(rng.uniform(0.0, 0.4))
        proc.send_signal(signal.SIGKILL)
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == -signal.SIGKILL
        rows = check_complete_rows(path)
        # Every write that returned before the kill is there (one line per commit).
        committed = {tuple(line.split()) for line in out.splitlines() if line.count(" ") == 1}
        stored = {(d, str(v)) for d, v, _ in day_rows(path)}
        assert committed <= stored
        assert rows > total
        total = rows
    with AdviceStore(path) as s:  # opens as usual and goes on
        assert s.integrity_check() == "ok"
        assert s.record_day(FIELD, date(2026, 5, 1), sha("after"), b"", {"length": 0})[1]
    for p in tmp_path.glob("advice.sqlite*"):  # some 50 MB: pytest keeps its last 3 runs
        p.unlink()
