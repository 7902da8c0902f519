"""Actor and critic factories for the SCMARL agent groups (paper §4, §5.2).

Every agent has its own actor and its own critic, each an MLP of 2 hidden layers × 64 units with
tanh activations (paper §5.2). Sizes are read from the environment's specs, so any field size M
works.

* Coordinator: :func:`make_coordinator_actor` — softmax over 2 logits, a ``ProbabilisticActor``
  with ``torch.distributions.Categorical`` writing ``(coordinator, "action")`` (int64 ``[*B, 1]``)
  and ``(coordinator, "action_log_prob")``.
* Zones: :func:`make_zone_actor` — a Gaussian squashed into ``[0, u_max]``.

How the zone bound is handled
-----------------------------
The zone actor samples ``z ~ N(μ, σ)`` and stores ``a = u_max · (tanh(z) + 1) / 2`` (torchrl's
``TanhNormal`` with ``low=0``, ``high=u_max``). The stored log-probability is the density of ``a``
itself, ``log N(z; μ, σ) − log|da/dz|`` with ``da/dz = u_max/2 · (1 − tanh² z)`` (the change of
variables Jacobian), so the PPO ratio is computed on the action that the environment actually
receives and no clipping happens between sampling and the env. The deterministic action
(``ExplorationType.DETERMINISTIC``) is ``u_max · (tanh(μ) + 1) / 2``, the median of the squashed
distribution. ``tests/test_modules.py`` checks the stored log-prob against this formula and that
the density integrates to 1 on ``[0, u_max]``.

* Centralized baseline: :func:`make_centralized_actor` — one agent on the coordinator observation
  whose distribution (:class:`HybridDistribution`) is the product of the categorical c and M
  independent squashed Gaussians; its joint action ``[c, a_1 … a_M]`` is stored at
  ``(coordinator, "joint_action")`` and split into the env's action keys by a
  :class:`SplitHybridAction` module.
* Critics: :func:`make_critic` — a ``ValueOperator`` writing ``(group, "state_value")``.

The stacked zone layout
-----------------------
With ``IrrigationEnv(zone_layout="stacked")`` the M zones are ONE group with an agent dimension
(``[*B, M, F]``). :func:`make_zone_actor` and :func:`make_critic` then build torchrl
``MultiAgentMLP`` networks (``centralized=False``: zone i reads only its own row;
``share_params=False`` by default: per-zone weights, evaluated for all zones in one vmapped
call; ``share_params=True``: one network for every zone). The actor is the same squashed Gaussian
as a per-zone actor, bounded to each zone's own u_max (a ``TanhNormal`` with a per-agent ``high``
``[M, 1]``); the critic writes ``(zones, "state_value")`` ``[*B, M, 1]``, one value per zone.
:func:`make_coordinated_agents` builds them for ``"scmarl"`` and ``"dmarl"``; the centralized
agent needs the groups layout.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from tensordict.nn.distributions import NormalParamExtractor
from torch import Tensor, nn
from torch import distributions as D
from torchrl.envs import EnvBase
from torchrl.modules import MLP, MultiAgentMLP, ProbabilisticActor, TanhNormal, ValueOperator

from scmarl.envs.layout import ZoneLayout
from scmarl.envs.transforms import (
    AUGMENTED_KEY,
    DEFAULT_DECISION_VALUES,
    OBSERVATION_KEY,
    unwrap_irrigation_env,
)
from scmarl.modules.policy import make_scmarl_policy
from scmarl.settings.agents import DEFAULT_HIDDEN, DEFAULT_INIT_SCALE, DEFAULT_SHARE_ZONE_PARAMS

#: Hidden activation (paper §5.2: tanh).
DEFAULT_ACTIVATION = nn.Tanh
#: Key of the coordinator's logits.
LOGITS_KEY = "logits"
#: Key of a group's state value (nested under the group).
VALUE_KEY = "state_value"
#: Key of the centralized agent's joint action [c, a_1 … a_M].
JOINT_ACTION_KEY = "joint_action"
#: Lower bound of the softplus-parameterised Gaussian scale.
DEFAULT_SCALE_LB = 1e-4


def _mlp(n_in: int, n_out: int, hidden: Sequence[int], activation, device) -> nn.Module:
    return MLP(
        in_features=n_in,
        out_features=n_out,
        num_cells=list(hidden),
        activation_class=activation,
        device=device,
    )


def observation_size(env: EnvBase, group: str, augmented: bool = False) -> int:
    """Input size of a group's networks: its observation features (+1 for the appended c)."""
    return int(env.full_observation_spec[group, OBSERVATION_KEY].shape[-1]) + int(augmented)


