"""Trained agents as season schedulers (:mod:`scmarl.schedulers.rl`): the observation is the
env's, the decision is the trained policy's, c = 0 gives u = 0, and the CLI loaders check the
run's algorithm."""

from __future__ import annotations

import json
from datetime import date

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from scmarl.cli import main
from scmarl.envs.observations import WEATHER_FEATURES, group_observations
from scmarl.evaluation import SeasonRunner
from scmarl.evaluation.cli import CHECKPOINT_SCHEDULERS, RL_SCHEDULER_NAMES, _schedulers
from scmarl.field import Field
from scmarl.physics.solver import SolverConfig
from scmarl.schedulers import RLScheduler, Scheduler, SchedulerInput
from scmarl.settings.season import SeasonConfig
from scmarl.training import make_env

ALGOS = ("scmarl", "dmarl", "centralized")
#: Solver steps per day of the test seasons (fast; accuracy is not under test here).
TEST_STEPS_PER_DAY = 8


@pytest.fixture(scope="module")
def runs(tiny_runs) -> dict:
    """One tiny trained run per algorithm (shared with the alignment tests, see conftest)."""
    return {algo: tiny_runs[algo] for algo in ALGOS}


def _state(theta: torch.Tensor, et0: float, kc: float, rain: float) -> SchedulerInput:
    f = Field.lethbridge()
    return SchedulerInput(
        0, date(2022, 5, 15), f.initial_heads(), theta.mean(-1), theta, rain, et0, kc, 0.5, f
    )


def _last_linear(module: torch.nn.Module) -> torch.nn.Linear:
    return [m for m in module.modules() if isinstance(m, torch.nn.Linear)][-1]


def _force(sched: RLScheduler, c: int, zone_loc: float | None = None) -> None:
    """Make the policy state-independent: decision c, and (optionally) zone pre-squash loc."""
    first = _last_linear(sched.policy.module[0])  # coordinator / centralized actor
    m = len(sched.zone_groups)
    with torch.no_grad():
        first.weight.zero_()
        first.bias[:2] = torch.tensor([10.0, -10.0] if c == 0 else [-10.0, 10.0])
        if zone_loc is not None:
            if sched.algo == "centralized":
                first.bias[2 : 2 + m] = zone_loc
            else:
                for z in sched.zone_groups:
                    lin = _last_linear(sched.agents.actors[z])
                    lin.weight.zero_()
                    lin.bias[0] = zone_loc


@pytest.mark.parametrize("algo", ALGOS)
def test_observation_and_decision_equal_the_env_and_policy(runs, algo):
    sched = RLScheduler.from_run(runs[algo], algo=algo)
    assert isinstance(sched, Scheduler) and sched.name == algo
    env = make_env(sched.trained.config, batch_size=1)
    td = env.reset()
    base = env.base_env
    wx = {k: base.weather_at("obs_" + k) for k in WEATHER_FEATURES}  # what the agents saw
    theta = base._theta_obs.clone()  # the observed profile (the env has no accessor for it)
    state = _state(theta[0], float(wx["et0_mm"][0]), float(wx["kc"][0]), float(wx["rain_mm"][0]))
    d = sched.decide(state)
    # The env's unscaled observations of the same state, through the builder the env uses.
    raw_env = group_observations(
        theta,
        wx["et0_mm"],
        wx["kc"],
        wx["rain_mm"],
        coordinator_group=base.coordinator_group,
        zone_groups=base.zone_groups,
        zone_layout=base.zone_layout,
        dtype=base.observation_dtype,
    )
    for g in ("coordinator", *sched.zone_groups):
        mine = sched.last_observation[g, "observation"]
        assert mine.dtype == torch.float32
        assert torch.equal(mine[0], raw_env[g][0])
        assert torch.equal(
            sched.scale(sched.last_observation)[g, "observation"], td[g, "observation"]
        )
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        out = sched.policy(td.clone())
    c = int(out["coordinator", "action"].item())
    a_mm = torch.stack([out[z, "action"].reshape(()) for z in sched.zone_groups]).double() * 1000
    assert d.irrigate == (c == 1)
    torch.testing.assert_close(sched.last_raw_amounts_mm, a_mm, rtol=0, atol=0)
    torch.testing.assert_close(d.u_mm, c * a_mm.clamp(0, 31.84), rtol=0, atol=0)


@pytest.mark.parametrize("algo", ALGOS)
def test_c_zero_gives_no_water_and_amounts_stay_in_bounds(runs, algo):
    f = Field.lethbridge()
    u_max = f.irrigation_bounds_mm()[1]
    th = f.initial_theta()
    off = RLScheduler.from_run(runs[algo])
    _force(off, c=0)
    d = off.decide(_state(th, 5.0, 1.0, 0.0))
    assert d.irrigate is False and torch.equal(d.u_mm, torch.zeros(3, dtype=torch.float64))
    assert bool((off.last_raw_amounts_mm > 0).all())  # raw a_i kept for the alignment study
    on = RLScheduler.from_run(runs[algo])
    _force(on, c=1, zone_loc=50.0)  # saturated squash: float32 u_max may round above 31.84
    d = on.decide(_state(th, 5.0, 1.0, 0.0))
    assert d.irrigate is True
    assert bool(((d.u_mm >= 0) & (d.u_mm <= u_max)).all())
    torch.testing.assert_close(d.u_mm, u_max, rtol=0, atol=1e-4)
    sched = RLScheduler.from_run(runs[algo])
    g = torch.Generator().manual_seed(0)
    theta = 0.12 + 0.28 * torch.rand(64, 3, 21, generator=g, dtype=torch.float64)
    out = sched.act_batch(theta, torch.full((64,), 5.0), torch.ones(64), torch.zeros(64))
    a = out.raw_amounts_mm
    assert set(out.decision.tolist()) <= {0, 1}
    assert bool(((a >= 0) & (a <= u_max + 1e-4)).all())


