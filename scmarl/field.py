"""Fields split into management zones, and the built-in Lethbridge preset (docs/model.md).

A :class:`Field` is pure configuration (floats, validated on construction). The solver and the
environments take its per-zone tensors from :meth:`Field.soil_parameters`,
:meth:`Field.stress_parameters` and :meth:`Field.initial_heads`.

Besides :meth:`Field.lethbridge` (the paper's 3 zones) there are two ways to get larger fields:

* :meth:`Field.synthetic` — ``m`` zones drawn from the Lethbridge soils with random variation
  (see its docstring and ``docs/zones.md``): each zone takes one Lethbridge zone as template,
  multiplies α, n − 1, Ks and θs by lognormal factors (log-std :data:`SYNTHETIC_ALPHA_LOG_STD`,
  :data:`SYNTHETIC_N_LOG_STD`, :data:`SYNTHETIC_KS_LOG_STD`, :data:`SYNTHETIC_THETA_S_LOG_STD`,
  the normal draws clipped to ±:data:`SYNTHETIC_TRUNCATION`) and derives its band the way the
  preset's bands are defined (MAD 50 %, :func:`mad_band`).
* :meth:`Field.from_csv` — one row per zone (:data:`CSV_REQUIRED_COLUMNS`, optionally
  :data:`CSV_OPTIONAL_COLUMNS`); :meth:`Field.to_csv` writes that format.
"""

from __future__ import annotations

import csv
import io
import math
import random
import re
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch
from torch import Tensor

from scmarl.io import numbered_csv_rows  # one strict CSV reader
from scmarl.physics.grid import Grid
from scmarl.physics.hydraulics import (
    DEFAULT_MUALEM_L,
    DEFAULT_SPECIFIC_STORAGE,
    VanGenuchten,
)
from scmarl.physics.root_zone import theta_profile
from scmarl.physics.soils import solver_bound_violation
from scmarl.physics.uptake import DEFAULT_ANAEROBIC_HEAD, StressParameters

#: Smallest irrigation depth on an irrigation day [mm/day] (group's MPC code; docs/model.md).
DEFAULT_U_MIN_MM = 3.888
#: Largest irrigation depth [mm/day]; also the RL agents' action bound (group's MPC code).
DEFAULT_U_MAX_MM = 31.84
#: Lethbridge field location (paper §5).
LETHBRIDGE_LATITUDE, LETHBRIDGE_LONGITUDE = 49.72, -112.80
#: Initial uniform head of the Lethbridge zones [m]: the group's converged estimates lie near
#: −1.0 m for MZ1/MZ2 and between −0.8 and −2.0 m for MZ3 (group's code; docs/model.md).
LETHBRIDGE_INITIAL_HEAD = (-1.0, -1.0, -1.0)
#: Management allowable depletion of the Lethbridge bands (paper §5: 50 %):
#: ν_hi = θ_fc, ν_lo = θ_fc − MAD·(θ_fc − θ_wp).
LETHBRIDGE_MAD = 0.5

#: :meth:`Field.synthetic`: std of log(α multiplier) (α × exp(σ ε), ε ~ N(0, 1) clipped).
SYNTHETIC_ALPHA_LOG_STD = 0.15
#: :meth:`Field.synthetic`: std of log(multiplier of n − 1) (n − 1 is scaled so that n stays > 1).
SYNTHETIC_N_LOG_STD = 0.05
#: :meth:`Field.synthetic`: std of log(Ks multiplier) (conductivity varies most in a field).
SYNTHETIC_KS_LOG_STD = 0.30
#: :meth:`Field.synthetic`: std of log(θs multiplier).
SYNTHETIC_THETA_S_LOG_STD = 0.03
#: :meth:`Field.synthetic`: the normal draws ε are clipped to ±this, so every multiplier lies
#: in [exp(−2σ), exp(2σ)] (α within ×0.74…1.35, n − 1 within ×0.90…1.11, Ks within
#: ×0.55…1.82, θs within ×0.94…1.06).
SYNTHETIC_TRUNCATION = 2.0
#: :meth:`Field.synthetic`: zone names are this prefix and the 1-based index, zero-padded.
SYNTHETIC_ZONE_PREFIX = "Z"

