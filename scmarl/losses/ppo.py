"""Per-group PPO: one ``ClipPPOLoss`` (with its ``GAE``) and one optimiser per learning group.

Every key is nested under the group that holds the data (torchrl's multi-group convention, see
docs/env.md): ``(group, "reward_train")`` (the reward the learner sees, after the optional
fixed scaling), ``(group, "action")``, ``(group, "action_log_prob")``, ``(group, "state_value")``,
``(group, "advantage")``, ``(group, "value_target")`` and the group's ``done`` / ``terminated``.
Which action and reward keys a group uses comes from the agents (``Agents.action_keys``,
``Agents.reward_keys``): the centralized baseline's data live in the coordinator group
(``joint_action``, ``central_reward``). Nothing here knows the algorithms: what differs
between them lives in their classes, :mod:`scmarl.algorithms`, which call this module.

The pipeline for one collected batch ``[B, T]``:

1. the algorithm's ``prepare_batch`` (:meth:`scmarl.algorithms.Algorithm.prepare_batch`): its
   ``process_batch`` hook (centralized: the central reward r = Σ_i r_la,i − β_ca·R_c·c; SCMARL:
   the successor zone states with c⁺ = coordinator policy on the next coordinator observation,
   ``augment_next_state``), then :func:`compute_advantages`: the scaled training reward and
   each group's GAE (no grad).
2. the PPO optimisation, in one of two :data:`SCHEDULES`:

   * ``"tensorforce"`` (:func:`ppo_update_subsampled`), the paper's own: Tensorforce 0.6 PPO
     takes ``multi_step`` optimisation steps per update, each on a fresh random
     ``subsampling_fraction`` of the batch's timesteps (drawn without replacement);
   * ``"minibatch-epochs"`` (:func:`ppo_update`), the SB3 / CleanRL reading of the paper's
     "minibatch size 64, 20 epochs": ``epochs`` passes over shuffled minibatches of transitions.

   In both, every step is one backward pass through the sum of the groups' losses on the same
   transitions, then per group optional gradient-norm clipping and one optimiser step; both
   return the same per-group statistics (loss terms, entropy, KL, clip fraction).

The stacked zone layout (``IrrigationEnv(zone_layout="stacked")``): the M zones are ONE group,
so ONE ``ClipPPOLoss`` and its ``GAE`` (keys nested under it, tensors ``[*B, M, 1]``) replaces the M
per-zone losses. It keeps the per-zone semantics of the groups layout: advantages are
normalised per zone (the agent dimension is excluded from the statistics), the loss that is
back-propagated is the sum over the zones of their (per-zone mean) losses, as the groups
layout sums its groups' losses, and with per-zone parameters each zone's gradient is clipped
on its own norm (``GroupLoss.per_agent_clip``). With per-zone parameters one stacked update is
therefore the same computation as M per-zone updates, in a few vmapped calls. The statistics
are reported per zone (means over the zones).

Paper settings (§5.2) are the defaults of the loss: lr 1e-5, γ 0.99, λ 0.97, clip 0.25, entropy
coefficient 0.01; the named training profiles of :mod:`scmarl.training.profiles` combine them
with a schedule and Tensorforce's other defaults.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType
from torchrl.objectives import ClipPPOLoss, ValueEstimators
from torchrl.objectives.value import GAE

from scmarl.losses.defaults import (  # re-exported: ppo.DEFAULT_LR etc. keep working
    CRITIC_LOSSES,  # noqa: F401
    DEFAULT_CLIP_EPSILON,
    DEFAULT_CRITIC_COEFF,
    DEFAULT_CRITIC_LOSS,
    DEFAULT_ENTROPY_COEFF,
    DEFAULT_EPOCHS,
    DEFAULT_GAMMA,
    DEFAULT_LMBDA,
    DEFAULT_LR,
    DEFAULT_MAX_GRAD_NORM,
    DEFAULT_MINIBATCH_SIZE,
    DEFAULT_NORMALIZE_ADVANTAGE,
    DEFAULT_OPTIMIZATION_STEPS,
    DEFAULT_REWARD_SCALE,
    DEFAULT_SUBSAMPLING_FRACTION,
    NEXT_DECISIONS,
    SCHEDULES,  # noqa: F401
)
from scmarl.modules.agents import VALUE_KEY, Agents

#: Key of the reward the learners see (reward × reward_scale).
TRAIN_REWARD_KEY = "reward_train"
#: Agent dimension of a stacked group's advantage ``[*N, M, 1]`` (kept out of its normalisation).
AGENT_DIM = -2
#: Added to a gradient norm before dividing by it when clipping (as ``clip_grad_norm_`` does).
CLIP_EPS = 1e-6
#: How c⁺ of the SCMARL successor zone states is drawn.
NEXT_DECISION_CHOICES = dict(
    zip(NEXT_DECISIONS, (ExplorationType.DETERMINISTIC, ExplorationType.RANDOM), strict=True)
)


class StackedClipPPOLoss(ClipPPOLoss):
    """``ClipPPOLoss`` of a group with an agent dimension (the stacked zone group).

    Construct it with ``normalize_advantage_exclude_dims=(AGENT_DIM,)`` so that each agent's
    advantages are standardised on their own. ``ClipPPOLoss`` skips the standardisation of a
    one-sample batch; this class does the same for one sample *per agent* (which
    ``ClipPPOLoss`` would turn into NaN), exactly as each agent's own group loss would.
    Relies on torchrl 0.14's ``_maybe_normalize_advantage`` hook (the pinned version).

    Examples:
        >>> from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
        >>> from scmarl.algorithms import get_algorithm
        >>> env = IrrigationEnv(config=IrrigationEnvConfig(episode_days=2), seed=0,
        ...                     zone_layout="stacked")
        >>> losses = make_group_losses(get_algorithm("dmarl").make_agents(env))
        >>> loss = losses["zones"].loss
        >>> type(loss).__name__, loss.normalize_advantage_exclude_dims
        ('StackedClipPPOLoss', (-2,))
    """

    def _maybe_normalize_advantage(self, advantage, tensordict, *, update_norm):
        per_agent = advantage.numel() // max(1, advantage.shape[AGENT_DIM])
        if self.normalize_advantage and self.advantage_norm is None and per_agent <= 1:
            return advantage
        return super()._maybe_normalize_advantage(advantage, tensordict, update_norm=update_norm)


@dataclass
class GroupLoss:
    """One learning group's PPO pieces.

    Attributes:
        group: the learning group's name (metrics ``train/{group}/...``).
        data_group: the env group whose sub-tensordict holds its data.
        loss: the group's ``ClipPPOLoss`` (keys nested under ``data_group``).
        gae: the group's ``GAE``, the loss's own value estimator (``loss.value_estimator``,
            built by ``loss.make_value_estimator``: the same keys, the group's critic).
        action_key: nested key of the group's action.
        log_prob_key: nested key of the collected log-probability.
        clip_epsilon: the PPO clipping parameter (for the clip fraction).
        n_agents: agents in the data group (M for the stacked zone group, else 1); the
            back-propagated loss is ``n_agents`` × the loss module's (per-agent mean) loss.
        per_agent_clip: clip each agent's gradient on its own norm (the stacked group with
            per-zone parameters, whose every parameter has a leading agent dimension).
        reward_key: the key under ``("next", data_group)`` of the reward the group learns from
            (scaled into ``reward_train`` by :func:`compute_advantages`).
    """

    group: str
    data_group: str
    loss: ClipPPOLoss
    gae: GAE
    action_key: tuple
    log_prob_key: tuple
    clip_epsilon: float
    n_agents: int = 1
    per_agent_clip: bool = False
    reward_key: str = "reward"


def make_group_losses(
    agents: Agents,
    *,
    gamma: float = DEFAULT_GAMMA,
    lmbda: float = DEFAULT_LMBDA,
    clip_epsilon: float = DEFAULT_CLIP_EPSILON,
    entropy_coeff: float = DEFAULT_ENTROPY_COEFF,
    critic_coeff: float = DEFAULT_CRITIC_COEFF,
    critic_loss: str = DEFAULT_CRITIC_LOSS,
    normalize_advantage: bool = DEFAULT_NORMALIZE_ADVANTAGE,
) -> dict[str, GroupLoss]:
    """One ``ClipPPOLoss`` and its ``GAE`` per learning group of ``agents``, keys nested per group.

    Each group's action key and the reward it learns from are the agents'
    (``Agents.action_keys``, ``Agents.reward_keys``); the log-probability sits next to the action
    (``{action}_log_prob``). The GAE is the loss's own value estimator
    (``loss.make_value_estimator(ValueEstimators.GAE, ...)`` after ``loss.set_keys``).

    Args:
        agents: from :func:`scmarl.modules.make_agents`.
        gamma: discount factor.
        lmbda: GAE λ.
        clip_epsilon: PPO clipping parameter.
        entropy_coeff: entropy bonus coefficient.
        critic_coeff: weight of the critic loss.
        critic_loss: ``"l1"``, ``"l2"`` or ``"smooth_l1"``.
        normalize_advantage: normalise the advantages within each minibatch.

    Returns:
        Learning group → :class:`GroupLoss`.

    Examples:
        >>> from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
        >>> from scmarl.algorithms import get_algorithm
        >>> env = IrrigationEnv(batch_size=2, config=IrrigationEnvConfig(episode_days=2), seed=0)
        >>> losses = make_group_losses(get_algorithm("dmarl").make_agents(env))
        >>> sorted(losses), losses["zone_1"].loss.tensor_keys.advantage
        (['coordinator', 'zone_1', 'zone_2', 'zone_3'], ('zone_1', 'advantage'))
        >>> stacked = IrrigationEnv(batch_size=2, config=IrrigationEnvConfig(episode_days=2),
        ...                         seed=0, zone_layout="stacked")
        >>> losses = make_group_losses(get_algorithm("scmarl").make_agents(stacked))
        >>> sorted(losses), losses["zones"].n_agents, losses["zones"].per_agent_clip
        (['coordinator', 'zones'], 3, True)
    """
    out = {}
    for group in agents.groups:
        dg = agents.data_groups[group]
        n_agents = agents.layout.group_size(dg)
        stacked = agents.layout.is_stacked_group(dg)
        action = tuple(agents.action_keys[group])
        log_prob = (*action[:-1], action[-1] + "_log_prob")
        keys = {
            "reward": (dg, TRAIN_REWARD_KEY),
            "value": (dg, VALUE_KEY),
            "advantage": (dg, "advantage"),
            "value_target": (dg, "value_target"),
            "done": (dg, "done"),
            "terminated": (dg, "terminated"),
        }
        loss_class = StackedClipPPOLoss if stacked else ClipPPOLoss
        loss = loss_class(
            actor_network=agents.actors[group],
            critic_network=agents.critics[group],
            clip_epsilon=clip_epsilon,
            entropy_coeff=entropy_coeff,
            critic_coeff=critic_coeff,
            loss_critic_type=critic_loss,
            normalize_advantage=normalize_advantage,
            # Stacked: normalise each zone's advantages on their own, as its group would.
            normalize_advantage_exclude_dims=(AGENT_DIM,) if stacked else (),
        )
        loss.set_keys(action=action, sample_log_prob=log_prob, **keys)
        # The loss's own GAE: it shares the loss's keys and critic (no second set_keys).
        loss.make_value_estimator(
            ValueEstimators.GAE, gamma=gamma, lmbda=lmbda, average_gae=False, differentiable=False
        )
        gae = loss.value_estimator
        per_agent = stacked and not agents.share_zone_params
        if per_agent:
            bad = [tuple(p.shape) for p in loss.parameters() if p.shape[:1] != (n_agents,)]
            if bad:
                raise ValueError(
                    f"group {group!r}: per-zone parameters need a leading agent dimension of "
                    f"{n_agents}; got shapes {bad[:4]}"
                )
        out[group] = GroupLoss(
            group,
            dg,
            loss,
            gae,
            action,
            log_prob,
            clip_epsilon,
            n_agents,
            per_agent,
            reward_key=agents.reward_keys[group],
        )
    return out


def clip_grad_norm_per_agent(
    parameters: list[torch.Tensor], max_norm: float | None, n_agents: int
) -> torch.Tensor:
    """Clip each agent's gradient on its own norm; returns the norms before clipping ``[M]``.

    Every parameter carries a leading agent dimension (``MultiAgentMLP`` with per-agent weights);
    agent i's norm is taken over slice i of every gradient, exactly the norm
    ``torch.nn.utils.clip_grad_norm_`` would take over that agent's own network.

    Args:
        parameters: the parameters, each ``[n_agents, ...]``.
        max_norm: the largest norm kept per agent (``None``: only measure).
        n_agents: the size of the leading agent dimension.

    Examples:
        >>> p = torch.nn.Parameter(torch.zeros(2, 3))
        >>> p.grad = torch.tensor([[3.0, 4.0, 0.0], [0.3, 0.4, 0.0]])
        >>> clip_grad_norm_per_agent([p], 1.0, 2).tolist()
        [5.0, 0.5]
        >>> [round(float(v), 4) for v in p.grad.norm(dim=1)]
        [1.0, 0.5]
    """
    grads = [p.grad for p in parameters if p.grad is not None]
    if not grads:
        return torch.zeros(n_agents)
    sq = sum(g.detach().reshape(n_agents, -1).pow(2).sum(1) for g in grads)
    norms = sq.sqrt()
    if max_norm is not None:
        coef = (max_norm / (norms + CLIP_EPS)).clamp(max=1.0)
        for g in grads:
            g.mul_(coef.reshape(n_agents, *(1,) * (g.dim() - 1)).to(g.dtype))
    return norms


def make_optimisers(
    losses: Mapping[str, GroupLoss],
    lr: float = DEFAULT_LR,
    group_lr: Mapping[str, float] | None = None,
) -> dict[str, torch.optim.Optimizer]:
    """One Adam optimiser per group over its actor and critic parameters.

    Args:
        losses: the groups' losses (:func:`make_group_losses`).
        lr: every group's learning rate.
        group_lr: learning rates of some groups instead of ``lr``.

    Raises:
        ValueError: ``group_lr`` names a group without a loss.

    Examples:
        >>> from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
        >>> from scmarl.algorithms import get_algorithm
        >>> env = IrrigationEnv(batch_size=2, config=IrrigationEnvConfig(episode_days=2), seed=0)
        >>> losses = make_group_losses(get_algorithm("scmarl").make_agents(env))
        >>> opts = make_optimisers(losses, lr=1e-5, group_lr={"coordinator": 2e-4})
        >>> opts["coordinator"].param_groups[0]["lr"], opts["zone_1"].param_groups[0]["lr"]
        (0.0002, 1e-05)
    """
    group_lr = dict(group_lr or {})
    unknown = sorted(set(group_lr) - set(losses))
    if unknown:
        raise ValueError(f"learning rates of unknown groups {unknown}; groups: {list(losses)}")
    # foreach: one fused update per parameter list instead of a Python loop over tensors.
    return {
        g: torch.optim.Adam(gl.loss.parameters(), lr=group_lr.get(g, lr), foreach=True)
        for g, gl in losses.items()
    }


def compute_advantages(
    batch: TensorDictBase,
    losses: Mapping[str, GroupLoss],
    *,
    reward_scale: float = DEFAULT_REWARD_SCALE,
) -> TensorDictBase:
    """Each group's training reward (its ``reward_key`` × ``reward_scale``) and GAE, in place.

    Args:
        batch: collected (and processed) data ``[B, T]``.
        losses: from :func:`make_group_losses`.
        reward_scale: fixed multiplier of the rewards the learners see.
    """
    for gl in losses.values():
        r = batch.get(("next", gl.data_group, gl.reward_key))
        batch.set(("next", gl.data_group, TRAIN_REWARD_KEY), r * reward_scale)
        with torch.no_grad():
            gl.gae(batch)
    return batch


def _policy_shift(gl: GroupLoss, data: TensorDictBase) -> tuple[float, float]:
    """(KL(old‖new) estimate, clip fraction) of the group's policy on ``data``."""
    actor = gl.loss.actor_network
    with torch.no_grad():
        dist = actor.get_dist(data.select(*actor.in_keys, strict=False))
        new = dist.log_prob(data.get(gl.action_key))
        old = data.get(gl.log_prob_key)
        ratio = (new - old).exp()
        clip = ((ratio - 1.0).abs() > gl.clip_epsilon).float().mean()
    return float((old - new).mean()), float(clip)


