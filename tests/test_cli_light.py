"""The command line starts fast: building every parser imports no torch (or numpy, torchrl,
matplotlib, Ray), and the light copies the parsers use stay equal to their originals; every
settings field is a flag, with the precedence defaults < profile < --config < flags."""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import subprocess
import sys

import pytest

from scmarl import cli_defaults
from scmarl.cli import build_parser, main
from scmarl.flags import dataclass_flag_specs, format_specs, skipped_fields

#: Modules the parsers must not import (each costs from 0.1 s to seconds).
HEAVY_MODULES = (
    "torch",
    "torchrl",
    "tensordict",
    "numpy",
    "scipy",
    "matplotlib",
    "numba",
    "ray",
    "tqdm",
    "wandb",
    "gymnasium",
)
#: Every command whose ``--help`` must stay fast.
HELP_COMMANDS = (
    [],
    ["train"],
    ["sweep"],
    ["evaluate"],
    ["alignment"],
    ["demo"],
    ["compare"],
    ["surrogate"],
    ["surrogate", "train"],
    ["surrogate", "evaluate"],
    ["bench", "solver"],
    ["bench", "env"],
)

_PROBE = """
import contextlib, io, json, sys
import scmarl.cli
scmarl.cli.build_parser()
for argv in json.loads(sys.argv[1]):
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            scmarl.cli.build_parser().parse_args([*argv, "--help"])
        except SystemExit as e:
            assert e.code == 0, (argv, e.code)
print(json.dumps(sorted(sys.modules)))
"""


def test_building_the_parsers_and_every_help_imports_no_torch():
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", _PROBE, json.dumps(HELP_COMMANDS)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    loaded = set(json.loads(out.stdout.splitlines()[-1]))
    imported = {
        line.rsplit("|", 1)[-1].strip()
        for line in out.stderr.splitlines()
        if line.startswith("import time:")
    }
    for name in HEAVY_MODULES:
        assert name not in loaded and name not in imported, (
            f"building the scmarl parsers imports {name}: import it inside the handler instead"
        )


def _original(ref: str):
    module, name = ref.split(":")
    value = getattr(importlib.import_module(module), name)
    return tuple(value) if isinstance(value, dict) else value


@pytest.mark.parametrize("name", sorted(cli_defaults.COPIED_FROM))
def test_light_constants_equal_their_originals(name):
    assert getattr(cli_defaults, name) == _original(cli_defaults.COPIED_FROM[name]), (
        f"scmarl.cli_defaults.{name} differs from {cli_defaults.COPIED_FROM[name]}: copy it"
    )


@pytest.mark.parametrize("name", sorted(cli_defaults.SPECS_FROM))
def test_light_flag_specs_equal_the_dataclass(name):
    """Fails when a field is added to (or changed in) the dataclass but not the light copy."""
    real = dataclass_flag_specs(_original(cli_defaults.SPECS_FROM[name]))
    copy = list(getattr(cli_defaults, name))
    assert copy == real, f"update scmarl.cli_defaults.{name} to:\n{format_specs(real)}"


def test_only_the_crop_schedule_of_the_season_has_no_flag():
    from scmarl.control.mpc import MPCConfig
    from scmarl.evaluation.season import SeasonConfig
    from scmarl.surrogate.model import SurrogateConfig

    assert skipped_fields(SeasonConfig, cli_defaults.SEASON_CONFIG_FLAGS) == ["crop_schedule"]
    assert skipped_fields(MPCConfig, cli_defaults.MPC_CONFIG_FLAGS) == []
    assert skipped_fields(SurrogateConfig, cli_defaults.SURROGATE_CONFIG_FLAGS) == []


def test_moved_names_are_the_same_objects():
    from scmarl.losses import defaults, ppo
    from scmarl.training import TrainConfig as from_package
    from scmarl.training.config import TrainConfig
    from scmarl.training.trainer import LOGGERS, TRAIN_ALGORITHMS, training_field
    from scmarl.training.trainer import TrainConfig as from_trainer

    assert from_package is TrainConfig and from_trainer is TrainConfig
    assert ppo.DEFAULT_LR is defaults.DEFAULT_LR and ppo.SCHEDULES is defaults.SCHEDULES
    assert tuple(ppo.NEXT_DECISION_CHOICES) == defaults.NEXT_DECISIONS
    assert LOGGERS and TRAIN_ALGORITHMS[-1] == "decentralized" and training_field().n_zones == 3


def _options(argv: list[str]) -> set[str]:
    """The option strings of a sub-command's parser."""
    parser = build_parser()
    for word in argv:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[word]
    return {o for a in parser._actions for o in a.option_strings}


