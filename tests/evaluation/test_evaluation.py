"""The evaluation harness: statistics against scipy and closed forms, the paired design, Monte Carlo draws,
information sets under per-pairing overrides, grouping invariance, and a tiny suite end to end (CLI)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.stats import binomtest
from tensordict import TensorDict

from learngame.cli import main as cli_main
from learngame.evaluation import EntryConfig, EvalSuiteConfig, evaluate, load_suite, parse_entry
from learngame.evaluation import metrics as M
from learngame.evaluation.config import BlockConfig, ComparisonConfig, GalleryConfig, LatencyConfig
from learngame.evaluation.suite import build_pairings, build_scenarios, plan_groups, play_group, resolve_entries
from learngame.game.events import Outcome
from learngame.game.info import PURSUER_KEYS
from learngame.infra.config import ConfigError
from learngame.strategies.base import PurePursuit
from learngame.strategies.registry import register

ROOT = Path(__file__).resolve().parents[2]
CKPT = ROOT / "checkpoints"


# ------------------------------------------------------------------------------------------- statistics


def test_clustered_rates_and_the_zero_event_rule():
    # identical outcomes within each scenario: K draws carry the information of one game
    s = np.array([1, 0, 0, 1, 1, 0, 0, 0, 1, 0], bool)
    r = M.outcome_rates(torch.tensor(np.repeat(s, 4) * 1 + 1), 10, 4)["pursuer_collision"]  # codes 1 / 2
    ci = binomtest(int(s.sum()), 10).proportion_ci(method="wilson")
    assert r["deff"] == pytest.approx(4.0) and (r["lo"], r["hi"]) == pytest.approx((ci.low, ci.high))
    # no event at all in 64 scenarios x 2 draws: the interval of 0 of S = 64 (not of 128)
    zero = M.outcome_rates(torch.ones(128, dtype=torch.long), 64, 2)["evader_collision"]
    assert zero["k"] == 0 and zero["hi"] == pytest.approx(binomtest(0, 64).proportion_ci(method="wilson").high)


def test_paired_comparison_rows_every_outcome_and_no_discordant_pairs():
    a = TensorDict({"outcome": torch.tensor([1] * 8 + [2] * 2 + [1] * 6), "t_end": torch.ones(16)}, [16])
    b = TensorDict({"outcome": torch.tensor([2] * 8 + [1] * 2 + [1] * 6), "t_end": torch.ones(16)}, [16])
    row = M.compare_rows(a, b, 16, 1)
    assert (row["capture_n10"], row["capture_n01"]) == (8, 2)
    assert row["capture_p"] == pytest.approx(2 * (1 + 10 + 45) / 1024)  # exact McNemar: 2 P(X <= 2), X ~ Bin(10, 1/2)
    assert row["pursuer_collision_p"] == row["capture_p"]
    assert row["evader_collision_note"] == "no discordant pairs" and row["timeout_note"] == "no discordant pairs"
    assert row["capture_diff_lo"] < row["capture_diff"] < row["capture_diff_hi"]


def test_pairing_metrics_from_known_episodes():
    oc = torch.tensor([1, 1, 2, 4, 1, 3, 4, 4])
    ep = TensorDict({"outcome": oc, "t_end": torch.tensor([2.0, 4.0, 1.0, 9.0, 6.0, 3.0, 9.0, 9.0]),
                     "clear_p": torch.linspace(-0.1, 0.6, 8), "clear_e": torch.ones(8), "risk": torch.arange(8.0)}, [8])
    m = M.pairing_metrics(ep, 8, 1)
    for code, name in enumerate(M.OUTCOME_NAMES, start=1):
        k = int((oc == code).sum())
        ci = binomtest(k, 8).proportion_ci(method="wilson")
        assert m[f"{name}_k"] == k and m[f"{name}_lo"] == pytest.approx(ci.low) and m[f"{name}_hi"] == pytest.approx(ci.high)
    assert m["capture_time_median"] == 4.0 and (m["capture_time_q25"], m["capture_time_q75"]) == (3.0, 5.0)
    assert m["min_clearance_p_min"] == pytest.approx(-0.1) and m["risk_mean"] == 3.5
    assert m["risk_lo"] < 3.5 < m["risk_hi"]  # the RCS exposure carries its interval


# -------------------------------------------------------------------------------------- suite and specs


def test_entry_specs_and_config_errors():
    e = parse_entry("learned=checkpoint:a/b.pt@Q=2.5@uncertainty=rho_1+rho_2@N=5", "pursuer")
    assert (e.name, e.strategy, e.Q, e.uncertainty, e.settings) == ("learned", "checkpoint:a/b.pt", 2.5,
                                                                       ["rho_1", "rho_2"], {"N": 5})
    assert parse_entry("rhc@Q=0", "pursuer").label == "rhc(Q=0)"
    assert parse_entry("deceptive@alpha_o=0.5@alpha_d=0.5", "evader").settings == {"alpha_o": 0.5, "alpha_d": 0.5}
    with pytest.raises(ConfigError, match="only a pursuer"):
        parse_entry("rhc@Q=1", "evader")
    with pytest.raises(ConfigError, match="pursuer oracle"):
        parse_entry("informed:rhc", "evader")
    with pytest.raises(ConfigError, match="key=value"):
        parse_entry("rhc@Q", "pursuer")
    with pytest.raises(ConfigError, match=r"blocks\[0\].pursuers\[0\]: unknown pursuer entry 'nope'"):
        load_suite("quick", ["blocks=[{name: main, pursuers: [nope]}]"])
    with pytest.raises(ConfigError, match="duplicate entry name"):
        load_suite("quick", ["pursuers=[{strategy: pure_pursuit}, {strategy: pure_pursuit}]"])
    with pytest.raises(ConfigError, match="monte_carlo.K: must be an integer >= 1"):
        load_suite("quick", ["monte_carlo.K=0"])
    with pytest.raises(ConfigError, match="information.*not an 'informed:'"):
        load_suite("quick", ["information=[[learned P, learned P (Q=0)]]"])
    with pytest.raises(ConfigError, match="scenarios.paper_cases.0.: unknown case"):
        load_suite("quick", ["scenarios.paper_cases=[Fig_X]"])


def _suite(**kw) -> EvalSuiteConfig:
    cfg = EvalSuiteConfig(
        name="t", seed=3,
        pursuers=[EntryConfig("pp", "pure_pursuit"), EntryConfig("lP", f"checkpoint:{CKPT / 'pursuer_risk_dagger.pt'}")],
        evaders=[EntryConfig("flee", "flee"), EntryConfig("lE", f"checkpoint:{CKPT / 'evader_eo_dagger.pt'}")],
        latency=LatencyConfig(decisions=3), gallery=GalleryConfig(pairs=0),
    )
    cfg.scenarios.paper_cases = ["DOC_colli", "Desensi_heading"]
    cfg.scenarios.sampled = 3
    cfg.scenarios.scenario.t_max = 4.0
    cfg.monte_carlo.K = 3
    for k, v in kw.items():
        setattr(cfg, k, v)
    return cfg


def test_monte_carlo_draws_around_rho_bar():
    cfg = _suite()
    sc = build_scenarios(cfg)
    assert (sc.S, sc.K, sc.E) == (5, 3, 15) and sc.names[:2] == ["DOC_colli", "Desensi_heading"]
    p = sc.params
    # draw 0 is the scenario's own rho (DOC_colli: the paper's [0, -0.35]); the others lie in the dev ring
    torch.testing.assert_close(p["rho"][0], torch.tensor([0.0, -0.35], dtype=torch.float64))
    dev = torch.linalg.vector_norm(p["rho"] - p["rho_bar"], dim=-1)[sc.draw > 0]
    assert bool((dev >= cfg.monte_carlo.radius[0]).all() and (dev <= cfg.monte_carlo.radius[1] + 1e-12).all())
    # everything but rho is shared by the K draws of a scenario; draws differ
    for key in ("x_p0", "x_e0", "x_w0", "rho_bar", "Q", "t_max", "dt"):
        v = p[key].reshape(5, 3, *p[key].shape[1:])
        assert torch.equal(v, v[:, :1].expand_as(v)), key
    assert not torch.equal(p["rho"][1], p["rho"][2])
    assert float(p["dt"][1]) == 0.1  # paper_overrides: dt of every paper case
    again = build_scenarios(cfg)
    assert torch.equal(again.params["rho"], p["rho"]) and torch.equal(again.mask, sc.mask)
    # the sampled scenarios' uncertainty model is known even where their Q is 0
    assert bool((sc.mask.sum(-1) >= 1).all())
    g = _suite(monte_carlo=type(cfg.monte_carlo)(K=2, kind="gaussian", sigma=0.05, keep_scenario_rho=False))
    assert not torch.equal(build_scenarios(g).params["rho"][0], p["rho"][0])


class InfoSpy(PurePursuit):
    """Pure pursuit that keeps every information set it is handed, by its ``tag`` setting."""

    seen: dict = {}

    def __init__(self, tag: str) -> None:
        self.tag = tag

    def act_rows(self, info, rows):
        InfoSpy.seen.setdefault(self.tag, []).append(info.clone())
        return self.act(info)


register("pursuer", "info_spy_test", lambda player, settings, scenario: InfoSpy(settings["tag"]))


def _rows_in(x: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """Which rows of ``x [M, ...]`` equal one of the rows of ``allowed [A, ...]``."""
    return (x.flatten(1)[:, None] == allowed.flatten(1)[None]).all(-1).any(-1)


def test_paired_design_and_per_pairing_information_sets(tmp_path):
    """Every pairing plays the same initial states and true obstacles; a Q override and the informed oracle
    reach that pursuer's information set only, and no pursuer sees the true rho."""
    cfg = _suite(gallery=GalleryConfig(pairs=1))
    cfg.pursuers += [EntryConfig("spy", "info_spy_test", {"tag": "plain"}),
                     EntryConfig("spyQ", "info_spy_test", {"tag": "Q"}, Q=2.5),
                     EntryConfig("oracle", "informed:info_spy_test", {"tag": "informed"})]
    cfg.comparisons = [ComparisonConfig("pursuer", "lP", "pp")]
    cfg.information = [["spy", "oracle"]]
    InfoSpy.seen = {}
    res = evaluate(cfg, out=tmp_path / "run")
    sc, E = res.scenarios, res.scenarios.E
    assert res.episodes.batch_size == (len(res.pairings), E)
    first = [res.trajectories(p.index, list(range(E))) for p in res.pairings]
    t0 = first[0][:, 0]
    rho = sc.params["rho"]
    for tr in first:
        for key in ("x_p", "x_e", "x_w", "x_w_nom", "t"):
            assert torch.equal(tr[:, 0][key], t0[key]), key
        # the true obstacle moves with the episode's true rho in every pairing
        k = tr["step"]
        x_w = sc.params["x_w0"][:, None] + rho[:, None] * (k.double() * sc.params["dt"][:, None])[..., None]
        torch.testing.assert_close(tr["x_w"], x_w)
    seen = {tag: torch.cat(v) for tag, v in InfoSpy.seen.items()}
    for v in seen.values():
        assert set(v.keys()) == set(PURSUER_KEYS)  # never the true rho
    nominal, Q0 = sc.params["rho_bar"], sc.params["Q"]
    assert bool(_rows_in(seen["plain"]["rho_bar"], nominal).all()) and bool(_rows_in(seen["plain"]["Q"], Q0).all())
    assert bool(_rows_in(seen["Q"]["Q"], 2.5 * torch.diag_embed(sc.mask)).all())
    assert bool(_rows_in(seen["Q"]["rho_bar"], nominal).all())
    assert bool(_rows_in(seen["informed"]["rho_bar"], rho).all())
    assert not bool(_rows_in(seen["informed"]["rho_bar"], nominal).all())
    assert bool(_rows_in(seen["informed"]["Q"], Q0).all())
    # results.csv / episodes.csv agree with the episodes TensorDict (an independent recount)
    rows = list(csv.DictReader((tmp_path / "run" / "episodes.csv").open()))
    table = list(csv.DictReader((tmp_path / "run" / "results.csv").open()))
    assert len(rows) == len(res.pairings) * E and len(table) == len(res.pairings)
    for t in table:
        mine = [r for r in rows if r["pursuer"] == t["pursuer"] and r["evader"] == t["evader"]]
        assert int(t["capture_k"]) == sum(r["outcome"] == "capture" for r in mine)
    info = res.information
    assert {d["evader"] for d in info} == {"flee", "lE"}
    for d in info:
        m_b, m_i = res.metric("spy", d["evader"]), res.metric("oracle", d["evader"])
        assert d["capture_value"] == pytest.approx(m_i["capture_rate"] - m_b["capture_rate"])


