"""Write an evaluation's run directory: ``results.json``, ``results.csv``, the paired analyses as CSV,
``episodes.csv`` / ``episodes.pt``, figures and ``report.md`` (optionally also a doc page).

Size (~570 lines): every table of ``report.md`` is written here from the analysed result, in the page's order,
so that the page reads like its generator; the cells' number formats are :mod:`~learngame.evaluation.cells`,
the figures :mod:`learngame.plotting.evaluation`.
"""

from __future__ import annotations

import math
import os
import platform
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from learngame.evaluation import shield_report as SR
from learngame.evaluation.cells import num, rate_ci
from learngame.evaluation.metrics import OUTCOME_NAMES
from learngame.game.info import PLAYERS
from learngame.plotting import evaluation as F

SHORT = {"capture": "capture", "pursuer_collision": "P collision", "evader_collision": "E collision", "timeout": "timeout"}


def _diff(d: dict, key: str, digits: int = 2, note: str | None = None) -> str:
    """``+0.07 [-0.01, +0.17]``, or the note (``no discordant pairs``) where there is nothing to put an
    interval on."""
    v, lo, hi = d[key], d[key + "_lo"], d[key + "_hi"]
    text = d.get(note, "") if note else ""
    if text:
        return text
    return f"{v:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]" if v is not None and math.isfinite(v) else "n/a"


def _p(p: float | None) -> str:
    if p is None or not math.isfinite(p):
        return "n/a"
    return "<0.001" if p < 1e-3 else f"{p:.3f}"


def _pp(x: float, digits: int = 1, sign: bool = True) -> str:
    """A rate or difference in percentage points."""
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{100 * x:+.{digits}f}" if sign else f"{100 * x:.{digits}f}"


def rate_lines(result) -> list[str]:
    """One line per pairing: outcome rates with their 95% intervals (every command prints these)."""
    out = []
    for m in result.metrics:
        out.append(f"{m['pursuer']:>24} vs {m['evader']:<24} capture {m['capture_rate']:.3f} [{m['capture_lo']:.3f}, "
                   f"{m['capture_hi']:.3f}]  P collision {m['pursuer_collision_rate']:.3f} [{m['pursuer_collision_lo']:.3f}, "
                   f"{m['pursuer_collision_hi']:.3f}]  E collision {m['evader_collision_rate']:.3f} "
                   f"[{m['evader_collision_lo']:.3f}, {m['evader_collision_hi']:.3f}]  timeout {m['timeout_rate']:.3f} "
                   f"[{m['timeout_lo']:.3f}, {m['timeout_hi']:.3f}]")
    return out


def comparisons_table(rows_in: list[dict]) -> str:
    """Paired comparisons, one row each: agreement and every outcome's difference with its p (or the note)."""
    rows = []
    for c in rows_in:
        cells = [f"{c['a']} - {c['b']}", c["opponent"],
                 f"{num(c['agreement'])} [{num(c['agreement_lo'])}, {num(c['agreement_hi'])}]"]
        for name in OUTCOME_NAMES:
            cells.append(c[name + "_note"] or f"{_diff(c, name + '_diff')}<br>p = {_p(c[name + '_p'])}")
        cells.append(f"{c['both_captured']}: {num(c['capture_time_rel_diff_median'], 3)}")
        rows.append(cells)
    return _table(["a - b", "opponent", "outcome agreement", "capture", "P collision", "E collision", "timeout",
                   "both captured: median (t_a - t_b)/t_b"], rows)


def claim_cells(c: dict) -> dict[str, str]:
    """The claims table's formatted cells of one claim (the strings README quotes are these)."""
    if c.get("kind") == "bound":
        return SR.claim_cells(c, _pp)
    est = c["note"] if c["note"] else f"{_pp(c['estimate'])} pp [{_pp(c['lo'])}, {_pp(c['hi'])}]"
    return {
        "rates": f"{_pp(c['a_rate'], sign=False)}% vs {_pp(c['b_rate'], sign=False)}%",
        "estimate": est, "pairs": f"{c['n10']} vs {c['n01']}", "p": _p(c["p"]), "p_holm": _p(c["p_holm"]),
        "agreement": f"{_pp(c['agreement'], sign=False)}% [{_pp(c['agreement_lo'], sign=False)}, "
                     f"{_pp(c['agreement_hi'], sign=False)}]",
    }


