"""``learngame simulate``: play one episode (or a batch) and write trajectory, outcome and figures.

With ``--episodes N`` the batch holds N scenarios sampled from the config's ``distribution`` block
(seeded by ``--seed``/``seed``) or, without one, the config's scenario repeated N times. Figures are
drawn for one episode (``--figure-episode``, default 0; the figure's title says which).

One JSON layout for every N: ``outcome.json`` in the run directory, and with ``--json`` the same object as
one line on stdout (the run directory is reported on stderr then)::

    {"n": N, "games": "P_r (Q=1, rho_2) vs E_o", "pursuer": SPEC, "evader": SPEC,
     "episodes": [{"outcome", "t_end", "min_clearance_pursuer", "min_clearance_evader", "steps"}, ...],
     "summary": {"n", "counts": {outcome: k}, "rates": {outcome: {"k", "rate", "ci95": [lo, hi]}},
                 "interval", "mean_t_end", "min_clearance_pursuer", "min_clearance_evader"},
     "figures": {"episode": K, "files": [...]}, "config": {...resolved config...}}

Outcomes are the referee's names (``learngame.game.events.EVENTS``). Rates carry 95% Wilson score
intervals (:func:`learngame.evaluation.stats.rate`) when the episodes are independent draws of a
distribution; N copies of one scenario are one deterministic game: ``"ci95": null`` and
``"interval": "deterministic: N copies of one game"``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="GameConfig YAML (default: the built-in defaults, Fig. DOC_colli)")
    p.add_argument("--pursuer", metavar="SPEC", help="pursuer strategy: pure_pursuit, rhc, checkpoint:PATH ...")
    p.add_argument("--evader", metavar="SPEC", help="evader strategy: flee, rhc, deceptive, checkpoint:PATH ...")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                   help="override a config value, e.g. --set scenario.Q=1 (repeatable)")
    from learngame.infra.runs import add_output_arguments

    add_output_arguments(p, default="runs/<--name>-<timestamp>")
    p.add_argument("--name", default="simulate", help="run name for the default run directory")
    p.add_argument("--json", action="store_true", help="print the outcome as one JSON object on stdout")
    p.add_argument("--episodes", type=int, default=1, metavar="N", help="number of episodes played as one batch")
    p.add_argument("--seed", type=int, metavar="S", help="seed (overrides the config's)")
    p.add_argument("--mode", choices=("discrete", "continuous"), help="referee event mode (overrides scenario.event_mode)")
    p.add_argument("--device", metavar="D", help="torch device, e.g. cpu or cuda (overrides the config's)")
    p.add_argument("--gif", action="store_true", help="also write episode.gif")
    p.add_argument("--snapshots", metavar="T1,T2,...",
                   help="times of the snapshot panels (default: three times spread over the episode)")
    p.add_argument("--no-figures", action="store_true", help="write no figures")
    p.add_argument("--figure-episode", type=int, default=0, metavar="K",
                   help="episode of the batch drawn in the figures (default 0)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="tqdm progress on stderr (default: on a terminal, shown once a run lasts > 0.5 s)")


def parse_times(text: str | None) -> list[float] | None:
    """``"0.4,2.8,5.7"`` -> ``[0.4, 2.8, 5.7]``; raises ValueError naming ``--snapshots``."""
    if text is None:
        return None
    try:
        times = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"--snapshots: expected comma-separated times, got {text!r}") from None
    if not times or any(t != t or t < 0 for t in times):
        raise ValueError(f"--snapshots: expected comma-separated times >= 0, got {text!r}")
    return times


def default_snapshot_times(t_end: float) -> list[float]:
    """Three panels like the paper's figures: early, middle, end."""
    return [round(0.15 * t_end, 6), round(0.5 * t_end, 6), t_end]


INTERVAL = ("95% Wilson score interval (learngame.evaluation.stats.rate; the N episodes are independent draws of the "
            "config's distribution)")
COPIES = "deterministic: {n} copies of one game"


