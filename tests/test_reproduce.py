"""``scmarl reproduce``: the parts on tiny runs, their statistics, resuming, the report."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scmarl.reproduction.pipeline import Reproduction, reproduce
from scmarl.reproduction.protocol import ReproduceConfig, plan
from scmarl.reproduction.stats import (
    DOES_NOT_HOLD,
    HOLDS,
    INCONCLUSIVE,
    Estimate,
    nested_bootstrap,
    paired_difference,
    verdict,
    win_share,
)

#: Tiny training settings over the paper profile (seconds per run).
TINY = dict(num_envs=2, episodes=4, episode_days=3, steps_per_day=4, optimization_steps=1)
#: The parts that need no Ray, surrogate or MPC.
QUICK_PARTS = ("agents", "curves", "table2", "table1", "table3", "heldout", "generated", "oracle")


def _config(out, **kw) -> ReproduceConfig:
    base = dict(
        out_dir=out,
        seeds=2,
        min_training_seeds=2,
        noise_seeds=2,
        generated_seasons=2,
        alignment_states=64,
        heldout_seasons=(("lethbridge_cda", 2023),),
        oracle_seasons=(("lethbridge_cda", 2022),),
        season_days=6,
        train_overrides=TINY,
        parts=QUICK_PARTS,
        progress=False,
    )
    return ReproduceConfig(**(base | kw))


@pytest.fixture(scope="module")
def repro_dir(tmp_path_factory):
    """A reproduction folder whose protocol runs are trained in-process (as the sweep would)."""
    from scmarl.training import train

    out = tmp_path_factory.mktemp("repro")
    cfg = _config(out)
    for run in plan(cfg):
        train(run.config)
    reproduce(cfg, log_fn=lambda _: None)
    return out


# ----------------------------------------------------------------------------- statistics
def test_nested_bootstrap_covers_the_mean_about_95_percent():
    rng = np.random.default_rng(1)
    hits = 0
    trials = 200
    for t in range(trials):
        table = rng.normal(3.0, 1.0, size=(10, 5)) + rng.normal(0, 1.0, size=(10, 1))
        e = nested_bootstrap(table, resamples=1000, seed=t)
        hits += e.low <= 3.0 <= e.high
    assert 0.85 <= hits / trials <= 0.99


def test_paired_difference_removes_the_shared_noise():
    rng = np.random.default_rng(0)
    shared = rng.normal(0, 10.0, size=(6, 4))
    d = paired_difference(shared + 1.0, shared)
    assert d.mean == pytest.approx(1.0) and d.low == pytest.approx(1.0)
    unpaired = nested_bootstrap((shared + 1.0) - rng.permutation(shared.ravel()).reshape(6, 4))
    assert unpaired.high - unpaired.low > 1.0


def test_verdicts_and_win_share():
    assert verdict(Estimate(-1, -2, -0.5, 10, 5), "negative") == HOLDS
    assert verdict(Estimate(1, 0.5, 2, 10, 5), "negative") == DOES_NOT_HOLD
    assert verdict(Estimate(0, -1, 1, 10, 5), "positive") == INCONCLUSIVE
    assert win_share([[1.0], [5.0], [2.0]], [[2.0], [2.0], [3.0]], "lower") == pytest.approx(2 / 3)
    with pytest.raises(ValueError, match="finite"):
        nested_bootstrap([[1.0, float("nan")]])
    with pytest.raises(ValueError, match="same training seeds"):
        paired_difference([[1.0]], [[1.0], [2.0]])


def test_config_rejects_bad_values(tmp_path):
    with pytest.raises(ValueError, match="unknown parts"):
        ReproduceConfig(out_dir=tmp_path, parts=("table9",))
    with pytest.raises(ValueError, match="seeds must be >= 1"):
        ReproduceConfig(out_dir=tmp_path, seeds=0)
    with pytest.raises(ValueError, match="unknown algorithms"):
        ReproduceConfig(out_dir=tmp_path, algos=("ppo",))


# ----------------------------------------------------------------------------- the parts
def test_results_have_the_issue_layout(repro_dir):
    res = json.loads((repro_dir / "results.json").read_text())
    assert res["protocol"]["episodes"] == TINY["episodes"]
    assert res["protocol"]["training_seeds"] == [0, 1]
    t1 = res["table1"]
    assert set(t1["schedulers"]) == {"scmarl", "dmarl", "triggered", "centralized", "decentralized"}
    for metric, c in t1["comparison"].items():
        assert c["verdict"] in (HOLDS, DOES_NOT_HOLD, INCONCLUSIVE)
        d = c["difference"]
        assert d["low"] <= d["mean"] <= d["high"]
        # IWUE is undefined (None) in a season without irrigation: such seeds drop out
        assert set(c["training_seeds"]) <= {0, 1}
        if metric.startswith("irrigation"):
            assert c["training_seeds"] == [0, 1]
    a = res["table3"]["alignment"]["scmarl"]
    assert 0.0 <= a["ci95"][0] <= a["mean"] <= a["ci95"][1] <= 1.0
    assert set(res["heldout"]) == {"lethbridge_cda_2023", "pooled", "comparison", "pair"}
    assert res["heldout"]["pair"] == ["scmarl", "dmarl"]
    assert res["generated"]["scmarl"]["irrigation_mean_depth_mm"]["seasons"] == 2
    report = (repro_dir / "REPORT.md").read_text()
    assert "## Table 1" in report and "## Verdicts" in report and "## Table 3" in report
    assert (repro_dir / "figures" / "learning_curves.png").exists()
    # the oracle: every scheduler's gaps over its seasons, and the figure of them
    pooled = res["oracle_pooled"]
    assert pooled["oracle"]["seasons"] == 1
    g = pooled["schedulers"]["scmarl"]["gap_irrigation_mm"]
    assert g["mean"] == pytest.approx(
        res["oracle"]["lethbridge_cda_2022"]["scmarl"]["gap_irrigation_mm"]
    )
    assert res["oracle"]["lethbridge_cda_2022"]["scmarl"]["cost_seasons"] == 4  # 2 seeds × 2
    assert (repro_dir / "figures" / "oracle_gaps.png").exists()


def test_oracle_gaps_are_scheduler_minus_oracle(repro_dir):
    res = json.loads((repro_dir / "results.json").read_text())
    o = res["oracle"]["lethbridge_cda_2022"]
    assert o["oracle"]["cost"] >= o["oracle"]["relaxed_cost"] - 1e-9
    rows = json.loads((repro_dir / "parts" / "table1.json").read_text())["result"]["rows"]
    oracle = json.loads((repro_dir / "parts" / "oracle.json").read_text())["result"]
    oracle_depth = oracle["lethbridge_cda_2022"]["oracle"]["metrics"]["irrigation_mean_depth_mm"]
    for label in ("scmarl", "triggered"):
        depth = np.mean([r["irrigation_mean_depth_mm"] for r in rows if r["label"] == label])
        assert o[label]["gap_irrigation_mm"] == pytest.approx(depth - oracle_depth)
        # the oracle minimises this cost: no scheduler's schedule may beat it by much
        ref = o["oracle"]["cost"]
        assert o[label]["gap_cost"] >= -1e-9 - 0.05 * ref


def test_table1_numbers_are_the_seasons_numbers(repro_dir):
    """The table's mean is the mean over training seeds of each seed's mean over noise seeds,
    of seasons that are exactly what SeasonRunner gives for that agent and seed."""
    from scmarl.evaluation.metrics import season_metrics
    from scmarl.evaluation.season import SeasonRunner, load_evaluation_weather
    from scmarl.schedulers.rl import RLScheduler

    rep = Reproduction(_config(repro_dir))
    part = rep.load_part("table1")["result"]
    rows = [r for r in part["rows"] if r["label"] == "scmarl"]
    per_seed = {}
    for r in rows:
        per_seed.setdefault(r["training_seed"], []).append(r["irrigation_mean_depth_mm"])
    expected = np.mean([np.mean(v) for v in per_seed.values()])
    got = part["schedulers"]["scmarl"]["irrigation_mean_depth_mm"]["mean"]
    assert got == pytest.approx(expected)
    runner = SeasonRunner(weather=load_evaluation_weather(), config=rep.season_config())
    one = runner.run(RLScheduler.from_run(rep.finished("scmarl")[1]), seed=1, progress=False)
    want = season_metrics(one)["irrigation_mean_depth_mm"]
    stored = [r for r in rows if r["training_seed"] == 1 and r["noise_seed"] == 1]
    assert stored[0]["irrigation_mean_depth_mm"] == pytest.approx(want, rel=1e-12)


def test_a_rerun_recomputes_nothing(repro_dir, monkeypatch):
    from scmarl.evaluation.season import SeasonRunner

    before = {p.name: p.read_text() for p in (repro_dir / "parts").glob("*.json")}

    def boom(*a, **k):
        raise AssertionError("a finished season was run again")

    monkeypatch.setattr(SeasonRunner, "run_batch", boom)
    monkeypatch.setattr(SeasonRunner, "run", boom)
    reproduce(_config(repro_dir, parts=QUICK_PARTS[:-1] + ("table1",)), log_fn=lambda _: None)
    after = {p.name: p.read_text() for p in (repro_dir / "parts").glob("*.json")}
    assert before == after


def test_exported_agents_load_as_the_trained_ones(repro_dir):
    """The kept agents are the runs' agents, in smaller files that load the same way."""
    import torch

    from scmarl.training import load_decentralized_agents, load_trained_agents

    rep = Reproduction(_config(repro_dir))
    for algo in ("scmarl", "centralized"):
        run = rep.finished(algo)[0]
        kept = repro_dir / "agents" / algo / run.name
        a, b = load_trained_agents(run).agents.state_dict(), load_trained_agents(kept).agents
        assert all(torch.equal(a[k], b.state_dict()[k]) for k in a)
        old = (run / "checkpoints" / "last.pt").stat().st_size
        assert (kept / "checkpoints" / "last.pt").stat().st_size < old
    zones = load_decentralized_agents(repro_dir / "agents" / "decentralized" / "seed_0")
    assert len(zones) == 3


