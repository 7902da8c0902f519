"""Horizon rollouts, the unification heuristics and the receding-horizon MPC schedulers."""

from datetime import date

import pytest
import torch

from scmarl.estimation.sensor import theta_profile
from scmarl.evaluation.season import SeasonConfig, SeasonRunner
from scmarl.physics.solver import DailyForcing, RichardsSolver, SolverConfig
from scmarl.schedulers.base import SchedulerInput
from scmarl.schedulers.horizon import (
    AgentRollout,
    DecentralizedRollout,
    DecentralizedScheduler,
    HorizonWeather,
    load_decentralized_schedulers,
    unify_decisions,
)
from scmarl.schedulers.mpc import HorizonMPCConfig, HorizonMPCScheduler, lb_ma_mpc, scmarl_mpc
from scmarl.schedulers.rl import RLScheduler
from scmarl.training import TrainConfig, load_decentralized_agents, train

H = 5


class BucketSurrogate:
    """A stand-in with the FieldSurrogate.rollout signature (records its inputs)."""

    lookback = 5
    zone_names = ("MZ1", "MZ2", "MZ3")

    def __init__(self):
        self.calls = []

    def rollout(self, past, theta0, future):
        self.calls.append((past.detach().clone(), theta0.detach().clone()))
        net = (future[..., 0] - future[..., 1] * future[..., 2]) / 400.0
        return theta0.unsqueeze(-1) + net.cumsum(-1)


@pytest.fixture(scope="module")
def weather():
    d = torch.float64
    return HorizonWeather(
        torch.tensor([0.0, 6.0, 0.0, 0.0, 2.0], dtype=d),
        torch.tensor([5.0, 4.0, 6.5, 7.0, 5.5], dtype=d),
        torch.tensor([1.0, 1.05, 1.1, 1.1, 1.1], dtype=d),
        torch.full((H,), 0.5, dtype=d),
        torch.ones(H, dtype=d),
    )


@pytest.fixture(scope="module")
def scmarl_agents(tiny_runs):
    return RLScheduler.from_run(tiny_runs["scmarl"], algo="scmarl")


@pytest.fixture(scope="module")
def zone_agents(tiny_runs):
    return load_decentralized_schedulers(tiny_runs["decentralized"])


def test_unify_ties_and_errors():
    two = torch.tensor([[1, 0], [0, 0]])
    assert unify_decisions(two).tolist() == [True, False]  # 1 of 2 = half: irrigate
    with pytest.raises(ValueError, match="rule"):
        unify_decisions(two, "vote")
    with pytest.raises(ValueError, match="0 or 1"):
        unify_decisions(torch.tensor([[2, 0]]))
    with pytest.raises(ValueError, match=r"\[M, H\]"):
        unify_decisions(torch.tensor([1, 0]))


def test_decentralized_training_layout(tiny_runs):
    agents = load_decentralized_agents(tiny_runs["decentralized"])
    assert list(agents) == ["MZ1", "MZ2", "MZ3"]
    for zone, t in agents.items():
        assert t.config.zone == zone and t.config.algo == "centralized"
    # Independent training: MZ1 and MZ2 have the same soil but their own seeds and agents.
    assert len({t.config.seed for t in agents.values()}) == 3
    w1, w2 = (agents[z].agents.state_dict() for z in ("MZ1", "MZ2"))
    assert any(not torch.equal(w1[k], w2[k]) for k in w1)
    with pytest.raises(ValueError, match="unknown zone"):
        TrainConfig(zone="MZ9")
    with pytest.raises(ValueError, match="decentralized"):
        RLScheduler.from_run(tiny_runs["decentralized"])


def _replay(field, heads, applied, weather, steps):
    """θ_RZ of the Richards model driven by ``applied`` — the rollout must match it."""
    solver = RichardsSolver(field.grid, SolverConfig(steps_per_day=steps))
    soil, stress = field.soil_parameters(), field.stress_parameters()
    x, out = heads.clone(), []
    for k in range(weather.days):
        f = DailyForcing(weather.rain_mm[k], applied[:, k], weather.et0_mm[k], weather.kc[k], 0.5)
        x = solver.step(x, soil, stress, f).heads
        w = field.grid.root_zone_weights(torch.full((3,), 0.5, dtype=torch.float64))
        out.append((w * theta_profile(x, soil)).sum(-1))
    return torch.stack(out, -1)


