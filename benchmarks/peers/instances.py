"""Held-out instances for the solver benchmarks, deterministic by seed, and the "reference best" scorer.

Scenarios come from the distribution of ``configs/generate.yaml`` (obstacle start, ``rho_bar``, ``rho``,
uncertainty model and ``Q``; the game restricts the uncertainty models: P_o has ``Q = 0``, P_r Cartesian
``rho_1``/``rho_2``/both, P_r polar ``speed``/``heading``/both with ``Q`` in [0.2, 2]). The current state
is drawn in one of three families, in equal thirds:

``distribution``   time ``t ~ U[0, 6]``, pursuer ``U([-1, 3.5] x [-2, 2])``, evader ``U([0.5, 5] x [-2, 2])``;
``near_obstacle``  the deciding player at clearance ``U(0.02, 0.5)`` from its model obstacle (nominal for
                   the pursuer, true for the evader) with the opponent roughly behind the obstacle;
``near_capture``   ``|x_p - x_e| ~ eps + U(0.02, 0.8)`` (reachable targets; E_d's pure-pursuit model
                   reaches the evader inside the horizon).

Every state keeps both players clear of both obstacles (by 0.02) and out of capture. ``N = 10`` uses
``dt = 0.1`` (generate.yaml), ``N = 5`` uses ``dt = 0.2`` (the paper's N = 5 cases). Inner instances add
the opponent's planned endpoint, uniform in the disk of his reach. Games: :data:`INNER_GAMES`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .np_problems import NpProblem, PeerOptions, deceptive_problem, evader_problem, heading, pursuer_problem

INNER_GAMES = ("P_o", "P_r_cartesian", "P_r_polar", "E_o", "E_d")
FAMILIES = ("distribution", "near_obstacle", "near_capture")
INFO_KEYS = ("x_p", "x_e", "x_w0", "rho_bar", "t", "u_c", "v_c", "eps", "r_o", "dt", "Q", "polar", "rho")
REPO = Path(__file__).resolve().parents[2]


@dataclass
class InstanceSet:
    """``M`` decision states (``target is None``) or single optimisations of one game."""

    game: str
    N: int
    info: dict[str, np.ndarray]
    """Batched information set ``{key: [M, ...]}`` holding every key (each player reads only his own)."""
    family: np.ndarray
    """``[M]`` family index into :data:`FAMILIES`."""
    target: np.ndarray | None = None
    """``[M, 2]`` opponent's planned endpoint (inner P/E instances)."""
    alpha_o: float = 0.0
    alpha_d: float = 1.0
    seed: int = 0
    meta: dict = field(default_factory=dict)

    @property
    def M(self) -> int:
        return self.family.shape[0]

    def row(self, m: int) -> dict[str, np.ndarray]:
        return {k: v[m] for k, v in self.info.items()}

    def subset(self, idx) -> InstanceSet:
        idx = np.asarray(idx)
        return InstanceSet(self.game, self.N, {k: v[idx] for k, v in self.info.items()}, self.family[idx],
                           None if self.target is None else self.target[idx], self.alpha_o, self.alpha_d, self.seed,
                           dict(self.meta))

    @property
    def deciding(self) -> str:
        return "pursuer" if self.game.startswith("P") else "evader"

    # ---- the numpy problems of inner instances ---------------------------------------------------------
    def problem(self, m: int, opts: PeerOptions) -> NpProblem:
        r = self.row(m)
        if self.game.startswith("P"):
            return pursuer_problem(r, self.target[m], opts, with_risk=True)
        if self.game == "E_o":
            return evader_problem(r, self.target[m], opts, true_world=True)
        return deceptive_problem(r, opts, self.alpha_o, self.alpha_d)

    def base_heading(self, m: int) -> float:
        """Centre of the expert's start fan: towards the target (P), away from it (E_o), fleeing (E_d)."""
        r = self.row(m)
        if self.game.startswith("P"):
            return heading(r["x_p"], self.target[m])
        if self.game == "E_o":
            return heading(self.target[m], r["x_e"])
        return heading(r["x_p"], r["x_e"])

    # ---- persistence ------------------------------------------------------------------------------------
    def save(self, path: str | Path, **extra: np.ndarray) -> None:
        arrays = {f"info_{k}": v for k, v in self.info.items()}
        arrays["family"] = self.family
        if self.target is not None:
            arrays["target"] = self.target
        np.savez_compressed(path, game=self.game, N=self.N, alpha=np.array([self.alpha_o, self.alpha_d]),
                            seed=self.seed, **arrays, **extra)

    @classmethod
    def load(cls, path: str | Path) -> tuple[InstanceSet, dict[str, np.ndarray]]:
        z = np.load(path, allow_pickle=False)
        info = {k[5:]: z[k] for k in z.files if k.startswith("info_")}
        known = {"game", "N", "alpha", "seed", "family", "target"}
        extra = {k: z[k] for k in z.files if not k.startswith("info_") and k not in known}
        s = cls(str(z["game"]), int(z["N"]), info, z["family"], z["target"] if "target" in z.files else None,
                float(z["alpha"][0]), float(z["alpha"][1]), int(z["seed"]))
        return s, extra


