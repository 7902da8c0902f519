"""θ(h) profiles and depth-weighted means over a layer: the one home of θ_RZ.

* :func:`nodal_theta` / :func:`theta_profile`: θ(h) per node (van Genuchten), from soil
  parameters already shaped with a node axis or from per-zone parameters.
* :func:`layer_mean`: Σ w·θ over the nodes, the depth-weighted mean of a layer for weights that
  sum to 1: the root zone (:meth:`~scmarl.physics.grid.Grid.root_zone_weights`, paper §4.2.3
  quarter weights) or a sensor's top layer (:meth:`~scmarl.physics.grid.Grid.sensor_weights`).
* :func:`root_zone_moisture`: θ_RZ per zone from heads.

The environment, the sensor and the season runner, the horizon rollouts, the MPC's physics
model and the surrogate's training data all compute θ and θ_RZ with these functions.
"""

from __future__ import annotations

import functools

import torch
from torch import Tensor

from scmarl.physics.grid import Grid
from scmarl.physics.hydraulics import SoilParameters, water_content

#: Rooting depths whose θ_RZ weights :func:`root_zone_moisture` keeps (one per season day).
ROOT_ZONE_WEIGHT_CACHE_SIZE = 512


def nodal_theta(heads: Tensor, soil_nodal: SoilParameters) -> Tensor:
    """θ(h) of ``heads [..., N]`` with soil parameters already shaped with a node axis."""
    s = soil_nodal
    return water_content(heads, s.theta_r, s.theta_s, s.alpha, s.n)


def layer_mean(theta: Tensor, weights: Tensor) -> Tensor:
    """Depth-weighted mean Σ w·θ over the last (node) axis; ``weights`` broadcast to ``theta``."""
    return (weights * theta).sum(-1)


def theta_profile(heads: Tensor, soil: SoilParameters) -> Tensor:
    """θ(h) per node, ``heads [M, N]`` with per-zone ``soil`` ``[M]``."""
    return nodal_theta(heads, soil.nodal())


def root_zone_moisture(
    heads: Tensor, soil: SoilParameters, grid: Grid, root_depth: Tensor | float
) -> Tensor:
    """θ_RZ per zone (paper §4.2.3 quarter weights), ``heads [M, N]`` → ``[M]``.

    Examples:
        >>> from scmarl.field import Field
        >>> f = Field.lethbridge()
        >>> th = root_zone_moisture(f.initial_heads(), f.soil_parameters(), f.grid, 0.5)
        >>> [round(v, 4) for v in th.tolist()]
        [0.2282, 0.2282, 0.2576]
    """
    if isinstance(root_depth, int | float):
        # One rooting depth for every zone (the season runner's case): the weights depend on
        # it and the grid only, so they are computed once per depth.
        w = _scalar_root_zone_weights(grid, float(root_depth), heads.dtype, heads.device)
    else:
        zr = torch.as_tensor(root_depth, dtype=heads.dtype, device=heads.device)
        w = grid.root_zone_weights(zr.expand(heads.shape[:-1]))
    return layer_mean(theta_profile(heads, soil), w)


@functools.lru_cache(maxsize=ROOT_ZONE_WEIGHT_CACHE_SIZE)
def _scalar_root_zone_weights(grid: Grid, root_depth: float, dtype, device) -> Tensor:
    """θ_RZ weights ``[N]`` of one rooting depth (cached; the tensor is never modified)."""
    return grid.root_zone_weights(torch.tensor(root_depth, dtype=dtype, device=device))
