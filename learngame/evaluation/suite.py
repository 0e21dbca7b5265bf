"""Build and play an evaluation suite: scenarios x Monte Carlo draws, strategy entries, pairings.

The paired design: one table of episodes (every scenario times its ``K`` true-rho draws) is played by every
pairing, so initial conditions and true obstacles are identical across pairings, and a difference between
two strategies is measured on the same games. The pairings run in a few batched rollouts
(:func:`learngame.rollout.rollout` with :class:`learngame.rollout.RowSplit`, :func:`plan_groups`): each
strategy is called once per step with every running game of every pairing of its group, which is what makes
the planning experts affordable. The groups are fixed by the suite, so the numbers do not depend on how many
worker processes play them (tests/evaluation/test_evaluation.py checks it).

Size (~580 lines): the suite's construction (entries, scenario table, pairings, groups) and its play are one
design (the groups decide both what is built and how it is played), so they stay together; the statistics
are :mod:`~learngame.evaluation.stats` / :mod:`~learngame.evaluation.metrics`, the writing
:mod:`~learngame.evaluation.report`.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.data.seeds import chunk_seed
from learngame.evaluation import shield_report as SR
from learngame.evaluation.config import EntryConfig, EvalSuiteConfig, resolve_checkpoint
from learngame.game.config import CARTESIAN, POLAR
from learngame.game.dynamics import nominal_obstacle
from learngame.game.info import PLAYERS
from learngame.game.scenario import dtype_of, sample_params, scenario_params
from learngame.game.sensitivity import pursuer_rcs, risk_rate
from learngame.infra.config import ConfigError
from learngame.rollout import Latency, Record, RowSplit, StepData, max_steps, rollout

EXPENSIVE = ("rhc", "deceptive")
"""Registry names of the planning experts (the batching and the worker split are arranged around them)."""
COST = {("pursuer", "rhc"): 1.0, ("evader", "rhc"): 0.5, ("evader", "deceptive"): 2.0}
"""Relative cost per decision of the experts over whole games at batch 100-400 on one core (P ~100/s, E_o
~200/s, E_d ~50/s, and E_d does not speed up beyond B = 64); learned policies 0.02, baselines 0.001."""


# ======================================================================================================
# Scenarios and Monte Carlo draws
# ======================================================================================================


@dataclass
class Scenarios:
    """The episode table every pairing plays: ``S`` scenarios times ``K`` true-rho draws, ``E = S K`` rows."""

    params: TensorDict
    """True scenario parameters per episode ``[E]`` (row ``e = s K + k``)."""
    scenario: Tensor
    """Scenario index ``[E]``."""
    draw: Tensor
    """Draw index ``k`` ``[E]``."""
    mask: Tensor
    """The scenario's uncertainty model ``[E, 2]`` (1 = treated as uncertain), in its parametrisation."""
    names: list[str]
    """Per scenario: the paper case or ``sampled_<i>``."""
    K: int

    @property
    def S(self) -> int:
        return len(self.names)

    @property
    def E(self) -> int:
        return self.params.batch_size[0]


def _paper_scenario(name: str, overrides: dict[str, Any]):
    from learngame.paper.cases import get_case, load_case_config

    ov = [f"scenario.{k}={json.dumps(v)}" for k, v in overrides.items()]
    return load_case_config(get_case(name), ov).scenario


def _model_mask(model: list[str] | tuple[str, ...]) -> tuple[list[float], bool]:
    polar = bool(model) and model[0] in POLAR
    names = POLAR if polar else CARTESIAN
    return [float(n in model) for n in names], polar


