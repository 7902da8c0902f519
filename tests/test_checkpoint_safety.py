"""Checkpoints never run code when loaded; their header (format, version, config hash) is checked.

The fixture ``fixtures/checkpoint_v0.1.0`` is a tiny run folder (``config.json`` and
``checkpoints/last.pt``, hidden layer of 4 units, 1 update) written by scmarl 0.1.0, the layout
before checkpoints recorded their format: it must keep loading.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

import scmarl
from scmarl.training import TrainConfig, train
from scmarl.training.checkpoint import (
    CHECKPOINT_FORMAT,
    FORMAT_KEY,
    HASH_KEY,
    VERSION_KEY,
    CheckpointVersionWarning,
    convert_checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from scmarl.training.trainer import CHECKPOINT_FILE, CONFIG_FILE, load_trained_agents

FIXTURE = Path(__file__).parent / "fixtures" / "checkpoint_v0.1.0"


class _RunsCommand:
    """An object whose unpickling runs a shell command (what a malicious checkpoint carries)."""

    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return os.system, (self.command,)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ckpt")
    cfg = TrainConfig(
        episodes=2,
        num_envs=2,
        episode_days=2,
        steps_per_day=4,
        optimization_steps=1,
        hidden=(4,),
        logger="none",
        progress=False,
        out_dir=str(out),
    )
    return train(cfg).run_dir


def _copy(run_dir: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "run"
    shutil.copytree(run_dir, dst)
    return dst


def _malicious(path: Path, marker: Path) -> None:
    ckpt = torch.load(path, weights_only=True)
    ckpt["history"] = [_RunsCommand(f"touch {marker}")]
    torch.save(ckpt, path)


def test_checkpoint_written_now_is_plain_and_carries_its_header(run_dir):
    ckpt = torch.load(run_dir / CHECKPOINT_FILE, weights_only=True)  # plain data only
    assert ckpt[FORMAT_KEY] == CHECKPOINT_FORMAT and ckpt[VERSION_KEY] == scmarl.__version__
    assert ckpt["config"]["hidden"] == [4]  # JSON-safe: tuples stored as lists
    assert json.loads(json.dumps(ckpt["config"])) == ckpt["config"]
    assert all(isinstance(v, torch.Tensor) for v in ckpt["rng"].values())
    assert len(ckpt[HASH_KEY]) == 64


def test_malicious_pickle_is_refused_without_running(run_dir, tmp_path):
    run = _copy(run_dir, tmp_path)
    marker = tmp_path / "pwned"
    _malicious(run / CHECKPOINT_FILE, marker)
    with pytest.raises(ValueError, match="refused unread") as info:
        load_checkpoint(run / CHECKPOINT_FILE)
    assert str(run / CHECKPOINT_FILE) in str(info.value) and "--trust" in str(info.value)
    with pytest.raises(ValueError, match="refused unread"):
        load_trained_agents(run)
    data = json.loads((run / CONFIG_FILE).read_text())
    data.update(out_dir=str(tmp_path), run_name="run")
    with pytest.raises(ValueError, match="refused unread"):  # resume reads it too
        train(TrainConfig.from_dict(data))
    assert not marker.exists()
    # The file really is an attack: the unrestricted unpickler runs it.
    torch.load(run / CHECKPOINT_FILE, weights_only=False)
    assert marker.exists()


def test_malicious_checkpoint_via_the_cli_is_one_line_error(run_dir, tmp_path):
    run = _copy(run_dir, tmp_path)
    marker = tmp_path / "pwned"
    _malicious(run / CHECKPOINT_FILE, marker)
    cmd = [sys.executable, "-m", "scmarl.cli", "evaluate", "--checkpoint", str(run)]
    cmd += ["--days", "2", "--seeds", "1", "--out", str(tmp_path / "ev")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("scmarl: error:") and "refused unread" in proc.stderr
    assert "Traceback" not in proc.stderr and not marker.exists()


def test_fixture_of_scmarl_0_1_0_still_loads(tmp_path):
    ckpt = load_checkpoint(FIXTURE / CHECKPOINT_FILE)  # no format key: layout 1
    assert FORMAT_KEY not in ckpt and ckpt["update"] == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no version recorded: nothing to warn about
        trained = load_trained_agents(FIXTURE)
    assert trained.config.hidden == (4,) and trained.metadata["update"] == 1
    # The agents act: one deterministic step of the policy on the env's reset state.
    from torchrl.envs import TransformedEnv

    from scmarl.training.trainer import make_env

    env = make_env(trained.config, batch_size=1)
    td = env.reset()
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        out = trained.policy(td)
    assert isinstance(env, TransformedEnv) and isinstance(out, TensorDict)
    assert torch.isfinite(out.get(("zone_1", "action"))).all()
    # Resuming the 0.1.0 run with more episodes continues it and writes the new layout.
    run = tmp_path / "v010"
    shutil.copytree(FIXTURE, run)
    cfg = {**json.loads((run / CONFIG_FILE).read_text()), "out_dir": str(tmp_path)}
    cfg.update(run_name="v010", episodes=4)
    result = train(TrainConfig.from_dict(cfg))
    assert [r["update"] for r in result.history] == [1, 2]
    assert load_checkpoint(run / CHECKPOINT_FILE)[FORMAT_KEY] == CHECKPOINT_FORMAT


def test_tampered_config_fails_the_hash(run_dir, tmp_path):
    run = _copy(run_dir, tmp_path)
    ckpt = torch.load(run / CHECKPOINT_FILE, weights_only=True)
    ckpt["config"]["lr"] = 1.0
    torch.save(ckpt, run / CHECKPOINT_FILE)
    with pytest.raises(ValueError, match="does not match the hash"):
        load_checkpoint(run / CHECKPOINT_FILE)


def test_other_version_warns_and_newer_format_fails(run_dir, tmp_path):
    run = _copy(run_dir, tmp_path)
    path = run / CHECKPOINT_FILE
    ckpt = torch.load(path, weights_only=True)
    torch.save({**ckpt, VERSION_KEY: "0.0.9"}, path)
    with pytest.warns(CheckpointVersionWarning, match="0.0.9"):
        load_checkpoint(path)
    torch.save({**ckpt, FORMAT_KEY: CHECKPOINT_FORMAT + 1}, path)
    with pytest.raises(ValueError, match="update scmarl"):
        load_checkpoint(path)


def test_config_json_must_match_the_checkpoint(run_dir, tmp_path):
    run = _copy(run_dir, tmp_path)
    data = json.loads((run / CONFIG_FILE).read_text())
    (run / CONFIG_FILE).write_text(json.dumps({**data, "lr": data["lr"] * 10}))
    with pytest.raises(ValueError, match=r"does not match the checkpoint.*lr"):
        load_trained_agents(run)
    (run / CONFIG_FILE).write_text(json.dumps({**data, "out_dir": "/elsewhere"}))
    with pytest.warns(UserWarning, match="out_dir"):
        load_trained_agents(run)


def test_damaged_file_names_itself(run_dir, tmp_path):
    run = _copy(run_dir, tmp_path)
    path = run / CHECKPOINT_FILE
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(ValueError, match="damaged or incomplete") as info:
        load_checkpoint(path)
    assert str(path) in str(info.value)


def test_trusted_file_with_objects_converts(run_dir, tmp_path):
    import numpy as np

    run = _copy(run_dir, tmp_path)
    path = run / CHECKPOINT_FILE
    ckpt = torch.load(path, weights_only=True)
    ckpt["rng"]["numpy"] = np.arange(3)  # a numpy array: not loadable with weights_only
    del ckpt[FORMAT_KEY], ckpt[VERSION_KEY], ckpt[HASH_KEY]
    torch.save(ckpt, path)
    with pytest.raises(ValueError, match="convert"):
        load_checkpoint(path)
    cmd = [sys.executable, "-m", "scmarl.training.checkpoint", "convert", str(path)]
    refused = subprocess.run(cmd, capture_output=True, text=True)
    assert refused.returncode == 2 and "--trust" in refused.stderr
    convert_checkpoint(path)
    back = load_checkpoint(path)
    assert back["rng"]["numpy"].tolist() == [0, 1, 2] and path.with_suffix(".pt.orig").exists()
    assert load_trained_agents(run).metadata["update"] == 1


def test_save_checkpoint_refuses_nothing_json_cannot_hold(tmp_path):
    with pytest.raises(TypeError):
        save_checkpoint(tmp_path / "x.pt", config={"f": object()})
