"""The pipeline's schema and its plan: :class:`PipelineConfig`, the references between stages, and every stage's
job config loaded and wired before anything runs (``--dry-run`` prints it). See :mod:`learngame.jobs.pipeline`."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from learngame.infra.config import ConfigError, from_dict, load_config, quote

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
