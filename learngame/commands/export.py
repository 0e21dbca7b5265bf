"""``learngame export CHECKPOINT --format onnx|torchscript|exported --out FILE``: a self-contained policy program.

The program maps the player's packed information set (float64 ``[B, D]``, layout in
:mod:`learngame.policies.packing`) to the world-frame unit heading ``[B, 2]``; features, normalisation and
network are all inside it (:mod:`learngame.policies.export`). The checkpoint's header (provenance,
architecture, training config, metrics) and the SHA-256 of the checkpoint file and of its header go into
the file's metadata. ``CHECKPOINT`` is a path or the name of a shipped checkpoint (``learngame configs``).

Before it reports success the command runs the written file (ONNX Runtime for ``onnx``) on held-out
information sets and compares it with ``PolicyStrategy.act``: the line printed gives the largest difference
of the unit headings (``--no-check`` skips it). ``--json`` prints the summary as one JSON object.
"""

from __future__ import annotations

import argparse
import json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", metavar="CHECKPOINT", help="policy checkpoint (.pt path or shipped name)")
    p.add_argument("--format", required=True, choices=["onnx", "torchscript", "exported"], dest="fmt",
                   help="onnx (ONNX Runtime), torchscript (torch.jit) or exported (torch.export .pt2)")
    p.add_argument("--out", required=True, metavar="FILE", help="file to write (atomically)")
    p.add_argument("--no-check", dest="check", action="store_false",
                   help="skip running the written program against the checkpoint's act on held-out states")
    p.add_argument("--check-states", type=int, default=256, metavar="N",
                   help="held-out information sets of the check (default 256)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def parity(checkpoint: str, program, n: int = 256, seed: int = 20261) -> float:
    """Largest |program - act| of the unit heading on ``n`` held-out information sets (mid-game states)."""
    import torch

    from learngame.game.config import DistributionConfig, ScenarioConfig
    from learngame.game.info import evader_info, info_for, pursuer_info
    from learngame.game.referee import initial_state, referee_step
    from learngame.game.scenario import sample_params
    from learngame.policies.checkpoint import load_policy
    from learngame.strategies.base import Flee, PurePursuit

    pol = load_policy(checkpoint)
    params = sample_params(DistributionConfig(Q=(0.0, 2.5)), ScenarioConfig(), n, torch.Generator().manual_seed(seed))
    state = initial_state(params)
    for _ in range(6):
        state = referee_step(state, params, PurePursuit()(pursuer_info(state, params)), Flee()(evader_info(state, params)))
    info = info_for(pol.player, state, params)
    speed = (info["u_c"] if pol.player == "pursuer" else info["v_c"]).unsqueeze(-1)
    want = pol.act(info)["action"] / speed
    got = program.act(info)["action"] / speed
    return float((got - want).abs().max())


def run(args: argparse.Namespace) -> int:
    from learngame.infra.config import ConfigError
    from learngame.policies.checkpoint import resolve_checkpoint
    from learngame.policies.export import SUFFIXES, export_policy, file_sha256, load_exported

    src = resolve_checkpoint(args.checkpoint)
    if args.check_states < 1:
        raise ConfigError(f"--check-states: must be >= 1, got {args.check_states}")
    out = export_policy(src, args.fmt, args.out)
    summary = {"file": str(out), "format": args.fmt, "checkpoint": str(src), "sha256": file_sha256(out),
               "bytes": out.stat().st_size}
    if args.check:
        prog = load_exported(out, threads=1)
        summary["player"] = prog.player
        summary["max_abs_diff_vs_act"] = parity(str(src), prog, args.check_states)
        summary["check_states"] = args.check_states
    if args.json:
        print(json.dumps(summary))
    else:
        line = f"wrote {out} ({args.fmt}, {summary['bytes']} bytes, sha256 {summary['sha256'][:16]}...)"
        if "max_abs_diff_vs_act" in summary:
            line += f"; max |heading - act| on {args.check_states} held-out states: {summary['max_abs_diff_vs_act']:.2e}"
        if out.suffix != SUFFIXES[args.fmt]:
            line += f" (the usual suffix for {args.fmt} is {SUFFIXES[args.fmt]})"
        print(line)
    return 0
