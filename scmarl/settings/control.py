"""Settings of the zone MPC (:class:`MPCConfig`), importable without torch.

The controller is :class:`scmarl.control.mpc.ZoneMPC` (paper §6.3.4; docs/mpc.md): the
objective's weights, the L-BFGS-B limits and the SCP method's Jacobian and trust region.
"""

from __future__ import annotations

from dataclasses import dataclass

from scmarl.settings.checks import require_integers, require_numbers
from scmarl.settings.env import DEFAULT_Q_HI, DEFAULT_Q_LO, DEFAULT_R_U

#: Prediction horizon N_p [days] (paper §6.3.4: the agents' rollouts and the MPC plan 14 days).
DEFAULT_HORIZON = 14
#: Implicit-Euler steps per day of the physics MPC model. Measured against the default 48 on
#: the Lethbridge field over 14 days: θ_RZ differs by ≈ 3e-4 at 12 steps/day (≈ 7e-4 at 6), while a
#: forward+backward pass for 3 columns is ≈ 5× cheaper (≈ 1.1 s instead of ≈ 5.3 s on a 2-core CPU).
#: Much coarser steps make the model piecewise: where the solver halves a step (e.g. 5 → 6
#: sub-steps at 4 steps/day for ≈ 25 mm on a dry column) θ_RZ jumps, which stalls L-BFGS-B's line
#: search; at 12 steps/day no such jump was met in the tests and benchmark. For the same reason
#: the MPC model uses fixed steps, not the solver's adaptive default: adaptive step decisions
#: (doubling a step or not) are discrete in the amounts, so the model would not be smooth in
#: them, which the forward-difference Jacobians of the SCP method and the line search of
#: L-BFGS-B both need (docs/physics.md).
DEFAULT_MPC_STEPS_PER_DAY = 12
#: L-BFGS-B iterations at most per MPC solve (one iteration ≈ 1–2 model forward+backward passes).
DEFAULT_MAXITER = 50
#: Objective (forward+backward) evaluations at most per MPC solve.
DEFAULT_MAXFUN = 120
#: L-BFGS-B relative reduction tolerance of the scaled objective (scipy's ``ftol``; why 1e-7:
#: see benchmarks/README.md, Zone MPC).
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
#: cost for every model here (see benchmarks/README.md, Zone MPC). No model sets
#: ``preferred_method`` for now.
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
#: or the model's ``fd_step_mm`` attribute sets one): it balances truncation error against the
#: solver's piecewise-smooth θ_RZ (measurements: see benchmarks/README.md, Zone MPC). A float32
#: model needs a larger step (:data:`scmarl.control.models.SURROGATE_FD_STEP_MM_FLOAT32`).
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
#: (J_ref as in :meth:`~scmarl.control.mpc.ZoneMPC.solve`; ≈ 860 on Lethbridge, so ≈ 9e-4 in J).
DEFAULT_SCP_FTOL = 1e-6


@dataclass(frozen=True)
class MPCConfig:
    """Settings of :class:`~scmarl.control.mpc.ZoneMPC`.

    Attributes:
        q_hi: weight of the squared excess above ν_hi, Q_hi.
        q_lo: weight of the squared deficit below ν_lo, Q_lo.
        r_u: cost per m of irrigation, R_u (the objective uses u [mm] / 1000).
        maxiter: L-BFGS-B iterations at most.
        maxfun: objective evaluations at most.
        ftol: L-BFGS-B ``ftol`` on the objective scaled by its reference (see
            :meth:`~scmarl.control.mpc.ZoneMPC.solve`).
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
        require_numbers(self, ("q_hi", "q_lo", "r_u"))
        require_integers(self, ("maxiter", "maxfun", "scp_maxiter"))
        positive = ("ftol", "gtol", "scp_trust_fraction", "scp_step_tol_mm", "scp_ftol")
        require_numbers(
            self, positive + (() if self.fd_step_mm is None else ("fd_step_mm",)), strict=True
        )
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


# The horizon schedulers (the agents' rollouts and the MPC, scmarl.schedulers.horizon / .mpc).
#: Fixed solver steps per day of the rollout model; ``None``: the solver's default, adaptive
#: stepping on the 48-step grid (docs/physics.md), as the agents are trained.
DEFAULT_ROLLOUT_STEPS_PER_DAY: int | None = None
#: Rules that unify the decentralized agents' decisions into one field-wide decision.
UNIFICATION_RULES = ("majority", "any", "all")
#: Default unification rule (docs/evaluation.md: the paper does not print its heuristic).
DEFAULT_UNIFICATION = "majority"
#: Zone models of :class:`~scmarl.schedulers.mpc.HorizonMPCScheduler`.
MPC_MODELS = ("surrogate", "physics")
#: Default zone model (the paper's LSTM surrogate).
DEFAULT_MPC_MODEL = "surrogate"


@dataclass(frozen=True)
class HorizonMPCConfig:
    """Settings of :class:`~scmarl.schedulers.mpc.HorizonMPCScheduler`.

    Attributes:
        horizon: prediction (and control) horizon [days].
        model: zone model of the MPC, one of :data:`MPC_MODELS`.
        rollout_steps_per_day: fixed solver steps per day of the agents' rollout model
            (``None``: adaptive stepping, the solver's default).
        physics_steps_per_day: solver steps per day of the physics MPC's model (``None``: the
            physics model's default).
        solve_idle_days: also solve the MPC on days with c_0 = 0 (changes nothing applied).
    """

    horizon: int = DEFAULT_HORIZON
    model: str = DEFAULT_MPC_MODEL
    rollout_steps_per_day: int | None = DEFAULT_ROLLOUT_STEPS_PER_DAY
    physics_steps_per_day: int | None = None
    solve_idle_days: bool = False

    def __post_init__(self) -> None:
        if self.model not in MPC_MODELS:
            raise ValueError(f"model must be one of {MPC_MODELS}, got {self.model!r}")
        if int(self.horizon) < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")
        if self.rollout_steps_per_day is not None and int(self.rollout_steps_per_day) < 1:
            raise ValueError("rollout_steps_per_day must be None or >= 1")
        if self.physics_steps_per_day is not None and int(self.physics_steps_per_day) < 1:
            raise ValueError("physics_steps_per_day must be None or >= 1")
