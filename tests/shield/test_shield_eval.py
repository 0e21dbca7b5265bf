"""The safety shield in the evaluation harness (issue 20): the pooled intervention rate against statsmodels,
the per-episode shield counts and collision causes against the same games played alone, the report section,
the bound claims, the suite keys and the entry fixes (paths, labels, cost)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from learngame.evaluation import EntryConfig, EvalSuiteConfig, evaluate, load_suite
from learngame.evaluation import shield_report as SR
from learngame.evaluation import stats as st
from learngame.evaluation.config import BlockConfig, ComparisonConfig, GalleryConfig, LatencyConfig, resolve_checkpoint
from learngame.evaluation.shield_report import ShieldConfig
from learngame.evaluation.suite import build_scenarios, resolve_entries
from learngame.game.dynamics import obstacle_position
from learngame.game.events import Outcome
from learngame.infra.config import ConfigError
from learngame.rollout import Record, rollout
from learngame.shield import ConstraintMonitor, ShieldedStrategy, collision_causes
from learngame.shield.geometry import MAXMIN, unit
from learngame.strategies import make_strategy
from learngame.strategies.base import Strategy
from learngame.strategies.registry import register

ROOT = Path(__file__).resolve().parents[2]


class _Into(Strategy):
    """An evader that runs at the obstacle she sees (what her shield must stop)."""

    player = "evader"

    def act(self, info):
        from tensordict import TensorDict

        w = obstacle_position(info["x_w0"], info["rho"], info["t"])
        return TensorDict({"action": info["v_c"][:, None] * unit(w - info["x_e"])}, info.batch_size)


register("evader", "into_obstacle_test", lambda player, settings, scenario: _Into())


# ----------------------------------------------------------------------------------------- pooled rate


def _statsmodels_pooled(k: np.ndarray, n: np.ndarray) -> tuple[float, float]:
    """(design effect, cluster-robust se) of the pooled rate from every trial as a row, by statsmodels OLS."""
    import statsmodels.api as sm

    y = np.concatenate([np.r_[np.ones(int(a)), np.zeros(int(b - a))] for a, b in zip(k, n)])
    groups = np.repeat(np.arange(k.size), n.astype(int))
    X = np.ones((y.size, 1))
    naive = sm.OLS(y, X).fit().bse[0] ** 2
    robust = sm.OLS(y, X).fit(cov_type="cluster", cov_kwds={"groups": groups}).bse[0] ** 2
    return float(min(max(robust / naive, 1.0), y.size / k.size)), float(np.sqrt(robust))


def test_pooled_rate_against_statsmodels_and_rate():
    rng = np.random.default_rng(1)
    for S in (5, 12, 40):
        n = rng.integers(20, 150, S).astype(float)  # decisions per scenario: unequal cluster sizes
        k = rng.binomial(n.astype(int), rng.uniform(0.02, 0.3, S)).astype(float)
        r = st.pooled_rate(k, n)
        deff, se = _statsmodels_pooled(k, n)
        assert r["rate"] == pytest.approx(k.sum() / n.sum()) and r["deff"] == pytest.approx(deff, rel=1e-9)
        assert r["se"] == pytest.approx(se, rel=1e-9)
        assert (r["lo"], r["hi"]) == pytest.approx(st.wilson(k.sum() / deff, n.sum() / deff), abs=1e-12)
        assert r["lo"] < r["rate"] < r["hi"]
    # equal cluster sizes: exactly rate() of the [S, K] booleans
    x = rng.random((30, 3)) < rng.random((30, 1))
    a, b = st.rate(x), st.pooled_rate(x.astype(int), np.ones_like(x, dtype=int))
    assert all(a[f] == pytest.approx(b[f], abs=1e-12) for f in ("rate", "lo", "hi", "deff"))
    # no intervention at all: effective n = S scenarios (the zero-event rule), not the thousands of decisions
    z = st.pooled_rate(np.zeros(64), np.full(64, 90.0))
    assert z["rate"] == 0 and z["n_eff"] == pytest.approx(64) and z["hi"] == pytest.approx(st.wilson(0, 64)[1])
    # clusters exactly at the pooled rate: no excess variance, the plain binomial interval
    flat = st.pooled_rate(np.array([5.0, 10.0, 15.0]), np.array([50.0, 100.0, 150.0]))
    assert flat["deff"] == 1.0 and (flat["lo"], flat["hi"]) == pytest.approx(st.wilson(30, 300))
    with pytest.raises(ValueError, match="0 <= k <= n"):
        st.pooled_rate(np.array([3.0]), np.array([2.0]))


# ------------------------------------------------------------------------------------- harness end to end


def _suite(**kw) -> EvalSuiteConfig:
    """Deterministic float64 strategies only (pure pursuit walks into his nominal obstacle, the evader runs into
    hers; the entries keep the names flee / sflee), so
    the harness's batched games equal the same games played alone, bit for bit."""
    cfg = EvalSuiteConfig(
        name="shield-t", seed=5,
        pursuers=[EntryConfig("pp", "pure_pursuit"), EntryConfig("spp", "shielded:pure_pursuit", {"margin": 0.05})],
        evaders=[EntryConfig("flee", "into_obstacle_test"),
                 EntryConfig("sflee", "shielded:into_obstacle_test", {"lookahead": 8})],
        blocks=[BlockConfig("main")], latency=LatencyConfig(decisions=4), gallery=GalleryConfig(pairs=0),
        comparisons=[ComparisonConfig("pursuer", "spp", "pp", family="confirmatory", opponents=["flee"],
                                      outcomes=["pursuer_collision"], claim="the shield on pure pursuit")],
        shield=[ShieldConfig("pursuer", "spp", "pp", claim_opponents=["flee"]),
                ShieldConfig("evader", "sflee", "flee", expert=None, claim_opponents=["pp", "spp"])],
    )
    cfg.scenarios.paper_cases = ["DOC_colli", "Decept_colli"]
    cfg.scenarios.sampled = 10
    cfg.scenarios.scenario.t_max = 6.0
    cfg.monte_carlo.K = 2
    for k, v in kw.items():
        setattr(cfg, k, v)
    return cfg


