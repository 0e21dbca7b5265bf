"""``shielded:<spec>``: any strategy behind a safety shield that checks its command against the player's OWN model.

Each decision: the wrapped strategy proposes a command; the shield asks whether holding that heading for the
next ``lookahead`` referee steps keeps the player's clearance to HIS obstacle model ``>= margin`` at every
sample (the pursuer: the nominal ``rho_bar`` he knows, never the true ``rho``; the evader: the true ``rho``) and,
for the pursuer if ``risk_budget`` is set, keeps his look-ahead RCS risk within it. If yes, the proposal is
played unchanged; if not, the fallback is played:

- ``project``: the nearest safe heading to the proposal, in closed form (:mod:`learngame.shield.geometry`);
  when no heading is safe, the one that maximises the smallest clearance over the look-ahead;
- ``rhc``: the player's RHC expert (by default the one the checkpoint was distilled from, with the shield's
  margin) is asked for these rows only; its command is played if it passes the same check, else projected.

Every intervention is recorded (:class:`InterventionLog`, ``strategy.log``) and the output carries the
unshielded ``proposal`` and the ``intervened`` / ``reason`` / ``fallback`` codes, so a rollout with
``Record(outputs=(player,))`` keeps them per decision. docs/shield.md says what this guarantees and what not.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.config import ConfigError, ScenarioConfig
from learngame.game.referee import SPEED_RTOL, ActionError, check_strategy_action, strategy_label
from learngame.game.sensitivity import RELEVANCE_FUNCTIONS
from learngame.info import PURSUER_KEYS
from learngame.rollout import Latency, _sync
from learngame.shield.geometry import (
    EDGE,
    PROJECT,
    SAFE,
    TOL,
    budget_heading,
    lookahead_clearance,
    lookahead_model,
    lookahead_risk,
    project_heading,
    unit,
)
from learngame.strategies.base import Strategy

PREFIX = "shielded:"
_PURSUER_KEYS = frozenset(PURSUER_KEYS)
FALLBACKS = ("project", "rhc")
BACKENDS = ("auto", "torch", "numba")
EXPERTS = ("rhc", "deceptive")
"""Specs of the ``rhc`` fallback's experts (``deceptive``: the evader's E_d)."""
MAX_LOOKAHEAD = 200
"""Bound on ``lookahead`` (the empty-set fallback scores ``L^2`` candidates on ``L`` samples)."""

REASONS = {1: "clearance", 2: "risk", 3: "clearance+risk"}
"""``reason`` bits of an intervention: 1 = holding the proposal breaks the clearance, 2 = it exceeds the risk budget."""
FALLBACK_NAMES = {0: "none", 1: "project", 2: "maxmin", 3: "rhc", 4: "rhc_project", 5: "min_risk"}
"""``fallback`` codes: what was played. ``project``: nearest safe heading to the proposal; ``maxmin``: no heading
is safe, the max-min-clearance one; ``rhc``: the expert's command (safe as it was); ``rhc_project``: the
expert's command projected; ``min_risk``: no safe heading is within the budget, the safe one of least risk."""
RHC, RHC_PROJECT = 3, 4


