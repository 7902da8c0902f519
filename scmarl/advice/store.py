"""The store of a field's days of advice: one embedded SQLite database (stdlib :mod:`sqlite3`).

``scmarl advise`` computes, each morning, today's irrigation for a real field from its sensor
history and keeps every day it computed here, with what it was computed from, so that asking
again gives the same answer and a changed answer is never lost.

Schema (version :data:`SCHEMA_VERSION`, in ``PRAGMA user_version``; ``PRAGMA application_id``
is :data:`APPLICATION_ID`, so another program's database is told apart from an old store):

* ``fields``: one row per field: ``field_id`` (the field's content hash,
  :func:`scmarl.provenance.field_sha256`), its name, the text of its CSV file and its zone names
  (a JSON list).
* ``days``: one row per field, day and version: ``day`` (ISO text, ``2026-06-01``),
  ``version`` (1, 2, ... per field and day), ``inputs_sha256`` (the hash of everything the
  advice was computed from), ``state`` (the EKF state as the caller serialised it, a BLOB),
  ``advice`` (canonical JSON, :func:`scmarl.provenance.canonical_json`) and ``created_at``
  (ISO UTC). Rows are never updated nor deleted: new inputs for a stored day add the next
  version and the old ones stay readable (:meth:`AdviceStore.versions`).
* ``readings``: the sensor readings posted for a field (day, zone, time, θ, source); an exact
  duplicate is stored once.

Guarantees:

* **One transaction per write.** Every write is one ``BEGIN IMMEDIATE`` transaction: it takes
  the database's write lock before it reads what it decides on, so two processes advising the
  same field at once are serialised (the second waits up to ``timeout_s`` for the lock), see
  each other's rows and cannot both add "version 2" or both store the same day twice.
  :meth:`AdviceStore.record_day` with the inputs of the latest stored version writes nothing
  and returns the stored row; :meth:`AdviceStore.add_readings` stores all of its readings or
  none.
* **Crash safety.** The journal is SQLite's write-ahead log (``journal_mode=WAL``) with
  ``synchronous=FULL``: a write that returned is on disk, and a process killed mid-write (even
  by ``SIGKILL``) leaves the database as it was before that write, never a partial row; the
  next opening replays or drops the log by itself.
* **Clear errors.** A location that is not SQLite, a link, a missing folder, a file that is not
  an SQLite database, another program's database or a store of another schema version is a
  :class:`StoreError` (a ``ValueError``; the command line prints it as one line) naming the
  file, never a traceback from SQLite. Bad arguments are ``ValueError``\\ s.

The store lives in one file and two companions beside it while it is open (``NAME-wal``,
``NAME-shm``); its folder must be writable. WAL needs the processes on one machine: do not put
a store on a network file system shared by several machines. One :class:`AdviceStore` belongs
to the thread that opened it; open one per thread (or process).
"""

from __future__ import annotations

import json
import math
import os
import re
import sqlite3
import stat
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import date, datetime, timezone
from pathlib import Path
from types import TracebackType
from typing import Any
from urllib.parse import unquote

from scmarl.cli_support import UserError
from scmarl.provenance import canonical_json

__all__ = [
    "APPLICATION_ID",
    "DEFAULT_STORE",
    "SCHEMA_VERSION",
    "AdviceStore",
    "DayRecord",
    "Reading",
    "StoreError",
    "resolve_location",
]

#: The store used when none is named: a file in the current directory.
DEFAULT_STORE = "scmarl-advice.sqlite"
#: The layout of the tables; a store of another version is refused (``PRAGMA user_version``).
SCHEMA_VERSION = 1
#: ``PRAGMA application_id`` of an advice store ("SCMA"): tells it from other SQLite files.
APPLICATION_ID = 0x53434D41
#: Files SQLite keeps beside the store; a link there would be written through as well.
COMPANION_SUFFIXES = ("-wal", "-shm", "-journal")

