"""The alignment study (scmarl.evaluation.alignment_study): evaluation-only diagnostics of why the
local agents do (not) agree with the coordinator."""

from __future__ import annotations

import json
import math

import pytest
import torch
from torch import nn

from scmarl.evaluation.alignment import AlignmentConfig, evaluate_alignment, sample_states
from scmarl.evaluation.alignment_study import (
    action_definitions,
    c_is_input,
    c_scaling,
    c_sensitivity,
    initial_agents,
    mass_at_or_below,
    mean_of,
    policy_pass,
    policy_spread,
    squashed_mode,
    study_run,
    study_runs,
    weight_change,
)
from scmarl.field import Field
from scmarl.training.trainer import load_trained_agents

#: Random states of these tests (small: the bookkeeping is under test, not the agents).
N_TEST = 200
CONFIG = AlignmentConfig(n_states=N_TEST)
#: The stub's amount on c = 1 [mm/day] (above u_min = 3.888 and 1 mm/day).
K_MM = 12.0
#: The stub's pre-squash σ.
STUB_SIGMA = 0.5
#: The stub's pre-squash μ on c = 0 (tanh saturates: a = 0 up to float32 round-off).
LOC_OFF = -30.0


class _StubHead(nn.Module):
    """Zone head ``x → (loc, scale)`` whose median amount is ``c·k`` (``use_c``) or ``k``."""

    def __init__(self, u_max_mm: float, k_mm: float, use_c: bool):
        super().__init__()
        self.loc_on = math.atanh(2.0 * k_mm / u_max_mm - 1.0)
        self.use_c = use_c

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.use_c:
            c = x[..., -1:]
            loc = LOC_OFF + (self.loc_on - LOC_OFF) * c
        else:
            loc = torch.full_like(x[..., :1], self.loc_on)
        return loc, torch.full_like(loc, STUB_SIGMA)


def _stubbed(run, use_c: bool):
    trained = load_trained_agents(run)
    u_max = Field.lethbridge().irrigation_bounds_mm()[1]
    for i, z in enumerate(trained.agents.zone_groups):
        trained.agents.actors[z].module[0].module = _StubHead(float(u_max[i]), K_MM, use_c)
    return trained


@pytest.fixture(scope="module")
def states():
    return sample_states(Field.lethbridge(), CONFIG)


def test_median_definition_reproduces_alignment_module(tiny_runs, states):
    for algo in ("scmarl", "dmarl"):
        run = tiny_runs[algo]
        ref = evaluate_alignment(run, CONFIG).as_dict()["counts"]
        res = action_definitions(load_trained_agents(run), states)
        assert res["definitions"]["median"]["counts"] == ref
        assert set(res["definitions"]) == {"median", "mean", "mode", "sample"}
        coord = res["coordinator"]
        assert coord["identical"] and coord["n_mismatch"] == 0
        assert res["median_check"]["max_abs_diff_mm_actor_vs_formula"] < 1e-4
        assert res["zones"] == list(load_trained_agents(run).agents.zone_groups)


def test_c_sensitivity_of_a_c_times_k_stub(tiny_runs, states):
    trained = _stubbed(tiny_runs["scmarl"], use_c=True)
    assert c_is_input(trained)
    r = c_sensitivity(trained, states)
    assert r["c_is_input"]
    for z in r["zones"]:
        assert r["mean_abs_diff_mm"][z] == pytest.approx(K_MM, abs=1e-3)
        assert r["mean_diff_mm"][z] == pytest.approx(K_MM, abs=1e-3)
        assert r["amount_mm_c0"][z]["mean"] == pytest.approx(0.0, abs=1e-3)
        assert r["amount_mm_c1"][z]["quantiles"]["0.5"] == pytest.approx(K_MM, abs=1e-3)
        for tol in r["share"].values():
            assert tol["a_c0_at_or_below_tol"][z] == 1.0 and tol["a_c1_above_tol"][z] == 1.0
    for key in ("alignment_chosen", "alignment_forced_c0", "alignment_forced_c1"):
        assert all(c["successes"] == N_TEST for c in r[key]), key
    assert all(c["successes"] == 0 for c in r["alignment_flipped_c"])
    assert r["check_max_abs_diff_mm_chosen_vs_forced"] == 0.0
    # the spread: exact mass at or below u_min of TanhNormal(μ, σ) on [0, u_max]
    sp = policy_spread(trained, states)
    u_min, u_max = (float(v[0]) for v in Field.lethbridge().irrigation_bounds_mm())
    y = 2 * u_min / u_max - 1
    expected = 0.5 * (
        1
        + math.erf((math.atanh(y) - math.atanh(2 * K_MM / u_max - 1)) / (STUB_SIGMA * math.sqrt(2)))
    )
    z1 = r["zones"][0]
    assert sp["forced_c1"]["mass_at_or_below_tol"]["u_min"]["all"][z1]["mean"] == pytest.approx(
        expected, rel=1e-4
    )
    assert sp["forced_c0"]["mass_at_or_below_tol"]["u_min"]["all"][z1]["mean"] == pytest.approx(1.0)
    assert sp["chosen_c"]["sigma"]["all"][z1]["mean"] == pytest.approx(STUB_SIGMA, rel=1e-6)


