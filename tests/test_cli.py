"""The CLI end to end in subprocesses (``python -m learngame.cli``), plus the run-directory helpers.

Successful runs and error cases are each started concurrently to keep the file fast.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from PIL import Image

from learngame.cli import main
from learngame.game.config import load_game_config
from learngame.game.scenario import sample_params, scenario_params
from learngame.infra.config import to_dict
from learngame.infra.runs import RunDir, load_trajectory, seed_everything
from learngame.simulate import simulate, summarize
from learngame.strategies.base import Flee, PurePursuit

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
DEFAULT = str(CONFIGS / "default.yaml")
DISTRIBUTION = str(CONFIGS / "distribution.yaml")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _start(args: list[str], cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    env.pop("LEARNGAME_DEBUG", None)
    return subprocess.Popen([sys.executable, "-m", "learngame.cli", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _run_all(jobs: dict[str, list[str]], cwd: Path) -> dict[str, subprocess.CompletedProcess]:
    procs = {k: _start(a, cwd) for k, a in jobs.items()}
    out = {}
    for k, p in procs.items():
        stdout, stderr = p.communicate(timeout=120)
        out[k] = subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr)
    return out


ERRORS = {
    "scenario.bogus": ["simulate", "--config", DEFAULT, "--set", "scenario.bogus=1", "--json"],
    "missing.yaml": ["simulate", "--config", "missing.yaml"],
    "pursuer.strategy": ["simulate", "--config", DEFAULT, "--pursuer", "teleport"],
    "scenario.r_o": ["simulate", "--config", DEFAULT, "--set", "scenario.r_o=-1"],
    "scenario.u_c": ["simulate", "--config", DEFAULT, "--set", "scenario.u_c=fast"],
    "evader.settings.N": ["simulate", "--config", DEFAULT, "--set", "evader.settings.N=3"],
    "--snapshots": ["simulate", "--config", DEFAULT, "--snapshots", "1,x"],
    "scenario.uncertainty": ["rcs-field", "--config", DEFAULT, "--t", "10", "--out", "x",
                             "--set", "scenario.uncertainty=[rho_1,speed]"],
    "t:": ["rcs-field", "--config", DEFAULT, "--t", "-1", "--out", "x"],
    "--out": ["rcs-field", "--config", DEFAULT, "--t", "10", "--out", "rcs.png"],
    "--figure-episode": ["simulate", "--config", DEFAULT, "--episodes", "2", "--figure-episode", "2"],
}
SUBPROCESS_ERRORS = ("scenario.bogus",)  # the others run in-process via main() (same code path, faster)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("cli")
    jobs = {
        "default": ["simulate", "--config", DEFAULT, "--json", "--out", "run_default", "--snapshots", "0.4,1.0,1.6",
                    "--gif"],
        "seed_a": ["simulate", "--config", DISTRIBUTION, "--episodes", "4", "--seed", "3", "--json", "--no-figures",
                   "--out", "seed_a"],
        "rcs": ["rcs-field", "--config", DEFAULT, "--t", "10", "--out", "figs/rcs", "--compare", "--grid", "41",
                "--json"],
    }
    jobs.update({f"error:{k}": ERRORS[k] for k in SUBPROCESS_ERRORS})
    return cwd, _run_all(jobs, cwd)


def _ok(res: subprocess.CompletedProcess) -> None:
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr


def _reference_collision(cfg) -> tuple[int, float, float]:
    """Independent reference for Fig. DOC_colli with pure pursuit vs flee: both players move along the x_1-axis
    (the evader is dead ahead), so x_p^k = (k u_c dt, 0), x_e^k = x_e0 + (k v_c dt, 0); the referee stops at
    the first sample inside the TRUE obstacle x_w0 + rho t."""
    sc = cfg.scenario
    k = np.arange(0, int(sc.t_max / sc.dt) + 1)
    t = k * sc.dt
    x_p = np.stack([sc.u_c * t, 0 * t], -1)
    x_e = np.array(sc.x_e0) + np.stack([sc.v_c * t, 0 * t], -1)
    x_w = np.array(sc.x_w0) + t[:, None] * np.array(sc.rho.cartesian())
    d_p = np.linalg.norm(x_p - x_w, axis=-1) - sc.r_o
    k_end = int(np.argmax(d_p <= 0))
    assert d_p[k_end] <= 0 and np.linalg.norm(x_p[k_end] - x_e[k_end]) > sc.eps
    d_e = np.linalg.norm(x_e - x_w, axis=-1) - sc.r_o
    return k_end, float(d_p[: k_end + 1].min()), float(d_e[: k_end + 1].min())


LAYOUT = {"n", "games", "pursuer", "evader", "episodes", "summary", "figures", "config"}
"""simulate's JSON (stdout and outcome.json), the same for one episode and for N."""


