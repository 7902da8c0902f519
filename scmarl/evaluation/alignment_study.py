"""Why do the local agents (not) agree with the coordinator? Evaluation-only diagnostics.

The paper's alignment metric (:mod:`scmarl.evaluation.alignment`, Table 3: 98 %) counts the
random states in which every zone's raw prescription a_i agrees with the coordinator's c. Ours is
far lower because the SCMARL zones do not switch their amounts off on c = 0. This module measures,
on the same random states (:func:`~scmarl.evaluation.alignment.sample_states`, same seed), the
candidate causes that need no retraining:

* :func:`action_definitions` — what "deterministic action" means: the squashed Gaussian's
  median ``low + (high − low)·(tanh μ + 1)/2`` (torchrl's ``deterministic_sample``, today's
  definition), its mean E[a] (Monte Carlo: torchrl's ``TanhNormal.mean`` raises), its mode
  (grid search of the density, which is bimodal near the bounds when σ is large) and one random
  sample; and the coordinator's mode vs ``p(c = 1) > 0.5``.
* :func:`c_sensitivity` — counterfactual c: the zones fed the same (scaled) observation with
  c = 0 and with c = 1 through the run's own ``DecisionAugmentation``; do they use c?
* :func:`policy_spread` — the zones' pre-squash σ and their probability mass at or below the
  tolerance (exact: ``Φ((atanh(y_tol) − μ)/σ)``), split by c.
* :func:`c_scaling` — how c reaches the networks: the value appended, whether the observation
  scaling touches it, and the first layer's weights on the c input vs the other inputs.
* :func:`initial_agents` / :func:`weight_change` — the control: the same run's agents before
  their first update (rebuilt with the trainer's seeding), and how far training moved the
  weights (the c column of the zones' first layer included).
* :func:`study_run` / :func:`study_runs` — all of them on one run folder / many (trained and, by
  default, initial agents), with the mean over runs of each algorithm.

Runs trained with the observation options of issue 25 (docs/env.md) are studied on the same
states, their extra inputs built from them (:func:`observation_extras`): with
``forecast_days=K`` forecast day j of state i is the weather of state (i + j) mod N (ET0, Kc,
rain: K more independent draws of the states' weather distribution, no new randomness, so the
states stay those of :func:`~scmarl.evaluation.alignment.sample_states`); with
``coordinator_inputs="root_zone"`` the coordinator sees θ_RZ per zone of the state's profile at
:data:`ALIGNMENT_ROOT_DEPTH_M` (the paper's constant rooting depth, the training default).
Alignment asks whether the zones agree with the coordinator's c whatever the coordinator
reads, so it stays meaningful with either option.

Every result is a plain dict of JSON-ready numbers. Group names, keys and bounds are read from
the trained agents (their policy, actors and distributions); nothing about the layout is assumed.
Only the ``"scmarl"`` and ``"dmarl"`` algorithms have zone actors; the others are reported as
unsupported.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torchrl.envs.utils import ExplorationType, set_exploration_type

from scmarl.envs.transforms import ACTION_KEY, AUGMENTED_KEY, OBSERVATION_KEY, SCALED_RANGE
from scmarl.evaluation.alignment import (  # observation_extras: re-exported, it lived here
    AlignmentConfig,
    AlignmentCount,
    AlignmentStates,
    alignment_counts,
    observation_extras,
    resolve_tolerance,
    sample_states,
)
from scmarl.field import Field
from scmarl.physics.units import MM_PER_M
from scmarl.schedulers.rl import RLScheduler, build_observations
from scmarl.settings.alignment import DEFAULT_TOLERANCES

if TYPE_CHECKING:
    from scmarl.training.trainer import TrainedAgents

#: Monte Carlo draws per state and zone for the distribution mean E[a].
DEFAULT_MC_SAMPLES = 1000
#: Seed of the Monte Carlo draws of E[a].
DEFAULT_MC_SEED = 0
#: Seed of the single random sample (the "stochastic action" definition).
DEFAULT_SAMPLE_SEED = 1
#: Quantiles reported for amounts, σ and probabilities.
DEFAULT_QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
#: Points of the pre-squash grid on which the squashed density's mode is searched.
DEFAULT_MODE_GRID_POINTS = 2001
#: Half-width of that grid in σ units (the grid spans μ ± this·σ).
DEFAULT_MODE_GRID_HALF_WIDTH = 8.0
#: Algorithms with one zone actor per zone group (the others have none to study).
STUDIED_ALGOS = ("scmarl", "dmarl")
#: Decisions fed to the zones in the counterfactual passes.
DECISIONS = (0, 1)
#: Clamp of the squashed tolerance before atanh (keeps it finite at the bounds).
ATANH_CLAMP = 1.0 - 1e-12
#: Whether :func:`study_run` also studies the run's initial (untrained) agents as a control.
DEFAULT_WITH_INITIAL = True
#: Largest overall relative weight change ||W − W0||/||W0|| of a plausible initial-agent rebuild
#: (a rebuild with other random weights gives about √2 ≈ 1.41).
INIT_CHECK_MAX_RELATIVE_CHANGE = 0.7

_F64 = torch.float64


# ----------------------------------------------------------------------------- helpers
def tolerance_label(tol: float | str) -> str:
    """The label :mod:`~scmarl.evaluation.alignment` gives a tolerance.

    Examples:
        >>> tolerance_label("u_min"), tolerance_label(1.0)
        ('u_min', '1 mm/day')
    """
    return "u_min" if tol == "u_min" else f"{float(tol):g} mm/day"


def count_dict(c: AlignmentCount) -> dict[str, Any]:
    """An :class:`~scmarl.evaluation.alignment.AlignmentCount` as the JSON entry
    :meth:`~scmarl.evaluation.alignment.AlignmentResult.as_dict` writes for it."""
    return c.as_dict()


def _counts(
    decision: Tensor, amounts_mm: Tensor, f: Field, tolerances: Sequence[float | str]
) -> list[dict[str, Any]]:
    return [
        count_dict(
            alignment_counts(decision, amounts_mm, resolve_tolerance(t, f), tolerance_label(t))
        )
        for t in tolerances
    ]


def _stats(x: Tensor, quantiles: Sequence[float] = DEFAULT_QUANTILES) -> dict[str, Any] | None:
    """Mean and quantiles of a 1-D tensor (``None`` when it is empty)."""
    x = x.reshape(-1).to(_F64)
    if x.numel() == 0:
        return None
    q = torch.quantile(x, torch.tensor(list(quantiles), dtype=_F64))
    return {
        "n": int(x.numel()),
        "mean": float(x.mean()),
        "quantiles": {f"{p:g}": float(v) for p, v in zip(quantiles, q, strict=True)},
    }


def _per_zone(x: Tensor, labels: Sequence[str]) -> dict[str, Any]:
    """:func:`_stats` of each column of ``x`` ``[B, M]``."""
    return {z: _stats(x[:, i]) for i, z in enumerate(labels)}


def _split_by_c(x: Tensor, c: Tensor, labels: Sequence[str]) -> dict[str, Any]:
    """Per-zone stats of ``x`` ``[B, M]`` on all states and on the c = 0 / c = 1 states."""
    out = {"all": _per_zone(x, labels)}
    for v in DECISIONS:
        out[f"c={v}"] = _per_zone(x[c == v], labels)
    return out


def _float_list(x: Tensor) -> list[float]:
    return [float(v) for v in x.reshape(-1)]


def studied(trained: TrainedAgents) -> bool:
    """Whether the trained agents have zone actors this module can study (SCMARL / DMARL)."""
    return str(trained.config.algo) in STUDIED_ALGOS


def c_is_input(trained: TrainedAgents) -> bool:
    """Whether the zone actors read c: the policy holds a ``DecisionAugmentation`` and every zone
    actor reads the augmented observation (SCMARL); false for DMARL."""
    if getattr(trained.agents, "augmentation", None) is None:
        return False
    return all(
        (z, AUGMENTED_KEY) in list(trained.agents.actors[z].in_keys)
        for z in trained.agents.zone_groups
    )


def _unsupported(trained: TrainedAgents) -> dict[str, Any]:
    return {
        "algo": str(trained.config.algo),
        "supported": False,
        "reason": f"only the {STUDIED_ALGOS} algorithms have one zone actor per zone group",
    }


def zone_labels(trained: TrainedAgents) -> list[str]:
    """One label per zone agent: the zone group names, ``group[i]`` inside a stacked group."""
    out = []
    layout = trained.agents.layout
    for z in layout.zone_groups:
        k = layout.group_size(z)
        out.extend([z] if not layout.is_stacked_group(z) else [f"{z}[{i}]" for i in range(k)])
    return out


class PolicyPass(NamedTuple):
    """The joint policy on ``B`` states (deterministic), optionally with c forced for the zones.

    Attributes:
        decision: the coordinator's c ``[B]`` (int64): its mode (not the forced value).
        p_irrigate: the coordinator's ``p(c = 1)`` ``[B]`` (float64).
        zone_c: the c the zone actors were given ``[B]`` (the forced value or ``decision``).
        loc: the zones' pre-squash μ ``[B, M]`` (float64).
        scale: the zones' pre-squash σ ``[B, M]``.
        amounts_mm: the zones' deterministic actions (the median) ``[B, M]`` [mm/day], as the
            actors write them (float32 computation, cast to float64) — what
            :meth:`~scmarl.schedulers.rl.RLScheduler.act` reads.
        low_mm: the zones' lower action bounds ``[M]`` [mm/day].
        high_mm: the zones' upper action bounds ``[M]`` [mm/day].
        c_input: the value of the zones' c input ``[B, M]`` (``None`` when c is not an input).
        tensordict: the policy's output tensordict.
    """

    decision: Tensor
    p_irrigate: Tensor
    zone_c: Tensor
    loc: Tensor
    scale: Tensor
    amounts_mm: Tensor
    low_mm: Tensor
    high_mm: Tensor
    c_input: Tensor | None
    tensordict: TensorDictBase


def _zone_cat(td: TensorDictBase, key: str, groups: Sequence[str], b: int) -> Tensor:
    return torch.cat([td.get((z, key)).reshape(b, -1) for z in groups], -1).to(_F64)


def policy_pass(
    trained: TrainedAgents, states: AlignmentStates, forced_c: int | None = None
) -> PolicyPass:
    """Run the trained joint policy deterministically on ``states``, as
    :meth:`~scmarl.schedulers.rl.RLScheduler.act` does (same observation builder and scaling).

    With ``forced_c`` the coordinator still decides, then its action is replaced by ``forced_c``
    and the policy's remaining modules (the ``DecisionAugmentation``, then the zone actors) run
    again, so c reaches the zones exactly as in training.

    Agents trained with ``forecast_days`` or ``coordinator_inputs="root_zone"`` get those
    inputs from :func:`observation_extras`.

    Args:
        trained: agents from :func:`~scmarl.training.load_trained_agents` (SCMARL or DMARL).
        states: the random states.
        forced_c: ``None`` (the coordinator's c), 0 or 1.

    Returns:
        A :class:`PolicyPass`.
    """
    if not studied(trained):
        raise ValueError(f"{trained.config.algo!r} agents have no zone actors to study")
    if forced_c not in (None, *DECISIONS):
        raise ValueError(f"forced_c must be None, 0 or 1, got {forced_c!r}")
    sched = RLScheduler(trained)
    cg, groups = sched.coordinator_group, sched.zone_groups
    lay = sched.observation_layout
    obs = build_observations(
        states.theta,
        states.et0_mm,
        states.kc,
        states.rain_mm,
        coordinator_group=cg,
        zone_groups=groups,
        zone_layout=sched.zone_layout,
        dtype=sched.observation_dtype,
        device=sched.device,
        coordinator_inputs=lay.coordinator_inputs,
        **observation_extras(sched, states),
    )
    td = sched.scale(obs)
    b = td.batch_size[0]
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = trained.policy(td)
        c_mode = td.get((cg, ACTION_KEY)).reshape(b, -1)[:, 0].to(torch.int64).cpu()
        if forced_c is not None:
            td = td.clone()
            act = td.get((cg, ACTION_KEY))
            td.set((cg, ACTION_KEY), torch.full_like(act, int(forced_c)))
            for module in list(trained.policy.module)[1:]:
                td = module(td)
        lows, highs = [], []
        for z in groups:
            dist = trained.agents.actors[z].get_dist(td)
            loc_g = td.get((z, "loc"))
            for bound, out in ((dist.low, lows), (dist.high, highs)):
                full = torch.broadcast_to(torch.as_tensor(bound, device=loc_g.device), loc_g.shape)
                out.append(full[0].reshape(-1).to(_F64).cpu())
    logits = td.get((cg, "logits")).reshape(b, -1).to(_F64).cpu()
    p1 = torch.softmax(logits, -1)[:, 1]
    zone_c = c_mode if forced_c is None else torch.full_like(c_mode, int(forced_c))
    c_input = None
    if c_is_input(trained):
        c_input = _zone_cat_last(td, groups, b)
    return PolicyPass(
        decision=c_mode,
        p_irrigate=p1,
        zone_c=zone_c,
        loc=_zone_cat(td, "loc", groups, b).cpu(),
        scale=_zone_cat(td, "scale", groups, b).cpu(),
        amounts_mm=_zone_cat(td, ACTION_KEY, groups, b).cpu() * MM_PER_M,
        low_mm=torch.cat(lows) * MM_PER_M,
        high_mm=torch.cat(highs) * MM_PER_M,
        c_input=c_input,
        tensordict=td,
    )


def _zone_cat_last(td: TensorDictBase, groups: Sequence[str], b: int) -> Tensor:
    """The last feature (the appended c) of every zone's augmented observation ``[B, M]``."""
    return (
        torch.cat([td.get((z, AUGMENTED_KEY))[..., -1].reshape(b, -1) for z in groups], -1)
        .to(_F64)
        .cpu()
    )


def squash(z: Tensor, low_mm: Tensor, high_mm: Tensor) -> Tensor:
    """``low + (high − low)·(tanh z + 1)/2`` [mm/day] (float64; bounds broadcast on the last dim).

    Examples:
        >>> squash(torch.zeros(1, 2), torch.zeros(2), torch.tensor([10.0, 20.0])).tolist()
        [[5.0, 10.0]]
    """
    return low_mm + (high_mm - low_mm) * (torch.tanh(z.to(_F64)) + 1.0) / 2.0


def squashed_mode(
    loc: Tensor,
    scale: Tensor,
    *,
    points: int = DEFAULT_MODE_GRID_POINTS,
    half_width: float = DEFAULT_MODE_GRID_HALF_WIDTH,
) -> Tensor:
    """Pre-squash point ``z*`` ``[B, M]`` where the squashed density of ``a = squash(z)`` peaks.

    The density of a is ``N(z; μ, σ) / |da/dz|`` with ``da/dz ∝ 1 − tanh² z``, so ``z*`` maximises
    ``−(z − μ)²/(2σ²) − log(1 − tanh² z)`` (searched on ``μ ± half_width·σ``). For σ above
    1/√2 (μ = 0) it is bimodal with peaks near both bounds (the peaks solve
    ``z = μ + 2σ² tanh z``), so the mode can sit far from the median.

    Examples:
        >>> z = squashed_mode(torch.tensor([[0.0]]), torch.tensor([[0.1]]))
        >>> abs(float(z)) < 1e-3
        True
        >>> abs(float(squashed_mode(torch.tensor([[0.0]]), torch.tensor([[1.0]])))) > 1.5
        True
    """
    loc, scale = loc.to(_F64), scale.to(_F64)
    grid = torch.linspace(-half_width, half_width, int(points), dtype=_F64)
    out = torch.empty_like(loc)
    for i in range(loc.shape[-1]):
        z = loc[:, i : i + 1] + scale[:, i : i + 1] * grid  # [B, G]
        az = z.abs()
        log_sech2 = 2.0 * (math.log(2.0) - az - torch.nn.functional.softplus(-2.0 * az))
        logp = -0.5 * ((z - loc[:, i : i + 1]) / scale[:, i : i + 1]) ** 2 - log_sech2
        out[:, i] = z.gather(1, logp.argmax(1, keepdim=True))[:, 0]
    return out


def mass_at_or_below(
    tol_mm: Tensor, loc: Tensor, scale: Tensor, low_mm: Tensor, high_mm: Tensor
) -> Tensor:
    """``P(a ≤ tol)`` ``[B, M]`` of the squashed Gaussian, exactly: ``Φ((atanh(y) − μ)/σ)`` with
    ``y = 2(tol − low)/(high − low) − 1``.

    Examples:
        >>> p = mass_at_or_below(torch.tensor([5.0]), torch.zeros(1, 1), torch.ones(1, 1),
        ...                      torch.zeros(1), torch.tensor([10.0]))
        >>> round(float(p), 6)
        0.5
    """
    y = (2.0 * (tol_mm.to(_F64) - low_mm) / (high_mm - low_mm) - 1.0).clamp(
        -ATANH_CLAMP, ATANH_CLAMP
    )
    z = (torch.atanh(y) - loc.to(_F64)) / scale.to(_F64)
    return 0.5 * (1.0 + torch.erf(z / math.sqrt(2.0)))


def _field(trained: TrainedAgents, field: Field | None) -> Field:
    return field if field is not None else trained.config.make_field()


# ----------------------------------------------------------------------------- 1. definitions
def action_definitions(
    trained: TrainedAgents,
    states: AlignmentStates,
    *,
    field: Field | None = None,
    tolerances: Sequence[float | str] = DEFAULT_TOLERANCES,
    mc_samples: int = DEFAULT_MC_SAMPLES,
    mc_seed: int = DEFAULT_MC_SEED,
    sample_seed: int = DEFAULT_SAMPLE_SEED,
) -> dict[str, Any]:
    """Alignment under several definitions of the zones' "deterministic" action.

    Definitions (the coordinator's c is its mode in all of them):

    * ``median``: ``low + (high − low)·(tanh μ + 1)/2``, torchrl's ``deterministic_sample`` and
      today's definition (read from the actors' output: reproduces
      :func:`~scmarl.evaluation.alignment.evaluate_alignment` exactly);
    * ``mean``: E[a] by Monte Carlo (``mc_samples`` draws, seed ``mc_seed``) unless torchrl's
      ``TanhNormal.mean`` exists (it raises in torchrl 0.14);
    * ``mode``: the density's peak (:func:`squashed_mode`; torchrl's ``mode`` raises);
    * ``sample``: one random draw per state and zone (seed ``sample_seed``).

    Args:
        trained: SCMARL or DMARL agents (:func:`~scmarl.training.load_trained_agents`).
        states: the random states (:func:`~scmarl.evaluation.alignment.sample_states`).
        field: the field whose u_min is the tolerance (default: the run's training field).
        tolerances: zero tolerances (as in :class:`~scmarl.evaluation.alignment.AlignmentConfig`).
        mc_samples: Monte Carlo draws of E[a].
        mc_seed: seed of those draws.
        sample_seed: seed of the random-sample definition.

    Returns:
        ``{"definitions": {name: {"counts": [...], "amount_mm": per-zone stats}}, "coordinator":
        {...mode vs p > 0.5...}, "median_check": ..., ...}``.
    """
    if not studied(trained):
        return _unsupported(trained)
    f = _field(trained, field)
    pp = policy_pass(trained, states)
    labels = zone_labels(trained)
    c = pp.decision
    lo, hi = pp.low_mm, pp.high_mm
    median_formula = squash(pp.loc, lo, hi)
    probe = _torchrl_mean(trained, pp)
    if probe is not None:
        mean_mm, mean_source = probe, "torchrl TanhNormal.mean"
    else:
        g = torch.Generator().manual_seed(int(mc_seed))
        total = torch.zeros_like(pp.loc)
        left = int(mc_samples)
        chunk = max(1, min(left, 100))
        while left > 0:
            k = min(chunk, left)
            eps = torch.randn((k, *pp.loc.shape), generator=g, dtype=_F64)
            total += squash(pp.loc + pp.scale * eps, lo, hi).sum(0)
            left -= k
        mean_mm, mean_source = total / int(mc_samples), f"Monte Carlo ({int(mc_samples)} draws)"
    g = torch.Generator().manual_seed(int(sample_seed))
    eps = torch.randn(pp.loc.shape, generator=g, dtype=_F64)
    sample_mm = squash(pp.loc + pp.scale * eps, lo, hi)
    mode_mm = squash(squashed_mode(pp.loc, pp.scale), lo, hi)
    defs = {"median": pp.amounts_mm, "mean": mean_mm, "mode": mode_mm, "sample": sample_mm}
    p_rule = (pp.p_irrigate > 0.5).to(torch.int64)
    return {
        "algo": str(trained.config.algo),
        "supported": True,
        "zones": labels,
        "n_states": int(c.numel()),
        "definitions": {
            name: {"counts": _counts(c, a, f, tolerances), "amount_mm": _split_by_c(a, c, labels)}
            for name, a in defs.items()
        },
        "mean_source": mean_source,
        "mc_samples": int(mc_samples),
        "mc_seed": int(mc_seed),
        "sample_seed": int(sample_seed),
        "torchrl_mode_available": _torchrl_mode_available(trained, pp),
        "median_check": {
            "max_abs_diff_mm_actor_vs_formula": float((pp.amounts_mm - median_formula).abs().max()),
        },
        "coordinator": {
            "n_irrigate_mode": int(c.sum()),
            "n_irrigate_p_gt_half": int(p_rule.sum()),
            "n_mismatch": int((c != p_rule).sum()),
            "identical": bool((c == p_rule).all()),
            "p_irrigate": _stats(pp.p_irrigate),
            "n_near_half": int(((pp.p_irrigate - 0.5).abs() < 0.05).sum()),
        },
    }


def _first_zone_dist(trained: TrainedAgents, pp: PolicyPass):
    z = trained.agents.zone_groups[0]
    with torch.no_grad():
        return trained.agents.actors[z].get_dist(pp.tensordict)


def _torchrl_mean(trained: TrainedAgents, pp: PolicyPass) -> Tensor | None:
    """torchrl's analytic mean of every zone's distribution, or ``None`` if it has none."""
    try:
        _first_zone_dist(trained, pp).mean  # noqa: B018 (probe)
    except (NotImplementedError, RuntimeError, AttributeError):
        return None
    b = pp.loc.shape[0]
    with torch.no_grad():
        parts = [
            trained.agents.actors[z].get_dist(pp.tensordict).mean.reshape(b, -1)
            for z in trained.agents.zone_groups
        ]
    return torch.cat(parts, -1).to(_F64).cpu() * MM_PER_M


def _torchrl_mode_available(trained: TrainedAgents, pp: PolicyPass) -> bool:
    try:
        _first_zone_dist(trained, pp).mode  # noqa: B018 (probe)
    except (NotImplementedError, RuntimeError, AttributeError):
        return False
    return True


# ----------------------------------------------------------------------------- 2. c sensitivity
def c_sensitivity(
    trained: TrainedAgents,
    states: AlignmentStates,
    *,
    field: Field | None = None,
    tolerances: Sequence[float | str] = DEFAULT_TOLERANCES,
) -> dict[str, Any]:
    """Do the local agents use c? The zones' median amounts with c forced to 0 and to 1.

    Reports per zone the amounts a(c=0), a(c=1) [mm/day] (mean, quantiles), the mean of
    ``a(c=1) − a(c=0)`` and of its absolute value (also relative to the amounts' spread over the
    states, ``c_effect_over_state_std``), the share of states where ``a(c=0) ≤ tol`` and
    where ``a(c=1) > tol``; and the paper metric

    * ``alignment_chosen``: zones see the coordinator's c (today's metric);
    * ``alignment_forced_c0`` / ``alignment_forced_c1``: every state decided c = 0 (resp. 1) and
      the zones told so: the share of states where all zones would obey that c;
    * ``alignment_obey_both``: the share where all zones obey c = 0 *and* c = 1 (the alignment
      any coordinator would get);
    * ``alignment_flipped_c``: the coordinator's c, but the zones shown the other c (how much of
      today's alignment is due to c at all).

    DMARL zones do not read c: the sensitivity is 0 by construction and only that is reported.

    Args:
        trained: SCMARL or DMARL agents.
        states: the random states.
        field: the field whose u_min is the tolerance (default: the run's training field).
        tolerances: zero tolerances.

    Returns:
        A dict (see above); ``"c_is_input": False`` for DMARL.
    """
    if not studied(trained):
        return _unsupported(trained)
    labels = zone_labels(trained)
    if not c_is_input(trained):
        return {
            "algo": str(trained.config.algo),
            "supported": True,
            "c_is_input": False,
            "zones": labels,
            "note": "the zone actors do not read c; a(c=1) − a(c=0) = 0 by construction",
            "mean_abs_diff_mm": {z: 0.0 for z in labels},
        }
    f = _field(trained, field)
    chosen = policy_pass(trained, states)
    a = {v: policy_pass(trained, states, forced_c=v).amounts_mm for v in DECISIONS}
    c = chosen.decision
    n = int(c.numel())
    diff = a[1] - a[0]
    share = {}
    for t in tolerances:
        tol = resolve_tolerance(t, f)
        share[tolerance_label(t)] = {
            "a_c0_at_or_below_tol": dict(
                zip(labels, _float_list((a[0] <= tol).to(_F64).mean(0)), strict=True)
            ),
            "a_c1_above_tol": dict(
                zip(labels, _float_list((a[1] > tol).to(_F64).mean(0)), strict=True)
            ),
            "all_zones_obey_both": float(
                ((a[0] <= tol).all(-1) & (a[1] > tol).all(-1)).to(_F64).mean()
            ),
        }
    zeros, ones = torch.zeros(n, dtype=torch.int64), torch.ones(n, dtype=torch.int64)
    flipped = torch.where((c == 1).unsqueeze(-1), a[0], a[1])
    rebuilt = torch.where((c == 1).unsqueeze(-1), a[1], a[0])
    return {
        "algo": str(trained.config.algo),
        "supported": True,
        "c_is_input": True,
        "zones": labels,
        "n_states": n,
        "amount_mm_c0": _per_zone(a[0], labels),
        "amount_mm_c1": _per_zone(a[1], labels),
        "mean_diff_mm": dict(zip(labels, _float_list(diff.mean(0)), strict=True)),
        "mean_abs_diff_mm": dict(zip(labels, _float_list(diff.abs().mean(0)), strict=True)),
        "diff_mm": _per_zone(diff, labels),
        # how large the c effect is next to the state-driven spread of the amounts
        "amount_std_over_states_mm": {
            z: {f"c={v}": float(a[v][:, i].std()) for v in DECISIONS} for i, z in enumerate(labels)
        },
        "c_effect_over_state_std": dict(
            zip(
                labels,
                _float_list(
                    diff.abs().mean(0) / (0.5 * (a[0].std(0) + a[1].std(0))).clamp_min(1e-12)
                ),
                strict=True,
            )
        ),
        "share": share,
        "alignment_chosen": _counts(c, chosen.amounts_mm, f, tolerances),
        "alignment_forced_c0": _counts(zeros, a[0], f, tolerances),
        "alignment_forced_c1": _counts(ones, a[1], f, tolerances),
        "alignment_flipped_c": _counts(c, flipped, f, tolerances),
        "check_max_abs_diff_mm_chosen_vs_forced": float((rebuilt - chosen.amounts_mm).abs().max()),
    }


# ----------------------------------------------------------------------------- 3. spread
def policy_spread(
    trained: TrainedAgents,
    states: AlignmentStates,
    *,
    field: Field | None = None,
    tolerances: Sequence[float | str] = DEFAULT_TOLERANCES,
) -> dict[str, Any]:
    """How wide the zones' squashed Gaussians are, and their mass at or below the tolerance.

    Per zone, split by the coordinator's c (``all``, ``c=0``, ``c=1``): the pre-squash σ and μ
    (mean, quantiles), the exact ``P(a ≤ tol)`` (:func:`mass_at_or_below`) and the tolerance's
    z-score ``(atanh(y_tol) − μ)/σ``. For SCMARL the same with c forced to 0 and to 1 on every
    state (``forced_c0`` / ``forced_c1``).

    Args:
        trained: SCMARL or DMARL agents.
        states: the random states.
        field: the field whose u_min is the tolerance (default: the run's training field).
        tolerances: zero tolerances.

    Returns:
        A dict of per-zone statistics.
    """
    if not studied(trained):
        return _unsupported(trained)
    f = _field(trained, field)
    labels = zone_labels(trained)
    chosen = policy_pass(trained, states)
    c = chosen.decision

    def block(pp: PolicyPass, split: bool) -> dict[str, Any]:
        def agg(x: Tensor) -> dict[str, Any]:
            return _split_by_c(x, c, labels) if split else {"all": _per_zone(x, labels)}

        out = {"sigma": agg(pp.scale), "mu": agg(pp.loc), "mass_at_or_below_tol": {}}
        out["tol_z_score"] = {}
        for t in tolerances:
            tol = resolve_tolerance(t, f)
            m = mass_at_or_below(tol, pp.loc, pp.scale, pp.low_mm, pp.high_mm)
            out["mass_at_or_below_tol"][tolerance_label(t)] = agg(m)
            y = (2.0 * (tol - pp.low_mm) / (pp.high_mm - pp.low_mm) - 1.0).clamp(
                -ATANH_CLAMP, ATANH_CLAMP
            )
            out["tol_z_score"][tolerance_label(t)] = agg((torch.atanh(y) - pp.loc) / pp.scale)
        return out

    res: dict[str, Any] = {
        "algo": str(trained.config.algo),
        "supported": True,
        "zones": labels,
        "n_irrigate": int(c.sum()),
        "n_states": int(c.numel()),
        "chosen_c": block(chosen, True),
    }
    if c_is_input(trained):
        for v in DECISIONS:
            res[f"forced_c{v}"] = block(policy_pass(trained, states, forced_c=v), False)
    return res


# ----------------------------------------------------------------------------- 4. c scaling
def _first_weight(module: torch.nn.Module, n_in: int) -> Tensor | None:
    """The first weight tensor whose last dim is ``n_in`` (the first layer), float64 on CPU."""
    for name, p in module.named_parameters():
        if name.endswith("weight") and p.dim() >= 2 and p.shape[-1] == n_in:
            return p.detach().to(_F64).cpu()
    return None


def _weight_report(w: Tensor | None, input_std: Tensor) -> dict[str, Any] | None:
    """Column norms of a first-layer weight ``[..., H, F]``; the last column is c."""
    if w is None:
        return None
    w = w.reshape(-1, w.shape[-2], w.shape[-1])  # [agents, H, F]
    rows = []
    for wa in w:
        norms = wa.norm(dim=0)  # [F]
        other = norms[:-1]
        contrib = norms * input_std
        rows.append(
            {
                "c_column_norm": float(norms[-1]),
                "other_column_norm_mean": float(other.mean()),
                "other_column_norm_median": float(other.median()),
                "other_column_norm_min": float(other.min()),
                "other_column_norm_max": float(other.max()),
                "c_norm_ratio_to_mean": float(norms[-1] / other.mean()),
                "c_norm_rank_desc": int((norms > norms[-1]).sum()) + 1,
                "n_inputs": int(norms.numel()),
                # column norm × std of the input over the states: how much each input moves the
                # first layer's pre-activations in practice.
                "c_contribution": float(contrib[-1]),
                "other_contribution_mean": float(contrib[:-1].mean()),
                "c_contribution_ratio_to_mean": float(contrib[-1] / contrib[:-1].mean())
                if float(contrib[:-1].mean()) > 0
                else None,
            }
        )
    return rows[0] if len(rows) == 1 else {"per_agent": rows}


def c_scaling(trained: TrainedAgents, states: AlignmentStates) -> dict[str, Any]:
    """How c reaches the zone networks (evaluation-only evidence for the c-scaling candidate).

    Reports the values appended for c = 0 / 1 (read back from the augmented observations the
    zones receive, not assumed), whether the run's observation scaling reads the augmented key
    (it scales ``(group, "observation")`` only, so c enters unscaled), the range and spread of
    the other (scaled) inputs over the states, and per zone the first layer's weight column norm
    on the c input vs the other inputs, for the zone actors and critics.

    Args:
        trained: SCMARL or DMARL agents.
        states: the random states.

    Returns:
        A dict; ``"c_is_input": False`` for DMARL (nothing else to report).
    """
    if not studied(trained):
        return _unsupported(trained)
    labels = zone_labels(trained)
    base = {
        "algo": str(trained.config.algo),
        "supported": True,
        "zones": labels,
        "observation_scaling": bool(trained.config.observation_scaling),
        "scaled_range": list(SCALED_RANGE) if trained.config.observation_scaling else None,
    }
    if not c_is_input(trained):
        return base | {"c_is_input": False, "note": "the zone networks do not read c"}
    aug = trained.agents.augmentation
    passes = {v: policy_pass(trained, states, forced_c=v) for v in DECISIONS}
    chosen = policy_pass(trained, states)
    scaled_keys = []
    if trained.transform is not None:
        for t in getattr(trained.transform, "transforms", [trained.transform]):
            scaled_keys.extend(list(getattr(t, "in_keys", [])))
    td = chosen.tensordict
    out: dict[str, Any] = base | {
        "c_is_input": True,
        "decision_values": list(aug.decision_values),
        "c_input_at_c0": sorted(set(_float_list(passes[0].c_input))),
        "c_input_at_c1": sorted(set(_float_list(passes[1].c_input))),
        "augmented_key_scaled": any(
            isinstance(k, tuple) and k[-1] == AUGMENTED_KEY for k in scaled_keys
        ),
        "scaled_keys": ["/".join(k) if isinstance(k, tuple) else str(k) for k in scaled_keys],
        "zones_detail": {},
    }
    i = 0
    for z in trained.agents.zone_groups:
        x = td.get((z, AUGMENTED_KEY)).to(_F64).cpu()  # [B, k, F]
        k = x.shape[-2]
        for j in range(k):
            xz = x[:, j, :]
            other = xz[:, :-1]
            std = xz.std(0)
            n_in = xz.shape[-1]
            actor = trained.agents.actors[z]
            critic = trained.agents.critics[z]
            out["zones_detail"][labels[i]] = {
                "other_inputs_min": float(other.min()),
                "other_inputs_max": float(other.max()),
                "other_inputs_std_mean": float(std[:-1].mean()),
                "c_input_std": float(std[-1]),
                "c_input_span": float(aug.decision_values[1] - aug.decision_values[0]),
                "actor_first_layer": _weight_report(_first_weight(actor, n_in), std),
                "critic_first_layer": _weight_report(_first_weight(critic, n_in), std),
            }
            i += 1
    out["observation_key_scaled"] = any(
        isinstance(k, tuple) and k[-1] == OBSERVATION_KEY for k in scaled_keys
    )
    return out


# ----------------------------------------------------------------------------- 4b. the control
def initial_agents(trained: TrainedAgents) -> TrainedAgents:
    """The run's agents before its first update: rebuilt as the trainer builds them.

    :func:`~scmarl.training.trainer.train_run` seeds torch with ``config.seed``, builds the env
    (:func:`~scmarl.training.trainer.make_env`) and then the agents; this repeats those steps
    (the global RNG state is restored afterwards). The rebuild is only as faithful as that order:
    check it with :func:`weight_change` (``init_plausible``).

    Args:
        trained: agents from :func:`~scmarl.training.load_trained_agents`.

    Returns:
        A :class:`~scmarl.training.trainer.TrainedAgents` with the initial weights, the run's
        config and observation scaling, and ``metadata = {"update": 0, "episodes": 0}``.
    """
    from scmarl.algorithms import build_agents
    from scmarl.training.trainer import TrainedAgents, make_env

    cfg = trained.config
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        env = make_env(cfg)
        agents = build_agents(cfg, env)  # as the trainer builds them (decision_values included)
    env.close(raise_if_closed=False)
    agents.eval()
    meta = {"update": 0, "episodes": 0, "last_metrics": {}}
    return TrainedAgents(agents.policy, agents, cfg, trained.transform, meta)


def weight_change(trained: TrainedAgents, initial: TrainedAgents) -> dict[str, Any]:
    """How far training moved the actors' weights from their initial values.

    Per actor group: the relative change ``||W − W0|| / ||W0||`` of every parameter and of all of
    them together; for zone actors that read c, the first layer's change on the c column vs the
    mean over the other columns (did learning push the c weights more than the others?).

    Args:
        trained: the trained agents.
        initial: the same run's initial agents (:func:`initial_agents`).

    Returns:
        ``{"groups": {group: {...}}, "overall_relative_change", "init_plausible"}``.
    """
    out: dict[str, Any] = {"groups": {}}
    num = den = 0.0
    reads_c = c_is_input(trained)
    for g, actor in trained.agents.actors.items():
        p1 = dict(actor.named_parameters())
        p0 = dict(initial.agents.actors[g].named_parameters())
        rows, gn, gd = {}, 0.0, 0.0
        for k, w1 in p1.items():
            w1, w0 = w1.detach().to(_F64).cpu(), p0[k].detach().to(_F64).cpu()
            d = float((w1 - w0).norm())
            n0 = float(w0.norm())
            rows[k] = d / n0 if n0 > 0 else None
            gn, gd = gn + d**2, gd + n0**2
        entry = {"parameters": rows, "relative_change": math.sqrt(gn / gd) if gd > 0 else None}
        if reads_c and g in trained.agents.zone_groups:
            w_name = next(
                k for k, v in p1.items() if k.endswith("weight") and v.dim() >= 2
            )  # the first layer
            dw = (p1[w_name].detach() - p0[w_name].detach()).to(_F64).cpu()
            dw = dw.reshape(-1, dw.shape[-1])
            col = dw.norm(dim=0)
            w0 = p0[w_name].detach().to(_F64).cpu().reshape(-1, dw.shape[-1]).norm(dim=0)
            entry["first_layer"] = {
                "c_column_change": float(col[-1]),
                "other_column_change_mean": float(col[:-1].mean()),
                "c_change_ratio_to_mean": float(col[-1] / col[:-1].mean())
                if float(col[:-1].mean()) > 0
                else None,
                "c_column_norm_initial": float(w0[-1]),
                "other_column_norm_initial_mean": float(w0[:-1].mean()),
            }
        out["groups"][g] = entry
        num, den = num + gn, den + gd
    overall = math.sqrt(num / den) if den > 0 else 0.0
    out["overall_relative_change"] = overall
    out["init_plausible"] = bool(overall < INIT_CHECK_MAX_RELATIVE_CHANGE)
    return out


# ----------------------------------------------------------------------------- 5. runs
def study_trained(
    trained: TrainedAgents,
    config: AlignmentConfig | None = None,
    *,
    field: Field | None = None,
    mc_samples: int = DEFAULT_MC_SAMPLES,
    mc_seed: int = DEFAULT_MC_SEED,
    sample_seed: int = DEFAULT_SAMPLE_SEED,
) -> dict[str, Any]:
    """All four studies of loaded agents on the random states of ``config``.

    Args:
        trained: agents from :func:`~scmarl.training.load_trained_agents`.
        config: the states and tolerances (default :class:`AlignmentConfig`: 2,000 states, seed 0).
        field: the field the states are drawn on and whose u_min is the tolerance (default: the
            run's training field).
        mc_samples: Monte Carlo draws of E[a].
        mc_seed: their seed.
        sample_seed: seed of the random-sample definition.

    Returns:
        ``{"algo", "n_states", "seed", "action_definitions", "c_sensitivity", "policy_spread",
        "c_scaling"}``.
    """
    cfg = config or AlignmentConfig()
    f = _field(trained, field)
    states = sample_states(f, cfg)
    kw = {"field": f, "tolerances": cfg.tolerances}
    return {
        "algo": str(trained.config.algo),
        "n_states": int(cfg.n_states),
        "seed": int(cfg.seed),
        "update": int(trained.metadata.get("update", -1)),
        "episodes": int(trained.metadata.get("episodes", -1)),
        "action_definitions": action_definitions(
            trained, states, mc_samples=mc_samples, mc_seed=mc_seed, sample_seed=sample_seed, **kw
        ),
        "c_sensitivity": c_sensitivity(trained, states, **kw),
        "policy_spread": policy_spread(trained, states, **kw),
        "c_scaling": c_scaling(trained, states),
    }


def study_run(
    run_dir: str | Path,
    config: AlignmentConfig | None = None,
    *,
    field: Field | None = None,
    device: str | None = None,
    mc_samples: int = DEFAULT_MC_SAMPLES,
    mc_seed: int = DEFAULT_MC_SEED,
    sample_seed: int = DEFAULT_SAMPLE_SEED,
    with_initial: bool = DEFAULT_WITH_INITIAL,
) -> dict[str, Any]:
    """:func:`study_trained` of a training run folder (its last checkpoint).

    Args:
        run_dir: the run folder (``config.json`` and a checkpoint).
        config: the states and tolerances (default :class:`AlignmentConfig`).
        field: the field (default: the run's training field).
        device: device to load the agents on (default: the run's).
        mc_samples: Monte Carlo draws of E[a].
        mc_seed: their seed.
        sample_seed: seed of the random-sample definition.
        with_initial: also study the run's initial agents (:func:`initial_agents`, the
            control: what training changed) and report :func:`weight_change`.

    Returns:
        :func:`study_trained`'s dict with ``"run_dir"`` added, and with ``with_initial``
        ``"initial"`` (:func:`study_trained` of the initial agents) and ``"weight_change"``.
    """
    from scmarl.training.trainer import load_trained_agents

    trained = load_trained_agents(run_dir, device=device)
    kw = {"field": field, "mc_samples": mc_samples, "mc_seed": mc_seed, "sample_seed": sample_seed}
    res = {"run_dir": str(run_dir)} | study_trained(trained, config, **kw)
    if with_initial:
        initial = initial_agents(trained)
        res["initial"] = study_trained(initial, config, **kw)
        res["weight_change"] = weight_change(trained, initial)
    return res


def mean_of(results: Sequence[Any]) -> Any:
    """Leaf-wise mean of equally shaped JSON-ready results.

    Numbers are averaged (bools: the share of ``True``), dicts on their common keys, lists of
    equal length element-wise; strings are kept when all are equal (else ``None``), and ``None``
    anywhere gives ``None``.

    Examples:
        >>> mean_of([{"a": 1, "b": [1.0, 2.0], "s": "x"}, {"a": 3, "b": [3.0, 4.0], "s": "x"}])
        {'a': 2.0, 'b': [2.0, 3.0], 's': 'x'}
    """
    if not results or any(r is None for r in results):
        return None
    first = results[0]
    if isinstance(first, bool) and all(isinstance(r, bool) for r in results):
        return sum(bool(r) for r in results) / len(results)
    if all(isinstance(r, int | float) and not isinstance(r, bool) for r in results):
        return sum(float(r) for r in results) / len(results)
    if all(isinstance(r, dict) for r in results):
        keys = [k for k in first if all(k in r for r in results)]
        return {k: mean_of([r[k] for r in results]) for k in keys}
    if all(isinstance(r, list) for r in results) and len({len(r) for r in results}) == 1:
        return [mean_of([r[i] for r in results]) for i in range(len(first))]
    if all(isinstance(r, str) for r in results):
        return first if all(r == first for r in results) else None
    return None


def study_runs(
    run_dirs: Sequence[str | Path],
    config: AlignmentConfig | None = None,
    *,
    field: Field | None = None,
    device: str | None = None,
    mc_samples: int = DEFAULT_MC_SAMPLES,
    mc_seed: int = DEFAULT_MC_SEED,
    sample_seed: int = DEFAULT_SAMPLE_SEED,
    with_initial: bool = DEFAULT_WITH_INITIAL,
) -> dict[str, Any]:
    """:func:`study_run` of several run folders and the mean over the runs of each algorithm.

    Args:
        run_dirs: the run folders.
        config: the states and tolerances (default :class:`AlignmentConfig`).
        field: the field (default: each run's training field).
        device: device to load the agents on.
        mc_samples: Monte Carlo draws of E[a].
        mc_seed: their seed.
        sample_seed: seed of the random-sample definition.
        with_initial: also study each run's initial agents (see :func:`study_run`).

    Returns:
        ``{"runs": {run_dir: result}, "mean": {algo: leaf-wise mean (:func:`mean_of`)},
        "n_runs": {algo: count}}``.
    """
    runs = {
        str(d): study_run(
            d,
            config,
            field=field,
            device=device,
            mc_samples=mc_samples,
            mc_seed=mc_seed,
            sample_seed=sample_seed,
            with_initial=with_initial,
        )
        for d in run_dirs
    }
    by_algo: dict[str, list] = {}
    for r in runs.values():
        by_algo.setdefault(r["algo"], []).append(r)
    return {
        "runs": runs,
        "mean": {a: mean_of(rs) for a, rs in by_algo.items()},
        "n_runs": {a: len(rs) for a, rs in by_algo.items()},
    }
