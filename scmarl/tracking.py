"""Experiment trackers: the torchrl logger of a run, figures, tables and run grouping.

One place decides how ``scmarl train``, ``evaluate``, ``compare`` and ``sweep`` talk to an
experiment tracker (:data:`LOGGERS`):

* ``"csv"``: torchrl's ``CSVLogger``, scalars only (``RUN/logs/scalars/{name}.csv``);
* ``"wandb"``: Weights & Biases, **offline unless** ``WANDB_MODE=online``
  (:func:`wandb_mode`); the run lives in ``RUN/logs/wandb/offline-run-*`` until
  ``wandb sync`` uploads it. Every scalar of one step goes into one history row whose W&B step
  is the update (or the given step); figures are ``wandb.Image``, tables ``wandb.Table``; the
  run carries ``group``, ``job_type``, ``tags`` and the settings as its config (``algo`` and
  ``seed`` among them for training runs), so a dashboard can group by algorithm and seed;
* ``"tensorboard"``: torchrl's ``TensorboardLogger`` (event files in ``RUN/logs``; needs the
  ``tensorboard`` package: ``pip install 'scmarl[tensorboard]'``); figures are images, tables
  and the settings Markdown text;
* ``"none"``: no logger (``None``); every function here accepts ``None`` and does nothing.

This module imports no torch, torchrl or tracker at import time (the command-line parsers
import :data:`LOGGERS` from it); :func:`make_logger` imports what the chosen tracker needs.
``docs/dashboards.md`` is the user's guide.

Examples:
    >>> import tempfile
    >>> run = Path(tempfile.mkdtemp())
    >>> logger = make_logger("csv", run, name="demo", config={"algo": "scmarl", "seed": 0})
    >>> log_scalars(logger, {"train/zone1/episode_reward": -3.5}, step=1)
    >>> log_table(logger, "metrics", ["metric", "value"], [["yield", 1.2]])  # csv: skipped
    >>> finish(logger)
    >>> (run / "logs" / "scalars" / "train" / "zone1" / "episode_reward.csv").read_text()
    '1,-3.5\\n'
    >>> make_logger("none", run, name="demo", config={}) is None
    True
    >>> run_identity(Path("runs/sweep/dmarl__lr=3e-4/seed_2"), algo="dmarl")
    ('dmarl__lr=3e-4/seed_2', 'dmarl__lr=3e-4')
"""

from __future__ import annotations

import functools
import importlib
import json
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from scmarl.cli_support import UserError
from scmarl.io import json_safe

#: Logger kinds (the ``--logger`` choices of ``evaluate`` and ``compare``; ``train`` and
#: ``sweep`` use :data:`scmarl.training.config.LOGGERS`, the same names).
LOGGERS = ("none", "csv", "wandb", "tensorboard")
#: Loggers that hold figures and tables (the csv logger keeps scalars only).
MEDIA_LOGGERS = ("wandb", "tensorboard")
#: Sub-folder of a run (or output) folder holding the logger's files (torchrl's experiment
#: name: ``logs/scalars/*.csv``, ``logs/events.out.tfevents.*``, ``logs/wandb/``).
LOG_DIR = "logs"
#: W&B project of every run unless ``WANDB_PROJECT`` says otherwise.
WANDB_PROJECT = "scmarl"
#: W&B mode when ``WANDB_MODE`` is unset: nothing leaves the machine until ``wandb sync``.
DEFAULT_WANDB_MODE = "offline"
#: Package each tracker needs, and what to install when it is missing.
TRACKER_PACKAGES = {
    "wandb": ("wandb", "pip install wandb"),
    "tensorboard": ("tensorboard", "pip install 'scmarl[tensorboard]'"),
}
#: Run folders below an experiment folder: ``seed_{s}`` (``--seeds``, sweeps) and ``zone_{z}``
#: (the zones of a ``"decentralized"`` run).
_SEED_DIR, _ZONE_DIR = re.compile(r"^seed_-?\d+$"), re.compile(r"^zone_.+$")


def wandb_mode(environ: Mapping[str, str] | None = None) -> str:
    """The W&B mode: ``WANDB_MODE`` of ``environ`` (default ``os.environ``; ``dryrun`` read as
    ``offline``), else ``"offline"``.

    Examples:
        >>> [wandb_mode({"WANDB_MODE": m}) for m in ("", "dryrun", "online", "disabled")]
        ['offline', 'offline', 'online', 'disabled']
        >>> wandb_mode({})
        'offline'
    """
    environ = os.environ if environ is None else environ
    mode = environ.get("WANDB_MODE", "").strip().lower() or DEFAULT_WANDB_MODE
    return "offline" if mode == "dryrun" else mode


def check_available(kind: str) -> None:
    """Refuse a logger kind that is unknown or whose package is missing, before any compute.

    Raises:
        UserError: naming the kinds, or the package and how to install it (the ``scmarl``
            command prints it as one line).

    Examples:
        >>> check_available("csv")
        >>> check_available("mlflow")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        scmarl.cli_support.UserError: unknown logger 'mlflow'; choose one of none, csv, ...
    """
    if kind not in LOGGERS:
        raise UserError(f"unknown logger {kind!r}; choose one of {', '.join(LOGGERS)}")
    if kind not in TRACKER_PACKAGES:
        return
    module, hint = TRACKER_PACKAGES[kind]
    try:
        importlib.import_module(module)
    except ImportError as err:
        raise UserError(f"logger {kind!r} needs the {module} package: {hint} ({err})") from None


