"""Command line: ``mace train ...``, ``mace demo ...``, ``mace eval ...``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

_TRAIN_HELP = {
    "boxes": (
        "train the completion-domain point-cloud VAE on procedural boxes",
        "Train the point-cloud VAE prior on procedural boxes (seed settings: latent 128, "
        "sigma_z 1, beta_rec 1, beta_KL 0.1, Adam 2e-4, batch 64, z rotation +-pi).",
    ),
    "airplanes": (
        "train the grasping-domain point-cloud VAE on procedural airplanes",
        "Train the point-cloud VAE prior on procedural airplanes (seed settings: latent 128, "
        "sigma_z 0.2, beta_rec 50, beta_KL 1, Adam 5e-4, batch 64, z rotation +-pi/4).",
    ),
    "airplanes-cvae": (
        "train the grasping-domain CVAE baseline on (airplane, contacts) pairs",
        "Train the CVAE baseline conditioned on the finger contacts of the default layout "
        "(seed settings: as the airplanes VAE but beta_KL 1 and Adam 2e-4).",
    ),
}


def _add_train(train_sub: argparse._SubParsersAction, name: str) -> None:
    from mace.training import TrainConfig

    d = TrainConfig.preset(name)
    short, long = _TRAIN_HELP[name]
    p = train_sub.add_parser(
        name,
        help=short,
        description=(
            f"{long} Writes OUT/checkpoint.pt, OUT/history.json, OUT/summary.json and the "
            f"compact weights OUT/{name}.pt (copy them with --export)."
        ),
    )
    p.add_argument("--out", default=f"runs/{name}", help="output folder (default %(default)s)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--iterations", type=int, default=d.iterations)
    p.add_argument(
        "--encoder-points",
        type=int,
        default=d.encoder_points,
        help="random points per cloud fed to the encoder each step (0: all; default %(default)s)",
    )
    p.add_argument("--n-train", type=int, default=d.n_train)
    p.add_argument("--n-heldout", type=int, default=d.n_heldout)
    p.add_argument("--points", type=int, default=d.points)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--latent-dim", type=int, default=d.latent_dim)
    p.add_argument("--sigma-z", type=float, default=d.sigma_z)
    p.add_argument("--beta-rec", type=float, default=d.beta_rec)
    p.add_argument("--beta-kl", type=float, default=d.beta_kl)
    p.add_argument(
        "--kl-warmup", type=int, default=d.kl_warmup, help="steps of linear beta_KL ramp"
    )
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--threads", type=int, default=d.threads)
    p.add_argument("--checkpoint-every", type=float, default=d.checkpoint_every_s, help="seconds")
    p.add_argument("--log-every", type=int, default=d.log_every, help="iterations")
    p.add_argument("--export", default=None, help="also copy the weights to this path")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train, preset=name)


def _cmd_train(args: argparse.Namespace) -> int:
    import shutil

    from mace.training import TrainConfig, train_vae

    config = TrainConfig.preset(
        args.preset,
        n_train=args.n_train,
        n_heldout=args.n_heldout,
        points=args.points,
        encoder_points=args.encoder_points or None,
        latent_dim=args.latent_dim,
        sigma_z=args.sigma_z,
        beta_rec=args.beta_rec,
        beta_kl=args.beta_kl,
        kl_warmup=args.kl_warmup,
        lr=args.lr,
        batch_size=args.batch_size,
        iterations=args.iterations,
        seed=args.seed,
        threads=args.threads,
        checkpoint_every_s=args.checkpoint_every,
        log_every=args.log_every,
    )
    print(f"mace train {args.preset}: {config}", flush=True)
    try:
        result = train_vae(
            config,
            args.out,
            resume=args.resume,
            progress=not args.no_progress,
            export_name=f"{args.preset}.pt",
        )
    except KeyboardInterrupt:
        print(f"stopped; continue with: mace train {args.preset} --out {args.out} --resume")
        return 130
    print(
        f"done: {len(result.history)} iterations, {result.train_time_s / 60:.1f} min, "
        f"{result.train_time_s / max(len(result.history), 1):.3f} s/it, final loss "
        f"{result.final_loss:.4f}, held-out Chamfer {result.heldout_chamfer}",
        flush=True,
    )
    if args.export:
        shutil.copyfile(f"{args.out}/{args.preset}.pt", args.export)
        print(f"copied weights to {args.export}", flush=True)
    return 0


def _add_demo_completion(demo_sub: argparse._SubParsersAction) -> None:
    p = demo_sub.add_parser(
        "completion",
        help="point-cloud completion: tune the boxes prior to a cut box",
        description=(
            "Cut a held-out box with a random plane, tune the shipped boxes prior to the "
            "partial cloud with the seed's schedule (T=4000, N=256, K=128, batch 128, Adam "
            "1e-3, q=1/32), print prior vs posterior and write PNG figures."
        ),
    )
    p.add_argument("--seed", type=int, default=0, help="scene and tuning seed (default 0)")
    p.add_argument(
        "--out", default="mace-demo/completion", help="figure folder (default %(default)s)"
    )
    p.add_argument("--steps", type=int, default=4000, help="tuning steps (default %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_demo_completion)


def _cmd_demo_completion(args: argparse.Namespace) -> int:
    from mace.demos import completion

    completion(seed=args.seed, out=args.out, steps=args.steps, progress=not args.no_progress)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``mace`` argument parser."""
    parser = argparse.ArgumentParser(prog="mace", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    train = sub.add_parser("train", help="reproduce a shipped prior")
    train_sub = train.add_subparsers(dest="prior", required=True)
    for name in ("boxes", "airplanes", "airplanes-cvae"):
        _add_train(train_sub, name)
    demo = sub.add_parser("demo", help="run a whole inference on a shipped prior")
    demo_sub = demo.add_subparsers(dest="domain", required=True)
    _add_demo_completion(demo_sub)
    ev = sub.add_parser("eval", help="evaluate against the baselines")
    eval_sub = ev.add_subparsers(dest="domain", required=True)
    # Each domain module adds its own `train`, `eval` and `demo` subcommands.
    for register in _domain_commands():
        register(train_sub, eval_sub, demo_sub)
    return parser


def _domain_commands() -> list:
    """``register(train_sub, eval_sub, demo_sub)`` functions of the domains' CLI modules."""
    from mace import cli_grasp, cli_reach

    return [cli_grasp.register, cli_reach.register]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mace`` script."""
    args = build_parser().parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        print(f"mace {args.command}: not available yet", file=sys.stderr)
        return 2
    return int(func(args))


if __name__ == "__main__":
    sys.exit(main())
