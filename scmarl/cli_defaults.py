"""Light copies of names, defaults and flag specs owned by modules that import torch.

``scmarl --help`` builds every parser without importing torch, numpy or torchrl; the values the
parsers need from torch modules are copied here. ``tests/test_cli_light.py`` checks that every
copy equals its original (:data:`COPIED_FROM` for the constants; the flag specs against
:func:`scmarl.flags.dataclass_flag_specs` of the real dataclass), so a change to the original
fails a test until it is copied here too (``scmarl.flags.format_specs`` prints the new specs).

Not exposed as flags: ``SeasonConfig.crop_schedule`` (a :class:`~scmarl.crop.CropSchedule` of
seasonal ramps, not plain values).
"""

from __future__ import annotations

from scmarl.flags import FlagSpec

#: Zone layouts of the env (``scmarl.envs.irrigation.ZONE_LAYOUTS``) and the default one.
ZONE_LAYOUTS = ("groups", "stacked")
DEFAULT_ZONE_LAYOUT = "groups"
#: Joint algorithms of the agents (``scmarl.modules.agents``) and those of the stacked layout.
ALGORITHMS = ("scmarl", "dmarl", "centralized")
STACKED_ALGORITHMS = ("scmarl", "dmarl")
#: Fields of the env's settings (``scmarl.envs.irrigation.ENV_CONFIG_FIELDS``).
ENV_CONFIG_FIELDS = (
    "episode_days",
    "q_hi",
    "q_lo",
    "r_c",
    "r_u",
    "alpha_la",
    "beta_la",
    "alpha_ca",
    "beta_ca",
    "process_noise_std",
    "output_noise_std",
    "observe_true_weather",
    "initial_head_relative_std",
    "random_start",
    "reward_theta",
    "clip_actions",
    "action_tolerance",
    "coordinator_group",
    "zone_groups",
    "zone_layout",
    "stacked_group",
    "solver",
)
#: Stacked layout: one network shared by all zones (``True``) or one per zone.
DEFAULT_SHARE_ZONE_PARAMS = False
#: ``scmarl bench env`` defaults (``scmarl.envs.benchmark``).
ENV_BENCH_BATCH_SIZES = (1, 64, 1024)
ENV_BENCH_STEPS = 3
ENV_BENCH_WARMUP = 1
#: Season of the evaluation (``scmarl.evaluation.season``) and its settings' choices.
DEFAULT_YEAR = 2022
ESTIMATORS = ("ekf", "open_loop", "perfect")
MODEL_WEATHER = ("observed", "true")
INITIAL_ESTIMATES = ("scaled", "theta_offset", "truth")
#: ``scmarl alignment`` defaults (``scmarl.evaluation.alignment``).
ALIGNMENT_N_STATES = 2000
ALIGNMENT_SEED = 0
ALIGNMENT_TOLERANCES = ("u_min", 1.0)
#: Horizon schedulers (``scmarl.schedulers.horizon``): horizon [days] and unification rules.
DEFAULT_HORIZON = 14
UNIFICATION_RULES = ("majority", "any", "all")
DEFAULT_UNIFICATION = "majority"
#: Schedulers ``scmarl compare`` knows (``scmarl.evaluation.compare.COMPARE_SCHEDULERS``).
COMPARE_SCHEDULER_NAMES = (
    "triggered",
    "never",
    "scmarl",
    "dmarl",
    "centralized",
    "decentralized",
    "lb-ma-mpc",
    "lb-ma-physics-mpc",
    "scmarl+mpc",
    "scmarl+physics-mpc",
    "dmarl+mpc",
)
#: MPC choices (``scmarl.control.mpc``).
MPC_WARM_START_RULES = ("mid", "u_min", "u_max")
MPC_METHODS = ("lbfgsb", "scp")
MPC_JACOBIAN_RULES = ("fd", "autograd")
#: Surrogate (``scmarl.surrogate``): weather sources, training dtypes and the output folder.
SURROGATE_WEATHER_SOURCES = ("auto", "stations", "generated")
SURROGATE_DTYPES = ("float32", "float64")
SURROGATE_OUT_DIR = "runs/surrogate"