def test_tables_wait_for_enough_seeds(tmp_path):
    rep = Reproduction(_config(tmp_path, min_training_seeds=2))
    assert rep.run_part("table1") is None and rep.run_part("table3") is None
    assert rep.run_part("heldout") is None


def test_a_folder_without_season_files_resumes_from_its_rows(repro_dir, tmp_path, monkeypatch):
    """A folder restored without its season files (parts and kept agents only, as the
    repository keeps them): the agents count as finished runs, a grown part runs only the
    seasons it lacks, and a part whose other settings changed runs all of them again."""
    import shutil

    import scmarl.reproduction.pipeline as pipeline

    shutil.copytree(repro_dir / "parts", tmp_path / "parts")
    ran: list = []
    real = pipeline.run_jobs

    def counting(jobs, *a, **k):
        ran.extend(jobs)
        return real(jobs, *a, **k)

    monkeypatch.setattr(pipeline, "run_jobs", counting)
    cfg = _config(tmp_path, runs_dir=repro_dir / "agents", noise_seeds=3, parts=("table1",))
    assert Reproduction(cfg).finished("scmarl") == {
        s: repro_dir / "agents" / "scmarl" / f"seed_{s}" for s in (0, 1)
    }
    reproduce(cfg, log_fn=lambda _: None)
    old = json.loads((repro_dir / "parts" / "table1.json").read_text())["result"]["rows"]
    new = json.loads((tmp_path / "parts" / "table1.json").read_text())["result"]["rows"]
    assert ran and {j.noise_seed for j in ran} == {2}
    assert len(new) == len(old) + len(ran)
    assert [r for r in new if r["noise_seed"] < 2] == old
    assert {r["noise_seed"] for r in new} == {0, 1, 2}
    # another season length: no row is valid, every season runs
    ran.clear()
    reproduce(
        _config(
            tmp_path, runs_dir=repro_dir / "agents", noise_seeds=3, season_days=5, parts=("table1",)
        ),
        log_fn=lambda _: None,
    )
    assert len(ran) == len(new)


