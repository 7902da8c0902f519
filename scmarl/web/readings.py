"""Readings posted to ``scmarl serve``: the checks a posted value passes before it is stored.

A reading names a day (``YYYY-MM-DD``, not after the server's today), a zone of the field, a
water content θ in [0, 1] [m³/m³] and optionally a time of day (``HH:MM`` or ``HH:MM:SS``). The
JSON API posts ``{"readings": [{"day": ..., "zone": ..., "theta": ..., "time": ...}, ...]}``;
the page's form posts one reading as text fields. Every check runs before anything is stored,
and a batch is stored all or nothing (:meth:`~scmarl.advice.store.AdviceStore.add_readings`).

A refused value raises :class:`ReadingError`, whose message names the field of the reading
and what was wrong, and whose :attr:`~ReadingError.status` is the HTTP status to answer.
This module imports no web framework (the checks are plain functions of plain data).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from datetime import date, time
from typing import Any

from scmarl.advice.store import Reading

__all__ = [
    "MAX_BODY_BYTES",
    "READING_KEYS",
    "ReadingError",
    "form_reading",
    "json_readings",
    "parse_json_body",
]

#: The largest request body the server reads [bytes] (64 KiB: about a thousand readings);
#: a larger one is refused with 413 before it is read whole.
MAX_BODY_BYTES = 64 * 1024
#: The keys of one reading of the JSON API (``time`` and ``source`` may be left out).
READING_KEYS = ("day", "zone", "theta", "time", "source")
#: The longest ``source`` label kept with a reading.
MAX_SOURCE_CHARS = 64

_DAY = re.compile(r"\d{4}-\d{2}-\d{2}")
_TIME = re.compile(r"\d{2}:\d{2}(:\d{2})?")
_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?")


class ReadingError(ValueError):
    """A posted reading (or body) that cannot be stored; nothing of the post was stored.

    Attributes:
        status: the HTTP status to answer (400: not JSON / not the expected shape, 422: a
            value out of range, a bad date, a zone the field lacks, a reading from the future).
    """

    def __init__(self, message: str, status: int = 422) -> None:
        super().__init__(message)
        self.status = status


def _shown(value: Any, limit: int = 40) -> str:
    """``repr`` of a posted value, cut short (a message never echoes a whole upload)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def parse_day(value: Any, today: date, where: str = "day") -> date:
    """A reading's day: an ISO date ``YYYY-MM-DD`` not after ``today``.

    Examples:
        >>> parse_day("2022-06-20", date(2022, 6, 20))
        datetime.date(2022, 6, 20)
        >>> parse_day("2022-06-21", date(2022, 6, 20))
        Traceback (most recent call last):
        ...
        scmarl.web.readings.ReadingError: day: 2022-06-21 is after today (2022-06-20); a \
reading cannot be from the future
    """
    if not isinstance(value, str) or not _DAY.fullmatch(value.strip()):
        raise ReadingError(f"{where}: must be a date YYYY-MM-DD, got {_shown(value)}")
    try:
        day = date.fromisoformat(value.strip())
    except ValueError:
        raise ReadingError(f"{where}: not a calendar date: {_shown(value)}") from None
    if day > today:
        raise ReadingError(
            f"{where}: {day} is after today ({today}); a reading cannot be from the future"
        )
    return day


def parse_zone(value: Any, zones: Sequence[str], where: str = "zone") -> str:
    """A zone name of the field (exactly as the field file spells it).

    Examples:
        >>> parse_zone("MZ2", ["MZ1", "MZ2"])
        'MZ2'
        >>> parse_zone("MZ9", ["MZ1", "MZ2"])
        Traceback (most recent call last):
        ...
        scmarl.web.readings.ReadingError: zone: unknown zone 'MZ9'; the field's zones are MZ1, MZ2
    """
    if not isinstance(value, str) or value not in zones:
        raise ReadingError(
            f"{where}: unknown zone {_shown(value)}; the field's zones are {', '.join(zones)}"
        )
    return value