# ---- sampling ---------------------------------------------------------------------------------------


def _scenarios(game: str, M: int, N: int, seed: int) -> dict[str, np.ndarray]:
    """Scenario parameters of ``configs/generate.yaml``'s distribution, restricted per game."""
    import torch

    from learngame.config import from_dict
    from learngame.scenario import sample_params
    from trainers.generate import load_generate_config

    cfg = load_generate_config(REPO / "configs" / "generate.yaml")
    dist, scen = cfg.game.distribution, cfg.game.scenario
    scen = from_dict(type(scen), {**_asdict(scen), "dt": 0.1 if N >= 10 else 0.2})
    over = {}
    if game == "P_o":
        over = {"Q_zero_prob": 1.0}
    elif game == "P_r_cartesian":
        over = {"uncertainty_models": [["rho_1", "rho_2"], ["rho_1"], ["rho_2"]], "Q_zero_prob": 0.0, "Q": [0.2, 2.0]}
    elif game == "P_r_polar":
        over = {"uncertainty_models": [["speed"], ["heading"], ["speed", "heading"]], "Q_zero_prob": 0.0,
                "Q": [0.2, 2.0]}
    dist = from_dict(type(dist), {**_asdict(dist), **over})
    g = torch.Generator().manual_seed(seed)
    p = sample_params(dist, scen, M, g, dtype=torch.float64)
    return {k: p[k].numpy() for k in ("x_w0", "rho_bar", "rho", "u_c", "v_c", "eps", "r_o", "dt", "Q", "polar")}


def _asdict(obj) -> dict:
    from learngame.config import to_dict

    return to_dict(obj)


def _clear(x: np.ndarray, centres: list[np.ndarray], r_o: float, pad: float) -> bool:
    return all(math.hypot(*(x - c)) > r_o + pad for c in centres)


def _unit(a: float) -> np.ndarray:
    return np.array([math.cos(a), math.sin(a)])


