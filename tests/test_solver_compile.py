"""The torch.compile path of the solver gives the eager results."""

import shutil

import pytest
import torch

from scmarl.bench.solver import _batch
from scmarl.field import Field
from scmarl.physics.solver import DailyForcing, RichardsSolver, SolverConfig

pytestmark = pytest.mark.skipif(
    shutil.which("gcc") is None and shutil.which("cc") is None,
    reason="torch.compile on CPU needs a C++ compiler",
)


def test_compiled_solver_matches_eager_and_closes_the_balance():
    field = Field.lethbridge()
    heads, soil, stress = _batch(field, 6, torch.float64, "cpu")
    days = [DailyForcing(0.0, 20.0, 6.0, 1.0), DailyForcing(40.0, 0.0, 2.0, 1.0)]
    finals = []
    for compile_ in (False, True):
        # Eager on the CPU is the compiled integrator: with the closed forms, as the torch code.
        solver = RichardsSolver(
            field.grid,
            SolverConfig(compile=True) if compile_ else SolverConfig(hydraulics="closed_form"),
        )
        h = heads
        for day in days:
            out = solver.step(h, soil, stress, day)
            h = out.heads
            assert out.balance.balance_error.abs().max() < 1e-8
        finals.append(h)
    assert (finals[0] - finals[1]).abs().max() < 1e-12