def build_scenarios(cfg: EvalSuiteConfig) -> Scenarios:
    """Paper cases and sampled scenarios (seeded), each repeated for its ``K`` true-rho draws."""
    sc = cfg.scenarios
    device, dtype = torch.device(cfg.device), dtype_of(cfg.dtype)
    parts, masks, names = [], [], []
    for name in sc.paper_cases:
        s = _paper_scenario(name, sc.paper_overrides)
        parts.append(scenario_params(s, 1, "cpu", dtype))
        masks.append(_model_mask(s.uncertainty)[0])
        names.append(name)
    if sc.sampled:
        gen = torch.Generator().manual_seed(chunk_seed(cfg.seed, 1))
        p = sample_params(sc.distribution, sc.scenario, sc.sampled, gen, "cpu", dtype)
        # the uncertainty model and Q are drawn here (as sample_params draws them), so the model is known
        # even where Q = 0 (the risk exposure and the Q overrides need it)
        gen_m = torch.Generator().manual_seed(chunk_seed(cfg.seed, 2))
        models = [_model_mask(m) for m in sc.distribution.uncertainty_models]
        idx = torch.randint(len(models), (sc.sampled,), generator=gen_m)
        lo, hi = sc.distribution.Q
        q = lo + (hi - lo) * torch.rand(sc.sampled, generator=gen_m, dtype=dtype)
        q = torch.where(torch.rand(sc.sampled, generator=gen_m, dtype=dtype) < sc.distribution.Q_zero_prob,
                        torch.zeros_like(q), q)
        m = torch.tensor([models[i][0] for i in idx.tolist()], dtype=dtype)
        p["Q"] = q[:, None, None] * torch.diag_embed(m)
        p["polar"] = torch.tensor([models[i][1] for i in idx.tolist()], dtype=torch.bool)
        parts.append(p)
        masks += m.tolist()
        names += [f"sampled_{i:03d}" for i in range(sc.sampled)]
    base = torch.cat(parts)
    S, K = base.batch_size[0], cfg.monte_carlo.K
    rho = _draw_rho(cfg, base, S, K)  # [S, K, 2]
    params = base[torch.arange(S).repeat_interleave(K)].clone()
    params["rho"] = rho.reshape(S * K, 2)
    return Scenarios(
        params=params.to(device),
        scenario=torch.arange(S).repeat_interleave(K),
        draw=torch.arange(K).repeat(S),
        mask=torch.tensor(masks, dtype=dtype).repeat_interleave(K, 0),
        names=names,
        K=K,
    )


def _draw_rho(cfg: EvalSuiteConfig, base: TensorDict, S: int, K: int) -> Tensor:
    """True rho ``[S, K, 2]``: the one sampler (:func:`learngame.game.uncertainty.sample_true_rho`) on every
    (scenario, draw); with ``keep_scenario_rho`` draw 0 is the scenario's own rho."""
    from learngame.game.uncertainty import sample_true_rho

    gen = torch.Generator().manual_seed(chunk_seed(cfg.seed, 3))
    rows = base[torch.arange(S).repeat_interleave(K)]
    rho = sample_true_rho(rows, cfg.monte_carlo, gen).reshape(S, K, 2)
    if cfg.monte_carlo.keep_scenario_rho:
        rho[:, 0] = base["rho"]
    return rho


# ======================================================================================================
# Strategy entries, views, pairings
# ======================================================================================================


@dataclass
class Entry:
    """One strategy of the suite, resolved: its config, player and how expensive it is."""

    label: str
    player: str
    config: EntryConfig
    spec: str
    """Registry spec with checkpoint paths resolved (without ``informed:``)."""
    instance: Any = None
    """A strategy object to play instead of building ``spec`` (``evaluate(instances=...)``: e.g. the network
    a distillation round is training, before it is written to a checkpoint)."""

    @property
    def informed(self) -> bool:
        return self.config.informed

    @property
    def cost(self) -> float:
        """Rough relative cost per decision (for splitting work over workers); a shielded entry costs its wrapped
        strategy's plus its RHC fallback's share (:func:`learngame.evaluation.shield_report.shielded_cost`)."""
        if SR.is_shielded(self.spec):
            return SR.shielded_cost(self.player, self.spec, self.config.settings, spec_cost)
        return spec_cost(self.player, self.spec)

    @property
    def instance_key(self) -> str:
        """Entries with the same key share one strategy instance in a rollout (the view tells them apart):
        e.g. ``P_r``, ``P_r (Q=1)`` and the informed oracle are one RHC solver over all of their rows."""
        if self.instance is not None:
            return f"{self.player}|instance|{self.label}"
        return f"{self.player}|{self.spec}|{json.dumps(self.config.settings, sort_keys=True, default=str)}"

    def make(self, cfg: EvalSuiteConfig):
        from learngame.strategies.registry import make_strategy

        if self.instance is not None:
            return self.instance

        try:
            return make_strategy(self.player, self.spec, self.config.settings, cfg.scenarios.scenario, cfg.device)
        except ConfigError as e:
            raise ConfigError(f"{self.player}s[{self.label!r}]: {e}") from None


