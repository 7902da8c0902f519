"""One object per training algorithm: what differs between SCMARL, DMARL and the baselines.

This module is the one entry to the algorithms, and it imports no torch: the registry
:data:`ALGORITHMS` (and so the CLI's ``--algo`` choices and :class:`~scmarl.training.TrainConfig`'s
check) is read without it, and each hook imports the agents, losses and transforms it builds on
when it runs. Each algorithm is one class, registered by name, in the spirit of BenchMARL's
``_get_loss`` / ``process_batch``:

* :meth:`Algorithm.build_agents`: its groups, keys and networks (an
  :class:`~scmarl.modules.Agents`), called by :meth:`Algorithm.make_agents`, which first checks
  the zone layout; :func:`build_agents` does it from a training run's settings;
* :meth:`Algorithm.make_losses`: one ``ClipPPOLoss`` (and its GAE) per learning group
  (:func:`scmarl.losses.ppo.make_group_losses`);
* :meth:`Algorithm.process_batch`: what it does to a collected batch before the advantages
  (SCMARL: the successor states with c⁺; the centralized agent: its reward,
  :func:`central_reward`); :meth:`Algorithm.prepare_batch` runs it, then the advantages;
* :meth:`Algorithm.metrics`: its own per-update metrics;
* :meth:`Algorithm.unit_runs`: the training runs one seed of it consists of (itself, or, for
  :class:`Decentralized`, one run of the one-zone centralized agent per zone).

The classes: :class:`SCMARL` (coordinator + zones that see c), :class:`DMARL` (the same
without c), :class:`Centralized` (one hybrid agent) and :class:`Decentralized` (one
centralized agent per zone, trained zone by zone). A new algorithm is one subclass and one
:func:`register_algorithm` call.

This module sits above the agents and losses (its hooks build on both) and below training.

Examples:
    >>> sorted(ALGORITHMS)
    ['centralized', 'decentralized', 'dmarl', 'scmarl']
    >>> get_algorithm("scmarl").supports_stacked, get_algorithm("centralized").supports_stacked
    (True, False)
    >>> from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
    >>> env = IrrigationEnv(batch_size=2, config=IrrigationEnvConfig(episode_days=2), seed=0)
    >>> agents = get_algorithm("scmarl").make_agents(env)
    >>> agents.groups
    ('coordinator', 'zone_1', 'zone_2', 'zone_3')
    >>> agents.policy(env.reset())["zone_1", "observation_aug"].shape
    torch.Size([2, 1, 25])
    >>> get_algorithm("centralized").make_agents(env).groups
    ('centralized',)
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from scmarl.losses.defaults import DEFAULT_REWARD_SCALE, NEXT_DECISIONS
from scmarl.settings.env import DEFAULT_BETA_CA, DEFAULT_R_C

if TYPE_CHECKING:  # the hooks import these when they run
    from tensordict import TensorDictBase
    from torchrl.envs import EnvBase

    from scmarl.losses.ppo import GroupLoss
    from scmarl.modules.agents import Agents

#: Zone i of a ``"decentralized"`` run trains with seed ``seed + i·ZONE_SEED_STRIDE`` (zones with
#: identical soils would otherwise get identical agents: independent training, paper §6.3.2).
ZONE_SEED_STRIDE = 1000
#: Sub-folder of a ``"decentralized"`` run holding the run of zone ``name``.
ZONE_RUN_DIR = "zone_{name}"
#: Name of the centralized agent's (only) learning group in metrics and losses.
CENTRALIZED_GROUP = "centralized"
#: Key (under ``("next", coordinator)``) of the reward the centralized agent learns from.
CENTRAL_REWARD_KEY = "central_reward"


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
        """Its agents for ``env`` (:meth:`build_agents`), after checking the zone layout.

        Args:
            env: the irrigation env (or a TransformedEnv of it).
            **kwargs: the network settings of
                :func:`scmarl.modules.agents.make_coordinated_agents` (``hidden``,
                ``activation``, ``init_scale``, ``share_zone_params``, ``device``,
                ``decision_values``).

        Raises:
            ValueError: a stacked env and an algorithm that needs one group per zone.
        """
        from scmarl.envs.transforms import unwrap_irrigation_env

        if getattr(unwrap_irrigation_env(env), "stacked", False) and not self.supports_stacked:
            raise ValueError(
                f"algorithm {self.name!r} needs one group per zone (zone_layout='groups'); the "
                f"stacked zone layout supports {stacked_algorithm_names()}"
            )
        return self.build_agents(env, **kwargs)

    def build_agents(self, env: EnvBase, **kwargs: Any) -> Agents:
        """Hook: build the actors, critics, joint policy and keys (the arguments of
        :meth:`make_agents`)."""
        raise ValueError(f"algorithm {self.name!r} has no agents of its own")

    def make_losses(self, agents: Agents, **kwargs: Any) -> dict[str, GroupLoss]:
        """Hook: one ``ClipPPOLoss`` and its GAE per learning group (keyword arguments of
        :func:`scmarl.losses.ppo.make_group_losses`)."""
        from scmarl.losses.ppo import make_group_losses

        return make_group_losses(agents, **kwargs)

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

    def prepare_batch(
        self,
        batch: TensorDictBase,
        agents: Agents,
        losses: dict[str, GroupLoss],
        *,
        reward_scale: float = DEFAULT_REWARD_SCALE,
        next_decision: str = "mode",
        r_c: float = DEFAULT_R_C,
        beta_ca: float = DEFAULT_BETA_CA,
    ) -> TensorDictBase:
        """:meth:`process_batch`, then each group's training reward and GAE, in place.

        Args:
            batch: collected data ``[B, T]``.
            agents: the agents that collected it.
            losses: from :meth:`make_losses`.
            reward_scale: fixed multiplier of the rewards the learners see.
            next_decision: ``"mode"`` (most likely c⁺) or ``"sample"``, one of
                :data:`~scmarl.losses.defaults.NEXT_DECISIONS` (SCMARL's successor zone states).
            r_c: the env's R_c.
            beta_ca: the env's β_ca.

        Raises:
            ValueError: an unknown ``next_decision``.
        """
        from scmarl.losses.ppo import compute_advantages

        if next_decision not in NEXT_DECISIONS:
            raise ValueError(f"next_decision must be one of {NEXT_DECISIONS}")
        self.process_batch(batch, agents, next_decision=next_decision, r_c=r_c, beta_ca=beta_ca)
        return compute_advantages(batch, losses, reward_scale=reward_scale)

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
        from scmarl.modules.agents import make_coordinated_agents

        return make_coordinated_agents(env, self.name, augment=self.augment, **kwargs)


class SCMARL(DMARL):
    """DMARL with c in the zones' inputs and c⁺ in their successor states (paper §4.1)."""

    name = "scmarl"
    augment = True

    def process_batch(
        self, batch: TensorDictBase, agents: Agents, *, next_decision: str = "mode", **_: Any
    ) -> None:
        """Write the successor zone states with c⁺ = coordinator policy on the next state."""
        from scmarl.envs.transforms import augment_next_state
        from scmarl.losses.ppo import NEXT_DECISION_CHOICES

        augment_next_state(
            batch,
            agents.actors[agents.coordinator_group],
            agents.augmentation,
            exploration_type=NEXT_DECISION_CHOICES[next_decision],
        )


class Centralized(Algorithm):
    """One hybrid agent (c and M amounts) on the coordinator observation.

    It learns from the central reward Σ_i r_la,i − β_ca·R_c·c (:func:`central_reward`),
    written by :meth:`process_batch`.
    """

    name = "centralized"

    def build_agents(self, env: EnvBase, **kwargs: Any) -> Agents:
        kwargs.pop("share_zone_params", None)  # one group: nothing to share
        kwargs.pop("decision_values", None)  # no zone agents see c
        from scmarl.modules.agents import make_centralized_agents

        return make_centralized_agents(
            env, self.name, group=CENTRALIZED_GROUP, reward_key=CENTRAL_REWARD_KEY, **kwargs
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
        central_reward(batch, agents, r_c, beta_ca)

    def metrics(self, batch: TensorDictBase, agents: Agents) -> dict[str, float]:
        """``train/centralized/episode_reward``: the mean summed central reward."""
        key = ("next", agents.coordinator_group, CENTRAL_REWARD_KEY)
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


def central_reward(
    batch: TensorDictBase,
    agents: Agents,
    r_c: float = DEFAULT_R_C,
    beta_ca: float = DEFAULT_BETA_CA,
) -> None:
    """Write ``("next", coordinator, "central_reward")`` = Σ_i r_la,i − β_ca·R_c·c in place.

    The sum is :func:`scmarl.envs.rewards.centralized_reward` of the zone rewards the env wrote
    (the centralized agent's reward, :class:`Centralized`).
    """
    from scmarl.envs.rewards import centralized_reward

    cg = agents.coordinator_group
    c = batch.get((cg, "action")).to(batch.get(("next", cg, "reward")).dtype)
    zone_rewards = [batch.get(("next", z, "reward")) for z in agents.zone_groups]
    reward = centralized_reward(zone_rewards, c.unsqueeze(-1), r_c=r_c, beta_ca=beta_ca)
    batch.set(("next", cg, CENTRAL_REWARD_KEY), reward)


def build_agents(config: Any, env: EnvBase, *, device: str | None = None) -> Agents:
    """The agents of a training run's settings for ``env``: the one way they are built.

    Args:
        config: a :class:`~scmarl.training.TrainConfig` (its ``algo``, ``hidden``,
            ``init_scale``, ``share_zone_params``, ``device`` and ``decision_values``).
        env: the run's env (:func:`scmarl.training.make_env`).
        device: device of the parameters (default: ``config.device``).

    Raises:
        ValueError: an unknown algorithm, or one without agents of its own (``"decentralized"``:
            build each zone's run).
    """
    return get_algorithm(config.algo).make_agents(
        env,
        hidden=config.hidden,
        init_scale=config.init_scale,
        share_zone_params=config.share_zone_params,
        device=config.device if device is None else device,
        decision_values=config.decision_values,
    )


#: The registry: algorithm name → class (``TrainConfig.algo`` and the CLI's ``--algo``).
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
