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
    obj: Any, names: Iterable[str], *, low: float = 0.0, strict: bool = False
) -> None:
    """Each field ``names`` of ``obj`` is a finite number ``>= low`` (``> low`` if ``strict``).

    Raises:
        ValueError: naming the class, the field, the bound and the value.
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


def require_integers(obj: Any, names: Iterable[str], *, low: int = 1) -> None:
    """Each field ``names`` of ``obj`` is an integer ``>= low``.

    Raises:
        ValueError: naming the class, the field, the bound and the value.
    """
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, int) and v >= low):
            raise ValueError(f"{type(obj).__name__}.{name} must be an integer >= {low}, got {v!r}")
