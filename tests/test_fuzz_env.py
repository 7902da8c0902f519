"""Property-based tests of :class:`~scmarl.envs.IrrigationEnv` (hypothesis), in both zone layouts.

Each environment (the ``"groups"`` layout on the Lethbridge field, the ``"stacked"`` layout on a
synthetic 4-zone field; :data:`BATCH` fields, :data:`DAYS`-day episodes, the default adaptive
solver at ``steps_per_day=4``) first passes TorchRL's ``check_env_specs`` once. Then:

* random valid action sequences (coordinator decisions in {0, 1}, zone amounts anywhere in
  [0, u_max] including both ends, float32 or float64) keep every observation, reward and done
  flag inside its spec (``spec.is_in``) and finite, θ in [0, 1], the applied irrigation exactly
  c·a (never clamped), the water balance closed, and the episode truncated after :data:`DAYS`
  days (one more step is a ``RuntimeError``);
* random invalid actions always raise, before the env changes state: ``ValueError`` for a NaN /
  inf / negative / above-u_max amount, a coordinator value other than 0 or 1 (NaN and inf
  included), a wrong shape, a complex dtype or a value that is not a tensor; ``KeyError`` for a
  missing action. After the error a valid step still works.

Example counts are bounded (per layout): :data:`VALID_EXAMPLES` action sequences and
:data:`INVALID_EXAMPLES` invalid actions of each kind in :data:`INVALID_KINDS` (one parametrized
test each), a few seconds in all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from torchrl.envs.utils import check_env_specs

from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
from scmarl.envs.irrigation import DIAGNOSTICS_KEY
from scmarl.field import Field
from scmarl.physics.solver import SolverConfig
from scmarl.settings.env import DEFAULT_ACTION_TOLERANCE

#: Random valid action sequences (one episode each) per layout.
VALID_EXAMPLES = 30
#: Random invalid actions per layout and kind of invalid action (:data:`INVALID_KINDS`).
INVALID_EXAMPLES = 12
#: Fields per env and days per episode.
BATCH = 2
DAYS = 3
#: Solver substeps per day (small: the physics is fuzzed in tests/test_fuzz_solver.py).
STEPS_PER_DAY = 4
#: Largest water-balance error accepted per step [mm].
BALANCE_TOL_MM = 1e-6
#: Layout → field of the fuzzed env.
LAYOUTS = {"groups": lambda: Field.lethbridge(), "stacked": lambda: Field.synthetic(4, seed=1)}

FUZZ = settings(
    max_examples=VALID_EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
FUZZ_INVALID = settings(FUZZ, max_examples=INVALID_EXAMPLES)


@pytest.fixture(scope="module", params=sorted(LAYOUTS))
def env(request) -> IrrigationEnv:
    config = IrrigationEnvConfig(
        episode_days=DAYS, solver=SolverConfig(steps_per_day=STEPS_PER_DAY)
    )
    env = IrrigationEnv(
        field=LAYOUTS[request.param](),
        batch_size=BATCH,
        config=config,
        seed=0,
        zone_layout=request.param,
    )
    check_env_specs(env, seed=0)
    return env


def u_max_m(env: IrrigationEnv) -> torch.Tensor:
    """Per-zone u_max [m/day] in float64, ``[M]``."""
    _, hi = env.field.irrigation_bounds_mm(torch.float64)
    return hi / 1000.0


def u_max(env: IrrigationEnv) -> torch.Tensor:
    """Per-zone u_max [m/day] as the action spec states it (observation dtype), ``[M]``."""
    return u_max_m(env).to(env.observation_dtype)


def zone_action_keys(env: IrrigationEnv) -> list[tuple[str, str]]:
    return [(g, "action") for g in env.zone_groups]


def set_actions(env: IrrigationEnv, td, c: torch.Tensor, a: torch.Tensor) -> None:
    """Write decisions ``c`` ``[B]`` and amounts ``a`` ``[B, M]`` (their dtypes kept)."""
    td.set((env.coordinator_group, "action"), c.reshape(BATCH, 1))
    if env.stacked:
        td.set((env.zone_groups[0], "action"), a.unsqueeze(-1))
    else:
        for i, g in enumerate(env.zone_groups):
            td.set((g, "action"), a[:, i].reshape(BATCH, 1, 1))


@st.composite
def valid_actions(draw, env: IrrigationEnv) -> tuple[torch.Tensor, torch.Tensor]:
    """c ``[B]`` int64 in {0, 1}; a ``[B, M]`` in [0, u_max] (ends included), float32/64."""
    m = env.n_zones
    c = torch.tensor(draw(st.lists(st.integers(0, 1), min_size=BATCH, max_size=BATCH)))
    fraction = st.one_of(st.sampled_from((0.0, 1.0)), st.floats(0.0, 1.0))
    f = torch.tensor(
        draw(st.lists(fraction, min_size=BATCH * m, max_size=BATCH * m)), dtype=torch.float64
    ).reshape(BATCH, m)
    if draw(st.booleans()):
        a = (f.to(torch.float32) * u_max(env)).clamp(max=u_max(env))
    else:
        a = f * u_max_m(env)
    return c, a


def _leaves(td):
    return [td.get(k) for k in td.keys(include_nested=True, leaves_only=True)]


@FUZZ
@given(data=st.data())
def test_valid_actions_keep_every_output_in_its_spec(env, data):
    td = env.reset()
    obs_spec, reward_spec, done_spec = (
        env.full_observation_spec,
        env.full_reward_spec,
        env.full_done_spec,
    )
    assert obs_spec.is_in(td.select(*obs_spec.keys(True, True)))
    for day in range(1, DAYS + 1):
        c, a = data.draw(valid_actions(env), label=f"actions day {day}")
        set_actions(env, td, c, a)
        out = env.step(td)["next"]
        assert obs_spec.is_in(out.select(*obs_spec.keys(True, True)))
        assert reward_spec.is_in(out.select(*reward_spec.keys(True, True)))
        assert done_spec.is_in(out.select(*done_spec.keys(True, True)))
        for leaf in _leaves(out.select(*obs_spec.keys(True, True), *reward_spec.keys(True, True))):
            assert bool(torch.isfinite(leaf).all())
        theta = env.zone_values(out, "observation")[..., : env.n_nodes]
        assert float(theta.min()) >= 0.0 and float(theta.max()) <= 1.0
        diag = out[DIAGNOSTICS_KEY]
        # c·a exactly, but for the float32 rounding of u_max (clamped to the float64 u_max:
        # the env's documented tolerance, DEFAULT_ACTION_TOLERANCE)
        amount = torch.minimum(a.to(torch.float64), u_max_m(env))
        applied = c.to(torch.float64).unsqueeze(-1) * amount * 1000.0
        torch.testing.assert_close(diag["irrigation_mm"], applied, rtol=0, atol=1e-9)
        assert float(diag["balance_error"].abs().max()) <= BALANCE_TOL_MM
        assert bool(out["truncated"].all()) == (day == DAYS)
        td = out
    set_actions(env, td, *data.draw(valid_actions(env), label="actions after the end"))
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(td)


# ----------------------------------------------------------------------------- invalid actions
def _float32_not_01(x: float) -> bool:
    v = float(torch.tensor(x, dtype=torch.float32))
    return not (v == 0.0 or v == 1.0)


#: Coordinator values that are not a decision (as int64 or, after the float32 cast, float32).
BAD_DECISIONS = st.one_of(
    st.integers(-(2**63), 2**63 - 1)
    .filter(lambda v: v not in (0, 1))
    .map(lambda v: (v, torch.int64)),
    st.floats(allow_nan=True, allow_infinity=True, width=32)
    .filter(lambda v: math.isnan(v) or _float32_not_01(v))
    .map(lambda v: (v, torch.float32)),
    st.sampled_from((math.nan, math.inf, -math.inf, 0.5, -1.0, 2.0)).map(
        lambda v: (v, torch.float64)
    ),
)


@dataclass
class BadAction:
    """One invalid action: valid decisions ``c`` and amounts ``a`` with one entry broken."""

    how: str
    c: torch.Tensor
    a: torch.Tensor
    key: tuple[str, str] | None = None  # the entry replaced or removed
    value: object = None  # what replaces it
    expected: type[Exception] = ValueError

    def apply(self, env: IrrigationEnv, td) -> None:
        set_actions(env, td, self.c, self.a)
        if self.how == "missing":
            td.del_(self.key)
        elif self.key is not None:
            value = self.value(td.get(self.key)) if callable(self.value) else self.value
            td.set(self.key, value)


ZONE_VALUE_BREAKS = ("nan", "inf", "negative", "above_max")
INVALID_KINDS = (
    *ZONE_VALUE_BREAKS,
    "decision",
    "zone_shape",
    "decision_shape",
    "complex",
    "not_a_tensor",
    "missing",
)


@st.composite
def invalid_actions(draw, env: IrrigationEnv, how: str) -> BadAction:
    m, b = env.n_zones, draw(st.integers(0, BATCH - 1))
    i = draw(st.integers(0, m - 1))
    hi = float(u_max(env)[i])
    c, a = draw(valid_actions(env))
    a = a.to(torch.float32)
    coordinator = (env.coordinator_group, "action")
    zone_key = zone_action_keys(env)[0 if env.stacked else i]
    any_key = draw(st.sampled_from([coordinator, *zone_action_keys(env)]))
    if how in ZONE_VALUE_BREAKS:
        a[b, i] = {
            "nan": lambda: math.nan,
            "inf": lambda: draw(st.sampled_from((math.inf, -math.inf))),
            "negative": lambda: -(DEFAULT_ACTION_TOLERANCE + draw(st.floats(1e-5, 1e30))),
            "above_max": lambda: hi + DEFAULT_ACTION_TOLERANCE + draw(st.floats(1e-5, 1e30)),
        }[how]()
        return BadAction(how, c, a)
    if how == "decision":
        value, dtype = draw(BAD_DECISIONS)
        c = c.to(dtype)
        c[b] = value
        return BadAction(how, c, a)
    if how == "zone_shape":
        lead = (BATCH, m) if env.stacked else (BATCH, 1)
        tail = draw(st.sampled_from(((0,), (2,), (3,), (1, 2), (2, 2))))
        return BadAction(how, c, a, zone_key, torch.zeros(*lead, *tail))
    if how == "decision_shape":
        tail = draw(st.sampled_from(((0,), (2,), (3,), (1, 2))))
        return BadAction(how, c, a, coordinator, torch.zeros(BATCH, 1, *tail, dtype=torch.int64))
    if how == "complex":
        dtype = draw(st.sampled_from((torch.complex64, torch.complex128)))
        imaginary = draw(st.sampled_from((0.0, 0.5, -1.0)))
        return BadAction(how, c, a, any_key, lambda v: v.to(dtype) + 1j * imaginary)
    if how == "not_a_tensor":
        return BadAction(how, c, a, any_key, draw(st.sampled_from(("0", "abc", "1.0"))))
    return BadAction(how, c, a, any_key, expected=KeyError)


@pytest.mark.parametrize("how", INVALID_KINDS)
@FUZZ_INVALID
@given(data=st.data())
def test_invalid_actions_raise_before_any_change(env, how, data):
    bad_action = data.draw(invalid_actions(env, how))
    td = env.reset()
    before, bad = td.clone(), td.clone()
    bad_action.apply(env, bad)
    with pytest.raises(Exception) as info:
        env.step(bad)
    err = info.value
    assert type(err) is bad_action.expected, (bad_action.how, type(err).__name__, err)
    assert "action" in str(err) or "decision" in str(err), (bad_action.how, err)
    # nothing moved: a valid step from the same state works and is finite
    c, a = data.draw(valid_actions(env))
    set_actions(env, before, c, a)
    out = env.step(before)["next"]
    assert bool((out[DIAGNOSTICS_KEY, "day"] == 1).all())
    for leaf in _leaves(out.select(*env.full_reward_spec.keys(True, True))):
        assert bool(torch.isfinite(leaf).all())


# ----------------------------------------------------------------------------- regressions
@pytest.mark.parametrize("dtype", [torch.complex64, torch.complex128])
def test_complex_actions_are_refused_not_cast(env, dtype):
    """Found by fuzzing: a complex zone amount was cast to real (imaginary part dropped, one
    UserWarning) and a complex coordinator decision 1+0j was taken as 1."""
    td = env.reset()
    c, a = torch.ones(BATCH, dtype=torch.int64), torch.zeros(BATCH, env.n_zones)
    for key in [(env.coordinator_group, "action"), *zone_action_keys(env)]:
        bad = td.clone()
        set_actions(env, bad, c, a)
        bad.set(key, bad.get(key).to(dtype))
        with pytest.raises(ValueError, match="real numbers"):
            env.step(bad)


def test_non_tensor_actions_are_a_value_error(env):
    """Found by fuzzing: a string action (a NonTensorData entry) failed with a TypeError from
    inside torch (`Multiple dispatch failed for torch.isfinite`)."""
    td = env.reset()
    set_actions(env, td, torch.zeros(BATCH, dtype=torch.int64), torch.zeros(BATCH, env.n_zones))
    td.set(zone_action_keys(env)[0], "0.01")
    with pytest.raises(ValueError, match="must be a tensor"):
        env.step(td)
