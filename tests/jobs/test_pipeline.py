"""``learngame pipeline``: the tiny chain end to end through the CLI, bit-identical on a rerun (also one killed
inside a distillation and resumed), finished stages skipped by ``--resume``, and one-line config errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from learngame.cli import main
from learngame.policies.checkpoint import load_policy, read_header
from learngame.training.bookkeeping import TrainingRun

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs" / "pipeline" / "tiny.yaml"
STAGES = ("data", "pursuer", "pursuer_refit", "evader", "finetune_pursuer", "evaluate")
PUBLISHED = ("pursuer_risk_bc.pt", "pursuer_risk_dagger.pt", "pursuer_risk_finetuned.pt", "evader_eo_dagger.pt")
JOB_ENTRIES = (("learngame.jobs.generate", "generate"), ("learngame.jobs.distill", "distill"),
               ("learngame.jobs.finetune", "finetune"), ("learngame.evaluation", "evaluate"))


class Interrupt(BaseException):
    """Stands in for a kill: not an Exception, so nothing on the way catches it."""


def _pipeline(out: Path, *extra: str) -> int:
    return main(["pipeline", "--config", str(TINY), "--out", str(out), "--no-progress", *extra])


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("pipeline") / "ref"
    assert _pipeline(out) == 0
    return out


def _forbid_jobs(monkeypatch) -> None:
    import importlib

    for module, name in JOB_ENTRIES:
        def called(*a, _n=name, **k):
            raise AssertionError(f"{_n} ran, but its stage was done")

        monkeypatch.setattr(importlib.import_module(module), name, called)


def test_tiny_pipeline_makes_every_output(reference):
    rec = json.loads((reference / "pipeline.json").read_text())
    assert rec["complete"] and list(rec["stages"]) == list(STAGES)
    for name in STAGES:
        m = rec["stages"][name]
        assert m["wall_s"] > 0 and m["cpu_s"] > 0 and m["attempts"][0]["completed"]
        assert (reference / "stages" / f"{name}.json").is_file()
        for o in m["outputs"].values():
            assert Path(o["path"]).exists() and len(o["sha256"]) == 64
    assert rec["total"]["wall_s"] == pytest.approx(sum(rec["stages"][n]["wall_s"] for n in STAGES), abs=0.01)
    assert (reference / "data" / "manifest.json").is_file() and (reference / "pursuer" / "dataset.pt").is_file()
    assert sorted(rec["checkpoints"]) == sorted(PUBLISHED)
    for name in PUBLISHED:
        path = reference / "checkpoints" / name
        header = read_header(path)  # the loader's schema and tensor-hash checks
        load_policy(path, player=header["player"])
    refit = read_header(reference / "checkpoints" / "pursuer_risk_dagger.pt")
    assert refit["train_config"]["dataset"] == str((reference / "pursuer" / "dataset.pt").resolve())
    ft = read_header(reference / "checkpoints" / "pursuer_risk_finetuned.pt")
    assert ft["train_config"]["pursuer"]["strategy"].endswith("pursuer_refit/checkpoints/policy.pt")
    # the evaluation played the pipeline's own files, never the repository's checkpoints/
    played = (reference / "evaluate" / "config.yaml").read_text()
    assert str((reference / "checkpoints").resolve()) in played and str(ROOT / "checkpoints") not in played
    assert rec["stages"]["evaluate"]["headline"] and (reference / "evaluation.md").is_file()
    meta = json.loads((reference / "meta.json").read_text())
    assert meta["kind"] == "pipeline" and meta["versions"]["torch"] and (reference / "config.yaml").is_file()
    assert json.loads((reference / "pursuer" / "meta.json").read_text())["kind"] == "distill"


def test_killed_inside_a_stage_resumes_to_identical_checkpoints(reference, tmp_path, monkeypatch):
    """Same seed, same tensors: a second run, killed in the first distillation and resumed with ``--resume``,
    ends with the reference run's checkpoints bit for bit; the finished stage before it is not run again."""
    out = tmp_path / "again"
    calls = {"n": 0}
    real = TrainingRun.save_state

    def dying(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 4:
            raise Interrupt
        return real(self, *a, **k)

    monkeypatch.setattr(TrainingRun, "save_state", dying)
    with pytest.raises(Interrupt):
        _pipeline(out)
    monkeypatch.setattr(TrainingRun, "save_state", real)
    marker = out / "stages" / "data.json"
    assert marker.is_file() and not (out / "stages" / "pursuer.json").exists()
    assert (out / "pursuer" / "resume" / "state.pt").is_file()
    before = marker.stat().st_mtime_ns
    import learngame.jobs.generate as gen

    monkeypatch.setattr(gen, "generate", lambda *a, **k: pytest.fail("the finished generate stage ran again"))
    assert _pipeline(out, "--resume") == 0
    assert marker.stat().st_mtime_ns == before
    rec = json.loads((out / "pipeline.json").read_text())
    assert rec["complete"] and len(rec["stages"]["pursuer"]["attempts"]) == 2
    for name in PUBLISHED:
        a = load_policy(reference / "checkpoints" / name).net.state_dict()
        b = load_policy(out / "checkpoints" / name).net.state_dict()
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), name


