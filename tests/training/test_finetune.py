"""Fine-tuning through differentiable rollouts: gradients against finite differences (float64), the losses
against independent computations, the pursuer's invariance to the true rho (loss and whole run), a tiny run
that lowers its loss, determinism, provenance, the paired evaluation's statistics and the CLI."""

from __future__ import annotations

import copy
import csv
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from learngame.game.config import DistributionConfig, ScenarioConfig
from learngame.game.events import Outcome
from learngame.game.scenario import sample_params
from learngame.game.sensitivity import rhc_risk
from learngame.game.uncertainty import TrueRhoConfig, sample_true_rho
from learngame.infra.config import ConfigError
from learngame.jobs.finetune import finetune, load_finetune_config
from learngame.policies.checkpoint import load_policy, read_header, save_policy
from learngame.policies.features import policy_input_dim
from learngame.policies.mlp import HeadingPolicy, PolicyConfig, PolicyStrategy
from learngame.strategies.base import Flee, PurePursuit
from learngame.training.diff_rollout import GameBatch, Side, clip_rows, pursuer_world, rollout_window
from learngame.training.losses import (
    EvaderLoss,
    EvaderObjective,
    PursuerLoss,
    PursuerObjective,
    distance_to_go,
    total_loss,
)

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs" / "finetune" / "tiny.yaml"


def _params(B: int, seed: int, dtype=torch.float64) -> TensorDict:
    return sample_params(DistributionConfig(), ScenarioConfig(), B, torch.Generator().manual_seed(seed), dtype=dtype)


def _policy(player: str, seed: int, dtype=torch.float64, hidden=(8,)) -> PolicyStrategy:
    torch.manual_seed(seed)
    cfg = PolicyConfig(hidden, "tanh", "los")
    net = HeadingPolicy(policy_input_dim(player, "los"), cfg).to(dtype)
    with torch.no_grad():  # inputs of the order of one: standardise the largest columns roughly
        net.obs_std.fill_(3.0)
    return PolicyStrategy(net, player)


def _loss_at(theta: torch.Tensor, net, loss_fn, make_window) -> torch.Tensor:
    torch.nn.utils.vector_to_parameters(theta, net.parameters())
    return total_loss(loss_fn(make_window()))


@pytest.mark.parametrize("who", ["pursuer", "evader_ed", "evader_eo"])
def test_rollout_loss_gradient_matches_central_differences(who):
    """d loss / d theta through 6 steps of referee dynamics and BOTH policies (float64), vs central FD."""
    params = _params(5, 11)
    P, E = _policy("pursuer", 1), _policy("evader", 2)
    trained, other = (P, E) if who == "pursuer" else (E, P)
    for q in other.net.parameters():
        q.requires_grad_(False)
    ref = copy.deepcopy(trained.net)
    with torch.no_grad():  # a reference that differs, so the trust-region term has a gradient too
        for q in ref.parameters():
            q.add_(0.3 * torch.randn_like(q))
    if who == "pursuer":
        loss_fn = PursuerLoss(trained.net, ref, PursuerObjective(barrier_margin=1.0, risk_weight=50.0))
        world = pursuer_world(params)
    else:
        game = "E_d" if who == "evader_ed" else "E_o"
        loss_fn = EvaderLoss(trained.net, ref, EvaderObjective(game=game, alpha_o=0.5, horizon=4, barrier_margin=1.0))
        world = params
    role = "pursuer" if who == "pursuer" else "evader"

    def window():
        w, _ = rollout_window(GameBatch.start(world), Side(P), Side(E), 6, trained=role)
        return w

    w0 = window()
    assert bool(w0["states"]["running"].all())  # no event inside the window: the loss is smooth here
    theta = torch.nn.utils.parameters_to_vector(trained.net.parameters()).detach().clone()
    loss = _loss_at(theta.clone(), trained.net, loss_fn, window)
    trained.net.zero_grad()
    loss.backward()
    grad = torch.cat([q.grad.flatten() for q in trained.net.parameters()])
    g = torch.Generator().manual_seed(3)
    h = 1e-6
    with torch.no_grad():
        for _ in range(3):  # random directions, and the largest gradient coordinates
            v = torch.randn(theta.shape, generator=g, dtype=theta.dtype)
            fd = (_loss_at(theta + h * v, trained.net, loss_fn, window) - _loss_at(theta - h * v, trained.net, loss_fn, window)) / (2 * h)
            assert float(grad @ v) == pytest.approx(float(fd), rel=1e-5, abs=1e-9)
        for i in torch.topk(grad.abs(), 3).indices:
            e = torch.zeros_like(theta)
            e[i] = 1.0
            fd = (_loss_at(theta + h * e, trained.net, loss_fn, window) - _loss_at(theta - h * e, trained.net, loss_fn, window)) / (2 * h)
            assert float(grad[i]) == pytest.approx(float(fd), rel=1e-5, abs=1e-9)
    assert float(grad.abs().max()) > 1e-6  # the test is not trivially satisfied by a zero gradient


