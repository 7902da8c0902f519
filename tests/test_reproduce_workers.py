"""The reproduction's season parts on Ray (issue "Performance", item 4): ``run_jobs`` with
``workers`` > 1 runs each weather's batched seasons in one task and each MPC season in its own,
and stores the same seasons, bit for bit, as one process; the oracles solve in tasks too."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from scmarl.evaluation.compare import load_stored_season
from scmarl.reproduction.pipeline import generated_weathers, solve_oracles
from scmarl.reproduction.seasons import SeasonJob, run_jobs, use_ray
from scmarl.schedulers.context import SchedulerContext
from scmarl.settings.season import SeasonConfig

needs_ray = pytest.mark.skipif(
    importlib.util.find_spec("ray") is None, reason="Ray is not installed"
)

#: Days of every test season.
DAYS = 3


@pytest.fixture(scope="module")
def ray_session():
    """One local two-CPU Ray instance for this module's tasks."""
    from scmarl.training.sweep.ray import init_ray

    ray = init_ray(workers=2)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def setting(tiny_runs):
    weathers = generated_weathers(2)
    run = Path(tiny_runs["scmarl"])
    ctx = SchedulerContext(runs_dir=run.parent, horizon=3, physics_steps_per_day=4)
    ctx = ctx.with_run("scmarl", run)
    jobs = []
    for key in weathers:
        jobs += [SeasonJob("triggered", "triggered", None, None, n, key) for n in (0, 1)]
        jobs.append(SeasonJob("scmarl", "scmarl", run, 0, 0, key))
        jobs.append(SeasonJob("scmarl+physics-mpc", "scmarl+physics-mpc", run, 0, 0, key))
    config = SeasonConfig(n_days=DAYS, forecast_horizon=3, progress=False)
    return weathers, ctx, jobs, config


def _same(a, b) -> bool:
    fields = ("irrigation_mm", "theta_rz_true", "theta_rz_est", "decision")
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in fields)


@needs_ray
def test_sharded_seasons_equal_one_process(ray_session, setting, tmp_path):
    weathers, ctx, jobs, config = setting
    alone = run_jobs(jobs, weathers, ctx, tmp_path / "one", config=config, progress=False)
    shard = run_jobs(
        jobs, weathers, ctx, tmp_path / "ray", config=config, progress=False, workers=2
    )
    assert len(shard) == len(jobs) == 8
    assert all(_same(a, b) for a, b in zip(alone, shard, strict=True))
    assert any(r.irrigation_mm.sum() > 0 for r in shard)  # something was decided
    assert {p.name for p in (tmp_path / "ray").iterdir()} == {j.file_name() for j in jobs}


@needs_ray
def test_a_failing_task_keeps_the_others_seasons(ray_session, setting, tmp_path):
    weathers, ctx, jobs, config = setting
    good = next(iter(weathers))
    broken = {**weathers, "broken": "not a weather series"}
    bad = [SeasonJob("triggered", "triggered", None, None, 0, "broken")]
    mine = [j for j in jobs if j.weather_key == good and j.scheduler == "triggered"]
    with pytest.raises(RuntimeError, match="1 of 2 season tasks failed"):
        run_jobs(mine + bad, broken, ctx, tmp_path, config=config, progress=False, workers=2)
    assert {p.name for p in tmp_path.iterdir()} == {j.file_name() for j in mine}
    assert all(load_stored_season(tmp_path / j.file_name()).n_days == DAYS for j in mine)


@needs_ray
def test_oracles_solve_in_tasks_as_in_one_process(ray_session, tmp_path):
    from scmarl.reproduction.pipeline import oracle_season

    weathers = generated_weathers(2)
    config = SeasonConfig(n_days=DAYS, progress=False)
    seasons = [(key, w) for key, w in weathers.items()]
    assert solve_oracles(seasons, tmp_path / "ray", config, [0], workers=2) == 2
    assert solve_oracles(seasons, tmp_path / "ray", config, [0], workers=2) == 0  # kept
    assert solve_oracles(seasons, tmp_path / "one", config, [0], workers=1) == 0  # not here
    for key, w in seasons:
        one = oracle_season(key, tmp_path / "one", config, [0], weather=w)
        ray = json.loads((tmp_path / "ray" / f"{key}.json").read_text())
        assert ray["decisions"] == one["decisions"] and ray["amounts_mm"] == one["amounts_mm"]
        assert ray["summary"]["cost"] == one["summary"]["cost"]


def test_without_ray_a_local_run_stays_here_and_a_cluster_is_refused(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real(name, *a)
    )
    notes = []
    assert use_ray(1, None, notes.append) is False and notes == []
    assert use_ray(4, None, notes.append) is False
    assert notes == ["4 season workers need Ray (pip install 'scmarl[ray]'): running here"]
    with pytest.raises(ImportError, match="cluster address needs Ray"):
        use_ray(1, "auto")