def test_c_sensitivity_of_a_stub_that_ignores_c(tiny_runs, states):
    r = c_sensitivity(_stubbed(tiny_runs["scmarl"], use_c=False), states)
    for z in r["zones"]:
        assert r["mean_abs_diff_mm"][z] == pytest.approx(0.0, abs=1e-9)
    assert all(c["successes"] == 0 for c in r["alignment_forced_c0"])
    assert all(c["successes"] == N_TEST for c in r["alignment_forced_c1"])
    assert r["alignment_flipped_c"] == r["alignment_chosen"]


def test_dmarl_reports_c_is_not_an_input(tiny_runs, states):
    trained = load_trained_agents(tiny_runs["dmarl"])
    assert not c_is_input(trained)
    r = c_sensitivity(trained, states)
    assert r["c_is_input"] is False and set(r["mean_abs_diff_mm"].values()) == {0.0}
    assert c_scaling(trained, states)["c_is_input"] is False
    assert "forced_c0" not in policy_spread(trained, states)
    assert policy_pass(trained, states).c_input is None


def test_c_scaling_reads_the_appended_values(tiny_runs, states):
    r = c_scaling(load_trained_agents(tiny_runs["scmarl"]), states)
    assert r["c_input_at_c0"] == [r["decision_values"][0]]
    assert r["c_input_at_c1"] == [r["decision_values"][1]]
    assert r["augmented_key_scaled"] is False  # the scaling reads (group, "observation") only
    detail = next(iter(r["zones_detail"].values()))
    assert detail["actor_first_layer"]["n_inputs"] == 25


def test_study_is_json_ready_and_averages_runs(tiny_runs):
    runs = [tiny_runs["scmarl"], tiny_runs["dmarl"]]
    res = study_runs(runs, CONFIG, mc_samples=50)
    json.dumps(res, allow_nan=False)
    assert res["n_runs"] == {"scmarl": 1, "dmarl": 1}
    one = study_run(tiny_runs["scmarl"], CONFIG, mc_samples=50)
    assert res["mean"]["scmarl"]["c_sensitivity"] == one["c_sensitivity"]
    assert one["initial"]["update"] == 0 and one["weight_change"]["init_plausible"]
    assert study_run(tiny_runs["centralized"], CONFIG)["c_sensitivity"]["supported"] is False


def test_initial_agents_rebuild_the_untrained_weights(tiny_runs):
    trained = load_trained_agents(tiny_runs["scmarl"])
    state = torch.random.get_rng_state()
    initial = initial_agents(trained)
    assert torch.equal(torch.random.get_rng_state(), state)  # the global RNG is left alone
    same = weight_change(initial, initial)
    assert same["overall_relative_change"] == 0.0
    moved = weight_change(trained, initial)
    # a few tiny updates move the weights a little; other random weights would give ~1.4
    assert 0.0 < moved["overall_relative_change"] < 0.1
    z = trained.agents.zone_groups[0]
    assert moved["groups"][z]["first_layer"]["c_column_change"] > 0.0


def test_helpers():
    assert mean_of([{"a": True}, {"a": False}]) == {"a": 0.5}
    assert mean_of([{"a": None}, {"a": 1}]) == {"a": None}
    # narrow σ: the mode is the median; wide σ: the density peaks near a bound
    z = 0.3  # the mode solves z = μ + 2σ² tanh z
    for _ in range(50):
        z = 0.3 + 2 * 0.05**2 * math.tanh(z)
    assert abs(float(squashed_mode(torch.tensor([[0.3]]), torch.tensor([[0.05]]))) - z) < 1e-3
    assert abs(float(squashed_mode(torch.tensor([[0.0]]), torch.tensor([[2.0]])))) > 2.0
    p = mass_at_or_below(
        torch.tensor([0.0]), torch.zeros(1, 1), torch.ones(1, 1), torch.zeros(1), torch.ones(1)
    )
    assert float(p) < 1e-6


def test_the_untrained_control_keeps_the_runs_decision_values(tmp_path):
    """initial_agents builds the agents as the trainer does, decision_values included."""
    from tiny import TINY_TRAIN

    from scmarl.training import TrainConfig, train

    cfg = TrainConfig(decision_values=(-1.0, 1.0), out_dir=str(tmp_path), **TINY_TRAIN)
    trained = load_trained_agents(train(cfg).run_dir)
    assert trained.agents.augmentation.decision_values == (-1.0, 1.0)
    assert initial_agents(trained).agents.augmentation.decision_values == (-1.0, 1.0)
