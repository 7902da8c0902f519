"""Train SCMARL / DMARL / the centralized baseline with per-group PPO (paper §4, §5.2).

The whole algorithm reads top to bottom in :func:`train_run`:

1. build the env (``B`` parallel fields, observations min–max scaled to [−2, 2]), then, through
   the algorithm's object (:mod:`scmarl.algorithms`, ``ALGORITHMS[config.algo]``), its agents
   (``build_agents``) and one ``ClipPPOLoss`` with its ``GAE`` per group (``make_losses``), and
   one Adam per group;
2. a ``torchrl.collectors.Collector`` yields batches of ``B × episode_days`` frames, i.e. exactly
   one whole episode per field (``reset_at_each_iter=True``), so Tensorforce's ``batch_size``
   (episodes per update, the paper's "minibatch size 64") is ``num_envs``;
3. per batch: the algorithm's ``process_batch`` (SCMARL's successor augmentation, the
   centralized reward) → per-group GAE → episode metrics (with the algorithm's ``metrics``) →
   the PPO optimisation of ``config.schedule`` (:data:`SCHEDULES`: ``"tensorforce"``,
   ``optimization_steps`` steps on random ``subsampling_fraction`` subsamples, or
   ``"minibatch-epochs"``, ``epochs`` over minibatches of ``minibatch_size``) → log
   ``train/{group}/...`` → checkpoint every ``checkpoint_every`` updates.

Fields and zone layouts: the training field is the Lethbridge preset unless ``field_zones``
(``Field.synthetic(field_zones, field_seed)``) or ``field_csv`` (``Field.from_csv``) says
otherwise; ``zone_layout="stacked"`` trains the M zones as ONE group with ``MultiAgentMLP``
actors / critics and one ``ClipPPOLoss`` (SCMARL and DMARL; see ``docs/zones.md``), so the PPO
cost per update hardly grows with M. Metrics keep the ``train/{group}/...`` names (the stacked
group's are means over its zones).

Defaults: the fields a training profile sets (:data:`~scmarl.training.profiles.PROFILE_FIELDS`)
default to the values of :data:`~scmarl.training.profiles.DEFAULT_PROFILE`;
:meth:`TrainConfig.from_profile` starts from another profile and records its name.

Run folder (``out_dir/run_name``): ``config.json`` (the settings that were run, and the records
:data:`~scmarl.training.config.RUN_RECORD_KEYS` of what trained the run: the field's
``field_sha256`` and the ``training_weather``, :func:`run_records`), ``field.csv``
(:data:`FIELD_FILE`: a copy of a ``field_csv`` file, which loading prefers),
``metrics.jsonl`` (one row per update; byte-identical for the same seed and command),
``timing.jsonl`` (the rows' wall-clock ``time/...`` keys), ``logs/`` (the torchrl logger's files),
``checkpoints/last.pt`` (atomic: written to a temporary file, then ``os.replace``; tensors and
plain data only, loaded with ``weights_only=True``: :mod:`scmarl.training.checkpoint`) and
``reward_curves.png``. With ``resume=True`` a run folder holding a checkpoint continues exactly
where it stopped: weights, optimisers, the torch, env and minibatch / subsampling generators and
the update counter are restored, so the continued run reproduces the uninterrupted one. Only a
larger ``episodes`` (and the fields of
:data:`~scmarl.training.config.RESUME_NEUTRAL_FIELDS`) may differ from the saved settings;
anything else is refused before any compute, the field by its content and the training weather
by its record included. ``metrics.jsonl`` and the CSV logs are cut back
to the checkpoint's update (:func:`truncate_csv_logs`), so after a kill no update is logged
twice. :class:`TrainConfig` itself lives in :mod:`scmarl.training.config` (no torch) and is
re-exported here.

Several seeds (``seeds=[0, …, 9]``): sequential runs in ``out_dir/run_name/seed_{s}``, then a
mean ± std reward figure per agent (paper Fig. 6) in ``out_dir/run_name``.

Threads: on CPU the batched Richards solver runs many small tensor ops; with a shared CPU,
intra-op threading can slow a step down by an order of magnitude, so ``num_threads`` defaults to
1 (``None`` keeps torch's setting).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from tqdm.auto import tqdm

from scmarl.algorithms import (  # re-exported: they used to live here
    ZONE_RUN_DIR,  # noqa: F401
    ZONE_SEED_STRIDE,  # noqa: F401
    Algorithm,
    Decentralized,
    algorithm_names,
    build_agents,
    get_algorithm,
)
from scmarl.devices import device_problem
from scmarl.envs.irrigation import IrrigationEnv
from scmarl.envs.transforms import make_observation_scaling
from scmarl.envs.weather_source import WeatherSource
from scmarl.io import (
    append_text,
    atomic_write,
    atomic_write_text,
    json_safe,
    load_module_state,
    load_optimiser_state,
    refuse_links,
)
from scmarl.locks import FolderLock
from scmarl.losses import ppo as ppo_lib
from scmarl.modules.agents import Agents
from scmarl.physics.units import MM_PER_M
from scmarl.settings.env import IrrigationEnvConfig
from scmarl.settings.solver import SolverConfig
from scmarl.training.checkpoint import (  # re-exported: they used to live here
    CHECKPOINT_KEYS,  # noqa: F401
    checkpoint_rng_state,
    load_checkpoint,
    restore_rng_state,
    save_checkpoint,
    state_hash,
)
from scmarl.training.config import (
    FIELD_SHA256_KEY,
    IMITATION_KEY,
    INIT_MATCH_FIELDS,
    INIT_RECORD_KEY,
    RESUME_GROWABLE_FIELDS,
    RESUME_NEUTRAL_FIELDS,
    TRAINING_WEATHER_KEY,
    TrainConfig,
    field_description,
    resume_differences,
    training_field,
    weather_difference,
)
from scmarl.training.plots import plot_reward_curves

#: File names inside a run folder.
CONFIG_FILE, METRICS_FILE, CHECKPOINT_FILE, FIGURE_FILE = (
    "config.json",
    "metrics.jsonl",
    "checkpoints/last.pt",
    "reward_curves.png",
)
#: Wall-clock times per update (``time/...`` keys with their ``update``), kept out of
#: ``metrics.jsonl`` so that the same seed and command give a byte-identical ``metrics.jsonl``.
TIMING_FILE = "timing.jsonl"
#: Prefix of the metrics keys that are wall-clock times (written to :data:`TIMING_FILE`).
TIMING_PREFIX = "time/"
#: Folder of the CSV logger's scalar files inside a run folder (torchrl's ``CSVLogger`` with
#: experiment name ``logs``: one ``step,value`` line per logged update in ``{name}.csv``).
CSV_SCALARS_DIR = "logs/scalars"
#: Algorithm each zone's run of a ``"decentralized"`` run uses (the hybrid agent on a one-zone
#: field: reward r^z_i − R_u·a_i − β_ca·R_c·c_i):
#: :attr:`scmarl.algorithms.Decentralized.zone_algorithm`.
DECENTRALIZED_ZONE_ALGO = Decentralized.zone_algorithm
#: Summary figure of a multi-seed run.
SEEDS_FIGURE_FILE = "reward_curves_mean_std.png"
#: The run folder's copy of its field file (``field_csv`` runs): the original bytes, so the
#: run still loads when the original moved (:func:`load_trained_agents` prefers the copy).
FIELD_FILE = "field.csv"
#: Sub-folders of a multi-seed parent folder (``train --seeds``): one run per seed.
SEED_RUN_GLOB = "seed_*"
#: Seed runs a message names before it says "…".
SHOWN_SEED_RUNS = 6
#: How a message spells an algorithm it cannot read from the folder.
ALGO_PLACEHOLDER = "ALGO"


@dataclass
class RunResult:
    """What :func:`train` returns.

    Attributes:
        run_dir: the run folder (the parent folder for several seeds).
        history: one metrics dict per update (empty for a multi-seed parent).
        figure: the reward-curve PNG.
        runs: the per-seed results of a multi-seed run.
        trained_updates: updates this call trained (0: the run was already finished), its
            unit runs' together for a multi-seed or decentralized run.
    """

    run_dir: Path
    history: list[dict[str, float]]
    figure: Path | None
    runs: list[RunResult] = field(default_factory=list)
    trained_updates: int = 0

    def __post_init__(self) -> None:
        if self.runs:
            self.trained_updates = sum(r.trained_updates for r in self.runs)


# ----------------------------------------------------------------------------- building blocks
def make_env(
    config: TrainConfig,
    batch_size: int | None = None,
    *,
    weather: WeatherSource | None = None,
    random_start: bool | None = None,
) -> TransformedEnv:
    """The training env: ``IrrigationEnv`` + optional observation scaling.

    Args:
        config: the run's settings.
        batch_size: fields at once (default ``config.num_envs``).
        weather: where the episodes' weather comes from (default: the built-in sampler).
        random_start: overrides ``env_kwargs``' ``random_start`` when given.
    """
    # Built, not replaced: a given steps_per_day selects fixed stepping (SolverConfig resolves
    # its stepping when it is built, so dataclasses.replace would keep "adaptive").
    solver = SolverConfig(
        compile=config.compile_solver,
        steps_per_day=config.steps_per_day,
        # compile runs the torch code, which has no tables.
        hydraulics="closed_form" if config.compile_solver else config.solver_hydraulics,
    )
    env_cfg = IrrigationEnvConfig(
        episode_days=config.episode_days,
        solver=solver,
        zone_layout=config.zone_layout,
        **config.env_kwargs,
    )
    if random_start is not None:
        env_cfg = dataclasses.replace(env_cfg, random_start=random_start)
    base = IrrigationEnv(
        field=config.make_field(),
        batch_size=batch_size or config.num_envs,
        config=env_cfg,
        weather=weather,
        device=config.device,
        seed=config.seed,
    )
    env = TransformedEnv(base)
    if config.observation_scaling:
        env.append_transform(make_observation_scaling(base))
    return env


def episode_metrics(
    batch, agents: Agents, base: IrrigationEnv, algorithm: Algorithm | None = None
) -> dict[str, float]:
    """Per-group episode statistics of a batch ``[B, T]`` of whole episodes (raw rewards).

    ``train/{group}/episode_reward`` is the mean over fields of the summed episode reward; for
    the stacked zone group the mean over fields and zones, and its ``band_violation_frac``,
    ``irrigation_mm`` and ``prescribed_mm`` are means over the zones as well (per zone per
    episode). ``train/field/...`` are field totals (irrigation) and means (violations). The
    algorithm's own metrics (``algorithm.metrics``, when one is given) come last.
    """
    out: dict[str, float] = {}
    cg = agents.coordinator_group
    diag = batch.get(("next", "diagnostics"))
    theta = diag.get("theta_rz")  # [B, T, M]
    lo, hi = base.field.band(theta.dtype, theta.device)
    outside = ((theta < lo) | (theta > hi)).to(torch.float64)
    irr = diag.get("irrigation_mm").sum(1)  # [B, M]
    c = batch.get((cg, "action")).to(torch.float64)  # [B, T, 1]
    reward_groups = [cg, *agents.zone_groups]
    for g in reward_groups:
        r = batch.get(("next", g, "reward")).sum(1)
        out[f"train/{g}/episode_reward"] = float(r.mean())
    out[f"train/{cg}/irrigation_decisions"] = float(c.sum(1).mean())
    layout = agents.layout
    for z in layout.zone_groups:  # a zone group's metrics are means over its zones
        zones = layout.zone_slice(z)
        one = layout.group_size(z) == 1  # [B, T] / [B] views, as a single zone's
        band = outside[..., zones].squeeze(-1) if one else outside[..., zones]
        out[f"train/{z}/band_violation_frac"] = float(band.mean())
        applied = irr[:, zones].squeeze(-1) if one else irr[:, zones]
        out[f"train/{z}/irrigation_mm"] = float(applied.mean())
        amount = batch.get((z, "action")).to(torch.float64).sum(1) * MM_PER_M  # [B, k, 1]
        out[f"train/{z}/prescribed_mm"] = float(amount.mean())
    out["train/field/band_violation_frac"] = float(outside.mean())
    out["train/field/irrigation_mm"] = float(irr.sum(-1).mean())
    if algorithm is not None:
        out.update(algorithm.metrics(batch, agents))
    return out


def _make_logger(config: TrainConfig, run_dir: Path):
    # W&B offline unless WANDB_MODE=online; grouped by configuration, tagged algo / seed.
    from scmarl.tracking import make_train_logger

    return make_train_logger(asdict(config), run_dir)


def _row_lines(row: dict[str, float]) -> tuple[str, str]:
    """One update's row as its ``metrics.jsonl`` line (everything but the wall-clock times)
    and its ``timing.jsonl`` line (the times)."""
    times = {k: v for k, v in row.items() if k.startswith(TIMING_PREFIX)}
    metrics = json.dumps({k: v for k, v in row.items() if k not in times}) + "\n"
    return metrics, json.dumps({"update": row["update"], **times}) + "\n"


def _write_json(path: Path, data) -> None:
    atomic_write_text(path, json.dumps(data, indent=2))


def weather_record(env) -> dict[str, Any]:
    """Where the training weather of ``env`` comes from (its weather source's ``provenance()``,
    :meth:`scmarl.weather.sampler.TrainingWeatherSampler.provenance`; another source is named by
    its class)."""
    source = getattr(env, "base_env", env).weather
    describe = getattr(source, "provenance", None)
    return describe() if callable(describe) else {"source": type(source).__name__}


def write_field_copy(config: TrainConfig, run_dir: Path, *, keep: bool = False) -> str:
    """Copy the field file of ``config`` into ``run_dir`` (:data:`FIELD_FILE`, the original
    bytes, written atomically) and return the whole field's
    :func:`~scmarl.provenance.field_sha256`, hashed from what the run folder keeps.

    A built-in field (Lethbridge, synthetic) has no file: only its hash is returned.

    Args:
        config: the run's settings.
        run_dir: the run folder.
        keep: keep a copy that is already there (a resumed run keeps the copy of its start).

    Raises:
        ValueError: the copy's place is a link (a run folder's own files are files).
    """
    from scmarl.provenance import field_sha256

    if config.field_csv is None:
        return config.field_sha256()
    target = Path(run_dir) / FIELD_FILE
    if target.is_symlink():
        raise ValueError(f"{target} is a link; a run folder's own files are files")
    if not (keep and target.is_file()):
        data = Path(config.field_csv).read_bytes()
        atomic_write(target, lambda p: p.write_bytes(data))
    return field_sha256(training_field(field_csv=target))


def run_records(config: TrainConfig, run_dir: Path, weather: dict[str, Any], **kw) -> dict:
    """The records a run's ``config.json`` keeps besides its settings
    (:data:`~scmarl.training.config.RUN_RECORD_KEYS`): the field's hash (after copying its file,
    :func:`write_field_copy`) and the training weather."""
    return {
        FIELD_SHA256_KEY: write_field_copy(config, run_dir, **kw),
        TRAINING_WEATHER_KEY: weather,
    }


def truncate_csv_logs(run_dir: str | Path, last_step: int) -> list[Path]:
    """Cut every CSV logger file of a run folder back to the rows of steps ≤ ``last_step``.

    torchrl's ``CSVLogger`` appends one ``step,value`` line per logged update to
    ``logs/scalars/{name}.csv`` (:data:`CSV_SCALARS_DIR`); after an interrupted run the updates
    logged after the last checkpoint are trained (and logged) again on resume. Each file is
    rewritten atomically (temporary file, then ``os.replace``) with one row per step, in step
    order (a repeated step keeps its last row; a partly written last line is dropped).

    Args:
        run_dir: the run folder.
        last_step: the checkpoint's update (0: empty every file).

    Returns:
        The files that changed.

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> f = d / CSV_SCALARS_DIR / "train" / "loss.csv"
        >>> f.parent.mkdir(parents=True)
        >>> _ = f.write_text("1,0.5\\n2,0.4\\n3,0.3\\n3,0.31\\n4,0.")
        >>> [p.name for p in truncate_csv_logs(d, 2)], f.read_text()
        (['loss.csv'], '1,0.5\\n2,0.4\\n')
    """
    root = Path(run_dir) / CSV_SCALARS_DIR
    changed = []
    if not root.is_dir():
        return changed
    for path in sorted(root.rglob("*.csv")):
        text = path.read_text()
        rows: dict[int, str] = {}
        for line in text.splitlines(keepends=True):
            step, sep, _ = line.partition(",")
            try:
                if sep and line.endswith("\n") and int(step) <= last_step:
                    rows[int(step)] = line
            except ValueError:
                continue
        new = "".join(rows[k] for k in sorted(rows))
        if new != text:
            atomic_write_text(path, new)
            changed.append(path)
    return changed


# ----------------------------------------------------------------------------- the loop
def train_run(config: TrainConfig, run_dir: Path) -> RunResult:
    """One seed in ``run_dir``, as its only writer (see :func:`_train_run`).

    The folder is refused when it holds a link (:func:`~scmarl.io.refuse_links`: its files would
    be written through it), and locked for the whole run (:class:`~scmarl.locks.FolderLock`):
    a second process writing it gets one line naming this one.

    Raises:
        ValueError: a link in the folder, an unreadable checkpoint, or one of other settings.
        scmarl.locks.FolderBusyError: another process is writing the folder.
    """
    run_dir = Path(run_dir)
    refuse_links(run_dir, "run folder")
    for name in (CONFIG_FILE, METRICS_FILE, TIMING_FILE, CHECKPOINT_FILE, FIELD_FILE):
        if (run_dir / name).is_symlink():  # even a link inside the folder, or a dangling one
            raise ValueError(f"{run_dir / name} is a link; a run folder's own files are files")
    with FolderLock(run_dir, "run folder"):
        refuse_links(run_dir, "run folder")  # again, now that no other writer can add one
        return _train_run(config, run_dir)


def _train_run(config: TrainConfig, run_dir: Path) -> RunResult:
    """One seed: the training loop (see the module docstring).

    Resuming (``config.resume`` and a checkpoint in ``run_dir``): the checkpoint's settings must
    equal ``config`` except :data:`~scmarl.training.config.RESUME_NEUTRAL_FIELDS` and a larger
    ``episodes`` (:func:`~scmarl.training.config.resume_differences`), else nothing is computed
    and ``ValueError`` lists the differences. ``config.json`` records the settings that were run
    (on resume the saved ones, ``episodes`` updated), ``metrics.jsonl`` is rewritten from the
    checkpoint and the CSV logger's files are cut back to the checkpoint's update
    (:func:`truncate_csv_logs`), so no update appears twice after an interrupted run.

    Raises:
        ValueError: the checkpoint is unreadable or holds a run of other settings.
    """
    run_dir = Path(run_dir)
    ckpt_path = run_dir / CHECKPOINT_FILE
    checkpoint, recorded = None, asdict(config)
    if config.resume and ckpt_path.exists():
        checkpoint = load_checkpoint(ckpt_path)
        saved = checkpoint["config"]
        diffs = resume_differences(saved, config)
        if diffs:
            raise ValueError(
                f"cannot resume {run_dir}: it was trained with other settings "
                f"({'; '.join(diffs)}); only {', '.join(RESUME_GROWABLE_FIELDS)} may grow. "
                "Use another run folder, or train this one from the start (resume=False, "
                "scmarl train --no-resume)"
            )
        recorded.update({k: v for k, v in saved.items() if k in recorded})
        recorded.update({k: getattr(config, k) for k in RESUME_GROWABLE_FIELDS})
    init = None  # a fresh start from another run's weights: checked before anything is written
    if checkpoint is None and config.init_from is not None:
        init = init_source(config)
    if config.num_threads is not None:
        torch.set_num_threads(config.num_threads)
    torch.manual_seed(config.seed)
    run_dir.mkdir(parents=True, exist_ok=True)

    env = make_env(config)
    base: IrrigationEnv = env.base_env
    weather = weather_record(env)
    if checkpoint is not None:  # the weather is known once the env is built; nothing trained yet
        problem = weather_difference(checkpoint["config"].get(TRAINING_WEATHER_KEY), weather)
        if problem is not None:
            env.close(raise_if_closed=False)
            raise ValueError(
                f"cannot resume {run_dir}: it was trained on other weather ({problem}); point "
                "SCMARL_WEATHER_DIR at the data folder it used (or unset it), use another run "
                "folder, or train this one from the start (scmarl train --no-resume)"
            )
    records = run_records(config, run_dir, weather, keep=checkpoint is not None)
    if config.init_from is not None:
        records[INIT_RECORD_KEY] = None if init is None else init[1]
    if checkpoint is not None:  # a resumed run keeps what its start recorded
        records = {k: checkpoint["config"].get(k, v) for k, v in records.items()}
    recorded.update(records)
    algorithm = get_algorithm(config.algo)
    agents = build_agents(config, env)
    losses = algorithm.make_losses(
        agents,
        gamma=config.gamma,
        lmbda=config.lmbda,
        clip_epsilon=config.clip_epsilon,
        entropy_coeff=config.entropy_coeff,
        critic_coeff=config.critic_coeff,
        critic_loss=config.critic_loss,
        normalize_advantage=config.normalize_advantage,
    )
    group_lr = {}
    if config.coordinator_lr is not None:
        if agents.coordinator_group not in losses:
            env.close(raise_if_closed=False)
            raise ValueError(
                f"coordinator_lr: the {config.algo!r} algorithm has no coordinator group of its "
                f"own (its groups: {list(losses)}); leave coordinator_lr unset"
            )
        group_lr[agents.coordinator_group] = config.coordinator_lr
    optimisers = ppo_lib.make_optimisers(losses, lr=config.lr, group_lr=group_lr)
    mb_gen = torch.Generator().manual_seed(config.seed + 1)

    n_updates, b, t = config.num_updates, config.num_envs, config.episode_days
    start, history = 0, []
    if checkpoint is not None:
        source = ckpt_path
        load_module_state(agents, checkpoint["agents"], source)
        stored = checkpoint["optimisers"]
        for g, opt in optimisers.items():
            if not isinstance(stored, dict) or g not in stored:
                raise ValueError(f"{source} holds no optimiser of group {g!r}")
            load_optimiser_state(opt, stored[g], source, g)
        start, history = int(checkpoint["update"]), list(checkpoint["history"])
    elif init is not None:  # the other run's agents (same checks as a resumed run's)
        load_module_state(agents, init[0], Path(config.init_from) / CHECKPOINT_FILE)
    _write_json(run_dir / CONFIG_FILE, recorded)
    # Both rewritten from the checkpoint on resume, each replaced atomically: a kill during the
    # rewrite leaves the old files whole.
    lines = [_row_lines(row) for row in history]
    atomic_write_text(run_dir / METRICS_FILE, "".join(m for m, _ in lines))
    atomic_write_text(run_dir / TIMING_FILE, "".join(t for _, t in lines))
    truncate_csv_logs(run_dir, start)  # rows of updates after the checkpoint are trained again
    logger = _make_logger(config, run_dir)

    remaining = n_updates - start
    figure = None
    if remaining > 0:
        collector = Collector(
            env,
            agents.policy,
            frames_per_batch=b * t,
            total_frames=remaining * b * t,
            reset_at_each_iter=True,
            auto_register_policy_transforms=False,
        )
        if checkpoint is not None:  # after the collector's own initial reset
            restore_rng_state(checkpoint["rng"], env, mb_gen)
        bar = tqdm(total=n_updates, initial=start, disable=not config.progress, desc=run_dir.name)
        t_collect = t_last = time.perf_counter()
        for update, batch in enumerate(collector, start=start + 1):
            collect_s = time.perf_counter() - t_collect
            t0 = time.perf_counter()
            algorithm.prepare_batch(  # its processing (c⁺, central reward), rewards and GAE
                batch,
                agents,
                losses,
                reward_scale=config.reward_scale,
                next_decision=config.next_decision,
                r_c=base.config.r_c,
                beta_ca=base.config.beta_ca,
            )
            row: dict[str, float] = {
                "update": update,
                "episodes": update * b,
                "frames": update * b * t,
            }
            row.update(episode_metrics(batch, agents, base, algorithm))
            t1 = time.perf_counter()
            if config.schedule == "tensorforce":
                stats = ppo_lib.ppo_update_subsampled(
                    batch,
                    losses,
                    optimisers,
                    optimization_steps=config.optimization_steps,
                    subsampling_fraction=config.subsampling_fraction,
                    max_grad_norm=config.max_grad_norm,
                    generator=mb_gen,
                )
            else:
                stats = ppo_lib.ppo_update(
                    batch,
                    losses,
                    optimisers,
                    epochs=config.epochs,
                    minibatch_size=config.minibatch_size,
                    max_grad_norm=config.max_grad_norm,
                    generator=mb_gen,
                )
            t2 = time.perf_counter()
            for g, s in stats.items():
                row.update({f"train/{g}/{k}": v for k, v in s.items()})
            row.update(
                {
                    "time/collect_s": collect_s,
                    "time/advantage_s": t1 - t0,
                    "time/update_s": t2 - t1,
                    # Wall time since the previous update's row: everything the loop does per
                    # update, the previous update's logging and checkpoint included.
                    "time/iteration_s": t2 - t_last,
                }
            )
            t_last = t2
            history.append(row)
            metrics_line, timing_line = _row_lines(row)
            append_text(run_dir / METRICS_FILE, metrics_line)
            append_text(run_dir / TIMING_FILE, timing_line)
            if logger is not None:
                for k, v in row.items():
                    if k != "update":
                        logger.log_scalar(k, v, step=update)
            if update % config.checkpoint_every == 0 or update == n_updates:
                save_checkpoint(
                    ckpt_path,
                    update=update,
                    config=recorded,
                    agents=agents.state_dict(),
                    optimisers={g: o.state_dict() for g, o in optimisers.items()},
                    rng=checkpoint_rng_state(env, mb_gen),
                    history=history,
                )
            bar.set_postfix(
                {
                    k.split("/")[1][:6]: f"{v:.3g}"
                    for k, v in row.items()
                    if k.endswith("/episode_reward")
                }
            )
            bar.update(1)
            t_collect = time.perf_counter()
        bar.close()
        collector.shutdown()
    if history:
        title = f"{config.algo} seed {config.seed}"
        figure = plot_reward_curves([history], run_dir / FIGURE_FILE, title)
    from scmarl.tracking import finish, log_figure

    last = history[-1]["update"] if history else None
    log_figure(logger, "train/reward_curves", figure, step=last)
    finish(logger)
    env.close(raise_if_closed=False)
    return RunResult(run_dir, history, figure, trained_updates=max(remaining, 0))


def init_source(config: TrainConfig) -> tuple[dict[str, Any], dict[str, Any]]:
    """The agents' weights of the run ``config.init_from`` and the record of them
    (``initialised_from`` in ``config.json``: the run, its update, the weights' SHA-256 and,
    for a behaviour-cloning run, its ``imitation`` cost, the oracle's solve time included).

    Raises:
        FileNotFoundError: ``init_from`` is not a run folder.
        ValueError: its settings differ from ``config``'s in
            :data:`~scmarl.training.config.INIT_MATCH_FIELDS` or its field, or its checkpoint
            is damaged.
    """
    src = Path(config.init_from)
    check_run_folder(src)
    cfg_file = src / CONFIG_FILE
    data = read_run_json(cfg_file)
    other = config_from_run(data, src, cfg_file)
    diffs = []
    for name in INIT_MATCH_FIELDS:
        there, here = json_safe(getattr(other, name)), json_safe(getattr(config, name))
        if there != here:
            diffs.append(f"{name}: {there!r} there, {here!r} here")
    recorded_field = data.get(FIELD_SHA256_KEY)
    if recorded_field is not None and recorded_field != config.field_sha256():
        diffs.append(
            f"the field: {field_description(other)} there, {field_description(config)} here"
        )
    if diffs:
        raise ValueError(
            f"init_from {src}: its agents do not fit this run ({'; '.join(diffs)}); build them "
            "with the same settings (scmarl imitate takes the train flags)"
        )
    ckpt = load_checkpoint(src / CHECKPOINT_FILE, map_location="cpu", required=("update", "agents"))
    record: dict[str, Any] = {
        "run": str(src),
        "update": int(ckpt["update"]),
        "agents_sha256": state_hash({"agents": ckpt["agents"]}),
    }
    imitation = data.get(IMITATION_KEY)
    if isinstance(imitation, dict):
        record["imitation_cost"] = imitation.get("cost")
        record["imitation_teacher"] = imitation.get("teacher")
    return ckpt["agents"], record


def check_device(device: str) -> None:
    """Refuse a device this machine does not have, before anything is built.

    Raises:
        ValueError: naming the device and what the machine has.

    Examples:
        >>> check_device("cpu")
    """
    problem = device_problem(device)
    if problem is not None:
        raise ValueError(f"TrainConfig.device {problem}")


def train(config: TrainConfig) -> RunResult:
    """Train one seed, or several seeds one after the other (``config.seeds``).

    Examples:
        >>> import tempfile
        >>> cfg = TrainConfig(episodes=2, num_envs=2, episode_days=2, steps_per_day=4,
        ...                   optimization_steps=1, out_dir=tempfile.mkdtemp(), logger="none",
        ...                   progress=False)
        >>> result = train(cfg)
        >>> len(result.history), (result.run_dir / "checkpoints" / "last.pt").exists()
        (1, True)
    """
    from scmarl.tracking import check_available

    check_available(config.logger)  # a missing tracker package: refused before any file is written
    check_device(config.device)
    out = Path(config.out_dir)
    if not config.seeds:
        return _train_seed(config, out / (config.run_name or f"{config.algo}_seed{config.seed}"))
    parent = out / (config.run_name or config.algo)
    runs = []
    for s in config.seeds:
        cfg = dataclasses.replace(config, seed=s, seeds=None)
        runs.append(_train_seed(cfg, parent / f"seed_{s}"))
    _write_json(parent / CONFIG_FILE, asdict(config) | _parent_records(config, parent, runs))
    histories = [r.history for r in runs if r.history]
    fig = None
    if histories:  # a composite run ("decentralized") keeps its histories in its unit runs
        title = f"{config.algo}: mean ± std over {len(histories)} seeds"
        fig = plot_reward_curves(histories, parent / SEEDS_FIGURE_FILE, title)
    return RunResult(parent, [], fig, runs)


def _train_seed(config: TrainConfig, run_dir: Path) -> RunResult:
    """One seed of ``config``: its algorithm's unit runs (``unit_runs``) in turn.

    A composite algorithm (``"decentralized"``: every zone's agent) writes its own
    ``config.json`` above them and returns their results as ``runs``.
    """
    algorithm = get_algorithm(config.algo)
    units = algorithm.unit_runs(config, Path(run_dir))
    if not algorithm.composite:
        ((cfg, path),) = units
        return train_run(cfg, path)
    runs = [train_run(cfg, path) for cfg, path in units]
    records = _parent_records(config, Path(run_dir), runs)
    _write_json(Path(run_dir) / CONFIG_FILE, asdict(config) | records)
    return RunResult(Path(run_dir), [], None, runs)


def _parent_records(config: TrainConfig, folder: Path, runs: list[RunResult]) -> dict[str, Any]:
    """The records of a folder above its unit or seed runs: the field (and its copy) and the
    training weather of its first run (they all train on the same)."""
    first = runs[0].run_dir if runs else None
    saved = read_run_json(first / CONFIG_FILE) if first and (first / CONFIG_FILE).exists() else {}
    return run_records(config, folder, saved.get(TRAINING_WEATHER_KEY))


# ----------------------------------------------------------------------------- loading
@dataclass
class TrainedAgents:
    """Trained agents ready for (deterministic) use.

    Use under ``set_exploration_type(ExplorationType.DETERMINISTIC)`` for the distributions'
    modes. The networks expect the observations of :func:`make_env`: when
    ``config.observation_scaling`` is true, wrap the evaluation env with ``transform``
    (``TransformedEnv(env, trained.transform)``) before calling ``policy``.

    Attributes:
        policy: the joint policy (writes every group's ``action``).
        agents: actors and critics by group (:class:`scmarl.modules.Agents`).
        config: the run's :class:`TrainConfig`.
        transform: the observation scaling the agents were trained with (``None`` if off).
        metadata: ``update``, ``episodes`` and the last metrics row of the checkpoint.
        field: the run's whole field (:meth:`TrainConfig.make_field` with ``whole=True``; for a
            one-zone unit of a decentralized run, the field its zone comes from), read from the
            run folder's copy of a field file when it has one.
    """

    policy: Any
    agents: Agents
    config: TrainConfig
    transform: Any
    metadata: dict[str, Any]
    field: Any = None


def read_run_json(path: Path) -> dict[str, Any]:
    """A run's ``config.json`` (``ValueError`` naming the file when it is not a JSON object)."""
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path} is not a readable config.json ({err})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path} does not hold a JSON object of TrainConfig fields")
    return data


