"""Settings of the state estimation (:class:`EKFConfig`, :class:`SensorConfig`), without torch.

The filter is :class:`scmarl.estimation.ekf.ZoneEKF` and the sensor
:class:`scmarl.estimation.sensor.SoilMoistureSensor` (paper Appendix B and §6.1.2; why the
default covariances are the paper's scaled: docs/evaluation.md and the ``ekf`` module).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from scmarl.settings.checks import require_numbers
from scmarl.settings.solver import DEFAULT_H_CRIT

#: Sensor averaging depth [m] (paper §6.1.2: mean θ over the top 25 cm).
DEFAULT_SENSOR_DEPTH = 0.25
#: Sensor noise std on the observed top-25-cm mean θ [-] (paper §6.1.2).
DEFAULT_SENSOR_NOISE_STD = 0.0008
#: Paper Appendix B: initial state covariance P(0|0) = 15.9·I (units not printed).
PAPER_P0 = 15.9
#: Paper Appendix B: process-disturbance covariance Q = 0.05·I.
PAPER_Q = 0.05
#: Paper Appendix B: measurement-noise covariance R = 19.25.
PAPER_R = 19.25
#: Factor on the paper's P0 and Q in the scaled design (heads in m).
SCALED_STATE_FACTOR = 1.0e-2
#: Scaled P0 = 15.9e-2 m² (std 0.40 m: the head error of a 0.04 θ_RZ error near h = −1 m).
SCALED_P0 = PAPER_P0 * SCALED_STATE_FACTOR
#: Scaled Q = 5e-4 m²/day (std 0.022 m/day per node: the head error that a day of 10 % ET0 and
#: rain observation noise produces in the scheduler's model).
SCALED_Q = PAPER_Q * SCALED_STATE_FACTOR
#: Scaled R = the sensor's noise variance 0.0008² = 6.4e-7 [θ²] (paper §6.1.2).
SCALED_R = DEFAULT_SENSOR_NOISE_STD**2
#: Upper clipping bound of estimated heads [m] (no ponding in the model).
DEFAULT_HEAD_CEILING = 0.0
#: Lower clipping bound of estimated heads [m] (the solver's h_crit).
DEFAULT_HEAD_FLOOR = DEFAULT_H_CRIT


#: Largest sensor noise std accepted [-]: θ itself lies in [0, 1].
MAX_SENSOR_NOISE_STD = 1.0


@dataclass(frozen=True)
class SensorConfig:
    """Sensor settings.

    Attributes:
        depth: averaging depth [m] (nodes with depth ≤ this are averaged).
        noise_std: std of the additive Gaussian noise on the observation [-]; 0 switches it off.
    """

    depth: float = DEFAULT_SENSOR_DEPTH
    noise_std: float = DEFAULT_SENSOR_NOISE_STD

    def __post_init__(self) -> None:
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ValueError(
                f"SensorConfig.noise_std must be finite and >= 0, got {self.noise_std}"
            )
        if self.noise_std > MAX_SENSOR_NOISE_STD:
            raise ValueError(
                f"SensorConfig.noise_std must be at most {MAX_SENSOR_NOISE_STD} (θ lies in "
                f"[0, 1]: a larger noise measures nothing), got {self.noise_std}"
            )
        if not (math.isfinite(self.depth) and self.depth > 0):
            raise ValueError(f"SensorConfig.depth must be > 0 m, got {self.depth}")


@dataclass(frozen=True)
class EKFConfig:
    """EKF covariances (isotropic: X·I) and the clipping rule.

    Attributes:
        p0: initial state covariance per node [m²].
        q: process-disturbance covariance per node and day [m²].
        r: measurement-noise variance of the sensor observation [θ²].
        head_floor: lower clipping bound of the estimate [m].
        head_ceiling: upper clipping bound of the estimate [m].

    Examples:
        >>> EKFConfig.paper().r, EKFConfig().r == EKFConfig.scaled().r
        (19.25, True)
    """

    p0: float = SCALED_P0
    q: float = SCALED_Q
    r: float = SCALED_R
    head_floor: float = DEFAULT_HEAD_FLOOR
    head_ceiling: float = DEFAULT_HEAD_CEILING

    def __post_init__(self) -> None:
        require_numbers(self, ("p0", "q", "r"), strict=True)
        if not self.head_floor < self.head_ceiling <= 0:
            raise ValueError(
                f"EKFConfig needs head_floor < head_ceiling <= 0; got "
                f"{self.head_floor}, {self.head_ceiling}"
            )

    @classmethod
    def paper(cls, **kw) -> EKFConfig:
        """The paper's printed values P0 = 15.9, Q = 0.05, R = 19.25."""
        return cls(p0=PAPER_P0, q=PAPER_Q, r=PAPER_R, **kw)

    @classmethod
    def scaled(cls, **kw) -> EKFConfig:
        """:data:`SCALED_P0`, :data:`SCALED_Q`, :data:`SCALED_R` (the default)."""
        return replace(cls(), **kw)