@dataclass
class ShieldSettings:
    """Settings of a ``shielded:<spec>`` strategy (``<player>.settings`` in YAML, ``@key=value`` in entry specs)."""

    lookahead: int = 10
    """Referee steps the proposal is held for and checked over (the experts' horizon N by default)."""
    margin: float = 0.02
    """Clearance kept beyond ``r_o`` at every look-ahead sample (m); > 0 leaves room for rounding."""
    fallback: str = "project"
    """``project`` (nearest safe heading, closed form) or ``rhc`` (the player's RHC expert, checked the same way)."""
    risk_budget: float | None = None
    """Pursuer only: bound on his look-ahead RCS risk ``sum_i ||vec S_gamma^{k+i}||_Q^2`` (his own Q); ``None``: none."""
    risk_grid: int = 360
    """Headings scored when searching under the risk budget (refined twice around the best one)."""
    relevance: str | None = None
    """Relevance function of the risk budget; default: the scenario's."""
    expert: str | None = None
    """``fallback: rhc``: the expert's spec; default: the checkpoint's own expert (its header), else ``rhc``."""
    expert_settings: dict[str, Any] = field(default_factory=dict)
    """``fallback: rhc``: the expert's settings (``margin`` defaults to the shield's)."""
    inner_settings: dict[str, Any] = field(default_factory=dict)
    """Settings of the wrapped strategy (e.g. ``{N: 5}`` for ``shielded:rhc``)."""
    backend: str = "auto"
    """``torch`` (batched tensor ops, differentiable, any device), ``numba`` (compiled per-row loops, CPU) or
    ``auto`` (numba for CPU decisions that need no gradient and no risk budget)."""
    log: bool = True
    """Keep every intervention in ``strategy.log`` (counts per episode row are always kept)."""

    def validate(self, prefix: str) -> None:
        if isinstance(self.lookahead, bool) or not 1 <= self.lookahead <= MAX_LOOKAHEAD:
            raise ConfigError(f"{prefix}.lookahead: must be an integer in [1, {MAX_LOOKAHEAD}], got {self.lookahead!r}")
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise ConfigError(f"{prefix}.margin: must be finite and >= 0, got {self.margin!r}")
        if self.fallback not in FALLBACKS:
            raise ConfigError(f"{prefix}.fallback: must be one of {list(FALLBACKS)}, got {self.fallback!r}")
        if self.risk_budget is not None and not (math.isfinite(self.risk_budget) and self.risk_budget >= 0):
            raise ConfigError(f"{prefix}.risk_budget: must be finite and >= 0 (or null), got {self.risk_budget!r}")
        if isinstance(self.risk_grid, bool) or not 8 <= self.risk_grid <= 100000:
            raise ConfigError(f"{prefix}.risk_grid: must be an integer in [8, 100000], got {self.risk_grid!r}")
        if self.relevance is not None and self.relevance not in RELEVANCE_FUNCTIONS:
            raise ConfigError(f"{prefix}.relevance: unknown {self.relevance!r}; choose from {sorted(RELEVANCE_FUNCTIONS)}")
        if self.backend not in BACKENDS:
            raise ConfigError(f"{prefix}.backend: must be one of {list(BACKENDS)}, got {self.backend!r}")
        if self.backend == "numba" and self.risk_budget is not None:
            raise ConfigError(f"{prefix}.backend: the numba backend has no risk budget; use torch or auto")
        if self.fallback != "rhc":
            for name in ("expert", "expert_settings"):
                if getattr(self, name):
                    raise ConfigError(f"{prefix}.{name}: only used with fallback: rhc")
        if self.expert is not None and self.expert not in EXPERTS:
            raise ConfigError(f"{prefix}.expert: must be an RHC expert spec ({', '.join(EXPERTS)}), got {self.expert!r}")


# ------------------------------------------------------------------------------------------------------
# The intervention log
# ------------------------------------------------------------------------------------------------------

EVENT_FIELDS = ("row", "step", "reason", "fallback", "proposal", "action", "proposal_clearance", "clearance")
"""Columns of :meth:`InterventionLog.events` (plus ``proposal_risk`` and ``risk`` with a risk budget)."""


