"""State estimation for the season-long evaluation: sensor model and per-zone EKF (paper
Appendix B; docs/model.md)."""

from scmarl.estimation.ekf import OpenLoopEstimator, ZoneEKF, step_with_jacobian
from scmarl.estimation.sensor import SoilMoistureSensor
from scmarl.physics.root_zone import root_zone_moisture, theta_profile
from scmarl.settings.estimation import (
    DEFAULT_HEAD_CEILING,
    DEFAULT_HEAD_FLOOR,
    DEFAULT_SENSOR_NOISE_STD,
    PAPER_P0,
    PAPER_Q,
    PAPER_R,
    SCALED_P0,
    SCALED_Q,
    SCALED_R,
    SCALED_STATE_FACTOR,
    EKFConfig,
    SensorConfig,
)

__all__ = [
    "DEFAULT_HEAD_CEILING",
    "DEFAULT_HEAD_FLOOR",
    "DEFAULT_SENSOR_NOISE_STD",
    "PAPER_P0",
    "PAPER_Q",
    "PAPER_R",
    "SCALED_P0",
    "SCALED_Q",
    "SCALED_R",
    "SCALED_STATE_FACTOR",
    "EKFConfig",
    "OpenLoopEstimator",
    "SensorConfig",
    "SoilMoistureSensor",
    "ZoneEKF",
    "root_zone_moisture",
    "step_with_jacobian",
    "theta_profile",
]
