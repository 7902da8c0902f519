"""Alignment of the local agents with the coordinator (paper §6.2, Table 3).

The trained agents are evaluated on ``N`` random states (default 2,000, seeded); an evaluation
*succeeds* when every local agent agrees with the coordinator's decision c:

* c = 1: every zone's raw (un-switched) prescription a_i is **above** the tolerance,
  ``a_i > tol_i``;
* c = 0: every a_i is **at or below** the tolerance, ``a_i ≤ tol_i``.

Zero tolerance. The zones' deterministic action is the median of a squashed Gaussian,
``u_max·(tanh μ + 1)/2``, which is never exactly 0, so "zero" needs a tolerance. The default
(:data:`DEFAULT_TOLERANCES`, the first is the headline number) is each zone's **u_min**
(3.888 mm/day on the Lethbridge field): the smallest depth an irrigation event applies (the
MPC's ``c·u_min ≤ u ≤ c·u_max``), so a prescription at or below it is "no irrigation" in the
problem's own terms. The count at a stricter **1 mm/day** is reported next to it (same
evaluations, no extra cost). Any float [mm/day] or ``"u_min"`` can be passed.

Random states (:func:`sample_states`, physical ranges, all named defaults):

* θ profiles: per zone a head at the surface node and one at the bottom node, each with
  ``|h|`` log-uniform in :data:`DEFAULT_HEAD_MAGNITUDE_RANGE_M` (0.1–15 m), log-linear in
  between; θ = θ(h) with the zone's van Genuchten parameters. On the Lethbridge loam that spans
  θ ≈ 0.11 (below θ_wp = 0.12) to 0.40 (near θ_s = 0.43); about a quarter of the nodes fall
  in the 0.20–0.28 band, ~45 % below it and ~28 % above (dry to wet);
* ET0 uniform in [1.04, 9] mm/day and Kc uniform in [0.2, 1.25] (the training ranges,
  docs/model.md);
* rain from the Lethbridge weather generator's fitted parameters
  (:data:`~scmarl.weather.lethbridge_generator_params.LETHBRIDGE_GENERATOR_PARAMS`): a month
  of the season at random, a wet day with the month's stationary wet-day probability
  ``p01 / (1 − p11 + p01)``, amount = threshold + scale·Gamma(shape) (≈ 18 % wet states,
  mean ≈ 8 mm on a wet day).

The weather values go to the agents as they are (no observation noise).

Reading the number: a policy that always irrigates with non-zero amounts scores 100 %, so the
report splits the successes by c (``c=1: …, c=0: …``); compare it with the coordinator's
irrigation frequency.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import torch
from torch import Tensor

from scmarl import rng
from scmarl.envs.observations import WEATHER_FEATURES
from scmarl.field import Field
from scmarl.physics.root_zone import layer_mean, theta_profile
from scmarl.settings.alignment import DEFAULT_N_STATES, DEFAULT_SEED, DEFAULT_TOLERANCES
from scmarl.settings.crop import DEFAULT_ROOTING_DEPTH_M
from scmarl.weather.generator_params import WeatherGeneratorParams
from scmarl.weather.lethbridge_generator_params import LETHBRIDGE_GENERATOR_PARAMS

if TYPE_CHECKING:
    from scmarl.schedulers.rl import RLScheduler

#: Rooting depth [m] of the θ_RZ a ``"root_zone"`` coordinator sees on the random states (the
#: paper's constant 0.50 m, the training weather's default).
ALIGNMENT_ROOT_DEPTH_M = DEFAULT_ROOTING_DEPTH_M
#: Range of |h| [m] of the random profiles' surface and bottom heads (log-uniform).
DEFAULT_HEAD_MAGNITUDE_RANGE_M = (0.1, 15.0)
#: ET0 range [mm/day] of the random states (training range, paper §5.1).
DEFAULT_ET0_RANGE_MM = (1.04, 9.0)
#: Kc range of the random states (the crop curve's range).
DEFAULT_KC_RANGE = (0.2, 1.25)
#: The paper's result (Table 3): successes out of evaluations.
PAPER_ALIGNMENT = (1967, 2000)


@dataclass(frozen=True)
class AlignmentConfig:
    """Settings of :func:`evaluate_alignment` (defaults: see the module docstring).

    Attributes:
        n_states: number of random states N.
        seed: seed of the states.
        tolerances: zero tolerances, each a float [mm/day] or ``"u_min"``; the first is the
            headline result.
        head_magnitude_range_m: (low, high) of the log-uniform |h| [m].
        et0_range_mm: (low, high) of the uniform ET0 [mm/day].
        kc_range: (low, high) of the uniform Kc.
        rain_params: weather-generator parameters whose rain model draws the rain.
    """

    n_states: int = DEFAULT_N_STATES
    seed: int = DEFAULT_SEED
    tolerances: tuple[float | str, ...] = DEFAULT_TOLERANCES
    head_magnitude_range_m: tuple[float, float] = DEFAULT_HEAD_MAGNITUDE_RANGE_M
    et0_range_mm: tuple[float, float] = DEFAULT_ET0_RANGE_MM
    kc_range: tuple[float, float] = DEFAULT_KC_RANGE
    rain_params: WeatherGeneratorParams = field(default=LETHBRIDGE_GENERATOR_PARAMS, repr=False)

    def __post_init__(self) -> None:
        if int(self.n_states) != self.n_states or self.n_states < 1:
            raise ValueError(f"n_states must be a positive integer, got {self.n_states}")
        object.__setattr__(self, "tolerances", tuple(self.tolerances))
        if not self.tolerances:
            raise ValueError("tolerances needs at least one entry")
        for t in self.tolerances:
            if t != "u_min" and not (isinstance(t, int | float) and math.isfinite(t) and t >= 0):
                raise ValueError(f"a tolerance is 'u_min' or a float >= 0 [mm/day], got {t!r}")
        lo, hi = self.head_magnitude_range_m
        if not 0 < lo < hi:
            raise ValueError(f"head_magnitude_range_m needs 0 < low < high, got {(lo, hi)}")
        for name in ("et0_range_mm", "kc_range"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"{name} needs 0 <= low <= high, got {(lo, hi)}")


class AlignmentStates(NamedTuple):
    """Random states: θ ``[N, M, nodes]``, heads ``[N, M, nodes]`` [m], ET0, Kc, rain ``[N]``."""

    theta: Tensor
    heads: Tensor
    et0_mm: Tensor
    kc: Tensor
    rain_mm: Tensor


@dataclass(frozen=True)
class AlignmentCount:
    """Agreement counts at one zero tolerance.

    Attributes:
        label: the tolerance as given (``"u_min"`` or ``"1 mm/day"``).
        tolerance_mm: the per-zone tolerance used [mm/day].
        n: evaluations N.
        successes: evaluations where every zone agrees with c.
        failures: ``n − successes``.
        n_irrigate: evaluations with c = 1.
        successes_irrigate: successes among them.
        zone_disagreements: per zone, evaluations where that zone disagrees with c.
    """

    label: str
    tolerance_mm: tuple[float, ...]
    n: int
    successes: int
    failures: int
    n_irrigate: int
    successes_irrigate: int
    zone_disagreements: tuple[int, ...]

    @property
    def fraction(self) -> float:
        """``successes / n``."""
        return self.successes / self.n

    @property
    def n_skip(self) -> int:
        """Evaluations with c = 0."""
        return self.n - self.n_irrigate

    @property
    def successes_skip(self) -> int:
        """Successes among the c = 0 evaluations."""
        return self.successes - self.successes_irrigate

    def as_dict(self) -> dict:
        """JSON-ready: the fields, the fraction and the c = 0 counts."""
        return {
            "tolerance": self.label,
            "tolerance_mm": list(self.tolerance_mm),
            "successes": self.successes,
            "failures": self.failures,
            "fraction": self.fraction,
            "n_irrigate": self.n_irrigate,
            "successes_irrigate": self.successes_irrigate,
            "n_skip": self.n_skip,
            "successes_skip": self.successes_skip,
            "zone_disagreements": list(self.zone_disagreements),
        }


@dataclass(frozen=True)
class AlignmentResult:
    """What :func:`evaluate_alignment` returns.

    Attributes:
        counts: one :class:`AlignmentCount` per tolerance (the first is the headline).
        decision: c per state ``[N]`` (int64).
        raw_amounts_mm: raw prescriptions a_i ``[N, M]`` [mm/day].
        states: the random states.
        config: the settings.
        algo: the agents' algorithm.
    """

    counts: tuple[AlignmentCount, ...]
    decision: Tensor
    raw_amounts_mm: Tensor
    states: AlignmentStates
    config: AlignmentConfig
    algo: str = ""

    def as_dict(self) -> dict:
        """JSON-ready summary (no per-state tensors)."""
        return {
            "algo": self.algo,
            "n_states": self.config.n_states,
            "seed": self.config.seed,
            "counts": [c.as_dict() for c in self.counts],
        }


def _label(tol: float | str) -> str:
    return "u_min" if tol == "u_min" else f"{float(tol):g} mm/day"


def resolve_tolerance(tol: float | str, f: Field) -> Tensor:
    """Per-zone tolerance ``[M]`` [mm/day]: the zones' u_min for ``"u_min"``, else ``tol``.

    Examples:
        >>> resolve_tolerance("u_min", Field.lethbridge()).tolist()
        [3.888, 3.888, 3.888]
        >>> resolve_tolerance(1.0, Field.lethbridge()).tolist()
        [1.0, 1.0, 1.0]
    """
    if tol == "u_min":
        return f.irrigation_bounds_mm(torch.float64)[0]
    if isinstance(tol, str):
        raise ValueError(f"a tolerance is 'u_min' or a float [mm/day], got {tol!r}")
    return torch.full((f.n_zones,), float(tol), dtype=torch.float64)


def alignment_counts(
    decision: Tensor, raw_amounts_mm: Tensor, tolerance_mm: Tensor | float, label: str = ""
) -> AlignmentCount:
    """Count evaluations where every zone agrees with c (``a > tol`` on c = 1, ``a ≤ tol`` on
    c = 0).

    Args:
        decision: c per evaluation ``[N]`` (0/1 or bool).
        raw_amounts_mm: a_i ``[N, M]`` [mm/day].
        tolerance_mm: a float or per-zone ``[M]`` tolerance [mm/day].
        label: name of the tolerance in reports.

    Examples:
        >>> c = torch.tensor([1, 1, 0, 0])
        >>> a = torch.tensor([[5.0, 2.0], [5.0, 5.0], [0.5, 1.0], [0.5, 1.5]])
        >>> r = alignment_counts(c, a, 1.0)
        >>> r.successes, r.failures, r.zone_disagreements
        (3, 1, (0, 1))
    """
    c = torch.as_tensor(decision).reshape(-1).to(torch.bool)
    a = torch.as_tensor(raw_amounts_mm, dtype=torch.float64)
    if a.dim() != 2 or a.shape[0] != c.numel():
        raise ValueError(f"raw_amounts_mm must be [{c.numel()}, M], got {tuple(a.shape)}")
    tol = torch.as_tensor(tolerance_mm, dtype=torch.float64, device=a.device).expand(a.shape[1])
    agree = torch.where(c.unsqueeze(-1), a > tol, a <= tol)  # [N, M]
    ok = agree.all(-1)
    n = int(c.numel())
    s = int(ok.sum())
    return AlignmentCount(
        label=label or f"{tol.tolist()} mm/day",
        tolerance_mm=tuple(float(v) for v in tol),
        n=n,
        successes=s,
        failures=n - s,
        n_irrigate=int(c.sum()),
        successes_irrigate=int((ok & c).sum()),
        zone_disagreements=tuple(int(v) for v in (~agree).sum(0)),
    )


def _rain(n: int, params: WeatherGeneratorParams, g: torch.Generator) -> Tensor:
    f64 = torch.float64
    month = rng.randint(len(params.months), (n,), g)
    p01 = torch.tensor(params.p_wet_after_dry, dtype=f64)[month]
    p11 = torch.tensor(params.p_wet_after_wet, dtype=f64)[month]
    wet = rng.rand((n,), g) < p01 / (1.0 - p11 + p01)
    shape = torch.tensor(params.rain_gamma_shape, dtype=f64)[month]
    scale = torch.tensor(params.rain_gamma_scale_mm, dtype=f64)[month]
    amount = params.wet_threshold_mm + scale * rng.standard_gamma(shape, g)
    return torch.where(wet, amount, torch.zeros_like(amount))


def sample_states(f: Field | None = None, config: AlignmentConfig | None = None) -> AlignmentStates:
    """``config.n_states`` random states on field ``f`` (see the module docstring).

    Examples:
        >>> s = sample_states(config=AlignmentConfig(n_states=500, seed=1))
        >>> s.theta.shape, bool((s.theta > 0.1).all() and (s.theta < 0.43).all())
        (torch.Size([500, 3, 21]), True)
        >>> bool(((s.et0_mm >= 1.04) & (s.et0_mm <= 9)).all()), bool((s.rain_mm == 0).any())
        (True, True)
    """
    f = f or Field.lethbridge()
    cfg = config or AlignmentConfig()
    g = torch.Generator().manual_seed(int(cfg.seed))
    n, m, nodes = int(cfg.n_states), f.n_zones, f.grid.n_nodes
    lo, hi = (math.log(v) for v in cfg.head_magnitude_range_m)
    ends = lo + (hi - lo) * rng.rand((n, m, 2), g)  # log|h| at the surface and the bottom
    w = torch.linspace(0.0, 1.0, nodes, dtype=torch.float64)
    heads = -torch.exp(ends[..., :1] * (1.0 - w) + ends[..., 1:] * w)  # [N, M, nodes]
    theta = theta_profile(heads, f.soil_parameters(torch.float64))
    e_lo, e_hi = cfg.et0_range_mm
    k_lo, k_hi = cfg.kc_range
    et0 = e_lo + (e_hi - e_lo) * rng.rand((n,), g)
    kc = k_lo + (k_hi - k_lo) * rng.rand((n,), g)
    rain = _rain(n, cfg.rain_params, g)
    return AlignmentStates(theta, heads, et0, kc, rain)


def evaluate_alignment(
    scheduler, config: AlignmentConfig | None = None, *, field: Field | None = None
) -> AlignmentResult:
    """Evaluate trained agents on random states and count the alignment (paper Table 3).

    Args:
        scheduler: an :class:`~scmarl.schedulers.rl.RLScheduler` (SCMARL for the paper's
            study; DMARL and centralized runs work the same way) or a run folder.
        config: the settings (default :class:`AlignmentConfig`).
        field: the field the states are drawn on and whose u_min is used (default: the
            field the agents were trained on, Lethbridge when unknown).

    Returns:
        An :class:`AlignmentResult`.
    """
    from scmarl.schedulers.rl import RLScheduler

    if not isinstance(scheduler, RLScheduler):
        scheduler = RLScheduler.from_run(scheduler)
    cfg = config or AlignmentConfig()
    f = field or getattr(scheduler, "field", None) or Field.lethbridge()
    states = sample_states(f, cfg)
    extras = observation_extras(scheduler, states, f)  # forecast days, θ_RZ where observed
    out = scheduler.act_batch(states.theta, states.et0_mm, states.kc, states.rain_mm, **extras)
    c, a = out.decision.cpu(), out.raw_amounts_mm.cpu()
    counts = tuple(
        alignment_counts(c, a, resolve_tolerance(t, f), _label(t)) for t in cfg.tolerances
    )
    return AlignmentResult(counts, c, a, states, cfg, scheduler.algo)


def format_alignment(result: AlignmentResult | Sequence[AlignmentCount]) -> str:
    """A text report: one line per tolerance, then the paper's figure.

    Examples:
        >>> c = torch.tensor([1, 0, 0, 1])
        >>> a = torch.tensor([[5.0], [0.5], [4.0], [9.0]])
        >>> print(format_alignment([alignment_counts(c, a, 3.888, "u_min")]))
        alignment of the local agents with the coordinator
          tolerance u_min (3.888 mm/day): 3/4 = 75.0 % (c=1: 2/2, c=0: 1/2); zone disagreements 1
          paper (Table 3): 1967/2000 = 98.3 %
    """
    counts = result.counts if isinstance(result, AlignmentResult) else tuple(result)
    head = "alignment of the local agents with the coordinator"
    if isinstance(result, AlignmentResult):
        head += (
            f" ({result.algo}, {result.config.n_states} random states, seed {result.config.seed})"
        )
    lines = [head]
    for c in counts:
        tols = sorted(set(c.tolerance_mm))
        tol = "/".join(f"{v:g}" for v in tols) + " mm/day"
        name = f"{c.label} ({tol})" if c.label.startswith("u_min") else c.label
        lines.append(
            f"  tolerance {name}: {c.successes}/{c.n} = {100 * c.fraction:.1f} % "
            f"(c=1: {c.successes_irrigate}/{c.n_irrigate}, c=0: {c.successes_skip}/{c.n_skip}); "
            f"zone disagreements {'/'.join(str(v) for v in c.zone_disagreements)}"
        )
    s, n = PAPER_ALIGNMENT
    lines.append(f"  paper (Table 3): {s}/{n} = {100 * s / n:.1f} %")
    return "\n".join(lines)


def observation_extras(
    agents: RLScheduler, states: AlignmentStates, field: Field | None = None
) -> dict[str, Tensor | None]:
    """The inputs beyond θ and today's weather that ``agents`` observe, built from ``states``
    (see the module docstring): ``{"forecast": feature → [N, K] or None, "theta_rz": [N, M] or
    None}``, the keywords of :meth:`~scmarl.schedulers.rl.RLScheduler.act_batch`.

    Args:
        agents: the trained agents.
        states: the random states.
        field: whose grid weights θ_RZ (default: the agents' training field, else Lethbridge).

    Examples:
        >>> from types import SimpleNamespace
        >>> from scmarl.envs.observations import ObservationLayout
        >>> s = sample_states(config=AlignmentConfig(n_states=4, seed=0))
        >>> a = SimpleNamespace(observation_layout=ObservationLayout(3, 21, 2, "root_zone"),
        ...                     field=None)
        >>> x = observation_extras(a, s)
        >>> x["forecast"]["rain_mm"].shape, x["theta_rz"].shape
        (torch.Size([4, 2]), torch.Size([4, 3]))
        >>> bool((x["forecast"]["et0_mm"][:, 0] == s.et0_mm.roll(-1)).all())
        True
    """
    lay = agents.observation_layout
    n = int(states.theta.shape[0])
    forecast = None
    if lay.forecast_days:
        idx = (torch.arange(n).unsqueeze(-1) + torch.arange(1, lay.forecast_days + 1)) % n
        values = {"et0_mm": states.et0_mm, "kc": states.kc, "rain_mm": states.rain_mm}
        forecast = {k: torch.as_tensor(values[k]).reshape(-1)[idx] for k in WEATHER_FEATURES}
    theta_rz = None
    if lay.root_zone:
        f = field or getattr(agents, "field", None) or Field.lethbridge()
        th = torch.as_tensor(states.theta, dtype=torch.float64)
        zr = torch.tensor(float(ALIGNMENT_ROOT_DEPTH_M), dtype=torch.float64, device=th.device)
        theta_rz = layer_mean(th, f.grid.root_zone_weights(zr).unsqueeze(-2))
    return {"forecast": forecast, "theta_rz": theta_rz}
