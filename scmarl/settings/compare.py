"""Defaults of a comparison of schedulers (``scmarl compare``,
:func:`scmarl.evaluation.compare.run_comparison`), importable without torch."""

#: Schedulers of a default comparison (issue: the paper's Tables 1 and 4 plus the baselines).
DEFAULT_COMPARE_SCHEDULERS = (
    "triggered",
    "dmarl",
    "scmarl",
    "lb-ma-mpc",
    "scmarl+mpc",
    "scmarl+physics-mpc",
    "centralized",
)
#: Noise seeds of a default comparison.
DEFAULT_COMPARE_SEEDS = 5
#: Default folder of the trained inputs (``scmarl compare --runs``, a scheduler's context).
DEFAULT_RUNS_DIR = "runs"
#: Default output folder of ``scmarl compare``.
DEFAULT_COMPARE_OUT = "runs/compare"
