"""Reference column model: method of lines with SciPy's LSODA, one column at a time.

This module integrates the *same* semi-discrete 1-D Richards equations as the project's batched
torch implicit-Euler solver, but in the way such models are usually run: one column, the spatial
discretisation written out as an ODE system, and a general-purpose stiff/non-stiff integrator
(``scipy.integrate.solve_ivp(method="LSODA")``) with tight tolerances. It is deliberately
independent of :mod:`scmarl.physics.hydraulics` and the torch solver (plain NumPy only), so that
it can serve both as the "usual" benchmark baseline and as an independent accuracy check.

Units are metres and **days** throughout (conductivity and fluxes in m/day); the water-balance
outputs are in mm per day.

Discretisation (node-centred finite volumes):

* ``N`` equally spaced nodes over ``[0, L]``, depth positive downward, node 0 at the surface;
  node ``j`` owns the layer thickness ``V_j = dz`` (``dz/2`` for the two boundary nodes).
* Van Genuchten–Mualem hydraulic functions; storage coefficient ``C = dθ/dh + Ss·Se``.
* Internode conductivity ``K_{j+1/2} = (K_j + K_{j+1}) / 2``; downward Darcy flux
  ``q_{j+1/2} = K_{j+1/2} (1 − (h_{j+1} − h_j) / dz)``.
* Top: prescribed flux ``q_top = rain + irrigation − Ep`` with ``Ep = (1 − fc)·Kc·ET0``.
  Bottom: free drainage ``q_bot = K(h_{N−1})``.
* Root uptake ``U_j = ρ(θ_j)·Tp·w_j`` with ``Tp = fc·Kc·ET0`` and triangular weights ``w_j``.
* ``V_j C_j dh_j/dt = q_in_j − q_out_j − U_j``.

Only the flux top boundary is modelled. The implicit solver switches the surface to a head
condition when the surface ponds (``h_0 ≥ 0``) or dries below ``h_crit = −100 m``; this reference
does not and raises :class:`BoundarySwitchError` instead.

The ODE state is ``[h_0, u_0, h_1, u_1, …, h_{N−1}, u_{N−1}, D]`` where ``u_j`` is the water taken
up from node ``j`` since the start of the day and ``D`` the cumulative drainage, so the daily
fluxes are integrated to the ODE tolerance. With this interleaving the Jacobian is banded with
``lband = uband = 2`` and is supplied analytically.

Examples:
    >>> import numpy as np
    >>> soil = dict(theta_r=0.078, theta_s=0.43, alpha=4.3, n=1.56, ks=0.30)
    >>> stress = dict(theta_wp=0.12, nu_lo=0.20, nu_hi=0.28)
    >>> day = dict(rain_mm=0.0, irrigation_mm=10.0, et0_mm=5.0, kc=1.0, root_depth=0.5,
    ...            canopy_fraction=1.0)
    >>> heads, bal = simulate_column_lsoda(np.full(21, -1.0), soil, stress, [day, day])
    >>> heads.shape
    (3, 21)
    >>> bool(np.all(np.abs(bal["balance_error"]) < 1e-5))
    True
    >>> float(bal["infiltration"][0]), float(bal["evaporation"][0])
    (10.0, 0.0)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

__all__ = [
    "ANAEROBIC_HEAD",
    "BALANCE_KEYS",
    "FORCING_KEYS",
    "H_CRIT",
    "BoundarySwitchError",
    "ColumnDay",
    "VanGenuchten",
    "node_depths",
    "node_volumes",
    "root_weights",
    "simulate_column_lsoda",
    "stress_factor",
    "theta_rz",
]

FloatArray = NDArray[np.float64]

#: Surface head below which the implicit solver switches to a head boundary [m].
H_CRIT = -100.0
#: θ_an = θ(h = ANAEROBIC_HEAD) [m].
ANAEROBIC_HEAD = -0.1
#: Keys of one day's forcing.
FORCING_KEYS = ("rain_mm", "irrigation_mm", "et0_mm", "kc", "root_depth", "canopy_fraction")
#: Keys of the daily water balance returned by :func:`simulate_column_lsoda` (all mm/day).
BALANCE_KEYS = (
    "infiltration",
    "evaporation",
    "transpiration",
    "drainage",
    "storage_change",
    "storage_change_ss",
    "balance_error",
)
# = scmarl.physics.units.MM_PER_M; the oracle imports only NumPy and SciPy (its tests check).
_MM_PER_M = 1000.0
# A node this close to a quarter boundary (relative to dz) counts as lying on it.
_ON_BOUNDARY = 1e-9
# Gauss–Legendre rule used to integrate Se(h) over a day's head change (specific storage).
_GL_X, _GL_W = np.polynomial.legendre.leggauss(64)


class BoundarySwitchError(RuntimeError):
    """The surface head left the range in which the flux top boundary is valid.

    Attributes:
        day: index of the day (0-based) in which it happened.
        t: time within that day [day].
        h_surface: surface head at that time [m].
        reason: ``"ponding"`` (``h_0 ≥ 0``) or ``"h_crit"`` (``h_0 ≤ H_CRIT``).
    """

    def __init__(self, day: int, t: float, h_surface: float, reason: str) -> None:
        self.day, self.t, self.h_surface, self.reason = day, t, h_surface, reason
        super().__init__(
            f"day {day}, t={t:.6f} d: surface head {h_surface:.6g} m triggers a switch of the top "
            f"boundary ({reason}); the LSODA reference models the flux boundary only"
        )


@dataclass(frozen=True)
class VanGenuchten:
    """Van Genuchten–Mualem hydraulic functions of one soil (m, days).

    Attributes:
        theta_r: residual water content.
        theta_s: saturated water content.
        alpha: inverse air-entry head [1/m].
        n: shape parameter (> 1); ``m = 1 − 1/n``.
        ks: saturated conductivity [m/day].
        l: Mualem pore-connectivity exponent.
        ss: specific storage [1/m].

    Examples:
        >>> vg = VanGenuchten(0.078, 0.43, 4.3, 1.56, 0.30)
        >>> round(float(vg.theta(np.array(-1.0))), 6), float(vg.theta(np.array(0.0)))
        (0.228159, 0.43)
    """

    theta_r: float
    theta_s: float
    alpha: float
    n: float
    ks: float
    l: float = 0.5
    ss: float = 1e-5

    def __post_init__(self) -> None:
        if not (0.0 <= self.theta_r < self.theta_s <= 1.0):
            raise ValueError(
                f"need 0 <= theta_r < theta_s <= 1; got {self.theta_r}, {self.theta_s}"
            )
        if not (self.alpha > 0 and self.n > 1 and self.ks > 0 and self.ss >= 0):
            raise ValueError(
                f"need alpha > 0, n > 1, ks > 0, ss >= 0; got alpha={self.alpha}, n={self.n}, "
                f"ks={self.ks}, ss={self.ss}"
            )

    @property
    def m(self) -> float:
        """Mualem constraint ``m = 1 − 1/n``."""
        return 1.0 - 1.0 / self.n

    def se(self, h: FloatArray) -> FloatArray:
        """Effective saturation ``Se(h)``."""
        return self.functions(h)[0]

    def theta(self, h: FloatArray) -> FloatArray:
        """Water content ``θ(h)``."""
        return self.theta_r + (self.theta_s - self.theta_r) * self.se(h)

    def functions(self, h: FloatArray) -> tuple[FloatArray, ...]:
        """Se, dSe/dh, d²Se/dh², K and dK/dh at heads ``h``, all evaluated in log space.

        With ``x = α|h|`` and ``p = xⁿ`` (``h < 0``): ``Se = (1 + p)^(−m)``,
        ``Se^(1/m) = 1/(1 + p)`` so ``1 − Se^(1/m) = p/(1 + p)``, and
        ``K = Ks Se^l (1 − (p/(1 + p))^m)²``. For ``h ≥ 0``: ``Se = 1``, ``K = Ks`` and all
        derivatives vanish.

        Args:
            h: pressure heads [m], any shape.

        Returns:
            ``(se, dse, d2se, k, dk)`` with the shape of ``h``.
        """
        h = np.asarray(h, dtype=np.float64)
        m, n, a, l = self.m, self.n, self.alpha, self.l
        unsat = h < 0.0
        lx = np.log(np.where(unsat, -a * np.minimum(h, 0.0), 1.0))  # log x, 0 where saturated
        logp = n * lx
        p = np.exp(logp)
        l1p = np.log1p(p)  # log(1 + p)
        log_se = -m * l1p
        log_b = logp - l1p  # log(1 − Se^(1/m))
        big_a = -np.expm1(m * log_b)  # A = 1 − (1 − Se^(1/m))^m
        se = np.where(unsat, np.exp(log_se), 1.0)
        k = np.where(unsat, self.ks * np.exp(l * log_se) * big_a**2, self.ks)
        # dSe/dh = m n α x^(n−1) (1 + p)^(−m−1)
        dse = m * n * a * np.exp((n - 1.0) * lx - (m + 1.0) * l1p)
        # d²Se/dh² = m n α² x^(n−2) (1 + p)^(−m−2) (n p − (n − 1))
        d2se = m * n * a * a * np.exp((n - 2.0) * lx - (m + 2.0) * l1p) * (n * p - (n - 1.0))
        # dK/dSe = Ks [l Se^(l−1) A² + 2 Se^l A B^(m−1) Se^(1/m−1)], B = 1 − Se^(1/m)
        dk_dse_1 = l * np.exp((l - 1.0) * log_se) * big_a**2
        dk_dse_2 = 2.0 * big_a * np.exp(l * log_se + (m - 1.0) * log_b - (1.0 - m) * l1p)
        dk = self.ks * (dk_dse_1 + dk_dse_2) * dse
        zero = np.zeros_like(h)
        return (
            se,
            np.where(unsat, dse, zero),
            np.where(unsat, d2se, zero),
            k,
            np.where(unsat, dk, zero),
        )

    def integral_se(self, h_a: FloatArray, h_b: FloatArray) -> FloatArray:
        """``∫_{h_a}^{h_b} Se(h) dh`` elementwise (64-point Gauss–Legendre on the part h < 0)."""
        h_a, h_b = np.broadcast_arrays(np.asarray(h_a, float), np.asarray(h_b, float))
        lo, hi = np.minimum(h_a, h_b), np.maximum(h_a, h_b)
        neg_hi = np.minimum(hi, 0.0)
        neg_lo = np.minimum(lo, neg_hi)
        half, mid = 0.5 * (neg_hi - neg_lo), 0.5 * (neg_hi + neg_lo)
        nodes = mid[..., None] + half[..., None] * _GL_X
        unsat_part = half * (self.se(nodes) @ _GL_W)
        sat_part = np.maximum(hi - np.maximum(lo, 0.0), 0.0)  # Se = 1 for h >= 0
        return np.sign(h_b - h_a) * (unsat_part + sat_part)


def node_depths(depth: float, n_nodes: int) -> FloatArray:
    """Node depths ``[n_nodes]`` [m], node 0 at the surface."""
    return np.linspace(0.0, depth, n_nodes)


def node_volumes(depth: float, n_nodes: int) -> FloatArray:
    """Layer thickness owned by each node [m]: ``dz`` inside, ``dz/2`` at both ends.

    Examples:
        >>> node_volumes(0.5, 5)
        array([0.0625, 0.125 , 0.125 , 0.125 , 0.0625])
    """
    v = np.full(n_nodes, depth / (n_nodes - 1))
    v[0] = v[-1] = 0.5 * v[0]
    return v


def root_weights(depths: FloatArray, volumes: FloatArray, root_depth: float) -> FloatArray:
    """Normalised triangular uptake weights ``w_j = b_j / Σ_k b_k``.

    ``b_j = V_j max(0, 1 − d_j / z_r)``, so an unstressed column transpires exactly ``Tp``.
    """
    b = volumes * np.maximum(0.0, 1.0 - depths / root_depth)
    return b / b.sum()


def stress_factor(
    theta: FloatArray, theta_wp: float, nu_lo: float, nu_hi: float, theta_an: float
) -> tuple[FloatArray, FloatArray]:
    """Feddes-type stress factor ρ(θ) and its slope dρ/dθ (one-sided at the kinks).

    Examples:
        >>> rho, _ = stress_factor(np.array([0.10, 0.16, 0.24, 0.34, 0.45]), 0.12, 0.2, 0.28, 0.4)
        >>> np.round(rho, 12)
        array([0. , 0.5, 1. , 0.5, 0. ])
    """
    theta = np.asarray(theta, dtype=np.float64)
    rho = np.ones_like(theta)
    slope = np.zeros_like(theta)
    dry = (theta > theta_wp) & (theta < nu_lo)
    wet = (theta > nu_hi) & (theta < theta_an)
    rho[theta <= theta_wp] = 0.0
    rho[theta >= theta_an] = 0.0
    rho[dry] = (theta[dry] - theta_wp) / (nu_lo - theta_wp)
    rho[wet] = (theta_an - theta[wet]) / (theta_an - nu_hi)
    slope[dry] = 1.0 / (nu_lo - theta_wp)
    slope[wet] = -1.0 / (theta_an - nu_hi)
    return rho, slope


def theta_rz(theta: ArrayLike, depths: ArrayLike, root_depth: float) -> FloatArray:
    """Root-zone water content θ_RZ = 0.4·q1 + 0.3·q2 + 0.2·q3 + 0.1·q4.

    ``[0, z_r]`` is split into four equal quarters; ``q_i`` is the mean of the node values whose
    depth lies in quarter ``i`` (a node on a quarter boundary belongs to both quarters).

    Args:
        theta: nodal water contents ``[..., n_nodes]``.
        depths: node depths ``[n_nodes]`` [m] (equally spaced).
        root_depth: rooting depth z_r [m].

    Returns:
        θ_RZ with shape ``theta.shape[:-1]``.

    Raises:
        ValueError: if a quarter holds no node.

    Examples:
        >>> d = node_depths(0.5, 21)
        >>> round(float(theta_rz(np.full(21, 0.3), d, 0.5)), 12)
        0.3
        >>> round(float(theta_rz(d, d, 0.4)), 6)  # quarter means 0.05, 0.15, 0.25, 0.35
        0.15
    """
    theta = np.asarray(theta, dtype=np.float64)
    depths = np.asarray(depths, dtype=np.float64)
    tol = _ON_BOUNDARY * (depths[1] - depths[0])
    out = np.zeros(theta.shape[:-1])
    for q, weight in enumerate((0.4, 0.3, 0.2, 0.1)):
        lo, hi = root_depth * q / 4.0, root_depth * (q + 1) / 4.0
        member = (depths >= lo - tol) & (depths <= hi + tol)
        if not member.any():
            raise ValueError(f"root-zone quarter {q + 1} contains no node for z_r={root_depth} m")
        out = out + weight * theta[..., member].mean(-1)
    return out


class ColumnDay:
    """The semi-discrete ODE of one column under one day's constant forcing.

    State layout ``y = [h_0, u_0, h_1, u_1, …, h_{N−1}, u_{N−1}, D]`` (``u_j``: cumulative uptake
    from node ``j`` [m], ``D``: cumulative drainage [m]); the Jacobian is banded with
    ``lband = uband = 2``.

    Args:
        vg: hydraulic functions.
        stress: ``theta_wp``, ``nu_lo``, ``nu_hi`` and optionally ``theta_an``.
        depths: node depths [m].
        q_top: downward surface flux [m/day] (negative = net evaporation).
        tp: potential transpiration [m/day].
        weights: root uptake weights ``w_j`` (sum 1).
    """

    lband = 2
    uband = 2

    def __init__(
        self,
        vg: VanGenuchten,
        stress: Mapping[str, float],
        depths: FloatArray,
        q_top: float,
        tp: float,
        weights: FloatArray,
    ) -> None:
        self.vg = vg
        self.depths = depths
        self.n_nodes = depths.size
        self.dz = float(depths[1] - depths[0])
        self.volumes = node_volumes(float(depths[-1]), self.n_nodes)
        self.q_top, self.tp, self.weights = q_top, tp, weights
        self.theta_wp = float(stress["theta_wp"])
        self.nu_lo = float(stress["nu_lo"])
        self.nu_hi = float(stress["nu_hi"])
        self.theta_an = float(stress.get("theta_an", vg.theta(np.array(ANAEROBIC_HEAD))))
        if not (self.theta_wp < self.nu_lo < self.nu_hi < self.theta_an):
            raise ValueError(
                "stress parameters must satisfy theta_wp < nu_lo < nu_hi < theta_an; got "
                f"{self.theta_wp}, {self.nu_lo}, {self.nu_hi}, {self.theta_an}"
            )
        n = self.n_nodes
        self.ih = 2 * np.arange(n)  # state index of h_j
        self.iu = self.ih + 1  # state index of u_j
        self.i_drain = 2 * n

    def _terms(self, h: FloatArray) -> dict[str, FloatArray]:
        """All nodal quantities needed by the right-hand side and the Jacobian."""
        vg = self.vg
        se, dse, d2se, k, dk = vg.functions(h)
        dtheta = (vg.theta_s - vg.theta_r) * dse
        theta = vg.theta_r + (vg.theta_s - vg.theta_r) * se
        cap = dtheta + vg.ss * se  # C = dθ/dh + Ss·Se
        dcap = (vg.theta_s - vg.theta_r) * d2se + vg.ss * dse
        grad = 1.0 - np.diff(h) / self.dz  # 1 − (h_{j+1} − h_j)/dz
        k_half = 0.5 * (k[:-1] + k[1:])
        q_half = k_half * grad  # q_{j+1/2}, j = 0 … N−2
        q_in = np.concatenate(([self.q_top], q_half))
        q_out = np.concatenate((q_half, [k[-1]]))  # free drainage at the bottom
        rho, drho = stress_factor(theta, self.theta_wp, self.nu_lo, self.nu_hi, self.theta_an)
        uptake = rho * self.tp * self.weights
        resid = q_in - q_out - uptake
        return dict(
            k=k, dk=dk, dtheta=dtheta, cap=cap, dcap=dcap, grad=grad, k_half=k_half,
            resid=resid, uptake=uptake, duptake=drho * dtheta * self.tp * self.weights,
        )  # fmt: skip

    def rhs(self, t: float, y: FloatArray) -> FloatArray:
        """``dy/dt`` [m/day]."""
        h = y[self.ih]
        s = self._terms(h)
        dy = np.empty_like(y)
        dy[self.ih] = s["resid"] / (self.volumes * s["cap"])
        dy[self.iu] = s["uptake"]
        dy[self.i_drain] = s["k"][-1]
        return dy

    def _jac_entries(self, y: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Non-zero Jacobian entries ``(rows, cols, values)``."""
        h = y[self.ih]
        s = self._terms(h)
        dk, grad, k_half = s["dk"], s["grad"], s["k_half"]
        # q_{j+1/2} derivatives with respect to h_j (upper node) and h_{j+1} (lower node).
        dq_dup = 0.5 * dk[:-1] * grad + k_half / self.dz
        dq_dlo = 0.5 * dk[1:] * grad - k_half / self.dz
        vc = self.volumes * s["cap"]
        # dR_j/dh_j: from q_in (j >= 1), q_out (j <= N−2 interface, j = N−1 free drainage), U_j.
        dr_diag = -s["duptake"]
        dr_diag[1:] += dq_dlo
        dr_diag[:-1] -= dq_dup
        dr_diag[-1] -= dk[-1]
        # dh_j'/dh_j = dR_j/dh_j / (V C) − R_j C' / (V C²)
        diag = dr_diag / vc - s["resid"] * s["dcap"] / (vc * s["cap"])
        lower = dq_dup / vc[1:]  # dh_j'/dh_{j−1}, j = 1 … N−1
        upper = -dq_dlo / vc[:-1]  # dh_j'/dh_{j+1}, j = 0 … N−2
        ih = self.ih
        rows = np.concatenate((ih, ih[1:], ih[:-1], self.iu, [self.i_drain]))
        cols = np.concatenate((ih, ih[:-1], ih[1:], ih, [ih[-1]]))
        vals = np.concatenate((diag, lower, upper, s["duptake"], [dk[-1]]))
        return rows, cols, vals

    def jac_dense(self, t: float, y: FloatArray) -> FloatArray:
        """Full Jacobian ``∂(dy/dt)/∂y``."""
        rows, cols, vals = self._jac_entries(y)
        jac = np.zeros((y.size, y.size))
        jac[rows, cols] = vals
        return jac

    def jac_banded(self, t: float, y: FloatArray) -> FloatArray:
        """Jacobian in LSODA's packed band format ``P[uband + i − j, j] = J[i, j]``."""
        rows, cols, vals = self._jac_entries(y)
        packed = np.zeros((self.lband + self.uband + 1, y.size))
        packed[self.uband + rows - cols, cols] = vals
        return packed


