"""Per-zone MPC (paper Appendix A): constraints, optimality against grid search, sanity, gradients,
input validation, and the physics / surrogate / bucket zone models."""

import math

import pytest
import torch

from scmarl.control import (
    BucketZoneModel,
    MPCConfig,
    PhysicsZoneModel,
    SurrogateZoneModel,
    ZoneMPC,
    check_decisions,
    mpc_cost,
)
from scmarl.field import Field

F64 = torch.float64


def t64(x):
    return torch.as_tensor(x, dtype=F64)


@pytest.fixture(scope="module")
def field():
    return Field.lethbridge()


def bucket(theta0, horizon, et0=5.0, rain=0.0, kc=1.0):
    return BucketZoneModel(t64(theta0), [rain] * horizon, [et0] * horizon, [kc] * horizon)


def assert_feasible(field, sol, c):
    cm = check_decisions(c, field.n_zones, sol.u_mm.shape[1])
    lo, hi = field.irrigation_bounds_mm()
    lo, hi = lo[:, None].expand_as(sol.u_mm), hi[:, None].expand_as(sol.u_mm)
    assert bool((sol.u_mm[~cm] == 0).all())
    assert bool((sol.u_mm[cm] >= lo[cm]).all()) and bool((sol.u_mm[cm] <= hi[cm]).all())


# ---------------------------------------------------------------------- cost
def test_cost_matches_hand_computation():
    th = t64([[0.30, 0.25, 0.18, 0.28], [0.21, 0.19, 0.33, 0.20]])
    u = t64([[0.0, 10.0, 0.0, 5.0], [3.0, 0.0, 0.0, 0.0]])
    lo, hi = t64([0.20, 0.20]), t64([0.28, 0.28])
    j = mpc_cost(th, u, lo, hi, q_hi=1.2e6, q_lo=1.0e6, r_u=9000.0)
    # zone 1: over 0.02 on day 0, under 0.02 on day 2 (0.28 and 0.25 inside), 15 mm
    z1 = 1.2e6 * 0.02**2 + 1.0e6 * 0.02**2 + 9000 * 0.015
    # zone 2: under 0.01 on day 1, over 0.05 on day 2, 3 mm
    z2 = 1.0e6 * 0.01**2 + 1.2e6 * 0.05**2 + 9000 * 0.003
    assert j.tolist() == pytest.approx([z1, z2], rel=1e-12)
    # batched [M, B, H] gives the same per candidate
    jb = mpc_cost(th[:, None].expand(2, 3, 4), u[:, None].expand(2, 3, 4), lo, hi)
    assert torch.allclose(jb, j[:, None].expand(2, 3))


def test_mpc_cost_default_weights_are_the_env_rewards():
    from scmarl.envs.irrigation import DEFAULT_Q_HI, DEFAULT_Q_LO, DEFAULT_R_U

    cfg = MPCConfig()
    assert (cfg.q_hi, cfg.q_lo, cfg.r_u) == (DEFAULT_Q_HI, DEFAULT_Q_LO, DEFAULT_R_U)
    assert (cfg.q_hi, cfg.q_lo, cfg.r_u) == (1.2e6, 1.0e6, 9000.0)


# ---------------------------------------------------------------------- constraints
@pytest.mark.parametrize("per_zone", [False, True])
def test_constraints_hold_exactly(field, per_zone):
    h = 6
    model = bucket([0.15, 0.24, 0.33], h, et0=6.0)
    c = (
        [[1, 0, 1, 1, 0, 0], [0, 1, 0, 0, 1, 1], [1, 1, 1, 1, 1, 1]]
        if per_zone
        else [1, 0, 1, 0, 1, 0]
    )
    u0 = t64([[-5.0, 7.0, 100.0, 1e-3, 50.0, -1.0]] * 3)  # far outside the bounds
    sol = ZoneMPC(field).solve(model, c, u0)
    assert_feasible(field, sol, c)
    assert sol.u_mm.dtype == F64 and sol.u_mm.shape == (3, h)
    assert sol.theta_rz.shape == (3, h) and sol.cost.shape == (3,)
    assert torch.allclose(sol.theta_rz, model.predict(sol.u_mm))
    # the zone well above the band irrigates the minimum on every irrigation day
    cm = check_decisions(c, 3, h)
    assert torch.allclose(
        sol.u_mm[2][cm[2]], field.irrigation_bounds_mm()[0][2].expand(int(cm[2].sum()))
    )


