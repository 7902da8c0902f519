"""Actor and critic factories for the agent groups (see :mod:`scmarl.modules.agents`) and the
joint SCMARL / DMARL policy (:mod:`scmarl.modules.policy`).

An algorithm's whole set of agents is built by its class in :mod:`scmarl.algorithms`
(``get_algorithm("scmarl").make_agents(env)``, or :func:`scmarl.algorithms.build_agents` from a
run's settings).
"""

from scmarl.modules.agents import (
    JOINT_ACTION_KEY,
    REWARD_KEY,
    VALUE_KEY,
    Agents,
    HybridDistribution,
    SplitHybridAction,
    is_stacked_group,
    make_centralized_actor,
    make_centralized_agents,
    make_centralized_policy,
    make_coordinated_agents,
    make_coordinator_actor,
    make_critic,
    make_zone_actor,
    observation_size,
    stacked_u_max,
    zone_u_max,
)
from scmarl.modules.policy import make_scmarl_policy
from scmarl.settings.agents import DEFAULT_HIDDEN, DEFAULT_SHARE_ZONE_PARAMS

__all__ = [
    "DEFAULT_HIDDEN",
    "DEFAULT_SHARE_ZONE_PARAMS",
    "Agents",
    "JOINT_ACTION_KEY",
    "REWARD_KEY",
    "VALUE_KEY",
    "HybridDistribution",
    "SplitHybridAction",
    "is_stacked_group",
    "make_centralized_actor",
    "make_centralized_agents",
    "make_centralized_policy",
    "make_coordinated_agents",
    "make_coordinator_actor",
    "make_critic",
    "make_scmarl_policy",
    "make_zone_actor",
    "observation_size",
    "stacked_u_max",
    "zone_u_max",
]
