"""Confidence intervals of the reproduction: training seeds are the unit, noise seeds nested.

A reproduction's numbers vary for two reasons: the *training seed* (each seed trains other
agents) and the *noise seed* (each season's field, sensor and weather noise). The first is the
one the paper's claims are about (10 independent runs), so every interval here resamples
training seeds, and, within each drawn training seed, its noise seeds (a two-stage, nested
bootstrap). With one value per training seed the second stage is a no-op.

* :func:`nested_bootstrap` — mean and percentile interval of the mean of a table
  ``values[training seed][noise seed]``;
* :func:`paired_difference` — the same for ``a − b`` paired by training seed and noise seed
  (the noise seed gives both schedulers the same noise streams; pairing the training seeds by
  their index is a convention, the runs are independent);
* :func:`verdict` — *holds*, *does not hold* or *inconclusive* from an interval and the
  direction the claim predicts.

Examples:
    >>> est = nested_bootstrap([[1.0, 1.2], [2.0, 2.2], [3.0, 3.2]], resamples=2000, seed=0)
    >>> round(est.mean, 3), est.n_training, est.n_noise
    (2.1, 3, 2)
    >>> est.low < 2.1 < est.high
    True
    >>> verdict(Estimate(-0.5, -0.9, -0.1, 3, 2), "negative")
    'holds'
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

#: Bootstrap resamples of every interval.
DEFAULT_RESAMPLES = 10_000
#: Coverage of the intervals.
CONFIDENCE = 0.95
#: Seed of the bootstrap's random draws (fixed: the report is reproducible).
DEFAULT_BOOTSTRAP_SEED = 0
#: Verdicts of a claim.
HOLDS, DOES_NOT_HOLD, INCONCLUSIVE = "holds", "does not hold", "inconclusive"
#: Directions a claim can predict for a difference (or a value against a threshold).
DIRECTIONS = ("negative", "positive")


@dataclass(frozen=True)
class Estimate:
    """A mean with its bootstrap interval.

    Attributes:
        mean: mean over training seeds of each seed's mean over its noise seeds.
        low, high: the :data:`CONFIDENCE` percentile interval.
        n_training: training seeds.
        n_noise: noise seeds per training seed (the smallest, if they differ).
    """

    mean: float
    low: float
    high: float
    n_training: int
    n_noise: int

    @property
    def ci95(self) -> list[float]:
        """``[low, high]``."""
        return [self.low, self.high]

    def to_dict(self) -> dict:
        """JSON-ready: the fields and ``ci95``."""
        return asdict(self) | {"ci95": self.ci95}


def _table(values: Sequence[Sequence[float]] | Sequence[float]) -> list[np.ndarray]:
    rows = [np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in values]
    if not rows or any(r.size == 0 for r in rows):
        raise ValueError("need at least one training seed with at least one value")
    if any(not np.isfinite(r).all() for r in rows):
        raise ValueError("values must be finite")
    return rows


def nested_bootstrap(
    values: Sequence[Sequence[float]] | Sequence[float],
    *,
    resamples: int = DEFAULT_RESAMPLES,
    confidence: float = CONFIDENCE,
    seed: int = DEFAULT_BOOTSTRAP_SEED,
) -> Estimate:
    """Mean and two-stage bootstrap interval of ``values[training seed][noise seed]``.

    Each resample draws the training seeds with replacement, then, for each drawn seed, its
    noise seeds with replacement; the statistic is the mean over the drawn seeds of their
    means. A flat list is one value per training seed.

    Raises:
        ValueError: no values, a non-finite value, or ``resamples < 1``.

    Examples:
        >>> e = nested_bootstrap([5.0, 5.0, 5.0])
        >>> (e.mean, e.low, e.high)
        (5.0, 5.0, 5.0)
    """
    rows = _table(values)
    if resamples < 1 or not 0.0 < confidence < 1.0:
        raise ValueError("resamples must be >= 1 and confidence in (0, 1)")
    rng = np.random.default_rng(seed)
    means = np.array([r.mean() for r in rows])
    k = len(rows)
    pick = rng.integers(0, k, size=(resamples, k))
    sizes = {r.size for r in rows}
    if len(sizes) == 1:  # rectangular: every resample at once
        n = sizes.pop()
        table = np.stack(rows)  # [k, n]
        inner = rng.integers(0, n, size=(resamples, k, n))
        stats = table[pick[..., None], inner].mean(-1).mean(-1)
    else:
        stats = np.empty(resamples)
        for b in range(resamples):
            total = 0.0
            for i in pick[b]:
                r = rows[i]
                total += r[rng.integers(0, r.size, size=r.size)].mean()
            stats[b] = total / k
    tail = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(stats, [tail, 100.0 - tail])
    return Estimate(float(means.mean()), float(low), float(high), k, int(min(r.size for r in rows)))


def paired_difference(
    a: Sequence[Sequence[float]],
    b: Sequence[Sequence[float]],
    **kwargs,
) -> Estimate:
    """:func:`nested_bootstrap` of ``a − b``, paired by training seed (index) and noise seed.

    Raises:
        ValueError: the two tables differ in shape.

    Examples:
        >>> d = paired_difference([[1.0, 2.0], [3.0, 4.0]], [[0.5, 1.5], [2.5, 3.5]])
        >>> (d.mean, d.low, d.high)
        (0.5, 0.5, 0.5)
    """
    ra, rb = _table(a), _table(b)
    if len(ra) != len(rb) or any(x.shape != y.shape for x, y in zip(ra, rb, strict=True)):
        raise ValueError("paired tables need the same training seeds and noise seeds")
    return nested_bootstrap([x - y for x, y in zip(ra, rb, strict=True)], **kwargs)


def win_share(a: Sequence[Sequence[float]], b: Sequence[Sequence[float]], better: str) -> float:
    """Share of training seeds on which ``a``'s mean beats ``b``'s (``better``: ``"lower"`` or
    ``"higher"``), seeds paired by index.

    Examples:
        >>> win_share([[1.0], [3.0]], [[2.0], [2.0]], "lower")
        0.5
    """
    ra, rb = _table(a), _table(b)
    if len(ra) != len(rb):
        raise ValueError("win_share needs the same training seeds")
    if better not in ("lower", "higher"):
        raise ValueError("better must be 'lower' or 'higher'")
    sign = -1.0 if better == "lower" else 1.0
    wins = [sign * (x.mean() - y.mean()) > 0 for x, y in zip(ra, rb, strict=True)]
    return float(np.mean(wins))


def verdict(estimate: Estimate, direction: str, threshold: float = 0.0) -> str:
    """*holds* when the whole interval lies on the claimed side of ``threshold``, *does not
    hold* when it lies wholly on the other side, else *inconclusive*.

    Examples:
        >>> verdict(Estimate(0.2, -0.1, 0.5, 10, 5), "positive")
        'inconclusive'
        >>> verdict(Estimate(0.3, 0.2, 0.4, 10, 5), "negative")
        'does not hold'
        >>> verdict(Estimate(0.4, 0.2, 0.6, 10, 1), "positive", threshold=0.98)
        'does not hold'
    """
    if direction not in DIRECTIONS:
        raise ValueError(f"direction must be one of {DIRECTIONS}")
    if math.isnan(estimate.low) or math.isnan(estimate.high):
        return INCONCLUSIVE
    above, below = estimate.low > threshold, estimate.high < threshold
    if direction == "positive":
        return HOLDS if above else DOES_NOT_HOLD if below else INCONCLUSIVE
    return HOLDS if below else DOES_NOT_HOLD if above else INCONCLUSIVE


__all__ = [
    "CONFIDENCE",
    "DEFAULT_RESAMPLES",
    "DOES_NOT_HOLD",
    "Estimate",
    "HOLDS",
    "INCONCLUSIVE",
    "nested_bootstrap",
    "paired_difference",
    "verdict",
    "win_share",
]