#: :meth:`Field.from_csv`: columns every row must fill.
CSV_REQUIRED_COLUMNS = (
    "name",
    "theta_r",
    "theta_s",
    "alpha",
    "n",
    "ks",
    "nu_lo",
    "nu_hi",
    "theta_wp",
)
#: :meth:`Field.from_csv`: optional columns (an empty cell keeps the :class:`Zone` default).
CSV_OPTIONAL_COLUMNS = ("area", "u_min_mm", "u_max_mm", "initial_head")
#: CSV columns that hold van Genuchten parameters (the rest are :class:`Zone` fields).
_CSV_SOIL_COLUMNS = ("theta_r", "theta_s", "alpha", "n", "ks")


def mad_band(theta_fc: float, theta_wp: float, mad: float = LETHBRIDGE_MAD) -> tuple[float, float]:
    """The target band of a soil from its field capacity and wilting point (paper §5).

    ν_hi = θ_fc and ν_lo = θ_fc − MAD·(θ_fc − θ_wp), the definition behind the Lethbridge
    preset's bands.

    Args:
        theta_fc: water content at field capacity.
        theta_wp: water content at the wilting point (below ``theta_fc``).
        mad: management allowable depletion, the fraction of the available water
            θ_fc − θ_wp that may be used before irrigating, in (0, 1).

    Returns:
        ``(nu_lo, nu_hi)``.

    Examples:
        >>> [round(v, 6) for v in mad_band(0.28, 0.12)]  # MZ1 / MZ2 of the preset
        [0.2, 0.28]
    """
    if not 0 < mad < 1:
        raise ValueError(f"mad must lie in (0, 1), got {mad}")
    if not theta_wp < theta_fc:
        raise ValueError(f"theta_wp ({theta_wp}) must be below theta_fc ({theta_fc})")
    return theta_fc - mad * (theta_fc - theta_wp), theta_fc