class InterventionLog:
    """Every intervention of one shielded strategy in the current episode of each row it plays.

    Rows are the episode rows the strategy is handed (``act_rows``'s ``rows``; inside a
    :class:`learngame.rollout.RowSplit` they are the member's own, local rows). ``decisions`` and
    ``interventions`` count per row; :meth:`events` lists the interventions (step, reason, fallback, the
    unshielded proposal and the command played, both look-ahead clearances in the player's model).
    :meth:`reset` with a mask forgets those rows (a new episode there).
    """

    def __init__(self, keep_events: bool = True) -> None:
        self.keep_events = keep_events
        self.decisions = np.zeros(0, np.int64)
        self.interventions = np.zeros(0, np.int64)
        self._events: list[dict[str, np.ndarray]] = []

    def reset(self, size: int, mask: Tensor | None = None) -> None:
        if mask is None:
            self.decisions = np.zeros(size, np.int64)
            self.interventions = np.zeros(size, np.int64)
            self._events = []
            return
        m = mask.detach().cpu().numpy().astype(bool)
        self._grow(m.shape[0])
        self.decisions[: m.shape[0]][m] = 0
        self.interventions[: m.shape[0]][m] = 0
        self._events = [{k: v[~m[ev["row"]]] for k, v in ev.items()} for ev in self._events]

    def _grow(self, n: int) -> None:
        if n > self.decisions.shape[0]:
            self.decisions = np.concatenate([self.decisions, np.zeros(n - self.decisions.shape[0], np.int64)])
            self.interventions = np.concatenate([self.interventions, np.zeros(n - self.interventions.shape[0], np.int64)])

    def count(self, rows: int | np.ndarray) -> None:
        """One call without interventions: rows ``0..B-1`` (an int ``B``) or the given rows decided once each."""
        if isinstance(rows, int):
            if rows == self.decisions.shape[0]:
                self.decisions += 1
                return
            rows = np.arange(rows)
        if rows.size:
            self._grow(int(rows.max()) + 1)
        self.decisions[rows] += 1

    def add(self, rows: np.ndarray, step: np.ndarray, intervened: np.ndarray, columns: dict[str, np.ndarray]) -> None:
        """One call: ``rows [M]`` decided at ``step [M]``; ``columns`` hold the other event fields ``[M, ...]``."""
        if rows.size:
            self._grow(int(rows.max()) + 1)
        self.decisions[rows] += 1  # the rows of one call are distinct
        if not intervened.any():
            return
        self.interventions[rows[intervened]] += 1
        if self.keep_events:
            if intervened.all():  # no selection needed (batch 1)
                ev = {"row": rows, "step": step, **columns}
            else:
                ev = {"row": rows[intervened], "step": step[intervened]}
                ev.update({k: v[intervened] for k, v in columns.items()})
            self._events.append(ev)

    def counts(self) -> TensorDict:
        """``decisions`` and ``interventions`` per row ``[B]`` (long)."""
        n = self.decisions.shape[0]
        return TensorDict({"decisions": torch.from_numpy(self.decisions.copy()),
                           "interventions": torch.from_numpy(self.interventions.copy())}, batch_size=[n])

    def events(self) -> TensorDict:
        """Every logged intervention ``[K]`` (columns :data:`EVENT_FIELDS`), in the order they happened."""
        if not self._events:
            out = {k: torch.zeros((0, 2) if k in ("proposal", "action") else (0,),
                                  dtype=torch.long if k in ("row", "step", "reason", "fallback") else torch.float64)
                   for k in EVENT_FIELDS}
            return TensorDict(out, batch_size=[0])
        keys = self._events[0].keys()
        return TensorDict({k: torch.from_numpy(np.concatenate([e[k] for e in self._events])) for k in keys},
                          batch_size=[sum(len(e["row"]) for e in self._events)])

    def summary(self) -> dict[str, Any]:
        """Totals: decisions, interventions, their rate, and interventions by reason and by fallback."""
        d, i = int(self.decisions.sum()), int(self.interventions.sum())
        out: dict[str, Any] = {"decisions": d, "interventions": i, "rate": i / d if d else float("nan")}
        if self.keep_events:
            ev = self.events()
            out["by_reason"] = {REASONS[c]: int((ev["reason"] == c).sum()) for c in REASONS}
            out["by_fallback"] = {FALLBACK_NAMES[c]: int((ev["fallback"] == c).sum()) for c in FALLBACK_NAMES if c}
        return out


