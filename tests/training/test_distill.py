"""Distillation (BC + DAgger): schedules, relabelled rollouts, dataset split/cap, losses, paired evaluation,
a tiny end-to-end run (first-epoch improvement, determinism, checkpoints) and the CLI.

The tiny config uses pure pursuit as the "expert" and a fleeing evader, so everything runs in seconds.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from learngame.evaluation.distillation import evaluate_learned, expert_reference
from learngame.evaluation.imitation import heading_error_deg, visited_states
from learngame.game.scenario import sample_params
from learngame.infra.config import ConfigError
from learngame.jobs.distill import distill, load_distill_config
from learngame.policies.checkpoint import load_policy, read_header
from learngame.policies.features import PURSUER_FEATURES, feature_dim
from learngame.policies.mlp import HeadingPolicy, PolicyConfig, PolicyStrategy
from learngame.policies.schedules import BetaScheduleConfig, ConstantBeta, ExponentialBeta, LinearBeta
from learngame.simulate import simulate
from learngame.strategies.base import Flee, PurePursuit, Strategy
from learngame.training.dagger import Aggregate, rollout_relabel
from learngame.training.losses import angular_loss, cosine_loss

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs" / "distill"
TINY = CONFIGS / "tiny.yaml"


def _params(cfg, n: int, seed: int) -> TensorDict:
    return sample_params(cfg.distribution, cfg.scenario, n, torch.Generator().manual_seed(seed))


class Reversed(Strategy):
    """A deliberately wrong pursuer: runs away from the evader (heading error 180 deg vs pure pursuit)."""

    player = "pursuer"

    def act(self, info):
        return TensorDict({"action": -PurePursuit().act(info)["action"]}, info.batch_size)


# ---------------------------------------------------------------------------------------------- schedules


def test_beta_schedules_values():
    assert [ConstantBeta(0.3)(i) for i in range(3)] == [0.3, 0.3, 0.3]
    assert [LinearBeta(1.0, 0.0, 5)(i) for i in range(7)] == pytest.approx([1, 0.75, 0.5, 0.25, 0, 0, 0])
    assert [ExponentialBeta(1.0, 0.5, 0.1)(i) for i in range(5)] == pytest.approx([1, 0.5, 0.25, 0.125, 0.1])
    assert LinearBeta(0.4, 0.2, 1)(0) == 0.2
    sched = BetaScheduleConfig(kind="exponential", start=0.8, decay=0.25).build()
    assert sched(2) == pytest.approx(0.8 * 0.25**2)


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"kind": "cosine"}, "beta.kind"),
        ({"kind": "constant", "start": 1.5}, "beta.start"),
        ({"kind": "linear", "rounds": 0}, "beta.rounds"),
        ({"kind": "exponential", "decay": -0.1}, "beta.decay"),
        ({"kind": "exponential", "start": 0.2, "floor": 0.5}, "beta.floor"),
        ({"kind": "constant", "start": float("nan")}, "beta.start"),
    ],
)
def test_beta_schedule_validation(kwargs, key):
    with pytest.raises(ConfigError, match=f"^{key}"):
        BetaScheduleConfig(**kwargs).validate("beta")


def test_beta_schedule_rejects_negative_round():
    with pytest.raises(ValueError):
        ConstantBeta(0.5)(-1)


# -------------------------------------------------------------------------------------------------- losses


def test_losses_against_angles():
    th_p = torch.tensor([0.0, 0.3, -1.0, 2.5])
    th_t = torch.tensor([0.1, -0.4, -1.0, -2.9])
    p = torch.stack([th_p.cos(), th_p.sin()], -1)
    t = torch.stack([th_t.cos(), th_t.sin()], -1)
    d = np.angle(np.exp(1j * (th_t.numpy() - th_p.numpy())))  # wrapped angle difference, independent
    assert float(cosine_loss(p, t)) == pytest.approx(float(np.mean(1 - np.cos(d))), abs=1e-6)
    assert float(angular_loss(p, t)) == pytest.approx(float(np.mean(d**2)), abs=1e-5)
    assert heading_error_deg(p, t).numpy() == pytest.approx(np.degrees(np.abs(d)), abs=1e-4)


# ------------------------------------------------------------------------------------ relabelled rollouts


def test_expert_rollout_matches_simulate_and_labels_are_expert():
    cfg = load_distill_config(TINY)
    params = _params(cfg, 8, 3)
    samples, outcome = rollout_relabel(params, "pursuer", PurePursuit(), Flee())
    traj = simulate(params, PurePursuit(), Flee(), record_lookahead=False)
    frames = traj[:, :-1]
    running = frames["outcome"] == 0
    rows = running.nonzero()[:, 0]
    states = frames[running]
    assert torch.equal(outcome, traj[:, -1]["outcome"])
    # Same visited states -> same number per episode, and each label is the executed expert heading.
    assert torch.equal(torch.bincount(samples["row"], minlength=8), torch.bincount(rows, minlength=8))
    key_sim = rows * 10_000 + states["step"]
    key_dat = samples["row"] * 10_000 + samples["step"]
    assert torch.equal(torch.sort(key_sim).values, torch.sort(key_dat).values)
    u = states["u"][torch.argsort(key_sim)]
    target = samples["target"][torch.argsort(key_dat)].double()
    assert torch.allclose(target, u / u.norm(dim=-1, keepdim=True), atol=1e-6)


def test_dagger_rollout_executes_learner_and_labels_with_expert():
    cfg = load_distill_config(TINY)
    params = _params(cfg, 6, 4)
    learner = Reversed()  # runs away: visits states the expert never visits
    samples, _ = rollout_relabel(params, "pursuer", PurePursuit(), Flee(), learner, beta=0.0)
    traj = simulate(params, learner, Flee(), record_lookahead=False)
    _, _, rows = visited_states(traj, params, "pursuer")
    assert torch.equal(torch.bincount(samples["row"], minlength=6), torch.bincount(rows, minlength=6))
    # The label is the expert's heading at the visited state: the line of sight, a feature column.
    i = PURSUER_FEATURES.index("los_e_1")
    assert torch.allclose(samples["target"], samples["obs"][:, i : i + 2], atol=1e-5)
    # beta = 1 ignores the learner entirely.
    s1, _ = rollout_relabel(params, "pursuer", PurePursuit(), Flee(), learner, beta=1.0)
    s0, _ = rollout_relabel(params, "pursuer", PurePursuit(), Flee())
    assert torch.equal(s1["obs"], s0["obs"])


class Stand(Strategy):
    """A pursuer that runs straight away from the evader (so a step reveals whether the expert's command,
    pure pursuit, was executed); the referee refuses a pursuer that does not move."""

    player = "pursuer"

    def act(self, info):
        return TensorDict({"action": -PurePursuit().act(info)["action"]}, info.batch_size)


@pytest.mark.parametrize("beta", [0.0, 0.3, 0.8])
def test_mixture_executes_expert_with_probability_beta(beta):
    cfg = load_distill_config(TINY)
    params = _params(cfg, 200, 5)
    samples, _ = rollout_relabel(params, "pursuer", PurePursuit(), Flee(), Stand(), beta,
                                 torch.Generator().manual_seed(0))
    # Reconstruct x_p after the first step from the step-1 observation (x_e - x_p) and the known flee step.
    s1 = samples[samples["step"] == 1]
    rows = s1["row"]
    x_p0, x_e0, dt = params["x_p0"][rows], params["x_e0"][rows], params["dt"][rows, None]
    x_e1 = x_e0 + dt * params["v_c"][rows, None] * (x_e0 - x_p0) / (x_e0 - x_p0).norm(dim=-1, keepdim=True)
    i = PURSUER_FEATURES.index("dx_e_1")
    x_p1 = x_e1 - s1["obs"][:, i : i + 2].double()
    moved = ((x_p1 - x_p0) * (x_e0 - x_p0)).sum(-1) > 0  # towards the evader: the expert's command
    expected = torch.rand(200, generator=torch.Generator().manual_seed(0)) < beta  # the step-0 draw
    assert torch.equal(moved, expected[rows])
    assert rows.numel() > 150


# ----------------------------------------------------------------------------------------------- dataset


def _fake(n_eps: int, per_ep: int) -> TensorDict:
    rows = torch.arange(n_eps).repeat_interleave(per_ep)
    return TensorDict(
        {"obs": torch.randn(rows.numel(), 3), "target": torch.randn(rows.numel(), 2), "row": rows,
         "step": torch.arange(per_ep).repeat(n_eps)},
        batch_size=[rows.numel()],
    )


def test_aggregate_split_by_episode_and_caps():
    agg = Aggregate(0.3, torch.Generator().manual_seed(1))
    agg.add(_fake(20, 5), 20, 0)
    agg.add(_fake(10, 5), 10, 1)
    train, val = agg.split()
    assert set(train["episode"].tolist()).isdisjoint(val["episode"].tolist())
    assert train.batch_size[0] + val.batch_size[0] == 150 and val.batch_size[0] > 0
    assert agg.data["episode"].max() == 29
    agg.trim(max_samples=None, window_rounds=1, current_round=1)
    assert set(agg.data["round"].tolist()) == {1}
    agg.add(_fake(10, 5), 10, 2)
    agg.trim(max_samples=60, window_rounds=None, current_round=2)
    assert agg.data.batch_size[0] == 60
    assert agg.data["episode"].min() == 28  # oldest dropped first: keeps the last 60 samples


# ---------------------------------------------------------------------------------------------- evaluation


def _imitation(cfg, n: int, seed: int, learned: dict):
    ref = expert_reference(cfg, n, seed)
    return ref, evaluate_learned(cfg, learned, ref, n, seed)


def test_expert_reference_is_the_expert_closed_loop():
    """The harness's recorded expert decisions are the states and commands of simulate's games (same scenarios)."""
    from learngame.evaluation.distillation import eval_suite
    from learngame.evaluation.suite import build_scenarios

    cfg = load_distill_config(TINY)
    ref = expert_reference(cfg, 10, 8)
    params = build_scenarios(eval_suite(cfg, 10, 8, {})).params
    traj = simulate(params, PurePursuit(), Flee(), record_lookahead=False)
    assert torch.equal(ref.episodes["outcome"], traj[:, -1]["outcome"])
    info, action, rows = visited_states(traj, params, "pursuer")
    assert torch.equal(ref.row, rows)
    assert torch.allclose(ref.action, action) and torch.allclose(ref.info["x_p"], info["x_p"])


def test_paired_evaluation_truth():
    cfg = load_distill_config(TINY)
    ref, res = _imitation(cfg, 12, 6, {"same": PurePursuit(), "bad": Reversed()})
    same, bad = res["same"], res["bad"]
    assert same["outcome_agreement"] == 1.0
    assert same["heading_error_deg_mean"] == pytest.approx(0.0, abs=1e-4)
    assert same["capture_pairs"] == same["expert_capture"] > 0
    assert same["capture_time_rel_diff_median"] == 0.0 and same["accept_all"]
    assert same["capture_note"] == "no discordant pairs"
    assert bad["heading_error_deg_mean"] == pytest.approx(180.0, abs=1e-3)
    assert bad["learned_capture"] == 0 and not bad["accept_all"]
    assert bad["capture_diff"] == pytest.approx(-same["expert_capture"] / 12) and bad["capture_diff_hi"] < 0
    # Agreement counted independently from simulate's games on the same scenarios.
    from learngame.evaluation.distillation import eval_suite
    from learngame.evaluation.suite import build_scenarios

    params = build_scenarios(eval_suite(cfg, 12, 6, {})).params
    traj = simulate(params, Reversed(), Flee(), record_lookahead=False)
    agree = (traj[:, -1]["outcome"] == ref.episodes["outcome"]).double().mean()
    assert bad["outcome_agreement"] == pytest.approx(float(agree))


# ------------------------------------------------------------------------------------------- end to end

FAST = ["bc_episodes=16", "dagger.episodes=8", "dagger.rounds=1", "eval.episodes=12", "epochs=4",
        "dagger.epochs=3", "plots=false"]


def _read_csv(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("distill")
    out = {}
    for name, extra in (("a", []), ("b", []), ("c", ["seed=1"])):
        cfg = load_distill_config(TINY, FAST + extra)
        out[name] = distill(cfg, out=base / name)
    return out


def test_tiny_bc_and_dagger_improve_on_first_epoch(tiny_runs):
    rows = _read_csv(Path(tiny_runs["a"]["run_dir"]) / "metrics.csv")
    for r in (0, 1):  # BC round and the DAgger round
        e0 = next(x for x in rows if int(x["round"]) == r and int(x["epoch"]) == 0)
        e1 = next(x for x in rows if int(x["round"]) == r and int(x["epoch"]) == 1)
        later = [float(x["train_eval_loss"]) for x in rows if int(x["round"]) == r and int(x["epoch"]) >= 1]
        # the DAgger refit starts warm, at the round's full learning rate: judge its epochs after the first
        assert (later[0] if r == 0 else min(later)) < 0.7 * float(e0["train_eval_loss"])
        if r == 0:  # from random initialisation: a large, measurable drop on held-out episodes too
            assert float(e1["val_heading_err_deg"]) < 0.5 * float(e0["val_heading_err_deg"])
    rounds = tiny_runs["a"]["rounds"]
    assert rounds[1]["n_train"] > rounds[0]["n_train"] and rounds[1]["beta"] == 0.5
    assert rounds[-1]["heading_error_deg_mean"] < 20.0  # closed loop, expert-visited states


def test_tiny_run_is_deterministic(tiny_runs):
    a, b, c = (Path(tiny_runs[k]["run_dir"]) for k in "abc")
    for name in ("metrics.csv", "rounds.csv"):
        assert (a / name).read_text() == (b / name).read_text()
    assert (a / "metrics.csv").read_text() != (c / "metrics.csv").read_text()


def test_tiny_run_directory_and_checkpoints(tiny_runs):
    run = Path(tiny_runs["a"]["run_dir"])
    for name in ("config.yaml", "meta.json", "metrics.csv", "rounds.csv", "checkpoints/policy_bc.pt"):
        assert (run / name).is_file(), name
    header = read_header(run / "checkpoints" / "policy.pt")
    assert header["player"] == "pursuer"
    assert header["train_config"]["dagger"]["rounds"] == 1
    assert "outcome_agreement" in header["metrics"]
    meta = json.loads((run / "meta.json").read_text())
    assert header["dataset"]["git_commit_at_start"] == meta["git_commit"]  # the code that ran, not at save
    strat = load_policy(run / "checkpoints" / "policy.pt", player="pursuer")
    rounds = tiny_runs["a"]["rounds"]
    cfg = load_distill_config(TINY, FAST)
    _, res = _imitation(cfg, cfg.eval.episodes, cfg.eval.seed, {"learned": strat})
    m = res["learned"]  # the reloaded checkpoint reproduces the run's numbers
    assert m["outcome_agreement"] == rounds[-1]["outcome_agreement"]
    assert m["heading_error_deg_mean"] == pytest.approx(rounds[-1]["heading_error_deg_mean"], rel=1e-9)


def test_untrained_policy_is_far_from_expert():
    """Sanity of the metric on the same scenarios: a random network is far from the 20-degree bound above."""
    cfg = load_distill_config(TINY, FAST)
    torch.manual_seed(0)
    net = HeadingPolicy(feature_dim("pursuer"), PolicyConfig((8,), "tanh"))
    m = _imitation(cfg, cfg.eval.episodes, cfg.eval.seed, {"random": PolicyStrategy(net, "pursuer")})[1]["random"]
    assert m["heading_error_deg_mean"] > 40.0


# ------------------------------------------------------------------------------------------ configs, CLI


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_configs_load(path):
    cfg = load_distill_config(path)
    assert cfg.player in ("pursuer", "evader")


@pytest.mark.parametrize(
    "override, key",
    [("player=referee", "player"), ("dagger.beta.decay=2", "dagger.beta.decay"), ("loss=l2", "loss"),
     ("val_fraction=0", "val_fraction"), ("dagger.max_samples=0", "dagger.max_samples"), ("bogus=1", "bogus"),
     ("augment_mirror=true", "augment_mirror"), ("policy.features=polar", "policy.features")],
)
def test_config_errors_name_the_key(override, key):
    with pytest.raises(ConfigError, match=f"^{key}"):
        load_distill_config(TINY, [override])


def test_cli_distill_and_evaluate(tmp_path, capsys):
    from learngame.cli import main

    out = tmp_path / "run"
    args = ["distill", "--config", str(TINY), "--out", str(out), "--set", "dagger.rounds=0", "--set",
            "bc_episodes=8", "--set", "eval.episodes=4", "--set", "epochs=2", "--set", "plots=false"]
    assert main(args) == 0
    ckpt = out / "checkpoints" / "policy.pt"
    assert ckpt.is_file()
    capsys.readouterr()
    assert main(["distill", "--config", str(TINY), "--evaluate", f"bc={ckpt}", "--episodes", "4"]) == 0
    text = capsys.readouterr().out
    assert "outcome agreement" in text and "| bc |" in text
    assert main(["distill", "--config", str(TINY), "--set", "dagger.rounds=-1"]) == 2
    assert "dagger.rounds" in capsys.readouterr().err


def test_heading_error_matches_arccos():
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(50, 2, generator=g), torch.randn(50, 2, generator=g)
    an, bn = a.numpy() / np.linalg.norm(a.numpy(), axis=1, keepdims=True), b.numpy() / np.linalg.norm(
        b.numpy(), axis=1, keepdims=True
    )
    ref = np.degrees(np.arccos(np.clip((an * bn).sum(1), -1, 1)))
    assert heading_error_deg(a, b).numpy() == pytest.approx(ref, abs=1e-3)
    assert math.isclose(float(heading_error_deg(torch.tensor([1.0, 0]), torch.tensor([-1.0, 0]))), 180.0)


def test_bc_from_generated_dataset(tmp_path):
    """BC can start from a `learngame generate` dataset: its decisions become the round-0 samples."""
    from learngame.data.records import load_dataset
    from learngame.game.config import GameConfig, StrategySpec
    from learngame.jobs.generate import GenerateConfig, generate

    cfg = load_distill_config(TINY, FAST + ["dagger.rounds=0", "eval.episodes=0"])
    game = GameConfig(scenario=cfg.scenario, pursuer=StrategySpec("pure_pursuit"), evader=StrategySpec("flee"),
                      distribution=cfg.distribution, seed=3)
    root = generate(GenerateConfig(game=game, episodes=10, batch_size=5, out=str(tmp_path / "data"), progress=False))
    steps = load_dataset(root)
    cfg.dataset = str(root)
    summary = distill(cfg, out=tmp_path / "run")
    r0 = summary["rounds"][0]
    assert r0["n_train"] + r0["n_val"] == steps.batch_size[0]
    assert summary["epochs"][1]["train_eval_loss"] < 0.7 * summary["epochs"][0]["train_eval_loss"]
    cfg.expert = StrategySpec("rhc")  # the dataset's pursuer is pure pursuit, not this expert
    with pytest.raises(ConfigError, match="^dataset"):
        distill(cfg, out=tmp_path / "run2")


def test_evader_against_learned_opponent(tiny_runs, tmp_path):
    """Per-player settings: train the evader (expert: flee) against the learned pursuer of the tiny run."""
    pursuer_ckpt = Path(tiny_runs["a"]["run_dir"]) / "checkpoints" / "policy.pt"
    cfg = load_distill_config(TINY, FAST + ["player=evader", "expert.strategy=flee",
                                            f"opponent.strategy=checkpoint:{pursuer_ckpt}"])
    summary = distill(cfg, out=tmp_path / "evader")
    assert read_header(Path(summary["checkpoints"]["final"]))["player"] == "evader"
    e = [x for x in summary["epochs"] if x["round"] == 0]
    assert min(x["val_heading_err_deg"] for x in e[1:]) < 0.5 * e[0]["val_heading_err_deg"]  # BC halves it
    assert summary["rounds"][-1]["heading_states"] > 0


def test_tensorboard_flag(tmp_path):
    import importlib.util

    cfg = load_distill_config(TINY, FAST + ["tensorboard=true", "dagger.rounds=0", "eval.episodes=0"])
    if importlib.util.find_spec("tensorboard") is None:
        with pytest.raises(ConfigError, match="^tensorboard"):
            distill(cfg, out=tmp_path / "tb")
    else:
        distill(cfg, out=tmp_path / "tb")
        assert any((tmp_path / "tb" / "tensorboard").rglob("events.*"))


def test_refit_from_saved_run_dataset(tiny_runs, tmp_path):
    """The relabelled samples of a run (dataset.pt) can seed a new run without calling the expert again."""
    saved = Path(tiny_runs["a"]["run_dir"]) / "dataset.pt"
    blob = torch.load(saved, weights_only=True)
    cfg = load_distill_config(TINY, FAST + ["dagger.rounds=0", "eval.episodes=0", f"dataset={saved}"])
    r0 = distill(cfg, out=tmp_path / "refit")["rounds"][0]
    assert r0["n_train"] + r0["n_val"] == blob["obs"].shape[0]
    assert r0["episodes_total"] == len(set(blob["episode"].tolist()))
    cfg = load_distill_config(TINY, FAST + ["player=evader", "expert.strategy=flee", "opponent.strategy=pure_pursuit",
                                            f"dataset={saved}"])
    with pytest.raises(ConfigError, match="^dataset"):
        distill(cfg, out=tmp_path / "wrong")


def test_truncated_saved_dataset_is_a_one_line_config_error(tiny_runs, tmp_path):
    saved = Path(tiny_runs["a"]["run_dir"]) / "dataset.pt"
    broken = tmp_path / "dataset.pt"
    broken.write_bytes(saved.read_bytes()[: saved.stat().st_size // 2])
    cfg = load_distill_config(TINY, FAST + ["dagger.rounds=0", "eval.episodes=0", f"dataset={broken}"])
    with pytest.raises(ConfigError, match="^dataset: cannot read") as err:
        distill(cfg, out=tmp_path / "run")
    assert "\n" not in str(err.value)


def test_expert_turns_and_chatter_metrics():
    from learngame.evaluation.imitation import CHATTER_DEG, expert_turns

    ang = torch.tensor([0.0, 10.0, 20.0, 120.0, 20.0, 0.0, 90.0])
    a = torch.stack([torch.cos(torch.deg2rad(ang)), torch.sin(torch.deg2rad(ang))], -1)
    row = torch.tensor([0, 0, 0, 0, 0, 1, 1])
    prev, nxt = expert_turns(a, row)
    torch.testing.assert_close(prev, torch.tensor([0.0, 10, 10, 100, 100, 0, 90]), atol=1e-4, rtol=0)
    torch.testing.assert_close(nxt, torch.tensor([10.0, 10, 100, 100, 0, 90, 0]), atol=1e-4, rtol=0)
    chatter = torch.maximum(prev, nxt) > CHATTER_DEG
    assert chatter.tolist() == [False, False, True, True, True, True, True]


def test_paired_evaluation_reports_expert_chatter():
    cfg = load_distill_config(TINY)
    res = _imitation(cfg, 8, 6, {"same": PurePursuit(), "bad": Reversed()})[1]
    m, bad = res["same"], res["bad"]
    # pure pursuit against a fleeing evader turns smoothly: nothing chatters, all states are "smooth"
    assert m["expert_chatter_frac"] == 0.0 and m["heading_error_deg_mean_smooth"] == pytest.approx(0.0, abs=1e-4)
    assert bad["heading_error_deg_mean_smooth"] == pytest.approx(180.0, abs=1e-3)


def test_los_policy_distills_from_a_generated_dataset(tmp_path):
    """policy.features=los: features and targets are recomputed from the stored information sets."""
    from learngame.game.config import GameConfig, StrategySpec
    from learngame.jobs.generate import GenerateConfig, generate

    cfg = load_distill_config(TINY, FAST + ["dagger.rounds=1", "dagger.episodes=4", "eval.episodes=4",
                                            "policy.features=los", "augment_mirror=true", "epochs=40", "patience=40"])
    game = GameConfig(scenario=cfg.scenario, pursuer=StrategySpec("pure_pursuit"), evader=StrategySpec("flee"),
                      distribution=cfg.distribution, seed=3)
    root = generate(GenerateConfig(game=game, episodes=10, batch_size=5, out=str(tmp_path / "data"), progress=False))
    cfg.dataset = str(root)
    summary = distill(cfg, out=tmp_path / "run")
    # pure pursuit is the +x axis of the los frame: the los policy learns it almost exactly
    assert summary["rounds"][-1]["val_heading_err_deg"] < 5.0
    assert summary["rounds"][-1]["heading_error_deg_mean"] < 5.0
    loaded = load_policy(summary["checkpoints"]["final"])
    assert loaded.net.cfg.features == "los"


def test_previous_actions_in_any_record_order():
    from learngame.training.samples import previous_actions

    ep = torch.tensor([0, 0, 0, 1, 1, 2])
    st = torch.tensor([0, 1, 2, 0, 1, 0])
    a = torch.arange(12, dtype=torch.float64).reshape(6, 2)
    perm = torch.tensor([4, 0, 5, 2, 1, 3])
    prev = previous_actions(a[perm], ep[perm], st[perm])
    want = torch.tensor([[0, 1], [2, 3], [6, 7]], dtype=torch.float64)  # prev of (0,1), (0,2), (1,1)
    assert torch.isnan(prev[[1, 2, 5]]).all()  # records (0,0), (2,0), (1,0)
    torch.testing.assert_close(prev[[4, 3, 0]], want)


def test_memory_policy_distills_and_dagger_runs(tmp_path):
    cfg = load_distill_config(TINY, FAST + ["policy.features=los", "policy.memory=true", "augment_mirror=true",
                                            "epochs=30", "patience=30", "eval.episodes=6"])
    summary = distill(cfg, out=tmp_path / "run")
    loaded = load_policy(summary["checkpoints"]["final"])
    assert loaded.uses_memory and loaded.net.in_dim == cfg_dim(cfg)
    assert summary["rounds"][-1]["heading_error_deg_mean"] < 5.0


def cfg_dim(cfg) -> int:
    from learngame.policies.features import policy_input_dim

    return policy_input_dim(cfg.player, cfg.policy.features, cfg.policy.memory)


def test_train_eval_subset_changes_no_weight_and_measures_a_subset():
    """The per-epoch training-split metrics on a strided subset: same weights and stopping epoch as the
    whole split (the monitor is the validation split), different train_eval numbers, the subset's size logged."""
    from tensordict import TensorDict

    from learngame.training.fit import OptimSettings, fit
    from learngame.training.losses import BCLoss

    g = torch.Generator().manual_seed(5)
    obs = torch.randn(600, 4, generator=g)
    target = torch.nn.functional.normalize(obs[:, :2] + 0.3 * torch.randn(600, 2, generator=g), dim=-1)
    data = TensorDict({"obs": obs, "target": target}, [600])
    out = []
    for samples in (0, 100):
        torch.manual_seed(0)
        net = torch.nn.Sequential(torch.nn.Linear(4, 16), torch.nn.Tanh(), torch.nn.Linear(16, 2))
        rows = fit(BCLoss(net), data[:500], data[500:], epochs=6, batch_size=64, optim=OptimSettings(lr=1e-2),
                   patience=2, min_delta=0.0, generator=torch.Generator().manual_seed(1), train_eval_samples=samples)
        out.append((rows, torch.cat([p.detach().flatten() for p in net.parameters()])))
    (full, w_full), (sub, w_sub) = out
    assert torch.equal(w_full, w_sub)
    assert [r["val_loss"] for r in full] == [r["val_loss"] for r in sub]
    assert full[-1]["n_train_eval"] == 500 and sub[-1]["n_train_eval"] == 100
    assert full[-1]["train_eval_loss"] != sub[-1]["train_eval_loss"]