def test_agent_rollout_is_the_model_under_its_own_actions(field, weather, scmarl_agents):
    roll = AgentRollout(scmarl_agents, field, steps_per_day=4)
    plan = roll.plan(field.initial_heads(), weather)
    assert plan.days == H and plan.raw_amounts_mm.shape == (3, H)
    c = plan.decisions.to(torch.float64)
    torch.testing.assert_close(plan.applied_mm, plan.raw_amounts_mm * c)
    assert bool((plan.zone_decisions == plan.decisions).all())
    u_max = field.irrigation_bounds_mm()[1][:, None]
    assert bool((plan.raw_amounts_mm >= 0).all() and (plan.raw_amounts_mm <= u_max).all())
    ref = _replay(field, field.initial_heads(), plan.applied_mm, weather, 4)
    torch.testing.assert_close(plan.theta_rz, ref, rtol=0, atol=1e-10)
    # Day 0 is the agents' decision on the start state under the lead-0 weather.
    act = scmarl_agents.act_batch(
        field.initial_theta().unsqueeze(0),
        weather.et0_mm[:1],
        weather.kc[:1],
        weather.rain_mm[:1],
    )
    assert bool(plan.decisions[0]) == bool(act.decision[0] == 1)


def test_decentralized_rollout_uses_each_zones_own_decision(
    field, weather, zone_agents, scmarl_agents
):
    roll = DecentralizedRollout(zone_agents, field, rule="any", steps_per_day=4)
    plan = roll.plan(field.initial_heads(), weather)
    zc = plan.zone_decisions.to(torch.float64)
    torch.testing.assert_close(plan.applied_mm, plan.raw_amounts_mm * zc)
    assert plan.decisions.tolist() == unify_decisions(plan.zone_decisions, "any").tolist()
    ref = _replay(field, field.initial_heads(), plan.applied_mm, weather, 4)
    torch.testing.assert_close(plan.theta_rz, ref, rtol=0, atol=1e-10)
    with pytest.raises(ValueError, match="no decentralized agent"):
        DecentralizedRollout({"MZ1": zone_agents["MZ1"]}, field)
    with pytest.raises(ValueError, match="not 1"):
        DecentralizedRollout({z: scmarl_agents for z in field.zone_names}, field)


def test_stop_if_idle(field, weather, scmarl_agents):
    roll = AgentRollout(scmarl_agents, field, steps_per_day=2)
    plan = roll.plan(field.initial_heads(), weather, stop_if_idle=True)
    assert plan.days == (H if bool(plan.decisions[0]) else 1)


def _state(field, day=0, forecast=True):
    th = field.initial_theta()
    runner = SeasonRunner(field, config=SeasonConfig(n_days=2, forecast_horizon=H, progress=False))
    fc = None
    if forecast:
        from scmarl.weather.forecast import forecast_weather

        fc = forecast_weather(
            runner.rain_all, runner.et0_all, runner.i0, H, kc=runner.kc_all,
            generator=torch.Generator().manual_seed(0),
        )  # fmt: skip
    w = field.grid.root_zone_weights(torch.full((3,), 0.5, dtype=torch.float64))
    return SchedulerInput(
        day, date(2022, 5, 15), field.initial_heads(), (w * th).sum(-1), th,
        0.0, 5.0, 1.0, 0.5, field, fc,
    )  # fmt: skip


def test_horizon_weather_needs_a_forecast(field):
    with pytest.raises(ValueError, match="forecast_horizon"):
        HorizonWeather.from_input(_state(field, forecast=False))
    w = HorizonWeather.from_input(_state(field), horizon=3)
    assert w.days == 3 and w.root_depth.tolist() == [0.5] * 3
    with pytest.raises(ValueError, match="same|values"):
        HorizonWeather(
            torch.zeros(2), torch.zeros(3), torch.zeros(2), torch.zeros(2), torch.ones(2)
        )


