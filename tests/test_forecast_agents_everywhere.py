"""Agents trained with ``forecast_days`` or ``coordinator_inputs="root_zone"`` (issue 25, item 6)
are usable by name everywhere: decentralized, LB-MA-MPC, SCMARL + MPC (the horizon rollouts
feed them the forecast of the day being rolled and the rolled-out θ_RZ), ``scmarl advise``
(a forecast file is then needed), the alignment study, the run-field messages and the
``scmarl train --help`` text of ``env_kwargs``."""

from __future__ import annotations

import dataclasses
import json
from datetime import date
from pathlib import Path

import pytest
import torch
from tiny import TINY_TRAIN

from scmarl.cli import main
from scmarl.envs.observations import WEATHER_FEATURES, forecast_features
from scmarl.evaluation.alignment import AlignmentConfig, sample_states
from scmarl.evaluation.alignment_study import observation_extras, policy_pass, study_trained
from scmarl.evaluation.season import SeasonRunner
from scmarl.field import Field
from scmarl.schedulers import RLScheduler
from scmarl.schedulers.context import SchedulerContext
from scmarl.schedulers.horizon import AgentRollout, DecentralizedScheduler, HorizonWeather
from scmarl.schedulers.registry import build_scheduler, scheduler_entry
from scmarl.settings.control import MPCConfig
from scmarl.settings.season import SeasonConfig
from scmarl.settings.solver import SolverConfig
from scmarl.training import TrainConfig, train
from scmarl.training.run_field import agents_field_problem

#: Forecast days K of the forecast-aware runs; H: the MPC horizon of the tests.
K, H = 2, 3
FORECAST = {"forecast_days": K}
ROOT_ZONE = {"coordinator_inputs": "root_zone"}
OPTIONS = {"forecast": FORECAST, "root_zone": ROOT_ZONE}
#: A short, coarse season (seconds).
SEASON = dict(n_days=3, progress=False, solver=SolverConfig(steps_per_day=8))
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "own_field"
#: A small MPC budget.
MPC = MPCConfig(maxiter=3, maxfun=6, scp_maxiter=1)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[tuple[str, str], Path]:
    """(algorithm, option) → a tiny trained run folder, ``OPTION/ALGO`` (a runs folder per
    option, as ``scmarl compare --runs`` reads it)."""
    out = tmp_path_factory.mktemp("option_runs")
    return {
        (algo, opt): train(
            TrainConfig(
                algo=algo, env_kwargs=kw, run_name=algo, out_dir=str(out / opt), **TINY_TRAIN
            )
        ).run_dir
        for algo in ("scmarl", "decentralized")
        for opt, kw in OPTIONS.items()
    }


def _ctx(algo: str, run: Path) -> SchedulerContext:
    """A context with small MPC budgets (horizon H, coarse physics model, few iterations)."""
    return SchedulerContext(horizon=H, physics_steps_per_day=2, mpc=MPC).with_run(algo, run)


class _Spy:
    """Records every ``act_batch`` call of the RL schedulers (its keyword inputs)."""

    def __init__(self, monkeypatch):
        self.calls: list[dict] = []
        original = RLScheduler.act_batch

        def act_batch(sched, theta, et0_mm, kc, rain_mm, **kw):
            self.calls.append({"sched": sched, "et0_mm": et0_mm.clone(), **kw})
            return original(sched, theta, et0_mm, kc, rain_mm, **kw)

        monkeypatch.setattr(RLScheduler, "act_batch", act_batch)


def _record_inputs(monkeypatch, cls) -> list:
    """The :class:`SchedulerInput` of every ``cls.decide`` call."""
    seen = []
    original = cls.decide

    def decide(self, state):
        seen.append(state)
        return original(self, state)

    monkeypatch.setattr(cls, "decide", decide)
    return seen


# ------------------------------------------------------------------ decentralized, LB-MA-MPC


@pytest.mark.parametrize("opt", list(OPTIONS))
def test_decentralized_agents_run_a_season_by_name(runs, opt, monkeypatch):
    run = runs[("decentralized", opt)]
    sched = build_scheduler("decentralized", _ctx("decentralized", run))
    assert isinstance(sched, DecentralizedScheduler)
    assert sched.forecast_horizon == (K + 1 if opt == "forecast" else None)
    assert scheduler_entry("decentralized").needs_forecast_for(sched) == (opt == "forecast")
    spy = _Spy(monkeypatch)
    seen = _record_inputs(monkeypatch, DecentralizedScheduler)
    # No forecast configured: the K-day agents ask the season for K + 1 days.
    result = SeasonRunner(config=SeasonConfig(**SEASON)).run(sched, seed=0)
    assert result.n_days == SEASON["n_days"] and len(spy.calls) == 3 * SEASON["n_days"]
    for day, state in enumerate(seen):
        for i, call in enumerate(spy.calls[3 * day : 3 * day + 3]):
            if opt == "forecast":
                assert state.forecast.rain_mm.shape[-1] == K + 1
                want = forecast_features(state.forecast, K)
                for f in WEATHER_FEATURES:
                    torch.testing.assert_close(call["forecast"][f][0], want[f])
            else:  # zone i's agent sees zone i's θ_RZ of the estimate
                assert state.forecast is None
                assert float(call["theta_rz"]) == pytest.approx(float(state.theta_rz[i]))


