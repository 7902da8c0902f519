"""``scmarl advise`` (scmarl/advice): advising a season day by day gives the season-long
evaluation's schedule on the same inputs; the store keeps one version per set of inputs; the
EKF skips gaps; the projection, the uncertainty and the reasons say what the advice means."""

from __future__ import annotations

import json
import time
from datetime import date, timedelta

import numpy as np
import pytest
import torch
from tiny import TINY_TRAIN

from scmarl.advice.advisor import Advice, Advisor
from scmarl.advice.inputs import merge_logs, read_irrigation_log
from scmarl.advice.store import AdviceStore
from scmarl.cli import main
from scmarl.estimation.sensor_log import SensorLog, read_sensor_log, write_sensor_log
from scmarl.evaluation.season import SeasonRunner, load_evaluation_weather
from scmarl.field import Field
from scmarl.schedulers import TriggeredScheduler
from scmarl.settings.advice import AdviceConfig
from scmarl.settings.season import SeasonConfig
from scmarl.settings.weather import ObservationNoise

#: Days of the consistency season (long enough for the rule to irrigate several times).
N_DAYS = 45


def _evaluation(scheduler, seed: int = 1):
    """A season of the evaluation whose scheduler sees the weather file as it is."""
    cfg = SeasonConfig(n_days=N_DAYS, weather_noise=ObservationNoise.off(), progress=False)
    weather = load_evaluation_weather()
    runner = SeasonRunner(weather=weather, config=cfg)
    return runner, runner.run(scheduler, seed=seed), cfg, weather


def _morning_log(res) -> SensorLog:
    """The evaluation's end-of-day readings, dated the next morning (the sensor log's rule)."""
    return SensorLog.from_array(
        [d + timedelta(days=1) for d in res.dates], res.field.zone_names, res.sensor
    )


def _applied(res) -> dict:
    """The evaluation's applied amounts as an irrigation log."""
    return dict(zip(res.dates, res.irrigation_mm, strict=True))


@pytest.fixture(scope="module")
def triggered_season():
    return _evaluation(TriggeredScheduler())


def test_advising_day_by_day_gives_the_evaluations_schedule(triggered_season, tmp_path):
    runner, res, cfg, weather = triggered_season
    assert res.decision.sum() >= 2  # the test means something only if the rule irrigates
    path = tmp_path / "sensors.csv"
    write_sensor_log(path, _morning_log(res))
    log = read_sensor_log(path, runner.field.zone_names)
    advisor = Advisor(runner.field, TriggeredScheduler(), AdviceConfig(season=cfg))
    with AdviceStore(tmp_path / "advice.sqlite") as store:
        store.register_field(
            advisor.field_id, "f", runner.field.to_csv_text(), runner.field.zone_names
        )
        resumed = 0
        for t, day in enumerate(res.dates):
            a = advisor.advise(day, weather, log.until(day), store=store)
            assert a.irrigate == bool(res.decision[t]), day
            np.testing.assert_array_equal(a.amounts_mm, res.irrigation_mm[t])
            np.testing.assert_array_equal(a.theta_rz, res.theta_rz_seen[t])
            assert a.version == 1 and a.stored_new
            resumed += a.warm_up.resumed_from is not None
        assert resumed == N_DAYS - 1  # every day after the first starts from yesterday's row
        assert len(store.history(advisor.field_id)) == N_DAYS


def test_without_a_store_the_warm_up_replays_the_season_to_the_same_advice(triggered_season):
    runner, res, cfg, weather = triggered_season
    log = _morning_log(res)
    advisor = Advisor(runner.field, TriggeredScheduler(), AdviceConfig(season=cfg))
    t = int(np.nonzero(res.decision)[0][-1])  # the last irrigation day of the season
    applied = {d: res.irrigation_mm[k] for k, d in enumerate(res.dates[:t])}
    a = advisor.advise(res.dates[t], weather, log.until(res.dates[t]), applied=applied)
    assert a.irrigate and a.warm_up.days == t and a.warm_up.resumed_from is None
    np.testing.assert_array_equal(a.amounts_mm, res.irrigation_mm[t])
    # Without the log of what was applied, nothing is assumed applied: another estimate.
    b = advisor.advise(res.dates[t], weather, log.until(res.dates[t]))
    assert len(b.warm_up.assumed_no_irrigation) == t
    assert not np.array_equal(a.theta_rz, b.theta_rz)


