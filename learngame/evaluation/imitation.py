"""Distillation metrics: how closely a learned policy plays like the expert it was distilled from.

The games are the harness's (:func:`learngame.evaluation.evaluate`): the expert and the learned policy play
the same episodes against the same opponent, and the expert's decisions (its information sets and commands)
are recorded. From these:

- ``outcome_agreement``: fraction of episodes with the same outcome class, with its interval; target >= 0.9;
- ``capture_time_rel_diff_median``: over episodes where both captured, the median of
  ``|t_learned - t_expert| / t_expert``; target <= 0.1 (``capture_time_median_rel_diff`` compares the two
  medians instead, reported alongside);
- ``heading_error_deg_mean``: mean angle between the learned and the expert heading on the states the
  EXPERT visited (every running step of the expert episodes); target < 5 degrees;
- per outcome, the paired difference learned - expert (:func:`learngame.evaluation.stats.paired_difference`).

Diagnostics of the expert's own labels: ``expert_turn_deg_mean`` is the mean angle between the expert's
consecutive commands in an episode and ``expert_chatter_frac`` the fraction of visited states where the
expert turned by more than :data:`CHATTER_DEG` towards the previous or the next command. With fixed speeds
(``|u| = u_c``) the RHC experts "slow down" (hover at the obstacle boundary, stall behind it) by alternating
headings from step to step, which no smooth feedback law reproduces; the heading error is therefore also
reported on the remaining states (``heading_error_deg_mean_smooth``).

:func:`heading_error_deg` is pure tensor math (no harness import): the BC loss reports it too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.game.events import EVENTS, Outcome

CHATTER_DEG = 30.0
"""A decision counts as chattering when the expert's heading differs by more than this (degrees) from its
previous or next command in the same episode (a steady turn at u_c = 1, dt = 0.1 changes it by a few)."""

TARGETS = {"outcome_agreement": 0.9, "capture_time_rel_diff_median": 0.1, "heading_error_deg_mean": 5.0}
"""Acceptance thresholds (>=, <=, <) of the distillation issue."""


def heading_error_deg(a: Tensor, b: Tensor) -> Tensor:
    """Angle in degrees between the 2-D directions ``a`` and ``b`` (``[..., 2]``), in ``[0, 180]``."""
    cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    dot = (a * b).sum(-1)
    return torch.rad2deg(torch.atan2(cross.abs(), dot))


def visited_states(traj: TensorDict, params: TensorDict, player: str) -> tuple[TensorDict, Tensor, Tensor]:
    """The ``player``'s information sets at every running step of ``traj`` ([B, T+1] from ``simulate``).

    Returns ``(info [M], action [M, 2], episode [M])`` (episode-major, steps in order).
    """
    from learngame.game.info import info_for

    frames = traj[:, :-1]
    running = frames["outcome"] == Outcome.running
    rows = running.nonzero()[:, 0]
    states = frames[running]
    info = info_for(player, states, params[rows])
    action = states["u" if player == "pursuer" else "v"]
    return info, action, rows


def expert_turns(action: Tensor, row: Tensor) -> tuple[Tensor, Tensor]:
    """``(turn_prev [M], turn_next [M])``: angle (deg) between each command and the previous / next one of
    the same episode (0 at an episode's first / last decision); ``action`` is episode-major."""
    turn = heading_error_deg(action[1:], action[:-1])
    same = row[1:] == row[:-1]
    turn = torch.where(same, turn, torch.zeros_like(turn))
    z = turn.new_zeros(1)
    return torch.cat([z, turn]), torch.cat([turn, z])


def previous_commands(action: Tensor, row: Tensor) -> Tensor:
    """Each decision's previous command in the same episode ``[M, 2]`` (NaN at the first); episode-major."""
    prev = torch.full_like(action, torch.nan)
    same = (row[1:] == row[:-1]).unsqueeze(-1)
    prev[1:] = torch.where(same, action[:-1], prev[1:])
    return prev


@dataclass
class Reference:
    """The expert's side of the pairs: its episodes in a suite and the states it visited."""

    player: str
    episodes: TensorDict
    """The expert pairing's episodes ``[E]`` (``outcome``, ``t_end``, ...)."""
    info: TensorDict
    """Expert-visited information sets of ``player`` ``[M]`` (episode-major, steps in order)."""
    action: Tensor
    """Expert commands at those states ``[M, 2]``."""
    row: Tensor
    """Episode of each state ``[M]``."""
    S: int
    K: int


def reference(result, expert: str, opponent: str, player: str) -> Reference:
    """The :class:`Reference` of the pairing ``expert`` vs ``opponent`` (labels) of an evaluation result that
    recorded it (``evaluate(..., record=[(pursuer, evader, player)])``)."""
    pair = (expert, opponent) if player == "pursuer" else (opponent, expert)
    if pair not in result.decisions:
        raise ValueError(f"imitation: the decisions of {pair[0]!r} vs {pair[1]!r} were not recorded")
    dec = result.decisions[pair]
    return Reference(player, result.episodes_of(*pair), dec[player, "info"], dec[player, "action"], dec["row"],
                     result.scenarios.S, result.scenarios.K)


def _median(x: Tensor) -> float:
    return float(x.median()) if x.numel() else float("nan")


@torch.no_grad()
def heading_errors(learned, ref: Reference, chunk: int = 65536) -> Tensor:
    """The learned policy's heading error (deg) on every expert-visited state (one batched call per chunk)."""
    errs = []
    n = ref.info.batch_size[0]
    prev = previous_commands(ref.action, ref.row) if getattr(learned, "uses_memory", False) else None
    for s in range(0, n, chunk):
        info = ref.info[s: s + chunk]
        if prev is not None:  # the state the expert visited includes its own previous command
            a = learned.act_given(info, prev[s: s + chunk])["action"]
        else:
            learned.reset(info)
            a = learned.act(info)["action"]
        errs.append(heading_error_deg(a.to(ref.action.dtype).cpu(), ref.action[s: s + chunk]))
    return torch.cat(errs) if errs else torch.zeros(0)


def imitation_metrics(learned, ref: Reference, episodes: TensorDict) -> dict[str, Any]:
    """Flat metrics of ``learned`` (its episodes ``[E]`` on the reference's suite) against the expert (module
    docstring), outcome counts of both sides (``expert_<outcome>``, ``learned_<outcome>``), the paired
    differences and ``accept_*`` flags against :data:`TARGETS`."""
    from learngame.evaluation import metrics as M
    from learngame.evaluation import stats as st

    S, K = ref.S, ref.K
    out_l, t_l = episodes["outcome"].cpu(), episodes["t_end"].cpu()
    out_e, t_e = ref.episodes["outcome"].cpu(), ref.episodes["t_end"].cpu()
    both = (out_l == Outcome.capture) & (out_e == Outcome.capture)
    rel = (t_l[both] - t_e[both]).abs() / t_e[both]
    med_e, med_l = _median(t_e[out_e == Outcome.capture]), _median(t_l[out_l == Outcome.capture])
    err = heading_errors(learned, ref)
    agree = st.rate(M.grid(out_l == out_e, S, K))
    metrics: dict[str, Any] = {
        "episodes": int(out_l.numel()),
        "outcome_agreement": agree["rate"], "outcome_agreement_lo": agree["lo"], "outcome_agreement_hi": agree["hi"],
        "capture_pairs": int(both.sum()),
        "capture_time_rel_diff_median": _median(rel),
        "capture_time_rel_diff_mean": float(rel.mean()) if rel.numel() else float("nan"),
        "capture_time_expert_median": med_e,
        "capture_time_learned_median": med_l,
        "capture_time_median_rel_diff": abs(med_l - med_e) / med_e if med_e == med_e and med_e > 0 else float("nan"),
        "heading_states": int(err.numel()),
        "heading_error_deg_mean": float(err.mean()) if err.numel() else float("nan"),
        "heading_error_deg_median": _median(err),
        "heading_error_deg_p90": float(err.quantile(0.9)) if err.numel() else float("nan"),
    }
    if err.numel():
        prev, nxt = expert_turns(ref.action, ref.row)
        chatter = torch.maximum(prev, nxt) > CHATTER_DEG
        smooth = err[~chatter]
        metrics["expert_turn_deg_mean"] = float(prev.mean())
        metrics["expert_chatter_frac"] = float(chatter.double().mean())
        metrics["heading_error_deg_mean_smooth"] = float(smooth.mean()) if smooth.numel() else float("nan")
        metrics["heading_error_deg_median_smooth"] = _median(smooth)
    for name, count in M.outcome_counts(out_e).items():
        metrics[f"expert_{name}"] = count
    for name, count in M.outcome_counts(out_l).items():
        metrics[f"learned_{name}"] = count
    for o in Outcome.events():
        name = o.name
        d = st.paired_difference(M.grid(out_l == int(o), S, K), M.grid(out_e == int(o), S, K))
        metrics.update({f"{name}_diff": d["diff"], f"{name}_diff_lo": d["lo"], f"{name}_diff_hi": d["hi"],
                        f"{name}_p": d["p"], f"{name}_note": d["note"]})
    metrics.update(acceptance(metrics))
    return metrics


def acceptance(metrics: dict) -> dict[str, bool]:
    """``accept_<metric>`` flags and ``accept_all`` against :data:`TARGETS` (NaN fails)."""
    agree = metrics["outcome_agreement"]
    rel = metrics["capture_time_rel_diff_median"]
    head = metrics["heading_error_deg_mean"]
    flags = {
        "accept_outcome_agreement": bool(agree >= TARGETS["outcome_agreement"]),
        "accept_capture_time": bool(not math.isnan(rel) and rel <= TARGETS["capture_time_rel_diff_median"]),
        "accept_heading_error": bool(not math.isnan(head) and head < TARGETS["heading_error_deg_mean"]),
    }
    flags["accept_all"] = all(flags.values())
    return flags


COLUMNS = (
    ("outcome_agreement", "outcome agreement", "{:.3f}"),
    ("capture_time_rel_diff_median", "median rel. capture-time diff", "{:.3f}"),
    ("capture_time_median_rel_diff", "rel. diff of median capture times", "{:.3f}"),
    ("heading_error_deg_mean", "mean heading error (deg)", "{:.2f}"),
    ("heading_error_deg_p90", "p90 heading error (deg)", "{:.2f}"),
    ("heading_error_deg_mean_smooth", "mean heading error, non-chattering expert states (deg)", "{:.2f}"),
    ("expert_chatter_frac", "expert chattering states (fraction)", "{:.3f}"),
    ("capture_pairs", "pairs both captured", "{}"),
    ("accept_all", "all targets met", "{}"),
)


def markdown_table(results: dict[str, dict]) -> str:
    """A markdown table with one column per evaluated policy (e.g. ``{"BC": m1, "DAgger": m2}``)."""
    names = list(results)
    lines = ["| metric | target | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    target = {"outcome_agreement": ">= 0.9", "capture_time_rel_diff_median": "<= 0.1", "heading_error_deg_mean": "< 5"}
    for key, label, fmt in COLUMNS:
        cells = [fmt.format(results[n].get(key, float("nan"))) for n in names]
        lines.append(f"| {label} | {target.get(key, '')} | " + " | ".join(cells) + " |")
    for name in EVENTS:
        exp = results[names[0]].get(f"expert_{name}", 0)
        cells = []
        for n in names:
            r = results[n]
            d = r.get(f"{name}_note") or (f"{100 * r[f'{name}_diff']:+.1f} pp [{100 * r[f'{name}_diff_lo']:+.1f}, "
                                          f"{100 * r[f'{name}_diff_hi']:+.1f}], p = {r[f'{name}_p']:.3g}"
                                          if f"{name}_diff" in r else "")
            cells.append(f"{r.get(f'learned_{name}', 0)} ({d})" if d else str(r.get(f"learned_{name}", 0)))
        lines.append(f"| {name} (expert: {exp}); learned - expert | | " + " | ".join(cells) + " |")
    return "\n".join(lines)
