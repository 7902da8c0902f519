"""Settings of the irrigation environment (:class:`IrrigationEnvConfig`), without torch.

The environment is :class:`scmarl.envs.irrigation.IrrigationEnv`; the rewards these weights
enter are in :mod:`scmarl.envs.rewards` (paper §5.2; docs/env.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from scmarl.settings.checks import require_numbers
from scmarl.settings.solver import SolverConfig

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
        solver: numerical settings of the Richards solver.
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
        if self.reward_theta not in REWARD_THETA_CHOICES:
            raise ValueError(
                f"reward_theta must be one of {REWARD_THETA_CHOICES}, got {self.reward_theta!r}"
            )
        if self.zone_layout not in ZONE_LAYOUTS:
            raise ValueError(f"zone_layout must be one of {ZONE_LAYOUTS}, got {self.zone_layout!r}")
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