def spec_cost(player: str, spec: str) -> float:
    """Rough relative cost per decision of a plain spec (:data:`COST`)."""
    kind = "checkpoint" if spec.startswith("checkpoint:") else spec
    return COST.get((player, kind), 0.02 if kind == "checkpoint" else 0.001)


INSTANCE = "instance"
"""The strategy spec of an entry whose strategy object is handed to ``evaluate(instances=...)``."""


def resolve_entries(cfg: EvalSuiteConfig, instances: dict[str, dict[str, Any]] | None = None) -> dict[str, dict[str, Entry]]:
    """Entries per player, by label; checkpoint paths resolved against the suite file's folder; entries with
    strategy ``instance`` take their object from ``instances[player][label]``."""
    base = getattr(cfg, "_source", None)
    base = Path(base).resolve().parent if base is not None else None
    out: dict[str, dict[str, Entry]] = {}
    for player, entries in (("pursuer", cfg.pursuers), ("evader", cfg.evaders)):
        out[player] = {}
        for e in entries:
            obj = (instances or {}).get(player, {}).get(e.label)
            if e.base_strategy == INSTANCE and obj is None:
                raise ConfigError(f"{player}s[{e.label!r}]: strategy 'instance' needs a strategy object (evaluate(instances=...))")
            out[player][e.label] = Entry(e.label, player, e, resolve_checkpoint(e.base_strategy, base), instance=obj)
    return out


def pursuer_view(entry: Entry, params: TensorDict, mask: Tensor) -> TensorDict:
    """The params the pursuer of ``entry`` builds his information set from (see :data:`learngame.rollout.VIEW_KEYS`).

    ``Q`` / ``uncertainty`` overrides replace his risk weight and parametrisation; ``informed`` replaces
    ``rho_bar`` by the true ``rho``. Without overrides it is ``params`` itself.
    """
    c = entry.config
    if c.Q is None and c.uncertainty is None and not c.informed:
        return params
    view = params.clone()
    B, dtype = params.batch_size[0], params["Q"].dtype
    if c.uncertainty is not None:
        m, polar = _model_mask(c.uncertainty)
        names = POLAR if polar else CARTESIAN
        idx = [names.index(n) for n in c.uncertainty]
        if c.Q is None:  # keep the scenario's weight, on the new parameters
            q = torch.diagonal(params["Q"], dim1=-2, dim2=-1).amax(-1)
            Q = q[:, None, None] * torch.diag_embed(torch.tensor(m, dtype=dtype).expand(B, 2))
        else:
            small = torch.tensor(c.Q, dtype=dtype) if isinstance(c.Q, list) else float(c.Q) * torch.eye(len(idx), dtype=dtype)
            full = torch.zeros(2, 2, dtype=dtype)
            for a, ia in enumerate(idx):
                for b, ib in enumerate(idx):
                    full[ia, ib] = small[a, b]
            Q = full.expand(B, 2, 2)
        view["Q"] = Q.to(params["Q"].device).clone()
        view["polar"] = torch.full((B,), polar, dtype=torch.bool, device=params["polar"].device)
    elif c.Q is not None:  # a scalar weight on the scenario's own uncertainty model
        view["Q"] = (float(c.Q) * torch.diag_embed(mask.to(dtype))).to(params["Q"].device)
    if c.informed:
        view["rho_bar"] = params["rho"].clone()
    return view


@dataclass(frozen=True)
class Pairing:
    """One pursuer entry against one evader entry, on every episode of the suite."""

    index: int
    pursuer: str
    evader: str
    blocks: tuple[str, ...]


def build_pairings(cfg: EvalSuiteConfig, entries: dict[str, dict[str, Entry]]) -> list[Pairing]:
    """The union of the blocks' cross products, in block order (a pairing in several blocks is played once)."""
    seen: dict[tuple[str, str], list[str]] = {}
    for b in cfg.blocks:
        for p in b.pursuers or list(entries["pursuer"]):
            for e in b.evaders or list(entries["evader"]):
                seen.setdefault((p, e), []).append(b.name)
    return [Pairing(i, p, e, tuple(bl)) for i, ((p, e), bl) in enumerate(seen.items())]


