"""The agents' observation layout, built in one place (docs/env.md, Observations).

:func:`group_observations` is what :class:`~scmarl.envs.irrigation.IrrigationEnv` writes each
day and what :class:`~scmarl.schedulers.rl.RLScheduler` feeds trained agents, so the two cannot
drift apart. :class:`ObservationLayout` gives the sizes; ``W = 3·(K + 1)`` weather features with
K = ``forecast_days``:

* the coordinator: its soil inputs, then the weather block:

  * ``coordinator_inputs="profile"`` (the paper): every zone's θ profile (zone 1 first, surface
    node first), ``[B, 1, M·N + W]``;
  * ``coordinator_inputs="root_zone"``: one θ_RZ per zone (zone 1 first), ``[B, 1, M + W]``;

* groups layout: zone group i gets its own θ profile and the same weather, ``[B, 1, N + W]``;
* stacked layout: the one zone group gets those M rows at once, ``[B, M, N + W]``.

The weather block is day-major: today's :data:`WEATHER_FEATURES` (ET0 [mm], Kc, rain [mm], the
day's *observed* values), then the forecast of day t+1 in the same order, …, then day t+K. At
K = 0 it is today's three values, the paper's observation.

The forecast of day t+j is the lead-j value of a forecast issued on day t (lead 0 is day t
itself; :func:`scmarl.weather.forecast.forecast_weather`), so the agents see leads 1 … K.
**Padding**: a lead beyond the last day of the weather series (the env's weather window, the
season's weather series) repeats the forecast of the series' last day (persistence);
:func:`forecast_features` applies the rule for the env and the RL scheduler alike.

Observations are unscaled; the scaling lives in :mod:`scmarl.envs.transforms`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from scmarl.settings.env import COORDINATOR_INPUTS, ZONE_LAYOUTS, IrrigationEnvConfig
from scmarl.weather.forecast import Forecast

#: Weather features of every observed day (today, then each forecast day), in this order.
WEATHER_FEATURES = ("et0_mm", "kc", "rain_mm")
#: The :class:`~scmarl.weather.forecast.Forecast` field of each weather feature.
FORECAST_FIELDS = {"et0_mm": "et0_mm", "kc": "kc", "rain_mm": "rain_mm"}


@dataclass(frozen=True)
class ObservationLayout:
    """The sizes of the agents' observations (see the module docstring).

    Attributes:
        n_zones: M.
        n_nodes: N, the nodes of a θ profile.
        forecast_days: K, the forecast days after today.
        coordinator_inputs: ``"profile"`` or ``"root_zone"``.

    Examples:
        >>> lay = ObservationLayout(3, 21)
        >>> lay.coordinator_size, lay.zone_size, lay.weather_size
        (66, 24, 3)
        >>> lay = ObservationLayout(24, 21, forecast_days=3, coordinator_inputs="root_zone")
        >>> lay.coordinator_size, lay.zone_size, lay.coordinator_soil_size
        (36, 33, 24)
    """

    n_zones: int
    n_nodes: int
    forecast_days: int = 0
    coordinator_inputs: str = "profile"

    def __post_init__(self) -> None:
        if self.coordinator_inputs not in COORDINATOR_INPUTS:
            raise ValueError(
                f"coordinator_inputs must be one of {COORDINATOR_INPUTS}, got "
                f"{self.coordinator_inputs!r}"
            )
        if int(self.forecast_days) != self.forecast_days or self.forecast_days < 0:
            raise ValueError(f"forecast_days must be an integer >= 0, got {self.forecast_days}")

    @classmethod
    def from_config(
        cls, config: IrrigationEnvConfig, n_zones: int, n_nodes: int
    ) -> ObservationLayout:
        """The layout of an env with ``config`` on a field of ``n_zones`` × ``n_nodes``."""
        return cls(n_zones, n_nodes, int(config.forecast_days), config.coordinator_inputs)

    @property
    def root_zone(self) -> bool:
        """Whether the coordinator sees θ_RZ per zone instead of the profiles."""
        return self.coordinator_inputs == "root_zone"

    @property
    def weather_size(self) -> int:
        """W = 3·(K + 1): today's weather and K forecast days."""
        return len(WEATHER_FEATURES) * (self.forecast_days + 1)

    @property
    def coordinator_soil_size(self) -> int:
        """The coordinator's soil features: M (``"root_zone"``) or M·N (``"profile"``)."""
        return self.n_zones if self.root_zone else self.n_zones * self.n_nodes

    @property
    def coordinator_size(self) -> int:
        """Features of the coordinator's observation."""
        return self.coordinator_soil_size + self.weather_size

    @property
    def zone_size(self) -> int:
        """Features of a zone's observation: N + W."""
        return self.n_nodes + self.weather_size


