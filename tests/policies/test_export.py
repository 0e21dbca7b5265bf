"""``learngame export``: ONNX (ONNX Runtime), TorchScript and torch.export programs against ``act``; metadata;
``checkpoint:`` specs of exported files; shipped names."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from learngame.game.info import evader_info, pursuer_info
from learngame.infra.config import ConfigError
from learngame.policies import load_policy
from learngame.policies.checkpoint import CheckpointError, resolve_checkpoint
from learngame.policies.export import (
    EXTRA_FILE,
    ExportError,
    detect_format,
    export_policy,
    file_sha256,
    load_exported,
)
from learngame.policies.packing import LAYOUT_VERSION, info_columns, pack_info
from learngame.simulate import simulate, summarize
from learngame.strategies.registry import make_strategy
from tests.policies.test_fastpath import CHECKPOINTS, _held_out, _reference64

ROOT = Path(__file__).resolve().parents[2]
PURSUER = str(ROOT / "checkpoints" / "pursuer_risk_finetuned.pt")
EVADER = str(ROOT / "checkpoints" / "evader_ed_dagger.pt")
INFO = {"pursuer": pursuer_info, "evader": evader_info}
ORT_TOL = 5e-5
"""Bound on |ONNX Runtime - act| for the 256^3 networks: the features agree to float64 rounding (tested
apart), the rest is MLAS's float32 GEMM summing in another order than torch's, amplified where the network's
raw 2-D output is short (up to ~2e-5 seen on the shipped pursuers; ``torch.onnx.export``'s graph gave the
same numbers bit for bit)."""
FEATURE_TOL = 1e-9
"""Bound on |ONNX graph features - policy_inputs| (float64, a few ulps of features of size ~10-100)."""


def _unit(pol, info, action):
    return action / info["u_c" if pol.player == "pursuer" else "v_c"].unsqueeze(-1)


@pytest.fixture(scope="module")
def onnx_pursuer(tmp_path_factory):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    return export_policy(PURSUER, "onnx", tmp_path_factory.mktemp("onnx") / "pursuer.onnx")


def test_onnx_program_equals_act_through_onnx_runtime(onnx_pursuer):
    import onnx

    pol = load_policy(PURSUER)
    state, params = _held_out(256, seed=777)
    info = pursuer_info(state, params)
    want = _unit(pol, info, pol.act(info)["action"])
    prog = load_exported(onnx_pursuer, threads=1)
    assert prog.format == "onnx" and prog.player == "pursuer"
    got = prog.decide(pack_info("pursuer", info))
    assert got.dtype == torch.float64 and got.shape == want.shape
    # ONNX Runtime's float32 GEMM sums in another order than torch's: as close to the float64 network as act
    ref = _reference64(pol, info)
    assert (got - ref).abs().max() <= (want - ref).abs().max() + 1e-6
    assert (got - want).abs().max() <= ORT_TOL
    # any batch size, including 1
    one = prog.decide(pack_info("pursuer", info[:1]))
    assert (one - want[:1]).abs().max() <= ORT_TOL
    # metadata: provenance, hashes, layout
    model = onnx.load(str(onnx_pursuer))
    props = {p.key: p.value for p in model.metadata_props}
    meta = json.loads(props["learngame"])
    assert props["checkpoint_sha256"] == file_sha256(PURSUER) == meta["checkpoint"]["sha256"]
    assert meta["header"]["provenance"] == pol.header["provenance"]
    assert meta["input"]["columns"] == list(info_columns("pursuer")) and meta["input"]["layout_version"] == LAYOUT_VERSION
    assert [i.name for i in model.graph.input] == ["info"] and [o.name for o in model.graph.output] == ["heading"]
    assert model.graph.input[0].type.tensor_type.elem_type == onnx.TensorProto.DOUBLE


def _ort(model, threads: int = 1):
    ort = pytest.importorskip("onnxruntime")
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    return ort.InferenceSession(model.SerializeToString(), so, providers=["CPUExecutionProvider"])


@pytest.mark.parametrize("path", CHECKPOINTS, ids=[Path(p).stem for p in CHECKPOINTS])
def test_lean_onnx_graph_equals_act_for_every_shipped_checkpoint(path):
    """The hand-built graph (learngame.policies.onnx_graph): its features are the library's to float64
    rounding, its headings ``act``'s to float32 GEMM rounding, at batch 256 and at batch 1."""
    pytest.importorskip("onnx")
    from learngame.policies.onnx_graph import features_model, policy_model

    pol = load_policy(path)
    state, params = _held_out(256, seed=777)
    info = INFO[pol.player](state, params)
    x = pack_info(pol.player, info).numpy()
    f = torch.from_numpy(_ort(features_model(pol.net, pol.player)).run(None, {"info": x})[0])
    assert (f - pol.features(info)).abs().max() <= FEATURE_TOL
    sess = _ort(policy_model(pol.net, pol.player))
    want = _unit(pol, info, pol.act(info)["action"])
    assert (torch.from_numpy(sess.run(None, {"info": x})[0]) - want).abs().max() <= ORT_TOL
    one = torch.from_numpy(np.concatenate([sess.run(None, {"info": x[i: i + 1]})[0] for i in range(0, 256, 17)]))
    assert (one - want[::17]).abs().max() <= ORT_TOL