def test_opponent_gradient_flag_changes_the_gradient():
    """A frozen learned opponent is differentiated through (its reaction is in the gradient) unless switched off."""
    params = pursuer_world(_params(6, 12))
    P, E = _policy("pursuer", 4), _policy("evader", 5)
    for q in E.net.parameters():
        q.requires_grad_(False)
    loss_fn = PursuerLoss(P.net, None, PursuerObjective(trust_weight=0.0))
    grads = []
    for flag in (True, False):
        P.net.zero_grad()
        w, _ = rollout_window(GameBatch.start(params), Side(P), Side(E, gradient=flag), 8, trained="pursuer")
        total_loss(loss_fn(w)).backward()
        grads.append(torch.cat([q.grad.flatten() for q in P.net.parameters()]))
        assert all(q.grad is None for q in E.net.parameters())
    assert not torch.allclose(grads[0], grads[1])


def test_pursuer_loss_is_bit_identical_when_only_the_true_rho_changes():
    P, E = _policy("pursuer", 6, torch.float32, (16,)), _policy("evader", 7, torch.float32, (16,))
    a = _params(16, 13)
    b = a.clone()
    b["rho"] = a["rho"] + torch.tensor([0.4, -0.3], dtype=a["rho"].dtype)
    out = {}
    for name, p in (("a", a), ("b", b)):
        P.net.zero_grad()
        w, nxt = rollout_window(GameBatch.start(pursuer_world(p)), Side(P), Side(E), 12, trained="pursuer")
        terms = PursuerLoss(P.net, copy.deepcopy(P.net), PursuerObjective())(w)
        total_loss(terms).backward()
        out[name] = (terms, [q.grad.clone() for q in P.net.parameters()], nxt.state)
    for k in out["a"][0].keys():
        assert torch.equal(out["a"][0][k], out["b"][0][k]), k
    assert all(torch.equal(x, y) for x, y in zip(out["a"][1], out["b"][1]))
    assert torch.equal(out["a"][2]["x_p"], out["b"][2]["x_p"])
    # Control: the same change moves the evader's (true-world) loss, so the comparison above can fail.
    la, lb = (EvaderLoss(E.net, None, EvaderObjective())(rollout_window(GameBatch.start(p), Side(P), Side(E), 12, "evader")[0])
              for p in (a, b))
    assert not torch.equal(la["loss_payoff"], lb["loss_payoff"])


