"""The agents' observation layout, built in one place (docs/env.md, Observations).

:func:`group_observations` is what :class:`~scmarl.envs.irrigation.IrrigationEnv` writes each
day and what :class:`~scmarl.schedulers.rl.RLScheduler` feeds trained agents, so the two cannot
drift apart:

* the coordinator: every zone's θ profile (zone 1 first, surface node first), then the weather
  features :data:`WEATHER_FEATURES` (ET0 [mm], Kc, rain [mm]): ``[B, 1, M·N + 3]``;
* groups layout: zone group i gets its own θ profile and the same weather, ``[B, 1, N + 3]``;
* stacked layout: the one zone group gets those M rows at once, ``[B, M, N + 3]``.

Observations are unscaled; the scaling lives in :mod:`scmarl.envs.transforms`.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from scmarl.settings.env import ZONE_LAYOUTS

#: Weather features appended to every observation, in this order.
WEATHER_FEATURES = ("et0_mm", "kc", "rain_mm")


def group_observations(
    theta: Tensor,
    et0_mm: Tensor | Sequence[float],
    kc: Tensor | Sequence[float],
    rain_mm: Tensor | Sequence[float],
    *,
    coordinator_group: str,
    zone_groups: Sequence[str],
    zone_layout: str = "groups",
    dtype: torch.dtype = torch.float32,
    assembly_dtype: torch.dtype | None = None,
    device: torch.device | str | None = None,
) -> dict[str, Tensor]:
    """Raw (unscaled) observation of every group for ``B`` states.

    Args:
        theta: observed nodal water contents ``[B, M, N]`` (zone first, surface node first).
        et0_mm: observed ET0 ``[B]`` [mm/day].
        kc: observed crop coefficient ``[B]``.
        rain_mm: observed rain ``[B]`` [mm/day].
        coordinator_group: the coordinator's group name.
        zone_groups: the zone group names: M names (``"groups"``) or the one stacked group's
            name (``"stacked"``), e.g. ``IrrigationEnvConfig.zone_group_names(M)``.
        zone_layout: ``"groups"`` or ``"stacked"``.
        dtype: dtype of the observations (the env's ``observation_dtype``).
        assembly_dtype: dtype the features are concatenated in before the cast to ``dtype``
            (default: ``theta``'s). Concatenation only copies, so any dtype that holds the
            inputs exactly gives the same observations.
        device: device of the result (default: ``theta``'s).

    Returns:
        Group name → observation: ``[B, 1, M·N + 3]`` for the coordinator; ``[B, 1, N + 3]``
        per zone group, or ``[B, M, N + 3]`` for the stacked group.

    Raises:
        ValueError: a shape, a layout or a number of names that does not fit.

    Examples:
        >>> th = torch.full((2, 3, 21), 0.25, dtype=torch.float64)
        >>> w = torch.tensor([5.0, 6.0], dtype=torch.float64)
        >>> obs = group_observations(th, w, [1.0, 0.9], [0.0, 2.0], coordinator_group="coordinator",
        ...                          zone_groups=("zone_1", "zone_2", "zone_3"))
        >>> obs["coordinator"].shape, obs["zone_2"].shape
        (torch.Size([2, 1, 66]), torch.Size([2, 1, 24]))
        >>> obs["zone_2"][1, 0, -3:].tolist()
        [6.0, 0.8999999761581421, 2.0]
        >>> stacked = group_observations(th, w, [1.0, 0.9], [0.0, 2.0],
        ...                              coordinator_group="coordinator", zone_groups=("zones",),
        ...                              zone_layout="stacked")
        >>> stacked["zones"].shape, bool((stacked["zones"][:, 1:2] == obs["zone_2"]).all())
        (torch.Size([2, 3, 24]), True)
    """
    if zone_layout not in ZONE_LAYOUTS:
        raise ValueError(f"zone_layout must be one of {ZONE_LAYOUTS}, got {zone_layout!r}")
    if theta.dim() != 3:
        raise ValueError(f"theta must be [B, M, N], got {tuple(theta.shape)}")
    b, m, _ = theta.shape
    zones = tuple(zone_groups)
    want = 1 if zone_layout == "stacked" else m
    if len(zones) != want:
        raise ValueError(
            f"{len(zones)} zone group names for the {zone_layout!r} layout of {m} zones "
            f"(it needs {want})"
        )
    device = theta.device if device is None else torch.device(device)
    adt = theta.dtype if assembly_dtype is None else assembly_dtype
    th = theta.to(device=device, dtype=adt)
    values = {"et0_mm": et0_mm, "kc": kc, "rain_mm": rain_mm}
    cols = []
    for name in WEATHER_FEATURES:  # the observation's order, not the arguments'
        v = torch.as_tensor(values[name], dtype=adt, device=device).reshape(-1)
        if v.numel() != b:
            raise ValueError(f"{name} must have {b} values (one per state), got {v.numel()}")
        cols.append(v)
    wx = torch.stack(cols, -1)  # [B, 3]
    out = {coordinator_group: torch.cat([th.reshape(b, -1), wx], -1).unsqueeze(1).to(dtype)}
    if zone_layout == "stacked":
        zone = torch.cat([th, wx.unsqueeze(1).expand(b, m, wx.shape[-1])], -1)
        out[zones[0]] = zone.to(dtype)
        return out
    for i, z in enumerate(zones):
        out[z] = torch.cat([th[:, i], wx], -1).unsqueeze(1).to(dtype)
    return out
