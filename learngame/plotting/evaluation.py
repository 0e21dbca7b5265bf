"""Figures of an evaluation: rate bars with intervals, cross-play heat maps, the risk/performance
trade-off over Q, decision latency, the safety shield's rates, and a gallery of paper-style snapshots
(:mod:`learngame.plotting.scene`).

Each takes the :class:`learngame.evaluation.harness.EvaluationResult` it is handed (its metrics, pairings,
comparisons and the trajectories it replays) and writes one PNG; nothing here plays a game.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from learngame.game.events import Outcome
from learngame.plotting.scene import plot_snapshots
from learngame.plotting.style import new_figure, save

OUTCOME_LABELS = {
    "capture": "capture", "pursuer_collision": "pursuer collision", "evader_collision": "evader collision",
    "timeout": "timeout",
}


def _main_block(result) -> tuple[list[str], list[str]]:
    """Pursuers and evaders of the first block, in entry order."""
    name = result.config.blocks[0].name
    ps, es = [], []
    for p in result.pairings:
        if name in p.blocks:
            if p.pursuer not in ps:
                ps.append(p.pursuer)
            if p.evader not in es:
                es.append(p.evader)
    order_p = list(result.entries["pursuer"])
    order_e = list(result.entries["evader"])
    return sorted(ps, key=order_p.index), sorted(es, key=order_e.index)


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_").lower() or "x"


def rate_bars(result, path: str | Path) -> Path:
    """One panel per outcome: the rate of every pairing of the first block, Wilson 95% intervals."""
    ps, es = _main_block(result)
    fig = new_figure(max(8.0, 1.2 * len(es) * max(1, len(ps)) * 0.35 + 4), 7.5)
    axes = fig.subplots(2, 2, squeeze=False).ravel()
    width = 0.8 / max(len(ps), 1)
    colors = [f"C{i % 10}" for i in range(len(ps))]
    for ax, name in zip(axes, OUTCOME_LABELS):
        for i, p in enumerate(ps):
            xs, ys, lo, hi = [], [], [], []
            for j, e in enumerate(es):
                k = result.index(p, e)
                if k is None:
                    continue
                m = result.metrics[k]
                xs.append(j - 0.4 + width * (i + 0.5))
                ys.append(m[f"{name}_rate"])
                lo.append(m[f"{name}_rate"] - m[f"{name}_lo"])
                hi.append(m[f"{name}_hi"] - m[f"{name}_rate"])
            ax.bar(xs, ys, width, color=colors[i], label=p, yerr=[lo, hi], capsize=2, error_kw={"lw": 0.8})
        ax.set_xticks(range(len(es)), es, rotation=30, ha="right", fontsize=8)
        ax.set_ylim(0, 1)
        ax.set_ylabel("rate (95% interval)")
        ax.set_title(OUTCOME_LABELS[name])
        ax.grid(True, axis="y", lw=0.3, alpha=0.5)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=min(len(ps), 6), fontsize=8, frameon=False, title="pursuer")
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return save(fig, path)


def crossplay_heatmap(result, path: str | Path) -> Path:
    """Pursuers x evaders of the first block: capture, pursuer-collision and evader-collision rates."""
    ps, es = _main_block(result)
    names = ("capture", "pursuer_collision", "evader_collision")
    w = max(4.0, 0.95 * len(es) + 2.2)
    h = max(2.5, 0.55 * len(ps) + 1.6)
    fig = new_figure(w * len(names), h)
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    for ax, name in zip(axes, names):
        grid = np.full((len(ps), len(es)), np.nan)
        for i, p in enumerate(ps):
            for j, e in enumerate(es):
                k = result.index(p, e)
                if k is not None:
                    grid[i, j] = result.metrics[k][f"{name}_rate"]
        im = ax.imshow(np.ma.masked_invalid(grid), vmin=0, vmax=1, cmap="viridis", aspect="auto")
        for i, p in enumerate(ps):
            for j, e in enumerate(es):
                k = result.index(p, e)
                if k is None:
                    continue
                m = result.metrics[k]
                color = "black" if grid[i, j] > 0.6 else "white"
                ax.text(j, i, f"{m[name + '_rate']:.2f}\n[{m[name + '_lo']:.2f}, {m[name + '_hi']:.2f}]",
                        ha="center", va="center", fontsize=6.5, color=color)
        ax.set_xticks(range(len(es)), es, rotation=30, ha="right", fontsize=8)
        ax.set_yticks(range(len(ps)), ps, fontsize=8)
        ax.set_xlabel("evader")
        ax.set_ylabel("pursuer")
        ax.set_title(f"{OUTCOME_LABELS[name]} rate")
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
    fig.tight_layout()
    return save(fig, path)


def _family(entry) -> str:
    c = entry.config
    return f"{'informed:' if c.informed else ''}{entry.spec}|{sorted(c.settings.items())}|{c.uncertainty}"


def tradeoff_families(result) -> dict[str, list[str]]:
    """Pursuer entries that differ only in Q (at least two values), by family."""
    fam: dict[str, list[str]] = {}
    for label, e in result.entries["pursuer"].items():
        fam.setdefault(_family(e), []).append(label)
    out = {}
    for key, labels in fam.items():
        qs = {_q_value(result.entries["pursuer"][lb]) for lb in labels}
        if len(qs) >= 2:
            out[key] = sorted(labels, key=lambda lb: _q_sort(result.entries["pursuer"][lb]))
    return out


def _q_value(entry) -> str:
    q = entry.config.Q
    return "scenario" if q is None else str(q)


def _q_sort(entry) -> float:
    q = entry.config.Q
    if q is None:
        return math.inf
    return float(q) if not isinstance(q, list) else float(np.trace(np.asarray(q)))


def _point_label(ax, text: str, x: float, y: float, color: str) -> None:
    """A small label next to a point, on the side toward the inside of the panel (call it after the axis
    limits are set), so that it is never cut at the panel's or the figure's edge or drawn over the next panel."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    right, top = (x - x0) > 0.6 * (x1 - x0), (y - y0) > 0.85 * (y1 - y0)
    ax.annotate(text, (x, y), textcoords="offset points", xytext=(-4 if right else 4, -4 if top else 4),
                ha="right" if right else "left", va="top" if top else "bottom", fontsize=7, color=color,
                annotation_clip=False)


