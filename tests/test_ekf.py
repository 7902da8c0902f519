"""EKF over the nodal heads (paper Appendix B; docs/model.md): autograd Jacobians, Joseph-form
covariance, clipping, and convergence from a wrong initial estimate faster than the open loop."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from scmarl.estimation import (
    EKFConfig,
    OpenLoopEstimator,
    SensorConfig,
    SoilMoistureSensor,
    ZoneEKF,
    step_with_jacobian,
)
from scmarl.evaluation import SeasonRunner, scaled_heads, theta_offset_heads
from scmarl.field import Field
from scmarl.physics.hydraulics import capacity
from scmarl.physics.solver import DailyForcing, RichardsSolver
from scmarl.schedulers import FixedSchedule
from scmarl.settings.season import SeasonConfig

#: Days of the closed-loop convergence test (the full-season numbers are in the report).
CONVERGENCE_DAYS = 15
#: The EKF must beat the open loop within this many days.
CONVERGENCE_DEADLINE_DAYS = 10
#: Days of the run with the paper's covariances.
PAPER_DAYS = 6


def test_jacobian_by_autograd_matches_finite_differences(field):
    solver = RichardsSolver(field.grid)
    soil, stress = field.soil_parameters(), field.stress_parameters()
    h = field.initial_heads() + torch.linspace(0.0, -0.5, 21, dtype=torch.float64)
    day = DailyForcing(torch.tensor([0.0, 4.0, 0.0], dtype=torch.float64), 10.0, 5.0, 1.1)
    f_x, a, _ = step_with_jacobian(solver, h, soil, stress, day)
    assert torch.allclose(f_x, solver.step(h, soil, stress, day).heads, rtol=0, atol=1e-9)
    eps = 1e-6
    n = h.shape[1]
    pert = torch.eye(n, dtype=h.dtype) * eps  # [j, k]
    hp = (h.unsqueeze(0) + pert.unsqueeze(1)).reshape(-1, n)  # [(j, m), k]
    hm = (h.unsqueeze(0) - pert.unsqueeze(1)).reshape(-1, n)
    rep = [t.repeat(n) for t in soil], [t.repeat(n) for t in stress]
    dayr = DailyForcing(day.rain_mm.repeat(n), 10.0, 5.0, 1.1)
    fp = solver.step(hp, type(soil)(*rep[0]), type(stress)(*rep[1]), dayr).heads
    fm = solver.step(hm, type(soil)(*rep[0]), type(stress)(*rep[1]), dayr).heads
    fd = ((fp - fm) / (2 * eps)).reshape(n, 3, n).permute(1, 2, 0)  # [m, k, j]
    assert torch.allclose(a, fd, rtol=1e-4, atol=1e-6)


def test_extra_columns_match_a_separate_step(field):
    solver = RichardsSolver(field.grid)
    soil, stress = field.soil_parameters(), field.stress_parameters()
    day = DailyForcing(0.0, torch.tensor([0.0, 20.0, 5.0], dtype=torch.float64), 6.0, 1.0)
    truth = field.initial_heads() * 0.8
    _, _, extra = step_with_jacobian(
        solver, field.initial_heads(), soil, stress, day, (truth, soil, stress, day)
    )
    ref = solver.step(truth, soil, stress, day)
    assert torch.allclose(extra.heads, ref.heads, rtol=0, atol=1e-9)
    assert torch.allclose(extra.balance.drainage, ref.balance.drainage, atol=1e-10)


def test_sensor_jacobian_is_autograd_of_top_mean(field):
    sensor = SoilMoistureSensor(field, SensorConfig(noise_std=0.0))
    h = field.initial_heads() - 0.3
    _, c = sensor.jacobian(h)
    s = field.soil_parameters().nodal()
    expected = sensor.weights * capacity(h, s.theta_r, s.theta_s, s.alpha, s.n)
    assert torch.allclose(c, expected, rtol=1e-10)
    assert bool((c[:, 11:] == 0).all())  # nodes below 25 cm are not seen


def test_joseph_form_keeps_p_symmetric_positive_definite(field):
    ekf = ZoneEKF(field, scaled_heads(field.initial_heads()), EKFConfig())
    obs = torch.tensor([0.25, 0.21, 0.27], dtype=torch.float64)
    for day in range(3):
        ekf.predict(DailyForcing(0.0, 5.0 * day, 5.0, 1.0))
        for _ in range(20):  # repeated updates drive P towards singular along C
            ekf.update(obs)
    assert torch.allclose(ekf.P, ekf.P.transpose(-1, -2), rtol=0, atol=0)
    assert float(torch.linalg.eigvalsh(ekf.P).min()) > 0
    assert bool(torch.isfinite(ekf.x).all())


def test_estimate_is_clipped_to_physical_heads(field):
    cfg = EKFConfig(head_floor=-50.0)
    x0 = field.initial_heads().clone()
    x0[0, :3] = 0.5
    x0[1, :3] = -80.0
    ekf = ZoneEKF(field, x0, cfg)
    assert float(ekf.x.max()) <= 0.0 and float(ekf.x.min()) >= -50.0
    ekf.update(torch.tensor([0.43, 0.43, 0.39], dtype=torch.float64))  # saturated readings
    assert float(ekf.x.max()) <= 0.0


def test_bad_configuration_and_inputs_raise(field):
    with pytest.raises(ValueError, match="r must be"):
        EKFConfig(r=0.0)
    with pytest.raises(ValueError, match="head_floor"):
        EKFConfig(head_floor=1.0)
    ekf = ZoneEKF(field, field.initial_heads())
    with pytest.raises(ValueError, match="observation"):
        ekf.update(torch.zeros(2, dtype=torch.float64))
    with pytest.raises(ValueError, match="observation"):
        ekf.update(torch.tensor([float("nan")] * 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="x0"):
        ZoneEKF(field, torch.zeros(3, 20, dtype=torch.float64))
    assert EKFConfig.paper().p0 == 15.9 and EKFConfig.paper().q == 0.05


def _doubled(field: Field) -> Field:
    """Six zones: MZ1–3 started from 1.05 × truth, MZ1–3 started from a θ offset of +0.04."""
    zs = [replace(z, name=f"{z.name}_x1.05") for z in field.zones]
    zs += [replace(z, name=f"{z.name}_dtheta") for z in field.zones]
    return field.with_zones(zs)


#: Trailing window of the error measure [days]: once both estimates are near the truth, the
#: open loop's error wanders through zero on single days, so errors are compared as RMSE over
#: the three zones and the last few days.
ERROR_WINDOW_DAYS = 5


def _errors(res, window: int = 1) -> np.ndarray:
    """θ_RZ RMSE over the three zones of each initial-error case and the trailing ``window``
    days (fewer at the start): ``[T, 2]``."""
    e2 = (res.theta_rz_est - res.theta_rz_true) ** 2
    e2 = np.stack([e2[:, :3].mean(1), e2[:, 3:].mean(1)], 1)
    c = np.cumsum(e2, 0)
    lagged = np.vstack([np.zeros((window, 2)), c[:-window]])[: len(c)]
    n = np.minimum(np.arange(1, len(c) + 1), window)[:, None]
    return np.sqrt((c - lagged) / n)


def _convergence_day(ekf: np.ndarray, open_loop: np.ndarray) -> int:
    """First day from which the EKF error stays below the open loop's to the end."""
    below = ekf < open_loop
    for d in range(len(below)):
        if below[d:].all():
            return d
    return len(below)


