"""Extended Kalman filter per management zone over the 21 nodal heads (paper Appendix B).

State x = heads [m] of one zone's column, model F = one day of :class:`RichardsSolver`, sensor
H = top-25-cm mean θ (:class:`~scmarl.estimation.sensor.SoilMoistureSensor`). All zones are
filtered at once: x̂ is ``[M, N]`` and P is ``[M, N, N]``.

Prediction::

    x̂(k+1|k) = F(x̂(k|k), u(k)),      P(k+1|k) = A P(k|k) Aᵀ + Q,    A = ∂F/∂x

A is the solver's Jacobian of the whole day (``RichardsSolver.step(..., jacobian=True)``):
the compiled CPU integrator propagates ∂h/∂x through every accepted step by the
implicit-function theorem, the torch code differentiates the day with autograd; both are the
derivative of the same discrete map. :func:`step_with_jacobian` can also advance extra
columns without a Jacobian (the actual field) in the same solver call, and
:meth:`ZoneEKF.columns` / :meth:`ZoneEKF.apply_prediction` let a caller share one call among
many filters (the batched season runner).

Update (one scalar observation per zone, C = ∂H/∂x by autograd)::

    S = C P Cᵀ + R,   G = P Cᵀ / S,   x̂ ← x̂ + G (o − H(x̂)),
    P ← (I − G C) P (I − G C)ᵀ + G R Gᵀ        (Joseph form, then symmetrised)

Physical clipping rule: after every prediction and update, each head is clipped to
[``head_floor``, ``head_ceiling``] = [−100 m (= the solver's h_crit), 0 m] — the model has no
ponding storage, so positive heads are not states it can represent, and heads below h_crit are
outside what evaporation can produce. P is left unchanged by the clipping.

Covariances. The paper prints P0 = 15.9·I, Q = 0.05·I, R = 19.25 (:meth:`EKFConfig.paper`)
without units. With heads in m and θ as a fraction, R = 19.25 means a sensor std of 4.4 in θ,
so the gain C P Cᵀ/(C P Cᵀ + R) is ~1e-3 and the filter practically does not correct the model:
it is no better than the open loop (see ``tests/test_ekf.py``). :meth:`EKFConfig.scaled` (the
default) multiplies the paper's P0 and Q by :data:`SCALED_STATE_FACTOR` (1e-2, i.e. reading them
as dm² in m²-units) and uses the sensor's actual noise variance 0.0008² for R; on the 2022
Lethbridge season it pulls a 1.05 × heads or a +0.04 θ_RZ initial error to the truth within two
days, and its 5-day θ_RZ RMSE stays below the open loop's for all 113 days (season RMSE 0.0012 /
0.0022 against 0.0071 / 0.0131 for the open loop).
"""

from __future__ import annotations

import torch
from torch import Tensor

from scmarl.dynamics import FieldDynamics
from scmarl.estimation.sensor import SoilMoistureSensor
from scmarl.field import Field
from scmarl.physics.hydraulics import SoilParameters
from scmarl.physics.solver import (
    ColumnGroup,
    DailyForcing,
    DayResult,
    RichardsSolver,
    step_column_groups,
)
from scmarl.physics.uptake import StressParameters
from scmarl.settings.estimation import EKFConfig