def _check_config_matches(
    config: TrainConfig, data: dict[str, Any], saved: dict[str, Any] | None, path: Path
) -> None:
    """``config.json`` (``data``, parsed as ``config``) must describe the agents of the
    checkpoint beside it.

    Raises:
        ValueError: it differs in a field that changes the agents or their training.

    Warns:
        UserWarning: it differs only in fields that change nothing computed (e.g. ``out_dir``).
    """
    if saved is None:  # a bare checkpoint without settings: config.json is all there is
        return
    old_csv, named = saved.get("field_csv"), data.get("field_csv")
    if isinstance(old_csv, str) and isinstance(named, str) and config.field_csv != named:
        # config reads the folder's copy of the file config.json names: compare it as that file
        if os.path.abspath(old_csv) == os.path.abspath(named):
            saved = {**saved, "field_csv": config.field_csv}
    diffs = resume_differences(saved, config)  # a larger episodes: a resume under way
    if diffs:
        raise ValueError(
            f"{path} does not match the checkpoint beside it ({'; '.join(diffs)}): the agents "
            "were trained with the checkpoint's settings. Restore config.json, or train the run "
            "again"
        )
    neutral = [
        k
        for k in RESUME_NEUTRAL_FIELDS
        if k in saved and k in data and json_safe(data[k]) != json_safe(saved[k])
    ]
    if neutral:
        import warnings

        warnings.warn(
            f"{path} differs from its checkpoint in {', '.join(neutral)} (harmless: these "
            "settings change nothing the agents compute)",
            stacklevel=3,
        )


