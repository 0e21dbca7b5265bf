"""``learngame rcs-field``: contour plot of the RCS norm ``||S_gamma||`` around the nominal obstacle (Fig. RCS_norm).

The field is evaluated by :func:`learngame.plotting.rcs.rcs_norm_field` (which calls
:func:`learngame.game.sensitivity.pursuer_rcs` on a batched grid) for the scenario of ``--config`` at
time ``--t``. ``--compare`` draws the paper's two panels: both velocity components uncertain vs only
the first one; ``--models`` picks arbitrary models, e.g. ``--models "rho_1,rho_2;rho_1;rho_2"``.

Like every command it writes a run directory (``--out DIR``, default ``runs/rcs-field-<timestamp>``):
``rcs_field.png``, ``field.json`` (``t``, the models and each panel's maximum norm outside the obstacle),
the resolved ``config.yaml`` and ``meta.json``.
"""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="GameConfig YAML (default: the built-in defaults)")
    p.add_argument("--t", type=float, required=True, metavar="T", help="time since t_0 (the paper uses t = 10)")
    from learngame.infra.runs import add_output_arguments

    add_output_arguments(p, default="runs/rcs-field-<timestamp>")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                   help="override a config value, e.g. --set scenario.r_o=0.5 (repeatable)")
    p.add_argument("--compare", action="store_true",
                   help="two panels as Fig. RCS_norm: both components uncertain vs only the first")
    p.add_argument("--models", metavar="M1;M2;...",
                   help="uncertainty models, one panel each, e.g. 'rho_1,rho_2;rho_1' (default: the scenario's)")
    p.add_argument("--grid", type=int, default=201, help="grid points per axis (default 201)")
    p.add_argument("--half-width", type=float, default=None, help="half side of the window (default 4 r_o)")
    p.add_argument("--json", action="store_true",
                   help="print field.json plus {run_dir, path} as one JSON object on stdout")


def parse_models(text: str | None) -> list[tuple[str, ...]] | None:
    """``"rho_1,rho_2;rho_1"`` -> ``[("rho_1", "rho_2"), ("rho_1",)]``."""
    if text is None:
        return None
    models = [tuple(n.strip() for n in m.split(",") if n.strip()) for m in text.split(";") if m.strip()]
    if not models or any(not m for m in models):
        raise ValueError(f"--models: expected e.g. 'rho_1,rho_2;rho_1', got {text!r}")
    return models


def run(args: argparse.Namespace) -> int:
    from learngame.game.config import load_game_config

    if args.compare and args.models:
        raise ValueError("--compare: give either --compare or --models, not both")
    if args.out is not None and args.out.lower().endswith((".png", ".pdf", ".svg")):
        raise ValueError(f"--out: a run directory, not an image ({args.out!r}); the figure is <DIR>/rcs_field.png")
    cfg = load_game_config(args.config, args.overrides)
    models = parse_models(args.models)
    from learngame.infra.runs import claim_from_args
    from learngame.limits import check_grid

    n_panels = 2 if args.compare else len(models or [()])
    check_grid(args.grid, n_panels)  # before any allocation: one line with the memory estimate
    out = claim_from_args(args, "rcs-field")

    from learngame.infra.runs import RunDir
    from learngame.plotting.rcs import compare_models, plot_rcs_field, rcs_norm_field

    if args.compare:
        models = compare_models(cfg.scenario)
    models = models or [tuple(cfg.scenario.uncertainty)]
    maxima = []
    for m in models:  # also validates t, grid and the models before a run directory exists
        f = rcs_norm_field(cfg.scenario, args.t, args.grid, args.half_width, m)
        maxima.append(float(f["norm"][~f["inside"]].max(initial=0.0)))
    with RunDir("rcs-field", out=out, config=cfg, seed=cfg.seed, device="cpu") as rd:
        path = plot_rcs_field(cfg.scenario, args.t, rd.path("rcs_field.png"), grid=args.grid,
                              half_width=args.half_width, models=models)
        field = {"t": args.t, "models": [list(m) for m in models], "max_norm": maxima, "grid": args.grid,
                 "figure": path.name}
        rd.write_json("field.json", field)
        rd.meta["figures"] = [path.name]
    if args.json:
        print(json.dumps({"run_dir": str(rd.root), "path": str(path), **field}))
    else:
        print(f"wrote {path}", file=sys.stdout)
    return 0
