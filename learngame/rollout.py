"""The batched rollout engine: every closed loop of learngame plays its games through :func:`rollout`.

One loop over time advances ``B`` games at once under the referee (:func:`learngame.game.referee.referee_step`).
At each step only the games still running are handed to the strategies (``Strategy.act_rows`` with the
running rows, or ``rows=None`` while every game runs), so a finished game costs a planning expert nothing
and per-row memory (warm starts, a policy's previous command) stays attached to its episode. What the loop
keeps is chosen by a :class:`Record`; by default only the final referee state.

Built on it:

- :func:`learngame.simulate.simulate` (dense ``[B, T + 1]`` trajectories, :meth:`Rollout.frames`),
- ``learngame/training/dagger.py:rollout_relabel`` (DAgger's :class:`ExpertMixture`),
- ``learngame/jobs/generate.py:rollout_chunk`` (both players' decisions with the expert's extras),
- :mod:`learngame.evaluation` (many pairings in one batch through :class:`RowSplit`, with a
  pursuer *view* for per-pairing risk weights and the informed oracle).

Every strategy call is timed (``time.perf_counter``, CUDA synchronised), so the decision latency of a
strategy is measured where it runs (:class:`Latency`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.game.events import Outcome
from learngame.game.info import PLAYERS, info_for
from learngame.game.referee import STATE_KEYS, check_strategy_action, initial_state, obstacles, referee_step
from learngame.infra.threads import small_tensor_threads
from learngame.strategies.base import Strategy

VIEW_KEYS = ("Q", "polar", "rho_bar")
"""Params a player's *view* may change relative to the true scenario: the pursuer's own risk settings
(``Q``, ``polar``: a pairing's override) and, for the explicitly named informed oracle only, ``rho_bar``."""


def max_steps(params: TensorDict) -> int:
    """Steps needed for the longest game in the batch to time out."""
    return int(math.ceil(float((params["t_max"] / params["dt"]).max()) - 1e-6))


# ======================================================================================================
# What to keep, and what comes back
# ======================================================================================================


@dataclass(frozen=True)
class Record:
    """What :func:`rollout` keeps of every decision (a running game at one step); nothing by default."""

    state: bool = False
    """The referee state before the decision (``STATE_KEYS``) and the nominal obstacle ``x_w_nom``."""
    info: tuple[str, ...] = ()
    """Players whose information sets are kept (``(player, "info")``)."""
    outputs: tuple[str, ...] = ()
    """Players whose strategy outputs are kept (``(player, "out")``: ``action`` and any extras)."""
    prev_action: tuple[str, ...] = ()
    """Players whose previous executed command is kept (``(player, "prev_action")``, NaN at the first)."""

    def __post_init__(self) -> None:
        for name in ("info", "outputs", "prev_action"):
            val = getattr(self, name)
            if isinstance(val, str):
                object.__setattr__(self, name, (val,))
            bad = [p for p in getattr(self, name) if p not in PLAYERS]
            if bad:
                raise ValueError(f"Record.{name}: unknown player(s) {bad}; use 'pursuer' / 'evader'")

    @property
    def any(self) -> bool:
        return bool(self.state or self.info or self.outputs or self.prev_action)

    @classmethod
    def everything(cls) -> Record:
        return cls(state=True, info=PLAYERS, outputs=PLAYERS, prev_action=PLAYERS)


@dataclass
class Latency:
    """Wall time of each call of one strategy: ``rows[i]`` decisions answered in ``seconds[i]``."""

    rows: list[int] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)

    def add(self, rows: int, seconds: float) -> None:
        self.rows.append(int(rows))
        self.seconds.append(float(seconds))

    def extend(self, other: Latency) -> None:
        self.rows += other.rows
        self.seconds += other.seconds

    @property
    def calls(self) -> int:
        return len(self.rows)

    @property
    def decisions(self) -> int:
        return sum(self.rows)

    def summary(self) -> dict[str, float | int]:
        """Per call and per decision (call time / rows) median and p95 in seconds, plus totals."""
        if not self.rows:
            return {"calls": 0, "decisions": 0}
        s = torch.tensor(self.seconds, dtype=torch.float64)
        n = torch.tensor(self.rows, dtype=torch.float64)
        per = s / n
        return {
            "calls": self.calls,
            "decisions": self.decisions,
            "batch_median": float(n.median()),
            "call_s_median": float(s.median()),
            "call_s_p95": float(s.quantile(0.95)),
            "decision_s_median": float(per.median()),
            "decision_s_p95": float(per.quantile(0.95)),
            "decisions_per_s": float(n.sum() / s.sum()) if float(s.sum()) > 0 else float("inf"),
        }


