"""Van Genuchten–Mualem soil hydraulics, batched in torch.

Units: pressure head ``h`` in m (negative when unsaturated), water content θ in m³/m³,
conductivity in m/day (the solver's time unit is the day).

Every function broadcasts: soil parameters of shape ``[*batch]`` are combined with heads of
shape ``[*batch, n_nodes]`` by the caller unsqueezing them (see :meth:`SoilParameters.nodal`).

The closed forms are written in log space so that they stay accurate both near saturation and
in very dry soil: with ``x = α|h|`` and ``p = xⁿ``

* ``Se = (1 + p)^(−m)``
* ``Se^(1/m) = 1/(1 + p)``, hence ``1 − (1 − Se^(1/m))^m = −expm1(−m·log1p(1/p))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import torch
from torch import Tensor

#: Mualem pore-connectivity parameter l (standard practice; docs/model.md).
DEFAULT_MUALEM_L = 0.5
#: Specific storage Ss [1/m] (the group's simulator code; docs/model.md).
DEFAULT_SPECIFIC_STORAGE = 1e-5
#: Width of the near-saturation band, in units of x = α|h|, over which K(h) is replaced by the
#: cubic Hermite curve from (x = 0, Ks, slope 0) to the Mualem value and slope at x = this value.
#: For n < 2 the Mualem K(h) has an infinite slope at saturation (K ≈ Ks(1 − 2x^(n−1))), on
#: which Newton's method cycles whenever a column saturates; the cubic keeps K continuously
#: differentiable. The band is |h| < 1e-3/α (0.23 mm for the Lethbridge soils); K differs there
#: by at most ≈ 2·(1e-3)^(n−1)·Ks (13 % for n = 1.4, within a quarter of a millimetre of
#: saturation); θ(h) is not modified, so the water balance is unaffected.
K_SATURATION_BAND = 1e-3


class SoilParameters(NamedTuple):
    """Per-column van Genuchten–Mualem parameters, each a tensor of shape ``[*batch]``.

    Attributes:
        theta_r: residual water content [-].
        theta_s: saturated water content [-].
        alpha: inverse air-entry scale α [1/m].
        n: pore-size distribution index n (> 1) [-].
        ks: saturated hydraulic conductivity [m/day].
        l: Mualem pore-connectivity parameter [-].
        ss: specific storage [1/m].

    Examples:
        >>> soil = SoilParameters.from_values(theta_r=0.078, theta_s=0.43, alpha=4.3, n=1.56,
        ...                                   ks=0.30)
        >>> float(water_content(torch.tensor([-1.0], dtype=torch.float64), *soil.nodal()[:4]))
        0.2281...
    """

    theta_r: Tensor
    theta_s: Tensor
    alpha: Tensor
    n: Tensor
    ks: Tensor
    l: Tensor
    ss: Tensor

    @classmethod
    def from_values(
        cls,
        theta_r,
        theta_s,
        alpha,
        n,
        ks,
        l=DEFAULT_MUALEM_L,
        ss=DEFAULT_SPECIFIC_STORAGE,
        *,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
    ) -> SoilParameters:
        """Build from floats, sequences or tensors (broadcast to a common shape)."""
        vals = [
            torch.as_tensor(v, dtype=dtype, device=device)
            for v in (theta_r, theta_s, alpha, n, ks, l, ss)
        ]
        vals = torch.broadcast_tensors(*vals)
        soil = cls(*[v.clone() for v in vals])
        soil.validate()
        return soil

    @property
    def shape(self) -> torch.Size:
        return self.theta_r.shape

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first physically invalid parameter."""
        checks = [
            ("n", self.n > 1.0, "must be > 1"),
            ("theta_s", self.theta_s > self.theta_r, "must exceed theta_r"),
            ("theta_r", self.theta_r >= 0.0, "must be >= 0"),
            ("theta_s", self.theta_s <= 1.0, "must be <= 1"),
            ("alpha", self.alpha > 0.0, "must be > 0"),
            ("ks", self.ks > 0.0, "must be > 0"),
            ("ss", self.ss >= 0.0, "must be >= 0"),
            ("l", torch.isfinite(self.l), "must be finite"),
        ]
        for name, ok, what in checks:
            if not bool(torch.all(ok & torch.isfinite(getattr(self, name)))):
                bad = getattr(self, name)[~(ok & torch.isfinite(getattr(self, name)))]
                raise ValueError(f"soil parameter {name} {what}; got {bad.tolist()}")

    def nodal(self) -> SoilParameters:
        """The same parameters with a trailing node axis, for broadcasting against heads."""
        return SoilParameters(*[t.unsqueeze(-1) for t in self])

    def to(self, *args, **kwargs) -> SoilParameters:
        return SoilParameters(*[t.to(*args, **kwargs) for t in self])

    def expand(self, *shape: int) -> SoilParameters:
        return SoilParameters(*[t.expand(*shape) for t in self])

    def index(self, idx: Tensor) -> SoilParameters:
        """Select columns of a flat (1-D) parameter set."""
        return SoilParameters(*[t[idx] for t in self])


