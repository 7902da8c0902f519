"""What ``scmarl reproduce`` computes: the protocol, every default named.

The paper's protocol (paper §5.2 and §6; docs/training.md): SCMARL, DMARL, the centralized
hybrid agent and the decentralized per-zone agents, each trained on 10 seeds × 9,800 episodes
with the paper's PPO settings (the ``paper`` training profile), evaluated on the 2022
Lethbridge CDA season (15 May – 4 Sep) with the EKF closed loop and 5 noise seeds. Beyond the
paper: the held-out station seasons of the weather data (never used for training or tuning),
generated seasons from the weather generator, and a perfect-information oracle per season.

Examples:
    >>> cfg = ReproduceConfig(out_dir="out")
    >>> cfg.training_seeds, cfg.runs_path.as_posix()
    ([0, 1, 2, 3, 4, 5, 6, 7, 8, 9], 'out/runs')
    >>> len(HELDOUT_SEASONS), HELDOUT_SEASONS[0]
    (31, ('lethbridge_cda', 2023))
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

#: Training profile of every run (the paper's PPO settings, docs/training.md).
PROTOCOL_PROFILE = "paper"
#: Training seeds of every algorithm (paper: 10 independent runs).
DEFAULT_TRAINING_SEEDS = 10
#: Fewest training seeds a table may rest on (fewer: the table is not written).
MIN_TRAINING_SEEDS = 5
#: Algorithms trained (SCMARL, its DMARL ablation, and the two baselines).
PROTOCOL_ALGOS = ("scmarl", "dmarl", "centralized", "decentralized")
#: Ray workers of the training sweep (this project's CI-sized machine has 2 cores).
DEFAULT_WORKERS = 2
#: Noise seeds per training seed on the paper's season (Tables 1 and 4).
DEFAULT_NOISE_SEEDS = 5
#: Noise seeds per training seed of the MPC schedulers (Table 4; each season solves MPCs).
DEFAULT_MPC_NOISE_SEEDS = 5
#: LB-MA-MPC unification rules compared in Table 4 (docs/evaluation.md; majority is the default).
UNIFICATION_RULES = ("majority", "any", "all")
#: Schedulers of the held-out and generated seasons (no MPC: one policy call per day).
HELDOUT_SCHEDULERS = ("triggered", "scmarl", "dmarl", "centralized", "decentralized")
#: The paper's evaluation season.
PAPER_SEASON = ("lethbridge_cda", 2022)
#: Held-out seasons of the weather data's README: Lethbridge CDA 2023–24, Lethbridge Demo Farm
#: 2022–24, and every season of Edmonton South Campus and Three Hills.
HELDOUT_SEASONS = (
    ("lethbridge_cda", 2023),
    ("lethbridge_cda", 2024),
    ("lethbridge_demo_farm_imcin", 2022),
    ("lethbridge_demo_farm_imcin", 2023),
    ("lethbridge_demo_farm_imcin", 2024),
    *(("edmonton_south_campus_ua", y) for y in range(2015, 2025)),
    *(("three_hills_agcm", y) for y in range(2009, 2025)),
)
#: Noise seeds per (held-out season, training seed).
DEFAULT_HELDOUT_NOISE_SEEDS = 1
#: Generated seasons (weather generator), each evaluated with one training seed (round robin).
DEFAULT_GENERATED_SEASONS = 200
#: Seed of the generated seasons (not one the generator's tests or training draws use).
GENERATED_SEASONS_SEED = 20_261_218
#: Seasons of the oracle: the paper's season and every held-out season.
ORACLE_SEASONS = (PAPER_SEASON, *HELDOUT_SEASONS)
#: Random states of the alignment study per training seed (paper Table 3: 2,000).
DEFAULT_ALIGNMENT_STATES = 2000
#: Training seeds of each alignment experiment (a retraining with one setting changed).
ALIGNMENT_EXPERIMENT_SEEDS = (0, 1)
#: The alignment experiments: name → TrainConfig fields changed from the paper profile. Each
#: tests one candidate explanation of the low alignment (docs/reproduction.md).
ALIGNMENT_EXPERIMENTS = {
    "symmetric_c": {"decision_values": (-2.0, 2.0)},
    "strong_water_cost": {"env_kwargs": {"r_u": 90_000.0}},
    "no_entropy": {"entropy_coeff": 0.0},
    "sampled_successor_c": {"next_decision": "sample"},
}
#: The paper's training time per run [h] (Table 2).
PAPER_HOURS = {"scmarl": 9.2, "dmarl": 8.8}
#: The paper's alignment (Table 3): 1,967 of 2,000.
PAPER_ALIGNMENT = 1967 / 2000
#: Training seeds of each method of the ``beyond`` part (and of paper SCMARL it is paired with).
DEFAULT_BEYOND_SEEDS = 5


@dataclass(frozen=True)
class BeyondMethod:
    """A scheduler of the ``beyond`` part (:mod:`scmarl.reproduction.beyond`).

    Attributes:
        scheduler: its registry name (what runs its seasons).
        algo: the algorithm it trains (``None``: it trains nothing).
        train: ``TrainConfig`` fields over the paper profile (env options for the PPO run or
            the BC agents).
        imitation: ``ImitationConfig`` fields of its behaviour-cloning run (``None``: no BC).
        ppo: whether it trains with PPO at the paper budget (after BC when ``imitation``).
        generated: whether it also runs on the generated seasons (the held-out ones always).
    """

    scheduler: str
    algo: str | None = "scmarl"
    train: dict = field(default_factory=dict)
    imitation: dict | None = None
    ppo: bool = True
    generated: bool = True

    def bc_label(self, label: str) -> str:
        """The BC method whose runs a BC + PPO method starts from (itself when it has no PPO)."""
        if self.imitation is None or not self.ppo:
            return label
        return next(
            k
            for k, m in BEYOND_METHODS.items()
            if m.imitation == self.imitation and not m.ppo and m.train == self.train
        )


#: Coordinator learning rate of ``scmarl[root_zone+lr]``: the paper's 1e-5 times the N = 21 nodes
#: of each zone's profile. Adam moves every weight by about its learning rate, so a coordinator
#: with one θ_RZ input per zone instead of N node inputs moves its decision up to N times slower
#: along a wetter or drier field at the paper's rate (docs/reproduction.md, "Beyond").
ROOT_ZONE_COORDINATOR_LR = 21 * 1e-5
#: The methods of the ``beyond`` part, by label (docs/reproduction.md, "Beyond"): forecast-aware
#: SCMARL at K = 3, 7 and 14 forecast days, belief-state SCMARL, SCMARL whose coordinator sees
#: θ_RZ per zone instead of profiles, the oracle-guided agents (BC alone and BC then PPO) and the
#: receding-horizon forecast MPC (no training; ~2 s a day).
BEYOND_METHODS = {
    "scmarl[forecast3]": BeyondMethod("scmarl", train={"env_kwargs": {"forecast_days": 3}}),
    "scmarl[forecast7]": BeyondMethod("scmarl", train={"env_kwargs": {"forecast_days": 7}}),
    "scmarl[forecast14]": BeyondMethod("scmarl", train={"env_kwargs": {"forecast_days": 14}}),
    "scmarl[belief]": BeyondMethod("scmarl", train={"env_kwargs": {"observation": "belief"}}),
    "scmarl[root_zone]": BeyondMethod(
        "scmarl", train={"env_kwargs": {"coordinator_inputs": "root_zone"}}
    ),
    # The same inputs, with the coordinator's Adam steps scaled to its N-times-fewer inputs.
    "scmarl[root_zone+lr]": BeyondMethod(
        "scmarl",
        train={
            "env_kwargs": {"coordinator_inputs": "root_zone"},
            "coordinator_lr": ROOT_ZONE_COORDINATOR_LR,
        },
    ),
    "scmarl[bc]": BeyondMethod("scmarl", imitation={}, ppo=False),
    "scmarl[bc+ppo]": BeyondMethod("scmarl", imitation={}),
    # 113 daily searches, ~1 min a season alone here (0.5 s a day), ~2.5 min next to other
    # work: 200 generated seasons would take 3–8 h, so held-out only
    "forecast-mpc": BeyondMethod("forecast-mpc", algo=None, ppo=False, generated=False),
}
#: Generated seasons of the ``beyond`` part (the generated part's first ones; each needs its
#: own oracle solve, 15–140 s here).
DEFAULT_BEYOND_GENERATED = DEFAULT_GENERATED_SEASONS
#: The parts of a reproduction, in the order they run.
PARTS = (
    "train",
    "surrogate",
    "agents",
    "curves",
    "table2",
    "table1",
    "table3",
    "alignment",
    "table4",
    "heldout",
    "generated",
    "oracle",
    "beyond",
)


@dataclass
class ReproduceConfig:
    """Settings of a reproduction (``scmarl reproduce``).

    Attributes:
        out_dir: the reproduction folder (parts, seasons, figures, results, report).
        runs_dir: the training runs and surrogate (default ``out_dir/runs``).
        seeds: training seeds ``0..seeds−1`` of every algorithm.
        workers: Ray workers of the training sweeps.
        season_workers: Ray tasks at a time of the season parts, one weather's seasons per
            task (1: in this process, without Ray; the stored seasons are the same either way).
        address: ``"auto"`` or ``"HOST:PORT"`` of a Ray cluster for the training sweeps and
            the season tasks (``None``: a local Ray instance when one is needed).
        algos: algorithms to train.
        noise_seeds: noise seeds per training seed on the paper's season.
        mpc_noise_seeds: the same for the MPC schedulers (Table 4).
        heldout_noise_seeds: noise seeds per (held-out season, training seed).
        generated_seasons: generated seasons (0: skip).
        alignment_states: random states of Table 3 per training seed.
        heldout_seasons: the held-out ``(station, year)`` seasons.
        oracle_seasons: the seasons of the oracle.
        season_days: shorten every season to this many days (``None``: 15 May – 4 Sep; for
            tests).
        min_training_seeds: fewest finished training seeds a table is computed on.
        train_overrides: ``TrainConfig`` fields over the paper profile (for tests and
            smaller studies; the protocol itself has none).
        parts: the parts to run (default :data:`PARTS`).
        progress: progress bars.
        field_csv: the field of every run and season, a field CSV file (made absolute;
            ``None``: the field of the runs already in the runs folder when they were trained
            on a field file, else the Lethbridge field).
        beyond_seeds: training seeds ``0..beyond_seeds−1`` of each ``beyond`` method.
        beyond_methods: the methods of the ``beyond`` part (labels of
            :data:`BEYOND_METHODS`).
        beyond_generated: generated seasons of the ``beyond`` part (0: held-out only).
    """

    out_dir: str | Path
    runs_dir: str | Path | None = None
    seeds: int = DEFAULT_TRAINING_SEEDS
    workers: int | None = DEFAULT_WORKERS
    season_workers: int = 1
    address: str | None = None
    algos: tuple[str, ...] = PROTOCOL_ALGOS
    noise_seeds: int = DEFAULT_NOISE_SEEDS
    mpc_noise_seeds: int = DEFAULT_MPC_NOISE_SEEDS
    heldout_noise_seeds: int = DEFAULT_HELDOUT_NOISE_SEEDS
    generated_seasons: int = DEFAULT_GENERATED_SEASONS
    alignment_states: int = DEFAULT_ALIGNMENT_STATES
    heldout_seasons: tuple[tuple[str, int], ...] = HELDOUT_SEASONS
    oracle_seasons: tuple[tuple[str, int], ...] = ORACLE_SEASONS
    season_days: int | None = None
    min_training_seeds: int = MIN_TRAINING_SEEDS
    train_overrides: dict = field(default_factory=dict)
    parts: tuple[str, ...] = field(default_factory=lambda: PARTS)
    progress: bool = True
    field_csv: str | None = None
    beyond_seeds: int = DEFAULT_BEYOND_SEEDS
    beyond_methods: tuple[str, ...] = tuple(BEYOND_METHODS)
    beyond_generated: int = DEFAULT_BEYOND_GENERATED

    def __post_init__(self) -> None:
        if self.field_csv is not None:  # a run folder must load from any working directory
            self.field_csv = os.path.abspath(os.path.expanduser(str(self.field_csv)))
        for name in (
            "seeds",
            "noise_seeds",
            "mpc_noise_seeds",
            "heldout_noise_seeds",
            "beyond_seeds",
        ):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.min_training_seeds < 1:
            raise ValueError("min_training_seeds must be >= 1")
        if self.generated_seasons < 0 or self.alignment_states < 1:
            raise ValueError("generated_seasons must be >= 0 and alignment_states >= 1")
        if self.beyond_generated < 0:
            raise ValueError(f"beyond_generated must be >= 0, got {self.beyond_generated}")
        self.beyond_methods = tuple(self.beyond_methods)
        bad = sorted(set(self.beyond_methods) - set(BEYOND_METHODS))
        if bad:
            raise ValueError(f"unknown beyond methods {bad}; known: {', '.join(BEYOND_METHODS)}")
        if self.workers is not None and self.workers < 1:
            raise ValueError("workers must be >= 1")
        if int(self.season_workers) != self.season_workers or self.season_workers < 1:
            raise ValueError(f"season_workers must be an integer >= 1, got {self.season_workers!r}")
        unknown = sorted(set(self.parts) - set(PARTS))
        if unknown:
            raise ValueError(f"unknown parts {unknown}; known: {', '.join(PARTS)}")
        bad = sorted(set(self.algos) - set(PROTOCOL_ALGOS))
        if bad:
            raise ValueError(f"unknown algorithms {bad}; known: {', '.join(PROTOCOL_ALGOS)}")

    @property
    def out_path(self) -> Path:
        """``out_dir`` as a path."""
        return Path(self.out_dir)

    @property
    def runs_path(self) -> Path:
        """The training runs' folder."""
        return Path(self.runs_dir) if self.runs_dir is not None else self.out_path / "runs"

    @property
    def training_seeds(self) -> list[int]:
        """``[0, …, seeds−1]``."""
        return list(range(int(self.seeds)))


