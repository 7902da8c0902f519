"""``scmarl compare``: inputs (:mod:`~scmarl.evaluation.compare_inputs`), stored seasons
(:mod:`~scmarl.evaluation.compare`), the comparison tables
(:mod:`~scmarl.evaluation.compare_tables`)."""

import json
from pathlib import Path

import pytest

from scmarl.evaluation import compare as cmp
from scmarl.evaluation.compare_inputs import ensure_inputs, missing_inputs
from scmarl.evaluation.compare_tables import comparison_tables, format_comparison, write_comparison
from scmarl.evaluation.metrics import season_metrics
from scmarl.evaluation.season import SeasonConfig
from scmarl.schedulers.context import SchedulerContext
from scmarl.schedulers.registry import build_scheduler

SHORT = SeasonConfig(n_days=2, forecast_horizon=3, progress=False)


def _metrics(water, iwue):
    return {
        "irrigation_total_sum_zones_m": water,
        "irrigation_mean_depth_m": water / 3,
        "iwue_paper_kg_m3": iwue,
        "iwue_physical_kg_m3": 3 * iwue,
        "yield_field_kg_m2": water * iwue,
        "irrigation_events": 10,
        "band_violation_integral_total": 0.1,
    }


def test_comparison_tables_relative_differences_and_orderings():
    per = {
        "scmarl+mpc": [_metrics(0.70, 1.20), _metrics(0.72, 1.16)],
        "lb-ma-mpc": [_metrics(0.80, 1.00), _metrics(0.80, 1.00)],
        "scmarl": [_metrics(0.90, 1.0)],
        "dmarl": [_metrics(0.85, 1.1)],
    }
    doc = comparison_tables(per)
    t4 = doc["tables"]["Table 4: SCMARL + MPC vs LB-MA-MPC"]
    assert t4["water_rel_diff_pct"] == pytest.approx(100 * (0.71 - 0.80) / 0.80)
    assert t4["iwue_rel_diff_pct"] == pytest.approx(18.0)
    assert t4["less_water_holds"] and t4["higher_iwue_holds"]
    assert t4["paper"]["water_rel_diff_pct"] == pytest.approx(-3.97, abs=0.01)
    t1 = doc["tables"]["Table 1: SCMARL alone vs DMARL"]
    assert not t1["less_water_holds"] and not t1["higher_iwue_holds"]
    assert doc["schedulers"]["scmarl+mpc"]["iwue_paper_kg_m3"]["std"] == pytest.approx(0.02)
    md = format_comparison(doc, "test")
    assert "does not hold" in md and "-4.0 %" in md and "| scmarl+mpc |" in md


def test_missing_inputs_and_no_train_message(tmp_path):
    ctx = SchedulerContext(runs_dir=tmp_path)
    assert missing_inputs(["triggered"], ctx) == []
    assert missing_inputs(["lb-ma-mpc", "scmarl+mpc"], ctx) == [
        "decentralized",
        "surrogate",
        "scmarl",
    ]
    with pytest.raises(SystemExit, match="scmarl train --algo dmarl"):
        ensure_inputs(["dmarl"], ctx, allow_training=False)
    with pytest.raises(ValueError, match="unknown scheduler"):
        build_scheduler("mpc", ctx)


def test_missing_agents_are_trained_then_compared(tmp_path, tiny_runs):
    runs = tmp_path / "runs"
    runs.mkdir()
    (runs / "scmarl").symlink_to(tiny_runs["scmarl"])
    ctx = SchedulerContext(runs_dir=runs)
    tiny = dict(episodes=2, num_envs=2, episode_days=2, steps_per_day=2, optimization_steps=1)
    tiny.update(logger="none", progress=False)
    messages = []
    ensure_inputs(["scmarl", "dmarl"], ctx, train_overrides=tiny, log=messages.append)
    assert len(messages) == 1 and "dmarl" in messages[0]
    assert missing_inputs(["scmarl", "dmarl"], ctx) == []
    out = tmp_path / "out"
    names = ["triggered", "scmarl", "dmarl"]
    res = cmp.run_comparison(names, ctx, seeds=2, config=SHORT, out_dir=out, progress=False)
    assert {k: len(v) for k, v in res.items()} == {n: 2 for n in names}
    assert res["dmarl"][1].seed == 1 and res["dmarl"][0].scheduler == "dmarl"
    paths = write_comparison(res, out, "two days")
    doc = json.loads(paths["comparison_json"].read_text())
    assert list(doc["tables"]) == ["Table 1: SCMARL alone vs DMARL"]
    assert paths["figure_table1"].exists()
    assert "Table 1" in paths["comparison_md"].read_text()


def test_stored_seasons_are_reused(tmp_path, monkeypatch):
    ctx = SchedulerContext(runs_dir=tmp_path)
    out = tmp_path / "out"
    first = cmp.run_comparison(["never"], ctx, seeds=1, config=SHORT, out_dir=out, progress=False)

    def boom(*a, **k):
        raise AssertionError("a stored season was recomputed")

    monkeypatch.setattr(cmp, "store_season", boom)
    again = cmp.run_comparison(["never"], ctx, seeds=1, config=SHORT, out_dir=out, progress=False)
    assert (again["never"][0].theta_rz_true == first["never"][0].theta_rz_true).all()
    with pytest.raises(AssertionError, match="recomputed"):
        cmp.run_comparison(
            ["never"], ctx, seeds=1, config=SHORT, out_dir=out, progress=False, resume=False
        )


