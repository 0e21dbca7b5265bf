"""Self-contained exported policies: ONNX, TorchScript and ``torch.export`` programs of the fast path.

``export_policy(checkpoint, fmt, out)`` writes the function of :class:`~learngame.policies.fast.FusedPolicy`
(features from the packed information set, the network, the world-frame unit heading; no Python of this
package needed to run it) as

- ``onnx``: an ONNX model for ONNX Runtime and every ONNX consumer, built node by node by
  :mod:`learngame.policies.onnx_graph` (a few dozen vectorised nodes: ONNX Runtime's batch-1 cost is per node,
  and ``torch.onnx.export`` of the module gives ~140-190 of them);
- ``torchscript``: a ``torch.jit`` trace of the module, archived (``torch.jit.load`` in Python or ``torch::jit::load`` in C++);
- ``exported``: a ``torch.export`` program archive (``.pt2``; ``torch.export.load``, AOTInductor).

Input ``info``: float64 ``[B, D]`` in the layout of :mod:`learngame.policies.packing` (any ``B``); output
``heading``: float64 ``[B, 2]``, the world-frame unit heading (multiply by ``u_c`` / ``v_c`` for the command).
The file's metadata (ONNX ``metadata_props``, the archives' ``learngame.json`` extra file) holds
:func:`export_metadata`: the layout (column names, version), the checkpoint's full header (provenance,
architecture, training config, metrics), the checkpoint file's SHA-256 and its header SHA-256.

:func:`load_exported` reads any of the three back as a :class:`~learngame.policies.fast.PackedStrategy`
(ONNX through ONNX Runtime, the ``deploy`` extra), so ``checkpoint:FILE`` plays and times an exported file
wherever a strategy goes; the metadata is checked first (format, layout version, player).
"""

from __future__ import annotations

import hashlib
import json
import warnings
import zipfile
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from learngame.game.info import PLAYERS
from learngame.infra.digest import file_sha256
from learngame.policies.checkpoint import CheckpointError, load_policy
from learngame.policies.fast import FusedPolicy, PackedStrategy
from learngame.policies.packing import DTYPE, LAYOUT_VERSION, info_columns, info_dim

FORMATS = ("onnx", "torchscript", "exported")
"""``learngame export --format`` choices."""
SUFFIXES = {"onnx": ".onnx", "torchscript": ".ts", "exported": ".pt2"}
"""Conventional file suffix of each format. The loader recognises the two torch archives by their content
(any name works) and ONNX models by the ``.onnx`` suffix (ONNX files carry no magic number)."""
META_FORMAT = "learngame-exported-policy"
META_VERSION = 1
META_KEY = "learngame"
"""ONNX ``metadata_props`` key / archive extra file stem holding :func:`export_metadata` as JSON."""
EXTRA_FILE = "learngame.json"
INPUT_NAME, OUTPUT_NAME = "info", "heading"


class ExportError(CheckpointError):
    """An exported policy cannot be written or used; the one-line message names the file."""


def export_metadata(checkpoint: str | Path, header: dict[str, Any], fmt: str) -> dict[str, Any]:
    """What an exported file records about itself and the checkpoint it came from."""
    from learngame.infra.runs import package_versions

    player, memory = header["player"], bool(header["architecture"].get("memory", False))
    text = json.dumps(header, sort_keys=True)
    return {
        "format": META_FORMAT,
        "format_version": META_VERSION,
        "program_format": fmt,
        "player": player,
        "input": {"name": INPUT_NAME, "dtype": "float64", "shape": ["B", info_dim(player, memory)],
                  "layout_version": LAYOUT_VERSION, "columns": list(info_columns(player, memory))},
        "output": {"name": OUTPUT_NAME, "dtype": "float64", "shape": ["B", 2], "frame": "world",
                   "meaning": "unit heading; the command is u_c (pursuer) or v_c (evader) times it"},
        "checkpoint": {"file": Path(checkpoint).name, "sha256": file_sha256(checkpoint),
                       "header_sha256": hashlib.sha256(text.encode()).hexdigest()},
        "header": header,
        "exporter": {"versions": package_versions()},
    }


def _example(player: str, memory: bool, batch: int = 3) -> Tensor:
    """A valid packed batch (``batch > 1``: the traced batch size stays symbolic)."""
    from learngame.game.config import DistributionConfig, ScenarioConfig
    from learngame.game.info import info_for
    from learngame.game.referee import initial_state
    from learngame.game.scenario import sample_params
    from learngame.policies.packing import pack_info

    params = sample_params(DistributionConfig(), ScenarioConfig(), batch, torch.Generator().manual_seed(0))
    prev = torch.full((batch, 2), torch.nan, dtype=DTYPE) if memory else None
    return pack_info(player, info_for(player, initial_state(params), params), prev)


