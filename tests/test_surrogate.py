"""The per-zone LSTM surrogate (paper §6.3.4): data, conventions, gradients, files, training."""

from __future__ import annotations

import json

import pytest
import torch

from scmarl.cli import main
from scmarl.settings.surrogate import SurrogateConfig
from scmarl.surrogate import (
    SURROGATE_FEATURES,
    FieldSurrogate,
    evaluate_surrogate,
    fit_surrogate,
    generate_surrogate_data,
    generated_seasons,
    pad_past,
    sample_windows,
    train_surrogate,
)

#: Tiny data settings: short seasons, a coarse solver.
TINY_DATA = dict(steps_per_day=4, end=(6, 5), progress=False)


@pytest.fixture(scope="module")
def train_data(field):
    return generate_surrogate_data(generated_seasons(3, 0), field, trajectories=4, **TINY_DATA)


@pytest.fixture(scope="module")
def held_data(field):
    return generate_surrogate_data(
        generated_seasons(1, 99), field, trajectories=4, seed=7, **TINY_DATA
    )


def _model(hidden=6, layers=2, lookback=4, seed=0, double=True):
    cfg = SurrogateConfig(hidden=hidden, layers=layers, lookback=lookback)
    m = FieldSurrogate(("MZ1", "MZ2", "MZ3"), cfg, torch.Generator().manual_seed(seed))
    lo = torch.tensor([0.1, 0.0, 0.2, 0.0, 0.5]).expand(3, 5)
    hi = torch.tensor([0.4, 40.0, 1.25, 9.0, 0.5]).expand(3, 5)
    m.set_scaling(lo, hi, torch.full((3,), 0.02))
    return m.double() if double else m


