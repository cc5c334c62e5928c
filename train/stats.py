"""Student-t confidence intervals (no scipy needed)."""

from __future__ import annotations

import math
from collections.abc import Sequence


def t_quantile(p: float, df: int) -> float:
    """Quantile of Student's t distribution (bisection on its CDF).

    :param p: probability in (0, 1).
    :param df: degrees of freedom (>= 1).
    """
    if not 0.0 < p < 1.0 or df < 1:
        raise ValueError(f"t_quantile needs 0 < p < 1 and df >= 1; got p={p}, df={df}")
    if p < 0.5:
        return -t_quantile(1.0 - p, df)

    def cdf(x: float) -> float:
        return 0.5 + _t_integral(x, df)

    lo, hi = 0.0, 1.0
    while cdf(hi) < p:
        hi *= 2.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if cdf(mid) < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _t_integral(x: float, df: int, n: int = 2000) -> float:
    """Integral of the t pdf from 0 to x (Simpson's rule on the substitution x = sqrt(df) tan(u))."""
    log_c = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)
    # with x = sqrt(df) tan(u): pdf dx = C sqrt(df) cos(u)^(df-1) du
    top = math.atan(x / math.sqrt(df))
    h = top / n
    total = 0.0
    for i in range(n + 1):
        u = i * h
        f = math.cos(u) ** (df - 1)
        total += f * (1 if i in (0, n) else (4 if i % 2 else 2))
    return math.exp(log_c) * math.sqrt(df) * total * h / 3.0


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """Mean and the two ends of its ``level`` confidence interval (t distribution over the values).

    One value gives an interval of NaN width; NaN values are left out.

    :param values: per-episode (or per-seed) figures.
    :param level: confidence level.
    """
    xs = [float(v) for v in values if not math.isnan(float(v))]
    if not xs:
        return math.nan, math.nan, math.nan
    m = sum(xs) / len(xs)
    if len(xs) < 2:
        return m, math.nan, math.nan
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))
    half = t_quantile(0.5 + level / 2, len(xs) - 1) * sd / math.sqrt(len(xs))
    return m, m - half, m + half
