"""Per-zone MPC (paper Appendix A): constraints, optimality against grid search, sanity, gradients,
input validation, and the physics / surrogate / bucket zone models; both solve methods
("lbfgsb" and "scp") where cheap."""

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
from scmarl.control.mpc import (
    DEFAULT_FD_STEP_MM,
    DEFAULT_METHOD,
    METHOD_LBFGSB,
    METHOD_SCP,
    METHODS,
    autograd_jacobian,
    fd_jacobian,
    free_days,
    hinge_box_qp,
)

F64 = torch.float64
#: relative tolerance between the costs the two methods reach
METHOD_RTOL = 1e-3


def t64(x):
    return torch.as_tensor(x, dtype=F64)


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
    from scmarl.envs.rewards import DEFAULT_Q_HI, DEFAULT_Q_LO, DEFAULT_R_U

    cfg = MPCConfig()
    assert (cfg.q_hi, cfg.q_lo, cfg.r_u) == (DEFAULT_Q_HI, DEFAULT_Q_LO, DEFAULT_R_U)
    assert (cfg.q_hi, cfg.q_lo, cfg.r_u) == (1.2e6, 1.0e6, 9000.0)


# ---------------------------------------------------------------------- constraints
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("per_zone", [False, True])
def test_constraints_hold_exactly(field, per_zone, method):
    h = 6
    model = bucket([0.15, 0.24, 0.33], h, et0=6.0)
    c = (
        [[1, 0, 1, 1, 0, 0], [0, 1, 0, 0, 1, 1], [1, 1, 1, 1, 1, 1]]
        if per_zone
        else [1, 0, 1, 0, 1, 0]
    )
    u0 = t64([[-5.0, 7.0, 100.0, 1e-3, 50.0, -1.0]] * 3)  # far outside the bounds
    sol = ZoneMPC(field, MPCConfig(method=method)).solve(model, c, u0)
    assert sol.method == method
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


@pytest.mark.parametrize("method", METHODS)
def test_bucket_optimum_matches_grid_search(field, method):
    h = 4
    # below the band, inside it, and a zone that needs most of two full irrigations
    model = bucket([0.17, 0.24, 0.19], h, et0=7.0)
    c = [1, 0, 1, 0]
    mpc = ZoneMPC(field, MPCConfig(method=method))
    sol = mpc.solve(model, c)
    assert_feasible(field, sol, c)
    n = 201
    j_grid, u_grid = grid_search(mpc, model, c, n)
    spacing = float((mpc.u_max - mpc.u_min).max()) / (n - 1)
    assert bool((sol.cost <= j_grid + 1e-6).all()), (sol.cost, j_grid)
    assert float((sol.u_mm - u_grid).abs().max()) <= 2 * spacing
    # the grid's own cost is within its discretisation of the optimum
    assert bool((j_grid - sol.cost).abs().max() < 5.0)


@pytest.mark.parametrize("method", METHODS)
def test_dry_zone_gets_more_water(field, method):
    h = 3
    model = bucket([0.14, 0.24, 0.24], h, et0=3.0)  # MZ1 far below ν_lo = 0.20, MZ2 inside
    sol = ZoneMPC(field, MPCConfig(method=method)).solve(model, [1, 0, 0])
    assert float(sol.u_mm[0, 0]) > float(sol.u_mm[1, 0]) + 5.0
    assert float(sol.u_mm[0, 0]) == pytest.approx(float(field.irrigation_bounds_mm()[1][0]))
    assert float(sol.u_mm[1, 0]) == pytest.approx(float(field.irrigation_bounds_mm()[0][1]))


@pytest.mark.parametrize("method", METHODS)
def test_huge_irrigation_cost_gives_u_min(field, method):
    h = 4
    model = bucket([0.12, 0.15, 0.18], h, et0=6.0)  # all dry: water would be wanted
    c = [[1, 1, 0, 1], [0, 1, 1, 0], [1, 0, 0, 0]]
    cheap = ZoneMPC(field, MPCConfig(method=method)).solve(model, c)
    assert float(cheap.u_mm.max()) > 20.0  # with the default R_u the dry zones irrigate a lot
    cfg = MPCConfig(r_u=1e12, method=method)
    sol = ZoneMPC(field, cfg).solve(model, c, u0=torch.full((3, h), 20.0))
    cm = check_decisions(c, 3, h)
    lo = field.irrigation_bounds_mm()[0][:, None].expand(3, h)
    assert torch.equal(sol.u_mm[cm], lo[cm])
    assert bool((sol.u_mm[~cm] == 0).all())


@pytest.mark.parametrize("method", METHODS)
def test_zero_weights_on_the_band_give_u_min(field, method):
    model = bucket([0.12, 0.15, 0.18], 2)
    sol = ZoneMPC(field, MPCConfig(q_hi=0.0, q_lo=0.0, method=method)).solve(model, [1, 1])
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