def test_warm_start_clipped(field):
    mpc = ZoneMPC(field)
    c = check_decisions([1, 0, 1], 3, 3)
    u = mpc.warm_start(c, t64([[-1.0, 5.0, 99.0]] * 3))
    lo, hi = field.irrigation_bounds_mm()
    assert u[:, 1].abs().max() == 0
    assert torch.equal(u[:, 0], lo) and torch.equal(u[:, 2], hi)
    mid = mpc.warm_start(c)
    assert torch.allclose(mid[:, 0], 0.5 * (lo + hi))
    assert torch.equal(ZoneMPC(field, MPCConfig(warm_start="u_min")).warm_start(c)[:, 0], lo)


def test_no_irrigation_day_returns_zeros_without_the_model(field):
    class Exploding:
        n_zones, horizon = 3, 4

        def predict(self, u_mm):
            raise AssertionError("the model must not be called")

    sol = ZoneMPC(field).solve(Exploding(), [0, 0, 0, 0])
    assert torch.equal(sol.u_mm, torch.zeros(3, 4, dtype=F64))
    assert sol.n_evaluations == 0 and sol.success and sol.theta_rz is None and sol.cost is None
    sol = ZoneMPC(field).solve(Exploding(), torch.zeros(3, 4, dtype=torch.bool))
    assert torch.equal(sol.u_mm, torch.zeros(3, 4, dtype=F64))


# ---------------------------------------------------------------------- optimality (bucket)
def grid_search(mpc, model, c, n):
    """Brute force over an n-point grid of every free day (the zones are independent)."""
    m, h = model.n_zones, model.horizon
    cm = check_decisions(c, m, h)
    lo, hi = mpc.u_min, mpc.u_max
    free = cm[0].nonzero().flatten().tolist()
    assert all(torch.equal(cm[i], cm[0]) for i in range(m))
    s = torch.linspace(0, 1, n, dtype=F64)
    mesh = torch.stack(torch.meshgrid(*[s] * len(free), indexing="ij"), -1).reshape(-1, len(free))
    b = mesh.shape[0]
    cand = torch.zeros(m, b, h, dtype=F64)
    for j, k in enumerate(free):
        cand[:, :, k] = lo[:, None] + (hi - lo)[:, None] * mesh[None, :, j]
    with torch.no_grad():
        cost = mpc.cost(model.predict(cand), cand)  # [M, B]
    best = cost.argmin(1)
    return cost.min(1).values, cand[torch.arange(m), best]


def test_bucket_optimum_matches_grid_search(field):
    h = 4
    # below the band, inside it, and a zone that needs most of two full irrigations
    model = bucket([0.17, 0.24, 0.19], h, et0=7.0)
    c = [1, 0, 1, 0]
    mpc = ZoneMPC(field)
    sol = mpc.solve(model, c)
    assert_feasible(field, sol, c)
    n = 201
    j_grid, u_grid = grid_search(mpc, model, c, n)
    spacing = float((mpc.u_max - mpc.u_min).max()) / (n - 1)
    assert bool((sol.cost <= j_grid + 1e-6).all()), (sol.cost, j_grid)
    assert float((sol.u_mm - u_grid).abs().max()) <= 2 * spacing
    # the grid's own cost is within its discretisation of the optimum
    assert bool((j_grid - sol.cost).abs().max() < 5.0)


def test_dry_zone_gets_more_water(field):
    h = 3
    model = bucket([0.14, 0.24, 0.24], h, et0=3.0)  # MZ1 far below ν_lo = 0.20, MZ2 inside
    sol = ZoneMPC(field).solve(model, [1, 0, 0])
    assert float(sol.u_mm[0, 0]) > float(sol.u_mm[1, 0]) + 5.0
    assert float(sol.u_mm[0, 0]) == pytest.approx(float(field.irrigation_bounds_mm()[1][0]))
    assert float(sol.u_mm[1, 0]) == pytest.approx(float(field.irrigation_bounds_mm()[0][1]))


def test_huge_irrigation_cost_gives_u_min(field):
    h = 4
    model = bucket([0.12, 0.15, 0.18], h, et0=6.0)  # all dry: water would be wanted
    c = [[1, 1, 0, 1], [0, 1, 1, 0], [1, 0, 0, 0]]
    cheap = ZoneMPC(field).solve(model, c)
    assert float(cheap.u_mm.max()) > 20.0  # with the default R_u the dry zones irrigate a lot
    sol = ZoneMPC(field, MPCConfig(r_u=1e12)).solve(model, c, u0=torch.full((3, h), 20.0))
    cm = check_decisions(c, 3, h)
    lo = field.irrigation_bounds_mm()[0][:, None].expand(3, h)
    assert torch.equal(sol.u_mm[cm], lo[cm])
    assert bool((sol.u_mm[~cm] == 0).all())