def zone_u_max(env: EnvBase, group: str) -> float:
    """The zone's upper action bound u_max [m/day] from its action spec."""
    return float(env.full_action_spec[group, "action"].space.high.flatten()[0])


def is_stacked_group(env: EnvBase, group: str) -> bool:
    """Whether ``group`` is the stacked zone group of the env (``zone_layout="stacked"``).

    Examples:
        >>> from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
        >>> env = IrrigationEnv(config=IrrigationEnvConfig(episode_days=2), seed=0,
        ...                     zone_layout="stacked")
        >>> is_stacked_group(env, "zones"), is_stacked_group(env, "coordinator")
        (True, False)
    """
    return unwrap_irrigation_env(env).layout.is_stacked_group(group)


def stacked_u_max(env: EnvBase, group: str) -> Tensor:
    """Per-zone upper action bounds ``[M, 1]`` [m/day] of a stacked zone group's action spec.

    Examples:
        >>> from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
        >>> env = IrrigationEnv(batch_size=4, config=IrrigationEnvConfig(episode_days=2), seed=0,
        ...                     zone_layout="stacked")
        >>> stacked_u_max(env, "zones").shape
        torch.Size([3, 1])
    """
    high = env.full_action_spec[group, "action"].space.high
    return high[(0,) * len(env.batch_size)].clone()


def _multi_agent_mlp(
    n_in: int, n_out: int, n_agents: int, share_params: bool, hidden, activation, device
) -> MultiAgentMLP:
    """Per-agent MLP on ``[*B, n_agents, n_in]`` (each agent its own row: not centralized)."""
    return MultiAgentMLP(
        n_agent_inputs=n_in,
        n_agent_outputs=n_out,
        n_agents=n_agents,
        centralized=False,
        share_params=share_params,
        device=device,
        depth=len(hidden),
        num_cells=list(hidden),
        activation_class=activation,
    )


def make_coordinator_actor(
    env: EnvBase,
    *,
    group: str | None = None,
    hidden: Sequence[int] = DEFAULT_HIDDEN,
    activation: type[nn.Module] = DEFAULT_ACTIVATION,
    device: torch.device | str | None = None,
) -> ProbabilisticActor:
    """The coordinator's categorical (softmax) policy over c ∈ {0, 1}.

    Args:
        env: the irrigation env (or a TransformedEnv of it): gives the observation size.
        group: the coordinator group (default: the env's).
        hidden: hidden layer sizes.
        activation: hidden activation class.
        device: device of the parameters (default: the env's).

    Returns:
        A ``ProbabilisticActor`` reading ``(group, "observation")`` and writing
        ``(group, "logits")``, ``(group, "action")`` (int64) and ``(group, "action_log_prob")``.

    Examples:
        >>> from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
        >>> env = IrrigationEnv(batch_size=2, config=IrrigationEnvConfig(episode_days=2), seed=0)
        >>> actor = make_coordinator_actor(env)
        >>> td = actor(env.reset())
        >>> td["coordinator", "action"].shape, td["coordinator", "action"].dtype
        (torch.Size([2, 1]), torch.int64)
        >>> td["coordinator", "action_log_prob"].shape
        torch.Size([2, 1])
    """
    group = group or unwrap_irrigation_env(env).coordinator_group
    device = device if device is not None else env.device
    net = _mlp(observation_size(env, group), 2, hidden, activation, device)
    module = TensorDictModule(
        net, in_keys=[(group, OBSERVATION_KEY)], out_keys=[(group, LOGITS_KEY)]
    )
    return ProbabilisticActor(
        module,
        in_keys={"logits": (group, LOGITS_KEY)},
        out_keys=[(group, "action")],
        distribution_class=D.Categorical,
        return_log_prob=True,
        log_prob_key=(group, "action_log_prob"),
    )


