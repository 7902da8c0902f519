"""Per-zone MPC over a fixed irrigation decision sequence (paper Appendix A; docs/model.md).

Given the binary decisions c_0..c_{H−1} of the agents (field-wide ``[H]`` or per zone
``[M, H]``), every zone i chooses its amounts u_k [mm] to minimise

    J_i = Σ_k [ Q_hi·max(0, θ_k − ν_hi)² + Q_lo·max(0, ν_lo − θ_k)² ] + R_u·Σ_k u_k / 1000

subject to u_k = 0 where c_k = 0 and u_min ≤ u_k ≤ u_max where c_k = 1, θ_k being the zone
model's θ_RZ at the end of horizon day k. The paper's slack variables ε_hi, ε_lo ≥ 0 are
eliminated in closed form (at the optimum ε_hi = max(0, θ − ν_hi), ε_lo = max(0, ν_lo − θ)); the
squared hinge that remains is continuously differentiable. The weights are the environment's
reward weights (Q_hi = 1.2e6, Q_lo = 1.0e6, R_u = 9000 per m/day).

Two solve methods (``MPCConfig.method``, :data:`METHODS`):

* :data:`METHOD_LBFGSB` (``"lbfgsb"``): the zone costs are independent, so all zones are solved in
  ONE bounded quasi-Newton problem (``scipy.optimize.minimize(method="L-BFGS-B")``) on the vector
  of every zone's free amounts, scaled to x = u/u_max ∈ [u_min/u_max, 1]; gradients come from
  torch autograd through the zone model (:mod:`scmarl.control.models`).
* :data:`METHOD_SCP` (``"scp"``): sequential convex programming (projected Gauss–Newton with a
  trust region per zone), in :mod:`scmarl.control.scp`: ONE batched ``model.predict`` call per
  outer iteration gives θ(u) and the forward-difference Jacobian (:func:`fd_jacobian`, in
  :mod:`scmarl.control.jacobians`; no backward pass), and the convex subproblem is solved per
  zone by projected Newton (:func:`hinge_box_qp`).

Evaluations per solve and timings of both methods: see benchmarks/README.md, Zone MPC.

:data:`DEFAULT_METHOD` is used unless ``MPCConfig.method`` names one; ``None`` there means "the
model's ``preferred_method`` attribute if it has one, else :data:`DEFAULT_METHOD`".
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np
import torch
from scipy.optimize import minimize
from torch import Tensor

from scmarl.control.jacobians import (
    autograd_jacobian,  # noqa: F401
    fd_jacobian,  # noqa: F401
    free_days,  # noqa: F401
)
from scmarl.control.models import ZoneModel
from scmarl.control.scp import (
    SCP_ACCEPT_RATIO,  # noqa: F401
    SCP_GROW_RATIO,  # noqa: F401
    SCP_SHRINK,  # noqa: F401
    SCP_SHRINK_RATIO,  # noqa: F401
    SUB_GTOL,  # noqa: F401
    SUB_MAXITER,  # noqa: F401
    hinge_box_qp,  # noqa: F401
    solve_scp,
)
from scmarl.field import Field
from scmarl.physics.units import MM_PER_M
from scmarl.settings.control import (
    DEFAULT_FD_STEP_MM,
    DEFAULT_METHOD,
    METHOD_LBFGSB,
    METHOD_SCP,
    METHODS,
    MPCConfig,
)
from scmarl.settings.env import DEFAULT_Q_HI, DEFAULT_Q_LO, DEFAULT_R_U


class MPCSolution(NamedTuple):
    """Result of :meth:`ZoneMPC.solve`.

    Attributes:
        u_mm: optimal amounts ``[M, H]`` [mm]; exactly 0 where c = 0, within [u_min, u_max]
            where c = 1.
        theta_rz: the model's θ_RZ ``[M, H]`` under ``u_mm`` (``None`` when no day was free:
            the model is then not called).
        cost: J per zone ``[M]`` under ``u_mm`` (``None`` when no day was free).
        n_evaluations: model evaluations by the optimiser: forward+backward passes
            (``"lbfgsb"``) or batched candidate calls (``"scp"``, each one forward pass on
            1 + n_free candidates; the last one also gives ``theta_rz``).
        n_iterations: L-BFGS-B iterations, or SCP outer iterations (trial steps).
        success: the optimiser's convergence flag (``False`` e.g. when ``maxiter`` stopped it;
            ``u_mm`` is feasible either way).
        method: the solve method used (one of :data:`METHODS`; ``""`` when nothing was solved).
        message: the optimiser's message.
        wall_s: wall time of the solve [s].

    Examples:
        >>> from scmarl.control.models import BucketZoneModel
        >>> model = BucketZoneModel(torch.tensor([0.15, 0.22, 0.25], dtype=torch.float64),
        ...                         [0.0, 0.0], [5.0, 5.0], [1.0, 1.0])
        >>> sol = ZoneMPC(Field.lethbridge()).solve(model, [[1, 0], [0, 1], [0, 0]])
        >>> sol.u_mm.shape, sol.cost.shape, sol.u_mm[2].tolist()
        (torch.Size([3, 2]), torch.Size([3]), [0.0, 0.0])
    """

    u_mm: Tensor
    theta_rz: Tensor | None
    cost: Tensor | None
    n_evaluations: int
    n_iterations: int
    success: bool
    message: str
    wall_s: float
    method: str = ""


def mpc_cost(
    theta_rz: Tensor,
    u_mm: Tensor,
    nu_lo: Tensor,
    nu_hi: Tensor,
    q_hi: float = DEFAULT_Q_HI,
    q_lo: float = DEFAULT_Q_LO,
    r_u: float = DEFAULT_R_U,
) -> Tensor:
    """The MPC objective per zone (and candidate), slacks eliminated.

    Args:
        theta_rz: θ_RZ at the end of each horizon day, ``[M, H]`` or ``[M, B, H]``.
        u_mm: amounts [mm], same shape.
        nu_lo: lower band edges ``[M]``.
        nu_hi: upper band edges ``[M]``.
        q_hi: Q_hi.
        q_lo: Q_lo.
        r_u: R_u per m of irrigation.

    Returns:
        ``[M]`` or ``[M, B]``: Σ_k Q_hi·max(0, θ_k − ν_hi)² + Q_lo·max(0, ν_lo − θ_k)²
        + R_u·u_k/1000.

    Raises:
        ValueError: mismatched shapes.

    Examples:
        >>> th = torch.tensor([[0.30, 0.25, 0.18]], dtype=torch.float64)
        >>> u = torch.tensor([[0.0, 10.0, 0.0]], dtype=torch.float64)
        >>> lo, hi = torch.tensor([0.20], dtype=torch.float64), torch.tensor([0.28],
        ...                                                                   dtype=torch.float64)
        >>> round(float(mpc_cost(th, u, lo, hi)), 6)  # 1.2e6·0.02² + 1e6·0.02² + 9000·0.01
        970.0
    """
    if theta_rz.shape != u_mm.shape or theta_rz.dim() not in (2, 3):
        raise ValueError(
            f"theta_rz and u_mm must both be [M, H] or [M, B, H]; got {tuple(theta_rz.shape)} "
            f"and {tuple(u_mm.shape)}"
        )
    m = theta_rz.shape[0]
    if nu_lo.shape != (m,) or nu_hi.shape != (m,):
        raise ValueError(f"nu_lo and nu_hi must be [M] = [{m}]")
    shape = (m,) + (1,) * (theta_rz.dim() - 1)
    lo, hi = nu_lo.reshape(shape), nu_hi.reshape(shape)
    over = torch.clamp(theta_rz - hi, min=0.0)
    under = torch.clamp(lo - theta_rz, min=0.0)
    track = q_hi * over.square() + q_lo * under.square()
    return (track + (r_u / MM_PER_M) * u_mm).sum(-1)


def check_decisions(c, n_zones: int, horizon: int, device=None) -> Tensor:
    """Decisions as a boolean ``[M, H]`` tensor.

    Args:
        c: 0/1 (or bool) values, field-wide ``[H]`` or per zone ``[M, H]``.
        n_zones: M.
        horizon: H (the model's horizon).
        device: device of the result.

    Raises:
        ValueError: a value other than 0 or 1, or a shape that is neither ``[H]`` nor ``[M, H]``.

    Examples:
        >>> check_decisions([1, 0, 1], 2, 3).tolist()
        [[True, False, True], [True, False, True]]
    """
    try:
        t = torch.as_tensor(c, device=device)
    except (TypeError, ValueError, RuntimeError) as e:
        raise ValueError(f"decisions c must be a 0/1 array [H] or [M, H]: {e}") from None
    if t.dtype != torch.bool:
        if t.is_complex():
            raise ValueError("decisions c must be 0/1 values, got complex numbers")
        tf = t.to(torch.float64)
        if not bool(((tf == 0) | (tf == 1)).all()):
            bad = tf[~((tf == 0) | (tf == 1))]
            raise ValueError(f"decisions c must be binary (0/1); got {bad.tolist()[:5]}")
        t = tf == 1
    if t.dim() == 1:
        if t.shape[0] != horizon:
            raise ValueError(
                f"field-wide decisions c must be [H] = [{horizon}] (the model's horizon); got "
                f"{tuple(t.shape)}"
            )
        t = t.unsqueeze(0).expand(n_zones, -1)
    elif t.dim() != 2 or t.shape != (n_zones, horizon):
        raise ValueError(
            f"decisions c must be [H] or [M, H] = [{n_zones}, {horizon}]; got {tuple(t.shape)}"
        )
    return t.clone()


class ZoneMPC:
    """The per-zone MPC of every zone of a field, solved together.

    Args:
        field: the field (bands ν_lo/ν_hi and irrigation bounds u_min/u_max per zone).
        config: weights and optimiser settings.
        device: device of the tensors created here (match the model's).

    Examples:
        >>> from scmarl.control.models import BucketZoneModel
        >>> f = Field.lethbridge()
        >>> model = BucketZoneModel(torch.tensor([0.18, 0.24, 0.24], dtype=torch.float64),
        ...                         rain_mm=[0.0] * 3, et0_mm=[4.0] * 3, kc=[1.0] * 3)
        >>> sol = ZoneMPC(f).solve(model, c=[1, 0, 0])
        >>> sol.u_mm[:, 1:].abs().max().item(), bool(sol.u_mm[0, 0] > sol.u_mm[1, 0])
        (0.0, True)
    """

    def __init__(
        self,
        field: Field,
        config: MPCConfig | None = None,
        device: torch.device | str | None = None,
    ):
        self.field = field
        self.config = config or MPCConfig()
        self.device = device
        self.nu_lo, self.nu_hi = field.band(torch.float64, device)
        self.u_min, self.u_max = field.irrigation_bounds_mm(torch.float64, device)

    def cost(self, theta_rz: Tensor, u_mm: Tensor) -> Tensor:
        """:func:`mpc_cost` with this MPC's band and weights (``[M]`` or ``[M, B]``)."""
        c = self.config
        return mpc_cost(theta_rz, u_mm, self.nu_lo, self.nu_hi, c.q_hi, c.q_lo, c.r_u)

    def warm_start(self, c: Tensor, u0: Tensor | None = None) -> Tensor:
        """The starting amounts ``[M, H]``: ``u0`` clipped into the bounds on c = 1 days (the
        ``config.warm_start`` rule where ``u0`` is ``None``), 0 on c = 0 days."""
        m, h = c.shape
        lo = self.u_min.unsqueeze(-1).expand(m, h)
        hi = self.u_max.unsqueeze(-1).expand(m, h)
        if u0 is None:
            rule = self.config.warm_start
            u = {"mid": 0.5 * (lo + hi), "u_min": lo, "u_max": hi}[rule]
        else:
            u = torch.as_tensor(u0, dtype=torch.float64, device=self.device)
            if u.shape != (m, h):
                raise ValueError(f"warm start u0 must be [M, H] = [{m}, {h}]; got {tuple(u.shape)}")
            if not bool(torch.isfinite(u).all()):
                raise ValueError("warm start u0 contains NaN or inf")
            u = torch.minimum(torch.maximum(u, lo), hi)
        return torch.where(c, u, torch.zeros_like(u))

    def solve(self, model: ZoneModel, c, u0: Tensor | None = None) -> MPCSolution:
        """Optimise the amounts of every zone over the horizon for fixed decisions ``c``.

        Args:
            model: the zone model (:class:`~scmarl.control.models.ZoneModel`), horizon H.
            c: binary decisions, field-wide ``[H]`` or per zone ``[M, H]``.
            u0: warm-start amounts ``[M, H]`` [mm] (e.g. the agents'); clipped into the bounds,
                ignored on c = 0 days. ``None`` uses the ``config.warm_start`` rule.

        Returns:
            :class:`MPCSolution`, by the method :meth:`method_for` picks. L-BFGS-B works on
            x = u/u_max and on J/J_ref with J_ref = R_u·Σ_i u_max,i / 1000 (the cost of one full
            irrigation of every zone; 1 if that is 0), so its tolerances are scale-free; SCP stops
            a zone when its predicted reduction is ≤ ``scp_ftol``·J_ref or its step (not limited
            by the trust region) is ≤ ``scp_step_tol_mm``, and keeps θ_RZ and J of its last
            accepted point (no extra model call).

        Raises:
            ValueError: non-binary or mis-shaped ``c``, a horizon or zone count that does not
                match the model, a mis-shaped or non-finite ``u0``.
            RuntimeError: the model returned a non-finite θ_RZ.
        """
        t0 = time.perf_counter()
        m = self.field.n_zones
        if getattr(model, "n_zones", None) != m:
            raise ValueError(
                f"the model has {getattr(model, 'n_zones', None)} zones, the field has {m}"
            )
        horizon = int(model.horizon)
        cmask = check_decisions(c, m, horizon, self.device)
        u_start = self.warm_start(cmask, u0)
        if not bool(cmask.any()):
            return MPCSolution(
                torch.zeros(m, horizon, dtype=torch.float64, device=self.device),
                None,
                None,
                0,
                0,
                True,
                "no irrigation day in the decision sequence: nothing to optimise",
                time.perf_counter() - t0,
            )
        cfg = self.config
        method = self.method_for(model)
        if method == METHOD_SCP:
            return self._solve_scp(model, cmask, u_start, t0)
        umax_mh = self.u_max.unsqueeze(-1).expand(m, horizon)
        umin_mh = self.u_min.unsqueeze(-1).expand(m, horizon)
        scale_u = umax_mh[cmask]  # [F]
        x0 = (u_start[cmask] / scale_u).cpu().numpy()
        lo_x = (umin_mh[cmask] / scale_u).cpu().numpy()
        bounds = list(zip(lo_x.tolist(), [1.0] * len(lo_x), strict=True))
        j_ref = self.j_ref()
        n_eval = 0

        def amounts(x: Tensor) -> Tensor:
            u = torch.zeros(m, horizon, dtype=torch.float64, device=x.device)
            return u.masked_scatter(cmask, x * scale_u)

        def objective(x_np: np.ndarray) -> tuple[float, np.ndarray]:
            nonlocal n_eval
            n_eval += 1
            x = torch.tensor(x_np, dtype=torch.float64, device=self.device, requires_grad=True)
            with torch.enable_grad():
                u = amounts(x)
                theta = model.predict(u)
                j = self.cost(theta, u).sum() / j_ref
                if not bool(torch.isfinite(j)):
                    raise RuntimeError(f"the zone model returned a non-finite θ_RZ at u = {u}")
                (g,) = torch.autograd.grad(j, x)
            return float(j.detach()), g.detach().cpu().numpy().astype(np.float64)

        res = minimize(
            objective,
            x0,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={
                "maxiter": cfg.maxiter,
                "maxfun": cfg.maxfun,
                "ftol": cfg.ftol,
                "gtol": cfg.gtol,
            },
        )
        x_opt = torch.as_tensor(res.x, dtype=torch.float64, device=self.device)
        u_opt = amounts(x_opt)
        u_opt = torch.minimum(torch.maximum(u_opt, umin_mh), umax_mh)
        u_opt = torch.where(cmask, u_opt, torch.zeros_like(u_opt))
        with torch.no_grad():
            theta = model.predict(u_opt)
            cost = self.cost(theta, u_opt)
        return MPCSolution(
            u_opt,
            theta,
            cost,
            n_eval,
            int(res.nit),
            bool(res.success),
            str(res.message),
            time.perf_counter() - t0,
            METHOD_LBFGSB,
        )

    def method_for(self, model: ZoneModel) -> str:
        """The solve method for ``model``: ``config.method``, else the model's
        ``preferred_method`` attribute (if it is one of :data:`METHODS`), else
        :data:`DEFAULT_METHOD`."""
        if self.config.method is not None:
            return self.config.method
        pref = getattr(model, "preferred_method", None)
        return pref if pref in METHODS else DEFAULT_METHOD

    def fd_step_for(self, model: ZoneModel) -> float:
        """The SCP forward-difference step [mm] for ``model``: ``config.fd_step_mm``, else the
        model's ``fd_step_mm`` attribute (if a positive number), else :data:`DEFAULT_FD_STEP_MM`."""
        if self.config.fd_step_mm is not None:
            return float(self.config.fd_step_mm)
        v = getattr(model, "fd_step_mm", None)
        ok = isinstance(v, int | float) and math.isfinite(v) and v > 0
        return float(v) if ok else DEFAULT_FD_STEP_MM

    def j_ref(self) -> float:
        """The cost scale J_ref = R_u·Σ_i u_max,i / 1000 (1 if that is 0), see :meth:`solve`."""
        j_ref = self.config.r_u * float(self.u_max.sum()) / MM_PER_M
        return j_ref if j_ref > 0 else 1.0

    def _solve_scp(self, model: ZoneModel, cmask: Tensor, u_start: Tensor, t0: float):
        """The ``"scp"`` method of :meth:`solve` (:func:`scmarl.control.scp.solve_scp`)."""
        r = solve_scp(self, model, cmask, u_start)
        return MPCSolution(*r, time.perf_counter() - t0, METHOD_SCP)
