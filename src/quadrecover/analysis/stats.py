"""Small statistics for campaign reports: binomial confidence intervals and summaries.

The success rate of a campaign is a binomial proportion k/n. Its 95 % interval is the
Wilson score interval (Wilson 1927), which stays inside [0, 1] and behaves at k = 0 or
k = n, unlike the normal ("Wald") interval:

    centre = (p̂ + z²/2n) / (1 + z²/n)
    half   = z / (1 + z²/n) · sqrt(p̂ (1 − p̂) / n + z² / 4n²)

with p̂ = k/n and z the two-sided standard-normal quantile of the confidence level
(1.959964 for 95 %). It is computed by scipy
(``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import binomtest


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval (lo, hi) of the proportion k/n; (0, 1) when n == 0."""
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return 0.0, 1.0
    # the interval does not depend on the test's p; p = k/n skips its two-sided p-value search
    ci = binomtest(int(k), int(n), p=k / n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


@dataclass(frozen=True, slots=True)
class Proportion:
    """k successes out of n with a Wilson interval at `confidence`."""

    k: int
    n: int
    lo: float
    hi: float
    confidence: float = 0.95

    @property
    def rate(self) -> float:
        return self.k / self.n if self.n else float("nan")

    def excludes(self, p0: float) -> str:
        """'above', 'below' or 'consistent' against the reference proportion p0."""
        if self.n and self.lo > p0:
            return "above"
        if self.n and self.hi < p0:
            return "below"
        return "consistent"


def proportion(k: int, n: int, confidence: float = 0.95) -> Proportion:
    lo, hi = wilson_interval(k, n, confidence)
    return Proportion(int(k), int(n), lo, hi, confidence)


def summary(values) -> dict[str, float]:
    """n, mean, median, p10, p90, min, max of the finite entries of `values` (NaN when empty)."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        nan = float("nan")
        return {"n": 0, "mean": nan, "median": nan, "p10": nan, "p90": nan, "min": nan, "max": nan}
    return {
        "n": int(x.size),
        "mean": float(np.mean(x)),
        "median": float(np.median(x)),
        "p10": float(np.percentile(x, 10)),
        "p90": float(np.percentile(x, 90)),
        "min": float(np.min(x)),
        "max": float(np.max(x)),
    }
