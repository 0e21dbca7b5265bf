"""``learngame.evaluate``: play a suite and compute its metrics; the :class:`EvaluationResult`."""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from learngame.evaluation import metrics as M
from learngame.evaluation import shield_report as SR
from learngame.evaluation import stats as st
from learngame.evaluation.config import (
    BlockConfig,
    EntryConfig,
    EvalSuiteConfig,
    load_suite,
    parse_entry,
)
from learngame.evaluation.suite import (
    Entry,
    Pairing,
    Played,
    Scenarios,
    build_pairings,
    build_scenarios,
    play_suite,
    resolve_entries,
)
from learngame.game.events import EVENTS, Outcome
from learngame.game.referee import STATE_KEYS


@dataclass
class EvaluationResult:
    """Everything an evaluation produced.

    ``episodes`` is a TensorDict ``[P, E]`` (pairing x episode) of per-episode outcomes (``outcome``,
    ``t_end``, ``steps``, ``clear_p``, ``clear_e``, ``risk``); ``metrics`` the table with one row per pairing
    (rates with 95% intervals, capture time, clearance, risk). The paired analyses are lists of rows.
    """

    config: EvalSuiteConfig
    scenarios: Scenarios
    pairings: list[Pairing]
    entries: dict[str, dict[str, Entry]]
    episodes: TensorDict
    metrics: list[dict[str, Any]]
    comparisons: list[dict[str, Any]] = field(default_factory=list)
    deception: list[dict[str, Any]] = field(default_factory=list)
    information: list[dict[str, Any]] = field(default_factory=list)
    latency: list[dict[str, Any]] = field(default_factory=list)
    claims: list[dict[str, Any]] = field(default_factory=list)
    """One row per confirmatory hypothesis (:func:`claims`) and per declared shield bound; ``docs/claims.md`` is
    their table."""
    shield: list[dict[str, Any]] = field(default_factory=list)
    """One row per shield pair and opponent (:func:`learngame.evaluation.shield_report.analyse`)."""
    decisions: dict[tuple[str, str], TensorDict] = field(default_factory=dict)
    """Recorded decisions of the pairings named in ``evaluate(record=...)``: ``[M]`` rows with ``row``
    (episode), ``step``, the player's ``info`` and ``action`` (episode-major)."""
    notes: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    """Seconds from the call to the report (games, batch-1 latency, statistics, figures)."""
    played: Played | None = None
    t0: float | None = None
    load: str = "n/a"
    meta: dict[str, Any] = field(default_factory=dict)

    # ------------------------------------------------------------------------------------------ access
    def index(self, pursuer: str, evader: str) -> int | None:
        """Pairing index of ``(pursuer, evader)`` (entry labels), ``None`` when not played."""
        for p in self.pairings:
            if p.pursuer == pursuer and p.evader == evader:
                return p.index
        return None

    def episodes_of(self, pursuer: str, evader: str) -> TensorDict:
        """The ``[E]`` episodes of one pairing (KeyError when it was not played)."""
        i = self.index(pursuer, evader)
        if i is None:
            raise KeyError(f"pairing {pursuer!r} vs {evader!r} was not played")
        return self.episodes[i]

    def metric(self, pursuer: str, evader: str) -> dict[str, Any]:
        i = self.index(pursuer, evader)
        if i is None:
            raise KeyError(f"pairing {pursuer!r} vs {evader!r} was not played")
        return self.metrics[i]

    def episode_rows(self) -> list[dict[str, Any]]:
        """One flat row per pairing and episode (long format, for ``episodes.csv``)."""
        sc, ep = self.scenarios, self.episodes
        cols = {k: ep[k].tolist() for k in ("outcome", "t_end", "steps", "clear_p", "clear_e", "risk")}
        rho = sc.params["rho"].tolist()
        rows = []
        for p in self.pairings:
            for e in range(sc.E):
                s = int(sc.scenario[e])
                rows.append({
                    "pursuer": p.pursuer, "evader": p.evader, "episode": e, "scenario": sc.names[s],
                    "draw": int(sc.draw[e]), "rho_1": rho[e][0], "rho_2": rho[e][1],
                    "outcome": EVENTS[cols["outcome"][p.index][e] - 1] if cols["outcome"][p.index][e] else "running",
                    "t_end": cols["t_end"][p.index][e], "steps": cols["steps"][p.index][e],
                    "min_clearance_pursuer": cols["clear_p"][p.index][e],
                    "min_clearance_evader": cols["clear_e"][p.index][e], "risk": cols["risk"][p.index][e],
                })
        return rows

    def trajectories(self, pairing: int, episodes: list[int]) -> TensorDict:
        """Dense trajectories ``[len(episodes), T + 1]`` of one pairing (simulate's layout, no look-aheads).

        Needs the referee states, kept when the suite has a gallery (``gallery.pairs > 0``) and writes files.
        """
        from learngame.rollout import Record, Rollout

        if self.played is None or not self.played.groups or self.played.groups[0].decisions is None:
            raise ValueError("trajectories: the states were not kept (run with gallery.pairs > 0 and an out folder)")
        for g in self.played.groups:
            if pairing in g.pairings:
                j, E = g.pairings.index(pairing), self.scenarios.E
                params = torch.cat([self.scenarios.params.cpu()] * len(g.pairings))
                ro = Rollout(params=params, initial=g.final, final=g.final, steps=g.steps, decisions=g.decisions,
                             latency={}, record=Record(state=True))
                fr = ro.frames([j * E + e for e in episodes])
                return fr.select(*STATE_KEYS, "x_w_nom")
        raise KeyError(f"pairing {pairing} not in the played groups")

    def summary(self) -> dict[str, Any]:
        """JSON-able summary: suite size, wall time and the per-pairing metrics."""
        return {
            "suite": self.config.name, "scenarios": self.scenarios.S, "K": self.scenarios.K,
            "episodes_per_pairing": self.scenarios.E, "pairings": len(self.pairings), "wall_s": self.wall_s,
            "metrics": self.metrics,
        }