def test_simulate_default_json_matches_physics(runs):
    cwd, res = runs
    r = res["default"]
    _ok(r)
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1, r.stdout  # exactly one JSON object on stdout
    doc = json.loads(lines[0])
    assert set(doc) == LAYOUT and doc["n"] == 1 and len(doc["episodes"]) == 1
    assert doc["games"] == "pure pursuit vs flee" and doc["figures"]["episode"] == 0
    out = doc["episodes"][0]
    assert set(out) == {"outcome", "t_end", "min_clearance_pursuer", "min_clearance_evader", "steps"}
    cfg = load_game_config(DEFAULT)
    k_end, clear_p, clear_e = _reference_collision(cfg)
    assert out["outcome"] == "pursuer_collision"
    assert out["steps"] == k_end
    assert out["t_end"] == pytest.approx(k_end * cfg.scenario.dt, abs=1e-9)
    assert out["min_clearance_pursuer"] == pytest.approx(clear_p, abs=1e-9) and clear_p < 0
    assert out["min_clearance_evader"] == pytest.approx(clear_e, abs=1e-9) and clear_e > 0
    # the pursuer's NOMINAL obstacle is still clear at the collision: the uncertainty caused it
    sc = cfg.scenario
    t = out["t_end"]
    x_w_nom = np.array(sc.x_w0) + t * np.array(sc.rho_bar.cartesian())
    assert np.linalg.norm(np.array([sc.u_c * t, 0.0]) - x_w_nom) > sc.r_o
    # same numbers as the library called in-process
    params = scenario_params(cfg.scenario, 1)
    assert summarize(simulate(params, PurePursuit(), Flee()))[0] == out


def test_run_directory_contents(runs):
    cwd, res = runs
    _ok(res["default"])
    run = cwd / "run_default"
    assert str(run) in res["default"].stderr or "run_default" in res["default"].stderr
    names = {p.name for p in run.iterdir()}
    assert {"config.yaml", "meta.json", "outcome.json", "episodes.csv", "episodes.json", "trajectory.pt",
            "snapshots.png", "episode.png"} <= names
    # config.yaml is the resolved config and loads back to the same thing
    cfg = load_game_config(DEFAULT)
    assert to_dict(load_game_config(run / "config.yaml")) == to_dict(cfg)
    meta = json.loads((run / "meta.json").read_text())
    assert meta["seed"] == 0 and meta["device"] == "cpu"
    assert meta["command"][1:3] == ["simulate", "--config"]
    for pkg in ("python", "torch", "torchrl", "tensordict", "gymnasium", "numpy", "learngame"):
        assert meta["versions"][pkg], pkg
    assert meta["start_time"] and meta["end_time"] and meta["end_time"] >= meta["start_time"]
    assert set(meta["figures"]) == {"snapshots.png", "episode.png", "episode.gif"}
    with Image.open(run / "episode.gif") as im:
        assert im.format == "GIF" and im.n_frames > 1
    outcome = json.loads((run / "outcome.json").read_text())
    assert outcome == json.loads(res["default"].stdout)  # --json prints exactly outcome.json
    assert outcome["config"] == to_dict(cfg)
    assert outcome["figures"] == {"episode": 0, "files": ["snapshots.png", "episode.png", "episode.gif"]}
    assert outcome["summary"]["counts"]["pursuer_collision"] == 1
    csv_lines = (run / "episodes.csv").read_text().splitlines()
    assert csv_lines[0].split(",") == ["outcome", "t_end", "min_clearance_pursuer", "min_clearance_evader", "steps"]
    assert csv_lines[1].startswith("pursuer_collision,1.6")
    for fig in ("snapshots.png", "episode.png"):
        data = (run / fig).read_bytes()
        assert data[:8] == PNG_MAGIC
        with Image.open(run / fig) as im:
            im.verify()
    traj = torch.load(run / "trajectory.pt", weights_only=True)
    steps = outcome["episodes"][0]["steps"]
    assert traj["trajectory"]["x_p"].shape == (1, steps + 1, 2)
    assert torch.equal(traj["params"]["rho"], torch.tensor([[0.0, -0.35]], dtype=torch.float64))
    td, params = load_trajectory(run / "trajectory.pt")
    assert td.batch_size == (1, steps + 1) and summarize(td) == outcome["episodes"]


