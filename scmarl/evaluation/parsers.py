"""The parsers of ``scmarl evaluate``, ``alignment``, ``demo`` and ``compare`` (no torch).

The handlers live in :mod:`scmarl.evaluation.cli` and :mod:`scmarl.evaluation.compare` and are
imported when a command runs (:func:`~scmarl.cli_support.lazy_handler`), so ``--help`` imports
nothing heavy. Settings flags are generated (:mod:`scmarl.flags`):

* every :class:`~scmarl.evaluation.season.SeasonConfig` field (``evaluate`` and ``compare``):
  ``--start``/``--end`` as ``MM-DD``, ``--n-days`` (alias ``--days``), ``--estimator``, ...;
  the nested settings of plain values as dotted flags (``--ekf.q 5e-4``,
  ``--sensor.noise-std 0``, ``--weather-noise.enabled/--no-weather-noise.enabled``,
  ``--forecast-noise.et0-std-per-lead-mm``, ``--solver.steps-per-day``);
  ``crop_schedule`` (seasonal ramps) has no flag;
* the :class:`~scmarl.control.mpc.MPCConfig` fields as ``--mpc.FIELD`` (``compare``, whose MPC
  schedulers use them; ``evaluate`` runs no MPC scheduler).

The flags are built from the settings classes themselves (:mod:`scmarl.settings`, which
imports no torch).
"""

from __future__ import annotations

import argparse
import dataclasses
from datetime import date
from typing import Any

from scmarl.cli_support import (
    device_name,
    lazy_handler,
    positive_int,
    positive_int_or_none,
    seed_int,
)
from scmarl.flags import FlagSpec, add_flags, build_nested, dataclass_flag_specs, given_values
from scmarl.schedulers.registry import scheduler_names
from scmarl.settings.alignment import DEFAULT_N_STATES as ALIGNMENT_N_STATES
from scmarl.settings.alignment import DEFAULT_SEED as ALIGNMENT_SEED
from scmarl.settings.alignment import DEFAULT_TOLERANCES as ALIGNMENT_TOLERANCES
from scmarl.settings.compare import (
    DEFAULT_COMPARE_OUT,
    DEFAULT_COMPARE_SCHEDULERS,
    DEFAULT_COMPARE_SEEDS,
    DEFAULT_RUNS_DIR,
)
from scmarl.settings.control import (
    DEFAULT_HORIZON,
    DEFAULT_UNIFICATION,
    UNIFICATION_RULES,
    MPCConfig,
)
from scmarl.settings.control import JACOBIAN_RULES as MPC_JACOBIAN_RULES
from scmarl.settings.control import METHODS as MPC_METHODS
from scmarl.settings.control import WARM_START_RULES as MPC_WARM_START_RULES
from scmarl.settings.season import (
    DEFAULT_YEAR,
    ESTIMATORS,
    INITIAL_ESTIMATES,
    MODEL_WEATHER,
    SeasonConfig,
)
from scmarl.settings.weather import DEFAULT_MISSING_POLICY, MISSING_POLICIES
from scmarl.tracking import LOGGERS

#: Flags of :class:`~scmarl.settings.season.SeasonConfig` (``crop_schedule``, seasonal ramps,
#: has none).
SEASON_CONFIG_FLAGS = tuple(dataclass_flag_specs(SeasonConfig))
#: Flags of :class:`~scmarl.settings.control.MPCConfig` (before the ``mpc.`` prefix).
MPC_CONFIG_FLAGS = tuple(dataclass_flag_specs(MPCConfig))