@dataclass
class StepData:
    """What an observer of :func:`rollout` sees after each step (``rows=None``: every row ran)."""

    k: int
    """Step index (0 for the first decision)."""
    state: TensorDict
    """Referee state before the step ``[B]``."""
    new_state: TensorDict
    """Referee state after the step ``[B]``."""
    rows: Tensor | None
    """The running rows handed to the strategies (``None``: all ``B``)."""
    info: dict[str, TensorDict]
    """Each player's information set of the running rows (what its strategy was handed)."""
    out: dict[str, TensorDict]
    """Each strategy's output for the running rows."""


Observer = Callable[[StepData], None]


@dataclass
class Rollout:
    """The result of :func:`rollout`."""

    params: TensorDict
    """The true scenarios ``[B]`` the referee played."""
    initial: TensorDict
    """Referee state at ``t = 0`` ``[B]``."""
    final: TensorDict
    """Referee state when every game had ended (or after ``steps``) ``[B]``."""
    steps: int
    """Steps played (the longest game's number of decisions)."""
    decisions: TensorDict | None
    """The kept decisions ``[M]`` in step-major order (see :class:`Record`): ``row``, ``step`` and the
    recorded parts; ``None`` when nothing was recorded."""
    latency: dict[str, Latency]
    """Per player, the wall time of every strategy call."""
    record: Record = field(default_factory=Record)

    @property
    def outcome(self) -> Tensor:
        return self.final["outcome"]

    @property
    def t_end(self) -> Tensor:
        return self.final["t"]

    def episode_major(self) -> TensorDict:
        """The decisions ordered by episode, steps in order within an episode."""
        if self.decisions is None:
            raise ValueError("rollout: nothing was recorded (pass record=Record(...))")
        order = torch.argsort(self.decisions["row"], stable=True)
        return self.decisions[order]

    def frames(self, rows: Tensor | Sequence[int] | None = None) -> TensorDict:
        """Dense trajectories ``[B', steps + 1]`` (time along dim 1) of ``rows`` (default all).

        State keys (and ``x_w_nom``) hold the referee state before each step; a finished game keeps its
        final (frozen) state, and the last frame is the final state. Recorded outputs sit under
        ``(player, key)``: a game's command after it ended is zero, its other float outputs NaN. ``valid``
        marks the frames at which the game was running.
        """
        if self.decisions is None or not self.record.state:
            raise ValueError("Rollout.frames: needs record=Record(state=True, ...)")
        B, T = self.params.batch_size[0], self.steps
        dec = self.decisions
        sel = torch.arange(B, device=dec.device) if rows is None else torch.as_tensor(rows, device=dec.device).long()
        pos = torch.full((B,), -1, dtype=torch.long, device=dec.device)
        pos[sel] = torch.arange(sel.numel(), device=dec.device)
        keep = pos[dec["row"]] >= 0
        dec = dec[keep]
        r, k = pos[dec["row"]], dec["step"]
        n = sel.numel()
        final = self.final[sel].select(*STATE_KEYS).clone()
        final["x_w_nom"], _ = obstacles(self.final[sel], self.params[sel])
        out = TensorDict({}, batch_size=[n, T + 1], device=final.device)
        for key in final.keys():
            dense = final[key].unsqueeze(1).expand(n, T + 1, *final[key].shape[1:]).clone()
            dense[r, k] = dec["state", key].to(dense.dtype)
            out[key] = dense
        valid = torch.zeros(n, T + 1, dtype=torch.bool, device=final.device)
        valid[r, k] = True
        out["valid"] = valid
        for player in self.record.outputs:
            sub = dec[player, "out"]
            for key in sub.keys(include_nested=True, leaves_only=True):
                val = sub.get(key)
                nan = val.is_floating_point() and key != "action"
                dense = torch.full((n, T + 1, *val.shape[1:]), torch.nan if nan else 0, dtype=val.dtype,
                                   device=val.device)
                dense[r, k] = val
                out.set((player, *((key,) if isinstance(key, str) else key)), dense)
        return out


