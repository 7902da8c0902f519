"""The surrogate MPC against the physics MPC: the physics-cost loss of the surrogate's schedule
is bounded by the cost differences the surrogate's prediction error causes (see
``benchmarks/bench_mpc_agreement.py`` for the derivation and the figures of the trained model)."""

import pytest
import torch

from scmarl.control import PhysicsZoneModel, SurrogateZoneModel, ZoneMPC
from scmarl.settings.surrogate import SurrogateConfig
from scmarl.surrogate import (
    FieldSurrogate,
    fit_surrogate,
    generate_surrogate_data,
    generated_seasons,
    pad_past,
)

DATA = dict(steps_per_day=4, start=(6, 1), end=(7, 31), progress=False)
H = 3
C = torch.tensor([True, False, True])


@pytest.fixture(scope="module")
def surrogate(field):
    torch.manual_seed(0)
    data = generate_surrogate_data(generated_seasons(3, 1), field, trajectories=4, **DATA)
    cfg = SurrogateConfig(
        hidden=24, layers=1, lookback=3, epochs=6, batch_size=32, lr=1e-2,
        unroll_days=2, one_step_epochs=3, horizon=H, progress=False,
    )  # fmt: skip
    model = FieldSurrogate(data.zone_names, cfg, torch.Generator().manual_seed(0))
    fit_surrogate(model, data, None, cfg)
    return model.double().requires_grad_(False)


@pytest.mark.parametrize("dry", [True, False])
def test_surrogate_mpc_loss_is_explained_by_its_error(field, surrogate, dry):
    heads = field.initial_heads() * (3.0 if dry else 1.0)  # drier start: the band binds
    soil = field.soil_parameters().nodal()
    from scmarl.physics.hydraulics import water_content

    theta = water_content(heads, soil.theta_r, soil.theta_s, soil.alpha, soil.n)
    zr = torch.full((H,), 0.5, dtype=torch.float64)
    theta0 = (field.grid.root_zone_weights(zr[:1].expand(3)) * theta).sum(-1)
    rain = torch.zeros(H, dtype=torch.float64)
    et0 = torch.tensor([6.0, 7.0, 6.5], dtype=torch.float64)
    kc = torch.full((H,), 1.1, dtype=torch.float64)
    today = torch.stack(
        [theta0, torch.zeros(3, dtype=torch.float64), kc[:1].expand(3), et0[:1].expand(3),
         zr[:1].expand(3)], -1,
    )  # fmt: skip
    past = pad_past(today.unsqueeze(1), surrogate.lookback)
    lstm = SurrogateZoneModel(surrogate, past, theta0, rain, kc, et0, zr)
    phys = PhysicsZoneModel(field, heads, rain, et0, kc, zr, steps_per_day=4)
    mpc = ZoneMPC(field)
    u_l, u_p = mpc.solve(lstm, C).u_mm, mpc.solve(phys, C).u_mm
    with torch.no_grad():
        j = {
            ("L", "L"): mpc.cost(lstm.predict(u_l), u_l),
            ("L", "P"): mpc.cost(lstm.predict(u_p), u_p),
            ("P", "L"): mpc.cost(phys.predict(u_l), u_l),
            ("P", "P"): mpc.cost(phys.predict(u_p), u_p),
        }
    # Each MPC is optimal on its own model (up to the optimiser's tolerance) ...
    tol = 1e-3 * j["P", "P"] + 1e-6
    assert bool((j["L", "L"] <= j["L", "P"] + tol).all())
    assert bool((j["P", "P"] <= j["P", "L"] + tol).all())
    # ... so the physics loss of the surrogate's plan is at most what its error explains.
    loss = j["P", "L"] - j["P", "P"]
    bound = (j["P", "L"] - j["L", "L"]) + (j["L", "P"] - j["P", "P"])
    assert bool((loss <= bound + tol).all()), (loss, bound)
    assert bool((u_l[:, ~C] == 0).all() and (u_p[:, ~C] == 0).all())