#: Default output folder of ``scmarl evaluate``.
DEFAULT_EVALUATE_OUT = "runs/evaluate"
#: Default output folder of ``scmarl demo``.
DEFAULT_DEMO_OUT = "runs/demo"
#: Prefix of the MPC flags (``--mpc.q-hi``).
MPC_PREFIX = "mpc."
#: Short spellings of season flags, kept from earlier versions.
SEASON_FLAG_ALIASES = {"n_days": ("--days",)}
#: Allowed values of the season and MPC settings (the flags' choices).
SEASON_CHOICES = {
    "estimator": ESTIMATORS,
    "model_weather": MODEL_WEATHER,
    "initial_estimate": INITIAL_ESTIMATES,
}
MPC_CHOICES = {
    MPC_PREFIX + "warm_start": MPC_WARM_START_RULES,
    MPC_PREFIX + "method": (*MPC_METHODS, None),
    MPC_PREFIX + "jacobian": MPC_JACOBIAN_RULES,
}
#: Help of ``--weather-missing``.
WEATHER_MISSING_HELP = (
    "what a gap in the --weather file does: refuse (an error naming the line) or fill "
    "(temperature and ET0 interpolated, rain 0; said in a warning)"
)
#: Help of ``--field-csv`` for the commands that evaluate training runs.
FIELD_CSV_HELP = (
    "field CSV to evaluate on (Field.from_csv; default: the training runs' own field, "
    "Lethbridge without runs)"
)
#: Help of ``--field-csv`` for the commands without training runs (``demo``).
FIELD_CSV_RULES_HELP = "field CSV (Field.from_csv; default: the Lethbridge field)"
#: Help of ``--other-field``.
OTHER_FIELD_HELP = (
    "evaluate runs on a --field-csv field they were not trained on (the same zone count and "
    "grid: the agents' networks are sized by their field)"
)
#: Help of ``--allow-extreme-weather``.
ALLOW_EXTREME_HELP = (
    "accept weather-file values beyond the plausibility bounds (ET0 > 20 mm/day, rain > "
    "500 mm/day, |T| > 60 °C, and temperatures outside [-40, 45] °C)"
)


def month_day(text: str) -> tuple[int, int]:
    """An ``argparse`` type: ``MM-DD`` → ``(month, day)``.

    Examples:
        >>> month_day("05-15")
        (5, 15)
    """
    try:
        month, day = (int(x) for x in text.split("-"))
        date(2001, month, day)
    except (ValueError, OverflowError) as err:  # OverflowError: beyond a C int
        raise argparse.ArgumentTypeError(f"expected MM-DD, got {text!r}") from err
    return month, day


month_day.__name__ = "MM-DD date"


def tolerance(text: str) -> str:
    """An ``argparse`` type: ``u_min`` or a number ≥ 0 (kept as text)."""
    if text == "u_min":
        return text
    try:
        if float(text) >= 0:
            return text
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"a tolerance is 'u_min' or a number >= 0, got {text!r}")


def mpc_flag_specs() -> tuple[FlagSpec, ...]:
    """The ``--mpc.FIELD`` flags: every :class:`~scmarl.control.mpc.MPCConfig` field."""
    return tuple(dataclasses.replace(s, name=MPC_PREFIX + s.name) for s in MPC_CONFIG_FLAGS)


def add_season_flags(parser: argparse.ArgumentParser, *, shown: dict | None = None) -> None:
    """One flag per :class:`~scmarl.evaluation.season.SeasonConfig` field (a group)."""
    group = parser.add_argument_group(
        "season settings (SeasonConfig)",
        "one flag per field; nested settings as --ekf.q, --sensor.noise-std, ...",
    )
    add_flags(
        group,
        SEASON_CONFIG_FLAGS,
        aliases=SEASON_FLAG_ALIASES,
        types={"start": month_day, "end": month_day, "n_days": positive_int_or_none},
        metavars={"start": "MM-DD", "end": "MM-DD", "n_days": "DAYS|none"},
        choices=SEASON_CHOICES,
        shown_defaults={
            "start": "05-15",
            "end": "09-04",
            "n_days": "none: from --start to --end",
            **(shown or {}),
        },
    )


def season_values(args: argparse.Namespace) -> dict[str, Any]:
    """The season flags that were given (dotted names for nested fields)."""
    return given_values(args, SEASON_CONFIG_FLAGS)


def season_config_from_args(args: argparse.Namespace, base: Any = None) -> Any:
    """``base`` (default ``SeasonConfig()``) with the season flags that were given.

    Raises:
        ValueError: a value the season settings refuse.
    """
    from scmarl.settings.season import SeasonConfig

    return build_nested(SeasonConfig, season_values(args), base)