def test_zero_weights_on_the_band_give_u_min(field):
    model = bucket([0.12, 0.15, 0.18], 2)
    sol = ZoneMPC(field, MPCConfig(q_hi=0.0, q_lo=0.0)).solve(model, [1, 1])
    assert torch.allclose(sol.u_mm, field.irrigation_bounds_mm()[0][:, None].expand(3, 2))


# ---------------------------------------------------------------------- physics model
#: dry MZ1/MZ3 (θ_RZ ≈ 0.13/0.17 at −5 m) and MZ2 inside the band; hot day
PHYS_HEADS = [-5.0, -0.5, -5.0]


@pytest.fixture(scope="module")
def physics3(field):
    heads = torch.tensor(PHYS_HEADS, dtype=F64)[:, None].expand(3, field.grid.n_nodes)
    return PhysicsZoneModel(
        field, heads, [0.0] * 3, [6.0] * 3, [1.1] * 3, [0.4] * 3, [0.8] * 3, steps_per_day=12
    )


def test_models_follow_the_protocol(physics3):
    from scmarl.control import ZoneModel

    s = BucketSurrogate()
    past, th0 = surrogate_inputs(3, s.lookback)
    sur = SurrogateZoneModel(s, past, th0, [0.0], [1.0], [5.0], [0.4])
    for m in (physics3, sur, bucket([0.2] * 3, 2)):
        assert isinstance(m, ZoneModel)


def test_physics_model_batch_matches_single(field, physics3):
    u = t64([[0.0, 5.0, 0.0], [10.0, 0.0, 2.0], [30.0, 0.0, 0.0]])
    th = physics3.predict(u)
    assert th.shape == (3, 3)
    cand = torch.stack([u, 0.5 * u], 1)  # [M, 2, H]
    thb = physics3.predict(cand)
    assert thb.shape == (3, 2, 3)
    assert torch.allclose(thb[:, 0], th, atol=1e-12)
    # more water, wetter root zone
    assert bool((thb[:, 0, 0] >= thb[:, 1, 0]).all()) and float(thb[2, 0, 0] - thb[2, 1, 0]) > 0.01


def test_physics_optimum_matches_grid_search(field, physics3):
    c = [1, 0, 0]
    mpc = ZoneMPC(field)
    sol = mpc.solve(physics3, c)
    assert_feasible(field, sol, c)
    n = 41
    j_grid, u_grid = grid_search(mpc, physics3, c, n)
    spacing = float((mpc.u_max - mpc.u_min).max()) / (n - 1)
    assert bool((sol.cost <= j_grid + 1e-6 * j_grid.abs() + 1e-6).all()), (sol.cost, j_grid)
    assert float((sol.u_mm - u_grid).abs().max()) <= spacing
    # dry zones get far more than the one inside the band (which gets u_min: water only costs)
    u0 = sol.u_mm[:, 0]
    assert float(u0[0]) > float(u0[1]) + 5.0 and float(u0[2]) > float(u0[1]) + 5.0
    assert float(u0[1]) == pytest.approx(float(mpc.u_min[1]))


def test_physics_gradient_matches_finite_differences(field):
    heads = torch.tensor([-5.0, -0.3, -3.0], dtype=F64)[:, None].expand(3, field.grid.n_nodes)
    model = PhysicsZoneModel(field, heads, [0.0, 2.0], [6.0, 4.0], [1.1, 1.0], [0.3, 0.35],
                             steps_per_day=6)  # fmt: skip
    mpc = ZoneMPC(field)
    u = t64([[5.0, 4.0], [8.0, 1.0], [4.0, 3.0]]).requires_grad_(True)
    theta = model.predict(u)
    j = mpc.cost(theta, u).sum()
    (g,) = torch.autograd.grad(j, u)
    # the band terms are active in every zone (else the check would only test R_u)
    with torch.no_grad():
        lo, hi = mpc.nu_lo[:, None], mpc.nu_hi[:, None]
        assert bool(((theta < lo) | (theta > hi)).any(1).all())
    eps = 1e-4
    for i in range(3):
        for k in range(2):
            up, um = u.detach().clone(), u.detach().clone()
            up[i, k] += eps
            um[i, k] -= eps
            with torch.no_grad():
                fd = mpc.cost(model.predict(up), up).sum() - mpc.cost(model.predict(um), um).sum()
            fd = float(fd) / (2 * eps)
            assert float(g[i, k]) == pytest.approx(fd, rel=1e-5, abs=1e-6), (i, k)


