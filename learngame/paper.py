"""The paper's eight simulations (Sec. 5, Figs. DOC_colli ... Desensi_Decept_LM): case table and runner.

Each case names its config under ``configs/paper/``, the outcome the paper states for it and the snapshot
times of its figure caption. :func:`run_case` plays one case under the shared referee and measures what
the reproduction table reports; :func:`run_cases` runs a list of cases one after another into a
:class:`learngame.runs.RunDir` (table, JSON metrics, snapshot figures).

Outcomes (``paper_outcome`` and ``outcome``) use the referee's names everywhere, as ``simulate`` does
(:data:`learngame.game.events.EVENTS`): ``capture``, ``pursuer_collision``, ``evader_collision``,
``timeout``. The paper's own wording maps onto them in one place, :data:`PAPER_WORDING`: "collides with the
obstacle" is ``pursuer_collision`` (the pursuer strictly inside the TRUE obstacle first), "stuck in a local
minimum" is ``timeout`` (``t_max`` reached with neither a capture nor a collision). As a diagnostic of
being stuck we also report the pursuer's net displacement over the last ``STALL_WINDOW`` seconds relative
to the distance he could have covered (``stall_ratio``; about 1 for a straight chase, near 0 when he
circles or dithers in place).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from learngame.config import ConfigError, GameConfig, load_game_config
from learngame.game.dynamics import nominal_obstacle
from learngame.game.events import EVENTS, Outcome
from learngame.resources import data_dir
from learngame.scenario import dtype_of, scenario_params
from learngame.simulate import simulate, summarize
from learngame.strategies.base import Strategy
from learngame.strategies.registry import make_strategy

CONFIG_DIR = data_dir("configs") / "paper"
"""Where the eight case files live (``configs/paper`` at the repository root, or in the installed package)."""

OUTCOMES = EVENTS
"""The outcome vocabulary of the table, the JSON and the figures: the referee's names."""
PAPER_WORDING = {
    "capture": "captures the evader",
    "pursuer_collision": "collides with the obstacle",
    "evader_collision": "the evader collides (never stated in the paper)",
    "timeout": "stuck in a local minimum",
}
"""How the paper words each referee outcome (Sec. 5 captions); the only place the two vocabularies meet."""
STALL_WINDOW = 2.0
"""Seconds at the end of a game over which :attr:`CaseResult.stall_ratio` is measured."""


@dataclass(frozen=True)
class PaperCase:
    """One figure of Sec. 5: its config file, the outcome the paper states and the caption's times."""

    name: str
    """Figure label in the paper, e.g. ``Desensi_NoDecept_2``."""
    config: str
    """File name under :data:`CONFIG_DIR`."""
    paper_outcome: str
    """The outcome the caption states, in the referee's names (see :data:`PAPER_WORDING`)."""
    times: tuple[float, ...]
    """Snapshot times of the figure's sub-panels (empty: the figure shows the end of the game)."""
    games: str
    """Which games the players solve, as :func:`learngame.plots.game_label` names the case's config."""

    @property
    def path(self) -> Path:
        return CONFIG_DIR / self.config


CASES: tuple[PaperCase, ...] = (
    PaperCase("DOC_colli", "DOC_colli.yaml", "pursuer_collision", (), "P_o vs E_o"),
    PaperCase("Desensi_NoDecept_1", "Desensi_NoDecept_1.yaml", "capture", (0.4, 2.8, 5.7), "P_r (Q=1, rho_2) vs E_o"),
    PaperCase("Desensi_NoDecept_2", "Desensi_NoDecept_2.yaml", "capture", (1.0, 3.0, 5.6), "P_r (Q=1, rho_1) vs E_o"),
    PaperCase("Desensi_NoDecept_3", "Desensi_NoDecept_3.yaml", "capture", (2.4, 3.2, 6.4), "P_r (Q=1, rho_1) vs E_o"),
    PaperCase("Desensi_heading", "Desensi_heading.yaml", "capture", (1.2, 2.3, 10.0), "P_r (Q=2.5, heading) vs E_o"),
    PaperCase("Decept_colli", "Decept_colli.yaml", "pursuer_collision", (0.6, 1.7, 2.6), "P_o vs E_d"),
    PaperCase("Desensi_Decept", "Desensi_Decept.yaml", "capture", (1.3, 3.8, 8.4), "P_r (Q=0.5, rho_1, rho_2) vs E_d"),
    PaperCase("Desensi_Decept_LM", "Desensi_Decept_LM.yaml", "timeout", (1.2, 2.3, 10.0), "P_r (Q=0.5, rho_2) vs E_d"),
)
CASE_NAMES = tuple(c.name for c in CASES)


