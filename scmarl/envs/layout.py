"""How a field's M zones map onto agent groups (:class:`ZoneLayout`), written down once.

The environment owns one layout (:attr:`scmarl.envs.IrrigationEnv.layout`); the agents, the
losses, the observation scaling and the training metrics read it instead of branching on the
layout's name:

* ``"groups"``: one group per zone (``zone_1 … zone_M``), each with one agent;
* ``"stacked"``: ONE zone group (``"zones"``) whose agent dimension holds the M zones.

Every per-zone tensor ``[*batch, M, *feature]`` is split into the zone groups
(:meth:`ZoneLayout.split`) and gathered back (:meth:`ZoneLayout.gather`) by the zones each group
holds (:meth:`ZoneLayout.zone_slice`), so code written for one layout works for the other.

Examples:
    >>> from scmarl.settings.env import IrrigationEnvConfig
    >>> groups = ZoneLayout.from_config(IrrigationEnvConfig(), 3)
    >>> groups.zone_groups, groups.group_size("zone_2"), groups.zone_slice("zone_2")
    (('zone_1', 'zone_2', 'zone_3'), 1, slice(1, 2, None))
    >>> stacked = ZoneLayout.from_config(IrrigationEnvConfig(zone_layout="stacked"), 3)
    >>> stacked.zone_groups, stacked.group_size("zones"), stacked.zone_slice("zones")
    (('zones',), 3, slice(0, 3, None))
    >>> import torch
    >>> values = torch.arange(6.0).reshape(2, 3)  # [B, M]
    >>> [v.shape for v in groups.split(values).values()], stacked.split(values)["zones"].shape
    ([torch.Size([2, 1]), torch.Size([2, 1]), torch.Size([2, 1])], torch.Size([2, 3]))
    >>> torch.equal(groups.gather(groups.split(values)), values)
    True
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from scmarl.settings.env import ZONE_LAYOUTS

if TYPE_CHECKING:
    from torch import Tensor

    from scmarl.settings.env import IrrigationEnvConfig


@dataclass(frozen=True)
class ZoneLayout:
    """The groups of a field's agents and which zones each zone group holds.

    Attributes:
        kind: ``"groups"`` or ``"stacked"`` (:data:`~scmarl.settings.env.ZONE_LAYOUTS`).
        coordinator_group: the coordinator's group.
        zone_groups: the zone groups: M names (``"groups"``) or one (``"stacked"``).
        zone_agents: one name per zone (the groups, or the agents of the stacked group).
    """

    kind: str
    coordinator_group: str
    zone_groups: tuple[str, ...]
    zone_agents: tuple[str, ...]

    def __post_init__(self) -> None:
        if self.kind not in ZONE_LAYOUTS:
            raise ValueError(f"zone layout must be one of {ZONE_LAYOUTS}, got {self.kind!r}")
        want = 1 if self.kind == "stacked" else len(self.zone_agents)
        if len(self.zone_groups) != want:
            raise ValueError(
                f"the {self.kind!r} layout of {len(self.zone_agents)} zones has {want} zone "
                f"group(s), got {self.zone_groups}"
            )

    @classmethod
    def from_config(cls, config: IrrigationEnvConfig, n_zones: int) -> ZoneLayout:
        """The layout an env with ``config`` gives a field of ``n_zones`` zones."""
        return cls(
            config.zone_layout,
            config.coordinator_group,
            tuple(config.zone_group_names(n_zones)),
            tuple(config.zone_agent_names(n_zones)),
        )

    @property
    def stacked(self) -> bool:
        """Whether the zones form one group with an agent dimension."""
        return self.kind == "stacked"

    @property
    def n_zones(self) -> int:
        """M, the zones of the field."""
        return len(self.zone_agents)

    @property
    def groups(self) -> tuple[str, ...]:
        """Every group, the coordinator's first."""
        return (self.coordinator_group, *self.zone_groups)

    @property
    def group_map(self) -> dict[str, list[str]]:
        """Group name → agent names (torchrl's ``group_map``)."""
        out = {self.coordinator_group: [self.coordinator_group]}
        for g in self.zone_groups:
            out[g] = list(self.zone_agents[self.zone_slice(g)])
        return out

    def is_stacked_group(self, group: str) -> bool:
        """Whether ``group`` is the zone group of the stacked layout."""
        return self.stacked and group in self.zone_groups

    def zone_slice(self, group: str) -> slice:
        """The zones (a slice of ``0 … M−1``) a zone group holds.

        Raises:
            KeyError: not a zone group.
        """
        if group not in self.zone_groups:
            raise KeyError(f"unknown zone group {group!r}; the zone groups are {self.zone_groups}")
        if self.stacked:
            return slice(0, self.n_zones)
        i = self.zone_groups.index(group)
        return slice(i, i + 1)

    def group_size(self, group: str) -> int:
        """Agents in ``group`` (its agent dimension): M for the stacked zone group, else 1.

        Raises:
            KeyError: an unknown group.
        """
        if group == self.coordinator_group:
            return 1
        s = self.zone_slice(group)
        return s.stop - s.start

    def split(self, values: Tensor, dim: int = -1) -> dict[str, Tensor]:
        """Per-zone ``values`` (zones along ``dim``) → zone group → its zones' values (views)."""
        index = [slice(None)] * values.dim()
        out = {}
        for g in self.zone_groups:
            index[dim] = self.zone_slice(g)
            out[g] = values[tuple(index)]
        return out

    def gather(self, parts: Mapping[str, Tensor], dim: int = -1) -> Tensor:
        """The inverse of :meth:`split`: the zone groups' values concatenated along ``dim``."""
        import torch

        tensors = [parts[g] for g in self.zone_groups]
        return tensors[0] if len(tensors) == 1 else torch.cat(tensors, dim)

    def read(self, tensordict: Any, key: str) -> Tensor:
        """``(group, key)`` of every zone group, concatenated along the agent dimension:
        ``[*batch, M, *feature]`` (the tensordict's batch dimensions first)."""
        dim = tensordict.batch_dims
        return self.gather({g: tensordict.get((g, key)) for g in self.zone_groups}, dim)

    def write(self, tensordict: Any, key: str, values: Tensor) -> Any:
        """Write per-zone ``values`` ``[*batch, M, *feature]`` into ``(group, key)`` of every
        zone group (copies); returns the tensordict."""
        for g, part in self.split(values, tensordict.batch_dims).items():
            tensordict.set((g, key), part.clone())
        return tensordict