@pytest.mark.parametrize("method", METHODS)
def test_physics_optimum_matches_grid_search(field, physics3, method):
    c = [1, 0, 0]
    mpc = ZoneMPC(field, MPCConfig(method=method))
    sol = mpc.solve(physics3, c)
    assert sol.method == method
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


def test_physics_model_without_gradients_is_the_per_day_model(field):
    """predict without a gradient runs every day in one solver call (step_days); with one it
    steps day by day for autograd: the same θ_RZ, on per-zone weather and several candidates
    (to the hydraulic tables' error: the autograd path evaluates the closed forms)."""
    heads = torch.tensor([-5.0, -0.3, -3.0], dtype=F64)[:, None].expand(3, field.grid.n_nodes)
    rain = t64([[0.0, 30.0, 0.0, 2.0], [0.0, 0.0, 12.0, 0.0], [5.0, 0.0, 0.0, 0.0]])
    model = PhysicsZoneModel(field, heads, rain, [6.0, 4.0, 7.0, 5.0], [1.1, 1.0, 0.9, 1.0],
                             [0.3, 0.35, 0.4, 0.4], steps_per_day=6)  # fmt: skip
    g = torch.Generator().manual_seed(0)
    u = (
        30.0
        * torch.rand(3, 4, 4, generator=g, dtype=F64)
        * (torch.rand(3, 4, 4, generator=g) > 0.6)
    )
    fast = model.predict(u)
    slow = model.predict(u.clone().requires_grad_(True)).detach()
    assert fast.shape == (3, 4, 4)
    assert torch.allclose(fast, slow, rtol=0, atol=1e-9)
    assert float((fast[:, :, -1].amax(1) - fast[:, :, -1].amin(1)).min()) > 1e-3  # u matters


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
        {"method": "newton"},
        {"jacobian": "exact"},
        {"fd_step_mm": 0.0},
        {"scp_maxiter": 0},
        {"scp_trust_fraction": -1.0},
        {"scp_ftol": math.inf},
    ):
        with pytest.raises(ValueError):
            MPCConfig(**kw)


@pytest.mark.parametrize("method", METHODS)
def test_non_finite_model_output_raises(field, method):
    class Broken:
        n_zones, horizon = 3, 2

        def predict(self, u_mm):
            return u_mm * math.nan

    with pytest.raises(RuntimeError, match="non-finite"):
        ZoneMPC(field, MPCConfig(method=method)).solve(Broken(), [1, 0])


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


@pytest.mark.parametrize("method", METHODS)
def test_surrogate_mpc_matches_grid(field, method):
    s = BucketSurrogate()
    past, th0 = surrogate_inputs(3, s.lookback)
    h = 3
    m = SurrogateZoneModel(s, past, th0, [0.0] * h, [1.0] * h, [6.0] * h, [0.4] * h)
    mpc = ZoneMPC(field, MPCConfig(method=method))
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


# ---------------------------------------------------------------------- SCP method
def test_method_resolution(field):
    assert DEFAULT_METHOD in METHODS and MPCConfig().method is None
    model = bucket([0.2] * 3, 2)
    assert ZoneMPC(field).method_for(model) == DEFAULT_METHOD
    model.preferred_method = METHOD_LBFGSB
    assert ZoneMPC(field).method_for(model) == METHOD_LBFGSB
    assert ZoneMPC(field).solve(model, [1, 0]).method == METHOD_LBFGSB
    assert ZoneMPC(field, MPCConfig(method=METHOD_SCP)).method_for(model) == METHOD_SCP
    model.preferred_method = "bogus"  # ignored
    assert ZoneMPC(field).method_for(model) == DEFAULT_METHOD
    # finite-difference step: config, else the model's suggestion, else the default
    assert ZoneMPC(field).fd_step_for(model) == DEFAULT_FD_STEP_MM
    model.fd_step_mm = 0.3
    assert ZoneMPC(field).fd_step_for(model) == 0.3
    assert ZoneMPC(field, MPCConfig(fd_step_mm=0.01)).fd_step_for(model) == 0.01


def test_surrogate_suggests_a_larger_fd_step_in_float32(field):
    sm = pytest.importorskip("scmarl.surrogate.model")
    from scmarl.control.models import SURROGATE_FD_STEP_MM_FLOAT32

    cfg = sm.SurrogateConfig(hidden=4, layers=1)
    net = sm.FieldSurrogate(field.zone_names, cfg, torch.Generator().manual_seed(0))
    past, th0 = surrogate_inputs(3, net.lookback)
    wx = (past, th0, [0.0], [1.0], [5.0], [0.4])
    assert SurrogateZoneModel(net, *wx).fd_step_mm == SURROGATE_FD_STEP_MM_FLOAT32
    assert SurrogateZoneModel(net.double(), *wx).fd_step_mm is None
    s = BucketSurrogate()
    assert SurrogateZoneModel(s, *surrogate_inputs(3, s.lookback), [0.0], [1.0], [5.0],
                              [0.4]).fd_step_mm is None  # fmt: skip