def test_batch_same_seed_identical(runs, capsys):
    cwd, res = runs
    _ok(res["seed_a"])
    a = json.loads(res["seed_a"].stdout)
    assert set(a) == LAYOUT  # the same layout as one episode
    assert len(a["episodes"]) == 4 and sum(a["summary"]["counts"].values()) == 4 and a["n"] == 4
    assert a["summary"] == json.loads((cwd / "seed_a" / "outcome.json").read_text())["summary"]
    # every rate carries its 95% Wilson score interval (independent closed form, z = 1.959964)
    z = 1.959963984540054
    for name, r in a["summary"]["rates"].items():
        k, n = a["summary"]["counts"][name], 4
        assert r["k"] == k and r["rate"] == k / n
        p = k / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        assert r["ci95"] == pytest.approx([centre - half, centre + half], abs=1e-9), name
    # the episodes are the distribution's samples for that seed, played by the library in-process
    cfg = load_game_config(DISTRIBUTION, ["seed=3"])
    params = sample_params(cfg.distribution, cfg.scenario, 4, seed_everything(3))
    traj = torch.load(cwd / "seed_a" / "trajectory.pt", weights_only=True)
    for k in ("x_p0", "x_e0", "x_w0", "rho_bar", "rho", "Q"):
        assert torch.equal(traj["params"][k], params[k]), k
    assert summarize(simulate(params, PurePursuit(), Flee())) == a["episodes"]
    # a second run with the same seed (another process: this one) writes identical numbers
    assert main(["simulate", "--config", DISTRIBUTION, "--episodes", "4", "--seed", "3", "--json", "--no-figures",
                 "--out", str(cwd / "seed_b")]) == 0
    assert json.loads(capsys.readouterr().out) == a
    for name in ("outcome.json", "episodes.csv"):
        assert (cwd / "seed_b" / name).read_text() == (cwd / "seed_a" / name).read_text()


def test_simulate_continuous_referee(tmp_path, capsys):
    """``--mode continuous`` (in-process ``main``): the collision time is the exact first contact with the true
    obstacle inside the step, the root of |(t - 2, 0) - (0, 1.15 - 0.35 t)| = r_o (players on the x_1-axis)."""
    run = tmp_path / "run_continuous"
    assert main(["simulate", "--config", DEFAULT, "--mode", "continuous", "--json", "--no-figures",
                 "--out", str(run)]) == 0
    out = json.loads(capsys.readouterr().out)["episodes"][0]
    sc = load_game_config(DEFAULT).scenario
    # |x_p - x_w|^2 = r_o^2 with x_p = (u_c t, 0), x_w = x_w0 + rho t: quadratic a t^2 + b t + c = 0
    dv = np.array([sc.u_c, 0.0]) - np.array(sc.rho.cartesian())
    d0 = -np.array(sc.x_w0)
    roots = np.roots([dv @ dv, 2 * d0 @ dv, d0 @ d0 - sc.r_o**2])
    t_hit = float(min(r.real for r in roots if abs(r.imag) < 1e-12 and r.real >= 0))
    assert out["outcome"] == "pursuer_collision"
    assert out["t_end"] == pytest.approx(t_hit, abs=1e-9)
    assert 1.5 < out["t_end"] < 1.6  # between the samples at which the discrete referee sees it
    assert out["min_clearance_pursuer"] == pytest.approx(0.0, abs=1e-9)
    assert yaml.safe_load((run / "config.yaml").read_text())["scenario"]["event_mode"] == "continuous"


