"""``scmarl advise``: today's irrigation for a real field (the parser imports nothing heavy).

Examples::

    scmarl advise --field-csv field.csv --weather weather.csv --sensor-log sensors.csv \\
        --forecast forecast.csv --day 2022-06-20               # the rule, stored in the store
    scmarl advise --checkpoint runs/scmarl_seed0 --weather weather.csv --sensor-log sensors.csv
    scmarl advise ... --json                                    # one JSON object on stdout
    scmarl advise ... --out advice/                             # advice.json and advice.png
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import date
from pathlib import Path
from typing import Any

from scmarl.advice.store import DEFAULT_STORE
from scmarl.cli_support import device_name, lazy_handler, positive_int
from scmarl.settings.advice import DEFAULT_PERSISTENCE_DAYS, DEFAULT_PROJECTION_DAYS
from scmarl.settings.control import DEFAULT_HORIZON
from scmarl.settings.season import DEFAULT_SEASON_START

#: The scheduler of ``advise`` without ``--scheduler`` or ``--checkpoint``.
DEFAULT_ADVISE_SCHEDULER = "triggered"
#: Weather-gap policies of ``--weather-missing`` (those of the weather readers).
WEATHER_MISSING_POLICIES = ("refuse", "fill")


def iso_day(text: str) -> date:
    """An ISO date ``YYYY-MM-DD`` (``argparse`` type)."""
    try:
        return date.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an ISO date (YYYY-MM-DD): {text!r}") from None


def month_day_text(text: str) -> tuple[int, int]:
    """``MM-DD`` → (month, day)."""
    try:
        d = date.fromisoformat(f"2001-{text}")
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a month and day (MM-DD): {text!r}") from None
    return d.month, d.day


def add_field_inputs(p: argparse.ArgumentParser) -> None:
    """The flags that describe a field and its data (``advise`` and ``serve``)."""
    p.add_argument("--field-csv", default=None, help="the field's zones (default: Lethbridge)")
    p.add_argument("--field-name", default=None, help="the field's label (default: file name)")
    p.add_argument(
        "--weather",
        default=None,
        help="observed weather CSV up to today (default: the built-in Lethbridge season)",
    )
    p.add_argument(
        "--weather-missing",
        choices=WEATHER_MISSING_POLICIES,
        default="refuse",
        help="gaps in the weather file: refuse them or fill them (docs/field_data.md)",
    )
    p.add_argument("--sensor-log", default=None, help="sensor readings CSV (docs/field_data.md)")
    p.add_argument("--forecast", default=None, help="forecast CSV (docs/field_data.md)")
    p.add_argument(
        "--irrigation-log",
        default=None,
        help="what was actually applied, CSV date,zone,amount_mm (default: the stored advice)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        help=f"a registered scheduler (default: the run's algorithm with --checkpoint, else "
        f"{DEFAULT_ADVISE_SCHEDULER})",
    )
    p.add_argument("--checkpoint", default=None, help="a training run folder (trained agents)")
    p.add_argument("--runs", default=None, help="folder of training runs (MPC schedulers)")
    p.add_argument("--surrogate", default=None, help="surrogate file of the LSTM MPC schedulers")
    p.add_argument(
        "--store",
        default=DEFAULT_STORE,
        help="the SQLite store: a path or sqlite:///PATH (default: ./%(default)s)",
    )
    p.add_argument(
        "--season-start",
        type=month_day_text,
        default=DEFAULT_SEASON_START,
        metavar="MM-DD",
        help="the EKF's first day (default 05-15)",
    )
    p.add_argument(
        "--projection-days",
        type=positive_int,
        default=DEFAULT_PROJECTION_DAYS,
        help="days of the θ_RZ projection",
    )
    p.add_argument(
        "--persistence-days",
        type=positive_int,
        default=DEFAULT_PERSISTENCE_DAYS,
        help="observed days whose mean ET0 the projection uses beyond the forecast",
    )
    p.add_argument(
        "--forecast-horizon",
        type=positive_int,
        default=DEFAULT_HORIZON,
        help="forecast days given to the MPC schedulers (their horizon; agents trained with "
        "forecast_days=K get at least K + 1, an MPC over them H + K)",
    )
    p.add_argument("--device", type=device_name, default=None)


def add_advise_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``scmarl advise``."""
    p = sub.add_parser(
        "advise",
        help="today's irrigation for a real field (sensor history, weather, a scheduler)",
        description="Today's irrigation for a real field: the EKF warms up from the sensor "
        "history, the scheduler decides, and the day is kept in the store "
        "(docs/tutorials/your_field_every_morning.md).",
    )
    p.add_argument(
        "--day",
        type=iso_day,
        default=None,
        help="the day to advise (default: today's date)",
    )
    add_field_inputs(p)
    p.add_argument("--no-store", action="store_true", help="keep nothing (no store)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead")
    p.add_argument("--out", default=None, help="also write advice.json and advice.png here")
    p.set_defaults(func=lazy_handler("scmarl.advice.cli", "advise_command"))


