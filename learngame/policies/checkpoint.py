"""Safe, atomic, verified policy checkpoints: a state dict plus a JSON header, loaded with ``weights_only=True``.

File layout (a ``torch.save`` zip archive holding only strings and tensors, so nothing is unpickled)::

    {"format": "learngame-policy", "header_json": "<JSON text>", "header_sha256": "<hex>",
     "state_dict": {name: Tensor}}

The header records the format version, architecture, input size, normalisation, player, information
set keys, feature names, the training config, dataset and code provenance (git commit, package versions),
validation metrics and (format 2) ``tensors``: the dtype, shape and SHA-256 of every tensor's bytes.
``header_sha256`` is the SHA-256 of the header text. Writes serialise in memory and then go through
:func:`learngame.infra.fsutil.write_bytes_atomic` (temp file, fsync, ``os.replace``), so a reader sees either the
old file or the complete new one, a full disk is an ``OSError`` naming the file, and a writer killed
mid-save leaves a temp file that the next save into the folder removes.

Loading verifies, and every problem raises :class:`CheckpointError` with one line naming the file: missing,
empty, truncated or corrupt archives, pickled objects, not a policy checkpoint, unsupported format version,
a header that does not follow the schema (:func:`validate_header`: field types, known architecture keys and
values, normalisation sizes), a header whose hash does not match (edited or damaged), tensors whose dtype,
shape or content hash differ from the header (bit flips: torch itself ignores the zip CRCs), non-finite
weights, and an architecture that does not match the state dict. Format-1 files (no hashes) are still read,
with everything but the hashes verified; :func:`upgrade_checkpoint` rewrites one as format 2 with its
weights bit for bit.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import pickle
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

from learngame.game.config import DistributionConfig, ScenarioConfig
from learngame.infra.config import ConfigError, from_dict, to_dict
from learngame.infra.digest import file_sha256
from learngame.infra.fsutil import remove_stale_tmp, torch_save_atomic
from learngame.infra.resources import find
from learngame.policies.features import FEATURE_KINDS, INFO_KEYS, policy_input_dim, policy_input_names
from learngame.policies.mlp import ACTIVATIONS, HeadingPolicy, PolicyConfig, PolicyStrategy

FORMAT = "learngame-policy"
FORMAT_VERSION = 2
SUPPORTED_VERSIONS = (1, 2)
"""Format 1: no content hashes (read with every other check); format 2: per-tensor and header SHA-256."""
REQUIRED_FIELDS = (
    "format", "format_version", "game", "player", "architecture", "in_dim", "normalization",
    "info_keys", "feature_names",
)
"""Header fields a checkpoint must carry to be loaded."""
ARCH_FIELDS = ("class", "hidden", "activation", "out_dim", "dtype")
ARCH_OPTIONAL = ("features", "memory")
"""Architecture keys beyond :data:`ARCH_FIELDS`; any other key is refused (it might change the network)."""
WEIGHT_DTYPES = ("float32", "float64")
_SHA256 = re.compile(r"^[0-9a-f]{64}$")


class CheckpointError(ValueError):
    """A policy checkpoint cannot be used; the one-line message names the file and the problem."""


def _one_line(text: str, limit: int = 160) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def tensor_sha256(t: torch.Tensor) -> str:
    """SHA-256 of a tensor's bytes (C order, on the CPU); dtype and shape are recorded beside it."""
    arr = np.ascontiguousarray(t.detach().cpu().contiguous().numpy()).reshape(-1)
    return hashlib.sha256(arr.view(np.uint8)).hexdigest()


def tensor_records(state: dict[str, torch.Tensor]) -> dict[str, dict[str, Any]]:
    """The header's ``tensors`` entry: ``{name: {"dtype", "shape", "sha256"}}``."""
    return {
        k: {"dtype": str(v.dtype).removeprefix("torch."), "shape": list(v.shape), "sha256": tensor_sha256(v)}
        for k, v in state.items()
    }


def make_payload(header: dict[str, Any], state: dict[str, torch.Tensor]) -> dict[str, Any]:
    """The archive's contents for ``header`` and ``state`` (format 2: the tensor records and hashes added)."""
    state = {k: v.detach().cpu().clone() for k, v in state.items()}
    header = dict(header, format_version=FORMAT_VERSION, tensors=tensor_records(state))
    text = json.dumps(header, sort_keys=True)
    return {"format": FORMAT, "header_json": text, "header_sha256": hashlib.sha256(text.encode()).hexdigest(),
            "state_dict": state}