_HEX64 = re.compile(r"[0-9a-f]{64}")
#: ``scheme:`` at the start of a location (two letters at least: ``C:`` is a Windows drive).
_SCHEME = re.compile(r"([A-Za-z][A-Za-z0-9+.\-]+):")
_SUPPORTED = "a path, sqlite:///absolute/path.sqlite or sqlite:relative/path.sqlite"

_SCHEMA = """
CREATE TABLE fields (
    field_id   TEXT PRIMARY KEY NOT NULL,
    name       TEXT NOT NULL,
    csv_text   TEXT NOT NULL,
    zone_names TEXT NOT NULL,
    created_at TEXT NOT NULL
);
CREATE TABLE days (
    id            INTEGER PRIMARY KEY,
    field_id      TEXT NOT NULL REFERENCES fields (field_id),
    day           TEXT NOT NULL,
    version       INTEGER NOT NULL CHECK (version >= 1),
    inputs_sha256 TEXT NOT NULL,
    state         BLOB NOT NULL,
    advice        TEXT NOT NULL,
    created_at    TEXT NOT NULL,
    UNIQUE (field_id, day, version)
);
CREATE TABLE readings (
    id         INTEGER PRIMARY KEY,
    field_id   TEXT NOT NULL REFERENCES fields (field_id),
    day        TEXT NOT NULL,
    zone       TEXT NOT NULL,
    time       TEXT NOT NULL,  -- '' when the reading has no time (NULLs would defeat UNIQUE)
    theta      REAL NOT NULL,
    source     TEXT NOT NULL,
    created_at TEXT NOT NULL,
    UNIQUE (field_id, day, zone, time, theta, source)
);
"""
_DAY_COLUMNS = "field_id, day, version, inputs_sha256, state, advice, created_at"


class StoreError(UserError):
    """The advice store cannot be used as asked (its message names the file and says why)."""


@dataclass(frozen=True)
class DayRecord:
    """One stored version of a field's day of advice.

    Attributes:
        field_id: the field's content hash (:func:`scmarl.provenance.field_sha256`).
        day: the day advised.
        version: 1, 2, ... per ``(field_id, day)``; a higher one was computed from newer inputs.
        inputs_sha256: the hash of the inputs the advice was computed from.
        state: the EKF state (opaque bytes; the caller serialises it).
        advice: the advice, as stored (the JSON round trip of what the caller gave: tuples
            come back as lists).
        created_at: when this version was stored (ISO UTC).
    """

    field_id: str
    day: date
    version: int
    inputs_sha256: str
    state: bytes = field(repr=False)
    advice: dict
    created_at: str


@dataclass(frozen=True)
class Reading:
    """A sensor reading posted for a field (the web page and the command line post them).

    Attributes:
        day: the day it was taken.
        zone: the zone's name (one of the field's zone names).
        theta: volumetric water content [m³/m³], in [0, 1].
        time: when in the day (free text, ``"06:30"``), or ``None``.
        source: who or what posted it (``"probe-3"``, ``"web"``).

    Raises:
        ValueError: a value of the wrong type or out of range.
    """

    day: date
    zone: str
    theta: float
    time: str | None = None
    source: str = ""

    def __post_init__(self) -> None:
        _check_day(self.day, "Reading.day")
        if not isinstance(self.zone, str) or not self.zone:
            raise ValueError(f"Reading.zone must be a non-empty string, got {self.zone!r}")
        theta = self.theta
        if isinstance(theta, bool) or not isinstance(theta, int | float):
            raise ValueError(f"Reading.theta must be a number, got {theta!r}")
        if not (math.isfinite(theta) and 0.0 <= theta <= 1.0):
            raise ValueError(f"Reading.theta must be a water content in [0, 1], got {theta!r}")
        object.__setattr__(self, "theta", float(theta))
        if self.time is not None and (not isinstance(self.time, str) or not self.time):
            raise ValueError(f"Reading.time must be None or a non-empty string, got {self.time!r}")
        if not isinstance(self.source, str):
            raise ValueError(f"Reading.source must be a string, got {self.source!r}")


