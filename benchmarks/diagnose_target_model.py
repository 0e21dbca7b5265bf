"""Why does the planned best response do worse with the target's own policy as its model? (issue 21 follow-up)

Against the learned pursuers, the planned deceptive evader whose model of him is HIS OWN network won fewer games
than the same evader with E_d's pure-pursuit model (docs/exploitability.md). One candidate: she is not told his
private risk weight (Sec. 2: only P knows his risk mapping), so the model is fed an assumed one (``assumed_Q``
times I, Cartesian), while the scenarios draw his ``Q`` in ``[0, 2]`` (20% zero) on one of five uncertainty
models (three of them single-parameter, two polar). A network conditioned on ``Q`` then predicts another pursuer.

This script plays the planned deceptive evader of ``configs/exploit/default.yaml`` (``deceptive``: alpha_d = 1,
clearance 0.05, the planned settings of that file) against one learned pursuer on the config's scenario
distribution (a TUNING seed by default, never the acceptance seed), three ways on the same episodes:

1. ``assumed``: the shipped responder (his risk weight assumed, Cartesian);
2. ``oracle``: the same responder told his TRUE ``Q`` and parametrisation (a diagnostic that breaks her
   information set: it bounds what knowing his risk weight is worth);
3. ``pure pursuit``: E_d's pure-pursuit model of him.

For each: the evader's win rate (Wilson 95%), the paired differences between the arms (Tango 95%, the
evaluation's own :func:`learngame.evaluation.metrics.difference`), and how well the model predicted him: the distance between
his predicted and his actual position one step and ``N`` steps after each decision (where the game ran that long),
and the angle between his predicted and actual first step.

    python benchmarks/diagnose_target_model.py                       # tuning seed 20261224, 16 x 2 episodes
    python benchmarks/diagnose_target_model.py --target checkpoints/pursuer_risk_dagger.pt --seed 20261223
    python benchmarks/diagnose_target_model.py --set alpha_d=0 --set alpha_c=1    # the collision lure instead of D

Prints JSON rows and a markdown table (``--doc FILE`` also writes the table with its command).
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import copy  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import shlex  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402
import yaml  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torch import Tensor  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

from learngame.evaluation.metrics import difference  # noqa: E402
from learngame.evaluation.stats import wilson  # noqa: E402
from learngame.evaluation.suite import build_scenarios  # noqa: E402
from learngame.exploit.config import load_exploit_config  # noqa: E402
from learngame.exploit.models import pack_context  # noqa: E402
from learngame.exploit.planned import PlannedResponder, PlannedSettings  # noqa: E402
from learngame.game.events import outcome_counts, wins  # noqa: E402
from learngame.rollout import Record, rollout  # noqa: E402
from learngame.strategies.registry import make_strategy, settings_from  # noqa: E402


class OracleResponder(PlannedResponder):
    """The planned responder whose model of him is fed his TRUE ``Q`` and parametrisation (rows of ``params``)."""

    def __init__(self, *args, true_Q: Tensor, true_polar: Tensor, **kw) -> None:
        super().__init__(*args, **kw)
        self.true_Q, self.true_polar = true_Q, true_polar
        self._rows: Tensor | None = None

    def act_rows(self, info: TensorDict, rows: Tensor | None) -> TensorDict:
        self._rows = rows
        return super().act_rows(info, rows)

    def model_context(self, info: TensorDict) -> Tensor:
        rows = torch.arange(info.batch_size[0]) if self._rows is None else self._rows.cpu()
        return pack_context(info, self.target_player, self.true_Q[rows], self.true_polar[rows])


def prediction_errors(res, N: int) -> dict[str, float]:
    """Mean distance of his predicted to his actual position 1 and N steps after a decision, and the mean
    angle (deg) between his predicted and actual first step, over the decisions where the game ran that long."""
    fr = res.frames()
    look = fr["evader", "lookahead_opponent"]  # [B, T+1, N, 2]: her prediction of him at each decision
    x_p, valid = fr["x_p"], fr["valid"]
    B, T1 = x_p.shape[:2]
    out: dict[str, float] = {}
    for h in (1, N):
        if T1 <= h:
            continue
        ok = valid[:, : T1 - h].clone()
        for j in range(1, h):  # the game still running at every intermediate step
            ok &= valid[:, j: T1 - h + j]
        err = torch.linalg.vector_norm(look[:, : T1 - h, h - 1] - x_p[:, h:], dim=-1)
        out[f"err_{h}"] = float(err[ok].mean()) if bool(ok.any()) else math.nan
        out[f"n_{h}"] = int(ok.sum())
    ok = valid[:, :-1]
    step_pred = look[:, :-1, 0] - x_p[:, :-1]
    step_true = x_p[:, 1:] - x_p[:, :-1]
    cos = (step_pred * step_true).sum(-1) / (torch.linalg.vector_norm(step_pred, dim=-1)
                                            * torch.linalg.vector_norm(step_true, dim=-1)).clamp_min(1e-12)
    ang = torch.rad2deg(torch.arccos(cos.clamp(-1, 1)))
    out["angle_1"] = float(ang[ok].mean())
    out["angle_1_median"] = float(ang[ok].median())
    return out


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(REPO / "configs/exploit/default.yaml"))
    ap.add_argument("--target", default=str(REPO / "checkpoints/pursuer_risk_finetuned.pt"), help="learned pursuer checkpoint")
    ap.add_argument("--seed", type=int, default=20261224, help="scenario seed (a tuning seed; not the acceptance seed)")
    ap.add_argument("--sampled", type=int, default=16, help="scenarios (K true obstacles each, from the config)")
    ap.add_argument("--variant", default="deceptive", help="the config's planned evader variant")
    ap.add_argument("--arms", nargs="+", default=["assumed", "oracle", "pure pursuit"])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a planned setting of every arm, e.g. --set alpha_d=0 --set alpha_c=1 (the lure)")
    ap.add_argument("--doc", default=None, help="also write the markdown table (with this command) to FILE")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)

    cfg = load_exploit_config(args.config)
    suite = copy.deepcopy(cfg.suite)
    suite.seed, suite.scenarios.sampled, suite.scenarios.paper_cases = args.seed, args.sampled, []
    scen = build_scenarios(suite)
    params, S, K = scen.params, args.sampled, suite.monte_carlo.K
    scenario = suite.scenarios.scenario
    spec = f"checkpoint:{args.target}"
    settings = cfg.planned.variant_settings("evader", args.variant)
    for item in args.set:
        key, _, val = item.partition("=")
        settings[key] = yaml.safe_load(val)
    settings.update(target=spec)
    N = int(settings.get("N", PlannedSettings.N))
    pursuer = make_strategy("pursuer", spec, {}, scenario)

    def responder(arm: str) -> PlannedResponder:
        s = dict(settings)
        if arm == "pure pursuit":
            s["model"] = "pure_pursuit"
        ps = settings_from(PlannedSettings, "evader", s)
        if arm == "oracle":
            return OracleResponder("evader", ps, scenario, true_Q=params["Q"], true_polar=params["polar"])
        return PlannedResponder("evader", ps, scenario)

    rows, won = [], {}
    for arm in args.arms:
        t0 = time.perf_counter()
        res = rollout(params, pursuer, responder(arm), mode=suite.event_mode,
                      record=Record(state=True, outputs=("evader",)), progress=arm)
        w = wins(res.outcome, "evader")
        won[arm] = w
        k, n = int(w.sum()), int(w.numel())
        lo, hi = wilson(k, n)
        row = {"arm": arm, "episodes": n, "evader_win": k / n, "win_ci": [lo, hi],
               "outcomes": {a: b for a, b in outcome_counts(res.outcome).items() if b},
               **prediction_errors(res, N), "wall_s": time.perf_counter() - t0}
        if arm != args.arms[0]:
            d = difference(w, won[args.arms[0]], S, K)
            row["vs_first"] = {key: d[key] for key in ("diff", "lo", "hi", "p") if key in d}
        rows.append(row)
        print(json.dumps(row), flush=True)

    cmd = "python benchmarks/diagnose_target_model.py " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:]))
    lines = [f"Generated by `{cmd}` (scenario seed {args.seed}, {S} scenarios x K = {K}, target "
             f"`{Path(args.target).name}`, planned variant `{args.variant}`"
             + "".join(f", {x}" for x in args.set) + f", N = {N}).", "",
             f"| model of him | evader win % [95%] | vs {args.arms[0]} (pp) [95%] | his position error, 1 step / "
             f"{N} steps | first-step angle error (deg, mean / median) | outcomes |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        vs = r.get("vs_first")
        vs_s = f"{100 * vs['diff']:+.1f} [{100 * vs['lo']:+.1f}, {100 * vs['hi']:+.1f}]" if vs else "-"
        lines.append(f"| {r['arm']} | {100 * r['evader_win']:.1f} [{100 * r['win_ci'][0]:.1f}, "
                     f"{100 * r['win_ci'][1]:.1f}] | {vs_s} | {r.get('err_1', math.nan):.3f} / "
                     f"{r.get(f'err_{N}', math.nan):.3f} | {r['angle_1']:.1f} / {r['angle_1_median']:.1f} | "
                     + ", ".join(f"{a} {b}" for a, b in r["outcomes"].items()) + " |")
    lines += ["", "Paired differences of the evader's win rate (pp, Tango 95% interval, exact McNemar p):", "",
              "| a | b | a - b [95%] | p |", "|---|---|---|---|"]
    for i, a in enumerate(args.arms):
        for b in args.arms[i + 1:]:
            d = difference(won[b], won[a], S, K)
            lines.append(f"| {b} | {a} | {100 * d['diff']:+.1f} [{100 * d['lo']:+.1f}, {100 * d['hi']:+.1f}] | "
                         f"{d['p']:.3g} |")
    table = "\n".join(lines)
    print(table)
    if args.doc:
        Path(args.doc).write_text(table + "\n")
    return rows


if __name__ == "__main__":
    main()
