"""The safety shield (issue 20): closed-form safe headings against brute force and an independent optimiser,
the information sets it reads, its fallbacks, its record of interventions, and its registry settings."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from learngame.game.config import DistributionConfig, ScenarioConfig
from learngame.game.dynamics import obstacle_position
from learngame.game.events import Outcome
from learngame.game.scenario import sample_params, scenario_params
from learngame.infra.config import ConfigError
from learngame.rollout import Record, RowSplit, rollout
from learngame.shield import ConstraintMonitor, collision_causes
from learngame.shield.geometry import (
    MAXMIN,
    PROJECT,
    SAFE,
    budget_heading,
    lookahead_clearance,
    lookahead_model,
    lookahead_risk,
    maxmin_heading,
    project_heading,
    unit,
)
from learngame.shield.strategy import RHC, RHC_PROJECT, ShieldedStrategy, ShieldSettings, shield_action
from learngame.strategies import make_strategy
from learngame.strategies.base import Flee, PurePursuit, Strategy

F64 = torch.float64
CKPT_P = "checkpoints/pursuer_risk_dagger.pt"
CKPT_E = "checkpoints/evader_ed_dagger.pt"


def _info(B: int, gen: torch.Generator, rho_scale: float = 1.0) -> TensorDict:
    """Random evader/pursuer information sets with the obstacle 0.77-2.3 m away (often in the way)."""
    x = 0.3 * torch.randn(B, 2, generator=gen, dtype=F64)
    ang = 2 * math.pi * torch.rand(B, generator=gen, dtype=F64)
    dist = 0.77 + 1.5 * torch.rand(B, generator=gen, dtype=F64)
    t = 0.1 * torch.randint(0, 50, (B,), generator=gen).to(F64)
    rho = rho_scale * 0.4 * torch.randn(B, 2, generator=gen, dtype=F64)
    x_w0 = x + dist[:, None] * torch.stack([ang.cos(), ang.sin()], -1) - rho * t[:, None]
    full = lambda v: torch.full((B,), v, dtype=F64)  # noqa: E731
    return TensorDict(dict(x_p=x, x_e=x.clone(), x_w0=x_w0, rho_bar=rho, rho=rho.clone(), t=t, u_c=full(1.0),
                           v_c=full(0.6), eps=full(0.3), r_o=full(0.75), dt=full(0.1)), batch_size=[B])


def _ring(B: int, G: int) -> torch.Tensor:
    ang = torch.arange(G, dtype=F64) * (2 * math.pi / G)
    return torch.stack([ang.cos(), ang.sin()], -1).expand(B, G, 2)


def _angle(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.acos((a * b).sum(-1).clamp(-1.0, 1.0))


# ------------------------------------------------------------------------------------------------------
# Geometry against brute force and an independent optimiser
# ------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("player,steps,B", [("evader", 10, 300), ("pursuer", 4, 300), ("evader", 25, 80)])
def test_projection_is_the_nearest_safe_heading_of_a_dense_grid(player, steps, B):
    G, margin = 5000, 0.05
    gen = torch.Generator().manual_seed(steps)
    info = _info(B, gen)
    look = lookahead_model(player, info, steps)
    proposal = torch.randn(B, 2, generator=gen, dtype=F64)
    h, status, nonempty = project_heading(look, proposal, margin)
    ring = _ring(B, G)
    safe_g, _ = lookahead_clearance(look, ring, margin)  # positions and g from learngame.game.dynamics
    any_safe = safe_g.any(-1)
    safe0, _ = lookahead_clearance(look, unit(proposal), margin)
    assert torch.equal(status == SAFE, safe0)
    assert torch.equal(h[safe0], unit(proposal)[safe0])  # a safe proposal is played unchanged
    assert torch.equal(nonempty, any_safe)  # empty exactly where no grid heading is safe
    assert torch.equal(status == MAXMIN, ~any_safe)
    assert (status == PROJECT).sum() >= B // 20 and ((status == MAXMIN).sum() >= 1 if steps == 10 else True)
    ok, clear = lookahead_clearance(look, h, margin)
    assert bool(ok[nonempty].all()), "a projected heading must pass the same check as a proposal"
    # nearest: no safe grid heading is closer to the proposal than the projection (up to the grid spacing)
    d_grid = torch.where(safe_g, _angle(ring, unit(proposal)[:, None]), torch.full((B, G), 9.0, dtype=F64)).amin(-1)
    d_out = _angle(h, unit(proposal))
    m = status == PROJECT
    assert float((d_out[m] - d_grid[m]).max()) <= 1e-12
    assert float((d_grid[m] - d_out[m]).max()) <= 2 * math.pi / G + 1e-12


def test_the_safe_set_can_be_two_arcs():
    """An obstacle that jumps from ahead to behind between two samples blocks two disjoint sets of headings."""
    full = lambda v: torch.tensor([v], dtype=F64)  # noqa: E731
    rho = torch.tensor([[0.0, -17.5]], dtype=F64)
    info = TensorDict(dict(x_p=torch.zeros(1, 2, dtype=F64), x_e=torch.zeros(1, 2, dtype=F64),
                           x_w0=torch.tensor([[0.0, 2.6]], dtype=F64), rho_bar=rho, rho=rho, t=full(0.0),
                           u_c=full(1.0), v_c=full(1.0), eps=full(0.3), r_o=full(0.75), dt=full(0.1)), batch_size=[1])
    look = lookahead_model("evader", info, 2)
    G = 20000
    safe_g, _ = lookahead_clearance(look, _ring(1, G), 0.05)
    s = safe_g[0].long()
    assert int(((s - s.roll(1)) == 1).sum()) == 2  # two components
    for proposal in ([0.0, 1.0], [0.0, -1.0], [0.1, 1.0], [-0.3, -1.0]):
        p = torch.tensor([proposal], dtype=F64)
        h, status, _ = project_heading(look, p, 0.05)
        assert int(status) == PROJECT
        d_grid = _angle(_ring(1, G)[0][safe_g[0]], unit(p)[0]).min()
        assert abs(float(_angle(h, unit(p))[0] - d_grid)) <= 2 * math.pi / G


def _scipy_maxmin(look, b: int) -> float:
    """``max_theta min_i |x_i(theta) - w_i|`` by SLSQP on the epigraph from 16 starts (an independent optimiser)."""
    from scipy.optimize import minimize

    x, w = look.x[b].numpy(), look.w[b].numpy()
    s = (look.speed[b] * look.tau[b]).numpy()

    def dist(th):
        return np.linalg.norm(x[None] + s[:, None] * np.array([np.cos(th), np.sin(th)])[None] - w, axis=-1)

    best = -np.inf
    for th0 in np.linspace(-math.pi, math.pi, 16, endpoint=False):
        z0 = float(dist(th0).min())
        res = minimize(lambda v: -v[1], [th0, z0], method="SLSQP",
                       constraints=[{"type": "ineq", "fun": lambda v: dist(v[0]) - v[1]}],
                       options={"ftol": 1e-14, "maxiter": 500})
        if res.success:
            best = max(best, float(dist(res.x[0]).min()))
    return best


def test_maxmin_fallback_matches_an_independent_optimiser():
    gen = torch.Generator().manual_seed(3)
    info = _info(400, gen, rho_scale=4.0)  # fast obstacles: many states with no safe heading
    look = lookahead_model("evader", info, 10)
    proposal = torch.randn(400, 2, generator=gen, dtype=F64)
    _, status, _ = project_heading(look, proposal, 0.05)
    empty = (status == MAXMIN).nonzero()[:, 0]
    assert empty.numel() >= 10
    h, clear = maxmin_heading(look, unit(proposal))
    rows = empty[:8].tolist()
    for b in rows:
        ref = _scipy_maxmin(look, b) - 0.75
        assert float(clear[b]) >= ref - 1e-9, (b, float(clear[b]), ref)
        assert float(clear[b]) <= ref + 1e-6, (b, float(clear[b]), ref)  # SLSQP from 16 starts finds it too
    # and the value is the heading's own look-ahead clearance
    _, c_h = lookahead_clearance(look, h)
    assert torch.allclose(c_h, clear, atol=1e-12)
    # a dense grid never beats it
    _, cg = lookahead_clearance(look.rows(empty), _ring(empty.numel(), 5000))
    assert float((cg.amax(-1) - clear[empty]).max()) <= 1e-12


def test_numba_backend_equals_torch():
    from learngame.shield.geometry import EDGE, TOL
    from learngame.shield.kernels import shield_rows

    gen = torch.Generator().manual_seed(5)
    for scale in (1.0, 4.0):
        info = _info(800, gen, rho_scale=scale)
        prop = torch.randn(800, 2, generator=gen, dtype=F64)
        look = lookahead_model("evader", info, 10)
        h, status, _ = project_heading(look, prop, 0.05)
        H, S, c0, c1 = np.empty((800, 2)), np.empty(800, np.int64), np.empty(800), np.empty(800)
        f = lambda k, info=info: np.ascontiguousarray(info[k].numpy())  # noqa: E731
        shield_rows(f("x_e"), f("x_w0"), f("rho"), f("t"), f("dt"), f("v_c"), f("r_o"), prop.numpy(), 0.05, 10,
                    TOL, EDGE, H, S, c0, c1)
        assert np.array_equal(S, status.numpy())
        assert np.abs(H - h.numpy()).max() < 1e-12
        assert len(set(S.tolist())) == (2 if scale == 1.0 else 3) or scale == 1.0
        _, clear0 = lookahead_clearance(look, unit(prop))
        _, clear1 = lookahead_clearance(look, h)
        assert np.abs(c0 - clear0.numpy()).max() < 1e-12 and np.abs(c1 - clear1.numpy()).max() < 1e-12


def test_projection_is_differentiable_where_defined():
    """Autograd of the projection against central finite differences (float64), in each of its three cases."""
    gen = torch.Generator().manual_seed(11)
    info = _info(300, gen, rho_scale=2.0)
    prop = torch.randn(300, 2, generator=gen, dtype=F64)
    look = lookahead_model("evader", info, 10)
    _, status, _ = project_heading(look, prop, 0.05)
    for code in (SAFE, PROJECT, MAXMIN):
        b = int((status == code).nonzero()[0, 0])
        row = info[b:b + 1]

        def f(x, w0, p, row=row):
            i = row.clone()
            i["x_e"], i["x_w0"] = x, w0
            return project_heading(lookahead_model("evader", i, 10), p, 0.05)[0]

        args = (row["x_e"].clone().requires_grad_(), row["x_w0"].clone().requires_grad_(),
                prop[b:b + 1].clone().requires_grad_())
        assert torch.autograd.gradcheck(f, args, eps=1e-7, atol=1e-5)
        grads = torch.autograd.grad(f(*args).sum(), args, allow_unused=True)
        if code == SAFE:  # the proposal is played: its direction passes through, the state does not matter
            assert grads[2].abs().sum() > 0 and grads[0].abs().sum() == 0
        else:  # an edge (or the max-min heading) moves with the state, not with the proposal
            assert grads[0].abs().sum() > 0 and grads[2].abs().sum() == 0


def test_risk_budget_keeps_the_nearest_heading_within_budget():
    B = 40
    params = sample_params(DistributionConfig(), ScenarioConfig(Q=1.0), B, torch.Generator().manual_seed(2),
                           dtype=F64)
    from learngame.game.info import pursuer_info
    from learngame.game.referee import initial_state

    st = initial_state(params)
    st["t"] = torch.full((B,), 3.0, dtype=F64)  # the risk grows with t: later states are the binding ones
    info = pursuer_info(st, params)
    look = lookahead_model("pursuer", info, 10)
    prop = info["x_e"] - info["x_p"]
    r0 = lookahead_risk(look, unit(prop), info)
    budget = float(r0.median())
    h, status, risk = budget_heading(look, info, prop, 0.05, budget, grid=360)
    G = 3600
    ring = _ring(B, G)
    safe_g, _ = lookahead_clearance(look, ring, 0.05)
    good_g = safe_g & (lookahead_risk(look, ring, info) <= budget)
    kept = status == SAFE
    assert torch.equal(kept, (r0 <= budget) & lookahead_clearance(look, unit(prop), 0.05)[0])
    m = status == PROJECT
    assert m.sum() >= 8
    assert bool((risk[m] <= budget + 1e-12).all()) and bool(lookahead_clearance(look, h, 0.05)[0][m].all())
    d_grid = torch.where(good_g, _angle(ring, unit(prop)[:, None]), torch.full(good_g.shape, 9.0, dtype=F64)).amin(-1)
    d_out = _angle(h, unit(prop))
    assert float((d_out[m] - d_grid[m]).max()) <= 2 * math.pi / 360 / 16**2 + 1e-9  # refined beyond the grid
    assert float((d_grid[m] - d_out[m]).max()) <= 2 * math.pi / G + 1e-9


# ------------------------------------------------------------------------------------------------------
# The strategy: information sets, guarantees in closed loop, fallbacks, records
# ------------------------------------------------------------------------------------------------------


class _Into(Strategy):
    """An evader that runs at the obstacle she can see (what a shield must stop)."""

    player = "evader"

    def act(self, info):
        w = obstacle_position(info["x_w0"], info["rho"], info["t"])
        return TensorDict({"action": info["v_c"][:, None] * unit(w - info["x_e"])}, info.batch_size)


def _scenes(B: int, seed: int, **kw) -> TensorDict:
    return sample_params(DistributionConfig(), ScenarioConfig(t_max=6.0, **kw), B,
                         torch.Generator().manual_seed(seed), dtype=F64)


def test_pursuer_shield_never_reads_the_true_rho():
    """Only the true rho changes: the shielded pursuer's commands are bit-identical while he intervenes (both
    backends); the evader's shield, which sees rho, does change."""
    cfg = dict(x_p0=(0.0, 0.0), x_e0=(4.0, 0.0), x_w0=(2.0, 0.0), rho_bar=[0.0, 0.05], t_max=2.5)
    for backend in ("numba", "torch"):
        runs = []
        for rho in ([0.0, 0.05], [0.0, -0.3], [0.2, 0.2]):
            params = scenario_params(ScenarioConfig(**cfg, rho=rho), 1, dtype=F64)
            p = make_strategy("pursuer", f"shielded:checkpoint:{CKPT_P}", {"backend": backend, "margin": 0.3})
            res = rollout(params, p, Flee(), record=Record(outputs=("pursuer",)))
            runs.append((res.decisions, p.log.summary()["interventions"]))
        base, n_int = runs[0]
        assert n_int >= 3
        for d, _ in runs[1:]:
            n = min(base.shape[0], d.shape[0])
            assert n > 10
            for k in base["pursuer", "out"].keys():
                assert torch.equal(base["pursuer", "out", k][:n], d["pursuer", "out", k][:n]), k
        outs = []
        for rho in ([0.0, 0.05], [0.0, -0.3]):
            params = scenario_params(ScenarioConfig(**cfg, rho=rho), 1, dtype=F64)
            e = make_strategy("evader", "shielded:flee", {"backend": backend})
            outs.append(rollout(params, PurePursuit(), e, record=Record(outputs=("evader",))).decisions)
        assert not torch.equal(outs[0]["evader", "out", "clearance"][:5], outs[1]["evader", "out", "clearance"][:5])
    # and it refuses an information set that holds the truth
    from learngame.game.info import evader_info
    from learngame.game.referee import initial_state

    params = scenario_params(ScenarioConfig(**cfg), 1, dtype=F64)
    with pytest.raises(ValueError, match="outside I_P"):
        make_strategy("pursuer", "shielded:pure_pursuit").act(evader_info(initial_state(params), params))


