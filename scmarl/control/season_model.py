"""The MPC's Richards zone model over a whole season, run causally (:class:`SeasonZoneModel`).

The model of the perfect-information oracle's season search (:mod:`scmarl.control.season_search`,
docs/oracle.md): the same physics as :class:`~scmarl.control.models.PhysicsZoneModel` on the
season's field-wide daily weather, with each candidate started from the cached trajectory up to
its first difference.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from scmarl.dynamics import FieldDynamics
from scmarl.field import Field
from scmarl.physics.root_zone import nodal_theta
from scmarl.physics.solver import DailyForcing
from scmarl.settings.oracle import DEFAULT_STEPS_PER_DAY
from scmarl.settings.solver import SolverConfig

#: Solver backend on the CPU: the compiled column integrator (≈ 0.4 ms per column-day at 12
#: steps/day, batch-independent); elsewhere the solver's own choice.
CPU_BACKEND = "numba"


def _series(x, name: str, horizon: int | None, device) -> Tensor:
    t = torch.as_tensor(x, dtype=torch.float64, device=device)
    if t.dim() != 1 or t.shape[0] < 1 or (horizon is not None and t.shape[0] != horizon):
        want = "[T]" if horizon is None else f"[T] = [{horizon}]"
        raise ValueError(f"{name} must be a field-wide daily series {want}; got {tuple(t.shape)}")
    if not bool(torch.isfinite(t).all()) or bool((t < 0).any()):
        raise ValueError(f"{name} must be finite and >= 0")
    return t


class SeasonZoneModel:
    """The MPC's Richards zone model over a whole season, run causally (a
    :class:`~scmarl.control.models.ZoneModel`).

    The same physics as :class:`~scmarl.control.models.PhysicsZoneModel` (fixed steps per day,
    θ_RZ with day k's rooting depth) on field-wide daily weather, but :meth:`predict` exploits
    causality: θ_k depends on u_0..u_k only. A candidate that equals the first candidate of its
    zone up to day j starts from that candidate's state at day j, and the first candidate from
    the cached trajectory of the previous call up to its first difference. A forward-difference
    Jacobian (u + δ·e_j for every free day j) then costs Σ_j (T − j) column-days instead of
    T·(1 + F), and a local change late in the season only the days after it. Not differentiable
    (use the SCP method with ``jacobian="fd"``).

    Args:
        field: the field.
        heads: initial heads ``[M, N]`` [m].
        rain_mm: rain ``[T]`` [mm/day].
        et0_mm: ET0 ``[T]`` [mm/day].
        kc: crop coefficient ``[T]``.
        root_depth: rooting depth ``[T]`` [m].
        canopy: canopy fraction ``[T]``.
        steps_per_day: fixed solver steps per day.
        device: device of the tensors.

    Raises:
        ValueError: series that are not ``[T]``, negative or non-finite; bad heads.

    Examples:
        >>> f = Field.lethbridge()
        >>> m = SeasonZoneModel(f, f.initial_heads(), [0.0] * 3, [5.0] * 3, [1.0] * 3,
        ...                     [0.5] * 3, [1.0] * 3, steps_per_day=2)
        >>> u = torch.zeros(3, 2, 3, dtype=torch.float64); u[:, 1, 2] = 10.0
        >>> th = m.predict(u)
        >>> bool((th[:, 0, :2] == th[:, 1, :2]).all()), bool((th[:, 1, 2] > th[:, 0, 2]).all())
        (True, True)
    """

    def __init__(
        self,
        field: Field,
        heads: Tensor,
        rain_mm,
        et0_mm,
        kc,
        root_depth,
        canopy,
        *,
        steps_per_day: int = DEFAULT_STEPS_PER_DAY,
        device: torch.device | str | None = None,
    ):
        m, n = field.n_zones, field.grid.n_nodes
        h = torch.as_tensor(heads, dtype=torch.float64, device=device)
        if h.shape != (m, n) or not bool(torch.isfinite(h).all()):
            raise ValueError(f"heads must be finite [M, N] = [{m}, {n}]; got {tuple(h.shape)}")
        self.field, self.n_zones, self.heads, self.device = field, m, h, h.device
        self.rain_mm = _series(rain_mm, "rain_mm", None, device)
        self.horizon = int(self.rain_mm.shape[0])
        self.et0_mm = _series(et0_mm, "et0_mm", self.horizon, device)
        self.kc = _series(kc, "kc", self.horizon, device)
        self.root_depth = _series(root_depth, "root_depth", self.horizon, device)
        self.canopy = _series(canopy, "canopy", self.horizon, device)
        if bool((self.canopy > 1).any()):
            raise ValueError("canopy must lie in [0, 1]")
        zr = self.root_depth.unsqueeze(-1).expand(self.horizon, m).contiguous()
        self._weights = field.grid.root_zone_weights(zr).to(h.device)  # [T, M, N]
        backend = CPU_BACKEND if h.device.type == "cpu" else "auto"
        # The solver's per-call input checks are off: the weather is checked above, the heads
        # are the solver's own and predict checks the amounts (finite, >= 0) once per call.
        config = SolverConfig(steps_per_day=int(steps_per_day), backend=backend, validate=False)
        self.dynamics = FieldDynamics(field, config, device=h.device)
        self.solver = self.dynamics.solver
        # Per-zone parameters, indexed by each day's columns (no FieldDynamics copy per day).
        self._soil, self._stress = self.dynamics.soil, self.dynamics.stress
        self._soil_nodal = self.dynamics.soil_nodal
        self._ref: tuple[Tensor, Tensor, Tensor] | None = None  # (u [M,T], heads, theta)
        #: column-days simulated so far (a cost counter)
        self.column_days = 0

    @classmethod
    def from_runner(
        cls,
        runner: Any,
        heads: Tensor | None = None,
        *,
        steps_per_day: int = DEFAULT_STEPS_PER_DAY,
    ) -> SeasonZoneModel:
        """The model of a :class:`~scmarl.evaluation.season.SeasonRunner`'s season: its true
        weather, Kc and crop schedule, and the true initial heads (``field.initial_heads()``
        unless ``heads`` is given, as in ``SeasonRunner.run``)."""
        sl = slice(runner.i0, runner.i1 + 1)
        doy = torch.as_tensor(runner.weather.day_of_year[sl])
        cs = runner.config.crop_schedule
        dev = runner.device
        h0 = runner.field.initial_heads(device=dev) if heads is None else heads
        return cls(
            runner.field,
            h0,
            runner.rain_all[sl],
            runner.et0_all[sl],
            runner.kc_all[sl],
            cs.rooting_depth(doy).to(torch.float64),
            cs.canopy(doy).to(torch.float64),
            steps_per_day=steps_per_day,
            device=dev,
        )

    def step(self, heads: Tensor, zones: Tensor, day: int, u_mm: Tensor) -> Tensor:
        """Columns ``heads [C, N]`` of zones ``zones [C]`` advanced over ``day`` with ``u_mm``
        ``[C]``."""
        c = heads.shape[0]
        self.column_days += c
        full = (c,)
        forcing = DailyForcing(
            rain_mm=self.rain_mm[day].expand(full),
            irrigation_mm=u_mm,
            et0_mm=self.et0_mm[day].expand(full),
            kc=self.kc[day].expand(full),
            root_depth=self.root_depth[day].expand(full),
            canopy_fraction=self.canopy[day].expand(full),
        )
        return self.solver.step(
            heads, self._soil.index(zones), self._stress.index(zones), forcing
        ).heads

    def theta_rz(self, heads: Tensor, zones: Tensor, day: int) -> Tensor:
        """θ_RZ ``[C]`` of columns at the end of ``day``."""
        th = nodal_theta(heads, self._soil_nodal.index(zones))
        return (self._weights[day, zones] * th).sum(-1)

    def predict(self, u_mm: Tensor) -> Tensor:
        """θ_RZ ``[M, T]`` or ``[M, B, T]`` at the end of each day for amounts ``u_mm`` [mm]."""
        m, horizon = self.n_zones, self.horizon
        if not isinstance(u_mm, Tensor) or u_mm.dim() not in (2, 3):
            raise ValueError("u_mm must be a tensor [M, T] or [M, B, T]")
        if u_mm.shape[0] != m or u_mm.shape[-1] != horizon:
            raise ValueError(f"u_mm must be [M, T] or [M, B, T], M = {m}, T = {horizon}")
        u = u_mm.detach().to(dtype=torch.float64, device=self.device)
        if not bool(torch.isfinite(u).all()) or bool((u < 0).any()):
            raise ValueError("u_mm must be finite and >= 0")
        squeeze = u.dim() == 2
        if squeeze:
            u = u.unsqueeze(1)
        with torch.no_grad():
            th = self._predict(u)
        return th.squeeze(1) if squeeze else th

    def _predict(self, u: Tensor) -> Tensor:
        m, b, horizon = u.shape
        n = self.heads.shape[-1]
        dev = self.device
        if self._ref is None:
            ref_u = None
            ref_h = torch.empty(horizon + 1, m, n, dtype=torch.float64, device=dev)
            ref_h[0] = self.heads
            ref_th = torch.empty(m, horizon, dtype=torch.float64, device=dev)
            d0 = torch.zeros(m, dtype=torch.long, device=dev)
        else:
            ref_u, ref_h, ref_th = self._ref
            d0 = _first_difference(u[:, 0], ref_u)
        zones = torch.arange(m, device=dev)
        days = torch.arange(horizon, device=dev)
        # 1. Each zone's first candidate, from the cached trajectory at its first difference.
        h_base, th_base = self._run(ref_h[d0, zones], zones, u[:, 0], d0)  # [T, M, N], [T, M]
        ran = days[:, None] >= d0[None, :]  # [T, M]
        new_h = ref_h.clone()
        new_h[1:] = torch.where(ran[..., None], h_base, ref_h[1:])
        new_th = torch.where(ran, th_base, ref_th.T).T.contiguous()  # [M, T]
        out = new_th[:, None, :].expand(m, b, horizon).clone()
        # 2. The other candidates, from the first one's state at their first difference.
        if b > 1:
            start = _first_difference(u[:, 1:], u[:, :1])  # [M, B − 1]
            zi, bi = (start < horizon).nonzero(as_tuple=True)
            if zi.numel():
                s0 = start[zi, bi]
                _, th = self._run(new_h[s0, zi], zi, u[zi, bi + 1], s0)  # [T, C]
                late = days[:, None] >= s0[None, :]
                out[zi, bi + 1] = torch.where(late, th, new_th[zi].T).T
        self._ref = (u[:, 0].clone(), new_h, new_th)
        return out

    def _run(self, heads: Tensor, zones: Tensor, u_mm: Tensor, start: Tensor):
        """Columns ``heads [C, N]`` of ``zones [C]`` from day ``start[c]`` to the season's end
        with amounts ``u_mm [C, T]``: heads ``[T, C, N]`` and θ_RZ ``[T, C]`` at the end of each
        day (NaN before the column's start)."""
        c = heads.shape[0]
        self.column_days += int((self.horizon - start).sum())

        def day(x: Tensor) -> Tensor:  # a field-wide series [T] for every column: [T, C]
            return x[:, None].expand(self.horizon, c)

        forcing = DailyForcing(
            rain_mm=day(self.rain_mm),
            irrigation_mm=u_mm.T,
            et0_mm=day(self.et0_mm),
            kc=day(self.kc),
            root_depth=day(self.root_depth),
            canopy_fraction=day(self.canopy),
        )
        h = self.solver.step_days(
            heads, self._soil.index(zones), self._stress.index(zones), forcing, start
        )
        th = (self._weights[:, zones] * nodal_theta(h, self._soil_nodal.index(zones))).sum(-1)
        return h, th


def _first_difference(a: Tensor, b: Tensor) -> Tensor:
    """The first day index where ``a`` and ``b`` differ along the last dimension (its length
    where they never do)."""
    ne = a != b
    idx = ne.to(torch.int8).argmax(-1)
    return torch.where(ne.any(-1), idx, torch.full_like(idx, a.shape[-1]))


class FixedPlusModel:
    """A zone model whose amounts are ``fixed + u`` (the days outside a move's window).

    Args:
        inner: the season model.
        fixed_mt: the fixed amounts ``[M, T]`` [mm] added to every candidate.
    """

    def __init__(self, inner: SeasonZoneModel, fixed_mt: Tensor):
        self.inner, self.fixed = inner, fixed_mt
        self.n_zones, self.horizon = inner.n_zones, inner.horizon

    def predict(self, u_mm: Tensor) -> Tensor:
        f = self.fixed if u_mm.dim() == 2 else self.fixed.unsqueeze(1)
        return self.inner.predict(u_mm + f)
