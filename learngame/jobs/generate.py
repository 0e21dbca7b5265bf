"""Expert-vs-expert datasets for distillation (issue 4, "Expert data").

Closed-loop episodes of the configured pursuer and evader strategies (any registry spec: ``rhc``,
``deceptive``, ``pure_pursuit``, ``flee``, ``checkpoint:PATH``) over a scenario distribution, played in
batches: one loop over time steps with every episode of the batch in it, advanced by the shared referee
(:func:`learngame.game.referee.referee_step`) exactly as :func:`learngame.simulate.simulate` does.

Per decision (every step at which the episode is still running) the dataset stores

- ``("pursuer", "obs") [F_P]`` / ``("evader", "obs") [F_E]`` (float32): features built ONLY from that
  player's information set (:mod:`learngame.policies.features`), and the information sets themselves,
  ``("pursuer", "info", k)`` for ``k`` in ``PURSUER_KEYS`` and ``("evader", "info", k)`` for ``EVADER_KEYS``;
- ``(player, "action") [2]``: the expert's velocity, ``(player, "heading") [2]`` its unit vector, and
  whatever else the expert returns (``lookahead [N, 2]``, ``lookahead_opponent``, solver diagnostics);
- ``("state", k)``: the full referee state plus the nominal obstacle ``x_w_nom``; ``("params", k)``: the
  episode's scenario parameters;
- ``episode`` (global id), ``step``, and the episode's ``outcome``, ``t_end`` and ``episode_steps``.

Layout on disk (tensordict memmap; every batch of episodes is one chunk)::

    OUT/manifest.json                 resolved config, feature names, info keys, provenance
    OUT/chunks/chunk_000000/steps/    memmap TensorDict [N_steps] (the records above)
    OUT/chunks/chunk_000000/episodes/ memmap TensorDict [episodes] (params, final state, outcome)
    OUT/chunks/chunk_000000/meta.json episode range, step count, outcomes, wall time, size and SHA-256
                                      of every file (written last: the chunk's completion marker)
    OUT/summary.json                  totals (and chunks repaired by a resume), written at the end of a run
    OUT/.lock, OUT/.writers/          the writer locks (flock; the holder's pid, host, start time)

A chunk is written to ``chunks/.tmp_chunk_XXXXXX``, every file fsync'ed, its ``meta.json`` (sizes and
SHA-256 of every file) written last, and the folder renamed into place; only then does it count as complete,
so a kill (or a full disk) loses at most the chunk in flight. A lock (``OUT/.writers/``) refuses a second
writer of the same chunks with one line naming the holder. ``resume=True`` verifies this shard's chunks
(hashes), redoes damaged or unfinished ones and finishes the rest. Chunk ``i`` draws its scenarios and seeds
torch's global RNG (inside ``torch.random.fork_rng``) from ``(seed, i)`` alone and builds fresh strategies,
so a resumed run produces exactly the dataset an uninterrupted run with the same seed would. The storage
rules live in :mod:`learngame.data.store`, the reading half (what distillation reads) in
:mod:`learngame.data.records`, the chunk seeds in :mod:`learngame.data.seeds`.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from learngame.data.records import FORMAT, FORMAT_VERSION, chunk_problems, completed_chunks
from learngame.data.seeds import chunk_seed
from learngame.data.store import (  # noqa: F401  (CHUNK_PREFIX, DatasetLockedError: re-exported)
    CHUNK_PREFIX,
    TMP_PREFIX,
    DatasetLockedError,
    acquire_writer,
    chunk_dir,
    chunk_indices,
    chunk_problem,
    live_writer,
    read_td,
    remove_stub,
    write_chunk,
)
from learngame.game.config import GameConfig
from learngame.game.events import Outcome, observed_counts
from learngame.game.info import EVADER_KEYS, PLAYERS, PURSUER_KEYS
from learngame.game.scenario import dtype_of, sample_params, scenario_params
from learngame.infra.config import ConfigError, apply_overrides, deep_merge, from_dict, load_yaml, to_dict
from learngame.infra.fsutil import with_path, write_json_atomic
from learngame.policies.features import FEATURE_NAMES, evader_features, pursuer_features
from learngame.rollout import Record, rollout
from learngame.simulate import max_steps
from learngame.strategies.registry import make_strategy

RESERVED = ("obs", "info", "heading", "action")


@dataclass
class GenerateConfig:
    """Expert data generation: which game (with a scenario distribution), how many episodes, where."""

    game: GameConfig = field(default_factory=GameConfig)
    """The game: scenario (base values), ``distribution`` to sample episodes from, both players' expert specs."""
    game_config: str | None = None
    """Optional game YAML (relative to this config file) loaded beneath ``game``; ``game`` entries override it."""
    episodes: int = 64
    """Number of episodes."""
    batch_size: int = 32
    """Episodes simulated together; each batch is one chunk on disk (the most a kill can lose)."""
    out: str = "runs/generate"
    """Output dataset folder."""
    seed: int | None = None
    """Seed of the scenario draws and of the experts' randomness (default: ``game.seed``)."""
    device: str | None = None
    """Torch device of the rollouts (default: ``game.device``)."""
    record_lookahead: bool = True
    """Store the experts' extra outputs (look-ahead paths, solver diagnostics), not only the actions."""
    progress: bool = True
    """Show a tqdm progress bar with ETA (on stderr)."""

    def validate(self) -> None:
        self.game.validate()
        for name in ("episodes", "batch_size"):
            val = getattr(self, name)
            if val < 1:
                raise ConfigError(f"{name}: must be >= 1, got {val}")
        if not self.out:
            raise ConfigError("out: must name a folder")

    @property
    def resolved_seed(self) -> int:
        return int(self.game.seed if self.seed is None else self.seed)

    @property
    def resolved_device(self) -> str:
        return self.game.device if self.device is None else self.device

    @property
    def n_chunks(self) -> int:
        return math.ceil(self.episodes / self.batch_size)