def step_with_jacobian(
    solver: RichardsSolver,
    heads: Tensor,
    soil: SoilParameters,
    stress: StressParameters,
    forcing: DailyForcing,
    extra: tuple[Tensor, SoilParameters, StressParameters, DailyForcing] | None = None,
) -> tuple[Tensor, Tensor, DayResult | None]:
    """One day F(x) and its Jacobian A = ∂F/∂x for independent columns.

    The Jacobian comes from the solver (``RichardsSolver.step(..., jacobian=...)``: propagated
    step by step in the compiled integrator, by autograd in the torch code).

    Args:
        solver: the model.
        heads: ``[M, N]`` states to linearise at.
        soil, stress: per-column parameters ``[M]``.
        forcing: per-column (or scalar) forcing of the M columns.
        extra: optional ``(heads [K, N], soil [K], stress [K], forcing)`` advanced in the same
            solver call without a Jacobian (e.g. the actual field); its :class:`DayResult` is
            returned.

    Returns:
        ``(F [M, N], A [M, N, N], extra DayResult or None)``; ``A[m, k, j] = ∂F_mk/∂x_mj``.

    Examples:
        >>> f = Field.lethbridge()
        >>> s = RichardsSolver(f.grid)
        >>> F, A, _ = step_with_jacobian(s, f.initial_heads(), f.soil_parameters(),
        ...                              f.stress_parameters(), DailyForcing(0.0, 0.0, 5.0, 1.0))
        >>> A.shape, bool(torch.isfinite(A).all())
        (torch.Size([3, 21, 21]), True)
    """
    if heads.dim() != 2:
        raise ValueError(f"heads must be [M, N], got {tuple(heads.shape)}")
    groups = [ColumnGroup(heads.detach(), soil, stress, forcing, jacobian=True)]
    if extra is not None:
        groups.append(ColumnGroup(extra[0].detach().to(heads.dtype), *extra[1:], jacobian=False))
    outs = step_column_groups(solver, groups)
    f_x, a = outs[0].heads, outs[0].jacobian
    if not (bool(torch.isfinite(a).all()) and bool(torch.isfinite(f_x).all())):
        raise RuntimeError("the solver Jacobian or prediction is not finite")
    return f_x, a, outs[1] if extra is not None else None


