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
  torch autograd through the zone model (:mod:`scmarl.control.models`). It needs ≈ 35–45
  forward+backward evaluations per solve.
* :data:`METHOD_SCP` (``"scp"``): sequential convex programming (projected Gauss–Newton with a
  trust region per zone). At the current amounts u, ONE batched ``model.predict`` call on the
  candidates {u, u + δ·e_j for every free day j} gives θ(u) and the forward-difference Jacobian
  G = ∂θ_k/∂u_j (:func:`fd_jacobian`; a batch of candidates costs about as much as one for the
  solver and the LSTM, and needs no backward pass). The convex subproblem on θ ≈ θ(u) + G·du —
  the squared hinges of the linearised θ plus the linear R_u term, within the bounds and the
  trust region |du_j| ≤ Δ_i — is solved per zone by projected Newton on numpy
  (:func:`hinge_box_qp`, ≈ 1 ms). The
  trial point's batched call is also the next Jacobian, so every outer iteration is ONE model
  call; each zone accepts its step when the true cost decreases (ratio ρ = actual / predicted
  reduction) and grows or shrinks its Δ_i. It needs ≈ 3–6 batched calls per solve.

:data:`DEFAULT_METHOD` is used unless ``MPCConfig.method`` names one; ``None`` there means "the
model's ``preferred_method`` attribute if it has one, else :data:`DEFAULT_METHOD`".
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from scipy.optimize import minimize
from torch import Tensor

from scmarl.control.models import ZoneModel
from scmarl.envs.rewards import DEFAULT_Q_HI, DEFAULT_Q_LO, DEFAULT_R_U
from scmarl.field import Field
from scmarl.physics.units import MM_PER_M

#: Prediction horizon N_p [days] (paper §6.3.4: the agents are rolled out over 14 days).
DEFAULT_HORIZON = 14
#: L-BFGS-B iterations at most per MPC solve (one iteration ≈ 1–2 model forward+backward passes).
DEFAULT_MAXITER = 50
#: Objective (forward+backward) evaluations at most per MPC solve.
DEFAULT_MAXFUN = 120
#: L-BFGS-B relative reduction tolerance of the scaled objective (scipy's ``ftol``). A relative
#: change of 1e-7 is ≈ 2e-4 in J on the benchmark day (J ≈ 1600; 1 mm of water costs 9); 1e-9
#: doubled the evaluations of a float32 surrogate (its gradient noise stalls the line search) for
#: a cost gain of 1e-4.
DEFAULT_FTOL = 1e-7
#: L-BFGS-B projected-gradient tolerance of the scaled objective (scipy's ``gtol``).
DEFAULT_GTOL = 1e-6
#: Warm start used where no amounts are given: the middle of [u_min, u_max].
DEFAULT_WARM_START = "mid"
#: Accepted warm-start rules.
WARM_START_RULES = ("mid", "u_min", "u_max")

