"""Batched season evaluation: K seasons in one run equal the same seasons run alone."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scmarl.evaluation import SeasonRunner, load_evaluation_weather
from scmarl.evaluation.cli import find_run_dirs, run_evaluation
from scmarl.schedulers import FixedSchedule, NeverIrrigate, TriggeredScheduler
from scmarl.schedulers.rl import RLScheduler
from scmarl.settings.season import SeasonConfig

ARRAYS = (
    "decision",
    "irrigation_mm",
    "prescribed_mm",
    "theta_rz_true",
    "theta_rz_est",
    "theta_rz_seen",
    "sensor",
    "et0_obs_mm",
)


@pytest.fixture(scope="module")
def runner():
    cfg = SeasonConfig(n_days=12, progress=False)
    return SeasonRunner(weather=load_evaluation_weather(), config=cfg)


def _assert_same(a, b, atol=1e-12):
    for name in ARRAYS:
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=atol)
    for k in a.balance:
        np.testing.assert_allclose(a.balance[k], b.balance[k], rtol=0, atol=atol)
    assert (a.scheduler, a.seed) == (b.scheduler, b.seed)


def test_rule_seasons_batched_equal_alone(runner):
    trig = TriggeredScheduler()
    items = [(trig, 0), (trig.spawn(), 3), (NeverIrrigate(), 1), (FixedSchedule(days=(1, 5)), 2)]
    batched = runner.run_batch(items)
    alone = [runner.run(type(s)(**vars(s)), seed=seed) for s, seed in items]
    assert len(batched) == 4
    for a, b in zip(batched, alone, strict=True):
        _assert_same(a, b)
    # the seeds differ, so the noise does
    assert not np.array_equal(batched[0].sensor, batched[1].sensor)
    # the fixed schedule irrigates on days 1 and 5 whatever the weather (the triggered rule
    # may not within 12 days of a moist generated season); never-irrigate does not
    assert batched[3].irrigation_mm.sum() > 0 and batched[2].irrigation_mm.sum() == 0


def test_rl_seasons_batched_equal_alone(runner, tiny_runs):
    sched = RLScheduler.from_run(tiny_runs["scmarl"], algo="scmarl")
    items = [(sched.spawn(), seed) for seed in range(3)]
    batched = runner.run_batch(items)
    for (s, seed), b in zip(items, batched, strict=True):
        a = runner.run(s.spawn(), seed=seed)
        # one policy call for the batch: float32 round-off of a batched matmul (~1e-7 relative
        # on amounts of ~20 mm) at most
        _assert_same(a, b, atol=2e-5)
        assert b.training_run == str(tiny_runs["scmarl"])


def test_one_scheduler_object_per_season(runner):
    trig = TriggeredScheduler()
    with pytest.raises(ValueError, match="one scheduler object per season"):
        runner.run_batch([(trig, 0), (trig, 1)])


def test_find_run_dirs_and_evaluate_many_checkpoints(tmp_path, tiny_runs):
    runs = tmp_path / "runs"
    (runs / "scmarl").mkdir(parents=True)
    for i in range(2):  # the layout of `scmarl train --seeds` / `scmarl sweep`
        (runs / "scmarl" / f"seed_{i}").symlink_to(tiny_runs["scmarl"])
    (runs / "dmarl_seed0").symlink_to(tiny_runs["dmarl"])
    (runs / "broken").mkdir()
    (runs / "broken" / "config.json").write_text('{"algo": "scmarl"}')  # no checkpoint
    found = find_run_dirs(runs, "scmarl")
    assert [p.name for p in found] == ["seed_0", "seed_1"]
    assert [p.name for p in find_run_dirs(runs, "dmarl")] == ["dmarl_seed0"]
    scheds = {"scmarl": [RLScheduler.from_run(p) for p in found], "never": NeverIrrigate()}
    cfg = SeasonConfig(n_days=3, progress=False)
    per = run_evaluation(scheds, config=cfg, seeds=2, out_dir=tmp_path / "out")
    assert len(per["scmarl"]) == 4 and len(per["never"]) == 2
    doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert [m["training_run"] for m in doc["scmarl"]["seeds"]] == [str(found[0])] * 2 + [
        str(found[1])
    ] * 2
    assert [m["seed"] for m in doc["scmarl"]["seeds"]] == [0, 1, 0, 1]