def resolve_location(location: str | Path | None = None) -> Path:
    """The absolute path of the store that ``location`` names (``--store``'s value).

    ``None`` is :data:`DEFAULT_STORE` in the current directory; a :class:`~pathlib.Path` or a
    plain string is a path; ``sqlite:///absolute/path.sqlite`` and
    ``sqlite:relative/path.sqlite`` are SQLite URLs (percent escapes decoded). A string that
    starts with another scheme (``postgres://``, ``http:``) is refused: write ``./NAME`` for a
    file whose name holds a colon. The file is neither opened nor checked here.

    Raises:
        StoreError: another scheme, a URL naming a host or holding a query, an empty path.

    Examples:
        >>> resolve_location("sqlite:///srv/advice/north.sqlite")
        PosixPath('/srv/advice/north.sqlite')
        >>> resolve_location("sqlite:north.sqlite") == Path.cwd() / "north.sqlite"
        True
        >>> resolve_location("postgres://me:secret@db/advice")
        Traceback (most recent call last):
        ...
        scmarl.advice.store.StoreError: only SQLite is supported for the advice store (a path, \
sqlite:///absolute/path.sqlite or sqlite:relative/path.sqlite), not a postgres: location
    """
    if location is None:
        location = DEFAULT_STORE
    if isinstance(location, Path):
        path = location
    elif isinstance(location, str):
        if not location.strip():
            raise StoreError(f"the advice store location is empty; give {_SUPPORTED}")
        match = _SCHEME.match(location)
        if match is None:
            path = Path(location)
        elif match.group(1).lower() != "sqlite":
            # Only the scheme is repeated: the rest of a database URL may hold a password.
            raise StoreError(
                f"only SQLite is supported for the advice store ({_SUPPORTED}), not a "
                f"{match.group(1).lower()}: location"
            )
        else:
            path = _sqlite_url_path(location, location[match.end() :])
    else:
        raise ValueError(f"the advice store location must be a str or a Path, got {location!r}")
    return Path(os.path.abspath(path))


def _sqlite_url_path(url: str, rest: str) -> Path:
    """The path of ``sqlite:REST``: ``//`` + an empty host + an absolute path, or a path."""
    if "?" in rest or "#" in rest:
        raise StoreError(
            f"the SQLite URL {url!r} holds a query or a fragment (?, #); the advice store takes "
            "none: give the path alone (a plain path may hold those characters)"
        )
    if rest.startswith("//"):
        host, slash, tail = rest[2:].partition("/")
        if host not in ("", "localhost"):
            raise StoreError(
                f"the SQLite URL {url!r} names a host ({host}); the advice store is a local "
                "file: sqlite:///absolute/path.sqlite"
            )
        rest = "/" + tail.lstrip("/") if tail.strip("/") else ""
    path = unquote(rest)
    if not path or path == ":memory:":
        raise StoreError(f"the SQLite URL {url!r} names no file; give {_SUPPORTED}")
    return Path(path)


def _check_day(day: object, what: str = "day") -> date:
    # A datetime is a date too, but its isoformat() holds a time and would never match a day.
    if not isinstance(day, date) or isinstance(day, datetime):
        raise ValueError(f"{what} must be a datetime.date, got {day!r}")
    return day


def _check_hash(value: object, what: str) -> str:
    if not isinstance(value, str) or not _HEX64.fullmatch(value):
        raise ValueError(f"{what} must be a SHA-256 as 64 lowercase hex characters, got {value!r}")
    return value


def _check_until(until: date | None) -> str | None:
    return None if until is None else _check_day(until, "until").isoformat()


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="microseconds")