#: Statistics of each optimisation step, averaged over the steps of an update.
_STEP_KEYS = ("loss_objective", "loss_critic", "loss_entropy", "entropy", "kl_approx")


def _optimise(
    batch: TensorDictBase,
    losses: Mapping[str, GroupLoss],
    optimisers: Mapping[str, torch.optim.Optimizer],
    max_grad_norm: float | None,
    index_sets: Callable[[int], Iterator[torch.Tensor]],
) -> dict[str, dict[str, float]]:
    """One step of every group per index set of ``index_sets(n)`` (n: transitions of the batch).

    Returns the statistics documented in :func:`ppo_update`.
    """
    flat = batch.reshape(-1)
    data = {g: flat.select(gl.data_group) for g, gl in losses.items()}
    sums: dict[str, dict[str, torch.Tensor]] = {g: {} for g in losses}
    count = 0
    params = {
        g: [p for pg in opt.param_groups for p in pg["params"]] for g, opt in optimisers.items()
    }
    for idx in index_sets(flat.shape[0]):
        idx = idx.to(flat.device)
        count += 1
        # The groups share no parameters, so one backward pass through the sum of their losses
        # gives every group exactly its own gradient (one autograd run instead of one per
        # group); clipping and the optimiser step stay per group.
        outs = {g: gl.loss(data[g][idx]) for g, gl in losses.items()}
        for opt in optimisers.values():
            opt.zero_grad(set_to_none=True)
        # A stacked group's loss module averages over its agents; × n_agents gives the sum of
        # the per-zone losses, i.e. each zone the gradient its own group would get.
        total = sum(
            losses[g].n_agents * (out["loss_objective"] + out["loss_critic"] + out["loss_entropy"])
            for g, out in outs.items()
        )
        total.backward()
        for g, out in outs.items():
            ps, gl = params[g], losses[g]
            if gl.per_agent_clip:
                norm = clip_grad_norm_per_agent(ps, max_grad_norm, gl.n_agents).mean()
            elif max_grad_norm is not None:
                norm = torch.nn.utils.clip_grad_norm_(ps, max_grad_norm)
            else:
                norm = torch.nn.utils.get_total_norm([p.grad for p in ps if p.grad is not None])
            optimisers[g].step()
            acc = sums[g]
            for k in _STEP_KEYS:
                acc[k] = acc.get(k, 0.0) + out[k].detach()
            acc["grad_norm"] = acc.get("grad_norm", 0.0) + norm.detach()
    stats = {}
    for g, gl in losses.items():
        stats[g] = {k: float(v) / count for k, v in sums[g].items()}
        stats[g]["kl"], stats[g]["clip_fraction"] = _policy_shift(gl, data[g])
    return stats