def test_resume_of_a_finished_pipeline_runs_nothing(reference, tmp_path, monkeypatch):
    import shutil

    out = tmp_path / "done"
    shutil.copytree(reference, out)  # a moved run folder: its stages are found by the plan
    marks = {p.name: p.stat().st_mtime_ns for p in (out / "stages").iterdir()}
    _forbid_jobs(monkeypatch)
    assert _pipeline(out, "--resume") == 0
    assert {p.name: p.stat().st_mtime_ns for p in (out / "stages").iterdir()} == marks


def test_doc_writes_the_model_card_from_the_run(reference, tmp_path, monkeypatch, capsys):
    """``--doc`` on a finished run (``--resume``: nothing runs) rewrites only the card's marked blocks, with the
    numbers of the published files' headers and of pipeline.json; the evaluation report and claims table are
    copied; a page without any of the markers is refused before anything is written."""
    import shutil

    out = tmp_path / "card"
    shutil.copytree(reference, out)
    _forbid_jobs(monkeypatch)
    page = tmp_path / "README.md"
    page.write_text("# Checkpoints\nhand-written\n" + "".join(
        f"<!-- BEGIN pipeline: {t} -->\nold\n<!-- END pipeline: {t} -->\nkept {t}\n"
        for t in ("distillation", "chatter", "finetune", "stages")))
    assert _pipeline(out, "--resume", "--doc", str(page)) == 0
    text = page.read_text()
    assert "hand-written" in text and "kept stages" in text and "\nold\n" not in text
    h = read_header(out / "checkpoints" / "pursuer_risk_dagger.pt")
    m, d = h["metrics"], h["dataset"]
    assert (f"| `pursuer_risk_dagger.pt` | pursuer (`{d['expert']['strategy']}` / `{d['opponent']['strategy']}`) | "
            "refit from scratch" in text
            and f"{m['outcome_agreement']:.3f} [{m['outcome_agreement_lo']:.3f}, {m['outcome_agreement_hi']:.3f}]" in text)
    ft = read_header(out / "checkpoints" / "pursuer_risk_finetuned.pt")["dataset"]
    assert f"| {ft['iterations_run']} ({ft['best_iteration']}) |" in text
    rec = json.loads((out / "pipeline.json").read_text())
    assert f"| {rec['stages']['data']['cpu_s']:.0f} |" in text
    # the chatter row of the tiny data, against a direct count (numpy, by episode)
    import numpy as np

    from learngame.data.records import load_dataset

    steps = load_dataset(out / "data")
    a, ep = steps["pursuer", "action"].numpy(), steps["episode"].numpy()
    ang = np.degrees(np.arccos(np.clip((a[1:] * a[:-1]).sum(1) / np.linalg.norm(a[1:], axis=1)
                                       / np.linalg.norm(a[:-1], axis=1), -1, 1)))
    same = ep[1:] == ep[:-1]
    mean_turn = ang[same].mean()
    assert f"| `data` | pursuer `pure_pursuit` | 16 | {len(ep)} | {mean_turn:.1f} |" in text
    # the evaluation report (its figures beside the page) and the claims table are the run's too
    docs = tmp_path / "docs"
    docs.mkdir()
    report = docs / "evaluation.md"
    report.write_text("intro\n<!-- BEGIN evaluate: report -->\nold\n<!-- END evaluate: report -->\nafter\n")
    (out / "figures" / "evaluation").mkdir(parents=True, exist_ok=True)  # the tiny suite draws none
    (out / "figures" / "evaluation" / "rates.png").write_bytes(b"png")
    (docs / "figures" / "evaluation").mkdir(parents=True)
    (docs / "figures" / "evaluation" / "stale.png").write_bytes(b"old")
    assert _pipeline(out, "--resume", "--doc", str(report), "--claims", str(docs / "claims.md")) == 0
    run_page = (out / "evaluation.md").read_text()
    assert report.read_text() == "intro\n" + run_page.rstrip("\n") + "\nafter\n"
    assert (docs / "claims.md").read_bytes() == (out / "claims.md").read_bytes()
    assert sorted(p.name for p in (docs / "figures" / "evaluation").iterdir()) == ["rates.png"]
    bare = tmp_path / "bare.md"
    bare.write_text("no markers\n")
    assert _pipeline(out, "--resume", "--doc", str(bare)) == 2
    assert "holds none of the run's blocks" in capsys.readouterr().err and bare.read_text() == "no markers\n"


