"""Soil-moisture sensor model (paper §6.1.2; docs/model.md).

One observation per zone per day: the plain mean of θ over the nodes in the top
:data:`~scmarl.physics.grid.DEFAULT_SENSOR_DEPTH` (0.25 m), plus N(0, σ²) noise with
σ = :data:`DEFAULT_SENSOR_NOISE_STD` (0.0008) in the season-long evaluation. θ(h) and the
root-zone moisture θ_RZ (:func:`root_zone_moisture`) live in :mod:`scmarl.physics.root_zone`.
"""

from __future__ import annotations

import torch
from torch import Tensor

from scmarl.field import Field
from scmarl.physics.root_zone import (
    ROOT_ZONE_WEIGHT_CACHE_SIZE,
    layer_mean,
    root_zone_moisture,
    theta_profile,
)
from scmarl.rng import randn
from scmarl.settings.estimation import DEFAULT_SENSOR_NOISE_STD, SensorConfig

# θ(h) and θ_RZ live in scmarl.physics.root_zone; the names are kept here for older imports.
__all__ = [
    "DEFAULT_SENSOR_NOISE_STD",
    "ROOT_ZONE_WEIGHT_CACHE_SIZE",
    "SensorConfig",
    "SoilMoistureSensor",
    "root_zone_moisture",
    "theta_profile",
]


class SoilMoistureSensor:
    """One remote sensor per zone: top-layer mean θ, optionally noisy.

    Args:
        field: the field (grid and per-zone soil).
        config: sensor settings.
        dtype: floating dtype.
        device: device of the tensors.

    Examples:
        >>> f = Field.lethbridge()
        >>> sensor = SoilMoistureSensor(f, SensorConfig(noise_std=0.0))
        >>> [round(v, 4) for v in sensor.expected(f.initial_heads()).tolist()]
        [0.2282, 0.2282, 0.2576]
    """

    def __init__(
        self,
        field: Field,
        config: SensorConfig | None = None,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
    ):
        self.field = field
        self.config = config or SensorConfig()
        self.soil = field.soil_parameters(dtype, device)
        self.weights = field.grid.sensor_weights(self.config.depth, dtype, device)

    def expected(self, heads: Tensor) -> Tensor:
        """Noise-free observation H(x) ``[M]`` of heads ``[M, N]`` (differentiable)."""
        return layer_mean(theta_profile(heads, self.soil), self.weights)

    def jacobian(self, heads: Tensor) -> tuple[Tensor, Tensor]:
        """(H(x) ``[M]``, C = ∂H/∂x ``[M, N]``) by autograd (zones are independent)."""
        with torch.enable_grad():
            x = heads.detach().clone().requires_grad_(True)
            y = self.expected(x)
            (c,) = torch.autograd.grad(y.sum(), x)
        return y.detach(), c

    def observe(self, heads: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """Noisy observation ``[M]``: H(x) + N(0, noise_std²), drawn from ``generator``."""
        y = self.expected(heads.detach())
        if self.config.noise_std == 0:
            return y
        return y + self.config.noise_std * randn(y.shape, generator, y.dtype, y.device)
