"""One object per training algorithm: what differs between SCMARL, DMARL and the baselines.

Each algorithm is one class, registered by name in :data:`ALGORITHMS`; the trainer, the
losses and :func:`scmarl.modules.make_agents` look the name up here and call its hooks, in the
spirit of BenchMARL's ``_get_loss`` / ``process_batch``:

* :meth:`Algorithm.build_agents`: its groups, keys and networks (an
  :class:`~scmarl.modules.Agents`), called by :meth:`Algorithm.make_agents`, which first checks
  the zone layout;
* :meth:`Algorithm.make_losses`: one ``ClipPPOLoss`` (and its GAE) per learning group
  (:func:`scmarl.losses.ppo.make_group_losses`);
* :meth:`Algorithm.process_batch`: what it does to a collected batch before the advantages
  (SCMARL: the successor states with c⁺; the centralized agent: its reward);
* :meth:`Algorithm.metrics`: its own per-update metrics;
* :meth:`Algorithm.unit_runs`: the training runs one seed of it consists of (itself, or, for
  :class:`Decentralized`, one run of the one-zone centralized agent per zone).

The classes: :class:`SCMARL` (coordinator + zones that see c), :class:`DMARL` (the same
without c), :class:`Centralized` (one hybrid agent) and :class:`Decentralized` (one
centralized agent per zone, trained zone by zone). A new algorithm is one subclass and one
:func:`register_algorithm` call.

This module sits above the agents and losses (it builds on both) and below training.

Examples:
    >>> sorted(ALGORITHMS)
    ['centralized', 'decentralized', 'dmarl', 'scmarl']
    >>> get_algorithm("scmarl").supports_stacked, get_algorithm("centralized").supports_stacked
    (True, False)
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, ClassVar

from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from scmarl.envs.rewards import DEFAULT_BETA_CA, DEFAULT_R_C
from scmarl.envs.transforms import augment_next_state, unwrap_irrigation_env
from scmarl.losses import ppo as ppo_lib
from scmarl.modules.agents import (
    CENTRALIZED_GROUP,
    Agents,
    make_centralized_agents,
    make_coordinated_agents,
)

#: Zone i of a ``"decentralized"`` run trains with seed ``seed + i·ZONE_SEED_STRIDE`` (zones with
#: identical soils would otherwise get identical agents: independent training, paper §6.3.2).
ZONE_SEED_STRIDE = 1000
#: Sub-folder of a ``"decentralized"`` run holding the run of zone ``name``.
ZONE_RUN_DIR = "zone_{name}"


class Algorithm:
    """A training algorithm: the hooks the trainer calls (subclass it and override them).

    Attributes:
        name: its name in :data:`ALGORITHMS` (``TrainConfig.algo``).
        supports_stacked: whether it trains the ``"stacked"`` zone layout.
        composite: whether one of its runs consists of other runs (:meth:`unit_runs`) and so
            has no agents of its own.
    """

    name: ClassVar[str] = ""
    supports_stacked: ClassVar[bool] = False
    composite: ClassVar[bool] = False

    def make_agents(self, env: EnvBase, **kwargs: Any) -> Agents:
        """Its agents for ``env`` (:meth:`build_agents`), which remember this algorithm.

        Args:
            env: the irrigation env (or a TransformedEnv of it).
            **kwargs: the network settings of :func:`scmarl.modules.make_agents` (``hidden``,
                ``activation``, ``init_scale``, ``share_zone_params``, ``device``).

        Raises:
            ValueError: a stacked env and an algorithm that needs one group per zone.
        """
        if getattr(unwrap_irrigation_env(env), "stacked", False) and not self.supports_stacked:
            raise ValueError(
                f"algorithm {self.name!r} needs one group per zone (zone_layout='groups'); the "
                f"stacked zone layout supports {stacked_algorithm_names()}"
            )
        agents = self.build_agents(env, **kwargs)
        agents.algorithm = self
        return agents

    def build_agents(self, env: EnvBase, **kwargs: Any) -> Agents:
        """Hook: build the actors, critics, joint policy and keys (the arguments of
        :meth:`make_agents`)."""
        raise ValueError(f"algorithm {self.name!r} has no agents of its own")

    def make_losses(self, agents: Agents, **kwargs: Any) -> dict[str, ppo_lib.GroupLoss]:
        """Hook: one ``ClipPPOLoss`` and its GAE per learning group (keyword arguments of
        :func:`scmarl.losses.ppo.make_group_losses`)."""
        return ppo_lib.make_group_losses(agents, **kwargs)

    def process_batch(
        self,
        batch: TensorDictBase,
        agents: Agents,
        *,
        next_decision: str = "mode",
        r_c: float = DEFAULT_R_C,
        beta_ca: float = DEFAULT_BETA_CA,
    ) -> None:
        """Hook: change a collected batch ``[B, T]`` in place before the advantages.

        Args:
            batch: the collected data.
            agents: the agents that collected it.
            next_decision: how SCMARL's c⁺ is drawn (``"mode"`` or ``"sample"``).
            r_c: the env's R_c.
            beta_ca: the env's β_ca.
        """

    def metrics(self, batch: TensorDictBase, agents: Agents) -> dict[str, float]:
        """Hook: the algorithm's own metrics of a processed batch (after the shared ones)."""
        return {}

    def unit_runs(self, config: Any, run_dir: Path) -> list[tuple[Any, Path]]:
        """Hook: the training runs (settings, folder) one seed of it consists of."""
        return [(config, Path(run_dir))]