def aggregate(rows: list[dict[str, Any]], independent: bool) -> dict[str, Any]:
    """Batch summary: outcome counts, rates, mean end time, worst clearances (``learngame.evaluation``).

    Intervals only where the episodes are independent draws (``independent``: sampled from a distribution).
    Copies of one scenario are one game played N times by deterministic strategies: the rates carry no
    interval (``ci95: null``) and ``interval`` says so (``deterministic: N copies of one game``, or that the
    copies differ).
    """
    import numpy as np

    from learngame.evaluation.stats import rate
    from learngame.game.events import Outcome, outcome_counts

    n = len(rows)
    codes = np.array([Outcome.code_of(r["outcome"]) for r in rows])
    counts = outcome_counts(codes)
    if independent:
        rates = {}
        for o in Outcome.events():
            r = rate(codes == int(o))
            rates[o.name] = {"k": r["k"], "rate": r["rate"], "ci95": [r["lo"], r["hi"]]}
        interval = INTERVAL
    else:
        rates = {name: {"k": k, "rate": k / n, "ci95": None} for name, k in counts.items()}
        keys = ("outcome", "t_end", "steps")
        same = all(tuple(r[k] for k in keys) == tuple(rows[0][k] for k in keys) for r in rows)
        interval = ("deterministic: one game" if n == 1 else COPIES.format(n=n)) if same else (
            f"{n} runs of one scenario whose outcomes differ (not independent draws of scenarios): no interval")
    return {
        "n": n,
        "counts": counts,
        "rates": rates,
        "interval": interval,
        "mean_t_end": sum(r["t_end"] for r in rows) / n,
        "min_clearance_pursuer": min(r["min_clearance_pursuer"] for r in rows),
        "min_clearance_evader": min(r["min_clearance_evader"] for r in rows),
    }


def _fmt_rate(name: str, r: dict[str, Any]) -> str:
    if r["ci95"] is None:
        return f"{name} {r['k']} ({100 * r['rate']:.0f}%)"
    lo, hi = r["ci95"]
    return f"{name} {r['k']} ({100 * r['rate']:.0f}%, 95% CI {100 * lo:.0f}-{100 * hi:.0f}%)"


