"""The batched torchrl env and the gymnasium views: specs, seeding, resets, gradients, info sets, rewards."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs, step_mdp

import learngame  # noqa: F401  (registers the gymnasium ids)
from learngame.envs.game_env import OBS_DIM, PursuitEvasionEnv, StrategyPolicy, policy_keys
from learngame.game.config import DistributionConfig, GameConfig, ScenarioConfig
from learngame.game.events import Outcome
from learngame.game.info import EVADER_KEYS, PURSUER_KEYS
from learngame.game.scenario import sample_params, scenario_params
from learngame.policies.features import FEATURE_NAMES
from learngame.strategies.base import Flee, PurePursuit

# Independent statement of the documented reward: the pursuer's terminal reward per outcome.
TERMINAL = {Outcome.capture: 1.0, Outcome.pursuer_collision: -1.0, Outcome.evader_collision: 1.0,
            Outcome.timeout: 0.0}


def _policy() -> StrategyPolicy:
    return StrategyPolicy(PurePursuit(), Flee())


@pytest.mark.parametrize("B", [1, 7, 64])
@pytest.mark.parametrize("dist", [False, True])
def test_check_env_specs(B, dist):
    env = PursuitEvasionEnv(batch_size=B, seed=1, distribution=DistributionConfig() if dist else None)
    check_env_specs(env, seed=0)
    td = env.reset()
    assert td.batch_size == torch.Size([B])
    assert td["pursuer", "observation"].shape == (B, OBS_DIM["pursuer"])
    assert td["evader", "observation"].shape == (B, OBS_DIM["evader"])
    assert set(td["pursuer", "info"].keys()) == set(PURSUER_KEYS)
    assert set(td["evader", "info"].keys()) == set(EVADER_KEYS)
    assert env.full_action_spec["pursuer", "action"].shape == (B, 2)


def test_check_env_specs_continuous_float64():
    env = PursuitEvasionEnv(batch_size=5, seed=2, event_mode="continuous", dtype="float64",
                            distribution=DistributionConfig())
    check_env_specs(env, seed=0)
    assert env.reset()["pursuer", "observation"].dtype == torch.float64


@pytest.mark.parametrize("env_id", ["learngame/Pursuer-v0", "learngame/Evader-v0"])
def test_gym_check_env(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value is.*")
        check_env(env.unwrapped, skip_render_check=False)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    # the paper's colours are in the frame: pure blue-ish (pursuer/nominal) and red-ish (evader/true) pixels
    assert ((frame[..., 2] > 150) & (frame[..., 0] < 80)).sum() > 20
    assert ((frame[..., 0] > 150) & (frame[..., 2] < 80)).sum() > 20
    env.close()


def test_gym_seeded_distribution_is_reproducible():
    env = gym.make("learngame/Pursuer-v0", distribution={}).unwrapped
    o1, _ = env.reset(seed=5)
    o2, _ = env.reset(seed=5)
    o3, _ = env.reset(seed=6)
    assert np.array_equal(o1, o2) and not np.array_equal(o1, o3)
    assert o1.dtype == np.float32 and o1.shape == (OBS_DIM["pursuer"],)


def _leaf_sums(td: TensorDict) -> dict:
    return {k: v.double().sum().item() for k, v in td.items(include_nested=True, leaves_only=True)}


def test_same_seed_same_rollout_different_seed_different_scenarios():
    def run(seed):
        # t_max = 1.5: every game ends (some early by collision) and is redrawn within the rollout
        env = PursuitEvasionEnv(ScenarioConfig(t_max=1.5), batch_size=16, seed=seed, distribution=DistributionConfig())
        return env.rollout(25, policy=_policy(), break_when_any_done=False)

    a, b, c = run(3), run(3), run(4)
    assert a["next", "done"].any()
    sa, sb = _leaf_sums(a), _leaf_sums(b)
    assert sa.keys() == sb.keys() and sa == sb
    for k, v in a.items(include_nested=True, leaves_only=True):
        assert torch.equal(v, b.get(k)), k
    assert not torch.equal(a["referee", "params", "x_w0"][:, 0], c["referee", "params", "x_w0"][:, 0])
    assert not torch.equal(a["referee", "params", "rho"][:, 0], c["referee", "params", "rho"][:, 0])


def test_fixed_scenario_matches_config():
    sc = ScenarioConfig()
    env = PursuitEvasionEnv(sc, batch_size=3, seed=0, dtype="float64")
    td = env.reset()
    ref = scenario_params(sc, 3)
    for k in ref.keys():
        assert torch.equal(td["referee", "params", k], ref[k]), k
    assert torch.equal(td["referee", "state", "x_p"], ref["x_p0"]) and torch.equal(td["referee", "state", "x_w"], ref["x_w0"])


def test_from_game_config():
    cfg = GameConfig(scenario=ScenarioConfig(event_mode="continuous"), distribution=DistributionConfig(), seed=7)
    env = PursuitEvasionEnv.from_config(cfg, batch_size=4)
    td = env.reset()
    assert env.event_mode == "continuous" and td["referee", "params", "rho"].dtype == torch.float64
    ref = sample_params(cfg.distribution, cfg.scenario, 4, torch.Generator().manual_seed(7))
    assert torch.equal(td["referee", "params", "x_w0"], ref["x_w0"]) and torch.equal(td["referee", "params", "rho"], ref["rho"])


def test_partial_reset_restarts_only_masked_games():
    env = PursuitEvasionEnv(batch_size=6, seed=0, distribution=DistributionConfig())
    td = env.reset()
    for _ in range(3):
        td["pursuer", "action"] = torch.tensor([[1.0, 0.0]]).expand(6, 2)
        td["evader", "action"] = torch.tensor([[0.0, 1.0]]).expand(6, 2)
        td = step_mdp(env.step(td))
    before = td.clone()
    mask = torch.tensor([True, False, True, False, False, True])
    td["_reset"] = mask.unsqueeze(-1)
    td = env.reset(td)
    keep = ~mask
    assert torch.equal(td["referee", "state", "step"], torch.where(mask, 0, 3))
    for key in (("referee", "state", "x_p"), ("referee", "state", "x_w"), ("referee", "params", "rho"), ("pursuer", "observation")):
        assert torch.equal(td[key][keep], before[key][keep]), key
    # restarted games start at their (new) initial positions with fresh draws from the distribution
    assert torch.equal(td["referee", "state", "x_p"][mask], td["referee", "params", "x_p0"][mask])
    assert torch.equal(td["referee", "state", "t"][mask], torch.zeros(3))
    assert not torch.equal(td["referee", "params", "x_w0"][mask], before["referee", "params", "x_w0"][mask])
    assert len(set(td["referee", "params", "x_w0"][mask][:, 0].tolist())) == 3  # each restarted game gets its own draw
    assert not td["done"].any()


def test_auto_reset_in_rollout():
    # Games end at different steps (collisions and timeouts), so the auto-resets are partial.
    env = PursuitEvasionEnv(ScenarioConfig(t_max=3.0), batch_size=8, seed=0, distribution=DistributionConfig())
    r = env.rollout(40, policy=_policy(), break_when_any_done=False)
    done = r["next", "done"].squeeze(-1)
    assert done.any() and not done.all(0).any()  # at least one partial reset
    step_next = r["referee", "state", "step"][:, 1:]
    expect = torch.where(done[:, :-1], 0, r["referee", "state", "step"][:, :-1] + 1)
    assert torch.equal(step_next, expect)
    # the terminal transitions are kept intact in "next"; new scenarios appear exactly after a done
    assert (r["next", "outcome"][done] != Outcome.running).all()
    assert torch.equal(r["next", "referee", "params", "x_w0"], r["referee", "params", "x_w0"])
    changed = (r["referee", "params", "x_w0"][:, 1:] != r["referee", "params", "x_w0"][:, :-1]).any(-1)
    assert torch.equal(changed, done[:, :-1])


def test_rollout_is_differentiable_to_first_actions():
    env = PursuitEvasionEnv(batch_size=3, seed=0, dtype="float64")
    base = _policy()

    def loss_of(a0: torch.Tensor) -> torch.Tensor:
        first = [True]

        def policy(td):
            td = base(td)
            if first[0]:
                td["pursuer", "action"] = a0
                first[0] = False
            return td

        r = env.rollout(10, policy=policy, break_when_any_done=False)
        assert (r["next", "outcome"] == Outcome.running).all()  # smooth: no event in the window
        last = r["next", "referee", "state"][:, -1]
        return torch.linalg.vector_norm(last["x_p"] - last["x_e"], dim=-1).sum()

    a0 = torch.tensor([[1.0, 0.3], [0.5, 0.5], [1.0, -1.0]], dtype=torch.float64, requires_grad=True)
    loss_of(a0).backward()
    g = a0.grad
    assert torch.isfinite(g).all() and (g.abs().sum(-1) > 1e-4).all()
    # against central finite differences of the same rollout
    h = 1e-6
    fd = torch.zeros_like(g)
    with torch.no_grad():
        for i, j in ((0, 0), (1, 1), (2, 0)):
            e = torch.zeros_like(a0)
            e[i, j] = h
            fd[i, j] = (loss_of(a0 + e) - loss_of(a0 - e)) / (2 * h)
    idx = ([0, 1, 2], [0, 1, 0])
    torch.testing.assert_close(g[idx], fd[idx], rtol=1e-5, atol=1e-7)


def test_pursuer_policy_keys_ignore_true_rho():
    # Obstacle far away: no collision, so the games differ only in the true rho, which the pursuer
    # must not see. Every key a pursuer policy may read (policy_keys) is bit-identical; the evader's
    # observation and the referee's true obstacle change (else the test could not fail).
    sc = ScenarioConfig(x_w0=(0.0, 8.0))
    params_a = scenario_params(sc, 2, dtype=torch.float32)
    params_b = params_a.clone()
    params_b["rho"] = params_b["rho"] + torch.tensor([0.2, -0.1])
    env = PursuitEvasionEnv(sc, batch_size=2, seed=0)
    runs = []
    for params in (params_a, params_b):
        td = env.reset(TensorDict({"referee": {"params": params}}, batch_size=[2]))
        runs.append(env.rollout(30, policy=_policy(), tensordict=td, auto_reset=False, break_when_any_done=False))
    a, b = runs
    assert (a["next", "outcome"] == Outcome.running).all() and (b["next", "outcome"] == Outcome.running).all()
    keys = policy_keys("pursuer")
    assert {k for k in keys if isinstance(k, tuple) and k[1] == "info"} == {("pursuer", "info", k) for k in PURSUER_KEYS}
    for root in ((), ("next",)):
        for k in keys:
            key = (*root, *k) if isinstance(k, tuple) else (*root, k)
            assert torch.equal(a[key], b[key]), key
    assert not torch.equal(a["evader", "observation"], b["evader", "observation"])
    assert not torch.equal(a["next", "referee", "state", "x_w"], b["next", "referee", "state", "x_w"])
    # the truth lives only in the evader's group and the referee's: nothing else at the root carries rho
    rho_leaves = [k for k in a.keys(include_nested=True, leaves_only=True)
                  if (k[-1] if isinstance(k, tuple) else k) in ("rho", "x_w")]
    groups = {k[1] if k[0] == "next" else k[0] for k in rho_leaves}
    assert groups == {"evader", "referee"}, rho_leaves
    assert set(env.group_map) == {"pursuer", "evader"} and "referee" not in env.group_map


def test_rand_action_and_bounded_action_spec_match_gymnasium():
    env = PursuitEvasionEnv(batch_size=4, seed=0)
    a = env.rand_action()  # without a TensorDict (torchrl's default crashed on a batched env)
    for p in ("pursuer", "evader"):
        act = a[p, "action"]
        assert act.shape == (4, 2) and env.full_action_spec[p, "action"].is_in(act)
        assert float(act.abs().max()) <= 1.0
    assert env.group_map == {"pursuer": ["pursuer"], "evader": ["evader"]}
    td = env.rand_action(env.reset())
    assert td["pursuer", "action"].shape == (4, 2) and ("referee", "params", "rho") in td.keys(include_nested=True)
    r = env.rollout(5)  # a random-policy rollout uses rand_action
    assert r.batch_size == (4, 5)
    spec = env.full_action_spec["pursuer", "action"]
    box = gym.make("learngame/Pursuer-v0").unwrapped.action_space
    np.testing.assert_array_equal(spec.space.low[0].numpy(), box.low)
    np.testing.assert_array_equal(spec.space.high[0].numpy(), box.high)
    # the strategies' velocities become unit headings, inside the bounds; the env restores the speed
    r = env.rollout(5, policy=_policy())
    assert spec.is_in(r["pursuer", "action"][:, 0]) and spec.is_in(r["evader", "action"][:, 0])
    torch.testing.assert_close(torch.linalg.vector_norm(r["pursuer", "action"], dim=-1), torch.ones(4, 5))
    dx = r["next", "referee", "state", "x_p"] - r["referee", "state", "x_p"]
    torch.testing.assert_close(torch.linalg.vector_norm(dx, dim=-1), torch.full((4, 5), 0.1))  # u_c dt


def test_gym_view_honours_device():
    env = gym.make("learngame/Pursuer-v0", device="cpu", opponent="rhc", opponent_settings={"N": 3}).unwrapped
    env.reset(seed=0)
    assert env.device == torch.device("cpu") and env.params["x_p0"].device.type == "cpu"
    obs, *_ = env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert obs.dtype == np.float32


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_gym_view_on_cuda_matches_cpu():
    out = {}
    for dev in ("cpu", "cuda"):
        env = gym.make("learngame/Pursuer-v0", device=dev).unwrapped
        obs, _ = env.reset(seed=0)
        assert env.state["x_p"].device.type == dev
        for _ in range(5):
            obs, *_ = env.step(obs[0:2])
        out[dev] = obs
    np.testing.assert_allclose(out["cuda"], out["cpu"], atol=1e-5)


def test_observation_is_the_policy_features_of_the_info_set():
    env = PursuitEvasionEnv(batch_size=2, seed=0, distribution=DistributionConfig())
    td = env.rollout(5, policy=_policy())[:, -1]
    for player in ("pursuer", "evader"):
        obs, info = td[player, "observation"], td[player, "info"]
        names = FEATURE_NAMES[player]
        assert obs.shape[-1] == len(names)
        for k in ("t", "r_o", "eps", "u_c", "v_c", "dt"):
            torch.testing.assert_close(obs[:, names.index(k)], info[k].to(obs.dtype))
    p = td["pursuer", "info"]
    x_w_nom = p["x_w0"] + p["rho_bar"] * p["t"].unsqueeze(-1)
    i = FEATURE_NAMES["pursuer"].index("dx_w_nom_1")
    torch.testing.assert_close(td["pursuer", "observation"][:, i : i + 2], x_w_nom - p["x_p"])


def test_rewards_zero_sum_and_returns():
    # Default scenario, pure pursuit vs flee: the pursuer runs into the true obstacle (Fig. DOC_colli).
    env = PursuitEvasionEnv(batch_size=2, seed=0, dtype="float64")
    r = env.rollout(60, policy=_policy(), break_when_any_done=True)
    rp, re = r["next", "pursuer", "reward"], r["next", "evader", "reward"]
    assert torch.equal(re, -rp)
    out = int(r["next", "outcome"][0, -1])
    t_end = float(r["next", "referee", "state", "t"][0, -1])
    assert out == Outcome.pursuer_collision and bool(r["next", "terminated"][0, -1])
    assert rp[0].sum().item() == pytest.approx(TERMINAL[Outcome(out)] - t_end / 20.0, abs=1e-12)
    # timeout: a pursuer who runs away; return is exactly -1 (the whole horizon's time cost)
    env = PursuitEvasionEnv(ScenarioConfig(t_max=2.0), batch_size=1, seed=0, dtype="float64")
    td = env.reset()
    total = 0.0
    for _ in range(40):
        td["pursuer", "action"] = torch.tensor([[-1.0, 0.0]], dtype=torch.float64)  # runs away
        td["evader", "action"] = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
        td = env.step(td)
        total += td["next", "pursuer", "reward"].item()
        done = bool(td["next", "done"])
        td = step_mdp(td)
        if done:
            break
    assert int(td["outcome"]) == Outcome.timeout and bool(td["truncated"]) and not bool(td["terminated"])
    assert total == pytest.approx(-1.0, abs=1e-9)


def test_gym_view_matches_batched_env():
    # The pursuer view driven by pure pursuit (from its own observation) == the torchrl env under the
    # same strategies: same rewards, same outcome.
    env = gym.make("learngame/Pursuer-v0").unwrapped
    obs, _ = env.reset(seed=0)
    rewards = []
    for _ in range(60):
        obs, rew, term, trunc, info = env.step(obs[0:2])  # dx_e = x_e - x_p: pure pursuit heading
        rewards.append(rew)
        if term or trunc:
            break
    tenv = PursuitEvasionEnv(batch_size=1, seed=0, dtype="float64")
    r = tenv.rollout(60, policy=_policy(), break_when_any_done=True)
    np.testing.assert_allclose(rewards, r["next", "pursuer", "reward"][0, :, 0].numpy(), atol=1e-6)
    assert info["outcome"] == "pursuer_collision"
    ev = gym.make("learngame/Evader-v0").unwrapped
    ev.reset(seed=0)
    _, rew_e, *_ = ev.step(np.array([1.0, 0.0], dtype=np.float32))
    assert rew_e == pytest.approx(1.0 * 0.1 / 20.0)  # the evader earns the pursuer's time cost


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_env_on_cuda_matches_cpu():
    kw = dict(batch_size=8, seed=0, distribution=DistributionConfig())
    cpu = PursuitEvasionEnv(**kw).rollout(20, policy=_policy(), break_when_any_done=False)
    env = PursuitEvasionEnv(device="cuda", **kw)
    assert env.full_action_spec["pursuer", "action"].device.type == "cuda"
    check_env_specs(env, seed=0)
    env.set_seed(0)
    gpu = PursuitEvasionEnv(device="cuda", **kw).rollout(20, policy=_policy(), break_when_any_done=False)
    torch.testing.assert_close(gpu["next", "referee", "state", "x_p"].cpu(), cpu["next", "referee", "state", "x_p"], rtol=1e-5, atol=1e-5)
