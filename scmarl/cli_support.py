"""Small helpers of the ``scmarl`` command line, importable without torch.

* :class:`UserError`: a mistake in what the user asked for; ``scmarl`` prints it as one line
  ``scmarl: error: ...`` and exits 2 (``scmarl --debug ...`` shows the traceback).
* :func:`check_output_dir`: refuse an output folder that cannot be written, before any compute.
* :func:`positive_int`, :func:`positive_int_or_none`, :func:`non_negative_int`: ``argparse``
  types of counts; :func:`seed_int` of seeds; :func:`device_name` of ``--device`` flags.
* :func:`lazy_handler`: a sub-command handler that imports its (heavy) module when it runs, so
  building the parsers imports nothing heavy.

Examples:
    >>> positive_int("3")
    3
    >>> positive_int("0")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: must be an integer >= 1, got '0'
"""

from __future__ import annotations

import argparse
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from scmarl.flags import NONE_WORDS


class UserError(ValueError):
    """A mistake in the user's request (a bad flag value, an unusable file or folder).

    The ``scmarl`` command prints the message as one line and exits 2; it is a ``ValueError`` so
    that library callers can catch it as one.
    """


def positive_int(text: str) -> int:
    """An ``argparse`` type: an integer ≥ 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


positive_int.__name__ = "integer >= 1"

#: Most torch intra-op threads ``--threads`` takes (far above any machine's cores; OpenMP
#: crashes the process, not with an error, at about 1e5 threads).
MAX_THREADS = 1024


def thread_count(text: str) -> int:
    """An ``argparse`` type: torch threads, an integer in [1, :data:`MAX_THREADS`].

    Examples:
        >>> thread_count("2")
        2
        >>> thread_count("100000")
        Traceback (most recent call last):
        ...
        argparse.ArgumentTypeError: must be an integer in [1, 1024], got '100000'
    """
    value = positive_int(text)
    if value > MAX_THREADS:
        raise argparse.ArgumentTypeError(f"must be an integer in [1, {MAX_THREADS}], got {text!r}")
    return value


thread_count.__name__ = f"integer in [1, {MAX_THREADS}]"


def non_negative_int(text: str) -> int:
    """An ``argparse`` type: an integer ≥ 0.

    Examples:
        >>> non_negative_int("0")
        0
    """
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return value


non_negative_int.__name__ = "integer >= 0"


#: The seeds every generator here takes: numpy's ``SeedSequence`` needs them >= 0, torch's
#: ``manual_seed`` <= 2**64 - 1, and the seeds derived from one (``seed + 1``, a zone's
#: ``seed + 1000·i``) must stay in range, so [0, 2**63 - 1].
SEED_RANGE = (0, 2**63 - 1)
#: :data:`SEED_RANGE` as messages write it.
SEED_RANGE_TEXT = "[0, 2**63 - 1]"


def seed_int(text: str) -> int:
    """An ``argparse`` type: an integer seed that torch accepts (:data:`SEED_RANGE`).

    Examples:
        >>> seed_int("7")
        7
    """
    lo, hi = SEED_RANGE
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or not lo <= value <= hi:
        raise argparse.ArgumentTypeError(
            f"must be an integer in {SEED_RANGE_TEXT} (a seed), got {text!r}"
        )
    return value


seed_int.__name__ = "seed"


def device_name(text: str) -> str:
    """An ``argparse`` type: a torch device of this machine, ``cpu``, ``cuda``, ``cuda:N`` or
    ``mps`` (kept as text). Imports torch, only when the flag is given.

    Examples:
        >>> device_name("cpu")
        'cpu'
    """
    from scmarl.devices import device_problem

    problem = device_problem(text)
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return text


device_name.__name__ = "device"


def positive_int_or_none(text: str) -> int | None:
    """An ``argparse`` type: an integer ≥ 1, or ``none``.

    Examples:
        >>> positive_int_or_none("none"), positive_int_or_none("12")
        (None, 12)
    """
    if text.strip().lower() in NONE_WORDS:
        return None
    return positive_int(text)


def check_output_dir(path: str | Path, flag: str = "--out") -> Path:
    """Refuse an output folder that cannot be created or written (creates nothing).

    Args:
        path: the folder (it need not exist yet).
        flag: how the message names the setting.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        UserError: ``path`` is a file, lies below a file, or its nearest existing folder is not
            writable (permissions or a read-only file system).

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> check_output_dir(d / "new" / "folder") == d / "new" / "folder"
        True
        >>> _ = (d / "f").write_text("x")
        >>> check_output_dir(d / "f")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        scmarl.cli_support.UserError: --out ... exists and is not a folder
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UserError(f"{flag} {out}: exists and is not a folder")
    probe = out.absolute()
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise UserError(f"{flag} {out}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise UserError(f"{flag} {out}: cannot write in {probe} (permission denied)")
    try:  # permissions can pass on a read-only file system (or for root): try a file
        tempfile.TemporaryFile(dir=probe).close()
    except OSError as err:
        raise UserError(f"{flag} {out}: cannot write in {probe} ({err.strerror or err})") from None
    return out


def lazy_handler(module: str, name: str) -> Callable[[argparse.Namespace], Any]:
    """A handler that imports ``module`` and calls its function ``name`` when it runs."""

    def handler(args: argparse.Namespace) -> Any:
        import importlib

        return getattr(importlib.import_module(module), name)(args)

    handler.__name__ = handler.__qualname__ = f"{name}_lazy"
    handler.__doc__ = f"Runs ``{module}.{name}`` (imported on first use)."
    return handler