def _entries_from(specs: list[str | EntryConfig], player: str) -> list[EntryConfig]:
    return [s if isinstance(s, EntryConfig) else parse_entry(s, player) for s in specs]


def _apply_players(cfg: EvalSuiteConfig, pursuers, evaders, notes: list[str]) -> EvalSuiteConfig:
    """Replace the suite's entries (``--pursuers`` / ``--evaders``): one cross product, analyses that still
    resolve kept, the others dropped (noted in the report)."""
    cfg = copy.deepcopy(cfg)
    if pursuers is not None:
        cfg.pursuers = _entries_from(list(pursuers), "pursuer")
    if evaders is not None:
        cfg.evaders = _entries_from(list(evaders), "evader")
    if pursuers is None and evaders is None:
        return cfg
    names = {"pursuer": {e.label for e in cfg.pursuers}, "evader": {e.label for e in cfg.evaders}}
    cfg.blocks = [BlockConfig("main")]
    keep = [c for c in cfg.comparisons if c.a in names[c.player] and c.b in names[c.player]]
    dropped = len(cfg.comparisons) - len(keep)
    cfg.comparisons = keep
    for fld, player in (("deception", "evader"), ("information", "pursuer")):
        pairs = getattr(cfg, fld)
        kept = [p for p in pairs if all(n in names[player] for n in p)]
        dropped += len(pairs) - len(kept)
        setattr(cfg, fld, kept)
    cfg.shield, n = SR.restrict(cfg.shield, names)
    dropped += n
    if dropped:
        notes.append(f"{dropped} analyses of the suite file were dropped: their entries are not in --pursuers/--evaders")
    return cfg


