"""One day of a field's soil columns: the one step function of every model of the field.

:class:`FieldDynamics` binds a :class:`~scmarl.field.Field` to a Richards solver and the zones'
soil and stress parameters, and advances ``[..., M, N]`` heads by one day under a
:class:`~scmarl.physics.solver.DailyForcing`. Every simulation of the field goes through it
(docs/architecture.md):

* the TorchRL environment (:class:`~scmarl.envs.IrrigationEnv`), whose state is the heads, the
  day and the weather position (its ``"state"`` entries);
* the season's actual field, the EKF's prediction and the open-loop estimator;
* the agents' horizon rollouts of the MPC schedulers;
* the MPC's physics zone model and the oracle's season model.

It also holds the θ(h) profile and the root-zone mean θ_RZ of those heads, so that "what the
state means" is computed the same way wherever a state is simulated.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import torch
from torch import Tensor

from scmarl.field import Field
from scmarl.physics.hydraulics import SoilParameters
from scmarl.physics.root_zone import layer_mean, nodal_theta, root_zone_moisture
from scmarl.physics.solver import ColumnGroup, DailyForcing, DayResult, RichardsSolver
from scmarl.physics.uptake import StressParameters
from scmarl.settings.solver import SolverConfig


class FieldDynamics:
    """The daily dynamics of a field's M Richards columns (no state of its own).

    Args:
        field: the field (its grid, soils and stress parameters).
        solver: a :class:`~scmarl.physics.solver.RichardsSolver` on the field's grid to share,
            or the :class:`~scmarl.physics.solver.SolverConfig` of a new one (default settings
            when ``None``: adaptive stepping on the 48-step grid, docs/physics.md).
        dtype: floating dtype of the parameters (the heads' dtype; float64 by default).
        device: device of the parameters.

    Examples:
        >>> f = Field.lethbridge()
        >>> dyn = FieldDynamics(f)
        >>> day = dyn.step(f.initial_heads(), DailyForcing(0.0, 10.0, 5.0, 1.0, 0.4, 0.5))
        >>> day.heads.shape, bool(day.balance.balance_error.abs().max() < 1e-8)
        (torch.Size([3, 21]), True)
        >>> [round(v, 4) for v in dyn.theta_rz(f.initial_heads(), 0.5).tolist()]
        [0.2282, 0.2282, 0.2576]
    """

    def __init__(
        self,
        field: Field,
        solver: RichardsSolver | SolverConfig | None = None,
        *,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
    ):
        if isinstance(solver, RichardsSolver):
            if solver.grid != field.grid:
                raise ValueError("the solver's grid is not the field's grid")
            self.solver = solver
        elif solver is None or isinstance(solver, SolverConfig):
            self.solver = RichardsSolver(field.grid, solver)
        else:
            raise TypeError(
                f"solver must be a RichardsSolver, a SolverConfig or None, got {type(solver)}"
            )
        self.field = field
        self.dtype = dtype
        self.device = None if device is None else torch.device(device)
        self.soil: SoilParameters = field.soil_parameters(dtype, device)
        self.stress: StressParameters = field.stress_parameters(dtype, device)
        self.soil_nodal: SoilParameters = self.soil.nodal()

    @classmethod
    def with_steps_per_day(
        cls,
        field: Field,
        steps_per_day: int | None,
        *,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
    ) -> FieldDynamics:
        """Dynamics with ``steps_per_day`` fixed solver steps per day (``None``: adaptive).

        Examples:
            >>> FieldDynamics.with_steps_per_day(Field.lethbridge(), 12).solver.config.steps_per_day
            12
        """
        spd = None if steps_per_day is None else int(steps_per_day)
        return cls(field, SolverConfig(steps_per_day=spd), dtype=dtype, device=device)

    def _mapped(self, fn: Callable[[Tensor], Tensor]) -> FieldDynamics:
        """A copy sharing the solver, with ``fn`` applied to every parameter tensor."""
        out = copy.copy(self)
        out.soil = type(self.soil)(*[fn(t) for t in self.soil])
        out.stress = type(self.stress)(*[fn(t) for t in self.stress])
        out.soil_nodal = out.soil.nodal()
        return out

    def batched(self) -> FieldDynamics:
        """The same dynamics for heads ``[M, B, N]``: B states of each zone (candidate schedules
        of the MPC, say), the zones' parameters broadcast over B.

        Examples:
            >>> f = Field.lethbridge()
            >>> h = f.initial_heads().unsqueeze(1).expand(3, 4, 21)
            >>> day = FieldDynamics(f).batched().step(h, DailyForcing(0.0, 0.0, 5.0, 1.0))
            >>> day.heads.shape
            torch.Size([3, 4, 21])
        """
        return self._mapped(lambda t: t.unsqueeze(-1))

    def of_zones(self, zones: Tensor) -> FieldDynamics:
        """The dynamics of columns ``[C, N]`` of the zones ``zones [C]`` (a zone may repeat)."""
        return self._mapped(lambda t: t[zones])

    def step(self, heads: Tensor, forcing: DailyForcing, **solver_kwargs) -> DayResult:
        """Advance heads ``[..., M, N]`` by one day (:meth:`RichardsSolver.step`; keyword
        arguments such as ``jacobian`` go to it). Differentiable unless under ``no_grad``."""
        return self.solver.step(heads, self.soil, self.stress, forcing, **solver_kwargs)

    def columns(self, heads: Tensor, forcing: DailyForcing, *, jacobian: bool = False):
        """The day's solver columns, to advance in a solver call shared with other columns
        (:func:`~scmarl.physics.solver.step_column_groups`)."""
        return ColumnGroup(heads, self.soil, self.stress, forcing, jacobian=jacobian)

    def theta(self, heads: Tensor) -> Tensor:
        """θ(h) per node of heads ``[..., M, N]``."""
        return nodal_theta(heads, self.soil_nodal)

    def root_zone(self, theta: Tensor, root_depth: Tensor | float) -> Tensor:
        """θ_RZ ``[..., M]`` of θ profiles ``[..., M, N]`` (observed or true) for a rooting depth
        that is one number or one per field, ``[...]`` (paper §4.2.3 quarter weights)."""
        if isinstance(root_depth, int | float):
            zr = torch.tensor(float(root_depth), dtype=theta.dtype, device=theta.device)
        else:
            zr = torch.as_tensor(root_depth, dtype=theta.dtype, device=theta.device)
        w = self.field.grid.root_zone_weights(zr)  # [..., N]
        return layer_mean(theta, w.unsqueeze(-2))

    def theta_rz(self, heads: Tensor, root_depth: Tensor | float) -> Tensor:
        """θ_RZ per zone of heads ``[M, N]`` → ``[M]`` (one rooting depth for every zone)."""
        return root_zone_moisture(heads, self.soil, self.field.grid, root_depth)