def tradeoff(result, path: str | Path) -> Path | None:
    """Capture vs pursuer-collision rate as Q varies (one panel per evader, one line per family)."""
    fams = tradeoff_families(result)
    if not fams:
        return None
    def swept(e: str) -> bool:  # a family plays this evader at two or more fixed Q
        return any(sum(result.index(lb, e) is not None and result.entries["pursuer"][lb].config.Q is not None
                       for lb in labels) >= 2 for labels in fams.values())

    evaders = [e for e in result.entries["evader"] if swept(e)]
    if not evaders:
        return None
    fig = new_figure(4.2 * len(evaders), 4.0)
    axes = fig.subplots(1, len(evaders), squeeze=False)[0]
    for ax, e in zip(axes, evaders):
        marks = []  # point labels, placed once the limits are known
        for n, labels in enumerate(fams.values()):
            pts = [(lb, result.metric(lb, e)) for lb in labels if result.index(lb, e) is not None]
            # the family's name: its first entry's label without the "(Q=...)" suffix
            name = re.sub(r"\s*\(Q=[^)]*\)", "", labels[0]) or labels[0]
            for fixed, style in ((True, "-o"), (False, "D")):  # the Q sweep (a line), the scenario's own Q
                sel = [(lb, m) for lb, m in pts if (result.entries["pursuer"][lb].config.Q is not None) == fixed]
                if not sel:
                    continue
                x = [m["pursuer_collision_rate"] for _, m in sel]
                y = [m["capture_rate"] for _, m in sel]
                xerr = [[m["pursuer_collision_rate"] - m["pursuer_collision_lo"] for _, m in sel],
                        [m["pursuer_collision_hi"] - m["pursuer_collision_rate"] for _, m in sel]]
                yerr = [[m["capture_rate"] - m["capture_lo"] for _, m in sel],
                        [m["capture_hi"] - m["capture_rate"] for _, m in sel]]
                ax.errorbar(x, y, xerr=xerr, yerr=yerr, fmt=style, color=f"C{n}", mfc="none" if not fixed else None,
                            capsize=2, lw=1.2, ms=5, label=name if fixed else f"{name}, scenario Q")
                for (lb, _), xi, yi in zip(sel, x, y):
                    q = _q_value(result.entries["pursuer"][lb])
                    marks.append((f"Q={q}" if fixed else "scen. Q", xi, yi, f"C{n}"))
        his = [result.metric(lb, e)["pursuer_collision_hi"] for labels in fams.values() for lb in labels
               if result.index(lb, e) is not None]
        ax.set_xlim(-0.02, min(1.0, max(his, default=1.0) + 0.05))
        ax.set_ylim(0, 1.02)
        for mark in marks:
            _point_label(ax, *mark)
        ax.set_xlabel("pursuer collision rate (true obstacle)")
        ax.set_ylabel("capture rate")
        ax.set_title(f"vs {e}")
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save(fig, path)


