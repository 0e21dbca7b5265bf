"""MLP feedback policies: features -> unit heading, usable as a ``TensorDictModule`` and as a Strategy.

The players of the paper choose headings at fixed speeds (``u = u_c [cos theta, sin theta]``, Sec. 5.1),
so a policy outputs a normalised 2-D vector instead of an angle: no wrap-around at ``+-pi``, and the
cosine/angular losses of behaviour cloning are smooth in it. Input normalisation (``obs_mean``,
``obs_std``) is a pair of buffers, so it is saved and loaded with the weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import Tensor, nn

from learngame.game.info import PLAYERS
from learngame.infra.config import ConfigError
from learngame.policies.features import (
    FEATURE_KINDS,
    INFO_KEYS,
    from_frame,
    policy_frame,
    policy_input_dim,
    policy_inputs,
)
from learngame.strategies.base import Strategy

ACTIVATIONS: dict[str, type[nn.Module]] = {
    "tanh": nn.Tanh,
    "relu": nn.ReLU,
    "elu": nn.ELU,
    "gelu": nn.GELU,
    "silu": nn.SiLU,
    "softplus": nn.Softplus,
}
"""Hidden-layer activations by name."""

MIN_STD = 1e-6
"""Floor of ``obs_std``: constant features (e.g. ``dt`` in a dataset with one ``dt``) are only centred."""


@dataclass
class PolicyConfig:
    """Architecture of a :class:`HeadingPolicy`."""

    hidden: tuple[int, ...] = (128, 128)
    """Widths of the hidden layers (may be empty: a linear policy)."""
    activation: str = "tanh"
    """Hidden activation: tanh, relu, elu, gelu, silu or softplus."""
    features: str = "world"
    """Input features and output frame (learngame.policies.features): ``world`` axes or ``los``, the
    player's line-of-sight frame (rotation-equivariant policy: the heading is predicted in that frame)."""
    memory: bool = False
    """Also input the player's own previous command (:data:`learngame.policies.features.MEMORY_FEATURES`);
    the strategy keeps it per episode row, as the RHC experts keep their warm starts."""

    def validate(self, prefix: str = "policy") -> None:
        for i, h in enumerate(self.hidden):
            if isinstance(h, bool) or not isinstance(h, int) or h < 1:
                raise ConfigError(f"{prefix}.hidden[{i}]: must be a positive integer, got {h!r}")
        if self.activation not in ACTIVATIONS:
            raise ConfigError(f"{prefix}.activation: unknown {self.activation!r}; choose from {sorted(ACTIVATIONS)}")
        if self.features not in FEATURE_KINDS:
            raise ConfigError(f"{prefix}.features: unknown {self.features!r}; choose from {list(FEATURE_KINDS)}")


def normalization_stats(features: Tensor) -> tuple[Tensor, Tensor]:
    """Column mean and standard deviation ``[F]`` of ``features [N, F]`` (std floored at ``MIN_STD``)."""
    f = features.reshape(-1, features.shape[-1]).double()
    return f.mean(0), f.std(0, correction=0).clamp_min(MIN_STD)


class HeadingPolicy(nn.Module):
    """``features [..., F] -> unit heading [..., 2]`` through an MLP on standardised inputs."""

    def __init__(self, in_dim: int, cfg: PolicyConfig | None = None) -> None:
        super().__init__()
        cfg = cfg or PolicyConfig()
        cfg.validate()
        if isinstance(in_dim, bool) or not isinstance(in_dim, int) or in_dim < 1:
            raise ValueError(f"in_dim must be a positive integer, got {in_dim!r}")
        self.in_dim = in_dim
        self.cfg = PolicyConfig(tuple(int(h) for h in cfg.hidden), cfg.activation, cfg.features, bool(cfg.memory))
        layers: list[nn.Module] = []
        width = in_dim
        for h in self.cfg.hidden:
            layers += [nn.Linear(width, h), ACTIVATIONS[self.cfg.activation]()]
            width = h
        layers.append(nn.Linear(width, 2))
        self.mlp = nn.Sequential(*layers)
        self.register_buffer("obs_mean", torch.zeros(in_dim))
        self.register_buffer("obs_std", torch.ones(in_dim))

    @torch.no_grad()
    def set_normalization(self, mean: Tensor, std: Tensor) -> None:
        """Store the input normalisation ``(f - mean) / std`` (std floored at ``MIN_STD``)."""
        mean = torch.as_tensor(mean).reshape(-1)
        std = torch.as_tensor(std).reshape(-1)
        if mean.numel() != self.in_dim or std.numel() != self.in_dim:
            raise ValueError(f"normalisation must have {self.in_dim} entries, got {mean.numel()} and {std.numel()}")
        if not (torch.isfinite(mean).all() and torch.isfinite(std).all()):
            raise ValueError("normalisation mean/std must be finite")
        self.obs_mean.copy_(mean.to(self.obs_mean))
        self.obs_std.copy_(std.to(self.obs_std).clamp_min(MIN_STD))

    def raw(self, features: Tensor) -> Tensor:
        """Un-normalised 2-D output of the MLP (before projecting onto the unit circle)."""
        x = (features.to(self.obs_mean.dtype) - self.obs_mean) / self.obs_std
        return self.mlp(x)

    def forward(self, features: Tensor) -> Tensor:
        """Unit heading vector ``[..., 2]``."""
        y = self.raw(features)
        return y / torch.linalg.vector_norm(y, dim=-1, keepdim=True).clamp_min(1e-12)

    def check_player(self, player: str) -> None:
        """Raise ``ValueError`` unless the input size fits ``player``'s features (kind, memory) of ``cfg``."""
        kind, memory = self.cfg.features, self.cfg.memory
        want = policy_input_dim(player, kind, memory)
        if self.in_dim != want:
            raise ValueError(f"a {player} {kind} policy (memory={memory}) needs in_dim={want}, got {self.in_dim}")

    def as_tensordict_module(self, in_key: str | tuple[str, ...] = "obs", out_key: str | tuple[str, ...] = "heading"):
        """This network as a ``TensorDictModule`` reading ``in_key`` and writing ``out_key``."""
        return TensorDictModule(self, in_keys=[in_key], out_keys=[out_key])