def test_shielded_evader_never_hits_the_obstacle_she_sees():
    params = _scenes(96, 7)
    free = rollout(params, PurePursuit(), _Into())
    assert int((free.outcome == Outcome.evader_collision).sum()) > 60  # unshielded: she runs into it
    for backend in ("numba", "torch"):
        e = ShieldedStrategy("evader", _Into(), ShieldSettings(backend=backend))
        res = rollout(params, PurePursuit(), e)
        assert int((res.outcome == Outcome.evader_collision).sum()) == 0
        assert float(res.final["clear_e"].min()) >= 0.02 - 1e-9  # the margin, at every referee sample
        assert e.log.summary()["interventions"] > 100
    # between samples too (docs/shield.md: a margin m covers relative steps up to 2 sqrt(2 r_o m + m^2) = 0.35 m)
    e = ShieldedStrategy("evader", _Into(), ShieldSettings())
    res = rollout(params, PurePursuit(), e, mode="continuous")
    assert int((res.outcome == Outcome.evader_collision).sum()) == 0 and float(res.final["clear_e"].min()) >= 0.0


def test_shielded_pursuer_keeps_his_nominal_constraint_and_only_rho_mismatch_collisions_remain():
    params = _scenes(128, 8)
    out = {}
    for name, strat in (("free", PurePursuit()), ("shielded", make_strategy("pursuer", "shielded:pure_pursuit"))):
        mon = ConstraintMonitor(params)
        res = rollout(params, strat, Flee(), observers=[mon])
        out[name] = collision_causes(res.outcome, mon), mon
    free, shielded = out["free"][0], out["shielded"][0]
    assert int(free["nominal_constraint"].sum()) > 5  # pure pursuit walks into what he could see
    assert int(shielded["nominal_violation"].sum()) == 0 and int(shielded["nominal_constraint"].sum()) == 0
    assert float(out["shielded"][1].nominal_min.min()) >= 0.02 - 1e-9
    assert int(shielded["pursuer_collision"].sum()) == int(shielded["rho_mismatch"].sum()) > 0  # what he cannot see