#: Solve method: L-BFGS-B on the model's autograd gradient (the reference method).
METHOD_LBFGSB = "lbfgsb"
#: Solve method: sequential convex programming with batched finite-difference Jacobians.
METHOD_SCP = "scp"
#: Accepted solve methods (``MPCConfig.method``).
METHODS = (METHOD_LBFGSB, METHOD_SCP)
#: Method used where neither the config nor the model names one. SCP is the faster one at equal
#: cost for every model here (benchmarks/bench_mpc.py, one MPC day, 3 zones × 5 free days, 2-core
#: CPU): physics at 12 steps/day 4.3 s / 4 batched calls vs 57–72 s / 35 forward+backward passes
#: (cost 1563.55 both), trained 2 × 400 LSTM 0.45 s / 3 calls vs 7–10 s / 46 (1546.61 vs
#: 1546.60), the bucket model 2 calls vs 16. No model sets ``preferred_method`` for now.
DEFAULT_METHOD = METHOD_SCP
#: SCP Jacobian: forward differences from one batched forward pass (no backward pass).
JACOBIAN_FD = "fd"
#: SCP Jacobian: reverse-mode autograd, one backward pass per horizon day (for models whose
#: backward pass is cheap).
JACOBIAN_AUTOGRAD = "autograd"
#: Accepted SCP Jacobian rules (``MPCConfig.jacobian``).
JACOBIAN_RULES = (JACOBIAN_FD, JACOBIAN_AUTOGRAD)
#: Default SCP Jacobian rule.
DEFAULT_JACOBIAN = JACOBIAN_FD
#: Forward-difference step δ [mm] of the SCP Jacobian for a float64 model (used unless the config
#: or the model's ``fd_step_mm`` attribute sets one). On the physics model (12 steps/day) the
#: forward difference's largest error relative to autograd is ≈ 4e-5 at 1e-3 mm, 2e-4 at 5e-3 mm,
#: 3e-3 at 0.05 mm and 0.2 at 0.5 mm on a dry column at small amounts (truncation: θ_RZ is
#: strongly curved in u there), 4e-6 at 1e-4 mm (no round-off floor). But the solver's θ_RZ is
#: only piecewise smooth (its adaptive sub-steps): at 1e-3 mm a difference once straddled such a
#: jump near u_max and came out 5× too large (the trust region then shrank over 5 wasted
#: iterations), while 0.01 and 0.05 mm were within 1e-3 of autograd there. 0.01 mm balances both.
#: A float32 model needs a larger step (:data:`scmarl.control.models.SURROGATE_FD_STEP_MM_FLOAT32`).
DEFAULT_FD_STEP_MM = 0.01
#: SCP outer iterations (trial steps, one batched model call each) at most per solve.
DEFAULT_SCP_MAXITER = 8
#: Initial SCP trust-region radius Δ as a fraction of (u_max − u_min) of the zone (1: the whole
#: box, so a zone whose model is linear converges in one step).
DEFAULT_SCP_TRUST_FRACTION = 1.0
#: SCP stops a zone when its step is at most this large [mm] (max over its free days, a step not
#: limited by the trust region), or when its trust-region radius Δ shrinks below it.
DEFAULT_SCP_STEP_TOL_MM = 0.01
#: SCP stops a zone when the predicted reduction of its cost is at most ``scp_ftol``·J_ref
#: (J_ref as in :meth:`ZoneMPC.solve`; ≈ 860 on Lethbridge, so ≈ 9e-4 in J).
DEFAULT_SCP_FTOL = 1e-6
#: Ratio ρ = actual / predicted reduction above which a trial step is accepted.
SCP_ACCEPT_RATIO = 1e-4
#: ρ below which the trust region shrinks (to ``SCP_SHRINK``·step).
SCP_SHRINK_RATIO = 0.25
#: ρ above which a step on the trust-region boundary doubles the radius.
SCP_GROW_RATIO = 0.75
#: Shrink factor of the trust region.
SCP_SHRINK = 0.25
#: Projected-Newton iterations at most of one zone's SCP subproblem (:func:`hinge_box_qp`; it
#: takes ≈ 1–6 on the benchmark day, ≈ 1 ms each).
SUB_MAXITER = 100
#: Projected-gradient tolerance of the SCP subproblem [cost per mm] (1 mm of water costs 9).
SUB_GTOL = 1e-9


