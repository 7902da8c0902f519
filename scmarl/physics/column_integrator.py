"""Compiled (numba) CPU integrator of one solver day, column by column.

:class:`~scmarl.physics.solver.RichardsSolver` runs the same scheme in two places: as batched
torch tensor code (any device, the reference implementation) and, on the CPU, through this
module, which integrates each column with plain loops compiled by numba. The arithmetic is the
torch code's, step for step: the van Genuchten–Mualem closed forms in log space with the C¹
saturation band, the mixed-form backward-Euler residual and its tridiagonal Jacobian, the damped,
trust-region-limited Newton iteration with the "check before assembling" shortcut, the top
boundary switching (flux → h = 0 with runoff, flux → h = h_crit), per-step fluxes, and both time
controls of :class:`~scmarl.physics.solver.SolverConfig` (fixed steps with halving on failure, and
the error-controlled adaptive steps). The torch and compiled results agree to round-off (see
``tests/test_solver_backends.py``).

Why a second implementation: at the training batch (B = 192 columns) the torch code is bound by
kernel launches (about 100 small kernels per Newton iteration), not by arithmetic; a compiled
loop over 21 nodes has no launches at all. The numerics are written once, in the torch code's
order; this module mirrors them and is tested against them.

With ``SolverConfig(hydraulics="tabulated")`` (the default) Se and K come from per-soil cubic
tables instead of the closed forms (:func:`build_table`; docs/physics.md, "Tabulated hydraulic
functions"); with ``"closed_form"`` the results are the torch code's to round-off.

Everything here works on float64 arrays (float32 inputs are converted by the caller, which then
uses the float32 Newton tolerance).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

_FLUX, _SATURATED, _DRY, _NO_EVAPORATION = 0, 1, 2, 3

# Status codes per column.
STATUS_OK = 0
STATUS_TOO_MANY_HALVINGS = 1
STATUS_RECORDS_FULL = 3

_JIT = dict(cache=True, fastmath=False, error_model="numpy")


#: Below this p = (α|h|)ⁿ the Mualem factor 1 − (p/(1+p))^m is computed as 1 − x^(n−1)·Se,
#: which needs no transcendental function of its own; its relative error, ~eps·p/m, stays
#: below 1e-10 there. Above it (very dry soil) the cancellation-free form of the torch code.
CHEAP_MUALEM_MAX_P = 1.0e5
#: From this p on, log1p(p) is computed as log(1 + p) (relative difference below 1e-15).
LOG1P_AS_LOG_MIN_P = 1.0


@numba.njit(inline="always", **_JIT)
def _mualem(x, p, log1p_p, se, ks, n, m, l, derivatives):
    """Mualem K, dK/dx and dSe/dx at x = α|h| > 0 (the torch code's hydraulics._mualem, with
    fewer transcendental functions and divisions: see CHEAP_MUALEM_MAX_P)."""
    inv_x = 1.0 / x
    p_over_x = p * inv_x
    if p < CHEAP_MUALEM_MAX_P:
        f = 1.0 - p_over_x * se
    else:
        f = -math.expm1(-m * math.log1p(1.0 / p))
    se_l = math.sqrt(se) if l == 0.5 else math.exp(-l * m * log1p_p)
    k = ks * se_l * f * f
    if not derivatives:
        return k, 0.0, 0.0
    # dSe/dx = −m n Se x^(n−1)/(1+p);  df/dx = dSe/dx / x;  d(Se^l)/dx = l Se^l (dSe/dx)/Se.
    dlogse_dx = -m * n * p_over_x / (1.0 + p)
    dse_dx = dlogse_dx * se
    dk_dx = ks * se_l * f * (l * f * dlogse_dx + 2.0 * dse_dx * inv_x)
    return k, dk_dx, dse_dx


@numba.njit(**_JIT)
def saturation_band_values(ks, n, l, xb):
    """K and dK/dx at the band edge x = xb (mirrors hydraulics.saturation_band)."""
    m = 1.0 - 1.0 / n
    pb = math.exp(n * math.log(xb))
    log1p_pb = math.log1p(pb)
    k, dk_dx, _ = _mualem(xb, pb, log1p_pb, math.exp(-m * log1p_pb), ks, n, m, l, True)
    return k, dk_dx


#: Per-column constants of :func:`_node_values`, computed once per column (``pc`` rows).
_PC_TR, _PC_TS, _PC_ALPHA, _PC_N, _PC_KS, _PC_L, _PC_SS, _PC_M, _PC_SPAN = range(9)
_PC_WP, _PC_LO, _PC_HI, _PC_AN, _PC_DRY, _PC_WET, _PC_KB, _PC_DKB, _PC_XB, _PC_MN = range(9, 19)
_PC_INV_XB, _PC_TAB_BASE, _PC_TAB_N = 19, 20, 21
_PC_SIZE = 22


# --- Tabulated hydraulic functions (SolverConfig(hydraulics="tabulated"), docs/physics.md) ---
#
# Se(x) and K(x), x = α|h|, are stored per soil as one cubic per interval on a grid that is
# uniform within each binary octave of x: TABLE_BITS bits of mantissa, i.e. 2**TABLE_BITS
# intervals per doubling of x. The interval of x and the position t ∈ [0, 1) in it are bit
# fields of x's IEEE-754 representation (exponent and leading mantissa bits; the remaining
# mantissa bits), so a look-up needs no logarithm and no division: one load of 8 doubles and
# two cubics in Horner form. The cubics are the Hermite interpolants of the closed forms' values
# and x-derivatives at the interval's ends, so Se and K are C¹ and the Newton Jacobian is the
# exact derivative of what is evaluated. Below the saturation band edge x_b and above the
# table's end the closed forms are used.

#: Mantissa bits that index the table: 2**TABLE_BITS intervals per octave of x.
TABLE_BITS = 7
_TABLE_SHIFT = 52 - TABLE_BITS
_TABLE_MASK = (1 << _TABLE_SHIFT) - 1
_TABLE_T_SCALE = 2.0**-_TABLE_SHIFT
#: Doubles per table row: the cubic coefficients (t⁰…t³) of Se, then of K.
TABLE_ROW = 8


@intrinsic
def _float_bits(typingctx, x):
    """The IEEE-754 bits of a float64 as an int64 (a bit cast, no conversion)."""
    if x != types.float64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _bits_float(typingctx, b):
    """The float64 whose IEEE-754 bits are the int64 ``b`` (inverse of _float_bits)."""
    if b != types.int64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


@numba.njit(**_JIT)
def build_table(alpha, n, ks, l, x_lo, x_hi):
    """The cubic table of Se and K of one soil over x = α|h| ∈ [x_lo, x_hi] (x_lo > 0).

    Returns (table [I, TABLE_ROW], base): row i covers the x whose bits shifted right by
    ``52 − TABLE_BITS`` equal ``base + i``.
    """
    m = 1.0 - 1.0 / n
    base = _float_bits(x_lo) >> _TABLE_SHIFT
    top = _float_bits(x_hi) >> _TABLE_SHIFT
    n_int = top - base + 1
    tab = np.empty((n_int, TABLE_ROW))
    vals = np.empty((n_int + 1, 5))
    for i in range(n_int + 1):
        x = _bits_float((base + i) << _TABLE_SHIFT)
        p = math.exp(n * math.log(x))
        log1p_p = math.log(1.0 + p) if p >= LOG1P_AS_LOG_MIN_P else math.log1p(p)
        se = math.exp(-m * log1p_p)
        k, dk_dx, dse_dx = _mualem(x, p, log1p_p, se, ks, n, m, l, True)
        vals[i, 0] = x
        vals[i, 1] = se
        vals[i, 2] = dse_dx
        vals[i, 3] = k
        vals[i, 4] = dk_dx
    for i in range(n_int):
        dx = vals[i + 1, 0] - vals[i, 0]
        for f in range(2):
            f0, f1 = vals[i, 1 + 2 * f], vals[i + 1, 1 + 2 * f]
            g0, g1 = vals[i, 2 + 2 * f] * dx, vals[i + 1, 2 + 2 * f] * dx
            tab[i, 4 * f] = f0
            tab[i, 4 * f + 1] = g0
            tab[i, 4 * f + 2] = 3.0 * (f1 - f0) - 2.0 * g0 - g1
            tab[i, 4 * f + 3] = 2.0 * (f0 - f1) + g0 + g1
    return tab, base


@numba.njit(inline="always", **_JIT)
def _table_lookup(tab, i, b):
    """Se, K, dSe/dx, dK/dx from row ``i`` of ``tab``, the row holding x (``b`` = x's bits)."""
    t = (b & _TABLE_MASK) * _TABLE_T_SCALE
    # 1/Δx of the row: Δx = 2**(e − TABLE_BITS) for x's binary exponent e.
    inv_dx = _bits_float((2046 + TABLE_BITS - (b >> 52)) << 52)
    # Scalar reads (a row view would be a reference-counted array object per node).
    r0, r1, r2, r3 = tab[i, 0], tab[i, 1], tab[i, 2], tab[i, 3]
    se = ((r3 * t + r2) * t + r1) * t + r0
    dse = ((3.0 * r3 * t + 2.0 * r2) * t + r1) * inv_dx
    q0, q1, q2, q3 = tab[i, 4], tab[i, 5], tab[i, 6], tab[i, 7]
    k = ((q3 * t + q2) * t + q1) * t + q0
    dk = ((3.0 * q3 * t + 2.0 * q2) * t + q1) * inv_dx
    return se, k, dse, dk


@numba.njit(**_JIT)
def column_constants(soil, stress, band, xb, pc):
    """Fill ``pc`` with the constants of one column (soil [7], stress [4], band [2])."""
    for i in range(7):
        pc[i] = soil[i]
    n = soil[3]
    m = 1.0 - 1.0 / n
    pc[_PC_M] = m
    pc[_PC_SPAN] = soil[1] - soil[0]
    for i in range(4):
        pc[_PC_WP + i] = stress[i]
    pc[_PC_DRY] = 1.0 / (stress[1] - stress[0])
    pc[_PC_WET] = -1.0 / (stress[3] - stress[2])
    pc[_PC_KB] = band[0]
    pc[_PC_DKB] = band[1]
    pc[_PC_XB] = xb
    pc[_PC_INV_XB] = 1.0 / xb
    pc[_PC_MN] = m * n
    pc[_PC_TAB_BASE] = 0.0
    pc[_PC_TAB_N] = 0.0


@numba.njit(inline="always", **_JIT)
def _pc_values(pc):
    """The column constants as a tuple: register values, which the stores of a node loop
    cannot alias (read from the array, they would be reloaded for every node)."""
    return (
        pc[0], pc[1], pc[2], pc[3], pc[4], pc[5], pc[6], pc[7], pc[8], pc[9], pc[10], pc[11],
        pc[12], pc[13], pc[14], pc[15], pc[16], pc[17], pc[18], pc[19], pc[20], pc[21],
    )  # fmt: skip


@numba.njit(inline="always", **_JIT)
def _stress_values(se, k, dse_dx, dk_dx, x, pc, tpw, jac):
    """θ, dθ/dh, dK/dh and the uptake terms from Se, K and their x-derivatives."""
    alpha = pc[_PC_ALPHA]
    theta = pc[_PC_TR] + pc[_PC_SPAN] * se
    # Stress factor ρ(θ) and its slope (mirrors uptake.stress_factor_and_slope).
    wp, lo, hi, an = pc[_PC_WP], pc[_PC_LO], pc[_PC_HI], pc[_PC_AN]
    dry_slope, wet_slope = pc[_PC_DRY], pc[_PC_WET]
    if theta < lo:
        rho = max((theta - wp) * dry_slope, 0.0)
    elif theta > hi:
        rho = max((an - theta) * (-wet_slope), 0.0)
    else:
        rho = 1.0
    if not jac:
        return se, k, 0.0, 0.0, theta, rho * tpw, 0.0
    dth = -pc[_PC_SPAN] * alpha * dse_dx
    dk = -alpha * dk_dx if x > 0.0 else 0.0
    if theta < lo and theta > wp:
        slope = dry_slope
    elif theta > hi and theta < an:
        slope = wet_slope
    else:
        slope = 0.0
    return se, k, dth, dk, theta, rho * tpw, slope * dth * tpw


@numba.njit(inline="always", **_JIT)
def _node_values(h, pc, tab, tpw, jac):
    """Se, K, dθ/dh, dK/dh, θ, uptake, d(uptake)/dh at one node (mirrors kernels.pointwise_core;
    Se and K from the rows ``tab`` where ``pc`` says the column has a table)."""
    alpha, n, ks, l, m = pc[_PC_ALPHA], pc[_PC_N], pc[_PC_KS], pc[_PC_L], pc[_PC_M]
    xb, inv_xb = pc[_PC_XB], pc[_PC_INV_XB]
    x = alpha * max(-h, 0.0)
    if x >= xb and pc[_PC_TAB_N] > 0.0:
        b = _float_bits(x)
        i = (b >> _TABLE_SHIFT) - int(pc[_PC_TAB_BASE])
        if i < int(pc[_PC_TAB_N]):
            se, k, dse_dx, dk_dx = _table_lookup(tab, i, b)
            return _stress_values(se, k, dse_dx, dk_dx, x, pc, tpw, jac)
    if x > 0.0:
        p = math.exp(n * math.log(x))
        # log(1 + p) is as accurate as log1p(p) once p is not small, and about twice as fast.
        log1p_p = math.log(1.0 + p) if p >= LOG1P_AS_LOG_MIN_P else math.log1p(p)
        se = math.exp(-m * log1p_p)
        k, dk_dx, dse_dx = _mualem(x, p, log1p_p, se, ks, n, m, l, jac)
    else:
        se = 1.0
        k = ks
        dk_dx = 0.0
        dse_dx = 0.0
    s = x * inv_xb
    if s < 1.0:
        kb, dkb = pc[_PC_KB], pc[_PC_DKB]
        s2 = s * s
        s3 = s2 * s
        k = (2 * s3 - 3 * s2 + 1) * ks + (3 * s2 - 2 * s3) * kb + (s3 - s2) * xb * dkb
        if jac:
            dk_dx = ((6 * s2 - 6 * s) * (ks - kb) + (3 * s2 - 2 * s) * xb * dkb) * inv_xb
    return _stress_values(se, k, dse_dx, dk_dx, x, pc, tpw, jac)


@numba.njit(**_JIT)
def _evaluate(
    h, h_old, theta_old, ss_coef, dt, q_pot, flux_top, top_h, bot_h, pc, tab, w, tp, vols, dz, jac,
    res, lower, diag, upper, se_o, k_o, theta_o, upt_o, dth_w, dk_w, dup_w,
):  # fmt: skip
    """Residual (and tridiagonal Jacobian) of one column at ``h`` (mirrors kernels.assembly_core).

    Returns (res_max, res_norm) of the scaled residual |F|·dt/V when ``jac``, else (res_max, 0).
    """
    nn = h.shape[0]
    vol, inv_vol = vols[0], vols[1]
    pcv = _pc_values(pc)
    for j in range(nn):
        se, k, dth, dk, th, up, dup = _node_values(h[j], pcv, tab, tp * w[j], jac)
        se_o[j] = se
        k_o[j] = k
        theta_o[j] = th
        upt_o[j] = up
        dth_w[j] = dth
        dk_w[j] = dk
        dup_w[j] = dup
    fix_top = not math.isnan(top_h)
    fix_bot = not math.isnan(bot_h)
    res_max = 0.0
    res_sq = 0.0
    q_prev = q_pot if flux_top else 0.0  # inflow of node 0
    inv_dz = 1.0 / dz
    inv_dt = 1.0 / dt
    d_prev = 0.0  # d q_{j−1/2} / d h_j of the internode above
    for j in range(nn):
        st = vol[j] * (theta_o[j] - theta_old[j] + ss_coef[j] * (h[j] - h_old[j])) * inv_dt
        if j < nn - 1:
            kf = 0.5 * (k_o[j] + k_o[j + 1])
            g = 1.0 - (h[j + 1] - h[j]) * inv_dz
            q = kf * g
        else:
            q = k_o[j]
        r = st + upt_o[j] + q - q_prev
        if j == 0 and fix_top:
            r = h[0] - top_h
        if j == nn - 1 and fix_bot:
            r = h[j] - bot_h
        res[j] = r
        q_prev = q
        a = abs(r) * dt * inv_vol[j]
        if a > res_max or math.isnan(a):
            res_max = a
        res_sq += a * a
        if jac:
            d = vol[j] * (dth_w[j] + ss_coef[j]) * inv_dt + dup_w[j] - d_prev
            if j < nn - 1:
                dq_up = 0.5 * dk_w[j] * g + kf * inv_dz
                dq_dn = 0.5 * dk_w[j + 1] * g - kf * inv_dz
                d += dq_up
                upper[j] = dq_dn
                lower[j + 1] = -dq_up
                d_prev = dq_dn
            else:
                d += dk_w[j]
                upper[j] = 0.0
            diag[j] = d
    if not jac:
        return res_max, 0.0
    lower[0] = 0.0
    if fix_top:
        diag[0] = 1.0
        upper[0] = 0.0
    if fix_bot:
        diag[nn - 1] = 1.0
        lower[nn - 1] = 0.0
    return res_max, math.sqrt(res_sq)


@numba.njit(**_JIT)
def _thomas(lower, diag, upper, rhs, cp, dp, x):
    nn = diag.shape[0]
    cp[0] = upper[0] / diag[0]
    dp[0] = rhs[0] / diag[0]
    for i in range(1, nn):
        denom = diag[i] - lower[i] * cp[i - 1]
        cp[i] = upper[i] / denom
        dp[i] = (rhs[i] - lower[i] * dp[i - 1]) / denom
    x[nn - 1] = dp[nn - 1]
    for i in range(nn - 2, -1, -1):
        x[i] = dp[i] - cp[i] * x[i + 1]


@numba.njit(**_JIT)
def _dirichlet(mode, top_fixed_head, bottom_head, h_crit):
    top = math.nan
    if mode == _SATURATED:
        top = 0.0
    elif mode == _DRY:
        top = h_crit
    if not math.isnan(top_fixed_head):
        top = top_fixed_head
    return top, bottom_head


@numba.njit(**_JIT)
def _newton(
    h_old, theta_old, ss_coef, guess, dt, q_pot, ep, mode, auto, top_fixed, bot_head, pc, tab, w,
    tp, vols, dz, cfg, h, wk,
):  # fmt: skip
    """Damped Newton iteration of one column (mirrors RichardsSolver._newton).

    Writes the iterate into ``h`` and the evaluation at it into the work rows; returns
    (converged, mode, linear solves).
    """
    nn = h.shape[0]
    tol, h_crit, max_iter = cfg[0], cfg[1], int(cfg[2])
    step_abs, step_rel, predict, floor = cfg[3], cfg[4], cfg[5], cfg[6]
    lo_b, hi_b = cfg[7], cfg[8]
    res, lower, diag, upper = wk[0], wk[1], wk[2], wk[3]
    se_o, k_o, th_o, up_o = wk[4], wk[5], wk[6], wk[7]
    dth_w, dk_w, dup_w = wk[8], wk[9], wk[10]
    cp, dp, dh = wk[11], wk[12], wk[13]
    h_acc, dh_acc = wk[14], wk[15]
    for j in range(nn):
        h[j] = guess[j]
    top_h, bot_h = _dirichlet(mode, top_fixed, bot_head, h_crit)
    if not math.isnan(top_h):
        h[0] = top_h
    if not math.isnan(bot_h):
        h[nn - 1] = bot_h
    conv = False
    for j in range(nn):
        h_acc[j] = h[j]
        dh_acc[j] = 0.0
    norm_acc = math.inf
    lam = 1.0
    have_res = False
    res_max = math.inf
    solves = 0
    for _ in range(max_iter):
        top_h, bot_h = _dirichlet(mode, top_fixed, bot_head, h_crit)
        flux_top = mode == _FLUX or mode == _NO_EVAPORATION
        q_in = q_pot + ep if mode == _NO_EVAPORATION else q_pot
        if have_res and res_max <= predict * math.sqrt(tol):
            rm, _n = _evaluate(
                h, h_old, theta_old, ss_coef, dt, q_in, flux_top, top_h, bot_h, pc, tab, w, tp,
                vols, dz, False, res, lower, diag, upper, se_o, k_o, th_o, up_o, dth_w, dk_w, dup_w,
            )  # fmt: skip
            if rm <= tol:
                conv = True
                break
        res_max, res_norm = _evaluate(
            h, h_old, theta_old, ss_coef, dt, q_in, flux_top, top_h, bot_h, pc, tab, w, tp, vols,
            dz, True, res, lower, diag, upper, se_o, k_o, th_o, up_o, dth_w, dk_w, dup_w,
        )  # fmt: skip
        have_res = True
        if res_max <= tol:
            conv = True
            break
        _thomas(lower, diag, upper, res, cp, dp, dh)
        solves += 1
        # Damped, trust-region-limited update (mirrors _damped_update).
        accept = (res_norm < norm_acc) or (lam < floor) or not math.isfinite(norm_acc)
        if accept:
            for j in range(nn):
                lim = max(step_rel * abs(h[j]), step_abs)
                v = min(max(dh[j], -lim), lim)
                h_acc[j] = h[j]
                dh_acc[j] = v
            norm_acc = res_norm
            lam = 1.0
        else:
            lam = 0.5 * lam
        for j in range(nn):
            h[j] = min(max(h_acc[j] - lam * dh_acc[j], lo_b), hi_b)
        if auto and mode == _FLUX:
            new = mode
            if h[0] > 0.0:
                new = _SATURATED
            elif h[0] < h_crit and ep > 0.0:
                new = _DRY
            if new != mode:
                mode = new
                top_h, bot_h = _dirichlet(mode, top_fixed, bot_head, h_crit)
                if not math.isnan(top_h):
                    h[0] = top_h
                if not math.isnan(bot_h):
                    h[nn - 1] = bot_h
                norm_acc = math.inf
    if conv:
        for j in range(nn):
            if not math.isfinite(h[j]):
                conv = False
    return conv, mode, solves


@numba.njit(**_JIT)
def _step_fluxes(
    h, h_old, theta_old, ss_coef, dt, supply_rate, ep, mode, top_fixed, bot_head, vols, dz,
    k_o, th_o, up_o, out,
):  # fmt: skip
    """Integrated fluxes of one step [m] in WaterBalance order (mirrors _step_fluxes)."""
    nn = h.shape[0]
    vol = vols[0]
    storage = 0.0
    transp = 0.0
    last_storage = 0.0
    for j in range(nn):
        s = vol[j] * (th_o[j] - theta_old[j] + ss_coef[j] * (h[j] - h_old[j]))
        storage += s
        transp += up_o[j]
        last_storage = s
    transp *= dt
    st0 = 0.5 * dz * (th_o[0] - theta_old[0] + ss_coef[0] * (h[0] - h_old[0])) / dt
    q01 = 0.5 * (k_o[0] + k_o[1]) * (1.0 - (h[1] - h[0]) / dz)
    q_top = st0 + up_o[0] + q01
    fixed = not math.isnan(top_fixed)
    sat = mode == _SATURATED and not fixed
    dry = mode == _DRY and not fixed
    if fixed:
        infil = q_top
        evap = 0.0
    elif mode == _NO_EVAPORATION:
        infil = supply_rate
        evap = 0.0
    elif sat:
        infil = q_top + ep
        evap = ep
    elif dry:
        infil = supply_rate
        evap = supply_rate - q_top
    else:
        infil = supply_rate
        evap = ep
    runoff = supply_rate - infil if sat else 0.0
    drain = k_o[nn - 1]
    if not math.isnan(bot_head):
        q_in = 0.5 * (k_o[nn - 2] + k_o[nn - 1]) * (1.0 - (h[nn - 1] - h[nn - 2]) / dz)
        drain = q_in - last_storage / dt - up_o[nn - 1]
    infil *= dt
    evap *= dt
    runoff *= dt
    drain *= dt
    out[0] = infil
    out[1] = runoff
    out[2] = evap
    out[3] = transp
    out[4] = drain
    out[5] = storage
    out[6] = infil - evap - transp - drain - storage


@numba.njit(**_JIT)
def _solve_step(
    h_old, theta_old, se_old, guess, dt, supply_rate, ep, top_fixed, bot_head, pc, tab, w, tp, vols,
    dz, cfg, max_switches, mode_in, h, wk, fluxes,
):  # fmt: skip
    """One implicit step with top-boundary switching (mirrors RichardsSolver._solve_step).

    Returns (ok, mode, linear solves); ``h`` holds the new heads and the work rows the
    evaluation at them, ``fluxes`` the step's fluxes.
    """
    nn = h.shape[0]
    h_crit, lo_b, hi_b = cfg[1], cfg[7], cfg[8]
    ss_coef = wk[16]
    for j in range(nn):
        ss_coef[j] = pc[_PC_SS] * se_old[j]
    q_pot = supply_rate - ep
    free = math.isnan(top_fixed)
    mode = mode_in if free else _FLUX
    auto = free
    g = wk[17]
    for j in range(nn):
        g[j] = guess[j]
    solves = 0
    ok = False
    for _ in range(max_switches):
        conv, mode, s = _newton(
            h_old, theta_old, ss_coef, g, dt, q_pot, ep, mode, auto, top_fixed, bot_head, pc, tab,
            w, tp, vols, dz, cfg, h, wk,
        )  # fmt: skip
        solves += s
        k_o, th_o, up_o = wk[5], wk[6], wk[7]
        st0 = 0.5 * dz * (th_o[0] - theta_old[0] + ss_coef[0] * (h[0] - h_old[0])) / dt
        q_top = st0 + up_o[0] + 0.5 * (k_o[0] + k_o[1]) * (1.0 - (h[1] - h[0]) / dz)
        new = mode
        if free:
            # The rules of solver._switched_top_mode.
            h0 = h[0]
            flux_like = mode == _FLUX or mode == _NO_EVAPORATION
            if flux_like and h0 > 0.0:
                new = _SATURATED
            elif mode == _FLUX and h0 < h_crit and ep > 0.0:
                new = _DRY
            elif mode == _SATURATED and q_top > q_pot:
                new = _FLUX
            elif mode == _DRY and q_top < q_pot:
                new = _FLUX
            elif mode == _DRY and q_top > supply_rate:
                new = _NO_EVAPORATION
            elif mode == _NO_EVAPORATION and h_crit < h0 <= 0.0 and ep > 0.0:
                new = _FLUX
        if not conv:
            new = mode
        settled = new == mode
        ok = conv and settled
        if settled or not conv:
            break
        if new == _FLUX:
            auto = False
        mode = new
        for j in range(nn):
            g[j] = h_old[j]
    for j in range(nn):
        v = h[j]
        if not (math.isfinite(v) and v > lo_b and v < hi_b):
            ok = False
    _step_fluxes(
        h, h_old, theta_old, ss_coef, dt, supply_rate, ep, mode, top_fixed, bot_head, vols, dz,
        wk[5], wk[6], wk[7], fluxes,
    )  # fmt: skip
    return ok, mode, solves


@numba.njit(**_JIT)
def _explicit_rate(
    h, theta, pc, tab, w, tp, q_pot, vols, dz, top_fixed, bot_head, h_crit, wk, rate,
):  # fmt: skip
    """dθ/dt of the semi-discrete equations at ``h`` in flux mode (0 on Dirichlet nodes)."""
    nn = h.shape[0]
    zero = wk[18]
    for j in range(nn):
        zero[j] = 0.0
    top_h, bot_h = _dirichlet(_FLUX, top_fixed, bot_head, h_crit)
    _evaluate(
        h, h, theta, zero, 1.0, q_pot, True, top_h, bot_h, pc, tab, w, tp, vols, dz, False, wk[0],
        wk[1], wk[2], wk[3], wk[4], wk[5], wk[6], wk[7], wk[8], wk[9], wk[10],
    )  # fmt: skip
    res = wk[0]
    for j in range(nn):
        rate[j] = -res[j] * vols[1][j]
    if not math.isnan(top_h):
        rate[0] = 0.0
    if not math.isnan(bot_h):
        rate[nn - 1] = 0.0


@numba.njit(**_JIT)
def _tangent_step(
    h_new, h_old, theta_old, ss_coef, dt, q_pot, ep, mode, top_fixed, bot_head, pc, tab, w, tp,
    vols, dz, h_crit, wk, phi, work,
):  # fmt: skip
    """Φ ← (∂h_new/∂h_old)·Φ for one accepted step: −J⁻¹·D·Φ by the implicit-function theorem,
    J = ∂F/∂h_new (the Newton Jacobian at the converged heads), D = ∂F/∂h_old (diagonal: h_old
    enters only the storage term). Overwrites the work rows 0–10."""
    nn = h_new.shape[0]
    vol = vols[0]
    top_h, bot_h = _dirichlet(mode, top_fixed, bot_head, h_crit)
    # D: dθ/dh and dSe/dh at h_old (one evaluation with derivatives).
    d = work[0]
    span = pc[_PC_SPAN]
    for j in range(nn):
        _, _, dth, _, _, _, _ = _node_values(h_old[j], pc, tab, 0.0, True)
        dse = dth / span
        d[j] = vol[j] / dt * (-dth + pc[_PC_SS] * dse * (h_new[j] - h_old[j]) - ss_coef[j])
    if not math.isnan(top_h):
        d[0] = 0.0
    if not math.isnan(bot_h):
        d[nn - 1] = 0.0
    _evaluate(
        h_new, h_old, theta_old, ss_coef, dt,
        q_pot + ep if mode == _NO_EVAPORATION else q_pot,
        mode == _FLUX or mode == _NO_EVAPORATION, top_h, bot_h, pc, tab, w, tp,
        vols, dz, True, wk[0], wk[1], wk[2], wk[3], wk[4], wk[5], wk[6], wk[7], wk[8], wk[9],
        wk[10],
    )  # fmt: skip
    lower, diag, upper = wk[1], wk[2], wk[3]
    # Thomas factorisation once, then one back-substitution per column of D·Φ.
    cp, inv_den = work[1], work[2]
    cp[0] = upper[0] / diag[0]
    inv_den[0] = 1.0 / diag[0]
    for i in range(1, nn):
        den = diag[i] - lower[i] * cp[i - 1]
        inv_den[i] = 1.0 / den
        cp[i] = upper[i] * inv_den[i]
    dp = work[3]
    for col in range(nn):
        dp[0] = d[0] * phi[0, col] * inv_den[0]
        for i in range(1, nn):
            dp[i] = (d[i] * phi[i, col] - lower[i] * dp[i - 1]) * inv_den[i]
        phi[nn - 1, col] = -dp[nn - 1]
        for i in range(nn - 2, -1, -1):
            dp[i] = dp[i] - cp[i] * dp[i + 1]
            phi[i, col] = -dp[i]


@numba.njit(**_JIT)
def uptake_feedback_rate(theta, pc, w, tp, vols):
    """Growth rate λ [1/day] of the root-uptake feedback of one column (mirrors
    RichardsSolver._uptake_feedback_rate): the largest Tp·w_j/(V_j·(θ_an − ν_hi)) over the
    nodes on the wet ramp of ρ(θ), ν_hi < θ_j < θ_an (0 where there are none)."""
    lam = 0.0
    hi, an = pc[_PC_HI], pc[_PC_AN]
    inv_vol = vols[1]
    for j in range(theta.shape[0]):
        if hi < theta[j] < an:
            v = tp * w[j] * inv_vol[j] / (an - hi)
            if v > lam:
                lam = v
    return lam


@numba.njit(**_JIT)
def _day_outputs(c_n, nn, rec_cap, jac_flags):
    """The output arrays of :func:`integrate_day` and whether any column wants a Jacobian."""
    cap = max(rec_cap, 1)
    want_jac = False
    for c in range(c_n):
        if jac_flags[c] != 0:
            want_jac = True
    out = (
        np.empty((c_n, nn)),
        np.zeros((7, c_n)),
        np.zeros(c_n, dtype=np.int64),
        np.zeros(c_n, dtype=np.int64),
        np.zeros(c_n, dtype=np.int64),
        np.zeros(c_n, dtype=np.int64),
        np.zeros((c_n, cap)),
        np.zeros((c_n, cap)),
        np.zeros((c_n, cap), dtype=np.int64),
        np.zeros((c_n, cap, nn)),
        np.zeros((c_n if want_jac else 1, nn, nn)),
    )
    return out, want_jac


@numba.njit(**_JIT)
def _column_scratch(nn):
    """One column's work arrays: the Newton rows, the tangent rows, the column constants, the
    step's fluxes and 11 node vectors."""
    return (
        np.zeros((19, nn)),
        np.zeros((4, nn)),
        np.empty(_PC_SIZE),
        np.empty(7),
        np.empty((11, nn)),
    )


@numba.njit(**_JIT)
def _integrate_column(
    c, h0, soil_all, stress_all, weights, tp_all, ep_all, supply_all, top_all, bottom_all,
    band_all, vols, dz, cfg, icfg, acfg, rec_cap, jac_flags, tables, table_info, table_of,
    want_jac, out, scr,
):  # fmt: skip
    """Column ``c`` of :func:`integrate_day` into the outputs ``out`` (:func:`_day_outputs`),
    with the work arrays ``scr`` (:func:`_column_scratch`; one set per thread)."""
    nn = h0.shape[1]
    xb = cfg[9]
    input_end = cfg[10]
    adaptive = icfg[0] == 1
    spd, max_halv, max_sw, ticks = icfg[1], icfg[2], icfg[3], icfg[4]
    max_up, iter_high = icfg[5], icfg[6]
    tol_e, grow_below, shrink_above, feedback_limit = acfg[0], acfg[1], acfg[2], acfg[3]
    end = spd * ticks
    # Grid points around the end of the rain/irrigation window: large steps stop there, so
    # the nominal step that straddles it is the same as in fixed stepping.
    w_lo = int(math.floor(input_end * spd + 1e-9)) * ticks
    w_hi = int(math.ceil(input_end * spd - 1e-9)) * ticks
    day_per_tick = 1.0 / (spd * ticks)
    h_out, sums, substeps, solves_out, status, n_rec, rec_dt, rec_share, rec_mode, rec_h, jac = out
    wk, tw, pc, fluxes, v = scr
    h, h_new, theta, se, rate_h, rate_h0 = v[0], v[1], v[2], v[3], v[4], v[5]
    rate_th, guess, h_old, th_old, se_old = v[6], v[7], v[8], v[9], v[10]
    soil = soil_all[c]
    stress = stress_all[c]
    w = weights[c]
    tp, ep, supply = tp_all[c], ep_all[c], supply_all[c]
    top_fixed, bot_head = top_all[c], bottom_all[c]
    column_constants(soil, stress, band_all[c], xb, pc)
    ti = table_of[c]
    tab = tables[max(ti, 0)]
    if ti >= 0:
        pc[_PC_TAB_BASE] = table_info[ti, 0]
        pc[_PC_TAB_N] = table_info[ti, 1]
    tr, ts, alpha, n = soil[0], soil[1], soil[2], soil[3]
    m = 1.0 - 1.0 / n
    for j in range(nn):
        h[j] = h0[c, j]
        if ti >= 0:
            # θ(h) of the table, so that the storage change of the day's first step is
            # measured with the same function as every other.
            se_j, _, _, _, th_j, _, _ = _node_values(h[j], pc, tab, 0.0, False)
            se[j] = se_j
            theta[j] = th_j
        else:
            x = alpha * max(-h[j], 0.0)
            p = math.exp(n * math.log(x)) if x > 0.0 else 0.0
            se[j] = math.exp(-m * math.log1p(p))
            theta[j] = tr + (ts - tr) * se[j]
        rate_h[j] = 0.0
        rate_h0[j] = 0.0
    # Rates of the last two accepted steps (n_rates of them valid) and their lengths.
    n_rates = 0
    dt1 = 1.0
    dt0 = 1.0
    t = 0
    level = 0
    top_mode = _FLUX
    tangent = jac_flags[c] != 0
    phi = jac[c] if want_jac else jac[0]
    if want_jac:  # identity where not wanted (never written where no column wants one)
        for i in range(nn):
            for j in range(nn):
                phi[i, j] = 1.0 if i == j else 0.0
    if adaptive:
        q_pot0 = supply / input_end - ep
        _explicit_rate(
            h, theta, pc, tab, w, tp, q_pot0, vols, dz, top_fixed, bot_head, cfg[1], wk,
            rate_th,
        )  # fmt: skip
    while t < end:
        if adaptive and level < 0 and feedback_limit > 0.0:
            # A long step may not let the uptake feedback grow by more than the limit.
            lam = uptake_feedback_rate(theta, pc, w, tp, vols)
            while level < 0 and (ticks << (-level)) * day_per_tick * lam > feedback_limit:
                level += 1
        if level >= 0:
            dt_ticks = ticks >> level
        else:
            dt_ticks = ticks << (-level)
        clipped = False
        if level < 0:
            stop = end
            if t < w_lo:
                stop = w_lo
            elif t < w_hi:
                stop = w_hi
            if t + dt_ticks > stop:
                dt_ticks = stop - t
                clipped = True
        t_start = t * day_per_tick
        dt = dt_ticks * day_per_tick
        overlap = max(min(t_start + dt, input_end) - t_start, 0.0)
        share = overlap / (dt * input_end)
        supply_rate = supply * share
        # Newton's first iterate: quadratic extrapolation of the last two steps (linear
        # after one, h_old after none).
        curv_w = 0.0
        if n_rates >= 2:
            curv_w = dt * 0.5 * (dt1 + dt) / (0.5 * (dt1 + dt0))
        for j in range(nn):
            h_old[j] = h[j]
            th_old[j] = theta[j]
            se_old[j] = se[j]
            guess[j] = h[j] + rate_h[j] * dt + curv_w * (rate_h[j] - rate_h0[j])
        ok, new_mode, s = _solve_step(
            h_old, th_old, se_old, guess, dt, supply_rate, ep, top_fixed, bot_head, pc, tab, w,
            tp, vols, dz, cfg, max_sw, top_mode, h_new, wk, fluxes,
        )  # fmt: skip
        solves_out[c] += s
        if not ok:
            # Newton failed: halve the step (below the nominal one if need be).
            level += 1
            if level > max_halv:
                status[c] = STATUS_TOO_MANY_HALVINGS
                break
            for j in range(nn):
                rate_h[j] = 0.0
            n_rates = 0
            continue
        err = 0.0
        if adaptive:
            th_new = wk[6]
            for j in range(nn):
                e = 0.5 * abs(th_new[j] - th_old[j] - dt * rate_th[j])
                if e > err:
                    err = e
            if level < 0 and err > tol_e:
                level += 1  # a step longer than the nominal one is too inaccurate: redo
                continue
        t += dt_ticks
        if level > 0:
            # Step back up when the next, doubled step stays aligned.
            if t % (2 * dt_ticks) == 0:
                level -= 1
        elif adaptive and not clipped:
            if err <= grow_below * tol_e and s < iter_high and level > -max_up:
                if t % ticks == 0:
                    level -= 1
            elif level < 0 and (err > shrink_above * tol_e or s >= iter_high):
                level += 1
        # Accepted step.
        se_n, th_n = wk[4], wk[6]
        for j in range(nn):
            rate_h0[j] = rate_h[j]
            rate_h[j] = (h_new[j] - h_old[j]) / dt
            rate_th[j] = (th_n[j] - th_old[j]) / dt
            h[j] = h_new[j]
            theta[j] = th_n[j]
            se[j] = se_n[j]
        for i in range(7):
            sums[i, c] += fluxes[i]
        if tangent:
            _tangent_step(
                h_new, h_old, th_old, wk[16], dt, supply_rate - ep, ep, new_mode, top_fixed,
                bot_head, pc, tab, w, tp, vols, dz, cfg[1], wk, phi, tw,
            )  # fmt: skip
        if rec_cap > 0:
            r = substeps[c]
            if r >= rec_cap:
                status[c] = STATUS_RECORDS_FULL
                break
            rec_dt[c, r] = dt
            rec_share[c, r] = share
            rec_mode[c, r] = new_mode
            for j in range(nn):
                rec_h[c, r, j] = h_new[j]
            n_rec[c] = r + 1
        substeps[c] += 1
        n_rates = min(n_rates + 1, 2)
        dt0 = dt1
        dt1 = dt
        top_mode = new_mode
        if adaptive and t_start < input_end <= t_start + dt < 1.0:
            # The forcing changes at the end of the input window: restart the predictor.
            _explicit_rate(
                h, theta, pc, tab, w, tp, -ep, vols, dz, top_fixed, bot_head, cfg[1], wk,
                rate_th,
            )  # fmt: skip
    for j in range(nn):
        h_out[c, j] = h[j]


@numba.njit(**_JIT)
def integrate_day(
    h0, soil_all, stress_all, weights, tp_all, ep_all, supply_all, top_all, bottom_all,
    band_all, vols, dz, cfg, icfg, acfg, rec_cap, jac_flags, tables, table_info, table_of,
):  # fmt: skip
    """Advance every column of ``h0`` [C, N] by one day.

    Time runs in integer ticks, ``ticks`` per nominal step (1/steps_per_day). A column's step
    is ``ticks >> level`` for level ≥ 0 (halvings after Newton failures) and
    ``ticks << −level`` for level < 0 (adaptive doublings, error-controlled).

    Args:
        h0: [C, N] heads at the start of the day.
        soil_all: [C, 7] (θr, θs, α, n, Ks, l, Ss); stress_all: [C, 4] (θwp, ν_lo, ν_hi, θ_an).
        weights: [C, N] root-uptake fractions; tp_all, ep_all, supply_all: [C] [m/day].
        top_all, bottom_all: [C] Dirichlet heads or NaN; band_all: [C, 2] K, dK/dx at the band.
        vols: [2, N] node volumes and their reciprocals; dz: node spacing.
        cfg: float settings (tol, h_crit, max_newton_iter, step_abs, step_rel, predict factor,
            damping floor, head bounds lo/hi, saturation band width, input_end).
        icfg: int settings (adaptive flag, steps_per_day, max_halvings, max_bc_switches, ticks,
            max_doublings, iter_high).
        acfg: adaptive settings (error_tol, grow_below and shrink_above as fractions of the
            tol, feedback_limit: the largest λ·Δt of a long step, see uptake_feedback_rate).
        rec_cap: steps recorded per column (0: no records).
        jac_flags: [C] int, 1 where the day's Jacobian ∂h_end/∂h_start is wanted.
        tables: [T, I, TABLE_ROW] hydraulic tables (:func:`build_table`, zero-padded to I
            rows); table_info: [T, 2] int (base, rows) of each; table_of: [C] int, the table
            of each column (−1: the closed forms).

    Returns:
        (heads [C, N], sums [7, C], substeps [C], solves [C], status [C], n_records [C],
        rec_dt [C, S], rec_share [C, S], rec_mode [C, S], rec_h [C, S, N], jacobian [C, N, N]
        (identity where not wanted))
    """
    c_n, nn = h0.shape
    out, want_jac = _day_outputs(c_n, nn, rec_cap, jac_flags)
    scr = _column_scratch(nn)
    for c in range(c_n):
        _integrate_column(
            c, h0, soil_all, stress_all, weights, tp_all, ep_all, supply_all, top_all,
            bottom_all, band_all, vols, dz, cfg, icfg, acfg, rec_cap, jac_flags, tables,
            table_info, table_of, want_jac, out, scr,
        )  # fmt: skip
    return out


@numba.njit(parallel=True, **_JIT)
def integrate_day_parallel(
    h0, soil_all, stress_all, weights, tp_all, ep_all, supply_all, top_all, bottom_all,
    band_all, vols, dz, cfg, icfg, acfg, rec_cap, jac_flags, tables, table_info, table_of,
):  # fmt: skip
    """:func:`integrate_day` with the columns spread over numba's threads (each column's
    arithmetic is the same, so the results are too, bit for bit)."""
    c_n, nn = h0.shape
    out, want_jac = _day_outputs(c_n, nn, rec_cap, jac_flags)
    for c in numba.prange(c_n):
        scr = _column_scratch(nn)
        _integrate_column(
            c, h0, soil_all, stress_all, weights, tp_all, ep_all, supply_all, top_all,
            bottom_all, band_all, vols, dz, cfg, icfg, acfg, rec_cap, jac_flags, tables,
            table_info, table_of, want_jac, out, scr,
        )  # fmt: skip
    return out


@numba.njit(**_JIT)
def integrate_days(
    h0, start, soil_all, stress_all, weights_days, tp_days, ep_days, supply_days, band_all,
    vols, dz, cfg, icfg, acfg, tables, table_info, table_of,
):  # fmt: skip
    """Advance column c of ``h0`` [C, N] over days ``start[c]`` … D − 1, one
    :func:`integrate_day` per day on the columns running that day (no Dirichlet heads, no
    records, no Jacobians): the same arithmetic as one call per day, without leaving compiled
    code between days.

    Args:
        h0: [C, N] heads at the start of each column's first day; start: [C] int first days.
        soil_all, stress_all, band_all, vols, dz, cfg, icfg, acfg, tables, table_info,
            table_of: as :func:`integrate_day`.
        weights_days: [D, C, N] root-uptake fractions; tp_days, ep_days, supply_days: [D, C]
            [m/day].

    Returns:
        (heads [D, C, N] at the end of each day (NaN before the column's first day and after a
        failure), status [C], failed_day [C] (−1: none))
    """
    c_n, nn = h0.shape
    d_n = supply_days.shape[0]
    out = np.full((d_n, c_n, nn), np.nan)
    status = np.zeros(c_n, dtype=np.int64)
    failed_day = np.full(c_n, -1, dtype=np.int64)
    h = h0.copy()
    first = d_n
    for c in range(c_n):
        if start[c] < first:
            first = start[c]
    for d in range(first, d_n):
        k = 0
        for c in range(c_n):
            if start[c] <= d and status[c] == 0:
                k += 1
        if k == 0:
            continue
        idx = np.empty(k, dtype=np.int64)
        k = 0
        for c in range(c_n):
            if start[c] <= d and status[c] == 0:
                idx[k] = c
                k += 1
        nan = np.full(k, np.nan)
        res = integrate_day(
            h[idx], soil_all[idx], stress_all[idx], weights_days[d][idx], tp_days[d][idx],
            ep_days[d][idx], supply_days[d][idx], nan, nan, band_all[idx], vols, dz, cfg, icfg,
            acfg, 0, np.zeros(k, dtype=np.int64), tables, table_info, table_of[idx],
        )  # fmt: skip
        h_end, st = res[0], res[4]
        for i in range(k):
            c = idx[i]
            if st[i] != STATUS_OK:
                status[c] = st[i]
                failed_day[c] = d
                continue
            for j in range(nn):
                h[c, j] = h_end[i, j]
                out[d, c, j] = h_end[i, j]
    return out, status, failed_day


def band_values(ks: np.ndarray, n: np.ndarray, l: np.ndarray, xb: float) -> np.ndarray:
    """[C, 2] K and dK/dx at the saturation-band edge for every column."""
    out = np.empty((ks.shape[0], 2))
    for i in range(ks.shape[0]):
        out[i] = saturation_band_values(float(ks[i]), float(n[i]), float(l[i]), xb)
    return out