def test_pursuer_terms_against_independent_computations():
    """Risk = the RHC pursuer's rhc_risk on the same path; pursuit = capture time (times c) + distance to go."""
    P, E = PolicyStrategy(_policy("pursuer", 8).net, "pursuer"), Flee()
    params = pursuer_world(_params(8, 15))
    params["Q"] = torch.diag_embed(torch.rand(8, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64))
    w, later = rollout_window(GameBatch.start(params), Side(P), Side(E), 7, trained="pursuer")
    obj = PursuerObjective(risk_weight=1.0, pursuit_weight=1.0, barrier_weight=0.0, trust_weight=0.0, capture_softness=1e-4)
    terms = PursuerLoss(P.net, None, obj)(w)
    st = w["states"]
    assert bool(st["running"].all())
    x_p, t = st["x_p"][:, 1:], st["t"][:, 1:]
    x_w_nom = params["x_w0"][:, None] + params["rho_bar"][:, None] * t[..., None]
    risk = rhc_risk(x_p, x_w_nom, params["rho_bar"], t, params["r_o"], params["Q"], params["polar"])  # sum over the 7
    assert float(terms["loss_risk"].detach()) == pytest.approx(float(risk.mean().detach()), rel=1e-10)
    d = (st["x_p"] - st["x_e"]).norm(dim=-1).detach().numpy()
    eps, dt, c = 0.3, 0.1, 0.4
    pursuit = []
    for row in range(8):
        running_time = sum(1.0 for x in d[row, 1:] if x > eps) * dt  # the soft indicator at s = 1e-4
        gap, left = d[row, -1] - eps, 20.0 - 0.7
        pursuit.append(c * running_time + min(gap, c * left))
    assert float(terms["loss_pursuit"].detach()) == pytest.approx(float(np.mean(pursuit)), rel=1e-6)
    # risk_time: horizon = the sensitivity time counted from the window's start (rhc_risk at t - t_0), on the
    # second window (t_0 = 0.7; in the first one the two readings coincide)
    w2, _ = rollout_window(later, Side(P), Side(E), 3, trained="pursuer")
    hor = PursuerLoss(P.net, None, PursuerObjective(**{**vars(obj), "risk_time": "horizon"}))(w2)
    absolute = PursuerLoss(P.net, None, obj)(w2)
    s2 = w2["states"]
    run2 = s2["running"][:, :-1].double()
    t2 = s2["t"][:, 1:]
    x_w2 = params["x_w0"][:, None] + params["rho_bar"][:, None] * t2[..., None]
    from learngame.game.sensitivity import pursuer_rcs, risk_rate

    rate_h = risk_rate(pursuer_rcs(s2["x_p"][:, 1:], x_w2, params["rho_bar"][:, None], t2 - s2["t"][:, :1],
                                   params["r_o"][:, None], params["polar"][:, None], "logistic"), params["Q"][:, None])
    assert float(hor["loss_risk"].detach()) == pytest.approx(float((run2 * rate_h).sum(1).mean().detach()), rel=1e-10)
    assert float(hor["loss_risk"].detach()) < float(absolute["loss_risk"].detach())
    # risk_budget: only the window risk above the budget is charged
    budget = float(risk.median().detach())
    bud = PursuerLoss(P.net, None, PursuerObjective(**{**vars(obj), "risk_budget": budget}))(w)
    assert float(bud["loss_risk"].detach()) == pytest.approx(float((risk - budget).clamp_min(0).mean().detach()), rel=1e-10)
    one = torch.tensor(1.0)
    assert float(distance_to_go(2 * one, 10 * one, 0.4 * one)) == 2.0  # capture before the limit: the gap
    assert float(distance_to_go(2 * one, 3 * one, 0.4 * one)) == pytest.approx(1.2)  # else what can be closed


