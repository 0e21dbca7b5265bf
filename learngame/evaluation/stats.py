"""The statistics of every evaluation (pure numpy / scipy / statsmodels, no torch): one copy each.

Data layout: boolean outcomes ``x [S, K]`` (``S`` scenarios, each played with ``K`` true-obstacle draws;
rows are clusters) or paired pairs ``a, b [S, K]`` (two strategies on the same episodes).

- **Design effect** (:func:`design_effect`): the cluster-robust variance of a mean over the ``S K``
  episodes divided by its variance under independence (Rao and Scott's ratio; the same estimator as
  ``statsmodels`` OLS on a constant with ``cov_type="cluster"`` over the naive OLS variance), clamped to
  ``[1, K]``. Where it cannot be estimated (no variation at all: a rate with no events or only events, a
  difference with no discordant pairs or only one direction), it is ``K``: the documented zero/all-event
  rule, **effective n = S scenarios**, as if the K draws were one game.
- **Rates** (:func:`rate`): the Wilson score interval at the effective counts ``k / DEFF`` of
  ``n / DEFF`` (closed form, equal to ``scipy.stats.binomtest(k, n).proportion_ci("wilson")`` at DEFF = 1).
- **Pooled rates** (:func:`pooled_rate`): events per trial over clusters of unequal size (a shield's
  interventions per decision), the same Wilson interval with the ratio estimator's cluster-robust variance.
- **Paired differences** (:func:`paired_difference`): ``mean(a) - mean(b)`` with **Tango's score
  interval** (Tango 1998, the asymptotic score interval for a difference of paired proportions; it does not
  condition on the number of discordant pairs) computed on the Rao-Scott effective table (every count
  divided by the difference's design effect); the **exact McNemar p** (two-sided binomial test of the
  discordant pairs at 1/2: ``scipy.stats.binomtest``; with DEFF > 1 the same binomial tail at the effective
  discordant counts, :func:`mcnemar_p`); ``"no discordant pairs"`` where there are none (no interval is
  printed then: there is no variation to put one on).
- **Equivalence** (:func:`tost`): two one-sided Tango score tests against ``-margin`` and ``+margin``;
  equivalent at 5% when ``p_tost < 0.05`` (equivalently: the 90% interval lies inside the margins).
- **Multiplicity** (:func:`holm`): Holm's step-down adjustment over one report's family of confirmatory
  comparisons (``statsmodels.stats.multitest.multipletests(method="holm")``).
- **Means of episode scores** (:func:`cluster_mean`): a mean with a cluster-robust t interval over
  scenarios (``S - 1`` degrees of freedom), for scores that are not one boolean (a difference of
  differences, the RCS exposure).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

CONFIDENCE = 0.95
NO_DISCORDANT = "no discordant pairs"


def _z(confidence: float) -> float:
    from scipy.stats import norm

    return float(norm.ppf(0.5 + confidence / 2))


# ------------------------------------------------------------------------------------------ design effect


def design_effect(x: np.ndarray) -> float:
    """Rao-Scott design effect of the mean of ``x [S, K]`` (clusters = rows), in ``[1, K]``; ``K`` where the
    variance is 0 (the zero/all-event rule: effective n = S)."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"design_effect: expected [S, K], got shape {x.shape}")
    S, K = x.shape
    if K == 1:
        return 1.0
    n = S * K
    e = x - x.mean()
    ss = float((e**2).sum())
    if ss <= 1e-12 * n or S < 2:
        return float(K)
    v_naive = ss / (n - 1) / n
    v_cluster = S / (S - 1) * float((e.sum(1) ** 2).sum()) / n**2
    return float(min(max(v_cluster / v_naive, 1.0), K))


# ----------------------------------------------------------------------------------------------- rates


