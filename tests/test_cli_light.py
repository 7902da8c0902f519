"""The command line starts fast: building every parser imports no torch (or numpy, torchrl,
matplotlib, Ray), because the parsers are built from the torch-free settings classes
(:mod:`scmarl.settings`) and the torch-free algorithm registry; every settings field is a flag,
with the precedence defaults < profile < --config < flags."""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import subprocess
import sys

import pytest

from scmarl.cli import build_parser, main
from scmarl.flags import dataclass_flag_specs, skipped_fields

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
    ["advise"],
    ["serve"],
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


#: Light modules: the settings and the registries (what the parsers are built from).
LIGHT_MODULES = (
    "scmarl.settings",
    "scmarl.settings.solver",
    "scmarl.settings.estimation",
    "scmarl.settings.weather",
    "scmarl.settings.crop",
    "scmarl.settings.season",
    "scmarl.settings.env",
    "scmarl.settings.agents",
    "scmarl.settings.control",
    "scmarl.settings.surrogate",
    "scmarl.settings.alignment",
    "scmarl.settings.compare",
    "scmarl.settings.oracle",
    "scmarl.settings.checks",
    "scmarl.algorithms",
    "scmarl.training.config",
    "scmarl.schedulers.registry",
    "scmarl.bench.defaults",
)


def test_settings_and_registries_import_no_torch():
    """Every settings class and default, and the algorithm registry, without torch."""
    probe = (
        "import importlib, json, sys\n"
        f"for m in {list(LIGHT_MODULES)!r}: importlib.import_module(m)\n"
        "print(json.dumps(sorted(sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-3000:]
    loaded = set(json.loads(out.stdout.splitlines()[-1]))
    assert not [m for m in HEAVY_MODULES if m in loaded], sorted(set(HEAVY_MODULES) & loaded)


@pytest.mark.parametrize(
    "ref",
    [
        "scmarl.physics.solver:SolverConfig",
        "scmarl.estimation.ekf:EKFConfig",
        "scmarl.estimation.sensor:SensorConfig",
        "scmarl.weather.sampler:ObservationNoise",
        "scmarl.weather.forecast:ForecastNoise",
        "scmarl.evaluation.actual_field:ActualFieldConfig",
        "scmarl.evaluation.season:SeasonConfig",
        "scmarl.control.mpc:MPCConfig",
        "scmarl.schedulers.mpc:HorizonMPCConfig",
        "scmarl.surrogate.model:SurrogateConfig",
        "scmarl.envs.irrigation:IrrigationEnvConfig",
        "scmarl.evaluation.oracle:OracleConfig",
    ],
)
def test_each_settings_class_has_one_home(ref):
    """The computing modules use the class of :mod:`scmarl.settings`, not a copy of it."""
    module, name = ref.split(":")
    cls = getattr(importlib.import_module(module), name)
    assert cls.__module__.startswith("scmarl.settings."), cls.__module__
    assert getattr(importlib.import_module("scmarl.settings"), name) is cls


def test_only_the_crop_schedule_of_the_season_has_no_flag():
    from scmarl.evaluation.parsers import MPC_CONFIG_FLAGS, SEASON_CONFIG_FLAGS
    from scmarl.settings import MPCConfig, SeasonConfig, SurrogateConfig
    from scmarl.surrogate.cli import SURROGATE_CONFIG_FLAGS

    assert skipped_fields(SeasonConfig, SEASON_CONFIG_FLAGS) == ["crop_schedule"]
    assert skipped_fields(MPCConfig, MPC_CONFIG_FLAGS) == []
    assert skipped_fields(SurrogateConfig, SURROGATE_CONFIG_FLAGS) == []
    assert [s.default for s in SEASON_CONFIG_FLAGS if s.name == "ekf.r"] == [SeasonConfig().ekf.r]


def test_package_exports_are_the_homes_objects():
    """The packages export each name from its one home (no copy anywhere)."""
    from scmarl import control, envs, estimation, settings, training, weather
    from scmarl.losses import defaults, ppo
    from scmarl.training.config import TRAIN_ALGORITHMS, TrainConfig

    assert training.TrainConfig is TrainConfig and training.TRAIN_ALGORITHMS is TRAIN_ALGORITHMS
    assert ppo.DEFAULT_LR is defaults.DEFAULT_LR and ppo.SCHEDULES is defaults.SCHEDULES
    assert tuple(ppo.NEXT_DECISION_CHOICES) == defaults.NEXT_DECISIONS
    assert envs.IrrigationEnvConfig is settings.IrrigationEnvConfig
    assert estimation.EKFConfig is settings.EKFConfig
    assert control.MPCConfig is settings.MPCConfig
    assert weather.ForecastNoise is settings.ForecastNoise
    assert TRAIN_ALGORITHMS[-1] == "decentralized"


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