# ======================================================================================================
# The engine
# ======================================================================================================


def _check_view(view: TensorDict, params: TensorDict) -> None:
    if view.batch_size != params.batch_size:
        raise ValueError(f"pursuer_view: batch {tuple(view.batch_size)} differs from params {tuple(params.batch_size)}")
    for key in params.keys():
        if key in VIEW_KEYS:
            continue
        if key not in view.keys() or not torch.equal(view[key], params[key]):
            raise ValueError(f"pursuer_view: may differ from params only in {VIEW_KEYS}, not in {key!r}")


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


@small_tensor_threads()
def rollout(
    params: TensorDict,
    pursuer: Strategy,
    evader: Strategy,
    *,
    mode: str = "discrete",
    record: Record | None = None,
    pursuer_view: TensorDict | None = None,
    steps: int | None = None,
    observers: Sequence[Observer] = (),
    progress: bool | str | object = False,
) -> Rollout:
    """Play the ``B`` games of ``params`` (``[B]``, :mod:`learngame.game.scenario`) until every one has ended.

    Args:
        params: the true scenarios; the referee and the evader's information set read them.
        pursuer, evader: the strategies (reset here, with the full batch's information sets).
        mode: referee event mode, ``discrete`` or ``continuous``.
        record: what to keep of every decision (:class:`Record`); default nothing but the final state.
        pursuer_view: the params the pursuer's information set is built from (default ``params``). It may
            differ only in :data:`VIEW_KEYS`: a pairing's own risk weight ``Q`` / parametrisation, or the
            true ``rho`` as ``rho_bar`` for an explicitly informed oracle.
        steps: stop after this many steps (default: until the longest game times out).
        observers: callables handed a :class:`StepData` after every step (metrics accumulated on the fly).
        progress: ``True`` for a tqdm bar over steps, shown once the rollout lasts > 0.5 s (a label string: a
            bar with that label, shown at once);
            or a tqdm instance, advanced by the running rows of every step and topped up to ``B * steps`` at
            the end (one bar over several rollouts).

    Returns:
        a :class:`Rollout` (final state, the recorded decisions, per-player latency).
    """
    record = record or Record()
    B = params.batch_size[0]
    views = {"pursuer": params if pursuer_view is None else pursuer_view, "evader": params}
    if pursuer_view is not None:
        _check_view(pursuer_view, params)
    strategies = {"pursuer": pursuer, "evader": evader}
    state = initial_state(params)
    initial = state
    for player, strat in strategies.items():
        strat.reset(info_for(player, state, views[player]))
    T = max_steps(params) if steps is None else int(steps)
    latency = {p: Latency() for p in PLAYERS}
    need_prev = set(record.prev_action)
    prev = {p: torch.full_like(state["x_p"], torch.nan) for p in need_prev}
    device = state["x_p"].device
    chunks: list[TensorDict] = []
    bar, own_bar = None, False
    if progress is True or isinstance(progress, str):
        from tqdm import tqdm

        label = progress if isinstance(progress, str) else "rollout"
        delay = 0.0 if isinstance(progress, str) else 0.5  # a plain True shows the bar once the run lasts 0.5 s
        bar, own_bar = tqdm(total=T, desc=label, unit="step", dynamic_ncols=True, delay=delay), True
    elif progress:
        bar = progress
    played = 0
    consumed = 0
    try:
        for k in range(T):
            running = state["outcome"] == Outcome.running
            n_run = int(running.sum())
            if n_run == 0:
                break
            idx = None if n_run == B else running.nonzero()[:, 0]
            infos: dict[str, TensorDict] = {}
            outs: dict[str, TensorDict] = {}
            for player, strat in strategies.items():
                full = info_for(player, state, views[player])
                info = full if idx is None else full[idx]
                _sync(device)
                t0 = time.perf_counter()
                out = check_strategy_action(strat, info, strat.act_rows(info, idx))  # errors name the strategy
                _sync(device)
                latency[player].add(n_run, time.perf_counter() - t0)
                infos[player], outs[player] = info, out
            if idx is None:
                u, v = outs["pursuer"]["action"], outs["evader"]["action"]
            else:
                zeros = torch.zeros_like(state["x_p"])
                u = zeros.index_copy(0, idx, outs["pursuer"]["action"].to(zeros.dtype))
                v = zeros.index_copy(0, idx, outs["evader"]["action"].to(zeros.dtype))
            if record.any:
                chunks.append(_decision_record(state, params, idx, B, record, infos, outs, prev))
            for player in need_prev:
                a = u if player == "pursuer" else v
                prev[player] = a.to(prev[player].dtype) if idx is None else prev[player].index_copy(
                    0, idx, a[idx].to(prev[player].dtype))
            new_state = referee_step(state, params, u, v, mode)
            for obs in observers:
                obs(StepData(k, state, new_state, idx, infos, outs))
            state = new_state
            played += 1
            if bar is not None:
                inc = 1 if own_bar else n_run
                bar.update(inc)
                consumed += inc
    finally:
        if bar is not None and not own_bar:
            bar.update(max(0, B * T - consumed))
        if own_bar:
            bar.close()
    decisions = torch.cat(chunks) if chunks else None
    return Rollout(params=params, initial=initial, final=state, steps=played, decisions=decisions,
                   latency=latency, record=record)