def seed_runs(folder: str | Path) -> list[Path]:
    """The ``seed_N`` run folders of a multi-seed parent folder (``train --seeds``), by seed
    (empty: ``folder`` is not one).

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> for s in (10, 2):
        ...     (d / f"seed_{s}").mkdir(); _ = (d / f"seed_{s}" / CONFIG_FILE).write_text("{}")
        >>> [p.name for p in seed_runs(d)]
        ['seed_2', 'seed_10']
    """
    folder = Path(folder)
    found = [p for p in folder.glob(SEED_RUN_GLOB) if (p / CONFIG_FILE).is_file()]
    return sorted(found, key=lambda p: (len(p.name), p.name))


def check_run_folder(run_dir: str | Path) -> None:
    """Refuse a folder that is not one run folder, saying what it is.

    Raises:
        FileNotFoundError: a multi-seed parent folder (naming its ``seed_N`` runs), or a folder
            without ``config.json`` and ``checkpoints/last.pt``.
    """
    run_dir = Path(run_dir)
    if (run_dir / CHECKPOINT_FILE).exists() and (run_dir / CONFIG_FILE).exists():
        return
    seeds = seed_runs(run_dir)
    if seeds:
        shown = seeds[:SHOWN_SEED_RUNS]
        names = ", ".join(p.name for p in shown) + (" …" if len(seeds) > len(shown) else "")
        try:
            algo = read_run_json(run_dir / CONFIG_FILE).get("algo") or ALGO_PLACEHOLDER
        except (OSError, ValueError):
            algo = ALGO_PLACEHOLDER
        raise FileNotFoundError(
            f"{run_dir} is a multi-seed folder (train --seeds), not one run: give one of its "
            f"runs ({names}), e.g. {seeds[0]} (scmarl evaluate --runs {run_dir} --algo {algo} "
            "evaluates them all)"
        )
    raise FileNotFoundError(f"{run_dir} has no {CONFIG_FILE} and {CHECKPOINT_FILE}")