#: Each copied constant → ``module:NAME`` of its original (checked by the tests).
COPIED_FROM = {
    "ZONE_LAYOUTS": "scmarl.envs.irrigation:ZONE_LAYOUTS",
    "DEFAULT_ZONE_LAYOUT": "scmarl.envs.irrigation:DEFAULT_ZONE_LAYOUT",
    "ALGORITHMS": "scmarl.modules.agents:ALGORITHMS",
    "STACKED_ALGORITHMS": "scmarl.modules.agents:STACKED_ALGORITHMS",
    "DEFAULT_SHARE_ZONE_PARAMS": "scmarl.modules.agents:DEFAULT_SHARE_ZONE_PARAMS",
    "ENV_BENCH_BATCH_SIZES": "scmarl.envs.benchmark:DEFAULT_BATCH_SIZES",
    "ENV_BENCH_STEPS": "scmarl.envs.benchmark:DEFAULT_STEPS",
    "ENV_BENCH_WARMUP": "scmarl.envs.benchmark:DEFAULT_WARMUP",
    "DEFAULT_YEAR": "scmarl.evaluation.season:DEFAULT_YEAR",
    "ESTIMATORS": "scmarl.evaluation.season:ESTIMATORS",
    "MODEL_WEATHER": "scmarl.evaluation.season:MODEL_WEATHER",
    "INITIAL_ESTIMATES": "scmarl.evaluation.season:INITIAL_ESTIMATES",
    "ALIGNMENT_N_STATES": "scmarl.evaluation.alignment:DEFAULT_N_STATES",
    "ALIGNMENT_SEED": "scmarl.evaluation.alignment:DEFAULT_SEED",
    "ALIGNMENT_TOLERANCES": "scmarl.evaluation.alignment:DEFAULT_TOLERANCES",
    "DEFAULT_HORIZON": "scmarl.schedulers.horizon:DEFAULT_HORIZON",
    "UNIFICATION_RULES": "scmarl.schedulers.horizon:UNIFICATION_RULES",
    "DEFAULT_UNIFICATION": "scmarl.schedulers.horizon:DEFAULT_UNIFICATION",
    "MPC_WARM_START_RULES": "scmarl.control.mpc:WARM_START_RULES",
    "MPC_METHODS": "scmarl.control.mpc:METHODS",
    "MPC_JACOBIAN_RULES": "scmarl.control.mpc:JACOBIAN_RULES",
    "SURROGATE_WEATHER_SOURCES": "scmarl.surrogate.model:WEATHER_SOURCES",
    "SURROGATE_DTYPES": "scmarl.surrogate.model:_DTYPES",
    "SURROGATE_OUT_DIR": "scmarl.surrogate.train:DEFAULT_OUT_DIR",
    "ENV_CONFIG_FIELDS": "scmarl.envs.irrigation:ENV_CONFIG_FIELDS",
}