@pytest.mark.parametrize("opt", list(OPTIONS))
def test_lb_ma_physics_mpc_rolls_each_zone_agent_on_the_rolled_day(runs, opt, monkeypatch):
    from scmarl.schedulers.mpc import HorizonMPCScheduler

    run = runs[("decentralized", opt)]
    sched = build_scheduler("lb-ma-physics-mpc", _ctx("decentralized", run))
    assert sched.forecast_horizon == (H + K if opt == "forecast" else None)
    sched.config = dataclasses.replace(sched.config, solve_idle_days=True)  # roll all H days
    seen = _record_inputs(monkeypatch, HorizonMPCScheduler)
    spy = _Spy(monkeypatch)
    cfg = SeasonConfig(forecast_horizon=H, **SEASON)
    result = SeasonRunner(config=cfg).run(sched, seed=0)
    assert result.n_days == SEASON["n_days"] and len(sched.log) == SEASON["n_days"]
    assert len(spy.calls) == 3 * H * SEASON["n_days"]  # 3 zone agents × H rollout days
    for day, state in enumerate(seen):
        fc = state.forecast
        for k in range(H):
            for i, call in enumerate(spy.calls[3 * (H * day + k) : 3 * (H * day + k + 1)]):
                assert call["sched"] is sched.rollout.agents[i]
                if opt == "forecast":
                    for f in WEATHER_FEATURES:
                        torch.testing.assert_close(
                            call["forecast"][f][0], getattr(fc, f)[k + 1 : k + 1 + K]
                        )
                elif k == 0:
                    assert float(call["theta_rz"]) == pytest.approx(float(state.theta_rz[i]))


# ------------------------------------------------------------------ SCMARL + MPC


@pytest.mark.parametrize("opt", list(OPTIONS))
def test_scmarl_mpc_rollout_sees_the_rolled_days_forecast_and_theta_rz(runs, opt, monkeypatch):
    from scmarl.schedulers.mpc import HorizonMPCScheduler

    run = runs[("scmarl", opt)]
    sched = build_scheduler("scmarl+physics-mpc", _ctx("scmarl", run))
    sched.config = dataclasses.replace(sched.config, solve_idle_days=True)  # roll all H days
    seen = _record_inputs(monkeypatch, HorizonMPCScheduler)
    spy = _Spy(monkeypatch)
    result = SeasonRunner(config=SeasonConfig(forecast_horizon=H, **SEASON)).run(sched, seed=1)
    assert result.n_days == SEASON["n_days"]
    assert len(spy.calls) == H * SEASON["n_days"]  # every day rolls the whole horizon
    for day, state in enumerate(seen):
        calls = spy.calls[H * day : H * (day + 1)]
        fc = state.forecast
        # The MPC asks for H + K days so the horizon's last day still sees a real forecast.
        assert fc.rain_mm.shape[-1] == (H + K if opt == "forecast" else H)
        for k, call in enumerate(calls):
            assert float(call["et0_mm"]) == pytest.approx(float(fc.et0_mm[k]))  # lead k today
            if opt == "forecast":  # leads k+1 … k+K: the forecast days of the rolled day
                for f in WEATHER_FEATURES:
                    want = getattr(fc, f)[k + 1 : k + 1 + K]
                    torch.testing.assert_close(call["forecast"][f][0], want)
            else:
                assert "forecast" not in call
        if opt == "root_zone":  # day 0 of the rollout: the estimate's θ_RZ (today's z_r)
            torch.testing.assert_close(calls[0]["theta_rz"][0], state.theta_rz.to(torch.float64))
            assert all(c["theta_rz"].shape == (1, 3) for c in calls)


