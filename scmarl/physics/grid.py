"""The vertical node grid of a soil column and the depth-weighted averages taken on it.

Depth ``d`` is positive downward; node 0 is at the surface, the last node at the bottom. The
solver is a node-centred finite-volume scheme: interior nodes own a layer of thickness Δd,
the two boundary nodes half of that.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from scmarl.settings.estimation import DEFAULT_SENSOR_DEPTH

#: Column depth [m] (paper §5.1: 0.50 m).
DEFAULT_COLUMN_DEPTH = 0.50
#: Number of nodes (paper §5.1: 21, Δd = 0.025 m).
DEFAULT_N_NODES = 21
#: θ_RZ quarter weights, top to bottom (paper §4.2.3).
ROOT_ZONE_QUARTER_WEIGHTS = (0.4, 0.3, 0.2, 0.1)
# A node this close to a boundary (relative to Δd) counts as lying on it.
_ON_BOUNDARY = 1e-9


@dataclass(frozen=True)
class Grid:
    """Equally spaced nodes over a column.

    Attributes:
        depth: column depth [m].
        n_nodes: number of nodes, including both boundary nodes.

    Examples:
        >>> g = Grid()
        >>> g.dz, g.n_nodes, float(g.volumes.sum())
        (0.025, 21, 0.5)
    """

    depth: float = DEFAULT_COLUMN_DEPTH
    n_nodes: int = DEFAULT_N_NODES

    def __post_init__(self) -> None:
        if not (self.depth > 0 and self.depth == self.depth):
            raise ValueError(f"Grid.depth must be > 0 m; got {self.depth}")
        if int(self.n_nodes) != self.n_nodes or self.n_nodes < 3:
            raise ValueError(f"Grid.n_nodes must be an integer >= 3; got {self.n_nodes}")

    @property
    def dz(self) -> float:
        """Node spacing Δd [m]."""
        return self.depth / (self.n_nodes - 1)

    def depths_tensor(self, dtype=torch.float64, device=None) -> Tensor:
        """Node depths [m], shape ``[n_nodes]``."""
        return torch.linspace(0.0, self.depth, self.n_nodes, dtype=dtype, device=device)

    @property
    def depths(self) -> Tensor:
        return self.depths_tensor()

    def volumes_tensor(self, dtype=torch.float64, device=None) -> Tensor:
        """Layer thickness owned by each node [m] (Δd inside, Δd/2 at both ends)."""
        v = torch.full((self.n_nodes,), self.dz, dtype=dtype, device=device)
        v[0] = v[-1] = 0.5 * self.dz
        return v

    @property
    def volumes(self) -> Tensor:
        return self.volumes_tensor()

    def sensor_weights(
        self, sensor_depth: float = DEFAULT_SENSOR_DEPTH, dtype=torch.float64, device=None
    ) -> Tensor:
        """Weights of the sensor average: plain mean over the nodes with depth ≤ sensor_depth."""
        if not 0 < sensor_depth <= self.depth:
            raise ValueError(f"sensor_depth must lie in (0, {self.depth}] m; got {sensor_depth}")
        d = self.depths_tensor(dtype, device)
        inside = (d <= sensor_depth + _ON_BOUNDARY * self.dz).to(dtype)
        return inside / inside.sum()

    def root_zone_weights(self, root_depth: Tensor) -> Tensor:
        """Weights w with θ_RZ = Σ w·θ for each column's rooting depth.

        [0, z_r] is split into four equal quarters; each quarter's mean is over the nodes whose
        depth lies in it (a node on a quarter boundary counts in both), and θ_RZ weights the
        quarters 0.4/0.3/0.2/0.1 (paper §4.2.3).

        Args:
            root_depth: rooting depth z_r [m], shape ``[*batch]``.

        Returns:
            Tensor ``[*batch, n_nodes]`` whose rows sum to 1.

        Raises:
            ValueError: if a quarter holds no node (grid too coarse for this z_r) or z_r is out of
                (0, depth].
        """
        root_depth = torch.as_tensor(root_depth)
        check_root_depth(root_depth, self.depth)
        d = self.depths_tensor(root_depth.dtype, root_depth.device)
        zr = root_depth.unsqueeze(-1)
        tol = _ON_BOUNDARY * self.dz
        w = torch.zeros(*root_depth.shape, self.n_nodes, dtype=d.dtype, device=d.device)
        for q, weight in enumerate(ROOT_ZONE_QUARTER_WEIGHTS):
            lo, hi = zr * q / 4.0, zr * (q + 1) / 4.0
            member = ((d >= lo - tol) & (d <= hi + tol)).to(d.dtype)
            count = member.sum(-1, keepdim=True)
            if bool(torch.any(count == 0)):
                raise ValueError(
                    f"root zone quarter {q + 1} contains no node: the grid (dz={self.dz} m) is "
                    "too coarse for the rooting depth"
                )
            w = w + weight * member / count
        return w


def check_root_depth(root_depth: Tensor, column_depth: float) -> None:
    """Raise ``ValueError`` unless every rooting depth lies in (0, column_depth]."""
    bad = ~torch.isfinite(root_depth) | (root_depth <= 0) | (root_depth > column_depth + 1e-12)
    if bool(torch.any(bad)):
        raise ValueError(
            f"root_depth must lie in (0, {column_depth}] m (the column depth); got "
            f"{root_depth[bad].flatten()[:5].tolist()}"
        )