def forecast_features(
    forecast: Forecast,
    days: int,
    available: Tensor | int | None = None,
) -> dict[str, Tensor]:
    """The K = ``days`` forecast days after the issue day, padded by persistence.

    Lead j (1 … K) of ``forecast`` (lead 0 is the issue day) for each of
    :data:`WEATHER_FEATURES`. A lead past the forecast's last one, or past ``available`` (the
    days after the issue day that the weather series still holds), takes the value of the last
    lead that is there (lead 0 when the issue day is the series' last day).

    Args:
        forecast: a :class:`~scmarl.weather.forecast.Forecast` ``[*batch, H]`` with Kc.
        days: K >= 0.
        available: days of the series after the issue day, one number or ``[*batch]``
            (default: every lead of ``forecast`` is in the series).

    Returns:
        Feature name → ``[*batch, K]`` (the forecast's dtype and device).

    Raises:
        ValueError: the forecast has no Kc, or a negative ``days``.

    Examples:
        >>> from scmarl.weather.forecast import Forecast
        >>> f = Forecast(torch.tensor([0.0, 2.0, 4.0]), torch.tensor([5.0, 6.0, 7.0]),
        ...              torch.ones(3), None, torch.arange(3))
        >>> forecast_features(f, 4)["rain_mm"].tolist()
        [2.0, 4.0, 4.0, 4.0]
        >>> forecast_features(f, 2, available=1)["et0_mm"].tolist()
        [6.0, 6.0]
    """
    if int(days) != days or days < 0:
        raise ValueError(f"days must be an integer >= 0, got {days}")
    if forecast.kc is None:
        raise ValueError("the agents' forecast needs Kc: pass kc to forecast_weather")
    ref = forecast.rain_mm
    h = int(ref.shape[-1])
    lead = torch.arange(1, int(days) + 1, device=ref.device)
    last = torch.full(ref.shape[:-1], h - 1, dtype=torch.int64, device=ref.device)
    if available is not None:
        avail = torch.as_tensor(available, dtype=torch.int64, device=ref.device)
        last = torch.minimum(last, avail.clamp(min=0).expand_as(last))
    index = torch.minimum(lead.expand(*ref.shape[:-1], int(days)), last.unsqueeze(-1))
    return {
        name: getattr(forecast, FORECAST_FIELDS[name]).gather(-1, index)
        for name in WEATHER_FEATURES
    }


def _features(values: Mapping[str, object], b: int, shape: tuple, adt, device, what) -> Tensor:
    """Stack ``values`` in :data:`WEATHER_FEATURES` order on a new last axis."""
    cols = []
    for name in WEATHER_FEATURES:  # the observation's order, not the arguments'
        v = torch.as_tensor(values[name], dtype=adt, device=device).reshape(-1, *shape)
        if v.shape[0] != b:
            raise ValueError(
                f"{what}{name} must have {b} rows (one per state), got {tuple(v.shape)}"
            )
        cols.append(v)
    return torch.stack(cols, -1)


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
    forecast: Mapping[str, Tensor] | None = None,
    coordinator_inputs: str = "profile",
    theta_rz: Tensor | None = None,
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
        forecast: the K forecast days after today, feature name (:data:`WEATHER_FEATURES`) →
            ``[B, K]`` (:func:`forecast_features`); ``None``: K = 0.
        coordinator_inputs: ``"profile"`` (every zone's θ profile) or ``"root_zone"``.
        theta_rz: θ_RZ per zone ``[B, M]`` (needed for ``"root_zone"``).

    Returns:
        Group name → observation: ``[B, 1, M·N + W]`` (``[B, 1, M + W]`` with ``"root_zone"``)
        for the coordinator; ``[B, 1, N + W]`` per zone group, or ``[B, M, N + W]`` for the
        stacked group; W = 3·(K + 1).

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

        Two forecast days and the root-zone coordinator:

        >>> fc = {"et0_mm": torch.full((2, 2), 4.0), "kc": torch.ones(2, 2),
        ...       "rain_mm": torch.tensor([[0.0, 3.0], [1.0, 0.0]])}
        >>> obs = group_observations(th, w, [1.0, 0.9], [0.0, 2.0], coordinator_group="coordinator",
        ...                          zone_groups=("zone_1", "zone_2", "zone_3"), forecast=fc,
        ...                          coordinator_inputs="root_zone", theta_rz=th.mean(-1))
        >>> obs["coordinator"].shape, obs["zone_1"].shape
        (torch.Size([2, 1, 12]), torch.Size([2, 1, 30]))
        >>> obs["coordinator"][0, 0, 3:].tolist()
        [5.0, 1.0, 0.0, 4.0, 1.0, 0.0, 4.0, 1.0, 3.0]
    """
    if zone_layout not in ZONE_LAYOUTS:
        raise ValueError(f"zone_layout must be one of {ZONE_LAYOUTS}, got {zone_layout!r}")
    if coordinator_inputs not in COORDINATOR_INPUTS:
        raise ValueError(
            f"coordinator_inputs must be one of {COORDINATOR_INPUTS}, got {coordinator_inputs!r}"
        )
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
    wx = _features(values, b, (), adt, device, "")  # [B, 3]
    if forecast is not None:
        k = int(torch.as_tensor(forecast[WEATHER_FEATURES[0]]).shape[-1])
        fc = _features(forecast, b, (k,), adt, device, "forecast ")  # [B, K, 3]
        wx = torch.cat([wx.unsqueeze(1), fc], 1).reshape(b, -1)  # day-major [B, 3(K + 1)]
    if coordinator_inputs == "root_zone":
        if theta_rz is None:
            raise ValueError("coordinator_inputs='root_zone' needs theta_rz [B, M]")
        soil = torch.as_tensor(theta_rz).to(device=device, dtype=adt)
        if soil.shape != (b, m):
            raise ValueError(f"theta_rz must be [{b}, {m}], got {tuple(soil.shape)}")
    else:
        soil = th.reshape(b, -1)
    out = {coordinator_group: torch.cat([soil, wx], -1).unsqueeze(1).to(dtype)}
    if zone_layout == "stacked":
        zone = torch.cat([th, wx.unsqueeze(1).expand(b, m, wx.shape[-1])], -1)
        out[zones[0]] = zone.to(dtype)
        return out
    for i, z in enumerate(zones):
        out[z] = torch.cat([th[:, i], wx], -1).unsqueeze(1).to(dtype)
    return out
