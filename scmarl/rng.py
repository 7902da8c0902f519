"""Seeded random draws that give the same numbers whatever device the result lives on.

Draws are made on the generator's device (CPU when no generator is given) and then moved to the
requested device, so a CPU :class:`torch.Generator` seeds the same numbers for CPU and CUDA
state.

Examples:
    >>> g = torch.Generator().manual_seed(0)
    >>> x = randn((2, 3), g)
    >>> x.shape, x.dtype, bool(torch.equal(x, randn((2, 3), torch.Generator().manual_seed(0))))
    (torch.Size([2, 3]), torch.float64, True)
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["draw_device", "rand", "randn"]


def draw_device(generator: torch.Generator | None) -> torch.device:
    """The device draws from ``generator`` are made on: its own, or CPU without one."""
    return generator.device if generator is not None else torch.device("cpu")


def rand(shape, generator: torch.Generator | None, dtype=torch.float64, device=None) -> Tensor:
    """U(0, 1) draws of ``shape``, made on :func:`draw_device` and moved to ``device``."""
    x = torch.rand(shape, generator=generator, dtype=dtype, device=draw_device(generator))
    return x.to(device) if device is not None else x


def randn(shape, generator: torch.Generator | None, dtype=torch.float64, device=None) -> Tensor:
    """N(0, 1) draws of ``shape``, made on :func:`draw_device` and moved to ``device``."""
    x = torch.randn(shape, generator=generator, dtype=dtype, device=draw_device(generator))
    return x.to(device) if device is not None else x