def _check_location(path: Path) -> None:
    """Refuse a missing folder, a link, a folder or a special file at ``path`` (before SQLite
    creates or opens anything there)."""
    parent = path.parent
    if not parent.is_dir():
        what = "is not a folder" if parent.exists() else "does not exist"
        raise StoreError(
            f"cannot use the advice store {path}: its folder {parent} {what} (the store creates "
            "its file, never folders: create the folder first)"
        )
    for p in (path, *(Path(f"{path}{s}") for s in COMPANION_SUFFIXES)):
        if p.is_symlink():
            raise StoreError(
                f"{p} is a link; the advice store is not written through a link: use the file "
                "it points to, or another path"
            )
    if path.is_dir():
        raise StoreError(f"the advice store {path} is a folder; give the path of a file")
    # Create the file ourselves, refusing a link planted since the check (O_NOFOLLOW) and not
    # blocking on a FIFO (O_NONBLOCK); SQLite then opens the regular file found here.
    flags = os.O_RDONLY | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as err:
        if path.is_symlink():
            raise StoreError(
                f"{path} is a link; the advice store is not written through a link"
            ) from None
        raise StoreError(f"cannot open the advice store {path}: {err.strerror}") from None
    try:
        mode = os.fstat(fd).st_mode
    finally:
        os.close(fd)
    if not stat.S_ISREG(mode):
        raise StoreError(f"the advice store {path} is not a regular file")
    if not os.access(path, os.W_OK) or not os.access(parent, os.W_OK):
        raise StoreError(
            f"the advice store {path} cannot be written (the file and its folder must be "
            "writable: SQLite keeps its log beside the file)"
        )