class ZoneEKF:
    """A batch of per-zone EKFs over the nodal heads.

    Args:
        field: the field (soil, grid, bands).
        x0: initial estimate ``[M, N]`` [m].
        config: covariances and clipping (default :meth:`EKFConfig.scaled`).
        dynamics: the scheduler's model of the field (default
            :class:`~scmarl.dynamics.FieldDynamics` with the default solver).
        sensor: the sensor model H (default :class:`SoilMoistureSensor` of the field).
        device: device of the state.

    Examples:
        >>> f = Field.lethbridge()
        >>> ekf = ZoneEKF(f, 1.05 * f.initial_heads())
        >>> ekf.P.shape, bool(torch.allclose(ekf.P[0], ekf.P[0].T))
        (torch.Size([3, 21, 21]), True)
        >>> _ = ekf.update(torch.tensor([0.23, 0.23, 0.26], dtype=torch.float64))
        >>> bool(torch.linalg.eigvalsh(ekf.P).min() > 0)
        True
    """

    def __init__(
        self,
        field: Field,
        x0: Tensor,
        config: EKFConfig | None = None,
        dynamics: FieldDynamics | None = None,
        sensor: SoilMoistureSensor | None = None,
        device: torch.device | str | None = None,
    ):
        self.field = field
        self.config = config or EKFConfig()
        dtype = torch.float64
        self.dynamics = dynamics or FieldDynamics(field, dtype=dtype, device=device)
        self.sensor = sensor or SoilMoistureSensor(field, dtype=dtype, device=device)
        m, n = field.n_zones, field.grid.n_nodes
        x0 = torch.as_tensor(x0, dtype=dtype, device=device)
        if x0.shape != (m, n) or not bool(torch.isfinite(x0).all()):
            raise ValueError(f"x0 must be finite with shape [{m}, {n}], got {tuple(x0.shape)}")
        self.x = self._clip(x0.clone())
        eye = torch.eye(n, dtype=dtype, device=device)
        self.P = self.config.p0 * eye.expand(m, n, n).clone()
        self._q = self.config.q * eye
        self._eye = eye

    def _clip(self, x: Tensor) -> Tensor:
        return torch.clamp(x, self.config.head_floor, self.config.head_ceiling)

    def predict(
        self,
        forcing: DailyForcing,
        extra: tuple[Tensor, SoilParameters, StressParameters, DailyForcing] | None = None,
    ) -> DayResult | None:
        """Prediction step with the day's applied inputs; returns ``extra``'s result (if any)."""
        d = self.dynamics
        f_x, a, extra_out = step_with_jacobian(d.solver, self.x, d.soil, d.stress, forcing, extra)
        self.apply_prediction(f_x, a)
        return extra_out

    def columns(self, forcing: DailyForcing) -> ColumnGroup:
        """The prediction's solver columns (with their Jacobian), for a solver call shared with
        other columns (:func:`~scmarl.physics.solver.step_column_groups`); pass the result to
        :meth:`apply_prediction`."""
        return self.dynamics.columns(self.x, forcing, jacobian=True)

    def apply_prediction(self, f_x: Tensor, a: Tensor) -> None:
        """x ← F(x) (clipped), P ← A P Aᵀ + Q, from a day computed elsewhere."""
        if not (bool(torch.isfinite(a).all()) and bool(torch.isfinite(f_x).all())):
            raise RuntimeError("the solver Jacobian or prediction is not finite")
        self.x = self._clip(f_x.detach())
        p = a @ self.P @ a.transpose(-1, -2) + self._q
        self.P = 0.5 * (p + p.transpose(-1, -2))

    def update(self, observation: Tensor, *, skip_missing: bool = False) -> Tensor:
        """Update with one observation per zone ``[M]``; returns the innovation ``[M]``.

        Args:
            observation: θ per zone ``[M]``.
            skip_missing: a NaN entry is a zone without a reading that day (a gap in a real
                sensor log): its estimate and covariance stay the prediction's, and its
                innovation is NaN. Without it every entry must be finite.

        Examples:
            >>> f = Field.lethbridge()
            >>> ekf = ZoneEKF(f, 1.05 * f.initial_heads())
            >>> p1 = ekf.P[1].clone()
            >>> nan = float("nan")
            >>> innov = ekf.update(torch.tensor([0.23, nan, 0.26]), skip_missing=True)
            >>> bool(innov[1].isnan()), bool((ekf.P[1] == p1).all()), bool(innov[0].isfinite())
            (True, True, True)
        """
        o = torch.as_tensor(observation, dtype=self.x.dtype, device=self.x.device)
        if o.shape != (self.field.n_zones,):
            raise ValueError(f"observation must have shape [{self.field.n_zones}]")
        seen = torch.isfinite(o)
        if skip_missing and not bool(seen.all()):
            if bool(torch.isinf(o).any()):
                raise ValueError("observation must be finite or NaN (no reading)")
            x_old, p_old = self.x, self.P
            innov = self.update(torch.where(seen, o, torch.zeros_like(o)))
            keep = ~seen
            self.x = torch.where(keep.unsqueeze(-1), x_old, self.x)
            self.P = torch.where(keep.view(-1, 1, 1), p_old, self.P)
            return torch.where(seen, innov, torch.full_like(innov, float("nan")))
        if not bool(seen.all()):
            raise ValueError(f"observation must be finite, shape [{self.field.n_zones}]")
        y_hat, c = self.sensor.jacobian(self.x)  # [M], [M, N]
        pc = (self.P @ c.unsqueeze(-1)).squeeze(-1)  # P Cᵀ  [M, N]
        s = (c * pc).sum(-1) + self.config.r  # [M]
        g = pc / s.unsqueeze(-1)  # [M, N]
        innov = o - y_hat
        self.x = self._clip(self.x + g * innov.unsqueeze(-1))
        i_gc = self._eye - g.unsqueeze(-1) * c.unsqueeze(-2)
        p = i_gc @ self.P @ i_gc.transpose(-1, -2) + self.config.r * g.unsqueeze(-1) * g.unsqueeze(
            -2
        )
        self.P = 0.5 * (p + p.transpose(-1, -2))
        return innov

    def theta_rz(self, root_depth: Tensor | float) -> Tensor:
        """Estimated θ_RZ ``[M]``."""
        return self.dynamics.theta_rz(self.x, root_depth)


