"""Lead-dependent forecast noise."""

import pytest
import torch

from scmarl.settings.weather import FORECAST_ET0_STD_PER_LEAD_MM, FORECAST_RAIN_STD_PER_LEAD_MM
from scmarl.weather.forecast import ForecastNoise, forecast_weather

N = 20_000
H = 14


def truth(rain_mm=10.0, et0_mm=5.0, n_days=30):
    return (
        torch.full((N, n_days), rain_mm, dtype=torch.float64),
        torch.full((N, n_days), et0_mm, dtype=torch.float64),
    )


def test_et0_std_unit_conversion():
    assert FORECAST_ET0_STD_PER_LEAD_MM == pytest.approx(0.02e-9 * 86400 * 1000)
    assert FORECAST_ET0_STD_PER_LEAD_MM == pytest.approx(1.728e-3)


def test_noise_std_grows_linearly_with_lead():
    rain, et0 = truth()
    kc = torch.full_like(rain, 1.0)
    noise = ForecastNoise(et0_std_per_lead_mm=0.05, kc_std_per_lead=0.01)
    f = forecast_weather(
        rain, et0, 3, H, kc=kc, noise=noise, generator=torch.Generator().manual_seed(0)
    )
    lead = torch.arange(1, H + 1, dtype=torch.float64)
    assert torch.allclose((f.et0_mm - 5.0).std(0), 0.05 * lead, rtol=0.05)
    assert torch.allclose(
        (f.rain_mm - 10.0).std(0), FORECAST_RAIN_STD_PER_LEAD_MM * lead, rtol=0.05
    )
    assert torch.allclose((f.kc - 1.0).std(0), 0.01 * lead, rtol=0.05)
    assert torch.allclose((f.et0_mm - 5.0).mean(0), torch.zeros(H, dtype=torch.float64), atol=0.02)
    d = forecast_weather(rain, et0, 0, H, generator=torch.Generator().manual_seed(0))
    assert torch.allclose((d.et0_mm - 5.0).std(0), FORECAST_ET0_STD_PER_LEAD_MM * lead, rtol=0.05)


def test_rain_rules_dry_days_abs_and_threshold():
    rain = torch.zeros(N, H, dtype=torch.float64)
    rain[:, ::2] = 0.6
    f = forecast_weather(
        rain, torch.ones_like(rain), 0, H, generator=torch.Generator().manual_seed(1)
    )
    assert (f.rain_mm[:, 1::2] == 0).all()  # dry days stay dry
    assert (f.rain_mm >= 0).all()
    nonzero = f.rain_mm[f.rain_mm > 0]
    assert (nonzero >= 0.5).all()
    assert (f.rain_mm[:, ::2] == 0).any()  # some 0.6 mm days fall under 0.5 mm


def test_same_seed_same_forecast_and_bounds():
    rain, et0 = truth(n_days=20)
    a = forecast_weather(rain[:4], et0[:4], 2, 5, generator=torch.Generator().manual_seed(9))
    b = forecast_weather(rain[:4], et0[:4], 2, 5, generator=torch.Generator().manual_seed(9))
    c = forecast_weather(rain[:4], et0[:4], 2, 5, generator=torch.Generator().manual_seed(10))
    assert torch.equal(a.rain_mm, b.rain_mm) and torch.equal(a.et0_mm, b.et0_mm)
    assert not torch.equal(a.rain_mm, c.rain_mm)
    assert a.kc is None and a.tavg_c is None and a.rain_mm.shape == (4, 5)
    with pytest.raises(ValueError, match="outside the series"):
        forecast_weather(rain[:1], et0[:1], 10, 14)
    with pytest.raises(ValueError):
        ForecastNoise(rain_std_per_lead_mm=-1.0)
