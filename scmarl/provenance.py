"""Fingerprints of a run's inputs: which field and which weather (docs/reliability.md).

A run folder, a stored day of advice and a comparison name their field and weather by these
hashes, so a run is never evaluated on another field by accident and two runs trained on
different weather do not look alike.

* :func:`field_sha256`: the field's content (every zone value and the grid), not its file: the
  same field read from two files, or built in code, has one hash.
* :func:`file_sha256`: a file's bytes (the weather files a run read).

Imports no torch (the command line reads run folders with it).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

#: Bytes read at a time while hashing a file.
_CHUNK = 1 << 20
#: Hex digits of a hash shown in messages (:func:`short_hash`).
SHORT_HASH_CHARS = 12


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes, as hex.

    Examples:
        >>> import tempfile, os
        >>> p = os.path.join(tempfile.mkdtemp(), "a.txt")
        >>> _ = open(p, "wb").write(b"abc")
        >>> file_sha256(p)[:16]
        'ba7816bf8f01cfea'
    """
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def canonical_json(value: Any) -> str:
    """``value`` as JSON with sorted keys and no spaces (floats in their shortest exact form)."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def field_sha256(field: Any) -> str:
    """SHA-256 of a :class:`~scmarl.field.Field`'s content (zones, soils, bands, grid).

    Examples:
        >>> from scmarl.field import Field
        >>> field_sha256(Field.lethbridge()) == field_sha256(Field.lethbridge())
        True
        >>> field_sha256(Field.lethbridge()) == field_sha256(Field.synthetic(3, seed=0))
        False
    """
    data = dataclasses.asdict(field)
    for zone in data["zones"]:
        head = zone.get("initial_head")
        if isinstance(head, tuple | list):
            zone["initial_head"] = [float(v) for v in head]
    return hashlib.sha256(canonical_json(data).encode()).hexdigest()


#: Entries of a weather record (:meth:`TrainingWeatherSampler.provenance
#: <scmarl.weather.sampler.TrainingWeatherSampler.provenance>`) that say *where* the files were,
#: not *what* they held: left out of :func:`weather_fingerprint`, so a run resumed on another
#: machine with the same data folder elsewhere is the same weather.
WEATHER_LOCATION_KEYS = ("data_dir", "file")


def _without_locations(value: Any) -> Any:
    if isinstance(value, dict):
        return {
            k: _without_locations(v) for k, v in value.items() if k not in WEATHER_LOCATION_KEYS
        }
    if isinstance(value, list | tuple):
        return [_without_locations(v) for v in value]
    return value


def weather_fingerprint(record: Any) -> str:
    """SHA-256 of a weather record's content: its source, the seasons' file hashes or the
    generator's parameters, without the paths (:data:`WEATHER_LOCATION_KEYS`).

    Examples:
        >>> a = {"source": "historical", "data_dir": "/a",
        ...      "seasons": [{"station": "X", "year": 2015, "file": "/a/x.csv", "sha256": "00"}]}
        >>> b = {**a, "data_dir": "/b", "seasons": [{**a["seasons"][0], "file": "/b/x.csv"}]}
        >>> weather_fingerprint(a) == weather_fingerprint(b)
        True
        >>> weather_fingerprint(a) == weather_fingerprint({"source": "generated"})
        False
    """
    return hashlib.sha256(canonical_json(_without_locations(record)).encode()).hexdigest()


def describe_weather(record: Any) -> str:
    """A weather record in a few words (messages and printed lines).

    Examples:
        >>> describe_weather({"source": "generated", "generator": {"fitted_on": "x"}})
        'generated seasons (the weather generator)'
        >>> describe_weather({"source": "historical", "data_dir": "/d",
        ...                   "seasons": [{"station": "X", "year": 2015}]})
        '1 station season(s) of /d'
        >>> describe_weather(None)
        'not recorded'
    """
    if not isinstance(record, dict):
        return "not recorded"
    source = record.get("source")
    seasons = record.get("seasons") or []
    where = f" of {record['data_dir']}" if record.get("data_dir") else ""
    if source == "historical":
        return f"{len(seasons)} station season(s){where}"
    if source == "generated":
        return "generated seasons (the weather generator)"
    if source == "mixed":
        share = record.get("generated_fraction")
        return f"{len(seasons)} station season(s){where} mixed with generated ones ({share})"
    return str(source)


def short_hash(sha: str) -> str:
    """The first :data:`SHORT_HASH_CHARS` hex digits of a hash and an ellipsis (messages).

    Examples:
        >>> short_hash("0123456789abcdef0123")
        '0123456789ab…'
    """
    return f"{sha[:SHORT_HASH_CHARS]}…"
