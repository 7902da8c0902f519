"""Experiment trackers (:mod:`scmarl.tracking`): tiny runs logged to W&B (offline, nothing
leaves the machine) and TensorBoard, read back from their files: the offline ``.wandb``
transaction log (LevelDB-style records of ``wandb_internal_pb2.Record``) and the TensorBoard
event files; a missing ``tensorboard`` package is a one-line error naming the extra."""

from __future__ import annotations

import json
import struct
import sys
import time
from pathlib import Path

import pytest

from scmarl.cli import main
from scmarl.cli_support import UserError
from scmarl.tracking import check_available, make_logger, markdown_table
from scmarl.training import TrainConfig, train

#: The tiny training run of these tests: 2 updates of 2 fields × 3 days.
TINY = dict(
    episodes=4,
    num_envs=2,
    episode_days=3,
    steps_per_day=4,
    optimization_steps=1,
    progress=False,
)
#: Its updates.
UPDATES = 2
#: The CLI flags of :data:`TINY`.
TINY_FLAGS = ["--episodes", "4", "--num-envs", "2", "--episode-days", "3"]
TINY_FLAGS += ["--steps-per-day", "4", "--optimization-steps", "1", "--no-progress"]


@pytest.fixture
def wandb_env(tmp_path, monkeypatch):
    """W&B offline and silent, every folder it writes below ``tmp_path``, no account."""
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    for var in ("WANDB_DIR", "WANDB_CACHE_DIR", "WANDB_CONFIG_DIR", "WANDB_DATA_DIR"):
        monkeypatch.setenv(var, str(tmp_path / "wandb_home" / var.lower()))
    for var in ("WANDB_API_KEY", "WANDB_PROJECT", "WANDB_RUN_GROUP", "WANDB_BASE_URL"):
        monkeypatch.delenv(var, raising=False)
    return tmp_path


# ----------------------------------------------------------------------------- reading back
#: The ``.wandb`` file: a 7-byte header, then 32 KiB blocks of records, each with a 7-byte
#: header (checksum, length, type: full / first / middle / last piece of a record).
_BLOCK, _HEADER = 32768, 7
_FULL, _FIRST, _MIDDLE, _LAST = 1, 2, 3, 4
#: Seconds to wait for wandb's writer to finish a run's file.
WRITE_TIMEOUT_S = 30.0


def _records(path: Path):
    from wandb.proto import wandb_internal_pb2

    data = path.read_bytes()
    ident, magic, _ = struct.unpack("<4sHB", data[:_HEADER])
    assert (ident, magic) == (b":W&B", 0xBEE1), path
    pos, pieces = _HEADER, b""
    while pos + _HEADER <= len(data):
        left = _BLOCK - pos % _BLOCK
        if left < _HEADER:  # the rest of a block too short for a header: zero padding
            pos += left
            continue
        _, length, kind = struct.unpack("<IHB", data[pos : pos + _HEADER])
        if (kind == 0 and length == 0) or pos + _HEADER + length > len(data):
            break  # the end, or a record still being written
        chunk = data[pos + _HEADER : pos + _HEADER + length]
        pos += _HEADER + length
        if kind in (_FIRST, _MIDDLE):
            pieces = chunk if kind == _FIRST else pieces + chunk
            continue
        record = wandb_internal_pb2.Record()
        record.ParseFromString(pieces + chunk if kind == _LAST else chunk)
        pieces = b""
        yield record


def _finished_records(path: Path, timeout_s: float = WRITE_TIMEOUT_S) -> list:
    """The records of a finished run's file: wandb's writer (the ``wandb-core`` process) may
    still be flushing it when ``run.finish()`` returns, so wait for its ``exit`` record."""
    deadline = time.monotonic() + timeout_s
    while True:
        records = list(_records(path))
        if records and records[-1].WhichOneof("record_type") == "exit":
            return records
        assert time.monotonic() < deadline, f"{path}: no exit record after {timeout_s} s"
        time.sleep(0.1)


def read_wandb_run(parent: Path) -> dict:
    """The one offline W&B run below ``parent``: run metadata, config, history rows, files."""
    (path,) = parent.glob("logs/wandb/offline-run-*/run-*.wandb")
    run, history = None, []
    for record in _finished_records(path):
        kind = record.WhichOneof("record_type")
        if kind == "run":
            run = record.run
        elif kind == "history":
            history.append(
                {
                    (item.key or "/".join(item.nested_key)): json.loads(item.value_json)
                    for item in record.history.item
                }
            )
    assert run is not None, f"no run record in {path}"
    config = {u.key: json.loads(u.value_json) for u in run.config.update}
    return {
        "group": run.run_group,
        "job_type": run.job_type,
        "tags": list(run.tags),
        "name": run.display_name,
        "offline": run.telemetry.feature.offline,
        "config": config,
        "history": history,
        "files": path.parent / "files",
    }