def _decision_record(
    state: TensorDict, params: TensorDict, idx: Tensor | None, B: int, record: Record,
    infos: dict[str, TensorDict], outs: dict[str, TensorDict], prev: dict[str, Tensor],
) -> TensorDict:
    rows = torch.arange(B, device=state.device) if idx is None else idx
    sub = state if idx is None else state[idx]
    rec = TensorDict({"row": rows, "step": sub["step"]}, batch_size=[rows.numel()], device=state.device)
    if record.state:
        st = sub.select(*STATE_KEYS)
        st["x_w_nom"], _ = obstacles(sub, params if idx is None else params[idx])
        rec["state"] = st
    for player in record.info:
        rec[player, "info"] = infos[player]
    for player in record.outputs:
        rec[player, "out"] = outs[player]
    for player in record.prev_action:
        rec[player, "prev_action"] = prev[player] if idx is None else prev[player][idx]
    return rec


# ======================================================================================================
# Strategy combinators used with the engine
# ======================================================================================================


class RowSplit(Strategy):
    """Several strategies of one player, each owning a fixed set of rows of one batch.

    Lets one :func:`rollout` play many pairings at once: every member is called once per step with all
    of its running rows (a planning expert gets one large batch), and sees row indices local to its own
    rows, so its per-row memory behaves as in a rollout of its rows alone. Only ``action`` is returned.
    ``latency[name]`` times each member's calls.
    """

    def __init__(self, player: str, members: Sequence[tuple[str, Strategy, Tensor]]) -> None:
        if player not in PLAYERS:
            raise ValueError(f"player must be 'pursuer' or 'evader', got {player!r}")
        self.player = player  # type: ignore[misc]
        self.members = [(name, strat, torch.sort(torch.as_tensor(rows).long().cpu()).values)
                        for name, strat, rows in members]
        all_rows = torch.cat([r for _, _, r in self.members]) if self.members else torch.zeros(0, dtype=torch.long)
        self.size = int(all_rows.numel())
        if self.size and not torch.equal(torch.sort(all_rows).values, torch.arange(self.size)):
            raise ValueError("RowSplit: the members' rows must partition 0..B-1")
        self.owner = torch.empty(self.size, dtype=torch.long)
        self.local = torch.empty(self.size, dtype=torch.long)
        for m, (_, _, rows) in enumerate(self.members):
            self.owner[rows] = m
            self.local[rows] = torch.arange(rows.numel())
        self.latency = {name: Latency() for name, _, _ in self.members}

    def reset(self, info: TensorDict, mask: Tensor | None = None) -> None:
        if info.batch_size[0] != self.size:
            raise ValueError(f"RowSplit: reset with {info.batch_size[0]} rows, built for {self.size}")
        for _, strat, rows in self.members:
            r = rows.to(info.device)
            strat.reset(info[r], None if mask is None else mask[r])

    def act(self, info: TensorDict) -> TensorDict:
        return self.act_rows(info, None)

    def act_rows(self, info: TensorDict, rows: Tensor | None) -> TensorDict:
        dev = info["x_p"].device
        glob = torch.arange(self.size) if rows is None else rows.cpu()
        owner = self.owner[glob]
        action = torch.zeros_like(info["x_p"])
        for m, (name, strat, own_rows) in enumerate(self.members):
            pos = (owner == m).nonzero()[:, 0]
            if pos.numel() == 0:
                continue  # none of its games is running: not called at all
            # every row of the member running -> rows=None, as in a rollout of its rows alone
            local = None if pos.numel() == own_rows.numel() else self.local[glob[pos]].to(dev)
            pos = pos.to(dev)
            sub = info[pos]
            _sync(dev)
            t0 = time.perf_counter()
            out = strat.act_rows(sub, local)
            _sync(dev)
            self.latency[name].add(pos.numel(), time.perf_counter() - t0)
            action = action.index_copy(0, pos, out["action"].to(action.dtype))
        return TensorDict({"action": action}, batch_size=info.batch_size, device=info.device)