def get_case(name: str) -> PaperCase:
    for c in CASES:
        if c.name == name:
            return c
    raise ConfigError(f"--cases: unknown case {name!r}; choose from {', '.join(CASE_NAMES)}")


def select_cases(spec: str | Sequence[str] | None) -> list[PaperCase]:
    """Cases from a comma-separated list (``None`` or empty: all eight, in the paper's order)."""
    if not spec:
        return list(CASES)
    names = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else list(spec)
    return [get_case(n) for n in names if n]


def load_case_config(case: PaperCase, overrides: Sequence[str] = (), mode: str | None = None) -> GameConfig:
    """The case's :class:`GameConfig` (with ``inherit`` resolved), ``key=value`` overrides and referee mode."""
    ov = list(overrides)
    if mode is not None:
        ov.append(f"scenario.event_mode={mode}")
    return load_game_config(case.path, ov)


def classify(code: int) -> str:
    """Referee outcome code -> its name (``running`` for a game still going)."""
    code = int(Outcome(int(code)))
    return EVENTS[code - 1] if code > 0 else "running"


class Instrumented(Strategy):
    """Wraps a strategy to time each decision and collect the expert's per-decision diagnostics.

    After every ``act`` it reads ``inner.last_stats`` when the strategy exposes it (a mapping of
    per-instance tensors or numbers, e.g. Gauss-Seidel sweeps, convergence, constraint violation).
    """

    def __init__(self, inner: Strategy, device: str | torch.device = "cpu") -> None:
        self.inner = inner
        self.player = inner.player  # type: ignore[misc]  # per-instance, mirrors the wrapped strategy
        self._cuda = torch.device(device).type == "cuda"
        self.wall: list[float] = []
        self.stats: list[dict[str, Any]] = []

    def reset(self, info: TensorDict, mask: torch.Tensor | None = None) -> None:
        self.inner.reset(info, mask)

    def act(self, info: TensorDict) -> TensorDict:
        return self.act_rows(info, None)

    def act_rows(self, info: TensorDict, rows: torch.Tensor | None) -> TensorDict:
        if self._cuda:
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        out = self.inner.act_rows(info, rows)
        if self._cuda:
            torch.cuda.synchronize()
        self.wall.append(time.perf_counter() - t0)
        st = getattr(self.inner, "last_stats", None)
        if st is not None:
            self.stats.append({k: _plain(v) for k, v in dict(st).items()})
        return out

    def stat_values(self, key: str) -> list[float]:
        """All recorded values of diagnostic ``key`` (instance 0 of each decision)."""
        vals = []
        for s in self.stats:
            if key in s and s[key] is not None:
                v = s[key]
                vals.append(float(v[0] if isinstance(v, list) else v))
        return vals


def _plain(v: Any) -> Any:
    if isinstance(v, torch.Tensor):
        v = v.detach().cpu()
        return v.item() if v.numel() == 1 else v.reshape(-1).tolist()
    return v


SWEEP_KEYS = ("sweeps", "iterations", "gs_sweeps", "n_sweeps")
CONVERGED_KEYS = ("converged",)
VIOLATION_KEYS = ("violation", "max_violation", "constraint_violation")


def _first_key(inst: Instrumented, keys: Sequence[str]) -> list[float]:
    for k in keys:
        vals = inst.stat_values(k)
        if vals:
            return vals
    return []


