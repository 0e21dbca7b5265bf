"""The fault model: what learngame guarantees when things go wrong, each guarantee checked by injecting the fault.

Datasets (``learngame generate``, :mod:`learngame.data.store`):

- **kill -9 at any moment**: every chunk that was complete before stays complete and intact; the chunk in
  flight is lost (a hidden ``.tmp_chunk_*`` folder); no stale lock remains; ``--resume`` gives a dataset
  byte-identical (every data file) to an uninterrupted run.
- **concurrent start / a second writer**: one writer per chunk. A second ``generate`` on the same chunks is
  refused with one line naming the holder (pid, host, start time, shard); disjoint shards may run together.
- **disk full**: the write fails with one line naming the dataset and the file (``ENOSPC`` as an ``OSError``,
  never ``SIGBUS``); the complete chunks are intact, the partial one is removed; after freeing space
  ``--resume`` finishes the dataset, identical to an uninterrupted run.
- **read-only folder**: one line naming the path; a complete dataset on a read-only disk still loads.
- **damaged files**: a chunk whose files do not match its ``meta.json`` (size; SHA-256 with ``verify``) is
  refused by loads and redone by ``--resume``.

Checkpoints (:mod:`learngame.policies.checkpoint`): a flipped bit in a weight record, an edited header, weights
of the wrong dtype and unknown architecture fields are refused with one line; a save that fails (disk full,
kill -9) leaves the old file intact, and the killed writer's temp file is removed by the next save there.

Actions (:mod:`learngame.game.referee`): NaN/inf velocities and speeds off the circle raise ``ActionError``
naming the strategy, in ``simulate``, the env and the dataset rollouts; velocities within ``SPEED_RTOL`` are
normalised onto the circle.

Runs (``simulate`` and the other commands): OS errors are one line naming the path.

The disk-full and read-only cases run once on a real small/read-only tmpfs (in a user+mount namespace via
``unshare``, skipped where that is not allowed) and always with an injected ``ENOSPC``.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

import learngame
import learngame.data.store as store
import learngame.jobs.generate as gen
from learngame.cli import main as cli_main
from learngame.data import records
from learngame.envs.game_env import PursuitEvasionEnv, StrategyPolicy
from learngame.game.config import ScenarioConfig
from learngame.game.info import evader_info, pursuer_info
from learngame.game.referee import SPEED_RTOL, ActionError, initial_state, referee_step
from learngame.game.scenario import scenario_params
from learngame.policies import checkpoint as ckpt
from learngame.simulate import simulate
from learngame.strategies.base import Flee, PurePursuit, Strategy

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "configs" / "generate.yaml"
SHIPPED = REPO / "checkpoints" / "pursuer_risk_dagger.pt"
CHEAP = [
    "game.pursuer.strategy=pure_pursuit", "game.pursuer.settings={}", "game.evader.strategy=flee",
    "game.evader.settings={}", "game.scenario.t_max=2.5", "episodes=12", "batch_size=4", "progress=false",
]
ENV = {k: v for k, v in os.environ.items() if k != "LEARNGAME_DEBUG"} | {"OMP_NUM_THREADS": "1"}


def _cli_args(out: Path, *extra: str) -> list[str]:
    args = ["generate", "--config", str(CONFIG), "--out", str(out), "--no-progress"]
    for s in CHEAP[:-1]:
        args += ["--set", s]
    return args + list(extra)


def _digest(root: Path) -> dict[str, str]:
    """SHA-256 of every file of every chunk except the chunk's own meta.json (it records wall times)."""
    out = {}
    for p in sorted((root / "chunks").rglob("*")):
        rel = p.relative_to(root / "chunks")
        if p.is_file() and not (len(rel.parts) == 2 and rel.name == "meta.json"):
            out[rel.as_posix()] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted run of the cheap config: what every faulted-and-resumed run must equal."""
    out = tmp_path_factory.mktemp("ref") / "ds"
    return gen.generate(gen.load_generate_config(CONFIG, CHEAP + [f"out={out}"]))


# A writer process with a fault injected at a chosen moment (argv: mode, out, flag file).
CHILD = r"""
import sys, time
from pathlib import Path
import learngame.data.store as ds
import learngame.jobs.generate as g
mode, out, flag = sys.argv[1], sys.argv[2], Path(sys.argv[3])
cfg = g.load_generate_config(sys.argv[4], sys.argv[5:] + [f"out={out}"])
real_write, real_rollout = ds._write_td, g.rollout_chunk

