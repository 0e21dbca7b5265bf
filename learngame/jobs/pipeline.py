"""The pipeline: expert data -> distilled policies -> fine-tuned policies -> evaluation, from one config.

Run it with ``learngame pipeline --config configs/pipeline/small.yaml [--set key=value ...] [--out DIR]``.
A :class:`PipelineConfig` names its stages in order; each stage is one of the jobs (``generate``, ``distill``,
``finetune``) or the evaluation harness (``evaluate``), given by its own YAML (``config``) plus ``key=value``
``overrides``, exactly what ``learngame <job> --config FILE --set ...`` would run (``--dry-run`` prints those
commands). This module composes the jobs through their public entries only (``generate``, ``distill``,
``finetune`` and :func:`learngame.evaluation.evaluate`); it is the one module that may import several jobs
(its own layer above them in ``tests/test_layout.py``), and nothing but the CLI imports it.

Wiring. Stage ``S`` runs in ``<out>/S/``. Later stages name earlier ones instead of paths:

- a ``distill`` stage's ``dataset: S`` reads a ``generate`` stage's folder or a ``distill`` stage's
  ``dataset.pt`` (the aggregate on which the shipped ``*_dagger.pt`` were refitted with ``dagger.rounds=0``);
- a ``finetune`` stage's ``pursuer: S`` / ``evader: S`` starts from (or plays against) stage ``S``'s final
  policy (``S.bc`` for a distill stage's BC round, ``S.pursuer`` / ``S.evader`` for a fine-tuning stage's);
- ``checkpoints: {pursuer_risk_bc.pt: S.bc, ...}`` publishes outputs under the shipped names in
  ``<out>/checkpoints/`` as soon as their stage is done (never into the repository's ``checkpoints/``), and an
  ``evaluate`` stage plays those files wherever its suite names ``checkpoint:checkpoints/<name>`` (an entry
  naming a relative checkpoint the pipeline does not make is refused: the report would mix in shipped files).

``seed`` replaces the seed of every training stage (generate, distill, finetune); an evaluation keeps its
suite's seed (the acceptance seed is never a training seed). ``device`` goes to every stage.

The run folder holds ``config.yaml`` (this config, resolved), ``stages.yaml`` (every stage's job config with the
pipeline's seed, device and wiring applied), ``meta.json`` (versions, commit, command) and ``pipeline.json``.

Resuming. A stage ends by writing ``<out>/stages/<S>.json`` atomically (its wall and CPU seconds, the load
average, its outputs with their SHA-256): ``--resume`` skips every stage with that marker (after checking its
outputs' hashes) and continues the interrupted one where the job can (generate: its chunks; distill: its
last epoch); a fine-tuning or evaluation stage starts again. ``pipeline.json`` gathers the markers, the
published checkpoints and the totals; wall and CPU seconds are ``time.perf_counter`` and
``resource.getrusage`` (``RUSAGE_SELF`` + ``RUSAGE_CHILDREN``: the evaluation's worker processes count) around
each stage, summed over the attempts of an interrupted stage.
"""

from __future__ import annotations

import json
import os
import re
import resource
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from learngame.infra.config import ConfigError, from_dict, load_config, quote, to_dict
from learngame.infra.digest import file_sha256
from learngame.infra.fsutil import write_bytes_atomic, write_text_atomic

JOBS = ("generate", "distill", "finetune", "evaluate")
RESERVED = ("checkpoints", "stages")
"""Folder names of ``<out>`` the pipeline uses itself (no stage may be called so)."""
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")
OUTPUT_KEYS = {"generate": ("dataset",), "distill": ("final", "bc", "dataset"),
               "finetune": ("final", "pursuer", "evader"), "evaluate": ("report", "results")}
"""What each job leaves in its stage folder (the ``.key`` of a reference ``S.key``; the first is the default)."""
CHECKPOINT_KEYS = ("final", "bc", "pursuer", "evader")


# ======================================================================================================
# Settings
# ======================================================================================================


@dataclass
class StageConfig:
    """One stage: a job, its YAML and overrides, and which earlier stages it reads."""

    job: str = ""
    """``generate``, ``distill``, ``finetune`` or ``evaluate``."""
    config: str = ""
    """The job's YAML (``configs/distill/pursuer_large.yaml``; relative paths: the working folder, then this
    pipeline file's folder, then the shipped configs)."""
    overrides: list[str] = field(default_factory=list)
    """``key=value`` overrides of that YAML (after the pipeline's ``seed`` / ``device``, so they win)."""
    dataset: str | None = None
    """distill: the stage whose data is the BC round's (a generate stage, or a distill stage's ``dataset.pt``)."""
    pursuer: str | None = None
    """finetune: the stage whose pursuer policy plays (``S``, ``S.bc``, ``S.pursuer``); ``None``: the YAML's."""
    evader: str | None = None
    """finetune: the stage whose evader policy plays; ``None``: the YAML's."""
    doc: bool = False
    """evaluate: also write the report as ``<out>/evaluation.md`` and the claims as ``<out>/claims.md``."""