def test_every_settings_field_is_a_flag():
    from scmarl.control.mpc import MPCConfig
    from scmarl.evaluation.season import SeasonConfig
    from scmarl.surrogate.model import SurrogateConfig
    from scmarl.training.config import SWEEP_MANAGED_FIELDS, TrainConfig

    def flag(name):
        return "--" + name.replace("_", "-")

    train, sweep = _options(["train"]), _options(["sweep"])
    for f in dataclasses.fields(TrainConfig):
        assert flag(f.name) in train, f.name
        if f.name not in SWEEP_MANAGED_FIELDS:
            assert flag(f.name) in sweep, f.name
    assert {"--envs", "--out", "--name", "--no-progress", "--print-config"} <= train
    season = [s.name for s in dataclass_flag_specs(SeasonConfig)]
    for command in (["evaluate"], ["compare"]):
        options = _options(command)
        assert {flag(n) for n in season} <= options and "--days" in options
        assert {"--allow-extreme-weather", "--print-config"} <= options
    assert {"--ekf.q", "--weather-noise.enabled", "--no-weather-noise.enabled"} <= options
    compare = _options(["compare"])
    assert {"--mpc." + f.name.replace("_", "-") for f in dataclasses.fields(MPCConfig)} <= compare
    surrogate = _options(["surrogate", "train"])
    assert {flag(f.name) for f in dataclasses.fields(SurrogateConfig)} <= surrogate


def _printed(capsys, argv: list[str]):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_train_flags_precedence_and_print_config(tmp_path, capsys):
    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps({"profile": "legacy", "lr": 1e-4, "epochs": 3, "gamma": 0.9}))
    argv = ["train", "--config", str(cfg), "--epochs", "5", "--hidden", "32", "16"]
    argv += ["--max-grad-norm", "none", "--no-normalize-advantage", "--envs", "8"]
    argv += ["--env-kwargs", '{"r_u": 1.0}', "--steps-per-day", "6", "--print-config"]
    data = _printed(capsys, argv)
    assert data["profile"] == "legacy" and data["schedule"] == "minibatch-epochs"  # profile
    assert (data["lr"], data["gamma"]) == (1e-4, 0.9)  # the file's
    assert (data["epochs"], data["hidden"], data["max_grad_norm"]) == (5, [32, 16], None)  # flags
    assert (data["normalize_advantage"], data["num_envs"], data["env_kwargs"]) == (
        False,
        8,
        {"r_u": 1.0},
    )
    assert data["steps_per_day"] == 6 and data["episodes"] == 9800  # defaults stay
    assert not (tmp_path / "runs").exists() and not list(tmp_path.glob("*_seed0"))
    assert _printed(capsys, ["train", "--profile", "paper", "--print-config"])["lr"] == 1e-5


def test_sweep_flags_sit_below_set_and_print_every_run(tmp_path, capsys):
    argv = ["sweep", "--out", str(tmp_path / "o"), "--seeds", "0-1", "--episodes", "64"]
    data = _printed(capsys, [*argv, "--set", "lr=1e-5,3e-4", "--epochs", "3", "--print-config"])
    assert sorted(data) == [f"scmarl__lr={v}/seed_{s}" for v in ("1e-5", "3e-4") for s in (0, 1)]
    assert {(c["lr"], c["episodes"], c["epochs"]) for c in data.values()} == {
        (1e-5, 64, 3),
        (3e-4, 64, 3),
    }
    assert not (tmp_path / "o").exists()
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--set", "lr=1e-5,3e-4", "--lr", "1e-3", "--print-config"])
    assert exc.value.code == 2
    assert "lr: given as a flag and as --set" in capsys.readouterr().err


def test_season_and_mpc_flags_build_the_configs(capsys):
    argv = ["evaluate", "--days", "3", "--ekf.q", "1e-3", "--no-weather-noise.enabled"]
    argv += ["--start", "06-01", "--estimator", "open_loop", "--solver.steps-per-day", "12"]
    season = _printed(capsys, [*argv, "--print-config"])["season"]
    assert (season["n_days"], season["start"], season["estimator"]) == (3, [6, 1], "open_loop")
    assert season["ekf"]["q"] == 1e-3 and season["ekf"]["r"] == 6.4e-07
    assert season["weather_noise"]["enabled"] is False
    assert (season["solver"]["steps_per_day"], season["solver"]["time_stepping"]) == (12, "fixed")
    argv = ["compare", "--horizon", "7", "--mpc.q-hi", "5", "--mpc.method", "lbfgsb"]
    doc = _printed(capsys, [*argv, "--forecast-noise.kc-std-per-lead", "0.1", "--print-config"])
    assert doc["season"]["forecast_horizon"] == 7  # --horizon, unless --forecast-horizon
    assert doc["season"]["forecast_noise"]["kc_std_per_lead"] == 0.1
    assert (doc["mpc"]["q_hi"], doc["mpc"]["method"], doc["mpc"]["r_u"]) == (5.0, "lbfgsb", 9000.0)
    doc = _printed(capsys, ["compare", "--forecast-horizon", "none", "--print-config"])
    assert doc["season"]["forecast_horizon"] is None and doc["mpc"] is None
