"""Root water uptake: the Feddes-type stress factor ρ(θ) and the triangular uptake profile."""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

#: Head at the anaerobic point [m]; θ_an = θ(h = −0.1 m) (paper Appendix C).
DEFAULT_ANAEROBIC_HEAD = -0.1


class StressParameters(NamedTuple):
    """Per-column water contents that shape ρ(θ), each ``[*batch]``.

    ρ = 0 at θ ≤ θ_wp, rises linearly to 1 at ν_lo, stays 1 on [ν_lo, ν_hi], falls linearly to
    0 at θ_an and stays 0 above (paper Appendix C with its case list read as intended).

    Attributes:
        theta_wp: wilting point θ_wp.
        nu_lo: lower band edge ν_lo (start of optimal uptake).
        nu_hi: upper band edge ν_hi (end of optimal uptake).
        theta_an: anaerobic point θ_an.
    """

    theta_wp: Tensor
    nu_lo: Tensor
    nu_hi: Tensor
    theta_an: Tensor

    def validate(self) -> None:
        ok = (self.theta_wp < self.nu_lo) & (self.nu_lo < self.nu_hi) & (self.nu_hi < self.theta_an)
        if not bool(torch.all(ok)):
            raise ValueError(
                "stress parameters must satisfy theta_wp < nu_lo < nu_hi < theta_an; got "
                f"theta_wp={self.theta_wp.tolist()}, nu_lo={self.nu_lo.tolist()}, "
                f"nu_hi={self.nu_hi.tolist()}, theta_an={self.theta_an.tolist()}"
            )

    def nodal(self) -> StressParameters:
        return StressParameters(*[t.unsqueeze(-1) for t in self])

    def index(self, idx: Tensor) -> StressParameters:
        return StressParameters(*[t[idx] for t in self])

    def to(self, *args, **kwargs) -> StressParameters:
        return StressParameters(*[t.to(*args, **kwargs) for t in self])


def stress_factor(theta: Tensor, p: StressParameters) -> Tensor:
    """ρ(θ) ∈ [0, 1] (``p`` broadcastable against ``theta``).

    Examples:
        >>> p = StressParameters(*map(torch.tensor, (0.12, 0.20, 0.28, 0.40)))
        >>> stress_factor(torch.tensor([0.10, 0.16, 0.24, 0.34, 0.45]), p)
        tensor([0.0000, 0.5000, 1.0000, 0.5000, 0.0000])
    """
    return stress_factor_and_slope(theta, p)[0]


def stress_factor_and_slope(theta: Tensor, p: StressParameters) -> tuple[Tensor, Tensor]:
    """ρ(θ) and dρ/dθ (one-sided slopes are used at the kinks)."""
    dry_slope = 1.0 / (p.nu_lo - p.theta_wp)
    wet_slope = -1.0 / (p.theta_an - p.nu_hi)
    dry = (theta - p.theta_wp) * dry_slope
    wet = (p.theta_an - theta) * (-wet_slope)
    one = torch.ones_like(theta)
    zero = torch.zeros_like(theta)
    rho = torch.where(
        theta < p.nu_lo,
        torch.clamp(dry, min=0.0),
        torch.where(theta > p.nu_hi, torch.clamp(wet, min=0.0), one),
    )
    slope = torch.where(
        (theta < p.nu_lo) & (theta > p.theta_wp),
        dry_slope * one,
        torch.where((theta > p.nu_hi) & (theta < p.theta_an), wet_slope * one, zero),
    )
    return rho, slope


def root_uptake_weights(depths: Tensor, volumes: Tensor, root_depth: Tensor) -> Tensor:
    """Discrete triangular uptake distribution, normalised so that Σ weights = 1.

    The continuous profile is b(d) = (2/z_r)(1 − d/z_r) for d ≤ z_r, 0 below (group's code). Node j
    takes the fraction ``V_j b(d_j) / Σ_k V_k b(d_k)`` of the potential transpiration, so an
    unstressed column transpires exactly T_p. On a grid where z_r falls on a node this equals the
    trapezoidal rule of b, which integrates the linear profile exactly.

    Args:
        depths: node depths ``[n_nodes]``.
        volumes: node layer thicknesses ``[n_nodes]``.
        root_depth: ``[*batch]`` rooting depths [m].

    Returns:
        ``[*batch, n_nodes]``.
    """
    zr = root_depth.unsqueeze(-1)
    b = torch.clamp(1.0 - depths / zr, min=0.0) * volumes
    return b / b.sum(-1, keepdim=True)
