"""Where seeded chunks of work run: in this process (``local``) or as Ray tasks (``ray``).

Expert generation, DAgger relabelling and evaluation are maps over independent items (dataset chunks,
rollout batches, evaluation groups) whose results depend only on the item and the seed. :func:`run_chunks`
runs one such map on a :class:`Backend`; both backends call the very same per-item function, so the results
are the same bit for bit whichever runs them. Ray is optional (``pip install -e ".[ray]"``) and imported only
when ``backend="ray"`` is asked for (:mod:`learngame.scale.ray_backend`). See ``docs/scaling.md``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from learngame.config import ConfigError

T = TypeVar("T")
R = TypeVar("R")

BACKENDS = ("local", "ray")
PROBE_TIMEOUT_S = 3.0
"""How long ``--ray-address HOST:PORT`` may take to accept a TCP connection before it is refused."""
RAY_MISSING = 'backend ray: Ray is not installed in this environment; install it with pip install -e ".[ray]"'


class ChunkFailedError(RuntimeError):
    """A chunk could not be computed (its worker kept dying, or it raised); the message names the chunk."""


@dataclass
class Backend:
    """Which engine runs the chunks, and how it reaches its workers."""

    name: str = "local"
    """``local``: every chunk in this process, one after the other; ``ray``: one Ray task per chunk."""
    address: str | None = None
    """Ray cluster to join (``auto``, ``ray://HOST:10001``, ``HOST:6379``); ``None`` starts a local instance
    (or reuses the one already initialised in this process)."""
    num_cpus: int | None = None
    """CPUs of the local instance Ray starts (``None``: all of this machine's); ignored with ``address``."""
    cpus_per_task: int = 1
    """CPUs reserved per task; the worker sets torch's (and numba's) threads to exactly this many."""
    max_retries: int = 3
    """Times a chunk is retried after its worker process died (then :class:`ChunkFailedError` names it)."""

    def validate(self) -> None:
        if self.name not in BACKENDS:
            raise ConfigError(f"backend: expected one of {', '.join(BACKENDS)}, got {self.name!r}")
        if self.num_cpus is not None and self.num_cpus < 1:
            raise ConfigError(f"ray_num_cpus: must be >= 1, got {self.num_cpus}")
        if self.cpus_per_task < 1:
            raise ConfigError(f"cpus_per_task: must be >= 1, got {self.cpus_per_task}")
        if self.max_retries < 0:
            raise ConfigError(f"max_retries: must be >= 0, got {self.max_retries}")
        if self.name == "local" and (self.address is not None or self.num_cpus is not None):
            raise ConfigError("--ray-address/--ray-num-cpus: only with --backend ray")

    @property
    def is_local(self) -> bool:
        return self.name == "local"


LOCAL = Backend()


def run_chunks(
    fn: Callable[[T], R],
    items: Sequence[T],
    backend: Backend | None = None,
    on_result: Callable[[T, R], None] | None = None,
    label: Callable[[T], str] = lambda item: f"chunk {item}",
) -> list[R]:
    """``[fn(item) for item in items]`` on ``backend``; results in the order of ``items``.

    ``on_result(item, result)`` is called in this (the driver's) process as each result arrives (local: in
    order; Ray: in completion order), e.g. to advance a progress bar. ``fn`` must be picklable for Ray (a
    module-level function or a :func:`functools.partial` of one) and must not depend on which process runs it.
    A chunk whose worker dies is retried ``backend.max_retries`` times; an exception raised by ``fn`` is not
    retried (it would raise again) and both end in :class:`ChunkFailedError` naming the chunk (``label``),
    except the library's own one-line errors (``ConfigError``, ``OSError``, ``ValueError``), re-raised as is.
    """
    backend = backend or LOCAL
    backend.validate()
    items = list(items)
    if backend.is_local:
        out = []
        for item in items:
            res = fn(item)
            if on_result is not None:
                on_result(item, res)
            out.append(res)
        return out
    from learngame.scale.ray_backend import run_ray

    return run_ray(fn, items, backend, on_result, label)


def add_backend_arguments(p: argparse.ArgumentParser, what: str = "chunks") -> None:
    """``--backend``, ``--ray-address``, ``--ray-num-cpus``, ``--ray-max-retries`` on a CLI command."""
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help=f"where the {what} run: local (this process, default) or ray (one Ray task each; same results)")
    p.add_argument("--ray-address", metavar="ADDR", default=None,
                   help="Ray cluster to join (auto: the one started with `ray start`); default: start a local one")
    p.add_argument("--ray-num-cpus", type=int, metavar="N", default=None,
                   help="CPUs of the local Ray instance (default: all); each task uses one")
    p.add_argument("--ray-max-retries", type=int, metavar="K", default=3,
                   help="retries of a chunk whose Ray worker died (default 3)")


def backend_from_args(args: argparse.Namespace) -> Backend:
    """The :class:`Backend` of :func:`add_backend_arguments`'s flags (validated; Ray checked importable)."""
    b = Backend(name=args.backend, address=args.ray_address, num_cpus=args.ray_num_cpus,
                max_retries=args.ray_max_retries)
    b.validate()
    if not b.is_local:
        require_ray()
        if b.address is not None:
            probe_address(b.address)
    return b


def probe_address(address: str, timeout: float = PROBE_TIMEOUT_S) -> None:
    """One-line :class:`ConfigError` unless ``HOST:PORT`` (or ``ray://HOST:PORT``) accepts a TCP connection
    within ``timeout`` s (Ray itself retries an unreachable address for minutes). ``auto`` is left to Ray,
    which answers at once when no cluster runs here."""
    import socket

    if address == "auto":
        return
    hostport = address.split("://", 1)[-1].rstrip("/")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise ConfigError(f"--ray-address: expected auto, HOST:PORT or ray://HOST:PORT, got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as e:
        why = "timed out" if isinstance(e, TimeoutError) else (e.strerror or type(e).__name__)
        raise ConfigError(f"--ray-address {address}: nothing answers at {host}:{port} within {timeout:.0f} s ({why});"
                          " start the cluster with `ray start --head` or leave --ray-address out for a local Ray") from None


def require_ray() -> Any:
    """The ``ray`` module, or a one-line :class:`ConfigError` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError(RAY_MISSING) from None
    return ray