def export_policy(checkpoint: str | Path, fmt: str, out: str | Path) -> Path:
    """Write ``checkpoint``'s policy as a self-contained ``fmt`` program to ``out`` (atomically); returns ``out``."""
    from learngame.infra.fsutil import write_bytes_atomic

    if fmt not in FORMATS:
        raise ExportError(f"--format: unknown {fmt!r}; choose from {', '.join(FORMATS)}")
    pol = load_policy(checkpoint)
    meta = export_metadata(checkpoint, pol.header, fmt)
    out = Path(out)
    if fmt == "onnx":
        write_bytes_atomic(out, _onnx_bytes(pol, meta))
        return out
    module = FusedPolicy(pol.net.cpu().eval(), pol.player).eval()
    x = _example(pol.player, pol.net.cfg.memory)
    text = json.dumps(meta, sort_keys=True)
    with torch.no_grad(), warnings.catch_warnings():
        # torch.as_tensor of tensors in the game functions: identity, not a frozen constant (tested)
        warnings.filterwarnings("ignore", message=".*torch.as_tensor results are registered as constants.*")
        if fmt == "torchscript":
            import io

            traced = torch.jit.trace(module, x, check_trace=False)
            buf = io.BytesIO()
            torch.jit.save(traced, buf, _extra_files={EXTRA_FILE: text})
            data = buf.getvalue()
        else:
            import io

            batch = torch.export.Dim("batch", min=1)
            ep = torch.export.export(module, (x,), dynamic_shapes={"x": {0: batch}})
            buf = io.BytesIO()
            torch.export.save(ep, buf, extra_files={EXTRA_FILE: text})
            data = buf.getvalue()
    write_bytes_atomic(out, data)
    return out


def _onnx_bytes(pol, meta: dict[str, Any]) -> bytes:
    """The lean ONNX graph of :mod:`learngame.policies.onnx_graph` (a few dozen nodes, where
    ``torch.onnx.export`` of the fused module gives ~140-190) with the metadata."""
    try:
        import onnx
    except ImportError as e:
        raise ExportError(f"--format onnx needs the onnx package (pip install 'learngame[deploy]'): {e}") from None
    from learngame.policies.onnx_graph import policy_model

    doc = (f"learngame {meta['player']} policy: {INPUT_NAME} float64 [B, {meta['input']['shape'][1]}]"
           f" (learngame.policies.packing layout v{LAYOUT_VERSION}) -> {OUTPUT_NAME} float64 [B, 2]"
           " world-frame unit heading")
    model = policy_model(pol.net.cpu().eval(), pol.player, doc=doc)
    model.producer_name = "learngame"
    for k, v in ((META_KEY, json.dumps(meta, sort_keys=True)), ("checkpoint_sha256", meta["checkpoint"]["sha256"]),
                 ("player", meta["player"]), ("layout_version", str(LAYOUT_VERSION))):
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(model, full_check=True)
    return model.SerializeToString()


# ------------------------------------------------------------------------------------------------------
# loading
# ------------------------------------------------------------------------------------------------------


def detect_format(path: str | Path) -> str | None:
    """``"onnx"``, ``"torchscript"``, ``"exported"`` from the file's content, or ``None`` (e.g. a learngame
    checkpoint, which is a torch archive without a program)."""
    path = Path(path)
    if not path.is_file():
        return None
    if zipfile.is_zipfile(path):
        try:
            with zipfile.ZipFile(path) as z:
                names = z.namelist()
        except (zipfile.BadZipFile, OSError):
            return None
        if any(n.endswith("/archive_format") or n.endswith("/models/model.json") for n in names):
            return "exported"  # torch.export.save's package layout
        if any("/code/__torch__/" in n for n in names):
            return "torchscript"  # torch.jit.save: the program's TorchScript code
        return None  # e.g. a learngame checkpoint (torch.save of tensors and strings)
    if path.suffix == ".onnx":
        return "onnx"
    return None


def _check_meta(path: Path, meta: Any, fmt: str) -> dict[str, Any]:
    if not isinstance(meta, dict) or meta.get("format") != META_FORMAT:
        raise ExportError(f"{path}: not a learngame exported policy (no {META_FORMAT!r} metadata)")
    if meta.get("format_version") != META_VERSION:
        raise ExportError(f"{path}: exported-policy metadata version {meta.get('format_version')!r} is not {META_VERSION}")
    inp = meta.get("input") or {}
    if inp.get("layout_version") != LAYOUT_VERSION:
        raise ExportError(
            f"{path}: input layout version {inp.get('layout_version')!r}; this learngame packs version {LAYOUT_VERSION}"
        )
    player = meta.get("player")
    if player not in PLAYERS:
        raise ExportError(f"{path}: metadata names an unknown player {player!r}")
    memory = bool(meta.get("header", {}).get("architecture", {}).get("memory", False))
    if list(inp.get("columns") or []) != list(info_columns(player, memory)):
        raise ExportError(f"{path}: input columns differ from this learngame's {player} layout")
    if meta.get("program_format") != fmt:
        raise ExportError(f"{path}: metadata says {meta.get('program_format')!r}, the file is {fmt}")
    return meta