def parse_theta(value: Any, where: str = "theta", *, text: bool = False) -> float:
    """A volumetric water content in [0, 1] [m³/m³]: a JSON number, or (``text=True``, the
    form) a decimal number written out.

    Examples:
        >>> parse_theta(0.23)
        0.23
        >>> parse_theta(" 0.31 ", text=True)
        0.31
        >>> parse_theta("0.23")
        Traceback (most recent call last):
        ...
        scmarl.web.readings.ReadingError: theta: must be a number (a water content in [0, 1]), \
got '0.23'
        >>> parse_theta(1.5)
        Traceback (most recent call last):
        ...
        scmarl.web.readings.ReadingError: theta: must be a water content in [0, 1] m³/m³, got 1.5
    """
    number: float | None = None
    if text and isinstance(value, str) and _NUMBER.fullmatch(value.strip()):
        number = float(value.strip())
    elif not text and isinstance(value, int | float) and not isinstance(value, bool):
        number = float(value)
    if number is None:
        raise ReadingError(
            f"{where}: must be a number (a water content in [0, 1]), got {_shown(value)}"
        )
    if not (math.isfinite(number) and 0.0 <= number <= 1.0):
        shown = _shown(value if text else number)
        raise ReadingError(f"{where}: must be a water content in [0, 1] m³/m³, got {shown}")
    return number


def parse_time(value: Any, where: str = "time") -> str | None:
    """An optional time of day ``HH:MM`` or ``HH:MM:SS`` (``None`` or ``""``: no time).

    Examples:
        >>> parse_time("06:30"), parse_time(""), parse_time(None)
        ('06:30', None, None)
        >>> parse_time("25:00")
        Traceback (most recent call last):
        ...
        scmarl.web.readings.ReadingError: time: not a time of day: '25:00'
    """
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    if not isinstance(value, str) or not _TIME.fullmatch(value.strip()):
        raise ReadingError(f"{where}: must be a time HH:MM or HH:MM:SS, got {_shown(value)}")
    try:
        time.fromisoformat(value.strip())
    except ValueError:
        raise ReadingError(f"{where}: not a time of day: {_shown(value)}") from None
    return value.strip()


def parse_source(value: Any, default: str, where: str = "source") -> str:
    """Who posted the reading (free text up to :data:`MAX_SOURCE_CHARS` characters)."""
    if value is None:
        return default
    if (
        not isinstance(value, str)
        or len(value) > MAX_SOURCE_CHARS
        or not value.isprintable()
        or not value.strip()
    ):
        raise ReadingError(
            f"{where}: must be a label of 1 to {MAX_SOURCE_CHARS} printable characters, got "
            f"{_shown(value)}"
        )
    return value.strip()


def _reject_constant(name: str) -> None:
    raise ReadingError(f"the body is not JSON: {name} is not a JSON number", status=400)


def parse_json_body(body: bytes) -> Any:
    """The JSON document of a request body (strict: no NaN or Infinity).

    Raises:
        ReadingError: status 400, the body is not UTF-8 JSON.

    Examples:
        >>> parse_json_body(b'{"readings": []}')
        {'readings': []}
        >>> parse_json_body(b'{"readings": [')
        Traceback (most recent call last):
        ...
        scmarl.web.readings.ReadingError: the body is not JSON: Expecting value (line 1, column 15)
    """
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError:
        raise ReadingError("the body is not UTF-8 text", status=400) from None
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as err:
        raise ReadingError(
            f"the body is not JSON: {err.msg} (line {err.lineno}, column {err.colno})",
            status=400,
        ) from None