@pytest.fixture(scope="module")
def played(tmp_path_factory):
    out = tmp_path_factory.mktemp("shield-eval")
    cfg = _suite()
    return cfg, evaluate(cfg, out=out), out


def test_shield_counts_and_causes_equal_the_games_played_alone(played):
    """Each shielded member of the harness's one batched rollout (two pairings per instance, RowSplit local
    rows) reports, per episode, what the same games played alone record decision by decision."""
    cfg, res, _ = played
    sc = build_scenarios(cfg)
    params = sc.params
    assert len(res.played.groups) == 1  # every pairing in one rollout: the row mapping is exercised
    for p_spec, e_spec, p_label, e_label in (("shielded:pure_pursuit", "into_obstacle_test", "spp", "flee"),
                                             ("shielded:pure_pursuit", "shielded:into_obstacle_test", "spp", "sflee"),
                                             ("pure_pursuit", "shielded:into_obstacle_test", "pp", "sflee")):
        p = make_strategy("pursuer", p_spec, {"margin": 0.05} if p_spec.startswith("shielded") else {})
        e = make_strategy("evader", e_spec, {"lookahead": 8} if e_spec.startswith("shielded") else {})
        mon = ConstraintMonitor(params)
        who = tuple(n for n, s in (("pursuer", p), ("evader", e)) if isinstance(s, ShieldedStrategy))
        alone = rollout(params, p, e, record=Record(outputs=who), observers=[mon])
        ep = res.episodes_of(p_label, e_label)
        assert torch.equal(ep["outcome"], alone.outcome)
        assert torch.equal(ep["clear_p_nominal"], mon.nominal_min) and torch.equal(ep["clear_p_nominal_end"], mon.nominal_last)
        dec = alone.decisions
        for player in who:
            s = player[0]
            out = dec[player, "out"]
            assert torch.equal(ep[f"shield_decisions_{s}"], torch.bincount(dec["row"], minlength=sc.E))
            assert torch.equal(ep[f"shield_interventions_{s}"],
                               torch.bincount(dec["row"][out["intervened"]], minlength=sc.E))
            assert torch.equal(ep[f"shield_empty_{s}"], torch.bincount(
                dec["row"][out["intervened"] & (out["fallback"] == MAXMIN)], minlength=sc.E))
            assert int(ep[f"shield_unsafe_{s}"].sum()) == 0
        for player, s in (("pursuer", "p"), ("evader", "e")):
            if player not in who:
                assert int(ep[f"shield_decisions_{s}"].sum()) == 0
    # the unshielded pure pursuit walks into his nominal obstacle; the shielded one never does
    ep_b, ep_s = res.episodes_of("pp", "flee"), res.episodes_of("spp", "flee")
    cb = collision_causes(ep_b["outcome"], nominal_last=ep_b["clear_p_nominal_end"], nominal_min=ep_b["clear_p_nominal"])
    cs = collision_causes(ep_s["outcome"], nominal_last=ep_s["clear_p_nominal_end"], nominal_min=ep_s["clear_p_nominal"])
    assert int(cb["nominal_constraint"].sum()) > 0 and int(cs["nominal_violation"].sum()) == 0
    assert float(ep_s["clear_p_nominal"].min()) >= 0.05 - 1e-9


