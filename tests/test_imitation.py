"""Oracle-guided agents (scmarl.training.imitation; docs/training.md, "Oracle-guided agents"):
the teacher's cache, the demonstrations' alignment with the env, behaviour cloning, the
held-out seasons' refusal and PPO from the BC weights, on three 10-day windows."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from tiny import TINY_TRAIN
from torchrl.envs.utils import step_mdp

from scmarl.algorithms import build_agents
from scmarl.cli import main
from scmarl.losses import ppo as ppo_lib
from scmarl.physics.units import MM_PER_M
from scmarl.settings.imitation import ImitationConfig
from scmarl.training import imitation
from scmarl.training.checkpoint import load_checkpoint
from scmarl.training.config import IMITATION_KEY, INIT_RECORD_KEY, TrainConfig
from scmarl.training.imitation import (
    LABEL_KEY,
    TeacherCache,
    behaviour_cloning,
    closed_loop_agreement,
    draw_windows,
    imitate,
    teach,
    teacher_env,
    teacher_key,
    window_forcing,
)
from scmarl.training.trainer import (
    CHECKPOINT_FILE,
    CONFIG_FILE,
    load_trained_agents,
    make_env,
    train,
)

#: Days of a test episode (the initial state dries into the band's lower edge within ~10 days,
#: so two of the three windows hold an event).
DAYS = 10
#: The teacher's tiny budget: two local-search moves, two tail days.
TINY_TEACHER = dict(windows=3, tail_days=2, teacher_max_moves=2)
#: BC epochs of the test runs (36 demonstrations: one minibatch per epoch).
EPOCHS = 150


def _config(tmp, **kw) -> TrainConfig:
    return TrainConfig(**{**TINY_TRAIN, "episode_days": DAYS, "out_dir": str(tmp), **kw})


@pytest.fixture(scope="module")
def bc(tmp_path_factory):
    """One BC run (3 windows, one DAgger round of 2 states per window) and its settings."""
    tmp = tmp_path_factory.mktemp("imitation")
    config = _config(tmp, run_name="bc")
    icfg = ImitationConfig(
        **TINY_TEACHER,
        bc_epochs=EPOCHS,
        dagger_rounds=1,
        dagger_states=2,
        cache_dir=str(tmp / "cache"),
    )
    result = imitate(config, icfg, progress=False)
    weather, _ = draw_windows(config, icfg)
    return {"tmp": tmp, "config": config, "icfg": icfg, "result": result, "weather": weather}


def _teacher_part(demos):
    return demos[demos.get((LABEL_KEY, "source")) == imitation.FROM_TEACHER]


def test_the_teacher_cache_is_reused_and_its_time_counted(bc, monkeypatch):
    config, icfg, first = bc["config"], bc["icfg"], bc["result"]

    def no_solve(*args, **kwargs):
        raise AssertionError("the teacher solved a window the cache holds")

    monkeypatch.setattr(imitation, "search_season", no_solve)
    monkeypatch.setattr(imitation, "simulate_scheduler", no_solve)
    cache = TeacherCache(icfg.cache_dir)
    plans, demos = teach(config, bc["weather"], icfg.teacher_search(), cache, tail_days=2)
    assert (cache.solved, cache.hits) == (0, 3) and all(p.cached for p in plans)
    assert [p.key for p in plans] == [p.key for p in first.plans]
    assert (demos == _teacher_part(first.demos)).all()
    # a second run of the same windows: no solve, the first solves' time still counted
    again = imitate(
        dataclasses.replace(config, run_name="bc_again"),
        dataclasses.replace(icfg, bc_epochs=1, dagger_rounds=0),
    )
    teacher = again.record["teacher"]
    assert (teacher["solved_now"], teacher["cache_hits"], teacher["solve_s_now"]) == (0, 3, 0.0)
    assert teacher["solve_s"] == pytest.approx(first.record["teacher"]["solve_s"])
    assert teacher["solve_s"] > 0 and again.record["cost"]["teacher_solve_s"] > 0
    # the first run solved every window and every DAgger state (a day-0 state is its window's
    # own problem: read from the cache) and recorded their time
    assert first.record["teacher"]["solved_now"] == 3
    dagger = first.record["dagger"][0]
    assert dagger["solves"] == 6 and dagger["solved_now"] >= 4
    assert dagger["solve_s"] >= dagger["solve_s_now"] > 0


def test_demonstrations_are_what_the_env_gives_along_the_schedule(bc):
    config, result, weather = bc["config"], bc["result"], bc["weather"]
    demos = _teacher_part(result.demos)
    env = teacher_env(config, weather)
    base = env.base_env
    cg = base.coordinator_group
    td = env.reset()
    ocfg = bc["icfg"].teacher_search()
    heads = td.get(("state", "heads"))
    for b, plan in enumerate(result.plans):  # solved from the state the episode starts in
        forcing = window_forcing(weather, b, 0, DAYS + 2)
        assert plan.key == teacher_key(base.field, heads[b], forcing, ocfg)
    c = np.stack([p.decisions[:DAYS] for p in result.plans])
    u = np.stack([p.amounts_mm[:DAYS] for p in result.plans])
    assert c.any() and (u[c] > 0).all() and (u[~c] == 0).all()
    rows = demos.reshape(len(result.plans), DAYS)
    for day in range(DAYS):
        for g in (cg, *base.zone_groups):
            assert torch.equal(rows[:, day].get((g, "observation")), td.get((g, "observation")))
        assert torch.equal(rows[:, day].get((LABEL_KEY, "c")), torch.as_tensor(c[:, day]).long())
        td.set((cg, "action"), torch.as_tensor(c[:, day]).long().reshape(-1, 1))
        base.set_zone_actions(td, torch.as_tensor(u[:, day]) / MM_PER_M)
        out = env.step(td)
        applied = out.get(("next", "diagnostics", "irrigation_mm")).numpy()
        np.testing.assert_allclose(applied, u[:, day], rtol=1e-6, atol=1e-6)
        td = step_mdp(out)


def test_bc_lowers_the_loss_and_reproduces_the_teacher_in_closed_loop(bc):
    m = bc["result"].record["metrics"]
    assert m["bc"]["loss"] < m["untrained"]["loss"]
    assert m["final"]["c_balanced_accuracy"] == 1.0
    before, after = m["closed_loop_untrained"], m["closed_loop_final"]
    assert after["c_balanced_accuracy"] > before["c_balanced_accuracy"] + 0.3
    assert after["c_balanced_accuracy"] >= 0.9 and after["cost_ratio"] < before["cost_ratio"]
    assert after["cost_ratio"] < 1.5


def test_labels_one_day_off_are_caught_by_the_closed_loop_agreement(bc):
    """Labels of day t + 1 on the observations of day t fit as well, but the policy then acts a
    day early: the closed-loop agreement with the teacher drops."""
    config, icfg, result = bc["config"], bc["icfg"], bc["result"]
    demos = _teacher_part(result.demos).clone()
    n = len(result.plans)
    for key in ("c", "amount_m"):
        v = demos.get((LABEL_KEY, key)).reshape(n, DAYS, -1)
        shifted = torch.cat([v[:, 1:], v[:, -1:]], 1).reshape(demos.get((LABEL_KEY, key)).shape)
        demos.set((LABEL_KEY, key), shifted)
    torch.manual_seed(config.seed)
    agents = build_agents(config, make_env(config, batch_size=1))
    u_max = imitation.zone_u_max_m(config)
    assert torch.equal(u_max, teacher_env(config, bc["weather"]).base_env.u_max_m.float())
    behaviour_cloning(agents, demos, u_max, icfg, generator=torch.Generator().manual_seed(0))
    wrong = closed_loop_agreement(
        config, bc["weather"], result.plans, agents, icfg.teacher_search()
    )
    right = result.record["metrics"]["closed_loop_bc"]
    assert wrong["c_balanced_accuracy"] < right["c_balanced_accuracy"] - 0.3


@pytest.mark.parametrize(
    "station, role", [("three_hills_agcm:2012", "held_out"), ("lethbridge_cda:2022", "evaluation")]
)
def test_held_out_and_evaluation_seasons_are_refused_as_teacher_seasons(tmp_path, station, role):
    config = _config(tmp_path, run_name="refused")
    icfg = ImitationConfig(**TINY_TEACHER, window_source="historical", stations=(station,))
    with pytest.raises(ValueError, match=f"is a {role} season"):
        imitate(config, icfg)
    with pytest.raises(ValueError, match=f"is a {role} season"):
        draw_windows(config, icfg)
    assert not (tmp_path / "refused").exists()


def test_the_bc_run_records_its_cost_and_loads_as_a_run(bc):
    run = bc["result"].run_dir
    data = json.loads((run / CONFIG_FILE).read_text())
    cost = data[IMITATION_KEY]["cost"]
    plans = bc["result"].plans
    assert cost["teacher_solve_s"] == pytest.approx(sum(p.solve_s for p in plans))
    assert cost["oracle_solve_s"] == pytest.approx(cost["teacher_solve_s"] + cost["dagger_solve_s"])
    assert cost["dagger_solve_s"] > 0 and data[IMITATION_KEY]["bc"]["demonstrations"] == 36
    assert TrainConfig.from_dict(data) == bc["config"]  # the records are not settings
    trained = load_trained_agents(run)
    assert trained.metadata["update"] == 0


def _equal_states(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_ppo_starts_from_the_bc_weights_and_records_them(bc, tmp_path, monkeypatch):
    bc_run = bc["result"].run_dir
    bc_state = load_checkpoint(bc_run / CHECKPOINT_FILE)["agents"]
    monkeypatch.setattr(ppo_lib, "ppo_update_subsampled", lambda *a, **k: {})  # no PPO step
    config = _config(tmp_path, run_name="ppo", init_from=str(bc_run))
    result = train(config)
    assert len(result.history) == 1  # one update ran, its collection with the BC weights
    state = load_checkpoint(result.run_dir / CHECKPOINT_FILE)["agents"]
    assert _equal_states(state, bc_state)
    fresh = train(_config(tmp_path, run_name="fresh"))
    assert not _equal_states(load_checkpoint(fresh.run_dir / CHECKPOINT_FILE)["agents"], bc_state)
    record = json.loads((result.run_dir / CONFIG_FILE).read_text())[INIT_RECORD_KEY]
    assert record["run"] == str(bc_run.absolute()) and record["update"] == 0
    cost = bc["result"].record["cost"]
    assert record["imitation_cost"]["oracle_solve_s"] == pytest.approx(cost["oracle_solve_s"])
    # resumed: the checkpoint's weights, the start's record kept
    monkeypatch.undo()
    longer = train(dataclasses.replace(config, episodes=4))
    assert longer.trained_updates == 1
    again = json.loads((longer.run_dir / CONFIG_FILE).read_text())[INIT_RECORD_KEY]
    assert again == record


def test_init_from_refuses_agents_of_other_settings(bc, tmp_path):
    bc_run = str(bc["result"].run_dir)
    config = _config(tmp_path, run_name="other", hidden=(32, 32), init_from=bc_run)
    with pytest.raises(ValueError, match="hidden"):
        train(config)
    assert not (tmp_path / "other" / CONFIG_FILE).exists()  # refused before anything is written
    with pytest.raises(FileNotFoundError):
        train(_config(tmp_path, run_name="none", init_from=str(tmp_path / "no_run")))
    with pytest.raises(ValueError, match="one run per zone"):
        TrainConfig(algo="decentralized", init_from="x")
    with pytest.raises(ValueError, match="init_from is for the PPO run"):
        imitate(dataclasses.replace(config, hidden=(64, 64)))


def test_the_command_line_names_both_steps(tmp_path, capsys):
    assert main(["imitate", "--windows", "2", "--bc-epochs", "5", "--print-config"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["imitation"]["windows"] == 2 and printed["train"]["algo"] == "scmarl"
    assert main(["train", "--init-from", str(tmp_path / "bc"), "--print-config"]) == 0
    assert json.loads(capsys.readouterr().out)["init_from"] == str(tmp_path / "bc")
