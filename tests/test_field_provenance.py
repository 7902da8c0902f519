"""What a run was trained on, and evaluating it on that (docs/reliability.md, "Fields and
weather"): the run folder's copy and hash of its field, the record of its training weather, the
runs' own field as the default of every command that evaluates runs, ``--other-field``,
``--year`` without the data folder, ``--weather-missing``, the multi-seed parent message, the
tidy label and the comparison's run counts."""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil
from pathlib import Path

import pytest
from helpers import make_field
from tiny import TINY_TRAIN

import scmarl.weather.seasons as seasons
from scmarl.cli import EXIT_USAGE, main
from scmarl.evaluation.compare_tables import comparison_tables, format_comparison
from scmarl.field import Field
from scmarl.provenance import field_sha256, file_sha256
from scmarl.training import TrainConfig, load_trained_agents, train
from scmarl.training.config import FIELD_SHA256_KEY, TRAINING_WEATHER_KEY
from scmarl.training.trainer import CONFIG_FILE, FIELD_FILE
from scmarl.weather.seasons import WEATHER_DIR_ENV, find_weather_dir

DATA_DIR = find_weather_dir(required=False)
needs_data = pytest.mark.skipif(DATA_DIR is None, reason="weather data folder not found")
#: ``scmarl train`` flags of one tiny update (tests/tiny.py's TINY_TRAIN).
TINY_FLAGS = [
    "--episodes", "2", "--num-envs", "2", "--episode-days", "2", "--steps-per-day", "4",
    "--optimization-steps", "1", "--logger", "none", "--no-progress",
]  # fmt: skip
#: Two days of season: enough to see which field a season ran on.
SHORT = ["--days", "2"]


def renamed(field: Field, names: list[str]) -> Field:
    """``field`` with its zones renamed (so a season's columns say which field it ran on)."""
    zones = [dataclasses.replace(z, name=n) for z, n in zip(field.zones, names, strict=True)]
    return Field(zones=tuple(zones), grid=field.grid)


def no_weather_data(monkeypatch, cwd: Path) -> None:
    """No data folder anywhere: neither the variable, the working directory nor the repo's."""
    monkeypatch.delenv(WEATHER_DIR_ENV, raising=False)
    monkeypatch.chdir(cwd)
    monkeypatch.setattr(seasons, "WEATHER_DIR_FROM_REPO_PARENT", cwd / "absent")


