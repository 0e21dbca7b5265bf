"""The model card of a pipeline run: what each published checkpoint is and how it was made, as markdown blocks.

Built from the run alone (``pipeline.json`` and the published files' JSON headers, never from a hand-kept
table), so ``learngame pipeline ... --doc checkpoints/README.md`` rewrites the card's blocks of that page
(:mod:`learngame.infra.docblocks`, tool ``pipeline``) with the numbers of the files it made:

- ``distillation``: every distilled file's closed-loop validation against its expert (the distill job's own
  end-of-run metrics, :mod:`learngame.evaluation.imitation`; one run, on the job's held-out scenarios);
- ``chatter``: how often each expert of the generated datasets turns by more than 30 deg between consecutive
  decisions (fixed speeds: an RHC player that must hold still alternates its heading), which puts a floor under a
  feedback policy's heading error (:func:`learngame.evaluation.imitation.expert_turns`);
- ``finetune``: every fine-tuned file's start, opponent, best iteration and held-out outcome rates (the
  fine-tuning job's selection games: its ``eval.seed``, not the acceptance suite);
- ``stages``: every stage's wall and CPU seconds and load.

These describe how the files were made; comparisons between players are the evaluation stage's claims.
:func:`publish_docs` also copies the evaluation stage's report block (with its figures) into a page holding the
evaluate markers and the claims table to a file, so ``docs/evaluation.md`` and ``docs/claims.md`` are the run's.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from learngame.policies.checkpoint import read_header

TAGS = ("distillation", "chatter", "finetune", "stages")


def _pct(x: Any) -> str:
    return "n/a" if x is None else f"{100 * float(x):.1f}"


def _deg(x: Any) -> str:
    return "n/a" if x is None else f"{float(x):.1f}"


def _num(x: Any) -> str:
    return "n/a" if x is None or x != x else f"{float(x):.3f}"


def _counts(m: dict[str, Any], who: str) -> str:
    return " / ".join(str(m.get(f"{who}_{o}", "?")) for o in ("capture", "pursuer_collision", "evader_collision", "timeout"))


def _minutes(s: float) -> str:
    m, sec = divmod(int(round(s)), 60)
    return f"{m} min {sec:02d} s"


def _method(h: dict[str, Any], stage_from: str) -> str:
    d = h.get("dataset", {})
    src = str(d.get("source", ""))
    rounds = int(d.get("rounds_done", 0))
    eps = d.get("bc_episodes")
    if stage_from.endswith(".bc"):
        return f"BC, {eps} episodes"
    if src.endswith("dataset.pt"):
        return f"refit from scratch on the BC + DAgger aggregate ({eps} episodes)"
    return f"BC + {rounds} DAgger round(s) of {d.get('dagger_episodes_per_round')} episodes" if rounds else f"BC, {eps} episodes"


def distillation_block(record: dict[str, Any], root: Path) -> str:
    rows = ["| file | player (expert / opponent) | method, data | samples (train / val) | agreement [95% CI] | "
            "capture dt (pairs) | heading err mean / median / p90 (deg) | smooth states (deg) | expert chatter | "
            "outcomes expert -> learned (C / PC / EC / T) |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for name, c in record["checkpoints"].items():
        h = read_header(root / "checkpoints" / name)
        d, m = h.get("dataset", {}), h.get("metrics", {})
        if "expert" not in d:
            continue
        who = f"{h['player']} (`{d['expert']['strategy']}` / `{d['opponent']['strategy']}`)"
        rows.append(
            f"| `{name}` | {who} | {_method(h, c['from'])} | {m.get('n_train')} / {m.get('n_val')} | "
            f"{m.get('outcome_agreement', 0):.3f} [{m.get('outcome_agreement_lo', 0):.3f}, {m.get('outcome_agreement_hi', 0):.3f}] | "
            f"{_num(m.get('capture_time_rel_diff_median'))} ({m.get('capture_pairs')}) | "
            f"{_deg(m.get('heading_error_deg_mean'))} / {_deg(m.get('heading_error_deg_median'))} / "
            f"{_deg(m.get('heading_error_deg_p90'))} | {_deg(m.get('heading_error_deg_mean_smooth'))} | "
            f"{_pct(m.get('expert_chatter_frac'))}% | {_counts(m, 'expert')} -> {_counts(m, 'learned')} |")
    first = next((read_header(root / "checkpoints" / n) for n in record["checkpoints"]), None)
    eps = (first or {}).get("dataset", {}).get("eval_episodes")
    seed = (first or {}).get("dataset", {}).get("eval_seed")
    rows.append("")
    rows.append(f"Held-out closed loop: {eps} scenarios of the training distribution (`eval.seed = {seed}`), each played "
                "once by the expert and once by the learned player against the same opponent expert; one run each, "
                "point values (the agreement with its Wilson interval). C / PC / EC / T: capture / pursuer collision / "
                "evader collision / timeout.")
    return "\n".join(rows)


CHATTER_DEG = 30.0
"""A decision "chatters" when the expert turned by more than this since its previous command or before its next."""


def chatter_block(record: dict[str, Any], root: Path) -> str:
    import torch

    from learngame.data.records import load_dataset, read_manifest
    from learngame.evaluation.imitation import expert_turns
    from learngame.game.events import Outcome

    rows = ["| dataset (stage) | expert | episodes | decisions | mean turn (deg) | decisions turning > 30 deg | "
            "in capture episodes | in timeout episodes |", "|---|---|---:|---:|---:|---:|---:|---:|"]
    for name, m in record["stages"].items():
        if m["job"] != "generate":
            continue
        folder = root / name
        steps = load_dataset(folder)
        game = read_manifest(folder)["config"]["game"]
        n_eps = int(steps["episode"].unique().numel())
        for player in ("pursuer", "evader"):
            if player not in steps.keys():
                continue
            turn_prev, turn_next = expert_turns(steps[player, "action"], steps["episode"])
            chat = torch.maximum(turn_prev, turn_next) > CHATTER_DEG
            first = torch.ones_like(steps["episode"], dtype=torch.bool)
            first[1:] = steps["episode"][1:] != steps["episode"][:-1]
            turns = turn_prev[~first]

            def frac(mask, chat=chat):
                return f"{100 * float(chat[mask].float().mean()):.1f}%" if bool(mask.any()) else "n/a"

            strategy = game[player]["strategy"]
            rows.append(f"| `{name}` | {player} `{strategy}` | {n_eps} | {steps.batch_size[0]} | {float(turns.mean()):.1f} | "
                        f"{frac(torch.ones_like(chat))} | {frac(steps['outcome'] == int(Outcome.capture))} | "
                        f"{frac(steps['outcome'] == int(Outcome.timeout))} |")
    rows.append("")
    rows.append(f"A decision counts when the expert turned by more than {CHATTER_DEG:.0f} deg since its previous command "
                "or before its next one in the same episode (the distillation table's \"smooth states\" leave those "
                "out); mean turn: between consecutive decisions of an episode.")
    return "\n".join(rows)


def finetune_block(record: dict[str, Any], root: Path) -> str:
    rows = ["| file | start | opponent (frozen) | config | iterations (best) | held-out capture / P coll. / E coll. / "
            "timeout (%) | wall, CPU |",
            "|---|---|---|---|---|---|---|"]
    seeds = set()
    for name, c in record["checkpoints"].items():
        h = read_header(root / "checkpoints" / name)
        d, m = h.get("dataset", {}), h.get("metrics", {})
        if "best_iteration" not in d:
            continue
        stage = c["from"].split(".")[0]
        st = record["stages"].get(stage, {})
        start = Path(str(d.get("started_from", {}).get("path", "?"))).parent.parent.name
        opp = Path(str(d.get("opponent", {}).get("strategy", "?")).split(":", 1)[-1]).parent.parent.name
        seeds.add((d.get("eval_seed"), d.get("eval_episodes")))
        rates = " / ".join(_pct(m.get(f"true_{o}_rate")) for o in ("capture", "pursuer_collision", "evader_collision", "timeout"))
        rows.append(f"| `{name}` | stage `{start}` | stage `{opp}` | `{st.get('config', '?')}` | "
                    f"{d.get('iterations_run')} ({d.get('best_iteration')}) | {rates} | "
                    f"{_minutes(st.get('wall_s', 0))}, {st.get('cpu_s', 0):.0f} s CPU |")
    rows.append("")
    rows.append("Held-out: the fine-tuning job's own selection games (" + ", ".join(
        f"`eval.seed = {s}`, {n} games" for s, n in sorted(seeds, key=str)) + ", the TRUE obstacle) at the best iteration, "
        "which these games chose: a description of the run, not a comparison (the acceptance suite's claims are that).")
    return "\n".join(rows)


def stages_block(record: dict[str, Any]) -> str:
    rows = ["| stage | job | wall | CPU (s) | load before -> after |", "|---|---|---:|---:|---|"]
    for name, m in record["stages"].items():
        a = m["attempts"]
        rows.append(f"| {name} | {m['job']} | {_minutes(m['wall_s'])} | {m['cpu_s']:.0f} | "
                    f"{a[0]['load_before'][0]:.2f} -> {a[-1]['load_after'][0]:.2f} |")
    t = record["total"]
    rows.append(f"| all ({t['stages_done']} of {t['stages']} stages, summed) | | {_minutes(t['wall_s'])} | "
                f"{t['cpu_s']:.0f} | |")
    return "\n".join(rows)


def model_card(root: str | Path) -> dict[str, str]:
    """``{tag: markdown}`` for the run folder ``root`` (its ``pipeline.json`` and ``checkpoints/``)."""
    root = Path(root)
    record = json.loads((root / "pipeline.json").read_text())
    return {"distillation": distillation_block(record, root), "chatter": chatter_block(record, root),
            "finetune": finetune_block(record, root), "stages": stages_block(record)}




def _report_block(root: Path) -> str | None:
    """The evaluation stage's report block (``<out>/evaluation.md``, between the evaluate markers), if any."""
    from learngame.evaluation.report import DOC_MARKERS

    page = root / "evaluation.md"
    if not page.is_file():
        return None
    text = page.read_text(encoding="utf-8")
    begin, end = DOC_MARKERS
    if begin not in text or end not in text:
        return None
    return text.split(begin, 1)[1].split(end, 1)[0].strip("\n")