class MemoryRows:
    """Per-episode-row memory of a policy's own previous command (for policies with ``memory``).

    :meth:`act_rows` keeps the previous command per row (cleared by :meth:`reset` and at ``t == 0``) and calls
    ``act_given(info, prev)``; memoryless policies go straight to ``act_given(info)``. Shared by
    :class:`PolicyStrategy`, the fast path and the exported programs' strategies.
    """

    _prev: Tensor | None = None

    @property
    def uses_memory(self) -> bool:  # pragma: no cover - overridden
        return False

    def _init_memory(self) -> None:
        self._prev = None  # previous command per episode row (NaN: none yet)

    def act_given(self, info: TensorDict, prev_action: Tensor | None = None) -> TensorDict:  # pragma: no cover
        raise NotImplementedError

    def reset(self, info: TensorDict, mask: Tensor | None = None) -> None:
        if mask is None or self._prev is None:
            self._prev = None
            return
        self._prev = torch.where(mask.to(self._prev.device).unsqueeze(-1), torch.nan, self._prev)

    def act(self, info: TensorDict) -> TensorDict:
        return self.act_rows(info, None)

    def act_rows(self, info: TensorDict, rows: Tensor | None) -> TensorDict:
        if not self.uses_memory:
            return self.act_given(info)
        x = info["x_p"]
        if rows is None:
            n = info.batch_size[0]
        else:
            n = int(rows.max()) + 1 if rows.numel() else 0
        if self._prev is None or self._prev.shape[0] < n or (rows is None and self._prev.shape[0] != n):
            old = self._prev
            self._prev = torch.full((n, 2), torch.nan, dtype=x.dtype, device=x.device)
            if old is not None and rows is not None:
                self._prev[: old.shape[0]] = old.to(self._prev)
        idx = torch.arange(n, device=x.device) if rows is None else rows.to(x.device)
        prev = torch.where((info["t"] == 0).unsqueeze(-1), torch.nan, self._prev[idx].to(x))
        out = self.act_given(info, prev)
        self._prev = self._prev.index_copy(0, idx, out["action"].detach().to(self._prev))
        return out