def test_workers_do_not_change_results_and_planners_are_row_independent():
    cfg = _suite()
    cfg.pursuers.append(EntryConfig("rhc", "rhc", {"N": 4, "n_starts": 1, "max_sweeps": 3, "max_iter": 12}))
    cfg.evaders.append(EntryConfig("pp-flee", "flee"))
    cfg.blocks = [BlockConfig("main", ["pp", "lP"], ["flee", "lE"]), BlockConfig("planner", ["rhc"], ["flee", "pp-flee"])]
    cfg.scenarios.scenario.t_max = 0.8
    cfg.scenarios.paper_cases = ["DOC_colli"]
    cfg.latency.decisions = 0
    cfg.validate()
    sc, entries = build_scenarios(cfg), resolve_entries(cfg)
    pairings = build_pairings(cfg, entries)
    groups = plan_groups(pairings, entries)
    assert [len(g) for g in groups] == [2, 4]  # the planner's pairings, then the cheap ones
    assert {p.pursuer for p in groups[0]} == {"rhc"}
    # a planner's games do not depend on the other rows of its batch: alone == inside the group
    E = sc.E
    whole = play_group(cfg, sc, entries, groups[0], record_states=False)
    for j, p in enumerate(groups[0]):
        alone = play_group(cfg, sc, entries, [p], record_states=False)
        for key in ("outcome", "t", "x_p", "x_e", "clear_p"):
            assert torch.equal(alone.final[key], whole.final[j * E:(j + 1) * E][key]), (p, key)
    one = evaluate(cfg, workers=1)
    two = evaluate(cfg, workers=2)
    for key in one.episodes.keys():
        assert torch.equal(one.episodes[key], two.episodes[key]), key
    assert one.metrics == two.metrics