def plan(cfg: ReproduceConfig, algos=None, seeds=None, **kw):
    """The sweep plan of the protocol's runs, seed-major (every algorithm's seed 0 first), so
    that an interrupted training leaves whole seeds rather than whole algorithms.

    Keyword arguments go to :func:`~scmarl.training.sweep.plan_sweep` (``out``: the sweep
    folder, default ``cfg.runs_path``; ``base``: more ``TrainConfig`` fields over
    ``cfg.train_overrides``).
    """
    from scmarl.training.sweep.plan import plan_sweep

    algos = list(algos or cfg.algos)
    field_file = {"field_csv": cfg.field_csv} if cfg.field_csv is not None else {}
    base = dict(cfg.train_overrides) | field_file | kw.pop("base", {})
    runs = plan_sweep(
        kw.pop("out", cfg.runs_path),
        algos,
        list(cfg.training_seeds if seeds is None else seeds),
        profile=PROTOCOL_PROFILE,
        base=base,
        **kw,
    )
    return sorted(runs, key=lambda r: (r.seed, algos.index(r.algo)))


__all__ = [
    "ALIGNMENT_EXPERIMENTS",
    "BEYOND_METHODS",
    "ROOT_ZONE_COORDINATOR_LR",
    "BeyondMethod",
    "HELDOUT_SEASONS",
    "ORACLE_SEASONS",
    "PAPER_SEASON",
    "PAPER_ALIGNMENT",
    "PAPER_HOURS",
    "PARTS",
    "PROTOCOL_ALGOS",
    "ReproduceConfig",
    "plan",
]
