"""Running the plan: one stage at a time through the jobs' public entries, each ended by its marker, timed
(wall, CPU of this process and its children), its checkpoints published. See :mod:`learngame.jobs.pipeline`."""

from __future__ import annotations

import json
import os
import resource
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from learngame.infra.config import ConfigError, to_dict
from learngame.infra.digest import file_sha256
from learngame.infra.fsutil import write_bytes_atomic, write_text_atomic
from learngame.jobs.pipeline.plan import (
    PipelineConfig,
    Stage,
    command_line,
    own_checkpoints,
    plan,
    resolve_output,
    split_reference,
)

# ======================================================================================================
# Running one stage
# ======================================================================================================


def _cpu_seconds() -> dict[str, float]:
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return {"user": me.ru_utime + kids.ru_utime, "sys": me.ru_stime + kids.ru_stime}


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _clear(folder: Path) -> None:
    if folder.is_dir():
        shutil.rmtree(folder)
    elif folder.exists():
        folder.unlink()


def run_generate(stage: Stage, progress: bool) -> None:
    from learngame.jobs.generate import generate
    from learngame.limits import check_generate

    cfg = stage.cfg
    cfg.progress = progress
    check_generate(cfg)
    resume = (stage.dir / "manifest.json").is_file()  # a started dataset: verify its chunks, write the rest
    generate(cfg, resume=resume)
    summary = json.loads((stage.dir / "summary.json").read_text())
    if not summary.get("complete"):
        raise ValueError(f"stage {stage.name}: the dataset in {stage.dir} is incomplete ({summary})")


def run_distill(stage: Stage, progress: bool) -> None:
    from learngame.jobs.distill import distill
    from learngame.limits import check_distill

    cfg = stage.cfg
    cfg.progress = progress
    check_distill(cfg)
    resume = (stage.dir / "config.yaml").is_file() and (stage.dir / "meta.json").is_file()
    if not resume:
        _clear(stage.dir)
    distill(cfg, out=stage.dir, resume=resume)


def run_finetune(stage: Stage, progress: bool) -> None:
    from learngame.jobs.finetune import finetune

    _clear(stage.dir)  # fine-tuning has no resume: an interrupted stage starts again
    stage.cfg.progress = progress
    finetune(stage.cfg, out=stage.dir)


def run_evaluate(stage: Stage, progress: bool, published: dict[str, Path], root: Path) -> dict[str, Any]:
    from learngame.evaluation import evaluate
    from learngame.limits import check_evaluate

    suite = own_checkpoints(stage, published)
    check_evaluate(suite)
    _clear(stage.dir)
    doc = claims = None
    if stage.doc:
        doc, claims = root / "evaluation.md", root / "claims.md"
        for p in (doc, claims):
            _clear(p)
    res = evaluate(suite, out=stage.dir, progress=progress, doc=doc, claims_doc=claims)
    keys = ("capture_rate", "pursuer_collision_rate", "evader_collision_rate", "timeout_rate")
    return {"headline": [{k: m[k] for k in ("pursuer", "evader", *keys) if k in m} for m in res.metrics],
            "episodes_per_pairing": res.scenarios.E, "suite_seed": res.config.seed}


def _outputs_record(stage: Stage) -> dict[str, Any]:
    """``{key: {path, sha256}}`` of the stage's files (a dataset folder: its chunk and manifest files' digests)."""
    rec = {}
    for key, p in stage.outputs.items():
        if p.is_dir():
            rec[key] = {"path": str(p), "sha256": tree_sha256(p)}
        elif p.is_file():
            rec[key] = {"path": str(p), "sha256": file_sha256(p)}
        else:
            raise RuntimeError(f"stage {stage.name}: the {stage.job} job did not write {p}")
    return rec


def tree_sha256(folder: Path) -> str:
    """One SHA-256 over a dataset's data files (relative path, then the file's SHA-256, in path order); the
    chunks' ``meta.json`` and ``summary.json`` (wall times) and the writer locks are left out."""
    import hashlib

    h = hashlib.sha256()
    skip = {"meta.json", "summary.json", ".lock"}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if p.is_file() and p.name not in skip and not rel.startswith(".writers"):
            h.update(rel.encode())
            h.update(file_sha256(p).encode())
    return h.hexdigest()