def test_free_days_padding():
    cm = torch.tensor([[1, 0, 1, 1], [0, 0, 0, 0], [0, 1, 0, 0]], dtype=torch.bool)
    assert free_days(cm).tolist() == [[0, 2, 3], [-1, -1, -1], [1, -1, -1]]


def test_fd_jacobian_matches_autograd_on_physics(field):
    heads = torch.tensor([-5.0, -0.3, -3.0], dtype=F64)[:, None].expand(3, field.grid.n_nodes)
    model = PhysicsZoneModel(field, heads, [0.0, 2.0, 0.0], [6.0, 4.0, 5.0], [1.1, 1.0, 1.0],
                             [0.3, 0.35, 0.35], steps_per_day=6)  # fmt: skip
    # per-zone free days (padded candidate batch), amounts inside the bounds
    cm = check_decisions([[1, 0, 1], [1, 1, 0], [0, 1, 0]], 3, 3)
    u = torch.where(cm, t64([[5.0, 0.0, 12.0], [20.0, 8.0, 0.0], [0.0, 30.0, 0.0]]), 0.0)
    th_a, g_a = autograd_jacobian(model, u, cm)
    th_f, g_f = fd_jacobian(model, u, cm, DEFAULT_FD_STEP_MM)
    assert g_a.shape == g_f.shape == (3, 3, 2)
    assert torch.allclose(th_a, th_f, atol=1e-12) and torch.allclose(th_a, model.predict(u))
    assert float(g_a.abs().max()) > 1e-3  # a real sensitivity (≈ 1/(1000·root depth))
    err = float((g_f - g_a).abs().max() / g_a.abs().max())
    assert err < 1e-3, err
    # the padding column of MZ3 (one free day) and days before a free day are exactly 0
    assert bool((g_f[2, :, 1] == 0).all()) and float(g_f[2, 0, 0]) == 0.0
    # a day at u_max is differenced backwards (never outside the bounds)
    hi = field.irrigation_bounds_mm()[1][:, None].expand(3, 3)
    u_hi = torch.where(cm, hi, 0.0)
    _, g_b = fd_jacobian(model, u_hi, cm, DEFAULT_FD_STEP_MM, hi)
    _, g_ab = autograd_jacobian(model, u_hi, cm)
    assert float((g_b - g_ab).abs().max() / g_ab.abs().max()) < 1e-3


def test_hinge_box_qp_matches_brute_force():
    import numpy as np

    rng = np.random.default_rng(0)
    th = np.array([0.17, 0.19, 0.27, 0.29])
    g = np.tril(np.full((4, 2), 0.002)) + 1e-4 * rng.random((4, 2))
    lo, hi = np.array([-10.0, -10.0]), np.array([25.0, 25.0])
    d, f = hinge_box_qp(th, g, 0.2, 0.28, 1.2e6, 1.0e6, 9.0, lo, hi)
    s = np.linspace(-10.0, 25.0, 351)
    dd = np.stack(np.meshgrid(s, s, indexing="ij"), -1).reshape(-1, 2)
    tl = th[None] + dd @ g.T
    cost = (1.2e6 * np.maximum(tl - 0.28, 0) ** 2 + 1e6 * np.maximum(0.2 - tl, 0) ** 2).sum(1)
    cost = cost + 9.0 * dd.sum(1)
    assert f <= cost.min() + 1e-9 and bool(np.all(d >= lo) and np.all(d <= hi))
    assert float(np.abs(d - dd[cost.argmin()]).max()) <= 0.1


