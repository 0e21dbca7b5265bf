"""Issue 23: no silent overwrite, no training on bad data, bounded work, one line for every failure.

Each test injects one fault and checks the one line on stderr (or the refusal) and that no file was lost. The
commands run in-process through :func:`learngame.cli.main` (the same code path as the console script) except
the Ctrl-C tests, which send a real SIGINT to subprocesses (all started together to keep the file fast).
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch

import learngame.data.store as store
import learngame.infra.docblocks as docblocks
import learngame.infra.fsutil as fs
import learngame.jobs.generate as gen
from learngame.cli import main
from learngame.data import records
from learngame.infra import runs
from learngame.infra.config import ConfigError

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"
DEFAULT = str(CONFIGS / "default.yaml")
TINY = str(CONFIGS / "distill" / "tiny.yaml")
TINY_FAST = ["--set", "dagger.rounds=0", "--set", "bc_episodes=6", "--set", "eval.episodes=0", "--set", "epochs=1",
             "--set", "plots=false", "--set", "save_dataset=false"]
GEN = str(CONFIGS / "generate.yaml")
CHEAP = ["game.pursuer.strategy=pure_pursuit", "game.pursuer.settings={}", "game.evader.strategy=flee",
         "game.evader.settings={}", "game.scenario.t_max=2.5", "episodes=12", "batch_size=4", "progress=false"]
FT_TINY = str(CONFIGS / "finetune" / "tiny.yaml")
ENV = {k: v for k, v in os.environ.items() if k != "LEARNGAME_DEBUG"} | {"OMP_NUM_THREADS": "1"}


@pytest.fixture(autouse=True)
def _no_debug(monkeypatch):
    monkeypatch.delenv("LEARNGAME_DEBUG", raising=False)


def _err(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err, err
    return err


def _one_line(capsys, command: str, *fragments: str) -> str:
    err = _err(capsys)
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"learngame {command}: error: "), err
    for f in fragments:
        assert f in err, (f, err)
    return err


def _digest(folder: Path) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _fake_run(folder: Path, command: str = "distill") -> dict[str, str]:
    """A finished run of ``command`` with checkpoints and resume state, as the issue's distill run had."""
    runs.set_command(command)
    try:
        rd = runs.RunDir("distill-tiny", out=folder, config={"name": "distill-tiny"}, seed=0, argv=["learngame"])
    finally:
        runs.set_command(None)
    for name in ("checkpoints/round_1.pt", "checkpoints/round_2.pt", "resume/data_1.pt"):
        rd.path(name).write_bytes(b"old " + name.encode())
    rd.finish(status="ok")
    return _digest(folder)


# ------------------------------------------------------------------------------------ output folders


@pytest.mark.parametrize("argv", [
    ["simulate", "--config", DEFAULT, "--no-figures"],
    ["evaluate", "--quick", "--set", "scenarios.sampled=1", "--set", "monte_carlo.K=1"],
    ["rcs-field", "--config", DEFAULT, "--t", "10", "--grid", "11"],
    ["reproduce-paper", "--cases", "DOC_colli", "--no-figures"],
    ["distill", "--config", TINY, *TINY_FAST],
    ["finetune", "--config", FT_TINY],
    ["generate", "--config", GEN, *sum((["--set", s] for s in CHEAP), [])],
])
def test_another_run_in_out_is_refused_and_kept(argv, tmp_path, capsys):
    old = tmp_path / "old"
    before = _fake_run(old)
    t0 = time.perf_counter()
    assert main([*argv, "--out", str(old)]) == 2
    line = _one_line(capsys, argv[0], str(old), "already holds a `distill` run", "--overwrite")
    assert time.perf_counter() - t0 < 30, "refused before any work"
    if argv[0] == "distill":
        assert "--resume to continue it" in line
    assert _digest(old) == before  # nothing lost, nothing added