@dataclass(frozen=True)
class MPCConfig:
    """Settings of :class:`ZoneMPC`.

    Attributes:
        q_hi: weight of the squared excess above ν_hi, Q_hi.
        q_lo: weight of the squared deficit below ν_lo, Q_lo.
        r_u: cost per m of irrigation, R_u (the objective uses u [mm] / 1000).
        maxiter: L-BFGS-B iterations at most.
        maxfun: objective evaluations at most.
        ftol: L-BFGS-B ``ftol`` on the objective scaled by its reference (see
            :meth:`ZoneMPC.solve`).
        gtol: L-BFGS-B ``gtol`` (projected gradient, scaled objective and variables).
        warm_start: rule for days without a given warm start, one of :data:`WARM_START_RULES`.
        method: solve method, one of :data:`METHODS`; ``None`` takes the model's
            ``preferred_method`` attribute where it has one, else :data:`DEFAULT_METHOD`.
            ``maxiter``, ``maxfun``, ``ftol`` and ``gtol`` apply to ``"lbfgsb"`` only.
        jacobian: SCP Jacobian rule, one of :data:`JACOBIAN_RULES`.
        fd_step_mm: SCP forward-difference step δ [mm]; ``None`` takes the model's
            ``fd_step_mm`` attribute where it is set, else :data:`DEFAULT_FD_STEP_MM`.
        scp_maxiter: SCP outer iterations (batched model calls after the first) at most.
        scp_trust_fraction: initial SCP trust-region radius as a fraction of u_max − u_min.
        scp_step_tol_mm: SCP step tolerance [mm].
        scp_ftol: SCP predicted-reduction tolerance, relative to J_ref.

    Examples:
        >>> MPCConfig().q_hi, MPCConfig().r_u
        (1200000.0, 9000.0)
        >>> MPCConfig(method="lbfgsb").method, MPCConfig().scp_maxiter
        ('lbfgsb', 8)
    """

    q_hi: float = DEFAULT_Q_HI
    q_lo: float = DEFAULT_Q_LO
    r_u: float = DEFAULT_R_U
    maxiter: int = DEFAULT_MAXITER
    maxfun: int = DEFAULT_MAXFUN
    ftol: float = DEFAULT_FTOL
    gtol: float = DEFAULT_GTOL
    warm_start: str = DEFAULT_WARM_START
    method: str | None = None
    jacobian: str = DEFAULT_JACOBIAN
    fd_step_mm: float | None = None
    scp_maxiter: int = DEFAULT_SCP_MAXITER
    scp_trust_fraction: float = DEFAULT_SCP_TRUST_FRACTION
    scp_step_tol_mm: float = DEFAULT_SCP_STEP_TOL_MM
    scp_ftol: float = DEFAULT_SCP_FTOL

    def __post_init__(self) -> None:
        for k in ("q_hi", "q_lo", "r_u"):
            v = getattr(self, k)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"MPCConfig.{k} must be a finite number >= 0, got {v!r}")
        for k in ("maxiter", "maxfun", "scp_maxiter"):
            v = getattr(self, k)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"MPCConfig.{k} must be an integer >= 1, got {v!r}")
        for k in (
            "ftol",
            "gtol",
            "fd_step_mm",
            "scp_trust_fraction",
            "scp_step_tol_mm",
            "scp_ftol",
        ):
            v = getattr(self, k)
            if k == "fd_step_mm" and v is None:
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"MPCConfig.{k} must be > 0, got {v!r}")
        if self.warm_start not in WARM_START_RULES:
            raise ValueError(
                f"MPCConfig.warm_start must be one of {WARM_START_RULES}, got {self.warm_start!r}"
            )
        if self.method is not None and self.method not in METHODS:
            raise ValueError(
                f"MPCConfig.method must be one of {METHODS} or None, got {self.method!r}"
            )
        if self.jacobian not in JACOBIAN_RULES:
            raise ValueError(
                f"MPCConfig.jacobian must be one of {JACOBIAN_RULES}, got {self.jacobian!r}"
            )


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
        j_ref = self._j_ref()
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

    def _j_ref(self) -> float:
        j_ref = self.config.r_u * float(self.u_max.sum()) / MM_PER_M
        return j_ref if j_ref > 0 else 1.0

    def _solve_scp(self, model: ZoneModel, cmask: Tensor, u_start: Tensor, t0: float):
        """The ``"scp"`` method of :meth:`solve` (see the module docstring)."""
        cfg = self.config
        m, horizon = cmask.shape
        dev = u_start.device
        free = free_days(cmask)  # [M, F] day index, -1 = padding
        valid = free >= 0
        idx = free.clamp(min=0)
        lo = self.u_min.unsqueeze(-1).expand_as(free)  # [M, F]
        hi = self.u_max.unsqueeze(-1).expand_as(free)
        umax_mh = self.u_max.unsqueeze(-1).expand(m, horizon)
        j_ref = self._j_ref()
        tol_j = cfg.scp_ftol * j_ref
        n_eval = 0
        fd_step = self.fd_step_for(model)

        def evaluate(u: Tensor) -> tuple[Tensor, Tensor, Tensor]:
            nonlocal n_eval
            n_eval += 1
            if cfg.jacobian == JACOBIAN_AUTOGRAD:
                theta, g = autograd_jacobian(model, u, cmask)
            else:
                theta, g = fd_jacobian(model, u, cmask, fd_step, umax_mh)
            if not (bool(torch.isfinite(theta).all()) and bool(torch.isfinite(g).all())):
                raise RuntimeError(f"the zone model returned a non-finite θ_RZ at u = {u}")
            with torch.no_grad():
                j = self.cost(theta, u)
            return theta, g, j

        u = u_start
        theta, g, j = evaluate(u)
        radius = cfg.scp_trust_fraction * (self.u_max - self.u_min)  # [M] mm
        radius = torch.clamp(radius, min=cfg.scp_step_tol_mm)
        done = ~valid.any(1)  # zones without a free day
        nit, converged = 0, False
        while True:
            uf = torch.gather(u, 1, idx)  # [M, F]
            d_lo = torch.where(valid, torch.maximum(lo - uf, -radius[:, None]), 0.0)
            d_hi = torch.where(valid, torch.minimum(hi - uf, radius[:, None]), 0.0)
            d_lo = torch.where(done[:, None], 0.0, torch.minimum(d_lo, torch.zeros_like(d_lo)))
            d_hi = torch.where(done[:, None], 0.0, torch.maximum(d_hi, torch.zeros_like(d_hi)))
            d, j_lin = self._scp_subproblem(theta, g, d_lo, d_hi, j)
            pred = j - j_lin
            step = d.abs().amax(1) if d.shape[1] else torch.zeros(m, dtype=d.dtype, device=dev)
            small = (step <= cfg.scp_step_tol_mm) & (step < 0.99 * radius)  # not trust-limited
            done = done | small | (pred <= tol_j)
            if bool(done.all()):
                converged = True
                break
            if nit >= cfg.scp_maxiter:
                break
            nit += 1
            d = torch.where(done[:, None], 0.0, d)
            # new free amounts, exactly on a bound where the step reaches it
            new = torch.minimum(torch.maximum(uf + d, lo), hi)
            new = torch.where(d <= lo - uf, lo, torch.where(d >= hi - uf, hi, new))
            u_trial = u.clone()
            for i in range(m):
                k = int(valid[i].sum())
                u_trial[i, free[i, :k]] = new[i, :k]
            u_trial = torch.where(cmask, u_trial, torch.zeros_like(u_trial))
            th_t, g_t, j_t = evaluate(u_trial)
            actual = j - j_t
            rho = actual / torch.clamp(pred, min=1e-300)
            accept = ~done & (actual > 0) & (rho > SCP_ACCEPT_RATIO)
            shrink = ~done & (rho < SCP_SHRINK_RATIO)
            grow = ~done & (rho > SCP_GROW_RATIO) & (step >= 0.99 * radius)
            radius = torch.where(shrink, SCP_SHRINK * step, radius)
            radius = torch.where(grow, 2.0 * radius, radius)
            radius = torch.minimum(radius, self.u_max - self.u_min)
            done = done | (radius < cfg.scp_step_tol_mm)
            a = accept[:, None]
            u = torch.where(a, u_trial, u)
            theta = torch.where(a, th_t, theta)
            g = torch.where(accept[:, None, None], g_t, g)
            j = torch.where(accept, j_t, j)
        msg = (
            f"SCP converged after {nit} outer iterations"
            if converged
            else f"SCP stopped at scp_maxiter = {cfg.scp_maxiter} outer iterations"
        )
        return MPCSolution(
            u,
            theta.detach(),
            j.detach(),
            n_eval,
            nit,
            converged,
            msg,
            time.perf_counter() - t0,
            METHOD_SCP,
        )

    def _scp_subproblem(
        self, theta: Tensor, g: Tensor, d_lo: Tensor, d_hi: Tensor, j0: Tensor
    ) -> tuple[Tensor, Tensor]:
        """Minimise the linearised cost over the steps d ``[M, F]`` within [d_lo, d_hi].

        J_lin(d) = Σ_k Q_hi·max(0, θ_k + (G·d)_k − ν_hi)² + Q_lo·max(0, ν_lo − θ_k − (G·d)_k)²
        + R_u·Σ_j (u_j + d_j)/1000, zone by zone (:func:`hinge_box_qp`); returns
        (d, J_lin(d) ``[M]``), J_lin(0) = J(u) = ``j0``."""
        cfg = self.config
        m, f = d_lo.shape
        if f == 0:
            return d_lo.clone(), j0.clone()
        th = theta.detach().cpu().numpy()  # [M, H]
        gg = g.detach().cpu().numpy()  # [M, H, F]
        lo_b, hi_b = self.nu_lo.cpu().numpy(), self.nu_hi.cpu().numpy()
        dl, dh = d_lo.cpu().numpy(), d_hi.cpu().numpy()
        r = cfg.r_u / MM_PER_M
        d = np.zeros((m, f))
        j_lin = j0.detach().cpu().numpy().astype(np.float64).copy()
        for i in range(m):
            if not bool((dh[i] > dl[i]).any()):
                continue
            args = (th[i], gg[i], float(lo_b[i]), float(hi_b[i]), cfg.q_hi, cfg.q_lo, r)
            d[i], f_d = hinge_box_qp(*args, dl[i], dh[i])
            j_lin[i] += f_d - _hinge_cost(np.zeros(f), *args)
        dev = d_lo.device
        return (
            torch.as_tensor(d, dtype=torch.float64, device=dev),
            torch.as_tensor(j_lin, dtype=torch.float64, device=dev),
        )