def load_generate_config(path: str | Path | None = None, overrides: list[str] | None = None) -> GenerateConfig:
    """Load a :class:`GenerateConfig` from YAML plus ``key=value`` overrides.

    ``game_config: FILE`` (resolved relative to the YAML's folder) is loaded as the base of ``game``;
    overrides are applied first, so ``--set game.pursuer.strategy=rhc`` beats both files.
    """
    base_dir = Path(path).resolve().parent if path is not None else Path.cwd()
    data = load_yaml(path) if path is not None else {}
    data = apply_overrides(data, overrides or [])
    gc = data.get("game_config")
    if gc is not None:
        if not isinstance(gc, str):
            raise ConfigError(f"game_config: expected a file name, got {gc!r}")
        gpath = Path(gc) if Path(gc).is_absolute() else (base_dir / gc)
        game = data.get("game") or {}
        if not isinstance(game, dict):
            raise ConfigError("game: expected a mapping")
        data["game"] = deep_merge(load_yaml(gpath.resolve()), game)
        data["game_config"] = str(gpath.resolve())
    cfg = from_dict(GenerateConfig, data)
    cfg.validate()
    return cfg


def _config_key(cfg: GenerateConfig) -> dict[str, Any]:
    d = to_dict(cfg)
    d.pop("out", None)
    d.pop("progress", None)
    return json.loads(json.dumps(d))


def _first_difference(a: Any, b: Any, prefix: str = "") -> str | None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            d = _first_difference(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else k)
            if d:
                return d
        return None
    return None if a == b else (prefix or "<root>")


def _chunk_dir(root: Path, i: int) -> Path:
    return chunk_dir(root, i)


def _manifest(cfg: GenerateConfig, T: int) -> dict[str, Any]:
    from learngame.infra.runs import git_commit, package_versions

    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config": _config_key(cfg),
        "seed": cfg.resolved_seed,
        "n_chunks": cfg.n_chunks,
        "max_steps_per_episode": T,
        "pursuer_features": list(FEATURE_NAMES["pursuer"]),
        "evader_features": list(FEATURE_NAMES["evader"]),
        "pursuer_info_keys": list(PURSUER_KEYS),
        "evader_info_keys": list(EVADER_KEYS),
        "outcomes": {str(int(o)): o.name for o in Outcome},
        "provenance": {"git_commit": git_commit(), "versions": package_versions()},
    }


def _chunk_params(cfg: GenerateConfig, i: int, n: int, device: str, dtype: torch.dtype) -> TensorDict:
    game = cfg.game
    if game.distribution is None:
        return scenario_params(game.scenario, n, device, dtype)
    gen = torch.Generator().manual_seed(chunk_seed(cfg.resolved_seed, i))
    return sample_params(game.distribution, game.scenario, n, gen, device, dtype)