def _jsonable(obj: Any, what: str) -> Any:
    """Plain JSON data (dataclasses via ``to_dict``, tensors via ``tolist``); fails naming ``what``."""
    import dataclasses

    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = to_dict(obj)

    def conv(x: Any) -> Any:
        if isinstance(x, dict):
            return {str(k): conv(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [conv(v) for v in x]
        if isinstance(x, Path):
            return str(x)
        if hasattr(x, "tolist") and callable(x.tolist):
            return x.tolist()
        return x

    out = conv(obj)
    try:
        json.dumps(out, allow_nan=True)
    except (TypeError, ValueError) as e:
        raise ValueError(f"save_policy: {what} is not JSON-able ({_one_line(e)})") from None
    return out


def _provenance() -> dict[str, Any]:
    from learngame.infra.runs import git_commit, package_versions

    return {
        "git_commit": git_commit(),
        "versions": package_versions(),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }


def make_header(
    net: HeadingPolicy,
    *,
    player: str,
    policy_cfg: PolicyConfig | None = None,
    game: str = "pursuit-evasion-uncertain-obstacle",
    train_config: Any = None,
    dataset: Any = None,
    metrics: Any = None,
) -> dict[str, Any]:
    """The JSON header :func:`save_policy` writes for ``net``."""
    if player not in INFO_KEYS:
        raise ValueError(f"save_policy: player must be 'pursuer' or 'evader', got {player!r}")
    cfg = policy_cfg or net.cfg
    if PolicyConfig(tuple(cfg.hidden), cfg.activation, cfg.features, bool(cfg.memory)) != net.cfg:
        raise ValueError(f"save_policy: policy_cfg {to_dict(cfg)} does not describe the network {to_dict(net.cfg)}")
    try:
        net.check_player(player)
    except ValueError as e:
        raise ValueError(f"save_policy: {e}") from None
    kind, memory = net.cfg.features, net.cfg.memory
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "game": game,
        "player": player,
        "architecture": {
            "class": "HeadingPolicy",
            "hidden": list(net.cfg.hidden),
            "activation": net.cfg.activation,
            "out_dim": 2,
            "dtype": str(net.obs_mean.dtype).removeprefix("torch."),
            "features": kind,
            "memory": memory,
        },
        "in_dim": net.in_dim,
        "normalization": {"mean": net.obs_mean.tolist(), "std": net.obs_std.tolist()},
        "info_keys": list(INFO_KEYS[player]),
        "feature_names": list(policy_input_names(player, kind, memory)),
        "train_config": _jsonable(train_config, "train_config"),
        "dataset": _jsonable(dataset, "dataset"),
        "metrics": _jsonable(metrics, "metrics"),
        "provenance": _provenance(),
    }


def save_policy(path: str | Path, net: HeadingPolicy, **header: Any) -> Path:
    """Write ``net`` and its header (:func:`make_header` of ``header``: ``player``, ``policy_cfg``, ``game``,
    ``train_config``, ``dataset``, ``metrics``) to ``path`` atomically (temp file + fsync + ``os.replace``)."""
    path = Path(path)
    _write(path, make_payload(make_header(net, **header), net.state_dict()))
    return path


def _write(path: Path, payload: dict[str, Any]) -> None:
    remove_stale_tmp(path.parent)  # temp files of any checkpoint here whose writer was killed mid-save
    torch_save_atomic(payload, path)  # in memory first: a full disk is an OSError naming the file


def upgrade_checkpoint(src: str | Path, dst: str | Path | None = None) -> Path:
    """Rewrite a checkpoint (e.g. format 1) in the current format, weights bit for bit; returns the path.

    The file is fully verified first (:func:`load_policy`); the header keeps every field and gains the
    tensor records and ``format_upgrade`` (from which version, when).
    """
    src = Path(src)
    header, state = _read(src)
    _build(src, header, state)
    old = header["format_version"]
    header = dict(header)
    if old != FORMAT_VERSION:
        header["format_upgrade"] = {
            "from_version": old, "at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        }
    out = Path(dst) if dst is not None else src
    _write(out, make_payload(header, state))
    return out


def _read(path: Path) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """Load and check the archive and its header; returns ``(header, state_dict)``."""
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file not found")
    with path.open("rb") as f:
        magic = f.read(4)
    if not magic:
        raise CheckpointError(f"{path}: checkpoint file is empty")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - every failure becomes one line
        if magic == b"PK\x03\x04" and isinstance(e, pickle.UnpicklingError) and "weights only" in str(e).lower():
            why = next((ln for ln in str(e).splitlines() if "WeightsUnpickler error" in ln), "")
            why = why.split("WeightsUnpickler error:", 1)[-1].split(". ")[0]
            raise CheckpointError(
                f"{path}: checkpoint holds pickled Python objects, refused by weights_only loading ({_one_line(why)})"
            ) from None
        if magic == b"PK\x03\x04":
            first = _one_line(e).split(". ")[0]
            raise CheckpointError(f"{path}: checkpoint is truncated or corrupt ({first})") from None
        raise CheckpointError(f"{path}: not a torch checkpoint archive (garbage or foreign bytes)") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT or "header_json" not in payload:
        raise CheckpointError(f"{path}: not a learngame policy checkpoint (no '{FORMAT}' header)")
    text = payload["header_json"]
    if not isinstance(text, str):
        raise CheckpointError(f"{path}: checkpoint header is corrupt (not a JSON string)")
    try:
        header = json.loads(text)
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: checkpoint header is corrupt ({_one_line(e)})") from None
    if not isinstance(header, dict):
        raise CheckpointError(f"{path}: checkpoint header is corrupt (not a JSON object)")
    missing = [k for k in REQUIRED_FIELDS if k not in header]
    if missing:
        raise CheckpointError(f"{path}: checkpoint header lacks field(s) {', '.join(missing)}")
    version = header["format_version"]
    if version not in SUPPORTED_VERSIONS or isinstance(version, bool):
        raise CheckpointError(
            f"{path}: unsupported checkpoint format version {_q(version)}"
            f" (this learngame reads {', '.join(map(str, SUPPORTED_VERSIONS))})"
        )
    if version >= 2:
        digest = payload.get("header_sha256")
        if not isinstance(digest, str):
            raise CheckpointError(f"{path}: format {version} checkpoint lacks its header hash (header_sha256)")
        if hashlib.sha256(text.encode()).hexdigest() != digest:
            raise CheckpointError(f"{path}: checkpoint header does not match its SHA-256 (edited or corrupted)")
    validate_header(header, str(path))
    state = payload.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(f"{path}: checkpoint has no tensor state dict")
    dtype = header["architecture"]["dtype"]
    for k, v in state.items():
        if str(v.dtype).removeprefix("torch.") != dtype:
            raise CheckpointError(
                f"{path}: tensor {k} has dtype {str(v.dtype).removeprefix('torch.')}, the header says {dtype}"
            )
    if version >= 2:
        records = header["tensors"]
        if set(records) != set(state):
            miss, extra = sorted(set(records) - set(state)), sorted(set(state) - set(records))
            raise CheckpointError(
                f"{path}: state dict does not match the header's tensor list"
                f" (missing {', '.join(miss[:3]) or '-'}; unlisted {', '.join(extra[:3]) or '-'})"
            )
        for k, v in state.items():
            rec = records[k]
            if rec["dtype"] != str(v.dtype).removeprefix("torch.") or list(rec["shape"]) != list(v.shape):
                raise CheckpointError(
                    f"{path}: tensor {k} is {str(v.dtype).removeprefix('torch.')} {list(v.shape)}, the header"
                    f" records {rec['dtype']} {list(rec['shape'])}"
                )
            if tensor_sha256(v) != rec["sha256"]:
                raise CheckpointError(f"{path}: content hash of tensor {k} does not match the header (corrupted weights)")
    return header, state


def _q(value: Any) -> str:
    from learngame.infra.config import quote

    return quote(value, 80)


def validate_header(header: dict[str, Any], where: str = "checkpoint") -> None:
    """Check a checkpoint header against the schema; raises :class:`CheckpointError` naming ``where``.

    Required fields and their types, a known architecture (class, hidden widths, activation, output size,
    weight dtype, feature kind, memory flag; no unknown architecture keys), the player, sizes and finiteness
    of the normalisation, and (format 2) the tensor records. Top-level fields beyond these are allowed
    (informational: training config, metrics, provenance).
    """
    def bad(msg: str) -> CheckpointError:
        return CheckpointError(f"{where}: invalid checkpoint header: {msg}")

    missing = [k for k in REQUIRED_FIELDS if k not in header]
    if missing:
        raise CheckpointError(f"{where}: checkpoint header lacks field(s) {', '.join(missing)}")
    if header["format"] != FORMAT:
        raise CheckpointError(f"{where}: header format {_q(header['format'])} is not {FORMAT!r}")
    if not isinstance(header["game"], str):
        raise bad(f"game must be a string, got {_q(header['game'])}")
    if header["player"] not in INFO_KEYS:
        raise CheckpointError(f"{where}: header names an unknown player {_q(header['player'])}")
    arch = header["architecture"]
    if not isinstance(arch, dict) or any(k not in arch for k in ARCH_FIELDS):
        lacking = [k for k in ARCH_FIELDS if not isinstance(arch, dict) or k not in arch]
        raise CheckpointError(f"{where}: checkpoint header architecture lacks field(s) {', '.join(lacking)}")
    unknown = sorted(set(arch) - set(ARCH_FIELDS) - set(ARCH_OPTIONAL))
    if unknown:
        raise bad(f"unknown architecture field(s) {', '.join(map(str, unknown[:3]))}")
    if arch["class"] != "HeadingPolicy" or arch["out_dim"] != 2 or isinstance(arch["out_dim"], bool):
        raise CheckpointError(f"{where}: unknown architecture {_q(arch['class'])} with out_dim {_q(arch['out_dim'])}")
    hidden = arch["hidden"]
    if not isinstance(hidden, list) or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in hidden):
        raise CheckpointError(f"{where}: invalid architecture in header (hidden must be a list of positive integers, got {_q(hidden)})")
    if arch["activation"] not in ACTIVATIONS:
        raise CheckpointError(
            f"{where}: invalid architecture in header (unknown activation {_q(arch['activation'])};"
            f" known: {', '.join(sorted(ACTIVATIONS))})"
        )
    if arch["dtype"] not in WEIGHT_DTYPES:
        raise CheckpointError(f"{where}: unsupported architecture dtype {_q(arch['dtype'])} (weights must be float32 or float64)")
    kind = arch.get("features", "world")
    if kind not in FEATURE_KINDS:
        raise CheckpointError(f"{where}: unknown feature kind {_q(kind)} in header (known: {', '.join(FEATURE_KINDS)})")
    if not isinstance(arch.get("memory", False), bool):
        raise CheckpointError(f"{where}: architecture memory must be true or false, got {_q(arch['memory'])}")
    in_dim = header["in_dim"]
    if isinstance(in_dim, bool) or not isinstance(in_dim, int) or in_dim < 1:
        raise bad(f"in_dim must be a positive integer, got {_q(in_dim)}")
    for key in ("info_keys", "feature_names"):
        val = header[key]
        if not isinstance(val, list) or not all(isinstance(x, str) for x in val):
            raise bad(f"{key} must be a list of strings")
    norm = header["normalization"]
    if not isinstance(norm, dict) or set(norm) != {"mean", "std"}:
        raise bad("normalization must hold exactly mean and std")
    for key in ("mean", "std"):
        vals = norm[key]
        if not isinstance(vals, list) or len(vals) != in_dim or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in vals
        ):
            raise bad(f"normalization.{key} must be {in_dim} finite numbers")
    if not all(x > 0 for x in norm["std"]):
        raise bad("normalization.std must be > 0")
    if header["format_version"] >= 2:
        recs = header.get("tensors")
        if not isinstance(recs, dict) or not recs:
            raise bad("format 2 needs the tensor records (tensors)")
        for name, rec in recs.items():
            ok = (
                isinstance(rec, dict) and set(rec) == {"dtype", "shape", "sha256"} and isinstance(rec["dtype"], str)
                and isinstance(rec["shape"], list) and all(isinstance(n, int) and n >= 0 for n in rec["shape"])
                and isinstance(rec["sha256"], str) and bool(_SHA256.match(rec["sha256"]))
            )
            if not ok:
                raise bad(f"tensors.{name} must hold dtype, shape and a SHA-256 hex digest")