def test_physics_model_validation(field):
    heads = field.initial_heads()
    wx = ([0.0] * 2, [5.0] * 2, [1.0] * 2, [0.4] * 2)
    with pytest.raises(ValueError, match="heads"):
        PhysicsZoneModel(field, heads[:2], *wx)
    with pytest.raises(ValueError, match="heads"):
        PhysicsZoneModel(field, heads * math.nan, *wx)
    with pytest.raises(ValueError, match="et0_mm"):
        PhysicsZoneModel(field, heads, [0.0] * 2, [5.0] * 3, [1.0] * 2, [0.4] * 2)
    with pytest.raises(ValueError, match="rain_mm"):
        PhysicsZoneModel(field, heads, [-1.0, 0.0], *wx[1:])
    with pytest.raises(ValueError, match="canopy"):
        PhysicsZoneModel(field, heads, *wx, canopy=[1.5, 1.0])
    with pytest.raises(ValueError):
        PhysicsZoneModel(field, heads, *wx[:3], [0.0, 0.4])  # root depth 0
    m = PhysicsZoneModel(field, heads, *wx, steps_per_day=2)
    with pytest.raises(ValueError, match="u_mm"):
        m.predict(torch.zeros(3, 3, dtype=F64))
    with pytest.raises(ValueError, match="u_mm"):
        m.predict(torch.zeros(2, 2, dtype=F64))


# ---------------------------------------------------------------------- bad inputs
@pytest.mark.parametrize(
    "c, match",
    [
        ([1, 0, 0.5], "binary"),
        ([1, 0, 2], "binary"),
        ([1, 0, math.nan], "binary"),
        ([1, 0], r"\[H\]"),  # horizon mismatch
        ([1, 0, 1, 0], r"\[H\]"),
        ([[1, 0, 1]] * 2, r"\[M, H\]"),  # 2 zones of 3
        ([[[1, 0, 1]]] * 3, r"\[M, H\]"),
        ("101", "0/1"),
        ([1, 0, 1j], "complex"),
    ],
)
def test_bad_decisions_raise(field, c, match):
    with pytest.raises(ValueError, match=match):
        ZoneMPC(field).solve(bucket([0.2] * 3, 3), c)


def test_bad_warm_start_and_model_raise(field):
    mpc, model = ZoneMPC(field), bucket([0.2] * 3, 3)
    with pytest.raises(ValueError, match="NaN"):
        mpc.solve(model, [1, 0, 1], u0=t64([[math.nan, 0.0, 5.0]] * 3))
    with pytest.raises(ValueError, match="u0"):
        mpc.solve(model, [1, 0, 1], u0=t64([[1.0, 0.0, 5.0, 0.0]] * 3))
    with pytest.raises(ValueError, match="u0"):
        mpc.solve(model, [1, 0, 1], u0=t64([1.0, 0.0, 5.0]))
    with pytest.raises(ValueError, match="zones"):
        mpc.solve(bucket([0.2] * 2, 3), [1, 0, 1])


def test_bad_config_raises():
    for kw in (
        {"q_hi": -1.0},
        {"r_u": math.nan},
        {"maxiter": 0},
        {"maxfun": 1.5},
        {"gtol": 0.0},
        {"warm_start": "agents"},
    ):
        with pytest.raises(ValueError):
            MPCConfig(**kw)


def test_non_finite_model_output_raises(field):
    class Broken:
        n_zones, horizon = 3, 2

        def predict(self, u_mm):
            return u_mm * math.nan

    with pytest.raises(RuntimeError, match="non-finite"):
        ZoneMPC(field).solve(Broken(), [1, 0])


# ---------------------------------------------------------------------- surrogate adapter
class BucketSurrogate:
    """Stand-in with ``FieldSurrogate.rollout``'s signature: a linear bucket in which the look-back
    days also matter (a small memory term), recording the inputs it got."""

    lookback = 3

    def __init__(self, depth_mm=400.0):
        self.depth_mm = depth_mm
        self.calls = []

    def rollout(self, past, theta0, future):
        assert past.shape[:-2] == theta0.shape == future.shape[:-2]
        assert past.shape[-2:] == (self.lookback - 1, 5) and future.shape[-1] == 4
        self.calls.append(future.detach().clone())
        net = (future[..., 0] - future[..., 1] * future[..., 2]) / self.depth_mm
        memory = 1e-3 * past[..., -1, 1].unsqueeze(-1)  # yesterday's water
        return theta0.unsqueeze(-1) + net.cumsum(-1) + memory


def surrogate_inputs(m, lookback):
    past = torch.zeros(m, lookback - 1, 5, dtype=F64)
    past[..., 0], past[..., 2], past[..., 3], past[..., 4] = 0.2, 1.0, 5.0, 0.4
    return past, t64([0.15, 0.22, 0.26][:m])


