"""Train SCMARL / DMARL / the centralized baseline with per-group PPO (paper §4, §5.2).

The whole algorithm reads top to bottom in :func:`train_run`:

1. build the env (``B`` parallel fields, observations min–max scaled to [−2, 2]), the agents
   (:func:`scmarl.modules.make_agents`), one ``ClipPPOLoss`` + ``GAE`` + Adam per group;
2. a ``torchrl.collectors.Collector`` yields batches of ``B × episode_days`` frames, i.e. exactly
   one whole episode per field (``reset_at_each_iter=True``), so Tensorforce's ``batch_size``
   (episodes per update, the paper's "minibatch size 64") is ``num_envs``;
3. per batch: episode metrics → successor augmentation (SCMARL) + per-group GAE → the PPO
   optimisation of ``config.schedule`` (:data:`SCHEDULES`: ``"tensorforce"``,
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

Run folder (``out_dir/run_name``): ``config.json`` (the resolved :class:`TrainConfig`),
``metrics.jsonl`` (one row per update), ``logs/`` (the torchrl logger's files),
``checkpoints/last.pt`` (atomic: written to a temporary file, then ``os.replace``) and
``reward_curves.png``. With ``resume=True`` a run folder holding a checkpoint continues exactly
where it stopped: weights, optimisers, the torch, env and minibatch / subsampling generators and
the update counter are restored, so the continued run reproduces the uninterrupted one.

Several seeds (``seeds=[0, …, 9]``): sequential runs in ``out_dir/run_name/seed_{s}``, then a
mean ± std reward figure per agent (paper Fig. 6) in ``out_dir/run_name``.

Threads: on CPU the batched Richards solver runs many small tensor ops; with a shared CPU,
intra-op threading can slow a step down by an order of magnitude, so ``num_threads`` defaults to
1 (``None`` keeps torch's setting).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from tqdm.auto import tqdm

from scmarl.envs import IrrigationEnv, IrrigationEnvConfig, make_observation_scaling
from scmarl.envs.irrigation import DEFAULT_ZONE_LAYOUT, ZONE_LAYOUTS
from scmarl.field import Field
from scmarl.losses import ppo as ppo_lib
from scmarl.modules import ALGORITHMS, CENTRALIZED_GROUP, Agents, make_agents
from scmarl.modules.agents import DEFAULT_SHARE_ZONE_PARAMS, STACKED_ALGORITHMS
from scmarl.physics.solver import SolverConfig
from scmarl.training.profiles import DEFAULT_PROFILE, PROFILE_NAMES, TRAINING_PROFILES

#: The PPO optimisation schedules (see :mod:`scmarl.losses.ppo`).
SCHEDULES = ppo_lib.SCHEDULES
#: Defaults of the fields a training profile sets: the default profile's values.
_DEFAULTS = TRAINING_PROFILES[DEFAULT_PROFILE]
#: Logger kinds.
LOGGERS = ("csv", "wandb", "tensorboard", "none")
#: File names inside a run folder.
CONFIG_FILE, METRICS_FILE, CHECKPOINT_FILE, FIGURE_FILE = (
    "config.json",
    "metrics.jsonl",
    "checkpoints/last.pt",
    "reward_curves.png",
)
#: What :func:`train` trains: the joint algorithms of :data:`scmarl.modules.ALGORITHMS` and
#: ``"decentralized"`` (one hybrid agent per zone, each trained alone on its own zone: the
#: LB-MA-MPC baseline's agents, paper §6.3.2).
TRAIN_ALGORITHMS = (*ALGORITHMS, "decentralized")
#: Algorithm each zone's run of a ``"decentralized"`` run uses (the hybrid agent on a one-zone
#: field: reward r^z_i − R_u·a_i − β_ca·R_c·c_i).
DECENTRALIZED_ZONE_ALGO = "centralized"
#: Zone i of a ``"decentralized"`` run trains with seed ``seed + i·ZONE_SEED_STRIDE`` (zones with
#: identical soils would otherwise get identical agents: independent training, paper §6.3.2).
ZONE_SEED_STRIDE = 1000
#: Sub-folder of a ``"decentralized"`` run holding the run of zone ``name``.
ZONE_RUN_DIR = "zone_{name}"
#: Summary figure of a multi-seed run.
SEEDS_FIGURE_FILE = "reward_curves_mean_std.png"
#: Seed of :meth:`~scmarl.field.Field.synthetic` fields by default.
DEFAULT_FIELD_SEED = 0
#: Config fields a resumed run must share with its checkpoint (older checkpoints lack the
#: field options: their defaults then apply).
_RESUME_MUST_MATCH = ("algo", "num_envs", "episode_days", "seed")
_RESUME_FIELD_DEFAULTS = {
    "zone_layout": DEFAULT_ZONE_LAYOUT,
    "share_zone_params": DEFAULT_SHARE_ZONE_PARAMS,
    "field_zones": None,
    "field_seed": DEFAULT_FIELD_SEED,
    "field_csv": None,
}


@dataclass
class TrainConfig:
    """Settings of a training run (defaults: the :data:`DEFAULT_PROFILE` training profile's).

    Build one from a named profile with :meth:`from_profile`.
    """

    algo: str = "scmarl"
    """``"scmarl"`` (zones see c), ``"dmarl"`` (they do not), ``"centralized"`` (hybrid agent) or
    ``"decentralized"`` (one hybrid agent per zone, each trained alone on its zone)."""
    episodes: int = _DEFAULTS["episodes"]
    """Training episodes (rounded up to whole batches of ``num_envs``)."""
    episode_days: int = _DEFAULTS["episode_days"]
    """Days per episode (paper: time horizon 30; Tensorforce ``max_episode_timesteps``)."""
    num_envs: int = _DEFAULTS["num_envs"]
    """Parallel fields B (the env's ``batch_size``); one update per B episodes, so this is
    Tensorforce's ``batch_size`` (paper: 64)."""
    seed: int = 0
    """Seed of torch, the env and the minibatch shuffling / subsampling."""
    seeds: list[int] | None = None
    """Several seeds run one after the other (paper: 10 runs); overrides ``seed``."""
    device: str = "cpu"
    """Device of the env and the networks."""
    lr: float = _DEFAULTS["lr"]
    """Adam learning rate of every actor and critic (paper: 1e-5)."""
    schedule: str = _DEFAULTS["schedule"]
    """PPO optimisation schedule, one of :data:`SCHEDULES`: ``"tensorforce"`` (the paper's)
    or ``"minibatch-epochs"`` (SB3 / CleanRL style)."""
    optimization_steps: int = _DEFAULTS["optimization_steps"]
    """``"tensorforce"``: optimiser steps per update (Tensorforce ``multi_step``; paper: 20)."""
    subsampling_fraction: float = _DEFAULTS["subsampling_fraction"]
    """``"tensorforce"``: fraction of the batch per step (Tensorforce ``subsampling_fraction``)."""
    minibatch_size: int = _DEFAULTS["minibatch_size"]
    """``"minibatch-epochs"`` only: transitions per minibatch."""
    epochs: int = _DEFAULTS["epochs"]
    """``"minibatch-epochs"`` only: passes over each batch."""
    gamma: float = _DEFAULTS["gamma"]
    """Discount factor (paper: 0.99)."""
    lmbda: float = _DEFAULTS["lmbda"]
    """GAE λ (paper: 0.97)."""
    clip_epsilon: float = _DEFAULTS["clip_epsilon"]
    """PPO clipping parameter (paper: 0.25)."""
    entropy_coeff: float = _DEFAULTS["entropy_coeff"]
    """Entropy coefficient (paper: 0.01)."""
    critic_coeff: float = _DEFAULTS["critic_coeff"]
    """Weight of the critic loss (0.5 with ``"l2"``: Tensorforce's 0.5·squared error)."""
    critic_loss: str = _DEFAULTS["critic_loss"]
    """Critic loss: ``"l1"``, ``"l2"`` (squared error) or ``"smooth_l1"``."""
    normalize_advantage: bool = _DEFAULTS["normalize_advantage"]
    """Normalise advantages per minibatch / subsample (Tensorforce: off)."""
    max_grad_norm: float | None = _DEFAULTS["max_grad_norm"]
    """Gradient-norm clipping per group (``None``: off, as in Tensorforce)."""
    reward_scale: float = _DEFAULTS["reward_scale"]
    """Fixed multiplier of the learners' rewards (1: paper's raw rewards; e.g. 1e-3 scales the
    ~1e3–1e4 daily rewards to order 1). Logged rewards are always raw."""
    next_decision: str = "mode"
    """c⁺ in the SCMARL successor zone states: ``"mode"`` or ``"sample"`` of the coordinator."""
    observation_scaling: bool = _DEFAULTS["observation_scaling"]
    """Min–max scale every observation to [−2, 2] (paper §5.2; Tensorforce
    ``state_preprocessing='linear_normalization'``)."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layers of every actor and critic (paper: 2 × 64, tanh)."""
    init_scale: float = 1.0
    """Initial std of the zones' pre-squash Gaussians."""
    steps_per_day: int | None = None
    """Solver steps per day (``None``: the solver's default, 48 = 30 min)."""
    compile_solver: bool = False
    """Fuse the solver residual with torch.compile (long runs; ~30–60 s compile)."""
    zone: str | None = None
    """Train on this zone of the training field alone (a one-zone field; ``None``: every zone).
    Set per zone by ``"decentralized"`` runs."""
    field_zones: int | None = None
    """Training field: ``None`` Lethbridge, an int m ``Field.synthetic(m, field_seed)``."""
    field_seed: int = DEFAULT_FIELD_SEED
    """Seed of the synthetic field of ``field_zones`` zones."""
    field_csv: str | None = None
    """Training field read from this CSV file (``Field.from_csv``; excludes ``field_zones``)."""
    zone_layout: str = DEFAULT_ZONE_LAYOUT
    """``"groups"`` (one group per zone) or ``"stacked"`` (one zone group, MultiAgentMLP nets)."""
    share_zone_params: bool = DEFAULT_SHARE_ZONE_PARAMS
    """``"stacked"`` only: one actor and one critic shared by all zones (else one per zone)."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Further :class:`~scmarl.envs.IrrigationEnvConfig` fields (rewards, noise, ...)."""
    out_dir: str = "runs"
    """Parent folder of the run folders."""
    run_name: str | None = None
    """Run folder name (default ``{algo}_seed{seed}`` or ``{algo}`` for several seeds)."""
    logger: str = "csv"
    """``"csv"``, ``"wandb"`` (offline unless ``WANDB_MODE=online``), ``"tensorboard"`` or
    ``"none"``."""
    checkpoint_every: int = 10
    """Updates between checkpoints (the last update is always saved)."""
    resume: bool = True
    """Continue from ``checkpoints/last.pt`` when the run folder has one."""
    num_threads: int | None = 1
    """torch intra-op threads (``None``: unchanged); see the module docstring."""
    progress: bool = True
    """Show a tqdm progress bar."""
    profile: str | None = None
    """The training profile this config was built from (:meth:`from_profile`; ``None``: built
    from the field defaults, i.e. :data:`DEFAULT_PROFILE`'s values, plus any overrides)."""

    def __post_init__(self) -> None:
        if self.algo not in TRAIN_ALGORITHMS:
            raise ValueError(f"algo must be one of {TRAIN_ALGORITHMS}, got {self.algo!r}")
        if self.zone_layout not in ZONE_LAYOUTS:
            raise ValueError(f"zone_layout must be one of {ZONE_LAYOUTS}, got {self.zone_layout!r}")
        if self.zone_layout == "stacked" and self.algo not in STACKED_ALGORITHMS:
            raise ValueError(
                f"zone_layout='stacked' supports algo {STACKED_ALGORITHMS}, not {self.algo!r} "
                "(use zone_layout='groups')"
            )
        if "zone_layout" in self.env_kwargs:
            raise ValueError("set the zone layout with TrainConfig.zone_layout, not env_kwargs")
        if self.field_zones is not None and (
            int(self.field_zones) != self.field_zones or self.field_zones < 1
        ):
            raise ValueError(f"field_zones must be a positive integer, got {self.field_zones!r}")
        if self.field_zones is not None and self.field_csv is not None:
            raise ValueError("give field_zones (a synthetic field) or field_csv, not both")
        if int(self.field_seed) != self.field_seed:
            raise ValueError(f"field_seed must be an integer, got {self.field_seed!r}")
        if self.zone is not None or self.field_zones is not None or self.field_csv is not None:
            self.make_field()  # raises on an unknown zone name or a bad CSV file
        if self.logger not in LOGGERS:
            raise ValueError(f"logger must be one of {LOGGERS}, got {self.logger!r}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if self.profile is not None and self.profile not in TRAINING_PROFILES:
            raise ValueError(f"profile must be one of {PROFILE_NAMES}, got {self.profile!r}")
        positive = (
            "episodes",
            "episode_days",
            "num_envs",
            "minibatch_size",
            "epochs",
            "optimization_steps",
        )
        for name in positive:
            if int(getattr(self, name)) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not 0 < self.subsampling_fraction <= 1:
            raise ValueError(
                f"TrainConfig.subsampling_fraction must lie in (0, 1], got "
                f"{self.subsampling_fraction}"
            )
        if self.next_decision not in ppo_lib.NEXT_DECISION_CHOICES:
            raise ValueError(f"next_decision must be one of {tuple(ppo_lib.NEXT_DECISION_CHOICES)}")
        self.hidden = tuple(int(h) for h in self.hidden)
        if self.seeds is not None:
            self.seeds = [int(s) for s in self.seeds]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Build from a dict (e.g. a JSON file), rejecting unknown fields."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown TrainConfig fields {unknown}; valid: {sorted(names)}")
        return cls(**data)

    @classmethod
    def from_profile(cls, name: str, **overrides: Any) -> TrainConfig:
        """The training profile ``name`` with ``overrides`` on top, recording ``profile=name``.

        Args:
            name: one of :data:`~scmarl.training.profiles.PROFILE_NAMES`.
            **overrides: further ``TrainConfig`` fields (they win over the profile's).

        Raises:
            ValueError: unknown profile or field.

        Examples:
            >>> cfg = TrainConfig.from_profile("legacy", seed=3)
            >>> cfg.profile, cfg.schedule, cfg.epochs, cfg.seed
            ('legacy', 'minibatch-epochs', 20, 3)
        """
        if name not in TRAINING_PROFILES:
            raise ValueError(f"unknown training profile {name!r}; valid: {PROFILE_NAMES}")
        return cls.from_dict({**TRAINING_PROFILES[name], **overrides, "profile": name})

    @property
    def num_updates(self) -> int:
        """PPO updates of the run: ``ceil(episodes / num_envs)``."""
        return math.ceil(self.episodes / self.num_envs)

    def make_field(self) -> Field:
        """The training field of this config (see :func:`training_field`).

        Examples:
            >>> TrainConfig(field_zones=24, field_seed=1).make_field().n_zones
            24
        """
        return training_field(
            self.zone,
            field_zones=self.field_zones,
            field_seed=self.field_seed,
            field_csv=self.field_csv,
        )


@dataclass
class RunResult:
    """What :func:`train` returns.

    Attributes:
        run_dir: the run folder (the parent folder for several seeds).
        history: one metrics dict per update (empty for a multi-seed parent).
        figure: the reward-curve PNG.
        runs: the per-seed results of a multi-seed run.
    """

    run_dir: Path
    history: list[dict[str, float]]
    figure: Path | None
    runs: list[RunResult] = field(default_factory=list)


# ----------------------------------------------------------------------------- building blocks
def training_field(
    zone: str | None = None,
    *,
    field_zones: int | None = None,
    field_seed: int = DEFAULT_FIELD_SEED,
    field_csv: str | Path | None = None,
) -> Field:
    """The training field, or its zone ``zone`` alone as a one-zone field.

    Args:
        zone: keep only this zone (``None``: every zone).
        field_zones: ``None`` for the Lethbridge field, else the number of zones of
            ``Field.synthetic(field_zones, field_seed)``.
        field_seed: seed of the synthetic field.
        field_csv: read the field from this CSV file instead (``Field.from_csv``).

    Examples:
        >>> training_field("MZ3").zone_names
        ('MZ3',)
        >>> training_field(field_zones=24).n_zones
        24
    """
    if field_zones is not None and field_csv is not None:
        raise ValueError("give field_zones (a synthetic field) or field_csv, not both")
    if field_csv is not None:
        f = Field.from_csv(field_csv)
    elif field_zones is not None:
        f = Field.synthetic(int(field_zones), int(field_seed))
    else:
        f = Field.lethbridge()
    if zone is None:
        return f
    names = f.zone_names
    if zone not in names:
        shown = names if len(names) <= 8 else (*names[:8], "...")
        raise ValueError(f"unknown zone {zone!r}; the training field has zones {shown}")
    return f.with_zones([f.zones[names.index(zone)]])


def make_env(config: TrainConfig, batch_size: int | None = None) -> TransformedEnv:
    """The training env: ``IrrigationEnv`` (built-in weather) + optional observation scaling."""
    solver = SolverConfig(compile=config.compile_solver)
    if config.steps_per_day is not None:
        solver = dataclasses.replace(solver, steps_per_day=config.steps_per_day)
    env_cfg = IrrigationEnvConfig(
        episode_days=config.episode_days,
        solver=solver,
        zone_layout=config.zone_layout,
        **config.env_kwargs,
    )
    base = IrrigationEnv(
        field=config.make_field(),
        batch_size=batch_size or config.num_envs,
        config=env_cfg,
        device=config.device,
        seed=config.seed,
    )
    env = TransformedEnv(base)
    if config.observation_scaling:
        env.append_transform(make_observation_scaling(base))
    return env


def episode_metrics(batch, agents: Agents, base: IrrigationEnv) -> dict[str, float]:
    """Per-group episode statistics of a batch ``[B, T]`` of whole episodes (raw rewards).

    ``train/{group}/episode_reward`` is the mean over fields of the summed episode reward; for
    the stacked zone group the mean over fields and zones, and its ``band_violation_frac``,
    ``irrigation_mm`` and ``prescribed_mm`` are means over the zones as well (per zone per
    episode). ``train/field/...`` are field totals (irrigation) and means (violations).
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
    if agents.stacked:
        (z,) = agents.zone_groups
        out[f"train/{z}/band_violation_frac"] = float(outside.mean())
        out[f"train/{z}/irrigation_mm"] = float(irr.mean())
        amount = batch.get((z, "action")).to(torch.float64).sum(1) * 1000.0  # [B, M, 1]
        out[f"train/{z}/prescribed_mm"] = float(amount.mean())
    else:
        for i, z in enumerate(agents.zone_groups):
            out[f"train/{z}/band_violation_frac"] = float(outside[..., i].mean())
            out[f"train/{z}/irrigation_mm"] = float(irr[:, i].mean())
            amount = batch.get((z, "action")).to(torch.float64).sum(1) * 1000.0
            out[f"train/{z}/prescribed_mm"] = float(amount.mean())
    out["train/field/band_violation_frac"] = float(outside.mean())
    out["train/field/irrigation_mm"] = float(irr.sum(-1).mean())
    if agents.algo == "centralized":
        r = batch.get(("next", cg, ppo_lib.CENTRAL_REWARD_KEY)).sum(1)
        out[f"train/{CENTRALIZED_GROUP}/episode_reward"] = float(r.mean())
    return out


def _make_logger(config: TrainConfig, run_dir: Path):
    if config.logger == "none":
        return None
    from torchrl.record.loggers import get_logger

    kwargs = {}
    if config.logger == "wandb":
        # Offline unless the user asks for online logging with WANDB_MODE=online.
        os.environ.setdefault("WANDB_MODE", "offline")
        kwargs["wandb_kwargs"] = {
            "offline": os.environ["WANDB_MODE"] != "online",
            "project": "scmarl",
            "save_dir": str(run_dir),
            "config": asdict(config),
        }
    try:
        return get_logger(config.logger, str(run_dir), "logs", **kwargs)
    except ImportError as err:  # tensorboard / wandb not installed
        raise RuntimeError(f"logger {config.logger!r} needs a missing package: {err}") from err


def _atomic_write_bytes(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def _write_json(path: Path, data) -> None:
    _atomic_write_bytes(path, lambda p: p.write_text(json.dumps(data, indent=2)))


def _rng_state(env: TransformedEnv, mb_gen: torch.Generator) -> dict:
    state = {
        "torch": torch.get_rng_state(),
        "env": env.base_env._generator.get_state(),
        "minibatch": mb_gen.get_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict, env: TransformedEnv, mb_gen: torch.Generator) -> None:
    torch.set_rng_state(state["torch"])
    env.base_env._generator.set_state(state["env"])
    mb_gen.set_state(state["minibatch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(path: Path, **state) -> None:
    """``torch.save`` to ``path`` atomically (temporary file, then ``os.replace``)."""
    _atomic_write_bytes(path, lambda p: torch.save(state, p))


def plot_reward_curves(histories: list[list[dict]], path: Path, title: str) -> Path:
    """One panel per agent: episode reward vs episodes (mean ± std over ``histories``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    keys = [k for k in histories[0][0] if k.endswith("/episode_reward")]
    fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 3.0), squeeze=False)
    n = min(len(h) for h in histories)
    for ax, key in zip(axes[0], keys, strict=True):
        x = np.array([row["episodes"] for row in histories[0][:n]])
        y = np.array([[row[key] for row in h[:n]] for h in histories])
        mean, std = y.mean(0), y.std(0)
        ax.plot(x, mean, lw=1.2)
        if len(histories) > 1:
            ax.fill_between(x, mean - std, mean + std, alpha=0.3)
        ax.set_title(key.split("/")[1], fontsize=9)
        ax.set_xlabel("episode")
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
    axes[0][0].set_ylabel("mean episode reward")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name("tmp_" + path.name)
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path


# ----------------------------------------------------------------------------- the loop
def train_run(config: TrainConfig, run_dir: Path) -> RunResult:
    """One seed: the training loop (see the module docstring)."""
    if config.num_threads is not None:
        torch.set_num_threads(config.num_threads)
    torch.manual_seed(config.seed)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = run_dir / CHECKPOINT_FILE

    env = make_env(config)
    base: IrrigationEnv = env.base_env
    agents = make_agents(
        env,
        config.algo,
        hidden=config.hidden,
        init_scale=config.init_scale,
        share_zone_params=config.share_zone_params,
        device=config.device,
    )
    losses = ppo_lib.make_group_losses(
        agents,
        gamma=config.gamma,
        lmbda=config.lmbda,
        clip_epsilon=config.clip_epsilon,
        entropy_coeff=config.entropy_coeff,
        critic_coeff=config.critic_coeff,
        critic_loss=config.critic_loss,
        normalize_advantage=config.normalize_advantage,
    )
    optimisers = ppo_lib.make_optimisers(losses, lr=config.lr)
    mb_gen = torch.Generator().manual_seed(config.seed + 1)

    n_updates, b, t = config.num_updates, config.num_envs, config.episode_days
    start, history, checkpoint = 0, [], None
    if config.resume and ckpt_path.exists():
        checkpoint = torch.load(ckpt_path, weights_only=False)
        saved = {**_RESUME_FIELD_DEFAULTS, **checkpoint["config"]}
        for name in (*_RESUME_MUST_MATCH, *_RESUME_FIELD_DEFAULTS):
            if saved[name] != getattr(config, name):
                raise ValueError(
                    f"cannot resume {ckpt_path}: {name}={saved[name]!r} there, "
                    f"{getattr(config, name)!r} now (use another run folder or resume=False)"
                )
        agents.load_state_dict(checkpoint["agents"])
        for g, opt in optimisers.items():
            opt.load_state_dict(checkpoint["optimisers"][g])
        start, history = checkpoint["update"], list(checkpoint["history"])
    _write_json(run_dir / CONFIG_FILE, asdict(config))
    with open(run_dir / METRICS_FILE, "w") as f:  # rewritten from the checkpoint on resume
        f.writelines(json.dumps(row) + "\n" for row in history)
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
            _set_rng_state(checkpoint["rng"], env, mb_gen)
        bar = tqdm(total=n_updates, initial=start, disable=not config.progress, desc=run_dir.name)
        t_collect = t_last = time.perf_counter()
        for update, batch in enumerate(collector, start=start + 1):
            collect_s = time.perf_counter() - t_collect
            t0 = time.perf_counter()
            ppo_lib.prepare_batch(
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
            row.update(episode_metrics(batch, agents, base))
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
            with open(run_dir / METRICS_FILE, "a") as f:
                f.write(json.dumps(row) + "\n")
            if logger is not None:
                for k, v in row.items():
                    if k != "update":
                        logger.log_scalar(k, v, step=update)
            if update % config.checkpoint_every == 0 or update == n_updates:
                save_checkpoint(
                    ckpt_path,
                    update=update,
                    config=asdict(config),
                    agents=agents.state_dict(),
                    optimisers={g: o.state_dict() for g, o in optimisers.items()},
                    rng=_rng_state(env, mb_gen),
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
    env.close(raise_if_closed=False)
    return RunResult(run_dir, history, figure)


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
    out = Path(config.out_dir)
    if not config.seeds:
        return _train_seed(config, out / (config.run_name or f"{config.algo}_seed{config.seed}"))
    parent = out / (config.run_name or config.algo)
    runs = []
    for s in config.seeds:
        cfg = dataclasses.replace(config, seed=s, seeds=None)
        runs.append(_train_seed(cfg, parent / f"seed_{s}"))
    _write_json(parent / CONFIG_FILE, asdict(config))
    histories = [r.history for r in runs if r.history]
    fig = None
    if histories and config.algo != "decentralized":
        title = f"{config.algo}: mean ± std over {len(histories)} seeds"
        fig = plot_reward_curves(histories, parent / SEEDS_FIGURE_FILE, title)
    return RunResult(parent, [], fig, runs)


def _train_seed(config: TrainConfig, run_dir: Path) -> RunResult:
    """One seed of ``config``; a ``"decentralized"`` one trains every zone's agent in turn."""
    if config.algo != "decentralized":
        return train_run(config, run_dir)
    if config.zone is not None:
        raise ValueError('algo="decentralized" trains every zone; leave zone unset')
    run_dir = Path(run_dir)
    runs = []
    for i, name in enumerate(config.make_field().zone_names):
        seed = config.seed + i * ZONE_SEED_STRIDE
        cfg = dataclasses.replace(config, algo=DECENTRALIZED_ZONE_ALGO, zone=name, seed=seed)
        runs.append(train_run(cfg, run_dir / ZONE_RUN_DIR.format(name=name)))
    _write_json(run_dir / CONFIG_FILE, asdict(config))
    return RunResult(run_dir, [], None, runs)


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
    """

    policy: Any
    agents: Agents
    config: TrainConfig
    transform: Any
    metadata: dict[str, Any]


def load_trained_agents(run_dir: str | Path, device: str | None = None) -> TrainedAgents:
    """Rebuild the agents of a run folder from its ``config.json`` and last checkpoint."""
    run_dir = Path(run_dir)
    cfg_file, ckpt_file = run_dir / CONFIG_FILE, run_dir / CHECKPOINT_FILE
    data = json.loads(cfg_file.read_text()) if cfg_file.exists() else {}
    if data.get("algo") == "decentralized":
        raise ValueError(
            f"{run_dir} is a decentralized run (one run per zone): load it with "
            "load_decentralized_agents"
        )
    if not cfg_file.exists() or not ckpt_file.exists():
        raise FileNotFoundError(f"{run_dir} has no {CONFIG_FILE} and {CHECKPOINT_FILE}")
    if device is not None:
        data["device"] = device
    config = TrainConfig.from_dict(data)
    env = make_env(config, batch_size=1)
    agents = make_agents(
        env,
        config.algo,
        hidden=config.hidden,
        init_scale=config.init_scale,
        share_zone_params=config.share_zone_params,
        device=config.device,
    )
    ckpt = torch.load(ckpt_file, map_location=config.device, weights_only=False)
    agents.load_state_dict(ckpt["agents"])
    agents.eval()
    transform = make_observation_scaling(env.base_env) if config.observation_scaling else None
    history = ckpt.get("history") or [{}]
    meta = {"update": ckpt["update"], "episodes": ckpt["update"] * config.num_envs}
    meta["last_metrics"] = history[-1]
    env.close(raise_if_closed=False)
    return TrainedAgents(agents.policy, agents, config, transform, meta)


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
    data = json.loads(cfg_file.read_text())
    algo = data.get("algo")
    if algo != "decentralized":
        raise ValueError(f"{run_dir} is a {algo!r} run, not a decentralized one")
    out = {}
    for name in TrainConfig.from_dict(data).make_field().zone_names:
        trained = load_trained_agents(run_dir / ZONE_RUN_DIR.format(name=name), device=device)
        out[name] = trained
    return out
