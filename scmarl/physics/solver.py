"""Batched, differentiable, mass-conservative 1-D Richards solver (docs/physics.md).

One call of :meth:`RichardsSolver.step` advances every column of a batch by one day.

Scheme
------
* Node-centred finite volumes on a :class:`~scmarl.physics.grid.Grid` (node 0 at the surface);
  the interior nodes own Δd of soil, the two end nodes Δd/2; internode conductivity is the
  arithmetic mean of the two nodes.
* Backward (implicit) Euler in the mixed form of Celia et al. (1990): the storage term is
  ``θ(hᵏ⁺¹) − θ(hᵏ) + Ss·Se(hᵏ)·(hᵏ⁺¹ − hᵏ)``, so the discrete water balance closes to the
  Newton tolerance whatever the step size.
* Newton iteration with the analytic tridiagonal Jacobian, solved by the Thomas algorithm
  (:mod:`scmarl.physics.tridiagonal`), vectorised over the batch (node-major layout so each
  recursion step touches contiguous data).
  The initial guess extrapolates the column's last step; each update is limited to a trust
  region on the head change and damped (halved towards the last accepted point) when the
  residual norm does not decrease — without both, Newton overshoots on storms over dry soil and
  cycles near saturation. Columns that have converged are frozen, so a column's result does not
  depend on the others. Near saturation K(h) uses the C¹ band of
  :data:`~scmarl.physics.hydraulics.K_SATURATION_BAND`.
* Per-column step halving: a column whose Newton iteration fails (no convergence, a non-finite
  value, a boundary switch that does not settle) retries that step with half the step size, up to
  ``max_halvings`` times, and steps back up once aligned. Other columns keep their 48 steps.
* Boundaries: free drainage at the bottom (flux K(h_bottom)); at the top a flux
  ``rain + irrigation − Ep``. If the surface would saturate the top becomes h = 0 and the excess
  supply runs off (no ponding storage); if evaporation would pull the surface below ``h_crit`` the
  top becomes h = h_crit and evaporation is reduced. Optional Dirichlet heads at the top and/or
  bottom for benchmarks.
* Differentiability: the Newton iterations run without autograd; when a gradient is needed, each
  converged step is re-attached to the graph by one implicit-function-theorem correction
  ``h = h* − J⁻¹ F(h*, inputs)`` with J detached, which is exact at convergence. So
  ``torch.autograd`` gives the Jacobians of the whole day with respect to the initial heads, the
  forcing and the soil parameters at the cost of one residual evaluation per step.

* Speed: ``SolverConfig(compile=True)`` fuses the point-wise constitutive evaluation and the
  residual/Jacobian assembly (:mod:`scmarl.physics.kernels`) with ``torch.compile`` (about 2× on
  CPU; see ``benchmarks/README.md``).

Units: heads in m, time in days, conductivities in m/day; the daily forcing is given in mm and
the water balance is returned in mm per column-day.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from scmarl.physics.grid import Grid, check_root_depth
from scmarl.physics.hydraulics import (
    SoilParameters,
    effective_saturation,
    saturation_band,
)
from scmarl.physics.kernels import (
    DAMPING_FLOOR,
    HEAD_ITERATE_BOUNDS,
    NEWTON_STEP_ABS,
    NEWTON_STEP_REL,
    assembly_core,
    damped_update,
    pointwise_core,
)
from scmarl.physics.tridiagonal import (
    DENSE_SOLVE_MAX_COLUMNS,  # noqa: F401
    DENSE_SOLVE_MAX_NODES,  # noqa: F401
    thomas_solve,  # noqa: F401
    tridiagonal_solve,
)
from scmarl.physics.units import MM_PER_M
from scmarl.physics.uptake import StressParameters, root_uptake_weights
from scmarl.rng import randn
from scmarl.settings.solver import (
    ADAPTIVE_FEEDBACK_LIMIT,
    ADAPTIVE_GROW_BELOW,
    ADAPTIVE_ITER_HIGH,
    ADAPTIVE_SHRINK_ABOVE,
    NEWTON_PREDICT_FACTOR,
    NEWTON_TOL_FLOAT32,
    NEWTON_TOL_FLOAT64,
    SolverConfig,
)

#: Steps recorded per column for the autograd re-attachment by the compiled integrator (doubled
#: and rerun when a column needs more).
RECORD_CAPACITY = 256

_TICKS = 1 << 20  # sub-step bookkeeping in integer ticks per nominal step (exact halving)
# Top-boundary modes: the potential flux, h = 0 (ponding excess runs off), h = h_crit
# (evaporation reduced), and the supply alone (no evaporation: the surface is drier than h_crit
# because the roots, not evaporation, dried it; holding h_crit there would pull water in).
_FLUX, _SATURATED, _DRY, _NO_EVAPORATION = 0, 1, 2, 3


#: Columns from which ``SolverConfig(threads > 1)`` spreads a step's columns over threads (the
#: compiled integrator's ``integrate_day_parallel``): below it the threads' start-up costs more
#: than it saves.
PARALLEL_MIN_COLUMNS = 32


def numba_available() -> bool:
    """Whether the compiled CPU integrator (numba) can be imported."""
    try:
        import scmarl.physics.column_integrator  # noqa: F401
    except ImportError:
        return False
    return True


def uses_numba(config: SolverConfig, device: torch.device | str) -> bool:
    """Whether a step with ``config`` on ``device`` runs in the compiled CPU integrator."""
    if torch.device(device).type != "cpu" or config.compile or config.backend == "torch":
        return False
    if config.backend == "numba":
        if not numba_available():
            raise ImportError("SolverConfig(backend='numba') needs the numba package")
        return True
    return numba_available()


class DailyForcing(NamedTuple):
    """One day's forcing per column; each field a tensor broadcastable to the batch shape.

    Attributes:
        rain_mm: rain [mm/day], ≥ 0.
        irrigation_mm: applied irrigation [mm/day], ≥ 0.
        et0_mm: reference evapotranspiration [mm/day], ≥ 0.
        kc: crop coefficient [-], ≥ 0.
        root_depth: rooting depth z_r [m], in (0, column depth].
        canopy_fraction: f_c ∈ [0, 1]; T_p = f_c·Kc·ET0, E_p = (1 − f_c)·Kc·ET0.
    """

    rain_mm: Tensor | float
    irrigation_mm: Tensor | float
    et0_mm: Tensor | float
    kc: Tensor | float
    root_depth: Tensor | float = 0.5
    canopy_fraction: Tensor | float = 1.0


class WaterBalance(NamedTuple):
    """Daily water balance per column [mm]; error = infiltration − evaporation − transpiration −
    drainage − storage_change (rain + irrigation = infiltration + runoff in flux mode)."""

    infiltration: Tensor
    runoff: Tensor
    evaporation: Tensor
    transpiration: Tensor
    drainage: Tensor
    storage_change: Tensor
    balance_error: Tensor


class DayResult(NamedTuple):
    """Output of :meth:`RichardsSolver.step`.

    Attributes:
        heads: heads at the end of the day, same shape as the input heads [m].
        balance: the day's :class:`WaterBalance` [mm], each ``[*batch]``.
        substeps: accepted implicit steps of each column (fixed stepping: ``steps_per_day``
            unless it halved).
        newton_solves: linear (Newton) solves of each column, rejected steps included
            (``None`` where not counted).
        jacobian: ``[*batch, N, N]`` ∂heads_end/∂heads when asked for (``step(...,
            jacobian=...)``), else ``None``.
    """

    heads: Tensor
    balance: WaterBalance
    substeps: Tensor
    newton_solves: Tensor | None = None
    jacobian: Tensor | None = None


class _Columns(NamedTuple):
    """Per-column constants of one day, node-major (``[N, C]`` or ``[1, C]``)."""

    soil: SoilParameters  # each [1, C]
    stress: StressParameters  # each [1, C]
    weights: Tensor  # [N, C] root uptake fractions
    tp: Tensor  # [C] potential transpiration [m/day]
    ep: Tensor  # [C] potential evaporation [m/day]
    supply: Tensor  # [C] rain + irrigation [m/day]
    top_head: Tensor | None  # [C], NaN where the top is a flux boundary
    bottom_head: Tensor | None  # [C], NaN where the bottom drains freely
    band: tuple[Tensor, Tensor]  # [1, C] each: K and dK/dx at the saturation-band edge

    def map(self, fn: Callable[[Tensor], Tensor]) -> _Columns:
        """``fn`` applied to every tensor (``None`` entries stay ``None``)."""

        def f(t):
            return None if t is None else fn(t)

        return _Columns(
            SoilParameters(*[f(t) for t in self.soil]),
            StressParameters(*[f(t) for t in self.stress]),
            f(self.weights),
            f(self.tp),
            f(self.ep),
            f(self.supply),
            f(self.top_head),
            f(self.bottom_head),
            (f(self.band[0]), f(self.band[1])),
        )

    def take(self, idx: Tensor | None) -> _Columns:
        """The columns ``idx`` (all of them for ``None``)."""
        if idx is None:
            return self
        return self.map(lambda t: t[..., idx])

    def detach(self) -> _Columns:
        """Every tensor detached from the autograd graph."""
        return self.map(Tensor.detach)


class _StepRecord(NamedTuple):
    idx: Tensor | None
    dt: Tensor  # [c] days
    supply_share: Tensor  # [c] this step's rain+irrigation rate / the day's mean rate
    mode: Tensor  # [c] top boundary mode
    h_new: Tensor  # [N, c] converged heads (detached)


class RichardsSolver:
    """Advance batches of 1-D Richards columns by one day.

    Args:
        grid: the column grid (default: 21 nodes over 0.5 m).
        config: numerical settings.

    Examples:
        >>> from scmarl.field import Field
        >>> f = Field.lethbridge()
        >>> solver = RichardsSolver(f.grid)
        >>> day = DailyForcing(rain_mm=torch.tensor([0.0, 5.0, 0.0], dtype=torch.float64),
        ...                    irrigation_mm=10.0, et0_mm=5.0, kc=1.0)
        >>> out = solver.step(f.initial_heads(), f.soil_parameters(), f.stress_parameters(), day)
        >>> out.heads.shape, bool(out.balance.balance_error.abs().max() < 1e-8)
        (torch.Size([3, 21]), True)
    """

    def __init__(self, grid: Grid | None = None, config: SolverConfig | None = None):
        self.grid = grid or Grid()
        self.config = config or SolverConfig()
        compile_ = self.config.compile
        self._compiled_pointwise = torch.compile(pointwise_core, dynamic=True) if compile_ else None
        self._compiled_assembly = torch.compile(assembly_core, dynamic=True) if compile_ else None
        self._compiled_update = torch.compile(damped_update, dynamic=True) if compile_ else None

    # ------------------------------------------------------------------ public API
    def step(
        self,
        heads: Tensor,
        soil: SoilParameters,
        stress: StressParameters,
        forcing: DailyForcing,
        *,
        top_head: Tensor | float | None = None,
        bottom_head: Tensor | float | None = None,
        jacobian: bool | Tensor = False,
    ) -> DayResult:
        """Advance every column by one day.

        Args:
            heads: ``[*batch, n_nodes]`` heads at the start of the day [m].
            soil: per-column soil parameters, each broadcastable to ``[*batch]``.
            stress: per-column ρ(θ) parameters, each broadcastable to ``[*batch]``.
            forcing: the day's :class:`DailyForcing`.
            top_head: optional Dirichlet head at the surface [m] for the whole day (NaN entries
                keep the flux boundary); rain, irrigation and evaporation are then ignored there.
            bottom_head: optional Dirichlet head at the bottom [m] (NaN keeps free drainage).
            jacobian: also return the day's Jacobian ∂heads_end/∂heads (``DayResult.jacobian``,
                ``[*batch, N, N]``): ``True`` for every column or a boolean mask broadcastable to
                ``[*batch]`` (other columns get the identity). The compiled integrator
                propagates it step by step (implicit-function theorem, the step sequence held
                fixed); the torch backend differentiates the day with autograd. Both are the
                derivative of the same discrete map (tested to agree).

        Returns:
            :class:`DayResult` with the new heads and the water balance in mm.

        Raises:
            ValueError: bad shapes, dtypes, devices, non-finite or out-of-range inputs.
            RuntimeError: a column still fails after ``max_halvings`` halvings.

        Examples:
            >>> from scmarl.field import Field
            >>> f = Field.lethbridge()
            >>> out = RichardsSolver(f.grid).step(
            ...     f.initial_heads(), f.soil_parameters(), f.stress_parameters(),
            ...     DailyForcing(0.0, 10.0, 5.0, 1.0), jacobian=True)
            >>> out.jacobian.shape
            torch.Size([3, 21, 21])
        """
        batch, cols, flat_h, dtype = self._prepare(
            heads, soil, stress, forcing, top_head, bottom_head
        )
        jac_mask = self._jacobian_mask(jacobian, batch, flat_h.device)
        need_grad = torch.is_grad_enabled() and any(
            t is not None and t.requires_grad
            for t in (
                flat_h,
                *cols.soil,
                *cols.stress,
                cols.weights,
                cols.tp,
                cols.ep,
                cols.supply,
                cols.top_head,
                cols.bottom_head,
            )
        )
        jac = None
        with torch.no_grad():
            if uses_numba(self.config, flat_h.device):
                h_end, sums, substeps, solves, records, jac = self._integrate_numba(
                    flat_h.detach(), cols.detach(), dtype, keep=need_grad, jac_mask=jac_mask
                )
            else:
                h_end, sums, substeps, solves, records = self._integrate(
                    flat_h.detach(), cols.detach(), dtype, keep=need_grad
                )
        if need_grad:
            h_end, sums = self._reattach(flat_h, cols, records, dtype)
        n = self.grid.n_nodes
        if jac_mask is not None and jac is None:
            jac = self._autograd_jacobian(
                heads, soil, stress, forcing, top_head, bottom_head, jac_mask
            )
        if jac is not None:
            jac = jac.reshape(*batch, n, n)
        heads_out = h_end.transpose(0, 1).reshape(*batch, n)
        bal = WaterBalance(*[(s * MM_PER_M).reshape(batch) for s in sums])
        return DayResult(heads_out, bal, substeps.reshape(batch), solves.reshape(batch), jac)

    def step_days(
        self,
        heads: Tensor,
        soil: SoilParameters,
        stress: StressParameters,
        forcing: DailyForcing,
        start: Tensor | None = None,
    ) -> Tensor:
        """Advance every column over several days, each from its own first day.

        Column c starts from ``heads[c]`` at the start of day ``start[c]`` and runs days
        ``start[c]`` … D − 1 with each day's forcing. The result equals one :meth:`step` per
        day on the columns running that day; on the compiled CPU integrator the days run in one
        call (no Python between days: the oracle's season model, docs/oracle.md). Flux
        boundaries only (no Dirichlet heads); not differentiable.

        Args:
            heads: ``[C, N]`` heads at the start of each column's first day [m].
            soil: per-column soil parameters, each broadcastable to ``[C]``.
            stress: per-column ρ(θ) parameters, each broadcastable to ``[C]``.
            forcing: :class:`DailyForcing` whose fields broadcast to ``[D, C]`` (day first).
            start: ``[C]`` first day of each column (default 0), in ``[0, D]`` (D: it runs none).

        Returns:
            Heads ``[D, C, N]`` at the end of each day; NaN on the days before a column's start.

        Raises:
            ValueError: bad shapes or inputs (as :meth:`step`), or ``start`` outside [0, D].
            RuntimeError: a column fails to converge on some day.

        Examples:
            >>> from scmarl.field import Field
            >>> f = Field.lethbridge()
            >>> solver = RichardsSolver(f.grid, SolverConfig(steps_per_day=12))
            >>> rain = torch.tensor([[0.0], [20.0], [0.0]], dtype=torch.float64)  # [D, 1]
            >>> forcing = DailyForcing(rain, 0.0, 5.0, 1.0, 0.5, 1.0)
            >>> soil, stress = f.soil_parameters(), f.stress_parameters()
            >>> h = solver.step_days(f.initial_heads(), soil, stress, forcing,
            ...                      start=torch.tensor([0, 1, 3]))
            >>> h.shape, bool(h[0, 1].isnan().all()), bool(h[:, 2].isnan().all())
            (torch.Size([3, 3, 21]), True, True)
            >>> one = solver.step(f.initial_heads()[:1], soil.index(torch.tensor([0])),
            ...                   stress.index(torch.tensor([0])),
            ...                   DailyForcing(0.0, 0.0, 5.0, 1.0, 0.5, 1.0)).heads
            >>> bool(torch.equal(h[0, :1], one))
            True
        """
        if not isinstance(heads, Tensor) or heads.dim() != 2:
            raise ValueError("heads must be a torch.Tensor [C, n_nodes]")
        c = heads.shape[0]
        dtype, device = heads.dtype, heads.device
        given = [torch.as_tensor(v, dtype=dtype, device=device) for v in forcing]
        d_n = max([int(t.shape[0]) for t in given if t.dim() == 2] or [1])
        try:
            f = DailyForcing(*[t.expand(d_n, c) for t in given])
        except RuntimeError:
            shapes = [tuple(t.shape) for t in given]
            raise ValueError(
                f"forcing fields {shapes} do not broadcast to [D, C] = [{d_n}, {c}]"
            ) from None
        if start is None:
            start = torch.zeros(c, dtype=torch.int64, device=device)
        start = torch.as_tensor(start, device=device)
        if start.shape != (c,) or start.is_floating_point():
            raise ValueError(f"start must be an integer tensor [C] = [{c}]")
        if c and (int(start.min()) < 0 or int(start.max()) > d_n):
            raise ValueError(f"start must lie in [0, D] = [0, {d_n}]")
        # Every day's inputs are checked (and shaped) as one step of all C·D column-days.
        day0 = DailyForcing(*[t.reshape(-1) for t in f])
        flat = heads.unsqueeze(0).expand(d_n, *heads.shape).reshape(-1, heads.shape[-1])

        def rep(t) -> Tensor:  # per column, repeated for every day: [D·C], day-major
            return torch.as_tensor(t, dtype=dtype, device=device).expand(c).repeat(d_n)

        soil_dc = SoilParameters(*[rep(t) for t in soil])
        stress_dc = StressParameters(*[rep(t) for t in stress])
        _, cols, _, _ = self._prepare(flat, soil_dc, stress_dc, day0, None, None)
        if not uses_numba(self.config, device):  # one step per day (the reference)
            soil_c, stress_c = soil_dc.index(slice(0, c)), stress_dc.index(slice(0, c))
            out = torch.full((d_n, c, self.grid.n_nodes), math.nan, dtype=dtype, device=device)
            with torch.no_grad():
                h = heads.clone()
                for d in range(int(start.min()) if c else d_n, d_n):
                    run = (start <= d).nonzero().squeeze(1)
                    day = DailyForcing(*[t[d, run] for t in f])
                    h[run] = self.step(h[run], soil_c.index(run), stress_c.index(run), day).heads
                    out[d, run] = h[run]
            return out
        from scmarl.physics import column_integrator as ci

        soil_a, stress_a, band, vols, fcfg, icfg, acfg = self._numba_inputs(cols, dtype, c * d_n)

        def f64(t: Tensor) -> np.ndarray:  # [D·C] day-major → [D, C]
            return np.ascontiguousarray(t.detach().to(torch.float64).reshape(d_n, c).numpy())

        weights = cols.weights.to(torch.float64).T.reshape(d_n, c, -1).numpy()
        h_days, status, failed = ci.integrate_days(
            np.ascontiguousarray(heads.detach().to(torch.float64).numpy()),
            start.cpu().numpy().astype(np.int64),
            soil_a[:c],
            stress_a[:c],
            np.ascontiguousarray(weights),
            f64(cols.tp),
            f64(cols.ep),
            f64(cols.supply),
            band[:c],
            vols,
            self.grid.dz,
            fcfg,
            icfg,
            acfg,
            *self._numba_tables(soil_a[:c], False),
        )
        bad = np.flatnonzero(status != ci.STATUS_OK)
        if bad.size:
            raise RuntimeError(
                f"Richards solver: column(s) {bad[:5].tolist()} did not converge on day(s) "
                f"{failed[bad[:5]].tolist()} after {self.config.max_halvings} step halvings; "
                "check the soil parameters and the forcing"
            )
        return torch.from_numpy(h_days).to(dtype=dtype, device=device)

    @staticmethod
    def _jacobian_mask(jacobian: bool | Tensor, batch: torch.Size, device) -> Tensor | None:
        """The flat ``[C]`` boolean mask of the columns whose Jacobian is wanted (or None)."""
        if isinstance(jacobian, Tensor):
            if jacobian.dtype != torch.bool:
                raise ValueError(f"jacobian must be a bool or a boolean mask, got {jacobian.dtype}")
            try:
                mask = jacobian.to(device).expand(batch).reshape(-1)
            except RuntimeError:
                raise ValueError(
                    f"jacobian mask of shape {tuple(jacobian.shape)} does not broadcast to the "
                    f"batch shape {tuple(batch)}"
                ) from None
            return mask if bool(mask.any()) else None
        if not isinstance(jacobian, bool):
            raise ValueError(f"jacobian must be a bool or a boolean mask, got {jacobian!r}")
        if not jacobian:
            return None
        return torch.ones(math.prod(batch), dtype=torch.bool, device=device)

    def _autograd_jacobian(self, heads, soil, stress, forcing, top_head, bottom_head, mask):
        """∂heads_end/∂heads of the masked columns by autograd: every masked column is
        replicated N times, replica k carries row k, one backward pass gives all rows."""
        n = self.grid.n_nodes
        batch = heads.shape[:-1]
        flat = heads.detach().reshape(-1, n)
        c = flat.shape[0]
        idx = mask.nonzero().squeeze(1)
        k = idx.numel()

        def pick(v) -> Tensor | float:
            if not isinstance(v, Tensor):
                return v
            return v.detach().expand(batch).reshape(-1)[idx].repeat(n)

        def pick_opt(v):
            if v is None:
                return None
            if not isinstance(v, Tensor):
                return v
            return pick(v)

        x = flat[idx].unsqueeze(0).expand(n, k, n).clone().requires_grad_(True)
        sub_soil = SoilParameters(*[pick(v) for v in soil])
        sub_stress = StressParameters(*[pick(v) for v in stress])
        sub_forcing = DailyForcing(*[pick(v) for v in forcing])
        with torch.enable_grad():
            out = self.step(
                x.reshape(n * k, n),
                sub_soil,
                sub_stress,
                sub_forcing,
                top_head=pick_opt(top_head),
                bottom_head=pick_opt(bottom_head),
            )
            main = out.heads.reshape(n, k, n)
            (g,) = torch.autograd.grad(torch.diagonal(main, dim1=0, dim2=2).sum(), x)
        jac = torch.eye(n, dtype=heads.dtype, device=heads.device).expand(c, n, n).clone()
        jac[idx] = g.permute(1, 0, 2)
        return jac

    # ------------------------------------------------------------------ preparation
    def _prepare(self, heads, soil, stress, forcing, top_head, bottom_head):
        if not isinstance(heads, Tensor):
            raise ValueError("heads must be a torch.Tensor of shape [*batch, n_nodes]")
        n = self.grid.n_nodes
        if heads.dim() < 1 or heads.shape[-1] != n:
            raise ValueError(
                f"heads must have shape [*batch, {n}] (n_nodes of the grid); got "
                f"{tuple(heads.shape)}"
            )
        if not heads.is_floating_point():
            raise ValueError(f"heads must be a floating tensor, got {heads.dtype}")
        dtype, device = heads.dtype, heads.device
        batch = heads.shape[:-1]
        validate = self.config.validate

        def as_col(name: str, value) -> Tensor:
            if isinstance(value, Tensor):
                if value.dtype != dtype:
                    raise ValueError(f"{name} has dtype {value.dtype} but heads are {dtype}")
                if value.device != device:
                    raise ValueError(f"{name} is on {value.device} but heads are on {device}")
                t = value
            else:
                t = torch.as_tensor(value, dtype=dtype, device=device)
            # The common shapes without torch.broadcast_shapes (Python, ~0.1 ms a call: most of
            # a small batch's day when every input goes through it).
            if t.shape == batch:
                return t.reshape(-1)
            if t.dim() == 0:
                return t.expand(batch).reshape(-1)
            try:
                shape = torch.broadcast_shapes(t.shape, batch)
            except RuntimeError:
                shape = None
            if shape != batch:
                raise ValueError(
                    f"{name} has shape {tuple(t.shape)}, not broadcastable to the batch shape "
                    f"{tuple(batch)}"
                )
            return t.expand(batch).reshape(-1)

        if validate and not bool(torch.isfinite(heads).all()):
            raise ValueError("heads contain NaN or inf")
        f = {k: as_col(k, getattr(forcing, k)) for k in DailyForcing._fields}
        if validate:
            for k in ("rain_mm", "irrigation_mm", "et0_mm", "kc"):
                t = f[k]
                if not bool(torch.isfinite(t).all()):
                    raise ValueError(f"forcing {k} contains NaN or inf")
                if bool((t < 0).any()):
                    raise ValueError(f"forcing {k} must be >= 0; got min {float(t.min())}")
            check_root_depth(f["root_depth"], self.grid.depth)
            fc = f["canopy_fraction"]
            if not bool(torch.isfinite(fc).all()) or bool(((fc < 0) | (fc > 1)).any()):
                raise ValueError("forcing canopy_fraction must lie in [0, 1]")
        soil_c = SoilParameters(*[as_col(f"soil.{k}", v) for k, v in soil._asdict().items()])
        stress_c = StressParameters(
            *[as_col(f"stress.{k}", v) for k, v in stress._asdict().items()]
        )
        if validate:
            soil_c.validate()
            stress_c.validate()
        to_m = 1.0 / MM_PER_M
        et_c = f["kc"] * f["et0_mm"] * to_m
        depths = self.grid.depths_tensor(dtype, device)
        volumes = self.grid.volumes_tensor(dtype, device)
        weights = root_uptake_weights(depths, volumes, f["root_depth"]).transpose(0, 1)

        def dirichlet(name, value):
            if value is None:
                return None
            t = as_col(name, value)
            if validate and bool((torch.isinf(t)).any()):
                raise ValueError(f"{name} must be finite (NaN selects the default boundary)")
            return t

        cols = _Columns(
            soil=SoilParameters(*[t.unsqueeze(0) for t in soil_c]),
            stress=StressParameters(*[t.unsqueeze(0) for t in stress_c]),
            weights=weights,
            tp=f["canopy_fraction"] * et_c,
            ep=(1.0 - f["canopy_fraction"]) * et_c,
            supply=(f["rain_mm"] + f["irrigation_mm"]) * to_m,
            top_head=dirichlet("top_head", top_head),
            bottom_head=dirichlet("bottom_head", bottom_head),
            band=saturation_band(*(t.unsqueeze(0) for t in (soil_c.ks, soil_c.n, soil_c.l))),
        )
        flat_h = heads.reshape(-1, n).transpose(0, 1)
        return batch, cols, flat_h, dtype

    # ------------------------------------------------------------------ time loop
    def _integrate(self, h0: Tensor, cols: _Columns, dtype, keep: bool):
        """Torch time loop over all columns, fixed or adaptive (``config.time_stepping``).

        Every pass tries one step on every column that has not reached the end of the day,
        each column with its own step. Time runs in integer ticks, :data:`_TICKS` per nominal
        step; a column's step is ``_TICKS >> level`` for level ≥ 0 (halvings after Newton
        failures) and ``_TICKS << −level`` for level < 0 (adaptive doublings). The decisions are
        those of the compiled integrator (:mod:`scmarl.physics.column_integrator`).
        """
        cfg = self.config
        adaptive = cfg.time_stepping == "adaptive"
        spd = cfg.steps_per_day
        n, c = h0.shape
        device = h0.device
        int_zeros = torch.zeros(c, dtype=torch.int64, device=device)
        t, level, mode, substeps, solves = (int_zeros.clone() for _ in range(5))
        h = h0.clone()
        soil = cols.soil
        se = effective_saturation(h, soil.alpha, soil.n)
        theta = soil.theta_r + (soil.theta_s - soil.theta_r) * se
        # dh/dt of each column's last two accepted steps, their lengths and how many of them
        # are valid: Newton's first iterate extrapolates them (quadratic after two steps).
        rate, rate0 = torch.zeros_like(h), torch.zeros_like(h)
        dt1, dt0 = (torch.ones(c, dtype=dtype, device=device) for _ in range(2))
        n_rates = int_zeros.clone()
        sums = [torch.zeros(c, dtype=dtype, device=device) for _ in WaterBalance._fields]
        records: list[_StepRecord] = []
        input_end = cfg.input_hours / 24.0
        end = spd * _TICKS
        day_per_tick = 1.0 / (spd * _TICKS)
        # Large steps stop at the nominal grid points around the end of the input window.
        w_lo = math.floor(input_end * spd + 1e-9) * _TICKS
        w_hi = math.ceil(input_end * spd - 1e-9) * _TICKS
        if adaptive:
            rate_theta = self._explicit_rate(h, theta, cols, cols.supply / input_end - cols.ep)
        while True:
            active = t < end
            n_active = int(active.sum())
            if n_active == 0:
                break
            idx = None if n_active == c else active.nonzero().squeeze(1)

            def sel(x, idx=idx):
                return x if idx is None else x[..., idx]

            lvl, t0 = sel(level), sel(t)
            ccols = cols.take(idx)
            if adaptive and ADAPTIVE_FEEDBACK_LIMIT > 0 and bool((lvl < 0).any()):
                # A long step may not let the uptake feedback grow by more than the limit.
                lam = self._uptake_feedback_rate(sel(theta), ccols)
                for _ in range(cfg.max_doublings):
                    long_dt = (_TICKS * torch.pow(2, (-lvl).clamp(min=0))).to(dtype) * day_per_tick
                    lvl = torch.where(
                        (lvl < 0) & (long_dt * lam > ADAPTIVE_FEEDBACK_LIMIT), lvl + 1, lvl
                    )
            dt_ticks = torch.where(
                lvl >= 0,
                torch.div(_TICKS, torch.pow(2, lvl.clamp(min=0)), rounding_mode="floor"),
                _TICKS * torch.pow(2, (-lvl).clamp(min=0)),
            )
            clipped = torch.zeros_like(active[: len(t0)])
            if adaptive:
                stop = torch.where(t0 < w_lo, w_lo, torch.where(t0 < w_hi, w_hi, end))
                clipped = (lvl < 0) & (t0 + dt_ticks > stop)
                dt_ticks = torch.where(clipped, stop - t0, dt_ticks)
            t_start = t0.to(dtype) * day_per_tick
            dt = dt_ticks.to(dtype) * day_per_tick
            overlap = torch.clamp(torch.clamp(t_start + dt, max=input_end) - t_start, min=0.0)
            supply_share = overlap / (dt * input_end)
            supply_rate = ccols.supply * supply_share
            h_old, theta_old, se_old = sel(h), sel(theta), sel(se)
            r1, d1 = sel(rate), sel(dt1)
            curv_w = torch.where(
                sel(n_rates) >= 2, dt * 0.5 * (d1 + dt) / (0.5 * (d1 + sel(dt0))), 0.0
            )
            guess = h_old + r1 * dt + curv_w * (r1 - sel(rate0))
            h_new, ok, new_mode, ev, step_sums, n_solves = self._solve_step(
                h_old, theta_old, se_old, guess, dt, supply_rate, sel(mode), ccols, dtype
            )
            # Newton failures halve the step (below the nominal one if need be).
            lvl_next = torch.where(ok, lvl, lvl + 1)
            if bool((lvl_next > cfg.max_halvings).any()):
                bad = (lvl_next > cfg.max_halvings).nonzero().squeeze(1)
                self._raise_failure(bad, idx, h_old, f"{cfg.max_halvings} step halvings")
            accept = ok
            if adaptive:
                err = 0.5 * (ev.theta - theta_old - dt * sel(rate_theta)).abs().amax(0)
                # A step longer than the nominal one that is too inaccurate is redone at half.
                redo = ok & (lvl < 0) & (err > cfg.error_tol)
                lvl_next = torch.where(redo, lvl + 1, lvl_next)
                accept = ok & ~redo
            t_next = torch.where(accept, t0 + dt_ticks, t0)
            # Below the nominal step: step back up when the next, doubled step stays aligned.
            can_grow = accept & (lvl_next > 0) & (t_next % (2 * dt_ticks) == 0)
            lvl_next = torch.where(can_grow, lvl_next - 1, lvl_next)
            if adaptive:
                free = accept & (lvl <= 0) & ~clipped
                easy = n_solves < ADAPTIVE_ITER_HIGH
                grow = (
                    free
                    & (err <= ADAPTIVE_GROW_BELOW * cfg.error_tol)
                    & easy
                    & (lvl > -cfg.max_doublings)
                    & (t_next % _TICKS == 0)
                )
                shrink = (
                    free
                    & ~grow
                    & (lvl < 0)
                    & ((err > ADAPTIVE_SHRINK_ABOVE * cfg.error_tol) | ~easy)
                )
                lvl_next = lvl_next - grow.long() + shrink.long()
            acc2 = accept.unsqueeze(0)
            # Failed steps restart their Newton guess from h_old; redone ones keep the rates.
            new_rate = torch.where(acc2, (h_new - h_old) / dt, torch.zeros_like(h_old))
            new_rate = torch.where((ok & ~accept).unsqueeze(0), r1, new_rate)
            new_n = torch.where(accept, (sel(n_rates) + 1).clamp(max=2), sel(n_rates))
            new_n = torch.where(ok, new_n, 0)

            def put(full, part, idx=idx):
                if idx is None:
                    return part
                full[..., idx] = part
                return full

            h = put(h, torch.where(acc2, h_new, h_old))
            theta = put(theta, torch.where(acc2, ev.theta, theta_old))
            se = put(se, torch.where(acc2, ev.se, se_old))
            rate0 = put(rate0, torch.where(acc2, r1, sel(rate0)))
            rate = put(rate, new_rate)
            n_rates = put(n_rates, new_n)
            dt0 = put(dt0, torch.where(accept, d1, sel(dt0)))
            dt1 = put(dt1, torch.where(accept, dt, d1))
            t = put(t, t_next)
            level = put(level, lvl_next)
            mode = put(mode, torch.where(accept, new_mode, sel(mode)))
            substeps = put(substeps, sel(substeps) + accept.long())
            solves = put(solves, sel(solves) + n_solves)
            sums = [
                put(s, sel(s) + torch.where(accept, v, torch.zeros_like(v)))
                for s, v in zip(sums, step_sums, strict=True)
            ]
            if adaptive:
                new_rt = torch.where(acc2, (ev.theta - theta_old) / dt, sel(rate_theta))
                crossed = accept & (t_start < input_end) & (t_start + dt >= input_end)
                crossed = crossed & (t_start + dt < 1.0)
                if bool(crossed.any()):
                    # The forcing changes at the end of the input window: restart the predictor.
                    cidx = crossed.nonzero().squeeze(1)
                    sub = ccols.take(cidx)
                    new_rt[:, cidx] = self._explicit_rate(
                        h_new[:, cidx], ev.theta[:, cidx], sub, -sub.ep
                    )
                rate_theta = put(rate_theta, new_rt)
            if keep and bool(accept.any()):
                okidx = accept.nonzero().squeeze(1)
                gidx = okidx if idx is None else idx[okidx]
                all_cols = idx is None and len(okidx) == c
                records.append(
                    _StepRecord(
                        None if all_cols else gidx,
                        dt[okidx],
                        supply_share[okidx],
                        new_mode[okidx],
                        h_new[:, okidx],
                    )
                )
        return h, sums, substeps, solves, records

    def _raise_failure(self, bad: Tensor, idx: Tensor | None, h_old: Tensor, what: str):
        cols_bad = bad if idx is None else idx[bad]
        raise RuntimeError(
            f"Richards solver: column(s) {cols_bad[:5].tolist()} did not converge after "
            f"{what} (heads at the failing step "
            f"{[round(v, 6) for v in h_old[:, bad[0]].tolist()]}); check the soil "
            "parameters and the forcing"
        )

    def _uptake_feedback_rate(self, theta: Tensor, cols: _Columns) -> Tensor:
        """Growth rate λ [1/day] of the root-uptake feedback per column (``[c]``): the largest
        Tp·w_j/(V_j·(θ_an − ν_hi)) over the nodes on the wet ramp of ρ(θ), where a drier node
        takes up more (:data:`~scmarl.settings.solver.ADAPTIVE_FEEDBACK_LIMIT`)."""
        st = cols.stress
        inv_vol = 1.0 / self.grid.volumes_tensor(theta.dtype, theta.device).unsqueeze(1)
        wet = (theta > st.nu_hi) & (theta < st.theta_an)
        rate = cols.tp * cols.weights * inv_vol / (st.theta_an - st.nu_hi)
        return torch.where(wet, rate, torch.zeros_like(rate)).amax(0)

    def _explicit_rate(self, h: Tensor, theta: Tensor, cols: _Columns, q_pot: Tensor) -> Tensor:
        """dθ/dt [1/day] of the semi-discrete equations at ``h`` with a flux top boundary
        carrying ``q_pot`` (zero on Dirichlet nodes): the adaptive error predictor."""
        c = h.shape[1]
        mode = torch.zeros(c, dtype=torch.int64, device=h.device)
        one = torch.ones(c, dtype=h.dtype, device=h.device)
        ev = self._evaluate(h, h, theta, torch.zeros_like(h), one, q_pot, mode, cols, False)
        vol = self.grid.volumes_tensor(h.dtype, h.device).unsqueeze(1)
        rate = -ev.res / vol
        top_h, bot_h = self._dirichlet_values(mode, cols)
        rate[0] = torch.where(torch.isnan(top_h), rate[0], 0.0)
        rate[-1] = torch.where(torch.isnan(bot_h), rate[-1], 0.0)
        return rate

    def _numba_inputs(self, cols: _Columns, dtype, c: int) -> tuple[np.ndarray, ...]:
        """The compiled integrator's per-column parameters and settings arrays: soil [C, 7],
        stress [C, 4], band [C, 2], volumes [2, N] and the float, int and adaptive settings."""
        from scmarl.physics.hydraulics import K_SATURATION_BAND

        cfg = self.config

        def flat(t: Tensor) -> np.ndarray:
            return t.detach().to(torch.float64).reshape(-1).expand(c).numpy()

        soil = np.ascontiguousarray(np.stack([flat(t) for t in cols.soil], 1))
        stress = np.ascontiguousarray(np.stack([flat(t) for t in cols.stress], 1))
        band = np.ascontiguousarray(np.stack([flat(t) for t in cols.band], 1))
        vol = self.grid.volumes_tensor(torch.float64).numpy()
        vols = np.ascontiguousarray(np.stack([vol, 1.0 / vol]))
        tol = cfg.newton_tol or (
            NEWTON_TOL_FLOAT64 if dtype == torch.float64 else NEWTON_TOL_FLOAT32
        )
        lo, hi = HEAD_ITERATE_BOUNDS
        fcfg = np.array(
            [
                tol,
                cfg.h_crit,
                cfg.max_newton_iter,
                NEWTON_STEP_ABS,
                NEWTON_STEP_REL,
                NEWTON_PREDICT_FACTOR,
                DAMPING_FLOOR,
                lo,
                hi,
                K_SATURATION_BAND,
                cfg.input_hours / 24.0,
            ]
        )
        icfg = np.array(
            [
                int(cfg.time_stepping == "adaptive"),
                cfg.steps_per_day,
                cfg.max_halvings,
                cfg.max_bc_switches,
                _TICKS,
                cfg.max_doublings,
                ADAPTIVE_ITER_HIGH,
            ],
            dtype=np.int64,
        )
        acfg = np.array(
            [cfg.error_tol, ADAPTIVE_GROW_BELOW, ADAPTIVE_SHRINK_ABOVE, ADAPTIVE_FEEDBACK_LIMIT]
        )
        return soil, stress, band, vols, fcfg, icfg, acfg

    def _numba_tables(
        self, soil: np.ndarray, keep: bool
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The compiled integrator's hydraulic tables for the soil rows ``soil`` [C, 7]: the
        cached tables with ``hydraulics="tabulated"``, except where the step is replayed in
        torch for autograd (``keep``), whose closed forms the replay must match."""
        from scmarl.physics.hydraulic_tables import SHARED_TABLES, no_tables

        if self.config.hydraulics == "tabulated" and not keep:
            return SHARED_TABLES.for_columns(soil)
        return no_tables(soil.shape[0])

    def _integrate_numba(
        self, h0: Tensor, cols: _Columns, dtype, keep: bool, jac_mask: Tensor | None = None
    ):
        """The compiled CPU integrator (:mod:`scmarl.physics.column_integrator`)."""
        from scmarl.physics import column_integrator as ci

        cfg = self.config
        n, c = h0.shape

        def arr(t: Tensor | None, fill: float = math.nan):
            if t is None:
                return np.full(c, fill)
            return t.detach().to(torch.float64).reshape(-1).expand(c).numpy()

        soil, stress, band, vols, fcfg, icfg, acfg = self._numba_inputs(cols, dtype, c)
        weights = np.ascontiguousarray(cols.weights.to(torch.float64).T.numpy())
        h_in = np.ascontiguousarray(h0.to(torch.float64).T.numpy())
        cap = RECORD_CAPACITY if keep else 0
        tables = self._numba_tables(soil, keep)
        flags = (
            np.zeros(c, dtype=np.int64)
            if jac_mask is None
            else jac_mask.cpu().numpy().astype(np.int64)
        )
        integrate = ci.integrate_day
        if cfg.threads > 1 and c >= PARALLEL_MIN_COLUMNS:
            import numba

            numba.set_num_threads(min(cfg.threads, numba.config.NUMBA_NUM_THREADS))
            integrate = ci.integrate_day_parallel
        while True:
            out = integrate(
                h_in,
                soil,
                stress,
                weights,
                arr(cols.tp),
                arr(cols.ep),
                arr(cols.supply),
                arr(cols.top_head),
                arr(cols.bottom_head),
                band,
                vols,
                self.grid.dz,
                fcfg,
                icfg,
                acfg,
                cap,
                flags,
                *tables,
            )
            status = out[4]
            if keep and (status == ci.STATUS_RECORDS_FULL).any():
                cap *= 4
                continue
            break
        h_end, sums, substeps, solves, status, n_rec, rec_dt, rec_share, rec_mode, rec_h, jac = out
        bad = np.flatnonzero(status != ci.STATUS_OK)
        if bad.size:
            what = f"{cfg.max_halvings} step halvings"
            self._raise_failure(torch.from_numpy(bad), None, torch.from_numpy(h_end.T.copy()), what)
        to = dict(dtype=dtype, device=h0.device)
        h_t = torch.from_numpy(h_end.T.copy()).to(**to)
        sums_t = [torch.from_numpy(sums[i].copy()).to(**to) for i in range(7)]
        records: list[_StepRecord] = []
        if keep:
            n_rec_t = torch.from_numpy(n_rec)
            for k in range(int(n_rec.max(initial=0))):
                has = n_rec_t > k
                idx = None if bool(has.all()) else has.nonzero().squeeze(1)
                pick = slice(None) if idx is None else idx.numpy()
                records.append(
                    _StepRecord(
                        idx,
                        torch.from_numpy(rec_dt[pick, k].copy()).to(**to),
                        torch.from_numpy(rec_share[pick, k].copy()).to(**to),
                        torch.from_numpy(rec_mode[pick, k].copy()),
                        torch.from_numpy(rec_h[pick, k].T.copy()).to(**to),
                    )
                )
        jac_t = None if jac_mask is None else torch.from_numpy(jac).to(**to)
        return h_t, sums_t, torch.from_numpy(substeps), torch.from_numpy(solves), records, jac_t

    def _solve_step(self, h_old, theta_old, se_old, guess, dt, supply_rate, mode, cols, dtype):
        """One implicit step with top-boundary switching.

        Returns (h, ok, mode, evaluation at h, fluxes in WaterBalance order, linear solves).
        """
        cfg = self.config
        c = h_old.shape[1]
        ss_coef = cols.soil.ss * se_old
        q_pot = supply_rate - cols.ep
        fixed_top = (
            torch.zeros(c, dtype=torch.bool, device=h_old.device)
            if cols.top_head is None
            else ~torch.isnan(cols.top_head)
        )
        mode = torch.where(fixed_top, torch.full_like(mode, _FLUX), mode)
        free = ~fixed_top
        # Flux-mode columns may switch to a head boundary inside the Newton iteration (the
        # iterate saturating or drying the surface); once switched back to flux within this
        # step they may not, so the switching cannot cycle. Only the columns whose converged
        # solution asks for another boundary are solved again (from h_old).
        auto = free.clone()
        h, conv, mode, ev, solves = self._newton(
            h_old, theta_old, ss_coef, guess, dt, q_pot, mode, auto, cols, dtype
        )
        for attempt in range(cfg.max_bc_switches):
            q_top = self._implied_top_flux(h, h_old, theta_old, ss_coef, dt, ev)
            h0 = h[0]
            new_mode = _switched_top_mode(
                mode, free, h0, q_top, q_pot, supply_rate, cols.ep > 0, cfg.h_crit
            )
            # Only a converged solution may decide a switch; a failed one halves the step.
            new_mode = torch.where(conv, new_mode, mode)
            retry = conv & (new_mode != mode)
            ok = conv & ~retry
            if attempt == cfg.max_bc_switches - 1 or not bool(retry.any()):
                break
            auto = auto & ~(retry & (new_mode == _FLUX))
            mode = new_mode
            r = retry.nonzero().squeeze(1)
            h_r, conv_r, mode_r, ev_r, solves_r = self._newton(
                h_old[:, r],
                theta_old[:, r],
                ss_coef[:, r],
                h_old[:, r],
                dt[r],
                q_pot[r],
                mode[r],
                auto[r],
                cols.take(r),
                dtype,
            )
            h, conv, mode = h.clone(), conv.clone(), mode.clone()
            h[:, r], conv[r], mode[r] = h_r, conv_r, mode_r
            solves = solves.index_add(0, r, solves_r)
            parts = {}
            for name in ("theta", "se", "k", "uptake"):
                full = getattr(ev, name).clone()
                full[:, r] = getattr(ev_r, name)
                parts[name] = full
            ev = ev._replace(**parts)
        lo, hi = HEAD_ITERATE_BOUNDS
        ok = ok & torch.isfinite(h).all(0) & (h > lo).all(0) & (h < hi).all(0)
        sums = self._step_fluxes(h, h_old, theta_old, ss_coef, dt, supply_rate, mode, cols, ev)
        return h, ok, mode, ev, sums, solves

    # ------------------------------------------------------------------ residual & Newton
    def _evaluate(
        self, h, h_old, theta_old, ss_coef, dt, q_pot, mode, cols: _Columns, jacobian: bool
    ) -> _Evaluation:
        """Residual (and Jacobian) at ``h`` plus the constitutive values needed for fluxes."""
        top_h, bot_h = self._dirichlet_values(mode, cols)
        vol = self.grid.volumes_tensor(h.dtype, h.device).unsqueeze(1)
        fast = self.config.compile
        pointwise = self._compiled_pointwise if fast else pointwise_core
        assembly = self._compiled_assembly if fast else assembly_core
        se, k, dth, dk, theta, uptake, duptake = pointwise(
            h, tuple(cols.soil), tuple(cols.stress), cols.band, cols.tp, cols.weights, jacobian
        )
        no_evap = mode == _NO_EVAPORATION
        out = assembly(
            h,
            h_old,
            theta_old,
            ss_coef,
            dt,
            torch.where(no_evap, q_pot + cols.ep, q_pot),
            (mode == _FLUX) | no_evap,
            top_h,
            bot_h,
            vol,
            self.grid.dz,
            k,
            dth,
            dk,
            theta,
            uptake,
            duptake,
            jacobian,
        )
        if jacobian:
            res, lower, diag, upper, res_max, res_norm = out
            return _Evaluation(res, lower, diag, upper, theta, se, k, uptake, res_max, res_norm)
        return _Evaluation(out[0], None, None, None, theta, se, k, uptake, None, None)

    def _dirichlet_values(self, mode, cols: _Columns):
        """Per-column Dirichlet heads at the top and bottom (NaN where there is none)."""
        nan = torch.full(mode.shape, math.nan, dtype=cols.tp.dtype, device=cols.tp.device)
        top = torch.where(mode == _SATURATED, torch.zeros_like(nan), nan)
        top = torch.where(mode == _DRY, torch.full_like(nan, self.config.h_crit), top)
        if cols.top_head is not None:
            top = torch.where(torch.isnan(cols.top_head), top, cols.top_head)
        bot = nan if cols.bottom_head is None else cols.bottom_head
        return top, bot

    def _newton(self, h_old, theta_old, ss_coef, guess, dt, q_pot, mode, auto, cols, dtype):
        """Damped Newton iteration; returns (h, converged, mode, evaluation at h, solves)."""
        cfg = self.config
        tol = cfg.newton_tol or (
            NEWTON_TOL_FLOAT64 if dtype == torch.float64 else NEWTON_TOL_FLOAT32
        )
        h = self._impose_dirichlet(guess, mode, cols)
        c = h.shape[1]
        conv = torch.zeros(c, dtype=torch.bool, device=h.device)
        # A trial point whose residual norm did not decrease is pulled back halfway towards the
        # last accepted point (per column); together with a trust region on the head change this
        # keeps Newton from cycling or overshooting (infiltration into dry soil, saturation).
        h_acc = h
        dh_acc = torch.zeros_like(h)
        norm_acc = torch.full((c,), math.inf, dtype=dtype, device=h.device)
        lam = torch.ones(c, dtype=dtype, device=h.device)
        ev = None
        update = self._compiled_update if cfg.compile else damped_update
        vol = self.grid.volumes_tensor(dtype, h.device).unsqueeze(1)
        res_max = None
        solves = torch.zeros(c, dtype=torch.int64, device=h.device)
        for _ in range(cfg.max_newton_iter):
            if res_max is not None and bool((res_max <= NEWTON_PREDICT_FACTOR * tol**0.5).all()):
                # Quadratic convergence: the next residual is almost surely below tol, so check
                # it first without assembling the Jacobian.
                check = self._evaluate(h, h_old, theta_old, ss_coef, dt, q_pot, mode, cols, False)
                conv = (check.res.abs() * dt / vol).amax(0) <= tol
                if bool(conv.all()):
                    ev = check
                    break
            ev = self._evaluate(h, h_old, theta_old, ss_coef, dt, q_pot, mode, cols, True)
            res_max = ev.res_max
            conv = res_max <= tol
            if bool(conv.all()):
                break
            dh = tridiagonal_solve(ev.lower, ev.diag, ev.upper, ev.res)
            solves = solves + (~conv).long()
            h, h_acc, dh_acc, norm_acc, lam = update(
                h, dh, h_acc, dh_acc, ev.res_norm, norm_acc, lam, conv
            )
            flux = auto & ~conv & (mode == _FLUX)
            to_sat = flux & (h[0] > 0)
            to_dry = flux & (h[0] < cfg.h_crit) & (cols.ep > 0)
            if bool((to_sat | to_dry).any()):
                mode = torch.where(to_sat, _SATURATED, torch.where(to_dry, _DRY, mode))
                h = self._impose_dirichlet(h, mode, cols)
                norm_acc = torch.where(to_sat | to_dry, math.inf, norm_acc)
        conv = conv & torch.isfinite(h).all(0)
        return h, conv, mode, ev, solves

    def _impose_dirichlet(self, h, mode, cols):
        top_h, bot_h = self._dirichlet_values(mode, cols)
        return torch.cat(
            [
                torch.where(torch.isnan(top_h), h[0], top_h)[None],
                h[1:-1],
                torch.where(torch.isnan(bot_h), h[-1], bot_h)[None],
            ],
            0,
        )

    def _implied_top_flux(self, h, h_old, theta_old, ss_coef, dt, ev: _Evaluation):
        """Downward flux through the surface that closes node 0's balance [m/day]."""
        dz = self.grid.dz
        st0 = 0.5 * dz * (ev.theta[0] - theta_old[0] + ss_coef[0] * (h[0] - h_old[0])) / dt
        q01 = 0.5 * (ev.k[0] + ev.k[1]) * (1.0 - (h[1] - h[0]) / dz)
        return st0 + ev.uptake[0] + q01

    def _step_fluxes(self, h, h_old, theta_old, ss_coef, dt, supply_rate, mode, cols, ev):
        """Integrated fluxes of one step [m], in :class:`WaterBalance` order."""
        dz = self.grid.dz
        vol = self.grid.volumes_tensor(h.dtype, h.device).unsqueeze(1)
        storage_nodes = vol * (ev.theta - theta_old + ss_coef * (h - h_old))
        storage = storage_nodes.sum(0)
        transp = ev.uptake.sum(0) * dt
        q_top = self._implied_top_flux(h, h_old, theta_old, ss_coef, dt, ev)
        fixed = (
            torch.zeros_like(mode, dtype=torch.bool)
            if cols.top_head is None
            else ~torch.isnan(cols.top_head)
        )
        zero = torch.zeros_like(q_top)
        sat, dry = (mode == _SATURATED) & ~fixed, (mode == _DRY) & ~fixed
        no_evap = (mode == _NO_EVAPORATION) & ~fixed
        infil = torch.where(fixed, q_top, torch.where(sat, q_top + cols.ep, supply_rate))
        evap = torch.where(fixed | no_evap, zero, torch.where(dry, supply_rate - q_top, cols.ep))
        runoff = torch.where(sat, supply_rate - infil, zero)
        drain = ev.k[-1]
        if cols.bottom_head is not None:
            # Flux leaving through a fixed-head bottom closes the last node's balance.
            q_in = 0.5 * (ev.k[-2] + ev.k[-1]) * (1.0 - (h[-1] - h[-2]) / dz)
            q_out = q_in - storage_nodes[-1] / dt - ev.uptake[-1]
            drain = torch.where(torch.isnan(cols.bottom_head), drain, q_out)
        infil, evap, runoff, drain = (x * dt for x in (infil, evap, runoff, drain))
        error = infil - evap - transp - drain - storage
        return [infil, runoff, evap, transp, drain, storage, error]

    # ------------------------------------------------------------------ autograd
    def _reattach(self, flat_h: Tensor, cols: _Columns, records: list[_StepRecord], dtype):
        """Replay the recorded steps with one IFT correction each, building the autograd graph."""
        h = flat_h
        c = h.shape[1]
        sums = [torch.zeros(c, dtype=dtype, device=h.device) for _ in WaterBalance._fields]
        for rec in records:
            sub = cols.take(rec.idx)
            h_old = h if rec.idx is None else h[:, rec.idx]
            soil = sub.soil
            se_old = effective_saturation(h_old, soil.alpha, soil.n)
            theta_old = soil.theta_r + (soil.theta_s - soil.theta_r) * se_old
            ss_coef = soil.ss * se_old
            supply_rate = sub.supply * rec.supply_share
            q_pot = supply_rate - sub.ep
            h_star = rec.h_new
            res = self._evaluate(
                h_star, h_old, theta_old, ss_coef, rec.dt, q_pot, rec.mode, sub, False
            ).res
            with torch.no_grad():
                jac = self._evaluate(
                    h_star,
                    h_old.detach(),
                    theta_old.detach(),
                    ss_coef.detach(),
                    rec.dt,
                    q_pot.detach(),
                    rec.mode,
                    sub.detach(),
                    True,
                )
            h_new = h_star - tridiagonal_solve(jac.lower, jac.diag, jac.upper, res)
            ev = self._evaluate(
                h_new, h_old, theta_old, ss_coef, rec.dt, q_pot, rec.mode, sub, False
            )
            step = self._step_fluxes(
                h_new, h_old, theta_old, ss_coef, rec.dt, supply_rate, rec.mode, sub, ev
            )
            if rec.idx is None:
                h = h_new
                sums = [s + v for s, v in zip(sums, step, strict=True)]
            else:
                h = h.index_copy(1, rec.idx, h_new)
                sums = [s.index_add(0, rec.idx, v) for s, v in zip(sums, step, strict=True)]
        return h, sums