def _unit(a: torch.Tensor) -> torch.Tensor:
    return a / torch.linalg.vector_norm(a, dim=-1, keepdim=True).clamp_min(1e-12)


def _player_record(info: TensorDict, out: TensorDict, obs: torch.Tensor, extras: bool) -> dict[str, Any]:
    rec: dict[str, Any] = {"obs": obs.float(), "info": info, "action": out["action"], "heading": _unit(out["action"])}
    if extras:
        for key in out.keys(include_nested=True, leaves_only=True):
            if key == "action" or not isinstance(out.get(key), torch.Tensor):
                continue
            name = key if isinstance(key, str) else "_".join(key)
            rec[f"expert_{name}" if name in RESERVED else name] = out.get(key)
    return rec


def rollout_chunk(
    params: TensorDict, pursuer: Any, evader: Any, mode: str = "discrete", record_extras: bool = True,
    on_step: Any = None,
) -> tuple[TensorDict, TensorDict]:
    """Play the ``B`` episodes of ``params`` together; return ``(steps [N], episodes [B])`` records.

    One loop over time (all episodes in the batch) through the referee; rows of ``steps`` are the
    decisions taken while an episode was running, ordered by episode then step.
    """
    B = params.batch_size[0]
    device = params.device
    tick = [(lambda _: on_step())] if on_step is not None else []
    res = rollout(params, pursuer, evader, mode=mode, record=Record(state=True, info=PLAYERS, outputs=PLAYERS),
                  observers=tick)
    dec = res.episode_major()  # the decisions of running games, ordered by episode then step
    state, ep = res.final, dec["row"]
    features = {"pursuer": pursuer_features, "evader": evader_features}
    steps = TensorDict(
        {p: _player_record(dec[p, "info"], dec[p, "out"], features[p](dec[p, "info"]), record_extras)
         for p in PLAYERS},
        batch_size=dec.batch_size, device=device,
    )
    steps["state"] = dec["state"]
    outcome, n_steps = state["outcome"], torch.bincount(ep, minlength=B)
    steps["episode"], steps["step"] = ep, dec["step"]
    steps["outcome"], steps["t_end"], steps["episode_steps"] = outcome[ep], state["t"][ep], n_steps[ep]
    steps["params"] = params[ep]
    steps = steps.contiguous().detach()
    episodes = TensorDict(
        {"episode": torch.arange(B, device=device), "params": params.clone(), "final": state.clone(),
         "outcome": outcome.clone(), "t_end": state["t"].clone(), "steps": n_steps},
        batch_size=[B],
        device=device,
    )
    return steps, episodes


def _write_chunk(root: Path, i: int, steps: TensorDict, episodes: TensorDict, meta: dict[str, Any]) -> Path:
    return write_chunk(root, i, {"steps": steps.cpu(), "episodes": episodes.cpu()}, meta)


def _strategies(cfg: GenerateConfig, device: str) -> tuple[Any, Any]:
    """Fresh pursuer and evader strategies from the config's specs (ConfigError if unavailable)."""
    out = []
    for player, spec in (("pursuer", cfg.game.pursuer), ("evader", cfg.game.evader)):
        try:
            out.append(make_strategy(player, spec.strategy, spec.settings, cfg.game.scenario, device))
        except ImportError as e:
            raise ConfigError(f"game.{player}.strategy: {spec.strategy!r} is not available ({e})") from None
        except ConfigError as e:  # the registry names player.strategy / player.settings.*: give the full key
            msg = str(e)
            raise ConfigError(f"game.{msg}" if msg.startswith(f"{player}.") else msg) from None
    return out[0], out[1]