# ------------------------------------------------------------------------------------------------------
# The strategy
# ------------------------------------------------------------------------------------------------------


def shield_action(player: str, info: TensorDict, action: Tensor, lookahead: int = 10, margin: float = 0.02) -> Tensor:
    """The ``project`` shield as a pure, differentiable function: ``action [B, 2]`` -> the command played.

    For training THROUGH the shield (e.g. a fine-tuning loss on shielded rollouts): the same torch
    computation as ``shielded:`` with ``fallback: project``, without a log.
    """
    look = lookahead_model(player, info, lookahead)
    heading, _, _ = project_heading(look, action, margin)
    return heading * look.speed.unsqueeze(-1)


def _np64(x: Tensor) -> np.ndarray:
    """A float64, C-contiguous numpy view (a copy only where needed) of a CPU tensor, for the kernel."""
    if x.dtype != torch.float64 or x.requires_grad:
        x = x.detach().to(torch.float64)
    if x.device.type != "cpu":  # backend: numba forced on another device
        x = x.cpu()
    a = x.numpy()
    return a if a.flags.c_contiguous else np.ascontiguousarray(a)


def _tensordict(d: dict[str, Tensor], batch_size: torch.Size, device) -> TensorDict:
    """``TensorDict(d, batch_size, device)`` without re-validating what this module built (every value is a
    tensor of that batch on that device): the checks cost ~5x the shield's own arithmetic at batch 1."""
    new = getattr(TensorDict, "_new_unsafe", None)
    if new is None:
        return TensorDict(d, batch_size=batch_size, device=device)
    return new(d, batch_size=torch.Size(batch_size), device=device)