@dataclass
class CaseResult:
    """What one case produced: the reproduction table's row plus the trajectory for figures."""

    case: PaperCase
    outcome: str
    t_end: float
    min_clearance_pursuer: float
    min_clearance_evader: float
    final_distance: float
    stall_ratio: float
    decisions: int
    sweeps_pursuer: list[float]
    sweeps_evader: list[float]
    converged_pursuer: list[float]
    converged_evader: list[float]
    violation_pursuer: list[float]
    violation_evader: list[float]
    wall_pursuer: list[float]
    wall_evader: list[float]
    mode: str
    overrides: list[str]
    config: GameConfig
    traj: TensorDict = field(repr=False)
    params: TensorDict = field(repr=False)
    figure: Path | None = None
    games: str = ""
    """The games as played (overrides such as ``scenario.Q=5`` included); ``case.games`` is the paper's."""

    @property
    def match(self) -> bool:
        return self.outcome == self.case.paper_outcome

    def row(self) -> dict[str, Any]:
        """Flat JSON-able metrics (no trajectory)."""

        def mean(x: list[float]) -> float | None:
            return sum(x) / len(x) if x else None

        def median(x: list[float]) -> float | None:  # robust to one-time costs (the experts' kernel load)
            return sorted(x)[len(x) // 2] if x else None

        return {
            "case": self.case.name,
            "games": self.games or self.case.games,
            "paper_games": self.case.games,
            "paper_outcome": self.case.paper_outcome,
            "outcome": self.outcome,
            "match": self.match,
            "t_end": self.t_end,
            "min_clearance_pursuer": self.min_clearance_pursuer,
            "min_clearance_evader": self.min_clearance_evader,
            "final_distance": self.final_distance,
            "stall_ratio": self.stall_ratio,
            "decisions": self.decisions,
            "sweeps_pursuer_mean": mean(self.sweeps_pursuer),
            "sweeps_pursuer_max": max(self.sweeps_pursuer) if self.sweeps_pursuer else None,
            "sweeps_evader_mean": mean(self.sweeps_evader),
            "sweeps_evader_max": max(self.sweeps_evader) if self.sweeps_evader else None,
            "converged_pursuer": mean(self.converged_pursuer),
            "converged_evader": mean(self.converged_evader),
            "violation_pursuer_max": max(self.violation_pursuer) if self.violation_pursuer else None,
            "violation_evader_max": max(self.violation_evader) if self.violation_evader else None,
            "wall_ms_pursuer_mean": 1e3 * mean(self.wall_pursuer) if self.wall_pursuer else None,
            "wall_ms_evader_mean": 1e3 * mean(self.wall_evader) if self.wall_evader else None,
            "wall_ms_pursuer_median": 1e3 * median(self.wall_pursuer) if self.wall_pursuer else None,
            "wall_ms_evader_median": 1e3 * median(self.wall_evader) if self.wall_evader else None,
            "mode": self.mode,
            "overrides": list(self.overrides),
            "figure": str(self.figure) if self.figure is not None else None,
        }


def _stall_ratio(traj: TensorDict, u_c: float, dt: float) -> float:
    """Net pursuer displacement over the last STALL_WINDOW s / (u_c * window); nan for shorter games."""
    steps = int(traj[0, -1]["step"])
    k = int(round(STALL_WINDOW / dt))
    if steps < k or k <= 0:
        return float("nan")
    x = traj[0]["x_p"]
    disp = float(torch.linalg.vector_norm(x[steps] - x[steps - k]))
    return disp / (u_c * k * dt)


def run_case(
    case: PaperCase,
    overrides: Sequence[str] = (),
    mode: str | None = None,
    device: str | None = None,
    progress: bool = False,
    wrap_pursuer: Callable[[Strategy], Strategy] | None = None,
) -> CaseResult:
    """Play one case (batch of one) with the strategies of its config and measure the table's row.

    ``wrap_pursuer`` (experiments only) wraps the pursuer's strategy before it is instrumented.
    """
    cfg = load_case_config(case, overrides, mode)
    dev = device or cfg.device
    dtype = dtype_of(cfg.dtype)
    torch.manual_seed(cfg.seed)
    params = scenario_params(cfg.scenario, 1, dev, dtype)
    inner = make_strategy("pursuer", cfg.pursuer.strategy, cfg.pursuer.settings, cfg.scenario, device=dev)
    pursuer = Instrumented(wrap_pursuer(inner) if wrap_pursuer is not None else inner, dev)
    evader = Instrumented(make_strategy("evader", cfg.evader.strategy, cfg.evader.settings, cfg.scenario, device=dev), dev)
    traj = simulate(params, pursuer, evader, cfg.scenario.event_mode, record_lookahead=True, progress=progress)
    row = summarize(traj)[0]
    final = traj[0, -1]
    return CaseResult(
        case=case,
        outcome=classify(int(final["outcome"])),
        t_end=row["t_end"],
        min_clearance_pursuer=row["min_clearance_pursuer"],
        min_clearance_evader=row["min_clearance_evader"],
        final_distance=float(torch.linalg.vector_norm(final["x_p"] - final["x_e"])),
        stall_ratio=_stall_ratio(traj, cfg.scenario.u_c, cfg.scenario.dt),
        decisions=len(pursuer.wall),
        sweeps_pursuer=_first_key(pursuer, SWEEP_KEYS),
        sweeps_evader=_first_key(evader, SWEEP_KEYS),
        converged_pursuer=_first_key(pursuer, CONVERGED_KEYS),
        converged_evader=_first_key(evader, CONVERGED_KEYS),
        violation_pursuer=_first_key(pursuer, VIOLATION_KEYS),
        violation_evader=_first_key(evader, VIOLATION_KEYS),
        wall_pursuer=pursuer.wall,
        wall_evader=evader.wall,
        mode=cfg.scenario.event_mode,
        overrides=list(overrides),
        config=cfg,
        traj=traj,
        params=params,
        games=played_games(cfg, params),
    )


def played_games(cfg: GameConfig, params: TensorDict | None = None) -> str:
    """The games a case's config makes the players solve, e.g. ``P_r (Q=5, rho_2) vs E_o`` after ``scenario.Q=5``."""
    from learngame.plots import game_label

    if params is None:
        params = scenario_params(cfg.scenario, 1)
    return game_label(cfg.pursuer.strategy, cfg.evader.strategy, params, 0)


def snapshot_times(case: PaperCase, t_end: float, dt: float) -> list[float]:
    """The caption's times, clipped to the end of our game; when the caption has none (Fig. DOC_colli
    shows the end of the game), the last decision (with its look-ahead) and the end."""
    times = [min(t, t_end) for t in case.times] or [max(t_end - dt, 0.0), t_end]
    out: list[float] = []
    for t in times:
        if not out or abs(t - out[-1]) > 1e-9:
            out.append(t)
    return out


def plot_case(result: CaseResult, path: str | Path) -> Path:
    """Snapshot figure of a case at its caption times (via :func:`learngame.plots.plot_snapshots`).

    The title names the games as played (overrides included), the paper's outcome and ours.
    """
    from learngame.plots import game_label, plot_snapshots

    cfg = result.config
    times = snapshot_times(result.case, result.t_end, cfg.scenario.dt)
    clipped = [t for t in result.case.times if t > result.t_end + 1e-9]
    games = game_label(cfg.pursuer.strategy, cfg.evader.strategy, result.params, 0, tex=True)
    title = (f"Fig. {result.case.name}: {games}\npaper: {result.case.paper_outcome}; "
             f"ours: {result.outcome} at t = {result.t_end:.2f} s")
    if clipped:
        title += f" (caption t = {', '.join(f'{t:g}' for t in clipped)} s after our end)"
    plot_snapshots(result.traj, result.params, 0, times, path, title=title, relevance=cfg.scenario.relevance)
    result.figure = Path(path)
    return Path(path)


# ------------------------------------------------------------------------------------------------
# Variants (the experiments behind docs/paper_reproduction.md)
# ------------------------------------------------------------------------------------------------


class HorizonRelativeTime(Strategy):
    """Experiment: the pursuer's sensitivity ``S_g = 2 t (x_p - x_w)`` (eq. pe_Sg) with ``t`` counted from the
    current decision instead of from ``t = 0``.

    The wrapped pursuer is handed ``t' = 1e-9`` and ``x_w0' = x_w0 + rho_bar (t - t')``, so his nominal
    obstacle along the horizon is unchanged and only the time factor of the sensitivity differs.
    """

    player = "pursuer"

    def __init__(self, inner: Strategy) -> None:
        self.inner = inner

    @property
    def last_stats(self) -> Any:
        return getattr(self.inner, "last_stats", None)

    def reset(self, info: TensorDict, mask: torch.Tensor | None = None) -> None:
        self.inner.reset(info, mask)

    def act(self, info: TensorDict) -> TensorDict:
        return self.act_rows(info, None)

    def act_rows(self, info: TensorDict, rows: torch.Tensor | None) -> TensorDict:
        t0 = 1e-9
        x = info.clone()
        x["x_w0"] = nominal_obstacle(info["x_w0"], info["rho_bar"], info["t"] - t0)
        x["t"] = torch.full_like(info["t"], t0)
        return self.inner.act_rows(x, rows)


@dataclass(frozen=True)
class Variant:
    """One experiment on a case: config overrides and/or the horizon-relative sensitivity time."""

    label: str
    case: str
    overrides: tuple[str, ...] = ()
    relative_time: bool = False
    question: str = ""


VARIANTS: tuple[Variant, ...] = (
    Variant("nd1_long", "Desensi_NoDecept_1", ("scenario.t_max=20",), False, "captures later?"),
    Variant("nd1_Q0.1", "Desensi_NoDecept_1", ("scenario.Q=0.1",), False, "weaker risk"),
    Variant("nd1_Q0.3", "Desensi_NoDecept_1", ("scenario.Q=0.3", "scenario.t_max=15"), False, "weaker risk"),
    Variant("nd1_rel", "Desensi_NoDecept_1", ("scenario.t_max=15",), True, "sensitivity time from the decision"),
    Variant("nd1_N20", "Desensi_NoDecept_1", ("pursuer.settings.N=20", "evader.settings.N=20"), False, "longer horizon"),
    Variant("nd2_long", "Desensi_NoDecept_2", ("scenario.t_max=20",), False, "captures later?"),
    Variant("nd2_rel", "Desensi_NoDecept_2", (), True, "sensitivity time from the decision"),
    Variant("nd3_rel", "Desensi_NoDecept_3", (), True, "sensitivity time from the decision"),
    Variant("nd3_N10", "Desensi_NoDecept_3", ("pursuer.settings.N=10", "evader.settings.N=10"), False, "longer horizon"),
    Variant("nd3_Q10", "Desensi_NoDecept_3", ("scenario.Q=10",), False, "stronger risk"),
    Variant("nd3_truth", "Desensi_NoDecept_3", ("scenario.rho_bar=[1.4,0]",), False, "pursuer told the true rho"),
    Variant("nd3_truth_Q0", "Desensi_NoDecept_3", ("scenario.rho_bar=[1.4,0]", "scenario.Q=0"), False,
            "true rho, no risk"),
    Variant("dd_margin", "Desensi_Decept", ("evader.settings.margin=0.000001", "scenario.t_max=20"), False,
            "evader keeps 1e-6 clearance"),
    Variant("dd_N20", "Desensi_Decept", ("pursuer.settings.N=20",), False, "longer pursuer horizon"),
    Variant("dd_margin_rel", "Desensi_Decept", ("evader.settings.margin=0.000001", "scenario.t_max=20"), True,
            "and sensitivity time from the decision"),
    Variant("lm_alt", "Desensi_Decept_LM", ("scenario.x_e0=[3,0]", "scenario.x_w0=[2,1.15]"), False,
            "other reading: NoDecept_1 positions"),
    Variant("lm_long", "Desensi_Decept_LM", ("scenario.t_max=20",), False, "still stuck at 20 s?"),
)
VARIANT_LABELS = tuple(v.label for v in VARIANTS)


def select_variants(spec: str | None) -> list[Variant]:
    """Variants from a comma-separated list of labels (``all``: every one)."""
    if not spec or spec == "all":
        return list(VARIANTS)
    by = {v.label: v for v in VARIANTS}
    out = []
    for name in (s.strip() for s in spec.split(",")):
        if name not in by:
            raise ConfigError(f"--variants: unknown variant {name!r}; choose from all, {', '.join(VARIANT_LABELS)}")
        out.append(by[name])
    return out


def run_variant(v: Variant, mode: str | None = None, device: str | None = None, progress: bool = False) -> CaseResult:
    return run_case(get_case(v.case), v.overrides, mode, device, progress,
                    wrap_pursuer=HorizonRelativeTime if v.relative_time else None)


def variant_table(pairs: Sequence[tuple[Variant, CaseResult]]) -> str:
    """Markdown table of variant runs."""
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
            f"| {_fmt(r.min_clearance_pursuer, '.3f')} | {_fmt(r.min_clearance_evader, '.3g')} "
            f"| {_fmt(r.final_distance, '.2f')} | {_fmt(r.stall_ratio, '.2f')} |"
        )
    return head + "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------