def _hinge_cost(d, th, g, lo, hi, q_hi, q_lo, r) -> float:
    tl = th + g @ d
    over, under = np.maximum(tl - hi, 0.0), np.maximum(lo - tl, 0.0)
    return float(q_hi * (over**2).sum() + q_lo * (under**2).sum() + r * d.sum())


def hinge_box_qp(
    theta: np.ndarray,
    g: np.ndarray,
    nu_lo: float,
    nu_hi: float,
    q_hi: float,
    q_lo: float,
    r: float,
    d_lo: np.ndarray,
    d_hi: np.ndarray,
    maxiter: int = SUB_MAXITER,
    gtol: float = SUB_GTOL,
) -> tuple[np.ndarray, float]:
    """The SCP subproblem of one zone, by projected Newton (Bertsekas) with an Armijo search:

    min_d Σ_k Q_hi·max(0, θ_k + (g·d)_k − ν_hi)² + Q_lo·max(0, ν_lo − θ_k − (g·d)_k)² + r·Σ_j d_j
    over d_lo ≤ d ≤ d_hi — a convex piecewise quadratic; the Newton matrix is the generalised
    Hessian 2·gᵀ·diag(Q on the active hinges)·g on the free variables.

    Args:
        theta: θ_k at d = 0, ``[H]``.
        g: Jacobian ``[H, F]``.
        nu_lo: ν_lo.
        nu_hi: ν_hi.
        q_hi: Q_hi.
        q_lo: Q_lo.
        r: cost per unit of d (R_u/1000 for d in mm).
        d_lo: lower bounds ``[F]`` (≤ 0).
        d_hi: upper bounds ``[F]`` (≥ 0).
        maxiter: Newton iterations at most.
        gtol: projected-gradient tolerance (cost per unit of d).

    Returns:
        (d ``[F]``, the objective at d).

    Examples:
        >>> d, f = hinge_box_qp(np.array([0.18]), np.array([[0.002]]), 0.2, 0.28, 1e6, 1e6, 9.0,
        ...                     np.array([-5.0]), np.array([30.0]))
        >>> round(float(d[0]), 4)  # 2·1e6·(0.02 − 0.002·d)·0.002 = 9
        8.875
    """
    args = (theta, g, nu_lo, nu_hi, q_hi, q_lo, r)
    d = np.zeros(g.shape[1])
    f_cur = _hinge_cost(d, *args)
    for _ in range(maxiter):
        tl = theta + g @ d
        over, under = np.maximum(tl - nu_hi, 0.0), np.maximum(nu_lo - tl, 0.0)
        grad = g.T @ (2.0 * q_hi * over - 2.0 * q_lo * under) + r
        pg = np.abs(d - np.clip(d - grad, d_lo, d_hi)).max()
        if pg <= gtol:
            break
        w = 2.0 * q_hi * (tl > nu_hi) + 2.0 * q_lo * (tl < nu_lo)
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
            f_try = _hinge_cost(d_try, *args)
            if f_try <= f_cur + 1e-4 * float(grad @ (d_try - d)):
                d_new, f_new = d_try, f_try
                break
            alpha *= 0.5
        if np.abs(d_new - d).max() <= 1e-12:
            break
        d, f_cur = d_new, f_new
    return d, f_cur