class ShieldedStrategy(Strategy):
    """A strategy behind the shield (module docstring); build it with ``make_strategy(player, "shielded:<spec>")``."""

    def __init__(self, player: str, inner: Strategy, settings: ShieldSettings, relevance: str = "logistic",
                 expert: Strategy | None = None) -> None:
        if player not in ("pursuer", "evader"):
            raise ValueError(f"player must be 'pursuer' or 'evader', got {player!r}")
        if settings.risk_budget is not None and player != "pursuer":
            raise ValueError("a risk budget is the pursuer's (his RCS risk)")
        self.player = player  # type: ignore[misc]
        self.inner, self.settings, self.expert = inner, settings, expert
        self.relevance = settings.relevance or relevance
        self.log = InterventionLog(settings.log)
        self.added = Latency()
        """The shield's own time per call (``rows``, ``seconds``): the call minus the wrapped strategy's proposal
        (with ``fallback: rhc`` the expert's time counts as the shield's). The evaluation's "latency added"."""
        self._prev: Tensor | None = None  # executed command per row, for an inner policy with memory

    # -- memory ----------------------------------------------------------------------------------------
    def reset(self, info: TensorDict, mask: Tensor | None = None) -> None:
        self.inner.reset(info, mask)
        if self.expert is not None:
            self.expert.reset(info, mask)
        self.log.reset(info.batch_size[0], mask)
        if mask is None or self._prev is None:
            self._prev = None
        else:
            self._prev = torch.where(mask.to(self._prev.device).unsqueeze(-1), torch.nan, self._prev)

    @property
    def uses_memory(self) -> bool:
        return bool(getattr(self.inner, "uses_memory", False)) and hasattr(self.inner, "act_given")

    def _propose(self, info: TensorDict, rows: Tensor | None) -> TensorDict:
        """The wrapped strategy's output (unchecked: the caller checks its action)."""
        if not self.uses_memory:
            return self.inner.act_rows(info, rows)
        # the memory is the command PLAYED, which the shield may have changed
        x = info["x_p"]
        n = info.batch_size[0] if rows is None else (int(rows.max()) + 1 if rows.numel() else 0)
        if self._prev is None or self._prev.shape[0] < n:
            old = self._prev
            self._prev = torch.full((n, 2), torch.nan, dtype=x.dtype, device=x.device)
            if old is not None:
                self._prev[: old.shape[0]] = old.to(self._prev)
        idx = torch.arange(info.batch_size[0], device=x.device) if rows is None else rows.to(x.device)
        prev = torch.where((info["t"] == 0).unsqueeze(-1), torch.nan, self._prev[idx].to(x))
        return self.inner.act_given(info, prev)

    # -- the check ----------------------------------------------------------------------------------------
    def _use_numba(self, d: dict[str, Tensor], proposal: Tensor) -> bool:
        b = self.settings.backend
        if b == "torch" or self.settings.risk_budget is not None:
            return False
        grad = torch.is_grad_enabled() and (proposal.requires_grad or d["x_p"].requires_grad or d["x_e"].requires_grad)
        if b == "numba":
            if grad:
                raise ValueError("shield backend numba cannot differentiate; use backend: torch")
            return True
        return proposal.device.type == "cpu" and not grad

    def check(self, info: TensorDict, proposal: Tensor) -> dict[str, Tensor]:
        """The shield's decision for ``proposal [B, 2]`` (torch): ``heading`` (unit ``[B, 2]``), ``status``
        (geometry codes ``SAFE``/``PROJECT``/``MAXMIN``/``MINRISK``), ``reason`` bits, look-ahead clearances (and
        risks with a budget)."""
        s = self.settings
        look = lookahead_model(self.player, info, s.lookahead)
        h0 = unit(proposal.to(look.x.dtype))
        safe0, clear0 = lookahead_clearance(look, h0, s.margin)
        if s.risk_budget is None:
            heading, status, _ = project_heading(look, h0, s.margin)
            reason = (~safe0).long()
            out = {}
        else:
            heading, status, risk1 = budget_heading(look, info, h0, s.margin, s.risk_budget, s.risk_grid, self.relevance)
            risk0 = lookahead_risk(look, h0, info, self.relevance)
            reason = (~safe0).long() + 2 * (risk0 > s.risk_budget).long()
            out = {"proposal_risk": risk0, "risk": risk1}
        _, clear1 = lookahead_clearance(look, heading)
        out.update(heading=heading, status=status, reason=reason, proposal_clearance=clear0, clearance=clear1)
        return out

    def _check_numba(self, d: dict[str, Tensor], proposal: Tensor) -> tuple[dict[str, np.ndarray], int, int]:
        """:meth:`check` by the compiled kernel: numpy columns (``action`` instead of ``heading``; status ``-1``: a
        proposal the referee would refuse), and the numbers of refused and of replaced proposals."""
        from learngame.shield.kernels import shield_rows

        p = self.player == "pursuer"
        x = d["x_p" if p else "x_e"]
        B = x.shape[0]
        action, status, reason, step = np.empty((B, 2)), np.empty(B, np.int64), np.empty(B, np.int64), np.empty(B, np.int64)
        c0, c1 = np.empty(B), np.empty(B)
        n_bad, n_rep = shield_rows(
            _np64(x), _np64(d["x_w0"]), _np64(d["rho_bar" if p else "rho"]), _np64(d["t"]), _np64(d["dt"]),
            _np64(d["u_c" if p else "v_c"]), _np64(d["r_o"]), _np64(proposal), float(self.settings.margin),
            int(self.settings.lookahead), TOL, EDGE, action, status, c0, c1, SPEED_RTOL, reason, step)
        return ({"action": action, "fallback": status, "reason": reason, "proposal_clearance": c0, "clearance": c1,
                 "step": step}, n_bad, n_rep)

    # -- acting -------------------------------------------------------------------------------------------
    def act(self, info: TensorDict) -> TensorDict:
        return self.act_rows(info, None)

    def act_rows(self, info: TensorDict, rows: Tensor | None) -> TensorDict:
        d = dict(info.items())
        if self.player == "pursuer":
            extra = d.keys() - _PURSUER_KEYS
            if extra:
                raise ValueError(f"shielded pursuer: information set holds keys outside I_P: {sorted(extra)}")
        dev = info["x_p"].device
        t0 = time.perf_counter()
        inner_out = self._propose(info, rows)
        _sync(dev)
        t_inner = time.perf_counter() - t0
        raw = inner_out["action"]
        like = d["x_p"]
        cols = None
        rhc = self.settings.fallback == "rhc" and self.expert is not None
        if self._use_numba(d, raw):
            cols, n_bad, n_rep = self._check_numba(d, raw)
            if n_bad:  # the referee would refuse the proposal: its error names the inner strategy
                check_strategy_action(self.inner, info, inner_out)
                raise ActionError(f"{strategy_label(self.inner)} returned a velocity the referee refuses")
            cols["intervened"] = cols["reason"] != 0 if n_rep else np.zeros(len(cols["reason"]), bool)
            out = {k: torch.from_numpy(v) for k, v in cols.items() if k != "step"}
            out["proposal"] = raw
            cols["proposal"] = _np64(raw)
            cols["n"] = n_rep
        else:
            proposal = check_strategy_action(self.inner, info, inner_out)["action"]
            t = self.check(info, proposal)
            speed = d["u_c" if self.player == "pursuer" else "v_c"]
            out = {"action": t["heading"] * speed.to(t["heading"].dtype).unsqueeze(-1), "proposal": proposal,
                   "fallback": t.pop("status"), "intervened": t["reason"] != 0}
            out.update((k, v) for k, v in t.items() if k != "heading")
        if rhc and bool(out["intervened"].any()):
            self._expert_fallback(info, rows, out)
            cols = None
        dev, dt = like.device, like.dtype
        if cols is None or dt != torch.float64 or dev.type != "cpu":  # the kernel's columns are float64 CPU tensors
            for k, v in out.items():
                if v.is_floating_point() and v.dtype != dt:
                    out[k] = v.to(dt)
                if v.device != dev:
                    out[k] = out[k].to(dev)
        out = _tensordict(out, info.batch_size, info.device)
        if self.uses_memory:
            idx = torch.arange(info.batch_size[0], device=dev) if rows is None else rows.to(dev)
            self._prev = self._prev.index_copy(0, idx, out["action"].detach().to(self._prev))
        self._record(d, rows, out, cols)
        _sync(dev)
        self.added.add(info.batch_size[0], time.perf_counter() - t0 - t_inner)
        return out

    def _expert_fallback(self, info: TensorDict, rows: Tensor | None, out: dict[str, Tensor]) -> None:
        """``fallback: rhc``: ask the expert for the intervened rows only; check its command the same way (torch).
        Updates ``out`` in place (``action``, ``fallback``, ``clearance``, ``risk``)."""
        sub = out["intervened"].nonzero()[:, 0]
        sub_info = info[sub.to(info.device)]
        glob = sub if rows is None else rows[sub.to(rows.device)]
        exp = check_strategy_action(self.expert, sub_info, self.expert.act_rows(sub_info, glob.to(info.device)))
        r2 = self.check(sub_info, exp["action"])
        speed = sub_info["u_c" if self.player == "pursuer" else "v_c"].to(r2["heading"].dtype)
        r2["action"] = r2["heading"] * speed.unsqueeze(-1)
        r2["fallback"] = torch.where(r2["status"] == SAFE, RHC, torch.where(r2["status"] == PROJECT, RHC_PROJECT,
                                                                           r2["status"]))
        for k in ("action", "fallback", "clearance") + (("risk",) if "risk" in out else ()):
            out[k] = out[k].index_copy(0, sub.to(out[k].device), r2[k].to(out[k]))

    def _record(self, d: dict[str, Tensor], rows: Tensor | None, out: TensorDict,
                cols: dict[str, np.ndarray] | None) -> None:
        """Count the decision of every row, log the interventions (``cols``: the numpy columns, when at hand)."""
        B = out.batch_size[0]
        if cols is not None and not cols["n"]:  # nothing replaced: count the decisions only
            self.log.count(B if rows is None else rows.detach().cpu().numpy())
            return
        r = np.arange(B) if rows is None else rows.detach().cpu().numpy().astype(np.int64)
        inter = out["intervened"].cpu().numpy() if cols is None else cols["intervened"]
        if not inter.any():
            self.log.count(r)
            return
        step = cols["step"] if cols is not None else np.rint(_np64(d["t"].cpu()) / _np64(d["dt"].cpu())).astype(np.int64)
        keys = ("reason", "fallback", "proposal", "action", "proposal_clearance", "clearance")
        keys += ("proposal_risk", "risk") if "risk" in out.keys() else ()
        if not self.log.keep_events:
            keys = ()
        src = cols if cols is not None else {k: _np64(out[k].cpu()) if out[k].is_floating_point() else out[k].cpu().numpy()
                                             for k in keys}
        self.log.add(r, step, inter, {k: src[k].copy() if k == "proposal" else src[k] for k in keys})

    def __repr__(self) -> str:
        s = self.settings
        return (f"ShieldedStrategy({self.player}, inner={getattr(self.inner, 'spec', None) or self.inner!r},"
                f" lookahead={s.lookahead}, margin={s.margin}, fallback={s.fallback!r}, risk_budget={s.risk_budget})")


