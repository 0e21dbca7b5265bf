"""Open-space chases from symmetric starts (issue 22): the RHC pursuer against a fleeing evader, next to pure
pursuit from the same start, optionally against another git commit in the same run.

The game is invariant under translation, rotation and mirroring while the obstacle is out of reach, so from
every start the RHC pursuer should capture about when pure pursuit does (the value of the obstacle-free game
against an evader fleeing along the line of sight). Starts (:func:`symmetric_starts`): the issue's table (players
on the axes, components exactly 0, obstacle at ``[9, -8]`` at rest), the same starts rotated by exact quarter
turns, mirrored and shifted, diagonal starts, and a few generic ones. All games of one tree run in one batch.

    python benchmarks/bench_symmetry.py                              # numba backend, this checkout
    python benchmarks/bench_symmetry.py --backend torch --starts issue
    python benchmarks/bench_symmetry.py --against 5147813            # before/after in the same run
    python benchmarks/bench_symmetry.py --set tie_tol=0              # GSOptions / RHCSettings override
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

ISSUE_TABLE = (
    ((0.0, 0.0), (3.0, 0.0)),
    ((0.0, 0.0), (3.0, 1e-9)),
    ((0.5, -0.4), (3.5, -0.4)),
    ((0.0, 0.0), (2.0, 0.0)),
    ((0.0, 0.0), (0.0, -3.0)),
    ((0.0, 1.0), (0.0, -2.0)),
    ((0.0, 0.0), (0.0, 3.0)),
    ((0.0, 0.0), (-3.0, 0.0)),
)
"""The starts ``(x_p0, x_e0)`` of issue 22's table (obstacle at ``[9, -8]``, ``rho = rho_bar = 0``)."""


def symmetric_starts(which: str = "all") -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """``issue``: :data:`ISSUE_TABLE`; ``all``: plus exact quarter turns and mirror images of ``[0,0] -> [d,0]``
    for ``d`` in 1.5, 2, 2.5, 4, 5, starts on shifted axes, exact diagonals and a few generic ones."""
    starts = list(ISSUE_TABLE)
    if which == "issue":
        return starts
    for d in (1.5, 2.0, 2.5, 4.0, 5.0):
        starts += [((0.0, 0.0), (d, 0.0)), ((0.0, 0.0), (0.0, d)), ((0.0, 0.0), (-d, 0.0)), ((0.0, 0.0), (0.0, -d))]
    starts += [((1.0, 0.0), (-2.0, 0.0)), ((0.0, -1.0), (0.0, 2.0)), ((-2.0, 2.0), (1.0, 2.0)), ((2.0, -1.0), (2.0, 1.5)),
               ((0.0, 0.0), (2.0, 2.0)), ((0.0, 0.0), (-2.0, 2.0)), ((1.0, 1.0), (-1.0, -1.0)), ((0.0, 0.0), (1.5, -1.5)),
               ((0.3, 0.7), (2.1, -1.9)), ((-1.2, 0.4), (1.7, 2.2)), ((0.0, 0.0), (3.0 * math.cos(0.3), 3.0 * math.sin(0.3)))]
    return starts


def chase(starts, backend: str = "auto", settings: dict | None = None, pursuer: str = "rhc", t_max: float = 20.0):
    """Play every start at once (obstacle at ``[9, -8]`` at rest, ``Q = 0``, evader ``flee``). Returns per start
    ``(outcome, t_end)`` lists for the pursuer ``pursuer`` (``rhc`` with ``settings`` and ``backend``, or
    ``pure_pursuit``)."""
    import torch

    from learngame.game.config import load_game_config
    from learngame.game.scenario import scenario_params
    from learngame.simulate import simulate, summarize
    from learngame.strategies import make_strategy

    cfg = load_game_config(REPO / "configs" / "default.yaml",
                           ["scenario.Q=0", "scenario.x_w0=[9,-8]", "scenario.rho=[0,0]", "scenario.rho_bar=[0,0]",
                            f"scenario.t_max={t_max}"])
    params = scenario_params(cfg.scenario, batch_size=len(starts))
    params["x_p0"] = torch.tensor([s[0] for s in starts], dtype=torch.float64)
    params["x_e0"] = torch.tensor([s[1] for s in starts], dtype=torch.float64)
    st = {} if pursuer != "rhc" else {"backend": backend, **(settings or {})}
    p = make_strategy("pursuer", pursuer, st, cfg.scenario)
    e = make_strategy("evader", "flee", {}, cfg.scenario)
    rows = summarize(simulate(params, p, e, record_lookahead=False))
    return [r["outcome"] for r in rows], [float(r["t_end"]) for r in rows]