def test_rhc_fallback_asks_the_expert_only_when_needed():
    params = _scenes(6, 9)
    s = make_strategy("pursuer", "shielded:pure_pursuit",
                      {"fallback": "rhc", "expert_settings": {"N": 4, "n_starts": 2, "max_sweeps": 4}})
    assert s.expert is not None and s.expert.settings.margin == s.settings.margin  # same notion of safe
    calls = []
    act = s.expert.act_rows
    s.expert.act_rows = lambda info, rows: calls.append(info.batch_size[0]) or act(info, rows)
    mon = ConstraintMonitor(params)
    rollout(params, s, Flee(), observers=[mon])
    ev = s.log.events()
    assert ev.shape[0] == sum(calls) > 0  # one expert decision per intervention, none otherwise
    assert set(ev["fallback"].tolist()) <= {RHC, RHC_PROJECT, MAXMIN}
    assert RHC in ev["fallback"].tolist() or RHC_PROJECT in ev["fallback"].tolist()
    assert float(mon.nominal_min.min()) >= 0.02 - 1e-9
    # the evader's default expert is the one her checkpoint was distilled from
    e = make_strategy("evader", f"shielded:checkpoint:{CKPT_E}", {"fallback": "rhc"})
    assert type(e.expert).__name__ == "DeceptiveEvader"