def cli_error(capsys, argv: list[str], *needles: str) -> str:
    """``main(argv)`` fails with one ``scmarl: error:`` line (exit 2) naming every needle."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(argv)
    lines = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == EXIT_USAGE, lines
    assert len(lines) == 1 and lines[0].startswith("scmarl: error: "), lines
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def schedule_columns(out: Path) -> list[str]:
    with (out / "schedule.csv").open() as f:
        return next(csv.reader(f))


@pytest.fixture(scope="module")
def csv_run(tmp_path_factory) -> dict:
    """A tiny SCMARL run trained with a *relative* ``--field-csv`` (3 zones Z1–Z3), whose
    original file was then deleted; and a 3-zone and a 4-zone field file of other fields."""
    root = tmp_path_factory.mktemp("csv_run")
    work = root / "work"
    work.mkdir()
    make_field(3).to_csv(work / "my_field.csv")
    original = (work / "my_field.csv").read_bytes()
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(work)
        assert main(["train", "--field-csv", "my_field.csv", *TINY_FLAGS, "--out", "runs",
                     "--name", "f3"]) == 0  # fmt: skip
    (work / "my_field.csv").unlink()  # the original is gone: the run keeps its copy
    other3, other4 = root / "other3.csv", root / "other4.csv"
    renamed(Field.synthetic(3, seed=9), ["A", "B", "C"]).to_csv(other3)
    Field.synthetic(4, seed=9).to_csv(other4)
    return {
        "run": work / "runs" / "f3",
        "original": original,
        "path": work / "my_field.csv",
        "other3": other3,
        "other4": other4,
    }


# ----------------------------------------------------------------------------- the run folder
def test_a_relative_field_csv_is_stored_absolute_copied_and_hashed(csv_run):
    run = csv_run["run"]
    data = json.loads((run / CONFIG_FILE).read_text())
    assert data["field_csv"] == str(csv_run["path"])  # absolute, not "my_field.csv"
    assert (run / FIELD_FILE).read_bytes() == csv_run["original"]
    assert data[FIELD_SHA256_KEY] == field_sha256(make_field(3))
    assert data[TRAINING_WEATHER_KEY]["source"] in ("historical", "generated")


def test_the_run_loads_from_another_cwd_after_the_original_was_deleted(
    csv_run, tmp_path, monkeypatch
):
    assert not csv_run["path"].exists()
    monkeypatch.chdir(tmp_path)
    trained = load_trained_agents(csv_run["run"])
    assert trained.field.zone_names == ("Z1", "Z2", "Z3")
    assert Path(trained.config.field_csv) == csv_run["run"] / FIELD_FILE
    # The run's config.json still serves as a --config file: its records are not settings.
    data = json.loads((csv_run["run"] / CONFIG_FILE).read_text())
    cfg = TrainConfig.from_dict(data | {"field_csv": str(csv_run["run"] / FIELD_FILE)})
    assert cfg.field_sha256() == data[FIELD_SHA256_KEY]


def test_a_changed_copy_is_refused_on_load(csv_run, tmp_path):
    run = tmp_path / "f3"
    shutil.copytree(csv_run["run"], run)
    make_field(3, u_max_step=1.0).to_csv(run / FIELD_FILE)
    with pytest.raises(ValueError, match="field file was changed"):
        load_trained_agents(run)


def test_the_copy_is_never_written_through_a_link(tmp_path):
    make_field(2).to_csv(tmp_path / "f.csv")
    run = tmp_path / "runs" / "r"
    run.mkdir(parents=True)
    (run / "mine.csv").write_text("not yours")
    (run / FIELD_FILE).symlink_to(run / "mine.csv")  # a link inside the folder
    cfg = TrainConfig(**TINY_TRAIN, out_dir=str(tmp_path / "runs"), run_name="r",
                      field_csv=str(tmp_path / "f.csv"))  # fmt: skip
    with pytest.raises(ValueError, match="field.csv is a link"):
        train(cfg)
    assert (run / "mine.csv").read_text() == "not yours"


def test_every_run_records_its_field_hash(tmp_path):
    for kw in ({}, {"field_zones": 2, "field_seed": 4}):
        run = train(TrainConfig(**TINY_TRAIN, out_dir=str(tmp_path), run_name=str(len(kw)), **kw))
        data = json.loads((run.run_dir / CONFIG_FILE).read_text())
        assert data[FIELD_SHA256_KEY] == TrainConfig(**kw).field_sha256()
        assert not (run.run_dir / FIELD_FILE).exists()  # a built-in field has no file
    assert data[FIELD_SHA256_KEY] == field_sha256(Field.synthetic(2, seed=4))


def test_resume_refuses_a_changed_field_file_and_accepts_a_moved_one(tmp_path):
    path, moved = tmp_path / "f.csv", tmp_path / "elsewhere" / "g.csv"
    make_field(2).to_csv(path)
    base = TINY_TRAIN | dict(out_dir=str(tmp_path / "runs"), run_name="r")
    train(TrainConfig(**base, field_csv=str(path)))
    moved.parent.mkdir()
    shutil.copy(path, moved)
    make_field(2, u_max_step=2.0).to_csv(path)  # same path, other content
    with pytest.raises(ValueError, match="field_sha256: the field's content changed"):
        train(TrainConfig(**(base | {"episodes": 4}), field_csv=str(path)))
    result = train(TrainConfig(**(base | {"episodes": 4}), field_csv=str(moved)))
    assert result.trained_updates == 1


def test_an_old_run_folder_still_loads_and_resumes_with_records(tmp_path):
    fixture = Path(__file__).parent / "fixtures" / "checkpoint_v0.1.0"
    run = tmp_path / "v010"
    shutil.copytree(fixture, run)
    assert load_trained_agents(run).field == Field.lethbridge()
    cfg = json.loads((run / CONFIG_FILE).read_text()) | {"out_dir": str(tmp_path)}
    train(TrainConfig.from_dict(cfg | {"run_name": "v010", "episodes": 4}))
    data = json.loads((run / CONFIG_FILE).read_text())
    assert data[FIELD_SHA256_KEY] == field_sha256(Field.lethbridge())
    assert load_trained_agents(run).metadata["update"] == 2


# ----------------------------------------------------------------------------- the weather
@needs_data
def test_the_training_weather_is_recorded_and_resume_refuses_other_weather(tmp_path, monkeypatch):
    monkeypatch.setenv(WEATHER_DIR_ENV, str(DATA_DIR))
    hist = train(TrainConfig(**TINY_TRAIN, out_dir=str(tmp_path), run_name="hist")).run_dir
    with_data = json.loads((hist / CONFIG_FILE).read_text())[TRAINING_WEATHER_KEY]
    assert with_data["source"] == "historical" and len(with_data["seasons"]) == 20
    first = with_data["seasons"][0]
    assert first["sha256"] == file_sha256(first["file"])
    no_weather_data(monkeypatch, tmp_path)
    gen = train(TrainConfig(**TINY_TRAIN, out_dir=str(tmp_path), run_name="gen")).run_dir
    without = json.loads((gen / CONFIG_FILE).read_text())[TRAINING_WEATHER_KEY]
    assert without["source"] == "generated" and "seasons" not in without
    assert without["generator"]["n_seasons_fitted"] == 20
    with pytest.raises(ValueError, match="other weather.*training_weather: 20 station"):
        train(TrainConfig(**(TINY_TRAIN | {"episodes": 4}), out_dir=str(tmp_path),
                          run_name="hist"))  # fmt: skip


def test_year_without_the_data_folder_is_refused_and_the_default_says_generated(
    tmp_path, monkeypatch, capsys
):
    no_weather_data(monkeypatch, tmp_path)
    cli_error(capsys, ["evaluate", "--year", "1999", *SHORT, "--out", str(tmp_path / "o")],
              "--year 1999", "data folder was not found", WEATHER_DIR_ENV, "--weather")  # fmt: skip
    out = tmp_path / "gen"
    assert main(["evaluate", "--scheduler", "never", *SHORT, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "season: a generated 2022 season" in printed and "no weather data folder" in printed
    seed = json.loads((out / "metrics.json").read_text())["never"]["seeds"][0]
    assert seed["weather_source"].startswith("generated")


def _tidy_weather(path: Path, gap: bool = False) -> Path:
    rows = ["date,tavg_c,precip_mm,et0_mm"]
    for day in range(1, 21):
        et0 = "" if gap and day == 16 else "4.0"
        rows.append(f"2022-05-{day:02d},12.0,0.0,{et0}")
    path.write_text("\n".join(rows) + "\n")
    return path


def test_a_tidy_weather_file_is_labelled_by_its_name(tmp_path, capsys):
    weather = _tidy_weather(tmp_path / "my_weather.csv")
    out = tmp_path / "o"
    assert main(["evaluate", "--weather", str(weather), "--scheduler", "never", *SHORT,
                 "--out", str(out)]) == 0  # fmt: skip
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("season:"))
    assert line.startswith("season: my_weather.csv 2022") and "None" not in line
    seed = json.loads((out / "metrics.json").read_text())["never"]["seeds"][0]
    assert seed["weather_source"] == "my_weather.csv"


def test_weather_missing_refuses_or_fills_and_is_recorded(tmp_path, capsys):
    weather = str(_tidy_weather(tmp_path / "gap.csv", gap=True))
    argv = ["evaluate", "--weather", weather, "--scheduler", "never", *SHORT]
    cli_error(capsys, [*argv, "--out", str(tmp_path / "a")], "line 17", "--weather-missing fill")
    assert main([*argv, "--weather-missing", "fill", "--print-config"]) == 0
    settings = json.loads(capsys.readouterr().out)
    assert settings["weather_missing"] == "fill" and settings["weather"]["missing"] == "fill"
    with pytest.warns(UserWarning, match="filled 1 missing"):
        assert main([*argv, "--weather-missing", "fill", "--out", str(tmp_path / "b")]) == 0


# ----------------------------------------------------------------------------- evaluation
def test_evaluate_uses_the_runs_own_field(csv_run, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["evaluate", "--checkpoint", str(csv_run["run"]), *SHORT, "--out", str(out)]) == 0
    assert "3 zones (Z1, Z2, Z3)" in capsys.readouterr().out
    columns = schedule_columns(out)
    assert "scmarl_Z1_mm" in columns and not any("MZ1" in c for c in columns)


def test_another_field_is_refused_unless_other_field(csv_run, tmp_path, capsys):
    run = str(csv_run["run"])
    base = ["evaluate", "--checkpoint", run, *SHORT, "--out", str(tmp_path / "o")]
    cli_error(capsys, [*base, "--field-csv", str(csv_run["other3"])],
              "was trained on the field file", "sha256", "--other-field")  # fmt: skip
    assert main([*base, "--field-csv", str(csv_run["other3"]), "--other-field"]) == 0
    assert "scmarl_A_mm" in schedule_columns(tmp_path / "o")
    cli_error(capsys, [*base, "--field-csv", str(csv_run["other4"]), "--other-field"],
              "even with --other-field", "trained on 3 zones and the field has 4")  # fmt: skip
    cli_error(capsys, ["evaluate", *SHORT, "--field-csv", str(tmp_path / "absent.csv")],
              "--field-csv", "absent.csv")  # fmt: skip


def test_alignment_uses_the_runs_own_field(csv_run, capsys):
    run = str(csv_run["run"])
    assert main(["alignment", "--checkpoint", run, "--n", "8", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["algo"] == "scmarl"
    cli_error(capsys, ["alignment", "--checkpoint", run, "--n", "8", "--field-csv",
                       str(csv_run["other3"])], "--other-field")  # fmt: skip
    assert main(["alignment", "--checkpoint", run, "--n", "8", "--field-csv",
                 str(csv_run["other3"]), "--other-field"]) == 0  # fmt: skip


def test_a_multi_seed_folder_names_its_seed_runs(csv_run, tmp_path, capsys):
    parent = tmp_path / "ms"
    for s in (0, 1):
        shutil.copytree(csv_run["run"], parent / f"seed_{s}")
    data = json.loads((csv_run["run"] / CONFIG_FILE).read_text()) | {"seeds": [0, 1]}
    (parent / CONFIG_FILE).write_text(json.dumps(data))
    cli_error(capsys, ["evaluate", "--checkpoint", str(parent), *SHORT],
              "multi-seed folder", "seed_0, seed_1", "--runs")  # fmt: skip
    out = tmp_path / "o"
    argv = ["evaluate", "--runs", str(parent), "--algo", "scmarl", "--scheduler", "never"]
    assert main([*argv, *SHORT, "--out", str(out)]) == 0
    assert "never_Z1_mm" in schedule_columns(out)  # the rules run on the runs' field too


def test_compare_uses_the_runs_own_field(csv_run, tmp_path, capsys):
    runs = tmp_path / "runs"
    runs.mkdir()
    (runs / "scmarl").symlink_to(csv_run["run"])
    argv = ["compare", "--scheduler", "triggered", "scmarl", "--seeds", "1", *SHORT]
    argv += ["--runs", str(runs), "--no-train"]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 0
    assert "scmarl_Z3_mm" in schedule_columns(tmp_path / "o")
    cli_error(capsys, [*argv, "--out", str(tmp_path / "p"), "--field-csv",
                       str(csv_run["other3"])], "--other-field")  # fmt: skip


def test_sweep_and_reproduce_store_the_field_file_absolute(csv_run, tmp_path, monkeypatch, capsys):
    from scmarl.reproduction.pipeline import Reproduction
    from scmarl.reproduction.protocol import ReproduceConfig, plan

    monkeypatch.chdir(csv_run["other3"].parent)
    assert main(["sweep", "--field-csv", "other3.csv", "--print-config"]) == 0
    (cfg,) = json.loads(capsys.readouterr().out).values()
    assert cfg["field_csv"] == str(csv_run["other3"])
    rep = ReproduceConfig(out_dir=tmp_path / "rep", field_csv="other3.csv", seeds=1)
    assert {r.config.field_csv for r in plan(rep)} == {str(csv_run["other3"])}
    # Without --field-csv a reproduction takes the field its runs were trained on.
    bare = ReproduceConfig(out_dir=tmp_path / "rep2", seeds=1, algos=("scmarl",))
    shutil.copytree(csv_run["run"], plan(bare)[0].run_dir)
    assert Reproduction(bare).field.zone_names == ("Z1", "Z2", "Z3")


# ----------------------------------------------------------------------------- compare tables
def test_the_footnote_counts_each_sides_runs_and_warns_when_they_differ():
    def seasons_of(runs: list[str | None]) -> list[dict]:
        return [
            {"training_run": r, "irrigation_total_sum_zones_m": 0.5} for r in runs for _ in "ab"
        ]

    per = {"scmarl": seasons_of(["r0", "r1"]), "dmarl": seasons_of(["d0"]),
           "triggered": seasons_of([None])}  # fmt: skip
    doc = comparison_tables(per)
    runs = {n: s["training_runs"] for n, s in doc["schedulers"].items()}
    assert runs == {"scmarl": 2, "dmarl": 1, "triggered": 0}
    md = format_comparison(doc)
    assert (
        "scmarl 4 seasons: 2 training run(s)" in md and "dmarl 2 seasons: 1 training run(s)" in md
    )
    assert "**Warning**: scmarl rests on 2 training run(s) and dmarl on 1" in md
    assert len(doc["warnings"]) == 1
    equal = comparison_tables({"scmarl": seasons_of(["r0"]), "dmarl": seasons_of(["d0"])})
    assert equal["warnings"] == [] and "Warning" not in format_comparison(equal)
