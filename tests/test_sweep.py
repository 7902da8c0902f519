"""``scmarl sweep``: the --set grid, Ray runs equal to sequential ``scmarl train`` runs, resume
after a kill, failure reporting and the summary files.

The Ray tests share one two-CPU Ray session (module fixture); the kill-and-restart test runs
the real command in subprocesses, each with its own local Ray instance.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from scmarl.cli import main
from scmarl.training import sweep
from scmarl.training.cli import config_from_args
from scmarl.training.config import RESUME_NEUTRAL_FIELDS
from scmarl.training.sweep import (
    FAILED,
    SKIPPED,
    TRAINED,
    RunOutcome,
    format_interval,
    inspect_run,
    parse_override,
    plan_sweep,
    t_interval,
    write_summary,
)

#: Tiny runs: 2 fields × 2 days, 4 solver steps a day, 2 updates of one optimiser step.
TINY = dict(
    num_envs=2,
    episodes=4,
    episode_days=2,
    steps_per_day=4,
    optimization_steps=1,
    logger="csv",
)
#: Student-t quantiles t_{0.975, dof} from the tables.
T975 = {1: 12.706204736, 2: 4.302652730, 4: 2.776445105}


@pytest.fixture
def tiny_json(tmp_path) -> str:
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(TINY))
    return str(path)


def _rows(path: Path, drop_time: bool = True) -> list[dict]:
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    if drop_time:
        rows = [{k: v for k, v in r.items() if not k.startswith("time/")} for r in rows]
    return rows


# ----------------------------------------------------------------------------- (a) the grid
def test_set_values_take_the_field_types():
    assert parse_override("lr=1e-5,3e-4") == ("lr", [1e-5, 3e-4])
    name, values = parse_override("episodes=4,8")
    assert name == "episodes" and values == [4, 8] and all(type(v) is int for v in values)
    assert parse_override("normalize_advantage=true,False") == (
        "normalize_advantage",
        [True, False],
    )
    assert parse_override("max_grad_norm=none,0.5") == ("max_grad_norm", [None, 0.5])
    assert parse_override("hidden=64x64,128x128") == ("hidden", [(64, 64), (128, 128)])
    assert parse_override("zone=none,MZ1") == ("zone", [None, "MZ1"])
    assert parse_override("optimization-steps=2") == ("optimization_steps", [2])
    assert parse_override(" schedule = tensorforce ") == ("schedule", ["tensorforce"])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--set", "foo=1"], "unknown TrainConfig field 'foo'"),
        (["--set", "lr=abc"], "'abc' is not a number"),
        (["--set", "lr=nan"], "must be a finite number"),  # as the --lr flag refuses it
        (["--set", "episodes=2.5"], "'2.5' is not an int"),
        (["--set", "episodes=none"], "'none' is not an int"),
        (["--set", "normalize_advantage=maybe"], "not a boolean"),
        (["--set", "hidden=64x,32"], "layer sizes"),
        (["--set", "seed=1"], "set by the sweep itself"),
        (["--set", "env_kwargs={}"], "cannot be swept with --set"),
        (["--set", "lr"], "expected FIELD=VALUE"),
        (["--set", "lr=1e-5,,3e-4"], "empty value"),
        (["--set", "lr=3e-4,0.0003"], "lists a value twice"),
        (["--set", "lr=1e-5", "--set", "lr=3e-4"], "given twice"),
        (["--set", "schedule=bogus"], "schedule must be one of"),
        (["--set", "subsampling_fraction=0.5,2"], "subsampling_fraction must lie in"),
        (["--seeds", "0,0"], "seed 0 is listed twice"),
        (["--address", "auto", "--workers", "2"], "--workers sizes a local Ray instance"),
    ],
)
def test_bad_command_lines_are_argparse_errors(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "--out", str(tmp_path / "o"), "--dry-run", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    # One line (no usage block), naming the command whose --help explains it.
    assert err.count("\n") == 1 and err.startswith("scmarl: error: ") and message in err
    assert "scmarl sweep --help" in err
    assert not (tmp_path / "o").exists()


def test_plan_follows_train_precedence_and_names_folders(tmp_path):
    cfg = tmp_path / "my.json"
    cfg.write_text(json.dumps({**TINY, "lr": 1e-3, "epochs": 3, "profile": "legacy"}))
    base = json.loads(cfg.read_text())
    runs = plan_sweep(tmp_path / "o", ["scmarl", "dmarl"], [0, 3], {"lr": [3e-4, 1e-5]}, base=base)
    assert [r.name for r in runs[:3]] == [
        "scmarl__lr=3e-4/seed_0",
        "scmarl__lr=3e-4/seed_3",
        "scmarl__lr=1e-5/seed_0",
    ]
    assert len(runs) == 8 and len({r.run_dir for r in runs}) == 8
    last = runs[-1]
    assert last.run_dir == (tmp_path / "o" / "dmarl__lr=1e-5" / "seed_3").resolve()
    c = last.config
    # profile (the JSON's: legacy) < JSON (epochs, episodes) < --set (lr) < the sweep's own
    assert (c.profile, c.schedule, c.epochs, c.episodes, c.lr) == (
        "legacy",
        "minibatch-epochs",
        3,
        4,
        1e-5,
    )
    assert (c.algo, c.seed, c.seeds, c.num_threads, c.progress, c.resume) == (
        "dmarl",
        3,
        None,
        1,
        False,
        True,
    )
    assert plan_sweep(tmp_path / "o", base=base, profile="paper")[0].config.profile == "paper"
    # The same settings as `scmarl train --config my.json --lr 1e-5 --algo dmarl --seed 3`.
    args = _train_args(["--config", str(cfg), "--lr", "1e-5", "--algo", "dmarl"])
    train_cfg = config_from_args(args)
    same = {
        k: v for k, v in vars(train_cfg).items() if k not in RESUME_NEUTRAL_FIELDS and k != "seed"
    }
    assert same == {k: getattr(c, k) for k in same}
    tags = {r.tag for r in plan_sweep(tmp_path, grid={"hidden": [(64, 64), (32,)]})}
    assert tags == {"scmarl__hidden=64x64", "scmarl__hidden=32"}


def _train_args(argv):
    from scmarl.cli import build_parser

    return build_parser().parse_args(["train", *argv])


# ----------------------------------------------------------------------------- (e) summary
def test_t_interval_on_known_numbers():
    mean, half = t_interval([1.0, 2.0, 3.0, 4.0, 5.0])
    assert mean == 3.0
    assert half == pytest.approx(T975[4] * math.sqrt(2.5) / math.sqrt(5), rel=1e-9)
    mean, half = t_interval([0.0, 2.0])
    assert mean == 1.0 and half == pytest.approx(T975[1], rel=1e-9)
    assert t_interval([7.0]) == (7.0, None)
    assert t_interval([5.0, 5.0, 5.0]) == (5.0, 0.0)


def _fake_run(run, rewards: list[float], wall: float | None = None) -> None:
    """A run folder whose metrics rows carry ``rewards`` (coordinator; zone_1 = 2 ×)."""
    run.run_dir.mkdir(parents=True)
    rows = [
        {
            "update": k + 1,
            "episodes": 2 * (k + 1),
            "train/coordinator/episode_reward": r,
            "train/zone_1/episode_reward": 2 * r,
            "train/zone_1/loss_critic": 99.0,
            "time/iteration_s": 0.1,
        }
        for k, r in enumerate(rewards)
    ]
    (run.run_dir / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_summary_files_on_known_numbers(tmp_path):
    runs = plan_sweep(tmp_path, ["scmarl"], [0, 1, 2], {"lr": [1e-5, 3e-4]}, base=TINY)
    outcomes = []
    for run in runs[:3]:  # rows k = 1..7 reward 100·seed + k: the last five average 100·seed + 5
        _fake_run(run, [100.0 * run.seed + k for k in range(1, 8)])
        outcomes.append(RunOutcome(run, TRAINED, wall_s=10.0 * (run.seed + 1)))
    a, b, c = runs[3:]
    _fake_run(a, [-1.0, -3.0])  # fewer than 5 updates: the mean of all
    outcomes.append(RunOutcome(a, SKIPPED, wall_s=None))
    outcomes.append(RunOutcome(b, FAILED, error="RuntimeError: boom"))
    _fake_run(c, [4.0])
    outcomes.append(RunOutcome(c, TRAINED, wall_s=6.0))
    summary, figure = write_summary(outcomes, tmp_path, wall_s=12.5)

    on_disk = json.loads((tmp_path / "sweep.json").read_text())
    assert on_disk["configurations"] == summary["configurations"]
    first, second = on_disk["configurations"]
    coord = first["final_reward"]["coordinator"]
    assert coord["values"] == [5.0, 105.0, 205.0] and coord["n"] == 3
    assert coord["mean"] == pytest.approx(105.0)
    assert coord["ci95"] == pytest.approx(T975[2] * 100.0 / math.sqrt(3), rel=1e-9)
    assert first["final_reward"]["zone_1"]["mean"] == pytest.approx(210.0)
    assert set(first["final_reward"]) == {"coordinator", "zone_1"}
    assert (first["tag"], first["n_seeds"], first["wall_s_per_run"]["mean"]) == (
        "scmarl__lr=1e-5",
        3,
        20.0,
    )
    assert second["seeds"] == [0, 2] and second["failed_seeds"] == [1]
    assert second["final_reward"]["coordinator"]["values"] == [-2.0, 4.0]
    assert second["wall_s_per_run"] == {"mean": 6.0, "values": [6.0]}
    assert on_disk["counts"] == {TRAINED: 4, SKIPPED: 1, FAILED: 1}
    assert on_disk["failed"] == [
        {"run": "scmarl__lr=3e-4/seed_1", "run_dir": str(b.run_dir), "error": "RuntimeError: boom"}
    ]

    md = (tmp_path / "sweep.md").read_text()
    line = next(x for x in md.splitlines() if x.startswith("| `scmarl__lr=1e-5`"))
    assert f"| 3 | {format_interval(105.0, coord['ci95'])} |" in line and "| 20.0 |" in line
    assert "105 ± 2.5e+02" in line
    line = next(x for x in md.splitlines() if x.startswith("| `scmarl__lr=3e-4`"))
    assert "| 2 (1 failed) |" in line
    assert "## Failed runs" in md and "RuntimeError: boom" in md and str(b.run_dir) in md
    assert figure == tmp_path / "sweep_rewards.png" and figure.stat().st_size > 1000

    # One seed only: no interval.
    one, _ = write_summary(outcomes[:1], tmp_path / "one")
    assert one["configurations"][0]["final_reward"]["coordinator"]["ci95"] is None
    assert "| 1 | 5 | 10 |" in (tmp_path / "one" / "sweep.md").read_text()


def test_missing_ray_exits_2_naming_the_extra(monkeypatch, tmp_path, tiny_json, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    rc = main(["sweep", "--config", tiny_json, "--out", str(tmp_path / "o"), "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["scmarl sweep needs Ray: pip install 'scmarl[ray]'"]


# ----------------------------------------------------------------------------- (c) kill, restart
def _lines(path: Path) -> int:
    try:
        return len(path.read_text().splitlines())
    except OSError:
        return 0


def _session_pids(sid: int) -> list[int]:
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if os.getsid(int(entry)) == sid:
                    pids.append(int(entry))
            except OSError:
                pass
    return pids


def _kill_session(proc: subprocess.Popen) -> None:
    """SIGKILL the sweep and every process it started (its session: Ray's workers sit in
    process groups of their own and would otherwise train on for a second or two)."""
    deadline = time.monotonic() + 20
    while pids := [p for p in _session_pids(proc.pid) if p != os.getpid()]:
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
        proc.poll()  # reap the driver
        assert time.monotonic() < deadline, f"processes {pids} outlived SIGKILL"
        time.sleep(0.05)
    proc.wait()


def test_killed_sweep_restarts_skipping_finished_and_resuming_the_rest(tmp_path):
    settings = {**TINY, "episodes": 40, "checkpoint_every": 1}  # 20 updates, each saved
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps(settings))
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "scmarl.cli", "sweep", "--config", str(cfg), "--seeds", "0-1"]
    cmd += ["--workers", "1", "--out", str(out), "--no-progress"]
    runs = plan_sweep(out, seeds=[0, 1], base=settings)
    n = runs[0].num_updates
    log = tmp_path / "first.log"
    with open(log, "w") as f:
        proc = subprocess.Popen(cmd, cwd=tmp_path, start_new_session=True, stdout=f, stderr=f)
    try:  # one worker: the runs train one after the other; kill during the second
        deadline = time.monotonic() + 90
        while True:
            done = [r for r in runs if (r.run_dir / "sweep_run.json").exists()]
            rest = [r for r in runs if r not in done]
            if len(done) == 1 and _lines(rest[0].run_dir / "metrics.jsonl") >= 3:
                break
            assert proc.poll() is None, log.read_text()
            assert time.monotonic() < deadline, "the sweep did not get going"
            time.sleep(0.05)
    finally:
        _kill_session(proc)
    (finished,), (killed,) = done, rest
    assert inspect_run(finished)[0] and not inspect_run(killed)[0]
    finished_metrics = finished.run_dir / "metrics.jsonl"
    mtime, finished_rows = finished_metrics.stat().st_mtime_ns, finished_metrics.read_text()
    before = _rows(killed.run_dir / "metrics.jsonl", drop_time=False)
    assert 3 <= len(before) < n
    saved_update = inspect_run(killed)[1]
    assert saved_update >= len(before) - 1

    again = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert all(inspect_run(r)[0] for r in runs)
    assert finished_metrics.stat().st_mtime_ns == mtime
    assert finished_metrics.read_text() == finished_rows
    summary = json.loads((out / "sweep.json").read_text())
    status = {r["seed"]: (r["status"], r["resumed_from_update"]) for r in summary["runs"]}
    assert status[finished.seed][0] == SKIPPED
    assert status[killed.seed] == (TRAINED, saved_update)
    after = _rows(killed.run_dir / "metrics.jsonl", drop_time=False)
    assert [r["update"] for r in after] == list(range(1, n + 1))
    # Rows up to the checkpoint come back from it, timings included: not trained again.
    assert after[:saved_update] == before[:saved_update]


def test_a_run_folder_is_checked_by_the_resume_rule(tmp_path):
    """The sweep's check of a folder is ``train --resume``'s: episodes may grow, not shrink."""
    from scmarl.training import train

    (run,) = plan_sweep(tmp_path, base={**TINY, "logger": "none"})
    train(run.config)
    assert inspect_run(run) == (True, run.num_updates)
    (longer,) = plan_sweep(tmp_path, base={**TINY, "logger": "none", "episodes": 8})
    assert inspect_run(longer) == (False, run.num_updates)  # resumes, as train --resume would
    (shorter,) = plan_sweep(tmp_path, base={**TINY, "logger": "none", "episodes": 2})
    with pytest.raises(ValueError, match="it may only grow"):
        inspect_run(shorter)
    (other,) = plan_sweep(tmp_path, base={**TINY, "logger": "none", "gamma": 0.9})
    with pytest.raises(ValueError, match="gamma: 0.99 → 0.9"):
        inspect_run(other)


# ----------------------------------------------------------------------------- Ray session
@pytest.fixture(scope="module")
def ray_session():
    """One local two-CPU Ray instance for the in-process sweeps of this module."""
    ray = sweep.init_ray(workers=2)
    assert ray.util.get_node_ip_address() == "127.0.0.1"  # nothing beyond localhost
    yield ray
    ray.shutdown()


def test_two_worker_sweep_equals_sequential_train(ray_session, tmp_path, tiny_json):
    out, seq = tmp_path / "sweep", tmp_path / "seq"
    argv = ["--config", tiny_json, "--seeds", "0-1", "--no-progress"]
    rc = main(["sweep", "--algo", "scmarl", "dmarl", "--workers", "2", "--out", str(out), *argv])
    assert rc == 0
    folders = sorted(p.relative_to(out).as_posix() for p in out.glob("*/seed_*"))
    assert folders == ["dmarl/seed_0", "dmarl/seed_1", "scmarl/seed_0", "scmarl/seed_1"]
    pids = {json.loads((out / f / "sweep_run.json").read_text())["pid"] for f in folders}
    assert os.getpid() not in pids and len(pids) == 2  # two Ray workers, not this process
    seen = []
    for algo in ("scmarl", "dmarl"):
        for seed in (0, 1):
            name = f"{algo}_seed{seed}"
            train_argv = ["--algo", algo, "--seed", str(seed), "--out", str(seq), "--name", name]
            assert main(["train", "--config", tiny_json, "--no-progress", *train_argv]) == 0
            mine = _rows(out / algo / f"seed_{seed}" / "metrics.jsonl")
            assert mine == _rows(seq / name / "metrics.jsonl") and len(mine) == 2
            seen.append(mine)
    assert all(a != b for i, a in enumerate(seen) for b in seen[i + 1 :])  # a real comparison
    summary = json.loads((out / "sweep.json").read_text())
    assert [c["n_seeds"] for c in summary["configurations"]] == [2, 2]
    assert summary["ray"]["cpus"] == 2 and (out / "sweep_rewards.png").exists()


def test_failing_run_is_reported_and_the_others_finish(ray_session, tmp_path, tiny_json, capsys):
    out = tmp_path / "sweep"
    # "cuda:99" passes TrainConfig's checks and fails inside the task (no such device here).
    argv = ["sweep", "--config", tiny_json, "--set", "device=cpu,cuda:99", "--out", str(out)]
    rc = main([*argv, "--seeds", "0-1", "--no-progress"])
    assert rc == 1
    text = capsys.readouterr()
    assert "FAILED scmarl__device=cuda_99/seed_0: ValueError" in text.out + text.err
    summary = json.loads((out / "sweep.json").read_text())
    status = {(r["tag"], r["seed"]): r["status"] for r in summary["runs"]}
    assert status == {
        ("scmarl__device=cpu", 0): TRAINED,
        ("scmarl__device=cpu", 1): TRAINED,
        ("scmarl__device=cuda_99", 0): FAILED,
        ("scmarl__device=cuda_99", 1): FAILED,
    }
    failed = summary["failed"]
    assert [f["run"] for f in failed] == [
        "scmarl__device=cuda_99/seed_0",
        "scmarl__device=cuda_99/seed_1",
    ]
    for f in failed:
        assert f["error"].startswith("ValueError") and "cuda:99" in f["error"]
        assert Path(f["run_dir"]) == out.resolve() / f["run"]
    assert summary["configurations"][0]["n_seeds"] == 2
    md = (out / "sweep.md").read_text()
    assert "## Failed runs" in md and failed[0]["error"] in md
    # Run again: the finished runs are skipped, the failed ones tried (and failing) again.
    assert main([*argv, "--seeds", "0-1", "--no-progress"]) == 1
    again = json.loads((out / "sweep.json").read_text())
    assert [r["status"] for r in again["runs"]] == [SKIPPED, SKIPPED, FAILED, FAILED]


def test_run_folder_of_other_settings_is_refused(ray_session, tmp_path, tiny_json, capsys):
    out = tmp_path / "sweep"
    assert main(["sweep", "--config", tiny_json, "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:  # same folder (tag "scmarl"), another profile
        main(["sweep", "--config", tiny_json, "--profile", "paper", "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "holds a run with other settings" in err and "lr: 0.0003 → 1e-05" in err