def config_with_field_copy(data: dict[str, Any], run_dir: Path) -> dict[str, Any]:
    """``config.json``'s fields with ``field_csv`` pointing at the run folder's copy
    (:data:`FIELD_FILE`) when it has one: the copy is what the run was trained on, and it stays
    where the run is when the original moves."""
    copy = Path(run_dir) / FIELD_FILE
    if data.get("field_csv") is not None and copy.is_file() and not copy.is_symlink():
        return {**data, "field_csv": str(copy.absolute())}
    return data


def config_from_run(data: dict[str, Any], run_dir: Path, cfg_file: Path) -> TrainConfig:
    """The run's :class:`TrainConfig` (its field file the folder's copy, when it has one)."""
    try:
        return TrainConfig.from_dict(config_with_field_copy(data, run_dir))
    except (TypeError, ValueError, OSError) as err:
        detail = f"{err.strerror}: {err.filename}" if isinstance(err, OSError) else err
        raise ValueError(f"{cfg_file}: {detail}") from None


def check_field_record(config: TrainConfig, data: dict[str, Any], cfg_file: Path) -> Any:
    """The run's whole field; it must be the one ``config.json`` records (``field_sha256``).

    Raises:
        ValueError: the field (the folder's copy of its file) is not the recorded one.
    """
    from scmarl.provenance import field_sha256, short_hash

    whole = config.make_field(whole=True)
    recorded = data.get(FIELD_SHA256_KEY)
    if recorded is not None and field_sha256(whole) != recorded:
        raise ValueError(
            f"{cfg_file} records the field sha256 {short_hash(recorded)}, but "
            f"{config.field_csv or 'the field its settings build'} holds another field: the "
            "run's field file was changed; restore it, or train the run again"
        )
    return whole