class PolicyStrategy(MemoryRows, Strategy):
    """A learned feedback strategy: ``info -> features -> heading -> speed * heading``.

    A ``los`` network's heading is in the line-of-sight frame and is rotated back to the world axes here.

    ``speed`` is ``info["u_c"]`` for the pursuer and ``info["v_c"]`` for the evader. The features come from
    :mod:`learngame.policies.features`, which read only the player's information set. ``act`` runs without
    autograd unless ``differentiable=True``. The action has the info set's dtype and device.

    A network with ``memory`` also reads the player's previous command: :meth:`act_rows` keeps it per
    episode row (cleared by :meth:`reset` and at ``t == 0``); :meth:`act_given` takes it explicitly.
    """

    def __init__(
        self, net: HeadingPolicy, player: str, header: dict | None = None, differentiable: bool = False
    ) -> None:
        if player not in PLAYERS:
            raise ValueError(f"player must be 'pursuer' or 'evader', got {player!r}")
        net.check_player(player)
        self.net = net
        self.player = player  # type: ignore[misc]  # per-instance: one class serves both players
        self.header = dict(header or {})
        self.differentiable = differentiable
        self._init_memory()

    @property
    def device(self) -> torch.device:
        return self.net.obs_mean.device

    @property
    def uses_memory(self) -> bool:
        return self.net.cfg.memory

    def features(self, info: TensorDict, prev_action: Tensor | None = None) -> Tensor:
        """The network's input for ``info`` (see :func:`learngame.policies.features.policy_inputs`)."""
        if self.uses_memory and prev_action is None:
            prev_action = torch.full(info["x_p"].shape, torch.nan, dtype=info["x_p"].dtype, device=info["x_p"].device)
        return policy_inputs(self.player, info, self.net.cfg.features, prev_action if self.uses_memory else None)

    def act_given(self, info: TensorDict, prev_action: Tensor | None = None) -> TensorDict:
        """The command for ``info`` given the previous one (``[B, 2]``, NaN rows = none; memory nets only)."""
        speed = info["u_c"] if self.player == "pursuer" else info["v_c"]
        with torch.set_grad_enabled(self.differentiable and torch.is_grad_enabled()):
            f = self.features(info, prev_action).to(self.device)
            heading = self.net(f).to(dtype=speed.dtype, device=speed.device)
            frame = policy_frame(self.player, info, self.net.cfg.features)
            if frame is not None:
                heading = from_frame(heading, frame.to(heading))
        return TensorDict({"action": speed.unsqueeze(-1) * heading}, batch_size=info.batch_size, device=info.device)

    def as_tensordict_module(self, source: str = "info") -> PolicyModule:
        """This policy on a :class:`learngame.envs.game_env.PursuitEvasionEnv` TensorDict.

        Reads the env's own keys, ``(player, "info", k)`` for the player's information-set keys (or, with
        ``source="observation"``, the env's ``(player, "observation")``, which must then be in the
        checkpoint's feature kind: build the env with ``observation_kind=`` the policy's ``features``), and
        writes the world-frame command ``(player, "action")`` (speed ``u_c`` / ``v_c``).
        Usable as ``env.rollout(n, policy=TensorDictSequential(p.as_tensordict_module(), e.as_tensordict_module()))``.
        The raw network is ``self.net.as_tensordict_module(in_key, out_key)`` (features -> frame heading).
        """
        return PolicyModule(self, source)

    def __repr__(self) -> str:
        c = self.net.cfg
        return (f"PolicyStrategy(player={self.player!r}, hidden={c.hidden}, activation={c.activation!r},"
                f" features={c.features!r}, memory={c.memory})")


class PolicyModule(TensorDictModuleBase):
    """A :class:`PolicyStrategy` as a torchrl policy module: the player's keys in, world-frame action out.

    ``in_keys``: ``(player, "info", k)`` for ``k`` in the player's information-set keys (plus
    ``(player, "observation")`` when ``source="observation"``); ``out_keys``: ``(player, "action")``.
    A memory policy keeps its previous command per row (cleared at ``t == 0``, i.e. after an env reset);
    it needs ``source="info"``.
    """

    def __init__(self, strategy: PolicyStrategy, source: str = "info") -> None:
        super().__init__()
        if source not in ("info", "observation"):
            raise ValueError(f"source must be 'info' or 'observation', got {source!r}")
        if source == "observation" and strategy.uses_memory:
            raise ValueError("a policy with memory needs source='info' (the env observation has no previous command)")
        self.strategy = strategy
        self.net = strategy.net  # a submodule: .to(device) and .parameters() reach the weights
        self.source = source
        p = strategy.player
        self.player = p
        self.in_keys = [(p, "info", k) for k in INFO_KEYS[p]] + ([(p, "observation")] if source == "observation" else [])
        self.out_keys = [(p, "action")]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        p, strat = self.player, self.strategy
        info = tensordict.get((p, "info")).select(*INFO_KEYS[p])
        if self.source == "info":
            action = strat.act_rows(info, None)["action"]
        else:
            obs = tensordict.get((p, "observation"))
            if obs.shape[-1] != self.net.in_dim:
                raise ValueError(
                    f"({p}, 'observation') has {obs.shape[-1]} columns; this {self.net.cfg.features} policy needs"
                    f" {self.net.in_dim}: build the env with observation_kind={self.net.cfg.features!r}"
                )
            speed = info["u_c"] if p == "pursuer" else info["v_c"]
            with torch.set_grad_enabled(strat.differentiable and torch.is_grad_enabled()):
                heading = self.net(obs.to(strat.device)).to(dtype=speed.dtype, device=speed.device)
                frame = policy_frame(p, info, self.net.cfg.features)
                if frame is not None:
                    heading = from_frame(heading, frame.to(heading))
            action = speed.unsqueeze(-1) * heading
        tensordict.set((p, "action"), action)
        return tensordict