def json_readings(
    data: Any, zones: Sequence[str], today: date, source: str = "api"
) -> list[Reading]:
    """The readings of a JSON API post, every one checked (the first problem is raised).

    Args:
        data: the parsed body: ``{"readings": [{"day", "zone", "theta", "time"?,
            "source"?}, ...]}`` (at least one reading).
        zones: the field's zone names.
        today: the server's today (a later day is refused).
        source: the ``source`` of readings that give none.

    Raises:
        ReadingError: 400 for a body of another shape; 422 for a value that fails a check
            (the message starts with where it is: ``readings[2].theta: ...``).

    Examples:
        >>> body = {"readings": [{"day": "2022-06-20", "zone": "A", "theta": 0.2}]}
        >>> json_readings(body, ["A"], date(2022, 6, 20))
        [Reading(day=datetime.date(2022, 6, 20), zone='A', theta=0.2, time=None, source='api')]
        >>> json_readings({"readings": [{"day": "2022-06-20", "zone": "A", "theta": "x"}]},
        ...               ["A"], date(2022, 6, 20))
        Traceback (most recent call last):
        ...
        scmarl.web.readings.ReadingError: readings[0].theta: must be a number (a water content \
in [0, 1]), got 'x'
    """
    if not isinstance(data, Mapping) or set(data) != {"readings"}:
        raise ReadingError(
            'the body must be a JSON object {"readings": [...]} (one key, "readings"), got '
            + (f"keys {sorted(data)}" if isinstance(data, Mapping) else type(data).__name__),
            status=400,
        )
    items = data["readings"]
    if not isinstance(items, list) or not items:
        raise ReadingError('"readings" must be a non-empty list of readings', status=400)
    out = []
    for i, item in enumerate(items):
        where = f"readings[{i}]"
        if not isinstance(item, Mapping):
            raise ReadingError(
                f"{where}: must be an object with day, zone, theta (and optionally time, "
                f"source), got {type(item).__name__}",
                status=400,
            )
        unknown = sorted(set(item) - set(READING_KEYS))
        missing = [k for k in ("day", "zone", "theta") if k not in item]
        if unknown or missing:
            what = "; ".join(
                s
                for s in (
                    f"missing {', '.join(missing)}" if missing else "",
                    f"unknown key(s) {', '.join(map(_shown, unknown))}" if unknown else "",
                )
                if s
            )
            raise ReadingError(
                f"{where}: {what} (a reading has day, zone, theta and optionally time, source)"
            )
        out.append(
            Reading(
                day=parse_day(item["day"], today, f"{where}.day"),
                zone=parse_zone(item["zone"], zones, f"{where}.zone"),
                theta=parse_theta(item["theta"], f"{where}.theta"),
                time=parse_time(item.get("time"), f"{where}.time"),
                source=parse_source(item.get("source"), source, f"{where}.source"),
            )
        )
    return out


def form_reading(
    form: Mapping[str, Any], zones: Sequence[str], today: date, source: str = "web form"
) -> Reading:
    """The reading of the page's form (text fields ``day``, ``zone``, ``theta``, ``time``).

    Raises:
        ReadingError: 422, naming the field that fails its check.

    Examples:
        >>> form_reading({"day": "2022-06-20", "zone": "A", "theta": "0.25", "time": ""},
        ...              ["A"], date(2022, 6, 20))
        Reading(day=datetime.date(2022, 6, 20), zone='A', theta=0.25, time=None, source='web form')
    """
    values = {}
    for key in ("day", "zone", "theta", "time"):
        v = form.get(key)
        if v is not None and not isinstance(v, str):  # an uploaded file where text belongs
            raise ReadingError(f"{key}: must be a text field")
        values[key] = v
    if not values["day"]:
        raise ReadingError("day: missing (a date YYYY-MM-DD)")
    if not values["theta"]:
        raise ReadingError("theta: missing (a water content in [0, 1])")
    return Reading(
        day=parse_day(values["day"], today),
        zone=parse_zone(values["zone"], zones),
        theta=parse_theta(values["theta"], text=True),
        time=parse_time(values["time"]),
        source=source,
    )