def _forcing_days(forcing: Sequence[Mapping[str, float]] | Mapping[str, ArrayLike]) -> list[dict]:
    """Normalise a list of daily dicts or a dict of per-day arrays into a list of dicts."""
    if isinstance(forcing, Mapping):
        arrays = {key: np.atleast_1d(np.asarray(forcing[key], dtype=float)) for key in FORCING_KEYS}
        n_days = max(a.size for a in arrays.values())
        arrays = {key: np.broadcast_to(a, (n_days,)) for key, a in arrays.items()}
        return [{key: float(arrays[key][d]) for key in FORCING_KEYS} for d in range(n_days)]
    days = []
    for d, day in enumerate(forcing):
        missing = set(FORCING_KEYS) - set(day)
        if missing:
            raise KeyError(f"forcing day {d} lacks {sorted(missing)}")
        days.append({key: float(day[key]) for key in FORCING_KEYS})
    return days


def _surface_events(h_crit: float) -> list:
    """Terminal events for ponding (h_0 rises to 0) and drying (h_0 falls to h_crit)."""

    def ponding(t: float, y: FloatArray) -> float:
        return y[0]

    def too_dry(t: float, y: FloatArray) -> float:
        return y[0] - h_crit

    ponding.terminal, ponding.direction = True, 1.0
    too_dry.terminal, too_dry.direction = True, -1.0
    return [ponding, too_dry]


