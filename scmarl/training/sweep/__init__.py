"""Many training runs at once on Ray: algorithms × configuration overrides × seeds.

A sweep is a list of :class:`SweepRun` (:func:`plan_sweep`): every algorithm × combination of
override values is one *configuration*, named by a readable tag (:func:`config_tag`, e.g.
``scmarl`` or ``dmarl__lr=3e-4``), and every configuration × seed is one *run*, trained in
``out_dir/{tag}/seed_{s}`` exactly as ``scmarl train`` trains one run folder
(:func:`scmarl.training.train` with ``seed=s``, ``seeds=None``, one torch thread, no progress bar),
so its metrics are bit-identical to the sequential run's.

:func:`run_sweep` runs each run as one Ray task (``num_cpus=1``); Ray does all the scheduling,
on a local Ray instance of ``workers`` CPUs or on an existing cluster (``address``). Before
anything starts, every run folder is inspected: a run whose checkpoint is finished
(``update == num_updates``) is skipped, an interrupted one resumes from its checkpoint, and a
folder holding a run of *different* settings is refused. A failing run is reported with its
error and does not stop the others. One tqdm bar counts the updates of all runs (the line counts
of their ``metrics.jsonl``, polled every :data:`POLL_INTERVAL_S` seconds). At the end
``out_dir/sweep.json``, ``out_dir/sweep.md`` and ``out_dir/sweep_rewards.png`` summarise every
configuration: the final reward per group (mean of the last :data:`FINAL_UPDATES` updates of a
run) as mean ± 95 % t-interval over seeds, the seeds, the wall time per run and the reward
curves. ``scmarl sweep`` (:mod:`scmarl.training.sweep_cli`) is the command line; ``docs/sweep.md``
the user's guide.

The package's rooms: :mod:`~scmarl.training.sweep.plan` (``--set`` values, tags, the planned
runs), :mod:`~scmarl.training.sweep.runs` (run folders, histories, outcomes),
:mod:`~scmarl.training.sweep.ray` (the Ray tasks) and :mod:`~scmarl.training.sweep.summary`
(intervals, tables, figures). Ray is an optional dependency (``pip install 'scmarl[ray]'``);
it is imported only when a sweep starts.

Examples:
    >>> parse_override("hidden=64x64,128x128")
    ('hidden', [(64, 64), (128, 128)])
    >>> config_tag("dmarl", {"lr": 3e-4, "max_grad_norm": None})
    'dmarl__lr=3e-4__max_grad_norm=none'
    >>> mean, half = t_interval([1.0, 2.0, 3.0])
    >>> round(mean, 6), round(half, 4)
    (2.0, 2.4841)
"""

from __future__ import annotations

from scmarl.training.sweep.plan import (
    DEFAULT_LOGGER,
    FALSE_WORDS,
    HIDDEN_SEPARATOR,
    RUN_THREADS,
    TAG_SEPARATOR,
    TRUE_WORDS,
    VALUE_SEPARATOR,
    config_tag,
    format_value,
    parse_override,
    parse_value,
    plan_sweep,
)
from scmarl.training.sweep.ray import (
    LOCAL_OBJECT_STORE_BYTES,
    POLL_INTERVAL_S,
    RAY_EXTRA_HINT,
    RAY_LOOPBACK_ENV,
    RAY_PRIVACY_ENV,
    TASK_CPUS,
    TASK_MAX_RETRIES,
    available_cpus,
    init_ray,
    run_sweep,
)
from scmarl.training.sweep.runs import (
    FAILED,
    REWARD_KEY_PATTERN,
    RUN_DIR,
    RUN_RECORD_FILE,
    SKIPPED,
    TRAINED,
    LineCounter,
    RunOutcome,
    SweepResult,
    SweepRun,
    inspect_run,
    read_checkpoint,
    run_histories,
    unit_runs,
)
from scmarl.training.sweep.summary import (
    CONFIDENCE,
    FIGURE_COLUMNS,
    FINAL_UPDATES,
    SCIENTIFIC_EXPONENT,
    SUMMARY_FIGURE,
    SUMMARY_JSON,
    SUMMARY_MD,
    final_rewards,
    format_interval,
    format_markdown,
    log_summary,
    plot_sweep_rewards,
    summarize,
    summary_table,
    t_interval,
    write_summary,
)

__all__ = [
    "CONFIDENCE",
    "DEFAULT_LOGGER",
    "FAILED",
    "FALSE_WORDS",
    "FIGURE_COLUMNS",
    "FINAL_UPDATES",
    "HIDDEN_SEPARATOR",
    "LOCAL_OBJECT_STORE_BYTES",
    "LineCounter",
    "POLL_INTERVAL_S",
    "RAY_EXTRA_HINT",
    "RAY_LOOPBACK_ENV",
    "RAY_PRIVACY_ENV",
    "REWARD_KEY_PATTERN",
    "RUN_DIR",
    "RUN_RECORD_FILE",
    "RUN_THREADS",
    "RunOutcome",
    "SCIENTIFIC_EXPONENT",
    "SKIPPED",
    "SUMMARY_FIGURE",
    "SUMMARY_JSON",
    "SUMMARY_MD",
    "SweepResult",
    "SweepRun",
    "TAG_SEPARATOR",
    "TASK_CPUS",
    "TASK_MAX_RETRIES",
    "TRAINED",
    "TRUE_WORDS",
    "VALUE_SEPARATOR",
    "available_cpus",
    "config_tag",
    "final_rewards",
    "format_interval",
    "format_markdown",
    "format_value",
    "init_ray",
    "inspect_run",
    "log_summary",
    "parse_override",
    "parse_value",
    "plan_sweep",
    "plot_sweep_rewards",
    "read_checkpoint",
    "run_histories",
    "run_sweep",
    "summarize",
    "summary_table",
    "t_interval",
    "unit_runs",
    "write_summary",
]
