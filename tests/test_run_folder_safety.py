"""Run and sweep folders that cannot be turned against the user (docs/reliability.md).

A folder received from someone else may hold links where the run's files belong; a run name may
try to leave ``--out``; two processes may write one folder; a resume may be killed while it
rewrites the metrics. None of these writes outside the folder, mixes two writers or loses rows.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tiny import TINY_RUNS, TINY_TRAIN

from scmarl.cli import main
from scmarl.io import atomic_write_text
from scmarl.locks import LOCK_FILE, FolderBusyError
from scmarl.training import TrainConfig, make_env, train
from scmarl.training.trainer import METRICS_FILE


def _outside(tmp_path: Path) -> dict[str, Path]:
    """Three files of the user's, outside any run folder."""
    home = tmp_path / "home"
    home.mkdir()
    files = {name: home / name for name in ("notes.txt", "thesis.tex", "data.csv")}
    for path in files.values():
        path.write_text(f"the user's {path.name}\n")
    return files


@pytest.mark.parametrize(
    "link", ["metrics.jsonl", "checkpoints/last.pt.tmp", "config.json.tmp", "timing.jsonl"]
)
def test_a_run_folder_with_links_is_refused_and_nothing_outside_changes(tmp_path, link):
    files = _outside(tmp_path)
    run = tmp_path / "runs" / "shared"
    (run / link).parent.mkdir(parents=True, exist_ok=True)
    os.symlink(files["notes.txt"], run / link)
    before = {p: p.read_bytes() for p in files.values()}
    cfg = TrainConfig(out_dir=str(tmp_path / "runs"), run_name="shared", **TINY_TRAIN)
    with pytest.raises(ValueError, match="holds a link"):
        train(cfg)
    assert {p: p.read_bytes() for p in files.values()} == before
    assert not (run / "config.json").exists()


def test_the_command_line_refuses_it_in_one_line(tmp_path, capsys):
    files = _outside(tmp_path)
    run = tmp_path / "runs" / "shared"
    run.mkdir(parents=True)
    os.symlink(files["data.csv"], run / METRICS_FILE)
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps(TINY_TRAIN))
    argv = ["train", "--config", str(cfg), "--out", str(tmp_path / "runs"), "--name", "shared"]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds a link" in err[0]
    assert files["data.csv"].read_text() == "the user's data.csv\n"


def test_an_atomic_write_never_follows_a_planted_temporary_file(tmp_path):
    files = _outside(tmp_path)
    target = tmp_path / "folder" / "config.json"
    target.parent.mkdir()
    os.symlink(files["thesis.tex"], target.with_name("config.json.tmp"))  # the old temp name
    atomic_write_text(target, "{}")
    assert target.read_text() == "{}" and not target.is_symlink()
    assert files["thesis.tex"].read_text() == "the user's thesis.tex\n"
    assert sorted(p.name for p in target.parent.iterdir()) == ["config.json", "config.json.tmp"]


@pytest.mark.parametrize("name", ["../../escaped", "/tmp/escaped", "a/b", "..", ".", ""])
def test_a_run_name_is_one_path_component(tmp_path, name):
    with pytest.raises(ValueError, match="run_name"):
        TrainConfig(out_dir=str(tmp_path / "runs"), run_name=name)
    with pytest.raises(SystemExit) as exc:
        main(["train", "--out", str(tmp_path / "runs"), "--name", name, "--episodes", "2"])
    assert exc.value.code == 2
    assert not (tmp_path / "runs").exists() and not (tmp_path / "escaped").exists()


# --------------------------------------------------------------------------- locks
_HOLDER = """
import sys, time
from scmarl.locks import FolderLock
lock = FolderLock(sys.argv[1], "run folder").acquire()
print("locked", flush=True)
time.sleep(120)
"""


def _hold(folder: Path) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(folder)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_a_second_writer_is_refused_naming_the_holder_and_a_dead_holder_is_taken_over(tmp_path):
    run = tmp_path / "runs" / "busy"
    holder = _hold(run)
    try:
        cfg = TrainConfig(out_dir=str(tmp_path / "runs"), run_name="busy", **TINY_TRAIN)
        with pytest.raises(FolderBusyError, match=f"process {holder.pid} on "):
            train(cfg)
        assert not (run / "config.json").exists()  # refused before anything was written
    finally:
        holder.kill()
        holder.wait()
    result = train(cfg)  # the kernel dropped the dead holder's lock: taken over
    assert len(result.history) == 1
    assert f"process {os.getpid()} " in (run / LOCK_FILE).read_text()