class _Evaluation(NamedTuple):
    res: Tensor
    lower: Tensor | None
    diag: Tensor | None
    upper: Tensor | None
    theta: Tensor
    se: Tensor
    k: Tensor
    uptake: Tensor
    res_max: Tensor | None  # [c] max over nodes of |F|·dt/V (water content per step)
    res_norm: Tensor | None  # [c] Euclidean norm of |F|·dt/V over nodes


def _switched_top_mode(mode, free, h0, q_top, q_pot, supply_rate, evaporates, h_crit):
    """The top-boundary mode a converged step asks for (the same rules in the compiled
    integrator): the flux boundary saturates (h0 > 0) or, while there is evaporation, dries
    below h_crit; h = 0 reverts when the soil takes more than the supply, h = h_crit when it
    would need more than the potential evaporation (back to the flux) or less than none (the
    supply alone); the supply-alone boundary returns to the flux once the surface is wetter
    than h_crit and saturates like the flux one."""
    flux_like = (mode == _FLUX) | (mode == _NO_EVAPORATION)
    new = mode
    new = torch.where(free & flux_like & (h0 > 0), _SATURATED, new)
    new = torch.where(free & (mode == _FLUX) & (h0 < h_crit) & evaporates, _DRY, new)
    new = torch.where(free & (mode == _SATURATED) & (q_top > q_pot), _FLUX, new)
    new = torch.where(free & (mode == _DRY) & (q_top < q_pot), _FLUX, new)
    new = torch.where(free & (mode == _DRY) & (q_top > supply_rate), _NO_EVAPORATION, new)
    back = free & (mode == _NO_EVAPORATION) & (h0 <= 0) & (h0 > h_crit) & evaporates
    return torch.where(back, _FLUX, new)