def test_trained_agents_advised_day_by_day_give_their_evaluation_schedule(tmp_path):
    from scmarl.schedulers.rl import RLScheduler
    from scmarl.training import TrainConfig, train

    run = train(TrainConfig(out_dir=str(tmp_path / "runs"), **TINY_TRAIN)).run_dir
    runner, res, cfg, weather = _evaluation(RLScheduler.from_run(run, algo="scmarl"))
    log = _morning_log(res)
    advisor = Advisor(
        runner.field, RLScheduler.from_run(run, algo="scmarl"), AdviceConfig(season=cfg)
    )
    with AdviceStore(tmp_path / "advice.sqlite") as store:
        store.register_field(
            advisor.field_id, "f", runner.field.to_csv_text(), runner.field.zone_names
        )
        for t, day in enumerate(res.dates[:20]):
            a = advisor.advise(day, weather, log.until(day), store=store)
            assert a.irrigate == bool(res.decision[t])
            np.testing.assert_array_equal(a.amounts_mm, res.irrigation_mm[t])


def test_the_same_inputs_write_nothing_and_new_readings_make_a_new_version(
    triggered_season, tmp_path
):
    runner, res, cfg, weather = triggered_season
    log = _morning_log(res)
    day = res.dates[10]
    advisor = Advisor(runner.field, TriggeredScheduler(), AdviceConfig(season=cfg))
    with AdviceStore(tmp_path / "s.sqlite") as store:
        store.register_field(
            advisor.field_id, "f", runner.field.to_csv_text(), runner.field.zone_names
        )
        first = advisor.advise(day, weather, log.until(day), store=store)
        again = advisor.advise(day, weather, log.until(day), store=store)
        assert (first.version, first.stored_new) == (1, True)
        assert (again.version, again.stored_new) == (1, False)
        assert again.amounts_mm.tolist() == first.amounts_mm.tolist()
        assert again.theta_rz.tolist() == first.theta_rz.tolist()
        assert again.reasons == first.reasons and again.inputs_sha256 == first.inputs_sha256
        assert len(store.versions(advisor.field_id, day)) == 1
        # A new reading of this morning changes the estimate: version 2, version 1 kept.
        more = SensorLog.from_array([day], runner.field.zone_names, [[0.27, 0.27, 0.29]])
        newer = advisor.advise(day, weather, merge_logs(log.until(day), more), store=store)
        assert (newer.version, newer.stored_new) == (2, True)
        assert not np.array_equal(newer.theta_rz, first.theta_rz)
        versions = store.versions(advisor.field_id, day)
        assert [v.version for v in versions] == [1, 2]
        assert Advice.from_json(versions[0].advice).theta_rz.tolist() == first.theta_rz.tolist()


def test_a_gap_leaves_that_zone_to_the_prediction(triggered_season):
    runner, res, cfg, weather = triggered_season
    day = res.dates[12]
    log = _morning_log(res).until(day)
    theta = log.theta.copy()
    theta[-1, 1] = np.nan  # this morning's MZ2 reading is missing
    gappy = SensorLog.from_array(log.dates, log.zone_names, theta)
    advisor = Advisor(runner.field, TriggeredScheduler(), AdviceConfig(season=cfg))
    full = advisor.advise(day, weather, log, applied=_applied(res))
    gap = advisor.advise(day, weather, gappy, applied=_applied(res))
    assert gap.warm_up.gap_cells == full.warm_up.gap_cells + 1
    assert gap.theta_rz[0] == full.theta_rz[0] and gap.theta_rz[2] == full.theta_rz[2]
    assert gap.theta_rz[1] != full.theta_rz[1]
    assert gap.theta_rz_std[1] > full.theta_rz_std[1]  # no update: more uncertain


def test_no_history_starts_from_the_initial_estimate_and_says_so():
    f = Field.lethbridge()
    a = Advisor(f, TriggeredScheduler()).advise(date(2022, 5, 15), load_evaluation_weather())
    assert a.warm_up.no_history and a.warm_up.days == 0
    th0 = Advisor(f, TriggeredScheduler()).dynamics.theta_rz(1.05 * f.initial_heads(), a.root_depth)
    np.testing.assert_allclose(a.theta_rz, th0.numpy(), rtol=0, atol=1e-15)
    assert any("No sensor reading" in r for r in a.reasons)


