"""Season metrics against hand computation (docs/evaluation.md)."""

from __future__ import annotations

import math
from datetime import date, timedelta

import numpy as np
import pytest

from scmarl.evaluation.metrics import band_counts, season_metrics, summarize
from scmarl.evaluation.season import SeasonResult
from scmarl.field import Field, Zone


def _field() -> Field:
    f = Field.lethbridge()
    z = f.zones
    # unequal areas so that the sum-over-zones and the area-weighted conventions differ
    zones = (
        Zone(z[0].name, z[0].soil, z[0].nu_lo, z[0].nu_hi, z[0].theta_wp, area=1.0),
        Zone(z[1].name, z[1].soil, z[1].nu_lo, z[1].nu_hi, z[1].theta_wp, area=1.0),
        Zone(z[2].name, z[2].soil, z[2].nu_lo, z[2].nu_hi, z[2].theta_wp, area=2.0),
    )
    return f.with_zones(zones)


def _season() -> SeasonResult:
    f = _field()
    dates = tuple(date(2022, 5, 15) + timedelta(days=i) for i in range(4))
    # bands: MZ1/MZ2 [0.20, 0.28], MZ3 [0.23, 0.30]; θ_wp 0.12 / 0.16
    th = np.array(
        [
            [0.24, 0.16, 0.25],  # MZ2 below (ρ = (0.16 − 0.12)/(0.20 − 0.12) = 0.5)
            [0.24, 0.18, 0.25],  # MZ2 below (ρ = 0.75)
            [0.24, 0.24, 0.25],
            [0.24, 0.24, 0.31],  # MZ3 above
        ]
    )
    est = th + np.array([[0.01, -0.01, 0.0]] * 4)
    irr = np.zeros((4, 3))
    irr[1] = [0.0, 30.0, 10.0]
    irr[3] = [20.0, 0.0, 0.0]
    bal = {
        "runoff": np.array([[0.0, 1.0, 0.0]] * 4),
        "drainage": np.full((4, 3), 0.5),
    }
    return SeasonResult(
        "hand",
        f,
        dates,
        irr.sum(1) > 0,
        irr,
        th,
        est,
        rain_mm=np.array([0.0, 3.0, 0.0, 1.0]),
        et0_mm=np.full(4, 5.0),
        kc=np.ones(4),
        balance=bal,
    )


def test_metrics_match_hand_computation():
    m = season_metrics(_season())
    assert m["irrigation_per_zone_mm"] == [20.0, 30.0, 10.0]
    assert m["irrigation_total_sum_zones_mm"] == 60.0
    assert m["irrigation_total_sum_zones_m"] == pytest.approx(0.060)
    # area weights 1/4, 1/4, 1/2: (20 + 30)/4 + 10/2 = 17.5 mm
    assert m["irrigation_mean_depth_mm"] == pytest.approx(17.5)
    assert m["irrigation_mean_depth_m"] == pytest.approx(0.0175)
    assert m["irrigation_events"] == 2
    assert m["irrigation_events_per_zone"] == [1, 1, 1]
    # ET_m = 4 days × 5 mm; ET_c: MZ1 20, MZ2 5·(0.5 + 0.75 + 1 + 1) = 16.25,
    # MZ3: day 4 θ = 0.31 above 0.30, θ_an(MZ3) = θ(h = −0.1 m)
    assert m["et_m_mm"] == pytest.approx(20.0)
    th_an = _field().zones[2].theta_an
    rho3 = (th_an - 0.31) / (th_an - 0.30)
    et_c = [20.0, 16.25, 15.0 + 5.0 * rho3]
    assert m["et_c_per_zone_mm"] == pytest.approx(et_c)
    y = [0.88 * (1 - 1.15 + 1.15 * e / 20.0) for e in et_c]
    assert m["yield_per_zone_kg_m2"] == pytest.approx(y)
    y_field = 0.25 * y[0] + 0.25 * y[1] + 0.5 * y[2]
    assert m["yield_field_kg_m2"] == pytest.approx(y_field)
    assert m["iwue_paper_kg_m3"] == pytest.approx(y_field / 0.060)
    assert m["iwue_physical_kg_m3"] == pytest.approx(y_field / 0.0175)
    assert m["days_below_band"] == [0, 2, 0]
    assert m["days_above_band"] == [0, 0, 1]
    assert m["days_inside_band"] == [4, 2, 3]
    assert m["max_consecutive_days_below"] == [0, 2, 0]
    assert m["band_violation_integral"] == pytest.approx([0.0, 0.04 + 0.02, 0.01])
    assert m["band_violation_integral_total"] == pytest.approx(0.07)
    assert m["water_balance_mm"]["runoff"] == pytest.approx([0.0, 4.0, 0.0])
    assert m["water_balance_mm"]["drainage"] == pytest.approx([2.0, 2.0, 2.0])
    assert m["water_balance_mm"]["rain"] == pytest.approx([4.0] * 3)
    assert m["ekf_rmse_theta_rz"] == pytest.approx([0.01, 0.01, 0.0])
    assert m["ekf_rmse_theta_rz_all"] == pytest.approx(math.sqrt(2e-4 / 3))


def test_no_irrigation_gives_none_not_nan():
    r = _season()
    r.irrigation_mm[:] = 0.0
    r.decision[:] = False
    m = season_metrics(r)
    assert m["iwue_paper_kg_m3"] is None and m["iwue_physical_kg_m3"] is None
    assert m["irrigation_total_sum_zones_m"] == 0.0
    s = summarize([m, m])
    assert s["iwue_paper_kg_m3"] is None
    assert s["yield_field_kg_m2"]["std"] == 0.0


def test_band_counts_boundaries_inside():
    b = band_counts(np.array([[0.20], [0.28]]), np.array([0.20]), np.array([0.28]))
    assert b.inside.tolist() == [2] and b.violation_integral.tolist() == [0.0]


def test_result_shape_checked():
    r = _season()
    with pytest.raises(ValueError, match="theta_rz_true"):
        SeasonResult(
            "bad",
            r.field,
            r.dates,
            r.decision,
            r.irrigation_mm,
            r.theta_rz_true[:2],
            r.theta_rz_est,
            r.rain_mm,
            r.et0_mm,
            r.kc,
        )