class ColumnGroup(NamedTuple):
    """A group of columns for :func:`step_column_groups`: heads ``[m, N]``, per-column (or
    scalar) soil, stress and forcing values, and whether its Jacobian is wanted."""

    heads: Tensor
    soil: SoilParameters
    stress: StressParameters
    forcing: DailyForcing
    jacobian: bool = False


def step_column_groups(solver: RichardsSolver, groups: Sequence[ColumnGroup]) -> list[DayResult]:
    """Advance several groups of columns (e.g. many seasons' estimates and actual fields) in
    ONE solver call; returns one :class:`DayResult` per group.

    Every value of a group is a scalar or has one entry per column of that group; columns are
    independent, so each result equals the group stepped alone.

    Examples:
        >>> from scmarl.field import Field
        >>> f = Field.lethbridge()
        >>> g = ColumnGroup(f.initial_heads(), f.soil_parameters(), f.stress_parameters(),
        ...                 DailyForcing(0.0, 10.0, 5.0, 1.0), jacobian=True)
        >>> a, b = step_column_groups(RichardsSolver(f.grid), [g, g._replace(jacobian=False)])
        >>> bool(torch.equal(a.heads, b.heads)), a.jacobian.shape, b.jacobian
        (True, torch.Size([3, 21, 21]), None)
    """
    if not groups:
        return []
    sizes = [int(g.heads.shape[0]) for g in groups]
    ref = groups[0].heads
    dtype, device = ref.dtype, ref.device

    def column_values(value, m: int) -> Tensor:
        t = torch.as_tensor(value, dtype=dtype, device=device)
        if t.dim() > 1 or (t.dim() == 1 and t.shape[0] not in (1, m)):
            raise ValueError(
                f"a per-column value must be a scalar or have shape [{m}]; got {t.shape}"
            )
        return t.expand(m)

    def cat(fields: Sequence, cls):
        return cls(
            *[
                torch.cat([column_values(v, m) for v, m in zip(vals, sizes, strict=True)])
                for vals in zip(*fields, strict=True)
            ]
        )

    heads = torch.cat([g.heads for g in groups])
    soil = cat([g.soil for g in groups], SoilParameters)
    stress = cat([g.stress for g in groups], StressParameters)
    forcing = cat([g.forcing for g in groups], DailyForcing)
    mask = torch.cat(
        [
            torch.full((m,), bool(g.jacobian), dtype=torch.bool, device=device)
            for g, m in zip(groups, sizes, strict=True)
        ]
    )
    out = solver.step(heads, soil, stress, forcing, jacobian=mask)
    results, start = [], 0
    for g, m in zip(groups, sizes, strict=True):
        sl = slice(start, start + m)
        start += m
        results.append(
            DayResult(
                out.heads[sl],
                WaterBalance(*[t[sl] for t in out.balance]),
                out.substeps[sl],
                None if out.newton_solves is None else out.newton_solves[sl],
                out.jacobian[sl] if (g.jacobian and out.jacobian is not None) else None,
            )
        )
    return results


def add_process_noise(
    heads: Tensor, std: float, generator: torch.Generator | None = None
) -> Tensor:
    """Heads plus i.i.d. N(0, std²) per node (process noise ω, paper §5.1; 0.0002 in training).

    The noise is drawn on the generator's device (CPU without one; :func:`scmarl.rng.randn`)
    and moved to the heads, so a seed gives the same noise whatever device the heads live on.
    Noise is not water: apply it after a day's balance is recorded.

    Examples:
        >>> h = torch.zeros(2, 21, dtype=torch.float64)
        >>> g = torch.Generator().manual_seed(0)
        >>> bool(torch.equal(add_process_noise(h, 0.0, g), h)), add_process_noise(h, 2e-4, g).shape
        (True, torch.Size([2, 21]))
    """
    if not (isinstance(std, int | float) and math.isfinite(std) and std >= 0):
        raise ValueError(f"noise std must be a finite number >= 0, got {std!r}")
    if std == 0:
        return heads
    return heads + std * randn(heads.shape, generator, heads.dtype, heads.device)