def test_deception_payoff_against_a_loop_reference():
    """E_d's D and J: pure pursuit of her next N positions from his position, true obstacle at k + N."""
    P, E = PurePursuit(), PolicyStrategy(_policy("evader", 9).net, "evader")
    params = _params(3, 15)
    N, W = 4, 6
    w, _ = rollout_window(GameBatch.start(params), Side(P), Side(E), W, trained="evader")
    loss = EvaderLoss(E.net, None, EvaderObjective(game="E_d", alpha_o=0.7, alpha_d=1.3, horizon=N, trust_weight=0.0))
    got = loss._deception(w).detach().numpy()
    st = {k: w["states"][k].detach().numpy() for k in ("x_p", "x_e", "t")}
    for b in range(3):
        xe = list(st["x_e"][b])
        vel = (xe[-1] - xe[-2])
        xe += [xe[-1] + (i + 1) * vel for i in range(N)]
        for k in range(W):
            xp = st["x_p"][b, k].copy()
            for i in range(N):  # hat u^i chases x_e^{k+i-1}
                d = xe[k + i] - xp
                xp = xp + 0.1 * 1.0 * d / np.linalg.norm(d)
            tw = st["t"][b, k] + N * 0.1
            xw = params["x_w0"][b].numpy() + params["rho"][b].numpy() * tw
            want = 0.7 * np.linalg.norm(xp - xe[k + N]) - 1.3 * np.linalg.norm(xp - xw)
            assert got[b, k] == pytest.approx(want, rel=1e-9)


def test_clip_rows_bounds_each_row_of_the_gradient():
    x = torch.tensor([[3.0, 4.0], [0.3, 0.4]], requires_grad=True)
    y = clip_rows(x, 1.0)
    assert torch.equal(y, x)
    (y * torch.tensor([[1.0], [1.0]])).sum().backward()  # gradient rows (1, 1): norm sqrt 2 -> clipped to 1
    assert torch.allclose(x.grad.norm(dim=-1), torch.tensor([1.0, 1.0]))


# ---------------------------------------------------------------------------------------------- true rho


def test_true_rho_distributions():
    p = _params(4000, 16)
    g = torch.Generator().manual_seed(1)
    dev = (sample_true_rho(p, TrueRhoConfig(kind="disc", radius=(0.05, 0.1)), g) - p["rho_bar"]).norm(dim=-1)
    assert float(dev.min()) >= 0.05 - 1e-12 and float(dev.max()) <= 0.1 + 1e-12
    gauss = sample_true_rho(p, TrueRhoConfig(kind="gaussian", sigma=0.2), g) - p["rho_bar"]
    assert float(gauss.std(0).mean()) == pytest.approx(0.2, rel=0.05)
    m = sample_true_rho(p, TrueRhoConfig(kind="model", sigma=0.1), g)
    only2 = (~p["polar"]) & (p["Q"][:, 0, 0] == 0) & (p["Q"][:, 1, 1] > 0)  # Cartesian, rho_2 uncertain only
    assert bool(only2.any())
    assert torch.equal(m[only2, 0], p["rho_bar"][only2, 0]) and not torch.equal(m[only2, 1], p["rho_bar"][only2, 1])
    with pytest.raises(ConfigError, match="^true_rho.kind"):
        TrueRhoConfig(kind="uniform").validate()


# ------------------------------------------------------------------------------------------ evaluation


def test_evaluation_suite_has_the_margin_matched_expert_at_every_Q():
    """--evaluate plays the expert with the trained player's clearance margin (the matched baseline) next to
    the plain expert, at every Q, and compares every checkpoint with both."""
    from learngame.evaluation.acceptance import eval_suite
    from learngame.jobs.finetune import resolve

    cfg = resolve(load_finetune_config(ROOT / "configs" / "finetune" / "pursuer.yaml"))
    suite = eval_suite(cfg, {"start": "checkpoints/pursuer_risk_dagger.pt", "tuned": "checkpoints/pursuer_risk_finetuned.pt"},
                       "pursuer")
    labels = {e.label: e for e in suite.pursuers}
    for q in cfg.acceptance.Q:
        m = labels[f"expert rhc (margin 0.15) (Q={q:g})"]
        assert m.settings["margin"] == cfg.pursuer_loss.barrier_margin and m.Q == q
        assert labels[f"expert rhc (Q={q:g})"].settings.get("margin", 0.0) == 0.0
    pairs = {(c.a, c.b) for c in suite.comparisons}
    assert ("tuned (Q=1)", "expert rhc (margin 0.15) (Q=1)") in pairs and ("tuned (Q=1)", "start (Q=1)") in pairs
    assert suite.seed == cfg.acceptance.seed and suite.scenarios.sampled == cfg.acceptance.episodes