@dataclass(frozen=True)
class Zone:
    """One management zone.

    Attributes:
        name: label used in outputs.
        soil: van Genuchten–Mualem parameters of the zone's uniform soil.
        nu_lo: lower edge of the θ_RZ target band ν_lo.
        nu_hi: upper edge of the θ_RZ target band ν_hi (field capacity).
        theta_wp: wilting point θ_wp (where ρ reaches 0 on the dry side).
        u_min_mm: smallest irrigation depth on an irrigation day [mm].
        u_max_mm: largest irrigation depth [mm/day].
        area: area weight (any positive unit; normalised by the field).
        initial_head: initial head [m], a float (uniform) or one value per node.
        anaerobic_head: head defining θ_an [m].

    Besides the physical checks, a zone must lie where the solver is validated
    (:func:`~scmarl.physics.soils.solver_bound_violation`, docs/physics.md "Soils"): n, α
    and Ks within their bounds, n ≥ 1 + 0.06 m·α, initial heads in [−1000, 0] m and
    θ_wp ≥ θ(−1000 m). Anything else raises ``ValueError`` naming the zone, the value and
    the bound.

    Examples:
        >>> from scmarl.physics.soils import USDA_TEXTURES
        >>> Zone("z", USDA_TEXTURES["clay"], nu_lo=0.34, nu_hi=0.37, theta_wp=0.1)
        Traceback (most recent call last):
        ...
        ValueError: zone 'z': theta_wp = 0.1 is below theta(SOLVER_HEAD_MIN = -1000.0 m) = ...
    """

    name: str
    soil: VanGenuchten
    nu_lo: float
    nu_hi: float
    theta_wp: float
    u_min_mm: float = DEFAULT_U_MIN_MM
    u_max_mm: float = DEFAULT_U_MAX_MM
    area: float = 1.0
    initial_head: float | tuple[float, ...] = -1.0
    anaerobic_head: float = DEFAULT_ANAEROBIC_HEAD

    def __post_init__(self) -> None:
        s = self.soil
        where = f"zone {self.name!r}"
        if not isinstance(s, VanGenuchten):
            raise ValueError(f"{where}: soil must be a VanGenuchten, got {type(s).__name__}")
        # The soil's solver bounds first, before the band checks that such a soil may also fail.
        violation = solver_bound_violation(s)
        if violation:
            raise ValueError(f"{where}: {violation}")
        for attr in ("nu_lo", "nu_hi", "theta_wp", "u_min_mm", "u_max_mm", "area"):
            v = getattr(self, attr)
            if not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{where}: {attr} must be a finite number, got {v!r}")
        if not self.nu_lo < self.nu_hi:
            raise ValueError(f"{where}: nu_lo ({self.nu_lo}) must be below nu_hi ({self.nu_hi})")
        if not (s.theta_r < self.nu_lo and self.nu_hi < s.theta_s):
            raise ValueError(
                f"{where}: band [{self.nu_lo}, {self.nu_hi}] must lie inside "
                f"(theta_r, theta_s) = ({s.theta_r}, {s.theta_s})"
            )
        if not s.theta_r < self.theta_wp < self.nu_lo:
            raise ValueError(
                f"{where}: theta_wp ({self.theta_wp}) must lie in (theta_r, nu_lo) = "
                f"({s.theta_r}, {self.nu_lo})"
            )
        if not self.anaerobic_head < 0:
            raise ValueError(f"{where}: anaerobic_head must be < 0 m, got {self.anaerobic_head}")
        if not self.nu_hi < self.theta_an:
            raise ValueError(
                f"{where}: nu_hi ({self.nu_hi}) must be below the anaerobic point theta_an = "
                f"theta(h={self.anaerobic_head} m) = {self.theta_an:.4f}"
            )
        if not 0 <= self.u_min_mm <= self.u_max_mm or self.u_max_mm <= 0:
            raise ValueError(
                f"{where}: irrigation bounds need 0 <= u_min_mm <= u_max_mm, u_max_mm > 0; got "
                f"[{self.u_min_mm}, {self.u_max_mm}]"
            )
        if not self.area > 0:
            raise ValueError(f"{where}: area must be > 0, got {self.area}")
        heads = (
            (self.initial_head,)
            if isinstance(self.initial_head, int | float)
            else tuple(self.initial_head)
        )
        if not heads or not all(isinstance(h, int | float) and math.isfinite(h) for h in heads):
            raise ValueError(f"{where}: initial_head must be finite numbers, got {heads!r}")
        violation = solver_bound_violation(s, self.theta_wp, heads)
        if violation:
            raise ValueError(f"{where}: {violation}")

    @property
    def theta_an(self) -> float:
        """Water content at the anaerobic point, θ(h = anaerobic_head)."""
        return self.soil.theta(self.anaerobic_head)

    def initial_head_profile(self, n_nodes: int) -> tuple[float, ...]:
        """The initial head as one value per node."""
        if isinstance(self.initial_head, int | float):
            return (float(self.initial_head),) * n_nodes
        if len(self.initial_head) != n_nodes:
            raise ValueError(
                f"zone {self.name!r}: initial_head has {len(self.initial_head)} values but the "
                f"grid has {n_nodes} nodes"
            )
        return tuple(float(h) for h in self.initial_head)


