"""The reproduction's ``beyond`` part on tiny runs: methods, oracle gaps, resuming, report."""

from __future__ import annotations

import json

import pytest

from scmarl.reproduction import beyond as by
from scmarl.reproduction import protocol
from scmarl.reproduction.pipeline import Reproduction, reproduce
from scmarl.reproduction.protocol import BeyondMethod, ReproduceConfig, plan

TINY = dict(num_envs=2, episodes=4, episode_days=3, steps_per_day=4, optimization_steps=1)
#: A BC method small enough for a test: two teacher windows, a short search, a few epochs.
TINY_BC = dict(windows=2, tail_days=2, teacher_max_moves=2, teacher_time_budget_s=0.5, bc_epochs=3)
METHODS = {
    "scmarl[forecast3]": BeyondMethod("scmarl", train={"env_kwargs": {"forecast_days": 3}}),
    "scmarl[bc]": BeyondMethod("scmarl", imitation=TINY_BC, ppo=False),
    # a method kept off the generated seasons (as the forecast MPC is)
    "rule[heldout]": BeyondMethod("triggered", algo=None, ppo=False, generated=False),
}


def test_every_method_label_has_a_folder_tag_and_a_known_scheduler():
    from scmarl.schedulers.registry import scheduler_entry

    tags = {by.method_tag(lb) for lb in protocol.BEYOND_METHODS}
    assert len(tags) == len(protocol.BEYOND_METHODS)
    for label, m in protocol.BEYOND_METHODS.items():
        scheduler_entry(m.scheduler)
        if m.imitation is not None and m.ppo:  # BC + PPO starts from the BC method's runs
            start = m.bc_label(label)
            assert start != label and not protocol.BEYOND_METHODS[start].ppo


def _config(out, **kw) -> ReproduceConfig:
    base = dict(
        out_dir=out,
        seeds=2,
        algos=("scmarl",),
        min_training_seeds=1,
        heldout_seasons=(("lethbridge_cda", 2023),),
        season_days=12,
        train_overrides=TINY,
        parts=("beyond",),
        progress=False,
        beyond_seeds=2,
        beyond_methods=tuple(METHODS),
        beyond_generated=1,
    )
    return ReproduceConfig(**(base | kw))


@pytest.fixture(scope="module")
def methods():
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(protocol, "BEYOND_METHODS", METHODS)
        yield METHODS


@pytest.fixture(scope="module")
def beyond_dir(tmp_path_factory, methods):
    """A folder with paper-SCMARL runs, the methods' runs (PPO in-process, as the sweep would,
    BC through the part's own trainer) and the beyond part computed."""
    from scmarl.training import train

    out = tmp_path_factory.mktemp("beyond")
    cfg = _config(out)
    for run in plan(cfg):
        train(run.config)
    rep = Reproduction(cfg)
    runs = rep.beyond_runs()
    for s in runs.seeds():
        train(runs.ppo_plan("scmarl[forecast3]", s).config)
    runs.train(["scmarl[bc]"])  # BC only: no sweep to start
    reproduce(cfg, log_fn=lambda _: None)
    return out


def _part(out) -> dict:
    return json.loads((out / "parts" / "beyond.json").read_text())


def test_the_part_reports_every_scheduler_on_heldout_and_generated(beyond_dir):
    res = json.loads((beyond_dir / "results.json").read_text())["beyond"]
    assert "rows" not in res
    assert res["seeds"] == {
        "scmarl": [0, 1],
        "triggered": [None],
        "scmarl[forecast3]": [0, 1],
        "scmarl[bc]": [0, 1],
        "rule[heldout]": [None],
    }
    for name, seasons in (("heldout", 1), ("generated", 1)):
        summary = res[name]["schedulers"]
        assert set(summary) == set(res["seeds"]) - (
            {"rule[heldout]"} if name == "generated" else set()
        )
        for label, s in summary.items():
            e = s["relative_extra_cost"]
            assert e["low"] <= e["mean"] <= e["high"] and e["seasons"] == seasons
            assert ("minus_scmarl" in s) == (label != "scmarl")
        t = res[name]["target"]
        best = min(
            ("scmarl[forecast3]", "scmarl[bc]"),
            key=lambda lb: summary[lb]["relative_extra_cost"]["mean"],
        )
        assert t["best_learned"] == best
        assert t["cost_met"] == (t["relative_extra_cost"] <= by.TARGET_RELATIVE_COST)
    assert set(res["decision_time"]) == set(res["seeds"])
    assert res["training"]["scmarl[bc]"]["runs_timed"] == 2
    assert res["training"]["scmarl[bc]"]["minutes_per_run"] > 0
    report = (beyond_dir / "REPORT.md").read_text()
    assert "## Beyond the paper: schedulers closer to the optimum" in report
    assert (beyond_dir / "figures" / "beyond_oracle_gap.png").stat().st_size > 0


