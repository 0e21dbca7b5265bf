"""95% intervals for the benchmark rows (scipy.stats): rates, ratios of mean times, proportions."""

from __future__ import annotations

import math

import numpy as np


def mean_ci(x, level: float = 0.95) -> tuple[float, float, float]:
    """Mean and its t-interval (``nan`` bounds for fewer than 2 values)."""
    from scipy import stats

    x = np.asarray(x, dtype=float)
    m = float(x.mean())
    if x.size < 2:
        return m, math.nan, math.nan
    h = float(stats.sem(x) * stats.t.ppf(0.5 + level / 2, x.size - 1))
    return m, m - h, m + h


def rate_ci(times, per: int = 1, level: float = 0.95, n_resamples: int = 4000, seed: int = 0) -> tuple[float, float, float]:
    """Decisions/s ``per / mean(times)``: a percentile bootstrap of the mean time for samples of >= 8 (e.g.
    per-instance times), a t-interval of log time for a few repetitions (stays positive; point = mean)."""
    from scipy import stats

    x = np.asarray(times, dtype=float)
    r = per / float(x.mean())
    if x.size < 2:
        return r, math.nan, math.nan
    if x.size >= 8:
        res = stats.bootstrap((x,), lambda a: per / a.mean(), vectorized=False, n_resamples=n_resamples,
                              confidence_level=level, method="percentile", rng=np.random.default_rng(seed))
        return r, float(res.confidence_interval.low), float(res.confidence_interval.high)
    lx = np.log(x)
    h = float(stats.sem(lx) * stats.t.ppf(0.5 + level / 2, x.size - 1))
    return r, r * math.exp(-h), r * math.exp(h)


def ratio_ci(num, den, paired: bool = False, level: float = 0.95, n_resamples: int = 4000,
             seed: int = 0) -> tuple[float, float, float]:
    """``mean(num) / mean(den)`` with a percentile-bootstrap interval (``scipy.stats.bootstrap``).

    ``paired``: the same instances in both samples (resampled together). A sample of one value is held
    fixed (only the other is resampled)."""
    from scipy import stats

    num, den = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    r = float(num.mean() / den.mean())
    rng = np.random.default_rng(seed)
    if paired:
        if num.size < 2:
            return r, math.nan, math.nan
        res = stats.bootstrap((num, den), lambda a, b: a.mean() / b.mean(), paired=True, vectorized=False,
                              n_resamples=n_resamples, confidence_level=level, method="percentile", rng=rng)
    elif num.size >= 2 and den.size >= 2:
        res = stats.bootstrap((num, den), lambda a, b: a.mean() / b.mean(), vectorized=False,
                              n_resamples=n_resamples, confidence_level=level, method="percentile", rng=rng)
    elif num.size >= 2:
        d = den.mean()
        res = stats.bootstrap((num,), lambda a: a.mean() / d, vectorized=False, n_resamples=n_resamples,
                              confidence_level=level, method="percentile", rng=rng)
    elif den.size >= 2:
        n = num.mean()
        res = stats.bootstrap((den,), lambda b: n / b.mean(), vectorized=False, n_resamples=n_resamples,
                              confidence_level=level, method="percentile", rng=rng)
    else:
        return r, math.nan, math.nan
    ci = res.confidence_interval
    return r, float(ci.low), float(ci.high)


def paired_log_ratio_ci(num, den, level: float = 0.95) -> tuple[float, float, float]:
    """Geometric mean of the paired ratios ``num_i / den_i`` (interleaved repetitions) with a t-interval of
    the log ratio; ``nan`` bounds for a single pair."""
    from scipy import stats

    lr = np.log(np.asarray(num, dtype=float) / np.asarray(den, dtype=float))
    r = float(math.exp(lr.mean()))
    if lr.size < 2:
        return r, math.nan, math.nan
    h = float(stats.sem(lr) * stats.t.ppf(0.5 + level / 2, lr.size - 1))
    return r, r * math.exp(-h), r * math.exp(h)


def proportion_ci(k: int, n: int, level: float = 0.95) -> tuple[float, float, float]:
    """Share ``k / n`` with its Clopper-Pearson interval (``scipy.stats.binomtest(...).proportion_ci``)."""
    from scipy import stats

    if n == 0:
        return math.nan, math.nan, math.nan
    ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=level, method="exact")
    return k / n, float(ci.low), float(ci.high)


def fmt(v: tuple[float, float, float], spec: str = ".3g") -> str:
    """``value [lo, hi]``."""
    m, lo, hi = v
    if lo != lo:
        return format(m, spec)
    return f"{format(m, spec)} [{format(lo, spec)}, {format(hi, spec)}]"


def paired_difference_ci(a, b, level: float = 0.95) -> tuple[float, float, float]:
    """``mean(a) - mean(b)`` of paired booleans with Newcombe's hybrid score interval (Newcombe 1998, method 10:
    Wilson intervals of both margins combined with the correlation of the pairs); pairs are taken as
    independent."""
    from scipy import stats

    a, b = np.asarray(a, bool).ravel(), np.asarray(b, bool).ravel()
    n = a.size
    if n == 0:
        return math.nan, math.nan, math.nan
    n11, n10, n01, n00 = (int((a & b).sum()), int((a & ~b).sum()), int((~a & b).sum()), int((~a & ~b).sum()))
    z = float(stats.norm.ppf(0.5 + level / 2))

    def wilson(k: int) -> tuple[float, float, float]:
        p = k / n
        c = (p + z * z / (2 * n)) / (1 + z * z / n)
        h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        return p, c - h, c + h

    p1, l1, u1 = wilson(n11 + n10)
    p2, l2, u2 = wilson(n11 + n01)
    den = (n11 + n10) * (n01 + n00) * (n11 + n01) * (n10 + n00)
    phi = (n11 * n00 - n10 * n01) / math.sqrt(den) if den > 0 else 0.0
    d = p1 - p2
    lo = d - math.sqrt(max((p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2, 0.0))
    hi = d + math.sqrt(max((u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2, 0.0))
    return d, lo, hi


def mcnemar_p(a, b) -> float:
    """Exact McNemar p of paired booleans (two-sided binomial test of the discordant pairs at 1/2)."""
    from scipy import stats

    a, b = np.asarray(a, bool).ravel(), np.asarray(b, bool).ravel()
    n10, n01 = int((a & ~b).sum()), int((~a & b).sum())
    return 1.0 if n10 + n01 == 0 else float(stats.binomtest(n10, n10 + n01, 0.5).pvalue)
