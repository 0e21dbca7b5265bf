"""Distillation samples: the adapters between stored expert data and the ``(obs, target)`` pairs a heading
policy is fitted on.

- :func:`dataset_samples`: a ``learngame generate`` folder (:mod:`learngame.data.records`) or a previous
  distillation's ``dataset.pt`` -> the behaviour-cloning round's samples, checked against the config's player,
  expert and policy features;
- :func:`save_samples`: the aggregated, relabelled samples of a run (``dataset.pt``), atomic;
- :func:`previous_actions`: each record's previous command (the input of a policy with memory);
- :func:`mirrored`: the reflection across the line of sight (a symmetry of the game) as augmentation.

``cfg`` is a distillation config (see :mod:`learngame.training.dagger` for the fields read).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.data.records import load_dataset, load_episodes, read_manifest
from learngame.evaluation.metrics import outcome_counts
from learngame.infra.config import ConfigError, to_dict
from learngame.infra.fsutil import torch_save_atomic
from learngame.policies.features import mirror_signs, policy_input_names, policy_inputs
from learngame.training.dagger import policy_targets

SAMPLE_KEYS = ("obs", "target", "episode", "round", "val", "step")


def save_samples(path: Path, data: TensorDict, cfg: Any) -> Path:
    """Write relabelled samples as plain tensors plus the player/expert they belong to (atomic; a full disk is
    an ``OSError`` naming the file and leaves no temporary file)."""
    blob = {k: data[k].cpu() for k in SAMPLE_KEYS}
    blob["meta"] = {"format": "learngame-distill-samples", "player": cfg.player, "expert": to_dict(cfg.expert),
                    "feature_names": list(_input_names(cfg))}
    return torch_save_atomic(blob, path)


def _input_names(cfg: Any) -> tuple[str, ...]:
    return policy_input_names(cfg.player, cfg.policy.features, cfg.policy.memory)


def previous_actions(action: Tensor, episode: Tensor, step: Tensor) -> Tensor:
    """Each record's previous command in the same episode (NaN at its first decision); any record order."""
    order = torch.argsort(episode * (int(step.max()) + 2) + step)
    a, ep, st = action[order], episode[order], step[order]
    prev = torch.full_like(a, torch.nan)
    cont = (ep[1:] == ep[:-1]) & (st[1:] == st[:-1] + 1)
    prev[1:] = torch.where(cont.unsqueeze(-1), a[:-1], prev[1:])
    out = torch.empty_like(prev)
    out[order] = prev
    return out


def _saved_samples(cfg: Any, path: Path) -> tuple[TensorDict, int, dict[str, int]]:
    try:
        blob = torch.load(path, map_location=cfg.device, weights_only=True)
    except Exception as e:  # truncated, corrupt or pickled: one clear line, never a partial load
        raise ConfigError(f"dataset: cannot read {path} ({e.__class__.__name__}: {str(e).splitlines()[0][:120]})") from None
    meta = blob.get("meta", {}) if isinstance(blob, dict) else {}
    if meta.get("format") != "learngame-distill-samples":
        raise ConfigError(f"dataset: {path} is neither a generated dataset folder nor a distill dataset.pt")
    want = {"player": cfg.player, "expert": to_dict(cfg.expert),
            "feature_names": list(_input_names(cfg))}
    for k, v in want.items():
        if meta.get(k) != v:
            raise ConfigError(f"dataset: {path} holds {k}={meta.get(k)}, the config needs {v}")
    episode_ids, row = torch.unique(blob["episode"], return_inverse=True)
    samples = TensorDict({"obs": blob["obs"], "target": blob["target"], "row": row, "step": blob["step"]},
                         batch_size=[row.numel()])
    return samples, int(episode_ids.numel()), {}


def dataset_samples(cfg: Any, allow_partial: bool = False) -> tuple[TensorDict, int, dict[str, int]]:
    """The BC round's samples from a generated expert dataset (a ``learngame generate`` folder) or from a
    previous run's ``dataset.pt``: ``(samples, n_episodes, outcome counts)``. A generated dataset with chunks
    missing (or marked incomplete) is refused unless ``allow_partial``."""
    path = Path(cfg.dataset)  # type: ignore[arg-type]
    if path.is_file():
        return _saved_samples(cfg, path)
    manifest = read_manifest(path)
    if list(manifest[f"{cfg.player}_features"]) != list(policy_input_names(cfg.player)):
        raise ConfigError(f"dataset: {path} was generated with other {cfg.player} features than this learngame's")
    used = manifest["config"].get("game", {}).get(cfg.player, {})
    want = {"strategy": cfg.expert.strategy, "settings": dict(cfg.expert.settings)}
    if used and (used.get("strategy"), dict(used.get("settings") or {})) != (want["strategy"], want["settings"]):
        raise ConfigError(f"dataset: {path} holds a {cfg.player} expert {used}, the config's expert is {want}")
    steps = load_dataset(path, require_complete=not allow_partial, device=cfg.device)
    episode_ids, row = torch.unique(steps["episode"], return_inverse=True)
    kind = cfg.policy.features
    info = steps[(cfg.player, "info")]
    # world features are stored as they were computed; other kinds are computed from the stored info sets
    if kind == "world" and not cfg.policy.memory:
        obs = steps[(cfg.player, "obs")].float()
    else:
        prev = previous_actions(steps[(cfg.player, "action")], steps["episode"], steps["step"]) if cfg.policy.memory else None
        obs = policy_inputs(cfg.player, info, kind, prev).float()
    samples = TensorDict(
        {"obs": obs, "target": policy_targets(cfg.player, info, steps[(cfg.player, "heading")], kind),
         "row": row, "step": steps["step"]},
        batch_size=steps.batch_size,
    )
    return samples, int(episode_ids.numel()), outcome_counts(load_episodes(path, require_complete=not allow_partial)["outcome"])


def mirrored(cfg: Any, train: TensorDict) -> TensorDict:
    """``train`` plus its reflection across the line of sight when ``cfg.augment_mirror`` (else ``train``)."""
    if not cfg.augment_mirror:
        return train
    ref = train.clone()
    ref["obs"] = train["obs"] * mirror_signs(cfg.player, "los", cfg.policy.memory).to(train["obs"])
    ref["target"] = train["target"] * torch.tensor([1.0, -1.0]).to(train["target"])
    return torch.cat([train, ref])