def _risk(m: dict) -> str:
    return f"{num(m['risk_mean'], 3)} [{num(m['risk_lo'], 3)}, {num(m['risk_hi'], 3)}]"


def claims_table(claims: list[dict]) -> str:
    rows = []
    for c in claims:
        cell = claim_cells(c)
        rows.append([c["id"], c["claim"] or "", cell.get("pair", f"{c['a']} - {c['b']}"), c["opponent"], c["outcome"], cell["rates"],
                     cell["estimate"] + (" (90%)" if c["interval"].startswith("90%") else ""), cell["pairs"], c["test"],
                     cell["p"], cell["p_holm"], c["verdict"], cell["agreement"]])
    return _table(["id", "claim", "a - b", "opponent", "outcome", "rates a vs b", "difference [interval]",
                   "discordant (a only vs b only)", "test", "p", "Holm p", "what it says", "outcome agreement"], rows)


def claims_markdown(result, command: str) -> str:
    """``docs/claims.md``: every confirmatory hypothesis of the suite with its command and seed."""
    cfg = result.config
    lines = ["# Claims (generated)", "",
             f"Generated by `{command}` (suite `{cfg.name}`, seed {cfg.seed}; S = {result.scenarios.S} scenarios x "
             f"K = {result.scenarios.K} true-rho draws = {result.scenarios.E} paired episodes per pairing; commit "
             f"`{result.meta.get('git_commit')}`). Do not edit: README.md and checkpoints/README.md quote only numbers "
             "that are in this table (tests/test_claims.py checks it).", "",
             "Each row is one confirmatory hypothesis of the suite: the difference a - b of the outcome's rate in "
             "percentage points (same episodes) with Tango's 95% score interval on the Rao-Scott effective table "
             "(90% and TOST for an equivalence claim), the exact McNemar p and Holm's adjusted p over the "
             f"{result.meta.get('family_size', len(result.claims))} hypotheses. 'a lower' / 'a higher': Holm p < 0.05."
             + _bounds_note(result), "",
             claims_table(result.claims), ""]
    return "\n".join(lines)


def _bounds_note(result) -> str:
    n = sum(c.get("kind") == "bound" for c in result.claims)
    return (f" The {n} rows with test 'rate' are the safety shield's bounds (suite key `shield`, `claim_opponents`): "
            "the observed count of the event with its 95% Wilson interval at the effective n, outside Holm's family."
            if n else "")


def _ms(x: Any) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    x = 1e3 * x
    return f"{x:.3g}"


