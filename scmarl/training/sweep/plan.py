"""The grid of a sweep: ``--set`` values, configuration tags and the planned runs
(:func:`plan_sweep`).

A ``--set`` value is read by the converter of the command line's own flag for that
:class:`~scmarl.training.TrainConfig` field (:func:`scmarl.flags.converter`), so ``--set`` and
``scmarl train`` accept the same values (NaN and infinities are refused by both); only the
spellings of a list (``64x64``) and of a boolean (``true``/``false``) are the sweep's own.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from decimal import Decimal
from pathlib import Path
from typing import Any

from scmarl.flags import NONE_WORDS, FlagSpec, converter, dataclass_flag_specs
from scmarl.training.config import SWEEP_MANAGED_FIELDS, TrainConfig
from scmarl.training.profiles import DEFAULT_PROFILE
from scmarl.training.sweep.runs import RUN_DIR, SweepRun

#: Separator between the algorithm and the overrides of a configuration tag.
TAG_SEPARATOR = "__"


#: Characters kept in a tag; every other character becomes ``_``.
_TAG_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]")


#: Separators of ``--set`` values: between values, and between the layer sizes of ``hidden``.
VALUE_SEPARATOR, HIDDEN_SEPARATOR = ",", "x"


#: Spellings of the booleans in ``--set`` values (case-insensitive); ``None``'s are
#: :data:`scmarl.flags.NONE_WORDS`, the command line's.
TRUE_WORDS, FALSE_WORDS = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


#: Default training logger of the runs (as ``scmarl train``'s).
DEFAULT_LOGGER = "csv"


#: torch threads of every run (one per Ray task of one CPU).
RUN_THREADS = 1


def parse_value(name: str, text: str) -> Any:
    """Parse one ``--set`` value of ``TrainConfig`` field ``name`` with its flag's converter.

    ``int``, ``float`` (finite), ``str`` as ``scmarl train``'s flag reads them; ``none`` /
    ``null`` for fields that may be ``None``; booleans as ``true/false`` (or ``yes/no``,
    ``on/off``, ``1/0``); ``hidden`` as layer sizes joined by ``x`` (``64x64``).

    Raises:
        ValueError: unknown field, a field the sweep manages or that ``--set`` cannot express
            (``env_kwargs``: use ``--config``), or a value that does not parse.

    Examples:
        >>> parse_value("lr", "1e-5"), parse_value("max_grad_norm", "none")
        (1e-05, None)
        >>> parse_value("normalize_advantage", "False"), parse_value("hidden", "32x16")
        (False, (32, 16))
        >>> parse_value("episodes", "many")
        Traceback (most recent call last):
        ...
        ValueError: episodes=many: 'many' is not an int
        >>> parse_value("lr", "nan")
        Traceback (most recent call last):
        ...
        ValueError: lr=nan: must be a finite number, got 'nan'
    """
    spec = _field_spec(name)
    conv = converter(spec.type)
    text = text.strip()
    if conv is None or (conv.sequence and conv.nargs != "+") or conv.metavar == "JSON":
        raise ValueError(
            f"field {name!r} ({spec.type}) cannot be swept with --set; put it in the --config JSON"
        )
    try:
        if conv.parse is None:  # a bool: a --x/--no-x switch on the command line
            return _parse_bool(text)
        if conv.sequence:
            return _parse_sizes(text, conv.parse)
        return conv.parse(text)
    except (ValueError, argparse.ArgumentTypeError) as err:
        raise ValueError(f"{name}={text}: {_reason(err, text, conv)}") from None


def parse_override(text: str) -> tuple[str, list[Any]]:
    """``"FIELD=v1,v2,..."`` → ``(field, [v1, v2, ...])``, each value parsed by :func:`parse_value`.

    Dashes in the field name may stand for underscores (``optimization-steps=5``).

    Raises:
        ValueError: no ``=``, no value, a repeated value, or what :func:`parse_value` raises.

    Examples:
        >>> parse_override("lr=1e-5,3e-4")
        ('lr', [1e-05, 0.0003])
        >>> parse_override("schedule=tensorforce")
        ('schedule', ['tensorforce'])
    """
    name, sep, values = text.partition("=")
    name = name.strip().replace("-", "_")
    if not sep or not name:
        raise ValueError(f"expected FIELD=VALUE[,VALUE...], got {text!r}")
    tokens = [v.strip() for v in values.split(VALUE_SEPARATOR)]
    if any(not t for t in tokens):
        raise ValueError(f"{text!r}: empty value (values are separated by {VALUE_SEPARATOR!r})")
    parsed = [parse_value(name, t) for t in tokens]
    shown = [format_value(v) for v in parsed]
    if len(set(shown)) != len(shown):
        raise ValueError(f"{text!r} lists a value twice")
    return name, parsed


def format_value(value: Any) -> str:
    """A value as it appears in a configuration tag (the inverse of :func:`parse_value`).

    Floats take the shorter of their shortest decimal and scientific forms, so ``3e-4`` and
    ``0.0003`` give the same tag.

    Examples:
        >>> format_value(3e-4), format_value(1e-05), format_value(0.5), format_value(2.0)
        ('3e-4', '1e-5', '0.5', '2.0')
        >>> format_value((64, 64)), format_value(None), format_value(True)
        ('64x64', 'none', 'true')
    """
    if value is None:
        return NONE_WORDS[0]
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        plain = repr(value)
        if not math.isfinite(value):
            return plain
        sci = format(Decimal(plain).normalize(), "e").replace("e+", "e")
        return sci if len(sci) < len(plain) else plain
    if isinstance(value, (tuple, list)):
        return HIDDEN_SEPARATOR.join(str(v) for v in value)
    return str(value)


def config_tag(algo: str, overrides: Mapping[str, Any]) -> str:
    """The folder name of a configuration: ``algo`` then ``field=value`` per override.

    Characters other than letters, digits and ``. _ = + -`` become ``_``.

    Examples:
        >>> config_tag("scmarl", {})
        'scmarl'
        >>> config_tag("scmarl", {"lr": 3e-4, "schedule": "minibatch-epochs"})
        'scmarl__lr=3e-4__schedule=minibatch-epochs'
    """
    parts = [algo, *(f"{k}={format_value(v)}" for k, v in overrides.items())]
    return _TAG_UNSAFE.sub("_", TAG_SEPARATOR.join(parts))


def plan_sweep(
    out_dir: str | Path,
    algos: Sequence[str] = ("scmarl",),
    seeds: Sequence[int] = (0,),
    grid: Mapping[str, Sequence[Any]] | None = None,
    *,
    profile: str | None = None,
    base: Mapping[str, Any] | None = None,
    logger: str | None = None,
) -> list[SweepRun]:
    """Expand algorithms × override combinations × seeds into runs (configuration-major).

    Each run's config follows ``scmarl train``'s precedence: the profile (``profile``, else
    ``base["profile"]``, else :data:`~scmarl.training.profiles.DEFAULT_PROFILE`) < ``base``
    (e.g. the ``--config`` JSON) < the ``grid`` values < what the sweep sets: ``algo``, ``seed``,
    ``seeds=None``, ``out_dir``/``run_name`` (``out_dir/{tag}/seed_{s}``), ``logger`` (when
    given), one torch thread, no progress bar and ``resume=True``.

    Args:
        out_dir: the sweep folder (made absolute: every worker must reach the same path).
        algos: algorithms (:data:`~scmarl.training.TRAIN_ALGORITHMS`).
        seeds: seeds of every configuration.
        grid: field → values; every combination is one configuration per algorithm.
        profile: training profile.
        base: further ``TrainConfig`` fields shared by all runs.
        logger: training logger of every run (default: ``base``'s, else ``"csv"``).

    Raises:
        ValueError: a repeated algorithm or seed, a grid field the sweep manages, an invalid
            config, or two configurations with the same tag.

    Examples:
        >>> runs = plan_sweep("/tmp/sw", ["scmarl", "dmarl"], [0, 1], {"lr": [1e-5, 3e-4]})
        >>> len(runs), runs[0].name, runs[-1].name
        (8, 'scmarl__lr=1e-5/seed_0', 'dmarl__lr=3e-4/seed_1')
        >>> runs[-1].config.lr, runs[-1].config.profile, str(runs[-1].run_dir)
        (0.0003, 'fast', '/tmp/sw/dmarl__lr=3e-4/seed_1')
    """
    out = Path(out_dir).resolve()
    grid = {k: list(v) for k, v in (grid or {}).items()}
    data = dict(base or {})
    chosen = profile or data.pop("profile", None) or DEFAULT_PROFILE
    data.pop("profile", None)
    _check_unique("algorithm", algos)
    _check_unique("seed", seeds)
    for name, values in grid.items():
        _field_spec(name)  # unknown field
        if name in SWEEP_MANAGED_FIELDS:
            raise ValueError(f"{name!r} is set by the sweep itself and cannot be swept")
        if not values:
            raise ValueError(f"no values for {name!r}")
    runs, tags = [], {}
    combos = [dict(zip(grid, c, strict=True)) for c in itertools.product(*grid.values())]
    for algo in algos:
        for overrides in combos:
            tag = config_tag(algo, overrides)
            if tag in tags:
                raise ValueError(
                    f"configurations {tags[tag]} and {(algo, overrides)} share the tag {tag!r} "
                    "(a repeated value, or values that differ only in characters a tag drops)"
                )
            tags[tag] = (algo, overrides)
            for s in seeds:
                fields = {
                    **data,
                    **overrides,
                    "algo": algo,
                    "seed": int(s),
                    "seeds": None,
                    "out_dir": str(out / tag),
                    "run_name": RUN_DIR.format(seed=int(s)),
                    "num_threads": RUN_THREADS,
                    "progress": False,
                    "resume": True,
                }
                if logger is not None:
                    fields["logger"] = logger
                fields.setdefault("logger", DEFAULT_LOGGER)
                try:
                    config = TrainConfig.from_profile(chosen, **fields)
                except (TypeError, ValueError) as err:
                    raise ValueError(f"configuration {tag}: {err}") from None
                runs.append(SweepRun(tag, algo, dict(overrides), int(s), config))
    return runs


#: ``TrainConfig`` field → its flag spec (filled on first use).
_FIELD_SPECS: dict[str, FlagSpec] = {}


def _field_spec(name: str) -> FlagSpec:
    if not _FIELD_SPECS:
        _FIELD_SPECS.update((s.name, s) for s in dataclass_flag_specs(TrainConfig, nested=False))
    if name not in _FIELD_SPECS:
        valid = ", ".join(sorted(f.name for f in dataclasses.fields(TrainConfig)))
        raise ValueError(f"unknown TrainConfig field {name!r}; valid: {valid}")
    if name in SWEEP_MANAGED_FIELDS:
        raise ValueError(
            f"{name!r} is set by the sweep itself (--algo, --seeds, --out, --profile, --logger) "
            "and cannot be swept with --set"
        )
    return _FIELD_SPECS[name]


def _parse_bool(text: str) -> bool:
    low = text.lower()
    if low in TRUE_WORDS or low in FALSE_WORDS:
        return low in TRUE_WORDS
    raise ValueError(f"{text!r} is not a boolean (true or false)")


def _parse_sizes(text: str, parse: Any) -> tuple[int, ...]:
    try:
        sizes = tuple(parse(p) for p in text.split(HIDDEN_SEPARATOR))
    except ValueError:
        raise ValueError(
            f"{text!r} is not a list of layer sizes like 64{HIDDEN_SEPARATOR}64"
        ) from None
    if any(s < 1 for s in sizes):
        raise ValueError(f"{text!r}: layer sizes must be >= 1")
    return sizes


def _reason(err: Exception, text: str, conv: Any) -> str:
    """The message of a value the converter refused: its own, or which type was expected."""
    if isinstance(err, argparse.ArgumentTypeError) or " is not " in str(err):
        return str(err)
    kind = (conv.metavar or "").split("|")[0].lower()
    return f"{text!r} is not {'an int' if kind == 'int' else 'a number'}"


def _check_unique(what: str, values: Iterable[Any]) -> None:
    seen: set = set()
    for v in values:
        if v in seen:
            raise ValueError(f"{what} {v!r} is listed twice")
        seen.add(v)