# ---------------------------------------------------------------------------- the handler


def field_setup(args: argparse.Namespace, *, store: bool = True) -> dict[str, Any]:
    """The field, the scheduler, the advisor and the store of ``advise``/``serve`` flags."""
    from scmarl.advice.advisor import Advisor
    from scmarl.field import Field
    from scmarl.provenance import file_sha256
    from scmarl.schedulers.context import SchedulerContext
    from scmarl.schedulers.registry import (
        RULE,
        UNTRAINED_KINDS,
        scheduler_entry,
        scheduler_names,
    )
    from scmarl.settings.advice import AdviceConfig
    from scmarl.settings.season import SeasonConfig

    checkpoint = Path(args.checkpoint) if args.checkpoint else None
    if checkpoint is not None and not (checkpoint / "config.json").is_file():
        raise SystemExit(f"--checkpoint {checkpoint}: not a training run folder (no config.json)")
    name = args.scheduler
    if name is None:
        name = _run_algo(checkpoint) if checkpoint is not None else DEFAULT_ADVISE_SCHEDULER
    try:
        entry = scheduler_entry(name)
    except ValueError:
        raise SystemExit(
            f"unknown scheduler {name!r}; available: {', '.join(scheduler_names())}"
        ) from None
    ident = [name]
    if entry.kind in UNTRAINED_KINDS and checkpoint is not None:
        raise SystemExit(f"--checkpoint is for trained schedulers; {name!r} uses no run")
    if entry.kind == RULE:
        scheduler = entry.build()
    else:
        ctx = SchedulerContext(
            runs_dir=Path(args.runs) if args.runs else SchedulerContext().runs_dir,
            surrogate_path=Path(args.surrogate) if args.surrogate else None,
            horizon=args.forecast_horizon,
            device=args.device,
        )
        if checkpoint is not None:
            ctx = ctx.with_run(entry.runs[0], checkpoint)
        try:
            scheduler = entry.build(ctx)
        except (FileNotFoundError, ValueError) as err:
            raise SystemExit(f"--scheduler {name}: {err}") from err
        for algo in entry.runs:
            last = ctx.run(algo) / "checkpoints" / "last.pt"
            ident.append(file_sha256(last) if last.is_file() else str(ctx.run(algo)))
        if entry.surrogate:
            ident.append(file_sha256(ctx.surrogate_file))
    run_field = _scheduler_field(scheduler)
    if args.field_csv is not None:
        field = Field.from_csv(args.field_csv)
        label = args.field_name or Path(args.field_csv).stem
    else:
        field = run_field if run_field is not None else Field.lethbridge()
        label = args.field_name or ("run field" if run_field is not None else "lethbridge")
    if run_field is not None and run_field != field:
        raise SystemExit(
            f"--field-csv {args.field_csv}: the agents of {checkpoint or name} were trained on "
            f"another field ({run_field.n_zones} zones {', '.join(run_field.zone_names)}); "
            "advise the run's own field (leave out --field-csv)"
        )
    config = AdviceConfig(
        season=SeasonConfig(start=tuple(args.season_start), progress=False),
        projection_days=args.projection_days,
        persistence_days=args.persistence_days,
        forecast_horizon=args.forecast_horizon,
    )
    advisor = Advisor(
        field,
        scheduler,
        config,
        field_name=label,
        scheduler_id="/".join(ident),
        needs_forecast=entry.needs_forecast_for(scheduler),
        device=args.device,
    )
    st = None
    if store:
        from scmarl.advice.store import AdviceStore

        st = AdviceStore(args.store)
        st.register_field(advisor.field_id, label, field_csv_text(field), field.zone_names)
    return {"advisor": advisor, "store": st, "field": field}