def _log_scaled_suction(h: Tensor, alpha: Tensor) -> tuple[Tensor, Tensor]:
    """Return (log x, mask x>0) with x = α·max(−h, 0); log x is 0 where x = 0."""
    x = alpha * torch.clamp(-h, min=0.0)
    pos = x > 0
    lx = torch.log(torch.where(pos, x, torch.ones_like(x)))
    return lx, pos


def effective_saturation(h: Tensor, alpha: Tensor, n: Tensor) -> Tensor:
    """Se(h) = [1 + (α|h|)ⁿ]^(−m) for h < 0, 1 for h ≥ 0."""
    lx, pos = _log_scaled_suction(h, alpha)
    m = 1.0 - 1.0 / n
    p = torch.where(pos, torch.exp(n * lx), torch.zeros_like(lx))
    return torch.exp(-m * torch.log1p(p))


def water_content(h: Tensor, theta_r: Tensor, theta_s: Tensor, alpha: Tensor, n: Tensor) -> Tensor:
    """θ(h) = θr + (θs − θr)·Se(h)."""
    return theta_r + (theta_s - theta_r) * effective_saturation(h, alpha, n)


def pressure_head(
    theta: Tensor, theta_r: Tensor, theta_s: Tensor, alpha: Tensor, n: Tensor
) -> Tensor:
    """Inverse retention curve h(θ) for θr < θ ≤ θs (returns 0 at θ = θs).

    Raises:
        ValueError: if any θ lies outside (θr, θs].
    """
    if bool(torch.any((theta <= theta_r) | (theta > theta_s) | ~torch.isfinite(theta))):
        raise ValueError("pressure_head: theta must lie in (theta_r, theta_s]")
    se = (theta - theta_r) / (theta_s - theta_r)
    m = 1.0 - 1.0 / n
    # (α|h|)ⁿ = Se^(−1/m) − 1, computed as expm1 for accuracy near saturation.
    p = torch.expm1(-torch.log(se) / m)
    return -torch.pow(torch.clamp(p, min=0.0), 1.0 / n) / alpha


def hydraulic_conductivity(
    h: Tensor, ks: Tensor, alpha: Tensor, n: Tensor, l: Tensor | float = DEFAULT_MUALEM_L
) -> Tensor:
    """Mualem K(h) = Ks·Se^l·[1 − (1 − Se^(1/m))^m]² [m/day]."""
    return hydraulic_functions(h, ks, alpha, n, l, derivatives=False)[1]


def capacity(h: Tensor, theta_r: Tensor, theta_s: Tensor, alpha: Tensor, n: Tensor) -> Tensor:
    """Moisture capacity dθ/dh [1/m] (without specific storage)."""
    return hydraulic_functions(
        h, torch.ones_like(alpha), alpha, n, DEFAULT_MUALEM_L, theta_r, theta_s, derivatives=True
    )[2]