class ExportedPolicy(PackedStrategy):
    """An exported program as a Strategy: :meth:`decide` runs it (ONNX Runtime, TorchScript, ``torch.export``)."""

    def __init__(self, path: Path, fmt: str, meta: dict[str, Any], run, device: torch.device, session=None) -> None:
        self.path, self.format, self.meta = path, fmt, meta
        self.session = session
        """The ``onnxruntime.InferenceSession`` of an ONNX file (None for the torch programs)."""
        self.player = meta["player"]  # type: ignore[misc]
        self.header = dict(meta.get("header") or {})
        self.memory = bool(self.header.get("architecture", {}).get("memory", False))
        self.dim = info_dim(self.player, self.memory)
        self._run = run
        self._device = device
        self._init_memory()

    @property
    def device(self) -> torch.device:
        return self._device

    def decide(self, x: Tensor) -> Tensor:
        """World unit headings ``[B, 2]`` (float64, on ``x``'s device) of packed information sets ``x [B, D]``."""
        self._check(x)
        return self._run(x)

    def __repr__(self) -> str:
        return f"ExportedPolicy({self.format}, player={self.player!r}, file={self.path.name!r})"


def _ort_session_options(ort, threads: int | None):
    """ONNX Runtime options for a small-batch controller: ``threads`` intra-op threads (default torch's count),
    sequential execution (the graph is one chain of small nodes), every graph optimisation (fusions such as
    x * sigmoid(x) -> one node)."""
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads if threads is not None else max(1, torch.get_num_threads())
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return so


def _ort_session(path: Path, threads: int | None):
    try:
        import onnxruntime as ort
    except ImportError as e:
        raise ExportError(f"{path}: running an ONNX policy needs onnxruntime (pip install 'learngame[deploy]'): {e}") from None
    so = _ort_session_options(ort, threads)
    try:
        return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    except Exception as e:  # noqa: BLE001 - onnxruntime raises its own exception types
        raise ExportError(f"{path}: ONNX Runtime cannot load the model ({' '.join(str(e).split())[:160]})") from None


def load_exported(path: str | Path, device: str | torch.device = "cpu", player: str | None = None,
                  threads: int | None = None) -> ExportedPolicy:
    """An exported file as an :class:`ExportedPolicy` (ONNX on ONNX Runtime's CPU provider with ``threads``
    intra-op threads, default torch's count; TorchScript and ``torch.export`` programs on ``device``)."""
    path = Path(path)
    fmt = detect_format(path)
    if fmt is None:
        raise ExportError(f"{path}: not an exported policy (ONNX, TorchScript or torch.export archive)")
    device = torch.device(device)
    sess = None
    if fmt == "onnx":
        sess = _ort_session(path, threads)
        raw = sess.get_modelmeta().custom_metadata_map.get(META_KEY)
        meta = _check_meta(path, json.loads(raw) if raw else None, fmt)

        def run(x: Tensor) -> Tensor:
            out = sess.run([OUTPUT_NAME], {INPUT_NAME: x.detach().cpu().numpy()})[0]
            return torch.from_numpy(out) if x.device.type == "cpu" else torch.from_numpy(out).to(x.device)
    elif fmt == "torchscript":
        extra = {EXTRA_FILE: ""}
        try:
            prog = torch.jit.load(str(path), map_location=device, _extra_files=extra)
        except Exception as e:  # noqa: BLE001
            raise ExportError(f"{path}: TorchScript archive cannot be loaded ({' '.join(str(e).split())[:160]})") from None
        meta = _check_meta(path, json.loads(extra[EXTRA_FILE] or "null"), fmt)
        prog.eval()

        def run(x: Tensor) -> Tensor:
            with torch.inference_mode():
                return prog(x.to(device)).to(x.device)
    else:
        extra = {EXTRA_FILE: ""}
        try:
            ep = torch.export.load(str(path), extra_files=extra)
        except Exception as e:  # noqa: BLE001
            raise ExportError(f"{path}: torch.export archive cannot be loaded ({' '.join(str(e).split())[:160]})") from None
        meta = _check_meta(path, json.loads(extra[EXTRA_FILE] or "null"), fmt)
        prog = ep.module().to(device)

        def run(x: Tensor) -> Tensor:
            with torch.inference_mode():
                return prog(x.to(device)).to(x.device)
    if player is not None and player != meta["player"]:
        raise ExportError(f"{path}: wrong player: holds a {meta['player']} policy, a {player} one was requested")
    return ExportedPolicy(path, fmt, meta, run, device, sess)


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The checked metadata of an exported file (without building a runner for ONNX: needs the onnx package
    or onnxruntime)."""
    return load_exported(path).meta