def doc_problem(doc: str | Path) -> str | None:
    """Why ``doc`` cannot take any of the run's blocks (``None``: it can): it must hold the markers of the card's
    blocks or of the evaluation report (and those it holds must be well formed)."""
    from learngame.evaluation.report import DOC_MARKERS
    from learngame.infra.docblocks import doc_markers, marked_block_problem

    doc = Path(doc)
    if not doc.is_file():
        return f"{doc} does not exist (add the marker lines of the blocks it should hold)"
    text = doc.read_text(encoding="utf-8")
    pairs = [doc_markers("pipeline", t) for t in TAGS] + [DOC_MARKERS]
    held = [p for p in pairs if p[0] in text or p[1] in text]
    if not held:
        return (f"{doc} holds none of the run's blocks; add '<!-- BEGIN pipeline: TAG -->' / '<!-- END pipeline: TAG -->' "
                f"(TAG: {', '.join(TAGS)}) or the evaluation report's '{DOC_MARKERS[0]}' / '{DOC_MARKERS[1]}' lines")
    for p in held:
        why = marked_block_problem(doc, *p)
        if why is not None:
            return why
    return None


def publish_docs(root: str | Path, docs: list[str | Path], claims: str | Path | None = None) -> list[Path]:
    """Write the run's blocks into each page of ``docs`` (those whose markers it holds: the model card's, and the
    evaluation report's with its figures copied to ``<page folder>/figures/<page stem>/``) and copy the claims
    table to ``claims``. Returns the files written."""
    import os
    import shutil

    from learngame.evaluation.report import DOC_MARKERS, FIGURE_SUFFIXES
    from learngame.infra.docblocks import doc_markers, write_marked_block
    from learngame.infra.fsutil import write_text_atomic

    root = Path(root)
    card = model_card(root)
    report = _report_block(root)
    written = []
    for doc in map(Path, docs):
        why = doc_problem(doc)
        if why is not None:
            raise ValueError(f"--doc: {why}")
        text = doc.read_text(encoding="utf-8")
        for tag, block in card.items():
            if doc_markers("pipeline", tag)[0] in text:
                write_marked_block(doc, *doc_markers("pipeline", tag), block)
        if DOC_MARKERS[0] in text:
            if report is None:
                raise ValueError(f"--doc: {doc} holds the evaluation report's markers, but {root} has no report "
                                 "(its evaluate stage has not run, or ran without doc: true)")
            fig_src, fig_dir = root / "figures" / "evaluation", doc.parent / "figures" / doc.stem
            for old in (fig_dir.rglob("*") if fig_dir.is_dir() else ()):  # only an earlier report's figures go
                if old.is_file() and old.suffix in FIGURE_SUFFIXES:
                    old.unlink()
            if fig_src.is_dir():
                shutil.copytree(fig_src, fig_dir, dirs_exist_ok=True)
            prefix = os.path.relpath(fig_dir, doc.parent).replace(os.sep, "/") + "/"
            write_marked_block(doc, *DOC_MARKERS, report.replace("](figures/evaluation/", f"]({prefix}"))
        written.append(doc)
    if claims is not None:
        src = root / "claims.md"
        if not src.is_file():
            raise ValueError(f"--claims: {root} has no claims.md (its evaluate stage has not run with doc: true)")
        written.append(write_text_atomic(claims, src.read_text(encoding="utf-8")))
    return written


__all__ = ["TAGS", "doc_problem", "model_card", "publish_docs"]