# ------------------------------------------------------------------------------------------------------
# Registry factory
# ------------------------------------------------------------------------------------------------------


def _default_expert(player: str, inner: Strategy) -> str:
    """The expert a checkpoint was distilled from (its header), else ``rhc``."""
    h = getattr(inner, "header", None) or {}
    for path in (("dataset", "expert", "strategy"), ("dataset", "started_from", "dataset", "expert", "strategy"),
                 ("train_config", "acceptance", "expert")):
        node: Any = h
        for p in path:
            node = node.get(p) if isinstance(node, dict) else None
        if isinstance(node, str) and (player == "evader" or node == "rhc"):
            return node
    return "rhc"


def _reprefix(err: ConfigError, player: str, key: str) -> ConfigError:
    msg = str(err).replace(f"{player}.settings.", f"{player}.settings.{key}.", 1)
    return ConfigError(msg)


def make_shielded(player: str, inner_spec: str, settings: dict[str, Any], scenario: ScenarioConfig,
                  device: str = "cpu") -> ShieldedStrategy:
    """Registry factory of ``shielded:<inner_spec>`` (:class:`ShieldSettings`); errors name the setting."""
    from learngame.strategies.registry import make_strategy, settings_from

    if not inner_spec:
        raise ConfigError(f"{player}.strategy: 'shielded:' needs the spec of the strategy it wraps, e.g. shielded:pure_pursuit")
    cfg: ShieldSettings = settings_from(ShieldSettings, player, settings)
    if cfg.risk_budget is not None and player != "pursuer":
        raise ConfigError(f"{player}.settings.risk_budget: only the pursuer has an RCS risk budget")
    if cfg.expert == "deceptive" and player != "evader":
        raise ConfigError(f"{player}.settings.expert: 'deceptive' is the evader's expert (E_d)")
    try:
        inner = make_strategy(player, inner_spec, cfg.inner_settings, scenario, device)
    except ConfigError as e:
        raise _reprefix(e, player, "inner_settings") from None
    expert = None
    if cfg.fallback == "rhc":
        spec = cfg.expert or _default_expert(player, inner)
        try:
            expert = make_strategy(player, spec, {"margin": cfg.margin, **cfg.expert_settings}, scenario, device)
        except ConfigError as e:
            raise _reprefix(e, player, "expert_settings") from None
    return ShieldedStrategy(player, inner, cfg, scenario.relevance, expert)