def run(args: argparse.Namespace) -> int:
    from learngame.game.config import load_game_config
    from learngame.infra.config import ConfigError, override_subtree, quote, to_dict

    if args.episodes < 1:
        raise ValueError(f"--episodes: must be >= 1, got {args.episodes}")
    if not 0 <= args.figure_episode < args.episodes:
        raise ValueError(f"--figure-episode: must be in [0, {args.episodes - 1}], got {args.figure_episode}")
    snapshot_times = parse_times(args.snapshots)
    overrides = list(args.overrides)
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    if args.mode is not None:
        overrides.append(f"scenario.event_mode={args.mode}")
    if args.device is not None:
        overrides.append(f"device={json.dumps(args.device)}")
    cfg = load_game_config(args.config, overrides)  # config errors answer before torch is imported
    # A strategy named on the command line keeps the config file's settings only if it is the same
    # strategy; settings given with --set <player>.settings.* always go to it (validated by make_strategy).
    for spec, name, player in ((args.pursuer, "pursuer", cfg.pursuer), (args.evader, "evader", cfg.evader)):
        if spec is not None and spec != player.strategy:
            given = override_subtree(overrides, f"{name}.settings")
            if given is not None and not isinstance(given, dict):
                raise ConfigError(f"{name}.settings: expected a mapping, got {quote(given)}")
            player.strategy, player.settings = spec, dict(given or {})

    from learngame.infra.runs import claim_from_args
    from learngame.limits import check_simulate

    check_simulate(cfg, args.episodes)  # memory and time before any work (one line naming the key)
    out = claim_from_args(args, "simulate")  # another run in --out: refused now unless --overwrite

    import torch

    from learngame.game.scenario import dtype_of, sample_params, scenario_params
    from learngame.infra.config import check_device
    from learngame.infra.runs import RunDir, save_trajectory, seed_everything
    from learngame.plotting.scene import game_label
    from learngame.simulate import simulate, summarize
    from learngame.strategies.registry import make_strategy

    device = torch.device(check_device(cfg.device, "device"))
    dtype = dtype_of(cfg.dtype)

    pursuer = make_strategy("pursuer", cfg.pursuer.strategy, cfg.pursuer.settings, cfg.scenario, cfg.device)
    evader = make_strategy("evader", cfg.evader.strategy, cfg.evader.settings, cfg.scenario, cfg.device)
    gen = seed_everything(cfg.seed)
    N = args.episodes
    if cfg.distribution is not None:
        params = sample_params(cfg.distribution, cfg.scenario, N, gen, device, dtype)
    else:
        params = scenario_params(cfg.scenario, N, device, dtype)

    from learngame.infra.progress import resolve_progress

    progress = resolve_progress(args.progress)  # the bar itself appears only once the run lasts > 0.5 s
    traj = simulate(params, pursuer, evader, mode=cfg.scenario.event_mode, record_lookahead=True, progress=progress)
    rows = summarize(traj)

    run_dir = RunDir(args.name, out=out, config=cfg, seed=cfg.seed, device=str(device))
    save_trajectory(run_dir.path("trajectory.pt"), traj, params)
    summary = aggregate(rows, independent=cfg.distribution is not None)
    k = args.figure_episode
    games = game_label(cfg.pursuer.strategy, cfg.evader.strategy, params, k)
    figures = []
    if not args.no_figures:
        from learngame.plotting.scene import episode_gif, plot_episode, plot_snapshots

        t_end = rows[k]["t_end"]
        times = snapshot_times or default_snapshot_times(t_end)
        label = game_label(cfg.pursuer.strategy, cfg.evader.strategy, params, k, tex=True)
        label += f": {rows[k]['outcome']} at t = {t_end:.2f} s"
        if N > 1:
            label += f" (episode {k} of {N})"
        kw = dict(title=label, relevance=cfg.scenario.relevance)
        figures.append(plot_snapshots(traj, params, k, times, run_dir.path("snapshots.png"), **kw))
        figures.append(plot_episode(traj, params, k, run_dir.path("episode.png"), **kw))
        if args.gif:
            figures.append(episode_gif(traj, params, k, run_dir.path("episode.gif"), **kw))
    outcome = {
        "n": N, "games": games, "pursuer": cfg.pursuer.strategy, "evader": cfg.evader.strategy,
        "episodes": rows, "summary": summary,
        "figures": {"episode": k, "files": [p.name for p in figures]}, "config": to_dict(cfg),
    }
    path = run_dir.write_json("outcome.json", outcome)
    run_dir.write_metrics(rows, "episodes")
    run_dir.finish(figures=[p.name for p in figures], outcome=summary["counts"])

    if args.json:
        print(json.dumps(json.loads(path.read_text())))  # exactly outcome.json, on one line
        print(f"learngame simulate: wrote {run_dir.root}", file=sys.stderr)
    else:
        print(f"{games}, {N} episode{'s' if N > 1 else ''}")
        for i, r in enumerate(rows[:10]):
            print(f"episode {i}: {r['outcome']} at t = {r['t_end']:.2f} s after {r['steps']} steps "
                  f"(min clearance pursuer {r['min_clearance_pursuer']:+.3f}, evader {r['min_clearance_evader']:+.3f})")
        if N > 10:
            print(f"... {N - 10} more episodes in {run_dir.path('episodes.csv')}")
        if N > 1:
            print("outcomes: " + "; ".join(_fmt_rate(n, r) for n, r in summary["rates"].items()))
            if summary["rates"]["capture"]["ci95"] is None:
                print(summary["interval"])
        if figures:
            print(f"figures show episode {k}: {', '.join(p.name for p in figures)}")
        print(f"wrote {run_dir.root}")
    return 0