@dataclass
class PipelineConfig:
    """A chain of jobs from nothing to checkpoints and an evaluation report."""

    name: str = "pipeline"
    """Run name (``meta.json``)."""
    out: str = "runs/pipeline"
    """Output folder (``--out`` replaces it): ``<out>/<stage>/``, ``<out>/checkpoints/``, ``pipeline.json``."""
    seed: int | None = 0
    """Seed of every training stage (generate's ``seed``, distill's and finetune's ``seed``); ``null``: each
    stage config's own. Evaluations keep their suite's seed."""
    device: str | None = None
    """Torch device of every stage (``null``: each stage config's own)."""
    stages: dict[str, Any] = field(default_factory=dict)
    """Stage name -> :class:`StageConfig`, in run order (``null`` drops a stage of an ``inherit:`` base)."""
    checkpoints: dict[str, str] = field(default_factory=dict)
    """Published file name -> stage output (``S``, ``S.bc``, ``S.pursuer`` ...), copied to ``<out>/checkpoints/``
    (``null`` drops an inherited entry)."""

    def __post_init__(self) -> None:
        built = {}
        for name, st in dict(self.stages).items():
            if st is None:  # dropped by this file (a stage of an inherited base config)
                continue
            if isinstance(st, StageConfig):
                built[name] = st
            elif isinstance(st, dict):
                built[name] = from_dict(StageConfig, st, f"stages.{name}")
            else:
                raise ConfigError(f"stages.{name}: expected a mapping (job, config, overrides ...), got {quote(st)}")
        self.stages = built
        self.checkpoints = {k: v for k, v in dict(self.checkpoints).items() if v is not None}

    def validate(self) -> None:
        if not self.stages:
            raise ConfigError("stages: needs at least one stage")
        if not self.out:
            raise ConfigError("out: must name a folder")
        seen: dict[str, str] = {}
        for name, st in self.stages.items():
            key = f"stages.{name}"
            if not isinstance(name, str) or not NAME.match(name) or name in RESERVED:
                raise ConfigError(f"{key}: a stage name is a folder name of letters, digits, _ and - "
                                  f"(not {', '.join(RESERVED)})")
            if st.job not in JOBS:
                raise ConfigError(f"{key}.job: must be one of {', '.join(JOBS)}, got {quote(st.job)}")
            if not st.config:
                raise ConfigError(f"{key}.config: name the {st.job} YAML")
            for o in st.overrides:
                if not isinstance(o, str) or "=" not in o:
                    raise ConfigError(f"{key}.overrides: each entry looks like key=value, got {quote(o)}")
            allowed = {"distill": ("dataset",), "finetune": ("pursuer", "evader")}.get(st.job, ())
            for fld in ("dataset", "pursuer", "evader"):
                ref = getattr(st, fld)
                if ref is None:
                    continue
                if fld not in allowed:
                    raise ConfigError(f"{key}.{fld}: a {st.job} stage takes no {fld} input")
                want = ("dataset",) if fld == "dataset" else CHECKPOINT_KEYS
                check_reference(ref, seen, want, f"{key}.{fld}")
            if st.doc and st.job != "evaluate":
                raise ConfigError(f"{key}.doc: only an evaluate stage writes the report page")
            seen[name] = st.job
        for fname, ref in self.checkpoints.items():
            if not isinstance(fname, str) or "/" in fname or not fname.endswith(".pt"):
                raise ConfigError(f"checkpoints.{fname}: a file name ending in .pt")
            check_reference(ref, seen, CHECKPOINT_KEYS, f"checkpoints.{fname}")
        docs = [n for n, st in self.stages.items() if st.doc]
        if len(docs) > 1:
            raise ConfigError(f"stages.{docs[1]}.doc: only one stage writes <out>/evaluation.md ({docs[0]} does)")


def split_reference(ref: str) -> tuple[str, str | None]:
    stage, _, key = ref.partition(".")
    return stage, key or None


def check_reference(ref: Any, earlier: dict[str, str], keys: tuple[str, ...], key: str) -> None:
    """ConfigError naming ``key`` unless ``ref`` (``S`` or ``S.k``) names an output of an EARLIER stage."""
    if not isinstance(ref, str) or not ref:
        raise ConfigError(f"{key}: expected a stage name (S or S.output), got {quote(ref)}")
    stage, out = split_reference(ref)
    if stage not in earlier:
        raise ConfigError(f"{key}: {stage!r} is not an earlier stage (earlier: {', '.join(earlier) or 'none'})")
    job = earlier[stage]
    have = [k for k in OUTPUT_KEYS[job] if k in keys]
    if (out or (have[0] if have else None)) not in have:
        raise ConfigError(f"{key}: a {job} stage has no output {out or keys[0]!r} here (it has: {', '.join(have) or 'none'})")