class DMARL(Algorithm):
    """A coordinator and one agent per zone; the zones do not see c (paper's ablation)."""

    name = "dmarl"
    supports_stacked = True
    #: Whether the zones' actors and critics read [observation, c].
    augment: ClassVar[bool] = False

    def build_agents(self, env: EnvBase, **kwargs: Any) -> Agents:
        return make_coordinated_agents(env, self.name, augment=self.augment, **kwargs)


class SCMARL(DMARL):
    """DMARL with c in the zones' inputs and c⁺ in their successor states (paper §4.1)."""

    name = "scmarl"
    augment = True

    def process_batch(
        self, batch: TensorDictBase, agents: Agents, *, next_decision: str = "mode", **_: Any
    ) -> None:
        """Write the successor zone states with c⁺ = coordinator policy on the next state."""
        augment_next_state(
            batch,
            agents.actors[agents.coordinator_group],
            agents.augmentation,
            exploration_type=ppo_lib.NEXT_DECISION_CHOICES[next_decision],
        )


class Centralized(Algorithm):
    """One hybrid agent (c and M amounts) on the coordinator observation.

    It learns from the central reward Σ_i r_la,i − β_ca·R_c·c
    (:func:`scmarl.losses.ppo.central_reward`), written by :meth:`process_batch`.
    """

    name = "centralized"

    def build_agents(self, env: EnvBase, **kwargs: Any) -> Agents:
        kwargs.pop("share_zone_params", None)  # one group: nothing to share
        kwargs.pop("decision_values", None)  # no zone agents see c
        return make_centralized_agents(
            env, self.name, reward_key=ppo_lib.CENTRAL_REWARD_KEY, **kwargs
        )

    def process_batch(
        self,
        batch: TensorDictBase,
        agents: Agents,
        *,
        r_c: float = DEFAULT_R_C,
        beta_ca: float = DEFAULT_BETA_CA,
        **_: Any,
    ) -> None:
        """Write its reward ``("next", coordinator, "central_reward")``."""
        ppo_lib.central_reward(batch, agents, r_c, beta_ca)

    def metrics(self, batch: TensorDictBase, agents: Agents) -> dict[str, float]:
        """``train/centralized/episode_reward``: the mean summed central reward."""
        key = ("next", agents.coordinator_group, ppo_lib.CENTRAL_REWARD_KEY)
        return {f"train/{CENTRALIZED_GROUP}/episode_reward": float(batch.get(key).sum(1).mean())}


class Decentralized(Algorithm):
    """One :class:`Centralized` agent per zone, each trained alone on its own zone.

    The LB-MA-MPC baseline's agents (paper §6.3.2): zone ``name`` trains as a
    :attr:`zone_algorithm` run on the one-zone field (``config.zone = name``) with seed
    ``seed + i·ZONE_SEED_STRIDE``, in the folder ``ZONE_RUN_DIR``.
    """

    name = "decentralized"
    composite = True
    #: The algorithm of each zone's run.
    zone_algorithm: ClassVar[str] = Centralized.name

    def unit_runs(self, config: Any, run_dir: Path) -> list[tuple[Any, Path]]:
        """One run per zone of ``config``'s field.

        Raises:
            ValueError: ``config.zone`` is set (the runs set it per zone).
        """
        if getattr(config, "zone", None) is not None:
            raise ValueError(f"algo={self.name!r} trains every zone; leave zone unset")
        run_dir = Path(run_dir)
        out = []
        for i, name in enumerate(config.make_field().zone_names):
            seed = config.seed + i * ZONE_SEED_STRIDE
            cfg = dataclasses.replace(config, algo=self.zone_algorithm, zone=name, seed=seed)
            out.append((cfg, run_dir / ZONE_RUN_DIR.format(name=name)))
        return out


#: The registry: algorithm name → class (``TrainConfig.algo``; the CLI's choices are the
#: torch-free copies ``TRAIN_ALGORITHMS`` of :mod:`scmarl.training.config`).
ALGORITHMS: dict[str, type[Algorithm]] = {}


def register_algorithm(cls: type[Algorithm], *, replace: bool = False) -> type[Algorithm]:
    """Add an :class:`Algorithm` subclass to :data:`ALGORITHMS` under ``cls.name``.

    Usable as a class decorator. Once registered, ``TrainConfig(algo=cls.name)`` and
    :func:`scmarl.training.train` accept it.

    Raises:
        ValueError: no name, or the name is taken (and not ``replace``).
    """
    if not cls.name:
        raise ValueError(f"{cls.__name__} has no name")
    if cls.name in ALGORITHMS and not replace:
        raise ValueError(f"algorithm {cls.name!r} is already registered")
    ALGORITHMS[cls.name] = cls
    return cls


def get_algorithm(name: str) -> Algorithm:
    """The algorithm registered as ``name``.

    Raises:
        ValueError: an unknown name.

    Examples:
        >>> type(get_algorithm("dmarl")).__name__
        'DMARL'
    """
    try:
        return ALGORITHMS[name]()
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {tuple(ALGORITHMS)}") from None


def algorithm_names() -> tuple[str, ...]:
    """The registered names, in registration order."""
    return tuple(ALGORITHMS)


def stacked_algorithm_names() -> tuple[str, ...]:
    """The registered names that train the ``"stacked"`` zone layout."""
    return tuple(n for n, cls in ALGORITHMS.items() if cls.supports_stacked)


for _cls in (SCMARL, DMARL, Centralized, Decentralized):
    register_algorithm(_cls)
del _cls
