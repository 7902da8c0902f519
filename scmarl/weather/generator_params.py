"""The parameters of the stochastic weather generator (:class:`WeatherGeneratorParams`).

A module of its own so that :mod:`scmarl.weather.generator` and the fitted defaults in
:mod:`scmarl.weather.lethbridge_generator_params` can both import it without a cycle.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

#: Rain at or above this is a wet day [mm] (also the statistic of the data README checks).
WET_DAY_THRESHOLD_MM = 1.0


@dataclass(frozen=True)
class WeatherGeneratorParams:
    """Parameters of :class:`WeatherGenerator` (per-month tuples follow ``months``).

    Attributes:
        months: calendar months covered, in order.
        p_wet_after_dry: P(wet today | dry yesterday), per month.
        p_wet_after_wet: P(wet today | wet yesterday), per month.
        rain_gamma_shape: gamma shape of (amount − threshold) on wet days, per month.
        rain_gamma_scale_mm: gamma scale [mm], per month.
        temperature_mean_coeffs: (a0, a1, b1, a2, b2, ...) of the seasonal curve [°C].
        temperature_wet_offset_c: δ_wet, shift of T on wet days [°C].
        temperature_ar1: φ of the AR(1) anomaly.
        temperature_noise_std_c: innovation σ of the AR(1) anomaly [°C].
        et0_coeffs: (c0, c_wet, c_T, c_cos, c_sin) of the ET0 regression [mm/day, per °C].
        et0_noise_std_dry_mm: residual σ of ET0 on dry days [mm/day].
        et0_noise_std_wet_mm: residual σ of ET0 on wet days [mm/day].
        wet_threshold_mm: wet-day threshold [mm].
        n_seasons_fitted: number of seasons the fit used (provenance).
        fitted_on: description of the fitting data (provenance).
    """

    months: tuple[int, ...]
    p_wet_after_dry: tuple[float, ...]
    p_wet_after_wet: tuple[float, ...]
    rain_gamma_shape: tuple[float, ...]
    rain_gamma_scale_mm: tuple[float, ...]
    temperature_mean_coeffs: tuple[float, ...]
    temperature_wet_offset_c: float
    temperature_ar1: float
    temperature_noise_std_c: float
    et0_coeffs: tuple[float, float, float, float, float]
    et0_noise_std_dry_mm: float
    et0_noise_std_wet_mm: float
    wet_threshold_mm: float = WET_DAY_THRESHOLD_MM
    n_seasons_fitted: int = 0
    fitted_on: str = ""

    def __post_init__(self) -> None:
        m = len(self.months)
        for name in (
            "p_wet_after_dry",
            "p_wet_after_wet",
            "rain_gamma_shape",
            "rain_gamma_scale_mm",
        ):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != m:
                raise ValueError(f"{name} needs one value per month ({m}), got {len(v)}")
            object.__setattr__(self, name, v)
        if not all(0.0 < p < 1.0 for p in self.p_wet_after_dry + self.p_wet_after_wet):
            raise ValueError("transition probabilities must lie in (0, 1)")
        if not all(x > 0 for x in self.rain_gamma_shape + self.rain_gamma_scale_mm):
            raise ValueError("gamma shape and scale must be > 0")
        if len(self.temperature_mean_coeffs) % 2 != 1:
            raise ValueError("temperature_mean_coeffs must be (a0, a1, b1, ..., ak, bk)")
        if len(self.et0_coeffs) != 5:
            raise ValueError("et0_coeffs must be (c0, c_wet, c_T, c_cos, c_sin)")
        if not -1.0 < self.temperature_ar1 < 1.0:
            raise ValueError("temperature_ar1 must lie in (-1, 1)")
        for name in ("temperature_noise_std_c", "et0_noise_std_dry_mm", "et0_noise_std_wet_mm"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0")

    def to_source(self, name: str = "LETHBRIDGE_GENERATOR_PARAMS", digits: int = 6) -> str:
        """Python source constructing these parameters (numbers to ``digits`` significant)."""

        def fmt(v):
            if isinstance(v, tuple):
                return "(" + ", ".join(fmt(x) for x in v) + ("," if len(v) == 1 else "") + ")"
            if isinstance(v, float):
                return f"{float(f'{v:.{digits}g}')!r}"
            return repr(v)

        body = "".join(f"    {f.name}={fmt(getattr(self, f.name))},\n" for f in fields(self))
        return f"{name} = WeatherGeneratorParams(\n{body})\n"