def _media(run: dict, row: dict, key: str, kind: str) -> Path:
    """The file of the image or table ``key`` logged in a history row (checked to exist)."""
    assert row[f"{key}/_type"] == kind, sorted(row)
    path = run["files"] / row[f"{key}/path"]
    assert path.is_file(), path
    return path


def _events(log_dir: Path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(log_dir), size_guidance={"scalars": 0, "images": 0, "tensors": 0})
    acc.Reload()
    return acc


def _text(acc, tag: str) -> str:
    (event,) = acc.Tensors(f"{tag}/text_summary")
    return event.tensor_proto.string_val[0].decode()


# ----------------------------------------------------------------------------- W&B
def test_wandb_offline_training_run_holds_curves_config_and_figure(wandb_env):
    result = train(TrainConfig(**TINY, logger="wandb", out_dir=str(wandb_env / "runs")))
    groups = [k.split("/")[1] for k in result.history[0] if k.endswith("/episode_reward")]
    assert len(groups) >= 2  # the coordinator and the zones

    run = read_wandb_run(result.run_dir)
    assert run["offline"] and run["name"] == "scmarl_seed0"
    assert (run["group"], run["job_type"]) == ("scmarl", "train")
    assert {"algo=scmarl", "seed=0"} <= set(run["tags"])
    cfg = run["config"]
    assert (cfg["algo"], cfg["seed"], cfg["episodes"], cfg["logger"]) == ("scmarl", 0, 4, "wandb")
    assert cfg["run_dir"] == str(result.run_dir)
    # One history row per update, at W&B step = update, holding every metric of the update.
    rows = [r for r in run["history"] if any(k.startswith("train/") for k in r)]
    assert [r["_step"] for r in rows] == list(range(1, UPDATES + 1))
    for g in groups:
        key = f"train/{g}/episode_reward"
        assert [r[key] for r in rows] == pytest.approx([h[key] for h in result.history])
    assert rows[-1]["episodes"] == UPDATES * TINY["num_envs"]
    png = _media(run, rows[-1], "train/reward_curves", "image-file")
    assert png.suffix == ".png" and png.stat().st_size > 1000
    # No global side effect: WANDB_MODE is still what the user set.
    import os

    assert os.environ["WANDB_MODE"] == "offline"


def test_wandb_evaluate_logs_metrics_table_figure_and_settings(wandb_env, capsys):
    out = wandb_env / "evaluate"
    argv = ["evaluate", "--scheduler", "never", "triggered", "--days", "3", "--out", str(out)]
    assert main([*argv, "--logger", "wandb"]) == 0
    assert "wandb sync" in capsys.readouterr().out

    run = read_wandb_run(out)
    assert run["offline"] and run["job_type"] == "evaluate"
    assert {"scheduler=never", "scheduler=triggered"} <= set(run["tags"])
    assert run["config"]["season"]["n_days"] == 3 and run["config"]["logger"] == "wandb"
    (row,) = run["history"]
    assert row["_step"] == 0
    assert row["evaluate/never/irrigation_total_sum_zones_m"] == 0.0
    table = json.loads(_media(run, row, "evaluate/season_metrics", "table-file").read_text())
    assert table["columns"][:3] == ["scheduler", "seasons", "irrigation_total_sum_zones_m"]
    assert [r[0] for r in table["data"]] == ["never", "triggered"]
    assert _media(run, row, "evaluate/season", "image-file").stat().st_size > 1000