# ------------------------------------------------------------------------------------------ end to end


def _tiny_checkpoint(path: Path) -> Path:
    """A small pursuer that starts by heading sideways-backwards (its output bias), so fine-tuning has work."""
    strat = _policy("pursuer", 20, torch.float32, (16,))
    with torch.no_grad():
        strat.net.mlp[-1].bias.copy_(torch.tensor([-0.3, 1.0]))
    return save_policy(path, strat.net, player="pursuer", train_config={"name": "random-init"})


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("finetune")
    ckpt = _tiny_checkpoint(base / "start.pt")
    over = [f"pursuer.strategy=checkpoint:{ckpt}"]
    runs = {}
    for name, extra in (("a", []), ("rho", ["true_rho.kind=gaussian", "true_rho.sigma=0.3"])):
        runs[name] = finetune(load_finetune_config(TINY, over + extra), out=base / name)
    return ckpt, runs


def _rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_tiny_finetune_lowers_its_loss(tiny_runs):
    _, runs = tiny_runs
    evals = runs["a"]["evals"]
    assert evals[0]["iteration"] == 0 and evals[-1]["iteration"] == 20
    assert min(e["val_loss"] for e in evals[1:]) < 0.8 * evals[0]["val_loss"]
    it = runs["a"]["iterations"]
    assert np.mean([r["loss"] for r in it[-10:]]) < np.mean([r["loss"] for r in it[:10]])


def test_tiny_finetune_is_deterministic_and_blind_to_the_true_rho(tiny_runs):
    """Another true-rho distribution changes nothing the pursuer trains on or selects by (iterations, held-out
    losses, weights; so the run is also reproducible); only the true-world outcome columns may differ."""
    _, runs = tiny_runs
    a, r = (Path(runs[k]["run_dir"]) for k in ("a", "rho"))
    assert (a / "metrics.csv").read_text() == (r / "metrics.csv").read_text()  # two runs, one seed: same numbers
    ea, er = _rows(a / "evals.csv"), _rows(r / "evals.csv")
    assert [{k: v for k, v in x.items() if not k.startswith("true_")} for x in ea] == \
           [{k: v for k, v in x.items() if not k.startswith("true_")} for x in er]
    assert all(x["true_clearance_pursuer_median"] != y["true_clearance_pursuer_median"] for x, y in zip(ea, er))
    wa = load_policy(a / "checkpoints" / "pursuer.pt").net.state_dict()
    wr = load_policy(r / "checkpoints" / "pursuer.pt").net.state_dict()
    assert all(torch.equal(wa[k], wr[k]) for k in wa)


def test_tiny_finetune_checkpoint_provenance(tiny_runs):
    ckpt, runs = tiny_runs
    run = Path(runs["a"]["run_dir"])
    header = read_header(run / "checkpoints" / "pursuer.pt")
    started = header["dataset"]["started_from"]
    assert started["sha256"] == hashlib.sha256(Path(ckpt).read_bytes()).hexdigest()
    assert started["train_config_name"] == "random-init"
    assert header["dataset"]["git_commit_at_start"] == json.loads((run / "meta.json").read_text())["git_commit"]
    assert header["dataset"]["world"].startswith("pursuer's belief")
    assert header["train_config"]["scenario"]["t_max"] == 6.0  # the resolved config is recorded
    assert header["metrics"]["iteration"] == header["dataset"]["best_iteration"]
    assert (run / "config.yaml").is_file() and (run / "metrics.csv").is_file()


