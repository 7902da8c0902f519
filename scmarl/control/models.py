"""Zone models for the per-zone MPC (paper Appendix A; docs/model.md).

A zone model maps candidate irrigation amounts over the prediction horizon to the root-zone
moisture θ_RZ at the end of every horizon day, for all M zones at once, differentiably:

* :class:`PhysicsZoneModel` — the batched differentiable Richards solver itself, started from the
  estimated heads, driven by a forecast (this project's addition; docs/model.md, The MPC).
* :class:`SurrogateZoneModel` — an adapter for a trained LSTM surrogate (the paper's zone model,
  ``scmarl.surrogate.FieldSurrogate``) or anything with the same ``rollout`` signature.
* :class:`BucketZoneModel` — a linear single-bucket water balance, cheap and analytic; for tests,
  doctests and quick experiments only (it has no drainage or stress).

Every model accepts ``u_mm`` of shape ``[M, H]`` or ``[M, B, H]`` (a batch of B candidates per
zone) and returns θ_RZ of the same shape. Two optional attributes steer the MPC
(:class:`~scmarl.control.mpc.ZoneMPC`) where its config leaves them open: ``preferred_method``
(one of ``scmarl.control.mpc.METHODS``) and ``fd_step_mm`` (the SCP finite-difference step;
:class:`SurrogateZoneModel` sets it for float32 surrogates).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch
from torch import Tensor

from scmarl.dynamics import FieldDynamics
from scmarl.field import Field
from scmarl.physics.root_zone import layer_mean, nodal_theta
from scmarl.physics.solver import DailyForcing
from scmarl.physics.units import MM_PER_M
from scmarl.settings.control import DEFAULT_MPC_STEPS_PER_DAY
from scmarl.settings.solver import SolverConfig

#: Canopy fraction f_c used when no canopy forecast is given (the solver's own default).
DEFAULT_CANOPY_FRACTION = 1.0
#: Depth of the :class:`BucketZoneModel` bucket [m] (the Lethbridge column depth).
DEFAULT_BUCKET_DEPTH_M = 0.5
#: Look-back L of a surrogate that has no ``lookback`` attribute (the paper's 5 days).
DEFAULT_SURROGATE_LOOKBACK = 5
#: Number of features of one surrogate look-back day (θ_RZ, water, Kc, ET0, z_r).
SURROGATE_PAST_FEATURES = 5
#: Forward-difference step [mm] that :class:`SurrogateZoneModel` suggests to the MPC's SCP
#: method (its ``fd_step_mm`` attribute) when the surrogate computes in float32 or lower (a float64
#: one leaves the MPC's default, ``fd_step_mm = None``). Measured on the trained default 2 × 400
#: float32 surrogate (14 days, 5 free days): the largest Jacobian error relative to autograd is
#: 6e-3 at 1 mm, 3e-3 at 0.5 mm, 6e-4 at 0.1 mm (truncation), 5e-4 at 0.05 mm and 1.6e-3 at
#: 0.01 mm (float32 round-off).
SURROGATE_FD_STEP_MM_FLOAT32 = 0.1


@runtime_checkable
class ZoneModel(Protocol):
    """What the MPC needs of a zone model.

    Attributes:
        n_zones: number of zones M.
        horizon: number of horizon days H.

    Examples:
        >>> m = BucketZoneModel(torch.tensor([0.2, 0.25], dtype=torch.float64), [0.0] * 3,
        ...                     [4.0] * 3, [1.0] * 3)
        >>> isinstance(m, ZoneModel), m.n_zones, m.horizon
        (True, 2, 3)
        >>> m.predict(torch.zeros(2, 5, 3, dtype=torch.float64)).shape  # 5 candidates per zone
        torch.Size([2, 5, 3])
    """

    n_zones: int
    horizon: int

    def predict(self, u_mm: Tensor) -> Tensor:
        """θ_RZ at the end of each horizon day for amounts ``u_mm`` ``[M, H]`` or ``[M, B, H]``
        [mm]; same shape as ``u_mm``, differentiable w.r.t. ``u_mm``."""
        ...


def per_zone_series(
    x: Tensor | float | list,
    name: str,
    n_zones: int,
    horizon: int | None = None,
    *,
    device: torch.device | str | None = None,
    nonnegative: bool = True,
) -> Tensor:
    """A horizon series as ``[M, H]`` float64, from a float, ``[H]`` or ``[M, H]``.

    Args:
        x: the values.
        name: name used in error messages.
        n_zones: M.
        horizon: H; ``None`` takes it from ``x`` (which must then be 1-D or 2-D).
        device: device of the result.
        nonnegative: reject negative values.

    Returns:
        Tensor ``[M, H]``.

    Raises:
        ValueError: wrong shape, non-finite or (with ``nonnegative``) negative values.

    Examples:
        >>> per_zone_series([1.0, 2.0], "rain_mm", 3).shape
        torch.Size([3, 2])
    """
    t = torch.as_tensor(x, dtype=torch.float64, device=device)
    if t.dim() == 0:
        if horizon is None:
            raise ValueError(f"{name}: a scalar needs an explicit horizon")
        t = t.expand(horizon)
    if t.dim() == 1:
        t = t.unsqueeze(0).expand(n_zones, -1)
    h = t.shape[-1] if horizon is None else horizon
    if t.dim() != 2 or t.shape != (n_zones, h):
        raise ValueError(f"{name} must be [H] or [M, H] = [{n_zones}, {h}]; got {tuple(t.shape)}")
    if h < 1:
        raise ValueError(f"{name}: the horizon must hold at least one day")
    if not bool(torch.isfinite(t).all()):
        raise ValueError(f"{name} contains NaN or inf")
    if nonnegative and bool((t < 0).any()):
        raise ValueError(f"{name} must be >= 0; got min {float(t.min())}")
    return t


def _check_u(u_mm: Tensor, n_zones: int, horizon: int) -> Tensor:
    if not isinstance(u_mm, Tensor):
        raise ValueError("u_mm must be a torch.Tensor [M, H] or [M, B, H]")
    if u_mm.dim() not in (2, 3) or u_mm.shape[0] != n_zones or u_mm.shape[-1] != horizon:
        raise ValueError(
            f"u_mm must be [M, H] or [M, B, H] with M = {n_zones}, H = {horizon}; got "
            f"{tuple(u_mm.shape)}"
        )
    if not u_mm.is_floating_point() or not bool(torch.isfinite(u_mm).all()):
        raise ValueError("u_mm must be a finite floating tensor")
    return u_mm.to(torch.float64)


class PhysicsZoneModel:
    """The differentiable Richards solver as the MPC's zone model.

    Each zone is one column started from its estimated heads; a batch of B candidates becomes
    M·B columns of one solver call per day. θ_RZ at the end of day k uses day k's rooting depth
    (the quarter weights of :meth:`~scmarl.physics.grid.Grid.root_zone_weights`, as in the
    season evaluation).

    Args:
        field: the field (grid, soils, stress parameters).
        heads: estimated heads ``[M, N]`` at the start of day 0 [m].
        rain_mm: forecast rain ``[H]`` or ``[M, H]`` [mm/day].
        et0_mm: forecast ET0 ``[H]`` or ``[M, H]`` [mm/day].
        kc: forecast Kc ``[H]`` or ``[M, H]``.
        root_depth: rooting depth ``[H]`` or ``[M, H]`` [m].
        canopy: canopy fraction ``[H]`` or ``[M, H]`` (default
            :data:`DEFAULT_CANOPY_FRACTION` every day).
        steps_per_day: solver steps per day (default :data:`DEFAULT_MPC_STEPS_PER_DAY`); ignored
            when ``solver_config`` is given.
        solver_config: full solver settings (overrides ``steps_per_day``).
        device: device of the tensors.

    Raises:
        ValueError: shapes or values that do not fit the field and the horizon.

    Examples:
        >>> f = Field.lethbridge()
        >>> m = PhysicsZoneModel(f, f.initial_heads(), rain_mm=[0.0], et0_mm=[5.0], kc=[1.0],
        ...                      root_depth=[0.4], steps_per_day=2)
        >>> th = m.predict(torch.tensor([[0.0], [10.0], [0.0]], dtype=torch.float64))
        >>> th.shape, bool(th[1, 0] > th[0, 0])
        (torch.Size([3, 1]), True)
    """

    def __init__(
        self,
        field: Field,
        heads: Tensor,
        rain_mm: Tensor | list,
        et0_mm: Tensor | list,
        kc: Tensor | list,
        root_depth: Tensor | list,
        canopy: Tensor | list | None = None,
        *,
        steps_per_day: int = DEFAULT_MPC_STEPS_PER_DAY,
        solver_config: SolverConfig | None = None,
        device: torch.device | str | None = None,
    ):
        m, n = field.n_zones, field.grid.n_nodes
        h = torch.as_tensor(heads, dtype=torch.float64, device=device)
        if h.shape != (m, n) or not bool(torch.isfinite(h).all()):
            raise ValueError(f"heads must be finite [M, N] = [{m}, {n}]; got {tuple(h.shape)}")
        self.field = field
        self.n_zones = m
        self.heads = h
        self.rain_mm = per_zone_series(rain_mm, "rain_mm", m, device=device)
        horizon = self.rain_mm.shape[1]
        self.horizon = horizon
        self.et0_mm = per_zone_series(et0_mm, "et0_mm", m, horizon, device=device)
        self.kc = per_zone_series(kc, "kc", m, horizon, device=device)
        self.root_depth = per_zone_series(root_depth, "root_depth", m, horizon, device=device)
        cano = DEFAULT_CANOPY_FRACTION if canopy is None else canopy
        self.canopy = per_zone_series(cano, "canopy", m, horizon, device=device)
        if bool((self.canopy > 1).any()):
            raise ValueError("canopy must lie in [0, 1]")
        # raises ValueError for rooting depths outside (0, column depth] or too shallow
        self._weights = field.grid.root_zone_weights(self.root_depth.T.contiguous()).to(
            device=h.device
        )  # [H, M, N]
        config = solver_config or SolverConfig(steps_per_day=steps_per_day)
        # the field's step function, for M × B columns (B candidates per zone)
        self.dynamics = FieldDynamics(field, config, device=device).batched()
        self.solver = self.dynamics.solver

    def predict(self, u_mm: Tensor) -> Tensor:
        """θ_RZ ``[M, H]`` or ``[M, B, H]`` at the end of each day for amounts ``u_mm`` [mm]."""
        u = _check_u(u_mm, self.n_zones, self.horizon)
        squeeze = u.dim() == 2
        if squeeze:
            u = u.unsqueeze(1)
        m, b, _ = u.shape
        series = (u, self.heads, self.rain_mm, self.et0_mm, self.kc, self.root_depth, self.canopy)
        if not (torch.is_grad_enabled() and any(t.requires_grad for t in series)):
            th = self._predict_days(u)  # no gradient wanted: every day in one solver call
            return th.squeeze(1) if squeeze else th
        heads = self.heads.unsqueeze(1).expand(m, b, -1)
        out = []
        for k in range(self.horizon):

            def col(x: Tensor, k: int = k) -> Tensor:
                return x[:, k : k + 1]  # [M, 1], broadcast over the candidates

            forcing = DailyForcing(
                rain_mm=col(self.rain_mm),
                irrigation_mm=u[..., k],
                et0_mm=col(self.et0_mm),
                kc=col(self.kc),
                root_depth=col(self.root_depth),
                canopy_fraction=col(self.canopy),
            )
            heads = self.dynamics.step(heads, forcing).heads
            theta = self.dynamics.theta(heads)
            out.append(layer_mean(theta, self._weights[k].unsqueeze(1)))  # [M, B]
        th = torch.stack(out, -1)
        return th.squeeze(1) if squeeze else th

    def _predict_days(self, u: Tensor) -> Tensor:
        """:meth:`predict`'s ``[M, B, H]`` from one :meth:`RichardsSolver.step_days` call on
        the M·B columns (zone-major), the same numbers as one solver call per day."""
        m, b, h = u.shape
        c = m * b

        def per_column(x: Tensor) -> Tensor:  # a zone's series [M, H] → [H, M·B]
            return x.unsqueeze(1).expand(m, b, h).reshape(c, h).T

        forcing = DailyForcing(
            rain_mm=per_column(self.rain_mm),
            irrigation_mm=u.reshape(c, h).T,
            et0_mm=per_column(self.et0_mm),
            kc=per_column(self.kc),
            root_depth=per_column(self.root_depth),
            canopy_fraction=per_column(self.canopy),
        )
        zones = torch.arange(m, device=u.device).repeat_interleave(b)
        soil, stress = self.dynamics.soil, self.dynamics.stress  # [M, 1] (batched dynamics)
        soil_c = type(soil)(*[t.reshape(m)[zones] for t in soil])
        stress_c = type(stress)(*[t.reshape(m)[zones] for t in stress])
        heads = self.heads[zones]
        days = self.solver.step_days(heads, soil_c, stress_c, forcing)  # [H, M·B, N]
        theta = nodal_theta(days, soil_c.nodal())
        th = layer_mean(theta, self._weights[:, zones])  # [H, M·B]
        return th.T.reshape(m, b, h)


class SurrogateZoneModel:
    """A field surrogate (``rollout(past, theta0, future)``) as the MPC's zone model.

    The surrogate's interface (``scmarl.surrogate.FieldSurrogate``): ``rollout(past [M, *B, L−1,
    5], theta0 [M, *B], future [M, *B, H, 4]) → θ_RZ [M, *B, H]`` with past features
    (θ_RZ, water_mm, Kc, ET0, z_r) and future features (water_mm, Kc, ET0, z_r), water = irrigation
    + rain of the day. This adapter builds ``future`` with water = u + rain and expands ``past``
    and ``theta0`` over a candidate batch.

    Args:
        surrogate: an object with ``rollout`` (and optionally ``lookback``).
        past: the look-back days before day 0, ``[M, L−1, 5]``.
        theta0: θ_RZ at the start of day 0, ``[M]``.
        rain_mm: forecast rain ``[H]`` or ``[M, H]`` [mm/day].
        kc: forecast Kc ``[H]`` or ``[M, H]``.
        et0_mm: forecast ET0 ``[H]`` or ``[M, H]`` [mm/day].
        root_depth: rooting depth ``[H]`` or ``[M, H]`` [m].
        device: device of the tensors.

    Raises:
        ValueError: shapes that do not match (zones, look-back, horizon) or non-finite values.

    Examples:
        >>> class Bucket:  # stand-in with the FieldSurrogate.rollout signature
        ...     lookback = 2
        ...     def rollout(self, past, theta0, future):
        ...         net = (future[..., 0] - future[..., 1] * future[..., 2]) / 500.0
        ...         return theta0.unsqueeze(-1) + net.cumsum(-1)
        >>> m = SurrogateZoneModel(Bucket(), torch.zeros(3, 1, 5, dtype=torch.float64),
        ...                        torch.full((3,), 0.2, dtype=torch.float64), rain_mm=[0.0, 0.0],
        ...                        kc=[1.0, 1.0], et0_mm=[5.0, 5.0], root_depth=[0.4, 0.4])
        >>> m.predict(torch.full((3, 2), 5.0, dtype=torch.float64))[0].tolist()
        [0.2, 0.2]
    """

    def __init__(
        self,
        surrogate,
        past: Tensor,
        theta0: Tensor,
        rain_mm: Tensor | list,
        kc: Tensor | list,
        et0_mm: Tensor | list,
        root_depth: Tensor | list,
        *,
        device: torch.device | str | None = None,
    ):
        if not callable(getattr(surrogate, "rollout", None)):
            raise ValueError("surrogate must have a rollout(past, theta0, future) method")
        self.surrogate = surrogate
        lookback = int(getattr(surrogate, "lookback", DEFAULT_SURROGATE_LOOKBACK))
        p = torch.as_tensor(past, dtype=torch.float64, device=device)
        t0 = torch.as_tensor(theta0, dtype=torch.float64, device=device)
        if t0.dim() != 1 or t0.shape[0] < 1:
            raise ValueError(f"theta0 must be [M]; got {tuple(t0.shape)}")
        m = t0.shape[0]
        want = (m, lookback - 1, SURROGATE_PAST_FEATURES)
        if p.shape != want:
            raise ValueError(f"past must be [M, L-1, 5] = {list(want)}; got {tuple(p.shape)}")
        if not (bool(torch.isfinite(p).all()) and bool(torch.isfinite(t0).all())):
            raise ValueError("past and theta0 must be finite")
        self.n_zones = m
        self.past, self.theta0 = p, t0
        self.rain_mm = per_zone_series(rain_mm, "rain_mm", m, device=device)
        self.horizon = self.rain_mm.shape[1]
        self.kc = per_zone_series(kc, "kc", m, self.horizon, device=device)
        self.et0_mm = per_zone_series(et0_mm, "et0_mm", m, self.horizon, device=device)
        self.root_depth = per_zone_series(root_depth, "root_depth", m, self.horizon, device=device)
        #: SCP finite-difference step suggested to the MPC (``None``: the MPC's default)
        self.fd_step_mm = SURROGATE_FD_STEP_MM_FLOAT32 if _low_precision(surrogate) else None

    def predict(self, u_mm: Tensor) -> Tensor:
        """θ_RZ ``[M, H]`` or ``[M, B, H]`` for amounts ``u_mm`` [mm]."""
        u = _check_u(u_mm, self.n_zones, self.horizon)
        batch = u.shape[1:-1]
        nb = (1,) * len(batch)

        def fut(x: Tensor) -> Tensor:
            return x.reshape(self.n_zones, *nb, self.horizon).expand_as(u)

        future = torch.stack(
            [u + fut(self.rain_mm), fut(self.kc), fut(self.et0_mm), fut(self.root_depth)], -1
        )
        past = self.past.reshape(self.n_zones, *nb, *self.past.shape[1:]).expand(
            self.n_zones, *batch, *self.past.shape[1:]
        )
        theta0 = self.theta0.reshape(self.n_zones, *nb).expand(self.n_zones, *batch)
        out = self.surrogate.rollout(past, theta0, future)
        if out.shape != u.shape:
            raise ValueError(f"surrogate.rollout returned {tuple(out.shape)}, not {tuple(u.shape)}")
        return out.to(torch.float64)


def _low_precision(surrogate) -> bool:
    """Whether the surrogate's floating parameters are float32 or lower (no parameters: no)."""
    params = getattr(surrogate, "parameters", None)
    if not callable(params):
        return False
    try:
        fl = [p for p in params() if isinstance(p, Tensor) and p.is_floating_point()]
    except TypeError:
        return False
    return bool(fl) and torch.finfo(fl[0].dtype).eps > torch.finfo(torch.float64).eps