#: Flags of :class:`~scmarl.evaluation.season.SeasonConfig`
#: (a light copy of ``dataclass_flag_specs(SeasonConfig)``).
SEASON_CONFIG_FLAGS = (
    FlagSpec(
        "start",
        "tuple[int, int]",
        (5, 15),
        "first day (month, day) in the weather series' year.",
    ),
    FlagSpec(
        "end",
        "tuple[int, int]",
        (9, 4),
        "last day (month, day), inclusive.",
    ),
    FlagSpec(
        "n_days",
        "int | None",
        None,
        "if set, the season is n_days long from start (overrides end).",
    ),
    FlagSpec(
        "estimator",
        "str",
        "ekf",
        "one of ESTIMATORS.",
    ),
    FlagSpec(
        "ekf.p0",
        "float",
        0.159,
        "initial state covariance per node [m²].",
    ),
    FlagSpec(
        "ekf.q",
        "float",
        0.0005,
        "process-disturbance covariance per node and day [m²].",
    ),
    FlagSpec(
        "ekf.r",
        "float",
        6.4e-07,
        "measurement-noise variance of the sensor observation [θ²].",
    ),
    FlagSpec(
        "ekf.head_floor",
        "float",
        -100.0,
        "lower clipping bound of the estimate [m].",
    ),
    FlagSpec(
        "ekf.head_ceiling",
        "float",
        0.0,
        "upper clipping bound of the estimate [m].",
    ),
    FlagSpec(
        "sensor.depth",
        "float",
        0.25,
        "averaging depth [m] (nodes with depth ≤ this are averaged).",
    ),
    FlagSpec(
        "sensor.noise_std",
        "float",
        0.0008,
        "std of the additive Gaussian noise on the observation [-]; 0 switches it off.",
    ),
    FlagSpec(
        "actual.noise_std",
        "float",
        0.0007,
        "head noise std per node per day [m]; 0 switches the noise off.",
    ),
    FlagSpec(
        "weather_noise.et0_relative_std",
        "float",
        0.1,
        "relative std of observed ET0.",
    ),
    FlagSpec(
        "weather_noise.kc_std",
        "float",
        0.02,
        "absolute std of observed Kc.",
    ),
    FlagSpec(
        "weather_noise.rain_relative_std",
        "float",
        0.1,
        "relative std of observed rain.",
    ),
    FlagSpec(
        "weather_noise.enabled",
        "bool",
        True,
        "if false the observations equal the truth.",
    ),
    FlagSpec(
        "model_weather",
        "str",
        "observed",
        "weather driving the estimator's model, one of MODEL_WEATHER.",
    ),
    FlagSpec(
        "initial_estimate",
        "str",
        "scaled",
        "rule of INITIAL_ESTIMATES (overridden by run(..., initial_estimate=...)).",
    ),
    FlagSpec(
        "initial_head_factor",
        "float",
        1.05,
        'factor of the "scaled" rule.',
    ),
    FlagSpec(
        "initial_theta_offset",
        "float",
        0.04,
        'offset of the "theta_offset" rule.',
    ),
    FlagSpec(
        "forecast_horizon",
        "int | None",
        None,
        "days of forecast given to the scheduler (None: no forecast); shortened near the "
        "end of the weather series.",
    ),
    FlagSpec(
        "forecast_noise.et0_std_per_lead_mm",
        "float",
        0.001728,
        "ET0 [mm/day].",
    ),
    FlagSpec(
        "forecast_noise.rain_std_per_lead_mm",
        "float",
        0.07142857142857142,
        "rain on rainy days [mm].",
    ),
    FlagSpec(
        "forecast_noise.rain_zero_below_mm",
        "float",
        0.5,
        "forecast rain below this becomes 0 [mm].",
    ),
    FlagSpec(
        "forecast_noise.kc_std_per_lead",
        "float",
        0.0,
        "Kc.",
    ),
    FlagSpec(
        "forecast_noise.tavg_std_per_lead_c",
        "float",
        0.0,
        "temperature [°C].",
    ),
    FlagSpec(
        "solver.steps_per_day",
        "int | None",
        48,
        "nominal steps per day (None: 48): the step of fixed stepping, and the shortest "
        "regular step of adaptive stepping. Giving it without time_stepping selects fixed"
        " stepping.",
    ),
    FlagSpec(
        "solver.time_stepping",
        "str | None",
        "adaptive",
        '"adaptive" or "fixed" (None: fixed when steps_per_day is given, else '
        "DEFAULT_TIME_STEPPING).",
    ),
    FlagSpec(
        "solver.backend",
        "str",
        "auto",
        '"auto", "torch" or "numba" (see BACKEND_CHOICES).',
    ),
    FlagSpec(
        "solver.dt_max",
        "float",
        0.3333333333333333,
        "longest adaptive step [day], rounded down to a power-of-two multiple of the "
        "nominal step 1/steps_per_day (at least the nominal step).",
    ),
    FlagSpec(
        "solver.error_tol",
        "float",
        3e-05,
        "adaptive local error tolerance on θ per step [m³/m³].",
    ),
    FlagSpec(
        "solver.max_newton_iter",
        "int",
        40,
        "Newton iterations before a step is halved.",
    ),
    FlagSpec(
        "solver.newton_tol",
        "float | None",
        None,
        "residual tolerance (water content per step); None picks NEWTON_TOL_FLOAT64 or "
        "NEWTON_TOL_FLOAT32 from the dtype.",
    ),
    FlagSpec(
        "solver.max_halvings",
        "int",
        12,
        "consecutive halvings of one fixed step before RuntimeError.",
    ),
    FlagSpec(
        "solver.h_crit",
        "float",
        -100.0,
        "evaporation-limiting surface head [m].",
    ),
    FlagSpec(
        "solver.input_hours",
        "float",
        24.0,
        "hours over which the day's rain and irrigation fall (from 00:00).",
    ),
    FlagSpec(
        "solver.max_bc_switches",
        "int",
        4,
        "top-boundary switches tried within one step before halving it.",
    ),
    FlagSpec(
        "solver.validate",
        "bool",
        True,
        "check the inputs (finite, non-negative, shapes); costs a device sync on GPU.",
    ),
    FlagSpec(
        "solver.compile",
        "bool",
        False,
        "fuse the residual/Jacobian evaluation with torch.compile (torch backend; needs a"
        " C++ compiler on CPU; the first call of each batch size pays the compilation).",
    ),
    FlagSpec(
        "progress",
        "bool",
        True,
        "show a tqdm progress bar.",
    ),
)