def field_csv_text(field) -> str:
    """The field in the CSV format of :meth:`~scmarl.field.Field.from_csv`."""
    return field.to_csv_text()


def _run_algo(checkpoint: Path) -> str:
    try:
        algo = json.loads((checkpoint / "config.json").read_text()).get("algo")
    except (OSError, ValueError) as err:
        raise SystemExit(f"--checkpoint {checkpoint}: unreadable config.json ({err})") from None
    if not isinstance(algo, str):
        raise SystemExit(f"--checkpoint {checkpoint}: config.json names no algorithm")
    return algo


def _scheduler_field(scheduler):
    """The field a trained scheduler's agents were trained on (``None`` for rules): the agents'
    own, an MPC scheduler's model field (the agents'), or the decentralized zone agents'."""
    field = getattr(scheduler, "field", None)
    if field is None and hasattr(scheduler, "zone_agents"):
        fields = {getattr(a, "field", None) for a in scheduler.zone_agents.values()}
        field = fields.pop() if len(fields) == 1 else None
    return field


def day_inputs(args: argparse.Namespace, advisor, store, day: date) -> dict[str, Any]:
    """The weather, readings (file and store), forecast and irrigation log of ``day``."""
    from scmarl.advice.inputs import merge_logs, read_irrigation_log, readings_log
    from scmarl.estimation.sensor_log import read_sensor_log
    from scmarl.evaluation.season import load_evaluation_weather
    from scmarl.weather.forecast_table import read_forecast_csv
    from scmarl.weather.readers import read_weather_csv

    field = advisor.field
    if args.weather is not None:
        path = Path(args.weather)
        if not path.is_file():
            raise FileNotFoundError(f"--weather {path}: no such file")
        weather = read_weather_csv(path, missing=args.weather_missing)
    else:
        weather = load_evaluation_weather()
    log = None
    if args.sensor_log is not None:
        depth = advisor.config.season.sensor.depth
        log = read_sensor_log(args.sensor_log, field.zone_names, depth_m=depth).until(day)
    if store is not None:  # readings posted after `day` do not exist yet on that morning
        stored = readings_log(store.readings(advisor.field_id, until=day), field.zone_names)
        log = merge_logs(log, stored)
    forecast = read_forecast_csv(args.forecast) if args.forecast else None
    applied = (
        read_irrigation_log(args.irrigation_log, field.zone_names) if args.irrigation_log else None
    )
    return {"weather": weather, "readings": log, "forecast": forecast, "applied": applied}


def season_so_far(store, advisor, day: date):
    """The stored days of the field up to ``day`` (``None`` without a store or days)."""
    from scmarl.advice.advisor import Advice
    from scmarl.advice.report import SeasonSoFar

    if store is None:
        return None
    days = [Advice.from_json(r.advice) for r in store.history(advisor.field_id, until=day)]
    return SeasonSoFar.from_advice(days) if days else None


def advise_command(args: argparse.Namespace) -> int:
    """``scmarl advise``: print (and store) today's advice."""
    from scmarl.advice.report import format_advice, save_advice_figure
    from scmarl.cli_support import check_output_dir
    from scmarl.io import atomic_write_text

    if args.out is not None:
        check_output_dir(args.out, "--out")
    setup = field_setup(args, store=not args.no_store)
    advisor, store = setup["advisor"], setup["store"]
    day = args.day or date.today()
    try:
        inputs = day_inputs(args, advisor, store, day)
        advice = advisor.advise(day, store=store, **inputs)
        season = season_so_far(store, advisor, day)
    finally:
        if store is not None:
            store.close()
    data = advice.to_json()
    if args.out is not None:
        out = Path(args.out)
        atomic_write_text(out / "advice.json", json.dumps(data, indent=1) + "\n")
        save_advice_figure(advice, out / "advice.png", season)
    if args.json:
        json.dump(data, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(format_advice(advice))
        if store is not None:
            print(f"store: {Path(args.store)}")
        if args.out is not None:
            print(f"written: {Path(args.out) / 'advice.json'}, {Path(args.out) / 'advice.png'}")
    return 0