class OpenLoopEstimator:
    """The scheduler's model run without measurements (the EKF's baseline); same interface.

    Examples:
        >>> f = Field.lethbridge()
        >>> est = OpenLoopEstimator(f, 1.05 * f.initial_heads())
        >>> _ = est.update(torch.zeros(3)); est.x.shape
        torch.Size([3, 21])
    """

    def __init__(
        self,
        field: Field,
        x0: Tensor,
        dynamics: FieldDynamics | None = None,
        device: torch.device | str | None = None,
    ):
        self.field = field
        self.dynamics = dynamics or FieldDynamics(field, device=device)
        self.x = torch.as_tensor(x0, dtype=torch.float64, device=device).clone()

    def predict(self, forcing: DailyForcing, extra=None) -> DayResult | None:
        """Advance the model one day (and ``extra`` columns in the same call, if given)."""
        groups = [self.columns(forcing)]
        if extra is not None:
            groups.append(ColumnGroup(*extra))
        outs = step_column_groups(self.dynamics.solver, groups)
        self.apply_prediction(outs[0].heads)
        return outs[1] if extra is not None else None

    def columns(self, forcing: DailyForcing) -> ColumnGroup:
        """The model's solver columns for a shared solver call (see :class:`ZoneEKF`)."""
        return self.dynamics.columns(self.x, forcing, jacobian=False)

    def apply_prediction(self, f_x: Tensor, a: Tensor | None = None) -> None:
        """x ← F(x) from a day computed elsewhere."""
        self.x = f_x.detach()

    def update(self, observation: Tensor) -> Tensor:
        """No correction; returns zeros."""
        return torch.zeros(self.x.shape[0], dtype=self.x.dtype, device=self.x.device)

    def theta_rz(self, root_depth: Tensor | float) -> Tensor:
        """Model θ_RZ ``[M]``."""
        return self.dynamics.theta_rz(self.x, root_depth)


# ---------------------------------------------------------------------- batched filter steps
# The steps of ZoneEKF as functions of (x̂, P) with any leading dimensions ``[..., M, N]``: the
# training env filters its B × M columns with them (IrrigationEnvConfig(observation="belief")),
# keeping x̂ and P in its tensordict state. They are the same operations in the same order as
# ZoneEKF.apply_prediction and ZoneEKF.update (tests/test_env_belief.py checks the env's filter
# against one ZoneEKF per field).


def ekf_initial_covariance(
    config: EKFConfig, shape: tuple[int, ...], n: int, dtype=torch.float64, device=None
) -> Tensor:
    """P(0|0) = p0·I for columns ``shape`` (e.g. ``(B, M)``): ``[*shape, n, n]``, as
    :class:`ZoneEKF` starts.

    Examples:
        >>> ekf_initial_covariance(EKFConfig(), (2, 3), 21).shape
        torch.Size([2, 3, 21, 21])
    """
    eye = torch.eye(n, dtype=dtype, device=device)
    return config.p0 * eye.expand(*shape, n, n).clone()


def ekf_clip(x: Tensor, config: EKFConfig) -> Tensor:
    """The filter's physical clipping rule: heads to [``head_floor``, ``head_ceiling``]."""
    return torch.clamp(x, config.head_floor, config.head_ceiling)


