"""The joint SCMARL / DMARL policy: coordinator actor → (decision augmentation) → zone actors.

:func:`make_scmarl_policy` chains the actors of :mod:`scmarl.modules.agents` with the
:class:`~scmarl.envs.transforms.DecisionAugmentation` of the environment room (paper §4.1,
Algorithm 1; see :mod:`scmarl.envs.transforms` for how c and c⁺ are written).
"""

from __future__ import annotations

from collections.abc import Mapping

from tensordict.nn import TensorDictModuleBase, TensorDictSequential

from scmarl.envs.transforms import DEFAULT_DECISION_VALUES, DecisionAugmentation
from scmarl.settings.env import DEFAULT_COORDINATOR_GROUP


def make_scmarl_policy(
    coordinator_actor: TensorDictModuleBase,
    zone_actors: Mapping[str, TensorDictModuleBase],
    *,
    coordinator_group: str = DEFAULT_COORDINATOR_GROUP,
    augment: bool = True,
    decision_values: tuple[float, float] = DEFAULT_DECISION_VALUES,
) -> TensorDictSequential:
    """The joint policy: coordinator actor → (augmentation) → zone actors.

    Args:
        coordinator_actor: writes ``(coordinator, "action")`` from the coordinator observation.
        zone_actors: zone group name → actor; with ``augment`` the actors must read
            ``(zone, "observation_aug")``, without it (DMARL) ``(zone, "observation")``.
        coordinator_group: name of the coordinator group.
        augment: insert :class:`DecisionAugmentation` (SCMARL); false gives DMARL.
        decision_values: values appended for c = 0 / 1.

    Returns:
        A ``TensorDictSequential``; with ``augment`` its module ``[1]`` is the
        :class:`DecisionAugmentation` (also at ``policy.augmentation``).
    """
    zones = dict(zone_actors)
    if not zones:
        raise ValueError("make_scmarl_policy needs at least one zone actor")
    modules: list = [coordinator_actor]
    aug = None
    if augment:
        aug = DecisionAugmentation(list(zones), coordinator_group, decision_values=decision_values)
        modules.append(aug)
    modules.extend(zones.values())
    policy = TensorDictSequential(*modules)
    policy.augmentation = aug
    return policy