def generate(
    cfg: GenerateConfig, resume: bool = False, max_chunks: int | None = None, shard: tuple[int, int] = (0, 1),
    backend: Any = None,
) -> Path:
    """Generate (or, with ``resume``, finish) the dataset of ``cfg`` in ``cfg.out``; returns the folder.

    ``max_chunks`` stops after writing that many chunks in this call (as if the run had been killed).
    ``shard = (k, n)`` writes only the chunks ``i`` with ``i % n == k``, so ``n`` processes (started after
    the first one wrote the manifest, each with ``resume=True``) fill one dataset together; the chunks
    depend on ``(seed, i)`` alone, so the result equals a single-process run. ``backend``
    (:class:`learngame.infra.scale.Backend`, default local) runs the chunks in this process or as Ray tasks writing
    into ``cfg.out`` (a folder every Ray node sees); the dataset is the same bit for bit.
    """
    cfg.validate()
    k_shard, n_shard = shard
    if n_shard < 1 or not 0 <= k_shard < n_shard:
        raise ValueError(f"shard: expected K/N with 0 <= K < N, got {k_shard}/{n_shard}")
    root = Path(cfg.out)
    device = cfg.resolved_device
    T = max_steps(scenario_params(cfg.game.scenario, 1))
    _strategies(cfg, device)  # fail on a bad spec before anything is written
    if root.exists() and not root.is_dir():
        raise ValueError(f"out: {root} exists and is not a folder")
    from learngame.infra.runs import _first_missing

    created = _first_missing(root)
    fresh = created is not None or not any(root.iterdir())
    lock = acquire_writer(root, (k_shard, n_shard), cfg.n_chunks)  # one line naming the holder if taken
    ok = False
    try:
        todo, repaired = _prepare(cfg, root, T, resume, (k_shard, n_shard))
        if max_chunks is not None:
            todo = todo[: max(0, int(max_chunks))]
        _run_chunks(cfg, root, todo, T, backend)
        _write_summary(root, cfg, repaired)
        ok = True
    finally:
        lock.release()
        if not ok and fresh:  # a first run that completed no chunk leaves no stub that would block a re-run
            remove_stub(root, created)
    return root


def refuse_if_being_written(out: str | Path) -> None:
    """``DatasetLockedError`` naming the holder if a live ``generate`` writes the dataset at ``out``."""
    h = live_writer(Path(out))
    if h is not None:
        raise DatasetLockedError(
            f"--overwrite: {out} is being written by another generate (pid {h.get('pid', '?')} on {h.get('host', '?')},"
            f" started {h.get('started', '?')}, shard {h.get('shard', '?')}); stop it first")


def _prepare(cfg: GenerateConfig, root: Path, T: int, resume: bool, shard: tuple[int, int]) -> tuple[list[int], list[int]]:
    """Under the writer lock: check or write the manifest, clear this shard's unfinished or damaged chunks.

    Returns ``(chunks to write, chunks found damaged and removed)``.
    """
    k_shard, n_shard = shard
    man_path = root / "manifest.json"
    manifest = _manifest(cfg, T)
    if man_path.is_file():
        if not resume:
            raise ValueError(f"out: {root} already holds a dataset; pass --resume to continue it or choose another --out")
        try:
            old = json.loads(man_path.read_text())
        except ValueError:
            raise ValueError(f"out: {man_path} is corrupt; cannot resume") from None
        if not isinstance(old, dict) or old.get("format") != FORMAT:
            raise ValueError(f"out: {man_path} is not a manifest of this generator; cannot resume")
        if old.get("format_version") != FORMAT_VERSION:
            raise ValueError(
                f"out: {root} was written by an older learngame (dataset format {old.get('format_version')}),"
                " whose chunks cannot be verified; it can be loaded but not resumed: generate into a new folder"
            )
        diff = _first_difference(old.get("config"), manifest["config"])
        if diff is not None:
            raise ConfigError(f"{diff}: differs from the dataset on disk in {root}; cannot resume")
    else:
        if (root / "chunks").exists() and any((root / "chunks").iterdir()):
            raise ValueError(f"out: {root} holds chunks but no manifest.json; not a dataset of this generator")
        write_json_atomic(man_path, manifest)
    cdir = root / "chunks"
    try:
        cdir.mkdir(exist_ok=True)
    except OSError as e:
        raise with_path(e, cdir) from None
    mine = lambda i: i % n_shard == k_shard  # noqa: E731
    for p in cdir.iterdir():  # this shard's chunks that were in flight when a previous run died
        tail = p.name[len(TMP_PREFIX):]
        if p.name.startswith(TMP_PREFIX) and tail.isdigit() and mine(int(tail)):
            shutil.rmtree(p)
    # a resume re-reads this shard's chunks (hashes) and redoes any that are unfinished or damaged
    repaired = sorted(i for i in chunk_problems(root, deep=resume) if mine(i))
    for i in repaired:
        shutil.rmtree(_chunk_dir(root, i))
    done = set(completed_chunks(root))
    return [i for i in range(cfg.n_chunks) if i not in done and mine(i)], repaired