# ======================================================================================================
# Playing
# ======================================================================================================


def instance_name(labels: list[str]) -> str:
    """Name of a shared strategy instance (its entries' labels)."""
    return " + ".join(labels)


class RiskMeter:
    """Accumulated RCS risk of the pursuer along the game: ``sum_k vec(S_gamma)^T Q_ref vec(S_gamma) dt``.

    ``S_gamma`` at his actual positions under the NOMINAL obstacle (eq. risk_measure, left sum over his
    decisions), with ``Q_ref = diag(mask)``: unit weight on the scenario's uncertain parameters, so pursuers
    with different Q (or none) are scored on one scale.
    """

    def __init__(self, params: TensorDict, mask: Tensor, relevance: str) -> None:
        self.params, self.relevance = params, relevance
        self.Q = torch.diag_embed(mask.to(params["Q"]))
        self.total = torch.zeros(params.batch_size[0], dtype=params["Q"].dtype, device=params["Q"].device)

    def __call__(self, step: StepData) -> None:
        rows = step.rows
        st = step.state if rows is None else step.state[rows]
        p = self.params if rows is None else self.params[rows]
        Q = self.Q if rows is None else self.Q[rows]
        x_w_nom = nominal_obstacle(p["x_w0"], p["rho_bar"], st["t"])
        S = pursuer_rcs(st["x_p"], x_w_nom, p["rho_bar"], st["t"], p["r_o"], p["polar"], self.relevance)
        rate = risk_rate(S, Q) * p["dt"]
        self.total = self.total + rate if rows is None else self.total.index_add(0, rows, rate)


@dataclass
class GroupResult:
    """What one batched rollout of a group of pairings produced (CPU tensors)."""

    pairings: list[int]
    final: TensorDict
    """Final referee state ``[len(pairings) * E]`` (pairing-major)."""
    risk: Tensor
    latency: dict[str, dict[str, Latency]]
    """Per player and entry label, every call."""
    decisions: TensorDict | None
    steps: int
    wall_s: float
    recorded: dict[int, TensorDict] = field(default_factory=dict)
    """Per recorded pairing index: its decisions ``[M]`` (``row`` = episode, ``step``, ``(player, "info")``,
    ``(player, "action")``), episode-major."""
    cpu_s: float = 0.0
    """CPU time of the process while it played (``time.process_time``): the wall time this group would take
    on an idle core, whatever the load of a shared machine."""
    extra: dict[str, Tensor] = field(default_factory=dict)
    """More per-row episode values ``[len(pairings) * E]`` (the shield's: :func:`shield_report.collect`)."""
    shield_added: dict[str, dict[str, Latency]] = field(default_factory=dict)
    """Per player and shielded member: the shield's own time per call."""


