"""The settings of a training run (:class:`TrainConfig`), importable without torch.

``scmarl train --help`` generates a flag per :class:`TrainConfig` field from this module, so it
imports nothing heavy: the field defaults come from :mod:`scmarl.training.profiles`,
:mod:`scmarl.losses.defaults` and :mod:`scmarl.settings`, the algorithm names from the registry
:mod:`scmarl.algorithms` (which imports torch only inside its hooks), and :func:`training_field`
imports :mod:`scmarl.field` (torch) only when a field is built. :mod:`scmarl.training.trainer` and
:mod:`scmarl.training` re-export every name, so ``from scmarl.training.trainer import TrainConfig``
keeps working.

Resuming a run folder (:func:`scmarl.training.trainer.train_run`) compares the saved settings
with the new ones: only :data:`RESUME_GROWABLE_FIELDS` may differ (and only grow), besides
:data:`RESUME_NEUTRAL_FIELDS`, which do not change what is computed.

Examples:
    >>> cfg = TrainConfig.from_profile("paper", episodes=640)
    >>> cfg.profile, cfg.lr, cfg.num_updates
    ('paper', 1e-05, 10)
    >>> TrainConfig(checkpoint_every=0)
    Traceback (most recent call last):
    ...
    ValueError: TrainConfig.checkpoint_every must be >= 1, got 0
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from scmarl.algorithms import ALGORITHMS, algorithm_names, stacked_algorithm_names
from scmarl.cli_support import MAX_THREADS, SEED_RANGE, SEED_RANGE_TEXT
from scmarl.devices import DEVICE_CHOICES, DEVICE_PATTERN
from scmarl.losses.defaults import CRITIC_LOSSES, NEXT_DECISIONS, SCHEDULES
from scmarl.settings.agents import DEFAULT_SHARE_ZONE_PARAMS
from scmarl.settings.checks import require_field_types
from scmarl.settings.env import (
    DEFAULT_ZONE_LAYOUT,
    ENV_CONFIG_FIELDS,
    ZONE_LAYOUTS,
    IrrigationEnvConfig,
)
from scmarl.settings.solver import HYDRAULICS_CHOICES
from scmarl.training.profiles import DEFAULT_PROFILE, PROFILE_NAMES, TRAINING_PROFILES

if TYPE_CHECKING:  # scmarl.field imports torch
    from scmarl.field import Field

#: Defaults of the fields a training profile sets: the default profile's values.
_DEFAULTS = TRAINING_PROFILES[DEFAULT_PROFILE]
#: Logger kinds.
LOGGERS = ("csv", "wandb", "tensorboard", "none")
#: What :func:`~scmarl.training.train` trains: the built-in algorithms of the registry
#: :data:`scmarl.algorithms.ALGORITHMS` (the CLI's ``--algo`` choices), among them
#: ``"decentralized"`` (one hybrid agent per zone, each trained alone on its own zone: the
#: LB-MA-MPC baseline's agents, paper §6.3.2).
TRAIN_ALGORITHMS = algorithm_names()


def registered_algorithms() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(all, stacked-capable) algorithm names :class:`TrainConfig` accepts: the registry's,
    an algorithm registered at run time included."""
    return algorithm_names(), stacked_algorithm_names()


def check_folder_name(name: Any, what: str) -> None:
    """``name`` must be one folder name (not a path): no separator, not ``.``/``..``/empty.

    A run name becomes ``out_dir/run_name``; a path there would write outside ``out_dir``.

    Raises:
        ValueError: naming ``what`` and the value.

    Examples:
        >>> check_folder_name("scmarl_seed0", "run_name")
        >>> check_folder_name("../escaped", "run_name")
        Traceback (most recent call last):
        ...
        ValueError: run_name must be one folder name inside the output folder, got '../escaped'
    """
    seps = {os.sep, "/", *((os.altsep,) if os.altsep else ())}
    ok = isinstance(name, str) and name not in ("", ".", "..") and not any(c in name for c in seps)
    if not ok or "\x00" in name:
        raise ValueError(f"{what} must be one folder name inside the output folder, got {name!r}")