def wilson(k: float, n: float, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of ``k`` events in ``n`` trials (real-valued counts allowed); ``nan`` for n = 0."""
    if n <= 0:
        return float("nan"), float("nan")
    z = _z(confidence)
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z / den * math.sqrt(max(p * (1 - p) / n + z * z / (4 * n * n), 0.0))
    return max(0.0, min(c - h, p)), min(1.0, max(c + h, p))  # rounding never puts p outside


def rate(x: np.ndarray, confidence: float = CONFIDENCE) -> dict[str, float]:
    """Rate of the boolean outcomes ``x [S, K]`` with its Wilson interval at the effective sample size."""
    x = np.asarray(x, dtype=bool)
    if x.ndim == 1:
        x = x[:, None]
    n, k = x.size, int(x.sum())
    deff = design_effect(x) if n else 1.0
    lo, hi = wilson(k / deff, n / deff, confidence)
    return {"k": k, "n": n, "rate": k / n if n else float("nan"), "lo": lo, "hi": hi, "deff": deff,
            "n_eff": n / deff}


def pooled_rate(k: np.ndarray, n: np.ndarray, confidence: float = CONFIDENCE) -> dict[str, float]:
    """Events per trial pooled over clusters of unequal size, ``sum k / sum n`` (e.g. a shield's interventions per
    decision, each scenario a cluster of decisions), with the Wilson interval at the effective counts.

    ``k, n``: events and trials per cluster ``[S]`` (``[S, K]`` is summed over its rows first). The design effect
    is the cluster-robust (linearised ratio-estimator) variance ``S/(S-1) sum_s (k_s - R n_s)^2 / N^2`` over the
    binomial ``R (1 - R) / (N - 1)``, clamped to ``[1, N / S]``; ``N / S`` where the rate is 0 or 1 (effective
    n = S clusters: the zero/all-event rule of :func:`rate`). With ``n_s = K`` for every cluster this is
    :func:`rate` of the ``[S, K]`` booleans. ``se``: the cluster-robust standard error of the ratio.
    """
    k, n = np.asarray(k, dtype=float), np.asarray(n, dtype=float)
    if k.shape != n.shape:
        raise ValueError(f"pooled_rate: shapes differ, {k.shape} vs {n.shape}")
    if k.ndim == 2:
        k, n = k.sum(1), n.sum(1)
    if (k < 0).any() or (k > n).any():
        raise ValueError("pooled_rate: needs 0 <= k <= n in every cluster")
    S, N, total = k.size, float(n.sum()), float(k.sum())
    if N <= 0:
        return {"k": total, "n": N, "rate": float("nan"), "lo": float("nan"), "hi": float("nan"), "deff": float("nan"),
                "n_eff": 0.0, "se": float("nan")}
    R = total / N
    cap = N / S
    v_cluster = S / (S - 1) * float(((k - R * n) ** 2).sum()) / N**2 if S >= 2 else float("nan")
    if cap <= 1:
        deff = 1.0
    elif R * (1 - R) <= 1e-12 or S < 2:
        deff = cap
    else:
        deff = float(min(max(v_cluster / (R * (1 - R) / (N - 1)), 1.0), cap))
    lo, hi = wilson(total / deff, N / deff, confidence)
    return {"k": total, "n": N, "rate": R, "lo": lo, "hi": hi, "deff": deff, "n_eff": N / deff,
            "se": math.sqrt(v_cluster) if S >= 2 else float("nan")}


# ------------------------------------------------------------------------------------- paired differences


def _tango_score(b: float, c: float, n: float, delta: float) -> float:
    """Tango's score statistic of ``H0: p_b - p_c = delta`` (``b``: pairs with the event under the first
    strategy only, ``c``: under the second only, ``n`` pairs); the constrained MLE in closed form."""
    A = 2 * n
    B = -b - c + (2 * n - b + c) * delta
    C = -c * delta * (1 - delta)
    q21 = (math.sqrt(max(B * B - 4 * A * C, 0.0)) - B) / (2 * A)
    var = n * (2 * q21 + delta * (1 - delta))
    num = b - c - n * delta
    if var <= 0:
        return 0.0 if abs(num) < 1e-12 else math.copysign(math.inf, num)
    return num / math.sqrt(var)


def tango_interval(b: float, c: float, n: float, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Tango's score interval for ``(b - c) / n`` (real-valued counts allowed: Rao-Scott effective tables)."""
    from scipy.optimize import brentq

    if n <= 0:
        return float("nan"), float("nan")
    z = _z(confidence)
    d = (b - c) / n
    lo = -1.0 if _tango_score(b, c, n, -1.0 + 1e-12) <= z else brentq(
        lambda t: _tango_score(b, c, n, t) - z, -1.0 + 1e-12, d, xtol=1e-12)
    hi = 1.0 if _tango_score(b, c, n, 1.0 - 1e-12) >= -z else brentq(
        lambda t: _tango_score(b, c, n, t) + z, d, 1.0 - 1e-12, xtol=1e-12)
    return float(lo), float(hi)


def mcnemar_p(b: float, c: float) -> float:
    """Exact McNemar p (two-sided): ``2 P(X <= min(b, c))``, ``X ~ Bin(b + c, 1/2)``, capped at 1.

    For integer counts this is ``scipy.stats.binomtest(b, b + c, 0.5).pvalue``; for the effective
    (real-valued) counts of a clustered design the same tail through the regularized incomplete beta.
    """
    m = b + c
    if m <= 0:
        return 1.0
    if float(b).is_integer() and float(c).is_integer():
        from scipy.stats import binomtest

        return float(binomtest(int(b), int(m), 0.5).pvalue)
    from scipy.special import betainc

    k = min(b, c)
    if k >= m / 2:
        return 1.0
    return float(min(1.0, 2 * betainc(m - k, k + 1, 0.5)))


