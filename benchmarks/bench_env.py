"""Two-player game steps per second: the batched torchrl env vs a plain Python loop over the gymnasium view.

One "game step" is one transition of one two-player game (both players move, the referee checks events).
Measured in the same run:

- ``gym.loop``: ``gymnasium.make("learngame/Pursuer-v0")`` stepped one game at a time (fixed random heading
  per episode, reset when an episode ends; the opponent is the default ``flee`` strategy, a few tensor ops);
- ``torchrl._step``: the env's raw out-of-place transition ``env._step`` (no torchrl bookkeeping);
- ``torchrl.step_and_maybe_reset``: ``EnvBase.step`` + ``step_mdp`` + batched partial auto-reset, what
  torchrl collectors run (fixed random headings, one per game);
- ``torchrl.rollout``: ``env.rollout(n, break_when_any_done=False)`` with random actions from the action
  spec, which also stacks the whole trajectory (memory-bound, so ``n * B`` is capped by
  ``--rollout-max-steps``).

All torchrl rows use the default scenario (no distribution), like the gym env. Prints one JSON row per
measurement and a markdown table with ``ratio = steps/s / gym.loop steps/s``.

Threads: ``--threads 1`` by default. On a 2-core machine shared with other jobs, two OpenMP threads
thrash (an elementwise op on ``[65536, 2]`` went from ~0.1 ms to ~18 ms); pass ``--threads 2`` on an
idle machine. The gym loop (tensors of size 2) never uses intra-op threads either way.

    python benchmarks/bench_env.py            # B = 1, 1024, 65536
    python benchmarks/bench_env.py --quick    # smaller step counts (CI smoke test)
"""

from __future__ import annotations

import argparse
import json
import math
import time

import gymnasium as gym
import numpy as np
import torch
from torchrl.envs.utils import step_mdp

import learngame  # noqa: F401  (registers the gymnasium ids)
from learngame.envs.game_env import PursuitEvasionEnv


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def bench_gym(steps: int, seed: int = 0) -> dict:
    env = gym.make("learngame/Pursuer-v0")
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    action = rng.uniform(-1, 1, 2).astype(np.float32)
    for _ in range(10):  # warm-up
        env.step(action)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            env.reset()
            action = rng.uniform(-1, 1, 2).astype(np.float32)
    dt = time.perf_counter() - t0
    return {"impl": "gym.loop", "B": 1, "iters": steps, "seconds": dt, "steps_per_s": steps / dt}


def _fixed_actions(env: PursuitEvasionEnv, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    B = env.batch_size[0]
    a_p = torch.rand(B, 2, generator=g, dtype=env.dtype).mul(2).sub(1).to(env.device)
    a_e = torch.rand(B, 2, generator=g, dtype=env.dtype).mul(2).sub(1).to(env.device)
    return a_p, a_e


def _bench_stepping(impl: str, advance, B: int, iters: int, device: torch.device, seed: int = 0) -> dict:
    """Time ``iters`` calls of ``advance(env, td) -> td`` with fixed actions (3 warm-up calls first)."""
    env = PursuitEvasionEnv(batch_size=B, seed=seed, device=device)
    a_p, a_e = _fixed_actions(env, seed)
    td = env.reset()
    with torch.no_grad():
        for n in (3, iters):
            _sync(device)
            t0 = time.perf_counter()
            for _ in range(n):
                td.set(("pursuer", "action"), a_p)
                td.set(("evader", "action"), a_e)
                td = advance(env, td)
            _sync(device)
            dt = time.perf_counter() - t0
    return {"impl": impl, "B": B, "iters": iters, "seconds": dt, "steps_per_s": B * iters / dt}


def bench_private_step(B: int, iters: int, device: torch.device, seed: int = 0) -> dict:
    return _bench_stepping("torchrl._step", lambda env, td: env._step(td), B, iters, device, seed)


def bench_step_and_maybe_reset(B: int, iters: int, device: torch.device, seed: int = 0) -> dict:
    return _bench_stepping("torchrl.step_and_maybe_reset", lambda env, td: env.step_and_maybe_reset(td)[1],
                           B, iters, device, seed)


def bench_step(B: int, iters: int, device: torch.device, seed: int = 0) -> dict:
    return _bench_stepping("torchrl.step+step_mdp", lambda env, td: step_mdp(env.step(td)), B, iters, device, seed)


def bench_rollout(B: int, iters: int, device: torch.device, seed: int = 0) -> dict:
    env = PursuitEvasionEnv(batch_size=B, seed=seed, device=device)
    torch.manual_seed(seed)
    with torch.no_grad():
        env.rollout(3, break_when_any_done=False)
        _sync(device)
        t0 = time.perf_counter()
        env.rollout(iters, break_when_any_done=False)
        _sync(device)
        dt = time.perf_counter() - t0
    return {"impl": "torchrl.rollout", "B": B, "iters": iters, "seconds": dt, "steps_per_s": B * iters / dt}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 1024, 65536])
    ap.add_argument("--quick", action="store_true", help="smaller step counts")
    ap.add_argument("--game-steps", type=float, default=None,
                    help="target game steps per torchrl measurement (default 2e6, quick 2e5)")
    ap.add_argument("--gym-steps", type=int, default=None, help="gym loop steps (default 3000, quick 500)")
    ap.add_argument("--rollout-max-steps", type=float, default=1e6,
                    help="cap on B * iters for the rollout rows (they store the whole trajectory)")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (0: leave as is)")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    game_steps = args.game_steps or (2e5 if args.quick else 2e6)
    gym_steps = args.gym_steps or (500 if args.quick else 3000)
    max_iters = 100 if args.quick else 400

    rows = [bench_gym(gym_steps)]
    print(json.dumps(rows[-1]), flush=True)
    for B in args.batches:
        iters = int(min(max_iters, max(10, math.ceil(game_steps / B))))
        for fn in (bench_private_step, bench_step, bench_step_and_maybe_reset):
            rows.append(fn(B, iters, device))
            print(json.dumps(rows[-1]), flush=True)
        rows.append(bench_rollout(B, int(min(iters, max(5, args.rollout_max_steps // B))), device))
        print(json.dumps(rows[-1]), flush=True)
    base = rows[0]["steps_per_s"]
    for r in rows:
        r["ratio_vs_gym"] = r["steps_per_s"] / base
    print()
    print(f"device={device} threads={torch.get_num_threads()} torch={torch.__version__}")
    print()
    print("| impl | B | iters | seconds | game steps/s | ratio vs gym loop |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['impl']} | {r['B']} | {r['iters']} | {r['seconds']:.3f} | {r['steps_per_s']:,.0f} |"
              f" {r['ratio_vs_gym']:.1f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
