"""The field checks the settings dataclasses share (one message for one mistake).

Examples:
    >>> from dataclasses import dataclass
    >>> @dataclass
    ... class Demo:
    ...     rate: float = 1.0
    ...     steps: int = 2
    >>> require_numbers(Demo(), ("rate",), low=0.0, strict=True)
    >>> require_numbers(Demo(rate=float("nan")), ("rate",))
    Traceback (most recent call last):
    ...
    ValueError: Demo.rate must be a finite number >= 0, got nan
    >>> require_integers(Demo(steps=0), ("steps",))
    Traceback (most recent call last):
    ...
    ValueError: Demo.steps must be an integer >= 1, got 0
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any


def require_numbers(
    obj: Any,
    names: Iterable[str],
    *,
    low: float = 0.0,
    strict: bool = False,
    high: float | None = None,
    why: str = "",
) -> None:
    """Each field ``names`` of ``obj`` is a finite number ``>= low`` (``> low`` if ``strict``),
    and at most ``high`` when given (``why`` says where that bound comes from).

    Raises:
        ValueError: naming the class, the field, the bound and the value.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Noise:
        ...     std: float
        >>> require_numbers(Noise(0.5), ["std"], high=1.0)
        >>> require_numbers(Noise(1e6), ["std"], high=1.0, why="the solver's range")
        Traceback (most recent call last):
        ...
        ValueError: Noise.std must be a finite number in [0, 1] (the solver's range), got 1000000.0
    """
    for name in names:
        v = getattr(obj, name)
        if not (
            isinstance(v, int | float) and math.isfinite(v) and (v > low if strict else v >= low)
        ):
            op = ">" if strict else ">="
            raise ValueError(
                f"{type(obj).__name__}.{name} must be a finite number {op} {low:g}, got {v!r}"
            )
        if high is not None and v > high:
            lo = "(" if strict else "["
            reason = f" ({why})" if why else ""
            raise ValueError(
                f"{type(obj).__name__}.{name} must be a finite number in {lo}{low:g}, {high:g}]"
                f"{reason}, got {v!r}"
            )


def require_integers(obj: Any, names: Iterable[str], *, low: int = 1) -> None:
    """Each field ``names`` of ``obj`` is an integer ``>= low``.

    Raises:
        ValueError: naming the class, the field, the bound and the value.
    """
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, int) and v >= low):
            raise ValueError(f"{type(obj).__name__}.{name} must be an integer >= {low}, got {v!r}")


#: Plain annotations :func:`require_field_types` checks, and the Python types they allow
#: (a bool is not an int here: JSON ``true`` is no episode count, and ``"false"`` no boolean).
_PLAIN_TYPES: dict[str, tuple[type, ...]] = {
    "bool": (bool,),
    "int": (int,),
    "float": (int, float),
    "str": (str,),
}


def require_field_types(obj: Any) -> None:
    """Each field of the dataclass ``obj`` annotated ``bool``, ``int``, ``float`` or ``str``
    (or one of them ``| None``) holds a value of that type: a JSON file's ``"false"`` is not a
    boolean, ``2.5`` not an integer, ``true`` not a number.

    Raises:
        ValueError: naming the class, the field, the type and the value.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Demo:
        ...     resume: bool = True
        ...     clip: float | None = None
        >>> require_field_types(Demo(clip=1))
        >>> require_field_types(Demo(resume="false"))
        Traceback (most recent call last):
        ...
        ValueError: Demo.resume must be a bool (true or false), got 'false'
    """
    import dataclasses

    for f in dataclasses.fields(obj):
        text = " ".join(str(f.type).split())
        optional = text.endswith(" | None")
        base = text.removesuffix(" | None")
        if base not in _PLAIN_TYPES:
            continue
        v = getattr(obj, f.name)
        if v is None and optional:
            continue
        ok = isinstance(v, _PLAIN_TYPES[base]) and (base == "bool" or not isinstance(v, bool))
        if not ok:
            what = {"bool": "a bool (true or false)", "int": "an integer", "float": "a number"}
            raise ValueError(
                f"{type(obj).__name__}.{f.name} must be {what.get(base, 'a string')}"
                f"{' or null' if optional else ''}, got {v!r}"
            )
