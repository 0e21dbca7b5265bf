"""``--backend ray``: the same datasets, relabelled samples and evaluation numbers as ``--backend local``;
a killed worker's chunk is retried; a killed driver is resumed; complete chunks are never recomputed.

One local Ray instance with 2 CPUs is shared by the module (starting Ray costs seconds). Without Ray the
Ray tests are skipped with a reason; the "Ray missing" message is tested either way.
"""

from __future__ import annotations

import json
import math
import operator
import os
import signal
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import pytest
import torch

import learngame.jobs.generate as gen_mod
from learngame.cli import main as cli_main
from learngame.data.records import load_dataset, load_episodes
from learngame.infra.scale import Backend, ChunkFailedError, run_chunks
from learngame.jobs.generate import generate

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from tests.fixtures.cheap_generate import CHEAP, CONFIG, assert_same, cheap_config  # noqa: E402

pytestmark = pytest.mark.xdist_group("ray")  # one worker runs them all: one local Ray cluster, not one per worker

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def ray_backend():
    ray = pytest.importorskip("ray", reason='Ray is not installed (pip install -e ".[ray]"): Ray backend untested')
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    yield Backend("ray", max_retries=2)
    if started:
        ray.shutdown()


def _files(root: Path) -> dict[int, dict]:
    """Each chunk's file list with sizes and SHA-256 (its meta.json): equal dicts = the same bytes."""
    return {i: json.loads((gen_mod.chunk_dir(root, i) / "meta.json").read_text())["files"]
            for i in gen_mod.completed_chunks(root)}


def _assert_same_dataset(a: Path, b: Path) -> None:
    assert_same(load_dataset(a, require_complete=True), load_dataset(b, require_complete=True))
    assert_same(load_episodes(a, require_complete=True), load_episodes(b, require_complete=True))
    assert _files(a) == _files(b)  # bit for bit, every file of every chunk


@pytest.fixture(scope="module")
def local_dataset(tmp_path_factory):
    return generate(cheap_config(tmp_path_factory.mktemp("local") / "ds"))


def test_ray_backend_writes_the_local_dataset_bit_for_bit(ray_backend, local_dataset, tmp_path):
    out = generate(cheap_config(tmp_path / "ray"), backend=ray_backend)
    _assert_same_dataset(out, local_dataset)
    assert json.loads((out / "summary.json").read_text())["complete"]
    # the comparison can fail: another seed gives another dataset
    other = generate(cheap_config(tmp_path / "seed1", "seed=1"), backend=ray_backend)
    assert _files(other) != _files(local_dataset)


def test_killed_worker_is_retried_and_the_dataset_is_complete_and_identical(ray_backend, local_dataset, tmp_path,
                                                                           monkeypatch):
    out = tmp_path / "ray"
    fault = {"label": f"chunk 1 of {out}", "dir": str(tmp_path), "times": 1}
    monkeypatch.setenv("LEARNGAME_RAY_FAULT", json.dumps(fault))
    generate(cheap_config(out), backend=ray_backend)
    assert (tmp_path / f"attempts_chunk_1_of_{str(out).replace('/', '_')}").read_text() == "xx"  # died, then ran
    _assert_same_dataset(out, local_dataset)
    assert not any(p.name.startswith(gen_mod.TMP_PREFIX) for p in (out / "chunks").iterdir())


def test_a_chunk_whose_worker_always_dies_is_named_then_resume_completes_without_recompute(
        ray_backend, local_dataset, tmp_path, monkeypatch):
    out = tmp_path / "ray"
    fault = {"label": f"chunk 2 of {out}", "dir": str(tmp_path), "times": 99}
    monkeypatch.setenv("LEARNGAME_RAY_FAULT", json.dumps(fault))
    with pytest.raises(ChunkFailedError, match=r"chunk 2 of .*died on all 2 attempts.*--resume \[2 of 3 chunks"):
        generate(cheap_config(out), backend=Backend("ray", max_retries=1))
    assert gen_mod.completed_chunks(out) == [0, 1]  # the others ran to the end (not cancelled) and were kept
    before = {i: (gen_mod.chunk_dir(out, i) / "meta.json").stat().st_mtime_ns for i in (0, 1)}
    monkeypatch.delenv("LEARNGAME_RAY_FAULT")
    generate(cheap_config(out), resume=True, backend=ray_backend)
    after = {i: (gen_mod.chunk_dir(out, i) / "meta.json").stat().st_mtime_ns for i in (0, 1)}
    assert after == before  # complete chunks were not recomputed
    _assert_same_dataset(out, local_dataset)


def test_driver_killed_mid_run_then_resume_gives_the_same_dataset(ray_backend, tmp_path):
    import ray

    extra = ["episodes=12", "batch_size=2"]  # 6 chunks
    local = generate(cheap_config(tmp_path / "local", *extra))
    out = tmp_path / "ray"
    # chunk 4's worker hangs (then dies): the driver waits on it while the other chunks complete; kill it then
    fault = {"label": f"chunk 4 of {out}", "dir": str(tmp_path), "times": 1, "hang": 20}
    env = dict(os.environ, LEARNGAME_RAY_FAULT=json.dumps(fault), OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "learngame.cli", "generate", "--config", str(CONFIG), "--out", str(out),
           "--backend", "ray", "--ray-address", ray.get_runtime_context().gcs_address, "--no-progress"]
    cmd += [a for s in CHEAP + extra for a in ("--set", s)]
    proc = subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 240  # generous: under pytest-xdist the other worker shares the cores
        while len(gen_mod.completed_chunks(out)) < 5 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()[1].decode()[-2000:]
        assert gen_mod.completed_chunks(out) == [0, 1, 2, 3, 5]
        os.kill(proc.pid, signal.SIGKILL)  # the driver dies; its lock (flock) dies with it
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()
    before = {i: (gen_mod.chunk_dir(out, i) / "meta.json").stat().st_mtime_ns for i in (0, 1, 2, 3, 5)}
    generate(cheap_config(out, *extra), resume=True, backend=ray_backend)
    assert {i: (gen_mod.chunk_dir(out, i) / "meta.json").stat().st_mtime_ns for i in before} == before
    _assert_same_dataset(out, local)