def test_log_matches_the_rollout_record_and_maps_through_rowsplit():
    params = _scenes(40, 10)
    a = make_strategy("pursuer", "shielded:pure_pursuit")
    b = make_strategy("pursuer", "shielded:pure_pursuit", {"margin": 0.2, "lookahead": 5})
    rows_a, rows_b = torch.arange(0, 40, 2), torch.arange(1, 40, 2)
    split = RowSplit("pursuer", [("a", a, rows_a), ("b", b, rows_b)])
    res = rollout(params, split, Flee())
    alone = make_strategy("pursuer", "shielded:pure_pursuit")
    res_a = rollout(params[rows_a], alone, Flee(), record=Record(outputs=("pursuer",)))
    assert torch.equal(res.outcome[rows_a], res_a.outcome)
    # the log of a member counts its own (local) rows, as the rollout of its rows alone records them
    dec = res_a.decisions
    counts = a.log.counts()
    assert torch.equal(counts["decisions"], torch.bincount(dec["row"], minlength=20))
    inter = dec[dec["pursuer", "out", "intervened"]]
    assert torch.equal(counts["interventions"], torch.bincount(inter["row"], minlength=20))
    ev = a.log.events()
    assert torch.equal(ev["row"], inter["row"]) and torch.equal(ev["step"], inter["step"])
    for k in ("proposal", "action", "reason", "fallback"):
        assert torch.equal(ev[k], inter["pursuer", "out", k]), k
    assert bool((ev["proposal_clearance"] < 0.02).all()) and bool((ev["clearance"] >= 0.02 - 1e-9).all())
    assert counts["interventions"].sum() > 0 and b.log.counts()["interventions"].sum() > 0
    # a masked reset forgets those rows only
    keep = a.log.counts()["interventions"].clone()
    mask = torch.zeros(20, dtype=torch.bool)
    mask[:5] = True
    a.reset(TensorDict({}, batch_size=[20]), mask)
    assert a.log.counts()["interventions"][:5].sum() == 0 and torch.equal(a.log.counts()["interventions"][5:], keep[5:])
    assert not bool((a.log.events()["row"] < 5).any())