def test_surrogate_adapter_builds_future(field):
    s = BucketSurrogate()
    past, th0 = surrogate_inputs(3, s.lookback)
    rain = t64([[0.0, 4.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 9.0]])
    m = SurrogateZoneModel(s, past, th0, rain, kc=[1.0, 1.1, 1.2], et0_mm=[5.0, 6.0, 7.0],
                           root_depth=[0.3, 0.35, 0.4])  # fmt: skip
    u = t64([[10.0, 0.0, 5.0], [0.0, 0.0, 0.0], [3.0, 3.0, 3.0]])
    th = m.predict(u)
    fut = s.calls[-1]
    assert fut.shape == (3, 3, 4)
    assert torch.equal(fut[..., 0], u + rain)
    assert torch.equal(fut[..., 1], t64([1.0, 1.1, 1.2]).expand(3, 3))
    assert torch.equal(fut[..., 2], t64([5.0, 6.0, 7.0]).expand(3, 3))
    assert torch.equal(fut[..., 3], t64([0.3, 0.35, 0.4]).expand(3, 3))
    cand = torch.stack([u, 2 * u, torch.zeros_like(u)], 1)
    thb = m.predict(cand)
    assert thb.shape == (3, 3, 3) and torch.allclose(thb[:, 0], th)
    assert s.calls[-1].shape == (3, 3, 3, 4)


def test_surrogate_mpc_matches_grid(field):
    s = BucketSurrogate()
    past, th0 = surrogate_inputs(3, s.lookback)
    h = 3
    m = SurrogateZoneModel(s, past, th0, [0.0] * h, [1.0] * h, [6.0] * h, [0.4] * h)
    mpc = ZoneMPC(field)
    c = [0, 1, 0]
    sol = mpc.solve(m, c, u0=t64([[0.0, 50.0, 0.0]] * 3))
    assert_feasible(field, sol, c)
    j_grid, u_grid = grid_search(mpc, m, c, 401)
    assert bool((sol.cost <= j_grid + 1e-6).all())
    assert float((sol.u_mm - u_grid).abs().max()) < 0.2


def test_surrogate_adapter_validation():
    s = BucketSurrogate()
    past, th0 = surrogate_inputs(3, s.lookback)
    wx = ([0.0] * 2, [1.0] * 2, [5.0] * 2, [0.4] * 2)
    with pytest.raises(ValueError, match="past"):
        SurrogateZoneModel(s, past[:, :1], th0, *wx)
    with pytest.raises(ValueError, match="finite"):
        SurrogateZoneModel(s, past, th0 * math.nan, *wx)
    with pytest.raises(ValueError, match="rollout"):
        SurrogateZoneModel(object(), past, th0, *wx)
    with pytest.raises(ValueError, match="kc"):
        SurrogateZoneModel(s, past, th0, [0.0] * 2, [1.0] * 3, [5.0] * 2, [0.4] * 2)


def test_real_field_surrogate_in_the_mpc(field):
    sm = pytest.importorskip("scmarl.surrogate.model")
    cfg = sm.SurrogateConfig(hidden=8, layers=1)
    net = sm.FieldSurrogate(field.zone_names, cfg, torch.Generator().manual_seed(0)).double()
    h = 4
    past, th0 = surrogate_inputs(3, net.lookback)
    model = SurrogateZoneModel(net, past, th0, [0.0, 3.0, 0.0, 0.0], [1.0] * h, [5.0] * h,
                               [0.4] * h)  # fmt: skip
    u = torch.full((3, h), 10.0, dtype=F64, requires_grad=True)
    th = model.predict(u)
    assert th.shape == (3, h) and th.dtype == F64
    (g,) = torch.autograd.grad(th.sum(), u)
    assert bool(torch.isfinite(g).all()) and float(g.abs().sum()) > 0
    thb = model.predict(torch.stack([u.detach(), u.detach() * 0], 1))
    assert torch.allclose(thb[:, 0], th.detach(), atol=1e-12)
    mpc = ZoneMPC(field)
    c = [[1, 0, 1, 0], [0, 1, 0, 0], [1, 1, 1, 1]]
    u0 = t64([[40.0, 1.0, -3.0, 0.0]] * 3)
    sol = mpc.solve(model, c, u0)
    assert_feasible(field, sol, c)
    with torch.no_grad():
        u_start = mpc.warm_start(check_decisions(c, 3, h), u0)
        j_start = mpc.cost(model.predict(u_start), u_start)
    assert float(sol.cost.sum()) <= float(j_start.sum()) + 1e-9
