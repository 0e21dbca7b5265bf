"""``learngame distill --resume``: a run interrupted at any point continues from its last completed epoch and
ends with the same metric files and weights as an uninterrupted run (injected interruptions and a real
``kill -9`` of the CLI)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from learngame.infra.config import ConfigError
from learngame.jobs.distill import distill, load_distill_config
from learngame.policies.checkpoint import load_policy
from learngame.training.bookkeeping import TrainingRun
from learngame.training.losses import BCLoss

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs" / "distill" / "tiny.yaml"
FAST = ["bc_episodes=16", "dagger.episodes=8", "dagger.rounds=1", "eval.episodes=6", "epochs=5", "dagger.epochs=4",
        "plots=false", "patience=50"]
FILES = ("metrics.csv", "rounds.csv")


class Interrupt(BaseException):
    """Stands in for a kill: not an Exception, so nothing on the way catches it."""


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("resume") / "ref"
    distill(load_distill_config(TINY, FAST), out=out)
    return out


def _same_run(a: Path, b: Path) -> None:
    for name in FILES:
        assert (a / name).read_text() == (b / name).read_text(), name
    for ck in ("policy_bc.pt", "policy.pt"):
        sa = load_policy(a / "checkpoints" / ck).net.state_dict()
        sb = load_policy(b / "checkpoints" / ck).net.state_dict()
        assert all(torch.equal(sa[k], sb[k]) for k in sa), ck


@pytest.mark.parametrize("where, count", [("save_state", 6), ("save_state", 9), ("loss", 7)])
def test_interrupted_run_resumes_to_identical_results(reference_run, tmp_path, monkeypatch, where, count):
    """Interrupt right after the n-th state write, or in the middle of an epoch (work since the last write is
    lost and redone); resuming gives the uninterrupted run's files and weights."""
    out = tmp_path / "run"
    calls = {"n": 0}
    if where == "save_state":
        original = TrainingRun.save_state

        def hooked(self, state, name="state.pt"):
            path = original(self, state, name)
            if name == "state.pt":
                calls["n"] += 1
                if calls["n"] == count:
                    raise Interrupt
            return path

        monkeypatch.setattr(TrainingRun, "save_state", hooked)
    else:
        original = BCLoss.forward

        def hooked(self, td):
            calls["n"] += 1
            if calls["n"] == count:
                raise Interrupt
            return original(self, td)

        monkeypatch.setattr(BCLoss, "forward", hooked)
    with pytest.raises(Interrupt):
        distill(load_distill_config(TINY, FAST), out=out)
    monkeypatch.undo()
    assert not (out / "checkpoints" / "policy.pt").exists()
    distill(load_distill_config(TINY, FAST), out=out, resume=True)
    _same_run(reference_run, out)
    assert not list((out / "resume").glob(".*.tmp"))  # atomic writes leave no temporary files


def test_resume_refuses_another_config(reference_run, tmp_path):
    with pytest.raises(ConfigError, match="^--resume: epochs"):
        distill(load_distill_config(TINY, FAST + ["epochs=6"]), out=reference_run, resume=True)
    with pytest.raises(ConfigError, match="^--resume: needs --out"):
        distill(load_distill_config(TINY, FAST), resume=True)
    with pytest.raises(ConfigError, match="is not a run directory"):
        distill(load_distill_config(TINY, FAST), out=tmp_path / "empty", resume=True)


def test_resume_of_a_finished_run_changes_nothing(reference_run, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(reference_run, out)
    summary = distill(load_distill_config(TINY, FAST), out=out, resume=True)
    _same_run(reference_run, out)
    assert summary["checkpoints"]["final"].endswith("policy.pt")


def test_kill_9_then_resume_through_the_cli(reference_run, tmp_path):
    """A real SIGKILL of ``learngame distill`` while it trains, then ``--resume`` in a new process."""
    out = tmp_path / "killed"
    args = [sys.executable, "-m", "learngame.cli", "distill", "--config", str(TINY), "--out", str(out)]
    for o in FAST:
        args += ["--set", o]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen(args, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    state = out / "resume" / "state.pt"
    deadline = time.time() + 120
    while not state.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the run finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "checkpoints" / "policy.pt").exists()
    done = subprocess.run(args + ["--resume"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "resuming" in done.stderr
    _same_run(reference_run, out)