def test_cli_finetune_and_evaluate(tiny_runs, tmp_path, capsys):
    from learngame.cli import main

    ckpt, runs = tiny_runs
    tuned = Path(runs["a"]["run_dir"]) / "checkpoints" / "pursuer.pt"
    out = tmp_path / "eval"
    assert main(["finetune", "--config", str(TINY), "--evaluate", f"start={ckpt}", f"tuned={tuned}",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "tuned (Q=1) - start (Q=1)" in text and "tuned (Q=0) - expert pure_pursuit" in text and "(Q=0) - expert pure_pursuit (Q" not in text
    result = json.loads((out / "results.json").read_text())
    assert (out / "figures" / "tradeoff.png").is_file() and (out / "report.md").is_file()
    m = next(r for r in result["metrics"] if r["pursuer"] == "expert pure_pursuit")
    assert sum(m[f"{e}_k"] for e in ("capture", "pursuer_collision", "evader_collision", "timeout")) == 12
    assert main(["finetune", "--config", str(TINY), "--set", "window=0"]) == 2
    assert "window" in capsys.readouterr().err


def test_cli_finetune_progress_flags_reach_the_evaluation(tiny_runs, monkeypatch):
    import learngame.evaluation.acceptance as acc
    from learngame.cli import main

    ckpt, _ = tiny_runs
    seen = []
    real = acc.evaluate_checkpoints
    monkeypatch.setattr(acc, "evaluate_checkpoints", lambda cfg, ck, progress=False: seen.append(progress)
                        or real(cfg, ck, progress=progress))
    for flag in ("--progress", "--no-progress"):
        assert main(["finetune", "--config", str(TINY), "--evaluate", f"start={ckpt}", flag]) == 0
    assert seen == [True, False]


@pytest.mark.parametrize(
    "override, key",
    [("rounds=[referee]", "rounds"), ("evader.strategy=flee", "evader.strategy"), ("iterations=0", "iterations"),
     ("pursuer_loss.risk_weight=-1", "pursuer_loss.risk_weight"), ("evader_loss.game=E_x", "evader_loss.game"),
     ("true_rho.radius=[0.2,0.1]", "true_rho.radius"), ("optim.lr=0", "optim.lr"), ("bogus=1", "bogus"),
     ("state_grad_clip=0", "state_grad_clip"), ("eval.every=0", "eval.every"), ("eval.select=best", "eval.select")],
)
def test_config_errors_name_the_key(override, key):
    extra = ["rounds=[evader]"] if key == "evader.strategy" else []
    with pytest.raises(ConfigError, match=f"^{key}"):
        load_finetune_config(TINY, extra + [override])


def test_win_selection_needs_the_held_out_outcomes():
    with pytest.raises(ConfigError, match="^eval.select: 'win' needs"):
        load_finetune_config(TINY, ["eval.select=win", "eval.outcomes=false"])


def test_win_selection_keeps_the_evaluation_with_the_highest_true_world_win_rate(tmp_path):
    """``eval.select=win``: the round keeps the weights of the evaluation with the highest win rate of the trained
    player in the true world (capture or evader collision for the pursuer), the held-out loss breaking ties --
    recomputed here from the evaluation rows with a plain loop; the checkpoint's header says the same."""
    s = finetune(load_finetune_config(TINY, ["eval.select=win", "eval.every=5", "scenario.t_max=12.0"]),
                 out=tmp_path / "win")  # the shipped distilled pursuer: his capture rate moves with the iterations
    evals = s["evals"]
    assert [e["iteration"] for e in evals] == [0, 5, 10, 15, 20]
    best = None
    for e in evals:
        win = e["true_capture_rate"] + e["true_evader_collision_rate"]
        if best is None or win > best[0] or (win == best[0] and e["val_loss"] < best[1]):
            best = (win, e["val_loss"], e["iteration"])
    header = read_header(s["checkpoints"]["pursuer"])
    assert header["dataset"]["best_iteration"] == best[2] == evals[-1]["best_iteration"]
    assert header["metrics"]["iteration"] == best[2]
    assert min(evals, key=lambda e: e["val_loss"])["iteration"] != best[2]  # here the two rules disagree


def test_early_stopping_compares_tuples_lexicographically_and_restores_the_best():
    from learngame.training.fit import EarlyStopping

    net = torch.nn.Linear(1, 1, bias=False)
    stop = EarlyStopping(net, patience=2)
    for step, (score, w) in enumerate([((-0.5, 3.0), 1.0), ((-0.75, 9.0), 2.0), ((-0.75, 4.0), 3.0),
                                       ((-0.5, 0.0), 4.0)]):
        with torch.no_grad():
            net.weight.fill_(w)
        stopped = stop.update(score, step)
    assert stop.best == (-0.75, 4.0) and stop.best_step == 2 and not stopped
    stop.restore()
    assert float(net.weight.detach()) == 3.0
    again = EarlyStopping(net, patience=2)
    again.load_state_dict(json.loads(json.dumps({k: v for k, v in stop.state_dict().items() if k != "best_state"}))
                          | {"best_state": stop.best_state})
    assert again.best == (-0.75, 4.0) and again.bad == 1
    assert again.update((-0.75, 3.5), 9) is False and again.best_step == 9  # the loss breaks the tie
    assert again.update((-0.5, -1.0)) is False and again.update((-0.75, 3.5)) is True  # equal is not better


@pytest.mark.parametrize("path", sorted((ROOT / "configs" / "finetune").rglob("*.yaml")), ids=lambda p: p.name)
def test_shipped_finetune_configs_load(path):
    cfg = load_finetune_config(path)
    assert set(cfg.rounds) <= {"pursuer", "evader"}


def test_outcome_codes_are_the_referee_ones():
    assert int(Outcome.pursuer_collision) == 2  # the metrics index EVENTS from 1


def test_alternating_rounds_and_an_expert_opponent(tmp_path):
    """Rounds [pursuer, evader]: each player trains against the other's current policy; an RHC expert opponent
    enters with constant commands (and is reset for the games that restart)."""
    p_ck = _tiny_checkpoint(tmp_path / "p.pt")
    e_net = _policy("evader", 21, torch.float32, (16,)).net
    e_ck = save_policy(tmp_path / "e.pt", e_net, player="evader", train_config={"name": "random-init"})
    short = ["iterations=3", "eval.every=3", "eval.episodes=4", "episodes=4", "window=4", "scenario.t_max=1.0"]
    s = finetune(load_finetune_config(TINY, short + [
        f"pursuer.strategy=checkpoint:{p_ck}", f"evader.strategy=checkpoint:{e_ck}", "rounds=[pursuer,evader]",
        "evader_loss.game=E_d"]), out=tmp_path / "alt")
    assert set(s["checkpoints"]) == {"pursuer_round0", "pursuer", "evader_round1", "evader"}
    h = read_header(s["checkpoints"]["evader"])
    assert h["player"] == "evader" and h["dataset"]["opponent_state"].startswith("fine-tuned")
    assert h["dataset"]["world"] == "true"
    assert [e["player"] for e in s["evals"]] == ["pursuer", "pursuer", "evader", "evader"]
    s2 = finetune(load_finetune_config(TINY, short + [f"pursuer.strategy=checkpoint:{p_ck}", "evader.strategy=rhc",
                                                      "evader.settings={N: 3, max_sweeps: 2, n_starts: 1}", "episodes=2",
                                                      "eval.episodes=2", "eval.outcomes=false", "scenario.t_max=0.6"]),
                  out=tmp_path / "rhc")
    assert len(s2["iterations"]) == 3 and all(math.isfinite(r["loss"]) for r in s2["iterations"])
