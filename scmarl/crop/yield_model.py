"""Predicted yield (FAO-33, Doorenbos–Kassam) and irrigation water-use efficiency (docs/model.md).

    Y_a = Y_m [1 − k_y + k_y · ET_c / ET_m]           (paper Appendix C)
    ET_m = Σ_t Kc_t · ET0_t                           (maximum seasonal crop ET)
    ET_c = Σ_t ρ(θ_RZ,t) · Kc_t · ET0_t                (stressed seasonal crop ET, daily ρ)

with :data:`DEFAULT_MAX_YIELD_KG_M2` Y_m = 0.88 kg/m² and :data:`DEFAULT_YIELD_RESPONSE_FACTOR`
k_y = 1.15 (Bennett & Harms 2011, as used in the paper). Because k_y > 1, severe stress
(ET_c/ET_m < 1 − 1/k_y ≈ 0.13) would make the formula negative; the yield is clipped at 0 there
(:func:`predicted_yield`), as a crop cannot yield less than nothing.

IWUE [kg/m³], yield per unit of irrigation water, two clearly named conventions:

* :func:`iwue_paper` — the paper's tables: field yield / total irrigation *summed over zones*
  [m] (docs/model.md explains why the tables must sum the zones' depths);
* :func:`iwue_physical` — field yield / area-weighted *mean* irrigation depth [m].

The field yield is the area-weighted mean of the zone yields. Every function is batched over any
leading dimensions.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from scmarl.physics.units import MM_PER_M
from scmarl.physics.uptake import StressParameters, stress_factor

#: Maximum potential yield Y_m [kg/m²] (paper Appendix C).
DEFAULT_MAX_YIELD_KG_M2 = 0.88
#: Yield response factor k_y [-] (paper Appendix C).
DEFAULT_YIELD_RESPONSE_FACTOR = 1.15


def seasonal_crop_et(
    theta_rz: Tensor, kc: Tensor, et0_mm: Tensor, stress: StressParameters
) -> tuple[Tensor, Tensor]:
    """ET_c per zone and ET_m over a season [mm].

    Args:
        theta_rz: root-zone moisture θ_RZ ``[*batch, n_days, M]``.
        kc: crop coefficient ``[*batch, n_days]``.
        et0_mm: reference ET ``[*batch, n_days]`` [mm/day].
        stress: per-zone ρ(θ) parameters, each ``[M]`` (e.g. ``Field.stress_parameters()``).

    Returns:
        ``(et_c [*batch, M], et_m [*batch])``.

    Examples:
        >>> p = StressParameters(*torch.tensor([[0.12], [0.2], [0.28], [0.4]], dtype=torch.float64))
        >>> th = torch.tensor([[0.24], [0.16]], dtype=torch.float64)  # day 1: rho=1, day 2: 0.5
        >>> one = torch.ones(2, dtype=torch.float64)
        >>> seasonal_crop_et(th, one, 4 * one, p)
        (tensor([6.], dtype=torch.float64), tensor(8., dtype=torch.float64))
    """
    if theta_rz.dim() < 2 or theta_rz.shape[:-1] != torch.broadcast_shapes(
        theta_rz.shape[:-1], kc.shape
    ):
        raise ValueError(
            f"theta_rz must be [*batch, n_days, M] matching kc [*batch, n_days]; got "
            f"{tuple(theta_rz.shape)} and {tuple(kc.shape)}"
        )
    if bool(torch.any(kc < 0)) or bool(torch.any(et0_mm < 0)):
        raise ValueError("Kc and ET0 must be >= 0")
    demand = kc * et0_mm
    rho = stress_factor(theta_rz, stress)
    et_c = (rho * demand.unsqueeze(-1)).sum(-2)
    return et_c, demand.sum(-1)


def predicted_yield(
    et_c: Tensor,
    et_m: Tensor,
    y_max: float = DEFAULT_MAX_YIELD_KG_M2,
    k_y: float = DEFAULT_YIELD_RESPONSE_FACTOR,
) -> Tensor:
    """Y_a = max(Y_m [1 − k_y + k_y ET_c/ET_m], 0) [kg/m²].

    Args:
        et_c: seasonal stressed crop ET [mm], ``[*batch]`` or per zone ``[*batch, M]``.
        et_m: seasonal maximum crop ET (> 0) [mm], ``[*batch]``; when ``et_c`` has one more
            dimension, ``et_m`` is broadcast over its last (zone) axis.
        y_max: Y_m [kg/m²].
        k_y: yield response factor.

    Examples:
        >>> predicted_yield(torch.tensor([300.0, 270.0, 0.0]), torch.tensor(300.0))
        tensor([0.8800, 0.7788, 0.0000])
    """
    et_c = torch.as_tensor(et_c)
    et_m = torch.as_tensor(et_m, dtype=et_c.dtype, device=et_c.device)
    if not bool(torch.all(et_m > 0)):
        raise ValueError("ET_m must be > 0 (a season with no crop water demand has no yield model)")
    if bool(torch.any(et_c < 0)):
        raise ValueError("ET_c must be >= 0")
    ratio = et_c / (et_m if et_c.dim() <= et_m.dim() else et_m.unsqueeze(-1))
    return torch.clamp(y_max * (1.0 - k_y + k_y * ratio), min=0.0)


def field_mean(per_zone: Tensor, area_weights: Tensor) -> Tensor:
    """Area-weighted mean over the last (zone) axis; weights are normalised to sum to 1."""
    w = torch.as_tensor(area_weights, dtype=per_zone.dtype, device=per_zone.device)
    if w.dim() != 1 or w.shape[0] != per_zone.shape[-1] or not bool(torch.all(w > 0)):
        raise ValueError(f"area_weights must be positive, shape [{per_zone.shape[-1]}]")
    return (per_zone * (w / w.sum())).sum(-1)


def _check_irrigation(irrigation_m: Tensor) -> None:
    if bool(torch.any(irrigation_m < 0)):
        raise ValueError("irrigation depths must be >= 0")


def iwue_paper(field_yield: Tensor, irrigation_m: Tensor) -> Tensor:
    """Paper convention: field yield [kg/m²] / Σ_zones seasonal irrigation [m] → kg/m³.

    Args:
        field_yield: ``[*batch]``.
        irrigation_m: seasonal irrigation depth per zone ``[*batch, M]`` [m].

    Raises:
        ValueError: if a total irrigation is 0 (IWUE undefined) or a depth is negative.

    Examples:
        >>> iwue_paper(torch.tensor(0.88), torch.tensor([0.26, 0.26, 0.28]))
        tensor(1.1000)
    """
    _check_irrigation(irrigation_m)
    total = irrigation_m.sum(-1)
    if not bool(torch.all(total > 0)):
        raise ValueError("IWUE is undefined for a season without irrigation (total = 0 m)")
    return field_yield / total


def iwue_physical(field_yield: Tensor, irrigation_m: Tensor, area_weights: Tensor) -> Tensor:
    """Physical convention: field yield / area-weighted mean irrigation depth [m] → kg/m³.

    Examples:
        >>> iwue_physical(torch.tensor(0.88), torch.tensor([0.2, 0.4]), torch.tensor([1.0, 1.0]))
        tensor(2.9333)
    """
    _check_irrigation(irrigation_m)
    depth = field_mean(irrigation_m, area_weights)
    if not bool(torch.all(depth > 0)):
        raise ValueError("IWUE is undefined for a season without irrigation (mean depth = 0 m)")
    return field_yield / depth


class SeasonYield(NamedTuple):
    """Season metrics (docs/evaluation.md), batched over leading dimensions.

    Attributes:
        et_c_mm: stressed seasonal crop ET per zone ``[*batch, M]``.
        et_m_mm: maximum seasonal crop ET ``[*batch]``.
        zone_yield: Y_a per zone ``[*batch, M]`` [kg/m²].
        field_yield: area-weighted mean yield ``[*batch]`` [kg/m²].
        irrigation_total_m: irrigation summed over zones ``[*batch]`` [m] (paper convention).
        irrigation_mean_m: area-weighted mean irrigation depth ``[*batch]`` [m].
        iwue_paper: field_yield / irrigation_total_m [kg/m³]; ``None`` without irrigation.
        iwue_physical: field_yield / irrigation_mean_m [kg/m³]; ``None`` without irrigation.
    """

    et_c_mm: Tensor
    et_m_mm: Tensor
    zone_yield: Tensor
    field_yield: Tensor
    irrigation_total_m: Tensor
    irrigation_mean_m: Tensor
    iwue_paper: Tensor | None
    iwue_physical: Tensor | None


def season_yield(
    theta_rz: Tensor,
    kc: Tensor,
    et0_mm: Tensor,
    stress: StressParameters,
    area_weights: Tensor,
    irrigation_mm: Tensor | None = None,
    y_max: float = DEFAULT_MAX_YIELD_KG_M2,
    k_y: float = DEFAULT_YIELD_RESPONSE_FACTOR,
) -> SeasonYield:
    """Yield and IWUE of a season in one call.

    Args:
        theta_rz: daily θ_RZ ``[*batch, n_days, M]``.
        kc: daily Kc ``[*batch, n_days]``.
        et0_mm: daily ET0 ``[*batch, n_days]`` [mm].
        stress: per-zone stress parameters ``[M]`` (``Field.stress_parameters()``).
        area_weights: zone area weights ``[M]`` (``Field.area_weights``).
        irrigation_mm: daily applied irrigation ``[*batch, n_days, M]`` [mm]; if ``None``
            (or summing to zero) the IWUE fields are ``None``.
        y_max: Y_m [kg/m²].
        k_y: yield response factor.

    Examples:
        >>> from scmarl.field import Field
        >>> f = Field.lethbridge()
        >>> th = torch.full((10, 3), 0.25, dtype=torch.float64)   # inside every band
        >>> r = season_yield(th, torch.ones(10, dtype=torch.float64),
        ...                  torch.full((10,), 5.0, dtype=torch.float64),
        ...                  f.stress_parameters(), f.area_weights,
        ...                  torch.full((10, 3), 10.0, dtype=torch.float64))
        >>> float(r.field_yield), round(float(r.iwue_paper), 4), round(float(r.iwue_physical), 4)
        (0.88, 2.9333, 8.8)
    """
    et_c, et_m = seasonal_crop_et(theta_rz, kc, et0_mm, stress)
    zy = predicted_yield(et_c, et_m, y_max, k_y)
    fy = field_mean(zy, area_weights)
    if irrigation_mm is None:
        zeros = torch.zeros_like(fy)
        return SeasonYield(et_c, et_m, zy, fy, zeros, zeros, None, None)
    irr_m = irrigation_mm.sum(-2) / MM_PER_M
    _check_irrigation(irr_m)
    total = irr_m.sum(-1)
    mean = field_mean(irr_m, area_weights)
    if bool(torch.all(total > 0)):
        ip, iph = iwue_paper(fy, irr_m), iwue_physical(fy, irr_m, area_weights)
    else:
        ip = iph = None
    return SeasonYield(et_c, et_m, zy, fy, total, mean, ip, iph)
