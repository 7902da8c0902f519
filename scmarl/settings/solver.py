"""Numerical settings of the Richards solver (:class:`SolverConfig`), importable without torch.

The solver itself is :class:`scmarl.physics.solver.RichardsSolver` (docs/physics.md); the
constants below are the defaults of its time stepping and Newton iteration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Largest head-noise std per node per day [m] accepted by the noise settings (the actual field's
#: model noise, the env's process noise). 1,400× the paper's 0.0007 m; up to 10 m the 2022 EKF
#: season still ran, at 100 m the solver failed within 20 days (heads past its validated range).
MAX_HEAD_NOISE_STD = 1.0
#: Implicit-Euler steps per day of the fixed time stepping (paper §5.1: 30-minute steps).
DEFAULT_STEPS_PER_DAY = 48
#: Time control: ``"adaptive"`` (error-controlled step sizes, the default) or ``"fixed"``
#: (``steps_per_day`` equal steps, halved only where Newton fails: the paper's scheme).
TIME_STEPPING_CHOICES = ("adaptive", "fixed")
DEFAULT_TIME_STEPPING = "adaptive"
#: Where the forward integration runs: ``"auto"`` (compiled CPU integrator on the CPU when numba
#: is importable, torch otherwise), ``"torch"`` (batched tensor code, any device) or ``"numba"``.
BACKEND_CHOICES = ("auto", "torch", "numba")
DEFAULT_BACKEND = "auto"
#: How the compiled CPU integrator evaluates Se(h) and K(h): ``"tabulated"`` (per-soil cubic
#: tables, as HYDRUS does; the default wherever the compiled integrator runs: |ΔSe| ≤ 3e-10 and
#: |ΔK|/K ≤ 1.5e-7 against the closed forms over the validated soils, the whole solver about
#: twice as fast; docs/physics.md, "Tabulated hydraulic functions") or ``"closed_form"`` (the
#: van Genuchten–Mualem formulas). The torch code (any device, and the autograd replay of a
#: compiled step) always evaluates the closed forms.
HYDRAULICS_CHOICES = ("closed_form", "tabulated")
DEFAULT_HYDRAULICS = "tabulated"
#: Adaptive stepping (docs/physics.md, "Adaptive time stepping"): backward-Euler steps of
#: 2^k nominal steps (k ≥ 0; halvings below the nominal step after Newton failures, as in
#: fixed stepping), so that wherever the solution changes fast the steps are exactly those of
#: fixed stepping and the result stays close to it. The local error of a step is estimated as
#: half the largest nodal difference between its θ and the explicit (forward-Euler) prediction
#: θ_old + dt·dθ/dt(t_old) (Kavetski, Binning & Sloan 2001, Water Resour. Res. 37(3)): a step
#: longer than the nominal one whose estimate exceeds ADAPTIVE_ERROR_TOL is redone at half its
#: length; the next step doubles while the estimate stays below ADAPTIVE_GROW_BELOW × tol (a
#: doubled backward-Euler step has about 4× its error) and halves back above
#: ADAPTIVE_SHRINK_ABOVE × tol.
#: Local error tolerance on θ per step [m³/m³] (sets the accuracy against fixed stepping).
ADAPTIVE_ERROR_TOL = 3.0e-5
#: Longest adaptive step [day] (rounded down to nominal × a power of two).
ADAPTIVE_DT_MAX = 1.0 / 3
ADAPTIVE_GROW_BELOW = 0.2
ADAPTIVE_SHRINK_ABOVE = 0.8
#: Newton linear solves in a step from which the next step does not grow and a long one halves
#: (the iteration heuristic of HYDRUS: hard steps are followed by shorter ones).
ADAPTIVE_ITER_HIGH = 7
#: Largest growth λ·Δt of the root-uptake feedback over a step longer than the nominal one.
#: Where θ lies on the wet ramp of ρ(θ) (ν_hi < θ < θ_an), drier soil takes up more water, so a
#: perturbation of θ grows at λ = Tp·w_j / (V_j·(θ_an − ν_hi)) [1/day] (node j's share w_j of
#: the potential transpiration Tp, its layer V_j): a positive feedback that amplifies every
#: step's error, which the local error estimate does not see. Before each long step the step is
#: halved (not below the nominal one) until λ·Δt ≤ this. Fine soils with a narrow wet ramp
#: (silty clay with ν_hi = θ(−3.3 m): λ ≈ 1 /day) then keep 30-minute steps where their errors
#: compounded to 2e-3 in θ_RZ; on the Lethbridge soils (λ ≤ 0.5 /day) it costs 0–7 % more Newton
#: solves (docs/physics.md, "Soils").
ADAPTIVE_FEEDBACK_LIMIT = 0.01
#: Surface head below which evaporation is limited [m] (docs/model.md).
DEFAULT_H_CRIT = -100.0
#: Newton iterations before a step counts as failed and is halved.
DEFAULT_MAX_NEWTON_ITER = 40
#: When every column's residual is below this factor × sqrt(tol), the next iterate is checked
#: without assembling the Jacobian first (quadratic convergence makes that check pass).
NEWTON_PREDICT_FACTOR = 0.1
#: Halvings allowed per nominal step before the solver gives up (fixed stepping).
DEFAULT_MAX_HALVINGS = 12
#: Newton tolerance on the per-node residual, in units of water content per step.
NEWTON_TOL_FLOAT64 = 1e-13
NEWTON_TOL_FLOAT32 = 2e-6
#: Hours of the day over which rain and irrigation are applied, starting at midnight. The model
#: takes daily rates, i.e. 24 h; shorter values model storm or sprinkler intensities.
DEFAULT_INPUT_HOURS = 24.0


@dataclass(frozen=True)
class SolverConfig:
    """Numerical settings of :class:`~scmarl.physics.solver.RichardsSolver`.

    Attributes:
        steps_per_day: nominal steps per day (``None``: 48): the step of fixed stepping, and
            the shortest regular step of adaptive stepping. Giving it without
            ``time_stepping`` selects fixed stepping.
        time_stepping: ``"adaptive"`` or ``"fixed"`` (``None``: fixed when ``steps_per_day``
            is given, else :data:`DEFAULT_TIME_STEPPING`).
        backend: ``"auto"``, ``"torch"`` or ``"numba"`` (see :data:`BACKEND_CHOICES`).
        hydraulics: ``"closed_form"`` or ``"tabulated"`` (see :data:`HYDRAULICS_CHOICES`):
            how the compiled integrator evaluates Se and K (``None``:
            :data:`DEFAULT_HYDRAULICS`, or ``"closed_form"`` with ``backend="torch"`` or
            ``compile``, which run the torch code only).
        dt_max: longest adaptive step [day], rounded down to a power-of-two multiple of the
            nominal step ``1/steps_per_day`` (at least the nominal step).
        error_tol: adaptive local error tolerance on θ per step [m³/m³].
        max_newton_iter: Newton iterations before a step is halved.
        newton_tol: residual tolerance (water content per step); ``None`` picks
            ``NEWTON_TOL_FLOAT64`` or ``NEWTON_TOL_FLOAT32`` from the dtype.
        max_halvings: consecutive halvings of one fixed step before ``RuntimeError``.
        h_crit: evaporation-limiting surface head [m].
        input_hours: hours over which the day's rain and irrigation fall (from 00:00).
        max_bc_switches: top-boundary switches tried within one step before halving it.
        threads: threads the compiled integrator spreads a step's columns over (from 32
            columns; 1: one thread). The results are the same bit for bit. Opt-in: numba's
            OpenMP threads do not survive a ``fork`` of the process, and other threading
            layers abort on concurrent calls.
        validate: check the inputs (finite, non-negative, shapes); costs a device sync on GPU.
        compile: fuse the residual/Jacobian evaluation with ``torch.compile`` (torch backend;
            needs a C++ compiler on CPU; the first call of each batch size pays the compilation).

    Examples:
        >>> SolverConfig().time_stepping, SolverConfig(steps_per_day=12).time_stepping
        ('adaptive', 'fixed')
        >>> SolverConfig().hydraulics, SolverConfig(backend="torch").hydraulics
        ('tabulated', 'closed_form')
    """

    steps_per_day: int | None = None
    time_stepping: str | None = None
    backend: str = DEFAULT_BACKEND
    hydraulics: str | None = None
    dt_max: float = ADAPTIVE_DT_MAX
    error_tol: float = ADAPTIVE_ERROR_TOL
    max_newton_iter: int = DEFAULT_MAX_NEWTON_ITER
    newton_tol: float | None = None
    max_halvings: int = DEFAULT_MAX_HALVINGS
    h_crit: float = DEFAULT_H_CRIT
    input_hours: float = DEFAULT_INPUT_HOURS
    max_bc_switches: int = 4
    threads: int = 1
    validate: bool = True
    compile: bool = False

    def __post_init__(self) -> None:
        stepping = self.time_stepping
        if stepping is None:
            stepping = "fixed" if self.steps_per_day is not None else DEFAULT_TIME_STEPPING
        if stepping not in TIME_STEPPING_CHOICES:
            raise ValueError(
                f"time_stepping must be one of {TIME_STEPPING_CHOICES}, got {stepping!r}"
            )
        object.__setattr__(self, "time_stepping", stepping)
        spd = DEFAULT_STEPS_PER_DAY if self.steps_per_day is None else self.steps_per_day
        if int(spd) != spd or spd < 1:
            raise ValueError(f"steps_per_day must be a positive integer, got {spd}")
        object.__setattr__(self, "steps_per_day", int(spd))
        if self.backend not in BACKEND_CHOICES:
            raise ValueError(f"backend must be one of {BACKEND_CHOICES}, got {self.backend!r}")
        torch_only = self.backend == "torch" or self.compile
        if self.hydraulics is None:
            object.__setattr__(
                self, "hydraulics", "closed_form" if torch_only else DEFAULT_HYDRAULICS
            )
        if self.hydraulics not in HYDRAULICS_CHOICES:
            raise ValueError(
                f"hydraulics must be one of {HYDRAULICS_CHOICES}, got {self.hydraulics!r}"
            )
        if self.hydraulics == "tabulated" and torch_only:
            raise ValueError(
                "hydraulics='tabulated' is an option of the compiled CPU integrator; the torch "
                "backend (and compile=True) evaluates the closed forms: use 'closed_form'"
            )
        if self.backend == "numba" and self.compile:
            raise ValueError("compile=True fuses the torch backend; it cannot use backend='numba'")
        if not 0 < self.input_hours <= 24:
            raise ValueError(f"input_hours must lie in (0, 24], got {self.input_hours}")
        if not self.h_crit < 0:
            raise ValueError(f"h_crit must be negative, got {self.h_crit}")
        if isinstance(self.threads, bool) or int(self.threads) != self.threads or self.threads < 1:
            raise ValueError(f"threads must be an integer >= 1, got {self.threads!r}")
        if self.max_newton_iter < 1 or self.max_halvings < 0 or self.max_bc_switches < 1:
            raise ValueError("max_newton_iter, max_bc_switches must be >= 1, max_halvings >= 0")
        if self.newton_tol is not None and not (
            math.isfinite(self.newton_tol) and self.newton_tol > 0
        ):
            raise ValueError(f"newton_tol must be a finite number > 0, got {self.newton_tol}")
        if not (math.isfinite(self.dt_max) and 0 < self.dt_max <= 1):
            raise ValueError(f"dt_max must lie in (0, 1] day, got {self.dt_max}")
        if not (math.isfinite(self.error_tol) and self.error_tol > 0):
            raise ValueError(f"error_tol must be a finite number > 0, got {self.error_tol}")

    @property
    def max_doublings(self) -> int:
        """Doublings of the nominal step adaptive stepping may take (from ``dt_max``)."""
        if self.time_stepping != "adaptive":
            return 0
        return max(0, int(math.floor(math.log2(self.dt_max * self.steps_per_day) + 1e-9)))