def test_wandb_sweep_summary_table_and_figure(wandb_env):
    from scmarl.training.sweep import (
        TRAINED,
        RunOutcome,
        SweepResult,
        log_summary,
        plan_sweep,
        write_summary,
    )

    out = wandb_env / "sweep"
    runs = plan_sweep(out, ["scmarl", "dmarl"], [0, 1], base={**TINY, "logger": "wandb"})
    for run in runs:  # finished runs without training: their metrics files
        run.run_dir.mkdir(parents=True)
        rows = [
            {"update": k, "episodes": 2 * k, "train/zone_1/episode_reward": -k * (run.seed + 1)}
            for k in (1, 2)
        ]
        (run.run_dir / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    outcomes = [RunOutcome(run, TRAINED, wall_s=1.0) for run in runs]
    summary, figure = write_summary(outcomes, out, wall_s=2.0, meta={"algos": ["scmarl", "dmarl"]})
    where = log_summary("wandb", SweepResult(out.resolve(), outcomes, summary, figure, 2.0))
    assert "wandb sync" in where

    run = read_wandb_run(out)
    assert run["job_type"] == "sweep" and {"algo=scmarl", "algo=dmarl"} <= set(run["tags"])
    assert run["config"]["algos"] == ["scmarl", "dmarl"]
    (row,) = run["history"]
    assert row["sweep/dmarl/zone_1/final_reward"] == pytest.approx(-2.25)
    table = json.loads(_media(run, row, "sweep/summary", "table-file").read_text())
    assert [r[:3] for r in table["data"]] == [["scmarl", "scmarl", 2], ["dmarl", "dmarl", 2]]
    assert _media(run, row, "sweep/reward_curves", "image-file").is_file()


def test_two_wandb_loggers_in_one_process_are_two_runs(wandb_env):
    # wandb.init returns the active run by default: seeds trained one after the other in one
    # process must not end up in one run.
    a = make_logger("wandb", wandb_env / "a", name="a", config={"seed": 0})
    b = make_logger("wandb", wandb_env / "b", name="b", config={"seed": 1})
    try:
        assert a.experiment.id != b.experiment.id
    finally:
        a.close()
        b.close()
    assert read_wandb_run(wandb_env / "b")["config"]["seed"] == 1


# ----------------------------------------------------------------------------- TensorBoard
def test_tensorboard_training_writes_curves_figure_and_config(tmp_path):
    pytest.importorskip("tensorboard")
    result = train(TrainConfig(**TINY, logger="tensorboard", out_dir=str(tmp_path)))
    acc = _events(result.run_dir / "logs")
    keys = [k for k in result.history[0] if k.endswith("/episode_reward")]
    for key in keys:
        events = acc.Scalars(key)
        assert [e.step for e in events] == list(range(1, UPDATES + 1))
        assert [e.value for e in events] == pytest.approx([h[key] for h in result.history])
    (image,) = acc.Images("train/reward_curves")
    assert image.step == UPDATES and image.width > 100
    assert json.loads(_text(acc, "config").strip("`json\n"))["algo"] == "scmarl"


def test_tensorboard_compare_logs_tables_as_markdown(tmp_path, capsys):
    pytest.importorskip("tensorboard")
    out = tmp_path / "compare"
    argv = ["compare", "--scheduler", "triggered", "never", "--seeds", "1", "--days", "3"]
    argv += ["--no-train", "--runs", str(tmp_path / "runs"), "--out", str(out)]
    assert main([*argv, "--logger", "tensorboard"]) == 0
    assert "tensorboard --logdir" in capsys.readouterr().out
    acc = _events(out / "logs")
    table = _text(acc, "compare/schedulers")
    assert table.startswith("| scheduler | seasons | training_runs |")
    assert "| triggered | 1 | 0 |" in table and "| never | 1 | 0 |" in table  # rules: no run
    assert "compare/paper_tables/text_summary" not in acc.Tags()["tensors"]  # no paper pair
    assert "| never |" in _text(acc, "compare/season_metrics")
    assert acc.Images("compare/season")[0].width > 100
    assert acc.Scalars("compare/never/irrigation_events")[0].value == 0.0


def test_missing_tensorboard_is_a_one_line_error_naming_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "tensorboard", None)  # `import tensorboard` fails
    with pytest.raises(UserError, match=r"pip install 'scmarl\[tensorboard\]'"):
        check_available("tensorboard")
    argv = ["train", *TINY_FLAGS, "--logger", "tensorboard", "--out", str(tmp_path)]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith(
        "scmarl: error: logger 'tensorboard' needs the tensorboard package: "
        "pip install 'scmarl[tensorboard]'"
    )
    assert not list(tmp_path.glob("*/checkpoints/last.pt"))  # nothing was trained


def test_markdown_table_and_unknown_logger():
    assert markdown_table(["a", "b"], [[1.0, "x|y"]]).splitlines()[-1] == "| 1 | x\\|y |"
    with pytest.raises(UserError, match="unknown logger 'mlflow'"):
        check_available("mlflow")
