"""Network settings of the agents (:mod:`scmarl.modules.agents`), importable without torch."""

#: Hidden layer sizes of every actor and critic (paper §5.2: 2 × 64).
DEFAULT_HIDDEN = (64, 64)
#: Initial Gaussian scale (pre-squash) of the zone policies.
DEFAULT_INIT_SCALE = 1.0
#: Stacked zone layout: one network per zone (``False``) or one shared by all zones (``True``).
DEFAULT_SHARE_ZONE_PARAMS = False
