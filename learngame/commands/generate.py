"""``learngame generate``: expert-vs-expert datasets for distillation (see :mod:`trainers.generate`).

Writes chunked tensordict memmaps to ``--out`` (or the config's ``out``); a killed run loses at most the
chunk in flight and ``--resume`` finishes it. Prints the summary as one JSON line on stdout.
"""

from __future__ import annotations

import argparse
import json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", required=True, help="GenerateConfig YAML, e.g. configs/generate.yaml")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                   help="override a config value, e.g. --set episodes=256 --set game.evader.strategy=deceptive")
    from learngame.runs import add_output_arguments

    add_output_arguments(p, resumable=True, what="dataset folder", default="the config's out")
    p.add_argument("--max-chunks", type=int, metavar="K", help="stop after writing K chunks in this call")
    p.add_argument("--shard", metavar="K/N", default="0/1",
                   help="write only the chunks i with i %% N == K; start N processes (the 2nd..Nth with --resume) to fill one dataset")
    p.add_argument("--threads", type=int, metavar="N", help="torch.set_num_threads(N) for this run (default: learngame --threads, i.e. 1)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="tqdm progress bar with ETA on stderr (default: the config's progress)")
    from learngame.scale import add_backend_arguments

    add_backend_arguments(p, "chunks")


def run(args: argparse.Namespace) -> int:
    from learngame.scale import backend_from_args
    from trainers.generate import generate, load_generate_config

    overrides = list(args.overrides)
    if args.out is not None:
        overrides.append(f"out={json.dumps(str(args.out))}")
    if args.progress is not None:
        overrides.append(f"progress={'true' if args.progress else 'false'}")
    cfg = load_generate_config(args.config, overrides)
    backend = backend_from_args(args)
    if args.threads is not None:
        if args.threads < 1:
            raise ValueError(f"--threads: must be >= 1, got {args.threads}")
        import torch

        from learngame.threads import set_loop_threads

        torch.set_num_threads(args.threads)
        set_loop_threads(args.threads)  # the library's tiny-tensor loops follow the request too
    if args.max_chunks is not None and args.max_chunks < 0:
        raise ValueError(f"--max-chunks: must be >= 0, got {args.max_chunks}")
    try:
        k, n = (int(x) for x in args.shard.split("/"))
    except ValueError:
        raise ValueError(f"--shard: expected K/N (e.g. 1/2), got {args.shard!r}") from None
    from learngame.config import check_device
    from learngame.limits import check_generate
    from learngame.runs import claim_from_args

    check_device(cfg.resolved_device, "device" if cfg.device is not None else "game.device")
    check_generate(cfg)
    if args.overwrite:
        from trainers.generate import refuse_if_being_written

        refuse_if_being_written(cfg.out)  # a live writer's dataset is never deleted under it
    claim_from_args(args, "generate", resumable=True, dataset=True, out=cfg.out)
    root = generate(cfg, resume=args.resume, max_chunks=args.max_chunks, shard=(k, n), backend=backend)
    summary = json.loads((root / "summary.json").read_text())
    print(json.dumps({"out": str(root), **summary}))
    return 0
