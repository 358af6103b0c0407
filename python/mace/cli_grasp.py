"""``mace eval grasp`` and ``mace demo grasp`` (the trainings are in :mod:`mace.cli`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(
    train_sub: argparse._SubParsersAction,
    eval_sub: argparse._SubParsersAction,
    demo_sub: argparse._SubParsersAction,
) -> None:
    """Add the grasping domain's subcommands."""
    del train_sub  # `mace train airplanes[-cvae]` share the VAE trainer's parser (mace.cli)
    e = eval_sub.add_parser(
        "grasp",
        help="shape from grasping: prior vs MACE vs CVAE on held-out airplanes",
        description=(
            "On held-out procedural airplanes and the default and ood finger layouts: the "
            "shipped prior, MACE (seed schedule T=2500, N=256, K=32, batch 128, Adam 2e-4, "
            "q=1/16) and the CVAE baseline; mean score and Chamfer (k=1) of the samples to "
            "the ground truth, and time per inference, mean ± std over the objects."
        ),
    )
    e.add_argument("--objects", type=int, default=20, help="held-out airplanes (default 20)")
    e.add_argument("--layouts", nargs="+", default=["default", "ood"], choices=["default", "ood"])
    e.add_argument("--samples", type=int, default=64, help="samples per method and object")
    e.add_argument("--steps", type=int, default=2500, help="tuning steps (default 2500)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--json", default=None, help="also write the results to this JSON file")
    e.add_argument("--no-progress", action="store_true")
    e.set_defaults(func=_cmd_eval)

    d = demo_sub.add_parser(
        "grasp",
        help="shape from grasping: tune the airplanes prior to one grasp",
        description=(
            "Grasp a held-out airplane with 5 fingers, tune the shipped airplanes prior to the "
            "contacts with the seed's schedule, compare with the prior and the CVAE baseline, "
            "print the table and write PNG figures."
        ),
    )
    d.add_argument("--ood", action="store_true", help="the out-of-distribution finger layout")
    d.add_argument("--seed", type=int, default=0, help="object and tuning seed (default 0)")
    d.add_argument("--out", default="mace-demo/grasp", help="figure folder (default %(default)s)")
    d.add_argument("--steps", type=int, default=2500, help="tuning steps (default 2500)")
    d.add_argument("--no-progress", action="store_true")
    d.set_defaults(func=_cmd_demo)


def _missing(err: FileNotFoundError) -> int:
    import sys

    print(f"mace: {err}", file=sys.stderr)
    return 2


def _cmd_eval(args: argparse.Namespace) -> int:
    from mace.grasping import evaluate, format_table

    try:
        r = evaluate(
            args.objects,
            tuple(args.layouts),
            samples=args.samples,
            steps=args.steps,
            seed=args.seed,
            progress=not args.no_progress,
        )
    except FileNotFoundError as err:
        return _missing(err)
    for layout, table in r["summary"].items():
        title = f"\ngrasp, {layout} fingers: {r['objects']} airplanes × {r['samples']} samples"
        print(format_table(table, title))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(r, indent=1))
        print(f"\nwrote {args.json}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from mace.grasping import demo

    try:
        demo(
            ood=args.ood,
            seed=args.seed,
            out=args.out,
            steps=args.steps,
            progress=not args.no_progress,
        )
    except FileNotFoundError as err:
        return _missing(err)
    return 0