def test_season_runs_with_the_rl_scheduler(runs):
    sched = RLScheduler.from_run(runs["scmarl"])
    cfg = SeasonConfig(
        n_days=3, progress=False, solver=SolverConfig(steps_per_day=TEST_STEPS_PER_DAY)
    )
    r = SeasonRunner(config=cfg).run(sched, seed=0)
    assert r.scheduler == "scmarl" and r.irrigation_mm.shape == (3, 3)
    assert all((r.irrigation_mm[t] == 0).all() for t in range(3) if not r.decision[t])
    assert sched.last_raw_amounts_mm is not None
    sched.reset()
    assert sched.last_raw_amounts_mm is None and sched.last_decision is None


@pytest.mark.parametrize("algo", ALGOS)
def test_decision_probability_is_the_coordinators_and_decides_c(runs, algo):
    sched = RLScheduler.from_run(runs[algo])
    gen = torch.Generator().manual_seed(0)
    b = 64
    theta = 0.08 + 0.35 * torch.rand(b, 3, 21, generator=gen, dtype=torch.float64)
    et0, kc = 8 * torch.rand(b, generator=gen), 1.2 * torch.rand(b, generator=gen)
    rain = torch.zeros(b)
    p = sched.decision_probability(theta, et0, kc, rain)
    c = sched.act_batch(theta, et0, kc, rain).decision
    assert p.shape == (b,) and bool(((p > 0) & (p < 1)).all())
    assert torch.equal(c, (p > 0.5).to(torch.int64))  # the deterministic c is P > 0.5
    # The coordinator is forced to one decision: P follows it.
    _force(sched, 1)
    assert bool((sched.decision_probability(theta, et0, kc, rain) > 0.999).all())
    _force(sched, 0)
    assert bool((sched.decision_probability(theta, et0, kc, rain) < 0.001).all())


@pytest.mark.parametrize("algo", ALGOS)
def test_decisions_skip_the_log_probabilities_and_equal_the_policys(runs, algo):
    """act runs the policy without log-probabilities: the same actions as the policy with
    them, and the policy's own setting is back afterwards (training still gets them)."""
    sched = RLScheduler.from_run(runs[algo])
    gen = torch.Generator().manual_seed(1)
    theta = 0.08 + 0.35 * torch.rand(16, 3, 21, generator=gen, dtype=torch.float64)
    args = (
        theta,
        8 * torch.rand(16, generator=gen),
        torch.rand(16, generator=gen),
        torch.zeros(16),
    )
    td = sched.act_batch(*args, full=True)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        ref = sched.policy(sched.scale(sched._build(*args)))
    groups = (sched.coordinator_group, *sched.zone_groups)
    for g in groups:
        assert torch.equal(td.get((g, "action")), ref.get((g, "action")))
    # No log-probability anywhere in the decision's output, where the policy gives some.
    lp = [k for k in ref.keys(True, True) if "log_prob" in str(k)]
    assert lp and not [k for k in td.keys(True, True) if "log_prob" in str(k)]
    assert all(m.return_log_prob for m in sched._sampling_modules)


def test_shape_mismatch_is_a_clear_error(runs):
    sched = RLScheduler.from_run(runs["scmarl"])
    with pytest.raises(ValueError, match="3 zones × 21 nodes"):
        sched.decide(_state(torch.full((3, 20), 0.25, dtype=torch.float64), 5.0, 1.0, 0.0))


def test_loaders_check_the_algorithm(runs, tmp_path):
    assert set(RL_SCHEDULER_NAMES) <= set(CHECKPOINT_SCHEDULERS)
    for algo in ALGOS:
        assert CHECKPOINT_SCHEDULERS[algo](runs[algo]).algo == algo
    with pytest.raises(SystemExit, match="is a 'scmarl' run, not 'dmarl'"):
        CHECKPOINT_SCHEDULERS["dmarl"](runs["scmarl"])
    with pytest.raises(ValueError, match="'centralized' run, not 'scmarl'"):
        RLScheduler.from_run(runs["centralized"], algo="scmarl")
    with pytest.raises(SystemExit, match="has no config.json"):
        CHECKPOINT_SCHEDULERS["scmarl"](tmp_path)
    # Without --scheduler, a checkpoint adds only the run's own algorithm.
    assert sorted(_schedulers(None, runs["dmarl"])) == ["dmarl", "never", "triggered"]


def test_cli_evaluate_and_alignment(runs, tmp_path, capsys):
    # ``scmarl evaluate --scheduler scmarl --checkpoint RUN`` end to end (2 days).
    out = tmp_path / "ev"
    args = ["evaluate", "--scheduler", "scmarl", "--checkpoint", str(runs["scmarl"])]
    assert main([*args, "--days", "2", "--out", str(out)]) == 0
    assert (out / "metrics.json").exists()
    capsys.readouterr()
    args = ["alignment", "--checkpoint", str(runs["scmarl"]), "--n", "40", "--json"]
    assert main([*args, "--tolerance", "u_min", "2.5"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [c["tolerance"] for c in data["counts"]] == ["u_min", "2.5 mm/day"]
    assert all(c["successes"] + c["failures"] == 40 for c in data["counts"])
