"""The "actual field" of the season-long evaluation (paper §6.1.2; docs/evaluation.md).

Each zone is the Richards model with model noise: after every day driven by the *true*
weather, i.i.d. N(0, σ²) is added to every nodal head, σ = :data:`DEFAULT_MODEL_NOISE_STD`
(0.0007). The noise is drawn from its own seeded :class:`torch.Generator`, separate from the
scheduler's model, the sensor and the weather observation noise.
"""

from __future__ import annotations

import torch
from torch import Tensor

from scmarl.dynamics import FieldDynamics
from scmarl.field import Field
from scmarl.physics.solver import DailyForcing, DayResult, add_process_noise
from scmarl.settings.season import ActualFieldConfig


class ActualField:
    """The true soil columns of every zone.

    Args:
        field: the field.
        heads: initial true heads ``[M, N]`` (default ``field.initial_heads()``).
        config: noise settings.
        dynamics: the field's dynamics (default :class:`~scmarl.dynamics.FieldDynamics` with the
            default solver; the season runner shares one with the estimator).
        generator: source of the model noise (seeded by the caller).
        device: device of the state.

    Examples:
        >>> f = Field.lethbridge()
        >>> act = ActualField(f, generator=torch.Generator().manual_seed(0))
        >>> out = act.step(DailyForcing(0.0, 10.0, 5.0, 1.0))
        >>> act.heads.shape, bool(out.balance.balance_error.abs().max() < 1e-8)
        (torch.Size([3, 21]), True)
    """

    def __init__(
        self,
        field: Field,
        heads: Tensor | None = None,
        config: ActualFieldConfig | None = None,
        dynamics: FieldDynamics | None = None,
        generator: torch.Generator | None = None,
        device: torch.device | str | None = None,
    ):
        self.field = field
        self.config = config or ActualFieldConfig()
        self.dynamics = dynamics or FieldDynamics(field, device=device)
        self.generator = generator
        h = field.initial_heads(device=device) if heads is None else heads
        h = torch.as_tensor(h, dtype=torch.float64, device=device)
        if h.shape != (field.n_zones, field.grid.n_nodes) or not bool(torch.isfinite(h).all()):
            raise ValueError(f"heads must be finite [M, N]; got {tuple(h.shape)}")
        self.heads = h.clone()

    def columns(self, forcing: DailyForcing):
        """``(heads, soil, stress, forcing)``, to advance in another solver call (see
        :func:`~scmarl.estimation.ekf.step_with_jacobian`); then pass the result to
        :meth:`commit`."""
        return self.heads, self.dynamics.soil, self.dynamics.stress, forcing

    def commit(self, result: DayResult) -> DayResult:
        """Accept a day computed elsewhere and add the model noise (after the balance)."""
        h = result.heads.detach()
        if self.config.noise_std > 0:
            # drawn on the generator's device (CPU by default), so a seed gives the same noise
            # whatever device the state lives on
            h = add_process_noise(h, self.config.noise_std, self.generator)
        self.heads = h
        return result

    def step(self, forcing: DailyForcing) -> DayResult:
        """Advance one day with the true forcing, then add the model noise."""
        return self.commit(self.dynamics.step(self.heads, forcing))

    def theta_rz(self, root_depth: Tensor | float) -> Tensor:
        """True θ_RZ ``[M]``."""
        return self.dynamics.theta_rz(self.heads, root_depth)
