"""The committed bad-input corpus (``tests/data/bad_inputs/corpus.json``): every case is one line
``scmarl: error: ...`` and exit 2, never a traceback, and creates no output folder.

``python benchmarks/bad_input_corpus.py`` reruns the whole corpus and prints the count of
tracebacks (0); ``tests/data/bad_inputs/make_corpus.py`` writes the corpus.
"""

from __future__ import annotations

import base64
import json
import shutil
from pathlib import Path

import pytest

from scmarl.cli import main

CORPUS_DIR = Path(__file__).parent / "data" / "bad_inputs"
EXAMPLE = Path(__file__).parents[1] / "examples" / "own_field"
#: The good example files a case may name with a placeholder.
PLACEHOLDERS = {
    "{field}": "field.csv",
    "{weather}": "weather.csv",
    "{sensors}": "sensors.csv",
    "{forecast}": "forecast.csv",
    "{irrigation}": "irrigation.csv",
}


def load_corpus() -> list[dict]:
    return json.loads((CORPUS_DIR / "corpus.json").read_text())


def stage(case: dict, folder: Path) -> list[str]:
    """Write the case's files into ``folder``; its command line with placeholders filled."""
    for placeholder, name in PLACEHOLDERS.items():
        if any(placeholder in a for a in case["argv"]):
            shutil.copy(EXAMPLE / name, folder / name)
    for rel, text in case["files"].items():
        path = folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if text.startswith("b64:"):
            path.write_bytes(base64.b64decode(text[4:]))
        else:
            path.write_text(text)
    argv = list(case["argv"])
    for placeholder, name in PLACEHOLDERS.items():
        argv = [a.replace(placeholder, name) for a in argv]
    return argv


CASES = load_corpus()


def test_the_corpus_is_the_one_its_script_writes():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_corpus", CORPUS_DIR / "make_corpus.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.cases() == CASES, "run tests/data/bad_inputs/make_corpus.py"
    assert len(CASES) >= 100


@pytest.mark.parametrize("case", CASES, ids=[c["id"] for c in CASES])
def test_every_bad_input_is_one_line_and_exit_2(case, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = stage(case, tmp_path)
    before = {p.relative_to(tmp_path) for p in tmp_path.rglob("*")}
    with pytest.raises(SystemExit) as exc:  # any other exception is a traceback: the test fails
        main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.strip().splitlines() if not line.startswith("scmarl train: ")]
    assert exc.value.code == 2, err
    assert "Traceback" not in err
    assert lines and lines[-1].startswith("scmarl: error: "), err
    assert len([line for line in lines if line.startswith("scmarl: error: ")]) == 1, err
    assert not (tmp_path / "out").exists(), "an output folder was created before the error"
    for name in case.get("must_not_exist", []):
        assert not (tmp_path / name).exists()
    assert {p.relative_to(tmp_path) for p in tmp_path.rglob("*")} <= before | {Path("out")}