# ======================================================================================================
# The run
# ======================================================================================================


def job_config(stage: Stage, root: Path) -> Any:
    """The stage's job config as plain data, with the run folder written ``<out>`` (a moved run still resumes)."""
    from learngame.infra.runs import _jsonable

    text = json.dumps(_jsonable(to_dict(stage.cfg)), sort_keys=True).replace(str(root.resolve()), "<out>")
    return json.loads(text)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _verified(stage: Stage, marker: dict[str, Any]) -> bool:
    """Whether the outputs a stage's marker lists are still where the plan puts them, with the same bytes (a
    moved ``<out>`` still resumes: the files are found by the plan, not by the paths written in the marker)."""
    for key, rec in marker.get("outputs", {}).items():
        p = stage.outputs.get(key)
        if p is None or not p.exists() or (p.is_file() and file_sha256(p) != rec["sha256"]):
            return False
    return True


def run_pipeline(cfg: PipelineConfig, out: str | Path | None = None, resume: bool = False,
                 only: list[str] | None = None, progress: bool = False) -> dict[str, Any]:
    """Run the stages of ``cfg`` (``only``: these, in config order) into ``out`` (default ``cfg.out``).

    With ``resume`` the stages whose marker is there (and whose outputs still hash the same) are skipped.
    A selected stage whose input stage is neither selected nor done is refused before anything runs.
    Returns the ``pipeline.json`` record."""
    from learngame.infra.runs import RunDir, set_command

    stages = plan(cfg, out)
    root = Path(out if out is not None else cfg.out)
    names = [s.name for s in stages]
    for n in only or []:
        if n not in names:
            raise ConfigError(f"--stages: unknown stage {n!r} (stages: {', '.join(names)})")
    selected = [s for s in stages if only is None or s.name in only]
    markers = root / "stages"
    done = {s.name for s in stages if resume and (markers / f"{s.name}.json").is_file()}
    for s in selected:
        for need in s.inputs:
            if need not in done and need not in {x.name for x in selected}:
                raise ConfigError(f"--stages: {s.name} reads stage {need}'s output, which is neither done nor selected")
    previous = _read_json(root / "meta.json") if resume else None
    for s in stages:  # a finished stage is reused only if it would run the same job config now
        m = _read_json(markers / f"{s.name}.json") if s.name in done else None
        if m is not None and "job_config" in m:
            from learngame.training.bookkeeping import _first_difference

            diff = _first_difference(job_config(s, root), m["job_config"])
            if diff is not None:
                raise ConfigError(f"--resume: stages.{s.name}: {diff} differs from the finished stage's config; "
                                  f"delete {markers / (s.name + '.json')} to run it again, or --overwrite")
    run = RunDir(cfg.name, out=root, config=cfg, seed=cfg.seed, device=cfg.device, resume=resume)
    if previous is not None:
        run.meta["start_time"] = previous.get("start_time", run.meta["start_time"])
        run.meta["resumed"] = list(previous.get("resumed") or []) + [{"time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                                                     "command": list(sys.argv)}]
        run._write_meta()
    run.write_config({s.name: {"job": s.job, "config": s.config_path, "overrides": s.overrides, "resolved": s.cfg}
                      for s in stages}, "stages.yaml")  # every stage's job config as it runs
    record: dict[str, Any] = {"name": cfg.name, "seed": cfg.seed, "out": str(root), "stages": {}, "checkpoints": {}}
    published: dict[str, Path] = {}
    for s in stages:
        m = _read_json(markers / f"{s.name}.json") if s.name in done else None
        if m is not None:
            record["stages"][s.name] = m
    _publish(cfg, stages, record, published, root, only_done=True)
    t_all, cpu_all = time.perf_counter(), _cpu_seconds()
    for s in selected:
        marker = markers / f"{s.name}.json"
        if s.name in done:
            m = record["stages"][s.name]
            if not _verified(s, m):
                raise ValueError(f"stage {s.name}: its outputs changed since {marker} was written; rerun it "
                                 "(delete the marker) or start the pipeline again with --overwrite")
            print(f"[pipeline] {s.name}: done before ({m.get('wall_s', 0):.0f} s), skipped", file=sys.stderr, flush=True)
            continue
        print(f"[pipeline] {s.name}: {command_line(s)}", file=sys.stderr, flush=True)
        partial = markers / f"{s.name}.partial.json"
        earlier = (_read_json(partial) or {}).get("attempts", []) if resume else []
        load0, t0, c0 = _load(), time.perf_counter(), _cpu_seconds()
        extra: dict[str, Any] = {}
        ok = False
        set_command(s.job)  # the stage's own run folder says which command made it (its --resume works alone)
        try:
            if s.job == "generate":
                run_generate(s, progress)
            elif s.job == "distill":
                run_distill(s, progress)
            elif s.job == "finetune":
                run_finetune(s, progress)
            else:
                extra = run_evaluate(s, progress, published, root)
            ok = True
        finally:
            set_command("pipeline")
            c1 = _cpu_seconds()
            attempt = {"wall_s": round(time.perf_counter() - t0, 3), "cpu_user_s": round(c1["user"] - c0["user"], 3),
                       "cpu_sys_s": round(c1["sys"] - c0["sys"], 3), "load_before": load0, "load_after": _load(),
                       "completed": ok}
            attempts = [*earlier, attempt]
            if not ok:
                _write_json(partial, {"attempts": attempts})
        m = {"job": s.job, "config": s.config_path, "overrides": s.overrides, "command": command_line(s),
             "wall_s": round(sum(a["wall_s"] for a in attempts), 3),
             "cpu_s": round(sum(a["cpu_user_s"] + a["cpu_sys_s"] for a in attempts), 3),
             "attempts": attempts, "outputs": _outputs_record(s), "job_config": job_config(s, root), **extra}
        record["stages"][s.name] = m
        _write_json(marker, m)  # the marker: written last, atomically
        partial.unlink(missing_ok=True)
        print(f"[pipeline] {s.name}: done in {m['wall_s']:.1f} s wall, {m['cpu_s']:.1f} s CPU", file=sys.stderr, flush=True)
        _publish(cfg, stages, record, published, root, only_done=True)
        _write_json(root / "pipeline.json", _totals(record, stages))
    c1 = _cpu_seconds()
    record["this_call"] = {"wall_s": round(time.perf_counter() - t_all, 3),
                           "cpu_s": round(c1["user"] + c1["sys"] - cpu_all["user"] - cpu_all["sys"], 3)}
    record = _totals(record, stages)
    _write_json(root / "pipeline.json", record)
    run.finish(status="ok" if record["complete"] else "partial", stages_done=sorted(record["stages"]))
    return record


def _publish(cfg: PipelineConfig, stages: list[Stage], record: dict[str, Any], published: dict[str, Path],
             root: Path, only_done: bool) -> None:
    """Copy the checkpoints of the finished stages to ``<out>/checkpoints/<name>`` (atomic) and verify them."""
    from learngame.policies.checkpoint import read_header

    by_name = {s.name: s for s in stages}
    for fname, ref in cfg.checkpoints.items():
        stage = split_reference(ref)[0]
        if stage not in record["stages"] or fname in published:
            continue
        src = resolve_output(by_name, ref, "final", f"checkpoints.{fname}")
        dst = root / "checkpoints" / fname
        if not (dst.is_file() and file_sha256(dst) == file_sha256(src)):
            dst.parent.mkdir(parents=True, exist_ok=True)
            write_bytes_atomic(dst, src.read_bytes())
        read_header(dst)  # the checkpoint loader's checks (schema, hashes of the tensors)
        published[fname] = dst.resolve()
        record["checkpoints"][fname] = {"path": str(dst), "from": ref, "sha256": file_sha256(dst)}


def _totals(record: dict[str, Any], stages: list[Stage]) -> dict[str, Any]:
    rows = [record["stages"][s.name] for s in stages if s.name in record["stages"]]
    record["complete"] = len(rows) == len(stages)
    record["total"] = {"wall_s": round(sum(r["wall_s"] for r in rows), 3), "cpu_s": round(sum(r["cpu_s"] for r in rows), 3),
                       "stages_done": len(rows), "stages": len(stages)}
    return record


def _write_json(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(obj, indent=2, default=str) + "\n")
