"""The point-wise kernels of one Newton iteration of :class:`~scmarl.physics.solver.RichardsSolver`,
pure tensor functions that ``SolverConfig(compile=True)`` fuses with ``torch.compile``:

* :func:`pointwise_core`: the node-wise constitutive values (Se, K, dθ/dh, dK/dh, θ, uptake);
* :func:`assembly_core`: the residual and its tridiagonal Jacobian;
* :func:`damped_update`: one damped, trust-region-limited Newton update.

The compiled CPU integrator (:mod:`scmarl.physics.column_integrator`) mirrors them column by
column.
"""

from __future__ import annotations

import torch

from scmarl.physics.hydraulics import hydraulic_functions
from scmarl.physics.uptake import StressParameters, stress_factor_and_slope

#: Largest head change of one Newton iteration: max(ABS, REL·|h|) [m].
NEWTON_STEP_ABS = 0.5
NEWTON_STEP_REL = 0.5
#: Smallest Newton damping factor; below it the trial step is taken regardless.
DAMPING_FLOOR = 1.0 / 64
#: Safety bounds on Newton iterates [m] (an iterate outside is clipped; a converged head outside
#: them is reported as a failure, never returned).
HEAD_ITERATE_BOUNDS = (-1.0e4, 10.0)


def damped_update(h, dh, h_acc, dh_acc, norm, norm_acc, lam, conv):
    """One damped, trust-region-limited Newton update (pure tensors, compilable).

    A trial point whose residual norm did not decrease is pulled back halfway towards the last
    accepted point (per column); with the trust region on the head change this keeps Newton
    from cycling near saturation or overshooting into dry soil.
    """
    accept = conv | (norm < norm_acc) | (lam < DAMPING_FLOOR) | ~torch.isfinite(norm_acc)
    limit = torch.clamp(NEWTON_STEP_REL * h.abs(), min=NEWTON_STEP_ABS)
    dh = torch.maximum(torch.minimum(dh, limit), -limit)
    acc = accept.unsqueeze(0)
    h_acc = torch.where(acc, h, h_acc)
    dh_acc = torch.where(acc, dh, dh_acc)
    norm_acc = torch.where(accept, norm, norm_acc)
    lam = torch.where(accept, torch.ones_like(lam), 0.5 * lam)
    h_try = torch.clamp(h_acc - lam * dh_acc, HEAD_ITERATE_BOUNDS[0], HEAD_ITERATE_BOUNDS[1])
    h = torch.where(conv.unsqueeze(0), h, h_try)
    return h, h_acc, dh_acc, norm_acc, lam


def pointwise_core(h, soil, stress, band, tp, weights, jacobian: bool):
    """Node-wise constitutive values at ``h``: Se, K, dθ/dh, dK/dh, θ, uptake, d(uptake)/dh.

    Kept apart from :func:`assembly_core` so that ``torch.compile`` fuses each into its own
    loops instead of recomputing the transcendental terms for every shifted use of them.
    """
    theta_r, theta_s, alpha, n, ks, l, _ = soil
    if jacobian:
        se, k, dth, dk = hydraulic_functions(h, ks, alpha, n, l, theta_r, theta_s, band=band)
    else:
        se, k = hydraulic_functions(h, ks, alpha, n, l, derivatives=False, band=band)
        dth = dk = None
    theta = theta_r + (theta_s - theta_r) * se
    rho, drho = stress_factor_and_slope(theta, StressParameters(*stress))
    tpw = tp * weights
    duptake = None if dth is None else drho * dth * tpw
    return se, k, dth, dk, theta, rho * tpw, duptake


def assembly_core(
    h,
    h_old,
    theta_old,
    ss_coef,
    dt,
    q_pot,
    flux_top,
    top_h,
    bot_h,
    vol,
    dz: float,
    k,
    dth,
    dk,
    theta,
    uptake,
    duptake,
    jacobian: bool,
):
    """Residual F [N, c] (m/day) from the node values and, if asked, the tridiagonal Jacobian
    (lower, diag, upper) with the scaled residual's max and Euclidean norm per column.

    ``top_h``/``bot_h`` hold a Dirichlet head per column or NaN (flux / free drainage).
    """
    st = vol * (theta - theta_old + ss_coef * (h - h_old)) / dt
    kf = 0.5 * (k[:-1] + k[1:])
    one_m_g = 1.0 - (h[1:] - h[:-1]) / dz
    q = kf * one_m_g  # [N-1, c] downward internode fluxes
    inflow = torch.cat([(flux_top.to(h.dtype) * q_pot).unsqueeze(0), q], 0)
    outflow = torch.cat([q, k[-1:]], 0)
    res = st + uptake + outflow - inflow
    fix_top, fix_bot = ~torch.isnan(top_h), ~torch.isnan(bot_h)
    res = torch.cat(
        [
            torch.where(fix_top, h[0] - top_h, res[0])[None],
            res[1:-1],
            torch.where(fix_bot, h[-1] - bot_h, res[-1])[None],
        ],
        0,
    )
    if not jacobian:
        return (res,)
    dq_dh_up = 0.5 * dk[:-1] * one_m_g + kf / dz  # d q_{j+1/2} / d h_j
    dq_dh_dn = 0.5 * dk[1:] * one_m_g - kf / dz  # d q_{j+1/2} / d h_{j+1}
    diag = vol * (dth + ss_coef) / dt + duptake
    zero = torch.zeros_like(h[:1])
    diag = diag + torch.cat([dq_dh_up, dk[-1:]], 0) - torch.cat([zero, dq_dh_dn], 0)
    one = torch.ones_like(diag[0])
    diag = torch.cat(
        [
            torch.where(fix_top, one, diag[0])[None],
            diag[1:-1],
            torch.where(fix_bot, one, diag[-1])[None],
        ],
        0,
    )
    upper = torch.cat([torch.where(fix_top, zero[0], dq_dh_dn[0])[None], dq_dh_dn[1:], zero], 0)
    lower = torch.cat([zero, -dq_dh_up[:-1], torch.where(fix_bot, zero[0], -dq_dh_up[-1])[None]], 0)
    scaled = res.abs() * dt / vol
    res_norm = (scaled * scaled).sum(0).sqrt()
    return res, lower, diag, upper, scaled.amax(0), res_norm