def mpc_config_from_args(args: argparse.Namespace) -> Any:
    """The :class:`~scmarl.control.mpc.MPCConfig` of the ``--mpc.*`` flags (``None``: none given).

    Raises:
        ValueError: a value ``MPCConfig`` refuses.
    """
    values = {k[len(MPC_PREFIX) :]: v for k, v in given_values(args, mpc_flag_specs()).items()}
    if not values:
        return None
    from scmarl.settings.control import MPCConfig

    return MPCConfig(**values)


def _add_weather_source(p: argparse.ArgumentParser, year_help: str) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--weather", default=None, help="weather CSV (ACIS export or tidy)")
    # None: not given (the default year, generated when there is no data folder); a year that
    # is given must come from the data folder.
    src.add_argument("--year", type=int, default=None, help=year_help)
    p.add_argument("--allow-extreme-weather", action="store_true", help=ALLOW_EXTREME_HELP)
    p.add_argument(
        "--weather-missing",
        choices=MISSING_POLICIES,
        default=DEFAULT_MISSING_POLICY,
        help=WEATHER_MISSING_HELP,
    )


def add_field_flags(p: argparse.ArgumentParser, *, runs: bool = True) -> None:
    """``--field-csv`` (the field evaluated on) and, for commands that evaluate training runs,
    ``--other-field``."""
    p.add_argument(
        "--field-csv",
        default=None,
        metavar="FILE",
        help=FIELD_CSV_HELP if runs else FIELD_CSV_RULES_HELP,
    )
    if runs:
        p.add_argument("--other-field", action="store_true", help=OTHER_FIELD_HELP)


def add_logger_flag(p: argparse.ArgumentParser) -> None:
    """``--logger``: the experiment tracker of the outputs (:mod:`scmarl.tracking`)."""
    p.add_argument(
        "--logger",
        choices=LOGGERS,
        default="none",
        help="also log the settings, the metrics table and the figures to this tracker "
        "(wandb: offline unless WANDB_MODE=online; files in OUT/logs; docs/dashboards.md)",
    )


