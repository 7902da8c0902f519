"""The field of a training run, and which field an evaluation of runs uses (docs/evaluation.md).

A run folder records its field: ``config.json`` names it (``field_csv``, ``field_zones`` /
``field_seed``, or neither: the Lethbridge field), keeps its SHA-256 (``field_sha256``,
:func:`scmarl.provenance.field_sha256` of the field's content) and, for a field file, a copy of
it (``field.csv``, :data:`~scmarl.training.trainer.FIELD_FILE`), which is read in preference to
the original. Runs of older scmarl versions have neither record; their field is rebuilt from
their settings.

The commands that evaluate runs (``scmarl evaluate --checkpoint/--runs``, ``compare``,
``alignment``, ``reproduce``) evaluate them on their own field unless ``--field-csv`` names
another; :func:`evaluation_field` picks it and refuses a run trained on another field (the hashes
differ) unless ``other_field`` says that is intended, and even then when the agents cannot run
it (:func:`agents_field_problem`: another number of zones or nodes, zone names a decentralized
run does not know).

Imports no torch until a field is built.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from scmarl.settings.env import DEFAULT_COORDINATOR_INPUTS, DEFAULT_FORECAST_DAYS
from scmarl.training.config import FIELD_SHA256_KEY, TrainConfig, field_description

if TYPE_CHECKING:  # scmarl.field imports torch
    from scmarl.field import Field

#: The flag that asks for another field than the runs' own (the commands' spelling).
OTHER_FIELD_FLAG = "--other-field"
#: The flag that names the field of an evaluation.
FIELD_CSV_FLAG = "--field-csv"
#: Weather inputs of each observed day (ET0, Kc, rain: ``scmarl.envs.observations``'s
#: ``WEATHER_FEATURES``, which imports torch).
WEATHER_INPUTS_PER_DAY = 3


def read_run_config(run_dir: str | Path) -> dict[str, Any]:
    """A run folder's ``config.json`` (settings and records).

    Raises:
        FileNotFoundError: the folder has none (a multi-seed parent is named as one).
        ValueError: it is not a JSON object.
    """
    from scmarl.training.trainer import CONFIG_FILE, check_run_folder, read_run_json, seed_runs

    run_dir = Path(run_dir)
    cfg_file = run_dir / CONFIG_FILE
    if not cfg_file.is_file():
        if seed_runs(run_dir):
            check_run_folder(run_dir)  # names the seed runs
        raise FileNotFoundError(f"{run_dir} has no {CONFIG_FILE}: not a training run folder")
    return read_run_json(cfg_file)


def run_config(run_dir: str | Path) -> TrainConfig:
    """The run's :class:`TrainConfig`, its field file the folder's copy when it has one."""
    from scmarl.training.trainer import CONFIG_FILE, config_from_run

    run_dir = Path(run_dir)
    return config_from_run(read_run_config(run_dir), run_dir, run_dir / CONFIG_FILE)


def run_field(run_dir: str | Path) -> Field:
    """The whole field a run was trained on (the folder's copy of its file when it has one).

    Raises:
        FileNotFoundError: not a run folder.
        ValueError: the field is not the one ``config.json`` records.
    """
    from scmarl.training.trainer import CONFIG_FILE, check_field_record

    run_dir = Path(run_dir)
    data = read_run_config(run_dir)
    config = run_config(run_dir)
    return check_field_record(config, data, run_dir / CONFIG_FILE)


def run_field_sha256(run_dir: str | Path) -> str:
    """The run's field hash: the one ``config.json`` records, else (a run of an older scmarl)
    the hash of the field its settings build."""
    recorded = read_run_config(run_dir).get(FIELD_SHA256_KEY)
    if isinstance(recorded, str):
        return recorded
    from scmarl.provenance import field_sha256

    return field_sha256(run_field(run_dir))


def run_field_label(run_dir: str | Path) -> str:
    """The run's field in words, as ``config.json`` names it (the original file, not the
    copy)."""
    data = read_run_config(run_dir)
    if data.get("field_csv"):
        return f"the field file {data['field_csv']}"
    if data.get("field_zones") is not None:
        return f"Field.synthetic({data['field_zones']}, seed={data.get('field_seed', 0)})"
    return field_description(TrainConfig())


def coordinator_inputs_text(config: TrainConfig, m: int, n: int) -> str:
    """The coordinator's (or the centralized agent's) inputs of a run on ``m`` zones of ``n``
    nodes, in words: ``"M × N + W inputs"`` (every zone's θ profile) or, with
    ``coordinator_inputs="root_zone"``, ``"M θ_RZ + W inputs"``; W = 3·(K + 1) weather inputs,
    today's and K = ``forecast_days`` forecast days (docs/env.md).

    Examples:
        >>> coordinator_inputs_text(TrainConfig(), 3, 21)
        '3 × 21 + 3 inputs'
        >>> cfg = TrainConfig(env_kwargs={"forecast_days": 2, "coordinator_inputs": "root_zone"})
        >>> coordinator_inputs_text(cfg, 3, 21)
        '3 θ_RZ + 9 inputs'
    """
    env = dict(config.env_kwargs or {})
    k = int(env.get("forecast_days", DEFAULT_FORECAST_DAYS) or 0)
    w = WEATHER_INPUTS_PER_DAY * (k + 1)
    if env.get("coordinator_inputs", DEFAULT_COORDINATOR_INPUTS) == "root_zone":
        return f"{m} θ_RZ + {w} inputs"
    return f"{m} × {n} + {w} inputs"


def agents_field_problem(run_dir: str | Path, field: Field) -> str | None:
    """Why the agents of a run cannot act on ``field`` (``None``: they can).

    The agents' networks are sized by the training field: the coordinator (and the centralized
    agent) reads every zone's θ profile (zones × nodes + W weather inputs; one θ_RZ per zone
    instead with ``coordinator_inputs="root_zone"``), W = 3·(K + 1) with K the run's
    ``forecast_days`` (:func:`coordinator_inputs_text`), and there is one zone agent per zone (in
    the stacked layout one network slot per zone); a decentralized run finds each zone's agent
    by the zone's name.

    Examples:
        >>> import tempfile, json
        >>> d = Path(tempfile.mkdtemp())
        >>> _ = (d / "config.json").write_text(json.dumps({"algo": "scmarl"}))
        >>> from scmarl.field import Field
        >>> agents_field_problem(d, Field.synthetic(3, seed=1)) is None
        True
        >>> agents_field_problem(d, Field.synthetic(4, seed=1))[:40]
        'its agents were trained on 3 zones and t'
    """
    config = run_config(run_dir)
    trained = run_field(run_dir)
    m, n = trained.n_zones, trained.grid.n_nodes
    if field.n_zones != m:
        inputs = coordinator_inputs_text(config, m, n)
        if config.algo == "decentralized":
            why = "there is one agent per zone, found by the zone's name"
        elif config.zone_layout == "stacked":
            why = (
                "the stacked zone networks have one slot per zone and the coordinator reads "
                f"{inputs}"
            )
        elif config.algo == "centralized":
            why = f"the hybrid agent reads {inputs} and prescribes {m} amounts"
        else:
            why = f"the coordinator reads {inputs} and there is one zone agent per zone"
        return (
            f"its agents were trained on {m} zones and the field has {field.n_zones} ({why}); "
            "train agents on this field instead"
        )
    if field.grid.n_nodes != n:
        return (
            f"its agents read {n}-node θ profiles and the field's grid has "
            f"{field.grid.n_nodes} nodes"
        )
    if config.algo == "decentralized" and field.zone_names != trained.zone_names:
        return (
            f"a decentralized run finds each zone's agent by name: it has agents for "
            f"{', '.join(trained.zone_names)}, the field has zones {', '.join(field.zone_names)}"
        )
    return None


def read_field_file(path: str | Path, flag: str = FIELD_CSV_FLAG) -> Field:
    """The field of a ``--field-csv`` file.

    Raises:
        ValueError: a missing or unreadable file (naming the flag), or a bad row (naming file,
            line and column).
    """
    from scmarl.field import Field

    try:
        return Field.from_csv(path)
    except OSError as err:
        raise ValueError(f"{flag} {path}: {err.strerror or err}") from None


def evaluation_field(
    runs: Sequence[str | Path] = (),
    field_csv: str | Path | None = None,
    *,
    other_field: bool = False,
) -> Field:
    """The field an evaluation of ``runs`` uses, checked against every run.

    The field is ``field_csv`` when given, else the runs' own field (they must share one), else
    (no runs: rules only) the Lethbridge field. Every run must have been trained on it (equal
    :func:`~scmarl.provenance.field_sha256`) unless ``other_field``; and its agents must be able
    to act on it (:func:`agents_field_problem`) in any case.

    Args:
        runs: the training run folders whose agents are evaluated.
        field_csv: the ``--field-csv`` file (``None``: the runs' own field).
        other_field: evaluate runs on a field they were not trained on (``--other-field``).

    Raises:
        ValueError: one line saying which run, which fields (and their hashes) and what to do.

    Examples:
        >>> evaluation_field().zone_names
        ('MZ1', 'MZ2', 'MZ3')
    """
    from scmarl.field import Field
    from scmarl.provenance import field_sha256, short_hash

    runs = [Path(r) for r in runs]
    if field_csv is not None:
        field = read_field_file(field_csv)
        label = f"{FIELD_CSV_FLAG} {field_csv}"
    elif runs:
        hashes = {r: run_field_sha256(r) for r in runs}
        first = runs[0]
        other = next((r for r in runs if hashes[r] != hashes[first]), None)
        if other is not None:
            raise ValueError(
                f"the runs were trained on different fields ({first}: {run_field_label(first)}, "
                f"sha256 {short_hash(hashes[first])}; {other}: {run_field_label(other)}, sha256 "
                f"{short_hash(hashes[other])}): give {FIELD_CSV_FLAG} FILE to choose the field "
                f"(and {OTHER_FIELD_FLAG} for the runs of another field)"
            )
        field = run_field(first)
        label = f"the field of {first}"
    else:
        return Field.lethbridge()
    wanted = field_sha256(field)
    for run in runs:
        sha = run_field_sha256(run)
        if sha != wanted and not other_field:
            raise ValueError(
                f"{run} was trained on {run_field_label(run)} (sha256 {short_hash(sha)}), not "
                f"on the field evaluated, {label} (sha256 {short_hash(wanted)}): pass "
                f"{OTHER_FIELD_FLAG} to evaluate its agents on this field anyway, or leave out "
                f"{FIELD_CSV_FLAG} to evaluate on the run's own field"
            )
        problem = agents_field_problem(run, field) if sha != wanted else None
        if problem is not None:
            raise ValueError(
                f"{run} cannot be evaluated on {label}, even with {OTHER_FIELD_FLAG}: {problem}"
            )
    return field


def recorded_field_csv(run_dir: str | Path) -> str | None:
    """The field file a run folder was trained on, as the folder keeps it: its copy when it
    has one, else the path ``config.json`` names (``None``: a built-in field, or no run)."""
    from scmarl.training.trainer import FIELD_FILE

    try:
        data = read_run_config(run_dir)
    except (FileNotFoundError, ValueError):
        return None
    named = data.get("field_csv")
    if not named:
        return None
    copy = Path(run_dir) / FIELD_FILE
    return str(copy.absolute()) if copy.is_file() else os.path.abspath(named)


__all__ = [
    "FIELD_CSV_FLAG",
    "OTHER_FIELD_FLAG",
    "agents_field_problem",
    "evaluation_field",
    "read_field_file",
    "read_run_config",
    "recorded_field_csv",
    "run_config",
    "run_field",
    "run_field_label",
    "run_field_sha256",
]