def play_group(
    cfg: EvalSuiteConfig, scen: Scenarios, entries: dict[str, dict[str, Entry]], pairings: list[Pairing],
    record_states: bool, progress: Any = False, record: dict[int, str] | None = None,
) -> GroupResult:
    """Play ``pairings`` in one batched rollout: rows ``[j E, (j+1) E)`` are pairing ``j`` of the list.

    ``record`` maps pairing indices to the player whose decisions (information sets and commands) are kept."""
    record = {p.index: who for p, who in ((p, (record or {}).get(p.index)) for p in pairings) if who is not None}
    E = scen.E
    P = len(pairings)
    params = torch.cat([scen.params] * P)
    mask = torch.cat([scen.mask] * P).to(params["Q"].device)
    # one strategy instance per instance key, over the rows of every entry that shares it
    members: dict[str, dict[str, list[Tensor]]] = {"pursuer": {}, "evader": {}}
    labels: dict[str, dict[str, list[str]]] = {"pursuer": {}, "evader": {}}
    views = []
    for j, pr in enumerate(pairings):
        rows = torch.arange(j * E, (j + 1) * E)
        for player, label in (("pursuer", pr.pursuer), ("evader", pr.evader)):
            key = entries[player][label].instance_key
            members[player].setdefault(key, []).append(rows)
            if label not in labels[player].setdefault(key, []):
                labels[player][key].append(label)
        views.append(pursuer_view(entries["pursuer"][pr.pursuer], scen.params, scen.mask))
    view = torch.cat(views)
    split = {  # named by every entry of the suite that shares the instance, so a name is the same in every group
        player: RowSplit(player, [(instance_name([lb for lb, en in entries[player].items() if en.instance_key == key]),
                                   entries[player][labels[player][key][0]].make(cfg), torch.cat(rows))
                                  for key, rows in members[player].items()])
        for player in PLAYERS
    }
    meter = RiskMeter(params, mask, cfg.scenarios.scenario.relevance)
    nominal = SR.monitor(view)  # the pursuer's clearance to HIS nominal obstacle (the shield's collision causes)
    t0, c0 = time.perf_counter(), time.process_time()
    players = tuple(sorted(set(record.values())))
    keep = Record(state=record_states, info=players, outputs=players)
    res = rollout(params, split["pursuer"], split["evader"], mode=cfg.event_mode, pursuer_view=view,
                  record=keep if keep.any else None, observers=[meter, nominal], progress=progress)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    extra, added = SR.collect(split, nominal, P * E)
    recorded: dict[int, TensorDict] = {}
    if record:
        allrows = res.episode_major().cpu()
        for j, pr in enumerate(pairings):
            who = record.get(pr.index)
            if who is None:
                continue
            sub = allrows[(allrows["row"] >= j * E) & (allrows["row"] < (j + 1) * E)]
            recorded[pr.index] = TensorDict({"row": sub["row"] - j * E, "step": sub["step"],
                                             (who, "info"): sub[who, "info"], (who, "action"): sub[who, "out", "action"]},
                                            batch_size=sub.batch_size)
    dec = res.decisions.cpu() if (res.decisions is not None and record_states) else None
    return GroupResult(
        pairings=[p.index for p in pairings], final=res.final.cpu(), risk=meter.total.cpu(),
        latency={player: split[player].latency for player in split}, decisions=dec, steps=res.steps, wall_s=wall,
        cpu_s=cpu, recorded=recorded, extra=extra, shield_added=added,
    )


def plan_groups(pairings: list[Pairing], entries: dict[str, dict[str, Entry]]) -> list[list[Pairing]]:
    """The batched rollouts of a suite, fixed by the suite alone (never by the number of workers).

    One rollout per planning strategy (all entries of one solver, e.g. its Q variants and the informed oracle)
    with the pairings where it is the costlier player (:data:`COST`), and one for everything else. The
    learned policies' float32 products round differently at different batch sizes, so a fixed grouping is
    what makes the numbers independent of ``workers``.
    """
    units: dict[tuple[int, str], list[Pairing]] = {}
    for pr in pairings:
        p, e = entries["pursuer"][pr.pursuer], entries["evader"][pr.evader]
        if max(p.cost, e.cost) < 0.1:
            key = (2, "cheap")
        else:  # anchored on the costlier side (a planner against a planner: E_d > P > E_o)
            key = (0, p.instance_key) if p.cost >= e.cost else (1, e.instance_key)
        units.setdefault(key, []).append(pr)
    return [units[k] for k in sorted(units, key=lambda k: (k[0], min(p.index for p in units[k])))]


def group_cost(group: list[Pairing], entries: dict[str, dict[str, Entry]]) -> float:
    return sum(entries["pursuer"][p.pursuer].cost + entries["evader"][p.evader].cost for p in group)


def _worker_init() -> None:
    import signal

    torch.set_num_threads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the parent stops the pool and prints the one line


def _bar(total: int, desc: str, position: int = 0):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="game-step", dynamic_ncols=True, smoothing=0.05, position=position,
                leave=position == 0)


def _play_group_remote(args: tuple) -> GroupResult:
    cfg, scen, entries, pairings, record_states, position, desc = args
    bar = _bar(len(pairings) * scen.E * max_steps(scen.params), desc, position) if cfg.progress else None
    try:
        return play_group(cfg, scen, entries, pairings, record_states, progress=bar or False)
    finally:
        if bar is not None:
            bar.close()


