"""Every settings dataclass of scmarl and the defaults it is built from, importable without torch.

One home per setting: the modules that compute (the solver, the EKF, the season runner, the
MPC, the surrogate, the environment) import their settings from here, and ``scmarl --help``
builds its flags from these very classes (:func:`scmarl.flags.dataclass_flag_specs`), so a
default is written once. Nothing under ``scmarl.settings`` imports torch, numpy or torchrl
(``tests/test_cli_light.py`` checks it); methods that need torch import it when called.

==========================  =================================================================
module                      settings
==========================  =================================================================
:mod:`.solver`              :class:`SolverConfig` (time stepping, Newton iteration)
:mod:`.estimation`          :class:`EKFConfig`, :class:`SensorConfig`
:mod:`.weather`             :class:`ObservationNoise`, :class:`ForecastNoise`
:mod:`.crop`                :class:`CropSchedule`, :class:`SeasonalRamp`
:mod:`.season`              :class:`SeasonConfig`, :class:`ActualFieldConfig`
:mod:`.env`                 :class:`IrrigationEnvConfig` and the reward weights
:mod:`.agents`              the networks' sizes
:mod:`.control`             :class:`MPCConfig`, :class:`HorizonMPCConfig`
:mod:`.surrogate`           :class:`SurrogateConfig`
:mod:`.oracle`              :class:`OracleConfig` (the oracle's season search)
:mod:`.compare`             the defaults of a comparison of schedulers
:mod:`.checks`              the field checks the classes share
:mod:`.alignment`           the alignment evaluation's defaults
==========================  =================================================================

Examples:
    >>> from scmarl.settings import SeasonConfig
    >>> SeasonConfig().ekf.r, SeasonConfig(n_days=3).solver.time_stepping
    (6.4e-07, 'adaptive')
"""

from scmarl.settings.control import HorizonMPCConfig, MPCConfig
from scmarl.settings.crop import CropSchedule, SeasonalRamp
from scmarl.settings.env import IrrigationEnvConfig
from scmarl.settings.estimation import EKFConfig, SensorConfig
from scmarl.settings.oracle import OracleConfig
from scmarl.settings.season import ActualFieldConfig, SeasonConfig
from scmarl.settings.solver import SolverConfig
from scmarl.settings.surrogate import SurrogateConfig
from scmarl.settings.weather import ForecastNoise, ObservationNoise

__all__ = [
    "ActualFieldConfig",
    "CropSchedule",
    "EKFConfig",
    "ForecastNoise",
    "HorizonMPCConfig",
    "IrrigationEnvConfig",
    "MPCConfig",
    "ObservationNoise",
    "OracleConfig",
    "SeasonConfig",
    "SeasonalRamp",
    "SensorConfig",
    "SolverConfig",
    "SurrogateConfig",
]