def test_shield_rows_claims_and_report_section(played):
    cfg, res, out = played
    rows = {(r["shielded"], r["opponent"]): r for r in res.shield}
    assert set(rows) == {("spp", "flee"), ("spp", "sflee"), ("sflee", "pp"), ("sflee", "spp")}
    sc = res.scenarios
    for (sh, o), r in rows.items():
        ep = res.episodes_of(sh, o) if r["player"] == "pursuer" else res.episodes_of(o, sh)
        s = r["player"][0]
        k, n = ep[f"shield_interventions_{s}"], ep[f"shield_decisions_{s}"]
        ref = st.pooled_rate(k.reshape(sc.S, sc.K).numpy(), n.reshape(sc.S, sc.K).numpy())
        assert (r["interventions"], r["decisions"]) == (int(k.sum()), int(n.sum())) and r["interventions"] > 0
        assert (r["intervention_lo"], r["intervention_rate"], r["intervention_hi"]) == (ref["lo"], ref["rate"], ref["hi"])
        base = res.episodes_of(r["base"], o) if r["player"] == "pursuer" else res.episodes_of(o, r["base"])
        own = Outcome.pursuer_collision if r["player"] == "pursuer" else Outcome.evader_collision
        assert r["own_collision_shielded_k"] == int((ep["outcome"] == own).sum())
        assert r["own_collision_n10"] - r["own_collision_n01"] == int((ep["outcome"] == own).sum()) - int(
            (base["outcome"] == own).sum())
    # the evader's shield keeps her out of the obstacle she sees; unshielded she runs into it
    for o in ("pp", "spp"):
        r = rows[("sflee", o)]
        assert r["own_collision_shielded_k"] == 0 and r["own_collision_base_k"] > 0 and r["min_clearance_shielded"] >= 0.02 - 1e-9
    r = rows[("spp", "flee")]
    assert r["nominal_constraint_shielded_k"] == 0 < r["nominal_constraint_base_k"]
    assert r["rho_mismatch_shielded_k"] + r["nominal_constraint_shielded_k"] == r["own_collision_shielded_k"]
    # claims: the confirmatory comparison (in Holm's family) and three bounds (outside it)
    ids = {c["id"]: c for c in res.claims}
    bounds = [c for c in res.claims if c.get("kind") == "bound"]
    assert len(bounds) == 3 and res.meta["family_size"] == len(res.claims) - 3 == 1
    assert all(c["estimate"] == 0 and c["hi"] > 0 and "none in" in c["verdict"] for c in bounds)
    assert set(r["claims"].split(",")) == {"C1", "C2"} and ids["C2"]["kind"] == "bound"
    # the latency added: one timing per call of the shielded strategy, and only the shield's share of it
    lat = {x["shielded"]: x for x in SR.latency(res)}
    assert set(lat) == {"spp", "sflee"}
    for x in lat.values():  # the shield's time is measured inside the call the rollout times
        assert 0 < x["added_batched_median"] <= x["shielded_batched_median"]
        assert x["added_batch1_calls"] == 4
    text = (out / "report.md").read_text()
    assert "## Safety shield" in text and "nominal-constraint (shielded)" in text and "Latency added" in text
    claims = (out / "claims.md").read_text()
    assert "none in 24 games" in claims and "not in Holm's family" in claims and "1 hypotheses" in claims
    assert (out / "shield.csv").is_file()


