"""Metrics of evaluation episodes: outcome counts and rates, paired comparisons, deception gain, value of
information, RCS exposure. The statistics themselves are :mod:`learngame.evaluation.stats`.

Episodes arrive as TensorDicts ``[E]`` (``E = S K``, row ``e = s K + k``: scenario ``s``, true-rho draw ``k``)
with ``outcome``, ``t_end``, ``clear_p``, ``clear_e`` and ``risk``; every statistic reshapes them to
``[S, K]`` so that scenarios are the clusters.
"""

from __future__ import annotations

import numpy as np
from torch import Tensor

from learngame.evaluation import stats as st
from learngame.game.events import EVENTS, Outcome, outcome_counts

CONFIDENCE = st.CONFIDENCE
OUTCOME_NAMES = EVENTS
"""``capture``, ``pursuer_collision``, ``evader_collision``, ``timeout``."""


def grid(x: Tensor, S: int, K: int) -> np.ndarray:
    """Episode values ``[E]`` as ``[S, K]`` (scenario rows)."""
    return np.asarray(x.reshape(S, K).cpu())


def outcome_rates(outcome: Tensor, S: int, K: int) -> dict[str, dict[str, float]]:
    """Per outcome: ``{"k", "n", "rate", "lo", "hi", "deff", "n_eff"}`` (:func:`learngame.evaluation.stats.rate`)."""
    return {o.name: st.rate(grid(outcome == int(o), S, K)) for o in Outcome.events()}


def pairing_metrics(ep, S: int, K: int) -> dict[str, float]:
    """Metrics of one pairing from its episodes: outcome rates with intervals, capture time, clearance, risk."""
    out: dict[str, float] = {"episodes": S * K}
    for name, r in outcome_rates(ep["outcome"], S, K).items():
        out[f"{name}_k"], out[f"{name}_rate"], out[f"{name}_lo"], out[f"{name}_hi"] = r["k"], r["rate"], r["lo"], r["hi"]
        out[f"{name}_deff"] = r["deff"]
    oc = ep["outcome"]
    t_cap = np.asarray(ep["t_end"][oc == Outcome.capture].cpu(), dtype=float)
    q25, q50, q75 = st.quantiles(t_cap, (0.25, 0.5, 0.75))
    out.update({"capture_time_median": q50, "capture_time_q25": q25, "capture_time_q75": q75})
    t_col = np.asarray(ep["t_end"][oc == Outcome.pursuer_collision].cpu(), dtype=float)
    out["pursuer_collision_time_median"] = st.quantiles(t_col, (0.5,))[0]  # when he hits it (the risk grows like t^2)
    for who in ("p", "e"):
        c = np.asarray(ep[f"clear_{who}"].cpu(), dtype=float)
        out[f"min_clearance_{who}_median"] = st.quantiles(c, (0.5,))[0]
        out[f"min_clearance_{who}_min"] = float(c.min())
    risk = grid(ep["risk"].double(), S, K)
    r = st.cluster_mean(risk)
    out["risk_mean"], out["risk_lo"], out["risk_hi"] = r["mean"], max(0.0, r["lo"]), r["hi"]  # a mean of values >= 0
    out["risk_median"] = st.quantiles(risk, (0.5,))[0]
    return out


def difference(a: Tensor, b: Tensor, S: int, K: int) -> dict[str, float | int | str]:
    """``rate(a) - rate(b)`` of paired boolean episodes ``[E]``: Tango interval, exact McNemar p, note."""
    return st.paired_difference(grid(a, S, K), grid(b, S, K))


def compare_rows(a, b, S: int, K: int, player: str = "pursuer") -> dict[str, float | int | str]:
    """Paired comparison of two pairings' episodes (same rows): agreement and every outcome's difference.

    For evaders (``player = "evader"``) also the pursuer-collision difference on the episodes where NEITHER
    evader collided (``pursuer_collision_survived_*``): an evader that stops crashing lives long enough for
    the pursuer to hit the obstacle, and this conditional difference tells that survivorship apart.
    """
    oa, ob = a["outcome"], b["outcome"]
    out: dict[str, float | int | str] = {}
    agree = st.rate(grid(oa == ob, S, K))
    out.update({"agreement": agree["rate"], "agreement_lo": agree["lo"], "agreement_hi": agree["hi"]})
    for code, name in enumerate(OUTCOME_NAMES, start=1):
        d = difference(oa == code, ob == code, S, K)
        out[f"{name}_a"], out[f"{name}_b"] = d["a"], d["b"]
        out[f"{name}_diff"], out[f"{name}_diff_lo"], out[f"{name}_diff_hi"] = d["diff"], d["lo"], d["hi"]
        out[f"{name}_p"], out[f"{name}_note"], out[f"{name}_discordant"] = d["p"], d["note"], d["discordant"]
        out[f"{name}_n10"], out[f"{name}_n01"] = d["n10"], d["n01"]
    if player == "evader":
        alive = np.asarray(((oa != Outcome.evader_collision) & (ob != Outcome.evader_collision)).cpu())
        xa = np.asarray((oa == Outcome.pursuer_collision).cpu())[alive]
        xb = np.asarray((ob == Outcome.pursuer_collision).cpu())[alive]
        d = st.paired_difference(xa[:, None], xb[:, None]) if alive.any() else st.paired_difference(
            np.zeros((0, 1), bool), np.zeros((0, 1), bool))
        out["survived_both"] = int(alive.sum())
        names = {"a": "a", "b": "b", "diff": "diff", "lo": "diff_lo", "hi": "diff_hi", "p": "p", "note": "note"}
        out.update({f"pursuer_collision_survived_{v}": d[k] for k, v in names.items()})
    both = (oa == Outcome.capture) & (ob == Outcome.capture)
    ta, tb = a["t_end"][both], b["t_end"][both]
    out["both_captured"] = int(both.sum())
    out["capture_time_rel_diff_median"] = st.quantiles(np.asarray(((ta - tb) / tb).cpu()), (0.5,))[0] if bool(
        both.any()) else float("nan")
    return out


def difference_of_differences(a1: Tensor, a0: Tensor, b1: Tensor, b0: Tensor, S: int, K: int) -> dict[str, float | str]:
    """``(rate a1 - rate a0) - (rate b1 - rate b0)`` of four paired boolean episode sets, with the
    cluster-robust t interval of the per-episode score (:func:`learngame.evaluation.stats.cluster_mean`)."""
    score = (grid(a1, S, K).astype(float) - grid(a0, S, K)) - (grid(b1, S, K).astype(float) - grid(b0, S, K))
    return st.cluster_mean(score)


__all__ = [
    "CONFIDENCE", "OUTCOME_NAMES", "compare_rows", "difference", "difference_of_differences", "grid",
    "outcome_counts", "outcome_rates", "pairing_metrics",
]