def test_rcs_field_command(runs):
    cwd, res = runs
    _ok(res["rcs"])
    out = json.loads(res["rcs"].stdout)
    run = cwd / "figs" / "rcs"  # a run directory like every other command's
    png = run / "rcs_field.png"
    assert Path(out["path"]) == Path("figs/rcs/rcs_field.png") and png.read_bytes()[:8] == PNG_MAGIC
    assert Path(out["run_dir"]) == Path("figs/rcs")
    assert {"config.yaml", "meta.json", "field.json", "rcs_field.png"} <= {p.name for p in run.iterdir()}
    field = json.loads((run / "field.json").read_text())
    assert field["max_norm"] == out["max_norm"] and json.loads((run / "meta.json").read_text())["status"] == "ok"
    assert out["models"] == [["rho_1", "rho_2"], ["rho_1"]]
    # Fig. RCS_norm: both fields peak at the same radius on the x_1-axis, so their maxima agree closely
    assert out["max_norm"][0] == pytest.approx(out["max_norm"][1], rel=0.05) and out["max_norm"][0] > 1


def _check_error(key: str, code: int, stdout: str, stderr: str) -> None:
    assert code == 2, (key, stderr)
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, (key, stderr)
    assert key in lines[0] and "Traceback" not in stderr, (key, stderr)
    assert lines[0].startswith("learngame "), lines[0]
    assert stdout == "", (key, stdout)


def test_errors_end_to_end(runs):
    cwd, res = runs
    for key in SUBPROCESS_ERRORS:
        r = res[f"error:{key}"]
        _check_error(key, r.returncode, r.stdout, r.stderr)
    assert not (cwd / "runs").exists()  # no half-written run directory after a user mistake