#: Seed of :meth:`~scmarl.field.Field.synthetic` fields by default.
DEFAULT_FIELD_SEED = 0
#: Fields a resumed run may change without changing what is computed: where the run folder is
#: (``out_dir``, ``run_name``), the seed list of a multi-seed parent (``seeds``), the ``resume``
#: switch itself, logging and progress (``logger``, ``progress``), how often it is checkpointed
#: (``checkpoint_every``), torch's thread count (``num_threads``) and the profile's *name*
#: (``profile``; the values a profile sets are compared field by field).
RESUME_NEUTRAL_FIELDS = (
    "out_dir",
    "run_name",
    "seeds",
    "resume",
    "logger",
    "progress",
    "checkpoint_every",
    "num_threads",
    "profile",
    # The tables move θ by ~2e-10 (docs/physics.md): a run trained on the closed forms (all
    # those saved before the option) resumes on the tables, and the other way round.
    "solver_hydraulics",
)
#: Fields a resumed run may increase (a longer run continues the shorter one exactly).
RESUME_GROWABLE_FIELDS = ("episodes",)
#: Values of the field options that checkpoints written before those options existed lack.
RESUME_FIELD_DEFAULTS = {
    "zone_layout": DEFAULT_ZONE_LAYOUT,
    "share_zone_params": DEFAULT_SHARE_ZONE_PARAMS,
    "field_zones": None,
    "field_seed": DEFAULT_FIELD_SEED,
    "field_csv": None,
    "init_from": None,
    "coordinator_lr": None,
}
#: Keys a run's ``config.json`` holds besides the ``TrainConfig`` fields: records of what the run
#: was trained on, written by the trainer, never settings (:meth:`TrainConfig.from_dict` drops
#: them, so a run's ``config.json`` still serves as a ``--config`` file).
#: ``field_sha256``: :func:`scmarl.provenance.field_sha256` of the run's whole field (for a
#: one-zone unit of a ``"decentralized"`` run, the field its zone was cut from);
#: ``training_weather``: where the training weather came from
#: (:meth:`scmarl.weather.sampler.TrainingWeatherSampler.provenance`).
#: ``imitation``: what built a behaviour-cloning run (:func:`scmarl.training.imitation.imitate`:
#: the teacher's solves and their time, BC, DAgger, metrics); ``initialised_from``: the run a
#: PPO run's agents started from (``init_from``) and that run's cost.
FIELD_SHA256_KEY, TRAINING_WEATHER_KEY = "field_sha256", "training_weather"
IMITATION_KEY, INIT_RECORD_KEY = "imitation", "initialised_from"
RUN_RECORD_KEYS = (FIELD_SHA256_KEY, TRAINING_WEATHER_KEY, IMITATION_KEY, INIT_RECORD_KEY)
#: Settings a run started from another run's weights (``init_from``) must share with it: those
#: that shape the agents' networks and what they observe (the field is compared by content).
INIT_MATCH_FIELDS = (
    "algo",
    "hidden",
    "zone_layout",
    "share_zone_params",
    "decision_values",
    "observation_scaling",
    "env_kwargs",
    "zone",
)
#: ``TrainConfig`` fields the sweep sets itself (``--algo``, ``--seeds``, ``--out``,
#: ``--profile``, ``--logger``) or fixes for every run; they cannot be swept with ``--set``.
SWEEP_MANAGED_FIELDS = (
    "algo",
    "seed",
    "seeds",
    "out_dir",
    "run_name",
    "profile",
    "logger",
    "num_threads",
    "progress",
    "resume",
)
#: Allowed values of the ``TrainConfig`` fields that have a fixed set (the flags' choices).
TRAIN_CHOICES: dict[str, tuple[str, ...]] = {
    "algo": TRAIN_ALGORITHMS,
    "schedule": SCHEDULES,
    "critic_loss": CRITIC_LOSSES,
    "next_decision": NEXT_DECISIONS,
    "zone_layout": ZONE_LAYOUTS,
    "solver_hydraulics": HYDRAULICS_CHOICES,
    "logger": LOGGERS,
    "profile": PROFILE_NAMES,
}


