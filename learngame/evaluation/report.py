"""Write an evaluation's run directory: ``results.json``, ``results.csv``, the paired analyses as CSV,
``episodes.csv`` / ``episodes.pt``, figures and ``report.md`` (optionally also a doc page)."""

from __future__ import annotations

import math
import os
import platform
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from learngame.evaluation import figures as F
from learngame.evaluation.metrics import OUTCOME_NAMES

SHORT = {"capture": "capture", "pursuer_collision": "P collision", "evader_collision": "E collision", "timeout": "timeout"}


def _f(x: Any, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}f}"


def _ci(m: dict, name: str, digits: int = 2) -> str:
    return f"{_f(m[name + '_rate'], digits)} [{_f(m[name + '_lo'], digits)}, {_f(m[name + '_hi'], digits)}]"


def _diff(d: dict, key: str, digits: int = 2) -> str:
    v, lo, hi = d[key], d[key + "_lo"], d[key + "_hi"]
    return f"{v:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]" if math.isfinite(v) else "n/a"


def _p(p: float) -> str:
    return "n/a" if not math.isfinite(p) else ("<0.001" if p < 1e-3 else f"{p:.3f}")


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
    for player in ("pursuer", "evader"):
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
    kinds = {"disc": f"`disc`: |rho - rho_bar| uniform in [{mc.dev[0]}, {mc.dev[1]}], uniform direction",
             "gaussian": f"`gaussian`: Cartesian normal, std {list(mc.std)}",
             "polar_gaussian": f"`polar_gaussian`: speed std {mc.std[0]}, heading std {mc.std[1]} deg"}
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
        "draws per scenario, see docs/evaluation.md#statistics); paired differences (a - b on the same episodes) "
        "a 95% cluster-bootstrap BCa interval over scenarios and the exact McNemar p (episodes treated as "
        "independent)."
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
                row.append(_ci(result.metrics[k], name) if k is not None else "")
            rows.append(row)
        out += [f"**{SHORT[name]} rate** (rows: pursuer, columns: evader)", "", _table(["pursuer \\ evader"] + es, rows), ""]
    if "rates" in figs:
        out += [f"![rates]({fig_prefix}{figs['rates']})", ""]

    if result.comparisons:
        out += ["## Paired comparisons (a - b, same episodes)", ""]
        rows = []
        for c in result.comparisons:
            rows.append([
                f"{c['a']} - {c['b']}", c["opponent"],
                f"{_f(c['agreement'])} [{_f(c['agreement_lo'])}, {_f(c['agreement_hi'])}]",
                _diff(c, "capture_diff"), _diff(c, "pursuer_collision_diff"), _diff(c, "evader_collision_diff"),
                _diff(c, "timeout_diff"), _p(c["capture_mcnemar_p"]),
                f"{c['both_captured']}: {_f(c['capture_time_rel_diff_median'], 3)}",
            ])
        out.append(_table(["a - b", "opponent", "outcome agreement", "capture", "P collision", "E collision", "timeout",
                           "McNemar p (capture)", "both captured: median (t_a - t_b)/t_b"], rows))
        out.append("")
    if result.deception:
        out += ["## Deception gain", "",
                "Pursuer-collision rate against the deceptive evader minus against the original one (same pursuer, same episodes).", ""]
        rows = [[d["pursuer"], f"{d['deceptive']} vs {d['original']}", _f(d["pursuer_collision_deceptive"]),
                 _f(d["pursuer_collision_original"]), _diff(d, "gain"), _p(d["gain_mcnemar_p"]), _diff(d, "capture_diff")]
                for d in result.deception]
        out.append(_table(["pursuer", "evaders", "P collision vs deceptive", "vs original", "gain [95%]", "McNemar p",
                           "capture rate change"], rows))
        out.append("")
    if result.information:
        out += ["## Value of information", "",
                "The informed oracle (nominal obstacle velocity = the true rho) minus the pursuer on the same episodes.", ""]
        rows = [[d["pursuer"], d["informed"], d["evader"],
                 f"{_f(d['capture_base'])} -> {_f(d['capture_informed'])}", _diff(d, "capture_value"),
                 f"{_f(d['pursuer_collision_base'])} -> {_f(d['pursuer_collision_informed'])}",
                 _diff(d, "pursuer_collision_value"),
                 f"{_f(d['capture_time_median_base'])} -> {_f(d['capture_time_median_informed'])}"]
                for d in result.information]
        out.append(_table(["pursuer", "informed", "evader", "capture", "capture gain [95%]", "P collision",
                           "P collision change [95%]", "median capture time (s)"], rows))
        out.append("")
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
                    rows.append([lb, e, _ci(m, "capture"), _ci(m, "pursuer_collision"), _f(m["risk_mean"], 3),
                                 _f(m["min_clearance_p_median"])])
        out.append(_table(["pursuer", "evader", "capture", "P collision", "mean RCS exposure", "median min clearance P"], rows))
        out.append("")
    out += ["## Every pairing", "",
            "Rates with 95% intervals; capture time over captured episodes (median [IQR], s); minimum true clearance "
            "(distance to the TRUE obstacle's boundary, negative inside: median / worst); RCS exposure: "
            "sum over the pursuer's decisions of vec(S_gamma)^T diag(uncertain) vec(S_gamma) dt under the nominal "
            "obstacle (mean).", ""]
    rows = []
    for m in result.metrics:
        rows.append([m["pursuer"], m["evader"]] + [_ci(m, n) for n in OUTCOME_NAMES] + [
            f"{_f(m['capture_time_median'])} [{_f(m['capture_time_q25'])}, {_f(m['capture_time_q75'])}]",
            f"{_f(m['min_clearance_p_median'])} / {_f(m['min_clearance_p_min'])}",
            f"{_f(m['min_clearance_e_median'])} / {_f(m['min_clearance_e_min'])}", _f(m["risk_mean"], 3)])
    out.append(_table(["pursuer", "evader", "capture", "P collision", "E collision", "timeout", "capture time",
                       "clearance P", "clearance E", "RCS exposure"], rows))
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
                 _f(r.get("batched_batch_median"), 0), _ms(r.get("batched_call_s_median")), _ms(r.get("batched_decision_s_median")),
                 _ms(r.get("batched_decision_s_p95")), f"{r.get('batched_decisions_per_s', float('nan')):.3g}"]
                for r in result.latency]
        out.append(_table(["strategy", "player", "batch 1 median (ms)", "batch 1 p95 (ms)", "batch (median)",
                           "call median (ms)", "per decision median (ms)", "per decision p95 (ms)", "decisions/s"], rows))
        out.append("")
    if figs.get("gallery"):
        out += ["## Gallery: where paired strategies differ most", ""]
        for case in figs["gallery"]:
            c = case["comparison"]
            out.append(f"**{c['a']} vs {c['b']}** against {c['opponent']} (agreement {_f(c['agreement'])}), "
                       f"episode {case['episode']} ({case['scenario']}, rho draw {case['draw']}):")
            out.append("")
            for p in case["figures"]:
                out.append(f"![{Path(p).stem}]({fig_prefix}gallery/{Path(p).name})")
            out.append("")
    return "\n".join(out).rstrip() + "\n"


