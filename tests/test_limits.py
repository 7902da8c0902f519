"""Requests beyond the machine, noise that would break the solver, checkpoints that do not fit
their settings and a full disk: one line and exit 2, never a traceback, a hang or a lost
checkpoint (docs/reliability.md, issue "Reliability, second round" items 6 and 8)."""

from __future__ import annotations

import errno
import json
from pathlib import Path

import pytest
import torch
from tiny import TINY_TRAIN

from scmarl.cli import main
from scmarl.estimates import (
    MAX_UNFORCED_SECONDS,
    NOTE_ABOVE_SECONDS,
    Cost,
    check_cost,
    season_cost,
    training_cost,
)
from scmarl.training import TrainConfig, train
from scmarl.training.checkpoint import STATE_HASH_KEY, load_checkpoint
from scmarl.training.trainer import METRICS_FILE


def one_line(capsys, argv: list[str], *needles: str) -> str:
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2, err
    assert len(err) == 1 and err[0].startswith("scmarl: error: "), err
    for needle in needles:
        assert needle in err[0], (needle, err[0])
    return err[0]


# ----------------------------------------------------------------------------- estimates
def test_the_estimate_scales_with_every_size_and_matches_the_paper_run():
    paper = training_cost(episodes=9_800, episode_days=30, num_envs=64, zones=3, nodes=21)
    # benchmarks/README.md: the paper-profile run took 3 min 55 s on the reference machine.
    assert 180 < paper.seconds < 300
    twice = training_cost(episodes=2 * 154 * 64, episode_days=30, num_envs=64, zones=3, nodes=21)
    assert twice.seconds == pytest.approx(2 * paper.seconds)  # 9,800 episodes are 154 batches
    wide = training_cost(episodes=9_800, episode_days=30, num_envs=64, zones=30, nodes=21)
    assert wide.seconds == pytest.approx(10 * paper.seconds)
    assert wide.memory_bytes > 9 * paper.memory_bytes  # profiles and networks grow with M
    batch = training_cost(episodes=9_800, episode_days=30, num_envs=6_400, zones=3, nodes=21)
    assert batch.memory_bytes > 50 * paper.memory_bytes
    s = season_cost(seasons=2, days=113, zones=500, nodes=21)
    assert s.seconds == pytest.approx(
        2 * season_cost(seasons=1, days=113, zones=500, nodes=21).seconds
    )


def test_check_cost_refuses_beyond_the_machine_unless_forced(capsys):
    fine = Cost(60.0, 1e6, "small")
    check_cost(fine, "scmarl x", force=False, memory=1e9)
    assert capsys.readouterr().err == ""
    with pytest.raises(Exception, match="memory .* add --force"):
        check_cost(Cost(60.0, 2e9, "wide"), "scmarl x", force=False, memory=1e9)
    with pytest.raises(Exception, match="would take about .* add --force"):
        check_cost(Cost(2 * MAX_UNFORCED_SECONDS, 1e6, "long"), "scmarl x", force=False)
    check_cost(Cost(2 * MAX_UNFORCED_SECONDS, 2e9, "both"), "scmarl x", force=True, memory=1e9)
    assert "expect about 2.0 days" in capsys.readouterr().err
    check_cost(Cost(2 * NOTE_ABOVE_SECONDS, 1e6, "long-ish"), "scmarl x", force=False)
    assert "expect about 2.0 hours" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["train", "--episodes", str(10**23)], ["scmarl train would take about", "years"]),
        (["train", "--num-envs", "10000000"], ["memory", "10,000,000 fields"]),
        (["sweep", "--seeds", "0-999", "--workers", "1"], ["scmarl sweep would take", "1000 runs"]),
        # 100,000 seeds × 4 algorithms, and 5 seeds × the beyond part's 7 PPO methods
        (["reproduce", "--seeds", "100000"], ["scmarl reproduce would take", "400,035 training"]),
    ],
    ids=["episodes-1e23", "num-envs-1e7", "sweep-1000-seeds", "reproduce-100000-seeds"],
)
def test_unbounded_requests_are_one_line_before_any_folder(tmp_path, capsys, argv, needles):
    out = tmp_path / "out"
    line = one_line(capsys, [*argv, "--out", str(out)], *needles, "--force")
    assert "reference machine" in line or "free" in line
    assert not out.exists()


def test_a_field_of_thousands_of_zones_is_refused_at_the_paper_budget():
    cost = training_cost(episodes=9_800, episode_days=30, num_envs=64, zones=5_000, nodes=21)
    with pytest.raises(Exception, match="5,000 zones"):
        check_cost(cost, "scmarl train", force=False)


def test_a_large_field_draws_a_bounded_season_figure(tmp_path):
    from matplotlib.image import imread

    from scmarl.evaluation.outputs import FIGURE_DPI, MAX_FIGURE_ZONES, PANEL_SIZE_IN
    from scmarl.field import Field

    csv = tmp_path / "wide.csv"
    Field.synthetic(30, seed=0).to_csv(csv)
    out = tmp_path / "ev"
    main(
        [
            "evaluate",
            "--scheduler",
            "triggered",
            "--days",
            "2",
            "--field-csv",
            str(csv),
            "--out",
            str(out),
        ]
    )
    height = imread(out / "season.png").shape[0]
    assert height == round(PANEL_SIZE_IN[1] * MAX_FIGURE_ZONES * FIGURE_DPI)
    rows = (out / "schedule.csv").read_text().splitlines()
    assert rows[0].count("Z") >= 30  # every zone is in the schedule


