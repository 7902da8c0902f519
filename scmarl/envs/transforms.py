"""State augmentation (paper §4.1, Algorithm 1) and observation scaling (paper §5.2).

State augmentation
------------------
The paper's local agent at day t sees ``s_la = [y, ET0, Kc, Rn, c]`` with the decision c that is
*applied* on day t, and its successor state holds ``c⁺ = A_ca(s⁺_ca)``, the coordinator policy
evaluated on the successor coordinator state. An env-side transform only sees (t, t+1), so the
decision is written where it is known:

1. **In the policy.** :func:`scmarl.modules.make_scmarl_policy` chains
   ``coordinator actor → DecisionAugmentation → zone actors`` in one ``TensorDictSequential``:
   the coordinator samples c, :class:`DecisionAugmentation` writes
   ``(zone, "observation_aug") = [observation, c]`` (25 inputs for the paper's field) and the
   zone actors read it. Collected data therefore store, at every step, the c applied that day.
2. **For the successor state** (what the zone critics need in GAE):
   :func:`augment_next_state` evaluates the coordinator policy on
   ``("next", coordinator, "observation")`` and writes ``("next", zone, "observation_aug")``
   with that c⁺. Alternatively a :class:`DecisionAugmentation` holding ``coordinator_policy``
   can be appended to the environment: it then writes c⁺ into every step's and reset's output
   while collecting (same policy object, so the weights are current in-process; with
   ``ParallelEnv`` the workers hold copies, so prefer :func:`augment_next_state` there). The
   policy-side augmentation overwrites the root entry with the c actually applied.

A trainer: collect with the policy of :func:`scmarl.modules.make_scmarl_policy`; call
``augment_next_state(batch, coordinator_actor, augmentation)`` (under the exploration type the
c⁺ should be drawn with); then run per-group GAE with zone critics reading
``(zone, "observation_aug")`` and a coordinator critic reading ``(coordinator, "observation")``.
DMARL is the same pipeline with ``augment=False``: zone actors and critics read
``(zone, "observation")``.

Both work for the ``"stacked"`` zone layout (one zone group ``[B, M]``): c is appended to every
zone's row, ``(zones, "observation_aug")`` ``[B, M, 25]``.

Observation scaling
-------------------
:func:`make_observation_scaling` maps every group's observation to [−2, 2] by min–max with the
bounds of :class:`ScalingBounds` (θ per zone in [θr, θs] by default, ET0 in [0, 12] mm, Kc in
[0, 1.3], rain in [0, 100] mm), using torchrl's ``ObservationNorm`` (one per group, in place).
Values outside the bounds (a storm over 100 mm) map linearly outside [−2, 2]; nothing is
clipped. Each forecast day (``forecast_days``) gets the bounds of today's weather, and a
root-zone coordinator (``coordinator_inputs="root_zone"``) the zone's [θr, θs] for its θ_RZ.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import Compose, EnvBase, ObservationNorm, Transform
from torchrl.envs.utils import ExplorationType, set_exploration_type

from scmarl.envs.irrigation import IrrigationEnv
from scmarl.settings.env import DEFAULT_COORDINATOR_GROUP

#: Key of the zones' raw observation.
OBSERVATION_KEY = "observation"
#: Key of the zones' augmented observation [observation, c].
AUGMENTED_KEY = "observation_aug"
#: Key of a group's action.
ACTION_KEY = "action"
#: Values appended for c = 0 and c = 1 (the raw decision).
DEFAULT_DECISION_VALUES = (0.0, 1.0)
#: Target range of the min–max scaling (paper §5.2).
SCALED_RANGE = (-2.0, 2.0)
#: Scaling bounds of ET0 [mm/day]: above the uniform training range 1.04–9 and Lethbridge's
#: observed maxima.
DEFAULT_ET0_BOUNDS_MM = (0.0, 12.0)
#: Scaling bounds of Kc (the crop curve is clipped to [0.2, 1.25]; observation noise adds a few
#: hundredths).
DEFAULT_KC_BOUNDS = (0.0, 1.3)
#: Scaling bounds of daily rain [mm] (larger storms map above 2).
DEFAULT_RAIN_BOUNDS_MM = (0.0, 100.0)


def unwrap_irrigation_env(env: EnvBase) -> IrrigationEnv:
    """The :class:`IrrigationEnv` below any ``TransformedEnv`` wrappers of ``env``."""
    base = env
    while not isinstance(base, IrrigationEnv) and hasattr(base, "base_env"):
        base = base.base_env
    if not isinstance(base, IrrigationEnv):
        raise ValueError("expected an IrrigationEnv (or a TransformedEnv of one)")
    return base


def _exploration(exploration_type: ExplorationType | None):
    """``set_exploration_type(exploration_type)``; no change for ``None``."""
    if exploration_type is None:
        return contextlib.nullcontext()
    return set_exploration_type(exploration_type)


class DecisionAugmentation(Transform):
    """Append the coordinator's decision c to every zone observation.

    Used inside a policy (see :func:`scmarl.modules.make_scmarl_policy`), ``forward`` reads
    ``(coordinator, "action")`` from the same tensordict and writes
    ``(zone, "observation_aug") = cat(observation, value(c))``. Appended to an environment it
    needs ``coordinator_policy`` and writes the decision that policy takes on each output state
    (c⁺ of the successor state, c₀ on reset). :meth:`augment_next` does the latter for collected
    data.

    Args:
        zone_groups: names of the zone groups.
        coordinator_group: name of the coordinator group.
        observation_key: key of the zone observation inside each zone group.
        out_key: key written inside each zone group.
        action_key: key of the decision inside the coordinator group.
        decision_values: values appended for c = 0 and c = 1.
        coordinator_policy: the coordinator actor (needed only when appended to an env or for
            :meth:`augment_next` without an explicit policy).
        exploration_type: exploration type under which ``coordinator_policy`` is evaluated by
            the env-side use and :meth:`augment_next` (``None``: the caller's current one).

    Examples:
        >>> from tensordict import TensorDict
        >>> aug = DecisionAugmentation(["zone_1"])
        >>> coord = TensorDict({"action": torch.tensor([[1], [0]])}, [2, 1])
        >>> zone = TensorDict({"observation": torch.zeros(2, 1, 24)}, [2, 1])
        >>> td = TensorDict({"coordinator": coord, "zone_1": zone}, [2])
        >>> out = aug(td)
        >>> out["zone_1", "observation_aug"].shape, out["zone_1", "observation_aug"][:, 0, -1]
        (torch.Size([2, 1, 25]), tensor([1., 0.]))

        The stacked layout (one zone group ``[B, M]``): c goes to every zone's row.

        >>> zones = TensorDict({"observation": torch.zeros(2, 3, 24)}, [2, 3])
        >>> td = TensorDict({"coordinator": coord, "zones": zones}, [2])
        >>> DecisionAugmentation(["zones"])(td)["zones", "observation_aug"][..., -1]
        tensor([[1., 1., 1.],
                [0., 0., 0.]])
    """

    def __init__(
        self,
        zone_groups: Sequence[str],
        coordinator_group: str = DEFAULT_COORDINATOR_GROUP,
        *,
        observation_key: str = OBSERVATION_KEY,
        out_key: str = AUGMENTED_KEY,
        action_key: str = ACTION_KEY,
        decision_values: tuple[float, float] = DEFAULT_DECISION_VALUES,
        coordinator_policy: TensorDictModuleBase | None = None,
        exploration_type: ExplorationType | None = None,
    ):
        zone_groups = tuple(zone_groups)
        if not zone_groups:
            raise ValueError("DecisionAugmentation needs at least one zone group")
        super().__init__(
            in_keys=[(coordinator_group, action_key)] + [(z, observation_key) for z in zone_groups],
            out_keys=[(z, out_key) for z in zone_groups],
        )
        self.zone_groups = zone_groups
        self.coordinator_group = coordinator_group
        self.observation_key, self.out_key, self.action_key = observation_key, out_key, action_key
        self.decision_values = tuple(float(v) for v in decision_values)
        self.coordinator_policy = coordinator_policy
        self.exploration_type = exploration_type

    @classmethod
    def from_env(cls, env: EnvBase, **kwargs) -> DecisionAugmentation:
        """Build with the group names of an :class:`IrrigationEnv` (or a TransformedEnv of it)."""
        base = unwrap_irrigation_env(env)
        return cls(base.zone_groups, base.coordinator_group, **kwargs)

    # ----------------------------------------------------------------- core
    def decision_from_augmented(self, augmented: torch.Tensor) -> torch.Tensor:
        """Recover c ∈ {0, 1} (int64) from an augmented observation's last feature."""
        lo, hi = self.decision_values
        return torch.round((augmented[..., -1] - lo) / (hi - lo)).to(torch.int64)

    def _write(self, td: TensorDictBase, c: torch.Tensor) -> TensorDictBase:
        lo, hi = self.decision_values
        for z in self.zone_groups:
            obs = td.get((z, self.observation_key), None)
            if obs is None:
                raise KeyError(f"DecisionAugmentation: {(z, self.observation_key)!r} not found")
            # c is [*B, 1] (the coordinator's one agent); broadcast it over the zone group's
            # agents: [*B, 1, 1] per zone group, [*B, M, 1] for the stacked group.
            value = lo + (hi - lo) * c.to(obs.dtype)
            value = value.reshape(*obs.shape[:-2], 1, 1).expand(*obs.shape[:-1], 1)
            td.set((z, self.out_key), torch.cat([obs, value], -1))
        return td

    def _policy_decision(
        self, td: TensorDictBase, policy: TensorDictModuleBase | None
    ) -> torch.Tensor:
        policy = policy if policy is not None else self.coordinator_policy
        if policy is None:
            raise RuntimeError(
                "DecisionAugmentation needs coordinator_policy to decide c for an environment "
                "output (appended to an env, or augment_next without a policy); inside a policy "
                "pipeline it reads (coordinator, 'action') instead"
            )
        cg = self.coordinator_group
        sub = td.select(cg).copy()
        sub.get(cg).exclude(self.action_key, inplace=True)
        with torch.no_grad(), _exploration(self.exploration_type):
            out = policy(sub)
        return out.get((cg, self.action_key))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write the augmented zone observations from the decision in ``tensordict``."""
        c = tensordict.get((self.coordinator_group, self.action_key), None)
        if c is None:
            raise KeyError(
                f"DecisionAugmentation.forward needs {(self.coordinator_group, self.action_key)!r}"
                ": put it after the coordinator actor"
            )
        return self._write(tensordict, c)

    def augment_next(
        self, tensordict: TensorDictBase, coordinator_policy: TensorDictModuleBase | None = None
    ) -> TensorDictBase:
        """Write ``("next", zone, out_key)`` with c⁺ = coordinator policy on the next state."""
        nxt = tensordict.get("next")
        c_next = self._policy_decision(nxt, coordinator_policy)
        self._write(nxt, c_next)
        return tensordict

    # ----------------------------------------------------------------- env-side use
    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._write(next_tensordict, self._policy_decision(next_tensordict, None))

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for z in self.zone_groups:
            spec = observation_spec[z][self.observation_key]
            observation_spec[z][self.out_key] = Unbounded(
                (*spec.shape[:-1], spec.shape[-1] + 1), dtype=spec.dtype, device=spec.device
            )
        return observation_spec


def augment_next_state(
    tensordict: TensorDictBase,
    coordinator_policy: TensorDictModuleBase,
    augmentation: DecisionAugmentation,
    *,
    exploration_type: ExplorationType | None = None,
) -> TensorDictBase:
    """Give collected data the successor zone states of Algorithm 1 (before GAE).

    Evaluates ``coordinator_policy`` on ``("next", coordinator, "observation")`` and writes
    ``("next", zone, "observation_aug") = [next observation, c⁺]`` in place.

    Args:
        tensordict: collected data (any batch shape) with a ``"next"`` entry.
        coordinator_policy: the (current) coordinator actor; it must not depend on keys absent
            under ``"next"``.
        augmentation: the :class:`DecisionAugmentation` of the policy (keys, group names).
        exploration_type: how c⁺ is drawn (``None``: the caller's exploration type; torchrl's
            default samples c⁺ from the policy as collection does;
            ``ExplorationType.DETERMINISTIC`` takes the most likely decision).

    Returns:
        ``tensordict``, updated in place.
    """
    with _exploration(exploration_type):
        return augmentation.augment_next(tensordict, coordinator_policy)


@dataclass(frozen=True)
class ScalingBounds:
    """Min–max bounds of the observation scaling (paper §5.2: inputs scaled to [−2, 2]).

    Attributes:
        theta: ``None`` for each zone's [θr, θs], or one (low, high) for every zone.
        et0_mm: (low, high) of ET0 [mm/day].
        kc: (low, high) of Kc.
        rain_mm: (low, high) of daily rain [mm].
        target: the range the bounds map to.
    """

    theta: tuple[float, float] | None = None
    et0_mm: tuple[float, float] = DEFAULT_ET0_BOUNDS_MM
    kc: tuple[float, float] = DEFAULT_KC_BOUNDS
    rain_mm: tuple[float, float] = DEFAULT_RAIN_BOUNDS_MM
    target: tuple[float, float] = SCALED_RANGE

    def __post_init__(self) -> None:
        for name in ("theta", "et0_mm", "kc", "rain_mm", "target"):
            v = getattr(self, name)
            if v is not None and not v[0] < v[1]:
                raise ValueError(f"ScalingBounds.{name} needs low < high, got {v}")


def observation_bounds(
    env: IrrigationEnv, bounds: ScalingBounds | None = None
) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """Per-group (low, high) feature bounds of the raw observations.

    Each is ``[F]``, except for the stacked zone group (``zone_layout="stacked"``): ``[M, F]``,
    row i holding zone i's bounds (the same numbers as group ``zone_i`` of the groups layout).

    Examples:
        >>> from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
        >>> env = IrrigationEnv(config=IrrigationEnvConfig(episode_days=2), seed=0,
        ...                     zone_layout="stacked")
        >>> lo, hi = observation_bounds(env)["zones"]
        >>> lo.shape, float(lo[2, 0]), float(hi[2, 0])
        (torch.Size([3, 24]), 0.1, 0.39)

        Three forecast days and the root-zone coordinator:

        >>> env = IrrigationEnv(seed=0, config=IrrigationEnvConfig(
        ...     episode_days=2, forecast_days=3, coordinator_inputs="root_zone"))
        >>> lo, hi = observation_bounds(env)["coordinator"]
        >>> lo.shape, hi[:3].tolist(), hi[3:6].tolist() == hi[-3:].tolist()
        (torch.Size([15]), [0.43, 0.43, 0.39], True)
    """
    bounds = bounds or ScalingBounds()
    n = env.n_nodes
    lay = env.observation_layout
    soil = env.field.soil_parameters(torch.float64)
    day = torch.tensor([bounds.et0_mm, bounds.kc, bounds.rain_mm], dtype=torch.float64)
    # Today's weather, then each forecast day's: the same bounds for every day (day-major).
    weather = day.repeat(lay.forecast_days + 1, 1)

    def theta(i: int, nodes: int = n) -> torch.Tensor:
        lo, hi = bounds.theta or (float(soil.theta_r[i]), float(soil.theta_s[i]))
        return torch.tensor([lo, hi], dtype=torch.float64).expand(nodes, 2)

    rows = torch.stack([torch.cat([theta(i), weather]) for i in range(env.n_zones)])  # [M, F, 2]
    out = {}
    for g, part in env.layout.split(rows, dim=0).items():
        # [F] for a group of one zone, [M, F] for the stacked zone group.
        part = part if env.layout.is_stacked_group(g) else part[0]
        out[g] = (part[..., 0], part[..., 1])
    # θ_RZ is a weighted mean of the zone's θ, so it has the profile's bounds (one per zone).
    nodes = 1 if lay.root_zone else n
    coord = torch.cat([*(theta(i, nodes) for i in range(env.n_zones)), weather])
    out[env.coordinator_group] = (coord[:, 0], coord[:, 1])
    return out


def make_observation_scaling(
    env: IrrigationEnv, bounds: ScalingBounds | None = None, key: str = OBSERVATION_KEY
) -> Compose:
    """Min–max scaling of every group's observation to ``bounds.target`` (in place).

    Returns a ``Compose`` of one ``ObservationNorm`` per group (y = x·scale + loc).

    Examples:
        >>> from scmarl.envs import FixedWeatherSource, IrrigationEnv, IrrigationEnvConfig
        >>> from torchrl.envs import TransformedEnv
        >>> src = FixedWeatherSource.from_arrays([0.0] * 3, [5.0] * 3, [1.0] * 3)
        >>> env = IrrigationEnv(weather=src, seed=0, config=IrrigationEnvConfig(episode_days=2))
        >>> tenv = TransformedEnv(env, make_observation_scaling(env))
        >>> obs = tenv.reset()["zone_1", "observation"]
        >>> bool((obs.abs() <= 2).all())
        True
    """
    bounds = bounds or ScalingBounds()
    t_lo, t_hi = bounds.target
    odt = env.observation_dtype
    norms = []
    for group, (lo, hi) in observation_bounds(env, bounds).items():
        scale = (t_hi - t_lo) / (hi - lo)
        loc = t_lo - lo * scale
        norms.append(
            ObservationNorm(
                loc=loc.to(odt), scale=scale.to(odt), in_keys=[(group, key)], standard_normal=False
            )
        )
    return Compose(*norms)