def load_pipeline_config(path: str | Path | None, overrides: list[str] | None = None) -> PipelineConfig:
    """:class:`PipelineConfig` from YAML (``inherit:`` supported) plus ``key=value`` overrides
    (``--set stages.pursuer.overrides=[epochs=5]``)."""
    cfg = load_config(PipelineConfig, path, overrides)
    cfg._source = Path(path).resolve() if path is not None else None  # type: ignore[attr-defined]
    return cfg


# ======================================================================================================
# The plan: every stage's job config, loaded before anything runs (a bad key fails now, in one line)
# ======================================================================================================


@dataclass
class Stage:
    """A stage with its resolved job config and where its outputs will be."""

    name: str
    job: str
    config_path: str
    overrides: list[str]
    cfg: Any
    dir: Path
    outputs: dict[str, Path]
    inputs: list[str]
    doc: bool = False


def stage_outputs(job: str, folder: Path, cfg: Any) -> dict[str, Path]:
    """What a finished stage of ``job`` leaves in ``folder`` (keys of :data:`OUTPUT_KEYS`)."""
    if job == "generate":
        return {"dataset": folder}
    if job == "distill":
        out = {"final": folder / "checkpoints" / "policy.pt", "bc": folder / "checkpoints" / "policy_bc.pt"}
        if cfg.save_dataset:
            out["dataset"] = folder / "dataset.pt"
        return out
    if job == "finetune":
        out = {who: folder / "checkpoints" / f"{who}.pt" for who in dict.fromkeys(cfg.rounds)}
        return {"final": out[cfg.rounds[-1]], **out}
    return {"report": folder / "report.md", "results": folder / "results.json"}


def _value(text: str) -> str:
    """``text`` as the value of a ``key=value`` override: as it is when YAML reads it back unchanged, else quoted."""
    import yaml

    try:
        same = yaml.safe_load(text) == text
    except yaml.YAMLError:
        same = False
    return text if same else json.dumps(text)


def _config_file(raw: str, base: Path | None) -> str:
    p = Path(raw)
    if p.is_absolute() or p.exists() or base is None:
        return raw
    cand = base / p
    return str(cand) if cand.exists() else raw  # else a shipped config (learngame.infra.config.load_yaml)


def _load_stage_config(job: str, path: str, overrides: list[str]) -> Any:
    if job == "generate":
        from learngame.jobs.generate import load_generate_config

        return load_generate_config(path, overrides)
    if job == "distill":
        from learngame.jobs.distill import load_distill_config

        return load_distill_config(path, overrides)
    if job == "finetune":
        from learngame.jobs.finetune import load_finetune_config

        return load_finetune_config(path, overrides)
    from learngame.evaluation import load_suite

    return load_suite(path, overrides)


def plan(cfg: PipelineConfig, out: str | Path | None = None) -> list[Stage]:
    """Every stage with its job config resolved: the pipeline's ``seed`` / ``device``, the inputs wired to
    the earlier stages' output paths (under ``out``, default ``cfg.out``), then the stage's own overrides."""
    cfg.validate()
    root = Path(out if out is not None else cfg.out).resolve()
    base = getattr(cfg, "_source", None)
    base = base.parent if base is not None else None
    stages: list[Stage] = []
    by_name: dict[str, Stage] = {}
    for name, st in cfg.stages.items():
        folder = root / name
        pre: list[str] = []
        if cfg.seed is not None and st.job != "evaluate":
            pre.append(f"seed={cfg.seed}")
        if cfg.device is not None:
            pre.append(f"device={cfg.device}")
        wired: list[str] = []
        inputs: list[str] = []
        if st.job == "generate":
            wired.append(f"out={_value(str(folder))}")
        if st.dataset is not None:
            path = resolve_output(by_name, st.dataset, "dataset", f"stages.{name}.dataset")
            wired.append(f"dataset={_value(str(path))}")
            inputs.append(split_reference(st.dataset)[0])
        for who in ("pursuer", "evader"):
            ref = getattr(st, who)
            if ref is not None:
                path = resolve_output(by_name, ref, "final", f"stages.{name}.{who}")
                wired.append(f"{who}.strategy={_value('checkpoint:' + str(path))}")
                inputs.append(split_reference(ref)[0])
        overrides = pre + list(st.overrides) + wired  # the wiring last: the stage's own overrides cannot undo it
        path = _config_file(st.config, base)
        try:
            job_cfg = _load_stage_config(st.job, path, overrides)
        except ConfigError as e:
            raise ConfigError(f"stages.{name} ({st.job} {st.config}): {e}") from None
        stage = Stage(name, st.job, path, overrides, job_cfg, folder, stage_outputs(st.job, folder, job_cfg),
                      inputs, st.doc)
        stages.append(stage)
        by_name[name] = stage
    for fname, ref in cfg.checkpoints.items():
        resolve_output(by_name, ref, "final", f"checkpoints.{fname}")
    order = {s.name: i for i, s in enumerate(stages)}
    for i, s in enumerate(stages):  # an evaluation plays only files published by the stages before it
        if s.job == "evaluate":
            before = {f: root / "checkpoints" / f for f, ref in cfg.checkpoints.items()
                      if order[split_reference(ref)[0]] < i}
            s.inputs = sorted({split_reference(cfg.checkpoints[f])[0] for f in before}, key=order.get)
            own_checkpoints(s, before)
    return stages


