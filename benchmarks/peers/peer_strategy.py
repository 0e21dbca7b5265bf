"""A serial peer (numpy SLSQP or CasADi/IPOPT decisions) behind the ``learngame`` Strategy interface, so it
plays closed-loop games through :func:`learngame.simulate.simulate` exactly like the torch experts.

Per call the information set is converted to numpy once and every row is decided on its own
(:mod:`benchmarks.peers.decisions`). Like the torch strategies it keeps per-row warm starts (the previous
plans shifted one step, last heading repeated; NaN rows and rows at ``t == 0`` start cold; no memory at
all before the first decision) and refuses a pursuer information set holding keys outside ``I_P``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from learngame.game.info import PURSUER_KEYS
from learngame.strategies.base import Strategy

from . import adapter
from .decisions import deceptive_decision, game_decision
from .numpy_slsqp import SlsqpInner


class PeerStrategy(Strategy):
    """``spec`` = ``rhc`` (pursuer: Pursuer_Game, evader: Evader_Game) or ``deceptive`` (evader, E_d), with the
    expert's settings (same names and defaults) and an inner solver (default numpy SLSQP)."""

    def __init__(self, player: str, spec: str = "rhc", settings: dict[str, Any] | None = None, scenario=None,
                 inner=None):
        if spec not in ("rhc", "deceptive") or (spec == "deceptive" and player != "evader"):
            raise ValueError(f"PeerStrategy: no {spec!r} strategy for the {player}")
        self.player = player  # type: ignore[misc]
        self.spec = spec
        self.settings = adapter.expert_settings(spec, settings, player)
        if spec == "deceptive" and self.settings.pursuer_model != "pure_pursuit":
            raise ValueError("PeerStrategy: the deceptive peer models the pursuer by pure pursuit only")
        relevance = getattr(scenario, "relevance", "logistic")
        self.opts = adapter.peer_options(self.settings, relevance)
        self.inner = inner or SlsqpInner(viol_tol=self.opts.viol_tol)
        self._warm_p: np.ndarray | None = None
        self._warm_e: np.ndarray | None = None
        self.last_stats: TensorDict | None = None

    def reset(self, info: TensorDict, mask: torch.Tensor | None = None) -> None:
        if mask is None or self._warm_p is None:
            self._warm_p = self._warm_e = None
            return
        m = mask.cpu().numpy()
        n = min(m.shape[0], self._warm_p.shape[0])
        self._warm_p[:n][m[:n]] = np.nan
        self._warm_e[:n][m[:n]] = np.nan

    def act(self, info: TensorDict) -> TensorDict:
        return self.act_rows(info, None)

    def act_rows(self, info: TensorDict, rows: torch.Tensor | None) -> TensorDict:
        if self.player == "pursuer":
            extra = set(info.keys()) - set(PURSUER_KEYS)
            if extra:
                raise ValueError(f"PeerStrategy: information set holds keys outside I_P: {sorted(extra)}")
        t0 = time.perf_counter()
        x = adapter.info_to_numpy(info)
        B = info.shape[0]
        N = self.opts.N
        idx = np.arange(B) if rows is None else rows.cpu().numpy()
        have_memory = self.settings.warm_start and self._warm_p is not None and (
            self._warm_p.shape[0] == B if rows is None else self._warm_p.shape[0] > int(idx.max()))
        th_p = np.zeros((B, N))
        th_e = np.zeros((B, N))
        look_p = np.zeros((B, N, 2))
        look_e = np.zeros((B, N, 2))
        diag = {k: np.zeros(B) for k in ("converged", "sweeps", "violation", "feasible", "objective", "cycled")}
        for b in range(B):
            row = {k: v[b] for k, v in x.items()}
            wp = we = None
            if have_memory:
                fresh = float(row["t"]) == 0.0
                wp = np.full(N, np.nan) if fresh else self._warm_p[idx[b]]
                we = np.full(N, np.nan) if fresh else self._warm_e[idx[b]]
            if self.spec == "deceptive":
                d = deceptive_decision(row, self.opts, self.settings.alpha_o, self.settings.alpha_d, self.inner, we)
            else:
                d = game_decision(row, self.opts, self.player, self.inner, wp, we)
            th_p[b], th_e[b], look_p[b], look_e[b] = d.theta_p, d.theta_e, d.lookahead_p, d.lookahead_e
            for k in diag:
                diag[k][b] = float(getattr(d, k))
        self._store(th_p, th_e, rows, B)
        wall = time.perf_counter() - t0
        like = info["x_p"]
        own_th, speed = (th_p, x["u_c"]) if self.player == "pursuer" else (th_e, x["v_c"])
        act = np.stack([np.cos(own_th[:, 0]), np.sin(own_th[:, 0])], -1) * speed[:, None]
        own, opp = (look_p, look_e) if self.player == "pursuer" else (look_e, look_p)

        def cast(a: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(a).to(dtype=like.dtype, device=like.device)

        out = TensorDict({"action": cast(act), "lookahead": cast(own), "lookahead_opponent": cast(opp)},
                         batch_size=info.batch_size)
        for k in ("converged", "feasible", "cycled"):
            out[k] = torch.as_tensor(diag[k] > 0.5, device=like.device)
        out["sweeps"] = torch.as_tensor(diag["sweeps"].astype(np.int64), device=like.device)
        out["violation"] = cast(diag["violation"])
        stats = out.exclude("action", "lookahead", "lookahead_opponent").clone()
        stats["objective"] = torch.as_tensor(diag["objective"])
        stats["wall_time"] = torch.full((B,), wall / max(B, 1), dtype=torch.float64)
        self.last_stats = stats
        return out

    def _store(self, th_p: np.ndarray, th_e: np.ndarray, rows: torch.Tensor | None, B: int) -> None:
        def shift(th: np.ndarray) -> np.ndarray:
            return np.concatenate([th[:, 1:], th[:, -1:]], 1)

        wp, we = shift(th_p), shift(th_e)
        if rows is None:
            self._warm_p, self._warm_e = wp, we
            return
        r = rows.cpu().numpy()
        size = int(r.max()) + 1
        if self._warm_p is None or self._warm_p.shape[0] < size:
            n = size if self._warm_p is None else max(size, self._warm_p.shape[0])
            new_p, new_e = np.full((n, wp.shape[1]), np.nan), np.full((n, we.shape[1]), np.nan)
            if self._warm_p is not None:
                new_p[: self._warm_p.shape[0]], new_e[: self._warm_e.shape[0]] = self._warm_p, self._warm_e
            self._warm_p, self._warm_e = new_p, new_e
        self._warm_p[r], self._warm_e[r] = wp, we
