"""Frozen copies of the four closed loops as they were before the rollout engine (commit 043b18d).

``learngame.simulate.simulate``, the old ``closed_loop`` of the distillation evaluation,
``learngame.training.dagger.rollout_relabel`` and ``learngame.jobs.generate.rollout_chunk`` now call
:func:`learngame.rollout.rollout`; ``tests/test_rollout.py`` plays the same games through these
originals and through the engine and asserts bit-identical outputs. Do not edit (except imports).
"""

# ruff: noqa
from __future__ import annotations

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.game.events import Outcome
from learngame.game.referee import STATE_KEYS, initial_state, obstacles, referee_step
from learngame.game.info import evader_info, info_for, pursuer_info
from learngame.policies.features import evader_features, policy_inputs, pursuer_features
from learngame.rollout import max_steps
from learngame.strategies.base import Strategy
from learngame.game.info import OTHER
from learngame.training.dagger import policy_targets

RESERVED = ("obs", "info", "heading", "action")


def act_running(strategy: Strategy, info: TensorDict, rows: torch.Tensor | None) -> TensorDict:
    """Ask ``strategy`` for the running ``rows`` only (every row when ``None``).

    Finished rows get a zero command and NaN look-aheads, so a finished game costs a planning expert
    nothing while its warm starts for the other rows survive (:meth:`Strategy.act_rows`).
    """
    if rows is None:
        return strategy.act_rows(info, None)
    out = strategy.act_rows(info[rows], rows)
    B = info.batch_size[0]

    def scatter(val: torch.Tensor, key) -> torch.Tensor:
        nan = val.is_floating_point() and key != "action"
        blank = torch.full((B, *val.shape[1:]), torch.nan, dtype=val.dtype, device=val.device) if nan else (
            torch.zeros((B, *val.shape[1:]), dtype=val.dtype, device=val.device))
        return blank.index_copy(0, rows.to(val.device), val)

    full = TensorDict({}, batch_size=info.batch_size, device=info.device)
    for key in out.keys(include_nested=True, leaves_only=True):
        full.set(key, scatter(out.get(key), key))
    return full


def simulate(
    params: TensorDict,
    pursuer: Strategy,
    evader: Strategy,
    mode: str = "discrete",
    record_lookahead: bool = True,
    progress: bool = False,
) -> TensorDict:
    """Play ``B`` games at once until every one has ended.

    Returns a TensorDict of batch ``[B, T + 1]`` (time along dim 1) with the referee state, the nominal
    obstacle ``x_w_nom``, the commands ``u, v`` applied from each sample (zeros after the end) and, when
    the strategies expose them, ``lookahead_p``/``lookahead_e`` (each player's own plan) and the
    pursuer's prediction of the evader, ``lookahead_pe``.
    """
    state = initial_state(params)
    p_info, e_info = pursuer_info(state, params), evader_info(state, params)
    pursuer.reset(p_info)
    evader.reset(e_info)
    frames = []
    steps = max_steps(params)
    it = range(steps)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="simulate", unit="step")
    for _ in it:
        running = state["outcome"] == Outcome.running
        rows = None if bool(running.all()) else running.nonzero()[:, 0]
        p_out = act_running(pursuer, pursuer_info(state, params), rows)
        e_out = act_running(evader, evader_info(state, params), rows)
        frame = state.clone(False)
        frame["x_w_nom"], _ = obstacles(state, params)
        frame["u"], frame["v"] = p_out["action"], e_out["action"]
        if record_lookahead:
            for src, key, name in ((p_out, "lookahead", "lookahead_p"), (e_out, "lookahead", "lookahead_e"),
                                   (p_out, "lookahead_opponent", "lookahead_pe")):
                if key in src.keys():
                    frame[name] = src[key]
        frames.append(frame)
        state = referee_step(state, params, frame["u"], frame["v"], mode)
        if not bool((state["outcome"] == Outcome.running).any()):
            break
    last = state.clone(False)
    last["x_w_nom"], _ = obstacles(state, params)
    last["u"] = torch.zeros_like(frames[-1]["u"])
    last["v"] = torch.zeros_like(frames[-1]["v"])
    for name in ("lookahead_p", "lookahead_e", "lookahead_pe"):
        if name in frames[-1].keys():
            last[name] = frames[-1][name]
    frames.append(last)
    return torch.stack(frames, dim=1)