def test_mpc_scheduler_constraints_and_lookback(field, scmarl_agents):
    sur = BucketSurrogate()
    cfg = HorizonMPCConfig(horizon=H, rollout_steps_per_day=2, solve_idle_days=True)
    sched = scmarl_mpc(scmarl_agents, surrogate=sur, config=cfg)
    runner = SeasonRunner(field, config=SeasonConfig(n_days=6, forecast_horizon=H, progress=False))
    r = runner.run(sched, seed=1)
    u_min, u_max = (b.numpy() for b in field.irrigation_bounds_mm())
    for t in range(r.n_days):
        entry = sched.log[t]
        assert bool(r.decision[t]) == bool(entry["decisions"][0])  # c from the rollout
        if r.decision[t]:
            assert (r.irrigation_mm[t] >= u_min - 1e-12).all()
            assert (r.irrigation_mm[t] <= u_max + 1e-12).all()
            # the applied amounts are the MPC's day-0 amounts
            assert r.irrigation_mm[t].tolist() == pytest.approx([row[0] for row in entry["mpc_mm"]])
        else:
            assert (r.irrigation_mm[t] == 0).all()
    # Look-back of the last day: the four previous days as the scheduler saw and applied them
    # (the MPC evaluates candidate batches: candidate 0 is the current point).
    past, theta0 = _unbatched(*sur.calls[-1])
    assert past.shape == (3, 4, 5)
    for j, t in enumerate(range(r.n_days - 5, r.n_days - 1)):
        torch.testing.assert_close(past[:, j, 0], torch.as_tensor(r.theta_rz_seen[t]))
        water = torch.as_tensor(r.irrigation_mm[t] + r.rain_obs_mm[t])
        torch.testing.assert_close(past[:, j, 1], water)
    torch.testing.assert_close(theta0, torch.as_tensor(r.theta_rz_seen[-1]))
    # Day 0: the window is padded with the day's own features.
    first_past, first_theta = _unbatched(*sur.calls[0])
    torch.testing.assert_close(first_past[:, 0, 0], first_theta)


def _unbatched(past, theta0):
    return (past[:, 0], theta0[:, 0]) if past.dim() == 4 else (past, theta0)


def test_idle_days_skip_the_mpc(field, zone_agents):
    sur = BucketSurrogate()
    cfg = HorizonMPCConfig(horizon=H, rollout_steps_per_day=2)
    sched = lb_ma_mpc(zone_agents, surrogate=sur, config=cfg)
    runner = SeasonRunner(field, config=SeasonConfig(n_days=4, forecast_horizon=H, progress=False))
    r = runner.run(sched, seed=0)
    solved = ["mpc_mm" in e for e in sched.log]
    assert solved == r.decision.tolist()
    assert sched.name == "lb-ma-mpc"


def test_mpc_scheduler_validates_inputs(field, scmarl_agents):
    with pytest.raises(ValueError, match="surrogate"):
        scmarl_mpc(scmarl_agents)
    bad = BucketSurrogate()
    bad.zone_names = ("A", "B", "C")
    with pytest.raises(ValueError, match="zones"):
        scmarl_mpc(scmarl_agents, surrogate=bad)
    with pytest.raises(ValueError, match="model"):
        HorizonMPCConfig(model="lstm")
    sched = HorizonMPCScheduler(AgentRollout(scmarl_agents, field, 2), surrogate=BucketSurrogate())
    with pytest.raises(ValueError, match="forecast"):
        sched.decide(_state(field, forecast=False))


def test_decentralized_scheduler_unifies_today(field, zone_agents):
    sched = DecentralizedScheduler(zone_agents, rule="all")
    d = sched.decide(_state(field))
    assert d.irrigate == bool(sched.last_zone_decisions.all())
    if d.irrigate:
        u_min, u_max = field.irrigation_bounds_mm()
        assert bool(((d.u_mm >= u_min) & (d.u_mm <= u_max)).all())
    else:
        assert bool((d.u_mm == 0).all())


def test_runner_passes_the_horizon_crop_schedule(field):
    seen = []

    class Probe:
        def decide(self, s):
            seen.append((s.horizon_root_depth, s.horizon_canopy, s.forecast))
            return (False, torch.zeros(3))

    SeasonRunner(field, config=SeasonConfig(n_days=2, forecast_horizon=4, progress=False)).run(
        Probe()
    )
    zr, fc, forecast = seen[0]
    assert zr.shape == (4,) and fc.shape == (4,) and forecast.rain_mm.shape == (4,)


def test_decentralized_train_rejects_a_zone(tmp_path):
    cfg = TrainConfig(
        algo="decentralized", zone="MZ1", episodes=1, num_envs=1, episode_days=1,
        steps_per_day=2, optimization_steps=1, logger="none", progress=False, out_dir=str(tmp_path),
    )  # fmt: skip
    with pytest.raises(ValueError, match="leave zone unset"):
        train(cfg)