def free_days(cmask: Tensor) -> Tensor:
    """The free (c = 1) day indices of every zone, ``[M, F]`` with F the most free days of a
    zone, padded with −1.

    Examples:
        >>> free_days(torch.tensor([[1, 0, 1], [0, 1, 0]], dtype=torch.bool)).tolist()
        [[0, 2], [1, -1]]
    """
    m, h = cmask.shape
    nf = int(cmask.sum(1).max()) if m else 0
    out = torch.full((m, nf), -1, dtype=torch.long, device=cmask.device)
    for i in range(m):
        days = cmask[i].nonzero().flatten()
        out[i, : days.numel()] = days
    return out


def fd_jacobian(
    model: ZoneModel,
    u_mm: Tensor,
    cmask: Tensor,
    step_mm: float = DEFAULT_FD_STEP_MM,
    u_max: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """θ_RZ and its forward-difference Jacobian w.r.t. the free days, from ONE batched
    ``model.predict`` call (no backward pass).

    The candidate batch per zone is {u, u + δ·e_j for each of its free days j}, padded with copies
    of u where a zone has fewer free days than F (their Jacobian columns are 0). A day whose
    u + δ would exceed ``u_max`` is differenced backwards (u − δ).

    Args:
        model: the zone model.
        u_mm: amounts ``[M, H]`` [mm].
        cmask: free days ``[M, H]`` (bool).
        step_mm: δ [mm].
        u_max: upper bounds ``[M, H]`` [mm] (``None``: always forward).

    Returns:
        (θ ``[M, H]`` at ``u_mm``, G ``[M, H, F]`` with G[i, k, j] = ∂θ_k/∂u at zone i's j-th free
        day (:func:`free_days` order)).

    Examples:
        >>> from scmarl.control.models import BucketZoneModel
        >>> mod = BucketZoneModel(torch.tensor([0.2], dtype=torch.float64), [0.0] * 3,
        ...                       [5.0] * 3, [1.0] * 3, depth_m=0.5)
        >>> th, g = fd_jacobian(mod, torch.zeros(1, 3, dtype=torch.float64),
        ...                     torch.tensor([[False, True, False]]))
        >>> [round(v, 6) for v in g[0, :, 0].tolist()]  # 1 mm on day 1 → +0.002 from day 1 on
        [0.0, 0.002, 0.002]
    """
    free = free_days(cmask)
    m, f = free.shape
    valid = free >= 0
    idx = free.clamp(min=0)
    u = u_mm.detach().to(torch.float64)
    sign = torch.ones(m, f, dtype=torch.float64, device=u.device)
    if u_max is not None:
        room = torch.gather(u_max.expand_as(u), 1, idx) - torch.gather(u, 1, idx)
        sign = torch.where(room < step_mm, -sign, sign)
    pert = torch.zeros(m, f, u.shape[1], dtype=torch.float64, device=u.device)
    delta = torch.where(valid, sign * step_mm, 0.0)
    pert.scatter_(2, idx.unsqueeze(-1), delta.unsqueeze(-1))
    cand = torch.cat([u.unsqueeze(1), u.unsqueeze(1) + pert], 1)  # [M, 1 + F, H]
    with torch.no_grad():
        th = model.predict(cand).to(torch.float64)
    theta = th[:, 0]
    g = (th[:, 1:] - theta.unsqueeze(1)) / torch.where(valid, sign * step_mm, 1.0).unsqueeze(-1)
    g = torch.where(valid.unsqueeze(-1), g, 0.0)  # [M, F, H]
    return theta, g.transpose(1, 2).contiguous()


def autograd_jacobian(model: ZoneModel, u_mm: Tensor, cmask: Tensor) -> tuple[Tensor, Tensor]:
    """θ_RZ and its exact Jacobian w.r.t. the free days by reverse-mode autograd: one forward and
    H backward passes (use where the backward pass is cheap). Same layout as
    :func:`fd_jacobian`."""
    free = free_days(cmask)
    m, f = free.shape
    valid = free >= 0
    idx = free.clamp(min=0)
    u = u_mm.detach().to(torch.float64).clone().requires_grad_(True)
    h = u.shape[1]
    g = torch.zeros(m, h, f, dtype=torch.float64, device=u.device)
    with torch.enable_grad():
        th = model.predict(u)
        for k in range(h):
            if not th.requires_grad:
                break
            (gk,) = torch.autograd.grad(
                th[:, k].sum(), u, retain_graph=k < h - 1, allow_unused=True
            )
            if gk is not None:
                g[:, k] = torch.where(valid, torch.gather(gk, 1, idx), 0.0)
    return th.detach().to(torch.float64), g
