"""Torch device names: which ones a setting may name, and whether this machine has one.

Settings dataclasses check the name with :data:`DEVICE_PATTERN` (no torch needed); commands and
the trainer ask :func:`device_problem` whether the machine has the device before any compute.

Examples:
    >>> bool(DEVICE_PATTERN.fullmatch("cuda:1")), bool(DEVICE_PATTERN.fullmatch("gpu"))
    (True, False)
    >>> device_problem("cpu") is None
    True
"""

from __future__ import annotations

import re

__all__ = ["DEVICE_CHOICES", "DEVICE_PATTERN", "device_problem"]

#: The device names scmarl takes, as a user would read them.
DEVICE_CHOICES = "cpu, cuda, cuda:N or mps"
#: A device name of :data:`DEVICE_CHOICES` (whether the machine has it: :func:`device_problem`).
DEVICE_PATTERN = re.compile(r"cpu|cuda(:\d+)?|mps")


def device_problem(name: str) -> str | None:
    """Why this machine cannot use the device ``name`` (``None``: it can). Imports torch.

    Examples:
        >>> device_problem("abc")
        "not a device: 'abc' (cpu, cuda, cuda:N or mps)"
    """
    import torch

    try:
        dev = torch.device(name)
    except (RuntimeError, ValueError, TypeError):
        return f"not a device: {name!r} ({DEVICE_CHOICES})"
    if dev.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            return f"{name!r}: no CUDA device on this machine"
        if dev.index is not None and dev.index >= count:
            return f"{name!r}: this machine has {count} CUDA device(s), cuda:0..cuda:{count - 1}"
    elif dev.type == "mps":
        if not torch.backends.mps.is_available():
            return f"{name!r}: MPS is not available on this machine"
    elif dev.type != "cpu":
        return f"{name!r}: device type {dev.type!r} is not supported ({DEVICE_CHOICES})"
    return None
