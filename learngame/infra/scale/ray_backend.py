"""The Ray side of :func:`learngame.infra.scale.run_chunks`: one plain Ray task per chunk (imported only for ``ray``).

Why plain tasks, not torchrl's Ray collector: the collector streams frames of a policy-driven env to a
trainer; our chunks are whole batched closed-loop games of two experts under the referee whose output is a
file (a dataset chunk), a relabelled batch or an evaluation group, each fixed by ``(seed, index)``. A task per
chunk keeps the per-chunk function identical to the local one (so equality holds by construction) and gives
Ray's retry of a task whose worker died for free (``docs/scaling.md``).

Faults: a task whose worker process dies (killed, OOM, node lost) is resubmitted by Ray up to
``Backend.max_retries`` times; after that the driver raises :class:`ChunkFailedError` naming the chunk. An
exception raised by the chunk function itself is not retried (it is deterministic). Either way the other chunks
still run to the end (their work is kept: a dataset chunk on disk, for ``--resume``) and then the first failure
is raised, naming the chunk and the others that failed; only Ctrl-C cancels the chunks in flight.
``LEARNGAME_RAY_FAULT`` injects a worker death for the tests.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from typing import Any

import ray

from learngame.infra.config import ConfigError
from learngame.infra.scale import Backend, ChunkFailedError

FAULT_ENV = "LEARNGAME_RAY_FAULT"
"""Fault injection (tests): JSON ``{"label": "chunk 1 of DIR", "dir": DIR, "times": 1}`` makes the worker
running that chunk ``os._exit(1)`` on its first ``times`` attempts (counted in files under ``dir``); with
``"hang": S`` it first sleeps ``S`` seconds (a driver can be killed meanwhile). Read by the driver at submit
time and handed to the task, so it needs no environment on the workers."""

PASS_THROUGH = (ConfigError, OSError, ValueError, KeyError)
"""Exceptions of the chunk function re-raised as they are (the CLI prints them as one line)."""


def ensure_ray(backend: Backend) -> None:
    """Join ``backend.address`` or start a local instance with ``backend.num_cpus`` CPUs (once per process)."""
    if ray.is_initialized():
        return
    kw: dict[str, Any] = {"include_dashboard": False, "logging_level": "WARNING", "log_to_driver": True}
    if backend.address is not None:
        ray.init(address=backend.address, **kw)
    else:
        ray.init(num_cpus=backend.num_cpus, **kw)


def _set_threads(n: int) -> None:
    """One worker, ``n`` CPUs: torch's intra-op pool, the library's loops and numba get exactly ``n`` threads."""
    import torch

    from learngame.infra.threads import set_loop_threads

    torch.set_num_threads(n)
    set_loop_threads(n)
    try:  # the experts' numba kernels are serial today; keep it so if one ever uses prange
        import numba

        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    except ImportError:  # pragma: no cover - numba is a dependency
        pass


def _maybe_die(label: str, fault: str | None) -> None:
    if not fault:
        return
    spec = json.loads(fault)
    if spec.get("label") != label:
        return
    path = os.path.join(spec["dir"], "attempts_" + label.replace(" ", "_").replace("/", "_"))
    with open(path, "a") as f:
        f.write("x")
    with open(path) as f:
        attempts = len(f.read())
    if attempts <= int(spec.get("times", 1)):
        if spec.get("hang"):
            import time

            time.sleep(float(spec["hang"]))
        os._exit(1)  # as if the worker had been killed


@ray.remote
def _run_one(fn: Callable[[Any], Any], item: Any, label: str, threads: int, fault: str | None, cwd: str) -> Any:
    _set_threads(threads)
    if os.path.isdir(cwd):  # relative paths (--out, checkpoint:PATH) mean what they meant to the driver,
        os.chdir(cwd)  # on every node that mounts the driver's working directory at the same path
    _maybe_die(label, fault)
    return fn(item)


def run_ray(
    fn: Callable[[Any], Any], items: Sequence[Any], backend: Backend,
    on_result: Callable[[Any, Any], None] | None, label: Callable[[Any], str],
) -> list[Any]:
    """Submit one task per item, collect results as they finish; see the module docstring for faults."""
    ensure_ray(backend)
    if not items:
        return []
    fn_ref = ray.put(fn)  # shipped to the object store once, not once per task
    fault = os.environ.get(FAULT_ENV)
    task = _run_one.options(num_cpus=backend.cpus_per_task, max_retries=backend.max_retries, retry_exceptions=False)
    cwd = os.getcwd()
    refs = {task.remote(fn_ref, item, label(item), backend.cpus_per_task, fault, cwd): k for k, item in enumerate(items)}
    results: dict[int, Any] = {}
    failed: list[tuple[str, BaseException]] = []
    pending = list(refs)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                k = refs[ref]
                try:
                    results[k] = _get(ref, label(items[k]), backend)
                except (ChunkFailedError, *PASS_THROUGH) as e:  # drain: the chunks in flight finish and are kept
                    failed.append((label(items[k]), e))
                    continue
                if on_result is not None:
                    on_result(items[k], results[k])
    except BaseException:
        for ref in pending:  # Ctrl-C or a failing driver callback: stop the rest now
            ray.cancel(ref, force=True)
        raise
    if failed:
        raise _first_failure(failed, len(items))
    return [results[k] for k in range(len(items))]


def _first_failure(failed: list[tuple[str, BaseException]], n: int) -> BaseException:
    """The first failed chunk's error; a :class:`ChunkFailedError` also says how many chunks finished and
    which others failed (the library's one-line errors are re-raised as they are).

    A failure does not cancel the other chunks: each is a whole unit of work (a written dataset chunk, an
    evaluation group) that a cancel would throw away (``--resume`` keeps only complete chunks).
    """
    err = failed[0][1]
    if not isinstance(err, ChunkFailedError):
        return err
    others = f"; also failed: {', '.join(w for w, _ in failed[1:])}" if len(failed) > 1 else ""
    return ChunkFailedError(f"{err} [{n - len(failed)} of {n} chunks finished{others}]")


def _get(ref: Any, what: str, backend: Backend) -> Any:
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as e:  # the chunk function raised
        cause = e.cause if isinstance(getattr(e, "cause", None), BaseException) else None
        if isinstance(cause, PASS_THROUGH):
            raise cause from None
        msg = str(cause or e).strip().splitlines()
        raise ChunkFailedError(f"{what} failed in its Ray worker: {type(cause or e).__name__}: "
                               f"{msg[-1] if msg else ''}") from None
    except ray.exceptions.RayError as e:  # the worker (or its node) died on every attempt
        raise ChunkFailedError(
            f"{what}: its Ray worker died on all {backend.max_retries + 1} attempts ({type(e).__name__}); "
            "the chunks already complete are kept: fix the cause and rerun with --resume"
        ) from None