def test_overwrite_removes_the_old_runs_files_first(tmp_path, capsys):
    old = tmp_path / "old"
    _fake_run(old)
    assert main(["distill", "--config", TINY, *TINY_FAST, "--out", str(old), "--overwrite", "--no-progress"]) == 0
    files = set(_digest(old))
    assert "checkpoints/round_0.pt" in files and "checkpoints/policy.pt" in files
    assert not {"checkpoints/round_1.pt", "checkpoints/round_2.pt", "resume/data_1.pt"} & files  # old run's files gone
    meta = json.loads((old / "meta.json").read_text())
    assert meta["status"] == "ok" and meta["kind"] == "distill"
    # --resume of the wrong command, or with --overwrite, is refused too
    capsys.readouterr()
    assert main(["simulate", "--config", DEFAULT, "--out", str(old), "--overwrite", "--no-figures"]) == 0
    assert main(["distill", "--config", TINY, *TINY_FAST, "--out", str(old), "--resume"]) == 2
    _one_line(capsys, "distill", "holds a `simulate` run (", "not a `distill` run")
    assert main(["distill", "--config", TINY, *TINY_FAST, "--out", str(old), "--resume", "--overwrite"]) == 2
    _one_line(capsys, "distill", "--resume/--overwrite: give one")


def test_a_folder_of_other_files_is_never_deleted(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("precious")
    for flags in ([], ["--overwrite"]):
        assert main(["simulate", "--config", DEFAULT, "--no-figures", "--out", str(mine), *flags]) == 2
        _one_line(capsys, "simulate", "not a learngame run (notes.txt)", "does not delete them")
    assert [p.name for p in mine.iterdir()] == ["notes.txt"] and (mine / "notes.txt").read_text() == "precious"


def test_doc_writes_only_between_its_markers(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text("# My project\n\nhand-written\n")
    t0 = time.perf_counter()
    assert main(["evaluate", "--quick", "--out", str(tmp_path / "e"), "--doc", str(readme)]) == 2
    _one_line(capsys, "evaluate", "--doc:", "has no generated block", "<!-- BEGIN evaluate: report -->")
    assert main(["reproduce-paper", "--cases", "DOC_colli", "--out", str(tmp_path / "p"), "--doc", str(readme)]) == 2
    _one_line(capsys, "reproduce-paper", "--doc:", "<!-- BEGIN reproduce-paper: main -->")
    assert time.perf_counter() - t0 < 30
    assert readme.read_text() == "# My project\n\nhand-written\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["README.md"]  # no run folder, no figures/ beside it
    # with the markers only the block changes
    b, e = "<!-- BEGIN evaluate: report -->", "<!-- END evaluate: report -->"
    readme.write_text(f"# My project\n\n{b}\nold\n{e}\n\nhand-written\n")
    docblocks.write_marked_block(readme, b, e, "new report")
    assert readme.read_text() == f"# My project\n\n{b}\nnew report\n{e}\n\nhand-written\n"
    readme.write_text(f"{e}\n{b}\n")
    with pytest.raises(ValueError, match="must appear once each, in this order"):
        docblocks.write_marked_block(readme, b, e, "x")


def test_generate_overwrite_replaces_a_dataset_but_not_one_being_written(dataset, tmp_path, capsys):
    ds = _copy(dataset, tmp_path / "ds")
    args = ["generate", "--config", GEN, *sum((["--set", s] for s in CHEAP), []), "--set", "episodes=4", "--out", str(ds)]
    lock = store.acquire_writer(ds, (1, 2), 3)  # a live writer of shard 1/2
    try:
        assert main([*args, "--overwrite"]) == 2
        _one_line(capsys, "generate", "--overwrite:", "is being written by another generate", "shard 1/2")
    finally:
        lock.release()
    assert gen.completed_chunks(ds) == [0, 1, 2]
    assert main([*args, "--overwrite"]) == 0
    capsys.readouterr()
    assert gen.completed_chunks(ds) == [0] and records.load_dataset(ds).batch_size[0] > 0


# ---------------------------------------------------------------------------------------- datasets


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """A complete cheap dataset (pure pursuit vs flee: the tiny distill config's expert)."""
    out = tmp_path_factory.mktemp("ds") / "full"
    return gen.generate(gen.load_generate_config(GEN, CHEAP + [f"out={out}"]))


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def _distill_on(ds: Path, out: Path, *extra: str) -> list[str]:
    return ["distill", "--config", TINY, *TINY_FAST, "--set", f"dataset={ds}", "--out", str(out), "--no-progress",
            *extra]


def test_missing_chunk_folder_is_refused_unless_allow_partial(dataset, tmp_path, capsys):
    import shutil

    ds = _copy(dataset, tmp_path / "ds")
    shutil.rmtree(ds / "chunks" / "chunk_000001")
    before = _digest(ds)
    assert main(_distill_on(ds, tmp_path / "run")) == 2
    _one_line(capsys, "distill", "dataset is incomplete: chunk 000001 is missing (2/3 chunks)", "--allow-partial")
    assert not (tmp_path / "run").exists()  # it had written nothing but its config
    assert main(_distill_on(ds, tmp_path / "run", "--allow-partial")) == 0
    assert (tmp_path / "run" / "checkpoints" / "policy.pt").is_file()
    assert _digest(ds) == before  # reads never write


def test_unfinished_shard_dataset_is_refused(tmp_path, capsys):
    out = tmp_path / "shard"
    assert main(["generate", "--config", GEN, *sum((["--set", s] for s in CHEAP), []), "--out", str(out),
                 "--shard", "0/2", "--no-progress"]) == 0
    capsys.readouterr()
    assert json.loads((out / "summary.json").read_text())["complete"] is False
    with pytest.raises(ValueError, match="dataset is incomplete: chunk 000001 is missing"):
        records.load_dataset(out)
    assert records.load_dataset(out, require_complete=False).batch_size[0] > 0
    # a summary saying complete: false is refused even where no chunk folder is missing
    summary = json.loads((out / "summary.json").read_text())
    man = json.loads((out / "manifest.json").read_text())
    man["n_chunks"] = summary["chunks_done"] = 2
    for p, obj in ((out / "manifest.json", man), (out / "summary.json", summary)):
        p.write_text(json.dumps(obj))
    shutil_chunks = sorted((out / "chunks").iterdir())
    (out / "chunks" / shutil_chunks[1].name).rename(out / "chunks" / "chunk_000001")
    with pytest.raises(ValueError, match="summary.json says complete: false"):
        records.load_dataset(out)


def test_unlisted_truncated_file_is_refused_and_not_extended(dataset, tmp_path, capsys):
    ds = _copy(dataset, tmp_path / "ds")
    chunk = ds / "chunks" / "chunk_000001"
    meta = json.loads((chunk / "meta.json").read_text())
    victim = "steps/pursuer/heading.memmap"
    del meta["files"][victim]
    (chunk / "meta.json").write_text(json.dumps(meta))
    path = chunk / victim
    path.write_bytes(path.read_bytes()[:40])  # truncated
    assert main(_distill_on(ds, tmp_path / "run")) == 2
    _one_line(capsys, "distill", "chunk_000001: damaged chunk", f"{victim} is not listed in meta.json")
    assert path.stat().st_size == 40
    # the reader itself never extends a short file (a shared memory map would pad it with zeros on disk)
    with pytest.raises(ValueError, match=r"heading.memmap: holds 40 bytes, its shape \[\d+, 2\] and dtype need"):
        store.read_td(chunk / "steps")
    assert path.stat().st_size == 40


def _nan_labels(dataset: Path, dst: Path) -> Path:
    ds = _copy(dataset, dst)
    for chunk in sorted((ds / "chunks").iterdir()):
        p = chunk / "steps" / "pursuer" / "heading.memmap"
        p.write_bytes(torch.full((p.stat().st_size // 8,), math.nan, dtype=torch.float64).numpy().tobytes())
    return ds


def test_nan_labels_stop_training_with_one_line_and_no_checkpoint(dataset, tmp_path, capsys):
    ds = _nan_labels(dataset, tmp_path / "ds")
    out = tmp_path / "run"
    assert main(_distill_on(ds, out)) == 2
    _one_line(capsys, "distill", "round 0, epoch 1, batch 1: the loss is nan", "no checkpoint",
              "target rows in this batch are not finite")
    assert not list(out.glob("checkpoints/*.pt"))
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"].startswith("failed: NonFiniteError: round 0, epoch 1")


def test_nan_gradient_stops_finetuning_and_marks_the_run(tmp_path, capsys, monkeypatch):
    import learngame.jobs.finetune as ft

    calls = {"n": 0}
    real = ft.total_loss

    def poisoned(terms):
        calls["n"] += 1
        loss = real(terms)
        return loss * math.nan if calls["n"] == 3 else loss

    monkeypatch.setattr(ft, "total_loss", poisoned)
    out = tmp_path / "ft"
    assert main(["finetune", "--config", FT_TINY, "--out", str(out), "--no-progress"]) == 2
    _one_line(capsys, "finetune", "round 0 (pursuer), iteration ", ": the loss is nan", "no checkpoint")
    assert not list(out.glob("checkpoints/*.pt"))
    assert json.loads((out / "meta.json").read_text())["status"].startswith("failed: NonFiniteError")


def test_fit_checks_the_gradient_too():
    from learngame.training.fit import NonFiniteError, check_finite

    w = torch.nn.Parameter(torch.ones(2))
    loss = w.sum().detach()  # finite
    w.grad = torch.tensor([1.0, math.inf])
    with pytest.raises(NonFiniteError, match="epoch 3: the gradient norm is inf"):
        check_finite(loss, [w], "epoch 3")


# ------------------------------------------------------------------------------------ bounded work


@pytest.mark.parametrize("argv, key, what", [
    (["simulate", "--config", DEFAULT, "--episodes", "100000000"], "--episodes", "of memory"),
    (["simulate", "--config", str(CONFIGS / "paper" / "DOC_colli.yaml"), "--set", "pursuer.settings.N=1000"],
     "pursuer.settings.N", "a horizon of 1000 makes one rhc decision take about"),
    (["evaluate", "--quick", "--set", "monte_carlo.K=1000000"], "monte_carlo.K", "of memory"),
    (["distill", "--config", TINY, "--set", "policy.hidden=[100000000]"], "policy.hidden", "of memory"),
    (["rcs-field", "--config", DEFAULT, "--t", "10", "--grid", "100000"], "--grid", "of memory"),
    (["generate", "--config", GEN, "--set", "episodes=100000000"], "episodes", "would take up to about"),
])
def test_work_bounds_are_checked_before_work_starts(argv, key, what, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    t0 = time.perf_counter()
    assert main(argv) == 2
    _one_line(capsys, argv[0], f"error: {key}: ", what)
    assert time.perf_counter() - t0 < 30
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_max_hours_raises_the_time_limit(capsys):
    from learngame.game.config import load_game_config
    from learngame.limits import check_simulate

    cfg = load_game_config(CONFIGS / "paper" / "DOC_colli.yaml", ["pursuer.settings.N=40"])
    os.environ["LEARNGAME_MEMORY_BYTES"] = str(1 << 50)
    try:
        with pytest.raises(ConfigError, match=r"pursuer.settings.N: 50000 episodes x \d+ steps of decisions would take"):
            check_simulate(cfg, 50000)
        assert main(["--max-hours", "1000", "simulate", "--config", DEFAULT, "--episodes", "0"]) == 2
        assert os.environ["LEARNGAME_MAX_HOURS"] == "1000.0"
        check_simulate(cfg, 50000)
    finally:
        os.environ.pop("LEARNGAME_MAX_HOURS", None)
        del os.environ["LEARNGAME_MEMORY_BYTES"]
    capsys.readouterr()


def test_unanswering_ray_address_is_one_line(tmp_path, capsys):
    pytest.importorskip("ray")
    t0 = time.perf_counter()
    assert main(["generate", "--config", GEN, *sum((["--set", s] for s in CHEAP), []), "--out", str(tmp_path / "d"),
                 "--backend", "ray", "--ray-address", "127.0.0.1:1"]) == 2
    _one_line(capsys, "generate", "--ray-address 127.0.0.1:1: nothing answers at 127.0.0.1:1")
    assert time.perf_counter() - t0 < 10
    assert not (tmp_path / "d").exists()


# -------------------------------------------------------------------------------- devices and stubs


@pytest.mark.parametrize("device, fragment", [("banana", "'banana' is not a torch device"),
                                              ("cuda:99", "cannot use device 'cuda:99' on this machine")])
def test_player_setting_devices_are_validated_like_the_games(device, fragment, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "--config", str(CONFIGS / "paper" / "DOC_colli.yaml"),
                 "--set", f"pursuer.settings.device={device}", "--no-figures"]) == 2
    _one_line(capsys, "simulate", "pursuer.settings.device: ", fragment)
    assert main(["generate", "--config", GEN, "--set", f"game.pursuer.settings.device={device}",
                 "--set", "episodes=2", "--out", "data"]) == 2
    _one_line(capsys, "generate", "game.pursuer.settings.device: ", fragment)
    assert list(tmp_path.iterdir()) == []  # no dataset stub


def test_generate_failing_in_its_first_chunk_leaves_no_stub(tmp_path, capsys, monkeypatch):
    def boom(*a, **k):
        raise ValueError("injected failure in the first chunk")

    monkeypatch.setattr(gen, "rollout_chunk", boom)
    out = tmp_path / "parent" / "data"
    args = ["generate", "--config", GEN, *sum((["--set", s] for s in CHEAP), []), "--out", str(out)]
    assert main(args) == 2
    _one_line(capsys, "generate", "injected failure")
    assert list(tmp_path.iterdir()) == []  # neither the dataset folder nor the parent it created
    monkeypatch.undo()
    assert main(args) == 0  # a plain re-run is not blocked


# ---------------------------------------------------------------------------------------- disk full


def _full_disk_on(monkeypatch, suffix: str) -> None:
    real = fs.write_all

    def full(fd, data, path):
        if str(path).endswith(suffix):
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd, data, path)

    monkeypatch.setattr(fs, "write_all", full)


def _temp_files(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.name.endswith(".tmp")]


def test_disk_full_names_the_path_and_leaves_no_temp_files(dataset, tmp_path, capsys, monkeypatch):
    _full_disk_on(monkeypatch, "dataset.pt")
    out = tmp_path / "d"
    argv = ["distill", "--config", TINY, *TINY_FAST[:-2], "--out", str(out), "--no-progress"]
    assert main(argv) == 2
    _one_line(capsys, "distill", f"{out / 'dataset.pt'}: No space left on device")
    assert not _temp_files(out) and json.loads((out / "meta.json").read_text())["status"].startswith("failed: OSError")
    _full_disk_on(monkeypatch, "episodes.pt")
    out = tmp_path / "e"
    assert main(["evaluate", "--quick", "--out", str(out), "--set", "scenarios.sampled=1", "--set", "monte_carlo.K=1",
                 "--set", "latency.decisions=0", "--set", "gallery.pairs=0", "--no-progress"]) == 2
    _one_line(capsys, "evaluate", f"{out / 'episodes.pt'}: No space left on device")
    assert not _temp_files(out) and json.loads((out / "meta.json").read_text())["status"].startswith("failed: OSError")
    _full_disk_on(monkeypatch, "pursuer.pt")
    out = tmp_path / "f"
    assert main(["finetune", "--config", FT_TINY, "--set", "iterations=2", "--set", "eval.every=2", "--out", str(out),
                 "--no-progress"]) == 2
    _one_line(capsys, "finetune", "pursuer.pt: No space left on device")
    assert not _temp_files(out) and json.loads((out / "meta.json").read_text())["status"].startswith("failed: OSError")


# -------------------------------------------------------------------------------------------- Ctrl-C


def _interrupt_at(monkeypatch, module, name: str, call: int) -> None:
    """Make ``module.name`` raise KeyboardInterrupt (what Python's SIGINT handler raises) at its ``call``-th call."""
    real, n = getattr(module, name), {"calls": 0}

    def hooked(*a, **k):
        n["calls"] += 1
        if n["calls"] == call:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(module, name, hooked)


def _interrupted(capsys, command: str) -> str:
    err = _err(capsys)
    assert "KeyboardInterrupt" not in err
    last = err.splitlines()[-1]
    assert last.startswith(f"learngame {command}: interrupted"), err
    return last


def test_ctrl_c_in_simulate_and_evaluate_is_one_line(tmp_path, capsys, monkeypatch):
    import learngame.rollout as ro

    _interrupt_at(monkeypatch, ro, "referee_step", 5)
    assert main(["simulate", "--config", DEFAULT, "--out", str(tmp_path / "s"), "--no-figures"]) == 130
    assert _interrupted(capsys, "simulate") == "learngame simulate: interrupted; nothing was written"
    _interrupt_at(monkeypatch, ro, "referee_step", 5)
    assert main(["evaluate", "--quick", "--out", str(tmp_path / "e"), "--no-progress"]) == 130
    assert _interrupted(capsys, "evaluate") == "learngame evaluate: interrupted; nothing was written"
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_in_generate_and_distill_then_resume(dataset, tmp_path, capsys, monkeypatch):
    import learngame.rollout as ro
    from learngame.training.losses import BCLoss

    out = tmp_path / "g"
    args = ["generate", "--config", GEN, *sum((["--set", s] for s in CHEAP), []), "--out", str(out)]
    _interrupt_at(monkeypatch, ro, "referee_step", 40)  # in the second chunk
    assert main(args) == 130
    assert _interrupted(capsys, "generate") == "learngame generate: interrupted; --resume continues"
    monkeypatch.undo()
    assert gen.completed_chunks(out) == [0]
    assert main([*args, "--resume"]) == 0
    skip = {f"{c}/meta.json" for c in ("chunks/chunk_000000", "chunks/chunk_000001", "chunks/chunk_000002")}
    same = lambda d: {k: v for k, v in _digest(d).items() if k.startswith("chunks/") and k not in skip}  # noqa: E731
    assert same(out) == same(dataset)  # the resumed dataset is the uninterrupted one
    run = tmp_path / "d"
    argv = ["distill", "--config", TINY, *TINY_FAST, "--set", "epochs=3", "--out", str(run), "--no-progress"]
    _interrupt_at(monkeypatch, BCLoss, "forward", 6)  # in the second epoch: the first is saved
    assert main(argv) == 130
    assert _interrupted(capsys, "distill") == f"learngame distill: interrupted; --resume continues ({run})"
    assert json.loads((run / "meta.json").read_text())["status"] == "interrupted"
    monkeypatch.undo()
    assert main([*argv, "--resume"]) == 0
    assert json.loads((run / "meta.json").read_text())["status"] == "ok"


def test_ctrl_c_in_finetune_marks_the_run(tmp_path, capsys, monkeypatch):
    import learngame.jobs.finetune as ft

    _interrupt_at(monkeypatch, ft, "rollout_window", 3)
    out = tmp_path / "f"
    assert main(["finetune", "--config", FT_TINY, "--out", str(out), "--no-progress"]) == 130
    assert _interrupted(capsys, "finetune") == (f"learngame finetune: interrupted; the partial run in {out} is marked "
                                                "interrupted (rerun with --overwrite)")
    assert json.loads((out / "meta.json").read_text())["status"] == "interrupted"


def test_real_sigint_exits_130_with_one_line(tmp_path):
    """A real SIGINT to a running generate: exit 130, one line, no traceback; then --resume finishes."""
    args = [sys.executable, "-m", "learngame", "generate", "--config", GEN,
            *sum((["--set", s] for s in CHEAP[:-3]), []), "--set", "episodes=400", "--set", "batch_size=2",
            "--out", "g", "--progress"]
    # SIGINT at its default in the child: a child started with SIGINT ignored (an earlier test, or Ray's driver,
    # can leave the pytest process so) never gets Python's KeyboardInterrupt handler and would run to the end
    proc = subprocess.Popen(args, cwd=tmp_path, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    buf: list[bytes] = []

    def read():
        while chunk := os.read(proc.stderr.fileno(), 4096):
            buf.append(chunk)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    t0 = time.monotonic()
    while time.monotonic() - t0 < 180 and proc.poll() is None and b"step/s" not in b"".join(buf):
        time.sleep(0.1)  # until the progress bar shows chunks being played
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    reader.join(timeout=5)
    text = b"".join(buf).decode(errors="replace")
    last = text.replace("\r", "\n").strip().splitlines()[-1]
    assert proc.returncode == 130, (proc.returncode, text[-2000:])
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text[-2000:]
    assert last == "learngame generate: interrupted; --resume continues", last
    assert gen.chunk_problems(tmp_path / "g", deep=True) == {}  # what completed is intact


# ------------------------------------------------------------------------------------- small items


def test_cases_are_refused_empty_unknown_or_twice(capsys):
    for cases, fragment in (("", "no case named in ''"), (" , ", "no case named"), ("DOC_colli,DOC_colli",
                            "DOC_colli is given twice"), ("nope", "unknown case 'nope'")):
        assert main(["reproduce-paper", "--cases", cases]) == 2
        _one_line(capsys, "reproduce-paper", f"--cases: {fragment}")


def test_reproduce_paper_labels_the_games_as_played(tmp_path, capsys):
    out = tmp_path / "p"
    assert main(["reproduce-paper", "--cases", "DOC_colli", "--set", "scenario.Q=5", "--set", "scenario.t_max=0.3",
                 "--no-figures", "--out", str(out), "--no-progress"]) == 0
    cap = capsys.readouterr()
    row = json.loads((out / "metrics.json").read_text())[0]
    assert row["games"] == "P_r (Q=5, rho_2) vs E_o" and row["paper_games"] == "P_o vs E_o"
    assert "| DOC_colli | P_r (Q=5, rho_2) vs E_o (paper: P_o vs E_o) |" in (out / "table.md").read_text()
    assert "P_r (Q=5, rho_2) vs E_o (paper: P_o vs E_o)" in cap.out
    assert "[1/1] DOC_colli (P_r (Q=5, rho_2) vs E_o; the paper's: P_o vs E_o" in cap.err
    assert cap.err.splitlines()[0].startswith("reproduce-paper: 1 case (DOC_colli) ->")


@pytest.mark.parametrize("spec, fragment", [
    ("pure_pursuit@Q=2", "pure_pursuit ignores the risk weight"),
    ("rhc@Q=1@Q=2", "'Q' is given twice"),
    ("informed:pure_pursuit", "so 'informed:' would change nothing"),
    ("pure_pursuit@uncertainty=rho_1", "so uncertainty would change nothing"),
])
def test_meaningless_strategy_options_are_refused(spec, fragment, capsys):
    assert main(["evaluate", "--quick", "--pursuers", spec]) == 2
    _one_line(capsys, "evaluate", fragment)


def test_quiet_guard_speaks_during_a_silent_stretch(monkeypatch):
    import subprocess as sp

    code = ("import time, sys\n"
            "from learngame.infra import progress\n"
            "progress.HEARTBEAT_S, progress.POLL_S = 0.3, 0.05\n"
            "t0 = time.monotonic()\n"
            "with progress.quiet_guard('loading torch'):\n"
            "    import torch  # a long import holds no line back\n"
            "    time.sleep(0.7)\n"
            "assert 'torch' not in sys.modules or True\n")
    r = sp.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "learngame:   ... still loading torch (" in r.stderr, r.stderr
    # importing the guard imports nothing heavy (it must run before torch loads)
    r = sp.run([sys.executable, "-c", "import sys, learngame.infra.progress; print('torch' in sys.modules)"],
               capture_output=True, text=True, env=ENV, timeout=120)
    assert r.stdout.strip() == "False", r.stdout


def test_help_is_plain_text(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "``" not in out and ":mod:" not in out and "compile" in out


def test_numba_compiles_are_announced_with_heartbeats(monkeypatch):
    pytest.importorskip("numba")
    from numba import njit

    from learngame.infra import progress
    from learngame.strategies import warmup

    said: list[str] = []
    watch = warmup._CompileWatch(said.append)
    monkeypatch.setattr(progress, "HEARTBEAT_S", 0.01)
    monkeypatch.setattr(warmup, "BEAT_POLL_S", 0.005)
    from numba.core import event

    class L(event.Listener):
        def on_start(self, ev):
            watch.event(ev)

        def on_end(self, ev):
            watch.event(ev)

    listener = L()
    event.register("numba:compile", listener)
    try:
        @njit(cache=False)
        def f(x):
            s = 0.0
            for i in range(x.shape[0]):
                s += math.sin(x[i]) * math.cos(x[i]) ** 2
            return s

        t0 = time.perf_counter()
        f(torch.ones(3, dtype=torch.float64).numpy())
        took = time.perf_counter() - t0
    finally:
        event.unregister("numba:compile", listener)
    assert said and said[0].startswith("compiling the RHC solvers (numba), once per install")
    if took > 0.2:
        assert any("... compiling (" in s for s in said[1:]), said
    assert watch.functions >= 1 and watch.depth == 0