def read_header(path: str | Path) -> dict[str, Any]:
    """The checked JSON header of a checkpoint (raises :class:`CheckpointError` like :func:`load_policy`)."""
    return _read(Path(path))[0]


def _build(path: Path, header: dict[str, Any], state: dict[str, torch.Tensor]) -> HeadingPolicy:
    player = header["player"]
    arch = header["architecture"]  # checked against the schema by _read
    kind = arch.get("features", "world")  # headers written before the los features have world ones
    memory = arch.get("memory", False)
    expected_dim, names = policy_input_dim(player, kind, memory), policy_input_names(player, kind, memory)
    if header["in_dim"] != expected_dim or list(header["feature_names"]) != list(names):
        raise CheckpointError(
            f"{path}: features do not match this learngame's {player} {kind} features (memory={memory})"
            f" (checkpoint in_dim {header['in_dim']}, expected {expected_dim})"
        )
    if list(header["info_keys"]) != list(INFO_KEYS[player]):
        raise CheckpointError(f"{path}: information-set keys {header['info_keys']} are not the {player}'s")
    try:
        cfg = PolicyConfig(tuple(arch["hidden"]), arch["activation"], kind, memory)
        cfg.validate("architecture")
        net = HeadingPolicy(int(header["in_dim"]), cfg).to(getattr(torch, arch["dtype"]))
    except (ConfigError, TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: invalid architecture in header ({_one_line(e)})") from None
    expected = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    got = {k: tuple(v.shape) for k, v in state.items()}
    if expected != got:
        miss = sorted(set(expected) - set(got))
        extra = sorted(set(got) - set(expected))
        shape = [k for k in expected if k in got and expected[k] != got[k]]
        detail = "; ".join(
            s for s in (
                f"missing {', '.join(miss[:3])}" if miss else "",
                f"unexpected {', '.join(extra[:3])}" if extra else "",
                (f"shape of {shape[0]} is {got[shape[0]]}, header implies {expected[shape[0]]}") if shape else "",
            ) if s
        )
        raise CheckpointError(
            f"{path}: architecture mismatch: state dict does not fit header hidden={arch['hidden']} ({detail})"
        )
    bad = [k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        raise CheckpointError(f"{path}: non-finite values in {bad[0]}")
    net.load_state_dict(state, strict=True)
    norm = header["normalization"]
    try:
        same = torch.allclose(torch.tensor(norm["mean"], dtype=torch.float64), net.obs_mean.double()) and \
            torch.allclose(torch.tensor(norm["std"], dtype=torch.float64), net.obs_std.double())
    except (KeyError, TypeError, RuntimeError, ValueError):
        same = False
    if not same:
        raise CheckpointError(f"{path}: header normalization disagrees with the state dict's obs_mean/obs_std")
    return net


def load_policy(path: str | Path, device: str | torch.device = "cpu", player: str | None = None) -> PolicyStrategy:
    """Load a checkpoint as a :class:`PolicyStrategy` on ``device``; ``player`` (if given) must match."""
    path = Path(path)
    header, state = _read(path)
    held = header["player"]
    if player is not None and player != held:
        raise CheckpointError(f"{path}: wrong player: checkpoint holds a {held} policy, a {player} one was requested")
    net = _build(path, header, state)
    net = net.to(device).eval()
    return PolicyStrategy(net, held, header)


CHECKPOINT = "checkpoint:"
"""The strategy-spec prefix of a learned policy (``checkpoint:PATH``)."""


def resolve_checkpoint(spec: str | Path, base: str | Path | None = None) -> Path:
    """The file a ``checkpoint:PATH`` spec (or a bare PATH) names: the one resolver every command uses.

    PATH as given when it is absolute or exists (from the current folder); else PATH under ``base`` (a suite
    file's folder) or one of its parents; else the shipped checkpoint of that name or ``checkpoints/...`` path
    (:func:`learngame.infra.resources.find`: also from a wheel or another folder); else PATH unchanged, so the
    caller's "not found" names what the user typed. Exported programs (``learngame export``) resolve alike.
    """
    text = str(spec)
    p = Path(text[len(CHECKPOINT):] if text.startswith(CHECKPOINT) else text)
    if p.is_absolute() or p.exists():
        return p
    if base is not None:
        for folder in (Path(base), *Path(base).parents):
            if (folder / p).exists():
                return folder / p
    return find("checkpoints", p) or p


def training_scenario(path: str | Path, who: str = "policy") -> tuple[ScenarioConfig, DistributionConfig]:
    """``(ScenarioConfig, DistributionConfig)`` a checkpoint was trained on (its header's ``train_config``), so a
    later job plays the same mixture of games; a header without them is a one-line ``ConfigError``."""
    train = read_header(path).get("train_config") or {}
    try:
        return (from_dict(ScenarioConfig, train["scenario"], "scenario"),
                from_dict(DistributionConfig, train["distribution"], "distribution"))
    except (KeyError, TypeError):
        raise ConfigError(
            f"scenario: the {who} checkpoint's header has no training scenario/distribution; give them in the config"
        ) from None


def checkpoint_provenance(path: str | Path) -> dict[str, Any]:
    """Where a run started from: the checkpoint's path, SHA-256 and its own provenance (recorded in the new header)."""
    h = read_header(path)
    return {
        "path": str(path), "sha256": file_sha256(path), "provenance": h.get("provenance"),
        "dataset": h.get("dataset"), "train_config_name": (h.get("train_config") or {}).get("name"),
    }