def evaluate(
    suite: str | Path | EvalSuiteConfig | None = None,
    *,
    pursuers: list[str | EntryConfig] | None = None,
    evaders: list[str | EntryConfig] | None = None,
    overrides: list[str] | None = None,
    out: str | Path | None = None,
    progress: bool | None = None,
    workers: int | None = None,
    doc: str | Path | None = None,
    backend: Any = None,
    instances: dict[str, dict[str, Any]] | None = None,
    record: list[tuple[str, str, str]] | None = None,
    claims_doc: str | Path | None = None,
) -> EvaluationResult:
    """Play every pursuer entry against every evader entry of the suite on the same episodes; compute metrics.

    Args:
        suite: an :class:`EvalSuiteConfig`, a YAML file, or a suite name in ``configs/eval`` (``"default"``,
            ``"quick"``); ``None``: the default suite.
        pursuers, evaders: replace the suite's entries (``"rhc@Q=0"``, ``"checkpoint:PATH"``, ... see
            :func:`learngame.evaluation.config.parse_entry`, or :class:`EntryConfig`); the pairings are then
            their cross product.
        overrides: ``key=value`` overrides of the suite file (``monte_carlo.K=4``).
        out: run directory to write (``results.json``, ``results.csv``, ``report.md``, figures ...); ``None``
            writes nothing.
        progress: tqdm progress bar (default: the suite's ``progress``).
        workers: processes (default: the suite's ``workers``).
        doc: also write the report as this markdown file, figures copied next to it (needs ``out``).
        backend: :class:`learngame.scale.Backend`; ``ray`` plays each group as a Ray task (same numbers).
        instances: ``{player: {label: Strategy}}`` for entries whose strategy is ``instance`` (in-memory
            policies, e.g. a distillation round's network).
        record: ``(pursuer, evader, player)`` pairings whose decisions of ``player`` are kept
            (``result.decisions``; the imitation metrics need the expert's visited states).
        claims_doc: also write the claims table (:func:`claims`) as this markdown file (needs ``out``).

    Returns:
        an :class:`EvaluationResult` (``.episodes`` TensorDict ``[P, E]``, ``.metrics`` table, paired analyses).
    """
    t0 = time.perf_counter()
    load = _load_average()
    from learngame.runs import git_commit

    commit = git_commit()  # at the start: the code that played the games
    notes: list[str] = []
    if isinstance(suite, EvalSuiteConfig):
        cfg = copy.deepcopy(suite)
        if overrides:
            raise ValueError("evaluate: overrides apply to a suite file, not to a config object")
    else:
        cfg = load_suite(suite, overrides)
    cfg = _apply_players(cfg, pursuers, evaders, notes)
    if workers is not None:
        cfg.workers = int(workers)
    if progress is not None:
        cfg.progress = bool(progress)
    cfg.validate()
    if doc is not None and out is None:
        raise ValueError("evaluate: doc needs an out folder (the figures are copied from it)")
    if claims_doc is not None and out is None:
        raise ValueError("evaluate: claims_doc needs an out folder")
    scen = build_scenarios(cfg)
    entries = resolve_entries(cfg, instances)
    for player in ("pursuer", "evader"):  # fail on a bad spec before anything is played
        for e in entries[player].values():
            e.make(cfg)
    pairings = build_pairings(cfg, entries)
    keep_states = cfg.gallery.pairs > 0 and cfg.figures and out is not None
    index = {(p.pursuer, p.evader): p.index for p in pairings}
    wanted: dict[int, str] = {}
    for p_label, e_label, who in record or []:
        if (p_label, e_label) not in index:
            raise ValueError(f"evaluate: record names pairing {p_label!r} vs {e_label!r}, which is not played")
        wanted[index[(p_label, e_label)]] = who
    played = play_suite(cfg, scen, entries, pairings, record_states=keep_states, progress=cfg.progress,
                        backend=backend, record=wanted)
    result = analyse(cfg, scen, entries, pairings, played, notes)
    for g in played.groups:
        for i, dec in g.recorded.items():
            result.decisions[(pairings[i].pursuer, pairings[i].evader)] = dec
    result.t0, result.load = t0, load
    result.meta["git_commit"] = commit
    result.wall_s = time.perf_counter() - t0
    if out is not None:
        from learngame.evaluation.report import write_run

        write_run(result, out, doc=doc, claims_doc=claims_doc)
    return result