def test_deception_gain_matches_the_metrics_table():
    cfg = _suite()
    cfg.evaders.append(EntryConfig("lEd", f"checkpoint:{CKPT / 'evader_ed_dagger.pt'}"))
    cfg.deception = [["lEd", "lE"]]
    cfg.blocks = [BlockConfig("main")]
    res = evaluate(cfg)
    assert {d["pursuer"] for d in res.deception} == {"pp", "lP"}
    for d in res.deception:
        want = res.metric(d["pursuer"], "lEd")["pursuer_collision_rate"] - res.metric(d["pursuer"], "lE")["pursuer_collision_rate"]
        assert d["gain"] == pytest.approx(want) and d["gain_lo"] <= d["gain"] + 1e-12 <= d["gain_hi"] + 2e-12
    lat = {(r["player"], r["strategy"]): r for r in res.latency}
    assert set(lat) == {("pursuer", "pp"), ("pursuer", "lP"), ("evader", "flee"), ("evader", "lE"), ("evader", "lEd")}
    assert lat["pursuer", "lP"]["batch1_calls"] == 3 and lat["pursuer", "lP"]["batch1_batch_median"] == 1
    assert lat["pursuer", "lP"]["batched_decisions"] == int(res.episodes["steps"][[res.index("lP", e) for e in
                                                                                    ("flee", "lE", "lEd")]].sum())