def test_the_projection_with_the_advice_holds_more_water_than_without(triggered_season):
    runner, res, cfg, weather = triggered_season
    t = int(np.nonzero(res.decision)[0][0])
    advisor = Advisor(runner.field, TriggeredScheduler(), AdviceConfig(season=cfg))
    a = advisor.advise(
        res.dates[t],
        weather,
        _morning_log(res).until(res.dates[t]),
        applied=_applied(res),
    )
    assert a.irrigate
    p = a.projection
    assert p.with_advice.shape == (14, 3) and p.weather_source[0] == "observed"
    assert set(p.weather_source[1:]) == {"persistence"}
    wet = a.amounts_mm > 0
    assert (p.with_advice[:, wet] > p.without_advice[:, wet]).all()
    dry = advisor.advise(
        res.dates[t - 1],
        weather,
        _morning_log(res).until(res.dates[t - 1]),
        applied=_applied(res),
    )
    assert not dry.irrigate  # no water today: both projections are one run
    np.testing.assert_array_equal(dry.projection.with_advice, dry.projection.without_advice)
    assert any("leave its band" in r or "stays" in r for r in a.reasons)


def test_the_uncertainty_is_the_covariance_through_the_root_zone_mean():
    """On the season's first morning without readings P = p0·I, so sd(θ_RZ) = √p0·‖∂θ_RZ/∂x‖;
    the gradient is checked by central differences."""
    f = Field.lethbridge()
    adv = Advisor(f, TriggeredScheduler())
    a = adv.advise(date(2022, 5, 15), load_evaluation_weather())
    x, zr, eps = 1.05 * f.initial_heads(), a.root_depth, 1e-6
    j = torch.zeros_like(x)
    for n in range(x.shape[1]):
        dx = torch.zeros_like(x)
        dx[:, n] = eps
        up, down = adv.dynamics.theta_rz(x + dx, zr), adv.dynamics.theta_rz(x - dx, zr)
        j[:, n] = (up - down) / (2 * eps)
    p0 = adv.config.season.ekf.p0
    expected = (p0 * (j**2).sum(-1)).sqrt().numpy()
    np.testing.assert_allclose(a.theta_rz_std, expected, rtol=1e-6)
    theta = adv.dynamics.theta(x)
    dtheta = (adv.dynamics.theta(x + eps) - adv.dynamics.theta(x - eps)) / (2 * eps)
    np.testing.assert_allclose(a.theta_profile, theta.numpy(), rtol=0, atol=1e-15)
    np.testing.assert_allclose(a.theta_profile_std, (dtheta.abs() * p0**0.5).numpy(), rtol=1e-6)


def test_readings_from_the_future_and_days_before_the_season_are_refused(triggered_season):
    runner, res, cfg, weather = triggered_season
    advisor = Advisor(runner.field, TriggeredScheduler(), AdviceConfig(season=cfg))
    log = _morning_log(res)
    with pytest.raises(ValueError, match="after 2022-05-20.*future"):
        advisor.advise(date(2022, 5, 20), weather, log)
    with pytest.raises(ValueError, match="before the season start"):
        advisor.advise(date(2022, 5, 1), weather)


def test_the_irrigation_log_counts_as_applied(triggered_season, tmp_path):
    runner, res, cfg, weather = triggered_season
    p = tmp_path / "irrigation.csv"
    p.write_text("date,zone,amount_mm\n2022-05-20,MZ1,20\n2022-05-20,MZ3,10\n")
    log = read_irrigation_log(p, runner.field.zone_names)
    assert log[date(2022, 5, 20)].tolist() == [20.0, 0.0, 10.0]
    advisor = Advisor(runner.field, TriggeredScheduler(), AdviceConfig(season=cfg))
    wet = advisor.advise(date(2022, 5, 22), weather, applied=log)
    dry = advisor.advise(date(2022, 5, 22), weather)
    assert wet.theta_rz[0] > dry.theta_rz[0] and wet.theta_rz[2] > dry.theta_rz[2]
    assert wet.theta_rz[1] == dry.theta_rz[1]
    p.write_text("date,zone,amount_mm\n2022-05-20,MZ9,20\n")
    with pytest.raises(ValueError, match=r"line 2, column 'zone': unknown zone 'MZ9'"):
        read_irrigation_log(p, runner.field.zone_names)
    p.write_text("date,zone,amount_mm\n2022-05-20,MZ1,-3\n")
    with pytest.raises(ValueError, match=r"line 2, column 'amount_mm'"):
        read_irrigation_log(p, runner.field.zone_names)