@torch.no_grad()
def closed_loop(
    params: TensorDict,
    pursuer: Strategy,
    evader: Strategy,
    mode: str = "discrete",
    record: str | None = None,
    progress: bool = False,
):
    """Play the ``B`` games of ``params`` to the end under the referee, like :func:`learngame.simulate.simulate`.

    Only the rows still running are handed to the strategies at each step: a finished game (say, a
    pursuer inside the obstacle) costs a planning expert nothing more. Strategies with warm starts see
    their batch shrink when games end; :meth:`Strategy.act_rows` keeps their per-row memory. ``record``
    (``"pursuer"``/``"evader"``) keeps that player's information sets and commands.
    """
    state = initial_state(params)
    pursuer.reset(pursuer_info(state, params))
    evader.reset(evader_info(state, params))
    infos, actions, rows = [], [], []
    steps = range(max_steps(params))
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc="closed loop", unit="step")
    for _ in steps:
        running = state["outcome"] == Outcome.running
        if not bool(running.any()):
            break
        idx = running.nonzero()[:, 0]
        sub_s, sub_p = state[idx], params[idx]
        p_info = pursuer_info(sub_s, sub_p)
        u_run = pursuer.act_rows(p_info, idx)["action"]
        e_info = evader_info(sub_s, sub_p)
        v_run = evader.act_rows(e_info, idx)["action"]
        if record is not None:
            infos.append(p_info if record == "pursuer" else e_info)
            actions.append(u_run if record == "pursuer" else v_run)
            rows.append(idx)
        zeros = torch.zeros_like(state["x_p"])
        u = zeros.index_copy(0, idx, u_run.to(zeros.dtype))
        v = zeros.index_copy(0, idx, v_run.to(zeros.dtype))
        state = referee_step(state, params, u, v, mode)
    if record is not None and infos:
        row = torch.cat(rows)
        order = torch.argsort(row, stable=True)  # episode-major, steps in order within an episode
        info, action, row = torch.cat(infos)[order], torch.cat(actions)[order], row[order]
    else:
        info, action, row = TensorDict({}, batch_size=[0]), torch.zeros(0, 2), torch.zeros(0, dtype=torch.long)
    return state["outcome"].clone(), state["t"].clone(), info, action, row


@torch.no_grad()
def rollout_relabel(
    params: TensorDict,
    player: str,
    expert: Strategy,
    opponent: Strategy,
    learner: Strategy | None = None,
    beta: float = 1.0,
    generator: torch.Generator | None = None,
    mode: str = "discrete",
    kind: str = "world",
    memory: bool = False,
) -> tuple[TensorDict, Tensor]:
    """Play ``B`` episodes of the mixture policy against ``opponent``; label every visited state.

    At each step the trained player's information set goes to the expert (always: it is the label) and,
    when ``learner`` is given, to the learner; the expert's command is executed with probability
    ``beta`` per row (DAgger's mixture ``beta pi* + (1 - beta) pi_hat``), the learner's otherwise.
    The expert is reset at the start, so its warm starts follow the visited states. Only the rows still
    running are handed to the strategies (see :func:`learngame.rollout.rollout`).

    With ``memory`` the samples also hold the player's previous EXECUTED command (the mixture's, not the
    expert's plan), and a learner with memory is handed that same command (:meth:`PolicyStrategy.act_given`).

    Returns ``(samples [M], outcome [B])``: ``samples`` holds ``obs`` (the policy's input, float32),
    ``target`` (unit expert heading in the policy's frame, :func:`policy_targets`, float32), ``row``
    (episode row) and ``step`` of every running step.
    """
    state = initial_state(params)
    other = OTHER[player]
    for strat, who in ((expert, player), (opponent, other), (learner, player)):
        if strat is not None:
            strat.reset(info_for(who, state, params))
    B = params.batch_size[0]
    out: list[TensorDict] = []
    prev = torch.full_like(state["x_p"], torch.nan)  # the trained player's previous executed command
    for _ in range(max_steps(params)):
        running = state["outcome"] == Outcome.running
        if not bool(running.any()):
            break
        # One draw per row and step whatever the number of running rows: same seed -> same mixture.
        draw = torch.rand(B, generator=generator, device=generator.device if generator is not None else "cpu")
        idx = running.nonzero()[:, 0]
        sub_state, sub_params = state[idx], params[idx]
        info = info_for(player, sub_state, sub_params)
        a_exp = expert.act_rows(info, idx)["action"]
        a = a_exp
        if learner is not None and beta < 1.0:
            if getattr(learner, "uses_memory", False):
                a_lrn = learner.act_given(info, prev[idx])["action"].to(a_exp.dtype)
            else:
                a_lrn = learner.act_rows(info, idx)["action"].to(a_exp.dtype)
            use_exp = (draw[idx.to(draw.device)] < beta).to(a_exp.device).unsqueeze(-1)
            a = torch.where(use_exp, a_exp, a_lrn)
        a_opp = opponent.act_rows(info_for(other, sub_state, sub_params), idx)["action"]
        out.append(
            TensorDict(
                {"obs": policy_inputs(player, info, kind, prev[idx] if memory else None).float(),
                 "target": policy_targets(player, info, a_exp, kind), "row": idx, "step": sub_state["step"]},
                batch_size=[idx.numel()],
            )
        )
        full = torch.zeros_like(state["x_p"])
        a_full, opp_full = full.index_copy(0, idx, a.to(full.dtype)), full.index_copy(0, idx, a_opp.to(full.dtype))
        u, v = (a_full, opp_full) if player == "pursuer" else (opp_full, a_full)
        prev = prev.index_copy(0, idx, a.to(prev.dtype))
        state = referee_step(state, params, u, v, mode)
    return torch.cat(out), state["outcome"]


