"""Seeded random draws that give the same numbers whatever device the result lives on.

Draws are made on the generator's device (CPU when no generator is given) and then moved to the
requested device, so a CPU :class:`torch.Generator` seeds the same numbers for CPU and CUDA
state. This is the one home of the package's seeded draws: the weather generator, the training
sampler, the forecasts and the alignment states use :func:`rand`, :func:`randn`,
:func:`randint` and :func:`standard_gamma` from here.

Examples:
    >>> g = torch.Generator().manual_seed(0)
    >>> x = randn((2, 3), g)
    >>> x.shape, x.dtype, bool(torch.equal(x, randn((2, 3), torch.Generator().manual_seed(0))))
    (torch.Size([2, 3]), torch.float64, True)
    >>> randint(4, (5,), g).dtype, bool((standard_gamma(torch.full((3,), 0.5), g) > 0).all())
    (torch.int64, True)
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["draw_device", "rand", "randint", "randn", "standard_gamma"]

#: Safety bound on rejection rounds of the gamma sampler (acceptance is above 95 % per round).
_MAX_GAMMA_ROUNDS = 200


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


def randint(high: Tensor | int, shape, generator, device=None) -> Tensor:
    """Integers uniform in ``[0, high)`` (``high`` may be a tensor broadcastable to ``shape``)."""
    u = rand(shape, generator, torch.float64)
    high_t = torch.as_tensor(high, dtype=torch.float64)
    k = torch.clamp(torch.floor(u * high_t), max=high_t - 1).to(torch.int64)
    return k.to(device) if device is not None else k


def standard_gamma(shape_param: Tensor, generator, dtype=torch.float64, device=None) -> Tensor:
    """Gamma(k, 1) draws, one per element of ``shape_param`` (Marsaglia & Tsang 2000).

    For k < 1 the draw for k + 1 is multiplied by U^(1/k).
    """
    k = shape_param.to(dtype=dtype, device=draw_device(generator))
    if not bool(torch.all(k > 0)):
        raise ValueError("gamma shape parameters must be > 0")
    boost = k < 1
    a = torch.where(boost, k + 1.0, k)
    d = a - 1.0 / 3.0
    c = 1.0 / torch.sqrt(9.0 * d)
    out = torch.empty_like(a)
    pending = torch.ones_like(a, dtype=torch.bool)
    for _ in range(_MAX_GAMMA_ROUNDS):
        idx = pending.nonzero(as_tuple=True)
        n = idx[0].numel()
        if n == 0:
            break
        x = torch.randn(n, generator=generator, dtype=dtype, device=a.device)
        u = torch.rand(n, generator=generator, dtype=dtype, device=a.device)
        dd, cc = d[idx], c[idx]
        v = (1.0 + cc * x) ** 3
        ok = (v > 0) & (
            torch.log(u) < 0.5 * x * x + dd - dd * v + dd * torch.log(torch.clamp(v, min=1e-300))
        )
        vals = out[idx]
        vals = torch.where(ok, dd * v, vals)
        out[idx] = vals
        still = pending.clone()
        still[idx] = ~ok
        pending = still
    if bool(pending.any()):  # pragma: no cover - probability ~ 0.05**200
        raise RuntimeError("gamma sampler did not converge")
    u = torch.rand(out.shape, generator=generator, dtype=dtype, device=a.device)
    out = torch.where(boost, out * u ** (1.0 / k), out)
    return out.to(device) if device is not None else out
