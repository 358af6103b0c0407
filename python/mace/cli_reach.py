"""Command line of the inverse-kinematics domain: ``mace train panda-ik``,
``mace eval reach`` and ``mace demo reach``."""

from __future__ import annotations

import argparse

SCENES = ("wall", "window", "box")


def register(
    train_sub: argparse._SubParsersAction,
    eval_sub: argparse._SubParsersAction,
    demo_sub: argparse._SubParsersAction,
) -> None:
    """Add the reach domain's subcommands to ``mace train``, ``mace eval``, ``mace demo``."""
    _add_train(train_sub)
    _add_eval(eval_sub)
    _add_demo(demo_sub)


# ---------------------------------------------------------------- train


def _add_train(train_sub: argparse._SubParsersAction) -> None:
    from mace.ik_training import IKTrainConfig

    d = IKTrainConfig()
    p = train_sub.add_parser(
        "panda-ik",
        help="train the autoregressive inverse-kinematics prior of the Panda",
        description=(
            "Train the autoregressive IK prior (per joint a 2-component Gaussian mixture from "
            "a 5x200 LeakyReLU MLP) by maximum likelihood on (q, ee(q)) pairs, q uniform "
            "within the limits, self- and floor-collision-free. Writes OUT/checkpoint.pt, "
            "OUT/history.json, OUT/summary.json and the float16 export OUT/panda-ik.pt "
            "(copy it with --export)."
        ),
    )
    p.add_argument("--out", default="runs/panda-ik", help="output folder (default %(default)s)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--iterations", type=int, default=d.iterations)
    p.add_argument("--n-train", type=int, default=d.n_train)
    p.add_argument("--n-heldout", type=int, default=d.n_heldout)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--warmup", type=int, default=d.warmup)
    p.add_argument("--final-lr-fraction", type=float, default=d.final_lr_fraction)
    p.add_argument("--hidden", type=int, default=d.hidden)
    p.add_argument("--layers", type=int, default=d.layers)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--threads", type=int, default=d.threads)
    p.add_argument("--checkpoint-every", type=float, default=d.checkpoint_every_s, help="seconds")
    p.add_argument("--log-every", type=int, default=d.log_every, help="iterations")
    p.add_argument("--export", default=None, help="also copy the float16 weights to this path")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)


def _cmd_train(args: argparse.Namespace) -> int:
    import shutil

    from mace.ik_training import IKTrainConfig, train_ik

    config = IKTrainConfig(
        n_train=args.n_train,
        n_heldout=args.n_heldout,
        batch_size=args.batch_size,
        iterations=args.iterations,
        lr=args.lr,
        warmup=args.warmup,
        final_lr_fraction=args.final_lr_fraction,
        hidden=args.hidden,
        layers=args.layers,
        seed=args.seed,
        threads=args.threads,
        checkpoint_every_s=args.checkpoint_every,
        log_every=args.log_every,
    )
    print(f"mace train panda-ik: {config}", flush=True)
    try:
        result = train_ik(config, args.out, resume=args.resume, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"stopped; continue with: mace train panda-ik --out {args.out} --resume", flush=True)
        return 130
    print(
        f"done: {len(result.history)} iterations, {result.train_time_s / 60:.1f} min, "
        f"{result.train_time_s / max(len(result.history), 1):.3f} s/it, final nll "
        f"{result.final_loss:.4f}, held-out log-likelihood {result.heldout_log_likelihood}",
        flush=True,
    )
    if args.export:
        shutil.copyfile(f"{args.out}/panda-ik.pt", args.export)
        print(f"copied weights to {args.export}", flush=True)
    return 0


# ---------------------------------------------------------------- eval / demo


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", choices=SCENES, default="wall", help="default %(default)s")
    p.add_argument(
        "--steps", type=int, default=None, help="tuning steps (default: the seed's schedule)"
    )
    p.add_argument("--batches", type=int, default=20, help="evaluation batches (default 20)")
    p.add_argument(
        "--batch-size", type=int, default=4096, help="configurations per batch (default 4096)"
    )
    p.add_argument(
        "--restarts", type=int, default=100, help="numerical solver restarts (default 100)"
    )
    p.add_argument("--seed", type=int, default=0, help="default 0")
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (default 1: on a busy 2-core CPU two threads ran 3-6x slower)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _threads(args: argparse.Namespace) -> None:
    import torch

    if args.threads and args.threads > 0:
        torch.set_num_threads(args.threads)


def _add_eval(eval_sub: argparse._SubParsersAction) -> None:
    p = eval_sub.add_parser(
        "reach",
        help="inverse kinematics around obstacles: the paper's Table-2 protocol",
        description=(
            "Tune the shipped panda-ik prior to a scene with the seed's schedule (wall/window: "
            "T=1500, N=64, K=4, Adam 2e-5, q=1/16; box: T=500, N=4096, K=4, Adam 1e-4, "
            "q=1/128), then compare prior, tuned model, a numerical IK solver with random "
            "restarts and MACE + refinement on 20 batches of 4096 configurations."
        ),
    )
    _common(p)
    p.add_argument("--refine-starts", type=int, default=4, help="default 4")
    p.add_argument("--tol", type=float, default=1e-3, help="solver tolerance, m (default 1e-3)")
    p.set_defaults(func=_cmd_eval)


def _cmd_eval(args: argparse.Namespace) -> int:
    from mace.reach_eval import evaluate

    _threads(args)
    evaluate(
        args.scene,
        steps=args.steps,
        batches=args.batches,
        batch_size=args.batch_size,
        restarts=args.restarts,
        refine_starts=args.refine_starts,
        tol=args.tol,
        seed=args.seed,
        progress=not args.no_progress,
    )
    return 0


def _add_demo(demo_sub: argparse._SubParsersAction) -> None:
    p = demo_sub.add_parser(
        "reach",
        help="inverse kinematics around obstacles: tune the panda-ik prior to a scene",
        description=(
            "Run `mace eval reach` on one scene and write PNG figures: the arm in a few of "
            "the best configurations of the prior and of the tuned model, with the "
            "obstacles, and the score curve."
        ),
    )
    _common(p)
    p.add_argument("--out", default="mace-demo/reach", help="figure folder (default %(default)s)")
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(args: argparse.Namespace) -> int:
    from mace.reach_eval import demo

    _threads(args)
    demo(
        args.scene,
        args.out,
        steps=args.steps,
        batches=args.batches,
        batch_size=args.batch_size,
        restarts=args.restarts,
        seed=args.seed,
        progress=not args.no_progress,
    )
    return 0
