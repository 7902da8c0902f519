"""Growing-degree days, Kc(g) and the rooting/canopy schedules."""

from datetime import date, timedelta

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from scmarl.crop.kc import (
    GDD_BASE_TEMPERATURE_C,
    GDD_CAP_TEMPERATURE_C,
    KC_MAX,
    KC_MIN,
    SOFT_SPRING_WHEAT,
    KcPolynomial,
    crop_coefficient,
    cumulative_gdd,
    daily_gdd,
    gdd_start_index,
    series_kc,
)
from scmarl.settings.crop import CropSchedule, SeasonalRamp, day_of_year
from scmarl.weather.series import WeatherSeries

F64 = torch.float64


def poly(g):
    return -0.0207 + 0.00266 * g + 4.7e-8 * g**2 - 2.0e-9 * g**3 + 2.70e-13 * g**4


def test_constants():
    assert (GDD_BASE_TEMPERATURE_C, GDD_CAP_TEMPERATURE_C, KC_MIN, KC_MAX) == (5.0, 25.0, 0.2, 1.25)


@pytest.mark.parametrize("g", [100.0, 250.0, 400.0, 550.0, 900.0, 1100.0])
def test_kc_matches_polynomial_inside_the_clips(g):
    assert KC_MIN < poly(g) < KC_MAX
    kc = SOFT_SPRING_WHEAT(torch.tensor([g], dtype=torch.float64))
    assert float(kc[0]) == pytest.approx(poly(g), rel=1e-12)


@pytest.mark.parametrize(
    ("g", "clip"), [(0.0, KC_MIN), (40.0, KC_MIN), (1400.0, KC_MIN), (3000.0, KC_MIN)]
)
def test_kc_lower_clip(g, clip):
    assert poly(g) < KC_MIN
    assert float(SOFT_SPRING_WHEAT(torch.tensor(g, dtype=F64))) == clip


def test_kc_upper_clip():
    # soft spring wheat peaks at 1.245 (g ~ 723), just under the 1.25 clip: unclipped there
    assert float(SOFT_SPRING_WHEAT(torch.tensor(723.0, dtype=F64))) == pytest.approx(poly(723.0))
    assert poly(723.0) < KC_MAX
    steep = KcPolynomial((0.0, 0.01), name="steep")  # default clips [0.20, 1.25]
    assert steep(torch.tensor([10.0, 50.0, 200.0], dtype=F64)).tolist() == pytest.approx(
        [KC_MIN, 0.5, KC_MAX]
    )


def test_kc_rejects_bad_g_and_custom_polynomial():
    with pytest.raises(ValueError):
        SOFT_SPRING_WHEAT(torch.tensor([-1.0]))
    with pytest.raises(ValueError):
        SOFT_SPRING_WHEAT(torch.tensor([float("nan")]))
    linear = KcPolynomial((0.1, 0.001), kc_min=0.3, kc_max=1.0, name="test crop")
    assert linear(
        torch.tensor([0.0, 500.0, 2000.0], dtype=torch.float64)
    ).tolist() == pytest.approx([0.3, 0.6, 1.0])


def test_daily_gdd_base_and_cap():
    t = torch.tensor([-5.0, 4.0, 5.0, 10.0, 25.0, 32.0], dtype=torch.float64)
    assert daily_gdd(t).tolist() == [0.0, 0.0, 0.0, 5.0, 20.0, 20.0]
    assert daily_gdd(t, cap_c=None)[-1] == 27.0


def test_cumulative_gdd_start_and_batch():
    t = torch.tensor([[10.0, 10.0, 10.0, 10.0], [30.0, 0.0, 6.0, 6.0]], dtype=torch.float64)
    g = cumulative_gdd(t, start_index=torch.tensor([2, 0]))
    assert g.tolist() == [[0.0, 0.0, 5.0, 10.0], [20.0, 20.0, 21.0, 22.0]]
    dates = [date(2022, 4, 29) + timedelta(days=i) for i in range(5)]
    assert gdd_start_index(dates) == 2
    assert gdd_start_index(dates[3:]) == 0


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-40.0, 45.0, allow_nan=False), min_size=1, max_size=160), st.integers(0, 170)
)
def test_gdd_never_decreases_and_kc_stays_clipped(temps, start):
    t = torch.tensor(temps, dtype=torch.float64)
    g = cumulative_gdd(t, start_index=start)
    assert (g[1:] >= g[:-1]).all()
    assert (g >= 0).all()
    assert float(g[-1]) <= (GDD_CAP_TEMPERATURE_C - GDD_BASE_TEMPERATURE_C) * len(temps)
    kc = crop_coefficient(t, start_index=start)
    assert ((kc >= KC_MIN) & (kc <= KC_MAX)).all()


def test_series_kc_accumulates_from_first_of_may():
    s = WeatherSeries.from_arrays(date(2022, 4, 30), [20.0, 15.0, 15.0], [0, 0, 0], [3, 3, 3])
    kc = series_kc(s)
    expected_g = [0.0, 10.0, 20.0]
    assert kc.tolist() == pytest.approx([max(KC_MIN, poly(g)) for g in expected_g])


def test_schedules_constant_defaults_and_ramp():
    s = CropSchedule()
    doy = torch.tensor([121, 200, 273])
    assert s.rooting_depth(doy).tolist() == [0.5] * 3
    assert s.canopy(doy).tolist() == [1.0] * 3
    r = SeasonalRamp.between_dates((5, 1), 0.2, (5, 11), 0.7)
    v = r(torch.tensor([100, day_of_year(5, 1), day_of_year(5, 6), day_of_year(5, 11), 300]))
    assert v.tolist() == pytest.approx([0.2, 0.2, 0.45, 0.7, 0.7])
    step = SeasonalRamp(0.0, 1.0, 150, 150)
    assert step(torch.tensor([149, 150])).tolist() == [0.0, 1.0]
    with pytest.raises(ValueError):
        CropSchedule(rooting_depth_m=SeasonalRamp.constant(0.0))
    with pytest.raises(ValueError):
        CropSchedule(canopy_fraction=SeasonalRamp.constant(1.5))
    with pytest.raises(ValueError):
        SeasonalRamp(0.0, 1.0, 200, 100)
