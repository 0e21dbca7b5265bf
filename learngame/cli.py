"""``learngame`` command line: one subcommand per module in :mod:`learngame.commands`.

User mistakes (bad config keys, missing files, unknown strategies, an output folder holding another run, work
too large for this machine) and OS errors (a full disk, a read-only folder: the line names the path) print
one line on stderr and exit with status 2; Ctrl-C prints one line and exits with 130. There is no traceback
unless ``LEARNGAME_DEBUG=1``. A run directory of a failed or interrupted command says so in its
``meta.json`` (``status``), or is removed when nothing but its config had been written
(:func:`learngame.infra.runs.fail_active`).

Start-up stays cheap: this module imports neither torch nor any command module. ``learngame --help`` lists
the commands from :data:`COMMANDS`; only the command that runs (or whose ``--help`` is asked for) is
imported, and the command modules import torch only after the config has loaded, so ``--help`` and
config errors answer in well under a second.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys

from learngame.infra.config import ConfigError, one_line
from learngame.infra.scale import (
    ChunkFailedError,  # no Ray import: learngame.infra.scale loads Ray only for --backend ray
)

DESCRIPTION = (
    "learngame: learned strategies for the pursuit-evasion game with an uncertain moving obstacle "
    "(Comandur, Vechalapu, Makkapati, Tsiotras, Hutchinson). Run `learngame COMMAND --help` for a command's options."
)
EPILOG = (
    "Every command takes --set key=value overrides; an error is one line on stderr (exit 2), Ctrl-C exits 130. "
    "The first use of the RHC experts compiles their numba solvers once per install (`learngame compile` "
    "does it up front)."
)

# subcommand name -> module under learngame.commands exposing add_arguments(parser) and run(args) -> int
COMMANDS = {
    "simulate": ("simulate", "run one episode or a batch and write trajectory, outcome and figures"),
    "rcs-field": ("rcs_field", "plot the RCS-norm field around the nominal obstacle (Fig. RCS_norm)"),
    "reproduce-paper": ("reproduce_paper", "run the paper's eight simulations and write the comparison table"),
    "generate": ("generate", "generate expert-vs-expert datasets for distillation"),
    "distill": ("distill", "distil neural policies from the experts (BC / DAgger)"),
    "evaluate": ("evaluate", "evaluate strategies against each other (paired, Monte Carlo, intervals, report)"),
    "finetune": ("finetune", "fine-tune distilled policies through differentiable rollouts (RCS risk penalty)"),
    "pipeline": ("pipeline", "generate -> distill -> fine-tune -> evaluate from one config (checkpoints + report)"),
    "exploit": ("exploit", "best responses to a strategy (learned / planned) and its exploitability, paired intervals"),
    "export": ("export", "export a policy checkpoint as an ONNX / TorchScript / torch.export program"),
    "configs": ("configs", "list the shipped configs and checkpoints (names usable as --config / checkpoint:)"),
    "compile": ("compile", "compile the RHC experts' numba solvers now (once per install; otherwise at first use)"),
}

RESUMABLE = {"generate", "distill", "pipeline"}
"""Commands whose interrupted runs ``--resume`` continues (named in the Ctrl-C line)."""


def _available(module: str) -> bool:
    """Whether ``learngame.commands.<module>`` ships in this build (found without importing it)."""
    return importlib.util.find_spec(f"learngame.commands.{module}") is not None


def build_parser(command: str | None = "*") -> argparse.ArgumentParser:
    """The parser; the arguments of ``command`` only (``"*"``: every command, ``None``: none) are added.

    Adding a command's arguments imports its module, so :func:`main` passes the one command it runs.
    """
    parser = argparse.ArgumentParser(prog="learngame", description=DESCRIPTION, epilog=EPILOG)
    parser.add_argument(
        "--threads", dest="global_threads", type=int, default=None, metavar="N",
        help="torch intra-op threads (default 1 unless OMP_NUM_THREADS is set: the games' tensors are small, "
        "and extra threads mostly add contention)",
    )
    parser.add_argument(
        "--max-hours", dest="max_hours", type=float, default=None, metavar="H",
        help="refuse work estimated to take longer than H hours (default 24; LEARNGAME_MAX_HOURS)",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module, help_text) in COMMANDS.items():
        if not _available(module):
            continue  # command not shipped in this build
        p = sub.add_parser(name, help=help_text, description=help_text)
        if command == "*" or command == name:
            mod = importlib.import_module(f"learngame.commands.{module}")
            mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


def _command_in(argv: list[str]) -> str | None:
    """The subcommand named in ``argv`` (skipping the global options), or ``None``."""
    it = iter(argv)
    for tok in it:
        if tok in ("--threads", "--max-hours"):
            next(it, None)
        elif tok in COMMANDS:
            return tok
        elif not tok.startswith("-"):
            return None
    return None


def _set_threads(requested: int | None) -> None:
    """``--threads N``, else one thread unless ``OMP_NUM_THREADS`` is set.

    Before torch is imported the count goes to ``OMP_NUM_THREADS`` (torch and MKL read it when they start),
    so the CLI does not pay for importing torch before it knows the config is valid.
    """
    if requested is None and os.environ.get("OMP_NUM_THREADS"):
        return
    n = max(1, requested or 1)
    if "torch" in sys.modules:
        import torch

        torch.set_num_threads(n)
    else:
        os.environ["OMP_NUM_THREADS"] = str(n)
    if requested is not None:
        from learngame.infra.threads import set_loop_threads

        set_loop_threads(n)  # the library's tiny-tensor loops follow an explicit request too


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_in(argv))
    args = parser.parse_args(argv)
    _set_threads(args.global_threads)
    if args.max_hours is not None:
        if not args.max_hours > 0:
            print(f"learngame: error: --max-hours: must be > 0, got {args.max_hours}", file=sys.stderr)
            return 2
        os.environ["LEARNGAME_MAX_HOURS"] = str(args.max_hours)
    from learngame.infra import runs

    runs.set_command(args.command)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt as e:
        if os.environ.get("LEARNGAME_DEBUG"):
            raise
        done = runs.fail_active(e)
        print(f"learngame {args.command}: {interrupted_line(args, done)}", file=sys.stderr)
        return 130
    except (ConfigError, OSError, ValueError, KeyError, ChunkFailedError) as e:
        done = runs.fail_active(e)
        if os.environ.get("LEARNGAME_DEBUG"):
            raise
        line = error_line(e)
        if isinstance(e, OSError) and e.filename is None and done:  # name at least the folder being written
            line += f" (while writing into {done[0][0]})"
        print(f"learngame {args.command}: error: {line}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        done = runs.fail_active(e)
        from learngame.infra.fsutil import is_torch_write_failure

        if os.environ.get("LEARNGAME_DEBUG") or not is_torch_write_failure(e):
            raise
        where = f" into {done[0][0]}" if done else ""
        print(f"learngame {args.command}: error: torch could not write a file{where} (disk full or not writable?):"
              f" {one_line(e, 200)}", file=sys.stderr)
        return 2
    except BaseException as e:  # a bug: the traceback follows, but the run still says it failed
        runs.fail_active(e)
        raise
    finally:
        runs.set_command(None)


def interrupted_line(args: argparse.Namespace, done: list) -> str:
    """The Ctrl-C line: what was kept and how to go on."""
    resumable = args.command in RESUMABLE and not getattr(args, "evaluate", None)
    kept = [str(p) for p, what in done if what != "removed"]
    if args.command == "pipeline":
        kept = kept[::-1]  # the pipeline's own folder (the oldest run), not the stage's run inside it
    if resumable and (kept or not done):  # generate keeps no run directory: its --resume starts or continues
        return "interrupted; --resume continues" + (f" ({kept[0]})" if kept else "")
    if kept:
        return f"interrupted; the partial run in {kept[0]} is marked interrupted (rerun with --overwrite)"
    return "interrupted; nothing was written"


def error_line(e: BaseException) -> str:
    """The one line printed for a user-facing error: OS errors name the path, long messages are cut."""
    if isinstance(e, OSError) and e.strerror:
        where = e.filename if e.filename is not None else ""
        msg = f"{where}: {e.strerror}" if where else e.strerror
        if e.filename2 is not None:
            msg += f" (-> {e.filename2})"
    elif isinstance(e, KeyError) and e.args:
        msg = str(e.args[0])  # str(KeyError) adds quotes around the message
    else:
        msg = str(e)
    return one_line(msg or e.__class__.__name__)


if __name__ == "__main__":
    sys.exit(main())