class _MemoryInto(Strategy):
    """A pursuer with memory (the PolicyStrategy protocol: ``uses_memory``, ``act_given``) that runs at his
    nominal obstacle and records the previous command he is handed."""

    player = "pursuer"
    uses_memory = True

    def __init__(self) -> None:
        self.seen: list[torch.Tensor] = []

    def act_given(self, info, prev=None):
        self.seen.append(prev.clone())
        w = obstacle_position(info["x_w0"], info["rho_bar"], info["t"])
        return TensorDict({"action": info["u_c"][:, None] * unit(w - info["x_p"])}, info.batch_size)

    def act(self, info):
        raise AssertionError("a memory policy is asked through act_given")


def test_memory_policy_remembers_the_command_played():
    inner = _MemoryInto()
    s = ShieldedStrategy("pursuer", inner, ShieldSettings())
    res = rollout(_scenes(8, 11), s, Flee(), record=Record(outputs=("pursuer",)))
    dec = res.decisions
    seen = inner.seen
    played = dec["pursuer", "out", "action"]
    assert bool(dec["pursuer", "out", "intervened"].any())
    # at step k the memory holds the command PLAYED at k - 1 (the shield's, not the proposal)
    prev_by_row = {}
    for k, prev in enumerate(seen):
        rows = dec["row"][dec["step"] == k]
        for j, r in enumerate(rows.tolist()):
            if r in prev_by_row:
                assert torch.equal(prev[j], prev_by_row[r])
            else:
                assert bool(prev[j].isnan().all())
        for j, r in enumerate(rows.tolist()):
            prev_by_row[r] = played[(dec["step"] == k)][j]