@dataclass(frozen=True)
class Field:
    """A field of M management zones sharing one grid.

    Examples:
        >>> f = Field.lethbridge()
        >>> f.n_zones, f.zone_names
        (3, ('MZ1', 'MZ2', 'MZ3'))
        >>> f.initial_heads().shape
        torch.Size([3, 21])
    """

    zones: tuple[Zone, ...]
    grid: Grid = field(default_factory=Grid)

    def __post_init__(self) -> None:
        zones = tuple(self.zones)
        object.__setattr__(self, "zones", zones)
        if not zones:
            raise ValueError("a Field needs at least one zone")
        if not all(isinstance(z, Zone) for z in zones):
            raise ValueError("Field.zones must all be Zone instances")
        names = [z.name for z in zones]
        if len(set(names)) != len(names):
            raise ValueError(f"zone names must be unique, got {names}")
        for z in zones:
            z.initial_head_profile(self.grid.n_nodes)

    @property
    def n_zones(self) -> int:
        return len(self.zones)

    @property
    def zone_names(self) -> tuple[str, ...]:
        return tuple(z.name for z in self.zones)

    @property
    def area_weights(self) -> Tensor:
        """Area fractions summing to 1, shape ``[M]`` (float64)."""
        a = torch.tensor([z.area for z in self.zones], dtype=torch.float64)
        return a / a.sum()

    def soil_parameters(self, dtype=torch.float64, device=None):
        """Per-zone :class:`~scmarl.physics.hydraulics.SoilParameters`, shape ``[M]``."""
        from scmarl.physics.hydraulics import SoilParameters

        cols = list(
            zip(
                *[
                    (
                        z.soil.theta_r,
                        z.soil.theta_s,
                        z.soil.alpha,
                        z.soil.n,
                        z.soil.ks,
                        z.soil.l,
                        z.soil.ss,
                    )
                    for z in self.zones
                ],
                strict=True,
            )
        )
        return SoilParameters.from_values(*cols, dtype=dtype, device=device)

    def stress_parameters(self, dtype=torch.float64, device=None) -> StressParameters:
        """Per-zone ρ(θ) parameters, shape ``[M]``."""
        vals = [[z.theta_wp, z.nu_lo, z.nu_hi, z.theta_an] for z in self.zones]
        t = torch.tensor(vals, dtype=dtype, device=device)
        return StressParameters(*t.unbind(-1))

    def band(self, dtype=torch.float64, device=None) -> tuple[Tensor, Tensor]:
        """(ν_lo, ν_hi), each ``[M]``."""
        lo = torch.tensor([z.nu_lo for z in self.zones], dtype=dtype, device=device)
        hi = torch.tensor([z.nu_hi for z in self.zones], dtype=dtype, device=device)
        return lo, hi

    def irrigation_bounds_mm(self, dtype=torch.float64, device=None) -> tuple[Tensor, Tensor]:
        """(u_min, u_max) in mm/day, each ``[M]``."""
        lo = torch.tensor([z.u_min_mm for z in self.zones], dtype=dtype, device=device)
        hi = torch.tensor([z.u_max_mm for z in self.zones], dtype=dtype, device=device)
        return lo, hi

    def initial_heads(self, dtype=torch.float64, device=None) -> Tensor:
        """Initial heads ``[M, n_nodes]`` [m]."""
        rows = [z.initial_head_profile(self.grid.n_nodes) for z in self.zones]
        return torch.tensor(rows, dtype=dtype, device=device)

    def initial_theta(self, dtype=torch.float64, device=None) -> Tensor:
        """Initial water contents ``[M, n_nodes]``."""
        return theta_profile(self.initial_heads(dtype, device), self.soil_parameters(dtype, device))

    def with_zones(self, zones: Sequence[Zone]) -> Field:
        return replace(self, zones=tuple(zones))

    @classmethod
    def lethbridge(cls, grid: Grid | None = None) -> Field:
        """The paper's three-zone wheat field at Lethbridge, Alberta (paper §5; docs/model.md)."""
        loam = VanGenuchten(theta_r=0.078, theta_s=0.43, alpha=4.3, n=1.56, ks=0.30)
        mz3 = VanGenuchten(theta_r=0.10, theta_s=0.39, alpha=4.2, n=1.40, ks=0.32)
        h0 = LETHBRIDGE_INITIAL_HEAD
        zones = (
            Zone("MZ1", loam, nu_lo=0.20, nu_hi=0.28, theta_wp=0.12, initial_head=h0[0]),
            Zone("MZ2", loam, nu_lo=0.20, nu_hi=0.28, theta_wp=0.12, initial_head=h0[1]),
            Zone("MZ3", mz3, nu_lo=0.23, nu_hi=0.30, theta_wp=0.16, initial_head=h0[2]),
        )
        return cls(zones=zones, grid=grid or Grid())

    @classmethod
    def synthetic(
        cls,
        m: int,
        seed: int = 0,
        *,
        grid: Grid | None = None,
        alpha_log_std: float = SYNTHETIC_ALPHA_LOG_STD,
        n_log_std: float = SYNTHETIC_N_LOG_STD,
        ks_log_std: float = SYNTHETIC_KS_LOG_STD,
        theta_s_log_std: float = SYNTHETIC_THETA_S_LOG_STD,
        mad: float = LETHBRIDGE_MAD,
    ) -> Field:
        """A heterogeneous field of ``m`` zones varied from the Lethbridge soils.

        Zone i (named ``Z1 … Zm``, zero-padded) picks one of the three Lethbridge zones as its
        template (uniformly at random) and perturbs its soil with lognormal multipliers:
        α·exp(σ_α ε₁), n = 1 + (n₀ − 1)·exp(σ_n ε₂), Ks·exp(σ_Ks ε₃), θs·exp(σ_θs ε₄), with
        ε ~ N(0, 1) clipped to ±:data:`SYNTHETIC_TRUNCATION` (θr, l, Ss are the template's).
        Its band then follows the preset's definition (:func:`mad_band`, MAD 50 %): field
        capacity and wilting point are the perturbed soil's water contents at the heads where
        the template has them, θ_fc = θ(h₀(ν_hi)), θ_wp = θ(h₀(θ_wp)), and ν_hi = θ_fc,
        ν_lo = θ_fc − MAD·(θ_fc − θ_wp). With all stds 0 the zones are the templates
        themselves. Irrigation bounds, area and initial head are the template's; every zone is
        validated by :class:`Zone`. Deterministic for a seed (Python's ``random.Random``).

        Args:
            m: number of zones (>= 1).
            seed: seed of the draws.
            grid: the node grid (default :class:`~scmarl.physics.grid.Grid`).
            alpha_log_std: σ_α, std of log of the α multiplier.
            n_log_std: σ_n, std of log of the (n − 1) multiplier.
            ks_log_std: σ_Ks, std of log of the Ks multiplier.
            theta_s_log_std: σ_θs, std of log of the θs multiplier.
            mad: management allowable depletion of the bands.

        Examples:
            >>> f = Field.synthetic(24, seed=0)
            >>> f.n_zones, f.zone_names[:3]
            (24, ('Z01', 'Z02', 'Z03'))
            >>> Field.synthetic(24, seed=0) == f, Field.synthetic(24, seed=1) == f
            (True, False)
            >>> same = Field.synthetic(10, 0, alpha_log_std=0, n_log_std=0, ks_log_std=0,
            ...                        theta_s_log_std=0)  # no variation: the templates' bands
            >>> sorted({(round(z.nu_lo, 6), round(z.nu_hi, 6)) for z in same.zones})
            [(0.2, 0.28), (0.23, 0.3)]
        """
        if int(m) != m or m < 1:
            raise ValueError(f"m must be a positive integer, got {m}")
        stds = {
            "alpha_log_std": alpha_log_std,
            "n_log_std": n_log_std,
            "ks_log_std": ks_log_std,
            "theta_s_log_std": theta_s_log_std,
        }
        for name, v in stds.items():
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        grid = grid or Grid()
        templates = cls.lethbridge(grid).zones
        rng = random.Random(int(seed))
        width = len(str(int(m)))

        def factor(std: float) -> float:
            eps = max(-SYNTHETIC_TRUNCATION, min(SYNTHETIC_TRUNCATION, rng.gauss(0.0, 1.0)))
            return math.exp(std * eps)

        zones = []
        for i in range(int(m)):
            t = templates[rng.randrange(len(templates))]
            s0 = t.soil
            soil = replace(
                s0,
                alpha=s0.alpha * factor(alpha_log_std),
                n=1.0 + (s0.n - 1.0) * factor(n_log_std),
                ks=s0.ks * factor(ks_log_std),
                theta_s=s0.theta_s * factor(theta_s_log_std),
            )
            theta_fc, theta_wp = soil.theta(s0.head(t.nu_hi)), soil.theta(s0.head(t.theta_wp))
            nu_lo, nu_hi = mad_band(theta_fc, theta_wp, mad)
            name = f"{SYNTHETIC_ZONE_PREFIX}{i + 1:0{width}d}"
            zones.append(
                replace(t, name=name, soil=soil, nu_lo=nu_lo, nu_hi=nu_hi, theta_wp=theta_wp)
            )
        return cls(zones=tuple(zones), grid=grid)

    @classmethod
    def from_csv(cls, path: str | Path, grid: Grid | None = None) -> Field:
        """Read a field from a CSV file, one row per zone.

        Columns (a header row, any order): :data:`CSV_REQUIRED_COLUMNS` = ``name, theta_r,
        theta_s, alpha, n, ks, nu_lo, nu_hi, theta_wp`` (α in 1/m, Ks in m/day) and optionally
        :data:`CSV_OPTIONAL_COLUMNS` = ``area, u_min_mm, u_max_mm, initial_head`` (an empty
        cell keeps the :class:`Zone` default; ``initial_head`` is one uniform head [m]).

        Args:
            path: the CSV file.
            grid: the node grid (default :class:`~scmarl.physics.grid.Grid`).

        Raises:
            ValueError: naming the file, the line and the column: a missing or unknown column,
                an empty or non-numeric value, a duplicate zone name, or a soil / band that
                :class:`Zone` rejects; a file that is not UTF-8 text or not CSV (file and
                line). A UTF-8 byte-order mark at the start is accepted; a row is named by the
                line it starts on.

        Examples:
            >>> import tempfile, os
            >>> path = os.path.join(tempfile.mkdtemp(), "field.csv")
            >>> Field.lethbridge().to_csv(path)
            >>> Field.from_csv(path) == Field.lethbridge()
            True
        """
        path = Path(path)
        rows = numbered_csv_rows(path, what="field file")
        if not rows:
            raise ValueError(
                f"{path}: empty file; expected a header row with the columns "
                f"{', '.join(CSV_REQUIRED_COLUMNS)}"
            )
        header_line, header = rows[0]
        header = [h.strip() for h in header]
        known = CSV_REQUIRED_COLUMNS + CSV_OPTIONAL_COLUMNS
        where = f"{path}, line {header_line}"
        missing = [c for c in CSV_REQUIRED_COLUMNS if c not in header]
        if missing:
            raise ValueError(f"{where}: missing column(s) {', '.join(map(repr, missing))}")
        unknown = [c for c in header if c not in known]
        if unknown:
            raise ValueError(
                f"{where}: unknown column(s) {', '.join(map(repr, unknown))}; valid: "
                f"{', '.join(known)}"
            )
        dupes = sorted({c for c in header if header.count(c) > 1})
        if dupes:
            raise ValueError(f"{where}: duplicate column(s) {', '.join(map(repr, dupes))}")
        zones, first_line = [], {}
        for line, row in rows[1:]:
            if not any(cell.strip() for cell in row):
                continue  # blank line
            zone = _zone_from_row(row, header, f"{path}, line {line}")
            if zone.name in first_line:
                raise ValueError(
                    f"{path}, line {line}, column 'name': duplicate zone name {zone.name!r} "
                    f"(first on line {first_line[zone.name]})"
                )
            first_line[zone.name] = line
            zones.append(zone)
        if not zones:
            raise ValueError(f"{path}: no zone rows after the header")
        return cls(zones=tuple(zones), grid=grid or Grid())

    def to_csv(self, path: str | Path) -> None:
        """Write the zones in the format of :meth:`from_csv` (every column; see
        :meth:`to_csv_text` for what it refuses).

        The file is UTF-8.

        Examples:
            >>> import tempfile, os
            >>> path = os.path.join(tempfile.mkdtemp(), "field.csv")
            >>> Field.synthetic(3, seed=2).to_csv(path)
            >>> open(path).readline().strip()
            'name,theta_r,theta_s,alpha,n,ks,nu_lo,nu_hi,theta_wp,area,u_min_mm,u_max_mm,initial_head'
        """
        text = self.to_csv_text()
        with open(path, "w", newline="", encoding="utf-8") as f:
            f.write(text)

    def to_csv_text(self) -> str:
        """The zones as the text of a CSV file of :meth:`from_csv` (every column).

        Raises:
            ValueError: a zone that the format cannot hold (a per-node initial head, a
                non-default ``l``, ``ss`` or ``anaerobic_head``, or a name that
                :meth:`from_csv` would not read back: empty, with surrounding whitespace or
                a NUL character).

        Examples:
            >>> Field.lethbridge().to_csv_text().splitlines()[1]
            'MZ1,0.078,0.43,4.3,1.56,0.3,0.2,0.28,0.12,1.0,3.888,31.84,-1.0'
        """
        rows = []
        for z in self.zones:
            s = z.soil
            if not isinstance(z.name, str) or not z.name.strip() or z.name != z.name.strip():
                raise ValueError(
                    f"zone name {z.name!r}: the CSV format needs a non-empty name without "
                    "surrounding whitespace"
                )
            if "\x00" in z.name:
                raise ValueError(f"zone name {z.name!r}: a NUL character has no CSV form")
            if not isinstance(z.initial_head, int | float):
                raise ValueError(f"zone {z.name!r}: a per-node initial head has no CSV column")
            defaults = (
                s.l == DEFAULT_MUALEM_L,
                s.ss == DEFAULT_SPECIFIC_STORAGE,
                z.anaerobic_head == DEFAULT_ANAEROBIC_HEAD,
            )
            if not all(defaults):
                raise ValueError(f"zone {z.name!r}: l, ss and anaerobic_head have no CSV column")
            values = {c: getattr(s, c) for c in _CSV_SOIL_COLUMNS}
            values.update(
                {c: getattr(z, c) for c in ("name", "nu_lo", "nu_hi", "theta_wp", "area")},
                u_min_mm=z.u_min_mm,
                u_max_mm=z.u_max_mm,
                initial_head=z.initial_head,
            )
            rows.append(values)
        buf = io.StringIO(newline="")
        writer = csv.DictWriter(buf, fieldnames=CSV_REQUIRED_COLUMNS + CSV_OPTIONAL_COLUMNS)
        writer.writeheader()
        for values in rows:
            writer.writerow({k: v if isinstance(v, str) else repr(v) for k, v in values.items()})
        return buf.getvalue()


