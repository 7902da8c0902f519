"""Resume protects the run: other settings are refused before any compute, ``config.json``
records what was run, and the CSV logs of a killed and resumed run hold every update once."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from scmarl.training import TrainConfig, train
from scmarl.training.config import RESUME_GROWABLE_FIELDS, RESUME_NEUTRAL_FIELDS
from scmarl.training.trainer import CHECKPOINT_FILE, CONFIG_FILE, CSV_SCALARS_DIR, METRICS_FILE

#: A tiny run: 2 updates of 4 fields × 3 days.
TINY = dict(
    episodes=8,
    num_envs=4,
    episode_days=3,
    steps_per_day=4,
    optimization_steps=2,
    checkpoint_every=1,
    progress=False,
    logger="csv",
    run_name="run",
)
#: Updates of the killed run; it is checkpointed every 2, killed after update KILL_AFTER.
KILLED_UPDATES, KILL_AFTER = 5, 3
#: A run slow enough (about 0.7 s per update here) to be killed between two updates.
SLOW = dict(
    num_envs=4,
    episode_days=30,
    steps_per_day=4,
    optimization_steps=40,
    episodes=4 * KILLED_UPDATES,
    checkpoint_every=2,
    logger="csv",
    progress=False,
)
#: Seconds to wait for the killed run to reach KILL_AFTER (startup included).
KILL_TIMEOUT_S = 120


def _config(tmp_path, **kw) -> TrainConfig:
    return TrainConfig(**{**TINY, "out_dir": str(tmp_path), **kw})


@pytest.mark.parametrize(
    ("change", "listed"),
    [
        ({"lr": 1e-3}, "lr: 0.0003 → 0.001"),
        ({"optimization_steps": 3}, "optimization_steps: 2 → 3"),
        ({"steps_per_day": 6}, "steps_per_day: 4 → 6"),
        ({"num_envs": 2, "episodes": 16}, "num_envs: 4 → 2"),
        ({"episodes": 4}, "episodes: 8 → 4 (it may only grow)"),
        ({"lr": 1e-3, "gamma": 0.9}, "lr: 0.0003 → 0.001; gamma: 0.99 → 0.9"),
    ],
)
def test_resume_with_other_settings_is_refused_before_any_compute(
    tmp_path, monkeypatch, change, listed
):
    first = train(_config(tmp_path))
    config_json = (first.run_dir / CONFIG_FILE).read_text()
    metrics = (first.run_dir / METRICS_FILE).read_text()

    def no_compute(*a, **k):
        raise AssertionError("the env was built: the refusal came after compute had started")

    monkeypatch.setattr("scmarl.training.trainer.make_env", no_compute)
    with pytest.raises(ValueError, match="cannot resume") as err:
        train(_config(tmp_path, **change))
    assert listed in str(err.value) and "only episodes may grow" in str(err.value)
    assert (first.run_dir / CONFIG_FILE).read_text() == config_json  # nothing rewritten
    assert (first.run_dir / METRICS_FILE).read_text() == metrics


def test_longer_run_resumes_and_config_records_what_ran(tmp_path):
    train(_config(tmp_path, logger="csv"))
    # Neutral fields may differ; only ``episodes`` grows in the record.
    neutral = {"logger": "none", "checkpoint_every": 5, "num_threads": None, "profile": "fast"}
    result = train(_config(tmp_path, episodes=12, **neutral))
    assert [r["update"] for r in result.history] == [1, 2, 3]
    saved = json.loads((result.run_dir / CONFIG_FILE).read_text())
    assert saved["episodes"] == 12
    assert (saved["logger"], saved["checkpoint_every"], saved["num_threads"]) == ("csv", 1, 1)
    assert saved["profile"] is None
    ckpt = torch.load(result.run_dir / CHECKPOINT_FILE, weights_only=False)
    assert ckpt["config"] == saved  # JSON-safe: the same dict as config.json
    assert set(RESUME_GROWABLE_FIELDS) == {"episodes"}
    assert {"progress", "logger", "checkpoint_every", "num_threads"} <= set(RESUME_NEUTRAL_FIELDS)


def test_cli_resume_with_another_lr_is_one_line(tmp_path):
    train(_config(tmp_path))
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps({k: v for k, v in TINY.items() if k != "run_name"}))
    argv = [sys.executable, "-m", "scmarl.cli", "train", "--config", str(cfg)]
    argv += ["--out", str(tmp_path), "--name", "run", "--lr", "1e-3"]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("scmarl: error: cannot resume"), lines
    assert "lr: 0.0003 → 0.001" in lines[0]


# ----------------------------------------------------------------------------- kill -9, resume
def _steps(path: Path) -> list[int]:
    return [int(line.split(",")[0]) for line in path.read_text().splitlines() if line.strip()]


def _csv_files(run: Path) -> list[Path]:
    return sorted((run / CSV_SCALARS_DIR).rglob("*.csv"))


def _logged(run: Path, update: int) -> bool:
    """Every CSV file and metrics.jsonl hold ``update`` (the update's rows are all written)."""
    files = _csv_files(run)
    try:
        rows = (run / METRICS_FILE).read_text().splitlines()
        return len(rows) >= update and bool(files) and all(update in _steps(f) for f in files)
    except (OSError, ValueError):
        return False


def test_killed_and_resumed_run_logs_every_update_once(tmp_path):
    cfg = tmp_path / "slow.json"
    cfg.write_text(json.dumps(SLOW))
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "scmarl.cli", "--threads", "1", "train", "--config", str(cfg)]
    cmd += ["--out", str(tmp_path), "--name", "run"]
    with open(tmp_path / "killed.log", "w") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=log)
        deadline = time.monotonic() + KILL_TIMEOUT_S
        while not _logged(run, KILL_AFTER) and proc.poll() is None:
            assert time.monotonic() < deadline, "the run did not reach the kill point"
            time.sleep(0.005)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, (tmp_path / "killed.log").read_text()
    saved = torch.load(run / CHECKPOINT_FILE, weights_only=False)["update"]
    assert saved == KILL_AFTER - 1, "killed too late: the update after the kill point finished"
    # The killed run logged updates its checkpoint lacks: without the fix they appear twice.
    assert all(max(_steps(f)) > saved for f in _csv_files(run))

    again = subprocess.run(cmd, capture_output=True, text=True, timeout=KILL_TIMEOUT_S)
    assert again.returncode == 0, again.stderr
    expected = list(range(1, KILLED_UPDATES + 1))
    files = _csv_files(run)
    assert len(files) > 10
    for f in files:
        assert _steps(f) == expected, f
    rows = [json.loads(line) for line in (run / METRICS_FILE).read_text().splitlines()]
    assert [r["update"] for r in rows] == expected
    assert torch.load(run / CHECKPOINT_FILE, weights_only=False)["update"] == KILLED_UPDATES