def test_a_policy_can_be_trained_through_its_shield():
    """The gradient of a loss on the shielded command reaches the policy's weights (where the proposal is
    played) and matches finite differences; where the shield projects, the state carries it."""
    from learngame.game.info import pursuer_info
    from learngame.game.referee import initial_state
    from learngame.policies import load_policy

    pol = load_policy(CKPT_P)
    pol.net.double()
    pol.differentiable = True
    params = _scenes(32, 12)
    info = pursuer_info(initial_state(params), params)
    w = pol.net.mlp[-1].bias

    def loss():
        a = shield_action("pursuer", info, pol.act(info)["action"], lookahead=10, margin=0.3)
        return (a * torch.tensor([0.3, -1.0], dtype=F64)).sum()

    g = torch.autograd.grad(loss(), w)[0]
    assert g.abs().sum() > 0
    with torch.no_grad():
        for i in range(2):
            old = w[i].item()
            w[i] = old + 1e-6
            up = loss().item()
            w[i] = old - 1e-6
            dn = loss().item()
            w[i] = old
            assert abs((up - dn) / 2e-6 - g[i].item()) <= 1e-5 * (1 + abs(g[i].item()))


# ------------------------------------------------------------------------------------------------------
# Settings and specs
# ------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("player,spec,settings,message", [
    ("pursuer", "shielded:pure_pursuit", {"lookahead": 0}, "pursuer.settings.lookahead: must be an integer"),
    ("pursuer", "shielded:pure_pursuit", {"margin": -0.1}, "pursuer.settings.margin: must be finite and >= 0"),
    ("pursuer", "shielded:pure_pursuit", {"fallback": "brake"}, "pursuer.settings.fallback: must be one of"),
    ("evader", "shielded:flee", {"risk_budget": 1.0}, "evader.settings.risk_budget: only the pursuer"),
    ("pursuer", "shielded:pure_pursuit", {"risk_budget": -1.0}, "pursuer.settings.risk_budget: must be finite"),
    ("pursuer", "shielded:pure_pursuit", {"horizon": 3}, "pursuer.settings.horizon: unknown key"),
    ("pursuer", "shielded:pure_pursuit", {"expert": "rhc"}, "pursuer.settings.expert: only used with fallback: rhc"),
    ("pursuer", "shielded:pure_pursuit", {"fallback": "rhc", "expert": "deceptive"}, "pursuer.settings.expert: 'deceptive'"),
    ("pursuer", "shielded:pure_pursuit", {"fallback": "rhc", "expert": "flee"}, "pursuer.settings.expert: must be"),
    ("pursuer", "shielded:rhc", {"inner_settings": {"N": 0}}, "pursuer.settings.inner_settings.N: must be >= 1"),
    ("pursuer", "shielded:pure_pursuit", {"inner_settings": {"N": 3}}, "pursuer.settings.inner_settings.N: PurePursuit"),
    ("pursuer", "shielded:pure_pursuit", {"fallback": "rhc", "expert_settings": {"tol": 0}},
     "pursuer.settings.expert_settings.tol: must be > 0"),
    ("pursuer", "shielded:pure_pursuit", {"backend": "numba", "risk_budget": 1.0}, "pursuer.settings.backend: the numba"),
    ("pursuer", "shielded:", {}, "pursuer.strategy: 'shielded:' needs"),
    ("pursuer", "shielded:flee", {}, "pursuer.strategy: unknown strategy 'flee'"),
    ("pursuer", "shielded:pure_pursuit", {"margin": "wide"}, "pursuer.settings.margin: expected a number"),
])
def test_bad_settings_fail_with_one_line_naming_them(player, spec, settings, message):
    with pytest.raises(ConfigError) as e:
        make_strategy(player, spec, settings)
    assert str(e.value).startswith(message) and "\n" not in str(e.value), str(e.value)