@pytest.mark.parametrize("key", [k for k in ERRORS if k not in SUBPROCESS_ERRORS])
def test_errors_in_process(key, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("LEARNGAME_DEBUG", raising=False)
    code = main(ERRORS[key])
    cap = capsys.readouterr()
    _check_error(key, code, cap.out, cap.err)
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_run_dir_and_seeding(tmp_path):
    g1, g2 = seed_everything(7), seed_everything(7)
    assert torch.equal(torch.rand(5, generator=g1), torch.rand(5, generator=g2))
    seed_everything(7)
    a = torch.rand(3), np.random.rand(3)
    seed_everything(7)
    b = torch.rand(3), np.random.rand(3)
    assert torch.equal(a[0], b[0]) and np.array_equal(a[1], b[1])

    cfg = load_game_config(DEFAULT)
    rows = [{"x": 1.5, "tag": "a"}, {"x": math.inf, "extra": [1, 2]}]
    with RunDir("unit", root=tmp_path / "runs", config=cfg, seed=7, device="cpu", argv=["prog"]) as rd:
        csv_path, json_path = rd.write_metrics(rows, "m")
        fig = rd.path("figs/a.png")
        assert fig.parent.is_dir() and fig.parent.parent == rd.root
    other = RunDir("unit", root=tmp_path / "runs")  # same second: a distinct folder
    assert other.root != rd.root and rd.root.parent == tmp_path / "runs" and rd.root.name.startswith("unit-")
    assert csv_path.read_text().splitlines() == ["x,tag,extra", "1.5,a,", "inf,,\"[1, 2]\""]
    assert json.loads(json_path.read_text()) == [{"x": 1.5, "tag": "a"}, {"x": "inf", "extra": [1, 2]}]
    assert yaml.safe_load((rd.root / "config.yaml").read_text()) == to_dict(cfg)
    meta = json.loads((rd.root / "meta.json").read_text())
    assert meta["command"] == ["prog"] and meta["seed"] == 7 and meta["status"] == "ok" and meta["end_time"]
    assert RunDir("x", out=tmp_path / "given").root == tmp_path / "given"


def test_help_and_config_errors_do_not_import_torch():
    """``learngame --help`` imports no command module and no torch; a config error answers before torch loads."""
    code = (
        "import sys, io, contextlib\n"
        "from learngame.cli import main\n"
        "buf = io.StringIO()\n"
        "with contextlib.redirect_stdout(buf):\n"
        "    try:\n"
        "        main(['--help'])\n"
        "    except SystemExit:\n"
        "        pass\n"
        "assert 'simulate' in buf.getvalue() and 'reproduce-paper' in buf.getvalue()\n"
        "mods = [m for m in sys.modules if m.startswith('learngame.commands.')]\n"
        "import learngame, gymnasium\n"
        "assert 'learngame/Pursuer-v0' in gymnasium.registry and callable(learngame.small_tensor_threads)\n"
        "print('help', 'torch' in sys.modules, sorted(mods))\n"
        f"rc = main(['simulate', '--config', {DEFAULT!r}, '--set', 'scenario.bogus=1'])\n"
        f"rc2 = main(['rcs-field', '--config', {DEFAULT!r}, '--t', '1', '--set', 'scenario.r_o=-1'])\n"
        "print('error', rc, rc2, 'torch' in sys.modules)\n"
    )
    env = {**os.environ}
    env.pop("LEARNGAME_DEBUG", None)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "help False []" in r.stdout, r.stdout
    assert "error 2 2 False" in r.stdout, r.stdout
    assert "scenario.bogus" in r.stderr and "scenario.r_o" in r.stderr


def test_simulate_help_imports_only_its_command(capsys):
    from learngame import cli

    parser = cli.build_parser("simulate")
    sub = next(a for a in parser._actions if isinstance(a, __import__("argparse")._SubParsersAction))
    assert "--figure-episode" in sub.choices["simulate"].format_help()
    assert "--compare" not in sub.choices["rcs-field"].format_help()  # not imported, so no arguments
    assert cli._command_in(["--threads", "2", "simulate", "--json"]) == "simulate"
    assert cli._command_in(["--help"]) is None


TINY = str(CONFIGS / "distill" / "tiny.yaml")
TINY_FAST = ["--set", "dagger.rounds=0", "--set", "bc_episodes=6", "--set", "eval.episodes=0", "--set", "epochs=1",
             "--set", "plots=false", "--set", "save_dataset=false"]


def test_distill_progress_reaches_the_evaluate_path(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["distill", "--config", TINY, "--out", str(out), "--no-progress", *TINY_FAST]) == 0
    ckpt = out / "checkpoints" / "policy.pt"
    capsys.readouterr()
    assert main(["distill", "--config", TINY, "--evaluate", f"bc={ckpt}", "--episodes", "3", "--progress"]) == 0
    cap = capsys.readouterr()
    assert "evaluate:" in cap.err, cap.err  # the harness's bar (the expert and the checkpoint in one batch)
    assert "| bc |" in cap.out
    assert main(["distill", "--config", TINY, "--evaluate", f"bc={ckpt}", "--episodes", "3", "--no-progress"]) == 0
    assert "evaluate:" not in capsys.readouterr().err


def test_failed_distill_leaves_no_run_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("LEARNGAME_DEBUG", raising=False)
    assert main(["distill", "--config", TINY, "--set", "dataset=missing", *TINY_FAST]) == 2
    assert "dataset" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # neither runs/<name>-<stamp> nor runs/
    assert main(["distill", "--config", TINY, "--out", "given/run", "--set", "dataset=missing", *TINY_FAST]) == 2
    assert list(tmp_path.iterdir()) == []


def test_readme_set_example_runs(tmp_path, capsys):
    """The README's override example (a paper config: its RHC players take settings such as N)."""
    from learngame.infra.config import ConfigError

    cfg = load_game_config(CONFIGS / "paper" / "Desensi_NoDecept_1.yaml", ["scenario.Q=0.5", "pursuer.settings.N=5"])
    assert cfg.scenario.Q == 0.5 and cfg.pursuer.settings["N"] == 5
    readme = (CONFIGS.parent / "README.md").read_text()
    assert "--set scenario.Q=0.5 --set pursuer.settings.N=5" in readme
    with pytest.raises(ConfigError):  # pure pursuit (configs/default.yaml) takes no settings
        from learngame.strategies.registry import make_strategy

        d = load_game_config(DEFAULT, ["pursuer.settings.N=5"])
        make_strategy("pursuer", d.pursuer.strategy, d.pursuer.settings, d.scenario)