# ------------------------------------------------------------------------------------------ end to end


def test_tiny_suite_end_to_end_through_the_cli(tmp_path, capsys):
    out = tmp_path / "run"
    doc = tmp_path / "docs" / "evaluation.md"
    rc = cli_main(["evaluate", "--quick", "--out", str(out), "--json", "--doc", str(doc), "--no-progress",
                   "--set", "scenarios.sampled=2", "--set", "latency.decisions=2"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["pairings"] == 15 and summary["episodes_per_pairing"] == 8
    for name in ("results.json", "results.csv", "episodes.csv", "episodes.pt", "comparisons.csv", "deception.csv",
                 "information.csv", "latency.csv", "report.md", "config.yaml", "meta.json",
                 "figures/crossplay.png", "figures/rates.png", "figures/tradeoff.png", "figures/latency.png"):
        assert (out / name).is_file(), name
    assert list((out / "figures" / "gallery").glob("*.png"))
    meta = json.loads((out / "meta.json").read_text())
    assert meta["seed"] == 0 and "torch" in meta["versions"] and "git_commit" in meta
    report = (out / "report.md").read_text()
    for section in ("## Cross-play", "## Paired comparisons: exploratory", "## Deception gain", "## Value of information",
                    "## Risk / performance trade-off over Q", "## Decision latency", "## Gallery"):
        assert section in report, section
    text = doc.read_text()
    assert "## Statistics" in text and "(figures/evaluation/crossplay.png)" in text
    assert (doc.parent / "figures" / "evaluation" / "crossplay.png").is_file()
    res = json.loads((out / "results.json").read_text())
    m = {(r["pursuer"], r["evader"]): r for r in res["metrics"]}
    k = m["learned P", "flee"]["capture_k"]
    assert m["learned P", "flee"]["capture_rate"] == pytest.approx(k / 8)
    # the same seed gives the same numbers; --pursuers / --evaders replace the entries
    rc = cli_main(["evaluate", "--quick", "--out", str(tmp_path / "again"), "--json", "--no-progress",
                   "--set", "scenarios.sampled=2", "--set", "latency.decisions=0", "--set", "gallery.pairs=0",
                   "--pursuers", "pure pursuit=pure_pursuit", "--evaders", "flee"])
    assert rc == 0
    again = json.loads(capsys.readouterr().out)
    assert again["pairings"] == 1
    assert again["metrics"][0]["capture_k"] == m["pure pursuit", "flee"]["capture_k"]
    assert cli_main(["evaluate", "--quick", "--out", str(tmp_path / "bad"), "--pursuers", "nope"]) == 2


def test_evaluate_is_a_lazy_attribute_of_the_package():
    import learngame
    import learngame.evaluation

    assert learngame.evaluate is learngame.evaluation.evaluate
    assert Outcome.capture == 1


# ----------------------------------------------------------------- claims, multiplicity, metrics that mean it


def test_confirmatory_family_holm_tost_and_claims(tmp_path):
    from learngame.evaluation import stats as st
    from learngame.evaluation.report import claims_markdown

    cfg = _suite()
    cfg.latency.decisions = 0
    cfg.comparisons = [
        ComparisonConfig("pursuer", "lP", "pp", family="confirmatory", outcomes=["capture", "pursuer_collision"],
                         opponents=["flee"], claim="learned beats pure pursuit"),
        ComparisonConfig("evader", "lE", "flee", family="confirmatory", outcomes=["capture"], equivalence_margin=0.5,
                         claim="learned E_o is as caught as flee"),
        ComparisonConfig("pursuer", "pp", "lP"),  # exploratory: not in the family
    ]
    res = evaluate(cfg)
    conf = [c for c in res.comparisons if c["family"] == "confirmatory"]
    assert {c["opponent"] for c in conf if c["player"] == "pursuer"} == {"flee"}  # opponents restrict it
    raw = []
    for c in conf:
        for name in c["hypotheses"].split(","):
            raw.append(c[f"{name}_tost_p"] if c["equivalence_margin"] else c[f"{name}_p"])
    adjusted = [c[f"{n}_p_holm"] for c in conf for n in c["hypotheses"].split(",")]
    assert adjusted == pytest.approx(st.holm(raw)) and res.meta["family_size"] == len(raw) == len(res.claims)
    assert all("capture_p_holm" not in c for c in res.comparisons if c["family"] == "exploratory")
    eq = [c for c in res.claims if c["test"].startswith("TOST")]
    assert eq and all(c["interval"] == "90% (TOST)" for c in eq)
    text = claims_markdown(res, "learngame evaluate ...")
    assert "learned beats pure pursuit" in text and f"seed {cfg.seed}" in text and "Holm p" in text


def test_net_deception_gain_is_zero_for_a_pursuer_who_ignores_rho():
    """Pure pursuit ignores the obstacle, so his informed twin plays the same games: his 'deception gain' is
    all from the evader playing near the obstacle, and the net gain is exactly 0. ('informed:pure_pursuit' is
    refused as meaningless, so his twin is a second plain entry.)"""
    cfg = _suite()
    cfg.latency.decisions = 0
    cfg.pursuers.append(EntryConfig("ipp", "pure_pursuit"))
    cfg.evaders.append(EntryConfig("lEd", f"checkpoint:{CKPT / 'evader_ed_dagger.pt'}"))
    cfg.deception = [["lEd", "lE"]]
    cfg.information = [["pp", "ipp"]]
    res = evaluate(cfg)
    row = next(d for d in res.deception if d["pursuer"] == "pp")
    assert row["informed"] == "ipp" and row["net_gain"] == 0.0 and row["net_gain_note"] == "no variation"
    assert row["informed_gain"] == pytest.approx(row["gain"])


def test_include_docs_sections(tmp_path):
    from learngame.evaluation.report import included_sections

    cfg = _suite()
    part = tmp_path / "stalls.md"
    part.write_text("# Expert stalls\n\nsome text\n")
    cfg.include_docs = [str(part), str(tmp_path / "missing.md")]
    text = included_sections(cfg)
    assert "## Expert stalls" in text and "some text" in text and "is not generated yet" in text


def test_three_commands_print_identical_rates(tmp_path, capsys):
    """distill --evaluate, finetune --evaluate and evaluate on the same checkpoints, expert, opponent, scenarios
    and seed play the same episodes and print the same rates (one evaluation path)."""
    import yaml

    from learngame.infra.config import to_dict
    from learngame.jobs.distill import load_distill_config

    tiny = ROOT / "configs" / "distill" / "tiny.yaml"
    dcfg = load_distill_config(tiny)
    ck = {"bc": str(CKPT / "pursuer_risk_bc.pt"), "dagger": str(CKPT / "pursuer_risk_dagger.pt")}
    n, seed = 10, 11
    assert cli_main(["distill", "--config", str(tiny), "--evaluate", *(f"{k}={v}" for k, v in ck.items()),
                     "--episodes", str(n), "--seed", str(seed), "--json", "--no-progress"]) == 0
    distilled = json.loads(capsys.readouterr().out)
    ft = ROOT / "configs" / "finetune" / "tiny.yaml"
    assert cli_main(["finetune", "--config", str(ft), "--evaluate", *(f"{k}={v}" for k, v in ck.items()), "--json",
                     "--no-progress", "--set", f"scenario.t_max={dcfg.scenario.t_max}", "--set", "acceptance.Q=null",
                     "--set", "acceptance.matched_margin=false", "--set", f"acceptance.episodes={n}",
                     "--set", f"acceptance.seed={seed}"]) == 0
    finetuned = json.loads(capsys.readouterr().out)
    suite = {"name": "same", "seed": seed, "latency": {"decisions": 0}, "gallery": {"pairs": 0}, "figures": False,
             "scenarios": {"paper_cases": [], "paper_overrides": {}, "sampled": n, "scenario": to_dict(dcfg.scenario),
                           "distribution": to_dict(dcfg.distribution)},
             "monte_carlo": {"K": 1},
             "pursuers": [{"name": "expert", "strategy": "pure_pursuit"}] + [
                 {"name": k, "strategy": f"checkpoint:{v}"} for k, v in ck.items()],
             "evaders": [{"name": "opponent", "strategy": "flee"}]}
    path = tmp_path / "same.yaml"
    path.write_text(yaml.safe_dump(suite))
    assert cli_main(["evaluate", "--config", str(path), "--out", str(tmp_path / "ev"), "--json", "--no-progress"]) == 0
    evaluated = json.loads(capsys.readouterr().out)

    def rates(metrics, label):
        m = next(r for r in metrics if r["pursuer"] == label)
        return {k: m[k] for k in m if k.endswith(("_rate", "_lo", "_hi", "_k")) and not k.startswith("risk")}

    for label in ck:
        want = rates(evaluated["metrics"], label)
        assert rates(distilled["metrics"], label) == want and rates(finetuned["metrics"], label) == want
        assert want["capture_k"] + want["pursuer_collision_k"] + want["evader_collision_k"] + want["timeout_k"] == n
    assert rates(distilled["metrics"], "expert") == rates(evaluated["metrics"], "expert") == rates(
        finetuned["metrics"], "expert pure_pursuit")
