"""Jacobians of a zone model's θ_RZ with respect to the free irrigation amounts, for the SCP
method of :class:`~scmarl.control.mpc.ZoneMPC` (:mod:`scmarl.control.scp`).

* :func:`free_days`: the free (c = 1) day indices of every zone, the column order of G.
* :func:`fd_jacobian`: forward differences from ONE batched ``model.predict`` call (no backward
  pass).
* :func:`autograd_jacobian`: exact, by reverse-mode autograd (one backward pass per day).
"""

from __future__ import annotations

import torch
from torch import Tensor

from scmarl.control.models import ZoneModel
from scmarl.settings.control import DEFAULT_FD_STEP_MM


def free_days(cmask: Tensor) -> Tensor:
    """The free (c = 1) day indices of every zone, ``[M, F]`` with F the most free days of a
    zone, padded with −1.

    Examples:
        >>> free_days(torch.tensor([[1, 0, 1], [0, 1, 0]], dtype=torch.bool)).tolist()
        [[0, 2], [1, -1]]
    """
    m, h = cmask.shape
    nf = int(cmask.sum(1).max()) if m else 0
    out = torch.full((m, nf), -1, dtype=torch.long, device=cmask.device)
    for i in range(m):
        days = cmask[i].nonzero().flatten()
        out[i, : days.numel()] = days
    return out


def fd_jacobian(
    model: ZoneModel,
    u_mm: Tensor,
    cmask: Tensor,
    step_mm: float = DEFAULT_FD_STEP_MM,
    u_max: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """θ_RZ and its forward-difference Jacobian w.r.t. the free days, from ONE batched
    ``model.predict`` call (no backward pass).

    The candidate batch per zone is {u, u + δ·e_j for each of its free days j}, padded with copies
    of u where a zone has fewer free days than F (their Jacobian columns are 0). A day whose
    u + δ would exceed ``u_max`` is differenced backwards (u − δ).

    Args:
        model: the zone model.
        u_mm: amounts ``[M, H]`` [mm].
        cmask: free days ``[M, H]`` (bool).
        step_mm: δ [mm].
        u_max: upper bounds ``[M, H]`` [mm] (``None``: always forward).

    Returns:
        (θ ``[M, H]`` at ``u_mm``, G ``[M, H, F]`` with G[i, k, j] = ∂θ_k/∂u at zone i's j-th free
        day (:func:`free_days` order)).

    Examples:
        >>> from scmarl.control.models import BucketZoneModel
        >>> mod = BucketZoneModel(torch.tensor([0.2], dtype=torch.float64), [0.0] * 3,
        ...                       [5.0] * 3, [1.0] * 3, depth_m=0.5)
        >>> th, g = fd_jacobian(mod, torch.zeros(1, 3, dtype=torch.float64),
        ...                     torch.tensor([[False, True, False]]))
        >>> [round(v, 6) for v in g[0, :, 0].tolist()]  # 1 mm on day 1 → +0.002 from day 1 on
        [0.0, 0.002, 0.002]
    """
    free = free_days(cmask)
    m, f = free.shape
    valid = free >= 0
    idx = free.clamp(min=0)
    u = u_mm.detach().to(torch.float64)
    sign = torch.ones(m, f, dtype=torch.float64, device=u.device)
    if u_max is not None:
        room = torch.gather(u_max.expand_as(u), 1, idx) - torch.gather(u, 1, idx)
        sign = torch.where(room < step_mm, -sign, sign)
    pert = torch.zeros(m, f, u.shape[1], dtype=torch.float64, device=u.device)
    delta = torch.where(valid, sign * step_mm, 0.0)
    pert.scatter_(2, idx.unsqueeze(-1), delta.unsqueeze(-1))
    cand = torch.cat([u.unsqueeze(1), u.unsqueeze(1) + pert], 1)  # [M, 1 + F, H]
    with torch.no_grad():
        th = model.predict(cand).to(torch.float64)
    theta = th[:, 0]
    g = (th[:, 1:] - theta.unsqueeze(1)) / torch.where(valid, sign * step_mm, 1.0).unsqueeze(-1)
    g = torch.where(valid.unsqueeze(-1), g, 0.0)  # [M, F, H]
    return theta, g.transpose(1, 2).contiguous()


def autograd_jacobian(model: ZoneModel, u_mm: Tensor, cmask: Tensor) -> tuple[Tensor, Tensor]:
    """θ_RZ and its exact Jacobian w.r.t. the free days by reverse-mode autograd: one forward and
    H backward passes (use where the backward pass is cheap). Same layout as
    :func:`fd_jacobian`."""
    free = free_days(cmask)
    m, f = free.shape
    valid = free >= 0
    idx = free.clamp(min=0)
    u = u_mm.detach().to(torch.float64).clone().requires_grad_(True)
    h = u.shape[1]
    g = torch.zeros(m, h, f, dtype=torch.float64, device=u.device)
    with torch.enable_grad():
        th = model.predict(u)
        for k in range(h):
            if not th.requires_grad:
                break
            (gk,) = torch.autograd.grad(
                th[:, k].sum(), u, retain_graph=k < h - 1, allow_unused=True
            )
            if gk is not None:
                g[:, k] = torch.where(valid, torch.gather(gk, 1, idx), 0.0)
    return th.detach().to(torch.float64), g