# ----------------------------------------------------------------------------------------- suite keys


def test_shield_suite_keys_fail_with_one_line():
    for bad, msg in (
        ({"shield": [ShieldConfig("pursuer", "pp", "spp")]}, r"shield\[0\].shielded: 'pp' is not a 'shielded:' entry"),
        ({"shield": [ShieldConfig("pursuer", "spp", "nope")]}, r"shield\[0\].base: unknown pursuer entry 'nope'"),
        ({"shield": [ShieldConfig("evader", "sflee", "flee", claim_opponents=["x"])]},
         r"shield\[0\].claim_opponents\[0\]: unknown pursuer entry 'x'"),
        ({"shield": [ShieldConfig("evader", "sflee", "flee", opponents=["pp"], claim_opponents=["spp"])]},
         r"claim_opponents\[0\]: 'spp' is not in shield\[0\].opponents"),
    ):
        with pytest.raises(ConfigError, match=msg) as e:
            _suite(**bad).validate()
        assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match=r"shield\[0\].player"):
        load_suite("quick", ["shield=[{player: referee, shielded: a, base: b}]"])
    # --pursuers / --evaders that drop an entry drop its pair (noted), and the names that vanished
    from learngame.evaluation.harness import _apply_players

    notes: list[str] = []
    cfg = _apply_players(_suite(comparisons=[]), ["pp", "spp=shielded:pure_pursuit"], ["sflee=shielded:into_obstacle_test"], notes)
    cfg.validate()
    assert [(s.shielded, s.claim_opponents) for s in cfg.shield] == [("spp", [])] and "dropped" in notes[0]


def test_entries_behind_the_shield_resolve_paths_labels_and_cost(tmp_path, monkeypatch):
    suite_dir = ROOT / "configs" / "eval"
    monkeypatch.chdir(tmp_path)  # not the repository root: the path resolves from the suite file's folder
    spec = resolve_checkpoint("shielded:checkpoint:checkpoints/evader_ed_dagger.pt", suite_dir)
    assert spec == f"shielded:checkpoint:{ROOT / 'checkpoints' / 'evader_ed_dagger.pt'}"
    assert resolve_checkpoint("shielded:pure_pursuit", suite_dir) == "shielded:pure_pursuit"
    e = EntryConfig(strategy="shielded:checkpoint:checkpoints/evader_ed_dagger.pt", settings={"margin": 0.05})
    assert e.label == "shielded:ckpt:evader_ed_dagger(margin=0.05)"
    assert EntryConfig(strategy="informed:shielded:checkpoint:a/b.pt").label == "informed:shielded:ckpt:b"
    cfg = _suite()
    cfg.pursuers.append(EntryConfig("srhc", "shielded:pure_pursuit", {"fallback": "rhc"}))
    cfg._source = suite_dir / "default.yaml"  # type: ignore[attr-defined]
    ent = resolve_entries(cfg)["pursuer"]
    assert ent["spp"].cost < 0.1 <= ent["srhc"].cost  # an RHC fallback is a planner's work, not a baseline's


def test_default_suite_carries_the_shield_section():
    cfg = load_suite("default")
    pairs = {(s.player, s.shielded, s.base) for s in cfg.shield}
    assert {p for p, _, _ in pairs} == {"pursuer", "evader"} and len(pairs) == 4
    entries = {**{e.label: e for e in cfg.pursuers}, **{e.label: e for e in cfg.evaders}}
    for _, sh, base in pairs:
        assert entries[sh].strategy == "shielded:" + entries[base].strategy
        assert entries[sh].settings.get("fallback", "project") == "project"
    claimed = [s for s in cfg.shield if s.claim_opponents]
    assert {s.player for s in claimed} == {"pursuer", "evader"}
    conf = {(c.a, c.b) for c in cfg.comparisons if c.family == "confirmatory"}
    assert all((sh, base) in conf for _, sh, base in pairs if "fine-tuned" in sh)