def _gaussian_head(
    n_in: int, n_out: int, hidden, activation, device, init_scale: float
) -> nn.Sequential:
    """MLP → (loc, scale) with scale = biased softplus, initial scale ``init_scale``."""
    return nn.Sequential(
        _mlp(n_in, 2 * n_out, hidden, activation, device),
        NormalParamExtractor(scale_mapping=f"biased_softplus_{init_scale}_{DEFAULT_SCALE_LB}"),
    )


def make_zone_actor(
    env: EnvBase,
    group: str,
    *,
    augmented: bool = True,
    hidden: Sequence[int] = DEFAULT_HIDDEN,
    activation: type[nn.Module] = DEFAULT_ACTIVATION,
    init_scale: float = DEFAULT_INIT_SCALE,
    share_params: bool = DEFAULT_SHARE_ZONE_PARAMS,
    device: torch.device | str | None = None,
) -> ProbabilisticActor:
    """A zone's Gaussian policy squashed into ``[0, u_max]`` (see the module docstring).

    For the stacked zone group of a ``zone_layout="stacked"`` env it is one policy for all M
    zones: a ``MultiAgentMLP`` (per-zone parameters unless ``share_params``) and a ``TanhNormal``
    bounded to each zone's own u_max.

    Args:
        env: the irrigation env (or a TransformedEnv of it): observation size and u_max.
        group: the zone group name, e.g. ``"zone_1"`` (or ``"zones"`` when stacked).
        augmented: read ``(group, "observation_aug")`` = [observation, c] (SCMARL); false reads
            ``(group, "observation")`` (DMARL).
        hidden: hidden layer sizes.
        activation: hidden activation class.
        init_scale: initial std of the pre-squash Gaussian.
        share_params: stacked group only: one network for every zone instead of one per zone.
        device: device of the parameters (default: the env's).

    Returns:
        A ``ProbabilisticActor`` with a ``TanhNormal(low=0, high=u_max)`` writing
        ``(group, "action")`` ``[*B, 1, 1]`` (``[*B, M, 1]`` when stacked) in m/day and
        ``(group, "action_log_prob")`` ``[*B, 1]`` (``[*B, M]``).

    Examples:
        >>> from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
        >>> env = IrrigationEnv(batch_size=3, config=IrrigationEnvConfig(episode_days=2), seed=0)
        >>> actor = make_zone_actor(env, "zone_1", augmented=False)
        >>> a = actor(env.reset())["zone_1", "action"]
        >>> a.shape, bool(((a >= 0) & (a <= zone_u_max(env, "zone_1"))).all())
        (torch.Size([3, 1, 1]), True)
        >>> env = IrrigationEnv(batch_size=3, config=IrrigationEnvConfig(episode_days=2), seed=0,
        ...                     zone_layout="stacked")
        >>> td = make_zone_actor(env, "zones", augmented=False)(env.reset())
        >>> td["zones", "action"].shape, td["zones", "action_log_prob"].shape
        (torch.Size([3, 3, 1]), torch.Size([3, 3]))
    """
    device = device if device is not None else env.device
    key = AUGMENTED_KEY if augmented else OBSERVATION_KEY
    n_in = observation_size(env, group, augmented)
    if is_stacked_group(env, group):
        high = stacked_u_max(env, group).to(device)
        mlp = _multi_agent_mlp(n_in, 2, high.shape[0], share_params, hidden, activation, device)
        scale_mapping = f"biased_softplus_{init_scale}_{DEFAULT_SCALE_LB}"
        head = nn.Sequential(mlp, NormalParamExtractor(scale_mapping=scale_mapping))
        low = torch.zeros_like(high)
    else:
        head = _gaussian_head(n_in, 1, hidden, activation, device, init_scale)
        low, high = 0.0, zone_u_max(env, group)
    module = TensorDictModule(
        head, in_keys=[(group, key)], out_keys=[(group, "loc"), (group, "scale")]
    )
    return ProbabilisticActor(
        module,
        in_keys={"loc": (group, "loc"), "scale": (group, "scale")},
        out_keys=[(group, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high, "tanh_loc": False},
        return_log_prob=True,
        log_prob_key=(group, "action_log_prob"),
    )


def make_critic(
    env: EnvBase,
    group: str,
    *,
    augmented: bool = False,
    hidden: Sequence[int] = DEFAULT_HIDDEN,
    activation: type[nn.Module] = DEFAULT_ACTIVATION,
    share_params: bool = DEFAULT_SHARE_ZONE_PARAMS,
    device: torch.device | str | None = None,
) -> ValueOperator:
    """A group's state-value critic ``V(s)`` writing ``(group, "state_value")`` ``[*B, 1, 1]``.

    For the stacked zone group it is a per-agent critic, a ``MultiAgentMLP``
    (``centralized=False``) writing one value per zone, ``[*B, M, 1]``.

    Args:
        env: the irrigation env (or a TransformedEnv of it).
        group: the group whose observation the critic reads.
        augmented: read ``(group, "observation_aug")`` (SCMARL zone critics).
        hidden: hidden layer sizes.
        activation: hidden activation class.
        share_params: stacked group only: one network for every zone instead of one per zone.
        device: device of the parameters (default: the env's).

    Examples:
        >>> from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
        >>> env = IrrigationEnv(batch_size=2, config=IrrigationEnvConfig(episode_days=2), seed=0)
        >>> critic = make_critic(env, "coordinator")
        >>> critic(env.reset())["coordinator", "state_value"].shape
        torch.Size([2, 1, 1])
        >>> env = IrrigationEnv(batch_size=2, config=IrrigationEnvConfig(episode_days=2), seed=0,
        ...                     zone_layout="stacked")
        >>> make_critic(env, "zones")(env.reset())["zones", "state_value"].shape
        torch.Size([2, 3, 1])
    """
    device = device if device is not None else env.device
    key = AUGMENTED_KEY if augmented else OBSERVATION_KEY
    n_in = observation_size(env, group, augmented)
    if is_stacked_group(env, group):
        m = int(env.full_observation_spec[group, OBSERVATION_KEY].shape[-2])
        net = _multi_agent_mlp(n_in, 1, m, share_params, hidden, activation, device)
    else:
        net = _mlp(n_in, 1, hidden, activation, device)
    return ValueOperator(net, in_keys=[(group, key)], out_keys=[(group, VALUE_KEY)])


class HybridDistribution(D.Distribution):
    """Product of a categorical c ∈ {0, 1} and M squashed Gaussians on ``[0, high_i]``.

    Samples are float tensors ``[..., 1 + M]`` = ``[c, a_1 … a_M]``; ``log_prob`` is the sum of
    the categorical log-probability and the ``TanhNormal`` log-densities (Jacobian included);
    ``entropy`` is the categorical entropy plus a one-sample estimate of the Gaussian part.

    Args:
        logits: ``[..., 2]`` logits of c.
        loc: ``[..., M]`` pre-squash means.
        scale: ``[..., M]`` pre-squash stds.
        high: ``[M]`` upper bounds (u_max per zone).
    """

    arg_constraints: dict = {}
    has_rsample = False

    def __init__(self, logits: Tensor, loc: Tensor, scale: Tensor, high: Tensor):
        self.decision = D.Categorical(logits=logits)
        self.amounts = TanhNormal(loc, scale, low=torch.zeros_like(high), high=high)
        super().__init__(batch_shape=logits.shape[:-1], validate_args=False)

    def sample(self, sample_shape: torch.Size | tuple = ()) -> Tensor:
        sample_shape = torch.Size(sample_shape)
        c = self.decision.sample(sample_shape).to(self.amounts.loc.dtype).unsqueeze(-1)
        return torch.cat([c, self.amounts.sample(sample_shape)], -1)

    def log_prob(self, value: Tensor) -> Tensor:
        c = value[..., 0].round().long()
        return self.decision.log_prob(c) + self.amounts.log_prob(value[..., 1:])

    def entropy(self) -> Tensor:
        a = self.amounts.rsample()
        return self.decision.entropy() - self.amounts.log_prob(a)

    @property
    def deterministic_sample(self) -> Tensor:
        c = self.decision.probs.argmax(-1).to(self.amounts.loc.dtype).unsqueeze(-1)
        return torch.cat([c, self.amounts.deterministic_sample], -1)

    @property
    def mode(self) -> Tensor:
        return self.deterministic_sample


class _HybridParams(nn.Module):
    """MLP → (logits [.., 2], loc [.., M], scale [.., M])."""

    def __init__(self, n_in: int, m: int, hidden, activation, device, init_scale: float):
        super().__init__()
        self.m = m
        self.net = _mlp(n_in, 2 + 2 * m, hidden, activation, device)
        self.extract = NormalParamExtractor(
            scale_mapping=f"biased_softplus_{init_scale}_{DEFAULT_SCALE_LB}"
        )

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        y = self.net(x)
        loc, scale = self.extract(y[..., 2:])
        return y[..., :2], loc, scale


class SplitHybridAction(TensorDictModuleBase):
    """Write the env's action keys from the centralized joint action ``[c, a_1 … a_M]``."""

    def __init__(self, coordinator_group: str, zone_groups: Sequence[str]):
        super().__init__()
        self.coordinator_group, self.zone_groups = coordinator_group, tuple(zone_groups)
        self.in_keys = [(coordinator_group, JOINT_ACTION_KEY)]
        self.out_keys = [(coordinator_group, "action")] + [(z, "action") for z in zone_groups]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        joint = tensordict.get((self.coordinator_group, JOINT_ACTION_KEY))  # [*B, 1, 1 + M]
        tensordict.set((self.coordinator_group, "action"), joint[..., 0].round().long())
        for i, z in enumerate(self.zone_groups):
            tensordict.set((z, "action"), joint[..., i + 1 : i + 2])
        return tensordict


def make_centralized_actor(
    env: EnvBase,
    *,
    hidden: Sequence[int] = DEFAULT_HIDDEN,
    activation: type[nn.Module] = DEFAULT_ACTIVATION,
    init_scale: float = DEFAULT_INIT_SCALE,
    device: torch.device | str | None = None,
) -> ProbabilisticActor:
    """The centralized baseline's hybrid policy on the coordinator observation.

    Writes ``(coordinator, "joint_action")`` ``[*B, 1, 1 + M]`` and
    ``(coordinator, "joint_action_log_prob")``; chain it with :class:`SplitHybridAction` (see
    :func:`make_centralized_policy`) to feed the env.

    Examples:
        >>> from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
        >>> env = IrrigationEnv(batch_size=2, config=IrrigationEnvConfig(episode_days=2), seed=0)
        >>> actor = make_centralized_actor(env)
        >>> actor(env.reset())["coordinator", "joint_action"].shape
        torch.Size([2, 1, 4])
    """
    base = unwrap_irrigation_env(env)
    if getattr(base, "stacked", False):
        raise ValueError(
            "the centralized agent needs one group per zone (zone_layout='groups'), not the "
            "stacked zone layout"
        )
    cg, zones = base.coordinator_group, base.zone_groups
    device = device if device is not None else env.device
    net = _HybridParams(
        observation_size(env, cg), len(zones), hidden, activation, device, init_scale
    )
    module = TensorDictModule(
        net,
        in_keys=[(cg, OBSERVATION_KEY)],
        out_keys=[(cg, LOGITS_KEY), (cg, "loc"), (cg, "scale")],
    )
    high = torch.tensor([zone_u_max(env, z) for z in zones], device=device)
    return ProbabilisticActor(
        module,
        in_keys={"logits": (cg, LOGITS_KEY), "loc": (cg, "loc"), "scale": (cg, "scale")},
        out_keys=[(cg, JOINT_ACTION_KEY)],
        distribution_class=HybridDistribution,
        distribution_kwargs={"high": high},
        return_log_prob=True,
        log_prob_key=(cg, JOINT_ACTION_KEY + "_log_prob"),
    )


def make_centralized_policy(env: EnvBase, actor: ProbabilisticActor) -> TensorDictSequential:
    """``actor → SplitHybridAction``: a policy the env (and a Collector) can run."""
    base = unwrap_irrigation_env(env)
    return TensorDictSequential(actor, SplitHybridAction(base.coordinator_group, base.zone_groups))


#: Key of the reward under ``"next"`` that a group learns from, unless the algorithm says
#: otherwise (:attr:`Agents.reward_keys`).
REWARD_KEY = "reward"


class Agents(nn.Module):
    """The learning agents of one algorithm and the joint policy that drives the env.

    Attributes:
        algo: the algorithm's name, e.g. ``"scmarl"``, ``"dmarl"`` or ``"centralized"``.
        policy: the joint policy (coordinator → augmentation → zones, or the hybrid agent).
        actors: learning group → actor (``ProbabilisticActor``).
        critics: learning group → critic (``ValueOperator``).
        data_groups: learning group → env group holding its data (the centralized agent
            stores its data in the coordinator's group).
        augmentation: the policy's ``DecisionAugmentation`` (SCMARL), else ``None``.
        layout: the env's :class:`~scmarl.envs.layout.ZoneLayout` (its groups, and which zones
            each zone group holds).
        coordinator_group: the env's coordinator group (``layout.coordinator_group``).
        zone_groups: the env's zone groups (``layout.zone_groups``; one name, e.g.
            ``("zones",)``, when stacked).
        zone_layout: the env's zone layout, ``"groups"`` or ``"stacked"`` (``layout.kind``).
        group_sizes: learning group → agents in its data group (M for the stacked zone group,
            else 1).
        share_zone_params: stacked layout: whether all zones share one actor and one critic.
        action_keys: learning group → nested key of its action (default
            ``(data_group, "action")``; the centralized agent's ``joint_action``).
        reward_keys: learning group → key under ``("next", data_group)`` of the reward it
            learns from (default :data:`REWARD_KEY`).
    """

    def __init__(
        self,
        algo: str,
        policy: TensorDictSequential,
        actors: dict,
        critics: dict,
        data_groups: dict,
        layout: ZoneLayout,
        *,
        share_zone_params: bool = DEFAULT_SHARE_ZONE_PARAMS,
        action_keys: dict | None = None,
        reward_keys: dict | None = None,
    ):
        super().__init__()
        self.algo = algo
        self.policy = policy
        self.actors = nn.ModuleDict(actors)
        self.critics = nn.ModuleDict(critics)
        self.data_groups = dict(data_groups)
        self.augmentation = getattr(policy, "augmentation", None)
        self.layout = layout
        self.coordinator_group = layout.coordinator_group
        self.zone_groups = layout.zone_groups
        self.zone_layout = layout.kind
        self.group_sizes = {g: layout.group_size(dg) for g, dg in self.data_groups.items()}
        self.share_zone_params = bool(share_zone_params)
        self.action_keys = {g: (self.data_groups[g], "action") for g in actors} | dict(
            action_keys or {}
        )
        self.reward_keys = {g: REWARD_KEY for g in actors} | dict(reward_keys or {})

    @property
    def stacked(self) -> bool:
        """Whether the zones are one stacked group (``zone_layout="stacked"``)."""
        return self.layout.stacked

    @property
    def groups(self) -> tuple[str, ...]:
        """The learning groups, in update order."""
        return tuple(self.actors.keys())


def make_coordinated_agents(
    env: EnvBase,
    algo: str,
    *,
    augment: bool,
    hidden: Sequence[int] = DEFAULT_HIDDEN,
    activation: type[nn.Module] = DEFAULT_ACTIVATION,
    init_scale: float = DEFAULT_INIT_SCALE,
    share_zone_params: bool = DEFAULT_SHARE_ZONE_PARAMS,
    device: torch.device | str | None = None,
    decision_values: tuple[float, float] = DEFAULT_DECISION_VALUES,
) -> Agents:
    """A coordinator and one agent per zone (or one stacked zone group), with their critics.

    The agents of SCMARL (``augment=True``: zone actors and critics read
    ``(zone, "observation_aug")`` = [observation, c], paper §4.1) and DMARL (``augment=False``:
    the paper's ablation); :class:`scmarl.algorithms.SCMARL` and ``DMARL`` call it.

    Args:
        env: the irrigation env (or a TransformedEnv of it), either zone layout.
        algo: the algorithm's name (:attr:`Agents.algo`).
        augment: write c into the zones' inputs (``DecisionAugmentation`` in the policy).
        hidden: hidden layer sizes of every network.
        activation: hidden activation class.
        init_scale: initial std of the zones' pre-squash Gaussians.
        share_zone_params: stacked layout only: one actor and one critic network for all zones.
        device: device of the parameters (default: the env's).
        decision_values: the values the zones see for c = 0 and c = 1 (``augment`` only).
    """
    base = unwrap_irrigation_env(env)
    cg, zones = base.coordinator_group, base.zone_groups
    kw = {"hidden": hidden, "activation": activation, "device": device}
    actors = {cg: make_coordinator_actor(env, **kw)}
    critics = {cg: make_critic(env, cg, **kw)}
    share = {"share_params": share_zone_params}
    for z in zones:
        actors[z] = make_zone_actor(env, z, augmented=augment, init_scale=init_scale, **share, **kw)
        critics[z] = make_critic(env, z, augmented=augment, **share, **kw)
    zone_actors = {z: actors[z] for z in zones}
    policy = make_scmarl_policy(
        actors[cg],
        zone_actors,
        coordinator_group=cg,
        augment=augment,
        decision_values=tuple(decision_values),
    )
    return Agents(
        algo,
        policy,
        actors,
        critics,
        {g: g for g in actors},
        base.layout,
        share_zone_params=share_zone_params,
    )


def make_centralized_agents(
    env: EnvBase,
    algo: str = "centralized",
    *,
    group: str = "centralized",
    reward_key: str = REWARD_KEY,
    hidden: Sequence[int] = DEFAULT_HIDDEN,
    activation: type[nn.Module] = DEFAULT_ACTIVATION,
    init_scale: float = DEFAULT_INIT_SCALE,
    device: torch.device | str | None = None,
) -> Agents:
    """One hybrid agent (c and M amounts) on the coordinator observation, and its critic.

    Its learning group is ``group`` (:data:`scmarl.algorithms.CENTRALIZED_GROUP`), its data live
    in the coordinator group, its action is ``(coordinator, "joint_action")`` and it learns from
    ``("next", coordinator, reward_key)``; :class:`scmarl.algorithms.Centralized` calls it.
    """
    base = unwrap_irrigation_env(env)
    cg = base.coordinator_group
    kw = {"hidden": hidden, "activation": activation, "device": device}
    actor = make_centralized_actor(env, init_scale=init_scale, **kw)
    critic = make_critic(env, cg, **kw)
    policy = make_centralized_policy(env, actor)
    return Agents(
        algo,
        policy,
        {group: actor},
        {group: critic},
        {group: cg},
        base.layout,
        action_keys={group: (cg, JOINT_ACTION_KEY)},
        reward_keys={group: reward_key},
    )