def run_identity(run_dir: str | Path, algo: str) -> tuple[str, str]:
    """A training run's tracker name and group, from its folder.

    A folder ``seed_{s}`` (``scmarl train --seeds``, ``scmarl sweep``) or ``zone_{z}`` (a zone
    of a ``"decentralized"`` run) is named with the experiment folder above it; the group is
    that experiment folder when there is a ``seed_`` level (the multi-seed parent, the sweep
    configuration's tag), ``"decentralized"`` for the zones of a one-seed decentralized run, and
    ``algo`` otherwise. The seeds of one configuration thus share a group.

    Examples:
        >>> run_identity(Path("runs/scmarl_seed3"), algo="scmarl")
        ('scmarl_seed3', 'scmarl')
        >>> run_identity(Path("runs/dmarl/seed_1"), algo="dmarl")
        ('dmarl/seed_1', 'dmarl')
        >>> run_identity(Path("runs/decentralized_seed0/zone_z1"), algo="centralized")
        ('decentralized_seed0/zone_z1', 'decentralized')
    """
    path = Path(run_dir)
    levels = []
    while path.name and (_SEED_DIR.match(path.name) or _ZONE_DIR.match(path.name)):
        levels.insert(0, path.name)
        path = path.parent
    experiment = path.name or algo
    name = "/".join([experiment, *levels])
    if any(_SEED_DIR.match(p) for p in levels):
        return name, experiment
    if levels:  # zone folders only
        return name, "decentralized"
    return name, algo


@functools.cache
def _wandb_logger_class() -> type:
    """torchrl's ``WandbLogger`` with one history row per step (imported on first use)."""
    from torchrl.record.loggers.wandb import WandbLogger

    class StepWandbLogger(WandbLogger):
        """``log_scalar(name, v, step=s)`` adds ``name`` to the W&B history row of step ``s``.

        torchrl's logger commits one row per scalar, each with its own ``{prefix}/step``
        counter; the trainer logs every key of an update at one step, so one row per update,
        at W&B step = update, is what a dashboard wants. The row is committed when a later
        step arrives or the run finishes.
        """

        def log_scalar(self, name, value, step=None, commit=True, **kwargs):
            if step is None:
                return super().log_scalar(name, value, step=None, commit=commit, **kwargs)
            self.experiment.log({name: value}, step=int(step), commit=False)
            return None

    return StepWandbLogger


def make_logger(
    kind: str,
    run_dir: str | Path,
    *,
    name: str,
    config: Mapping[str, Any],
    group: str | None = None,
    job_type: str | None = None,
    tags: Sequence[str] = (),
):
    """The torchrl logger of kind ``kind`` writing below ``run_dir/logs`` (``None`` for none).

    Args:
        kind: one of :data:`LOGGERS`.
        run_dir: the run (or output) folder; the logger's files go to ``run_dir/logs``.
        name: the run's display name (W&B ``name``).
        config: the settings (W&B run config; TensorBoard text ``config``; csv: not logged,
            the run folder has ``config.json``).
        group: W&B group (e.g. one training configuration, all its seeds).
        job_type: W&B job type (``"train"``, ``"evaluate"``, ``"compare"``, ``"sweep"``).
        tags: W&B tags.

    Returns:
        A ``torchrl.record.loggers.Logger``, or ``None`` for ``"none"``.

    Raises:
        UserError: an unknown kind or a missing package (:func:`check_available`).
    """
    check_available(kind)
    if kind == "none":
        return None
    run_dir = Path(run_dir)
    config = json_safe(dict(config), default=str)  # paths, tuples as JSON writes them
    if kind == "wandb":
        import wandb

        mode = wandb_mode()
        try:
            return _wandb_logger_class()(
                exp_name=name,
                offline=False,  # `mode` below; torchrl's offline=True sets WANDB_MODE globally
                save_dir=str(run_dir / LOG_DIR),
                project=os.environ.get("WANDB_PROJECT") or WANDB_PROJECT,
                log_env_packages=False,  # every installed package in the config: noise
                mode=mode,
                config=config,
                group=group,
                job_type=job_type,
                tags=list(tags) or None,
                # Several runs in one process (seeds one after the other, zones): each its own.
                reinit="create_new",
                # No console capture: the progress bars and prints stay as they are.
                settings=wandb.Settings(console="off"),
            )
        except wandb.errors.Error as err:  # e.g. WANDB_MODE=online without `wandb login`
            raise UserError(f"logger 'wandb' (WANDB_MODE={mode}): {err}") from err
    from torchrl.record.loggers import get_logger

    logger = get_logger(kind, str(run_dir), LOG_DIR)
    if kind == "tensorboard":
        text = "```json\n" + json.dumps(config, indent=2) + "\n```"
        logger.experiment.add_text("config", text, global_step=0)
    return logger