def latency_bars(result, path: str | Path) -> Path | None:
    """Median per-decision latency (whisker: p95), at batch 1 and batched, log scale."""
    rows = [r for r in result.latency if r.get("batched_decisions")]
    if not rows:
        return None
    fig = new_figure(7.5, 0.42 * len(rows) + 1.4)
    ax = fig.subplots()
    y = np.arange(len(rows))
    for off, kind, color in ((-0.2, "batch1", "C0"), (0.2, "batched", "C1")):
        med = [r.get(f"{kind}_decision_s_median", np.nan) * 1e3 for r in rows]
        p95 = [r.get(f"{kind}_decision_s_p95", np.nan) * 1e3 for r in rows]
        err = [[0] * len(rows), [max(0.0, b - a) if a == a and b == b else 0 for a, b in zip(med, p95)]]
        label = "batch 1" if kind == "batch1" else "batched (per decision)"
        ax.barh(y + off, med, 0.38, color=color, xerr=err, capsize=2, label=label)
    ax.set_yticks(y, [f"{short_name(r['strategy'])} ({r['player'][0].upper()})" for r in rows], fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("ms per decision (median; whisker to p95)")
    ax.grid(True, axis="x", lw=0.3, alpha=0.5)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save(fig, path)


def short_name(name: str) -> str:
    """``"a + b + c"`` (a shared instance) -> ``"a (+2 entries)"``."""
    parts = name.split(" + ")
    return parts[0] if len(parts) == 1 else f"{parts[0]} (+{len(parts) - 1} entries)"


def gallery_cases(result, n: int) -> list[dict[str, Any]]:
    """The ``n`` comparisons (with one opponent each) with the most discordant episodes, and one such episode
    each (a paper case when there is one)."""
    E = result.scenarios.E
    cands = []
    for c in result.comparisons:
        disagree = 1.0 - c["agreement"]
        if disagree <= 0:
            continue
        cands.append((disagree, c))
    cands.sort(key=lambda t: -t[0])
    # one case per compared pair (a, b), its most discordant opponent: a varied gallery
    seen, picked = set(), []
    for _, c in cands:
        if (c["a"], c["b"]) not in seen:
            seen.add((c["a"], c["b"]))
            picked.append(c)
    n_paper = len(result.config.scenarios.paper_cases) * result.scenarios.K
    out = []
    for c in picked[:n]:
        pa = (c["a"], c["opponent"]) if c["player"] == "pursuer" else (c["opponent"], c["a"])
        pb = (c["b"], c["opponent"]) if c["player"] == "pursuer" else (c["opponent"], c["b"])
        ia, ib = result.index(*pa), result.index(*pb)
        diff = (result.episodes[ia]["outcome"] != result.episodes[ib]["outcome"]).nonzero()[:, 0].tolist()
        if not diff:
            continue
        paper = [e for e in diff if e < n_paper]
        e = (paper or diff)[0]
        out.append({"comparison": c, "pairings": (ia, ib), "episode": e, "labels": (pa, pb), "E": E})
    return out


def gallery(result, folder: str | Path, n: int, panels: int = 3) -> list[dict[str, Any]]:
    """Snapshot figures (both sides) of :func:`gallery_cases`; returns the cases with their figure paths."""
    folder = Path(folder)
    cases = gallery_cases(result, n)
    sc = result.scenarios
    for i, case in enumerate(cases):
        e = case["episode"]
        s_name, k = sc.names[int(sc.scenario[e])], int(sc.draw[e])
        case["scenario"], case["draw"] = s_name, k
        case["figures"] = []
        for (p, ev), idx in zip(case["labels"], case["pairings"]):
            traj = result.trajectories(idx, [e])
            params = sc.params[e : e + 1].cpu()
            t_end = float(traj["t"][0, -1])
            times = [round(t_end * f, 6) for f in np.linspace(0.2, 1.0, panels)] if panels > 1 else [t_end]
            code = int(result.episodes[idx]["outcome"][e])
            title = f"{p} vs {ev}: {Outcome.name_of(code)} at t = {t_end:.2f} ({s_name}, rho draw {k})"
            path = folder / f"{i:02d}_{slug(p)}__{slug(ev)}.png"
            plot_snapshots(traj, params, 0, times, path, title=title)
            case["figures"].append(path)
    return cases


def shield_rates(result, path) -> Any:
    """Own collisions, capture and intervention rate of every shield row (95% intervals), one column per player;
    ``None`` without shield rows."""
    players = [p for p in ("evader", "pursuer") if any(r["player"] == p for r in result.shield)]
    if not players:
        return None
    n = max(sum(r["player"] == p for r in result.shield) for p in players)
    fig = new_figure(max(6.0, 0.55 * n + 2.5) * len(players), 9.0, layout="constrained")
    axes = fig.subplots(3, len(players), squeeze=False)
    for col, player in enumerate(players):
        rows = [r for r in result.shield if r["player"] == player]
        x = np.arange(len(rows))
        labels = [f"{r['shielded'].removeprefix('shielded ')}\nvs {r['opponent']}" for r in rows]
        own = "her own collisions" if player == "evader" else "his collisions (all causes)"
        for ax, key, title in ((axes[0, col], "own_collision", own), (axes[1, col], "capture", "capture")):
            for off, tag, color, lab in ((-0.2, "base", "0.65", "unshielded"), (0.2, "shielded", "C0", "shielded")):
                v = np.array([r[f"{key}_{tag}_rate"] for r in rows])
                err = [v - np.array([r[f"{key}_{tag}_lo"] for r in rows]), np.array([r[f"{key}_{tag}_hi"] for r in rows]) - v]
                ax.bar(x + off, v, 0.4, color=color, label=lab, yerr=err, capsize=2, error_kw={"lw": 0.8})
            ax.set_title(f"shielded {player}s: {title}")
        ax = axes[2, col]
        v = np.array([r["intervention_rate"] for r in rows])
        err = [v - np.array([r["intervention_lo"] for r in rows]), np.array([r["intervention_hi"] for r in rows]) - v]
        ax.bar(x, v, 0.5, color="C1", yerr=err, capsize=2, error_kw={"lw": 0.8})
        ax.set_title(f"shielded {player}s: decisions the shield replaced")
        for a in axes[:, col]:
            a.set_xticks(x, labels if a is ax else [""] * len(rows), rotation=35, ha="right", fontsize=7)
            a.set_ylabel("rate (95% interval)")
            a.set_ylim(0, None)
            a.grid(True, axis="y", lw=0.3, alpha=0.5)
        axes[0, col].legend(fontsize=8, frameon=False)
    return save(fig, path)