#: Flags of :class:`~scmarl.control.mpc.MPCConfig`
#: (a light copy of ``dataclass_flag_specs(MPCConfig)``).
MPC_CONFIG_FLAGS = (
    FlagSpec(
        "q_hi",
        "float",
        1200000.0,
        "weight of the squared excess above ν_hi, Q_hi.",
    ),
    FlagSpec(
        "q_lo",
        "float",
        1000000.0,
        "weight of the squared deficit below ν_lo, Q_lo.",
    ),
    FlagSpec(
        "r_u",
        "float",
        9000.0,
        "cost per m of irrigation, R_u (the objective uses u [mm] / 1000).",
    ),
    FlagSpec(
        "maxiter",
        "int",
        50,
        "L-BFGS-B iterations at most.",
    ),
    FlagSpec(
        "maxfun",
        "int",
        120,
        "objective evaluations at most.",
    ),
    FlagSpec(
        "ftol",
        "float",
        1e-07,
        "L-BFGS-B ftol on the objective scaled by its reference (see solve).",
    ),
    FlagSpec(
        "gtol",
        "float",
        1e-06,
        "L-BFGS-B gtol (projected gradient, scaled objective and variables).",
    ),
    FlagSpec(
        "warm_start",
        "str",
        "mid",
        "rule for days without a given warm start, one of WARM_START_RULES.",
    ),
    FlagSpec(
        "method",
        "str | None",
        None,
        "solve method, one of METHODS; None takes the model's preferred_method attribute "
        "where it has one, else DEFAULT_METHOD. maxiter, maxfun, ftol and gtol apply to "
        '"lbfgsb" only.',
    ),
    FlagSpec(
        "jacobian",
        "str",
        "fd",
        "SCP Jacobian rule, one of JACOBIAN_RULES.",
    ),
    FlagSpec(
        "fd_step_mm",
        "float | None",
        None,
        "SCP forward-difference step δ [mm]; None takes the model's fd_step_mm attribute "
        "where it is set, else DEFAULT_FD_STEP_MM.",
    ),
    FlagSpec(
        "scp_maxiter",
        "int",
        8,
        "SCP outer iterations (batched model calls after the first) at most.",
    ),
    FlagSpec(
        "scp_trust_fraction",
        "float",
        1.0,
        "initial SCP trust-region radius as a fraction of u_max − u_min.",
    ),
    FlagSpec(
        "scp_step_tol_mm",
        "float",
        0.01,
        "SCP step tolerance [mm].",
    ),
    FlagSpec(
        "scp_ftol",
        "float",
        1e-06,
        "SCP predicted-reduction tolerance, relative to J_ref.",
    ),
)

