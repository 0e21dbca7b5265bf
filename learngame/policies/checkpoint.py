"""Safe, atomic policy checkpoints: a state dict plus a JSON header, loaded with ``weights_only=True``.

File layout (a ``torch.save`` zip archive holding only strings and tensors, so nothing is unpickled)::

    {"format": "learngame-policy", "header_json": "<JSON text>", "state_dict": {name: Tensor}}

The header records the format version, architecture, input size, normalisation, player, information
set keys, feature names, the training config, dataset and code provenance (git commit, package versions)
and validation metrics. Writes go to a temporary file in the same folder, are fsync'ed and then renamed
over the target (``os.replace``), so a reader sees either the old file or the complete new one.

Every problem found while loading raises :class:`CheckpointError` with a one-line message naming the
file and what is wrong: missing, truncated or corrupt, not a policy checkpoint, unsupported format
version, missing header fields, wrong player, or an architecture that does not match the state dict.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import pickle
import tempfile
from pathlib import Path
from typing import Any

import torch

from learngame.config import ConfigError, to_dict
from learngame.policies.features import FEATURE_KINDS, INFO_KEYS, policy_input_dim, policy_input_names
from learngame.policies.mlp import HeadingPolicy, PolicyConfig, PolicyStrategy

FORMAT = "learngame-policy"
FORMAT_VERSION = 1
SUPPORTED_VERSIONS = (1,)
REQUIRED_FIELDS = (
    "format", "format_version", "game", "player", "architecture", "in_dim", "normalization",
    "info_keys", "feature_names",
)
"""Header fields a checkpoint must carry to be loaded."""
ARCH_FIELDS = ("class", "hidden", "activation", "out_dim", "dtype")


class CheckpointError(ValueError):
    """A policy checkpoint cannot be used; the one-line message names the file and the problem."""


def _one_line(text: str, limit: int = 160) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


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
    from learngame.runs import git_commit, package_versions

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


def save_policy(
    path: str | Path,
    net: HeadingPolicy,
    *,
    player: str,
    policy_cfg: PolicyConfig | None = None,
    game: str = "pursuit-evasion-uncertain-obstacle",
    train_config: Any = None,
    dataset: Any = None,
    metrics: Any = None,
) -> Path:
    """Write ``net`` and its header to ``path`` atomically (temp file + fsync + ``os.replace``)."""
    path = Path(path)
    header = make_header(
        net, player=player, policy_cfg=policy_cfg, game=game, train_config=train_config, dataset=dataset,
        metrics=metrics,
    )
    payload = {
        "format": FORMAT,
        "header_json": json.dumps(header, sort_keys=True),
        "state_dict": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give the file the usual permissions
        with os.fdopen(fd, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # make the rename itself durable
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    return path


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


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
    try:
        header = json.loads(payload["header_json"])
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: checkpoint header is corrupt ({_one_line(e)})") from None
    if not isinstance(header, dict):
        raise CheckpointError(f"{path}: checkpoint header is corrupt (not a JSON object)")
    missing = [k for k in REQUIRED_FIELDS if k not in header]
    if missing:
        raise CheckpointError(f"{path}: checkpoint header lacks field(s) {', '.join(missing)}")
    if header["format"] != FORMAT:
        raise CheckpointError(f"{path}: header format {header['format']!r} is not {FORMAT!r}")
    if header["format_version"] not in SUPPORTED_VERSIONS:
        raise CheckpointError(
            f"{path}: unsupported checkpoint format version {header['format_version']!r}"
            f" (this learngame reads {', '.join(map(str, SUPPORTED_VERSIONS))})"
        )
    arch = header["architecture"]
    if not isinstance(arch, dict) or any(k not in arch for k in ARCH_FIELDS):
        lacking = [k for k in ARCH_FIELDS if not isinstance(arch, dict) or k not in arch]
        raise CheckpointError(f"{path}: checkpoint header architecture lacks field(s) {', '.join(lacking)}")
    state = payload.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(f"{path}: checkpoint has no tensor state dict")
    return header, state


def read_header(path: str | Path) -> dict[str, Any]:
    """The checked JSON header of a checkpoint (raises :class:`CheckpointError` like :func:`load_policy`)."""
    return _read(Path(path))[0]


def _build(path: Path, header: dict[str, Any], state: dict[str, torch.Tensor]) -> HeadingPolicy:
    player = header["player"]
    arch = header["architecture"]
    if arch["class"] != "HeadingPolicy" or arch["out_dim"] != 2:
        raise CheckpointError(f"{path}: unknown architecture {arch['class']!r} with out_dim {arch['out_dim']!r}")
    if arch["dtype"] not in ("float32", "float64"):
        raise CheckpointError(f"{path}: unsupported architecture dtype {arch['dtype']!r}")
    kind = arch.get("features", "world")  # headers written before the los features have world ones
    if kind not in FEATURE_KINDS:
        raise CheckpointError(f"{path}: unknown feature kind {kind!r} in header (known: {', '.join(FEATURE_KINDS)})")
    memory = arch.get("memory", False)
    if not isinstance(memory, bool):
        raise CheckpointError(f"{path}: architecture memory must be true or false, got {memory!r}")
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
    if held not in INFO_KEYS:
        raise CheckpointError(f"{path}: header names an unknown player {held!r}")
    if player is not None and player != held:
        raise CheckpointError(f"{path}: wrong player: checkpoint holds a {held} policy, a {player} one was requested")
    net = _build(path, header, state)
    net = net.to(device).eval()
    return PolicyStrategy(net, held, header)