def resolve_output(stages: dict[str, Stage], ref: str, default: str, key: str) -> Path:
    stage, out = split_reference(ref)
    outs = stages[stage].outputs
    k = out or default
    if k not in outs:
        raise ConfigError(f"{key}: stage {stage!r} does not make {k!r} (it makes: {', '.join(outs)}; "
                          "a distill stage keeps dataset.pt only with save_dataset: true)")
    return outs[k]


def command_line(stage: Stage) -> str:
    """The ``learngame`` command that runs this stage alone (``--dry-run``)."""
    import shlex

    sets = " ".join(f"--set {shlex.quote(o)}" for o in stage.overrides if not o.startswith("out="))
    cmd = f"learngame {stage.job} --config {shlex.quote(stage.config_path)} {sets}".rstrip()
    cmd += f" --out {shlex.quote(str(stage.dir))}"
    if stage.job == "evaluate":
        root = stage.dir.parent
        if stage.doc:
            cmd += f" --doc {shlex.quote(str(root / 'evaluation.md'))} --claims {shlex.quote(str(root / 'claims.md'))}"
        cmd += f"  # checkpoint:checkpoints/NAME played as {root}/checkpoints/NAME"
    return cmd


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


def own_checkpoints(stage: Stage, published: dict[str, Path]):
    """The stage's suite with every ``checkpoint:checkpoints/<name>`` entry pointed at this pipeline's file.

    A relative checkpoint the pipeline does not publish is refused (ConfigError naming the entry);
    absolute paths are played as given."""
    import copy

    suite = copy.deepcopy(stage.cfg)
    for player in ("pursuers", "evaders"):
        for i, e in enumerate(getattr(suite, player)):
            head, sep, path = e.strategy.partition("checkpoint:")
            if not sep or Path(path).is_absolute():
                continue
            name = Path(path).name
            if name not in published:
                raise ConfigError(
                    f"stages.{stage.name}: {player}[{i}] ({e.label}) plays checkpoint {path}, which no stage of this "
                    f"pipeline publishes (checkpoints: {', '.join(published) or 'none'}); drop the entry or publish it")
            if e.name is None:
                e.name = e.label  # keep the label the suite's blocks and comparisons use
            e.strategy = f"{head}checkpoint:{published[name]}"
    return suite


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
    if resume and (root / "config.yaml").is_file():
        import yaml

        from learngame.infra.runs import _jsonable
        from learngame.training.bookkeeping import _first_difference

        diff = _first_difference(_jsonable(to_dict(cfg)), yaml.safe_load((root / "config.yaml").read_text()))
        if diff is not None:
            raise ConfigError(f"--resume: {diff}: the config differs from the one {root} was started with")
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
             "attempts": attempts, "outputs": _outputs_record(s), **extra}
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


def describe(cfg: PipelineConfig, out: str | Path | None = None) -> str:
    """``--dry-run``: the resolved stages, the command each one amounts to, and the published checkpoints."""
    stages = plan(cfg, out)
    lines = [f"pipeline {cfg.name}: {len(stages)} stages into {Path(out or cfg.out).resolve()} (seed {cfg.seed})"]
    for i, s in enumerate(stages, 1):
        reads = f" (reads {', '.join(s.inputs)})" if s.inputs else ""
        lines.append(f"{i}. {s.name} [{s.job}]{reads}: {command_line(s)}")
    root = Path(out or cfg.out).resolve()
    for fname, ref in cfg.checkpoints.items():
        src = resolve_output({s.name: s for s in stages}, ref, "final", fname)
        lines.append(f"   checkpoints/{fname} <- {ref} ({src.relative_to(root)})")
    return "\n".join(lines)