def hydraulic_functions(
    h: Tensor,
    ks: Tensor,
    alpha: Tensor,
    n: Tensor,
    l: Tensor | float,
    theta_r: Tensor | None = None,
    theta_s: Tensor | None = None,
    *,
    derivatives: bool = True,
    band: tuple[Tensor, Tensor] | None = None,
) -> tuple[Tensor, ...]:
    """Se, K and, optionally, dθ/dh and dK/dh in one pass sharing the transcendental terms.

    ``band`` may hold :func:`saturation_band` of the same soil, precomputed (it depends on the
    soil only).

    Returns:
        ``(se, k)`` or ``(se, k, dtheta_dh, dk_dh)``; ``dtheta_dh`` needs ``theta_r``/``theta_s``.
    """
    m = 1.0 - 1.0 / n
    x = alpha * torch.clamp(-h, min=0.0)
    pos = x > 0
    xs = torch.where(pos, x, torch.ones_like(x))
    p = torch.where(pos, torch.exp(n * torch.log(xs)), torch.zeros_like(x))
    log1p_p = torch.log1p(p)
    se = torch.exp(-m * log1p_p)
    k, dk_dx = _mualem(xs, pos, p, log1p_p, se, ks, n, m, l, derivatives)
    # Near saturation, K is the cubic Hermite interpolant in x between (0, Ks, slope 0) and the
    # Mualem value and slope at x = K_SATURATION_BAND: C¹ everywhere, unlike Mualem for n < 2.
    xb = K_SATURATION_BAND
    k_b, dkdx_b = band if band is not None else saturation_band(ks, n, l)
    s = x / xb
    in_band = s < 1.0
    s2 = s * s
    s3 = s2 * s
    k_band = (2 * s3 - 3 * s2 + 1) * ks + (3 * s2 - 2 * s3) * k_b + (s3 - s2) * xb * dkdx_b
    k = torch.where(in_band, k_band, k)
    if not derivatives:
        return se, k
    # dθ/dh = −α Δθ dSe/dx, with dSe/dx = −m n Se x^(n−1)/(1+p) (zero at saturation).
    dse_dx = -m * n * se * (p / xs) / (1.0 + p)
    dtheta = None if theta_r is None else -(theta_s - theta_r) * alpha * dse_dx
    dkdx_band = ((6 * s2 - 6 * s) * (ks - k_b) + (3 * s2 - 2 * s) * xb * dkdx_b) / xb
    dk_dx = torch.where(in_band, dkdx_band, dk_dx)
    dk = torch.where(pos, -alpha * dk_dx, torch.zeros_like(dk_dx))  # K = Ks for h >= 0
    return se, k, dtheta, dk


def saturation_band(ks: Tensor, n: Tensor, l: Tensor | float) -> tuple[Tensor, Tensor]:
    """Mualem K and dK/dx at the edge x = K_SATURATION_BAND of the near-saturation band."""
    xb = K_SATURATION_BAND
    m = 1.0 - 1.0 / n
    xbt = torch.full_like(n, xb)
    pb = torch.exp(n * math.log(xb))
    log1p_pb = torch.log1p(pb)
    pos = torch.ones_like(xbt, dtype=torch.bool)
    return _mualem(xbt, pos, pb, log1p_pb, torch.exp(-m * log1p_pb), ks, n, m, l, True)


def _mualem(xs, pos, p, log1p_p, se, ks, n, m, l, derivatives):
    """Mualem K and dK/dx (x = α|h|, ``xs`` = x where x > 0, else 1) from shared terms."""
    inv_p = torch.where(pos, 1.0 / p, torch.zeros_like(p))
    # 1 − (1 − Se^(1/m))^m = 1 − (p/(1+p))^m = −expm1(−m·log1p(1/p)); equals 1 at p = 0.
    f = -torch.expm1(-m * torch.log1p(inv_p))
    f = torch.where(pos, f, torch.ones_like(f))
    se_l = torch.exp(-l * m * log1p_p)
    k = ks * se_l * f * f
    if not derivatives:
        return k, None
    # dSe/dx = −m n Se x^(n−1)/(1+p);  df/dx = −m n x^(n−2) (1+p)^(−1−m) = −m n (p/x²) Se/(1+p).
    se_over = se / (1.0 + p)
    dse_dx = -m * n * (p / xs) * se_over
    df_dx = -m * n * (p / (xs * xs)) * se_over
    dk_dx = ks * (l * se_l / se * f * f * dse_dx + 2.0 * se_l * f * df_dx)
    return k, dk_dx


@dataclass(frozen=True)
class VanGenuchten:
    """One soil's van Genuchten–Mualem parameters as plain floats (for configuration files).

    Attributes:
        theta_r: residual water content [-].
        theta_s: saturated water content [-].
        alpha: α [1/m].
        n: n [-], > 1.
        ks: saturated conductivity [m/day].
        l: Mualem pore-connectivity parameter.
        ss: specific storage [1/m].
    """

    theta_r: float
    theta_s: float
    alpha: float
    n: float
    ks: float
    l: float = DEFAULT_MUALEM_L
    ss: float = DEFAULT_SPECIFIC_STORAGE

    def __post_init__(self) -> None:
        SoilParameters.from_values(*[getattr(self, f.name) for f in fields(self)])

    def theta(self, h: float) -> float:
        """θ at head ``h`` [m]."""
        t = torch.tensor([h], dtype=torch.float64)
        return float(water_content(t, self.theta_r, self.theta_s, self.alpha, self.n)[0])

    def head(self, theta: float) -> float:
        """Head [m] at water content ``theta``."""
        t = torch.tensor([theta], dtype=torch.float64)
        return float(pressure_head(t, self.theta_r, self.theta_s, self.alpha, self.n)[0])