@pytest.fixture(scope="module")
def closed_loop_runs(field):
    f6 = _doubled(field)
    truth = f6.initial_heads()
    x0 = torch.cat(
        [
            scaled_heads(truth[:3], 1.05),
            theta_offset_heads(truth[3:], f6.soil_parameters().index(torch.arange(3, 6)), 0.04),
        ]
    )
    out = {}
    for name, est, ekf_cfg, days in (
        ("ekf", "ekf", EKFConfig.scaled(), CONVERGENCE_DAYS),
        ("open_loop", "open_loop", EKFConfig.scaled(), CONVERGENCE_DAYS),
        ("paper", "ekf", EKFConfig.paper(), PAPER_DAYS),
    ):
        cfg = SeasonConfig(n_days=days, estimator=est, ekf=ekf_cfg, progress=False)
        sched = FixedSchedule(days=(2, 9, 16), amount_mm=25.0)  # independent of the estimate
        out[name] = SeasonRunner(f6, config=cfg).run(sched, seed=3, initial_estimate=x0)
    return out


def test_truth_is_the_same_for_every_estimator(closed_loop_runs):
    a, b = closed_loop_runs["ekf"], closed_loop_runs["open_loop"]
    # equal up to the Newton tolerance (a column's iterations depend slightly on its batch)
    np.testing.assert_allclose(a.theta_rz_true, b.theta_rz_true, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.sensor, b.sensor, rtol=0, atol=1e-9)


@pytest.mark.parametrize("case", [0, 1], ids=["heads_x1.05", "theta_offset_0.04"])
def test_ekf_beats_open_loop_within_ten_days_and_stays_below(closed_loop_runs, case):
    ekf = _errors(closed_loop_runs["ekf"], ERROR_WINDOW_DAYS)[:, case]
    ol = _errors(closed_loop_runs["open_loop"], ERROR_WINDOW_DAYS)[:, case]
    day = _convergence_day(ekf, ol)
    assert day < CONVERGENCE_DEADLINE_DAYS, (day, ekf.round(4), ol.round(4))
    # and the EKF really converges: a few sensor-noise levels at the end
    assert ekf[-5:].max() < 0.004


def test_paper_covariances_do_not_correct_the_model(closed_loop_runs):
    """With P0 = 15.9, Q = 0.05, R = 19.25 (heads in m, θ as a fraction) the gain is ~1e-3:
    the filter is the open loop to within a few per cent, hence the scaled default."""
    paper = _errors(closed_loop_runs["paper"])
    ol = _errors(closed_loop_runs["open_loop"])[: len(paper)]
    scaled = _errors(closed_loop_runs["ekf"])[: len(paper)]
    assert paper[-1, 1] > 0.9 * ol[-1, 1]  # θ offset case: no better than the open loop
    assert np.all(paper[-1] > 2.0 * scaled[-1])  # and far behind the scaled design


def test_open_loop_estimator_ignores_measurements(field):
    est = OpenLoopEstimator(field, field.initial_heads())
    before = est.x.clone()
    assert bool((est.update(torch.ones(3)) == 0).all())
    assert torch.equal(est.x, before)