class AdviceStore:
    """A field's days of advice, their EKF states and the posted readings, in one SQLite file.

    Opening creates the file (not its folder) when it is missing; a store of another schema
    version, or a file that is not an advice store, is refused. Every write is one transaction
    (see the module docstring).

    Args:
        location: a path or an SQLite URL (:func:`resolve_location`); ``None`` is
            :data:`DEFAULT_STORE` in the current directory.
        timeout_s: how long a write waits for another process's write to finish before it
            fails [s].

    Raises:
        StoreError: the location cannot be used (see :func:`resolve_location`; a missing
            folder, a link, a file that is not an advice store, another schema version).

    Examples:
        >>> import tempfile
        >>> from datetime import date
        >>> store = AdviceStore(Path(tempfile.mkdtemp()) / "advice.sqlite")
        >>> field_id = "f" * 64
        >>> store.register_field(field_id, "north", "zone,soil\\n1,loam\\n", ["z1"])
        >>> day, inputs = date(2026, 6, 1), "1" * 64
        >>> record, created = store.record_day(field_id, day, inputs, b"ekf", {"z1_mm": 12.5})
        >>> record.version, created
        (1, True)
        >>> store.record_day(field_id, day, inputs, b"ekf", {"z1_mm": 12.5})[1]  # asked again
        False
        >>> store.record_day(field_id, day, "2" * 64, b"ekf2", {"z1_mm": 10.0})[0].version
        2
        >>> [(r.version, r.advice) for r in store.versions(field_id, day)]
        [(1, {'z1_mm': 12.5}), (2, {'z1_mm': 10.0})]
        >>> store.add_readings(field_id, [Reading(day, "z1", 0.21), Reading(day, "z1", 0.21)])
        1
        >>> store.close()
    """

    def __init__(self, location: str | Path | None = None, *, timeout_s: float = 30.0):
        if (
            isinstance(timeout_s, bool)
            or not isinstance(timeout_s, int | float)
            or not (math.isfinite(timeout_s) and timeout_s > 0)
        ):
            raise ValueError(f"timeout_s must be a positive number of seconds, got {timeout_s!r}")
        self._path = resolve_location(location)
        self._timeout_s = float(timeout_s)
        self._conn: sqlite3.Connection | None = None
        _check_location(self._path)
        # isolation_level=None: no implicit transactions; each write opens its own BEGIN
        # IMMEDIATE. The timeout is SQLite's busy timeout: how long a write waits for the lock.
        conn = sqlite3.connect(str(self._path), timeout=self._timeout_s, isolation_level=None)
        try:
            with self._sqlite_errors("opening"):
                conn.execute("PRAGMA foreign_keys = ON")
                mode = self._retry_busy(conn, "PRAGMA journal_mode = WAL")
                if str(mode).lower() != "wal":
                    raise StoreError(
                        f"the advice store {self._path} cannot use a write-ahead log (journal "
                        f"mode {mode}); put it on a local file system"
                    )
                conn.execute("PRAGMA synchronous = FULL")
                self._check_schema(conn)
        except BaseException:
            conn.close()
            raise
        self._conn = conn

    # -- opening ------------------------------------------------------------------------------

    def _check_schema(self, conn: sqlite3.Connection) -> None:
        """Create the tables in a new (empty) file; refuse anything but a store of this
        schema version."""
        if self._header(conn) == (APPLICATION_ID, SCHEMA_VERSION):
            return
        # Two processes may open a new file at once: the write lock decides which one creates
        # the tables, and the other sees them once it gets the lock.
        conn.execute("BEGIN IMMEDIATE")
        try:
            app_id, version = self._header(conn)
            tables = conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
            if (app_id, version, tables) == (0, 0, 0):
                # One statement at a time: executescript() would commit on its own.
                for statement in _SCHEMA.split(";"):
                    if statement.strip():
                        conn.execute(statement)
                conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
                app_id, version = APPLICATION_ID, SCHEMA_VERSION
            conn.execute("COMMIT")
        except BaseException:
            if conn.in_transaction:
                conn.execute("ROLLBACK")
            raise
        if app_id != APPLICATION_ID:
            raise StoreError(
                f"{self._path} is an SQLite database but not an scmarl advice store; give "
                "another path"
            )
        if version != SCHEMA_VERSION:
            newer = (
                " (written by a newer scmarl: upgrade scmarl)" if version > SCHEMA_VERSION else ""
            )
            raise StoreError(
                f"{self._path} is an advice store of schema version {version}; this scmarl "
                f"reads version {SCHEMA_VERSION} only{newer}"
            )

    def _retry_busy(self, conn: sqlite3.Connection, sql: str) -> Any:
        """Run a one-value statement, retrying while SQLite says "locked" (up to
        ``timeout_s``): switching a new file to WAL takes an exclusive lock, and SQLite
        answers a second process switching it at the same moment with "database is locked"
        straight away (its busy timeout does not cover that lock)."""
        deadline = time.monotonic() + self._timeout_s
        pause = 0.001
        while True:
            try:
                return conn.execute(sql).fetchone()[0]
            except sqlite3.OperationalError as err:
                if "locked" not in str(err) or time.monotonic() + pause > deadline:
                    raise
            time.sleep(pause)
            pause = min(2 * pause, 0.05)

    @staticmethod
    def _header(conn: sqlite3.Connection) -> tuple[int, int]:
        app_id = conn.execute("PRAGMA application_id").fetchone()[0]
        return app_id, conn.execute("PRAGMA user_version").fetchone()[0]

    @contextmanager
    def _sqlite_errors(self, doing: str) -> Iterator[None]:
        """SQLite's exceptions as one :class:`StoreError` naming the file."""
        start = time.monotonic()
        try:
            yield
        except sqlite3.Error as err:
            text = str(err).splitlines()[0] if str(err) else type(err).__name__
            if "not a database" in text or "malformed" in text:
                message = f"{self._path} is not an SQLite database (or is damaged): {text}"
            elif "locked" in text or "busy" in text:
                message = (
                    f"the advice store {self._path} is busy: another process kept it locked "
                    f"for {time.monotonic() - start:.1f} s while {doing} (timeout_s="
                    f"{self._timeout_s:g}); try again"
                )
            else:
                message = f"the advice store {self._path} failed while {doing}: {text}"
            raise StoreError(message) from None

    def _connection(self) -> sqlite3.Connection:
        if self._conn is None:
            raise ValueError(f"the advice store {self._path} is closed")
        return self._conn

    @contextmanager
    def _write(self, doing: str) -> Iterator[sqlite3.Connection]:
        """One write transaction, holding the write lock from its first read (so what it reads
        is still true when it commits); rolled back on any error."""
        conn = self._connection()
        with self._sqlite_errors(doing):
            conn.execute("BEGIN IMMEDIATE")
            try:
                yield conn
            except BaseException:
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
                raise
            conn.execute("COMMIT")

    def _read(self, doing: str, sql: str, params: Sequence[Any] = ()) -> list[tuple]:
        conn = self._connection()
        with self._sqlite_errors(doing):
            return conn.execute(sql, params).fetchall()

    # -- life ---------------------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """The store's file (absolute)."""
        return self._path

    def close(self) -> None:
        """Close the store (again: nothing)."""
        conn, self._conn = self._conn, None
        if conn is not None:
            conn.close()

    def __enter__(self) -> AdviceStore:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"AdviceStore({str(self._path)!r})"

    def integrity_check(self) -> str:
        """SQLite's ``PRAGMA integrity_check``: ``"ok"``, or its findings one per line."""
        rows = self._read("checking integrity", "PRAGMA integrity_check")
        return "\n".join(str(r[0]) for r in rows)

    # -- fields -------------------------------------------------------------------------------

    def register_field(
        self, field_id: str, name: str, field_csv_text: str, zone_names: Sequence[str]
    ) -> None:
        """Store a field (again with the same text and zones: nothing; the name it was first
        registered with stays, so the same field read from a renamed file is still one field).

        Args:
            field_id: the field's content hash (:func:`scmarl.provenance.field_sha256`).
            name: how pages and messages name it.
            field_csv_text: the text of its CSV file (kept so the store rebuilds the field).
            zone_names: its zones' names, in order (readings name one of them).

        Raises:
            StoreError: ``field_id`` is stored with another CSV text or other zones.
            ValueError: an argument of the wrong type.
        """
        _check_hash(field_id, "field_id")
        if not isinstance(name, str) or not name:
            raise ValueError(f"name must be a non-empty string, got {name!r}")
        if not isinstance(field_csv_text, str):
            raise ValueError(f"field_csv_text must be a string, got {type(field_csv_text)}")
        if isinstance(zone_names, str) or not isinstance(zone_names, Sequence):
            raise ValueError(f"zone_names must be a sequence of strings, got {zone_names!r}")
        zones = list(zone_names)
        if not zones or not all(isinstance(z, str) and z for z in zones):
            raise ValueError(f"zone_names must be non-empty strings, got {zones!r}")
        if len(set(zones)) != len(zones):
            raise ValueError(f"zone_names must be distinct, got {zones!r}")
        with self._write("registering a field") as conn:
            row = conn.execute(
                "SELECT name, csv_text, zone_names FROM fields WHERE field_id = ?", (field_id,)
            ).fetchone()
            if row is None:
                conn.execute(
                    "INSERT INTO fields VALUES (?, ?, ?, ?, ?)",
                    (field_id, name, field_csv_text, json.dumps(zones), _now()),
                )
                return
        differ = [
            what
            for what, stored, given in (
                ("CSV text", row[1], field_csv_text),
                ("zone names", json.loads(row[2]), zones),
            )
            if stored != given
        ]
        if differ:
            raise StoreError(
                f"field {field_id} is already in {self._path} with another "
                f"{' and '.join(differ)} (stored name {row[0]!r}); a field id names one field"
            )

    def field(self, field_id: str) -> dict | None:
        """A stored field (``field_id``, ``name``, ``csv_text``, ``zone_names``,
        ``created_at``), or ``None``."""
        _check_hash(field_id, "field_id")
        rows = self._read(
            "reading a field",
            "SELECT field_id, name, csv_text, zone_names, created_at FROM fields "
            "WHERE field_id = ?",
            (field_id,),
        )
        return self._field_dict(rows[0]) if rows else None

    def fields(self) -> list[dict]:
        """Every stored field (as :meth:`field`), by name."""
        rows = self._read(
            "listing fields",
            "SELECT field_id, name, csv_text, zone_names, created_at FROM fields "
            "ORDER BY name, field_id",
        )
        return [self._field_dict(r) for r in rows]

    @staticmethod
    def _field_dict(row: tuple) -> dict:
        keys = ("field_id", "name", "csv_text", "zone_names", "created_at")
        out = dict(zip(keys, row, strict=True))
        out["zone_names"] = json.loads(out["zone_names"])
        return out

    def _require_field(self, conn: sqlite3.Connection, field_id: str) -> list[str]:
        row = conn.execute(
            "SELECT zone_names FROM fields WHERE field_id = ?", (field_id,)
        ).fetchone()
        if row is None:
            raise StoreError(
                f"field {field_id} is not registered in the advice store {self._path}; "
                "register_field it first"
            )
        return json.loads(row[0])

    # -- days ---------------------------------------------------------------------------------

    def record_day(
        self, field_id: str, day: date, inputs_sha256: str, state: bytes, advice: dict
    ) -> tuple[DayRecord, bool]:
        """Keep a day's advice: the stored row when its latest version has these inputs,
        else a new version.

        In one write transaction: if the latest version of ``(field_id, day)`` has
        ``inputs_sha256``, it is returned with ``created=False`` and nothing is written (its
        stored state and advice win over the ones given); otherwise version latest + 1 is
        stored and returned with ``created=True``.

        Args:
            field_id: a registered field's id.
            day: the day advised.
            inputs_sha256: the hash of everything the advice was computed from.
            state: the EKF state, serialised.
            advice: a JSON-able dict (finite numbers).

        Returns:
            ``(record, created)``.

        Raises:
            StoreError: the field is not registered; the store is busy for over ``timeout_s``.
            ValueError: an argument of the wrong type, advice that is not JSON.
        """
        _check_hash(field_id, "field_id")
        _check_day(day)
        _check_hash(inputs_sha256, "inputs_sha256")
        if not isinstance(state, bytes | bytearray | memoryview):
            raise ValueError(f"state must be bytes, got {type(state).__name__}")
        state = bytes(state)
        if not isinstance(advice, dict):
            raise ValueError(f"advice must be a dict, got {type(advice).__name__}")
        try:
            advice_json = canonical_json(advice)
        except (TypeError, ValueError) as err:
            raise ValueError(f"advice must be JSON (finite numbers, string keys): {err}") from None
        iso = day.isoformat()
        with self._write("recording a day") as conn:
            self._require_field(conn, field_id)
            row = conn.execute(
                f"SELECT {_DAY_COLUMNS} FROM days WHERE field_id = ? AND day = ? "
                "ORDER BY version DESC LIMIT 1",
                (field_id, iso),
            ).fetchone()
            if row is not None and row[3] == inputs_sha256:
                # Nothing changed: the transaction commits no change, so nothing is written.
                return self._record(row), False
            version = 1 if row is None else row[2] + 1
            created_at = _now()
            conn.execute(
                f"INSERT INTO days ({_DAY_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?, ?)",
                (field_id, iso, version, inputs_sha256, state, advice_json, created_at),
            )
        record = (field_id, iso, version, inputs_sha256, state, advice_json, created_at)
        return self._record(record), True

    @staticmethod
    def _record(row: tuple) -> DayRecord:
        field_id, day, version, inputs, state, advice, created_at = row
        return DayRecord(
            field_id=field_id,
            day=date.fromisoformat(day),
            version=version,
            inputs_sha256=inputs,
            state=bytes(state),
            advice=json.loads(advice),
            created_at=created_at,
        )

    def latest(self, field_id: str, day: date) -> DayRecord | None:
        """The latest version of a field's day, or ``None``."""
        _check_hash(field_id, "field_id")
        rows = self._read(
            "reading a day",
            f"SELECT {_DAY_COLUMNS} FROM days WHERE field_id = ? AND day = ? "
            "ORDER BY version DESC LIMIT 1",
            (field_id, _check_day(day).isoformat()),
        )
        return self._record(rows[0]) if rows else None

    def versions(self, field_id: str, day: date) -> list[DayRecord]:
        """Every version of a field's day, oldest first."""
        _check_hash(field_id, "field_id")
        rows = self._read(
            "reading a day's versions",
            f"SELECT {_DAY_COLUMNS} FROM days WHERE field_id = ? AND day = ? ORDER BY version",
            (field_id, _check_day(day).isoformat()),
        )
        return [self._record(r) for r in rows]

    def history(self, field_id: str, *, until: date | None = None) -> list[DayRecord]:
        """The latest version of each of a field's days (up to ``until``, included), by day."""
        _check_hash(field_id, "field_id")
        limit = _check_until(until)
        where = "field_id = ?" + ("" if limit is None else " AND day <= ?")
        params = (field_id,) if limit is None else (field_id, limit)
        # One statement: one consistent snapshot even while another process writes.
        rows = self._read(
            "reading a field's history",
            f"SELECT {_DAY_COLUMNS} FROM days WHERE {where} AND (day, version) IN "
            f"(SELECT day, max(version) FROM days WHERE {where} GROUP BY day) ORDER BY day",
            params + params,
        )
        return [self._record(r) for r in rows]

    # -- readings -----------------------------------------------------------------------------

    def add_readings(self, field_id: str, readings: Sequence[Reading]) -> int:
        """Store posted readings, all or none; an exact duplicate (same day, zone, time, θ and
        source) of a stored or an earlier one is skipped.

        Returns:
            The number of readings added.

        Raises:
            StoreError: the field is not registered.
            ValueError: not :class:`Reading`\\ s; a zone the field does not have.
        """
        _check_hash(field_id, "field_id")
        if isinstance(readings, Reading) or not isinstance(readings, Sequence):
            raise ValueError(f"readings must be a sequence of Reading, got {type(readings)}")
        for r in readings:
            if not isinstance(r, Reading):
                raise ValueError(f"readings must be Reading objects, got {r!r}")
        created_at = _now()
        with self._write("adding readings") as conn:
            zones = self._require_field(conn, field_id)
            unknown = sorted({r.zone for r in readings} - set(zones))
            if unknown:
                raise ValueError(
                    f"readings name zones that field {field_id} does not have: {unknown} "
                    f"(its zones: {zones})"
                )
            before = conn.total_changes
            conn.executemany(
                "INSERT OR IGNORE INTO readings "
                "(field_id, day, zone, time, theta, source, created_at) "
                "VALUES (?, ?, ?, ?, ?, ?, ?)",
                [
                    (
                        field_id,
                        r.day.isoformat(),
                        r.zone,
                        r.time or "",
                        r.theta,
                        r.source,
                        created_at,
                    )
                    for r in readings
                ],
            )
            return conn.total_changes - before

    def readings(self, field_id: str, *, until: date | None = None) -> list[Reading]:
        """A field's readings (up to ``until``, included), by day, time, zone and posting."""
        _check_hash(field_id, "field_id")
        limit = _check_until(until)
        rows = self._read(
            "reading readings",
            "SELECT day, zone, theta, time, source FROM readings WHERE field_id = ?"
            + ("" if limit is None else " AND day <= ?")
            + " ORDER BY day, time, zone, id",
            (field_id,) if limit is None else (field_id, limit),
        )
        return [
            Reading(date.fromisoformat(d), zone, theta, time or None, source)
            for d, zone, theta, time, source in rows
        ]