def ekf_predict(f_x: Tensor, a: Tensor, p: Tensor, config: EKFConfig) -> tuple[Tensor, Tensor]:
    """The prediction of :meth:`ZoneEKF.apply_prediction` for any leading dimensions.

    Args:
        f_x: the model's day F(x̂) ``[..., N]`` (the solver's heads of the estimate's columns).
        a: its Jacobian A = ∂F/∂x ``[..., N, N]``.
        p: the covariance P(k|k) ``[..., N, N]``.
        config: the filter's covariances and clipping.

    Returns:
        ``(x̂(k+1|k), P(k+1|k))``: F(x̂) clipped, and A P Aᵀ + Q symmetrised.

    Examples:
        >>> cfg = EKFConfig()
        >>> p = ekf_initial_covariance(cfg, (2, 3), 21)
        >>> x, p1 = ekf_predict(-torch.ones(2, 3, 21, dtype=torch.float64),
        ...                     torch.eye(21, dtype=torch.float64).expand(2, 3, 21, 21), p, cfg)
        >>> bool(torch.allclose(p1, p + cfg.q * torch.eye(21, dtype=torch.float64)))
        True
    """
    if not (bool(torch.isfinite(a).all()) and bool(torch.isfinite(f_x).all())):
        raise RuntimeError("the solver Jacobian or prediction is not finite")
    n = f_x.shape[-1]
    q = config.q * torch.eye(n, dtype=p.dtype, device=p.device)
    x = ekf_clip(f_x.detach(), config)
    p = a @ p @ a.transpose(-1, -2) + q
    return x, 0.5 * (p + p.transpose(-1, -2))


def ekf_update(
    x: Tensor,
    p: Tensor,
    observation: Tensor,
    sensor: SoilMoistureSensor,
    config: EKFConfig,
) -> tuple[Tensor, Tensor, Tensor]:
    """The update of :meth:`ZoneEKF.update` (one reading per column) for any leading dimensions.

    Args:
        x: the predicted heads ``[..., M, N]``.
        p: their covariance ``[..., M, N, N]``.
        observation: the sensor reading θ per column ``[..., M]`` (finite).
        sensor: the sensor model H (its per-zone soil broadcasts over the leading dimensions).
        config: the filter's covariances and clipping.

    Returns:
        ``(x̂(k+1|k+1), P(k+1|k+1), innovation [..., M])`` (Joseph form, symmetrised, x̂ clipped).

    Examples:
        >>> f = Field.lethbridge()
        >>> cfg, sensor = EKFConfig(), SoilMoistureSensor(f)
        >>> x = (1.05 * f.initial_heads()).expand(2, 3, 21)
        >>> p = ekf_initial_covariance(cfg, (2, 3), 21)
        >>> x1, p1, innov = ekf_update(x, p, torch.full((2, 3), 0.24, dtype=torch.float64),
        ...                            sensor, cfg)
        >>> x1.shape, innov.shape, bool(torch.linalg.eigvalsh(p1).min() > 0)
        (torch.Size([2, 3, 21]), torch.Size([2, 3]), True)
    """
    o = torch.as_tensor(observation, dtype=x.dtype, device=x.device)
    if o.shape != x.shape[:-1] or not bool(torch.isfinite(o).all()):
        raise ValueError(
            f"observation must be finite with shape {tuple(x.shape[:-1])}, got {tuple(o.shape)}"
        )
    n = x.shape[-1]
    eye = torch.eye(n, dtype=x.dtype, device=x.device)
    y_hat, c = sensor.jacobian(x)  # [..., M], [..., M, N]
    pc = (p @ c.unsqueeze(-1)).squeeze(-1)  # P Cᵀ  [..., M, N]
    s = (c * pc).sum(-1) + config.r  # [..., M]
    g = pc / s.unsqueeze(-1)  # [..., M, N]
    innov = o - y_hat
    x = ekf_clip(x + g * innov.unsqueeze(-1), config)
    i_gc = eye - g.unsqueeze(-1) * c.unsqueeze(-2)
    p = i_gc @ p @ i_gc.transpose(-1, -2) + config.r * g.unsqueeze(-1) * g.unsqueeze(-2)
    return x, 0.5 * (p + p.transpose(-1, -2)), innov
