"""The per-zone LSTM surrogate of root-zone moisture (paper §6.3.4; docs/model.md, The MPC).

One LSTM per management zone maps a look-back window of ``L`` days of the features
:data:`SURROGATE_FEATURES` to θ_RZ at the end of the window's last day. The zones' weights are
stacked (``[M, ...]`` parameters) and evaluated with batched matrix products, so every zone runs
in one call.

Day convention (so an open-loop rollout is self-consistent): the θ feature of day k is θ_RZ of
the state at the *start* of day k measured with the root-zone weights of day k − 1 (the previous
day's end-of-day value; on the first day of a trajectory with day 0's z_r); the other features
are day k's water (irrigation + rain) [mm], Kc, ET0 [mm] and rooting depth z_r [m]. The model
predicts θ_RZ at the *end* of day k measured with day k's z_r, as an increment on the window's
last θ feature.

Start of a season (:func:`pad_past`): with fewer than ``L − 1`` past days, the earliest
available day is repeated in front.

Inputs are min–max scaled to [0, 1] per zone and feature inside the model (bounds from the
training data, stored as buffers); the increment is scaled by a per-zone standard deviation. By
default (:attr:`SurrogateConfig.linear_skip`) a linear map of the window's last scaled day is
added to the LSTM head's increment, which makes training converge much faster.

Speed: the computation runs in the parameters' dtype. A 14-day rollout for 3 zones (B = 1,
forward + backward w.r.t. the inputs, weights frozen with ``requires_grad_(False)``) takes
about 150 ms in float32 and 250 ms in float64 at 2 × 400 units on one CPU thread (memory bound:
the stacked weights are read 9 times per window), about 35 ms at 2 × 128.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
from torch import Tensor, nn

from scmarl.io import PlainLoadError, load_module_state, load_plain
from scmarl.settings.surrogate import (
    DEFAULT_LOOKBACK,
    DTYPES,
    SurrogateConfig,
)

#: Feature names of one day, in window order (see the module docstring for the convention).
SURROGATE_FEATURES = ("theta_rz", "water_mm", "kc", "et0_mm", "root_depth")
#: Number of features per day.
N_FEATURES = len(SURROGATE_FEATURES)
_DTYPES = {name: getattr(torch, name) for name in DTYPES}
#: Smallest min–max range of a feature; a constant feature is scaled to 0.
MIN_FEATURE_RANGE = 1e-6
#: Smallest increment scale.
MIN_DELTA_SCALE = 1e-5
#: File format tag of :meth:`FieldSurrogate.save`.
SAVE_FORMAT = "scmarl.surrogate/1"


def pad_past(days: Tensor, lookback: int = DEFAULT_LOOKBACK) -> Tensor:
    """The last ``lookback − 1`` days of ``days`` ``[..., n, F]``, left-padded by repeating the
    earliest day when ``n < lookback − 1`` (the start-of-season rule).

    Examples:
        >>> d = torch.arange(2.0).reshape(1, 2, 1)
        >>> pad_past(d, 5)[0, :, 0].tolist()
        [0.0, 0.0, 0.0, 1.0]
    """
    if days.dim() < 2 or days.shape[-2] < 1:
        raise ValueError(f"days must be [..., n >= 1, F], got {tuple(days.shape)}")
    need = int(lookback) - 1
    n = days.shape[-2]
    if n >= need:
        return days[..., n - need :, :]
    first = days[..., :1, :].expand(*days.shape[:-2], need - n, days.shape[-1])
    return torch.cat([first, days], -2)


def _cell(gates: Tensor, c: Tensor | None, h: int) -> tuple[Tensor, Tensor]:
    """One LSTM cell update; gate order (i, f, o, g)."""
    s = torch.sigmoid(gates[..., : 3 * h])
    g = torch.tanh(gates[..., 3 * h :])
    i, f, o = s[..., :h], s[..., h : 2 * h], s[..., 2 * h :]
    c = i * g if c is None else torch.addcmul(f * c, i, g)
    return o * torch.tanh(c), c


class FieldSurrogate(nn.Module):
    """Stacked per-zone LSTMs: windows ``[M, B, L, 5]`` → next-day θ_RZ ``[M, B]``.

    Args:
        zone_names: the zones' names (M = their number).
        config: architecture (``lookback``, ``hidden``, ``layers``) and training settings.
        generator: seed source of the initial weights.

    Attributes:
        lookback: window length L.
        zone_names: the zone names.
        n_zones: M.
        config: the :class:`SurrogateConfig`.

    The computation runs in the parameters' dtype (``model.double()`` for float64); inputs of
    any floating dtype are cast and the result is returned in the input dtype.

    Examples:
        >>> cfg = SurrogateConfig(hidden=8, layers=1)
        >>> m = FieldSurrogate(("MZ1", "MZ2"), cfg, torch.Generator().manual_seed(0))
        >>> m(torch.rand(2, 3, cfg.lookback, 5)).shape
        torch.Size([2, 3])
        >>> out = m.rollout(torch.rand(2, 4, 5), torch.rand(2), torch.rand(2, 14, 4))
        >>> out.shape
        torch.Size([2, 14])
    """

    def __init__(
        self,
        zone_names: tuple[str, ...] | list[str],
        config: SurrogateConfig | None = None,
        generator: torch.Generator | None = None,
    ):
        super().__init__()
        config = config or SurrogateConfig()
        names = tuple(str(z) for z in zone_names)
        if not names or len(set(names)) != len(names):
            raise ValueError(f"zone_names must be unique and non-empty, got {names}")
        self.config = config
        self.zone_names = names
        self.n_zones = m = len(names)
        self.lookback = config.lookback
        h = self.hidden = config.hidden
        dt = config.torch_dtype
        bound = 1.0 / math.sqrt(h)

        def uni(*shape):
            return nn.Parameter((torch.rand(*shape, generator=generator, dtype=dt) * 2 - 1) * bound)

        self.w_ih = nn.ParameterList(
            [uni(m, N_FEATURES if k == 0 else h, 4 * h) for k in range(config.layers)]
        )
        self.w_hh = nn.ParameterList([uni(m, h, 4 * h) for _ in range(config.layers)])
        self.bias = nn.ParameterList([uni(m, 1, 4 * h) for _ in range(config.layers)])
        with torch.no_grad():  # forget-gate bias 1 (standard LSTM practice)
            for b in self.bias:
                b[..., h : 2 * h] += 1.0
        self.w_out = nn.Parameter(uni(m, h, 1).detach() * 0.1)
        self.b_out = nn.Parameter(torch.zeros(m, 1, 1, dtype=dt))
        if config.linear_skip:
            self.w_skip = nn.Parameter(torch.zeros(m, N_FEATURES, 1, dtype=dt))
        else:
            self.w_skip = None
        self.register_buffer("x_lo", torch.zeros(m, N_FEATURES, dtype=dt))
        self.register_buffer("x_hi", torch.ones(m, N_FEATURES, dtype=dt))
        self.register_buffer("delta_scale", torch.full((m,), 0.01, dtype=dt))
        self.seasons: dict[str, list] = {}
        self.metrics: dict = {}

    # ------------------------------------------------------------------ scaling
    def set_scaling(self, x_lo: Tensor, x_hi: Tensor, delta_scale: Tensor) -> None:
        """Set the min–max bounds ``[M, 5]`` of the inputs and the increment scale ``[M]``."""
        m = self.n_zones
        x_lo, x_hi = torch.as_tensor(x_lo), torch.as_tensor(x_hi)
        delta_scale = torch.as_tensor(delta_scale)
        if x_lo.shape != (m, N_FEATURES) or x_hi.shape != (m, N_FEATURES):
            raise ValueError(f"scaling bounds must be [{m}, {N_FEATURES}]")
        if delta_scale.shape != (m,):
            raise ValueError(f"delta_scale must be [{m}]")
        if not bool(torch.isfinite(torch.cat([x_lo, x_hi], 1)).all() & (x_hi >= x_lo).all()):
            raise ValueError("scaling bounds must be finite with x_hi >= x_lo")
        with torch.no_grad():
            self.x_lo.copy_(x_lo)
            self.x_hi.copy_(torch.maximum(x_hi, x_lo + MIN_FEATURE_RANGE))
            self.delta_scale.copy_(torch.clamp(delta_scale, min=MIN_DELTA_SCALE))

    def _inv_range(self) -> Tensor:
        return 1.0 / (self.x_hi - self.x_lo)

    # ------------------------------------------------------------------ core
    def _core(self, xs: Tensor) -> Tensor:
        """Scaled windows ``[M, B, L, 5]`` → scaled increment ``[M, B]``."""
        m, b, length, _ = xs.shape
        h = self.hidden
        seq = xs.reshape(m, b * length, -1)
        for k in range(len(self.w_ih)):
            proj = torch.baddbmm(self.bias[k], seq, self.w_ih[k]).reshape(m, b, length, 4 * h)
            hk = ck = None
            outs = []
            for t in range(length):
                g = proj[:, :, t] if hk is None else torch.baddbmm(proj[:, :, t], hk, self.w_hh[k])
                hk, ck = _cell(g, ck, h)
                outs.append(hk)
            if k + 1 < len(self.w_ih):
                seq = torch.stack(outs, 2).reshape(m, b * length, h)
        out = torch.baddbmm(self.b_out, hk, self.w_out)
        if self.w_skip is not None:
            out = torch.baddbmm(out, xs[:, :, -1], self.w_skip)
        return out[..., 0]

    def _check(self, name: str, x: Tensor, tail: tuple[int, ...]) -> Tensor:
        if not isinstance(x, Tensor) or not x.is_floating_point():
            raise ValueError(f"{name} must be a floating torch.Tensor")
        nt = len(tail)
        if x.dim() < nt + 1 or x.shape[0] != self.n_zones or tuple(x.shape[x.dim() - nt :]) != tail:
            shape = ", ".join(str(v) for v in tail)
            raise ValueError(
                f"{name} must have shape [{self.n_zones}, *B, {shape}], got {tuple(x.shape)}"
            )
        if not bool(torch.isfinite(x).all()):
            raise ValueError(f"{name} contains NaN or inf")
        return x

    def forward(self, windows: Tensor) -> Tensor:
        """Next-day θ_RZ ``[M, B]`` from raw (unscaled) windows ``[M, B, L, 5]``."""
        self._check("windows", windows, (self.lookback, N_FEATURES))
        if windows.dim() != 4:
            raise ValueError(f"windows must be [M, B, L, 5], got {tuple(windows.shape)}")
        dt = self.x_lo.dtype
        x = windows.to(dt)
        xs = (x - self.x_lo[:, None, None]) * self._inv_range()[:, None, None]
        delta = self._core(xs) * self.delta_scale[:, None]
        return (x[:, :, -1, 0] + delta).to(windows.dtype)

    def rollout(self, past: Tensor, theta0: Tensor, future: Tensor) -> Tensor:
        """Open-loop θ_RZ at the end of days 0..H−1.

        Args:
            past: the ``L − 1`` days before day 0, ``[M, *B, L−1, 5]`` (see :func:`pad_past`).
            theta0: θ feature of day 0 (θ_RZ at its start), ``[M, *B]``.
            future: (water_mm, kc, et0_mm, root_depth) of days 0..H−1, ``[M, *B, H, 4]``.

        Returns:
            ``[M, *B, H]`` in the input dtype; differentiable w.r.t. all inputs.

        Raises:
            ValueError: wrong shapes (``*B`` is zero or one dimension), NaN or inf.
        """
        lb = self.lookback
        self._check("past", past, (lb - 1, N_FEATURES))
        if not isinstance(future, Tensor) or future.dim() < 3:
            raise ValueError("future must be a tensor [M, *B, H, 4]")
        self._check("future", future, (future.shape[-2], N_FEATURES - 1))
        self._check("theta0", theta0, ())
        batched = past.dim() == 4
        if past.dim() not in (3, 4) or future.dim() != past.dim() or theta0.dim() != past.dim() - 2:
            raise ValueError(
                "past [M, *B, L-1, 5], theta0 [M, *B] and future [M, *B, H, 4] need the same "
                f"*B (zero or one dim); got {tuple(past.shape)}, {tuple(theta0.shape)}, "
                f"{tuple(future.shape)}"
            )
        if not batched:
            past, theta0, future = past[:, None], theta0[:, None], future[:, None]
        if past.shape[1] != future.shape[1] or theta0.shape[1] != past.shape[1]:
            raise ValueError("past, theta0 and future must share the batch dimension")
        if future.shape[2] < 1:
            raise ValueError("future must hold at least one day (H >= 1)")
        out_dtype = future.dtype
        dt = self.x_lo.dtype
        lo, inv = self.x_lo[:, None, None], self._inv_range()[:, None, None]
        rows = [r for r in ((past.to(dt) - lo) * inv).unbind(2)]  # scaled past days
        fut = (future.to(dt) - lo[..., 1:]) * inv[..., 1:]  # [M, B, H, 4]
        th_lo, th_inv = self.x_lo[:, None, 0], self._inv_range()[:, None, 0]
        dscale = self.delta_scale[:, None]
        theta = theta0.to(dt)
        preds = []
        for k in range(fut.shape[2]):
            th_s = ((theta - th_lo) * th_inv).unsqueeze(-1)
            rows.append(torch.cat([th_s, fut[:, :, k]], -1))
            window = torch.stack(rows[-lb:], 2)
            theta = theta + self._core(window) * dscale
            preds.append(theta)
        out = torch.stack(preds, -1).to(out_dtype)
        return out if batched else out[:, 0]

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> Path:
        """Write one ``.pt`` file (config, weights, scaling, zone names, seasons, metrics)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().cpu().clone() for k, v in self.state_dict().items()}
        torch.save(
            {
                "format": SAVE_FORMAT,
                "config": self.config.to_dict(),
                "zone_names": list(self.zone_names),
                "state_dict": state,
                "dtype": str(self.x_lo.dtype).replace("torch.", ""),
                "seasons": _plain(self.seasons),
                "metrics": _plain(self.metrics),
            },
            path,
        )
        return path

    @classmethod
    def load(cls, path: str | Path, device: torch.device | str | None = None) -> FieldSurrogate:
        """Read a file written by :meth:`save` (``torch.load(weights_only=True)``).

        Raises:
            ValueError: if the file is not a surrogate file.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no surrogate file {path}")
        try:
            data = load_plain(path, map_location="cpu")
        except PlainLoadError as err:  # damaged bytes, another format, a pickled object
            raise ValueError(
                f"{path} is not a readable {SAVE_FORMAT} file ({err.detail})"
            ) from None
        if not isinstance(data, dict) or data.get("format") != SAVE_FORMAT:
            raise ValueError(f"{path} is not a {SAVE_FORMAT} file")
        config = SurrogateConfig.from_dict(data["config"])
        model = cls(tuple(data["zone_names"]), config)
        model.to(_DTYPES[data["dtype"]])
        load_module_state(model, data["state_dict"], path)
        model.seasons = data.get("seasons", {})
        model.metrics = data.get("metrics", {})
        if device is not None:
            model.to(device)
        return model


def _plain(obj):
    """Nested dict/list of str/int/float/bool/None (tuples → lists), for ``weights_only``."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, Tensor):
        return obj.tolist()
    if obj is None or isinstance(obj, str | bool | int | float):
        return obj
    return float(obj) if hasattr(obj, "__float__") else str(obj)
