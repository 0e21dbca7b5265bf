"""learngame.evaluation.stats against independent implementations: scipy's Wilson interval and binomial test,
a numeric-likelihood Tango score interval (the constrained MLE by 1-D optimisation, the interval by a grid
scan and bisection instead of the closed form and brentq), statsmodels' cluster-robust variance for the
design effect, and Holm's step-down written out."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from scipy.stats import binomtest, norm

from learngame.evaluation import stats as st

Z = norm.ppf(0.975)


# ------------------------------------------------------------------------------- independent references


def _profile_q21(b: float, c: float, n: float, delta: float) -> float:
    """Constrained MLE of p21 under p12 - p21 = delta, by maximising the multinomial log-likelihood."""
    lo = max(0.0, -delta) + 1e-13
    hi = (1 - delta) / 2 - 1e-13
    if hi <= lo:
        return max(0.0, -delta)
    d = n - b - c

    def nll(q: float) -> float:
        out = 0.0
        for cnt, p in ((b, q + delta), (c, q), (d, 1 - 2 * q - delta)):
            if cnt > 0:
                out -= cnt * math.log(max(p, 1e-300))
        return out

    r = minimize_scalar(nll, bounds=(lo, hi), method="bounded", options={"xatol": 1e-13})
    q = float(r.x)
    for edge in (lo, hi):  # the maximum can sit on the boundary
        if nll(edge) < nll(q):
            q = edge
    return q


def _score(b, c, n, delta):
    q = _profile_q21(b, c, n, delta)
    var = n * (2 * q + delta * (1 - delta))
    num = b - c - n * delta
    return num / math.sqrt(var) if var > 0 else (0.0 if abs(num) < 1e-12 else math.copysign(math.inf, num))


def _reference_tango(b, c, n):
    """Grid scan of |Z| <= z, then bisection of each end."""
    grid = np.linspace(-1 + 1e-9, 1 - 1e-9, 801)
    inside = np.array([abs(_score(b, c, n, t)) <= Z for t in grid])
    idx = np.nonzero(inside)[0]
    assert idx.size, "empty interval"

    def refine(i_out, i_in):
        x_out, x_in = grid[i_out], grid[i_in]
        for _ in range(60):
            mid = (x_out + x_in) / 2
            if abs(_score(b, c, n, mid)) <= Z:
                x_in = mid
            else:
                x_out = mid
        return x_in

    lo = grid[idx[0]] if idx[0] == 0 else refine(idx[0] - 1, idx[0])
    hi = grid[idx[-1]] if idx[-1] == grid.size - 1 else refine(idx[-1] + 1, idx[-1])
    return (-1.0 if idx[0] == 0 else lo), (1.0 if idx[-1] == grid.size - 1 else hi)


def _statsmodels_deff(x: np.ndarray) -> float:
    import statsmodels.api as sm

    S, K = x.shape
    y = x.ravel().astype(float)
    groups = np.repeat(np.arange(S), K)
    X = np.ones((y.size, 1))
    naive = sm.OLS(y, X).fit().bse[0] ** 2
    robust = sm.OLS(y, X).fit(cov_type="cluster", cov_kwds={"groups": groups}).bse[0] ** 2
    return float(min(max(robust / naive, 1.0), K))


def _pairs(S: int, K: int, n11: int, n10: int, n01: int, rng=None) -> tuple[np.ndarray, np.ndarray]:
    """Paired booleans [S, K] with the given cell counts (the rest n00), optionally shuffled over episodes."""
    n = S * K
    a = np.array([1] * n11 + [1] * n10 + [0] * n01 + [0] * (n - n11 - n10 - n01), bool)
    b = np.array([1] * n11 + [0] * n10 + [1] * n01 + [0] * (n - n11 - n10 - n01), bool)
    if rng is not None:
        perm = rng.permutation(n)
        a, b = a[perm], b[perm]
    return a.reshape(S, K), b.reshape(S, K)


# ------------------------------------------------------------------------------------------------ rates


@pytest.mark.parametrize("k,n", [(0, 10), (3, 10), (41, 64), (64, 64), (7, 200), (1, 1)])
def test_wilson_equals_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert st.wilson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)
    r = st.rate(np.arange(n) < k)  # K = 1: the plain interval
    assert (r["k"], r["n"], r["deff"]) == (k, n, 1.0) and (r["lo"], r["hi"]) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_zero_and_all_event_rule_is_effective_n_S():
    x = np.zeros((64, 2), bool)  # no event in 64 scenarios x 2 draws: the interval of 0 of 64, not of 128
    r = st.rate(x)
    assert r["deff"] == 2.0 and r["n_eff"] == 64.0
    assert r["hi"] == pytest.approx(Z**2 / (64 + Z**2)) and r["hi"] == pytest.approx(0.0566, abs=5e-4)
    r1 = st.rate(~x)
    assert r1["lo"] == pytest.approx(1 - r["hi"]) and r1["hi"] == 1.0


def test_design_effect_against_statsmodels_cluster_variance():
    rng = np.random.default_rng(0)
    for S, K in ((30, 2), (64, 4), (12, 3)):
        for _ in range(3):
            x = rng.random((S, K)) < rng.random((S, 1))
            assert st.design_effect(x) == pytest.approx(_statsmodels_deff(x), rel=1e-9)
    same = np.repeat(rng.random((20, 1)) < 0.4, 3, 1)  # identical within each scenario: one game's information
    assert st.design_effect(same) == pytest.approx(3.0)
    r = st.rate(same)
    ci = binomtest(int(same[:, 0].sum()), 20).proportion_ci(method="wilson")
    assert (r["lo"], r["hi"]) == pytest.approx((ci.low, ci.high))
    assert st.design_effect(np.tile([[True, False]], (20, 1))) == 1.0  # anti-correlated: clamped at 1


# ---------------------------------------------------------------------------------- paired differences

CASES = [  # (S, K, n11, n10, n01): 12 cases, K = 1 and K > 1, no discordant pair, all pairs discordant
    (128, 1, 20, 7, 1), (128, 1, 30, 0, 0), (40, 1, 0, 40, 0), (40, 1, 0, 0, 40), (100, 1, 10, 29, 1),
    (64, 1, 5, 3, 4), (20, 1, 2, 1, 0), (160, 1, 50, 40, 20),
    (64, 2, 20, 7, 1), (64, 2, 0, 128, 0), (32, 4, 10, 30, 6), (16, 3, 0, 0, 0),
]


@pytest.mark.parametrize("S,K,n11,n10,n01", CASES)
def test_paired_difference_against_numeric_likelihood(S, K, n11, n10, n01):
    rng = np.random.default_rng(S * 7 + K)
    a, b = _pairs(S, K, n11, n10, n01, rng if K > 1 else None)
    d = st.paired_difference(a, b)
    n = S * K
    assert d["diff"] == pytest.approx((n10 - n01) / n) and (d["n10"], d["n01"]) == (n10, n01)
    deff = 1.0 if K == 1 else (K if n10 + n01 in (0,) or (n10 == n or n01 == n) else _statsmodels_deff(
        a.astype(float) - b.astype(float)))
    assert d["deff"] == pytest.approx(deff, rel=1e-9)
    lo, hi = _reference_tango(n10 / deff, n01 / deff, n / deff)
    assert (d["lo"], d["hi"]) == pytest.approx((lo, hi), abs=2e-7)
    assert d["lo"] <= d["diff"] <= d["hi"]
    assert d["note"] == ("no discordant pairs" if n10 + n01 == 0 else "")
    if K == 1:
        p_ref = 1.0 if n10 + n01 == 0 else binomtest(n10, n10 + n01, 0.5).pvalue
        assert d["p"] == pytest.approx(p_ref, rel=1e-12)


def test_tango_known_case_and_unconditional_width():
    # Q = 0.5 of the old acceptance table: 29 vs 1 of 256, where the conditional interval was [-11.7, -7.7] pp
    a, b = _pairs(256, 1, 15, 1, 29)
    d = st.paired_difference(a, b)
    assert d["diff"] == pytest.approx(-28 / 256)
    assert d["lo"] < -0.14 and -0.08 < d["hi"] < -0.06  # unconditional: wider than the conditional one
    # all discordant in one direction: the upper end is 1
    a, b = _pairs(40, 1, 0, 40, 0)
    assert st.paired_difference(a, b)["hi"] == 1.0


def test_mcnemar_real_valued_counts_continue_the_exact_test():
    for b, c in ((7, 1), (29, 1), (3, 3), (0, 5), (12, 4)):
        assert st.mcnemar_p(b, c) == pytest.approx(binomtest(b, b + c, 0.5).pvalue, rel=1e-12)
        # the real-valued branch (a hair off the integers) agrees
        assert st.mcnemar_p(b + 1e-9, c - 1e-9 if c > 0 else 0.0) == pytest.approx(
            binomtest(b, b + c, 0.5).pvalue, rel=1e-5)
    assert st.mcnemar_p(0, 0) == 1.0
    assert st.mcnemar_p(7 / 1.5, 1 / 1.5) > st.mcnemar_p(7, 1)  # fewer effective pairs: larger p


def test_tost_equivalence_matches_the_90_interval():
    a, b = _pairs(256, 1, 30, 5, 4)
    t = st.tost(a, b, 0.05)
    assert t["equivalent"] == (t["lo90"] > -0.05 and t["hi90"] < 0.05)
    assert t["equivalent"]
    far = st.tost(*_pairs(256, 1, 30, 25, 4), 0.05)
    assert not far["equivalent"] and far["p"] > 0.5
    with pytest.raises(ValueError):
        st.tost(a, b, 0.0)


def test_holm_step_down_written_out():
    p = [0.01, 0.04, 0.03, 0.005, float("nan"), 0.2]
    got = st.holm(p)
    finite = [(v, i) for i, v in enumerate(p) if math.isfinite(v)]
    order = sorted(finite)
    m = len(order)
    ref = [float("nan")] * len(p)
    running = 0.0
    for rank, (v, i) in enumerate(order):
        running = max(running, min(1.0, (m - rank) * v))
        ref[i] = running
    assert np.allclose(got, ref, equal_nan=True)


def test_cluster_mean_interval():
    rng = np.random.default_rng(3)
    x = rng.integers(-2, 3, (40, 3)).astype(float)
    r = st.cluster_mean(x)
    totals = (x - x.mean()).sum(1)
    se = math.sqrt(40 / 39 * (totals**2).sum()) / x.size
    from scipy.stats import t

    assert r["mean"] == pytest.approx(x.mean()) and r["se"] == pytest.approx(se)
    assert r["hi"] - r["mean"] == pytest.approx(t.ppf(0.975, 39) * se)
    import statsmodels.api as sm

    fit = sm.OLS(x.ravel(), np.ones((x.size, 1))).fit(cov_type="cluster", cov_kwds={"groups": np.repeat(np.arange(40), 3)})
    assert r["se"] == pytest.approx(fit.bse[0], rel=1e-9)
    z = st.cluster_mean(np.zeros((10, 2)))
    assert z["note"] == "no variation" and z["lo"] == z["hi"] == 0.0