def test_run_chunks_keeps_order_and_names_a_failing_chunk(ray_backend):
    # functions the workers can import (this test module is not on their path)
    seen = []
    assert run_chunks(math.factorial, [4, 1, 3], ray_backend, on_result=lambda i, r: seen.append(i)) == [24, 1, 6]
    assert sorted(seen) == [1, 3, 4]
    with pytest.raises(ChunkFailedError, match=r"chunk 0 failed in its Ray worker: ZeroDivisionError"):
        run_chunks(partial(operator.truediv, 1), [2, 0], ray_backend, label=lambda i: f"chunk {i}")
    with pytest.raises(ValueError, match="math domain error"):  # the library's one-line errors pass through
        run_chunks(math.sqrt, [1, -1], ray_backend)


def test_a_failing_chunk_lets_the_chunks_in_flight_finish(ray_backend):
    # chunk -1 fails at once (negative sleep); chunk 2.0 is still running then: it must finish, not be cancelled
    seen = []
    t0 = time.monotonic()
    with pytest.raises(ValueError, match="non-negative"):
        run_chunks(time.sleep, [-1.0, 2.0], ray_backend, on_result=lambda i, r: seen.append(i))
    assert seen == [2.0] and time.monotonic() - t0 >= 2.0


def test_distill_relabelling_on_ray_equals_local(ray_backend):
    from learngame.jobs.distill import load_distill_config
    from learngame.policies.features import policy_input_dim
    from learngame.policies.mlp import HeadingPolicy, PolicyStrategy
    from learngame.training.dagger import collect

    cfg = load_distill_config(ROOT / "configs" / "distill" / "tiny.yaml", ["rollout_batch=4", "progress=false"])
    torch.manual_seed(3)
    net = HeadingPolicy(policy_input_dim(cfg.player, cfg.policy.features, cfg.policy.memory), cfg.policy).eval()
    learner = PolicyStrategy(net, cfg.player)
    runs = {}
    for name, backend in (("local", None), ("ray", ray_backend)):
        gen = torch.Generator().manual_seed(5)
        runs[name] = collect(cfg, 10, gen, learner, 0.5, backend)  # 3 batches, half the steps the learner's
        runs[name + "_next"] = torch.rand(3, generator=gen)  # the driver's stream moves on the same way
    assert_same(runs["local"][0], runs["ray"][0])
    assert runs["local"][1] == runs["ray"][1]
    assert torch.equal(runs["local_next"], runs["ray_next"])
    assert int(runs["ray"][0]["row"].max()) == 9  # every episode, rows numbered across batches


def test_evaluate_on_ray_equals_local(ray_backend, monkeypatch):
    import learngame.evaluation.suite as suite_mod
    from learngame.evaluation import evaluate, load_suite

    # price flee like a planner, so the pairings split into several groups (= several Ray tasks); planned
    # in the driver, so the workers need not see this
    monkeypatch.setitem(suite_mod.COST, ("evader", "flee"), 0.5)
    n_groups = []
    real_plan = suite_mod.plan_groups
    monkeypatch.setattr(suite_mod, "plan_groups", lambda *a: n_groups.append(len(g := real_plan(*a))) or g)
    suite = load_suite("quick", ["scenarios.sampled=2", "monte_carlo.K=1", "latency.decisions=0"])
    kw = {"pursuers": ["pure_pursuit", "ckpt=checkpoint:checkpoints/pursuer_risk_dagger.pt"],
          "evaders": ["flee", "checkpoint:checkpoints/evader_eo_dagger.pt"]}
    a = evaluate(suite, **kw)
    b = evaluate(suite, **kw, backend=ray_backend)
    assert n_groups == [2, 2]
    assert_same(a.episodes, b.episodes)
    assert [m["capture_rate"] for m in a.metrics] == [m["capture_rate"] for m in b.metrics]


def test_backend_ray_without_ray_installed_fails_with_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    monkeypatch.delitem(sys.modules, "learngame.infra.scale.ray_backend", raising=False)
    for argv in (["generate", "--config", str(CONFIG), "--out", str(tmp_path / "d"), *sum((["--set", s] for s in CHEAP), [])],
                 ["distill", "--config", str(ROOT / "configs" / "distill" / "tiny.yaml"), "--out", str(tmp_path / "r")],
                 ["evaluate", "--quick", "--out", str(tmp_path / "e")]):
        assert cli_main([*argv, "--backend", "ray"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and 'pip install -e ".[ray]"' in err, err
    assert not (tmp_path / "d").exists() and not (tmp_path / "r").exists()  # nothing started
    assert cli_main(["generate", "--config", str(CONFIG), "--ray-num-cpus", "2", "--out", str(tmp_path / "d")]) == 2
    assert "only with --backend ray" in capsys.readouterr().err


def _threads(_: int) -> tuple[int, int]:
    import numba

    return torch.get_num_threads(), numba.get_num_threads()


def test_each_task_runs_with_the_threads_of_its_cpus(ray_backend):
    import ray

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import this test module
    try:
        assert run_chunks(_threads, [0, 1], ray_backend) == [(1, 1), (1, 1)]
        assert run_chunks(_threads, [0], Backend("ray", cpus_per_task=2)) == [(2, 2)]  # reused workers follow too
    finally:
        ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