def test_many_training_runs_per_algorithm(tmp_path, tiny_runs, monkeypatch):
    """runs/scmarl/seed_k layouts: one season per training run × noise seed, in one batch."""
    runs = tmp_path / "runs"
    (runs / "scmarl").mkdir(parents=True)
    for i in range(2):
        (runs / "scmarl" / f"seed_{i}").symlink_to(tiny_runs["scmarl"])
    ctx = SchedulerContext(runs_dir=runs)
    assert [p.name for p in ctx.training_runs("scmarl")] == ["seed_0", "seed_1"]
    assert missing_inputs(["scmarl"], ctx) == []
    out = tmp_path / "out"
    names = ["triggered", "scmarl"]
    res = cmp.run_comparison(names, ctx, seeds=2, config=SHORT, out_dir=out, progress=False)
    assert len(res["scmarl"]) == 4 and len(res["triggered"]) == 2
    assert [r.seed for r in res["scmarl"]] == [0, 1, 0, 1]
    assert [Path(r.training_run).name for r in res["scmarl"]] == ["seed_0"] * 2 + ["seed_1"] * 2
    stored = sorted(p.name for p in (out / "seasons").glob("scmarl*.pt"))
    assert stored == [f"scmarl_run{i}_seed{s}.pt" for i in range(2) for s in range(2)]
    doc = comparison_tables({n: [season_metrics(r) for r in v] for n, v in res.items()})
    assert doc["schedulers"]["scmarl"]["training_runs"] == 2

    def boom(*a, **k):
        raise AssertionError("a stored season was recomputed")

    monkeypatch.setattr(cmp, "store_season", boom)
    again = cmp.run_comparison(names, ctx, seeds=2, config=SHORT, out_dir=out, progress=False)
    assert (again["scmarl"][3].theta_rz_true == res["scmarl"][3].theta_rz_true).all()


def test_compare_command(tmp_path, capsys):
    from scmarl.cli import main

    out = tmp_path / "out"
    argv = ["compare", "--scheduler", "triggered", "never", "--seeds", "1", "--days", "2"]
    argv += ["--runs", str(tmp_path / "runs"), "--out", str(out), "--no-train"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "All schedulers" in text and "| never |" in text
    assert (out / "comparison.md").exists() and (out / "season.png").exists()
    with pytest.raises(SystemExit, match="missing trained inputs"):
        main(["compare", "--scheduler", "scmarl", "--runs", str(tmp_path), "--no-train"])
    with pytest.raises(SystemExit, match="unknown scheduler"):
        main(["compare", "--scheduler", "magic"])


def test_table4_pair_end_to_end(tmp_path, tiny_runs):
    """A missing surrogate is trained, then SCMARL + MPC and LB-MA-MPC run and tabulate."""
    runs = tmp_path / "runs"
    runs.mkdir()
    for algo in ("scmarl", "decentralized"):
        (runs / algo).symlink_to(tiny_runs[algo])
    ctx = SchedulerContext(runs_dir=runs, horizon=3)
    tiny_surrogate = dict(
        hidden=8, layers=1, epochs=1, trajectories=2, eval_trajectories=2, steps_per_day=4,
        data_end=(5, 31), generated_seasons=(2, 1, 1), weather="generated", horizon=3,
        progress=False,
    )  # fmt: skip
    names = ["scmarl+mpc", "lb-ma-mpc"]
    assert missing_inputs(names, ctx) == ["surrogate"]
    messages = []
    ensure_inputs(names, ctx, surrogate_overrides=tiny_surrogate, log=messages.append)
    assert ctx.surrogate_file.exists() and "surrogate" in messages[0]
    res = cmp.run_comparison(names, ctx, seeds=1, config=SHORT, out_dir=tmp_path / "out",
                             progress=False)  # fmt: skip
    for name in names:
        r = res[name][0]
        assert r.scheduler == name
        u_min = r.field.irrigation_bounds_mm()[0].numpy()
        for t in range(r.n_days):  # zero on c = 0 days, at least u_min on c = 1 days
            assert (
                (r.irrigation_mm[t] == 0).all()
                if not r.decision[t]
                else (r.irrigation_mm[t] >= u_min - 1e-12).all()
            )
    # The MPC schedulers carry no run folder themselves: the comparison names their run.
    assert res["scmarl+mpc"][0].training_run == str(runs / "scmarl")
    assert res["lb-ma-mpc"][0].training_run == str(runs / "decentralized")
    doc = comparison_tables({n: [season_metrics(r) for r in v] for n, v in res.items()})
    assert list(doc["tables"]) == ["Table 4: SCMARL + MPC vs LB-MA-MPC"]
    assert doc["warnings"] == []