def analyse(
    cfg: EvalSuiteConfig, scen: Scenarios, entries: dict[str, dict[str, Entry]], pairings: list[Pairing],
    played: Played, notes: list[str] | None = None,
) -> EvaluationResult:
    """Metrics per pairing, paired comparisons (Holm over the confirmatory family, TOST for equivalence
    claims), deception gain (also net of the informed pursuer's own gain), value of information, latency."""
    S, K = scen.S, scen.K
    ep = played.episodes
    metrics = []
    for p in pairings:
        m = {"pursuer": p.pursuer, "evader": p.evader, "blocks": ",".join(p.blocks)}
        m.update(M.pairing_metrics(ep[p.index], S, K))
        metrics.append(m)
    res = EvaluationResult(cfg, scen, pairings, entries, ep, metrics, notes=list(notes or []), played=played)
    for ci, c in enumerate(cfg.comparisons):
        opponents = entries["evader" if c.player == "pursuer" else "pursuer"]
        for o in opponents:
            if c.opponents is not None and o not in c.opponents:
                continue
            pa, pb = ((c.a, o), (c.b, o)) if c.player == "pursuer" else ((o, c.a), (o, c.b))
            ia, ib = res.index(*pa), res.index(*pb)
            if ia is None or ib is None:
                continue
            row = {"player": c.player, "a": c.a, "b": c.b, "opponent": o, "family": c.family, "comparison": ci,
                   "claim": c.claim, "hypotheses": ",".join(c.outcome_names()),
                   "equivalence_margin": c.equivalence_margin}
            row.update(M.compare_rows(ep[ia], ep[ib], S, K, c.player))
            if c.equivalence_margin is not None:
                for code, name in enumerate(M.OUTCOME_NAMES, start=1):
                    if name in c.outcome_names():
                        t = st.tost(M.grid(ep[ia]["outcome"] == code, S, K), M.grid(ep[ib]["outcome"] == code, S, K),
                                    c.equivalence_margin)
                        row.update({f"{name}_tost_p": t["p"], f"{name}_lo90": t["lo90"], f"{name}_hi90": t["hi90"]})
            res.comparisons.append(row)
    _holm(res)
    informed_of: dict[str, str] = {}
    for base, inf in cfg.information:  # a pursuer's first pair names his informed twin
        informed_of.setdefault(base, inf)
    for dec, orig in cfg.deception:
        for p in entries["pursuer"]:
            i_d, i_o = res.index(p, dec), res.index(p, orig)
            if i_d is None or i_o is None:
                continue
            pc_d, pc_o = ep[i_d]["outcome"] == Outcome.pursuer_collision, ep[i_o]["outcome"] == Outcome.pursuer_collision
            pc = M.difference(pc_d, pc_o, S, K)
            cap = M.difference(ep[i_d]["outcome"] == Outcome.capture, ep[i_o]["outcome"] == Outcome.capture, S, K)
            row = {
                "pursuer": p, "deceptive": dec, "original": orig,
                "pursuer_collision_deceptive": pc["a"], "pursuer_collision_original": pc["b"],
                "gain": pc["diff"], "gain_lo": pc["lo"], "gain_hi": pc["hi"], "gain_p": pc["p"], "gain_note": pc["note"],
                "capture_diff": cap["diff"], "capture_diff_lo": cap["lo"], "capture_diff_hi": cap["hi"],
                "capture_diff_note": cap["note"], "capture_diff_p": cap["p"],
            }
            inf = informed_of.get(p)
            j_d, j_o = (res.index(inf, dec), res.index(inf, orig)) if inf is not None else (None, None)
            if j_d is not None and j_o is not None:
                ic_d = ep[j_d]["outcome"] == Outcome.pursuer_collision
                ic_o = ep[j_o]["outcome"] == Outcome.pursuer_collision
                own = M.difference(ic_d, ic_o, S, K)
                net = M.difference_of_differences(pc_d, pc_o, ic_d, ic_o, S, K)
                row.update({"informed": inf, "informed_gain": own["diff"], "informed_gain_lo": own["lo"],
                            "informed_gain_hi": own["hi"], "net_gain": net["mean"], "net_gain_lo": net["lo"],
                            "net_gain_hi": net["hi"], "net_gain_p": net["p"], "net_gain_note": net["note"]})
            res.deception.append(row)
    for base, informed in cfg.information:
        for o in entries["evader"]:
            i_b, i_i = res.index(base, o), res.index(informed, o)
            if i_b is None or i_i is None:
                continue
            row = {"pursuer": base, "informed": informed, "evader": o}
            for code, name in ((Outcome.capture, "capture"), (Outcome.pursuer_collision, "pursuer_collision")):
                d = M.difference(ep[i_i]["outcome"] == code, ep[i_b]["outcome"] == code, S, K)
                row.update({f"{name}_informed": d["a"], f"{name}_base": d["b"], f"{name}_value": d["diff"],
                            f"{name}_value_lo": d["lo"], f"{name}_value_hi": d["hi"], f"{name}_p": d["p"],
                            f"{name}_note": d["note"]})
            row["capture_time_median_informed"] = metrics[i_i]["capture_time_median"]
            row["capture_time_median_base"] = metrics[i_b]["capture_time_median"]
            res.information.append(row)
    for player in ("pursuer", "evader"):
        for name, lat in played.latency_batched[player].items():
            first = entries[player][name.split(" + ")[0]]
            spec = first.config.base_strategy if first.informed else first.config.strategy
            row = {"player": player, "strategy": name, "spec": spec}
            b = lat.summary()
            row.update({f"batched_{k}": v for k, v in b.items()})
            one = played.latency_batch1[player].get(name)
            if one is not None:
                row.update({f"batch1_{k}": v for k, v in one.summary().items()})
            res.latency.append(row)
    res.claims = claims(res)
    res.shield = SR.analyse(res)
    res.claims += SR.bound_claims(res, len(res.claims) + 1)
    return res