# Table
# ------------------------------------------------------------------------------------------------


def _fmt(x: float | None, spec: str = ".2f") -> str:
    if x is None or isinstance(x, str) or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return format(x, spec)


def _mean_max(mean: float | None, mx: float | None) -> str:
    if mean is None or mx is None:
        return "–"
    return f"{mean:.1f} / {mx:g}"


def markdown_table(rows: Sequence[CaseResult | dict[str, Any]]) -> str:
    """The reproduction table (one row per case) as GitHub markdown, from results or their :meth:`row` dicts."""
    head = (
        "| case | games | paper | ours | match | event time [s] | min clearance P | min clearance E "
        "| sweeps P mean/max | sweeps E mean/max | median ms/decision P | median ms/decision E |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    rows = [r.row() if isinstance(r, CaseResult) else r for r in rows]
    order = {n: i for i, n in enumerate(CASE_NAMES)}
    for r in sorted(rows, key=lambda r: order.get(r["case"], len(order))):
        games = r["games"]
        if r.get("paper_games") and r["paper_games"] != games:  # an override changed the games (e.g. scenario.Q)
            games = f"{games} (paper: {r['paper_games']})"
        lines.append(
            f"| {r['case']} | {games} | {r['paper_outcome']} | {r['outcome']} | {'yes' if r['match'] else '**no**'} "
            f"| {r['t_end']:.2f} | {_fmt(r['min_clearance_pursuer'], '.3f')} | {_fmt(r['min_clearance_evader'], '.3f')} "
            f"| {_mean_max(r['sweeps_pursuer_mean'], r['sweeps_pursuer_max'])} "
            f"| {_mean_max(r['sweeps_evader_mean'], r['sweeps_evader_max'])} "
            f"| {_fmt(r.get('wall_ms_pursuer_median'), '.1f')} | {_fmt(r.get('wall_ms_evader_median'), '.1f')} |"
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
    import yaml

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


def doc_markers(tag: str = "main") -> tuple[str, str]:
    """HTML comments delimiting the generated block ``tag`` in a markdown file."""
    from learngame.fsutil import doc_markers as markers

    return markers("reproduce-paper", tag)


def update_doc(path: str | Path, block: str, tag: str = "main") -> Path:
    """Replace the text between the ``tag`` markers in ``path`` by ``block``; a new file gets just the block.

    An existing file without the markers is refused (``ValueError``), never appended to or rewritten
    (:func:`learngame.fsutil.write_marked_block`)."""
    from learngame.fsutil import write_marked_block

    return write_marked_block(path, *doc_markers(tag), block)


def update_doc_blocks(path: str | Path, blocks: dict[str, str]) -> Path:
    """:func:`update_doc` for several tags at once; a new file gets every block, in this order."""
    from learngame.fsutil import write_text_atomic

    path = Path(path)
    why = doc_problem(path, list(blocks))
    if why is not None:
        raise ValueError(f"--doc: {why}")
    if not path.exists():
        text = "\n\n".join(f"{b}\n{block.rstrip()}\n{e}" for b, e, block in
                           ((*doc_markers(t), blk) for t, blk in blocks.items()))
        return write_text_atomic(path, text + "\n")
    for tag, block in blocks.items():
        update_doc(path, block, tag)
    return path


def doc_problem(path: str | Path, tags: Sequence[str]) -> str | None:
    """Why ``--doc path`` would be refused for these tags (checked before any case runs)."""
    from learngame.fsutil import marked_block_problem

    for tag in tags:
        why = marked_block_problem(path, *doc_markers(tag))
        if why is not None:
            return why
    return None


def run_cases(
    cases: Sequence[PaperCase],
    run_dir: Any,
    overrides: Sequence[str] = (),
    mode: str | None = None,
    device: str | None = None,
    figures: bool = True,
    progress: bool = False,
    log: Any = None,
) -> list[CaseResult]:
    """Run ``cases`` one at a time into ``run_dir`` (a :class:`learngame.runs.RunDir`).

    Writes ``configs/<case>.yaml`` (resolved), ``figures/<case>.png``, ``table.md`` and
    ``metrics.{csv,json}``; returns the results in order.
    """
    results = []
    for i, case in enumerate(cases, 1):
        t0 = time.perf_counter()
        if log is not None:
            games = played_games(load_case_config(case, overrides, mode))
            also = f"; the paper's: {case.games}" if games != case.games else ""
            log(f"[{i}/{len(cases)}] {case.name} ({games}{also}; paper's outcome: {case.paper_outcome}) ...")
        res = run_case(case, overrides, mode, device, progress)
        run_dir.write_config(res.config, f"configs/{case.name}.yaml")
        if figures:
            plot_case(res, run_dir.path(f"figures/{case.name}.png"))
        results.append(res)
        # written after every case, so a long run leaves its finished rows behind
        run_dir.write_metrics([r.row() for r in results])
        run_dir.path("table.md").write_text(markdown_table(results))
        if log is not None:
            log(
                f"{case.name}: paper {case.paper_outcome}, ours {res.outcome} at t = {res.t_end:.2f} s "
                f"({len(res.wall_pursuer)} decisions, {time.perf_counter() - t0:.1f} s)"
            )
    run_dir.write_metrics([r.row() for r in results])
    run_dir.path("table.md").write_text(markdown_table(results))
    return results
