"""The reproduction's markdown tables: cases (ours vs the paper), their parameters, and the variants.

Each table reads result rows (:meth:`learngame.paper.run.CaseResult.row` dicts, or objects with a ``row()``)
and the case configs; ``learngame reproduce-paper --doc`` writes them into ``docs/paper_reproduction.md``
between their markers (:mod:`learngame.infra.docblocks`, tool name :data:`DOC_TOOL`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import yaml

from learngame.paper.cases import CASE_NAMES, CASES, PaperCase, load_case_config

DOC_TOOL = "reproduce-paper"
"""The marker name of the command's blocks: ``<!-- BEGIN reproduce-paper: <tag> -->``."""


def fmt(x: float | None, spec: str = ".2f") -> str:
    """``x`` formatted, or an en dash where there is no finite value."""
    if x is None or isinstance(x, str) or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return format(x, spec)


def _mean_max(mean: float | None, mx: float | None) -> str:
    if mean is None or mx is None:
        return "–"
    return f"{mean:.1f} / {mx:g}"


def markdown_table(rows: Sequence[Any]) -> str:
    """The reproduction table (one row per case) as GitHub markdown, from results or their ``row()`` dicts."""
    head = (
        "| case | games | paper | ours | match | event time [s] | min clearance P | min clearance E "
        "| sweeps P mean/max | sweeps E mean/max | median ms/decision P | median ms/decision E |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    rows = [r if isinstance(r, dict) else r.row() for r in rows]
    order = {n: i for i, n in enumerate(CASE_NAMES)}
    for r in sorted(rows, key=lambda r: order.get(r["case"], len(order))):
        games = r["games"]
        if r.get("paper_games") and r["paper_games"] != games:  # an override changed the games (e.g. scenario.Q)
            games = f"{games} (paper: {r['paper_games']})"
        lines.append(
            f"| {r['case']} | {games} | {r['paper_outcome']} | {r['outcome']} | {'yes' if r['match'] else '**no**'} "
            f"| {r['t_end']:.2f} | {fmt(r['min_clearance_pursuer'], '.3f')} | {fmt(r['min_clearance_evader'], '.3f')} "
            f"| {_mean_max(r['sweeps_pursuer_mean'], r['sweeps_pursuer_max'])} "
            f"| {_mean_max(r['sweeps_evader_mean'], r['sweeps_evader_max'])} "
            f"| {fmt(r.get('wall_ms_pursuer_median'), '.1f')} | {fmt(r.get('wall_ms_evader_median'), '.1f')} |"
        )
    return head + "\n".join(lines) + "\n"


def _vel(v: Any) -> str:
    if v.value is not None:
        return f"({v.value[0]:g}, {v.value[1]:g})"
    return f"speed {v.speed:g}, heading {v.heading_deg:g}°"


def parameter_table(cases: Sequence[PaperCase] = CASES) -> str:
    """Markdown table of every case's parameters as loaded from its config (inheritance resolved)."""
    head = (
        "| case | config (inherits) | N | dt | t_max | x_p0 | x_e0 | x_w0 | rho_bar | rho | uncertain | Q "
        "| pursuer | evader |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for c in cases:
        g = load_case_config(c)
        s = g.scenario
        base = (yaml.safe_load(c.path.read_text()) or {}).get("inherit")
        ev = g.evader.strategy
        if ev == "deceptive":
            ev += f" (alpha_o {g.evader.settings.get('alpha_o', '?')}, alpha_d {g.evader.settings.get('alpha_d', '?')})"
        n_p = g.pursuer.settings.get("N", "default")
        lines.append(
            f"| {c.name} | `{c.config}`{f' ({base})' if base else ''} | {n_p} | {s.dt:g} | {s.t_max:g} "
            f"| ({s.x_p0[0]:g}, {s.x_p0[1]:g}) | ({s.x_e0[0]:g}, {s.x_e0[1]:g}) | ({s.x_w0[0]:g}, {s.x_w0[1]:g}) "
            f"| {_vel(s.rho_bar)} | {_vel(s.rho)} | {', '.join(s.uncertainty)} | {s.Q:g} | {g.pursuer.strategy} | {ev} |"
        )
    common = "eps = 0.3, r_o = 0.75, u_c = 1, v_c = 0.6 in every case."
    if not all(
        (g.scenario.eps, g.scenario.r_o, g.scenario.u_c, g.scenario.v_c) == (0.3, 0.75, 1.0, 0.6)
        for g in (load_case_config(c) for c in cases)
    ):
        common = "(eps, r_o, u_c, v_c differ between cases: see the configs.)"
    return head + "\n".join(lines) + "\n\n" + common + "\n"


def variant_table(pairs: Sequence[tuple[Any, Any]]) -> str:
    """Markdown table of variant runs: ``(Variant, CaseResult)`` pairs."""
    head = (
        "| variant | case | change | question | ours | time [s] | min clearance P | min clearance E | final distance "
        "| stall ratio |\n|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for v, r in pairs:
        change = ", ".join(f"`{o}`" for o in v.overrides)
        if v.relative_time:
            change = (change + ", " if change else "") + "relative S_g time"
        lines.append(
            f"| {v.label} | {v.case} | {change} | {v.question} | {r.outcome} | {r.t_end:.2f} "
            f"| {fmt(r.min_clearance_pursuer, '.3f')} | {fmt(r.min_clearance_evader, '.3g')} "
            f"| {fmt(r.final_distance, '.2f')} | {fmt(r.stall_ratio, '.2f')} |"
        )
    return head + "\n".join(lines) + "\n"


def case_block(rows: list[dict], overrides: Sequence[str]) -> str:
    """The ``--doc`` block of a case run: a line saying how it was made, then :func:`markdown_table`."""
    modes = sorted({r["mode"] for r in rows})
    note = f"Generated by `learngame reproduce-paper` (referee: {', '.join(modes)}"
    note += f"; overrides: `{' '.join(overrides)}`)" if overrides else ")"
    return f"{note}.\n\n{markdown_table(rows)}"


def variant_block(table: str, mode: str) -> str:
    """The ``--doc`` block of a variant run."""
    return f"Generated by `learngame reproduce-paper --variants` (referee: {mode}).\n\n{table}"