def generate_chunk(cfg: GenerateConfig, root: Path, i: int, on_step: Any = None) -> dict[str, Any]:
    """Play and durably write chunk ``i`` of ``cfg``'s dataset under ``root``; returns its ``meta.json`` record.

    Everything depends on ``(seed, i)`` alone (scenarios, torch's global RNG inside ``fork_rng``, fresh
    strategies), so any process (this one, a ``--shard`` process, a Ray worker) writes the same bytes. This is
    the one function every backend calls per chunk.
    """
    device = cfg.resolved_device
    dtype = dtype_of(cfg.game.dtype)
    e0 = i * cfg.batch_size
    n = min(cfg.batch_size, cfg.episodes - e0)
    cuda = [torch.device(device).index or 0] if torch.device(device).type == "cuda" else []
    t0 = time.perf_counter()
    with torch.random.fork_rng(devices=cuda):
        torch.manual_seed(chunk_seed(cfg.resolved_seed, i))
        params = _chunk_params(cfg, i, n, device, dtype)
        pursuer, evader = _strategies(cfg, device)
        steps, episodes = rollout_chunk(params, pursuer, evader, cfg.game.scenario.event_mode, cfg.record_lookahead,
                                        on_step=on_step)
    steps["episode"] += e0
    episodes["episode"] += e0
    wall = time.perf_counter() - t0
    meta = {
        "chunk": i, "episodes": [e0, e0 + n], "steps": int(steps.batch_size[0]), "wall_s": wall,
        "decisions_per_s": 2 * int(steps.batch_size[0]) / max(wall, 1e-9),
        "outcomes": observed_counts(episodes["outcome"]),
    }
    try:
        _write_chunk(root, i, steps, episodes, meta)
    except OSError as e:  # one line naming the dataset, the file and what survived
        n_ok = len(completed_chunks(root))
        raise type(e)(
            e.errno, f"{e.strerror or e} while writing chunk {i} ({e.filename or 'a file'}); the {n_ok}"
            " complete chunk(s) are intact: fix the cause and rerun with --resume", str(root),
        ) from None
    return meta


def _run_chunks(cfg: GenerateConfig, root: Path, todo: list[int], T: int, backend: Any = None) -> None:
    from functools import partial

    from tqdm import tqdm

    from learngame.infra.scale import run_chunks

    bar = tqdm(total=len(todo) * T, unit="step", desc=f"generate {root.name}", disable=not cfg.progress,
               dynamic_ncols=True, smoothing=0.1)
    local = backend is None or backend.is_local

    def done(i: int, meta: dict[str, Any]) -> None:
        bar.update(T if not local else T - (bar.n - marks.pop()))
        bar.set_postfix(chunk=f"{i + 1}/{cfg.n_chunks}", dec_s=f"{meta['decisions_per_s']:.3g}")

    marks: list[int] = []

    def local_chunk(i: int) -> dict[str, Any]:
        marks.append(bar.n)
        return generate_chunk(cfg, root, i, on_step=lambda: bar.update(1))

    try:
        fn = local_chunk if local else partial(generate_chunk, cfg, root.resolve())
        run_chunks(fn, todo, backend, on_result=done, label=lambda i: f"chunk {i} of {root}")
    finally:
        bar.close()


def _write_summary(root: Path, cfg: GenerateConfig, repaired: list[int] | None = None) -> None:
    chunks = completed_chunks(root)
    metas = [json.loads((_chunk_dir(root, i) / "meta.json").read_text()) for i in chunks]
    outcomes: Counter = Counter()
    for m in metas:
        outcomes.update(m["outcomes"])
    wall = sum(m["wall_s"] for m in metas)
    steps = sum(m["steps"] for m in metas)
    summary = {
        "complete": len(chunks) == cfg.n_chunks,
        "chunks_done": len(chunks),
        "n_chunks": cfg.n_chunks,
        "episodes": sum(m["episodes"][1] - m["episodes"][0] for m in metas),
        "steps": steps,
        "outcomes": dict(outcomes),
        "wall_s": wall,
        "decisions_per_s": 2 * steps / wall if wall > 0 else None,
        "repaired_chunks": list(repaired or []),
    }
    write_json_atomic(root / "summary.json", summary)