def _table(header: list[str], rows: list[list[str]], align: str | None = None) -> str:
    align = align or "|".join("---" for _ in header)
    lines = ["| " + " | ".join(header) + " |", "|" + align + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _entry_rows(result) -> list[list[str]]:
    rows = []
    for player in PLAYERS:
        for label, e in result.entries[player].items():
            c = e.config
            extra = []
            if c.settings:
                extra.append(", ".join(f"{k}={v}" for k, v in c.settings.items()))
            if c.Q is not None:
                extra.append(f"Q = {c.Q}")
            if c.uncertainty is not None:
                extra.append("uncertain: " + ", ".join(c.uncertainty))
            if c.informed:
                extra.append("told the true rho (oracle)")
            if not extra and player == "pursuer":
                extra.append("the scenario's Q and uncertainty model")
            rows.append([player, label, f"`{c.strategy}`", "; ".join(extra)])
    return rows


def markdown(result, figs: dict[str, Any], command: str, fig_prefix: str = "") -> str:
    """The report text; ``figs`` maps figure names to paths relative to the report (``fig_prefix`` + name)."""
    cfg, sc = result.config, result.scenarios
    mc = cfg.monte_carlo
    n_paper = len(cfg.scenarios.paper_cases)
    source = getattr(cfg, "_source", None)
    where = f" (`{Path(source).relative_to(Path.cwd()) if Path(source).is_relative_to(Path.cwd()) else source}`)" if source else ""
    out: list[str] = [f"# Evaluation: `{cfg.name}`", "",
                      f"The report of the evaluation suite `{cfg.name}`{where}: every pursuer entry against every evader "
                      "entry of its blocks on the same episodes, with Monte Carlo draws of the true obstacle velocity, "
                      "rates with 95% intervals and paired comparisons (`learngame evaluate`, `learngame.evaluate`).", ""]
    out.append(f"Regenerate with:\n\n    {command}\n")
    meta = result.meta
    games = result.played.wall_s if result.played is not None else float("nan")
    out.append(
        f"Wall time **{result.wall_s:.0f} s** from the call to this report (games and batch-1 latency {games:.0f} s) on "
        f"{meta.get('machine', '')}, load average {meta.get('load', 'n/a')} at the start; device `{cfg.device}`, "
        f"{cfg.workers} worker process(es), one torch thread each. Commit `{meta.get('git_commit')}`.\n"
    )
    if result.played is not None and result.played.groups:
        groups = result.played.groups
        rows = [[str(i), str(len(g.pairings)), str(len(g.pairings) * sc.E), str(g.steps), f"{g.wall_s:.0f}", f"{g.cpu_s:.0f}"]
                for i, g in enumerate(groups)]
        load = [0.0] * max(1, cfg.workers)
        for c in sorted((g.cpu_s for g in groups), reverse=True):
            load[load.index(min(load))] += c
        out += [f"The games ran as {len(groups)} batched rollouts (groups fixed by the suite) on {cfg.workers} worker "
                f"process(es). CPU time is what a group takes on an idle core, whatever the machine's load: on "
                f"{cfg.workers} idle core(s) the games would take about **{max(load):.0f} s** (the longest worker's "
                "CPU time when the groups are handed out longest first).", "",
                _table(["group", "pairings", "games", "steps", "wall (s)", "CPU (s)"], rows), ""]
    out += ["## Setup", ""]
    kinds = {"disc": f"`disc`: |rho - rho_bar| uniform in [{mc.radius[0]}, {mc.radius[1]}], uniform direction",
             "gaussian": f"`gaussian`: Cartesian normal, std {mc.sigma}",
             "model": f"`model`: normal along the pursuer's uncertain parameters (std {mc.sigma}; polar "
                      f"{mc.sigma_speed}, {mc.sigma_heading_deg} deg)",
             "polar_gaussian": f"`polar_gaussian`: speed std {mc.sigma_speed}, heading std {mc.sigma_heading_deg} deg"}
    out.append(
        f"- **Scenarios**: {n_paper} paper cases ({', '.join(cfg.scenarios.paper_cases) or 'none'}; overrides "
        f"{cfg.scenarios.paper_overrides}) and {cfg.scenarios.sampled} sampled from the distribution of the suite "
        f"(seed {cfg.seed}; t_max = {cfg.scenarios.scenario.t_max} s): **S = {sc.S}**."
    )
    out.append(
        f"- **Monte Carlo over the true obstacle**: K = {sc.K} true rho per scenario ({kinds[mc.kind]}"
        f"{'; draw 0 is the scenario' + chr(39) + 's own rho' if mc.keep_scenario_rho else ''}): **{sc.E} episodes per "
        f"pairing**, the same {sc.E} (initial conditions and true obstacles) for every pairing."
    )
    out.append(f"- **Pairings**: {len(result.pairings)} (blocks: {', '.join(b.name for b in cfg.blocks)}); referee `{cfg.event_mode}`.")
    out.append(
        "- **Intervals**: rates carry 95% Wilson intervals at the effective sample size (design effect of the K "
        "draws per scenario; no events or only events: effective n = S); paired differences (a - b on the same "
        "episodes) Tango's 95% score interval on the Rao-Scott effective table and the exact McNemar p, for every "
        "outcome; Holm's adjustment over the confirmatory family (see *Statistics*)."
    )
    out.append("")
    out.append(_table(["player", "entry", "spec", "overrides"], _entry_rows(result)))
    out.append("")
    if result.notes:
        out += ["Notes: " + "; ".join(result.notes), ""]

    ps, es = F._main_block(result)
    out += [f"## Cross-play ({cfg.blocks[0].name} block)", ""]
    if "crossplay" in figs:
        out += [f"![cross-play]({fig_prefix}{figs['crossplay']})", ""]
    for name in OUTCOME_NAMES:
        rows = []
        for p in ps:
            row = [p]
            for e in es:
                k = result.index(p, e)
                row.append(rate_ci(result.metrics[k], name) if k is not None else "")
            rows.append(row)
        out += [f"**{SHORT[name]} rate** (rows: pursuer, columns: evader)", "", _table(["pursuer \\ evader"] + es, rows), ""]
    if "rates" in figs:
        out += [f"![rates]({fig_prefix}{figs['rates']})", ""]

    if result.claims:
        out += [f"## Confirmatory comparisons ({result.meta.get('family_size', len(result.claims))} hypotheses, "
                "Holm-adjusted)", "",
                "The report's family of confirmatory hypotheses (`comparisons` with `family: confirmatory`): each "
                "outcome's difference a - b in percentage points with Tango's 95% score interval (90% for an "
                "equivalence claim, tested by TOST within its margin), the discordant pairs (a only vs b only), "
                "the exact McNemar p (TOST p for equivalence) and Holm's adjusted p over the whole family. "
                "The same table is `docs/claims.md`." + _bounds_note(result), ""]
        out.append(claims_table(result.claims))
        out.append("")
    groups: dict[str, list[dict]] = {}
    for c in result.comparisons:
        groups.setdefault(c["family"], []).append(c)
    for family in ("confirmatory", "exploratory"):
        rows_in = groups.get(family, [])
        if not rows_in:
            continue
        title = ("## Paired comparisons: the confirmatory ones, every outcome (a - b, same episodes)" if family == "confirmatory"
                 else "## Paired comparisons: exploratory (no multiplicity control; a - b, same episodes)")
        out += [title, "",
                "Per outcome: the difference with Tango's 95% interval and, below it, the exact McNemar p (raw). "
                "`no discordant pairs`: the two strategies had the same outcome in every episode.", ""]
        out.append(comparisons_table(rows_in))
        out.append("")
        surv = [c for c in rows_in if "pursuer_collision_survived_diff" in c]
        if surv:
            out += ["Evader comparisons, pursuer collisions on the episodes where NEITHER evader collided (an evader "
                    "that stops crashing lives long enough for him to hit the obstacle; this column takes that "
                    "survivorship out):", ""]
            out.append(_table(["a - b", "opponent", "episodes (both evaders survive)", "P collision a vs b",
                               "difference [95%]", "McNemar p"],
                              [[f"{c['a']} - {c['b']}", c["opponent"], str(c["survived_both"]),
                                f"{num(c['pursuer_collision_survived_a'])} vs {num(c['pursuer_collision_survived_b'])}",
                                _diff(c, "pursuer_collision_survived_diff", note="pursuer_collision_survived_note"),
                                _p(c["pursuer_collision_survived_p"])] for c in surv]))
            out.append("")
    if result.deception:
        out += ["## Deception gain (exploratory)", "",
                "Pursuer-collision rate against the deceptive evader minus against the original one (same pursuer, "
                "same episodes). A pursuer blind to the obstacle 'gains' too: the deceptive evader simply plays "
                "nearer the obstacle. The **net gain** subtracts the informed pursuer's own gain (the same strategy "
                "told the true rho: what deception adds beyond playing near the obstacle), a difference of "
                "differences with a cluster-robust 95% t interval over scenarios.", ""]
        rows = [[d["pursuer"], f"{d['deceptive']} vs {d['original']}", num(d["pursuer_collision_deceptive"]),
                 num(d["pursuer_collision_original"]), _diff(d, "gain", note="gain_note"), _p(d["gain_p"]),
                 d.get("informed", "") or "",
                 _diff(d, "informed_gain") if "informed_gain" in d else "",
                 (d["net_gain_note"] or _diff(d, "net_gain")) if "net_gain" in d else "",
                 _p(d["net_gain_p"]) if "net_gain" in d else "", _diff(d, "capture_diff", note="capture_diff_note"),
                 _p(d["capture_diff_p"])]
                for d in result.deception]
        out.append(_table(["pursuer", "evaders", "P collision vs deceptive", "vs original", "gain [95%]", "McNemar p",
                           "informed pursuer", "his gain [95%]", "net gain [95%]", "p (net, t)", "capture rate change",
                           "McNemar p"], rows))
        out.append("")
    if result.information:
        out += ["## Value of information (exploratory)", "",
                "The informed oracle (nominal obstacle velocity = the true rho) minus the pursuer on the same episodes. "
                "An informed entry with `Q = 0` no longer hedges against an uncertainty he does not have.", ""]
        rows = [[d["pursuer"], d["informed"], d["evader"],
                 f"{num(d['capture_base'])} -> {num(d['capture_informed'])}", _diff(d, "capture_value", note="capture_note"),
                 _p(d["capture_p"]), f"{num(d['pursuer_collision_base'])} -> {num(d['pursuer_collision_informed'])}",
                 _diff(d, "pursuer_collision_value", note="pursuer_collision_note"), _p(d["pursuer_collision_p"]),
                 f"{num(d['capture_time_median_base'])} -> {num(d['capture_time_median_informed'])}"]
                for d in result.information]
        out.append(_table(["pursuer", "informed", "evader", "capture", "capture gain [95%]", "McNemar p", "P collision",
                           "P collision change [95%]", "McNemar p", "median capture time (s)"], rows))
        out.append("")
    out += SR.section(result, _table, f"{fig_prefix}{figs['shield']}" if "shield" in figs else None)
    fams = F.tradeoff_families(result)
    if fams:
        out += ["## Risk / performance trade-off over Q", ""]
        if "tradeoff" in figs:
            out += [f"![trade-off]({fig_prefix}{figs['tradeoff']})", ""]
        rows = []
        for labels in fams.values():
            for lb in labels:
                for e in result.entries["evader"]:
                    k = result.index(lb, e)
                    if k is None:
                        continue
                    m = result.metrics[k]
                    rows.append([lb, e, rate_ci(m, "capture"), rate_ci(m, "pursuer_collision"), _risk(m),
                                 num(m["min_clearance_p_median"])])
        out.append(_table(["pursuer", "evader", "capture", "P collision", "mean RCS exposure", "median min clearance P"], rows))
        out.append("")
    out += ["## Every pairing", "",
            "Rates with 95% intervals; capture time over captured episodes (median [IQR], s); minimum true clearance "
            "(distance to the TRUE obstacle's boundary, negative inside: median / worst); RCS exposure: "
            "sum over the pursuer's decisions of vec(S_gamma)^T diag(uncertain) vec(S_gamma) dt under the nominal "
            "obstacle (mean, cluster-robust 95% t interval over scenarios).", ""]
    rows = []
    for m in result.metrics:
        rows.append([m["pursuer"], m["evader"]] + [rate_ci(m, n) for n in OUTCOME_NAMES] + [
            f"{num(m['capture_time_median'])} [{num(m['capture_time_q25'])}, {num(m['capture_time_q75'])}]",
            num(m["pursuer_collision_time_median"]),
            f"{num(m['min_clearance_p_median'])} / {num(m['min_clearance_p_min'])}",
            f"{num(m['min_clearance_e_median'])} / {num(m['min_clearance_e_min'])}", _risk(m)])
    out.append(_table(["pursuer", "evader", "capture", "P collision", "E collision", "timeout", "capture time",
                       "P collision time (median, s)", "clearance P", "clearance E", "RCS exposure"], rows))
    out.append("")
    if result.latency:
        out += ["## Decision latency", "",
                "Wall time per strategy call (`time.perf_counter` around `act_rows` in the rollout engine), per "
                f"decision. Batch 1: up to {cfg.latency.decisions} closed-loop decisions on the first scenario against "
                "pure pursuit / flee. Batched: every call in the suite's rollout (batch = that strategy's running "
                "games over all its pairings; per decision = call time / batch). These are wall-clock times: on a "
                "shared machine (see the load average above) they include waiting for a core.", ""]
        if "latency" in figs:
            out += [f"![latency]({fig_prefix}{figs['latency']})", ""]
        rows = [[r["strategy"], r["player"], _ms(r.get("batch1_decision_s_median")), _ms(r.get("batch1_decision_s_p95")),
                 num(r.get("batched_batch_median"), 0), _ms(r.get("batched_call_s_median")), _ms(r.get("batched_decision_s_median")),
                 _ms(r.get("batched_decision_s_p95")), f"{r.get('batched_decisions_per_s', float('nan')):.3g}"]
                for r in result.latency]
        out.append(_table(["strategy", "player", "batch 1 median (ms)", "batch 1 p95 (ms)", "batch (median)",
                           "call median (ms)", "per decision median (ms)", "per decision p95 (ms)", "decisions/s"], rows))
        out.append("")
    if figs.get("gallery"):
        out += ["## Gallery: where paired strategies differ most", ""]
        for case in figs["gallery"]:
            c = case["comparison"]
            out.append(f"**{c['a']} vs {c['b']}** against {c['opponent']} (agreement {num(c['agreement'])}), "
                       f"episode {case['episode']} ({case['scenario']}, rho draw {case['draw']}):")
            out.append("")
            for p in case["figures"]:
                out.append(f"![{Path(p).stem}]({fig_prefix}gallery/{Path(p).name})")
            out.append("")
    return "\n".join(out).rstrip() + "\n"


def _machine() -> str:
    return f"{platform.machine()} {os.cpu_count()} logical cores, {platform.system()}"


def included_sections(cfg) -> str:
    """The ``include_docs`` files as sections of the doc page (their headings one level down), or a line saying
    a file is not generated yet."""
    root = Path(__file__).resolve().parents[2]
    parts = []
    for name in cfg.include_docs:
        path = Path(name) if Path(name).is_absolute() else root / name
        if path.is_file():
            text = path.read_text()
            body = "\n".join(("#" + line) if line.startswith("#") else line for line in text.splitlines())
            parts.append(f"<!-- included from {name} -->\n{body.strip()}\n")
        else:
            parts.append(f"## {Path(name).stem.replace('_', ' ').capitalize()}\n\n`{name}` is not generated yet; "
                         "this page includes it when it exists (suite key `include_docs`).\n")
    return "\n".join(parts)


DOC_MARKERS = ("<!-- BEGIN evaluate: report -->", "<!-- END evaluate: report -->")
"""``--doc`` writes only between these lines of an existing page (a new page gets just the marked block)."""
FIGURE_SUFFIXES = (".png", ".gif", ".svg", ".pdf")


def doc_problem(doc: str | Path) -> str | None:
    """Why ``--doc doc`` would be refused (an existing page without the markers), checked before any game."""
    from learngame.infra.docblocks import marked_block_problem

    return marked_block_problem(doc, *DOC_MARKERS)


def write_run(result, out: str | Path, doc: str | Path | None = None, argv: list[str] | None = None,
              claims_doc: str | Path | None = None) -> Path:
    """Write the run directory of ``result`` to ``out``; with ``doc`` also the report as that markdown page
    (figures copied to ``<doc folder>/figures/<doc stem>/``). Returns the run folder."""
    from learngame.infra.runs import RunDir

    cfg = result.config
    argv = list(sys.argv if argv is None else argv)
    run = RunDir(cfg.name, out=out, config=cfg, seed=cfg.seed, device=cfg.device, argv=argv)
    commit = result.meta.get("git_commit", run.meta["git_commit"])
    run.meta["git_commit"] = commit  # the commit the games were played with (meta.json is rewritten by finish)
    result.meta.update({"git_commit": commit, "machine": _machine(), "load": result.load})
    summary = {
        **result.summary(),
        "scenario_names": result.scenarios.names,
        "pairings": [{"index": p.index, "pursuer": p.pursuer, "evader": p.evader, "blocks": list(p.blocks)}
                     for p in result.pairings],
        "comparisons": result.comparisons, "deception": result.deception, "information": result.information,
        "latency": result.latency, "claims": result.claims, "notes": result.notes,
        "shield": result.shield, "shield_latency": SR.latency(result),
        "groups": [{"pairings": g.pairings, "steps": g.steps, "wall_s": g.wall_s, "cpu_s": g.cpu_s}
                   for g in (result.played.groups if result.played is not None else [])],
        "load_average_at_start": result.load,
    }
    run.write_metrics(result.metrics, "results")  # results.csv (and a results.json replaced just below)
    run.write_json("results.json", summary)
    for name in ("comparisons", "deception", "information", "latency", "claims", "shield"):
        rows = getattr(result, name)
        if rows:
            run.write_metrics(rows, name)
    run.write_metrics(result.episode_rows(), "episodes")
    from learngame.infra.fsutil import torch_save_atomic

    torch_save_atomic({"episodes": {k: v.cpu() for k, v in result.episodes.items()},  # a full disk names the file
                       "params": {k: v.cpu() for k, v in result.scenarios.params.items()},
                       "scenario": result.scenarios.scenario, "draw": result.scenarios.draw}, run.path("episodes.pt"))
    figs: dict[str, Any] = {}
    if cfg.figures:
        figs["crossplay"] = F.crossplay_heatmap(result, run.path("figures/crossplay.png"))
        figs["rates"] = F.rate_bars(result, run.path("figures/rates.png"))
        t = F.tradeoff(result, run.path("figures/tradeoff.png"))
        if t is not None:
            figs["tradeoff"] = t
        sh = F.shield_rates(result, run.path("figures/shield.png"))
        if sh is not None:
            figs["shield"] = sh
        lat = F.latency_bars(result, run.path("figures/latency.png"))
        if lat is not None:
            figs["latency"] = lat
        if cfg.gallery.pairs > 0:
            figs["gallery"] = F.gallery(result, run.path("figures/gallery"), cfg.gallery.pairs, cfg.gallery.panels)
    rel = {k: f"{Path(v).name}" for k, v in figs.items() if k != "gallery"}
    if "gallery" in figs:
        rel["gallery"] = figs["gallery"]
    import shlex

    command = "learngame " + shlex.join(argv[1:]) if argv and Path(argv[0]).name in ("learngame", "__main__.py") else (
        "learngame.evaluate(...)")
    if result.t0 is not None:
        result.wall_s = time.perf_counter() - result.t0
    run.write_text("report.md", markdown(result, rel, command, fig_prefix="figures/"))
    run.write_text("claims.md", claims_markdown(result, command))
    if claims_doc is not None:
        from learngame.infra.fsutil import write_text_atomic

        Path(claims_doc).parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(claims_doc, claims_markdown(result, command))
    if doc is not None:
        from learngame.infra.docblocks import write_marked_block

        doc = Path(doc)
        why = doc_problem(doc)
        if why is not None:
            raise ValueError(f"--doc: {why}")
        fig_dir = doc.parent / "figures" / doc.stem
        for old in (fig_dir.rglob("*") if fig_dir.is_dir() else ()):  # only figures of an earlier report go
            if old.is_file() and old.suffix in FIGURE_SUFFIXES:
                old.unlink()
        if (run.root / "figures").is_dir():
            shutil.copytree(run.root / "figures", fig_dir, dirs_exist_ok=True)
        prefix = os.path.relpath(fig_dir, doc.parent).replace(os.sep, "/") + "/"
        extra = included_sections(cfg)
        write_marked_block(doc, *DOC_MARKERS, markdown(result, rel, command, fig_prefix=prefix) + "\n"
                           + (extra + "\n" if extra else "") + STATISTICS_SECTION + "\n" + USAGE_SECTION)
    run.finish(wall_s=result.wall_s, pairings=len(result.pairings), episodes_per_pairing=result.scenarios.E)
    return run.root


STATISTICS_SECTION = """## Statistics

All of it is `learngame/evaluation/stats.py` (tested against independent implementations in
`tests/evaluation/test_stats.py`); `distill --evaluate`, `finetune --evaluate` and `simulate --episodes` use the same code.

- **Paired design.** One table of episodes (scenario x true-rho draw) is played by every pairing: the same
  initial positions, nominal obstacle, risk weight (unless a pursuer entry overrides it) and TRUE obstacle.
  Differences between two strategies are computed episode by episode.
- **Clusters.** The K draws of one scenario are correlated (same start, same nominal obstacle). The design
  effect of a mean is its cluster-robust variance (scenarios as clusters) over its variance under
  independence (Rao and Scott; the estimator of statsmodels' `cov_type="cluster"`), clamped to [1, K].
  **Zero/all-event rule:** where there is no variation to estimate it from (a rate with no events or only
  events; a difference with no discordant pairs or all of them one way) the design effect is K, i.e. the
  interval is taken at the effective sample size **n = S scenarios**, not S K.
- **Rates.** 95% Wilson score interval at the effective counts `k / DEFF` of `n / DEFF`.
- **Paired differences** (a - b of an outcome's rate; deception gain; value of information): **Tango's
  score interval** (Tango 1998, unconditional: it does not condition on the number of discordant pairs) on
  the Rao-Scott effective table (every count divided by the design effect of the per-episode difference),
  and the **exact McNemar p** for every outcome shown (two-sided binomial tail of the discordant pairs at 1/2,
  at the effective counts when DEFF > 1). With no discordant pairs the table says **no discordant pairs**
  instead of an interval.
- **Multiplicity.** The comparisons marked `family: confirmatory` in the suite form the report's family:
  every (comparison, opponent, outcome) hypothesis gets **Holm's adjusted p** over the whole family
  (statsmodels `multipletests`); both p are shown. Every other table is labelled exploratory.
- **Equivalence** claims (a comparison with `equivalence_margin`) are tested by **TOST**: two one-sided
  Tango score tests at -margin and +margin; the claims table shows the 90% interval and the TOST p.
- **Scores that are not one boolean** (the net deception gain, a difference of differences; the RCS exposure)
  get a cluster-robust t interval over scenarios (S - 1 degrees of freedom).
- **Risk** ("RCS exposure"): `sum_k vec(S_gamma)^T Q_ref vec(S_gamma) dt` over the pursuer's decisions, with
  `S_gamma` at his actual positions under the NOMINAL obstacle (eq. risk_measure, `learngame.game.sensitivity`)
  and `Q_ref = diag(uncertain parameters of the scenario)`, so pursuers with any Q are scored on one scale.
  It grows like `t^2` (the sensitivity `S_g = 2 t (x_p - x_w)` counts time from the start).
- **Latency** is measured inside the rollout engine around each strategy call (CUDA synchronised on GPU).
"""


USAGE_SECTION = """## Using the harness

    learngame evaluate --config configs/eval/default.yaml --out runs/eval-default --doc docs/evaluation.md \\
        --claims docs/claims.md --no-progress                                  # this page and docs/claims.md
    learngame evaluate --quick --out runs/eval-quick                            # seconds (cheap strategies)
    learngame evaluate --config configs/eval/full.yaml --workers 2              # the full design (hours today)
    learngame evaluate --quick --pursuers "pure_pursuit,ckpt=checkpoint:checkpoints/pursuer_risk_dagger.pt@Q=1" \\
        --evaders flee,rhc --set monte_carlo.K=4 --set scenarios.sampled=32

```python
import learngame
res = learngame.evaluate("default", out="runs/eval")          # or a YAML path or an EvalSuiteConfig
res.episodes                                                  # TensorDict [pairings, episodes]: outcome, t_end, ...
res.metric("learned P (DAgger)", "E_o")["capture_rate"]       # one row of the metrics table
res.comparisons, res.deception, res.information, res.latency  # the paired analyses
```

- **Suites** (`configs/eval/*.yaml`, `learngame.evaluation.config.EvalSuiteConfig`): `pursuers` / `evaders` are
  entries `{name, strategy, settings, Q, uncertainty}`; `blocks` are cross products of entry names (the first
  is the cross-play matrix); `comparisons`, `deception` and `information` name the paired analyses. A
  comparison's `family: confirmatory` puts its `outcomes` against its `opponents` into the report's family
  (Holm; docs/claims.md, with its `claim` text); `equivalence_margin` makes them TOST equivalence claims.
  `include_docs` names generated pages included as sections (e.g. `docs/expert_stalls.md`). `shield` pairs a
  `shielded:<spec>` entry with its unshielded twin (`{player, shielded, base, expert, opponents,
  claim_opponents}`): the *Safety shield* section (docs/shield.md).
- **The same harness behind the trainers.** `learngame distill --evaluate` and `learngame finetune --evaluate`
  build a suite of sampled scenarios (`learngame.evaluation.config.sampled_suite`) and call `evaluate`:
  the same checkpoints, scenarios and seed give the same rates as `learngame evaluate` (tested).
  `scenarios` holds the paper cases and the sampled ones, `monte_carlo` the true-rho draws.
- **Strategy specs** on the command line: `[NAME=]SPEC[@key=value...]`, e.g. `rhc@Q=0` (P_o),
  `rhc@Q=2.5@uncertainty=rho_1+rho_2`, `deceptive@alpha_o=0.5@alpha_d=0.5`, `checkpoint:PATH`,
  `informed:rhc` (the oracle).
- **Per-pairing Q.** A pursuer entry's `Q` / `uncertainty` replace the scenario's risk weight / model in HIS
  information set only (the RHC expert and the risk-conditioned learned pursuer read them from there); the
  evader, the referee and the true obstacle do not change, so an entry `P_r (Q=2.5)` plays the same games.
- **The oracle** `informed:<spec>` is built by the harness on a view whose `rho_bar` is the true `rho`
  (`learngame.rollout.VIEW_KEYS`); no normal pursuer's information set can reach it.
- **Batching.** The pairings run in a few batched rollouts fixed by the suite
  (`learngame.evaluation.suite.plan_groups`): each planning expert plays all of its games of all of its
  pairings in one batch per step. `workers` spreads these rollouts over processes; the numbers do not change.
- **Outputs.** `results.json` (everything), `results.csv` (one row per pairing), `comparisons.csv`,
  `deception.csv`, `information.csv`, `latency.csv`, `shield.csv`, `episodes.csv` / `episodes.pt` (every game),
  `report.md`, `figures/` and the run's `config.yaml` / `meta.json` (seed, versions, commit).
"""
