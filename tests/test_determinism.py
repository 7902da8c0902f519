"""The same seed and command give byte-identical result files; wall-clock times live elsewhere.

What is and is not deterministic is documented in ``docs/reliability.md``.
"""

from __future__ import annotations

import json
import subprocess
import sys

from scmarl.evaluation.outputs import METRICS_FILE, SCHEDULE_FILE, TIMING_FILE
from scmarl.training import TrainConfig, train
from scmarl.training.trainer import METRICS_FILE as TRAIN_METRICS_FILE
from scmarl.training.trainer import TIMING_FILE as TRAIN_TIMING_FILE
from scmarl.training.trainer import TIMING_PREFIX


def test_training_metrics_are_byte_identical(tmp_path):
    cfg = dict(
        episodes=6,
        num_envs=2,
        episode_days=3,
        steps_per_day=4,
        optimization_steps=2,
        logger="none",
        progress=False,
        out_dir=str(tmp_path),
        resume=False,
    )
    first = train(TrainConfig(**cfg))
    metrics = (first.run_dir / TRAIN_METRICS_FILE).read_bytes()
    timing = (first.run_dir / TRAIN_TIMING_FILE).read_text()
    again = train(TrainConfig(**cfg))  # the same command again, in the same folder
    assert (again.run_dir / TRAIN_METRICS_FILE).read_bytes() == metrics
    rows = [json.loads(x) for x in metrics.decode().splitlines()]
    assert len(rows) == 3 and not any(k.startswith(TIMING_PREFIX) for r in rows for k in r)
    times = [json.loads(x) for x in timing.splitlines()]
    assert [t["update"] for t in times] == [1, 2, 3]
    assert all(t["time/iteration_s"] > 0 and "time/collect_s" in t for t in times)
    # A different seed really changes the file (the comparison can fail).
    other = train(TrainConfig(**{**cfg, "seed": 1}))
    assert (other.run_dir / TRAIN_METRICS_FILE).read_bytes() != metrics


def test_evaluation_outputs_are_byte_identical(tmp_path):
    def run(out):
        cmd = [sys.executable, "-m", "scmarl.cli", "--threads", "1", "evaluate"]
        cmd += ["--scheduler", "triggered", "--days", "6", "--seeds", "2", "--out", str(out)]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        return {f: (out / f).read_bytes() for f in (METRICS_FILE, SCHEDULE_FILE)}

    a, b = run(tmp_path / "a"), run(tmp_path / "b")
    assert a == b
    assert b"wall_s" not in a[METRICS_FILE]
    timing = json.loads((tmp_path / "a" / TIMING_FILE).read_text())
    (walls,) = [v["wall_s"] for v in timing.values()]
    assert len(walls) == 2 and all(w > 0 for w in walls)
