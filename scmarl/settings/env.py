"""Settings of the irrigation environment (:class:`IrrigationEnvConfig`), without torch.

The environment is :class:`scmarl.envs.irrigation.IrrigationEnv`; the rewards these weights
enter are in :mod:`scmarl.envs.rewards` (paper §5.2; docs/env.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field

from scmarl.settings.checks import require_integers, require_numbers
from scmarl.settings.estimation import EKFConfig, SensorConfig
from scmarl.settings.season import DEFAULT_INITIAL_HEAD_FACTOR
from scmarl.settings.solver import MAX_HEAD_NOISE_STD, SolverConfig
from scmarl.settings.weather import ForecastNoise

#: Weight of the band reward above the band, Q_hi (paper §5.2).
DEFAULT_Q_HI = 1.2e6
#: Weight of the band reward below the band, Q_lo (paper §5.2).
DEFAULT_Q_LO = 1.0e6
#: Fixed cost of an irrigation event, R_c (paper §5.2).
DEFAULT_R_C = 1000.0
#: Cost per m/day of prescribed irrigation, R_u (paper §5.2).
DEFAULT_R_U = 9000.0
#: Local agents' reward weights α_la, β_la (paper §5.2).
DEFAULT_ALPHA_LA, DEFAULT_BETA_LA = 1.0, 1.0
#: Coordinator's reward weights α_ca, β_ca (paper §5.2).
DEFAULT_ALPHA_CA, DEFAULT_BETA_CA = 0.1, 1.0
#: The zone layouts: one group per zone (``"groups"``) or one group with an agent dimension
#: (``"stacked"``); the env's ``ZONE_LAYOUTS``.
ZONE_LAYOUTS = ("groups", "stacked")
#: Episode length [days] (paper §5.2: time horizon 30).
DEFAULT_EPISODE_DAYS = 30
#: Process noise std on the heads per node per day [m] (paper §5.1: ω, 0.0002).
DEFAULT_PROCESS_NOISE_STD = 0.0002
#: Output noise std on the observed θ per node per day (paper §5.1: v, 0.0005).
DEFAULT_OUTPUT_NOISE_STD = 0.0005
#: Relative std of the per-zone initial-head perturbation h0·exp(σε) (0: the Field's heads).
DEFAULT_INITIAL_HEAD_RELATIVE_STD = 0.0
#: Tolerance on the zone amounts [m/day]: values up to this far outside [0, u_max] are clamped
#: silently (float32 round-off of a squashed policy), anything further is an error.
DEFAULT_ACTION_TOLERANCE = 1e-6
#: Default group names.
DEFAULT_COORDINATOR_GROUP = "coordinator"
DEFAULT_ZONE_GROUP_PREFIX = "zone_"
#: The default zone layout (one group per zone, the paper's field of 3 zones).
DEFAULT_ZONE_LAYOUT = "groups"
#: Default name of the one zone group of the ``"stacked"`` layout.
DEFAULT_STACKED_ZONE_GROUP = "zones"
#: Which successor θ_RZ the rewards use: ``"observed"`` (with output noise, paper) or ``"true"``.
REWARD_THETA_CHOICES = ("observed", "true")
#: Days of weather forecast every agent observes after today's weather (0: none, the paper).
DEFAULT_FORECAST_DAYS = 0
#: What the coordinator sees of the soil: every zone's whole θ profile (``"profile"``, the
#: paper) or one root-zone mean θ_RZ per zone (``"root_zone"``, the paper's conclusion).
COORDINATOR_INPUTS = ("profile", "root_zone")
#: The paper's coordinator inputs.
DEFAULT_COORDINATOR_INPUTS = "profile"
#: What the agents see of the soil: the true state's θ profile with output noise (``"state"``,
#: the paper) or the estimate of an EKF fed by the top-25-cm sensor (``"belief"``, the paper's
#: conclusion: the POMDP with the EKF's estimate as the belief state).
OBSERVATIONS = ("state", "belief")
#: The paper's observation.
DEFAULT_OBSERVATION = "state"


@dataclass(frozen=True)
class IrrigationEnvConfig:
    """Settings of :class:`~scmarl.envs.irrigation.IrrigationEnv` (defaults: the paper's, see
    docs/model.md).

    Attributes:
        episode_days: days per episode; the episode is truncated after them.
        q_hi: weight Q_hi of the band reward above ν_hi.
        q_lo: weight Q_lo of the band reward below ν_lo.
        r_c: fixed cost R_c of an irrigation decision c = 1.
        r_u: cost R_u per m/day of a zone's prescribed amount a_i.
        alpha_la: weight α_la of a zone's band reward in its reward.
        beta_la: weight β_la of a zone's amount cost in its reward.
        alpha_ca: weight α_ca of the summed band rewards in the coordinator's reward.
        beta_ca: weight β_ca of the decision cost in the coordinator's reward.
        process_noise_std: std of the head noise ω added each day [m]; 0 switches it off.
        output_noise_std: std of the θ observation noise v; 0 switches it off.
        observe_true_weather: if true the agents see the true ET0/Kc/rain instead of the weather
            source's noisy observations.
        initial_head_relative_std: per-zone multiplicative perturbation of the Field's initial
            heads, h0·exp(σε) with ε ~ N(0, 1) per field and zone; 0 keeps the Field's heads.
        random_start: if the weather source returns more days than an episode needs, start at a
            random day of the window (else at its first day).
        reward_theta: ``"observed"`` (θ_RZ of y⁺ with output noise, paper) or ``"true"``.
        clip_actions: clamp out-of-range zone amounts into [0, u_max] instead of raising.
        action_tolerance: amounts this far outside [0, u_max] are clamped even when
            ``clip_actions`` is false [m/day].
        coordinator_group: name of the coordinator's group.
        zone_groups: names of the zone groups of the ``"groups"`` layout (default
            ``zone_1 … zone_M``); must stay ``None`` with the ``"stacked"`` layout.
        zone_layout: ``"groups"`` (one group per zone) or ``"stacked"`` (one group of M agents);
            see the module docstring.
        stacked_group: name of the one zone group of the ``"stacked"`` layout.
        forecast_days: K, the days of forecast ET0, Kc and rain every agent observes after
            today's weather (days t+1 … t+K; 0, the default, is the paper's observation). Days
            beyond the weather window repeat the forecast of its last day (docs/env.md,
            Forecast).
        forecast_noise: the forecast's noise in training, the evaluation's per-lead model
            (:class:`~scmarl.settings.weather.ForecastNoise`: the forecast of day t+j is the
            lead-j value of a forecast issued on day t, std (j + 1)·σ); ``None`` gives the true
            weather. A mapping of its fields is accepted (a JSON config).
        coordinator_inputs: ``"profile"`` (every zone's θ profile, the paper) or
            ``"root_zone"`` (one θ_RZ per zone: M values instead of M·N).
        observation: ``"state"`` (the true profile plus output noise, the paper) or
            ``"belief"`` (the profile of an EKF estimate updated each day with the top-25-cm
            sensor reading of the true state, as in the evaluation's season; docs/env.md,
            Belief-state observations). The rewards and the physics do not change.
        belief_ekf: the belief filter's covariances and clipping (default: the evaluation's
            :class:`~scmarl.settings.estimation.EKFConfig`); a mapping of its fields is accepted.
        belief_sensor: the belief filter's sensor, depth and noise (default: the evaluation's
            :class:`~scmarl.settings.estimation.SensorConfig`, 0.25 m, σ = 0.0008); a mapping
            of its fields is accepted.
        belief_initial_head_factor: the filter's initial estimate is this factor × the
            episode's true initial heads (the evaluation's ``"scaled"`` rule, 1.05).
        solver: numerical settings of the Richards solver.

    Examples:
        >>> cfg = IrrigationEnvConfig(forecast_days=3, coordinator_inputs="root_zone")
        >>> cfg.forecast_days, cfg.forecast_noise.rain_std_per_lead_mm > 0
        (3, True)
        >>> noise = IrrigationEnvConfig(forecast_noise={"rain_std_per_lead_mm": 0.0}).forecast_noise
        >>> type(noise).__name__, noise.rain_std_per_lead_mm
        ('ForecastNoise', 0.0)
        >>> cfg = IrrigationEnvConfig(observation="belief", belief_sensor={"noise_std": 0.001})
        >>> cfg.belief_sensor.noise_std, cfg.belief_sensor.depth, cfg.belief_ekf.r == 0.0008**2
        (0.001, 0.25, True)
    """

    episode_days: int = DEFAULT_EPISODE_DAYS
    q_hi: float = DEFAULT_Q_HI
    q_lo: float = DEFAULT_Q_LO
    r_c: float = DEFAULT_R_C
    r_u: float = DEFAULT_R_U
    alpha_la: float = DEFAULT_ALPHA_LA
    beta_la: float = DEFAULT_BETA_LA
    alpha_ca: float = DEFAULT_ALPHA_CA
    beta_ca: float = DEFAULT_BETA_CA
    process_noise_std: float = DEFAULT_PROCESS_NOISE_STD
    output_noise_std: float = DEFAULT_OUTPUT_NOISE_STD
    observe_true_weather: bool = False
    initial_head_relative_std: float = DEFAULT_INITIAL_HEAD_RELATIVE_STD
    random_start: bool = True
    reward_theta: str = "observed"
    clip_actions: bool = False
    action_tolerance: float = DEFAULT_ACTION_TOLERANCE
    coordinator_group: str = DEFAULT_COORDINATOR_GROUP
    zone_groups: tuple[str, ...] | None = None
    zone_layout: str = DEFAULT_ZONE_LAYOUT
    stacked_group: str = DEFAULT_STACKED_ZONE_GROUP
    forecast_days: int = DEFAULT_FORECAST_DAYS
    forecast_noise: ForecastNoise | None = field(default_factory=ForecastNoise)
    coordinator_inputs: str = DEFAULT_COORDINATOR_INPUTS
    observation: str = DEFAULT_OBSERVATION
    belief_ekf: EKFConfig = field(default_factory=EKFConfig)
    belief_sensor: SensorConfig = field(default_factory=SensorConfig)
    belief_initial_head_factor: float = DEFAULT_INITIAL_HEAD_FACTOR
    solver: SolverConfig = field(default_factory=SolverConfig)

    def __post_init__(self) -> None:
        if int(self.episode_days) != self.episode_days or self.episode_days < 1:
            raise ValueError(f"episode_days must be a positive integer, got {self.episode_days}")
        require_numbers(
            self,
            (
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
                "initial_head_relative_std",
                "action_tolerance",
            ),
        )
        why = "the solver's range of heads, docs/reliability.md"
        require_numbers(self, ("process_noise_std",), high=MAX_HEAD_NOISE_STD, why=why)
        require_numbers(self, ("output_noise_std",), high=1.0, why="θ lies in [0, 1]")
        if self.reward_theta not in REWARD_THETA_CHOICES:
            raise ValueError(
                f"reward_theta must be one of {REWARD_THETA_CHOICES}, got {self.reward_theta!r}"
            )
        if self.zone_layout not in ZONE_LAYOUTS:
            raise ValueError(f"zone_layout must be one of {ZONE_LAYOUTS}, got {self.zone_layout!r}")
        if isinstance(self.forecast_days, bool):
            raise ValueError(f"forecast_days must be an integer >= 0, got {self.forecast_days!r}")
        require_integers(self, ("forecast_days",), low=0)
        if isinstance(self.forecast_noise, Mapping):
            object.__setattr__(self, "forecast_noise", ForecastNoise(**self.forecast_noise))
        if self.forecast_noise is not None and not isinstance(self.forecast_noise, ForecastNoise):
            raise ValueError(
                "forecast_noise must be a ForecastNoise, a mapping of its fields or None, got "
                f"{self.forecast_noise!r}"
            )
        if self.coordinator_inputs not in COORDINATOR_INPUTS:
            raise ValueError(
                f"coordinator_inputs must be one of {COORDINATOR_INPUTS}, got "
                f"{self.coordinator_inputs!r}"
            )
        if self.observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got {self.observation!r}")
        for name, cls in (("belief_ekf", EKFConfig), ("belief_sensor", SensorConfig)):
            value = getattr(self, name)
            if isinstance(value, Mapping):  # a JSON config (TrainConfig.env_kwargs)
                value = cls(**value)
                object.__setattr__(self, name, value)
            if not isinstance(value, cls):
                raise ValueError(
                    f"{name} must be a {cls.__name__} or a mapping of its fields, got {value!r}"
                )
        require_numbers(self, ("belief_initial_head_factor",), strict=True)
        if self.zone_groups is not None:
            if self.zone_layout == "stacked":
                raise ValueError(
                    "zone_groups names the per-zone groups of the 'groups' layout; with "
                    "zone_layout='stacked' name the one zone group with stacked_group"
                )
            object.__setattr__(self, "zone_groups", tuple(self.zone_groups))
            names = (self.coordinator_group, *self.zone_groups)
            if len(set(names)) != len(names) or not all(isinstance(n, str) and n for n in names):
                raise ValueError(f"group names must be distinct non-empty strings, got {names}")
        if self.zone_layout == "stacked":
            names = (self.coordinator_group, self.stacked_group)
            if len(set(names)) != len(names) or not all(isinstance(n, str) and n for n in names):
                raise ValueError(f"group names must be distinct non-empty strings, got {names}")

    def zone_group_names(self, n_zones: int) -> tuple[str, ...]:
        """The zone group names for a field of ``n_zones`` zones (one name when stacked)."""
        if self.zone_layout == "stacked":
            return (self.stacked_group,)
        return self.zone_agent_names(n_zones)

    def zone_agent_names(self, n_zones: int) -> tuple[str, ...]:
        """One name per zone: the groups of the ``"groups"`` layout, the agents of ``"stacked"``.

        Examples:
            >>> IrrigationEnvConfig(zone_layout="stacked").zone_agent_names(2)
            ('zone_1', 'zone_2')
            >>> IrrigationEnvConfig(zone_layout="stacked").zone_group_names(2)
            ('zones',)
        """
        if self.zone_groups is None:
            names = tuple(f"{DEFAULT_ZONE_GROUP_PREFIX}{i + 1}" for i in range(n_zones))
            if self.coordinator_group in names:
                raise ValueError(f"coordinator_group {self.coordinator_group!r} clashes")
            return names
        if len(self.zone_groups) != n_zones:
            raise ValueError(
                f"zone_groups has {len(self.zone_groups)} names but the field has {n_zones} zones"
            )
        return self.zone_groups


#: Field names of :class:`IrrigationEnvConfig` (what ``TrainConfig.env_kwargs`` may set).
ENV_CONFIG_FIELDS = tuple(f.name for f in dataclasses.fields(IrrigationEnvConfig))