#: Column blamed for a :class:`Zone` error whose message starts with this word.
_ZONE_ERROR_COLUMNS = {"band": "nu_lo/nu_hi", "irrigation": "u_min_mm/u_max_mm"}


def _blamed_column(message: str) -> str | None:
    """The CSV column a soil / zone validation message is about (``None``: unknown)."""
    soil = re.search(r"soil parameter (\w+)", message)
    if soil:
        return soil.group(1)
    zone = re.match(r"zone .*?: (\w+)", message)
    if zone:
        word = zone.group(1)
        if word in CSV_REQUIRED_COLUMNS + CSV_OPTIONAL_COLUMNS:
            return word
        return _ZONE_ERROR_COLUMNS.get(word)
    return None


def _zone_from_row(row: list[str], header: list[str], where: str) -> Zone:
    """One :class:`Zone` from a CSV row; ``ValueError`` naming ``where`` and the column."""
    if len(row) > len(header):
        raise ValueError(f"{where}: {len(row)} values but {len(header)} columns")
    cells = {h: (row[i].strip() if i < len(row) else "") for i, h in enumerate(header)}
    name = cells["name"]
    if not name:
        raise ValueError(f"{where}, column 'name': empty zone name")
    numbers = {}
    for col, text in cells.items():
        if col == "name":
            continue
        if not text:
            if col in CSV_REQUIRED_COLUMNS:
                raise ValueError(f"{where}, column {col!r}: empty value (zone {name!r})")
            continue
        try:
            value = float(text)
        except ValueError:
            raise ValueError(
                f"{where}, column {col!r}: {text!r} is not a number (zone {name!r})"
            ) from None
        if not math.isfinite(value):
            raise ValueError(f"{where}, column {col!r}: {text!r} is not finite (zone {name!r})")
        numbers[col] = value
    try:
        soil = VanGenuchten(**{c: numbers.pop(c) for c in _CSV_SOIL_COLUMNS})
        return Zone(name, soil, **numbers)
    except ValueError as err:
        col = _blamed_column(str(err))
        at = f"{where}, column {col!r}" if col else where
        raise ValueError(f"{at}: invalid zone {name!r}: {err}") from err