def write(td, prefix):
    real_write(td, prefix)
    chunk = Path(prefix).parent.name
    if mode == "hold" and chunk.endswith("000000"):  # hold the lock mid-chunk until told to go on
        flag.with_suffix(".ready").touch()
        while not flag.exists():
            time.sleep(0.02)
    if mode == "kill-mid-write" and chunk.endswith("000001") and Path(prefix).name == "steps":
        flag.touch()
        time.sleep(600)

def rollout(params, *a, **k):
    if mode == "kill-mid-rollout" and g.completed_chunks(out) == [0]:
        flag.touch()
        time.sleep(600)
    return real_rollout(params, *a, **k)

ds._write_td, g.rollout_chunk = write, rollout
g.generate(cfg, resume=True)
"""


def _child(mode: str, out: Path, flag: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", CHILD, mode, str(out), str(flag), str(CONFIG), *CHEAP],
                            env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(path: Path, proc: subprocess.Popen | None = None, timeout: float = 120.0) -> None:
    """Wait until ``path`` exists; fail early (with its stderr) if ``proc`` dies first."""
    t0 = time.monotonic()
    while not path.exists():
        if proc is not None and proc.poll() is not None and not path.exists():
            raise AssertionError(f"child exited {proc.returncode} before {path.name}: {proc.communicate()[1][-3000:]}")
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"{path} never appeared")
        time.sleep(0.02)


def _can_unshare() -> bool:
    if shutil.which("unshare") is None:
        return False
    try:
        return subprocess.run(["unshare", "-rm", "true"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


CAN_UNSHARE = _can_unshare()


@pytest.fixture(scope="module")
def children(tmp_path_factory):
    """Every real process these tests need, started together (their imports overlap: the file stays fast)."""
    base = tmp_path_factory.mktemp("children")
    procs: dict[str, subprocess.Popen] = {}
    for name, mode, folder in (("hold_a", "hold", "conc"), ("hold_b", "hold", "conc"),
                               ("kill-mid-write", "kill-mid-write", "kw"), ("kill-mid-rollout", "kill-mid-rollout", "kr")):
        procs[name] = _child(mode, base / folder, base / f"{folder}.flag")
    (base / "save").mkdir()
    shutil.copy(SHIPPED, base / "save" / "policy.pt")
    procs["save"] = subprocess.Popen(
        [sys.executable, "-c", SAVE_CHILD, str(base / "save" / "policy.pt"), str(base / "save.flag"), str(SHIPPED)],
        env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if CAN_UNSHARE:
        (base / "mnt").mkdir()
        procs["ns"] = subprocess.Popen(
            ["unshare", "-rm", sys.executable, "-c", NAMESPACE, str(base / "mnt"), str(CONFIG), *CHEAP[:-1]],
            env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=base)
    yield base, procs
    for p in procs.values():
        if p.poll() is None:
            p.kill()
        p.communicate()


# --------------------------------------------------------------------------------------------- datasets


def test_concurrent_writers_one_wins_the_other_is_refused_naming_it(children, reference, capsys):
    base, procs = children
    out, flag = base / "conc", base / "conc.flag"
    a, b = procs["hold_a"], procs["hold_b"]  # a concurrent start of two writers of one new dataset
    _wait_for(flag.with_suffix(".ready"))
    # exactly one of them got the lock; the other was refused at once, with one line naming the winner
    t0 = time.monotonic()
    while all(p.poll() is None for p in (a, b)) and time.monotonic() - t0 < 60:
        time.sleep(0.02)
    loser = a if a.poll() is not None else b
    winner = b if loser is a else a
    _, err = loser.communicate(timeout=30)
    assert loser.returncode == 1 and winner.poll() is None
    last = err.strip().splitlines()[-1]
    assert "DatasetLockedError" in last and f"pid {winner.pid} on " in last and "shard 0/1" in last, last
    # while the winner holds it: the CLI, a --resume and an overlapping shard are refused with one line
    for extra in (["--resume"], ["--resume", "--shard", "1/2"]):
        assert cli_main(_cli_args(out, *extra)) == 2
        msg = capsys.readouterr().err.strip()
        assert len(msg.splitlines()) == 1 and "is being written by another generate" in msg
        assert f"pid {winner.pid}" in msg and "started 20" in msg, msg
    flag.touch()  # let the winner finish
    assert winner.wait(timeout=120) == 0, winner.communicate()[1][-2000:]
    assert gen.completed_chunks(out) == [0, 1, 2] and not (out / ".writers" / "shard-0-of-1.lock").exists()
    assert _digest(out) == _digest(reference)
    records.load_dataset(out, require_complete=True, verify=True)
    # a later --resume finds nothing to do (no chunk is written twice)
    before = {p: p.stat().st_mtime_ns for p in (out / "chunks").rglob("*.memmap")}
    gen.generate(gen.load_generate_config(CONFIG, CHEAP + [f"out={out}"]), resume=True)
    assert before == {p: p.stat().st_mtime_ns for p in (out / "chunks").rglob("*.memmap")}


def test_disjoint_shards_share_a_dataset_overlapping_ones_do_not(tmp_path):
    root = tmp_path / "ds"
    lock0 = store.acquire_writer(root, (0, 2), 6)
    lock1 = store.acquire_writer(root, (1, 2), 6)  # disjoint chunks: allowed together
    with pytest.raises(store.DatasetLockedError, match=r"shard 0/2"):
        store.acquire_writer(root, (0, 2), 6)
    with pytest.raises(store.DatasetLockedError, match=rf"pid {os.getpid()} on .* shard [01]/2"):
        store.acquire_writer(root, (1, 3), 6)  # chunk 1 or 4 would be written twice
    lock0.release()
    lock1.release()
    store.acquire_writer(root, (0, 1), 6).release()


def test_kill_9_at_any_moment_then_resume_gives_the_same_bytes(children, reference):
    base, procs = children
    for mode, folder in (("kill-mid-write", "kw"), ("kill-mid-rollout", "kr")):
        out, flag, proc = base / folder, base / f"{folder}.flag", procs[mode]
        _wait_for(flag, proc)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        assert proc.returncode == -signal.SIGKILL
        # chunk 0 survived intact; chunk 1 was in flight; the data written so far loads
        assert gen.completed_chunks(out) == [0] and gen.chunk_problems(out, deep=True) == {}
        assert records.load_dataset(out, require_complete=False, verify=True).batch_size[0] > 0
        if mode == "kill-mid-write":
            assert (out / "chunks" / ".tmp_chunk_000001").is_dir()
        # the dead writer's lock is no obstacle; --resume finishes it byte for byte
        gen.generate(gen.load_generate_config(CONFIG, CHEAP + [f"out={out}"]), resume=True)
        assert sorted(p.name for p in (out / "chunks").iterdir()) == ["chunk_000000", "chunk_000001", "chunk_000002"]
        assert _digest(out) == _digest(reference)


def test_disk_full_injected_keeps_complete_chunks_and_resume_finishes(tmp_path, reference, monkeypatch, capsys):
    out = tmp_path / "ds"
    real = store.write_all

    def full_on_chunk_1(fd, data, path):
        if ".tmp_chunk_000001" in str(path):
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd, data, path)

    monkeypatch.setattr(store, "write_all", full_on_chunk_1)
    assert cli_main(_cli_args(out)) == 2
    msg = capsys.readouterr().err.strip()
    assert len(msg.splitlines()) == 1 and msg.startswith(f"learngame generate: error: {out}: No space left on device")
    assert "chunk 1" in msg and "1 complete chunk(s) are intact" in msg and "--resume" in msg
    assert gen.completed_chunks(out) == [0] and not any(p.name.startswith(".") for p in (out / "chunks").iterdir())
    monkeypatch.setattr(store, "write_all", real)  # space freed
    assert cli_main(_cli_args(out, "--resume")) == 0
    assert _digest(out) == _digest(reference)


def test_damaged_chunk_is_refused_by_loads_and_repaired_by_resume(tmp_path, reference):
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    victim = out / "chunks" / "chunk_000001" / "steps" / "pursuer" / "action.memmap"
    data = bytearray(victim.read_bytes())
    data[5] ^= 0x10
    victim.write_bytes(bytes(data))
    records.load_dataset(out)  # sizes still match: only a verifying load can tell
    with pytest.raises(ValueError, match=r"chunk_000001: damaged chunk .*action.memmap does not match its SHA-256"):
        records.load_dataset(out, verify=True)
    (out / "chunks" / "chunk_000002" / "episodes" / "t_end.memmap").write_bytes(b"\0" * 3)  # truncated
    with pytest.raises(ValueError, match=r"chunk_000002: damaged chunk .*t_end.memmap has 3 bytes"):
        records.load_dataset(out)
    gen.generate(gen.load_generate_config(CONFIG, CHEAP + [f"out={out}"]), resume=True)
    assert json.loads((out / "summary.json").read_text())["repaired_chunks"] == [1, 2]
    assert _digest(out) == _digest(reference)


NAMESPACE = r"""
import contextlib, io, json, os, subprocess, sys
mnt, cfg, out_cfg = sys.argv[1], sys.argv[2], sys.argv[3:]
subprocess.run(["mount", "-t", "tmpfs", "-o", "size=600k", "tmpfs", mnt], check=True)
from learngame.cli import main
from learngame.data.records import chunk_problems, completed_chunks, load_dataset