#: Allowed ranges of the float settings: name → (low, high, low excluded).
FLOAT_RANGES = {
    "lr": (0.0, 1.0, True),
    "coordinator_lr": (0.0, 1.0, True),
    "subsampling_fraction": (0.0, 1.0, True),
    "gamma": (0.0, 1.0, False),
    "lmbda": (0.0, 1.0, False),
    "clip_epsilon": (0.0, 1.0, True),
    "entropy_coeff": (0.0, math.inf, False),
    "critic_coeff": (0.0, math.inf, False),
    "max_grad_norm": (0.0, math.inf, True),
    "reward_scale": (0.0, math.inf, True),
    "init_scale": (0.0, math.inf, True),
}
#: Float settings that may be ``None`` (off).
OPTIONAL_FLOATS = ("max_grad_norm", "coordinator_lr")
#: Most zones of a synthetic training field (each zone is a column of the batched solver).
MAX_FIELD_ZONES = 4096
#: Most seeds of one ``seeds`` list (one run each).
MAX_SEEDS = 10_000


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
    coordinator_lr: float | None = None
    """Adam learning rate of the coordinator group's actor and critic instead of ``lr``
    (``None``: ``lr``, the paper's). Only for algorithms with a coordinator group (``"scmarl"``,
    ``"dmarl"``). Adam moves each weight by about the learning rate, so a coordinator that sees
    one θ_RZ per zone (``coordinator_inputs="root_zone"``) moves its logit about N times slower
    along a wetter or drier field than one that sees N nodes per zone (docs/training.md)."""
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
    decision_values: tuple[float, float] = (0.0, 1.0)
    """Values the SCMARL zone agents see for c = 0 and c = 1 (state augmentation); e.g.
    ``(-2.0, 2.0)`` puts c on the [−2, 2] scale of the scaled observations."""
    observation_scaling: bool = _DEFAULTS["observation_scaling"]
    """Min–max scale every observation to [−2, 2] (paper §5.2; Tensorforce
    ``state_preprocessing='linear_normalization'``)."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layers of every actor and critic (paper: 2 × 64, tanh)."""
    init_scale: float = 1.0
    """Initial std of the zones' pre-squash Gaussians."""
    steps_per_day: int | None = None
    """Fixed solver steps per day (``None``: the solver's default, adaptive stepping on the
    48-step grid = 30 min)."""
    compile_solver: bool = False
    """Fuse the solver residual with torch.compile (long runs; ~30–60 s compile)."""
    solver_hydraulics: str = "tabulated"
    """How the compiled solver evaluates Se and K: ``"tabulated"`` (the solver's default) or
    ``"closed_form"`` (as runs saved before the option; docs/physics.md, "Tabulated hydraulic
    functions"). With ``compile_solver`` the torch code runs, which uses the closed forms."""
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
    # Documented by the class docstring's ``Attributes:`` entry (ENV_KWARGS_HELP below the
    # class), generated from IrrigationEnvConfig's fields: a docstring here is a literal.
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
    init_from: str | None = None
    """A run folder whose agents' weights the run starts from instead of a fresh initialisation
    (e.g. a behaviour-cloning run of ``scmarl imitate``; its settings must match in
    :data:`INIT_MATCH_FIELDS` and its field); recorded as ``initialised_from`` in
    ``config.json`` with that run's training cost. ``None``: a fresh start."""

    def __post_init__(self) -> None:
        require_field_types(self)  # a JSON "false" is no boolean, 2.5 no episode count
        if self.run_name is not None:
            check_folder_name(self.run_name, "TrainConfig.run_name")
        algorithms, stacked_algorithms = registered_algorithms()
        if self.algo not in algorithms:
            raise ValueError(f"algo must be one of {algorithms}, got {self.algo!r}")
        if self.solver_hydraulics not in HYDRAULICS_CHOICES:
            raise ValueError(
                f"solver_hydraulics must be one of {HYDRAULICS_CHOICES}, "
                f"got {self.solver_hydraulics!r}"
            )
        if self.zone_layout not in ZONE_LAYOUTS:
            raise ValueError(f"zone_layout must be one of {ZONE_LAYOUTS}, got {self.zone_layout!r}")
        if self.zone_layout == "stacked" and self.algo not in stacked_algorithms:
            raise ValueError(
                f"zone_layout='stacked' supports algo {stacked_algorithms}, not {self.algo!r} "
                "(use zone_layout='groups')"
            )
        if not isinstance(self.env_kwargs, dict):
            raise ValueError(
                "TrainConfig.env_kwargs must be a JSON object of IrrigationEnvConfig fields, got "
                f"{self.env_kwargs!r}"
            )
        if "zone_layout" in self.env_kwargs:
            raise ValueError("set the zone layout with TrainConfig.zone_layout, not env_kwargs")
        if self.field_zones is not None and (
            int(self.field_zones) != self.field_zones or self.field_zones < 1
        ):
            raise ValueError(f"field_zones must be a positive integer, got {self.field_zones!r}")
        if self.field_zones is not None and self.field_zones > MAX_FIELD_ZONES:
            raise ValueError(
                f"TrainConfig.field_zones must be <= {MAX_FIELD_ZONES}, got {self.field_zones}"
            )
        if self.field_zones is not None and self.field_csv is not None:
            raise ValueError("give field_zones (a synthetic field) or field_csv, not both")
        if self.field_csv is not None:
            if not isinstance(self.field_csv, str | os.PathLike) or not str(self.field_csv):
                raise ValueError(f"field_csv must be a file path, got {self.field_csv!r}")
            # Stored absolute: a run folder must load from any working directory.
            self.field_csv = os.path.abspath(os.path.expanduser(self.field_csv))
        if int(self.field_seed) != self.field_seed:
            raise ValueError(f"field_seed must be an integer, got {self.field_seed!r}")
        if self.zone is not None or self.field_zones is not None or self.field_csv is not None:
            self.make_field()  # raises on an unknown zone name or a bad CSV file
        if self.init_from is not None:
            if not isinstance(self.init_from, str | os.PathLike) or not str(self.init_from):
                raise ValueError(f"init_from must be a run folder, got {self.init_from!r}")
            if "\x00" in str(self.init_from):
                raise ValueError(f"init_from must be a run folder path, got {self.init_from!r}")
            if ALGORITHMS[self.algo].composite:
                raise ValueError(
                    f"init_from starts one run's agents; algo {self.algo!r} trains one run per "
                    "zone (use one of them)"
                )
            # Stored absolute: a run folder must load from any working directory.
            self.init_from = os.path.abspath(os.path.expanduser(self.init_from))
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
            "checkpoint_every",
        )
        for name in positive:
            if int(getattr(self, name)) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not 0 < self.subsampling_fraction <= 1:
            raise ValueError(
                f"TrainConfig.subsampling_fraction must lie in (0, 1], got "
                f"{self.subsampling_fraction}"
            )
        if self.critic_loss not in CRITIC_LOSSES:
            raise ValueError(
                f"critic_loss must be one of {CRITIC_LOSSES}, got {self.critic_loss!r}"
            )
        if self.next_decision not in NEXT_DECISIONS:
            raise ValueError(f"next_decision must be one of {NEXT_DECISIONS}")
        self._check_numbers()
        self.hidden = tuple(int(h) for h in self.hidden)
        self.decision_values = tuple(float(v) for v in self.decision_values)
        if len(self.decision_values) != 2 or not all(
            math.isfinite(v) for v in self.decision_values
        ):
            raise ValueError(
                "TrainConfig.decision_values must be two finite numbers, got "
                f"{self.decision_values}"
            )
        if self.decision_values[0] == self.decision_values[1]:
            raise ValueError("TrainConfig.decision_values must differ for c = 0 and c = 1")
        if self.seeds is not None:
            self.seeds = [int(s) for s in self.seeds]

    def _check_numbers(self) -> None:
        """Settings that could not train: non-finite or out-of-range numbers, an unknown device
        or env field, seeds torch cannot take (all refused before anything is built)."""
        for name, (lo, hi, lo_open) in FLOAT_RANGES.items():
            v = getattr(self, name)
            if v is None and name in OPTIONAL_FLOATS:
                continue
            if (
                not isinstance(v, int | float)
                or not math.isfinite(v)
                or not (lo < v if lo_open else lo <= v)
                or v > hi
            ):
                where = f"({lo}, {hi}]" if lo_open else f"[{lo}, {hi}]"
                raise ValueError(
                    f"TrainConfig.{name} must be a finite number in {where}, got {v!r}"
                )
        if not self.hidden or any(int(h) != h or h < 1 for h in self.hidden):
            raise ValueError(f"TrainConfig.hidden must be layer sizes >= 1, got {self.hidden!r}")
        for name in ("num_threads", "steps_per_day"):
            v = getattr(self, name)
            if v is not None and (int(v) != v or v < 1):
                raise ValueError(f"TrainConfig.{name} must be None or an integer >= 1, got {v!r}")
        if self.num_threads is not None and self.num_threads > MAX_THREADS:
            # OpenMP crashes the interpreter on 1e5 threads instead of raising.
            raise ValueError(
                f"TrainConfig.num_threads must be <= {MAX_THREADS}, got {self.num_threads}"
            )
        # Whether the machine has it is checked when the run starts (trainer.check_device).
        if not isinstance(self.device, str) or not DEVICE_PATTERN.fullmatch(self.device):
            raise ValueError(f"TrainConfig.device must be {DEVICE_CHOICES}, got {self.device!r}")
        unknown = sorted(set(self.env_kwargs) - set(ENV_CONFIG_FIELDS))
        if unknown:
            raise ValueError(
                f"TrainConfig.env_kwargs has unknown IrrigationEnvConfig fields {unknown}; "
                f"known: {', '.join(ENV_CONFIG_FIELDS)}"
            )
        try:  # every value checked now, before a run folder exists
            IrrigationEnvConfig(**self.env_kwargs)
        except (TypeError, ValueError) as err:
            raise ValueError(f"TrainConfig.env_kwargs: {err}") from None
        lo, hi = SEED_RANGE
        for s in [self.seed, self.field_seed, *(self.seeds or [])]:
            if int(s) != s or not lo <= s <= hi:
                raise ValueError(f"seeds must be integers in {SEED_RANGE_TEXT}, got {s!r}")
        if self.seeds is not None and len(self.seeds) > MAX_SEEDS:
            raise ValueError(
                f"TrainConfig.seeds lists {len(self.seeds)} seeds; at most {MAX_SEEDS}"
            )

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Build from a dict (e.g. a JSON file), rejecting unknown fields.

        The records of a run's ``config.json`` (:data:`RUN_RECORD_KEYS`) are not settings and
        are dropped.
        """
        names = {f.name for f in dataclasses.fields(cls)}
        data = {k: v for k, v in data.items() if k not in RUN_RECORD_KEYS}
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

    def make_field(self, whole: bool = False) -> Field:
        """The training field of this config (see :func:`training_field`).

        Args:
            whole: the whole field, even when ``zone`` keeps one zone of it (the field a
                ``"decentralized"`` run's zones come from).

        Examples:
            >>> TrainConfig(field_zones=24, field_seed=1).make_field().n_zones
            24
            >>> TrainConfig(zone="MZ2").make_field(whole=True).n_zones
            3
        """
        return training_field(
            None if whole else self.zone,
            field_zones=self.field_zones,
            field_seed=self.field_seed,
            field_csv=self.field_csv,
        )

    def field_sha256(self) -> str:
        """:func:`scmarl.provenance.field_sha256` of the whole training field (what a run's
        ``config.json`` records as ``field_sha256``).

        Examples:
            >>> from scmarl.field import Field
            >>> from scmarl.provenance import field_sha256
            >>> TrainConfig().field_sha256() == field_sha256(Field.lethbridge())
            True
        """
        from scmarl.provenance import field_sha256

        return field_sha256(self.make_field(whole=True))


#: The :class:`~scmarl.envs.IrrigationEnvConfig` fields ``TrainConfig.env_kwargs`` may set
#: (all but ``zone_layout``, which is ``TrainConfig.zone_layout``).
ENV_KWARGS_FIELDS = tuple(n for n in ENV_CONFIG_FIELDS if n != "zone_layout")
#: The documentation of ``TrainConfig.env_kwargs`` (its ``scmarl train --help`` text), naming
#: every field it may set.
ENV_KWARGS_HELP = (
    "Further :class:`~scmarl.envs.IrrigationEnvConfig` fields, a JSON object (e.g. "
    '``{"forecast_days": 3, "coordinator_inputs": "root_zone"}``, docs/env.md): '
    + ", ".join(ENV_KWARGS_FIELDS)
    + "."
)
# The flags read a field's documentation from its docstring, else from the class docstring's
# ``Attributes:`` section (scmarl.flags.field_docs): env_kwargs has its entry there.
TrainConfig.__doc__ = (
    f"{(TrainConfig.__doc__ or '').rstrip()}\n\n    Attributes:\n        env_kwargs: "
    f"{ENV_KWARGS_HELP}\n    "
)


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
    from scmarl.field import Field  # imports torch: only when a field is built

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


def resume_differences(
    saved: dict[str, Any], config: TrainConfig, *, weather: dict[str, Any] | None = None
) -> list[str]:
    """What stops ``config`` from resuming a run saved with the settings ``saved``.

    Every field but :data:`RESUME_NEUTRAL_FIELDS` must be equal; :data:`RESUME_GROWABLE_FIELDS`
    may grow. Fields an older checkpoint lacks take :data:`RESUME_FIELD_DEFAULTS` (the field
    options) or are not compared (other fields added since).

    The field is compared by content where the run recorded it (``field_sha256``, see
    :data:`RUN_RECORD_KEYS`): a field file that moved is the same field, one whose content
    changed is not. Older runs compare the ``field_csv`` paths (made absolute). The training
    weather is compared when ``weather`` (the record the new run would write) is given and the
    run recorded its own (:func:`scmarl.provenance.weather_fingerprint`: the files' hashes or the
    generator's parameters, not where the files are).

    Args:
        saved: the saved settings (a checkpoint's ``config``, or a run's ``config.json``).
        config: the settings of the new run.
        weather: the new run's weather record (``None``: not compared).

    Returns:
        One ``"field: saved → now"`` entry per difference (empty: the run may resume).

    Examples:
        >>> saved = dataclasses.asdict(TrainConfig(episodes=64, lr=3e-4))
        >>> resume_differences(saved, TrainConfig(episodes=128, lr=3e-4, logger="none"))
        []
        >>> resume_differences(saved, TrainConfig(episodes=32, lr=1e-3))
        ['episodes: 64 → 32 (it may only grow)', 'lr: 0.0003 → 0.001']
        >>> saved[FIELD_SHA256_KEY] = TrainConfig(field_zones=3).field_sha256()
        >>> resume_differences(saved, TrainConfig(episodes=64, lr=3e-4))[0][:23]
        'field_sha256: the field'
    """
    saved = {**RESUME_FIELD_DEFAULTS, **saved}
    recorded_field = saved.get(FIELD_SHA256_KEY)
    out = []
    for f in dataclasses.fields(config):
        name = f.name
        if name in RESUME_NEUTRAL_FIELDS or name not in saved:
            continue
        if name == "field_csv" and recorded_field is not None:
            continue  # compared by content below: a field file that moved is the same field
        old, now = saved[name], getattr(config, name)
        if name == "field_csv" and isinstance(old, str):
            old = os.path.abspath(os.path.expanduser(old))  # older runs stored it as given
        if isinstance(now, tuple) and isinstance(old, (list, tuple)):
            old = tuple(old)
        if name in RESUME_GROWABLE_FIELDS:
            if now < old:
                out.append(f"{name}: {old!r} → {now!r} (it may only grow)")
        elif old != now:
            out.append(f"{name}: {old!r} → {now!r}")
    field_options = ("field_zones:", "field_seed:")
    if recorded_field is not None and not any(d.startswith(field_options) for d in out):
        from scmarl.provenance import short_hash

        now_hash = config.field_sha256()
        if now_hash != recorded_field:
            out.append(
                f"field_sha256: the field's content changed ({short_hash(recorded_field)} → "
                f"{short_hash(now_hash)}): {field_description(config)} is not the field the run "
                "was trained on"
            )
    if weather is not None:
        problem = weather_difference(saved.get(TRAINING_WEATHER_KEY), weather)
        if problem is not None:
            out.append(problem)
    return out


def weather_difference(saved: dict[str, Any] | None, now: dict[str, Any]) -> str | None:
    """``"training_weather: saved → now"`` when two weather records differ in content (``None``:
    the same weather, or no saved record: a run of an older scmarl).

    Examples:
        >>> gen = {"source": "generated", "generator": {"months": [5]}}
        >>> weather_difference(gen, gen) is None, weather_difference(None, gen) is None
        (True, True)
        >>> weather_difference(gen, {"source": "historical", "seasons": [{"sha256": "0"}]})
        'training_weather: generated seasons (the weather generator) → 1 station season(s)'
    """
    from scmarl.provenance import describe_weather, weather_fingerprint

    if saved is None or weather_fingerprint(saved) == weather_fingerprint(now):
        return None
    return f"{TRAINING_WEATHER_KEY}: {describe_weather(saved)} → {describe_weather(now)}"


def field_description(config: TrainConfig) -> str:
    """The training field of ``config`` in words (messages).

    Examples:
        >>> field_description(TrainConfig()), field_description(TrainConfig(field_zones=4))
        ('the Lethbridge field', 'Field.synthetic(4, seed=0)')
    """
    if config.field_csv is not None:
        return f"the field file {config.field_csv}"
    if config.field_zones is not None:
        return f"Field.synthetic({config.field_zones}, seed={config.field_seed})"
    return "the Lethbridge field"