# ----------------------------------------------------------------------------- noise bounds
@pytest.mark.parametrize(
    ("flag", "setting"),
    [
        ("--actual.noise-std", "ActualFieldConfig.noise_std"),
        ("--weather-noise.kc-std", "ObservationNoise.kc_std"),
        ("--forecast-noise.et0-std-per-lead-mm", "ForecastNoise.et0_std_per_lead_mm"),
        ("--forecast-noise.rain-std-per-lead-mm", "ForecastNoise.rain_std_per_lead_mm"),
        ("--forecast-noise.kc-std-per-lead", "ForecastNoise.kc_std_per_lead"),
    ],
)
def test_noise_the_solver_cannot_follow_is_refused(tmp_path, capsys, flag, setting):
    out = tmp_path / "ev"
    argv = ["evaluate", "--scheduler", "triggered", "--days", "3", flag, "1e6", "--out", str(out)]
    one_line(capsys, argv, setting, "got 1000000.0")
    assert not out.exists()


def test_at_the_head_noise_bound_a_season_runs(tmp_path):
    from scmarl.settings.solver import MAX_HEAD_NOISE_STD

    out = tmp_path / "ev"
    argv = ["evaluate", "--scheduler", "triggered", "--days", "10"]
    main([*argv, "--actual.noise-std", str(MAX_HEAD_NOISE_STD), "--out", str(out)])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics  # the season ran to its end at the largest accepted noise


# ----------------------------------------------------------------------------- checkpoints
def _edit_checkpoint(path: Path, edit) -> None:
    """Edit a checkpoint as an older scmarl (without a state hash) would have written it."""
    ckpt = torch.load(path, weights_only=True)
    ckpt.pop(STATE_HASH_KEY)
    edit(ckpt)
    torch.save(ckpt, path)


@pytest.fixture
def tiny_run(tmp_path) -> Path:
    train(TrainConfig(out_dir=str(tmp_path / "runs"), run_name="r", **TINY_TRAIN))
    return tmp_path / "runs" / "r"


def _first_weight(state: dict) -> str:
    return next(k for k, v in state.items() if v.ndim == 2)


def test_weights_of_another_shape_are_one_line_on_evaluate_and_resume(tmp_path, capsys, tiny_run):
    path = tiny_run / "checkpoints" / "last.pt"

    def reshape(ckpt):
        name = _first_weight(ckpt["agents"])
        ckpt["agents"][name] = torch.zeros(3, 1, dtype=ckpt["agents"][name].dtype)

    _edit_checkpoint(path, reshape)
    out = tmp_path / "ev"
    argv = ["evaluate", "--checkpoint", str(tiny_run), "--days", "2", "--out", str(out)]
    one_line(capsys, argv, "last.pt", "has shape (3, 1)", "these settings build")
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps({**TINY_TRAIN, "episodes": 4}))
    argv = ["train", "--config", str(cfg), "--out", str(tiny_run.parent), "--name", "r"]
    one_line(capsys, argv, "last.pt", "has shape (3, 1)")


def test_an_optimiser_moment_of_another_shape_is_one_line_on_resume(tmp_path, capsys, tiny_run):
    path = tiny_run / "checkpoints" / "last.pt"

    def reshape(ckpt):
        group, state = next(iter(ckpt["optimisers"].items()))
        index, moments = next(iter(state["state"].items()))
        moments["exp_avg"] = torch.zeros(7, 7)

    _edit_checkpoint(path, reshape)
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps({**TINY_TRAIN, "episodes": 4}))
    argv = ["train", "--config", str(cfg), "--out", str(tiny_run.parent), "--name", "r"]
    one_line(capsys, argv, "optimiser of", "moment 'exp_avg'", "(7, 7)")


def test_missing_and_unknown_weights_are_named(tmp_path, capsys, tiny_run):
    path = tiny_run / "checkpoints" / "last.pt"
    _edit_checkpoint(path, lambda c: c["agents"].pop(_first_weight(c["agents"])))
    out = tmp_path / "ev"
    argv = ["evaluate", "--checkpoint", str(tiny_run), "--days", "2", "--out", str(out)]
    one_line(capsys, argv, "lack tensor(s)")


# ----------------------------------------------------------------------------- full disk
def test_a_full_disk_is_one_line_and_the_last_good_checkpoint_stays(tmp_path, capsys, monkeypatch):
    cfg = tmp_path / "c.json"
    settings = {**TINY_TRAIN, "episodes": 6, "checkpoint_every": 1}
    cfg.write_text(json.dumps(settings))
    argv = ["train", "--config", str(cfg), "--out", str(tmp_path / "runs"), "--name", "r"]
    real_save = torch.save
    calls = {"n": 0}

    def save_until_full(obj, f, *a, **k):
        calls["n"] += 1
        if calls["n"] == 2:  # the second checkpoint: half of it written, then the disk is full
            Path(f).write_bytes(b"\0" * 1000)
            raise OSError(errno.ENOSPC, "No space left on device", str(f))
        return real_save(obj, f, *a, **k)

    monkeypatch.setattr(torch, "save", save_until_full)
    one_line(capsys, argv, "No space left on device", "last good checkpoint")
    ckpt_dir = tmp_path / "runs" / "r" / "checkpoints"
    assert sorted(p.name for p in ckpt_dir.iterdir()) == ["last.pt"]  # no temporary file left
    assert load_checkpoint(ckpt_dir / "last.pt")["update"] == 1
    monkeypatch.setattr(torch, "save", real_save)
    main(argv)  # space freed: the run resumes and finishes
    rows = (tmp_path / "runs" / "r" / METRICS_FILE).read_text().splitlines()
    assert [json.loads(r)["update"] for r in rows] == [1, 2, 3]