def cli(*args):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(list(args))
    return [rc, err.getvalue().strip()]

gen_args = ["generate", "--config", cfg, "--no-progress"] + [x for s in out_cfg for x in ("--set", s)]
res = {"full": cli(*gen_args, "--out", f"{mnt}/d")}
res["complete"] = completed_chunks(f"{mnt}/d")
res["problems"] = chunk_problems(f"{mnt}/d", deep=True)
res["hidden"] = sorted(p for p in os.listdir(f"{mnt}/d/chunks") if p.startswith("."))
subprocess.run(["mount", "-o", "remount,size=64m", mnt], check=True)  # free space
res["resume"] = cli(*gen_args, "--out", f"{mnt}/d", "--resume")
subprocess.run(["mount", "-o", "remount,ro", mnt], check=True)  # now read-only
res["ro_generate"] = cli(*gen_args, "--out", f"{mnt}/e")
res["ro_resume"] = cli(*gen_args, "--out", f"{mnt}/d", "--resume")
res["ro_simulate"] = cli("simulate", "--no-figures", "--out", f"{mnt}/s")
res["ro_load"] = int(load_dataset(f"{mnt}/d", require_complete=True, verify=True).batch_size[0])
print(json.dumps(res))
"""


@pytest.mark.skipif(not CAN_UNSHARE, reason="needs unprivileged user+mount namespaces (unshare -rm)")
def test_real_full_and_read_only_tmpfs(children, reference):
    """A real 600 KB tmpfs (room for one chunk) and then the same tmpfs remounted read-only."""
    base, procs = children
    mnt = base / "mnt"
    stdout, stderr = procs["ns"].communicate(timeout=300)
    assert procs["ns"].returncode == 0, stderr[-3000:]
    r = subprocess.CompletedProcess([], 0, stdout, stderr)
    res = json.loads(r.stdout.strip().splitlines()[-1])
    rc, msg = res["full"]
    assert rc == 2 and len(msg.splitlines()) == 1 and "No space left on device" in msg, msg  # no SIGBUS
    assert f"{mnt}/d: No space left on device while writing chunk" in msg
    assert res["complete"] and res["problems"] == {} and res["hidden"] == []
    assert res["resume"][0] == 0, res["resume"]
    for key, path in (("ro_generate", f"{mnt}/e"), ("ro_resume", f"{mnt}/d/.lock"), ("ro_simulate", f"{mnt}/s")):
        rc, msg = res[key]
        assert rc == 2 and len(msg.splitlines()) == 1 and f"{path}: Read-only file system" in msg, (key, msg)
    assert res["ro_load"] == records.load_dataset(reference).batch_size[0]


# ------------------------------------------------------------------------------------------- checkpoints


def _flip_in_weight_record(src: Path, dst: Path, tensor_index: int = 0) -> str:
    """Copy ``src`` flipping one byte inside the data record of its largest tensor; returns the record name."""
    raw = bytearray(src.read_bytes())
    with zipfile.ZipFile(src) as z:
        info = max((i for i in z.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    off = info.header_offset
    name_len, extra_len = int.from_bytes(raw[off + 26: off + 28], "little"), int.from_bytes(raw[off + 28: off + 30], "little")
    start = off + 30 + name_len + extra_len
    raw[start + info.file_size // 2] ^= 0x40  # a high bit of some float
    dst.write_bytes(bytes(raw))
    return info.filename


def test_bit_flip_in_a_shipped_checkpoint_weight_record_is_refused(tmp_path):
    bad = tmp_path / "flipped.pt"
    _flip_in_weight_record(SHIPPED, bad)
    payload = torch.load(bad, weights_only=True)  # torch itself loads it happily (it ignores the zip CRC)
    good = torch.load(SHIPPED, weights_only=True)
    assert any(not torch.equal(payload["state_dict"][k], good["state_dict"][k]) for k in good["state_dict"])
    with pytest.raises(ckpt.CheckpointError, match=r"flipped.pt: content hash of tensor \S+ does not match"):
        learngame.load_policy(bad)


def test_edited_header_wrong_dtype_and_unknown_fields_are_refused(tmp_path):
    raw = SHIPPED.read_bytes()
    assert b'"activation": "silu"' in raw  # the header text sits uncompressed in the archive's data.pkl
    (tmp_path / "tanh.pt").write_bytes(raw.replace(b'"activation": "silu"', b'"activation": "tanh"', 1))
    with pytest.raises(ckpt.CheckpointError, match="header does not match its SHA-256"):
        learngame.load_policy(tmp_path / "tanh.pt")
    header, state = ckpt._read(SHIPPED)
    ints = {k: v.to(torch.int64) for k, v in state.items()}  # consistently hashed, but integer weights
    torch.save(ckpt.make_payload(header, ints), tmp_path / "int.pt")
    with pytest.raises(ckpt.CheckpointError, match="has dtype int64, the header says float32"):
        learngame.load_policy(tmp_path / "int.pt")
    extra = dict(header, architecture=dict(header["architecture"], layernorm=True))
    torch.save(ckpt.make_payload(extra, state), tmp_path / "arch.pt")
    with pytest.raises(ckpt.CheckpointError, match="unknown architecture field.*layernorm"):
        learngame.load_policy(tmp_path / "arch.pt")
    bad_norm = dict(header, normalization={"mean": header["normalization"]["mean"], "std": [0.0] * header["in_dim"]})
    torch.save(ckpt.make_payload(bad_norm, state), tmp_path / "norm.pt")
    with pytest.raises(ckpt.CheckpointError, match="normalization.std must be > 0"):
        learngame.load_policy(tmp_path / "norm.pt")


def test_format_1_checkpoints_still_load_and_upgrade_bit_identically(tmp_path):
    header, state = ckpt._read(SHIPPED)
    v1 = {k: v for k, v in header.items() if k not in ("tensors", "format_upgrade")} | {"format_version": 1}
    torch.save({"format": ckpt.FORMAT, "header_json": json.dumps(v1), "state_dict": state}, tmp_path / "v1.pt")
    pol = learngame.load_policy(tmp_path / "v1.pt", player="pursuer")
    assert pol.header["format_version"] == 1
    ckpt.upgrade_checkpoint(tmp_path / "v1.pt", tmp_path / "v2.pt")
    h2, s2 = ckpt._read(tmp_path / "v2.pt")
    assert h2["format_version"] == 2 and h2["format_upgrade"]["from_version"] == 1
    assert all(s2[k].numpy().tobytes() == v.numpy().tobytes() for k, v in state.items())
    with pytest.raises(ckpt.CheckpointError, match="wrong player"):
        learngame.load_policy(tmp_path / "v2.pt", player="evader")


SAVE_CHILD = r"""
import sys, time
from pathlib import Path
import learngame.infra.fsutil as fs
from learngame.policies import checkpoint as ckpt
real = fs.write_all
def slow(fd, data, path):
    real(fd, bytes(memoryview(data).cast("B")[:100]), path)
    Path(sys.argv[2]).touch()
    time.sleep(600)