def _holm(res: EvaluationResult) -> None:
    """Holm's adjustment over the report's family: every confirmatory (comparison, opponent, outcome).

    The hypothesis is the difference (``<outcome>_p``) or, with an equivalence margin, the TOST
    (``<outcome>_tost_p``); the adjusted value goes to ``<outcome>_p_holm``."""
    keys = []
    for i, row in enumerate(res.comparisons):
        if row["family"] != "confirmatory":
            continue
        for name in row["hypotheses"].split(","):
            field_ = f"{name}_tost_p" if row["equivalence_margin"] is not None else f"{name}_p"
            keys.append((i, name, row[field_]))
    adjusted = st.holm([p for _, _, p in keys])
    for (i, name, _), q in zip(keys, adjusted):
        res.comparisons[i][f"{name}_p_holm"] = q
    res.meta["family_size"] = len(keys)


def claims(res: EvaluationResult) -> list[dict[str, Any]]:
    """One row per confirmatory hypothesis: the comparison, its estimate and 95% interval (90% for an
    equivalence claim), the raw and Holm-adjusted p, and what the numbers say (``verdict``)."""
    out = []
    for row in res.comparisons:
        if row["family"] != "confirmatory":
            continue
        for name in row["hypotheses"].split(","):
            equiv = row["equivalence_margin"] is not None
            p = row[f"{name}_tost_p"] if equiv else row[f"{name}_p"]
            q = row.get(f"{name}_p_holm", float("nan"))
            d = row[f"{name}_diff"]
            if equiv:
                lo, hi = row[f"{name}_lo90"], row[f"{name}_hi90"]
                verdict = (f"equivalent within +-{row['equivalence_margin']:g}" if q < 0.05
                           else f"not shown equivalent within +-{row['equivalence_margin']:g}")
            else:
                lo, hi = row[f"{name}_diff_lo"], row[f"{name}_diff_hi"]
                if row[f"{name}_note"]:
                    verdict = row[f"{name}_note"]
                elif q < 0.05:
                    verdict = f"a {'higher' if d > 0 else 'lower'}"
                elif p < 0.05 or lo > 0 or hi < 0:
                    verdict = "not significant after Holm (alone: a " + ("higher)" if d > 0 else "lower)")
                else:
                    verdict = "not distinguishable"
            out.append({
                "id": f"C{len(out) + 1}", "claim": row["claim"], "player": row["player"], "a": row["a"], "b": row["b"],
                "opponent": row["opponent"], "outcome": name, "a_rate": row[f"{name}_a"], "b_rate": row[f"{name}_b"],
                "estimate": d, "lo": lo, "hi": hi, "interval": "90% (TOST)" if equiv else "95%",
                "n10": row[f"{name}_n10"], "n01": row[f"{name}_n01"], "p": p, "p_holm": q,
                "agreement": row["agreement"], "agreement_lo": row["agreement_lo"], "agreement_hi": row["agreement_hi"],
                "test": f"TOST, margin {row['equivalence_margin']:g}" if equiv else "difference",
                "verdict": verdict, "note": row[f"{name}_note"],
            })
    return out


def _load_average() -> str:
    try:
        import os

        return " / ".join(f"{x:.1f}" for x in os.getloadavg())
    except (OSError, AttributeError):
        return "n/a"