def ppo_update(
    batch: TensorDictBase,
    losses: Mapping[str, GroupLoss],
    optimisers: Mapping[str, torch.optim.Optimizer],
    *,
    epochs: int = DEFAULT_EPOCHS,
    minibatch_size: int = DEFAULT_MINIBATCH_SIZE,
    max_grad_norm: float | None = DEFAULT_MAX_GRAD_NORM,
    generator: torch.Generator | None = None,
) -> dict[str, dict[str, float]]:
    """The ``"minibatch-epochs"`` schedule: epochs over shuffled minibatches of transitions.

    Every epoch shuffles all transitions of the batch and splits them into minibatches of
    ``minibatch_size``; every group takes one optimiser step per minibatch, i.e.
    ``epochs · ceil(n / minibatch_size)`` steps per update for ``n`` transitions.

    Args:
        batch: a batch processed by :func:`prepare_batch` (any batch shape).
        losses: from :func:`make_group_losses`.
        optimisers: from :func:`make_optimisers`.
        epochs: passes over the batch.
        minibatch_size: transitions per minibatch (the last one of an epoch may be smaller).
        max_grad_norm: clip each group's gradient norm to this (``None``: no clipping).
        generator: generator of the minibatch shuffling (CPU).

    Returns:
        Group → mean over minibatches of ``loss_objective``, ``loss_critic``, ``loss_entropy``,
        ``entropy``, ``kl_approx``, ``grad_norm``, plus ``kl`` and ``clip_fraction`` of the
        final policy against the collecting one on the whole batch. For a stacked group each
        is the mean over its agents (``grad_norm``: of the per-agent norms before clipping,
        when its agents have their own parameters).
    """
    if epochs < 1 or minibatch_size < 1:
        raise ValueError("epochs and minibatch_size must be >= 1")

    def minibatches(n: int) -> Iterator[torch.Tensor]:
        for _ in range(epochs):
            yield from torch.randperm(n, generator=generator).split(minibatch_size)

    return _optimise(batch, losses, optimisers, max_grad_norm, minibatches)