fs.write_all = slow
header, state = ckpt._read(Path(sys.argv[3]))
ckpt._write(Path(sys.argv[1]), ckpt.make_payload(header, state))
"""


def test_checkpoint_save_killed_leaves_the_old_file_and_the_next_save_cleans_up(children):
    base, procs = children
    tmp_path, proc = base / "save", procs["save"]
    target = tmp_path / "policy.pt"
    _wait_for(base / "save.flag", proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    left = [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    assert len(left) == 1 and left[0].startswith(".policy.pt~") and f"~{proc.pid}~" in left[0]
    assert target.read_bytes() == SHIPPED.read_bytes()  # the old checkpoint is intact
    mine = tmp_path / f".other.pt~{os.uname().nodename}~{os.getpid()}~abcd.tmp"  # a live writer's: kept
    mine.write_bytes(b"x")
    header, state = ckpt._read(SHIPPED)
    ckpt._write(tmp_path / "round_1.pt", ckpt.make_payload(header, state))  # any later save in the folder
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([mine.name, "policy.pt", "round_1.pt"])


def test_checkpoint_save_on_a_full_disk_names_the_file(tmp_path, monkeypatch):
    import learngame.infra.fsutil as fs

    target = tmp_path / "p.pt"
    shutil.copy(SHIPPED, target)

    def full(fd, data, path):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(fs, "write_all", full)
    header, state = ckpt._read(SHIPPED)
    with pytest.raises(OSError, match="No space left") as e:
        ckpt._write(target, ckpt.make_payload(header, state))
    assert e.value.filename == str(target)
    assert target.read_bytes() == SHIPPED.read_bytes() and [p.name for p in tmp_path.iterdir()] == ["p.pt"]


# ----------------------------------------------------------------------------------------------- actions


class _Bad(Strategy):
    """A pursuer whose action is pure pursuit times ``scale`` (plus ``add``), on every row or only ``row``."""

    player = "pursuer"

    def __init__(self, scale: float = 1.0, add: float = 0.0, row: int | None = None) -> None:
        self.scale, self.add, self.row = scale, add, row

    def act(self, info):
        out = PurePursuit().act(info)
        a = out["action"].clone()
        rows = slice(None) if self.row is None else slice(self.row, self.row + 1)
        a[rows] = a[rows] * self.scale + self.add
        out["action"] = a
        return out


@pytest.mark.parametrize(("bad", "fragment"), [
    (_Bad(add=float("nan"), row=1), r"a non-finite velocity u = \(nan, nan\) in 1 of 3 game\(s\) \(first: row 1\)"),
    (_Bad(add=float("inf")), r"a non-finite velocity u = \(inf, inf\)"),
    (_Bad(scale=100.0), r"\|u\| = 100 in 3 of 3 .* but u_c = 1"),
    (_Bad(scale=0.0), r"\|u\| = 0 in 3 of 3"),
    (_Bad(scale=1 + 3 * SPEED_RTOL), r"\|u\| = 1.00003 .* more than 1e-05 \(relative\) off the speed circle"),
])
def test_bad_actions_are_refused_naming_the_strategy_everywhere(bad, fragment, tmp_path):
    bad.spec = "my_planner"
    params = scenario_params(ScenarioConfig(), 3)
    with pytest.raises(ActionError, match="pursuer strategy 'my_planner' returned " + fragment):
        simulate(params, bad, Flee())
    with pytest.raises(ActionError, match="pursuer strategy 'my_planner' returned"):
        gen.rollout_chunk(params, bad, Flee())
    env = PursuitEvasionEnv(batch_size=3, seed=0, dtype="float64")
    with pytest.raises(ActionError, match="pursuer strategy 'my_planner' returned"):
        env.rollout(3, policy=StrategyPolicy(bad, Flee()))
    # the referee itself, for callers that bypass the strategy check
    state = initial_state(params)
    u = bad.act(pursuer_info(state, params))["action"]
    with pytest.raises(ActionError, match="^pursuer returned"):
        referee_step(state, params, u, Flee()(evader_info(state, params)))


def test_near_circle_speeds_are_normalised_and_finished_games_ignored():
    params = scenario_params(ScenarioConfig(), 4)
    state = initial_state(params)
    u = torch.tensor([[1.0, 0.0]], dtype=torch.float64).repeat(4, 1) * (1 + 0.3 * SPEED_RTOL)
    v = torch.tensor([[0.0, 0.6]], dtype=torch.float64).repeat(4, 1)
    s1 = referee_step(state, params, u, v)
    torch.testing.assert_close(s1["x_p"] - state["x_p"], torch.tensor([[0.1, 0.0]], dtype=torch.float64).repeat(4, 1),
                               rtol=0, atol=1e-15)  # moved at exactly u_c
    # a finished game's command is not looked at (NaN allowed), and gradients stay finite
    state["outcome"][2] = 1
    u = u.clone().requires_grad_(True)
    u_nan = torch.where(torch.arange(4)[:, None] == 2, torch.nan, u)
    s2 = referee_step(state, params, u_nan, v)
    s2["x_p"][[0, 1, 3]].sum().backward()
    assert bool(torch.isfinite(u.grad).all()) and bool((u.grad[2] == 0).all())


def test_cli_reports_a_bad_strategy_in_one_line(tmp_path, capsys):
    overflow = tmp_path / "overflow.pt"
    header, state = ckpt._read(SHIPPED)
    state = dict(state)
    last = sorted(k for k in state if k.endswith("bias"))[-1]
    state[last] = torch.full_like(state[last], 3e38)  # finite weights whose output overflows to inf
    torch.save(ckpt.make_payload(header, state), overflow)
    rc = cli_main(["simulate", "--pursuer", f"checkpoint:{overflow}", "--no-figures", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert f"pursuer strategy 'checkpoint:{overflow}' returned |u| = 0" in err, err  # it used to stand still


# ------------------------------------------------------------------------------------------------ runs


def test_simulate_on_a_full_disk_is_one_line_naming_the_file(tmp_path, monkeypatch, capsys):
    import learngame.infra.fsutil as fs

    real = fs.write_all

    def full(fd, data, path):
        if str(path).endswith("trajectory.pt"):
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd, data, path)

    monkeypatch.setattr(fs, "write_all", full)
    out = tmp_path / "run"
    assert cli_main(["simulate", "--no-figures", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"learngame simulate: error: {out / 'trajectory.pt'}: No space left on device"
    assert not out.exists()  # it had written nothing but its config: removed, no temp file left


def test_torch_write_failures_become_one_line(capsys, monkeypatch):
    import learngame.commands.simulate as sim_cmd

    def boom(args):
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 1600 vs 1494")

    monkeypatch.setattr(sim_cmd, "run", boom)
    assert cli_main(["simulate"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("learngame simulate: error: torch could not write a file (disk full") and "\n" not in err


def test_env_agents_and_gym_opponents_get_the_same_rule():
    import gymnasium as gym

    env = PursuitEvasionEnv(batch_size=2, seed=0, dtype="float64")
    td = env.reset()
    td["pursuer", "action"] = torch.tensor([[1.0, 0.0], [float("nan"), 0.0]], dtype=torch.float64)
    td["evader", "action"] = torch.tensor([[1.0, 0.0], [1.0, 0.0]], dtype=torch.float64)
    with pytest.raises(ActionError, match=r"^pursuer returned a non-finite velocity .* \(first: row 1\)"):
        env.step(td)
    td["pursuer", "action"] = torch.tensor([[3.0, 4.0], [0.0, -0.1]], dtype=torch.float64)  # any heading command
    out = env.step(td)
    torch.testing.assert_close(torch.linalg.vector_norm(out["next", "referee", "state", "x_p"] - td["referee", "state", "x_p"], dim=-1),
                               torch.full((2,), 0.1, dtype=torch.float64))
    bad = _Bad(scale=50.0)
    bad.spec = "fast"
    view = gym.make("learngame/Evader-v0", opponent=bad).unwrapped
    view.reset(seed=0)
    with pytest.raises(ActionError, match="pursuer strategy 'fast' returned"):
        view.step(np.array([1.0, 0.0], dtype=np.float32))