def test_the_rollout_pads_past_the_forecast_by_persistence(runs, monkeypatch):
    agents = RLScheduler.from_run(runs[("scmarl", "forecast")])
    rollout = AgentRollout(agents, steps_per_day=2)
    assert rollout.forecast_days == K
    d = torch.float64
    w = HorizonWeather(
        torch.tensor([0.0, 3.0, 7.0], dtype=d),
        torch.tensor([4.0, 5.0, 6.0], dtype=d),
        torch.tensor([0.9, 1.0, 1.1], dtype=d),
        torch.full((H,), 0.5, dtype=d),
        torch.ones(H, dtype=d),
    )
    spy = _Spy(monkeypatch)
    rollout.plan(agents.field.initial_heads(), w)  # no forecast given: the horizon's own
    seen = [c["forecast"]["et0_mm"][0].tolist() for c in spy.calls]
    assert seen == [[5.0, 6.0], [6.0, 6.0], [6.0, 6.0]]
    with pytest.raises(ValueError, match="fewer than the horizon"):
        rollout.plan(agents.field.initial_heads(), w, forecast=w.truncated(2).as_forecast())


def test_a_root_zone_rollout_shows_the_rolled_out_theta_rz(runs, monkeypatch):
    agents = RLScheduler.from_run(runs[("scmarl", "root_zone")])
    rollout = AgentRollout(agents, steps_per_day=2)
    d = torch.float64
    w = HorizonWeather(
        torch.zeros(H, dtype=d), torch.full((H,), 6.0, dtype=d), torch.ones(H, dtype=d),
        torch.full((H,), 0.5, dtype=d), torch.ones(H, dtype=d),
    )  # fmt: skip
    spy = _Spy(monkeypatch)
    heads = agents.field.initial_heads()
    plan = rollout.plan(heads, w)
    seen = torch.cat([c["theta_rz"] for c in spy.calls])  # [H, M]
    torch.testing.assert_close(seen[0], rollout.model.theta_rz(heads.to(d), 0.5))
    torch.testing.assert_close(
        seen[1:], plan.theta_rz[:, : H - 1].T
    )  # day k starts where k−1 ended


class _BucketSurrogate:
    """A stand-in with the FieldSurrogate.rollout signature (a bucket model)."""

    lookback = 5
    zone_names = ("MZ1", "MZ2", "MZ3")

    def rollout(self, past, theta0, future):
        net = (future[..., 0] - future[..., 1] * future[..., 2]) / 400.0
        return theta0.unsqueeze(-1) + net.cumsum(-1)


def test_scmarl_mpc_with_a_surrogate_stand_in(runs):
    from scmarl.schedulers.mpc import scmarl_mpc
    from scmarl.settings.control import HorizonMPCConfig

    agents = RLScheduler.from_run(runs[("scmarl", "forecast")])
    cfg = HorizonMPCConfig(horizon=H, rollout_steps_per_day=2, solve_idle_days=True)
    sched = scmarl_mpc(agents, surrogate=_BucketSurrogate(), config=cfg, mpc_config=MPC)
    assert sched.name == "scmarl+mpc" and sched.forecast_horizon == H + K
    result = SeasonRunner(config=SeasonConfig(forecast_horizon=H, **SEASON)).run(sched, seed=0)
    assert result.n_days == SEASON["n_days"] and all("mpc_mm" in e for e in sched.log)


@pytest.mark.parametrize("opt", list(OPTIONS))
def test_compare_runs_every_agent_scheduler_by_name(runs, opt, tmp_path, capsys):
    names = ["scmarl", "decentralized", "lb-ma-physics-mpc", "scmarl+physics-mpc"]
    argv = ["compare", "--runs", str(runs[("scmarl", opt)].parent), "--scheduler", *names]
    argv += ["--seeds", "1", "--n-days", "2", "--horizon", str(H), "--no-train", "--no-progress"]
    argv += ["--physics-steps-per-day", "2", "--mpc.maxiter", "3", "--mpc.maxfun", "6"]
    assert main([*argv, "--out", str(tmp_path / "cmp")]) == 0
    out = capsys.readouterr().out
    assert all(n in out for n in names)


# ------------------------------------------------------------------ advise


def _forecast_csv(path: Path, issued: str, et0: list[float], rain: list[float]) -> Path:
    rows = [f"{issued},{j},{e},{r},20.0" for j, (e, r) in enumerate(zip(et0, rain, strict=True))]
    path.write_text("issue_date,lead_day,et0_mm,precip_mm,tavg_c\n" + "\n".join(rows) + "\n")
    return path


@pytest.fixture(scope="module")
def own_field_run(tmp_path_factory) -> Path:
    """K-day SCMARL agents trained on the example's own field (its weather and sensor files)."""
    out = tmp_path_factory.mktemp("advise_runs")
    cfg = TrainConfig(
        env_kwargs=FORECAST, field_csv=str(EXAMPLE / "field.csv"), out_dir=str(out), **TINY_TRAIN
    )
    return train(cfg).run_dir