def _inputs(b=None, lookback=4, horizon=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    bs = () if b is None else (b,)
    f64 = torch.float64
    past = torch.rand(3, *bs, lookback - 1, 5, generator=g, dtype=f64)
    past[..., 0] = 0.15 + 0.2 * past[..., 0]
    past[..., 1] *= 30
    past[..., 4] = 0.5
    theta0 = 0.15 + 0.2 * torch.rand(3, *bs, generator=g, dtype=f64)
    future = torch.rand(3, *bs, horizon, 4, generator=g, dtype=f64)
    future[..., 0] *= 30
    future[..., 3] = 0.5
    return past, theta0, future


def test_feature_names():
    assert SURROGATE_FEATURES == ("theta_rz", "water_mm", "kc", "et0_mm", "root_depth")


def test_shapes_and_dtype():
    m = _model()
    assert (m.lookback, m.n_zones, m.zone_names) == (4, 3, ("MZ1", "MZ2", "MZ3"))
    past, th0, fut = _inputs(b=5)
    assert m.rollout(past, th0, fut).shape == (3, 5, 6)
    past, th0, fut = _inputs()
    out = m.rollout(past, th0, fut)
    assert out.shape == (3, 6) and out.dtype == torch.float64
    assert m(torch.rand(3, 2, 4, 5, dtype=torch.float64)).shape == (3, 2)
    m32 = _model(double=False)  # float32 weights, float64 in and out
    assert m32.rollout(past, th0, fut).dtype == torch.float64
    assert m32.rollout(past.float(), th0.float(), fut.float()).dtype == torch.float32


def test_rollout_equals_manual_window_steps():
    m = _model()
    past, th0, fut = _inputs(b=3)
    out = m.rollout(past, th0, fut)
    rows = list(past.unbind(2))
    theta = th0
    for k in range(fut.shape[2]):
        rows.append(torch.cat([theta[..., None], fut[:, :, k]], -1))
        theta = m(torch.stack(rows[-m.lookback :], 2))
        torch.testing.assert_close(out[..., k], theta, rtol=0, atol=1e-12)
    # the unbatched call is the batched one with B = 1
    one = m.rollout(past[:, 1], th0[:, 1], fut[:, 1])
    torch.testing.assert_close(one, out[:, 1], rtol=0, atol=1e-12)


def test_gradient_wrt_future_water_matches_finite_differences():
    m = _model(seed=3)
    past, th0, fut = _inputs(horizon=5, seed=1)
    water = fut[..., 0].clone().requires_grad_(True)
    th0 = th0.clone().requires_grad_(True)

    def objective(w, t0):
        f = torch.cat([w[..., None], fut[..., 1:]], -1)
        return (m.rollout(past, t0, f) ** 2).sum()

    g_w, g_t = torch.autograd.grad(objective(water, th0), (water, th0))
    assert bool(torch.isfinite(g_w).all()) and float(g_w.abs().sum()) > 0
    assert float(g_t.abs().sum()) > 0
    eps = 1e-6
    with torch.no_grad():
        for z, d in ((0, 0), (1, 2), (2, 4)):
            wp, wm = water.clone(), water.clone()
            wp[z, d] += eps
            wm[z, d] -= eps
            fd = (objective(wp, th0) - objective(wm, th0)) / (2 * eps)
            assert float(g_w[z, d]) == pytest.approx(float(fd), rel=1e-5, abs=1e-9)


def test_save_load_round_trip(tmp_path):
    m = _model(double=False)
    m.seasons = {"training": ["a 2015"], "held_out": ["b 2023"]}
    m.metrics = {"held_out": {"MZ1": {"open_loop_rmse": 0.004}}}
    path = m.save(tmp_path / "model.pt")
    raw = torch.load(path, weights_only=True)
    assert raw["zone_names"] == ["MZ1", "MZ2", "MZ3"]
    back = FieldSurrogate.load(path)
    assert back.config == m.config and back.zone_names == m.zone_names
    assert back.seasons == m.seasons and back.metrics == m.metrics
    for k, v in m.state_dict().items():
        assert torch.equal(v, back.state_dict()[k]) and v.dtype == back.state_dict()[k].dtype
    past, th0, fut = _inputs(b=2)
    assert torch.equal(m.rollout(past, th0, fut), back.rollout(past, th0, fut))
    with pytest.raises(ValueError, match="not a"):
        torch.save({"x": torch.zeros(1)}, tmp_path / "other.pt")
        FieldSurrogate.load(tmp_path / "other.pt")


def test_pad_past_repeats_the_earliest_day():
    d = torch.arange(6.0).reshape(3, 2)  # 3 days, 2 features
    assert pad_past(d, 6)[:, 0].tolist() == [0.0, 0.0, 0.0, 2.0, 4.0]
    assert pad_past(d, 3)[:, 0].tolist() == [2.0, 4.0]
    with pytest.raises(ValueError):
        pad_past(torch.zeros(0, 5), 5)


def test_data_respects_physics_and_bounds(field, train_data):
    d = train_data
    m, n, t = d.irrigation_mm.shape
    assert (m, n) == (3, 12) and d.theta.shape == (3, 12, t + 1)
    soil = field.soil_parameters()
    assert bool((d.theta >= soil.theta_r[:, None, None]).all())
    assert bool((d.theta <= soil.theta_s[:, None, None]).all())
    u_min, u_max = field.irrigation_bounds_mm()
    on = d.irrigation_mm > 0
    lo, hi = u_min[:, None, None] - 1e-12, u_max[:, None, None] + 1e-12
    assert bool(((d.irrigation_mm >= lo) & (d.irrigation_mm <= hi))[on].all())
    assert bool((d.irrigation_mm[~on] == 0).all()) and 0 < float(on.float().mean()) < 0.6
    torch.testing.assert_close(d.water_mm, d.irrigation_mm + d.rain_mm)
    feats = d.features()
    assert torch.equal(feats[..., 0], d.theta[..., :-1])  # θ feature of day k = start of day k
    assert bool((d.rain_mm[0] == d.rain_mm[2]).all())  # zones share the weather
    # seeded: the same seed gives the same data
    short = dict(TINY_DATA, end=(5, 18))
    a, b = (generate_surrogate_data(generated_seasons(1, 0), field, **short) for _ in range(2))
    assert torch.equal(a.theta, b.theta) and torch.equal(a.irrigation_mm, b.irrigation_mm)


def test_sample_windows_pad_the_season_start(train_data):
    p, t0, fu, y = sample_windows(train_data, torch.tensor([1, 2]), torch.tensor([0, 5]), 3, 5)
    feats = train_data.features()
    assert torch.equal(p[:, 0], feats[:, 1, :1].expand(3, 4, 5))
    assert torch.equal(p[:, 1], feats[:, 2, 1:5])
    assert torch.equal(t0[:, 1], train_data.theta[:, 2, 5])
    assert torch.equal(y[:, 1], train_data.theta[:, 2, 6:9])
    assert torch.equal(fu[:, 1], feats[:, 2, 5:8, 1:])


def test_tiny_training_beats_persistence(train_data, held_data):
    torch.manual_seed(0)
    cfg = SurrogateConfig(
        hidden=24,
        layers=1,
        lookback=3,
        epochs=8,
        batch_size=32,
        lr=1e-2,
        unroll_days=2,
        one_step_epochs=4,
        horizon=5,
        progress=False,
    )
    model = FieldSurrogate(train_data.zone_names, cfg, torch.Generator().manual_seed(0))
    history = fit_surrogate(model, train_data, held_data, cfg)
    assert history[-1]["loss"] < history[0]["loss"]
    m = evaluate_surrogate(model, held_data, horizon=5)
    for z, v in m.items():
        assert v["one_step_rmse"] < 0.8 * v["persistence_one_step_rmse"], (z, v)


def test_bad_inputs_raise():
    m = _model()
    past, th0, fut = _inputs(b=2)
    with pytest.raises(ValueError, match="past"):
        m.rollout(past[:, :, 1:], th0, fut)
    with pytest.raises(ValueError, match="future"):
        m.rollout(past, th0, fut[..., :3])
    with pytest.raises(ValueError):
        m.rollout(past[:2], th0[:2], fut[:2])  # wrong number of zones
    with pytest.raises(ValueError):
        m.rollout(past, th0[:, :1], fut)
    bad = fut.clone()
    bad[0, 0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        m.rollout(past, th0, bad)
    with pytest.raises(ValueError):
        m(torch.zeros(3, 2, 3, 5, dtype=torch.float64))
    for bad_cfg in (dict(hidden=0), dict(lookback=1), dict(lr=float("nan")), dict(dtype="half")):
        with pytest.raises(ValueError):
            SurrogateConfig(**bad_cfg)
    with pytest.raises(ValueError):
        SurrogateConfig.from_dict({"hiden": 3})
    with pytest.raises(ValueError):
        FieldSurrogate(("a", "a"))
    with pytest.raises(ValueError):
        generate_surrogate_data(generated_seasons(1, 0), trajectories=0, **TINY_DATA)
    with pytest.raises(ValueError):
        generate_surrogate_data([], **TINY_DATA)


def test_train_surrogate_writes_files_and_cli(tmp_path, capsys):
    cfg = SurrogateConfig(
        hidden=8,
        layers=1,
        epochs=1,
        trajectories=2,
        eval_trajectories=2,
        steps_per_day=4,
        data_end=(5, 31),
        generated_seasons=(2, 1, 1),
        weather="generated",
        horizon=7,
        progress=False,
    )
    r = train_surrogate(cfg, out_dir=tmp_path / "run")
    for p in (r.model_path, r.metrics_path, r.figure_path):
        assert p is not None and p.is_file()
    metrics = json.loads(r.metrics_path.read_text())
    assert "WeatherGenerator" in metrics["weather"]
    assert set(metrics["held_out"]) == {"MZ1", "MZ2", "MZ3"}
    assert all(v["open_loop_rmse"] >= 0 for v in metrics["held_out"].values())
    model = FieldSurrogate.load(r.model_path)
    assert model.seasons["held_out"] == ["generated held-out 0"]
    assert main(["surrogate", "evaluate", "--model", str(r.model_path)]) == 0
    assert "MZ3" in capsys.readouterr().out
