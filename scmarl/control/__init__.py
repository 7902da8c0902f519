"""Model predictive control of the irrigation amounts (paper Appendix A; docs/model.md).

:class:`ZoneMPC` fixes the agents' binary decision sequence over the prediction horizon and
optimises every zone's amounts on a differentiable zone model: the Richards solver itself
(:class:`PhysicsZoneModel`), an LSTM surrogate (:class:`SurrogateZoneModel`) or the analytic
:class:`BucketZoneModel`. The problem and L-BFGS-B are in :mod:`scmarl.control.mpc`, the SCP
method in :mod:`scmarl.control.scp` and its Jacobians in :mod:`scmarl.control.jacobians`.
"""

from scmarl.control.models import (
    BucketZoneModel,
    PhysicsZoneModel,
    SurrogateZoneModel,
    ZoneModel,
    per_zone_series,
)
from scmarl.control.mpc import MPCSolution, ZoneMPC, check_decisions, mpc_cost
from scmarl.settings.control import DEFAULT_HORIZON, DEFAULT_MPC_STEPS_PER_DAY, MPCConfig

__all__ = [
    "DEFAULT_HORIZON",
    "DEFAULT_MPC_STEPS_PER_DAY",
    "BucketZoneModel",
    "MPCConfig",
    "MPCSolution",
    "PhysicsZoneModel",
    "SurrogateZoneModel",
    "ZoneMPC",
    "ZoneModel",
    "check_decisions",
    "mpc_cost",
    "per_zone_series",
]