def test_each_cost_is_the_stored_schedule_scored_against_its_oracle(beyond_dir):
    """Recompute every held-out row's relative extra cost from its season file and the stored
    oracle, and the summary's mean and paired difference from those."""
    from scmarl.control.season_model import SeasonZoneModel
    from scmarl.control.season_search import schedule_cost
    from scmarl.evaluation.compare import load_stored_season
    from scmarl.evaluation.season import SeasonRunner, load_evaluation_weather
    from scmarl.reproduction.seasons import SeasonJob

    cfg = _config(beyond_dir)
    rep = Reproduction(cfg)
    key = "lethbridge_cda_2023"
    oracle = json.loads((beyond_dir / "seasons" / "oracle_12days" / f"{key}.json").read_text())
    ref = oracle["summary"]["cost"]
    runner = SeasonRunner(
        weather=load_evaluation_weather("lethbridge_cda", 2023), config=rep.season_config()
    )
    model = SeasonZoneModel.from_runner(runner)
    rows = [r for r in _part(beyond_dir)["result"]["rows"] if r["weather"] == key]
    assert len(rows) == 2 + 1 + 2 + 2 + 1
    rel: dict[str, list[float]] = {}
    for r in rows:
        job = SeasonJob(r["label"], "", None, r["training_seed"], r["noise_seed"], key)
        res = load_stored_season(rep.season_dir("beyond") / job.file_name())
        cost = float(schedule_cost(model, res.decision, res.irrigation_mm))
        assert r[by.COST_KEY] == pytest.approx(cost, rel=1e-12)
        rel.setdefault(r["label"], []).append((cost - ref) / ref)
    summary = _part(beyond_dir)["result"]["heldout"]["schedulers"]
    means = {lb: sum(v) / len(v) for lb, v in rel.items()}
    for label, m in means.items():
        assert summary[label]["relative_extra_cost"]["mean"] == pytest.approx(m)
    d = summary["scmarl[bc]"]["minus_scmarl"]["relative_extra_cost"]["mean"]
    assert d == pytest.approx(means["scmarl[bc]"] - means["scmarl"])


def test_generated_seasons_use_one_training_seed_each_round_robin(beyond_dir):
    rows = [r for r in _part(beyond_dir)["result"]["rows"] if r["weather"] == "generated_000"]
    by_label = {r["label"]: r["training_seed"] for r in rows}
    assert by_label == {"scmarl": 0, "triggered": None, "scmarl[forecast3]": 0, "scmarl[bc]": 0}


def test_a_restored_folder_grows_without_rerunning_its_seasons(beyond_dir, tmp_path, methods):
    """Without season files (as the repository keeps it), one more noise seed runs only the
    new seasons; the old rows keep their costs. The runs are found at the copy's paths."""
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(beyond_dir, out)
    shutil.rmtree(out / "seasons" / "beyond_12days")
    key = ("label", "training_seed", "noise_seed", "weather")
    before = {tuple(r[k] for k in key): r for r in _part(beyond_dir)["result"]["rows"]}
    reproduce(_config(out, heldout_noise_seeds=2), log_fn=lambda _: None)
    rows = _part(out)["result"]["rows"]
    files = sorted(p.name for p in (out / "seasons" / "beyond_12days").iterdir())
    assert len(files) == 2 + 1 + 2 + 2 + 1 and all("noise1" in f for f in files)
    assert len(rows) == len(before) + len(files)
    for r in rows:
        assert r[by.COST_KEY] is not None
        if tuple(r[k] for k in key) in before:
            assert r[by.COST_KEY] == before[tuple(r[k] for k in key)][by.COST_KEY]