def _unit(a):
    return a / torch.linalg.vector_norm(a, dim=-1, keepdim=True).clamp_min(1e-12)


def _player_record(info: TensorDict, out: TensorDict, obs: torch.Tensor, extras: bool) -> dict:
    rec: dict = {"obs": obs.float(), "info": info, "action": out["action"], "heading": _unit(out["action"])}
    if extras:
        for key in out.keys(include_nested=True, leaves_only=True):
            if key == "action" or not isinstance(out.get(key), torch.Tensor):
                continue
            name = key if isinstance(key, str) else "_".join(key)
            rec[f"expert_{name}" if name in RESERVED else name] = out.get(key)
    return rec


def rollout_chunk(
    params: TensorDict, pursuer, evader, mode: str = "discrete", record_extras: bool = True,
    on_step=None,
) -> tuple[TensorDict, TensorDict]:
    """Play the ``B`` episodes of ``params`` together; return ``(steps [N], episodes [B])`` records.

    One loop over time (all episodes in the batch) through the referee; rows of ``steps`` are the
    decisions taken while an episode was running, ordered by episode then step.
    """
    B = params.batch_size[0]
    device = params.device
    state = initial_state(params)
    pursuer.reset(pursuer_info(state, params))
    evader.reset(evader_info(state, params))
    T = max_steps(params)
    frames = []
    for _ in range(T):
        running = state["outcome"] == Outcome.running
        if not bool(running.any()):
            break
        p_info, e_info = pursuer_info(state, params), evader_info(state, params)
        rows = None if bool(running.all()) else running.nonzero()[:, 0]
        # only the running games are handed to the (costly) strategies; finished rows get zero commands
        p_out, e_out = act_running(pursuer, p_info, rows), act_running(evader, e_info, rows)
        u, v = p_out["action"], e_out["action"]
        st = state.select(*STATE_KEYS).clone(False)
        st["x_w_nom"], _ = obstacles(state, params)
        frames.append(
            TensorDict(
                {
                    "pursuer": _player_record(p_info, p_out, pursuer_features(p_info), record_extras),
                    "evader": _player_record(e_info, e_out, evader_features(e_info), record_extras),
                    "state": st,
                    "valid": running,
                },
                batch_size=[B],
                device=device,
            )
        )
        state = referee_step(state, params, u, v, mode)
        if on_step is not None:
            on_step()
    traj = torch.stack(frames, dim=1)  # [B, T']
    Tn = traj.batch_size[1]
    valid = traj["valid"]
    traj = traj.exclude("valid")
    ep = torch.arange(B, device=device)
    outcome, n_steps = state["outcome"], valid.sum(1)
    traj["episode"] = ep.unsqueeze(1).expand(B, Tn)
    traj["step"] = torch.arange(Tn, device=device).unsqueeze(0).expand(B, Tn)
    traj["outcome"] = outcome.unsqueeze(1).expand(B, Tn)
    traj["t_end"] = state["t"].unsqueeze(1).expand(B, Tn)
    traj["episode_steps"] = n_steps.unsqueeze(1).expand(B, Tn)
    traj["params"] = params.unsqueeze(1).expand(B, Tn)
    steps = traj[valid].contiguous().detach()
    episodes = TensorDict(
        {"episode": ep, "params": params.clone(), "final": state.clone(), "outcome": outcome.clone(),
         "t_end": state["t"].clone(), "steps": n_steps},
        batch_size=[B],
        device=device,
    )
    return steps, episodes