def simulate_column_lsoda(
    h0: ArrayLike,
    soil: Mapping[str, float],
    stress: Mapping[str, float],
    forcing: Sequence[Mapping[str, float]] | Mapping[str, ArrayLike],
    depth: float = 0.5,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    jacobian: Literal["banded", "dense", "numerical"] = "banded",
    h_crit: float = H_CRIT,
) -> tuple[FloatArray, dict[str, FloatArray]]:
    """Run one column day by day with LSODA (forcing piecewise constant per day).

    Each day is one ``solve_ivp(method="LSODA", t_span=(0, 1))`` call; the days are chained.

    Args:
        h0: initial heads ``[N]`` [m]; N sets the grid (``dz = depth / (N − 1)``).
        soil: ``theta_r, theta_s, alpha [1/m], n, ks [m/day]`` and optionally ``l`` (0.5) and
            ``ss`` (1e-5 1/m).
        stress: ``theta_wp, nu_lo, nu_hi`` and optionally ``theta_an`` (default θ(−0.1 m)).
        forcing: one dict per day or a dict of per-day arrays, keys ``rain_mm, irrigation_mm,
            et0_mm, kc, root_depth [m], canopy_fraction``.
        depth: column depth [m].
        rtol: relative tolerance of LSODA.
        atol: absolute tolerance of LSODA (heads in m, cumulative fluxes in m).
        jacobian: ``"banded"`` (analytic, packed band), ``"dense"`` (analytic, full) or
            ``"numerical"`` (LSODA's banded finite differences).
        h_crit: surface head [m] at or below which the flux boundary stops being valid.

    Returns:
        ``(heads, balance)``: heads ``[n_days + 1, N]`` at the start and the end of each day, and
        a dict of ``[n_days]`` arrays in mm/day keyed by :data:`BALANCE_KEYS`:
        ``infiltration`` (= rain + irrigation, no runoff under a flux boundary), ``evaporation``
        (= Ep), ``transpiration`` (∫ΣU dt), ``drainage`` (∫q_bot dt), ``storage_change``
        (ΣV Δθ + the specific-storage part ``storage_change_ss`` = Ss ΣV ∫Se dh) and
        ``balance_error`` = infiltration − evaporation − transpiration − drainage −
        storage_change.

    Raises:
        BoundarySwitchError: if the surface head reaches 0 (ponding) or ``h_crit``.
        RuntimeError: if LSODA fails.
        ValueError: on invalid parameters or rooting depth.
    """
    h = np.array(h0, dtype=np.float64)
    if h.ndim != 1 or h.size < 3:
        raise ValueError(f"h0 must be a 1-D array of at least 3 heads; got shape {h.shape}")
    vg = VanGenuchten(**soil)
    days = _forcing_days(forcing)
    depths = node_depths(depth, h.size)
    volumes = node_volumes(depth, h.size)
    events = _surface_events(h_crit)
    heads = np.empty((len(days) + 1, h.size))
    heads[0] = h
    bal = {key: np.zeros(len(days)) for key in BALANCE_KEYS}
    for d, day in enumerate(days):
        if not h[0] < 0.0 or h[0] <= h_crit:
            reason = "ponding" if h[0] >= 0.0 else "h_crit"
            raise BoundarySwitchError(d, 0.0, float(h[0]), reason)
        if not 0.0 < day["root_depth"] <= depth + 1e-12:
            raise ValueError(f"day {d}: root_depth must lie in (0, {depth}] m")
        et0 = day["et0_mm"] / _MM_PER_M
        ep = (1.0 - day["canopy_fraction"]) * day["kc"] * et0
        tp = day["canopy_fraction"] * day["kc"] * et0
        q_top = (day["rain_mm"] + day["irrigation_mm"]) / _MM_PER_M - ep
        problem = ColumnDay(
            vg, stress, depths, q_top, tp, root_weights(depths, volumes, day["root_depth"])
        )
        y0 = np.zeros(2 * h.size + 1)
        y0[problem.ih] = h
        options: dict = dict(lband=problem.lband, uband=problem.uband)
        if jacobian == "banded":
            options["jac"] = problem.jac_banded
        elif jacobian == "dense":
            options = dict(jac=problem.jac_dense)
        elif jacobian != "numerical":
            raise ValueError(f"jacobian must be 'banded', 'dense' or 'numerical'; got {jacobian}")
        sol = solve_ivp(
            problem.rhs,
            (0.0, 1.0),
            y0,
            method="LSODA",
            rtol=rtol,
            atol=atol,
            events=events,
            **options,
        )
        if sol.status == 1:  # a terminal event fired
            which = 0 if sol.t_events[0].size else 1
            t_hit = float(sol.t_events[which][0])
            h_hit = float(sol.y_events[which][0][0])
            raise BoundarySwitchError(d, t_hit, h_hit, ("ponding", "h_crit")[which])
        if sol.status != 0:
            raise RuntimeError(f"LSODA failed on day {d}: {sol.message}")
        y1 = sol.y[:, -1]
        h_new = y1[problem.ih]
        d_theta = volumes @ (vg.theta(h_new) - vg.theta(h))
        d_ss = vg.ss * (volumes @ vg.integral_se(h, h_new))
        bal["infiltration"][d] = day["rain_mm"] + day["irrigation_mm"]
        bal["evaporation"][d] = ep * _MM_PER_M
        bal["transpiration"][d] = y1[problem.iu].sum() * _MM_PER_M
        bal["drainage"][d] = y1[problem.i_drain] * _MM_PER_M
        bal["storage_change_ss"][d] = d_ss * _MM_PER_M
        bal["storage_change"][d] = (d_theta + d_ss) * _MM_PER_M
        h = h_new
        heads[d + 1] = h
    bal["balance_error"] = (
        bal["infiltration"]
        - bal["evaporation"]
        - bal["transpiration"]
        - bal["drainage"]
        - bal["storage_change"]
    )
    return heads, bal