def test_advise_needs_a_forecast_for_forecast_aware_agents(own_field_run, tmp_path, capsys):
    fc = _forecast_csv(tmp_path / "fc.csv", "2025-06-20", [4.0, 5.5, 6.5], [0.0, 3.0, 0.0])
    base = ["advise", "--checkpoint", str(own_field_run), "--day", "2025-06-20", "--no-store"]
    base += [
        "--weather",
        str(EXAMPLE / "weather.csv"),
        "--sensor-log",
        str(EXAMPLE / "sensors.csv"),
    ]
    with pytest.raises(SystemExit):
        main(base)
    err = capsys.readouterr().err
    assert err.startswith("scmarl: error:") and err.count("\n") == 1
    assert "observes a 2-day weather forecast" in err and "--forecast FILE" in err
    assert main([*base, "--forecast", str(fc), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["weather"]["forecast_issued"] == "2025-06-20" and out["scheduler"] == "scmarl"


def test_the_advised_agents_observe_the_forecast_files_days(own_field_run, tmp_path):
    from scmarl.advice.advisor import Advisor
    from scmarl.estimation.sensor_log import read_sensor_log
    from scmarl.weather.forecast_table import read_forecast_csv
    from scmarl.weather.readers import read_weather_csv

    sched = RLScheduler.from_run(own_field_run)
    # The library's advisor asks for the forecast the agents need, without being told.
    advisor = Advisor(sched.field, sched)
    assert advisor.needs_forecast and advisor.forecast_horizon >= K + 1
    day = date(2025, 6, 20)
    fc = _forecast_csv(tmp_path / "fc.csv", day.isoformat(), [4.0, 5.5, 6.5], [0.0, 3.0, 0.0])
    depth = advisor.config.season.sensor.depth
    log = read_sensor_log(EXAMPLE / "sensors.csv", sched.field.zone_names, depth_m=depth)
    log = log.until(day)
    weather = read_weather_csv(EXAMPLE / "weather.csv")
    advisor.advise(day, weather, log, read_forecast_csv(fc))
    obs = sched.last_observation[sched.coordinator_group, "observation"][0, 0]
    block = obs[-3 * K :].reshape(K, 3)  # days t+1, t+2: (ET0, Kc, rain)
    assert block[:, 0].tolist() == [5.5, 6.5] and block[:, 2].tolist() == [3.0, 0.0]


# ------------------------------------------------------------------ alignment, messages, help


@pytest.mark.parametrize("opt", list(OPTIONS))
def test_the_alignment_study_builds_the_agents_extra_inputs(runs, opt):
    from scmarl.training import load_trained_agents

    trained = load_trained_agents(runs[("scmarl", opt)])
    cfg = AlignmentConfig(n_states=40, seed=3)
    states = sample_states(trained.field, cfg)
    sched = RLScheduler(trained)
    extras = observation_extras(sched, states)
    # The study's pass is the scheduler's own batched decision on the same inputs.
    pp = policy_pass(trained, states)
    out = sched.act_batch(states.theta, states.et0_mm, states.kc, states.rain_mm, **extras)
    assert torch.equal(pp.decision, out.decision.cpu())
    torch.testing.assert_close(pp.amounts_mm, out.raw_amounts_mm.cpu())
    if opt == "forecast":  # forecast day j of state i: the weather of state i + j
        assert extras["theta_rz"] is None
        torch.testing.assert_close(extras["forecast"]["rain_mm"][:, 1], states.rain_mm.roll(-2))
    else:
        assert extras["forecast"] is None and extras["theta_rz"].shape == (40, 3)
    res = study_trained(trained, cfg, mc_samples=8)
    assert res["c_scaling"]["supported"] and res["c_sensitivity"]["supported"]
    # `scmarl alignment` (Table 3's count) takes the same inputs: same decisions on the states.
    from scmarl.evaluation.alignment import evaluate_alignment

    table3 = evaluate_alignment(sched, cfg)
    assert torch.equal(table3.decision, out.decision.cpu())


def test_the_field_message_counts_the_agents_inputs(runs):
    other = Field.synthetic(4, seed=1)
    fc = agents_field_problem(runs[("scmarl", "forecast")], other)
    rz = agents_field_problem(runs[("scmarl", "root_zone")], other)
    assert "the coordinator reads 3 × 21 + 9 inputs" in fc
    assert "the coordinator reads 3 θ_RZ + 3 inputs" in rz


def test_train_help_lists_the_env_options():
    from scmarl.settings.env import ENV_CONFIG_FIELDS
    from scmarl.training.cli import train_flag_specs

    (spec,) = [s for s in train_flag_specs() if s.name == "env_kwargs"]
    listed = spec.help.rpartition("): ")[2].rstrip(".").split(", ")
    assert listed == [n for n in ENV_CONFIG_FIELDS if n != "zone_layout"]
    assert {"forecast_days", "coordinator_inputs"} <= set(listed)
