"""Sequential convex programming (SCP) for :class:`~scmarl.control.mpc.ZoneMPC` (``"scp"``).

Projected Gauss–Newton with a trust region per zone. At the current amounts u, ONE batched
``model.predict`` call on the candidates {u, u + δ·e_j for every free day j} gives θ(u) and the
forward-difference Jacobian G = ∂θ_k/∂u_j (:mod:`scmarl.control.jacobians`). The convex
subproblem on θ ≈ θ(u) + G·du — the squared hinges of the linearised θ plus the linear R_u
term, within the bounds and the trust region |du_j| ≤ Δ_i — is solved per zone by projected
Newton on numpy (:func:`hinge_box_qp`). The trial point's batched call is also the next
Jacobian, so every outer iteration is ONE model call; each zone accepts its step when the true
cost decreases (ratio ρ = actual / predicted reduction) and grows or shrinks its Δ_i. Timings
and call counts: see benchmarks/README.md, Zone MPC.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from scmarl.control.jacobians import autograd_jacobian, fd_jacobian, free_days
from scmarl.control.models import ZoneModel
from scmarl.physics.units import MM_PER_M
from scmarl.settings.control import JACOBIAN_AUTOGRAD

#: Ratio ρ = actual / predicted reduction above which a trial step is accepted.
SCP_ACCEPT_RATIO = 1e-4
#: ρ below which the trust region shrinks (to ``SCP_SHRINK``·step).
SCP_SHRINK_RATIO = 0.25
#: ρ above which a step on the trust-region boundary doubles the radius.
SCP_GROW_RATIO = 0.75
#: Shrink factor of the trust region.
SCP_SHRINK = 0.25
#: Projected-Newton iterations at most of one zone's SCP subproblem (:func:`hinge_box_qp`; for
#: the iterations it takes, see benchmarks/README.md, Zone MPC).
SUB_MAXITER = 100
#: Projected-gradient tolerance of the SCP subproblem [cost per mm] (1 mm of water costs 9).
SUB_GTOL = 1e-9


class SCPResult(NamedTuple):
    """What :func:`solve_scp` found (:class:`~scmarl.control.mpc.MPCSolution` without the wall
    time and the method name).

    Attributes:
        u_mm: the amounts ``[M, H]`` [mm].
        theta_rz: θ_RZ ``[M, H]`` of the last accepted point.
        cost: J per zone ``[M]`` of the last accepted point.
        n_evaluations: batched model calls.
        n_iterations: outer iterations (trial steps).
        success: every zone converged.
        message: what stopped it.
    """

    u_mm: Tensor
    theta_rz: Tensor
    cost: Tensor
    n_evaluations: int
    n_iterations: int
    success: bool
    message: str


def solve_scp(mpc, model: ZoneModel, cmask: Tensor, u_start: Tensor) -> SCPResult:
    """The ``"scp"`` method of :meth:`ZoneMPC.solve <scmarl.control.mpc.ZoneMPC.solve>` (see
    the module docstring).

    Args:
        mpc: the :class:`~scmarl.control.mpc.ZoneMPC` (its ``config``, ``cost``, band
            ``nu_lo`` / ``nu_hi``, bounds ``u_min`` / ``u_max``, ``j_ref()`` and
            ``fd_step_for(model)``).
        model: the zone model.
        cmask: free days ``[M, H]`` (bool).
        u_start: the warm start ``[M, H]`` [mm].
    """
    cfg, cost = mpc.config, mpc.cost
    nu_lo, nu_hi, u_min, u_max = mpc.nu_lo, mpc.nu_hi, mpc.u_min, mpc.u_max
    j_ref = mpc.j_ref()
    fd_step = mpc.fd_step_for(model)
    m, horizon = cmask.shape
    dev = u_start.device
    free = free_days(cmask)  # [M, F] day index, -1 = padding
    valid = free >= 0
    idx = free.clamp(min=0)
    lo = u_min.unsqueeze(-1).expand_as(free)  # [M, F]
    hi = u_max.unsqueeze(-1).expand_as(free)
    umax_mh = u_max.unsqueeze(-1).expand(m, horizon)
    tol_j = cfg.scp_ftol * j_ref
    n_eval = 0

    def evaluate(u: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        nonlocal n_eval
        n_eval += 1
        if cfg.jacobian == JACOBIAN_AUTOGRAD:
            theta, g = autograd_jacobian(model, u, cmask)
        else:
            theta, g = fd_jacobian(model, u, cmask, fd_step, umax_mh)
        if not (bool(torch.isfinite(theta).all()) and bool(torch.isfinite(g).all())):
            raise RuntimeError(f"the zone model returned a non-finite θ_RZ at u = {u}")
        with torch.no_grad():
            j = cost(theta, u)
        return theta, g, j

    u = u_start
    theta, g, j = evaluate(u)
    radius = cfg.scp_trust_fraction * (u_max - u_min)  # [M] mm
    radius = torch.clamp(radius, min=cfg.scp_step_tol_mm)
    done = ~valid.any(1)  # zones without a free day
    nit, converged = 0, False
    while True:
        uf = torch.gather(u, 1, idx)  # [M, F]
        d_lo = torch.where(valid, torch.maximum(lo - uf, -radius[:, None]), 0.0)
        d_hi = torch.where(valid, torch.minimum(hi - uf, radius[:, None]), 0.0)
        d_lo = torch.where(done[:, None], 0.0, torch.minimum(d_lo, torch.zeros_like(d_lo)))
        d_hi = torch.where(done[:, None], 0.0, torch.maximum(d_hi, torch.zeros_like(d_hi)))
        d, j_lin = scp_subproblem(theta, g, d_lo, d_hi, j, nu_lo, nu_hi, cfg)
        pred = j - j_lin
        step = d.abs().amax(1) if d.shape[1] else torch.zeros(m, dtype=d.dtype, device=dev)
        small = (step <= cfg.scp_step_tol_mm) & (step < 0.99 * radius)  # not trust-limited
        done = done | small | (pred <= tol_j)
        if bool(done.all()):
            converged = True
            break
        if nit >= cfg.scp_maxiter:
            break
        nit += 1
        d = torch.where(done[:, None], 0.0, d)
        # new free amounts, exactly on a bound where the step reaches it
        new = torch.minimum(torch.maximum(uf + d, lo), hi)
        new = torch.where(d <= lo - uf, lo, torch.where(d >= hi - uf, hi, new))
        u_trial = u.clone()
        for i in range(m):
            k = int(valid[i].sum())
            u_trial[i, free[i, :k]] = new[i, :k]
        u_trial = torch.where(cmask, u_trial, torch.zeros_like(u_trial))
        th_t, g_t, j_t = evaluate(u_trial)
        actual = j - j_t
        rho = actual / torch.clamp(pred, min=1e-300)
        accept = ~done & (actual > 0) & (rho > SCP_ACCEPT_RATIO)
        shrink = ~done & (rho < SCP_SHRINK_RATIO)
        grow = ~done & (rho > SCP_GROW_RATIO) & (step >= 0.99 * radius)
        radius = torch.where(shrink, SCP_SHRINK * step, radius)
        radius = torch.where(grow, 2.0 * radius, radius)
        radius = torch.minimum(radius, u_max - u_min)
        done = done | (radius < cfg.scp_step_tol_mm)
        a = accept[:, None]
        u = torch.where(a, u_trial, u)
        theta = torch.where(a, th_t, theta)
        g = torch.where(accept[:, None, None], g_t, g)
        j = torch.where(accept, j_t, j)
    msg = (
        f"SCP converged after {nit} outer iterations"
        if converged
        else f"SCP stopped at scp_maxiter = {cfg.scp_maxiter} outer iterations"
    )
    return SCPResult(u, theta.detach(), j.detach(), n_eval, nit, converged, msg)


def scp_subproblem(
    theta: Tensor,
    g: Tensor,
    d_lo: Tensor,
    d_hi: Tensor,
    j0: Tensor,
    nu_lo: Tensor,
    nu_hi: Tensor,
    config,
) -> tuple[Tensor, Tensor]:
    """Minimise the linearised cost over the steps d ``[M, F]`` within [d_lo, d_hi].

    J_lin(d) = Σ_k Q_hi·max(0, θ_k + (G·d)_k − ν_hi)² + Q_lo·max(0, ν_lo − θ_k − (G·d)_k)²
    + R_u·Σ_j (u_j + d_j)/1000, zone by zone (:func:`hinge_box_qp`); returns
    (d, J_lin(d) ``[M]``), J_lin(0) = J(u) = ``j0``."""
    cfg = config
    m, f = d_lo.shape
    if f == 0:
        return d_lo.clone(), j0.clone()
    th = theta.detach().cpu().numpy()  # [M, H]
    gg = g.detach().cpu().numpy()  # [M, H, F]
    lo_b, hi_b = nu_lo.cpu().numpy(), nu_hi.cpu().numpy()
    dl, dh = d_lo.cpu().numpy(), d_hi.cpu().numpy()
    r = cfg.r_u / MM_PER_M
    d = np.zeros((m, f))
    j_lin = j0.detach().cpu().numpy().astype(np.float64).copy()
    for i in range(m):
        if not bool((dh[i] > dl[i]).any()):
            continue
        args = (th[i], gg[i], float(lo_b[i]), float(hi_b[i]), cfg.q_hi, cfg.q_lo, r)
        d[i], f_d = hinge_box_qp(*args, dl[i], dh[i])
        j_lin[i] += f_d - hinge_cost(np.zeros(f), *args)
    dev = d_lo.device
    return (
        torch.as_tensor(d, dtype=torch.float64, device=dev),
        torch.as_tensor(j_lin, dtype=torch.float64, device=dev),
    )


def hinge_cost(d, th, g, lo, hi, q_hi, q_lo, r) -> float:
    """The linearised cost of one zone at the step ``d`` (the objective of :func:`hinge_box_qp`)."""
    tl = th + g @ d
    over, under = np.maximum(tl - hi, 0.0), np.maximum(lo - tl, 0.0)
    return float(q_hi * (over**2).sum() + q_lo * (under**2).sum() + r * d.sum())


def hinge_box_qp(
    theta: np.ndarray,
    g: np.ndarray,
    nu_lo: float,
    nu_hi: float,
    q_hi: float,
    q_lo: float,
    r: float,
    d_lo: np.ndarray,
    d_hi: np.ndarray,
    maxiter: int = SUB_MAXITER,
    gtol: float = SUB_GTOL,
) -> tuple[np.ndarray, float]:
    """The SCP subproblem of one zone, by projected Newton (Bertsekas) with an Armijo search:

    min_d Σ_k Q_hi·max(0, θ_k + (g·d)_k − ν_hi)² + Q_lo·max(0, ν_lo − θ_k − (g·d)_k)² + r·Σ_j d_j
    over d_lo ≤ d ≤ d_hi — a convex piecewise quadratic; the Newton matrix is the generalised
    Hessian 2·gᵀ·diag(Q on the active hinges)·g on the free variables.

    Args:
        theta: θ_k at d = 0, ``[H]``.
        g: Jacobian ``[H, F]``.
        nu_lo: ν_lo.
        nu_hi: ν_hi.
        q_hi: Q_hi.
        q_lo: Q_lo.
        r: cost per unit of d (R_u/1000 for d in mm).
        d_lo: lower bounds ``[F]`` (≤ 0).
        d_hi: upper bounds ``[F]`` (≥ 0).
        maxiter: Newton iterations at most.
        gtol: projected-gradient tolerance (cost per unit of d).

    Returns:
        (d ``[F]``, the objective at d).

    Examples:
        >>> d, f = hinge_box_qp(np.array([0.18]), np.array([[0.002]]), 0.2, 0.28, 1e6, 1e6, 9.0,
        ...                     np.array([-5.0]), np.array([30.0]))
        >>> round(float(d[0]), 4)  # 2·1e6·(0.02 − 0.002·d)·0.002 = 9
        8.875
    """
    args = (theta, g, nu_lo, nu_hi, q_hi, q_lo, r)
    d = np.zeros(g.shape[1])
    f_cur = hinge_cost(d, *args)
    for _ in range(maxiter):
        tl = theta + g @ d
        over, under = np.maximum(tl - nu_hi, 0.0), np.maximum(nu_lo - tl, 0.0)
        grad = g.T @ (2.0 * q_hi * over - 2.0 * q_lo * under) + r
        pg = np.abs(d - np.clip(d - grad, d_lo, d_hi)).max()
        if pg <= gtol:
            break
        w = 2.0 * q_hi * (tl > nu_hi) + 2.0 * q_lo * (tl < nu_lo)
        hess = g.T @ (w[:, None] * g)
        eps = min(1e-8, pg)
        active = ((d <= d_lo + eps) & (grad > 0)) | ((d >= d_hi - eps) & (grad < 0))
        free = ~active
        p = np.where(active, -grad, 0.0)
        if free.any():
            hf = hess[np.ix_(free, free)]
            reg = 1e-10 * float(np.trace(hf)) / int(free.sum()) + 1e-14
            p[free] = -np.linalg.solve(hf + reg * np.eye(int(free.sum())), grad[free])
        alpha, d_new, f_new = 1.0, d, f_cur
        # A step of at most 1e-12 ends the iteration below without being taken, so the search
        # stops where no longer step is left to try (before, it halved on to α = 1e-30).
        p_max = float(np.abs(p).max())
        rejected = None
        while alpha > 1e-30 and alpha * p_max > 1e-12:
            d_try = np.clip(d + alpha * p, d_lo, d_hi)
            # Where the curvature vanishes p is huge and many halvings clip to the same point:
            # the test of a point already rejected would reject it again.
            if rejected is None or not np.array_equal(d_try, rejected):
                f_try = hinge_cost(d_try, *args)
                if f_try <= f_cur + 1e-4 * float(grad @ (d_try - d)):
                    d_new, f_new = d_try, f_try
                    break
                rejected = d_try
            alpha *= 0.5
        if np.abs(d_new - d).max() <= 1e-12:
            break
        d, f_cur = d_new, f_new
    return d, f_cur