def test_the_shield_suite_config_builds_every_entry():
    from learngame.evaluation.config import load_suite
    from learngame.evaluation.suite import resolve_entries

    cfg = load_suite("shield")
    cfg.validate()
    entries = resolve_entries(cfg)
    made = [e.make(cfg) for p in entries.values() for e in p.values()]
    assert sum(isinstance(m, ShieldedStrategy) for m in made) == 4
    assert {(c.a, c.b) for c in cfg.comparisons} >= {("shielded learned E_d (fine-tuned)", "learned E_d (fine-tuned)")}


def test_shielded_entries_play_in_the_evaluation_harness():
    import learngame

    res = learngame.evaluate(
        "quick",
        pursuers=[f"learned P=checkpoint:{CKPT_P}", f"shielded P=shielded:checkpoint:{CKPT_P}@margin=0.05"],
        evaders=[f"learned E_d=checkpoint:{CKPT_E}", f"shielded E_d=shielded:checkpoint:{CKPT_E}@lookahead=8"],
        overrides=["latency.decisions=2", "monte_carlo.K=1", "scenarios.sampled=2"],
    )
    for p in ("learned P", "shielded P"):
        assert res.metric(p, "shielded E_d")["evader_collision_k"] == 0
    assert res.metric("shielded P", "learned E_d")["episodes"] == 4


class _Bad(Strategy):
    player = "pursuer"

    def __init__(self, value: float) -> None:
        self.value = value

    def act(self, info):
        return TensorDict({"action": torch.full_like(info["x_p"], self.value)}, info.batch_size)


@pytest.mark.parametrize("backend", ["numba", "torch"])
@pytest.mark.parametrize("value", [float("nan"), 0.0, 5.0])
def test_a_bad_proposal_is_refused_naming_the_wrapped_strategy(backend, value):
    from learngame.game.info import pursuer_info
    from learngame.game.referee import ActionError, initial_state

    params = scenario_params(ScenarioConfig(), 3, dtype=F64)
    inner = _Bad(value)
    inner.spec = "my_policy"
    s = ShieldedStrategy("pursuer", inner, ShieldSettings(backend=backend))
    with pytest.raises(ActionError, match="pursuer strategy 'my_policy'"):
        s.act(pursuer_info(initial_state(params), params))


def test_risk_budget_in_closed_loop():
    """A shielded pursuer with a budget on his look-ahead risk: the proposals over it are replaced by headings
    within it (reason bit 2), and the risk the harness would see comes with the record."""
    params = _scenes(8, 13, Q=2.0)
    s = make_strategy("pursuer", "shielded:pure_pursuit", {"risk_budget": 0.5, "risk_grid": 120})
    res = rollout(params, s, Flee(), steps=25, record=Record(outputs=("pursuer",)))
    out = res.decisions["pursuer", "out"]
    over = out["proposal_risk"] > 0.5
    assert bool(over.any()) and torch.equal(out["reason"] >= 2, over)
    fixed = over & (out["fallback"] == PROJECT)
    assert bool(fixed.any()) and bool((out["risk"][fixed] <= 0.5 + 1e-12).all())
    assert bool((out["clearance"][out["intervened"]] >= 0.02 - 1e-9).all())
    ev = s.log.events()
    assert {"proposal_risk", "risk"} <= set(ev.keys()) and ev.shape[0] == int(out["intervened"].sum())