class BucketZoneModel:
    """A linear single-bucket root zone: θ_k = θ_{k−1} + (u_k + rain_k − Kc_k·ET0_k) / (1000·D).

    Cheap, analytic and linear in u, so the MPC problem on it is a convex piecewise-quadratic
    one; meant for tests, doctests and quick experiments (no drainage, no stress, no bounds on θ).

    Args:
        theta0: θ_RZ at the start of day 0, ``[M]``.
        rain_mm: forecast rain ``[H]`` or ``[M, H]`` [mm/day].
        et0_mm: forecast ET0 ``[H]`` or ``[M, H]`` [mm/day].
        kc: Kc ``[H]`` or ``[M, H]``.
        depth_m: bucket depth D [m] (default :data:`DEFAULT_BUCKET_DEPTH_M`), float or ``[M]``.
        device: device of the tensors.

    Examples:
        >>> m = BucketZoneModel(torch.tensor([0.2], dtype=torch.float64), [0.0, 0.0],
        ...                     [5.0, 5.0], [1.0, 1.0])
        >>> [round(v, 4) for v in m.predict(torch.tensor([[10.0, 0.0]], dtype=torch.float64))[0]
        ...  .tolist()]
        [0.21, 0.2]
    """

    def __init__(
        self,
        theta0: Tensor,
        rain_mm: Tensor | list,
        et0_mm: Tensor | list,
        kc: Tensor | list,
        depth_m: Tensor | float = DEFAULT_BUCKET_DEPTH_M,
        *,
        device: torch.device | str | None = None,
    ):
        t0 = torch.as_tensor(theta0, dtype=torch.float64, device=device)
        if t0.dim() != 1 or t0.shape[0] < 1 or not bool(torch.isfinite(t0).all()):
            raise ValueError(f"theta0 must be finite [M]; got {tuple(t0.shape)}")
        m = t0.shape[0]
        self.n_zones, self.theta0 = m, t0
        self.rain_mm = per_zone_series(rain_mm, "rain_mm", m, device=device)
        self.horizon = self.rain_mm.shape[1]
        self.et0_mm = per_zone_series(et0_mm, "et0_mm", m, self.horizon, device=device)
        self.kc = per_zone_series(kc, "kc", m, self.horizon, device=device)
        d = torch.as_tensor(depth_m, dtype=torch.float64, device=device).expand(m)
        if not bool(torch.isfinite(d).all()) or bool((d <= 0).any()):
            raise ValueError(f"depth_m must be > 0; got {d.tolist()}")
        self.depth_m = d

    def predict(self, u_mm: Tensor) -> Tensor:
        """θ_RZ ``[M, H]`` or ``[M, B, H]`` for amounts ``u_mm`` [mm]."""
        u = _check_u(u_mm, self.n_zones, self.horizon)
        shape = (self.n_zones,) + (1,) * (u.dim() - 2)
        net = self.rain_mm - self.kc * self.et0_mm  # [M, H]
        net = net.reshape(*shape, self.horizon)
        scale = (MM_PER_M * self.depth_m).reshape(*shape, 1)
        return self.theta0.reshape(*shape, 1) + ((u + net) / scale).cumsum(-1)