class Timed(Strategy):
    """``inner``, with every call timed into :attr:`latency` (one :class:`Latency` entry per call).

    For timing a strategy where the rollout cannot: inside another strategy (the policy inside a shield, to
    measure the shield's own share) or outside :func:`rollout` (benchmarks of a loop of their own)."""

    def __init__(self, inner: Strategy) -> None:
        self.inner = inner
        self.player = inner.player  # type: ignore[misc]
        self.spec = getattr(inner, "spec", None)
        self.latency = Latency()

    def reset(self, info: TensorDict, mask: Tensor | None = None) -> None:
        self.inner.reset(info, mask)

    def act(self, info: TensorDict) -> TensorDict:
        return self.act_rows(info, None)

    def act_rows(self, info: TensorDict, rows: Tensor | None) -> TensorDict:
        t0 = time.perf_counter()
        out = self.inner.act_rows(info, rows)
        self.latency.add(max(info.shape[0], 1), time.perf_counter() - t0)
        return out


class ExpertMixture(Strategy):
    """DAgger's executed policy ``beta pi* + (1 - beta) pi_hat``, drawn per row and step.

    Every call asks the ``expert`` (its command is the label, ``expert_action``) and, when ``learner`` is
    given and ``beta < 1``, the learner; row ``b`` executes the expert's command when ``draw[b] < beta``
    with one ``torch.rand(B, generator=generator)`` per step for the whole batch (whatever the number of
    running rows, so the same seed gives the same mixture). A learner with memory is handed the previous
    EXECUTED command of its row (:meth:`learngame.policies.mlp.PolicyStrategy.act_given`).
    """

    def __init__(self, expert: Strategy, learner: Strategy | None = None, beta: float = 1.0,
                 generator: torch.Generator | None = None) -> None:
        self.player = expert.player  # type: ignore[misc]
        self.expert, self.learner, self.beta, self.generator = expert, learner, float(beta), generator
        self._B = 0
        self._prev: Tensor | None = None

    def reset(self, info: TensorDict, mask: Tensor | None = None) -> None:
        self.expert.reset(info, mask)
        if self.learner is not None:
            self.learner.reset(info, mask)
        self._B = info.batch_size[0]
        self._prev = torch.full_like(info["x_p"], torch.nan)

    def act(self, info: TensorDict) -> TensorDict:
        return self.act_rows(info, None)

    def act_rows(self, info: TensorDict, rows: Tensor | None) -> TensorDict:
        gen = self.generator
        draw = torch.rand(self._B, generator=gen, device=gen.device if gen is not None else "cpu")
        idx = torch.arange(self._B, device=info["x_p"].device) if rows is None else rows
        a_exp = self.expert.act_rows(info, rows)["action"]
        a = a_exp
        if self.learner is not None and self.beta < 1.0:
            if getattr(self.learner, "uses_memory", False):
                a_lrn = self.learner.act_given(info, self._prev[idx])["action"].to(a_exp.dtype)
            else:
                a_lrn = self.learner.act_rows(info, rows)["action"].to(a_exp.dtype)
            use_exp = (draw[idx.to(draw.device)] < self.beta).to(a_exp.device).unsqueeze(-1)
            a = torch.where(use_exp, a_exp, a_lrn)
        self._prev = self._prev.index_copy(0, idx, a.to(self._prev.dtype))
        return TensorDict({"action": a, "expert_action": a_exp}, batch_size=info.batch_size, device=info.device)
