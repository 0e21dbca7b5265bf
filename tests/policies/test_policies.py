"""Learned policies: features from the information set only, heading MLP, Strategy use, safe checkpoints."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

import learngame
from learngame.game.config import DistributionConfig, ScenarioConfig
from learngame.game.info import EVADER_KEYS, PURSUER_KEYS, evader_info, pursuer_info
from learngame.game.referee import initial_state, referee_step
from learngame.game.scenario import sample_params
from learngame.infra.config import ConfigError
from learngame.policies import (
    CheckpointError,
    HeadingPolicy,
    PolicyConfig,
    PolicyStrategy,
    evader_features,
    feature_dim,
    feature_names,
    load_policy,
    normalization_stats,
    pursuer_features,
    read_header,
    save_policy,
)
from learngame.policies import checkpoint as ckpt_mod
from learngame.simulate import simulate
from learngame.strategies.base import Flee, PurePursuit
from learngame.strategies.registry import make_strategy


def _params(B: int = 16, seed: int = 0) -> TensorDict:
    return sample_params(DistributionConfig(), ScenarioConfig(), B, torch.Generator().manual_seed(seed))


def _state(params: TensorDict, steps: int = 7) -> TensorDict:
    """A mid-game state (t > 0) reached by pure pursuit vs flee."""
    state = initial_state(params)
    for _ in range(steps):
        state = referee_step(state, params, PurePursuit()(pursuer_info(state, params)), Flee()(evader_info(state, params)))
    return state


def _policy(player: str, hidden=(32, 16), activation: str = "tanh", seed: int = 1) -> HeadingPolicy:
    torch.manual_seed(seed)
    net = HeadingPolicy(feature_dim(player), PolicyConfig(hidden, activation))
    f = (pursuer_features if player == "pursuer" else evader_features)(
        (pursuer_info if player == "pursuer" else evader_info)(_state(_params(64, 3)), _params(64, 3))
    )
    net.set_normalization(*normalization_stats(f))
    return net


# ------------------------------------------------------------------------------------------------
# Features
# ------------------------------------------------------------------------------------------------


def _by_name(player: str, f: torch.Tensor) -> dict[str, np.ndarray]:
    return {n: f[..., i].numpy() for i, n in enumerate(feature_names(player))}


def test_pursuer_features_match_hand_computation():
    params = _params(8)
    state = _state(params)
    info = pursuer_info(state, params)
    f = pursuer_features(info.select(*PURSUER_KEYS))  # only the pursuer's keys exist: nothing else can be read
    assert f.shape == (8, feature_dim("pursuer")) and f.dtype == torch.float64
    got = _by_name("pursuer", f)
    for b in range(8):
        xp, xe = info["x_p"][b].numpy(), info["x_e"][b].numpy()
        t, r_o = float(info["t"][b]), float(info["r_o"][b])
        rb = info["rho_bar"][b].numpy()
        xw = info["x_w0"][b].numpy() + rb * t  # nominal obstacle
        d = xp - xw
        g = r_o**2 - d @ d
        s = 1.0 / (1.0 + math.exp(-min(g, 0.0)))
        gam = s * (1.0 - s)  # logistic relevance, clamped at z > 0
        if bool(info["polar"][b]):
            sp, psi = np.hypot(*rb), math.atan2(rb[1], rb[0])
            Sg = np.array([2 * t * (d[1] * math.sin(psi) + d[0] * math.cos(psi)),
                           2 * sp * t * (d[1] * math.cos(psi) - d[0] * math.sin(psi))])
        else:
            Sg = 2 * t * d
        Q = info["Q"][b].numpy()
        np.testing.assert_allclose([got["dx_e_1"][b], got["dx_e_2"][b]], xe - xp, atol=1e-12)
        np.testing.assert_allclose(got["dist_e"][b], np.linalg.norm(xe - xp), atol=1e-12)
        np.testing.assert_allclose([got["los_e_1"][b], got["los_e_2"][b]], (xe - xp) / np.linalg.norm(xe - xp))
        np.testing.assert_allclose([got["dx_w_nom_1"][b], got["dx_w_nom_2"][b]], xw - xp, atol=1e-12)
        np.testing.assert_allclose(got["clear_w_nom"][b], np.linalg.norm(d) - r_o, atol=1e-12)
        np.testing.assert_allclose(got["g_nom"][b], g, atol=1e-12)
        np.testing.assert_allclose([got["S_gamma_1"][b], got["S_gamma_2"][b]], gam * Sg, rtol=1e-10, atol=1e-15)
        np.testing.assert_allclose(got["risk_rate"][b], gam**2 * Sg @ Q @ Sg, rtol=1e-10, atol=1e-18)
        np.testing.assert_allclose([got["Q_11"][b], got["Q_12"][b], got["Q_22"][b]], [Q[0, 0], Q[0, 1], Q[1, 1]])
        np.testing.assert_array_equal([got["mask_1"][b], got["mask_2"][b]], np.diag(Q) > 0)
        assert got["polar"][b] == float(info["polar"][b]) and got["t"][b] == t


def test_evader_features_match_hand_computation():
    params = _params(8)
    state = _state(params)
    info = evader_info(state, params)
    f = evader_features(info.select(*EVADER_KEYS))
    assert f.shape == (8, feature_dim("evader"))
    got = _by_name("evader", f)
    xw_true = state["x_w"].numpy()  # the referee's own obstacle position: an independent path
    xw_nom = (params["x_w0"] + params["rho_bar"] * state["t"][:, None]).numpy()
    xp, xe, r_o = state["x_p"].numpy(), state["x_e"].numpy(), params["r_o"].numpy()
    np.testing.assert_allclose(np.stack([got["dx_w_1"], got["dx_w_2"]], -1), xw_true - xe, atol=1e-12)
    np.testing.assert_allclose(got["clear_w"], np.linalg.norm(xw_true - xe, axis=-1) - r_o, atol=1e-12)
    np.testing.assert_allclose(np.stack([got["dpw_nom_1"], got["dpw_nom_2"]], -1), xw_nom - xp, atol=1e-12)
    np.testing.assert_allclose(np.stack([got["dpw_1"], got["dpw_2"]], -1), xw_true - xp, atol=1e-12)
    np.testing.assert_allclose(np.stack([got["rho_1"], got["rho_2"]], -1), params["rho"].numpy())


def test_features_are_batched_over_leading_dims():
    params = _params(12)
    info = pursuer_info(_state(params), params)
    flat = pursuer_features(info)
    assert torch.equal(pursuer_features(info.reshape(3, 4)), flat.reshape(3, 4, -1))
    einfo = evader_info(_state(params), params)
    assert torch.equal(evader_features(einfo.reshape(2, 6)), evader_features(einfo).reshape(2, 6, -1))


def test_pursuer_features_ignore_everything_outside_his_information_set():
    params = _params(8)
    state = _state(params)
    info = pursuer_info(state, params)
    spy = info.clone()
    spy["rho"] = torch.full((8, 2), 123.0, dtype=torch.float64)  # planted: must never be read
    spy["x_w"] = torch.full((8, 2), -7.0, dtype=torch.float64)
    assert torch.equal(pursuer_features(spy), pursuer_features(info))
    with pytest.raises(KeyError):  # and a missing pursuer key is an error, not a silent default
        pursuer_features(info.exclude("rho_bar"))


def test_learned_pursuer_action_unchanged_when_only_true_rho_changes():
    params = _params(16)
    state = _state(params)
    other = params.clone()
    other["rho"] = params["rho"] + torch.tensor([0.3, -0.2], dtype=torch.float64)
    p_pol = PolicyStrategy(_policy("pursuer"), "pursuer")
    e_pol = PolicyStrategy(_policy("evader"), "evader")
    assert torch.equal(p_pol(pursuer_info(state, params)), p_pol(pursuer_info(state, other)))
    # the evader does see rho, so the same perturbation must move her action (the check can fail)
    assert not torch.allclose(e_pol(evader_info(state, params)), e_pol(evader_info(state, other)))


# ------------------------------------------------------------------------------------------------
# Network and strategy
# ------------------------------------------------------------------------------------------------


def test_policy_config_validation():
    with pytest.raises(ConfigError, match="policy.activation"):
        HeadingPolicy(5, PolicyConfig((8,), "sigmoidish"))
    with pytest.raises(ConfigError, match=r"policy.hidden\[1\]"):
        HeadingPolicy(5, PolicyConfig((8, 0)))


def test_heading_is_unit_and_normalisation_is_stored():
    net = HeadingPolicy(4, PolicyConfig((16,), "relu"))
    x = torch.randn(50, 4)
    h = net(x)
    assert h.shape == (50, 2)
    torch.testing.assert_close(torch.linalg.vector_norm(h, dim=-1), torch.ones(50))
    mean, std = torch.tensor([1.0, -2.0, 0.5, 3.0]), torch.tensor([2.0, 0.5, 1.0, 4.0])
    ref = net(x)  # identity normalisation
    net.set_normalization(mean, std)
    torch.testing.assert_close(net(x * std + mean), ref)
    sd = net.state_dict()
    assert torch.equal(sd["obs_mean"], mean) and torch.equal(sd["obs_std"], std)
    m, s = normalization_stats(torch.tensor([[1.0, 5.0], [3.0, 5.0]]))
    torch.testing.assert_close(m, torch.tensor([2.0, 5.0], dtype=torch.float64))
    torch.testing.assert_close(s, torch.tensor([1.0, 1e-6], dtype=torch.float64))  # constant column: floored


def test_policy_strategy_speed_dtype_and_tensordict_module():
    params = _params(10)
    state = _state(params)
    for player, info, speed in (
        ("pursuer", pursuer_info(state, params), params["u_c"]),
        ("evader", evader_info(state, params), params["v_c"]),
    ):
        pol = PolicyStrategy(_policy(player), player)
        out = pol.act(info)
        a = out["action"]
        assert a.shape == (10, 2) and a.dtype == torch.float64 and not a.requires_grad
        torch.testing.assert_close(torch.linalg.vector_norm(a, dim=-1), speed)
        mod = pol.net.as_tensordict_module((player, "obs"), (player, "heading"))  # the raw network
        td = TensorDict({(player, "obs"): pol.features(info).float()}, [10])
        mod(td)
        torch.testing.assert_close(td[(player, "heading")].double() * speed[:, None], a)
        env_td = TensorDict({(player, "info"): info}, [10])  # the env's keys -> world-frame action
        pol.as_tensordict_module()(env_td)
        torch.testing.assert_close(env_td[(player, "action")], a)


def test_policy_plays_a_closed_loop_game():
    params = _params(6)
    traj = simulate(params, PolicyStrategy(_policy("pursuer"), "pursuer"), Flee())
    assert traj.batch_size[0] == 6
    u = traj["u"][:, :-1]
    moving = traj["outcome"][:, :-1] == 0
    torch.testing.assert_close(torch.linalg.vector_norm(u, dim=-1)[moving], params["u_c"][:, None].expand_as(moving)[moving])


# ------------------------------------------------------------------------------------------------
# Checkpoints
# ------------------------------------------------------------------------------------------------


def _save(tmp_path: Path, player: str = "pursuer", name: str = "p.pt", **kw) -> tuple[Path, HeadingPolicy]:
    net = _policy(player, **kw)
    path = save_policy(tmp_path / name, net, player=player, train_config={"lr": 1e-3}, dataset={"path": "x"},
                       metrics={"val_heading_deg": 2.5})
    return path, net


def test_checkpoint_round_trip_gives_identical_actions(tmp_path):
    params = _params(32)
    state = _state(params)
    for player, info_fn in (("pursuer", pursuer_info), ("evader", evader_info)):
        path, net = _save(tmp_path, player, f"{player}.pt", hidden=(24, 24, 8), activation="silu")
        before = PolicyStrategy(net, player)(info_fn(state, params))
        loaded = load_policy(path)
        assert loaded.player == player and loaded.net.cfg == PolicyConfig((24, 24, 8), "silu")
        assert torch.equal(loaded(info_fn(state, params)), before)
        assert torch.equal(learngame.load_policy(path, device="cpu")(info_fn(state, params)), before)
        strat = make_strategy(player, f"checkpoint:{path}")
        assert torch.equal(strat(info_fn(state, params)), before)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evader.pt", "pursuer.pt"]  # no temp files left


def test_checkpoint_header_contents(tmp_path):
    path, net = _save(tmp_path)
    h = read_header(path)
    assert h["format_version"] == ckpt_mod.FORMAT_VERSION == 2 and h["player"] == "pursuer"
    assert set(h["tensors"]) == set(net.state_dict())
    assert h["architecture"] == {"class": "HeadingPolicy", "hidden": [32, 16], "activation": "tanh", "out_dim": 2,
                                 "dtype": "float32", "features": "world", "memory": False}
    assert h["in_dim"] == feature_dim("pursuer") and h["feature_names"] == list(feature_names("pursuer"))
    assert h["info_keys"] == list(PURSUER_KEYS) and "rho" not in h["info_keys"]
    np.testing.assert_allclose(h["normalization"]["mean"], net.obs_mean.numpy(), rtol=1e-6)
    assert h["train_config"] == {"lr": 1e-3} and h["metrics"] == {"val_heading_deg": 2.5}
    assert set(h["provenance"]) >= {"git_commit", "versions", "created"} and "torch" in h["provenance"]["versions"]
    json.dumps(h)


def test_make_strategy_rejects_checkpoint_of_the_other_player(tmp_path):
    path, _ = _save(tmp_path)
    with pytest.raises(ConfigError, match="evader.strategy: checkpoint holds a pursuer policy"):
        make_strategy("evader", f"checkpoint:{path}")


def test_save_is_atomic_when_writing_fails(tmp_path, monkeypatch):
    path, net = _save(tmp_path)
    original = path.read_bytes()

    def boom(obj, f, *a, **k):
        f.write(b"partial garbage")
        raise OSError("disk full")

    monkeypatch.setattr(ckpt_mod.torch, "save", boom)
    with pytest.raises(OSError, match="disk full"):
        save_policy(path, net, player="pursuer")
    assert path.read_bytes() == original  # the old checkpoint is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["p.pt"]  # and the temp file is gone


def _write_payload(path: Path, header: dict | None, state: dict, fmt: str = "learngame-policy") -> Path:
    """A consistently hashed (format 2) file of ``header`` and ``state``: only the checks behind the hashes act."""
    payload = {"format": fmt, "state_dict": state}
    if header is not None:
        payload = dict(ckpt_mod.make_payload(header, state), format=fmt)
    torch.save(payload, path)
    return path


def _expect_error(path: Path, pattern: str, **kw) -> str:
    with pytest.raises(CheckpointError, match=pattern) as exc:
        load_policy(path, **kw)
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg and len(msg) < 400
    return msg


def test_corrupt_checkpoints_give_one_line_errors(tmp_path):
    good, net = _save(tmp_path)
    data = good.read_bytes()
    header = read_header(good)
    state = {k: v.clone() for k, v in net.state_dict().items()}

    (tmp_path / "trunc.pt").write_bytes(data[: len(data) // 2])
    _expect_error(tmp_path / "trunc.pt", "truncated or corrupt")
    (tmp_path / "garbage.pt").write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8)))
    _expect_error(tmp_path / "garbage.pt", "not a torch checkpoint")
    (tmp_path / "empty.pt").write_bytes(b"")
    _expect_error(tmp_path / "empty.pt", "empty")
    _expect_error(tmp_path / "missing.pt", "not found")

    _expect_error(good, "wrong player: checkpoint holds a pursuer policy, a evader one was requested", player="evader")
    assert load_policy(good, player="pursuer").player == "pursuer"

    wide = dict(header, architecture=dict(header["architecture"], hidden=[64, 16]))
    _expect_error(_write_payload(tmp_path / "arch.pt", wide, state), r"architecture mismatch.*hidden=\[64, 16\]")
    deeper = dict(header, architecture=dict(header["architecture"], hidden=[32, 16, 16]))
    _expect_error(_write_payload(tmp_path / "deep.pt", deeper, state), "architecture mismatch.*missing")
    bad_act = dict(header, architecture=dict(header["architecture"], activation="swish3"))
    _expect_error(_write_payload(tmp_path / "act.pt", bad_act, state), "invalid architecture")

    v3 = {"format": "learngame-policy", "header_json": json.dumps(dict(header, format_version=3)), "state_dict": state}
    torch.save(v3, tmp_path / "v3.pt")
    _expect_error(tmp_path / "v3.pt", "unsupported checkpoint format version 3")
    lacking = {k: v for k, v in header.items() if k not in ("player", "normalization")}
    _expect_error(_write_payload(tmp_path / "nofield.pt", lacking, state), "lacks field.*player, normalization")
    no_arch_field = dict(header, architecture={k: v for k, v in header["architecture"].items() if k != "activation"})
    _expect_error(_write_payload(tmp_path / "noarch.pt", no_arch_field, state), "architecture lacks field.*activation")
    _expect_error(_write_payload(tmp_path / "nohdr.pt", None, state), "not a learngame policy checkpoint")
    _expect_error(_write_payload(tmp_path / "foreign.pt", header, state, fmt="other"), "not a learngame policy")
    n1 = header["in_dim"] + 1
    other_feat = dict(header, in_dim=n1, normalization={"mean": [0.0] * n1, "std": [1.0] * n1})
    _expect_error(_write_payload(tmp_path / "feat.pt", other_feat, state), "features do not match")
    norm = dict(header, normalization={"mean": [0.0] * header["in_dim"], "std": [1.0] * header["in_dim"]})
    _expect_error(_write_payload(tmp_path / "norm.pt", norm, state), "normalization disagrees")
    nan_state = dict(state, **{"mlp.0.weight": state["mlp.0.weight"] * float("nan")})
    _expect_error(_write_payload(tmp_path / "nan.pt", header, nan_state), "non-finite")
    with pytest.raises(CheckpointError, match="truncated"):
        read_header(tmp_path / "trunc.pt")


class _Evil:  # a pickled object: weights_only loading must refuse to construct it
    def __reduce__(self):
        return (print, ("executed!",))


def test_loading_uses_weights_only(tmp_path):
    good, net = _save(tmp_path)
    header = read_header(good)
    path = tmp_path / "evil.pt"
    torch.save({"format": "learngame-policy", "header_json": json.dumps(header),
                "state_dict": net.state_dict(), "extra": _Evil()}, path)
    msg = _expect_error(path, "pickled Python objects, refused by weights_only loading")
    assert "print" in msg


# ------------------------------------------------------------------------------------------------
# Line-of-sight (rotation-equivariant) features
# ------------------------------------------------------------------------------------------------


def _rotate_scene(params: TensorDict, state: TensorDict, phi: float) -> tuple[TensorDict, TensorDict]:
    """The same game seen in axes rotated by ``phi``: every vector rotated, the Cartesian Q as R Q R^T."""
    c, s = math.cos(phi), math.sin(phi)
    R = torch.tensor([[c, -s], [s, c]], dtype=torch.float64)
    p, st = params.clone(), state.clone()
    for k in ("x_p0", "x_e0", "x_w0", "rho", "rho_bar"):
        p[k] = p[k] @ R.T
    for k in ("x_p", "x_e"):
        st[k] = st[k] @ R.T
    cart = ~p["polar"].bool()
    p["Q"] = torch.where(cart[:, None, None], R @ p["Q"] @ R.T, p["Q"])
    return p, st


def _full_q(params: TensorDict) -> TensorDict:
    """Non-diagonal Q on every row, so that the Cartesian rotation R Q R^T matters."""
    p = params.clone()
    p["Q"] = torch.tensor([[0.9, 0.3], [0.3, 0.4]], dtype=torch.float64).expand(p.batch_size[0], 2, 2).clone()
    p["polar"] = torch.arange(p.batch_size[0]) % 2 == 0
    return p


@pytest.mark.parametrize("player", ["pursuer", "evader"])
def test_los_features_are_rotation_invariant_and_the_policy_equivariant(player):
    from learngame.policies.features import features_for

    params = _full_q(_params(24, 5))
    state = _state(params)
    info_of = pursuer_info if player == "pursuer" else evader_info
    torch.manual_seed(0)
    net = HeadingPolicy(feature_dim(player, "los"), PolicyConfig((16,), "tanh", "los")).double()
    pol = PolicyStrategy(net, player)
    f0 = features_for(player, info_of(state, params), "los")
    a0 = pol(info_of(state, params))
    for phi in (0.7, -2.4):
        p, st = _rotate_scene(params, state, phi)
        torch.testing.assert_close(features_for(player, info_of(st, p), "los"), f0, atol=1e-10, rtol=1e-10)
        c, s = math.cos(phi), math.sin(phi)
        R = torch.tensor([[c, -s], [s, c]], dtype=torch.float64)
        torch.testing.assert_close(pol(info_of(st, p)), a0 @ R.T, atol=1e-10, rtol=1e-10)
        # the world features do change under the rotation (the invariance check above can fail)
        assert not torch.allclose(features_for(player, info_of(st, p)), features_for(player, info_of(state, params)))


def test_frame_round_trip_and_los_risk_rate_matches_world():
    from learngame.policies.features import from_frame, pursuer_features_los, to_frame

    g = torch.Generator().manual_seed(0)
    v = torch.randn(50, 2, dtype=torch.float64, generator=g)
    e = torch.nn.functional.normalize(torch.randn(50, 2, dtype=torch.float64, generator=g), dim=-1)
    torch.testing.assert_close(from_frame(to_frame(v, e), e), v)
    torch.testing.assert_close(to_frame(e, e), torch.tensor([[1.0, 0.0]], dtype=torch.float64).expand(50, 2))
    params = _full_q(_params(16, 2))
    info = pursuer_info(_state(params), params)
    los, world = pursuer_features_los(info), pursuer_features(info)
    n_los, n_w = feature_names("pursuer", "los"), feature_names("pursuer")
    # the risk rate S^T Q S is frame independent; the los columns reproduce it from the rotated S and Q
    S = los[:, [n_los.index("S_gamma_los_1"), n_los.index("S_gamma_los_2")]]
    q11, q12, q22 = (los[:, n_los.index(k)] for k in ("Q_los_11", "Q_los_12", "Q_los_22"))
    rate = q11 * S[:, 0] ** 2 + 2 * q12 * S[:, 0] * S[:, 1] + q22 * S[:, 1] ** 2
    torch.testing.assert_close(rate, world[:, n_w.index("risk_rate")])
    torch.testing.assert_close(los[:, n_los.index("dist_e")], world[:, n_w.index("dist_e")])


def test_los_checkpoint_round_trip_and_kind_mismatch(tmp_path):
    torch.manual_seed(3)
    net = HeadingPolicy(feature_dim("pursuer", "los"), PolicyConfig((8,), "silu", "los"))
    path = save_policy(tmp_path / "los.pt", net, player="pursuer")
    loaded = load_policy(path)
    assert loaded.net.cfg.features == "los" and read_header(path)["architecture"]["features"] == "los"
    params = _params(9, 4)
    info = pursuer_info(_state(params), params)
    assert torch.equal(loaded(info), PolicyStrategy(net, "pursuer")(info))
    # a header that claims world features for this state dict is refused with one line
    payload = torch.load(path, weights_only=True)
    header = json.loads(payload["header_json"])
    header["architecture"]["features"] = "world"
    payload["header_json"] = json.dumps(header)
    torch.save(payload, tmp_path / "edited.pt")
    with pytest.raises(CheckpointError, match="header does not match its SHA-256"):
        load_policy(tmp_path / "edited.pt")
    torch.save(ckpt_mod.make_payload(header, payload["state_dict"]), tmp_path / "bad.pt")  # re-hashed edit
    with pytest.raises(CheckpointError, match="features do not match"):
        load_policy(tmp_path / "bad.pt")
    header["architecture"]["features"] = "polar-ish"
    torch.save(ckpt_mod.make_payload(header, payload["state_dict"]), tmp_path / "bad2.pt")
    with pytest.raises(CheckpointError, match="unknown feature kind"):
        load_policy(tmp_path / "bad2.pt")
    with pytest.raises(ConfigError, match="policy.features"):
        PolicyConfig((8,), "tanh", "sideways").validate()


@pytest.mark.parametrize("player", ["pursuer", "evader"])
def test_mirror_signs_reflect_the_scene(player):
    """Reflecting the whole game across the x-axis (Q -> F Q F) equals flipping the mirror_signs columns."""
    from learngame.policies.features import features_for, mirror_signs

    params = _full_q(_params(24, 8))
    state = _state(params)
    F = torch.tensor([1.0, -1.0], dtype=torch.float64)
    p, st = params.clone(), state.clone()
    for k in ("x_p0", "x_e0", "x_w0", "rho", "rho_bar"):
        p[k] = p[k] * F
    for k in ("x_p", "x_e"):
        st[k] = st[k] * F
    p["Q"] = p["Q"] * torch.outer(F, F)
    info_of = pursuer_info if player == "pursuer" else evader_info
    f, f_ref = features_for(player, info_of(state, params), "los"), features_for(player, info_of(st, p), "los")
    signs = mirror_signs(player).double()
    assert (signs < 0).sum() >= 2
    torch.testing.assert_close(f_ref, f * signs, atol=1e-10, rtol=1e-10)
    assert not torch.allclose(f_ref, f)  # the reflection does change the features
    with pytest.raises(ValueError, match="line-of-sight"):
        mirror_signs(player, "world")


# ------------------------------------------------------------------------------------------------
# Policies with memory (own previous command)
# ------------------------------------------------------------------------------------------------


def _memory_policy(player: str = "pursuer", kind: str = "los", seed: int = 2) -> PolicyStrategy:
    from learngame.policies.features import policy_input_dim

    torch.manual_seed(seed)
    net = HeadingPolicy(policy_input_dim(player, kind, True), PolicyConfig((16,), "tanh", kind, True)).double()
    return PolicyStrategy(net, player)


def test_memory_policy_keeps_its_previous_command_per_row():
    from learngame.policies.features import MEMORY_FEATURES, memory_features, policy_input_names

    assert policy_input_names("pursuer", "los", True)[-3:] == MEMORY_FEATURES
    params = _params(6, 1)
    s0 = initial_state(params)
    s1 = referee_step(s0, params, PurePursuit()(pursuer_info(s0, params)), Flee()(evader_info(s0, params)))
    pol = _memory_policy()
    a0 = pol.act(pursuer_info(s0, params))["action"]
    none = torch.full_like(a0, torch.nan)
    assert torch.equal(a0, pol.act_given(pursuer_info(s0, params), none)["action"])  # t = 0: no memory
    a1 = pol.act(pursuer_info(s1, params))["action"]
    torch.testing.assert_close(a1, pol.act_given(pursuer_info(s1, params), a0)["action"])
    assert not torch.allclose(a1, pol.act_given(pursuer_info(s1, params), none)["action"])  # memory matters
    # rows: only rows 1 and 4 act; the others keep their memory
    rows = torch.tensor([1, 4])
    a2 = pol.act_rows(pursuer_info(s1, params)[rows], rows)["action"]
    torch.testing.assert_close(a2, pol.act_given(pursuer_info(s1, params)[rows], a1[rows])["action"])
    pol.reset(pursuer_info(s1, params), mask=torch.tensor([True, False, False, False, False, False]))
    assert torch.isnan(pol._prev[0]).all() and torch.equal(pol._prev[2], a1[2])
    m = memory_features(torch.tensor([[torch.nan, torch.nan], [0.0, 2.0]], dtype=torch.float64), None)
    assert m.tolist() == [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]


def test_memory_policy_checkpoint_round_trip_in_closed_loop(tmp_path):
    pol = _memory_policy("evader", "world")
    path = save_policy(tmp_path / "mem.pt", pol.net, player="evader")
    loaded = load_policy(path)
    assert loaded.uses_memory and read_header(path)["architecture"]["memory"] is True
    params = _params(5, 7)
    a = simulate(params, PurePursuit(), pol, record_lookahead=False)
    b = simulate(params, PurePursuit(), loaded, record_lookahead=False)
    assert torch.equal(a["v"], b["v"]) and torch.equal(a["outcome"], b["outcome"])


def test_memory_pursuer_unchanged_when_only_true_rho_changes():
    params = _params(12, 9)
    other = params.clone()
    other["rho"] = params["rho"] + torch.tensor([0.25, -0.2], dtype=torch.float64)
    pol = _memory_policy()
    a = simulate(params, pol, Flee(), record_lookahead=False)
    b = simulate(other, pol, Flee(), record_lookahead=False)
    both = (a["outcome"] == 0) & (b["outcome"] == 0)  # steps at which both games still run
    assert both.sum() > 50
    assert torch.equal(a["u"][both], b["u"][both])


SHIPPED = sorted((Path(__file__).resolve().parents[2] / "checkpoints").glob("*.pt"))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_checkpoints_load_and_act(path):
    """Every file in checkpoints/ loads safely, states its provenance and plays its player's role."""
    header = read_header(path)
    player = header["player"]
    ds = header["dataset"]
    if "started_from" in ds:  # fine-tuned: provenance of the distilled start, which names its expert
        import hashlib

        shipped = {hashlib.sha256(p.read_bytes()).hexdigest(): p.name for p in SHIPPED}
        assert ds["started_from"]["sha256"] in shipped, f"{path.name} started from a file that is not shipped"
        ds = ds["started_from"]["dataset"]
    else:
        assert "outcome_agreement" in header["metrics"]
    assert ds["expert"]["strategy"] in ("rhc", "deceptive")
    pol = load_policy(path)
    params = _params(8, 11)
    traj = simulate(params, *((pol, Flee()) if player == "pursuer" else (PurePursuit(), pol)), record_lookahead=False)
    act = traj["u" if player == "pursuer" else "v"][:, 0]
    speed = params["u_c" if player == "pursuer" else "v_c"]
    torch.testing.assert_close(torch.linalg.vector_norm(act, dim=-1), speed)
