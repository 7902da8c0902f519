"""Defaults of the alignment evaluation (:class:`scmarl.evaluation.alignment.AlignmentConfig`,
paper Table 3), importable without torch."""

#: Random states evaluated (paper Table 3: 2,000).
DEFAULT_N_STATES = 2000
#: Seed of the random states.
DEFAULT_SEED = 0
#: Zero tolerances [mm/day]: ``"u_min"`` = each zone's u_min (headline), then 1 mm/day.
DEFAULT_TOLERANCES: tuple[float | str, ...] = ("u_min", 1.0)