def _hinge_box_qp_reference(theta, g, lo_b, hi_b, q_hi, q_lo, r, d_lo, d_hi, maxiter=100):
    """hinge_box_qp as first written: an Armijo search halving down to α = 1e-30."""
    import numpy as np

    from scmarl.control.scp import hinge_cost

    args = (theta, g, lo_b, hi_b, q_hi, q_lo, r)
    d = np.zeros(g.shape[1])
    f_cur = hinge_cost(d, *args)
    for _ in range(maxiter):
        tl = theta + g @ d
        over, under = np.maximum(tl - hi_b, 0.0), np.maximum(lo_b - tl, 0.0)
        grad = g.T @ (2.0 * q_hi * over - 2.0 * q_lo * under) + r
        pg = np.abs(d - np.clip(d - grad, d_lo, d_hi)).max()
        if pg <= 1e-9:
            break
        w = 2.0 * q_hi * (tl > hi_b) + 2.0 * q_lo * (tl < lo_b)
        hess = g.T @ (w[:, None] * g)
        eps = min(1e-8, pg)
        active = ((d <= d_lo + eps) & (grad > 0)) | ((d >= d_hi - eps) & (grad < 0))
        free = ~active
        p = np.where(active, -grad, 0.0)
        if free.any():
            hf = hess[np.ix_(free, free)]
            reg = 1e-10 * float(np.trace(hf)) / int(free.sum()) + 1e-14
            p[free] = -np.linalg.solve(hf + reg * np.eye(int(free.sum())), grad[free])
        alpha, d_new, f_new = 1.0, d, f_cur
        while alpha > 1e-30:
            d_try = np.clip(d + alpha * p, d_lo, d_hi)
            f_try = hinge_cost(d_try, *args)
            if f_try <= f_cur + 1e-4 * float(grad @ (d_try - d)):
                d_new, f_new = d_try, f_try
                break
            alpha *= 0.5
        if np.abs(d_new - d).max() <= 1e-12:
            break
        d, f_cur = d_new, f_new
    return d, f_cur


def test_hinge_box_qp_line_search_shortcuts_change_nothing():
    """The search skips points it has rejected and stops below steps of 1e-12: the same d and
    cost, bit for bit, as halving on to 1e-30, on random problems and on ones that start where
    no hinge is active (no curvature: Newton's step is huge and most halvings clip to a bound)."""
    import numpy as np

    rng = np.random.default_rng(3)
    for k in range(60):
        h, f = 14, int(rng.integers(1, 6))
        g = np.tril(rng.uniform(0.001, 0.003, (h, f)), -int(rng.integers(0, 3)))
        th = rng.uniform(0.22, 0.26, h) if k % 2 else rng.uniform(0.15, 0.32, h)
        lo, hi = -rng.uniform(0.5, 2.5, f), rng.uniform(20.0, 28.0, f)
        args = (th, g, 0.2, 0.28, 1.2e6, 1.0e6, 9.0, lo, hi)
        d, cost = hinge_box_qp(*args)
        d_ref, cost_ref = _hinge_box_qp_reference(*args)
        assert np.array_equal(d, d_ref) and cost == cost_ref, k


def test_scp_autograd_jacobian_matches(field):
    model = bucket([0.17, 0.24, 0.19], 4, et0=7.0)
    c = [[1, 0, 1, 0], [0, 1, 0, 0], [1, 1, 1, 1]]
    ref = ZoneMPC(field, MPCConfig(method=METHOD_LBFGSB)).solve(model, c)
    for jac in ("fd", "autograd"):
        sol = ZoneMPC(field, MPCConfig(method=METHOD_SCP, jacobian=jac)).solve(model, c)
        assert_feasible(field, sol, c)
        assert sol.success and sol.n_evaluations == sol.n_iterations + 1
        assert sol.n_evaluations <= 3  # the model is linear: one step (plus its check)
        assert torch.allclose(sol.cost, ref.cost, rtol=1e-6, atol=1e-6)


def test_scp_matches_lbfgsb_on_physics(field, physics3):
    # two free days for every zone, and per-zone decisions
    for c in ([1, 1, 0], [[1, 0, 1], [0, 1, 1], [1, 1, 0]]):
        sols = {m: ZoneMPC(field, MPCConfig(method=m)).solve(physics3, c) for m in METHODS}
        a, b = sols[METHOD_SCP], sols[METHOD_LBFGSB]
        assert_feasible(field, a, c)
        assert float(a.cost.sum()) <= float(b.cost.sum()) * (1 + METHOD_RTOL), (a.cost, b.cost)
        assert torch.allclose(a.cost, b.cost, rtol=METHOD_RTOL)
        assert a.n_evaluations < b.n_evaluations
        assert torch.allclose(a.theta_rz, physics3.predict(a.u_mm), atol=1e-12)


def test_scp_maxiter_stops_feasibly(field, physics3):
    c = [[1, 0, 0], [1, 0, 0], [0, 0, 1]]
    mpc = ZoneMPC(field, MPCConfig(method=METHOD_SCP, scp_maxiter=1))
    sol = mpc.solve(physics3, c)
    assert_feasible(field, sol, c)
    assert sol.n_iterations == 1 and sol.n_evaluations == 2
    with torch.no_grad():
        u_start = mpc.warm_start(check_decisions(c, 3, 3))
        j_start = mpc.cost(physics3.predict(u_start), u_start)
    assert bool((sol.cost <= j_start + 1e-9).all())
    assert not sol.success or "converged" in sol.message