@pytest.mark.parametrize("player", ["pursuer", "evader"])
@pytest.mark.parametrize("features,memory,activation", [
    ("world", False, "tanh"), ("world", True, "relu"), ("los", True, "elu"), ("los", False, "gelu"),
    ("world", False, "softplus"), ("los", False, "silu"),
])
def test_lean_onnx_graph_covers_every_architecture_option(player, features, memory, activation):
    """Every feature kind, memory, activation of PolicyConfig: the graph against the torch module (random
    weights and normalisation), memory rows with and without a previous command, polar and Cartesian pursuers."""
    pytest.importorskip("onnx")
    from learngame.policies.fast import FusedPolicy
    from learngame.policies.features import policy_input_dim
    from learngame.policies.mlp import HeadingPolicy, PolicyConfig
    from learngame.policies.onnx_graph import features_model, policy_model

    torch.manual_seed(5)
    net = HeadingPolicy(policy_input_dim(player, features, memory), PolicyConfig((16, 16), activation, features, memory))
    net.set_normalization(torch.randn(net.in_dim), 0.5 + torch.rand(net.in_dim))
    state, params = _held_out(64, seed=91)
    info = INFO[player](state, params)
    info["rho_bar"][::5] = 0.0  # a resting nominal obstacle: the polar heading psi falls back to 0
    prev = None
    if memory:
        prev = torch.randn(64, 2, dtype=torch.float64)
        prev[::3] = torch.nan
    x = pack_info(player, info, prev)
    fm = _ort(features_model(net.eval(), player)).run(None, {"info": x.numpy()})[0]
    from learngame.policies.features import policy_inputs

    assert (torch.from_numpy(fm) - policy_inputs(player, info, features, prev)).abs().max() <= FEATURE_TOL
    got = torch.from_numpy(_ort(policy_model(net, player)).run(None, {"info": x.numpy()})[0])
    with torch.no_grad():
        want = FusedPolicy(net, player)(x)
    assert (got - want).abs().max() <= 1e-5  # float32 rounding of 16-wide layers


@pytest.mark.parametrize("fmt", ["torchscript", "exported"])
@pytest.mark.parametrize("path", [PURSUER, EVADER], ids=["pursuer", "evader"])
def test_torch_programs_equal_act(tmp_path, fmt, path):
    out = export_policy(path, fmt, tmp_path / f"p.{fmt}")
    assert detect_format(out) == fmt
    pol = load_policy(path)
    prog = load_exported(out)
    state, params = _held_out(128, seed=31)
    info = INFO[pol.player](state, params)
    want = _unit(pol, info, pol.act(info)["action"])
    assert (prog.decide(pack_info(pol.player, info)) - want).abs().max() <= 1e-6  # same kernels as act
    assert (_unit(pol, info, prog.act(info)["action"]) - want).abs().max() <= 1e-6
    assert prog.meta["checkpoint"]["sha256"] == file_sha256(path)
    assert prog.meta["checkpoint"]["header_sha256"]
    assert prog.header["architecture"] == pol.header["architecture"]