def _machine() -> str:
    return f"{platform.machine()} {os.cpu_count()} logical cores, {platform.system()}"


DOC_MARKERS = ("<!-- BEGIN evaluate: report -->", "<!-- END evaluate: report -->")
"""``--doc`` writes only between these lines of an existing page (a new page gets just the marked block)."""
FIGURE_SUFFIXES = (".png", ".gif", ".svg", ".pdf")


def doc_problem(doc: str | Path) -> str | None:
    """Why ``--doc doc`` would be refused (an existing page without the markers), checked before any game."""
    from learngame.fsutil import marked_block_problem

    return marked_block_problem(doc, *DOC_MARKERS)


def write_run(result, out: str | Path, doc: str | Path | None = None, argv: list[str] | None = None) -> Path:
    """Write the run directory of ``result`` to ``out``; with ``doc`` also the report as that markdown page
    (figures copied to ``<doc folder>/figures/<doc stem>/``). Returns the run folder."""
    from learngame.runs import RunDir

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
        "latency": result.latency, "notes": result.notes,
        "groups": [{"pairings": g.pairings, "steps": g.steps, "wall_s": g.wall_s, "cpu_s": g.cpu_s}
                   for g in (result.played.groups if result.played is not None else [])],
        "load_average_at_start": result.load,
    }
    run.write_metrics(result.metrics, "results")  # results.csv (and a results.json replaced just below)
    run.write_json("results.json", summary)
    for name in ("comparisons", "deception", "information", "latency"):
        rows = getattr(result, name)
        if rows:
            run.write_metrics(rows, name)
    run.write_metrics(result.episode_rows(), "episodes")
    from learngame.fsutil import torch_save_atomic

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
        lat = F.latency_bars(result, run.path("figures/latency.png"))
        if lat is not None:
            figs["latency"] = lat
        if cfg.gallery.pairs > 0:
            figs["gallery"] = F.gallery(result, run.path("figures/gallery"), cfg.gallery.pairs, cfg.gallery.panels)
    rel = {k: f"{Path(v).name}" for k, v in figs.items() if k != "gallery"}
    if "gallery" in figs:
        rel["gallery"] = figs["gallery"]
    command = " ".join(["learngame"] + argv[1:]) if argv and Path(argv[0]).name in ("learngame", "__main__.py") else (
        "learngame.evaluate(...)")
    if result.t0 is not None:
        result.wall_s = time.perf_counter() - result.t0
    run.write_text("report.md", markdown(result, rel, command, fig_prefix="figures/"))
    if doc is not None:
        from learngame.fsutil import write_marked_block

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
        write_marked_block(doc, *DOC_MARKERS, markdown(result, rel, command, fig_prefix=prefix) + "\n"
                           + STATISTICS_SECTION + "\n" + USAGE_SECTION)
    run.finish(wall_s=result.wall_s, pairings=len(result.pairings), episodes_per_pairing=result.scenarios.E)
    return run.root


