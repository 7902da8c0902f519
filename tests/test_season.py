"""Season runner and its outputs (docs/evaluation.md): records, seeding, forecast, files, figure."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from scmarl.evaluation import SeasonRunner, load_evaluation_weather, season_metrics, write_outputs
from scmarl.field import Field
from scmarl.schedulers import Decision, FixedSchedule, NeverIrrigate, TriggeredScheduler
from scmarl.settings.season import SeasonConfig
from scmarl.weather.sampler import ObservationNoise


@pytest.fixture(scope="module")
def weather():
    return load_evaluation_weather()


def test_default_season_is_113_days(weather):
    r = SeasonRunner(weather=weather)
    assert len(r.dates) == 113 and r.dates[0].isoformat().endswith("05-15")
    assert r.dates[-1].isoformat().endswith("09-04")


class _Recorder:
    name = "recorder"

    def __init__(self):
        self.states = []

    def decide(self, state):
        self.states.append(state)
        return Decision(state.day == 1, torch.full((3,), 20.0, dtype=torch.float64))


@pytest.fixture(scope="module")
def ekf_run(weather):
    cfg = SeasonConfig(n_days=4, forecast_horizon=14, progress=False)
    rec = _Recorder()
    return SeasonRunner(weather=weather, config=cfg).run(rec, seed=5), rec


def test_ekf_season_records_everything(ekf_run, weather):
    r, rec = ekf_run
    assert r.n_days == 4 and r.estimator == "ekf"
    for name in ("theta_rz_true", "theta_rz_est", "sensor", "irrigation_mm", "theta_rz_seen"):
        a = getattr(r, name)
        assert a.shape == (4, 3) and np.isfinite(a).all(), name
    assert r.decision.tolist() == [False, True, False, False]
    assert r.irrigation_mm[1].tolist() == [20.0] * 3 and r.irrigation_mm[0].sum() == 0
    np.testing.assert_array_equal(r.rain_mm, weather.precip_mm[14:18])
    assert np.abs(r.balance["balance_error"]).max() < 1e-8
    # the scheduler saw the estimate and noisy weather, with a forecast from today
    s = rec.states[2]
    assert s.forecast is not None and s.forecast.rain_mm.shape == (14,)
    assert s.theta_rz.tolist() == pytest.approx(r.theta_rz_est[1].tolist())
    assert s.et0_mm != pytest.approx(float(r.et0_mm[2]), rel=1e-9)
    # first morning: the initial estimate is 1.05 × truth (drier)
    assert np.all(r.theta_rz_seen[0] < r.theta_rz_true_start[0])


def test_seeded_and_noise_switchable(weather):
    def run(seed, **kw):
        cfg = SeasonConfig(n_days=3, estimator="perfect", progress=False, **kw)
        return SeasonRunner(weather=weather, config=cfg).run(NeverIrrigate(), seed=seed)

    a, b, c = run(1), run(1), run(2)
    np.testing.assert_array_equal(a.theta_rz_true, b.theta_rz_true)
    np.testing.assert_array_equal(a.sensor, b.sensor)
    assert not np.array_equal(a.sensor, c.sensor)
    off = run(1, weather_noise=ObservationNoise.off())
    np.testing.assert_array_equal(off.et0_obs_mm, off.et0_mm)


def test_outputs_for_two_schedulers(tmp_path, weather, ekf_run):
    cfg = SeasonConfig(n_days=3, estimator="perfect", progress=False)
    runner = SeasonRunner(weather=weather, config=cfg)
    res = runner.run_many([TriggeredScheduler(), FixedSchedule(days=(0, 2))], seeds=(0, 1))
    paths = write_outputs(res, tmp_path)
    doc = json.loads(paths["metrics"].read_text())
    assert set(doc) == {"triggered", "fixed"}
    assert len(doc["fixed"]["seeds"]) == 2
    fixed = doc["fixed"]["seeds"][0]
    assert fixed["irrigation_total_sum_zones_mm"] == pytest.approx(120.0)
    assert doc["fixed"]["summary"]["irrigation_events"]["mean"] == 2.0
    assert "NaN" not in paths["metrics"].read_text()
    rows = list(csv.reader(paths["schedule"].open()))
    assert rows[0] == [
        "date",
        "triggered_decision",
        "triggered_MZ1_mm",
        "triggered_MZ2_mm",
        "triggered_MZ3_mm",
        "fixed_decision",
        "fixed_MZ1_mm",
        "fixed_MZ2_mm",
        "fixed_MZ3_mm",
    ]
    assert len(rows) == 4 and rows[1][5] == "1" and float(rows[1][6]) == 20.0
    table = list(csv.reader(paths["table_csv"].open()))
    assert table[0] == ["metric", "triggered", "fixed"]
    assert paths["figure"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert paths["figure"].stat().st_size > 20_000
    # a single EKF result works too (names without prefix)
    p1 = write_outputs(ekf_run[0], tmp_path / "one")
    assert next(csv.reader(p1["schedule"].open()))[:2] == ["date", "decision"]
    m = season_metrics(ekf_run[0])
    assert m["ekf_rmse_theta_rz_all"] > 0


def test_custom_field_and_generated_weather():
    from dataclasses import replace

    from scmarl.weather import WeatherGenerator, WeatherSeries

    g = WeatherGenerator().sample(1, torch.Generator().manual_seed(0))
    from datetime import date

    w = WeatherSeries.from_arrays(
        date(2030, 5, 1), g.tavg_c[0].numpy(), g.precip_mm[0].numpy(), g.et0_mm[0].numpy()
    )
    f = Field.lethbridge()
    f2 = f.with_zones([f.zones[0], replace(f.zones[2], name="Z2", area=3.0)])
    cfg = SeasonConfig(n_days=2, estimator="open_loop", progress=False)
    r = SeasonRunner(f2, w, cfg).run(TriggeredScheduler(), seed=0)
    assert r.theta_rz_true.shape == (2, 2) and r.dates[0] == date(2030, 5, 15)
    with pytest.raises(ValueError, match="estimator"):
        SeasonConfig(estimator="oracle")
