"""learngame.paper (Sec. 5): configs read from the text, case table, variants, tables, runner and command."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
import yaml

from learngame.cli import main
from learngame.infra.config import ConfigError
from learngame.infra.docblocks import doc_markers as _markers
from learngame.paper.cases import CASES, CONFIG_DIR, get_case, load_case_config, select_cases, snapshot_times
from learngame.paper.run import run_case
from learngame.paper.tables import DOC_TOOL, markdown_table
from learngame.strategies.base import PurePursuit

REPO = Path(__file__).resolve().parents[2]
BASELINES = [
    "pursuer.strategy=pure_pursuit", "pursuer.settings={}", "evader.strategy=flee", "evader.settings={}",
]


def cfg(name: str):
    return load_case_config(get_case(name))


def doc_markers(tag: str = "main") -> tuple[str, str]:
    return _markers(DOC_TOOL, tag)


def test_config_dir_is_the_repository_folder():
    assert CONFIG_DIR == REPO / "configs" / "paper"
    assert sorted(p.name for p in CONFIG_DIR.glob("*.yaml")) == sorted(c.config for c in CASES)


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_every_case_loads_and_validates(case):
    c = load_case_config(case)
    c.validate()
    assert c.pursuer.strategy == "rhc"
    assert c.evader.strategy in ("rhc", "deceptive")
    assert c.scenario.event_mode == "discrete"  # the paper checks constraints/events at the samples
    assert c.scenario.relevance == "logistic"
    # the run covers every snapshot time of the figure
    assert all(t <= c.scenario.t_max + 1e-9 for t in case.times)


def test_case_table_matches_the_captions():
    expect = {
        "DOC_colli": ("pursuer_collision", ()),
        "Desensi_NoDecept_1": ("capture", (0.4, 2.8, 5.7)),
        "Desensi_NoDecept_2": ("capture", (1.0, 3.0, 5.6)),
        "Desensi_NoDecept_3": ("capture", (2.4, 3.2, 6.4)),
        "Desensi_heading": ("capture", (1.2, 2.3, 10.0)),
        "Decept_colli": ("pursuer_collision", (0.6, 1.7, 2.6)),
        "Desensi_Decept": ("capture", (1.3, 3.8, 8.4)),
        "Desensi_Decept_LM": ("timeout", (1.2, 2.3, 10.0)),
    }
    assert [c.name for c in CASES] == list(expect)  # the paper's order
    for c in CASES:
        assert (c.paper_outcome, c.times) == expect[c.name]
    assert [c.name for c in select_cases("Decept_colli, DOC_colli")] == ["Decept_colli", "DOC_colli"]
    assert len(select_cases(None)) == 8
    with pytest.raises(ConfigError, match="--cases"):
        select_cases("Fig9")


def test_doc_colli_parameters_from_the_text():
    c = cfg("DOC_colli")
    s = c.scenario
    assert (s.eps, s.r_o, s.dt, s.u_c, s.v_c) == (0.3, 0.75, 0.1, 1.0, 0.6)
    assert (s.x_p0, s.x_e0, s.x_w0) == ((0.0, 0.0), (3.0, 0.0), (2.0, 1.15))
    assert s.rho_bar.cartesian() == (0.0, -0.25) and s.rho.cartesian() == (0.0, -0.35)
    assert s.uncertainty == ("rho_2",) and s.Q == 0.0
    assert c.pursuer.settings["N"] == 10 and c.evader.settings["N"] == 10


def test_nodecept_1_is_doc_colli_with_q_1():
    a, b = cfg("DOC_colli"), cfg("Desensi_NoDecept_1")
    assert (b.scenario.Q, b.scenario.t_max) == (1.0, 7.7)  # t_max: last caption time 5.7 s + 2 s
    b.scenario.Q, b.scenario.t_max = 0.0, a.scenario.t_max
    assert a == b


def test_nodecept_2_parameters_from_the_text():
    c = cfg("Desensi_NoDecept_2")
    s = c.scenario
    assert c.pursuer.settings["N"] == 5 and c.evader.settings["N"] == 5 and s.dt == 0.2
    assert s.x_w0 == (4.0, 0.1)
    assert s.rho_bar.cartesian() == (-0.25, 0.0) and s.rho.cartesian() == (-0.35, 0.0)
    assert s.uncertainty == ("rho_1",) and s.Q == 1.0
    # unchanged from Desensi_NoDecept_1 / DOC_colli
    assert (s.eps, s.r_o, s.u_c, s.v_c, s.x_p0, s.x_e0) == (0.3, 0.75, 1.0, 0.6, (0.0, 0.0), (3.0, 0.0))
    q = torch.tensor(s.Q_matrix())
    assert torch.equal(q, torch.tensor([[1.0, 0.0], [0.0, 0.0]]))


def test_nodecept_3_inherits_horizon_from_nodecept_2():
    raw = yaml.safe_load((CONFIG_DIR / "Desensi_NoDecept_3.yaml").read_text())
    assert raw["inherit"] == "Desensi_NoDecept_2.yaml"
    assert "dt" not in raw["scenario"] and "pursuer" not in raw  # so N and dt can only come from the base
    c = cfg("Desensi_NoDecept_3")
    s = c.scenario
    assert c.pursuer.settings["N"] == 5 and s.dt == 0.2 and s.eps == 0.3
    assert s.x_w0 == (-1.0, 0.1) and s.rho_bar.cartesian() == (1.3, 0.0) and s.rho.cartesian() == (1.4, 0.0)
    assert s.uncertainty == ("rho_1",) and s.Q == 1.0
    # "the obstacle is faster than both players"
    assert abs(s.rho_bar.cartesian()[0]) > s.u_c > s.v_c


def test_heading_case_is_polar():
    c = cfg("Desensi_heading")
    s = c.scenario
    assert s.x_w0 == (4.5, 1.0) and s.Q == 2.5 and s.uncertainty == ("heading",) and s.polar
    assert s.rho_bar.speed == 0.3 and s.rho_bar.heading_deg == 180.0
    assert s.rho.speed == 0.3 and s.rho.heading_deg == -150.0
    rb, r = s.rho_bar.cartesian(), s.rho.cartesian()
    assert rb[0] == pytest.approx(-0.3) and rb[1] == pytest.approx(0.0, abs=1e-12)
    assert r[0] == pytest.approx(-0.3 * math.sqrt(3) / 2) and r[1] == pytest.approx(-0.15)
    # Q over (speed, heading): the speed is certain
    assert s.Q_matrix() == [[0.0, 0.0], [0.0, 2.5]]
    assert c.pursuer.settings["N"] == 10 and s.dt == 0.1 and s.x_e0 == (3.0, 0.0)


@pytest.mark.parametrize("name", ["Decept_colli", "Desensi_Decept", "Desensi_Decept_LM"])
def test_deceptive_cases_share_the_common_parameters(name):
    c = cfg(name)
    s = c.scenario
    assert c.pursuer.settings["N"] == 10 and s.dt == 0.1
    assert (s.x_p0, s.x_e0, s.x_w0) == ((0.0, 0.0), (4.0, 0.0), (3.0, 1.65))
    assert (s.u_c, s.v_c, s.eps, s.r_o) == (1.0, 0.6, 0.3, 0.75)
    assert s.rho_bar.cartesian() == (0.0, -0.25) and s.rho.cartesian() == (0.0, -0.35)
    assert c.evader.strategy == "deceptive"
    assert c.evader.settings["alpha_o"] == 0.0 and c.evader.settings["alpha_d"] == 1.0  # pure deception
    q_unc = {"Decept_colli": (0.0, ("rho_2",)), "Desensi_Decept": (0.5, ("rho_1", "rho_2")),
             "Desensi_Decept_LM": (0.5, ("rho_2",))}[name]
    assert (s.Q, s.uncertainty) == q_unc
    assert s.t_max == {"Decept_colli": 4.6, "Desensi_Decept": 10.4, "Desensi_Decept_LM": 10.0}[name]


def test_one_outcome_vocabulary():
    """The paper's cases, the table and simulate all use the referee's outcome names."""
    from learngame.game.events import EVENTS, Outcome
    from learngame.game.scenario import scenario_params
    from learngame.paper.cases import PAPER_WORDING
    from learngame.plotting.scene import game_label

    assert [Outcome.name_of(i) for i in range(5)] == ["running", *EVENTS]
    assert set(PAPER_WORDING) == set(EVENTS)
    assert PAPER_WORDING["timeout"] == "stuck in a local minimum"
    for c in CASES:
        assert c.paper_outcome in EVENTS, c.name
        g = load_case_config(c)  # the case's label names the games its config plays, Q and uncertainty included
        assert c.games == game_label(g.pursuer.strategy, g.evader.strategy, scenario_params(g.scenario, 1)), c.name


def test_snapshot_times():
    c = get_case("Desensi_NoDecept_1")
    assert snapshot_times(c, 9.0, 0.1) == [0.4, 2.8, 5.7]
    assert snapshot_times(c, 3.0, 0.1) == [0.4, 2.8, 3.0]
    assert snapshot_times(c, 1.0, 0.1) == [0.4, 1.0]
    assert snapshot_times(get_case("DOC_colli"), 2.3, 0.1) == pytest.approx([2.2, 2.3])


def test_baseline_run_matches_closed_form_collision():
    """Pure pursuit vs flee on DOC_colli: both run along x_1, so the first sample with the pursuer
    strictly inside the true obstacle is computable by hand: |(t - 2, 1.15 - 0.35 t)| < 0.75."""
    res = run_case(get_case("DOC_colli"), BASELINES)
    k = next(k for k in range(1, 100) if math.hypot(0.1 * k - 2, 1.15 - 0.35 * 0.1 * k) < 0.75)
    assert res.outcome == "pursuer_collision" and res.match
    assert res.t_end == pytest.approx(0.1 * k)
    assert res.decisions == k == len(res.wall_evader)
    # the referee's clearance is the min over samples of the true distance minus r_o
    ts = [0.1 * i for i in range(k + 1)]
    ref_p = min(math.hypot(t - 2, 1.15 - 0.35 * t) for t in ts) - 0.75
    ref_e = min(math.hypot(3 + 0.6 * t - 2, 1.15 - 0.35 * t) for t in ts) - 0.75
    assert res.min_clearance_pursuer == pytest.approx(ref_p, abs=1e-12)
    assert res.min_clearance_evader == pytest.approx(ref_e, abs=1e-12)
    assert res.sweeps_pursuer == []  # baselines expose no solver diagnostics


def test_timeout_and_stall_ratio():
    """Nobody can win within 0.5 s; a straight chase has net displacement = path length (ratio 1)."""
    res = run_case(get_case("Decept_colli"), BASELINES + ["scenario.t_max=2.5"])
    assert res.outcome == "timeout" and res.t_end == pytest.approx(2.5)
    assert res.stall_ratio == pytest.approx(1.0)
    assert res.final_distance == pytest.approx(4.0 - 0.4 * 2.5)


class _WithStats(PurePursuit):
    """Pure pursuit that reports solver-like diagnostics in its output, as the RHC experts do."""

    def act(self, info):
        out = super().act(info)
        B = info.batch_size[0]
        out["sweeps"], out["converged"] = torch.full((B,), 3), torch.ones(B, dtype=torch.bool)
        return out


def test_the_runner_reads_diagnostics_and_latency_from_the_rollout(monkeypatch):
    """Sweeps and convergence come from the strategies' recorded outputs, decision times from the engine's
    Latency: one entry per decision; a strategy without diagnostics gives none."""
    import learngame.paper.run as run

    real = run.make_strategy
    monkeypatch.setattr(run, "make_strategy", lambda player, *a, **k: _WithStats() if player == "pursuer"
                        else real(player, *a, **k))
    res = run_case(get_case("DOC_colli"), BASELINES)
    assert res.outcome == "pursuer_collision" and res.decisions == 16
    assert res.sweeps_pursuer == [3.0] * 16 and res.converged_pursuer == [1.0] * 16
    assert res.sweeps_evader == [] and res.violation_pursuer == []
    assert len(res.wall_pursuer) == len(res.wall_evader) == 16 and all(w > 0 for w in res.wall_pursuer)
    row = res.row()
    assert row["sweeps_pursuer_mean"] == 3.0 and row["sweeps_evader_mean"] is None and row["wall_ms_pursuer_median"] > 0


def test_markdown_table_row():
    res = run_case(get_case("DOC_colli"), BASELINES)
    table = markdown_table([res])
    lines = table.strip().splitlines()
    assert len(lines) == 3 and lines[0].count("|") == lines[2].count("|") == 13
    # the games as played (the overrides replaced both experts), and the paper's
    assert "| DOC_colli | pure pursuit vs flee (paper: P_o vs E_o) | pursuer_collision | pursuer_collision | yes | 1.60 |" \
        in lines[2]


def _experts_available() -> bool:
    try:
        import learngame.experts.strategies  # noqa: F401
    except ImportError:
        return False
    return True


def test_command_end_to_end(tmp_path, capsys):
    """The command on one cheap case with a short horizon: table, metrics, figures, doc block."""
    out, doc = tmp_path / "run", tmp_path / "doc.md"
    overrides = ["scenario.t_max=0.5"] if _experts_available() else ["scenario.t_max=0.5", *BASELINES]
    argv = ["reproduce-paper", "--out", str(out), "--cases", "DOC_colli", "--doc", str(doc)]
    for o in overrides:
        argv += ["--set", o]
    assert main(argv) == 0
    stdout = capsys.readouterr().out
    rows = json.loads((out / "metrics.json").read_text())
    assert [r["case"] for r in rows] == ["DOC_colli"]
    r = rows[0]
    # dt = 0.1, t_max = 0.5: nobody can capture or collide that early, decisions at t = 0, ..., 0.4
    assert r["decisions"] == 5 and r["paper_outcome"] == "pursuer_collision"
    assert r["outcome"] == "timeout" and r["t_end"] == pytest.approx(0.5)
    assert r["min_clearance_pursuer"] > 0 and r["min_clearance_evader"] > 0
    assert "| DOC_colli |" in (out / "table.md").read_text() and "| DOC_colli |" in stdout
    assert (out / "figures" / "DOC_colli.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    resolved = yaml.safe_load((out / "configs" / "DOC_colli.yaml").read_text())
    assert resolved["scenario"]["t_max"] == 0.5 and resolved["scenario"]["x_w0"] == [2.0, 1.15]
    text = doc.read_text()
    assert doc_markers()[0] in text and doc_markers()[1] in text and "| DOC_colli |" in text
    assert json.loads((out / "meta.json").read_text())["end_time"] is not None


def test_command_rejects_unknown_case(tmp_path, capsys):
    assert main(["reproduce-paper", "--out", str(tmp_path), "--cases", "nope"]) == 2
    assert "--cases: unknown case" in capsys.readouterr().err


def test_parameter_table_reflects_the_configs():
    from learngame.paper.tables import parameter_table

    lines = {ln.split("|")[1].strip(): ln for ln in parameter_table().splitlines() if ln.startswith("| D")}
    assert set(lines) == {c.name for c in CASES}
    assert "| 5 | 0.2 | 7.6 | (0, 0) | (3, 0) | (4, 0.1) | (-0.25, 0) | (-0.35, 0) | rho_1 | 1 |" in lines[
        "Desensi_NoDecept_2"]
    assert "speed 0.3, heading -150°" in lines["Desensi_heading"]
    assert "(Desensi_Decept.yaml)" in lines["Desensi_Decept_LM"]


def test_from_run_rerenders_without_simulating(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    res = run_case(get_case("DOC_colli"), BASELINES)
    (run / "metrics.json").write_text(json.dumps([res.row()]))
    doc = tmp_path / "doc.md"
    assert main(["reproduce-paper", "--from-run", str(run), "--doc", str(doc), "--doc-tag", "x"]) == 0
    assert markdown_table([res]) in capsys.readouterr().out
    text = doc.read_text()
    assert doc_markers("x")[0] in text and doc_markers("parameters")[0] in text
    assert "overrides: `pursuer.strategy=pure_pursuit" in text


def test_horizon_relative_time_keeps_the_nominal_obstacle():
    from tensordict import TensorDict

    from learngame.game.dynamics import nominal_obstacle
    from learngame.strategies.wrappers import HorizonRelativeTime

    seen = {}

    class Rec(PurePursuit):
        def act(self, info):
            seen["info"] = info
            return super().act(info)

    B = 3
    info = TensorDict(
        {"x_p": torch.zeros(B, 2), "x_e": torch.ones(B, 2), "x_w0": torch.randn(B, 2), "rho_bar": torch.randn(B, 2),
         "t": torch.tensor([0.0, 1.3, 7.0], dtype=torch.float64), "u_c": torch.ones(B)}, batch_size=[B],
    ).apply(lambda x: x.double())
    HorizonRelativeTime(Rec()).act(info)
    got = seen["info"]
    assert torch.all(got["t"] < 1e-8)
    for i in range(1, 11):  # the horizon samples t + i dt, dt = 0.1
        a = nominal_obstacle(info["x_w0"], info["rho_bar"], info["t"] + 0.1 * i)
        b = nominal_obstacle(got["x_w0"], got["rho_bar"], got["t"] + 0.1 * i)
        assert torch.allclose(a, b, atol=1e-12)


def test_variants_are_well_formed():
    from learngame.paper.variants import VARIANTS_FILE, select_variants, shipped_variants

    VARIANTS = shipped_variants()
    assert VARIANTS_FILE.is_file() and len(VARIANTS) == 17 and len({v.label for v in VARIANTS}) == 17
    for v in VARIANTS:
        load_case_config(get_case(v.case), v.overrides)  # every override is a valid key
    assert [v.label for v in select_variants("nd3_rel,lm_alt")] == ["nd3_rel", "lm_alt"]
    with pytest.raises(ConfigError, match="--variants"):
        select_variants("nope")
    alt = load_case_config(get_case("Desensi_Decept_LM"), next(v for v in VARIANTS if v.label == "lm_alt").overrides)
    assert (alt.scenario.x_e0, alt.scenario.x_w0) == ((3.0, 0.0), (2.0, 1.15))


def test_variant_files_are_typed(tmp_path):
    """A variants file is read through the typed-YAML engine: a bad key, case or type is one line naming it."""
    from learngame.paper.variants import load_variants, select_variants

    good = tmp_path / "v.yaml"
    good.write_text("variants:\n  - {label: a, case: DOC_colli, overrides: ['scenario.Q=1'], relative_time: true}\n")
    (v,) = load_variants(good)
    assert (v.label, v.case, v.overrides, v.relative_time, v.question) == ("a", "DOC_colli", ("scenario.Q=1",), True, "")
    assert select_variants("a", (v,)) == [v]
    for text, key in [("variants:\n  - {label: a, case: DOC_colli, colour: red}\n", "variants[0].colour: unknown key"),
                      ("variants:\n  - {label: a, case: Fig9}\n", "variants[0].case: unknown case"),
                      ("variants:\n  - {label: a, case: DOC_colli, relative_time: 2}\n", "variants[0].relative_time"),
                      ("variants:\n  - {label: a, case: DOC_colli}\n  - {label: a, case: DOC_colli}\n",
                       "variants[1].label: 'a' is given twice")]:
        good.write_text(text)
        with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
            load_variants(good)


def test_the_case_table_loads_without_torch():
    """The CLI checks --cases against the one case table before torch is imported."""
    import subprocess
    import sys

    code = ("import sys\nfrom learngame.commands import reproduce_paper\nfrom learngame.paper import cases, variants\n"
            "variants.shipped_variants()\n"
            "assert reproduce_paper.CASE_NAMES is cases.CASE_NAMES\nprint('torch' in sys.modules)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"