def test_torchscript_runs_without_learngame(tmp_path):
    """Self-contained: a fresh interpreter that cannot import learngame runs the program."""
    out = export_policy(PURSUER, "torchscript", tmp_path / "p.ts")
    state, params = _held_out(8, seed=4)
    x = pack_info("pursuer", pursuer_info(state, params))
    torch.save(x, tmp_path / "x.pt")
    code = (
        "import sys, torch\n"
        "sys.modules['learngame'] = None\n"  # importing learngame would fail
        f"m = torch.jit.load({str(out)!r}, _extra_files={{{EXTRA_FILE!r}: ''}})\n"
        f"print(m(torch.load({str(tmp_path / 'x.pt')!r})).tolist())\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert res.returncode == 0, res.stderr
    got = torch.tensor(json.loads(res.stdout))
    pol = load_policy(PURSUER)
    want = _unit(pol, pursuer_info(state, params), pol.act(pursuer_info(state, params))["action"])
    assert (got.double() - want).abs().max() <= 1e-6


def test_checkpoint_specs_take_exported_files_and_shipped_names(tmp_path, onnx_pursuer):
    ts = export_policy(EVADER, "torchscript", tmp_path / "e.ts")
    p = make_strategy("pursuer", f"checkpoint:{onnx_pursuer}")
    e = make_strategy("evader", f"checkpoint:{ts}")
    assert type(p).__name__ == "ExportedPolicy" and p.spec == f"checkpoint:{onnx_pursuer}"
    by_name = make_strategy("pursuer", "checkpoint:pursuer_risk_finetuned")
    assert by_name.header == load_policy(PURSUER).header
    assert resolve_checkpoint("pursuer_risk_finetuned") == Path(PURSUER)
    with pytest.raises(ConfigError, match="holds a evader policy"):
        make_strategy("pursuer", f"checkpoint:{ts}")
    # exported programs play whole games like the checkpoint they came from (same outcome)
    from learngame.game.config import load_game_config
    from learngame.game.scenario import scenario_params

    cfg = load_game_config("paper/DOC_colli")
    params = scenario_params(cfg.scenario, batch_size=1)
    a = summarize(simulate(params, p, e))
    b = summarize(simulate(params, make_strategy("pursuer", f"checkpoint:{PURSUER}"),
                           make_strategy("evader", f"checkpoint:{EVADER}")))
    assert [r["outcome"] for r in a] == [r["outcome"] for r in b]
    assert [r["steps"] for r in a] == [r["steps"] for r in b]


def test_exported_files_are_checked_when_loaded(tmp_path):
    with pytest.raises(ExportError, match="not an exported policy"):
        load_exported(Path(CHECKPOINTS[0]))  # a checkpoint, not a program
    bad = tmp_path / "garbage.onnx"
    bad.write_bytes(b"\x00not onnx")
    pytest.importorskip("onnxruntime")
    with pytest.raises(ExportError, match="ONNX Runtime cannot load"):
        load_exported(bad)
    # a TorchScript program without learngame's metadata
    plain = tmp_path / "plain.ts"
    torch.jit.save(torch.jit.script(torch.nn.Linear(19, 2)), str(plain))
    with pytest.raises(ExportError, match="no 'learngame-exported-policy' metadata"):
        load_exported(plain)
    with pytest.raises(CheckpointError):
        export_policy(tmp_path / "missing.pt", "torchscript", tmp_path / "x.ts")
    with pytest.raises(ExportError, match="unknown 'tflite'"):
        export_policy(PURSUER, "tflite", tmp_path / "x")
    ts = export_policy(PURSUER, "torchscript", tmp_path / "p.ts")
    with pytest.raises(ExportError, match="wrong player"):
        load_exported(ts, player="evader")


def test_export_command_end_to_end(tmp_path):
    out = tmp_path / "e.pt2"
    res = subprocess.run(
        [sys.executable, "-m", "learngame.cli", "export", "evader_ed_dagger", "--format", "exported", "--out", str(out),
         "--json", "--check-states", "64"],
        capture_output=True, text=True, cwd=tmp_path, timeout=300,
        env={**__import__("os").environ, "PYTHONPATH": str(ROOT)},
    )
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["max_abs_diff_vs_act"] <= 1e-6 and summary["player"] == "evader"
    assert summary["sha256"] == file_sha256(out)
    bad = subprocess.run([sys.executable, "-m", "learngame.cli", "export", "no_such_policy", "--format", "onnx",
                          "--out", str(tmp_path / "x.onnx")], capture_output=True, text=True, cwd=tmp_path,
                         timeout=120, env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    assert bad.returncode == 2 and "no_such_policy: checkpoint file not found" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