def worker(which: str, backend: str, settings: dict, out_json: Path) -> None:
    import torch

    torch.set_num_threads(1)
    import learngame

    starts = symmetric_starts(which)
    t0 = time.perf_counter()
    out_r, t_r = chase(starts, backend, settings)
    wall = time.perf_counter() - t0
    out_pp, t_pp = chase(starts, pursuer="pure_pursuit")
    out_json.write_text(json.dumps({"learngame_file": learngame.__file__, "starts": starts, "rhc": out_r, "t_rhc": t_r,
                                    "pp": out_pp, "t_pp": t_pp, "wall_s": wall}))


def run_worker(root: Path, which: str, backend: str, settings: dict) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "res.json"
        env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--starts", which, "--backend", backend,
               "--settings-json", json.dumps(settings), "--out-json", str(out)]
        subprocess.run(cmd, env=env, check=True, cwd=tmp)
        res = json.loads(out.read_text())
    if not Path(res["learngame_file"]).resolve().is_relative_to(root.resolve()):
        raise RuntimeError(f"worker for {root} imported learngame from {res['learngame_file']}")
    return res


def _value(v: str):
    try:
        return json.loads(v)
    except json.JSONDecodeError:
        return v



def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--starts", choices=("issue", "all"), default="all")
    ap.add_argument("--backend", choices=("auto", "numba", "torch"), default="auto")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    help="RHC pursuer setting key=value (e.g. tie_tol=0, objective=capture)")
    ap.add_argument("--against", default=None, help="another git commit/branch (or an existing checkout's folder) to play in the same run")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--settings-json", default="{}", help=argparse.SUPPRESS)
    ap.add_argument("--out-json", type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(args.starts, args.backend, json.loads(args.settings_json), args.out_json)
        return 0
    sys.path.insert(0, str(REPO))
    from benchmarks.peers.trees import comparison_trees, git_head

    settings = {k: _value(v) for k, v in (o.split("=", 1) for o in args.overrides)}
    head = git_head(REPO)
    print(json.dumps({"meta": {"current_head": head, "argv": sys.argv[1:], "load_avg": os.getloadavg()}}), flush=True)
    res = {}
    with comparison_trees(REPO, args.against, "bench-symmetry-") as trees:
        for name, root in trees.items():
            res[name] = run_worker(root, args.starts, args.backend, settings if name == "current" else {})
    names = list(res)
    first = res[names[0]]
    ok = {n: 0 for n in names}
    for i, (xp, xe) in enumerate(first["starts"]):
        row = {"x_p0": xp, "x_e0": xe, "pure_pursuit": [first["pp"][i], first["t_pp"][i]]}
        for n in names:
            r = res[n]
            good = r["rhc"][i] == "capture" and r["t_rhc"][i] <= 1.05 * r["t_pp"][i] + 1e-9
            ok[n] += good
            row[n] = [r["rhc"][i], r["t_rhc"][i], good]
        print(json.dumps(row), flush=True)
    print(json.dumps({"summary": {n: {"within_5pct": ok[n], "starts": len(first["starts"]),
                                       "wall_s": res[n]["wall_s"]} for n in names}}), flush=True)
    print("\n| x_p0 | x_e0 | pure pursuit | " + " | ".join(f"RHC P_o ({n})" for n in names) + " |")
    print("|---|---|---|" + "---|" * len(names))
    for i, (xp, xe) in enumerate(first["starts"]):
        cells = [f"{res[n]['rhc'][i]} {res[n]['t_rhc'][i]:.1f} s" for n in names]
        print(f"| {xp} | {xe} | {first['pp'][i]} {first['t_pp'][i]:.1f} s | " + " | ".join(cells) + " |")
    print("| within 5% of pure pursuit | | | " + " | ".join(f"{ok[n]} / {len(first['starts'])}" for n in names) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