def play_all(
    cfg: EvalSuiteConfig, scen: Scenarios, entries: dict[str, dict[str, Entry]], pairings: list[Pairing],
    record_states: bool, progress: bool = False, backend: Any = None, record: dict[int, str] | None = None,
) -> list[GroupResult]:
    """Every group of :func:`plan_groups`, in this process (``workers = 1``: one bar over all of them), in
    ``cfg.workers`` processes (the costliest groups first, each with its own bar), or with a Ray ``backend``
    (:class:`learngame.infra.scale.Backend`) one Ray task per group (the same groups, so the same numbers)."""
    groups = plan_groups(pairings, entries)
    if record and (cfg.workers > 1 or (backend is not None and not backend.is_local)):
        raise ValueError("evaluate: recording decisions needs workers = 1 and the local backend")
    if backend is not None and not backend.is_local:
        return _play_on(backend, cfg, scen, entries, groups, record_states, progress)
    if cfg.workers <= 1 or len(groups) == 1:
        total = len(pairings) * scen.E * max_steps(scen.params)
        bar = _bar(total, "evaluate") if progress else None
        try:
            return [play_group(cfg, scen, entries, g, record_states, progress=bar or False, record=record) for g in groups]
        finally:
            if bar is not None:
                bar.close()
    import multiprocessing as mp

    order = sorted(range(len(groups)), key=lambda i: -group_cost(groups[i], entries))
    pool = mp.get_context("spawn").Pool(min(cfg.workers, len(groups)), initializer=_worker_init)
    try:
        jobs = {i: pool.apply_async(_play_group_remote, ((cfg, scen, entries, groups[i], record_states, n,
                                                          f"group {i} ({len(groups[i])} pairings)"),))
                for n, i in enumerate(order)}
        out = [jobs[i].get() for i in range(len(groups))]
        pool.close()
        return out
    except BaseException:
        pool.terminate()  # Ctrl-C or a failing group: stop the other workers now
        raise
    finally:
        pool.join()


def _play_group_task(cfg: EvalSuiteConfig, scen: Scenarios, entries: dict[str, dict[str, Entry]],
                     record_states: bool, group: list[Pairing]) -> GroupResult:
    return play_group(cfg, scen, entries, group, record_states)


def _play_on(backend: Any, cfg: EvalSuiteConfig, scen: Scenarios, entries: dict[str, dict[str, Entry]],
             groups: list[list[Pairing]], record_states: bool, progress: bool) -> list[GroupResult]:
    from functools import partial

    from learngame.infra.scale import run_chunks

    order = sorted(range(len(groups)), key=lambda i: -group_cost(groups[i], entries))  # costliest first
    bar = _bar(len(pairings_of(groups)) * scen.E * max_steps(scen.params), "evaluate (ray)") if progress else None
    try:
        res = run_chunks(partial(_play_group_task, cfg, scen, entries, record_states), [groups[i] for i in order],
                         backend, on_result=lambda g, _: bar.update(len(g) * scen.E * max_steps(scen.params))
                         if bar is not None else None,
                         label=lambda g: f"evaluation group of pairings {[p.index for p in g]}")
    finally:
        if bar is not None:
            bar.close()
    out: list[GroupResult | None] = [None] * len(groups)
    for i, r in zip(order, res):
        out[i] = r
    return out  # type: ignore[return-value]


def pairings_of(groups: list[list[Pairing]]) -> list[Pairing]:
    return [p for g in groups for p in g]


def batch1_latency(cfg: EvalSuiteConfig, scen: Scenarios, entry: Entry, strat: Any = None) -> Latency:
    """Per-call times of ``entry`` at batch 1 over up to ``cfg.latency.decisions`` closed-loop decisions
    (warm starts on), on the suite's first episode, against pure pursuit / flee (which cost nothing).
    ``strat``: a fresh strategy of ``entry`` to time (default: built here)."""
    from learngame.strategies.base import Flee, PurePursuit

    params = scen.params[:1]
    strat = entry.make(cfg) if strat is None else strat
    if entry.player == "pursuer":
        view = pursuer_view(entry, params, scen.mask[:1].to(params["Q"].device))
        res = rollout(params, strat, Flee(), mode=cfg.event_mode, pursuer_view=view, steps=cfg.latency.decisions)
    else:
        res = rollout(params, PurePursuit(), strat, mode=cfg.event_mode, steps=cfg.latency.decisions)
    return res.latency[entry.player]


