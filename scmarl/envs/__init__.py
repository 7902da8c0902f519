"""TorchRL environments: the multi-group irrigation environment, its transforms and the
Gymnasium view (registered as ``scmarl/Irrigation-v0`` on import). The PettingZoo view is
``scmarl.envs.pettingzoo_view`` (imported on its own: PettingZoo is an optional dependency)."""

from scmarl.envs.group_reset import RESET_KEY, GroupResetMixin
from scmarl.envs.gym_view import (
    ACTION_LAYOUTS,
    GYM_ENV_ID,
    IRRIGATE_THRESHOLD,
    IrrigationGymEnv,
    observation_box,
    register_gym_env,
)
from scmarl.envs.irrigation import (
    BALANCE_KEYS,
    DIAGNOSTICS_KEY,
    STATE_KEY,
    STATE_KEYS,
    IrrigationEnv,
)
from scmarl.envs.layout import ZoneLayout
from scmarl.envs.transforms import (
    AUGMENTED_KEY,
    DecisionAugmentation,
    ScalingBounds,
    augment_next_state,
    make_observation_scaling,
    observation_bounds,
)
from scmarl.envs.weather_source import FixedWeatherSource, WeatherSource
from scmarl.settings.env import DEFAULT_STACKED_ZONE_GROUP, ZONE_LAYOUTS, IrrigationEnvConfig

register_gym_env()

__all__ = [
    "ACTION_LAYOUTS",
    "AUGMENTED_KEY",
    "BALANCE_KEYS",
    "DEFAULT_STACKED_ZONE_GROUP",
    "DIAGNOSTICS_KEY",
    "IRRIGATE_THRESHOLD",
    "RESET_KEY",
    "GroupResetMixin",
    "ZoneLayout",
    "STATE_KEY",
    "STATE_KEYS",
    "ZONE_LAYOUTS",
    "GYM_ENV_ID",
    "DecisionAugmentation",
    "FixedWeatherSource",
    "IrrigationEnv",
    "IrrigationEnvConfig",
    "IrrigationGymEnv",
    "ScalingBounds",
    "WeatherSource",
    "augment_next_state",
    "make_observation_scaling",
    "observation_box",
    "observation_bounds",
    "register_gym_env",
]