def paired_difference(a: np.ndarray, b: np.ndarray, confidence: float = CONFIDENCE) -> dict[str, float | int | str]:
    """``mean(a) - mean(b)`` of paired booleans ``[S, K]``: Tango score interval and exact McNemar p on the
    Rao-Scott effective table (module docstring); ``note = "no discordant pairs"`` where none differ."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    if a.shape != b.shape:
        raise ValueError(f"paired_difference: shapes differ, {a.shape} vs {b.shape}")
    if a.ndim == 1:
        a, b = a[:, None], b[:, None]
    n = a.size
    n10, n01 = int((a & ~b).sum()), int((~a & b).sum())
    diff = (n10 - n01) / n if n else float("nan")
    out: dict[str, float | int | str] = {"a": float(a.mean()) if n else float("nan"),
                                         "b": float(b.mean()) if n else float("nan"), "diff": diff,
                                         "n": n, "n10": n10, "n01": n01, "discordant": n10 + n01}
    if n == 0:
        return {**out, "lo": float("nan"), "hi": float("nan"), "p": float("nan"), "deff": float("nan"), "note": "no episodes"}
    deff = design_effect(a.astype(float) - b.astype(float))
    lo, hi = tango_interval(n10 / deff, n01 / deff, n / deff, confidence)
    out.update({"lo": lo, "hi": hi, "p": mcnemar_p(n10 / deff, n01 / deff), "deff": deff, "n_eff": n / deff,
                "note": NO_DISCORDANT if n10 + n01 == 0 else ""})
    return out


def tost(a: np.ndarray, b: np.ndarray, margin: float) -> dict[str, float | bool]:
    """Equivalence of paired rates within ``+-margin``: two one-sided Tango score tests on the effective table.

    ``p = max(p_lower, p_upper)``; ``equivalent`` at 5% when ``p < 0.05`` (the 90% interval inside the margins).
    """
    from scipy.stats import norm

    if not margin > 0:
        raise ValueError(f"tost: margin must be > 0, got {margin}")
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    if a.ndim == 1:
        a, b = a[:, None], b[:, None]
    n = a.size
    n10, n01 = int((a & ~b).sum()), int((~a & b).sum())
    deff = design_effect(a.astype(float) - b.astype(float))
    bb, cc, nn = n10 / deff, n01 / deff, n / deff
    lo_m, hi_m = max(-margin, -1 + 1e-12), min(margin, 1 - 1e-12)
    p_lower = float(norm.sf(_tango_score(bb, cc, nn, lo_m)))  # H0: diff <= -margin
    p_upper = float(norm.cdf(_tango_score(bb, cc, nn, hi_m)))  # H0: diff >= +margin
    lo90, hi90 = tango_interval(bb, cc, nn, 0.90)
    p = max(p_lower, p_upper)
    return {"margin": margin, "p_lower": p_lower, "p_upper": p_upper, "p": p, "lo90": lo90, "hi90": hi90,
            "equivalent": bool(p < 0.05)}


# --------------------------------------------------------------------------------------- multiplicity


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (``statsmodels.stats.multitest.multipletests``); NaN stays NaN."""
    p = np.asarray(list(pvalues), dtype=float)
    out = np.full(p.shape, np.nan)
    ok = np.isfinite(p)
    if ok.any():
        from statsmodels.stats.multitest import multipletests

        out[ok] = multipletests(p[ok], method="holm")[1]
    return [float(v) for v in out]


# ----------------------------------------------------------------------------------- means of scores


def cluster_mean(x: np.ndarray, confidence: float = CONFIDENCE) -> dict[str, float | str]:
    """Mean of episode scores ``x [S, K]`` with a cluster-robust t interval over scenarios (``S - 1`` df).

    ``note = "no variation"`` (and no interval) where every score is the same.
    """
    from scipy.stats import t as student

    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    S, K = x.shape
    n = S * K
    if n == 0:
        return {"mean": float("nan"), "lo": float("nan"), "hi": float("nan"), "se": float("nan"), "p": float("nan"),
                "note": "no episodes"}
    m = float(x.mean())
    e = x - m
    if S < 2 or float(np.abs(e).max()) < 1e-15:
        return {"mean": m, "lo": m, "hi": m, "se": 0.0, "p": 1.0 if abs(m) < 1e-15 else 0.0,
                "note": "no variation" if S >= 2 else "one scenario"}
    se = math.sqrt(S / (S - 1) * float((e.sum(1) ** 2).sum())) / n
    q = float(student.ppf(0.5 + confidence / 2, S - 1))
    p = float(2 * student.sf(abs(m) / se, S - 1)) if se > 0 else (1.0 if m == 0 else 0.0)
    return {"mean": m, "lo": m - q * se, "hi": m + q * se, "se": se, "p": p, "note": ""}


def median_ci(x: np.ndarray, confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """``(median, low, high)``: distribution-free order-statistic interval of a median (binomial ranks)."""
    from scipy.stats import binom

    v = np.sort(np.asarray(x, dtype=float).ravel())
    n = v.size
    if n == 0:
        return (float("nan"),) * 3
    med = float(np.median(v))
    j = int(binom.ppf((1 - confidence) / 2, n, 0.5))
    if j < 1:
        return med, float("nan"), float("nan")
    return med, float(v[j - 1]), float(v[n - j])


def quantiles(x, qs: Sequence[float]) -> list[float]:
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return [float("nan")] * len(qs)
    return [float(v) for v in np.quantile(x, qs)]


__all__ = [
    "CONFIDENCE", "NO_DISCORDANT", "cluster_mean", "design_effect", "holm", "mcnemar_p", "median_ci",
    "paired_difference", "pooled_rate", "quantiles", "rate", "tango_interval", "tost", "wilson",
]