STATISTICS_SECTION = """## Statistics

- **Paired design.** One table of episodes (scenario x true-rho draw) is played by every pairing: the same
  initial positions, nominal obstacle, risk weight (unless a pursuer entry overrides it) and TRUE obstacle.
  Differences between two strategies are computed episode by episode.
- **Rates.** 95% Wilson score interval (`scipy.stats.binomtest(k, n).proportion_ci(method="wilson")`). The K
  draws of one scenario are correlated (same start, same nominal obstacle), so the interval is taken at the
  effective sample size `n / DEFF`, with Kish's design effect `DEFF = 1 + (K - 1) ICC` and the intra-scenario
  correlation `ICC` from a one-way ANOVA of the outcome indicator over scenarios (clamped at 0; `K = 1` gives
  the plain interval). With complete within-scenario agreement the interval is that of `S` independent games.
- **Paired differences** (learned vs expert, deception gain, value of information): the difference of rates
  with a 95% cluster-bootstrap interval: `scipy.stats.bootstrap(..., paired=True, method="BCa")` over the
  per-scenario mean outcomes, i.e. whole scenarios are resampled with their K draws. The exact McNemar test
  (`binomtest` of the discordant episodes at 1/2) is listed too; it treats episodes as independent, so for
  `K > 1` its p-value is optimistic, and the bootstrap interval is the one to read.
- **Risk** ("RCS exposure"): `sum_k vec(S_gamma)^T Q_ref vec(S_gamma) dt` over the pursuer's decisions, with
  `S_gamma` at his actual positions under the NOMINAL obstacle (eq. risk_measure, `learngame.game.sensitivity`)
  and `Q_ref = diag(uncertain parameters of the scenario)`, so pursuers with any Q are scored on one scale.
  It grows like `t^2` (the sensitivity `S_g = 2 t (x_p - x_w)` counts time from the start).
- **Latency** is measured inside the rollout engine around each strategy call (CUDA synchronised on GPU).
"""


USAGE_SECTION = """## Using the harness

    learngame evaluate --config configs/eval/default.yaml --out runs/eval      # this page's suite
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
  is the cross-play matrix); `comparisons`, `deception` and `information` name the paired analyses.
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
  `deception.csv`, `information.csv`, `latency.csv`, `episodes.csv` / `episodes.pt` (every game),
  `report.md`, `figures/` and the run's `config.yaml` / `meta.json` (seed, versions, commit).
"""