def test_two_sweeps_on_one_folder_one_runs_one_is_refused(tmp_path, capsys):
    out = tmp_path / "sweep"
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps(TINY_RUNS | {"logger": "csv", "episodes": 8}))
    cmd = [sys.executable, "-m", "scmarl.cli", "sweep", "--config", str(cfg), "--out", str(out)]
    cmd += ["--seeds", "0-1", "--workers", "1", "--no-progress"]
    first = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 90
        while not (out / LOCK_FILE).exists() or str(first.pid) not in (out / LOCK_FILE).read_text():
            assert first.poll() is None, first.stdout.read()
            assert time.monotonic() < deadline, "the first sweep did not start"
            time.sleep(0.05)
        with pytest.raises(SystemExit) as exc:
            main(["sweep", "--config", str(cfg), "--out", str(out), "--seeds", "0-1"])
        assert exc.value.code == 2
        assert f"being written by process {first.pid}" in capsys.readouterr().err
    finally:
        first.wait(timeout=180)
    assert first.returncode == 0
    for seed in (0, 1):
        rows = (out / "scmarl" / f"seed_{seed}" / METRICS_FILE).read_text().splitlines()
        updates = [json.loads(r)["update"] for r in rows]
        assert updates == sorted(set(updates)) == list(range(1, len(updates) + 1))


def test_a_failed_rewrite_at_resume_loses_no_row(tmp_path, monkeypatch):
    """metrics.jsonl is replaced atomically: a resume that dies while rewriting it leaves it."""
    from scmarl.training import trainer

    cfg = TrainConfig(out_dir=str(tmp_path), run_name="r", checkpoint_every=1, **TINY_RUNS)
    train(cfg)
    path = tmp_path / "r" / METRICS_FILE
    rows = path.read_text()
    assert len(rows.splitlines()) == 2
    calls = {"n": 0}
    real = trainer._row_lines

    def dies_after_one_row(row):
        calls["n"] += 1
        if calls["n"] > 1:
            raise KeyboardInterrupt  # as a kill in the middle of the rewrite
        return real(row)

    monkeypatch.setattr(trainer, "_row_lines", dies_after_one_row)
    longer = dataclasses.replace(cfg, episodes=8)
    with pytest.raises(KeyboardInterrupt):
        train(longer)
    assert path.read_text() == rows


# --------------------------------------------------------------------------- solver flags
@pytest.mark.parametrize("steps", [4, 6, 48])
def test_steps_per_day_means_fixed_steps(steps):
    env = make_env(TrainConfig(**{**TINY_TRAIN, "steps_per_day": steps}), batch_size=1)
    solver = env.base_env.config.solver
    assert (solver.steps_per_day, solver.time_stepping) == (steps, "fixed")
    default = make_env(TrainConfig(**{**TINY_TRAIN, "steps_per_day": None}), batch_size=1)
    assert default.base_env.config.solver.time_stepping == "adaptive"


# --------------------------------------------------------------------------- values
def test_the_run_folders_own_files_are_never_links(tmp_path):
    """A dangling ``last.pt`` link inside the folder used to start the run from scratch."""
    run = tmp_path / "runs" / "r"
    (run / "checkpoints").mkdir(parents=True)
    os.symlink(run / "checkpoints" / "gone.pt", run / "checkpoints" / "last.pt")
    cfg = TrainConfig(out_dir=str(tmp_path / "runs"), run_name="r", **TINY_TRAIN)
    with pytest.raises(ValueError, match="last.pt is a link"):
        train(cfg)


@pytest.mark.parametrize("seed", [-1, 2**63, 2**64 - 1])
def test_seeds_every_generator_takes_are_checked_first(tmp_path, seed, capsys):
    with pytest.raises(ValueError, match="seed"):
        TrainConfig(seed=seed)
    with pytest.raises(SystemExit) as exc:
        main(["train", "--seed", str(seed), "--out", str(tmp_path / "runs"), "--episodes", "2"])
    assert exc.value.code == 2 and "--seed" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_a_checkpoint_whose_training_state_was_edited_is_refused(tmp_path):
    import torch

    from scmarl.training.checkpoint import load_checkpoint

    cfg = TrainConfig(out_dir=str(tmp_path), run_name="r", **TINY_RUNS)
    train(cfg)
    path = tmp_path / "r" / "checkpoints" / "last.pt"
    load_checkpoint(path)
    for edit in ("update", "history", "weights"):
        ckpt = torch.load(path, weights_only=True)
        if edit == "update":
            ckpt["update"] = 99
        elif edit == "history":
            ckpt["history"][0]["train/coordinator/episode_reward"] = 0.0
        else:
            name = next(iter(ckpt["agents"]))
            ckpt["agents"][name] = ckpt["agents"][name] + 1.0
        bad = tmp_path / f"{edit}.pt"
        torch.save(ckpt, bad)
        with pytest.raises(ValueError, match="does not match its hash"):
            load_checkpoint(bad)


def test_agents_with_non_finite_weights_are_refused(tmp_path):
    import torch

    from scmarl.training import load_trained_agents
    from scmarl.training.checkpoint import load_checkpoint, save_checkpoint

    cfg = TrainConfig(out_dir=str(tmp_path), run_name="r", **TINY_TRAIN)
    train(cfg)
    path = tmp_path / "r" / "checkpoints" / "last.pt"
    ckpt = load_checkpoint(path)
    name = next(k for k, v in ckpt["agents"].items() if v.is_floating_point())
    ckpt["agents"][name] = torch.full_like(ckpt["agents"][name], float("nan"))
    keep = {k: ckpt[k] for k in ("update", "config", "agents", "optimisers", "rng", "history")}
    save_checkpoint(path, **keep)  # a diverged run saves such weights honestly
    with pytest.raises(ValueError, match="non-finite"):
        load_trained_agents(tmp_path / "r")