def test_advise_command_prints_stores_and_answers_again_without_writing(tmp_path, capsys):
    field = tmp_path / "field.csv"
    Field.lethbridge().to_csv(field)
    store = tmp_path / "advice.sqlite"
    args = ["advise", "--field-csv", str(field), "--day", "2022-05-25", "--store", str(store)]
    assert main(args + ["--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "scheduler triggered" in out and "version 1 of 2022-05-25 (new)" in out
    assert (tmp_path / "out" / "advice.png").stat().st_size > 10_000
    data = json.loads((tmp_path / "out" / "advice.json").read_text())
    assert data["zones"] == ["MZ1", "MZ2", "MZ3"] and len(data["projection"]["dates"]) == 14
    assert main(args + ["--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["version"] == 1 and again["stored_new"] is False
    assert again["amounts_mm"] == data["amounts_mm"] and again["theta_rz"] == data["theta_rz"]


def test_advise_command_errors_are_one_line(tmp_path, capsys):
    field = tmp_path / "field.csv"
    Field.lethbridge().to_csv(field)
    base = ["advise", "--field-csv", str(field), "--no-store"]
    with pytest.raises(SystemExit) as e:
        main(base + ["--day", "2022-04-01"])
    assert e.value.code == 2
    assert "before the season start" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(base + ["--day", "2022-05-20", "--scheduler", "nope"])
    assert "unknown scheduler 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(base + ["--day", "2022-05-20", "--scheduler", "scmarl+physics-mpc"])
    err = capsys.readouterr().err
    assert err.startswith("scmarl: error:") and err.count("\n") == 1


def test_an_mpc_scheduler_advises_from_the_forecast_and_shows_its_plan(tmp_path, capsys):
    from pathlib import Path

    from scmarl.training import TrainConfig, train

    example = Path(__file__).resolve().parents[1] / "examples" / "own_field"
    field = str(example / "field.csv")
    run = train(TrainConfig(out_dir=str(tmp_path / "runs"), field_csv=field, **TINY_TRAIN)).run_dir
    data = {
        f"--{k}": str(example / f"{v}.csv")
        for k, v in (("weather", "weather"), ("sensor-log", "sensors"), ("forecast", "forecast"))
    }
    base = ["advise", "--checkpoint", str(run), "--day", "2025-06-20", "--no-store", "--json"]
    argv = base + ["--scheduler", "scmarl+physics-mpc"] + [x for kv in data.items() for x in kv]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["zones"] == ["north", "middle", "south"]  # the run's own field
    assert out["weather"]["forecast_issued"] == "2025-06-20"
    assert (out["projection"]["with_plan"] is not None) == out["irrigate"]
    without = [a for a in argv if a != "--forecast" and a != data["--forecast"]]
    with pytest.raises(SystemExit):
        main(without)
    assert "needs a forecast" in capsys.readouterr().err


def _advise_argv(tmp_path, day: str) -> list[str]:
    field = tmp_path / "field.csv"
    if not field.exists():
        Field.lethbridge().to_csv(field)
    import sys

    return [
        sys.executable,
        "-m",
        "scmarl.cli",
        "--threads",
        "1",
        "advise",
        "--field-csv",
        str(field),
        "--day",
        day,
        "--store",
        str(tmp_path / "shared.sqlite"),
        "--json",
    ]


def test_two_advise_processes_at_once_and_a_killed_one_leave_a_sound_store(tmp_path):
    import signal
    import subprocess

    # Two processes advise the same day of the same field at once, two more other days.
    procs = [
        subprocess.Popen(_advise_argv(tmp_path, d), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for d in ("2022-06-01", "2022-06-01", "2022-06-02", "2022-06-03")
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0, 0], [e.decode() for _, e in outs]
    first = [json.loads(o) for o, _ in outs[:2]]
    assert sorted(a["stored_new"] for a in first) == [False, True]  # one wrote, one found it
    assert first[0]["amounts_mm"] == first[1]["amounts_mm"]
    # Processes killed at random moments (some mid-write) leave the store readable and whole.
    rng = np.random.default_rng(0)
    for k in range(3):
        p = subprocess.Popen(
            _advise_argv(tmp_path, f"2022-06-1{k}"),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(float(rng.uniform(1.0, 4.0)))
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=60)
    with AdviceStore(tmp_path / "shared.sqlite") as store:
        assert store.integrity_check() == "ok"
        (f,) = store.fields()
        days = store.history(f["field_id"])
        assert [d.day.isoformat() for d in days[:3]] == ["2022-06-01", "2022-06-02", "2022-06-03"]
        assert [len(store.versions(f["field_id"], d.day)) for d in days] == [1] * len(days)
        for d in days:
            Advice.from_json(d.advice)  # every stored row is whole
    again = subprocess.run(_advise_argv(tmp_path, "2022-06-01"), capture_output=True, timeout=300)
    assert again.returncode == 0 and json.loads(again.stdout)["stored_new"] is False
