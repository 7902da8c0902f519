"""A documented soil set (the 12 USDA textures) and the soils the solver is validated on.

**The USDA textures** (:data:`USDA_TEXTURES`): the mean van Genuchten–Mualem parameters of the
twelve USDA textural classes of Carsel, R. F. & Parrish, R. S. (1988), "Developing joint
probability distributions of soil water retention characteristics", *Water Resources
Research* 24(5), 755–769 (their class means; HYDRUS-1D's soil catalogue has the same values).
Carsel & Parrish give α in 1/cm and Ks in cm/h; the solver works in metres and days, so here

* α [1/m] = α [1/cm] × 100 (e.g. loam 0.036 1/cm → 3.6 1/m), and
* Ks [m/day] = Ks [cm/h] × 24 / 100 (e.g. loam 1.04 cm/h = 24.96 cm/day → 0.2496 m/day),

while θr, θs and n are dimensionless and copied as printed. l = 0.5 and Ss = 1e-5 1/m are the
package defaults (:mod:`scmarl.physics.hydraulics`). Each texture gets a target band the way
the Lethbridge preset's is defined (:func:`texture_band`): field capacity θ(−0.5 m), wilting
point θ(−15 m) — the heads at which the preset's loam has its ν_hi and θ_wp — and 50 %
management allowable depletion.

**Validated bounds** (docs/physics.md, "Soils"): the ranges of soil parameters, heads and
wilting points on which the solver has been shown to integrate (``tests/test_solver_textures.py``
runs a stress season at every bound). :func:`solver_bound_violation` names the first value
outside them; :class:`~scmarl.field.Zone` refuses such a zone with that message, so a field
the solver cannot run is refused when it is read, not by a failure after days of simulation.

Examples:
    >>> sorted(USDA_TEXTURES)[:3]
    ['clay', 'clay_loam', 'loam']
    >>> USDA_TEXTURES["loam"].alpha, USDA_TEXTURES["loam"].ks
    (3.6, 0.2496)
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from scmarl.physics.hydraulics import VanGenuchten

#: Carsel & Parrish (1988), the class means as printed: θr, θs, α [1/cm], n, Ks [cm/h].
CARSEL_PARRISH_1988: dict[str, tuple[float, float, float, float, float]] = {
    "sand": (0.045, 0.43, 0.145, 2.68, 29.70),
    "loamy_sand": (0.057, 0.41, 0.124, 2.28, 14.59),
    "sandy_loam": (0.065, 0.41, 0.075, 1.89, 4.42),
    "loam": (0.078, 0.43, 0.036, 1.56, 1.04),
    "silt": (0.034, 0.46, 0.016, 1.37, 0.25),
    "silt_loam": (0.067, 0.45, 0.020, 1.41, 0.45),
    "sandy_clay_loam": (0.100, 0.39, 0.059, 1.48, 1.31),
    "clay_loam": (0.095, 0.41, 0.019, 1.31, 0.26),
    "silty_clay_loam": (0.089, 0.43, 0.010, 1.23, 0.07),
    "sandy_clay": (0.100, 0.38, 0.027, 1.23, 0.12),
    "silty_clay": (0.070, 0.36, 0.005, 1.09, 0.02),
    "clay": (0.068, 0.38, 0.008, 1.09, 0.20),
}
#: 1/cm → 1/m.
PER_CM_TO_PER_M = 100.0
#: cm/h → m/day.
CM_PER_HOUR_TO_M_PER_DAY = 24.0 / 100.0


def _from_carsel_parrish(theta_r, theta_s, alpha_per_cm, n, ks_cm_per_h) -> VanGenuchten:
    # round() keeps the printed decimals (0.036 * 100 is 3.5999999999999996 in binary).
    return VanGenuchten(
        theta_r=theta_r,
        theta_s=theta_s,
        alpha=round(alpha_per_cm * PER_CM_TO_PER_M, 10),
        n=n,
        ks=round(ks_cm_per_h * CM_PER_HOUR_TO_M_PER_DAY, 10),
    )


#: The 12 USDA textures (Carsel & Parrish 1988) in the solver's units (α [1/m], Ks [m/day]),
#: from the coarsest to the finest.
USDA_TEXTURES: dict[str, VanGenuchten] = {
    name: _from_carsel_parrish(*values) for name, values in CARSEL_PARRISH_1988.items()
}

#: Head of field capacity of the textures' bands [m]: ν_hi = θ(this). With
#: :data:`TEXTURE_WILTING_HEAD` and :data:`TEXTURE_MAD` it gives the Lethbridge loam (MZ1) its
#: preset band (ν_lo 0.20, ν_hi 0.28, θ_wp 0.12) to within 0.01.
TEXTURE_FIELD_CAPACITY_HEAD = -0.5
#: Head of the wilting point of the textures' bands [m]: θ_wp = θ(this).
TEXTURE_WILTING_HEAD = -15.0
#: Management allowable depletion of the textures' bands: ν_lo = ν_hi − MAD·(ν_hi − θ_wp).
TEXTURE_MAD = 0.5
#: The agronomic convention, for comparison [m]: field capacity at 33 kPa and the permanent
#: wilting point at 1500 kPa (−3.37 m and −153 m of water, rounded). On fine soils its wet
#: ramp of ρ(θ), ν_hi < θ < θ_an, is narrow in θ (silty clay: 0.022), so steep that the
#: uptake feedback matters (:data:`~scmarl.settings.solver.ADAPTIVE_FEEDBACK_LIMIT`).
AGRONOMIC_FIELD_CAPACITY_HEAD, AGRONOMIC_WILTING_HEAD = -3.3, -150.0


def texture_band(
    soil: VanGenuchten,
    field_capacity_head: float = TEXTURE_FIELD_CAPACITY_HEAD,
    wilting_head: float = TEXTURE_WILTING_HEAD,
    mad: float = TEXTURE_MAD,
) -> tuple[float, float, float]:
    """``(theta_wp, nu_lo, nu_hi)`` of a soil: θ(wilting head), the MAD band below θ(fc head).

    Args:
        soil: the soil.
        field_capacity_head: head of field capacity [m] (ν_hi = θ there).
        wilting_head: head of the wilting point [m] (θ_wp = θ there), below the former.
        mad: management allowable depletion in (0, 1).

    Examples:
        >>> [round(v, 3) for v in texture_band(USDA_TEXTURES["loam"])]
        [0.116, 0.209, 0.302]
    """
    if not wilting_head < field_capacity_head < 0:
        raise ValueError(
            f"need wilting_head < field_capacity_head < 0, got {wilting_head}, "
            f"{field_capacity_head}"
        )
    if not 0 < mad < 1:
        raise ValueError(f"mad must lie in (0, 1), got {mad}")
    wp, fc = soil.theta(wilting_head), soil.theta(field_capacity_head)
    return wp, fc - mad * (fc - wp), fc


# ----------------------------------------------------------------------------- bounds
# Every bound below is where the solver has been shown to integrate: the Carsel–Parrish
# textures span α 0.5–14.5 1/m, n 1.09–2.68, Ks 0.0048–7.13 m/day; tests/test_solver_textures.py
# runs a storm-and-drought season with each bound put into each texture.

#: Smallest van Genuchten n [-]. As n → 1 the retention curve loses its shape (m = 1 − 1/n →
#: 0) and C(h) jumps at saturation; clay and silty clay have n = 1.09.
SOLVER_N_MIN = 1.05
#: Largest n [-] (sand has 2.68). Very steep retention curves (n = 10) make a wetting front a
#: step that exhausts the step halvings on a storm.
SOLVER_N_MAX = 4.0
#: n must also be at least 1 + this × α [m]: a large α with a small n (a sand's air entry with a
#: clay's pore-size spread; no texture comes near) makes Newton's method cycle on a ponded,
#: nearly saturated profile, where C(h) is not Lipschitz (docs/physics.md, "Limits"). Every
#: texture and every zone of Field.synthetic lies above this line, the textures with a margin
#: of at least 0.04 in n (clay), the synthetic zones of at least 0.02.
SOLVER_N_PER_ALPHA = 0.06
#: Range of α [1/m] (textures: 0.5–14.5).
SOLVER_ALPHA_MIN, SOLVER_ALPHA_MAX = 0.1, 20.0
#: Range of Ks [m/day] (textures: 0.0048–7.13; at Ks = 1e12 m/day the conductance terms swamp
#: the storage ones beyond double precision and the first day fails).
SOLVER_KS_MIN, SOLVER_KS_MAX = 1.0e-4, 50.0
#: Driest head the solver is validated at [m]: initial heads may not lie below it, and a
#: wilting point must be reached at a head at or above it (θ_wp ≥ θ(this)), because the roots
#: dry the soil towards h(θ_wp). It is ten times drier than the standard wilting point
#: (−150 m) and a decade inside the Newton iterate bound (``HEAD_ITERATE_BOUNDS``, −1e4 m):
#: a converged head at that bound counts as a failure, so a soil drying towards it stops the
#: run.
SOLVER_HEAD_MIN = -1.0e3
#: Wettest initial head [m]: the column has no ponding storage, so a start above saturation is
#: refused (h = 0, saturation, is allowed).
SOLVER_HEAD_MAX = 0.0


def solver_bound_violation(
    soil: VanGenuchten,
    theta_wp: float | None = None,
    heads: Iterable[float] = (),
) -> str | None:
    """The first value outside the solver's validated bounds, as ``"name = value ..."``.

    Args:
        soil: the soil.
        theta_wp: the wilting point (checked against θ(:data:`SOLVER_HEAD_MIN`)) or ``None``.
        heads: initial heads [m].

    Returns:
        ``None`` when every value is inside; else one line that starts with the parameter's
        name and gives its value and the bound it breaks.

    Examples:
        >>> solver_bound_violation(USDA_TEXTURES["clay"], 0.32, [-1.0]) is None
        True
        >>> print(solver_bound_violation(USDA_TEXTURES["clay"], heads=[-1e9]))
        initial_head = -1000000000.0 m is below the driest validated head SOLVER_HEAD_MIN = ...
    """
    n, alpha, ks = soil.n, soil.alpha, soil.ks
    if not SOLVER_N_MIN <= n <= SOLVER_N_MAX:
        return (
            f"n = {n!r} lies outside the solver's validated range [{SOLVER_N_MIN}, {SOLVER_N_MAX}]"
        )
    if not SOLVER_ALPHA_MIN <= alpha <= SOLVER_ALPHA_MAX:
        return (
            f"alpha = {alpha!r} 1/m lies outside the solver's validated range "
            f"[{SOLVER_ALPHA_MIN}, {SOLVER_ALPHA_MAX}] 1/m"
        )
    n_floor = 1.0 + SOLVER_N_PER_ALPHA * alpha
    if n < n_floor:
        return (
            f"n = {n!r} is below 1 + SOLVER_N_PER_ALPHA × alpha = 1 + {SOLVER_N_PER_ALPHA} m × "
            f"{alpha!r} 1/m = {n_floor:.4g} (a large alpha needs a larger n)"
        )
    if not SOLVER_KS_MIN <= ks <= SOLVER_KS_MAX:
        return (
            f"ks = {ks!r} m/day lies outside the solver's validated range "
            f"[{SOLVER_KS_MIN}, {SOLVER_KS_MAX}] m/day"
        )
    for h in heads:
        if not math.isfinite(h):
            return f"initial_head = {h!r} m is not finite"
        if h < SOLVER_HEAD_MIN:
            return (
                f"initial_head = {h!r} m is below the driest validated head "
                f"SOLVER_HEAD_MIN = {SOLVER_HEAD_MIN} m"
            )
        if h > SOLVER_HEAD_MAX:
            return (
                f"initial_head = {h!r} m is above SOLVER_HEAD_MAX = {SOLVER_HEAD_MAX} m "
                "(the column has no ponding storage)"
            )
    if theta_wp is not None:
        floor = soil.theta(SOLVER_HEAD_MIN)
        if theta_wp < floor:
            return (
                f"theta_wp = {theta_wp!r} is below theta(SOLVER_HEAD_MIN = {SOLVER_HEAD_MIN} m) "
                f"= {floor:.4f}: the roots would dry the soil past the driest validated head"
            )
    return None
