"""The ONE place where the benchmarks call the torch experts (``learngame.experts``).

Everything else in ``benchmarks/`` reaches the torch solver through these functions, so a rework of the
solver internals only has to re-point this file. Entry points used:

- ``gauss_seidel.GSOptions``, ``solve_game(info, opts, deciding, warm_p, warm_e)``,
  ``solve_deceptive(info, opts, alpha_o, alpha_d, warm_e, model)`` (whole decisions);
- ``gauss_seidel.pursuer_problem / evader_problem / deceptive_problem`` and ``HorizonProblem.objective``
  (the torch problems, for the 1e-12 truth checks of the numpy closed forms);
- ``solver.SolverOptions``, ``solver.solve_multistart(prob, starts, opts, viol_tol)`` (inner solves);
- ``gauss_seidel.fan_starts / zigzag_start / deceptive_starts / inner_problem_starts`` (only to test that the
  peers' numpy starts are the expert's);
- ``problems.risk_matrices`` (test only) and the strategy classes via ``learngame.strategies.registry``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from learngame.experts import problems as _problems
from learngame.experts.strategies import DeceptiveSettings, RHCSettings
from learngame.experts.torch_backend import gauss_seidel as _gs
from learngame.experts.torch_backend import solver as _solver
from learngame.strategies.registry import make_strategy, settings_from

from .np_problems import PeerOptions

GSOptions = _gs.GSOptions
SolverOptions = _solver.SolverOptions
HorizonProblem = _problems.HorizonProblem
fan_starts = _gs.fan_starts
zigzag_start = _gs.zigzag_start
deceptive_starts = _gs.deceptive_starts
inner_problem_starts = _gs.inner_problem_starts
risk_matrices = _problems.risk_matrices

DTYPE = torch.float64


# ---- settings ---------------------------------------------------------------------------------------


def expert_settings(spec: str, settings: dict[str, Any] | None = None, player: str = "pursuer") -> RHCSettings:
    """The expert's typed settings for a registry spec (``rhc`` or ``deceptive``), defaults filled in."""
    cls = DeceptiveSettings if spec == "deceptive" else RHCSettings
    return settings_from(cls, player, dict(settings or {}))


def peer_options(s: RHCSettings, relevance: str = "logistic", viol_tol: float | None = None) -> PeerOptions:
    """The peers' options equal to what the expert builds from ``s`` (``_RHCBase.__init__``): its game fields."""
    if s.objective != "paper":
        raise ValueError(f"the peers implement the paper's payoff only, not objective={s.objective!r}")
    kw = s.game_fields()
    kw["relevance"] = s.relevance or relevance
    if viol_tol is not None:
        kw["viol_tol"] = viol_tol
    return PeerOptions(**kw)


def gs_options(p: PeerOptions, max_iter: int | None = None) -> Any:
    """``GSOptions`` equal to the peers' options (solver iteration cap: the expert's default unless given)."""
    s = SolverOptions() if max_iter is None else SolverOptions(max_iter=max_iter)
    return GSOptions(**p.game_fields(), solver=s)


def make_expert(player: str, spec: str, settings: dict[str, Any] | None = None, scenario=None):
    """The torch expert strategy for ``(player, spec)`` from the registry."""
    return make_strategy(player, spec, settings or {}, scenario)


# ---- data conversion ---------------------------------------------------------------------------------


def to_tensordict(info: dict[str, np.ndarray], dtype: torch.dtype = DTYPE) -> TensorDict:
    """Batched numpy information set ``{key: [M, ...]}`` -> TensorDict (``polar`` stays bool)."""
    M = next(iter(info.values())).shape[0]
    out = {}
    for k, v in info.items():
        t = torch.as_tensor(np.ascontiguousarray(v))
        out[k] = t if t.dtype == torch.bool else t.to(dtype)
    return TensorDict(out, batch_size=[M])


def info_to_numpy(info: TensorDict) -> dict[str, np.ndarray]:
    """TensorDict information set -> ``{key: numpy [B, ...]}`` (float64; ``polar`` bool)."""
    out = {}
    for k in info.keys():
        v = info[k].detach().cpu()
        out[k] = v.numpy() if v.dtype == torch.bool else v.to(torch.float64).numpy()
    return out


# ---- torch problems and inner solves -------------------------------------------------------------------


def torch_inner_problem(game: str, info: TensorDict, target: torch.Tensor | None, p: PeerOptions,
                        alpha_o: float = 0.0, alpha_d: float = 1.0):
    """The expert's ``HorizonProblem`` for a batch of inner instances of ``game``."""
    opts = gs_options(p)
    if game.startswith("P"):
        return _gs.pursuer_problem(info, target, opts, with_risk=True)
    if game == "E_o":
        return _gs.evader_problem(info, target, opts, true_world=True)
    if game == "E_d":
        M = info.shape[0]
        return _gs.deceptive_problem(info, opts, torch.full((M,), float(alpha_o), dtype=DTYPE),
                                     torch.full((M,), float(alpha_d), dtype=DTYPE))
    raise ValueError(f"unknown game {game!r}")


def torch_objective(prob, theta: np.ndarray) -> np.ndarray:
    """``HorizonProblem.objective`` at numpy headings ``[M, N]``."""
    return prob.objective(torch.as_tensor(theta, dtype=DTYPE)).numpy()


def torch_inner_solve(prob, starts: np.ndarray, p: PeerOptions, max_iter: int | None = None,
                      method: str | None = None) -> dict[str, np.ndarray]:
    """The expert's multi-start inner solve from ``starts [M, K, N]``: ``theta, violation, feasible, converged``
    (``method``: ``SolverOptions.method``, default the expert's)."""
    sopts = gs_options(p, max_iter).solver
    if method is not None:
        sopts = replace(sopts, method=method)
    res, feas = _solver.solve_multistart(prob, torch.as_tensor(starts, dtype=DTYPE), sopts, p.viol_tol)
    return {"theta": res.theta.numpy(), "violation": res.violation.numpy(), "feasible": feas.numpy(),
            "converged": res.converged.numpy(), "iters": res.iters.numpy()}


# ---- whole decisions -------------------------------------------------------------------------------


def torch_decisions(game: str, info: TensorDict, p: PeerOptions, alpha_o: float = 0.0, alpha_d: float = 1.0,
                    max_iter: int | None = None) -> dict[str, np.ndarray]:
    """``B`` cold decisions at once: ``game`` = ``P`` (Pursuer_Game: P_o / P_r from ``Q``), ``E_o``
    (Evader_Game) or ``E_d``. Returns numpy ``theta_p, theta_e, converged, sweeps, feasible, objective``."""
    opts = gs_options(p, max_iter)
    if game == "E_d":
        sol = _gs.solve_deceptive(info, opts, alpha_o, alpha_d)
    else:
        sol = _gs.solve_game(info, opts, "pursuer" if game.startswith("P") else "evader")
    out = {k: getattr(sol, k) for k in ("theta_p", "theta_e", "converged", "sweeps", "feasible", "objective", "violation")}
    out["cycled"] = sol.cycled if sol.cycled is not None else torch.zeros_like(sol.converged)
    return {k: v.detach().cpu().numpy() for k, v in out.items()}