def make_train_logger(config: Mapping[str, Any], run_dir: str | Path):
    """The logger of one training run folder (``config``: the ``TrainConfig`` as a dict).

    Name and group come from :func:`run_identity`, the job type is ``"train"``, the tags
    ``algo=…``, ``seed=…`` (and ``zone=…``), and the W&B config is ``config`` plus
    ``run_dir``, so ``algo`` and ``seed`` are config keys a dashboard can group by.
    """
    name, group = run_identity(run_dir, config["algo"])
    tags = [f"algo={config['algo']}", f"seed={config['seed']}"]
    if config.get("zone") is not None:
        tags.append(f"zone={config['zone']}")
    return make_logger(
        config["logger"],
        run_dir,
        name=name,
        config={**config, "run_dir": str(run_dir)},
        group=group,
        job_type="train",
        tags=tags,
    )


def log_scalars(logger, values: Mapping[str, float], step: int) -> None:
    """Log every ``name → value`` at ``step`` (non-finite and non-numeric values skipped)."""
    if logger is None:
        return
    for key, value in values.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if value == value and abs(value) != float("inf"):
            logger.log_scalar(key, float(value), step=step)


def log_figure(logger, key: str, png_path: str | Path, step: int | None = None) -> None:
    """Log a PNG: ``wandb.Image`` (W&B), an image (TensorBoard); skipped for csv and none."""
    kind = logger_kind(logger)
    if kind not in MEDIA_LOGGERS or png_path is None or not Path(png_path).is_file():
        return
    if kind == "wandb":
        import wandb

        _wandb_log(logger, {key: wandb.Image(str(png_path))}, step)
    else:
        import matplotlib.image

        image = matplotlib.image.imread(str(png_path))[..., :3]  # RGB, floats in [0, 1]
        logger.experiment.add_image(key, image, global_step=step or 0, dataformats="HWC")


def log_table(
    logger,
    key: str,
    columns: Sequence[str],
    rows: Sequence[Sequence[Any]],
    step: int | None = None,
) -> None:
    """Log a table: ``wandb.Table`` (W&B), Markdown text (TensorBoard); skipped otherwise."""
    kind = logger_kind(logger)
    if kind not in MEDIA_LOGGERS:
        return
    rows = [list(r) for r in rows]
    if kind == "wandb":
        import wandb

        table = wandb.Table(columns=list(columns), data=rows, allow_mixed_types=True)
        _wandb_log(logger, {key: table}, step)
    else:
        logger.experiment.add_text(key, markdown_table(columns, rows), global_step=step or 0)


def markdown_table(columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A Markdown table (numbers with 4 significant digits; ``None`` as ``n/a``).

    Examples:
        >>> print(markdown_table(["scheduler", "yield"], [["never", 1.23456], ["triggered", None]]))
        | scheduler | yield |
        |---|---|
        | never | 1.235 |
        | triggered | n/a |
    """

    def cell(v: Any) -> str:
        if v is None:
            return "n/a"
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v).replace("|", "\\|")

    lines = ["| " + " | ".join(map(str, columns)) + " |", "|---" * len(columns) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


def finish(logger) -> None:
    """Write everything out and close the logger (a W&B run is finished)."""
    if logger is not None:
        logger.close()


def logger_kind(logger) -> str:
    """The kind of a logger of :func:`make_logger`: ``"wandb"``, ``"tensorboard"``, ``"csv"``
    or ``"none"``."""
    if logger is None:
        return "none"
    cls = type(logger).__name__.lower()
    for kind in ("wandb", "tensorboard", "csv"):
        if kind in cls:
            return kind
    return cls


def wandb_run_dir(logger) -> Path | None:
    """The local folder of a W&B logger's run (``wandb sync`` uploads it); else ``None``."""
    if logger_kind(logger) != "wandb":
        return None
    return Path(logger.experiment.dir).parent


def describe(logger) -> str | None:
    """One line for the user: where the logger's run is and how to look at it.

    Examples:
        >>> import tempfile
        >>> logger = make_logger("csv", tempfile.mkdtemp(), name="demo", config={})
        >>> describe(logger).startswith("CSV logs: ")
        True
    """
    kind = logger_kind(logger)
    if kind == "none":
        return None
    if kind == "wandb":
        run = logger.experiment
        if getattr(run, "disabled", False) or wandb_mode() == "disabled":
            return "W&B is disabled (WANDB_MODE=disabled): nothing was logged"
        if getattr(run, "offline", False) or not getattr(run, "url", None):
            where = wandb_run_dir(logger)
            return f"W&B offline run: {where} (upload it with: wandb sync {where})"
        return f"W&B run: {run.url}"
    log_dir = getattr(logger.experiment, "log_dir", None) or logger.log_dir
    if kind == "tensorboard":
        return f"TensorBoard events: {log_dir} (view them with: tensorboard --logdir {log_dir})"
    return f"CSV logs: {log_dir}"


def _wandb_log(logger, data: dict[str, Any], step: int | None) -> None:
    if step is None:
        logger.experiment.log(data)
    else:
        logger.experiment.log(data, step=int(step), commit=False)