@dataclass
class Played:
    """Raw results of a suite: per-episode outcomes of every pairing, latencies, optional trajectories."""

    episodes: TensorDict
    """``[P, E]``: ``outcome``, ``t_end``, ``steps``, ``clear_p``, ``clear_e``, ``risk``, ``gap_end`` (the players'
    distance when the game ended: the RHC payoff J at the last sample, issue 21's exploitability), and the shield's
    (:mod:`~learngame.evaluation.shield_report`): ``clear_p_nominal`` / ``clear_p_nominal_end`` (the pursuer's
    clearance to his nominal obstacle, smallest / at the end) and ``shield_<decisions|interventions|empty|unsafe>_<p|e>``."""
    latency_batched: dict[str, dict[str, Latency]]
    latency_batch1: dict[str, dict[str, Latency]]
    groups: list[GroupResult] = field(default_factory=list)
    wall_s: float = 0.0
    shield_added_batched: dict[str, dict[str, Latency]] = field(default_factory=dict)
    """Per player and shielded instance name: the shield's own time per call in the suite's rollouts."""
    shield_added_batch1: dict[str, dict[str, Latency]] = field(default_factory=dict)
    """The same in the batch-1 run."""


def play_suite(
    cfg: EvalSuiteConfig, scen: Scenarios, entries: dict[str, dict[str, Entry]], pairings: list[Pairing],
    record_states: bool = False, progress: bool = False, backend: Any = None, record: dict[int, str] | None = None,
) -> Played:
    t0 = time.perf_counter()
    groups = play_all(cfg, scen, entries, pairings, record_states, progress, backend, record)
    P, E = len(pairings), scen.E
    fields = {"outcome": torch.long, "t_end": scen.params["t_max"].dtype, "steps": torch.long,
              "clear_p": scen.params["t_max"].dtype, "clear_e": scen.params["t_max"].dtype,
              "risk": scen.params["t_max"].dtype, "gap_end": scen.params["t_max"].dtype}
    data = {k: torch.zeros(P, E, dtype=dt) for k, dt in fields.items()}
    lat_b: dict[str, dict[str, Latency]] = {"pursuer": {}, "evader": {}}
    add_b: dict[str, dict[str, Latency]] = {"pursuer": {}, "evader": {}}
    for g in groups:
        for j, pi in enumerate(g.pairings):
            fin = g.final[j * E:(j + 1) * E]
            data["outcome"][pi], data["t_end"][pi], data["steps"][pi] = fin["outcome"], fin["t"], fin["step"]
            data["clear_p"][pi], data["clear_e"][pi] = fin["clear_p"], fin["clear_e"]
            data["gap_end"][pi] = torch.linalg.vector_norm(fin["x_p"] - fin["x_e"], dim=-1).to(data["gap_end"].dtype)
            data["risk"][pi] = g.risk[j * E:(j + 1) * E]
            for k, v in g.extra.items():  # the shield's per-episode values
                if k not in data:
                    data[k] = torch.zeros(P, E, dtype=v.dtype)
                data[k][pi] = v[j * E:(j + 1) * E]
        for player, by_label in g.latency.items():
            for label, lat in by_label.items():
                lat_b[player].setdefault(label, Latency()).extend(lat)
        for player, by_label in g.shield_added.items():
            for label, lat in by_label.items():
                add_b[player].setdefault(label, Latency()).extend(lat)
    lat_1: dict[str, dict[str, Latency]] = {"pursuer": {}, "evader": {}}
    add_1: dict[str, dict[str, Latency]] = {"pursuer": {}, "evader": {}}
    if cfg.latency.decisions > 0:
        for player in PLAYERS:
            for name in lat_b[player]:
                entry = entries[player][name.split(" + ")[0]]
                strat = entry.make(cfg)
                lat_1[player][name] = batch1_latency(cfg, scen, entry, strat)
                if name in add_b[player]:
                    add_1[player][name] = strat.added
    return Played(TensorDict(data, batch_size=[P, E]), lat_b, lat_1, groups, time.perf_counter() - t0,
                  shield_added_batched=add_b, shield_added_batch1=add_1)