def add_evaluate_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``scmarl evaluate``, ``scmarl alignment`` and ``scmarl demo``."""
    ev = sub.add_parser(
        "evaluate",
        help="season-long closed-loop evaluation of schedulers",
        description="Season-long closed-loop evaluation of schedulers (docs/evaluation.md).",
    )
    ev.add_argument(
        "--scheduler",
        nargs="+",
        default=None,
        help="scheduler names (default: every available one)",
    )
    ev.add_argument("--checkpoint", default=None, help="training run folder for RL schedulers")
    ev.add_argument(
        "--runs",
        default=None,
        help="folder of training runs: every finished run of each --algo below it is "
        "evaluated (with the --scheduler rules, default: all rules), all in one batch",
    )
    ev.add_argument(
        "--algo", nargs="+", default=None, help="algorithms to pick up from --runs (e.g. scmarl)"
    )
    _add_weather_source(
        ev,
        f"Lethbridge CDA season from the weather data folder (SCMARL_WEATHER_DIR; default "
        f"{DEFAULT_YEAR}, a generated season when no --year is given and the folder is absent)",
    )
    add_field_flags(ev)
    ev.add_argument("--seeds", type=positive_int, default=1, help="noise seeds 0..N-1")
    ev.add_argument("--out", default=DEFAULT_EVALUATE_OUT)
    ev.add_argument(
        "--force",
        action="store_true",
        help="start even when the estimate exceeds the machine's memory or a day of compute",
    )
    ev.add_argument("--device", type=device_name, default=None)
    add_logger_flag(ev)
    ev.add_argument(
        "--print-config",
        action="store_true",
        help="print the resolved settings as JSON and exit (runs nothing)",
    )
    add_season_flags(ev)
    ev.set_defaults(func=lazy_handler("scmarl.evaluation.cli", "evaluate_command"))

    al = sub.add_parser(
        "alignment",
        help="agreement of trained local agents with the coordinator on random states (Table 3)",
    )
    al.add_argument("--checkpoint", required=True, help="training run folder")
    al.add_argument("--n", type=positive_int, default=ALIGNMENT_N_STATES, help="random states")
    al.add_argument("--seed", type=seed_int, default=ALIGNMENT_SEED, help="seed of the states")
    al.add_argument(
        "--tolerance",
        type=tolerance,
        nargs="+",
        default=[str(t) for t in ALIGNMENT_TOLERANCES],
        help="zero tolerances [mm/day] or 'u_min' (the first is the headline)",
    )
    al.add_argument("--json", action="store_true", help="print one JSON object")
    al.add_argument("--device", type=device_name, default=None)
    add_field_flags(al)
    al.set_defaults(func=lazy_handler("scmarl.evaluation.cli", "alignment_command"))

    demo = sub.add_parser("demo", help="a season with built-in weather (no data, no training)")
    demo.add_argument("--seed", type=seed_int, default=0, help="seed of the generated weather")
    demo.add_argument("--out", default=DEFAULT_DEMO_OUT)
    add_field_flags(demo, runs=False)
    demo.set_defaults(func=lazy_handler("scmarl.evaluation.cli", "demo_command"))


def add_compare_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``scmarl compare``."""
    p = sub.add_parser(
        "compare",
        help="the paper's comparison tables (1 and 4) from trained agents, N seeds",
        description="scmarl compare: the paper's comparison tables from our own trained agents "
        "(Tables 1 and 4).",
    )
    p.add_argument(
        "--scheduler",
        nargs="+",
        default=None,
        help=f"schedulers (default: {' '.join(DEFAULT_COMPARE_SCHEDULERS)}; "
        f"known: {' '.join(scheduler_names())})",
    )
    p.add_argument(
        "--seeds", type=positive_int, default=DEFAULT_COMPARE_SEEDS, help="noise seeds 0..N-1"
    )
    p.add_argument("--runs", default=DEFAULT_RUNS_DIR, help="folder of the trained inputs")
    p.add_argument("--surrogate", default=None, help="surrogate file (default RUNS/surrogate/)")
    p.add_argument("--out", default=DEFAULT_COMPARE_OUT)
    _add_weather_source(
        p,
        f"Lethbridge CDA season from the weather data folder (SCMARL_WEATHER_DIR; default "
        f"{DEFAULT_YEAR}, a generated season when no --year is given and the folder is absent)",
    )
    add_field_flags(p)
    p.add_argument(
        "--horizon",
        type=positive_int,
        default=DEFAULT_HORIZON,
        help="prediction horizon [days] of the horizon schedulers (and the season's forecast "
        "length unless --forecast-horizon says otherwise)",
    )
    p.add_argument(
        "--unification",
        choices=UNIFICATION_RULES,
        default=DEFAULT_UNIFICATION,
        help="LB-MA-MPC rule",
    )
    p.add_argument(
        "--physics-steps-per-day",
        type=positive_int,
        default=None,
        help="solver steps of the physics MPC",
    )
    p.add_argument(
        "--jobs", type=positive_int, default=1, help="worker processes (one season each)"
    )
    p.add_argument(
        "--train-episodes",
        type=positive_int,
        default=None,
        help="episodes for agents trained here",
    )
    p.add_argument("--train-config", default=None, help="JSON of TrainConfig fields for them")
    p.add_argument("--no-train", action="store_true", help="stop instead of training inputs")
    p.add_argument("--fresh", action="store_true", help="ignore stored seasons")
    p.add_argument("--device", type=device_name, default=None)
    add_logger_flag(p)
    p.add_argument(
        "--print-config",
        action="store_true",
        help="print the resolved settings as JSON and exit (runs and trains nothing)",
    )
    add_season_flags(p, shown={"forecast_horizon": "--horizon"})
    group = p.add_argument_group(
        "MPC settings (MPCConfig)", "weights and solver of the per-zone MPC of the MPC schedulers"
    )
    add_flags(group, mpc_flag_specs(), choices=MPC_CHOICES)
    p.set_defaults(func=lazy_handler("scmarl.evaluation.cli", "compare_command"))
