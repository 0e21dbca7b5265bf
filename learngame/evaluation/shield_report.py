"""The safety shield in the evaluation harness (issue 20, docs/shield.md): the suite's ``shield`` pairs.

A pair names a shielded entry (``shielded:<spec>``) and its unshielded twin of the same player. The harness
plays them like any entry; this module adds what only a shield has, kept apart from the rest of the harness:

- **while playing** (:func:`monitor`, :func:`collect`, called by :func:`learngame.evaluation.suite.play_group`):
  the pursuer's clearance to HIS nominal obstacle at every referee sample
  (:class:`learngame.shield.ConstraintMonitor` on his own view, so an informed oracle uses his own rho_bar),
  and per episode each shielded strategy's decisions, interventions, decisions where no heading was safe
  (``empty``), and played commands that broke the look-ahead check although a safe heading existed (``unsafe``:
  the shield's guarantee 1, expected 0) -- its :class:`~learngame.shield.InterventionLog` on the member's local
  rows, mapped to the group's rows; and the shield's own time per call (``ShieldedStrategy.added``);
- **after** (:func:`analyse`, :func:`bound_claims`): per pair and opponent the intervention rate
  (:func:`learngame.evaluation.stats.pooled_rate`, scenarios as clusters), own collisions and capture with and
  without the shield (rates, paired Tango interval and exact McNemar p: :func:`learngame.evaluation.metrics.difference`),
  the pursuer's collisions split into ``nominal_constraint`` / ``rho_mismatch``
  (:func:`learngame.shield.collision_causes`), and the latency added at batch 1 and batched; the zero-event
  claims the suite declares (``claim_opponents``) as rows of the claims table (outside Holm's family: a bound,
  not a test). The paired shielded-vs-unshielded hypotheses of the confirmatory family are ordinary
  ``comparisons`` of the suite; the section names their claim ids;
- **in the report** (:func:`section`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

from learngame.evaluation.cells import num, rate_ci
from learngame.infra.config import ConfigError

PREFIX = "shielded:"
SUFFIX = {"pursuer": "p", "evader": "e"}
COUNTS = ("decisions", "interventions", "empty", "unsafe")
"""Per-episode counts of a shielded player (episode keys ``shield_<count>_<p|e>``; -1: not logged)."""
NOMINAL_KEYS = ("clear_p_nominal", "clear_p_nominal_end")
"""The pursuer's clearance to his nominal obstacle: smallest over the game's samples, and at its last sample."""
RHC_SHARE = 0.25
"""Relative cost of a ``fallback: rhc`` shield: this share of its expert's cost per decision (it asks the expert
for the intervened rows only, ~5-20% of them, in small batches that amortise worse)."""


def is_shielded(spec: str) -> bool:
    return spec.startswith(PREFIX)


@dataclass
class ShieldConfig:
    """A shielded entry and its unshielded twin, reported together (the report's *Safety shield* section)."""

    player: str = "evader"
    """Whose entries: ``pursuer`` or ``evader``."""
    shielded: str = ""
    """Entry name of the shielded strategy (``shielded:<spec>``)."""
    base: str = ""
    """Entry name of the same strategy without the shield (its twin)."""
    expert: str | None = None
    """Entry name of the player's RHC expert: the section gives the ratio of its batch-1 latency to the shield's."""
    opponents: list[str] | None = None
    """Opponents shown (``None``: every opponent both entries play)."""
    claim_opponents: list[str] = field(default_factory=list)
    """Opponents against which the shield's zero-event bound goes to the claims table: the evader's own collisions,
    the pursuer's nominal-constraint collisions (0 observed, with the 95% upper bound)."""
    claim: str = ""
    """The bound claim in words (default: what it bounds)."""


def validate(pairs: list[ShieldConfig], names: dict[str, list[str]], entries: dict[str, dict[str, str]]) -> None:
    """``names``: entry labels per player; ``entries``: label -> strategy spec per player."""
    for i, s in enumerate(pairs):
        key = f"shield[{i}]"
        if s.player not in SUFFIX:
            raise ConfigError(f"{key}.player: must be 'pursuer' or 'evader', got {s.player!r}")
        other = "evader" if s.player == "pursuer" else "pursuer"
        for side in ("shielded", "base") + (("expert",) if s.expert is not None else ()):
            if getattr(s, side) not in names[s.player]:
                raise ConfigError(f"{key}.{side}: unknown {s.player} entry {getattr(s, side)!r}")
        spec = entries[s.player][s.shielded].removeprefix("informed:")
        if not is_shielded(spec):
            raise ConfigError(f"{key}.shielded: {s.shielded!r} is not a 'shielded:' entry (its spec is {spec!r})")
        if s.shielded == s.base:
            raise ConfigError(f"{key}.base: must differ from shielded")
        for fld in ("opponents", "claim_opponents"):
            for j, o in enumerate(getattr(s, fld) or []):
                if o not in names[other]:
                    raise ConfigError(f"{key}.{fld}[{j}]: unknown {other} entry {o!r}")
        if s.opponents is not None:
            for j, o in enumerate(s.claim_opponents):
                if o not in s.opponents:
                    raise ConfigError(f"{key}.claim_opponents[{j}]: {o!r} is not in {key}.opponents")


def restrict(pairs: list[ShieldConfig], names: dict[str, set[str]]) -> tuple[list[ShieldConfig], int]:
    """The pairs whose two entries are still in the suite (``--pursuers`` / ``--evaders`` replaced them), with
    the names of vanished experts and opponents dropped; and how many pairs were dropped."""
    import dataclasses

    out = []
    for s in pairs:
        if s.shielded not in names[s.player] or s.base not in names[s.player]:
            continue
        other = names["evader" if s.player == "pursuer" else "pursuer"]
        out.append(dataclasses.replace(
            s, expert=s.expert if s.expert in names[s.player] else None,
            opponents=None if s.opponents is None else [o for o in s.opponents if o in other],
            claim_opponents=[o for o in s.claim_opponents if o in other]))
    return out, len(pairs) - len(out)


def shielded_cost(player: str, spec: str, settings: dict[str, Any], spec_cost) -> float:
    """Relative cost per decision of ``shielded:<inner>`` (``spec_cost(player, spec)``: the suite's cost of a
    plain spec): the inner strategy's, plus :data:`RHC_SHARE` of its expert's with ``fallback: rhc`` (an evader's
    default expert is taken to be E_d, the costlier one)."""
    cost = spec_cost(player, spec[len(PREFIX):]) + 0.001
    if settings.get("fallback") == "rhc":
        expert = settings.get("expert") or ("deceptive" if player == "evader" else "rhc")
        cost += RHC_SHARE * spec_cost(player, expert)
    return cost


# ======================================================================================================
# While playing
# ======================================================================================================


def monitor(view):
    """The observer of the pursuer's nominal clearance on his own view ``[B]``."""
    from learngame.shield import ConstraintMonitor

    return ConstraintMonitor(view)


def collect(split: dict[str, Any], mon, B: int) -> tuple[dict[str, Tensor], dict[str, dict[str, Any]]]:
    """After a group's rollout: per-row episode values ``[B]`` (:data:`NOMINAL_KEYS`, ``shield_<count>_<p|e>``)
    and the shield's own time per call of each shielded member (``{player: {member name: Latency}}``)."""
    from learngame.shield import ShieldedStrategy
    from learngame.shield.geometry import MAXMIN, TOL

    out = {NOMINAL_KEYS[0]: mon.nominal_min.detach().cpu(), NOMINAL_KEYS[1]: mon.nominal_last.detach().cpu()}
    added: dict[str, dict[str, Any]] = {"pursuer": {}, "evader": {}}
    for player, sp in split.items():
        cols = {c: torch.zeros(B, dtype=torch.long) for c in COUNTS}
        for name, strat, rows in sp.members:
            if not isinstance(strat, ShieldedStrategy):
                continue
            counts = strat.log.counts()  # local row i is the member's i-th (sorted) row
            glob = rows[: counts.batch_size[0]]
            cols["decisions"][glob] = counts["decisions"]
            cols["interventions"][glob] = counts["interventions"]
            if strat.log.keep_events:
                ev = strat.log.events()
                if ev.shape[0]:
                    r = rows[ev["row"].long()]
                    empty = ev["fallback"] == MAXMIN
                    unsafe = ~empty & (ev["clearance"] < strat.settings.margin - 10 * TOL)
                    cols["empty"].index_add_(0, r, empty.long())
                    cols["unsafe"].index_add_(0, r, unsafe.long())
            else:
                cols["empty"][rows] = -1
                cols["unsafe"][rows] = -1
            added[player][name] = strat.added
        out.update({f"shield_{c}_{SUFFIX[player]}": v for c, v in cols.items()})
    return out, added


# ======================================================================================================
# Analysis
# ======================================================================================================


def _member(names, label: str) -> str | None:
    """The shared-instance name (``a + b``) that holds entry ``label``."""
    for n in names:
        if label in n.split(" + "):
            return n
    return None


def _rate_cols(prefix: str, r: dict) -> dict[str, float]:
    return {f"{prefix}_k": r["k"], f"{prefix}_rate": r["rate"], f"{prefix}_lo": r["lo"], f"{prefix}_hi": r["hi"]}


def _diff_cols(prefix: str, d: dict) -> dict[str, Any]:
    return {f"{prefix}_diff": d["diff"], f"{prefix}_diff_lo": d["lo"], f"{prefix}_diff_hi": d["hi"],
            f"{prefix}_p": d["p"], f"{prefix}_note": d["note"], f"{prefix}_n10": d["n10"], f"{prefix}_n01": d["n01"]}


def analyse(res) -> list[dict[str, Any]]:
    """One row per (shield pair, opponent) that both entries play (module docstring)."""
    from learngame.evaluation import metrics as M
    from learngame.evaluation import stats as st
    from learngame.game.events import Outcome
    from learngame.shield import collision_causes

    cfg, ep = res.config, res.episodes
    S, K = res.scenarios.S, res.scenarios.K
    rows: list[dict[str, Any]] = []
    for si, sh in enumerate(cfg.shield):
        me, other = sh.player, "evader" if sh.player == "pursuer" else "pursuer"
        s = SUFFIX[me]
        own = Outcome.evader_collision if me == "evader" else Outcome.pursuer_collision
        for o in res.entries[other]:
            if sh.opponents is not None and o not in sh.opponents:
                continue
            pa, pb = ((sh.shielded, o), (sh.base, o)) if me == "pursuer" else ((o, sh.shielded), (o, sh.base))
            ia, ib = res.index(*pa), res.index(*pb)
            if ia is None or ib is None:
                continue
            a, b = ep[ia], ep[ib]
            dec, inter = M.grid(a[f"shield_decisions_{s}"], S, K), M.grid(a[f"shield_interventions_{s}"], S, K)
            iv = st.pooled_rate(inter, dec)
            row: dict[str, Any] = {
                "pair": si, "player": me, "shielded": sh.shielded, "base": sh.base, "opponent": o, "episodes": S * K,
                "decisions": int(dec.sum()), "interventions": int(inter.sum()),
                "intervention_rate": iv["rate"], "intervention_lo": iv["lo"], "intervention_hi": iv["hi"],
                "intervention_deff": iv["deff"], "episodes_with_intervention": int((inter > 0).sum()),
            }
            for c in ("empty", "unsafe"):
                v = a[f"shield_{c}_{s}"]
                row[f"{c}_decisions"] = -1 if bool((v < 0).any()) else int(v.sum())
            clear = a["clear_e"] if me == "evader" else a[NOMINAL_KEYS[0]]
            row["min_clearance_shielded"] = float(clear.min())  # in the player's own model of the obstacle
            outcomes = [("own_collision", own), ("capture", Outcome.capture)]
            if me == "evader":
                outcomes.append(("pursuer_collision", Outcome.pursuer_collision))
            for name, code in outcomes:
                xa, xb = a["outcome"] == code, b["outcome"] == code
                row.update(_rate_cols(f"{name}_shielded", st.rate(M.grid(xa, S, K))))
                row.update(_rate_cols(f"{name}_base", st.rate(M.grid(xb, S, K))))
                row.update(_diff_cols(name, M.difference(xa, xb, S, K)))
            if me == "pursuer":
                for tag, e in (("shielded", a), ("base", b)):
                    cz = collision_causes(e["outcome"], nominal_last=e[NOMINAL_KEYS[1]], nominal_min=e[NOMINAL_KEYS[0]])
                    for name in ("nominal_constraint", "rho_mismatch", "nominal_violation"):
                        row.update(_rate_cols(f"{name}_{tag}", st.rate(M.grid(cz[name], S, K))))
            row["claims"] = ",".join(c["id"] for c in res.claims if (c["a"], c["b"], c["opponent"]) == (
                sh.shielded, sh.base, o))
            rows.append(row)
    return rows


def _latency_cols(prefix: str, lat) -> dict[str, float]:
    from learngame.evaluation import stats as st

    if lat is None or not lat.rows:
        return {}
    per = np.asarray(lat.seconds, dtype=float) / np.asarray(lat.rows, dtype=float)
    med, lo, hi = st.median_ci(per)
    return {f"{prefix}_median": med, f"{prefix}_median_lo": lo, f"{prefix}_median_hi": hi,
            f"{prefix}_p95": float(np.quantile(per, 0.95)), f"{prefix}_calls": len(per),
            f"{prefix}_batch_median": float(np.median(lat.rows))}


def latency(res) -> list[dict[str, Any]]:
    """Per shield pair: per-decision time of the shield alone (``added``), of the shielded and unshielded
    strategies and of the expert, at batch 1 and batched (median with its 95% order-statistic interval, p95)."""
    pl = res.played
    rows = []
    if pl is None:
        return rows
    for si, sh in enumerate(res.config.shield):
        me = sh.player
        names = list(pl.latency_batched[me])
        n_sh, n_b = _member(names, sh.shielded), _member(names, sh.base)
        if n_sh is None:
            continue
        row: dict[str, Any] = {"pair": si, "player": me, "shielded": sh.shielded, "base": sh.base,
                               "expert": sh.expert or ""}
        row.update(_latency_cols("added_batch1", pl.shield_added_batch1.get(me, {}).get(n_sh)))
        row.update(_latency_cols("added_batched", pl.shield_added_batched.get(me, {}).get(n_sh)))
        row.update(_latency_cols("shielded_batch1", pl.latency_batch1[me].get(n_sh)))
        row.update(_latency_cols("shielded_batched", pl.latency_batched[me].get(n_sh)))
        if n_b is not None:
            row.update(_latency_cols("base_batch1", pl.latency_batch1[me].get(n_b)))
            row.update(_latency_cols("base_batched", pl.latency_batched[me].get(n_b)))
        n_x = _member(names, sh.expert) if sh.expert else None
        if n_x is not None:
            row.update(_latency_cols("expert_batch1", pl.latency_batch1[me].get(n_x)))
            if "expert_batch1_median" in row and "added_batch1_median" in row and row["added_batch1_median"] > 0:
                row["expert_over_added_batch1"] = row["expert_batch1_median"] / row["added_batch1_median"]
        rows.append(row)
    return rows


def bound_claims(res, start: int) -> list[dict[str, Any]]:
    """The suite's zero-event claims (``claim_opponents``) as claims-table rows ``C<start>...``: the shielded
    evader's own collisions / the shielded pursuer's nominal-constraint collisions, observed count and rate with
    its 95% Wilson interval at the effective n (the unshielded twin's rate beside it). Bounds, not tests: outside
    Holm's family (``p`` is NaN)."""
    out = []
    for si, sh in enumerate(res.config.shield):
        for o in sh.claim_opponents:
            row = next((r for r in res.shield if r["pair"] == si and r["opponent"] == o), None)
            if row is None:
                continue
            key, what = (("own_collision", "evader_collision") if sh.player == "evader"
                         else ("nominal_constraint", "nominal_constraint collision"))
            k, n = row[f"{key}_shielded_k"], row["episodes"]
            hi = row[f"{key}_shielded_hi"]
            row["claims"] = ",".join(filter(None, [row["claims"], f"C{start + len(out)}"]))
            verdict = (f"none in {n} games: at most {100 * hi:.1f}% (95% upper bound)" if k == 0
                       else f"{k} in {n} games: the bound does not hold")
            out.append({
                "id": f"C{start + len(out)}", "kind": "bound",
                "claim": sh.claim or (f"the shield keeps the {sh.player} out of "
                                      + ("the obstacle she sees" if sh.player == "evader" else "his nominal obstacle")),
                "player": sh.player, "a": sh.shielded, "b": sh.base, "opponent": o, "outcome": what,
                "a_rate": row[f"{key}_shielded_rate"], "b_rate": row[f"{key}_base_rate"], "estimate": row[f"{key}_shielded_rate"],
                "lo": row[f"{key}_shielded_lo"], "hi": hi, "interval": "95% (rate)", "k": k, "n": n,
                "n10": float("nan"), "n01": float("nan"), "p": float("nan"), "p_holm": float("nan"),
                "agreement": float("nan"), "agreement_lo": float("nan"), "agreement_hi": float("nan"),
                "test": "rate, Wilson 95% at the effective n (a bound: not in Holm's family)", "verdict": verdict,
                "note": "",
            })
    return out


def claim_cells(c: dict[str, Any], pp) -> dict[str, str]:
    """The claims table's cells of a bound claim (``pp``: the report's percentage formatter)."""
    return {"pair": f"{c['a']} (unshielded: {c['b']})",
            "rates": f"{pp(c['a_rate'], sign=False)}% vs {pp(c['b_rate'], sign=False)}% unshielded",
            "estimate": f"{pp(c['estimate'], sign=False)}% [{pp(c['lo'], sign=False)}, {pp(c['hi'], sign=False)}]",
            "pairs": f"{c['k']} of {c['n']} games", "p": "n/a", "p_holm": "n/a", "agreement": "n/a"}


# ======================================================================================================
# The report section
# ======================================================================================================


def _pdiff(r: dict, name: str) -> str:
    if r[f"{name}_note"]:
        return r[f"{name}_note"]
    p = r[f"{name}_p"]
    ptxt = "<0.001" if p < 1e-3 else f"{p:.3f}"
    return f"{r[name + '_diff']:+.2f} [{r[name + '_diff_lo']:+.2f}, {r[name + '_diff_hi']:+.2f}]<br>p = {ptxt}"


def _count(v: int) -> str:
    return "n/a" if v < 0 else str(v)


def _us(r: dict, prefix: str) -> str:
    if f"{prefix}_median" not in r:
        return "n/a"
    med, lo, hi, p95 = (1e6 * r[f"{prefix}_{k}"] for k in ("median", "median_lo", "median_hi", "p95"))
    ci = f" [{lo:.3g}, {hi:.3g}]" if math.isfinite(lo) else ""
    return f"{med:.3g}{ci} / {p95:.3g}"


def section(result, table, image: str | None = None) -> list[str]:
    """The report's *Safety shield* lines (``table``: the report's markdown table writer; ``image``: the path of
    :func:`learngame.plotting.evaluation.shield_rates` relative to the report); none without pairs."""
    rows = result.shield
    if not rows:
        return []
    cfg = result.config
    specs = []
    for sh in cfg.shield:
        e = result.entries[sh.player][sh.shielded].config
        opts = ", ".join(f"{k}={v}" for k, v in e.settings.items()) or "defaults"
        specs.append(f"`{sh.shielded}` (`{e.strategy}`, {opts}) against `{sh.base}`")
    out = ["## Safety shield (exploratory, except the claims named)", "",
           "Each shielded entry (`shielded:<spec>`: the policy behind a look-ahead check on the player's OWN model "
           "of the obstacle, docs/shield.md) against its unshielded twin on the same episodes: "
           + "; ".join(specs) + ". **Intervention rate**: decisions the shield replaced over all of its decisions in "
           "the pairing's games, with the 95% Wilson interval at the effective sample size (scenarios as clusters, "
           "the ratio estimator's cluster-robust variance). Differences are shielded - unshielded on the same "
           "episodes, Tango's 95% interval and the exact McNemar p. **No safe heading**: decisions where no heading "
           "kept the margin over the look-ahead (the max-min-clearance heading was played); **check broken**: a "
           "played command that broke the look-ahead check although a safe heading existed (the shield's guarantee; "
           "expected 0). *Claims*: the rows of the claims table on this pair and opponent.", ""]
    if image:
        out += [f"![shield]({image})", ""]
    for player in ("evader", "pursuer"):
        sub = [r for r in rows if r["player"] == player]
        if not sub:
            continue
        own = "E collision (her own)" if player == "evader" else "P collision (his own, all causes)"
        clear = "min clearance E (true obstacle)" if player == "evader" else "min clearance to his nominal obstacle"
        header = ["shielded", "opponent", "intervention rate [95%]", "no safe heading / check broken", clear,
                  own + ": shielded vs unshielded", "difference [95%]", "capture: shielded vs unshielded",
                  "difference [95%]"]
        if player == "evader":
            header += ["P collision (her lure): difference [95%]"]
        header += ["claims"]
        body = []
        for r in sub:
            cells = [r["shielded"], r["opponent"], f"{rate_ci(r, 'intervention', 3)} ({r['interventions']} of {r['decisions']})",
                     f"{_count(r['empty_decisions'])} / {_count(r['unsafe_decisions'])}", num(r["min_clearance_shielded"], 3),
                     f"{rate_ci(r, 'own_collision_shielded')} vs {rate_ci(r, 'own_collision_base')}", _pdiff(r, "own_collision"),
                     f"{rate_ci(r, 'capture_shielded')} vs {rate_ci(r, 'capture_base')}", _pdiff(r, "capture")]
            if player == "evader":
                cells.append(_pdiff(r, "pursuer_collision"))
            cells.append(r["claims"] or "")
            body.append(cells)
        out += [f"**Shielded {player}s**", "", table(header, body), ""]
        if player == "pursuer":
            out += ["His true-obstacle collisions by cause (`learngame.shield.collision_causes`, his clearance to his "
                    "NOMINAL obstacle at every referee sample): **nominal-constraint** (he was inside his nominal "
                    "obstacle where he hit the true one: his own information showed it, a shield on it prevents "
                    "these), **rho != rho_bar** (he was clear of it: only the unknown true velocity put the obstacle "
                    "there, Sec. 5), and games where he entered his nominal obstacle at any sample. Count and rate "
                    "[95%] of the games.", ""]
            body = []
            for r in sub:
                body.append([r["shielded"], r["opponent"]] + [
                    f"{r[f'{k}_{tag}_k']}: {rate_ci(r, f'{k}_{tag}')}" for tag in ("shielded", "base")
                    for k in ("nominal_constraint", "rho_mismatch", "nominal_violation")])
            out += [table(["shielded", "opponent", "nominal-constraint (shielded)", "rho != rho_bar (shielded)",
                           "inside nominal obstacle (shielded)", "nominal-constraint (unshielded)",
                           "rho != rho_bar (unshielded)", "inside nominal obstacle (unshielded)"], body), ""]
    lat = latency(result)
    if lat:
        out += ["**Latency added** per decision, in microseconds: median [95% order-statistic interval] / p95. "
                "*Shield added* is the shield's own time in each call (the call minus its wrapped strategy's "
                "proposal; with `fallback: rhc` the expert's time counts as the shield's), measured inside the call, "
                "so it does not depend on which run the other columns come from. Batch 1: the harness's closed-loop "
                "batch-1 run (section *Decision latency*); batched: every call in the suite's rollouts (per decision "
                "= call time / batch). Wall-clock on the machine and load above.", ""]
        body = [[r["shielded"], r["player"], _us(r, "added_batch1"), _us(r, "shielded_batch1"), _us(r, "base_batch1"),
                 (f"{r['expert']}: {_us(r, 'expert_batch1')}" if r["expert"] else "n/a"),
                 num(r.get("expert_over_added_batch1"), 1) + ("x" if "expert_over_added_batch1" in r else ""),
                 _us(r, "added_batched"), _us(r, "shielded_batched"), _us(r, "base_batched"),
                 num(r.get("added_batched_batch_median"), 0)] for r in lat]
        out += [table(["shielded", "player", "shield added, batch 1", "shielded, batch 1", "unshielded, batch 1",
                       "expert, batch 1", "expert / shield added (medians, batch 1)", "shield added, batched",
                       "shielded, batched", "unshielded, batched", "batch (median)"], body), ""]
    return out
