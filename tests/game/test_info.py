"""Information sets are enforced: the pursuer never sees the true rho, whatever the evader does."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from learngame.game.config import ScenarioConfig
from learngame.game.info import EVADER_KEYS, PURSUER_KEYS, evader_info, pursuer_info
from learngame.game.referee import initial_state
from learngame.game.scenario import scenario_params
from learngame.simulate import simulate, summarize
from learngame.strategies.base import Flee, PurePursuit, Strategy


class Recorder(Strategy):
    """Wraps a strategy and records every information set it is handed."""

    def __init__(self, inner: Strategy):
        self.inner, self.player, self.seen = inner, inner.player, []

    def act(self, info: TensorDict) -> TensorDict:
        self.seen.append(info.clone())
        return self.inner.act(info)


def test_pursuer_info_has_no_true_rho_or_obstacle_position():
    params = scenario_params(ScenarioConfig(), 3)
    info = pursuer_info(initial_state(params), params)
    assert set(info.keys()) == set(PURSUER_KEYS)
    assert "rho" not in info.keys() and "x_w" not in info.keys()
    e_info = evader_info(initial_state(params), params)
    assert set(e_info.keys()) == set(EVADER_KEYS) and "rho" in e_info.keys() and "Q" not in e_info.keys()


def test_pursuer_inputs_do_not_change_when_only_the_true_rho_changes():
    # The obstacle is far from both players, so no collision depends on rho and the games are identical
    # to the pursuer; his recorded inputs must match bit for bit while the evader's differ.
    base = dict(x_p0=(0.0, 0.0), x_e0=(3.0, 0.0), x_w0=(0.0, 8.0), rho_bar=[0.0, 0.25])
    runs = []
    for rho in ([0.0, 0.25], [0.3, 0.1]):
        cfg = ScenarioConfig(**base, rho=rho)
        pursuer, evader = Recorder(PurePursuit()), Recorder(Flee())
        traj = simulate(scenario_params(cfg, 2), pursuer, evader)
        runs.append((pursuer.seen, evader.seen, summarize(traj)))
    (p1, e1, s1), (p2, e2, s2) = runs
    assert s1[0]["outcome"] == s2[0]["outcome"] == "capture"
    assert len(p1) == len(p2) > 5
    for a, b in zip(p1, p2):
        assert set(a.keys()) == set(PURSUER_KEYS)
        for k in PURSUER_KEYS:
            assert torch.equal(a[k], b[k]), k
    assert not all(torch.equal(a["rho"], b["rho"]) for a, b in zip(e1, e2))


def test_rhc_pursuer_plans_do_not_change_when_only_the_true_rho_changes():
    """The same check with the P_r expert (N = 3): his inputs AND his commands are bit-identical."""
    from learngame.strategies import make_strategy

    base = dict(x_p0=(0.0, 0.0), x_e0=(3.0, 0.0), x_w0=(0.0, 8.0), rho_bar=[0.0, 0.25], t_max=1.0, Q=1.0)
    runs = []
    for rho in ([0.0, 0.25], [0.3, 0.1]):
        cfg = ScenarioConfig(**base, rho=rho)
        pursuer = Recorder(make_strategy("pursuer", "rhc", {"N": 3, "n_starts": 2}, cfg))
        traj = simulate(scenario_params(cfg, 1), pursuer, Flee())
        runs.append((pursuer.seen, traj["u"]))
    (p1, u1), (p2, u2) = runs
    assert len(p1) == len(p2) == 10
    for a, b in zip(p1, p2):
        for k in PURSUER_KEYS:
            assert torch.equal(a[k], b[k]), k
    assert torch.equal(u1, u2)