def test_alignment_keeps_experiments_whose_runs_are_not_here(repro_dir, tmp_path):
    """The retraining runs of the alignment experiments are not among the kept agents: in a
    folder without them the part keeps the stored experiments instead of dropping them."""
    import shutil

    from scmarl.reproduction.protocol import ALIGNMENT_EXPERIMENT_SEEDS, ALIGNMENT_EXPERIMENTS
    from scmarl.training import train

    full = tmp_path / "full"
    shutil.copytree(repro_dir, full)
    cfg = _config(full, parts=("alignment",), alignment_states=16)
    for name, fields in ALIGNMENT_EXPERIMENTS.items():
        out = full / "alignment_runs" / name
        for run in plan(cfg, ["scmarl"], ALIGNMENT_EXPERIMENT_SEEDS, out=out, base=dict(fields)):
            train(run.config)
    reproduce(cfg, log_fn=lambda _: None)
    stored = (full / "parts" / "alignment.json").read_text()
    experiments = json.loads(stored)["result"]["experiments"]
    assert set(experiments) == {"paper profile (baseline)", *ALIGNMENT_EXPERIMENTS}
    assert all(len(e["per_seed"]) == 2 for e in experiments.values())

    restored = tmp_path / "restored"
    shutil.copytree(full / "parts", restored / "parts")
    cfg = _config(restored, runs_dir=full / "agents", parts=("alignment",), alignment_states=16)
    reproduce(cfg, log_fn=lambda _: None)
    assert (restored / "parts" / "alignment.json").read_text() == stored


def test_every_part_is_one_declaration():
    """The protocol's part names (the CLI's choices) are the declared parts, in order, and each
    declaration names methods the one runner calls."""
    from scmarl.reproduction import pipeline, protocol

    assert tuple(pipeline.PARTS) == tuple(protocol.PARTS)
    for part in pipeline.PARTS.values():
        assert callable(getattr(pipeline.Reproduction, part.inputs))
        assert callable(getattr(pipeline.Reproduction, part.compute))
        assert part.keep in (pipeline.KEEP_BY_INPUTS, pipeline.KEEP_WHEN_CHANGED)