@pytest.mark.parametrize(
    ("settings", "field"),
    [({"resume": "false"}, "resume"), ({"episodes": True}, "episodes"), ({"lr": "1e-3"}, "lr")],
)
def test_config_json_of_the_wrong_types_is_one_line(tmp_path, capsys, settings, field):
    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps(settings))
    with pytest.raises(SystemExit) as exc:
        main(["train", "--config", str(cfg), "--out", str(tmp_path / "runs")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"TrainConfig.{field} must be" in err[0]
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("where", ["absent", "given"])
def test_a_checkpoint_given_to_rules_is_not_ignored(tmp_path, capsys, where):
    run = tmp_path / "nonexistent" if where == "absent" else tmp_path
    argv = ["evaluate", "--scheduler", "triggered", "--checkpoint", str(run), "--days", "2"]
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--out", str(tmp_path / "out")])
    assert exc.value.code == 2
    assert "--checkpoint" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_an_initial_theta_offset_is_never_clipped_silently():
    import warnings

    import torch

    from scmarl.evaluation.season import theta_offset_heads
    from scmarl.field import Field
    from scmarl.settings.season import SeasonConfig

    with pytest.raises(ValueError, match="initial_theta_offset"):
        SeasonConfig(initial_estimate="theta_offset", initial_theta_offset=1.0)
    f = Field.lethbridge()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        theta_offset_heads(f.initial_heads(), f.soil_parameters(), 0.04)  # inside: no warning
    with pytest.warns(UserWarning, match="clipped to the soil's range"):
        h = theta_offset_heads(f.initial_heads(), f.soil_parameters(), 0.6)
    assert bool(torch.isfinite(h).all())


def _processes_mentioning(text: str) -> list[str]:
    """Command lines of the live processes that mention ``text`` (Ray's keep their session
    folder, below the sweep's temporary folder, on theirs)."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode("utf-8", "replace")
            state = (entry / "stat").read_text().split()[2]
        except OSError:
            continue
        if text in cmd and state != "Z":
            out.append(cmd[:120])
    return out


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
def test_a_terminated_sweep_leaves_no_ray_process(tmp_path):
    """SIGTERM ends a sweep as Ctrl-C does: its tasks cancelled, its Ray instance shut down."""
    import signal
    import tempfile

    out = tmp_path / "sweep"
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps(TINY_RUNS | {"logger": "csv", "episodes": 400}))
    cmd = [sys.executable, "-m", "scmarl.cli", "sweep", "--config", str(cfg), "--out", str(out)]
    cmd += ["--workers", "1", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    metrics = out / "scmarl" / "seed_0" / METRICS_FILE
    deadline = time.monotonic() + 120
    while not (metrics.exists() and metrics.read_text().count("\n") >= 1):
        assert proc.poll() is None, proc.stdout.read()
        assert time.monotonic() < deadline, "the sweep did not start training"
        time.sleep(0.1)
    # Ray's session of this sweep (its processes name the session folder on their command lines)
    session = os.path.realpath(Path(tempfile.gettempdir()) / "ray" / "session_latest")
    assert _processes_mentioning(Path(session).name)  # Ray is running for it
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    deadline = time.monotonic() + 30
    while (left := _processes_mentioning(Path(session).name)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert left == []


def test_more_workers_than_cpus_are_capped_and_said(tmp_path, capsys):
    from scmarl.training.sweep.ray import available_cpus

    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps(TINY_TRAIN | {"logger": "csv"}))
    argv = ["sweep", "--config", str(cfg), "--out", str(tmp_path / "s"), "--workers", "100000"]
    assert main([*argv, "--no-progress"]) == 0
    assert f"--workers 100000 is more than the {available_cpus()} CPUs" in capsys.readouterr().out
    summary = json.loads((tmp_path / "s" / "sweep.json").read_text())
    assert summary["ray"]["cpus"] == available_cpus()


def test_a_closed_pipe_is_not_a_traceback(tmp_path):
    """``scmarl sweep --print-config | head -1``: the reader stops early, the command quietly."""
    cmd = [sys.executable, "-m", "scmarl.cli", "sweep", "--seeds", "0-999", "--print-config"]
    cmd += ["--out", str(tmp_path / "s")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.read(1) == b"{"  # more than a pipe's buffer follows (1,000 runs)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 0 and "Traceback" not in err and "BrokenPipe" not in err


def test_training_a_finished_run_again_says_so(tmp_path, capsys):
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps(TINY_TRAIN))
    argv = ["train", "--config", str(cfg), "--out", str(tmp_path / "runs")]
    assert main(argv) == 0
    assert "already finished" not in capsys.readouterr().out
    assert main(argv) == 0
    assert "already finished: nothing was trained" in capsys.readouterr().out
