"""Closed loop at batch 1: per-decision wall time of the torch expert vs the numpy SLSQP peer strategy.

For each paper case (``configs/paper/*.yaml``) and each player, the episode is played twice through
:func:`learngame.simulate.simulate`: once with the player's torch expert, once with the peer strategy
(``benchmarks/peers/peer_strategy.py``: the same settings, the same decisions in numpy + SciPy), each
against the SAME opponent strategy (the case's torch expert). Only the player's own ``act_rows`` calls
are timed. Episodes alternate (torch, peer, torch, peer, ...) ``--reps`` times, one thread. Ratio =
mean peer time per decision / mean torch time per decision (> 1: torch faster) with a 95% percentile
bootstrap over decisions; the outcome each produced and the largest difference between their commands
(while both episodes run) are reported.

    python benchmarks/bench_closed_loop.py --quick
    python benchmarks/bench_closed_loop.py --reps 2 [--ipopt]
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.peers import adapter  # noqa: E402
from benchmarks.peers.peer_strategy import PeerStrategy  # noqa: E402
from benchmarks.peers.stats import fmt, rate_ci, ratio_ci  # noqa: E402
from learngame.game.config import load_game_config  # noqa: E402
from learngame.game.scenario import scenario_params  # noqa: E402
from learngame.rollout import Timed  # noqa: E402
from learngame.simulate import simulate, summarize  # noqa: E402
from learngame.strategies.base import Strategy  # noqa: E402

CASES = ("DOC_colli", "Decept_colli", "Desensi_NoDecept_2")


def play(cfg, player: str, own: Strategy):
    """One episode of the case with ``own`` playing ``player`` against the case's torch opponent."""
    other = "evader" if player == "pursuer" else "pursuer"
    spec = getattr(cfg, other)
    opp = adapter.make_expert(other, spec.strategy, spec.settings, cfg.scenario)
    timed = Timed(own)
    pair = (timed, opp) if player == "pursuer" else (opp, timed)
    params = scenario_params(cfg.scenario, 1)
    traj = simulate(params, *pair, mode=cfg.scenario.event_mode)
    lat = timed.latency
    return [t / n for t, n in zip(lat.seconds, lat.rows)], summarize(traj)[0], traj


def bench_case(case: str, player: str, reps: int, peers: dict, t_max: float | None) -> dict:
    over = [] if t_max is None else [f"scenario.t_max={t_max}"]
    cfg = load_game_config(REPO / "configs" / "paper" / f"{case}.yaml", over)
    spec = getattr(cfg, player)
    times = {"torch": []}
    outcome, trajs = {}, {}
    for r in range(reps):
        t, summ, tr = play(cfg, player, adapter.make_expert(player, spec.strategy, spec.settings, cfg.scenario))
        times["torch"] += t[1:] if r == 0 else t  # the very first call also pays one-time imports
        outcome["torch"], trajs["torch"] = summ, tr
        for name, inner in peers.items():
            own = PeerStrategy(player, spec.strategy, spec.settings, cfg.scenario, inner=inner())
            t, summ, tr = play(cfg, player, own)
            times.setdefault(name, [])
            times[name] += t[1:] if r == 0 else t
            outcome[name], trajs[name] = summ, tr
    key = "u" if player == "pursuer" else "v"
    row = {"section": "closed_loop", "case": case, "player": player, "strategy": spec.strategy, "reps": reps,
           "torch_decisions": len(times["torch"]), "torch_decisions_per_s": rate_ci(times["torch"]),
           "torch_outcome": outcome["torch"]}
    for name in peers:
        n = min(trajs["torch"].batch_size[1], trajs[name].batch_size[1]) - 1
        du = (trajs["torch"][key][0, :n] - trajs[name][key][0, :n]).abs().max()
        row.update({f"{name}_decisions": len(times[name]), f"{name}_decisions_per_s": rate_ci(times[name]),
                    f"ratio_vs_{name}": ratio_ci(times[name], times["torch"]), f"{name}_outcome": outcome[name],
                    f"{name}_max_command_diff": float(du)})
    print(json.dumps(row, default=float), flush=True)
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="*", default=list(CASES))
    ap.add_argument("--players", nargs="*", default=["pursuer", "evader"], choices=["pursuer", "evader"])
    ap.add_argument("--reps", type=int, default=2, help="interleaved episodes per strategy")
    ap.add_argument("--ipopt", action="store_true", help="also the CasADi/IPOPT peer strategy")
    ap.add_argument("--quick", action="store_true", help="short episodes (t_max = 0.6 s), one repetition")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    from benchmarks.peers.numpy_slsqp import SlsqpInner

    peers = {"numpy_slsqp": SlsqpInner}
    if args.ipopt:
        from benchmarks.peers.casadi_ipopt import IpoptInner

        peers["casadi_ipopt"] = IpoptInner
    print(json.dumps({"meta": {"torch": torch.__version__, "threads": torch.get_num_threads(), "argv": sys.argv[1:],
                               "load_avg": os.getloadavg()}}), flush=True)
    rows = [bench_case(c, p, 1 if args.quick else args.reps, peers, 0.6 if args.quick else None)
            for c in args.cases for p in args.players]
    names = list(peers)
    print("\n| case | player | torch dec/s | " + " | ".join(f"{k} dec/s | torch / {k} | outcome torch / {k}" for k in names)
          + " |")
    print("|---|---|---|" + "---|---|---|" * len(names))
    for r in rows:
        o = r["torch_outcome"]
        cells = [fmt(r["torch_decisions_per_s"])]
        for k in names:
            ok = r[f"{k}_outcome"]
            cells += [fmt(r[f"{k}_decisions_per_s"]), fmt(r[f"ratio_vs_{k}"]) + "x",
                      f"{o['outcome']} {o['t_end']:.1f}s / {ok['outcome']} {ok['t_end']:.1f}s"]
        print(f"| {r['case']} | {r['player']} ({r['strategy']}) | " + " | ".join(cells) + " |")
    print("\n(per decision at batch 1, one thread; 95% bootstrap intervals over decisions; "
          f"{np.mean([r['torch_decisions'] for r in rows]):.0f} torch decisions per row on average)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