def sample_states(game: str, M: int, N: int = 10, seed: int = 0, families: tuple[str, ...] = FAMILIES) -> InstanceSet:
    """``M`` decision states of ``game`` (any of :data:`INNER_GAMES`, or ``P_r`` = Cartesian and polar
    alternating), the families in equal shares (deterministic by ``seed``)."""
    if game == "P_r":
        a = sample_states("P_r_cartesian", (M + 1) // 2, N, seed, families)
        b = sample_states("P_r_polar", M // 2, N, seed + 1, families)
        order = np.argsort(np.r_[2 * np.arange(a.M), 2 * np.arange(b.M) + 1], kind="stable")
        info = {k: np.concatenate([a.info[k], b.info[k]])[order] for k in a.info}
        return InstanceSet("P_r", N, info, np.concatenate([a.family, b.family])[order], seed=seed)
    sc = _scenarios(game, M, N, seed)
    rng = np.random.default_rng([seed, N, INNER_GAMES.index(game) if game in INNER_GAMES else 9])
    fam = np.array([FAMILIES.index(families[m % len(families)]) for m in range(M)])
    info = {k: np.zeros((M, 2)) for k in ("x_p", "x_e")}
    info["t"] = np.zeros(M)
    pursuer_decides = game.startswith("P")
    for m in range(M):
        r_o, eps = float(sc["r_o"][m]), float(sc["eps"][m])
        for _ in range(10000):
            t = rng.uniform(0.0, 6.0)
            w_nom = sc["x_w0"][m] + t * sc["rho_bar"][m]
            w_true = sc["x_w0"][m] + t * sc["rho"][m]
            own = w_nom if pursuer_decides else w_true
            f = FAMILIES[fam[m]]
            if f == "distribution":
                xp = rng.uniform([-1.0, -2.0], [3.5, 2.0])
                xe = rng.uniform([0.5, -2.0], [5.0, 2.0])
            elif f == "near_obstacle":
                phi = rng.uniform(0, 2 * math.pi)
                me = own + (r_o + rng.uniform(0.02, 0.5)) * _unit(phi)
                other = own + (r_o + rng.uniform(0.3, 1.5)) * _unit(phi + math.pi + rng.uniform(-0.8, 0.8))
                xp, xe = (me, other) if pursuer_decides else (other, me)
            else:
                xp = rng.uniform([-1.0, -2.0], [3.5, 2.0])
                xe = xp + (eps + rng.uniform(0.02, 0.8)) * _unit(rng.uniform(0, 2 * math.pi))
            if (_clear(xp, [w_nom, w_true], r_o, 0.02) and _clear(xe, [w_nom, w_true], r_o, 0.02)
                    and math.hypot(*(xp - xe)) > eps + 0.02):
                break
        else:
            raise RuntimeError("sample_states: could not place the players")
        info["x_p"][m], info["x_e"][m], info["t"][m] = xp, xe, t
    info.update(sc)
    return InstanceSet(game, N, {k: info[k] for k in INFO_KEYS}, fam, seed=seed)


def sample_inner(game: str, M: int, N: int = 10, seed: int = 0, families: tuple[str, ...] = FAMILIES) -> InstanceSet:
    """``M`` single optimisations of ``game`` (:data:`INNER_GAMES`): states as :func:`sample_states` (of the
    given ``families``), plus the opponent's planned endpoint uniform in the disk of his reach (P: evader's,
    E_o: pursuer's)."""
    s = sample_states(game, M, N, seed, families)
    if game == "E_d":
        return s
    rng = np.random.default_rng([seed, N, 77, INNER_GAMES.index(game)])
    ang = rng.uniform(0, 2 * math.pi, M)
    rad = np.sqrt(rng.uniform(0, 1, M))
    unit = np.stack([np.cos(ang), np.sin(ang)], -1) * rad[:, None]
    if game.startswith("P"):
        s.target = s.info["x_e"] + unit * (s.info["v_c"] * s.info["dt"] * N)[:, None]
    else:
        s.target = s.info["x_p"] + unit * (s.info["u_c"] * s.info["dt"] * N)[:, None]
    return s


# ---- the reference best ------------------------------------------------------------------------------


def random_starts(rng: np.random.Generator, K: int, N: int) -> np.ndarray:
    return rng.uniform(-math.pi, math.pi, (K, N))


def reference_best(s: InstanceSet, opts: PeerOptions, n_starts: int = 32, ipopt=None, slsqp=None,
                   seed: int = 12345, progress: bool = False) -> dict[str, np.ndarray]:
    """Ground truth of inner instances: the best exact objective over numpy SLSQP from ``n_starts`` starts
    (the expert's cold starts, then uniformly random heading sequences) and, when given, IPOPT from the
    expert's starts. Returns ``objective, theta, feasible [M]`` and ``source`` (0 = SLSQP, 1 = IPOPT)."""
    from .np_problems import expert_starts
    from .numpy_slsqp import SlsqpInner

    slsqp = slsqp or SlsqpInner(viol_tol=opts.viol_tol)
    rng = np.random.default_rng(seed)
    M, N = s.M, s.N
    obj = np.full(M, np.nan)
    th = np.zeros((M, N))
    feas = np.zeros(M, dtype=bool)
    src = np.zeros(M, dtype=int)
    it = range(M)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"reference {s.game} N={N}", leave=False)
    for m in it:
        prob = s.problem(m, opts)
        ex = expert_starts(prob, s.base_heading(m), 9 if s.game == "E_d" else opts.n_starts)
        st = np.vstack([ex, random_starts(rng, max(0, n_starts - ex.shape[0]), N)])
        cands = [slsqp.solve(prob, st)]
        if ipopt is not None:
            cands.append(ipopt.solve(prob, ex))
        best = None
        for k, r in enumerate(cands):
            key = (not r.feasible, prob.sign * r.objective if r.feasible else r.violation)
            if best is None or key < best[0]:
                best = (key, k, r)
        _, k, r = best
        obj[m], th[m], feas[m], src[m] = r.objective, r.theta, r.feasible, k
    return {"objective": obj, "theta": th, "feasible": feas, "source": src}