def test_the_config_and_cli_refuse_unknown_methods(tmp_path, capsys):
    from scmarl.cli import main

    with pytest.raises(ValueError, match="unknown beyond methods"):
        ReproduceConfig(out_dir=tmp_path, beyond_methods=("scmarl[magic]",))
    with pytest.raises(ValueError, match="beyond_generated"):
        ReproduceConfig(out_dir=tmp_path, beyond_generated=-1)
    with pytest.raises(SystemExit):
        main(["reproduce", "--out", str(tmp_path / "r"), "--beyond-methods", "scmarl[magic]"])
    assert "invalid choice" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_a_bc_run_with_other_settings_is_refused_not_counted(beyond_dir, tmp_path, methods):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(beyond_dir / "beyond_runs", out / "beyond_runs")
    shutil.copytree(beyond_dir / "runs", out / "runs")
    runs = Reproduction(_config(out)).beyond_runs()
    assert sorted(runs.finished("scmarl[bc]")) == [0, 1]
    path = runs.bc_dir("scmarl[bc]", 1) / "config.json"
    saved = json.loads(path.read_text())
    saved["imitation"]["settings"]["bc_epochs"] += 1
    path.write_text(json.dumps(saved))
    with pytest.raises(ValueError, match="bc_epochs: 4 → 3"):
        Reproduction(_config(out)).beyond_runs().finished("scmarl[bc]")


def test_the_kept_agents_count_as_finished_runs_in_a_new_folder(beyond_dir, tmp_path, methods):
    """The agents part keeps the methods' agents alone; copied to another folder's
    ``beyond_runs`` they are the same finished runs, with the same decisions."""
    import shutil

    import torch

    from scmarl.training import load_trained_agents

    reproduce(_config(beyond_dir, parts=("agents",)), log_fn=lambda _: None)
    kept = beyond_dir / by.BEYOND_AGENTS_DIR
    out = tmp_path / "new"
    shutil.copytree(kept, out / by.BEYOND_RUNS_DIR)
    shutil.copytree(beyond_dir / "runs", out / "runs")
    old = Reproduction(_config(beyond_dir)).beyond_runs()
    new = Reproduction(_config(out)).beyond_runs()
    for label in ("scmarl[forecast3]", "scmarl[bc]"):
        assert sorted(new.finished(label)) == sorted(old.finished(label)) == [0, 1]
    a = load_trained_agents(old.finished("scmarl[forecast3]")[1])
    b = load_trained_agents(new.finished("scmarl[forecast3]")[1])
    for (ka, va), (kb, vb) in zip(
        a.agents.state_dict().items(), b.agents.state_dict().items(), strict=True
    ):
        assert ka == kb and torch.equal(va, vb)
    size = sum(f.stat().st_size for f in kept.rglob("*") if f.is_file())
    full = sum(f.stat().st_size for f in (beyond_dir / by.BEYOND_RUNS_DIR).rglob("*.pt"))
    assert size < full  # no optimiser state


def test_a_grown_part_scores_only_its_new_seasons(beyond_dir, tmp_path, methods, monkeypatch):
    """With the season files there, the old rows are re-read from them and keep their kept
    costs: only the new noise seed's schedules are scored."""
    import shutil

    from scmarl.control import season_search

    out = tmp_path / "copy"
    shutil.copytree(beyond_dir, out)
    scored = []
    real = season_search.schedule_cost
    monkeypatch.setattr(
        season_search, "schedule_cost", lambda *a, **k: scored.append(1) or real(*a, **k)
    )
    reproduce(_config(out, heldout_noise_seeds=2), log_fn=lambda _: None)
    new = [r for r in _part(out)["result"]["rows"] if r["noise_seed"] == 1]
    assert len(new) == 2 + 1 + 2 + 2 + 1
    assert len(scored) == len(new)
