"""Every script in examples/ runs to the end on a tiny budget (CleanRL-style smoke tests).

Each script is run in a subprocess, as a user would run it, with the command-line options
below; the test checks the exit code and the line the script prints when it has finished.
A new example needs an entry in :data:`TINY_RUNS` (the first test fails otherwise).
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
#: Wall-clock limit of one example run [s] (each takes a few seconds).
EXAMPLE_TIMEOUT_S = 120
#: Tiny episodes and a coarse solver for every example.
TINY_EPISODE = ["--days", "3", "--steps-per-day", "2"]
#: script → (command-line options, packages it needs, regex of its success line).
TINY_RUNS = {
    "train_scmarl.py": (
        ["--updates", "2", "--envs", "2", "--epochs", "1", *TINY_EPISODE],
        (),
        r"update 2: mean episode reward coordinator=\S+, zone_1=",
    ),
    "train_dmarl.py": (
        ["--updates", "1", "--envs", "2", "--epochs", "1", *TINY_EPISODE],
        (),
        r"update 1: mean episode reward coordinator=\S+, zone_1=",
    ),
    "sb3_ppo.py": (
        ["--timesteps", "128", "--n-steps", "64", "--eval-episodes", "1", *TINY_EPISODE],
        ("stable_baselines3",),
        r"trained \d+ steps: mean episode reward \S+",
    ),
    "pettingzoo_random.py": (
        ["--episodes", "2", *TINY_EPISODE],
        ("pettingzoo",),
        r"episode 2: returns coordinator=\S+, zone_1=.*mm applied",
    ),
}


def test_every_example_has_a_tiny_run():
    scripts = sorted(p.name for p in EXAMPLES.glob("*.py"))
    assert scripts == sorted(TINY_RUNS), "add the new example to TINY_RUNS"


@pytest.mark.parametrize("script", sorted(TINY_RUNS))
def test_example_runs(script, tmp_path):
    args, needs, success = TINY_RUNS[script]
    missing = [name for name in needs if importlib.util.find_spec(name) is None]
    if missing:
        pytest.skip(f"{script} needs {missing} (the dev extra)")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "offline"}
    # Temporary files (Stable-Baselines3's log folder, ...) go to the run's folder too.
    env |= dict.fromkeys(("TMPDIR", "TEMP", "TMP", "SB3_LOGDIR"), str(tmp_path))
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        cwd=tmp_path,  # nothing is written into the repository
        env=env,
        capture_output=True,
        text=True,
        timeout=EXAMPLE_TIMEOUT_S,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-4000:]
    assert re.search(success, out.stdout), out.stdout[-2000:]