def ppo_update_subsampled(
    batch: TensorDictBase,
    losses: Mapping[str, GroupLoss],
    optimisers: Mapping[str, torch.optim.Optimizer],
    *,
    optimization_steps: int = DEFAULT_OPTIMIZATION_STEPS,
    subsampling_fraction: float = DEFAULT_SUBSAMPLING_FRACTION,
    max_grad_norm: float | None = DEFAULT_MAX_GRAD_NORM,
    generator: torch.Generator | None = None,
) -> dict[str, dict[str, float]]:
    """The ``"tensorforce"`` schedule: each step on a fresh random subsample of the batch.

    Tensorforce 0.6 PPO's update: ``optimization_steps`` (its ``multi_step``) optimisation
    steps, each on ``k = max(1, round(subsampling_fraction · n))`` distinct transitions drawn
    anew from the ``n`` transitions of the batch. Every group sees the same transitions in a
    step.

    Args:
        batch: a batch processed by :func:`prepare_batch` (any batch shape).
        losses: from :func:`make_group_losses`.
        optimisers: from :func:`make_optimisers`.
        optimization_steps: optimiser steps per group (Tensorforce ``multi_step``).
        subsampling_fraction: fraction of the transitions each step is taken on, in (0, 1]
            (Tensorforce ``subsampling_fraction``).
        max_grad_norm: clip each group's gradient norm to this (``None``: no clipping).
        generator: generator of the subsampling (CPU).

    Returns:
        The statistics of :func:`ppo_update`, averaged over the steps.

    Raises:
        ValueError: ``optimization_steps < 1`` or ``subsampling_fraction`` outside (0, 1].
    """
    if optimization_steps < 1:
        raise ValueError(f"optimization_steps must be >= 1, got {optimization_steps}")
    if not 0 < subsampling_fraction <= 1:
        raise ValueError(f"subsampling_fraction must lie in (0, 1], got {subsampling_fraction}")

    def subsamples(n: int) -> Iterator[torch.Tensor]:
        k = max(1, round(subsampling_fraction * n))
        for _ in range(optimization_steps):
            yield torch.randperm(n, generator=generator)[:k]

    return _optimise(batch, losses, optimisers, max_grad_norm, subsamples)


def evaluate_losses(batch: TensorDictBase, losses: Mapping[str, GroupLoss]) -> dict[str, float]:
    """Each group's total PPO loss on the whole (prepared) batch, without gradients.

    For a stacked group it is the mean over its agents (the loss module's value).
    """
    flat = batch.reshape(-1)
    out = {}
    with torch.no_grad():
        for g, gl in losses.items():
            td = gl.loss(flat.select(gl.data_group))
            out[g] = float(td["loss_objective"] + td["loss_critic"] + td["loss_entropy"])
    return out
