"""Predicted yield (FAO-33) and IWUE."""

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from scmarl.crop.yield_model import (
    DEFAULT_MAX_YIELD_KG_M2,
    DEFAULT_YIELD_RESPONSE_FACTOR,
    field_mean,
    iwue_paper,
    iwue_physical,
    predicted_yield,
    season_yield,
    seasonal_crop_et,
)
from scmarl.field import Field
from scmarl.physics.uptake import StressParameters

F64 = torch.float64
ONE_ZONE = StressParameters(*torch.tensor([[0.12], [0.20], [0.28], [0.40]], dtype=F64))


def test_defaults():
    assert (DEFAULT_MAX_YIELD_KG_M2, DEFAULT_YIELD_RESPONSE_FACTOR) == (0.88, 1.15)


def test_no_stress_gives_max_yield_exactly():
    f = Field.lethbridge()
    lo, hi = f.band()
    theta = ((lo + hi) / 2).expand(40, 3)
    kc = torch.linspace(0.2, 1.25, 40, dtype=F64)
    et0 = torch.linspace(2.0, 7.0, 40, dtype=F64)
    r = season_yield(theta, kc, et0, f.stress_parameters(), f.area_weights)
    assert torch.equal(r.et_c_mm, r.et_m_mm.expand(3))
    assert r.zone_yield.tolist() == [0.88, 0.88, 0.88]
    assert float(r.field_yield) == 0.88
    assert r.iwue_paper is None


def test_hand_computed_short_season():
    # rho = 1, 0.5, 0.5; Kc·ET0 = 2, 5, 7.2 -> ET_m = 14.2, ET_c = 2 + 2.5 + 3.6 = 8.1
    theta = torch.tensor([[0.24], [0.16], [0.34]], dtype=F64)
    kc = torch.tensor([0.5, 1.0, 1.2], dtype=F64)
    et0 = torch.tensor([4.0, 5.0, 6.0], dtype=F64)
    et_c, et_m = seasonal_crop_et(theta, kc, et0, ONE_ZONE)
    assert float(et_m) == pytest.approx(14.2)
    assert float(et_c[0]) == pytest.approx(8.1)
    y = predicted_yield(et_c, et_m)
    assert float(y[0]) == pytest.approx(0.44526760563380285, rel=1e-12)


def test_batched_shapes():
    theta = torch.full((5, 7, 3), 0.25, dtype=F64)
    kc, et0 = torch.ones(5, 7, dtype=F64), torch.full((5, 7), 4.0, dtype=F64)
    f = Field.lethbridge()
    irr = torch.full((5, 7, 3), 2.0, dtype=F64)
    r = season_yield(theta, kc, et0, f.stress_parameters(), f.area_weights, irr)
    assert r.zone_yield.shape == (5, 3) and r.field_yield.shape == (5,)
    assert r.irrigation_total_m.tolist() == pytest.approx([0.042] * 5)
    assert r.iwue_physical.shape == (5,)


def test_iwue_hand_case():
    # zones of area 1, 1, 2: yields 0.8, 0.6, 0.5 -> field 0.6; irrigation 0.2, 0.3, 0.1 m
    w = torch.tensor([1.0, 1.0, 2.0], dtype=F64)
    fy = field_mean(torch.tensor([0.8, 0.6, 0.5], dtype=F64), w)
    assert float(fy) == pytest.approx(0.6)
    irr = torch.tensor([0.2, 0.3, 0.1], dtype=F64)
    assert float(iwue_paper(fy, irr)) == pytest.approx(0.6 / 0.6)
    assert float(iwue_physical(fy, irr, w)) == pytest.approx(0.6 / 0.175)
    with pytest.raises(ValueError, match="undefined"):
        iwue_paper(fy, torch.zeros(3, dtype=F64))
    with pytest.raises(ValueError, match=">= 0"):
        iwue_physical(fy, torch.tensor([0.1, -0.1, 0.2], dtype=F64), w)


def test_paper_convention_reproduces_paper_magnitude():
    # docs/model.md (IWUE): IWUE x total ~ Y_m with three zones of ~260 mm each
    assert float(
        iwue_paper(torch.tensor(0.88), torch.tensor([0.262, 0.262, 0.262]))
    ) == pytest.approx(1.12, abs=0.01)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, 0.45), min_size=2, max_size=30))
def test_yield_never_negative(thetas):
    th = torch.tensor(thetas, dtype=F64).unsqueeze(-1)
    n = th.shape[0]
    et_c, et_m = seasonal_crop_et(
        th, torch.ones(n, dtype=F64), torch.full((n,), 5.0, dtype=F64), ONE_ZONE
    )
    y = predicted_yield(et_c, et_m)
    assert (y >= 0).all() and (y <= 0.88 + 1e-12).all()


def test_full_stress_clips_at_zero_and_bad_input_raises():
    assert float(predicted_yield(torch.tensor(0.0), torch.tensor(100.0))) == 0.0
    # ET_c / ET_m = 0.1 < 1 - 1/k_y: formula negative, yield clipped to 0
    assert float(predicted_yield(torch.tensor(10.0), torch.tensor(100.0))) == 0.0
    with pytest.raises(ValueError, match="ET_m"):
        predicted_yield(torch.tensor(1.0), torch.tensor(0.0))
    with pytest.raises(ValueError, match="ET_c"):
        predicted_yield(torch.tensor(-1.0), torch.tensor(10.0))
    with pytest.raises(ValueError, match="Kc and ET0"):
        seasonal_crop_et(
            torch.full((2, 1), 0.25, dtype=F64),
            torch.tensor([1.0, -1.0], dtype=F64),
            torch.ones(2, dtype=F64),
            ONE_ZONE,
        )