def test_resume_refuses_changed_outputs_and_another_config(reference, tmp_path, capsys):
    import shutil

    out = tmp_path / "changed"
    shutil.copytree(reference, out)
    assert _pipeline(out, "--resume", "--set", "seed=1") == 2
    assert "seed" in capsys.readouterr().err
    (out / "pursuer" / "checkpoints" / "policy.pt").write_bytes(b"not a checkpoint")
    assert _pipeline(out, "--resume") == 2
    assert "stage pursuer: its outputs changed" in capsys.readouterr().err


@pytest.mark.parametrize("override, named", [
    ("bogus=1", "bogus: unknown key"),
    ("stages.pursuer.overides=[epochs=2]", "stages.pursuer.overides: unknown key"),
    ("stages.pursuer.overrides=[epochz=2]", "epochz: unknown key"),
    ("stages.pursuer.job=train", "stages.pursuer.job"),
    ("stages.pursuer.dataset=evaluate", "stages.pursuer.dataset"),
    ("checkpoints.bad=data", "checkpoints.bad"),
])
def test_a_bad_key_fails_with_one_line_naming_it(override, named, tmp_path, capsys):
    assert _pipeline(tmp_path / "never", "--set", override, "--dry-run") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and named in err, err
    assert not (tmp_path / "never").exists()


def test_stages_subset_needs_its_inputs(tmp_path, capsys):
    assert _pipeline(tmp_path / "sub", "--stages", "pursuer") == 2
    assert "reads stage data" in capsys.readouterr().err
    assert _pipeline(tmp_path / "sub", "--stages", "nope") == 2
    assert "unknown stage 'nope'" in capsys.readouterr().err


def test_evaluation_plays_only_the_pipelines_checkpoints(tmp_path, capsys):
    bad = "stages.evaluate.config=configs/eval/quick.yaml"  # names checkpoints the tiny chain does not make
    assert _pipeline(tmp_path / "ev", "--set", bad, "--dry-run") == 2
    err = capsys.readouterr().err
    assert "which no stage of this pipeline publishes" in err


@pytest.mark.parametrize("path", sorted((ROOT / "configs" / "pipeline").glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_pipeline_configs_resolve(path, tmp_path, capsys):
    assert main(["pipeline", "--config", str(path), "--out", str(tmp_path / "x"), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "learngame generate" in text and "learngame evaluate" in text and not (tmp_path / "x").exists()


def test_entry_script_is_the_pipeline_cli(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, str(ROOT / "trainers" / "pipeline.py"), "--config", str(TINY),
                          "--set", "bogus_key=1"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "bogus_key" in res.stderr, res.stderr[-2000:]


def test_ctrl_c_line_names_the_pipeline_folder(tmp_path):
    import argparse

    from learngame.cli import interrupted_line

    done = [(tmp_path / "out" / "pursuer", "marked"), (tmp_path / "out", "marked")]  # newest first
    line = interrupted_line(argparse.Namespace(command="pipeline"), done)
    assert line == f"interrupted; --resume continues ({tmp_path / 'out'})"