#: Flags of :class:`~scmarl.surrogate.model.SurrogateConfig`
#: (a light copy of ``dataclass_flag_specs(SurrogateConfig)``).
SURROGATE_CONFIG_FLAGS = (
    FlagSpec(
        "lookback",
        "int",
        5,
        "look-back window length L [days].",
    ),
    FlagSpec(
        "hidden",
        "int",
        400,
        "LSTM hidden units per layer.",
    ),
    FlagSpec(
        "layers",
        "int",
        2,
        "LSTM layers.",
    ),
    FlagSpec(
        "linear_skip",
        "bool",
        True,
        "add a linear map of the window's last (scaled) day to the LSTM's increment.",
    ),
    FlagSpec(
        "epochs",
        "int",
        3,
        "training epochs (passes over the training windows).",
    ),
    FlagSpec(
        "lr",
        "float",
        0.002,
        "initial Adam learning rate.",
    ),
    FlagSpec(
        "lr_final_fraction",
        "float",
        0.05,
        "final learning rate of the cosine schedule, relative to lr.",
    ),
    FlagSpec(
        "batch_size",
        "int",
        64,
        "mini-batch size (samples; each holds every zone).",
    ),
    FlagSpec(
        "unroll_days",
        "int",
        3,
        "days unrolled open loop in the training loss after the one-step epochs.",
    ),
    FlagSpec(
        "one_step_epochs",
        "int",
        1,
        "leading epochs trained with the one-step loss.",
    ),
    FlagSpec(
        "grad_clip",
        "float",
        1.0,
        "gradient-norm clipping threshold.",
    ),
    FlagSpec(
        "trajectories",
        "int",
        12,
        "random irrigation trajectories per training-role season.",
    ),
    FlagSpec(
        "eval_trajectories",
        "int",
        8,
        "random irrigation trajectories per held-out season.",
    ),
    FlagSpec(
        "steps_per_day",
        "int",
        48,
        "solver steps per day in the data generation.",
    ),
    FlagSpec(
        "data_start",
        "tuple[int, int]",
        (5, 15),
        "first simulated day (month, day) of each season.",
    ),
    FlagSpec(
        "data_end",
        "tuple[int, int]",
        (9, 4),
        "last simulated day (month, day) of each season, inclusive.",
    ),
    FlagSpec(
        "validation_years",
        "tuple[int, ...]",
        (2021,),
        "training-role seasons of these years form the validation set.",
    ),
    FlagSpec(
        "validation_stride",
        "int",
        7,
        "days between validation open-loop start days.",
    ),
    FlagSpec(
        "weather",
        "str",
        "auto",
        "one of WEATHER_SOURCES.",
    ),
    FlagSpec(
        "horizon",
        "int",
        14,
        "open-loop horizon of the metrics [days].",
    ),
    FlagSpec(
        "generated_seasons",
        "tuple[int, int, int]",
        (18, 2, 5),
        "(training, validation, held-out) generated seasons used when no weather data "
        "folder exists.",
    ),
    FlagSpec(
        "seed",
        "int",
        0,
        "seed of data generation, initialisation and mini-batch order.",
    ),
    FlagSpec(
        "device",
        "str",
        "cpu",
        "training device.",
    ),
    FlagSpec(
        "dtype",
        "str",
        "float32",
        'training dtype, "float32" or "float64".',
    ),
    FlagSpec(
        "progress",
        "bool",
        True,
        "show tqdm progress bars.",
    ),
)

#: Each copied flag list → ``module:Class`` of the dataclass it describes.
SPECS_FROM = {
    "SEASON_CONFIG_FLAGS": "scmarl.evaluation.season:SeasonConfig",
    "MPC_CONFIG_FLAGS": "scmarl.control.mpc:MPCConfig",
    "SURROGATE_CONFIG_FLAGS": "scmarl.surrogate.model:SurrogateConfig",
}