def load_trained_agents(run_dir: str | Path, device: str | None = None) -> TrainedAgents:
    """Rebuild the agents of a run folder from its ``config.json`` and last checkpoint.

    The checkpoint is loaded without running code (``weights_only=True``,
    :func:`~scmarl.training.checkpoint.load_checkpoint`); ``config.json`` must match the settings
    stored in it (:func:`_check_config_matches`). A field file is read from the folder's copy
    (:data:`FIELD_FILE`) when there is one, and must be the field ``config.json`` records.

    Raises:
        FileNotFoundError: not a run folder (a multi-seed parent is named as one).
        ValueError: damaged or mismatching files.
    """
    run_dir = Path(run_dir)
    cfg_file, ckpt_file = run_dir / CONFIG_FILE, run_dir / CHECKPOINT_FILE
    data = read_run_json(cfg_file) if cfg_file.exists() else {}
    algo = data.get("algo")
    if isinstance(algo, str) and algo in algorithm_names() and get_algorithm(algo).composite:
        raise ValueError(
            f"{run_dir} is a {algo} run (one run per zone): load it with load_decentralized_agents"
        )
    check_run_folder(run_dir)
    ckpt = load_checkpoint(ckpt_file, map_location="cpu", required=("update", "agents"))
    config = config_from_run(data, run_dir, cfg_file)
    whole = check_field_record(config, data, cfg_file)  # first: a changed field file says so
    _check_config_matches(config, data, ckpt.get("config"), cfg_file)
    if device is not None:
        config = dataclasses.replace(config, device=device)
    env = make_env(config, batch_size=1)
    agents = build_agents(config, env)
    load_module_state(agents, ckpt["agents"], ckpt_file)
    agents.eval()
    transform = make_observation_scaling(env.base_env) if config.observation_scaling else None
    history = ckpt.get("history") or [{}]
    meta = {"update": ckpt["update"], "episodes": ckpt["update"] * config.num_envs}
    meta["last_metrics"] = history[-1]
    env.close(raise_if_closed=False)
    return TrainedAgents(agents.policy, agents, config, transform, meta, whole)


def load_decentralized_agents(
    run_dir: str | Path, device: str | None = None
) -> dict[str, TrainedAgents]:
    """The per-zone agents of a ``"decentralized"`` run folder: zone name → trained agents.

    Raises:
        FileNotFoundError: the folder is not a finished decentralized run.
        ValueError: it is a run of another algorithm.
    """
    run_dir = Path(run_dir)
    cfg_file = run_dir / CONFIG_FILE
    if not cfg_file.exists():
        raise FileNotFoundError(f"{run_dir} has no {CONFIG_FILE}")
    data = read_run_json(cfg_file)
    algo = data.get("algo")
    if algo != Decentralized.name:
        raise ValueError(f"{run_dir} is a {algo!r} run, not a decentralized one")
    out = {}
    for cfg, path in Decentralized().unit_runs(config_from_run(data, run_dir, cfg_file), run_dir):
        out[cfg.zone] = load_trained_agents(path, device=device)
    return out
