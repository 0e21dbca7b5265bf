"""The RHC experts do not depend on where the game sits (issue 22).

The game is invariant under translation, rotation and mirroring of the whole scene (players, obstacle, its
velocities, the Cartesian ``Q`` as ``R Q R^T``; the polar sensitivities keep their weights, the heading one
changes sign under a mirror). So, on both backends: decisions of transformed games are the transformed
decisions (random states, with and without the obstacle in play, exactly axis-aligned states included);
where the evader is inside the pursuer's reach (Gauss-Seidel's iterates tie by value) the decision still
closes in; and the open-space chase captures within 5% of pure pursuit's time from symmetric starts.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks.bench_symmetry import ISSUE_TABLE, chase, symmetric_starts  # noqa: E402
from learngame.experts.torch_backend.gauss_seidel import GSOptions, solve_game  # noqa: E402
from learngame.experts.torch_backend.solver import SolverOptions  # noqa: E402
from tests.fixtures.slsqp import random_info  # noqa: E402

D = torch.float64
BACKENDS = {"numba": SolverOptions(backend="numba"), "torch": SolverOptions(backend="torch", compile=False)}


def _R(angle: float, mirror: bool) -> torch.Tensor:
    if angle == math.pi / 2:  # an exact quarter turn
        R = torch.tensor([[0.0, -1.0], [1.0, 0.0]], dtype=D)
    else:
        c, s = math.cos(angle), math.sin(angle)
        R = torch.tensor([[c, -s], [s, c]], dtype=D)
    return R @ torch.diag(torch.tensor([1.0, -1.0 if mirror else 1.0], dtype=D))


MOTIONS = ((0.0, False, (0.37, -1.9)), (0.65, False, (1.0, 2.0)), (math.pi / 2, False, (0.0, 0.0)),
           (0.0, True, (0.0, 0.0)), (1.1, True, (-3.0, 0.5)))
"""(rotation angle, mirror across the x axis first, shift): the identity is the reference."""


def _transform(info: dict, R: torch.Tensor, shift) -> dict:
    out = dict(info)
    sh = torch.tensor(shift, dtype=D)
    for k in ("x_p", "x_e", "x_w0"):
        out[k] = info[k] @ R.T + sh
    for k in ("rho_bar", "rho"):
        out[k] = info[k] @ R.T
    B = info["x_p"].shape[0]
    polar_R = torch.diag(torch.tensor([1.0, float(torch.linalg.det(R))], dtype=D)).expand(B, 2, 2)
    Rq = torch.where(info["polar"][:, None, None], polar_R, R.expand(B, 2, 2))
    out["Q"] = Rq @ info["Q"] @ Rq.transpose(-1, -2)
    return out


def _open_space(B: int, seed: int, gap=(0.6, 4.6)) -> dict:
    """Random chases with the obstacle far out of reach; the first half exactly on the axes (components 0)."""
    g = torch.Generator().manual_seed(seed)
    xp = torch.randn(B, 2, generator=g, dtype=D) * 2
    r = gap[0] + (gap[1] - gap[0]) * torch.rand(B, generator=g, dtype=D)
    a = 2 * math.pi * torch.rand(B, generator=g, dtype=D)
    d = torch.stack([torch.cos(a), torch.sin(a)], -1)
    h = B // 2
    xp[:h] = torch.round(xp[:h])
    axes = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]], dtype=D)
    d[:h] = axes[torch.arange(h) % 4]
    z2 = torch.zeros(B, 2, dtype=D)
    full = lambda v: torch.full((B,), v, dtype=D)  # noqa: E731
    return {"x_p": xp, "x_e": xp + d * r.unsqueeze(-1), "x_w0": torch.tensor([40.0, -35.0], dtype=D).expand(B, 2).clone(),
            "rho_bar": z2, "rho": z2.clone(), "t": torch.round(30 * torch.rand(B, generator=g, dtype=D)) / 10,
            "u_c": full(1.0), "v_c": full(0.6), "eps": full(0.3), "r_o": full(0.75), "dt": full(0.1),
            "Q": torch.zeros(B, 2, 2, dtype=D), "polar": torch.zeros(B, dtype=torch.bool)}


def _transformed_decisions(info: dict, deciding: str, sopts: SolverOptions, N: int):
    """Every motion of :data:`MOTIONS` applied to the batch, solved in ONE batch; returns the rotations, the first
    headings as unit vectors ``[T, B, 2]`` and the values ``[T, B]``."""
    B = info["x_p"].shape[0]
    Rs = [_R(a, m) for a, m, _ in MOTIONS]
    parts = [info] + [_transform(info, R, sh) for R, (_, _, sh) in zip(Rs, MOTIONS)]
    big = TensorDict({k: torch.cat([p[k] for p in parts]) for k in info}, batch_size=[len(parts) * B])
    sol = solve_game(big, GSOptions(N=N, solver=sopts), deciding)
    th = (sol.theta_p if deciding == "pursuer" else sol.theta_e)[:, 0]
    u = torch.stack([torch.cos(th), torch.sin(th)], -1).reshape(len(parts), B, 2)
    return Rs, u, sol.value.reshape(len(parts), B)


CASES = [("open_space", "pursuer"), ("P_r_cartesian", "pursuer"), ("P_r_polar", "pursuer"), ("E_o", "evader")]


@pytest.mark.parametrize("backend", list(BACKENDS))
@pytest.mark.parametrize("game,deciding", CASES)
def test_decisions_follow_translation_rotation_and_mirroring_of_the_whole_game(backend, game, deciding):
    B = 12
    info = _open_space(B, 0) if game == "open_space" else dict(random_info(game, B, seed=11).items())
    Rs, u, v = _transformed_decisions(info, deciding, BACKENDS[backend], 10 if game == "open_space" else 8)
    for i, R in enumerate(Rs, 1):
        err = torch.linalg.vector_norm(u[0] @ R.T - u[i], dim=-1)
        assert float(err.max()) < 1e-4, (MOTIONS[i - 1], err)
        torch.testing.assert_close(v[i], v[0], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("backend", list(BACKENDS))
def test_a_reachable_evader_is_closed_in_on_although_the_iterates_tie(backend):
    """Once the evader's reachable disc lies inside the pursuer's (gap < (u_c - v_c) N dt = 0.4), Gauss-Seidel
    2-cycles between landing on her flee endpoint and landing behind her, both worth |x_p - x_e| + 2 v_c N dt:
    an exact tie, which the running-gap rule resolves to the closing plan. With the old rule (later sweep wins,
    ``tie_tol = 0``) the decision fell to rounding noise: some pursuers turned away, axis-aligned or not."""
    B = 24
    info = _open_space(B, 3, gap=(0.31, 0.4))
    los = info["x_e"] - info["x_p"]
    los = los / torch.linalg.vector_norm(los, dim=-1, keepdim=True)
    _, u, _ = _transformed_decisions(info, "pursuer", BACKENDS[backend], 10)
    assert float((u[0] * los).sum(-1).min()) > 0.5
    for i, (a, m, _) in enumerate(MOTIONS, 1):
        assert float((u[i] * (los @ _R(a, m).T)).sum(-1).min()) > 0.5, MOTIONS[i - 1]
    if backend == "numba":  # the same states under the old tie rule: some decisions turn away
        sol = solve_game(TensorDict(info, batch_size=[B]), GSOptions(tie_tol=0.0, solver=BACKENDS[backend]), "pursuer")
        th = sol.theta_p[:, 0]
        assert float((torch.stack([torch.cos(th), torch.sin(th)], -1) * los).sum(-1).min()) < 0.5


def test_open_space_chase_captures_within_5_percent_of_pure_pursuit_from_symmetric_starts():
    """Issue 22's table (exactly axis-aligned starts) and further symmetric starts, numba backend (the torch
    backend's closed loop is measured by ``benchmarks/bench_symmetry.py --backend torch``)."""
    starts = symmetric_starts("all")
    assert set(ISSUE_TABLE) <= set(starts)
    out_r, t_r = chase(starts, "numba")
    out_pp, t_pp = chase(starts, pursuer="pure_pursuit")
    assert all(o == "capture" for o in out_pp)
    bad = [(s, o, t, tp) for s, o, t, tp in zip(starts, out_r, t_r, t_pp) if o != "capture" or t > 1.05 * tp + 1e-9]
    assert not bad
