"""Property-based tests of the Richards solver (hypothesis): random valid soils, heads, forcing.

Properties: the heads stay finite and within physical bounds, the water balance closes to
1e-8 mm, a batch equals its columns run alone, and more rain never means less storage.
Example counts are bounded (:data:`EXAMPLES`) so the file stays well under a minute in CI.
"""

from __future__ import annotations

import math

import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scmarl.field import Field
from scmarl.physics.hydraulics import SoilParameters, pressure_head, water_content
from scmarl.physics.solver import DailyForcing, RichardsSolver, SolverConfig
from scmarl.physics.uptake import StressParameters
from scmarl.settings.solver import DEFAULT_H_CRIT

F64 = torch.float64
BALANCE_TOL_MM = 1e-8
#: Examples per property (each runs one to three solver days on a few columns).
EXAMPLES = 40
#: Documented parameter ranges of the fuzzed soils (loamy sands to silty clay loams).
THETA_R = (0.02, 0.12)
THETA_S = (0.35, 0.50)
ALPHA = (0.5, 10.0)  # [1/m]
N_VG = (1.15, 2.8)
KS = (0.02, 3.0)  # [m/day]
#: Initial heads [m] and forcing ranges [mm/day].
HEAD = (-30.0, -0.05)
RAIN_MM = (0.0, 120.0)
IRRIGATION_MM = (0.0, 31.84)
ET0_MM = (0.0, 12.0)
#: Largest head the solver may return [m]: surface ponding is not stored, so saturated nodes
#: carry at most a few centimetres of pressure (none in the free-drainage steady state).
MAX_HEAD = 0.5

FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
GRID = Field.lethbridge().grid


@st.composite
def columns(draw, n: int = 3):
    """n random valid columns: soil, stress points on each retention curve, heads."""

    def u(lo_hi):
        return draw(st.floats(*lo_hi, allow_nan=False, allow_infinity=False))

    soils = [[u(THETA_R), u(THETA_S), u(ALPHA), u(N_VG), u(KS)] for _ in range(n)]
    soil = SoilParameters.from_values(*[[s[i] for s in soils] for i in range(5)])
    s = soil.nodal()
    corners = water_content(
        torch.tensor([-150.0, -4.0, -0.6, -0.1], dtype=F64), s.theta_r, s.theta_s, s.alpha, s.n
    )
    stress = StressParameters(*corners.unbind(-1))
    head0 = torch.tensor([[u(HEAD)] * GRID.n_nodes for _ in range(n)], dtype=F64)
    # a smooth random perturbation with depth
    tilt = torch.tensor([u((-0.5, 0.5)) for _ in range(n)], dtype=F64).unsqueeze(-1)
    heads = torch.minimum(
        head0 * (1 + tilt * torch.linspace(0, 1, GRID.n_nodes)), torch.tensor(-0.01)
    )
    return soil, stress, heads


@st.composite
def forcing(draw, n: int = 3):
    def vec(lo_hi):
        return torch.tensor(
            [draw(st.floats(*lo_hi, allow_nan=False, allow_infinity=False)) for _ in range(n)],
            dtype=F64,
        )

    return DailyForcing(
        rain_mm=vec(RAIN_MM),
        irrigation_mm=vec(IRRIGATION_MM),
        et0_mm=vec(ET0_MM),
        kc=vec((0.2, 1.25)),
        root_depth=vec((0.2, 0.5)),
        canopy_fraction=vec((0.3, 1.0)),
    )


def _storage_mm(heads, soil) -> torch.Tensor:
    s = soil.nodal()
    theta = water_content(heads, s.theta_r, s.theta_s, s.alpha, s.n)
    return (theta * GRID.volumes_tensor(F64)).sum(-1) * 1000.0


@FUZZ
@given(cols=columns(), day=forcing())
def test_heads_finite_bounded_and_balance_closes(cols, day):
    """No new head extremes: nothing wets past a few cm of pressure, and nothing dries below
    the initial heads, h_crit (evaporation stops there) or the wilting head (uptake stops)."""
    soil, stress, heads = cols
    s = soil
    h_wp = pressure_head(stress.theta_wp, s.theta_r, s.theta_s, s.alpha, s.n)  # [C]
    floor = torch.minimum(heads.min(-1).values, torch.minimum(h_wp, torch.tensor(DEFAULT_H_CRIT)))
    solver = RichardsSolver(GRID)
    for _ in range(2):
        out = solver.step(heads, soil, stress, day)
        h = out.heads
        assert bool(torch.isfinite(h).all())
        assert float(h.max()) <= MAX_HEAD
        assert bool((h.min(-1).values >= floor - 1e-6).all()), (h.min(-1).values, floor)
        assert float(out.balance.balance_error.abs().max()) <= BALANCE_TOL_MM
        for v in out.balance:
            assert bool(torch.isfinite(v).all())
        heads = h


@FUZZ
@given(cols=columns(), day=forcing())
def test_batch_equals_columns_alone(cols, day):
    soil, stress, heads = cols
    solver = RichardsSolver(GRID)
    together = solver.step(heads, soil, stress, day)
    for i in range(heads.shape[0]):

        def pick(t, i=i):
            return t[i : i + 1]

        alone = solver.step(
            pick(heads),
            SoilParameters(*[pick(t) for t in soil]),
            StressParameters(*[pick(t) for t in stress]),
            DailyForcing(*[pick(t) for t in day]),
        )
        torch.testing.assert_close(alone.heads[0], together.heads[i], rtol=0, atol=1e-12)
        assert int(alone.substeps[0]) == int(together.substeps[i])


@FUZZ
@given(cols=columns(), day=forcing(), extra=st.floats(0.5, 80.0))
def test_more_rain_never_means_less_storage(cols, day, extra):
    soil, stress, heads = cols
    for config in (SolverConfig(), SolverConfig(time_stepping="fixed")):
        solver = RichardsSolver(GRID, config)
        base = solver.step(heads, soil, stress, day)
        wetter = solver.step(heads, soil, stress, day._replace(rain_mm=day.rain_mm + extra))
        gain = _storage_mm(wetter.heads, soil) - _storage_mm(base.heads, soil)
        # adaptive stepping may take other steps for the wetter day: allow its error scale
        assert float(gain.min()) >= -1e-3, gain
        assert bool((wetter.balance.infiltration >= base.balance.infiltration - 1e-9).all())


def test_fuzz_ranges_are_valid():
    """The documented ranges themselves describe valid soils (θr < θs, n > 1, ...)."""
    soil = SoilParameters.from_values(THETA_R[1], THETA_S[0], ALPHA[0], N_VG[0], KS[0])
    assert float(soil.theta_s - soil.theta_r) > 0 and math.isfinite(float(soil.n))
