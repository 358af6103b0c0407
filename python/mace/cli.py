"""Command line: ``mace demo|eval|infer <domain>`` and ``mace train <prior>``.

Every command is a thin wrapper over :mod:`mace.domains`: ``mace demo completion`` is
``mace.domains.demo("completion")``, ``mace eval grasp`` is ``mace.domains.evaluate("grasp")``,
``mace infer reach --observation scene.yaml`` is ``mace.domains.infer("reach", "scene.yaml")``,
and ``mace train boxes`` runs the completion domain's trainer with the shipped settings.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import shutil
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from mace import _validate as v
from mace import domains
from mace.errors import InputError

#: ``mace train`` names, each the trainer of a domain's shipped prior (or baseline).
_TRAIN = {
    "boxes": "completion",
    "airplanes": "grasp",
    "airplanes-cvae": "grasp",
    "panda-ik": "reach",
}


def _trainer(name: str) -> Any:
    return importlib.import_module(f"mace.domains.{_TRAIN[name]}.train").TRAINERS[name]


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _add_train(sub: argparse._SubParsersAction, name: str) -> None:
    t = _trainer(name)
    p = sub.add_parser(
        name,
        help=t.help,
        description=(
            f"{t.description} Writes OUT/checkpoint.pt, OUT/history.json, OUT/summary.json and "
            f"the compact weights OUT/{name}.pt (copy them with --export); --resume continues "
            "an interrupted run on the same random stream."
        ),
    )
    p.add_argument("--out", default=f"runs/{name}", help="output folder (default %(default)s)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    for f in dataclasses.fields(t.config):
        value = getattr(t.config, f.name)
        if isinstance(value, bool):
            continue
        kind = type(value) if isinstance(value, (int, float, str)) else None
        if kind is None and f.name in t.zero_is_none:
            kind = int
        if kind is None:
            continue
        extra = " (0: none)" if f.name in t.zero_is_none else ""
        p.add_argument(_flag(f.name), type=kind, default=None, help=f"default {value}{extra}")
    p.add_argument("--export", default=None, help="also copy the weights to this path")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train, prior=name)


def _cmd_train(args: argparse.Namespace) -> int:
    t = _trainer(args.prior)
    changes = {}
    for f in dataclasses.fields(t.config):
        value = getattr(args, f.name, None)
        if value is not None:
            changes[f.name] = None if (f.name in t.zero_is_none and value == 0) else value
    config = dataclasses.replace(t.config, **changes)
    print(f"mace train {args.prior}: {config}", flush=True)
    try:
        result = t.train(config, args.out, resume=args.resume, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"stopped; continue with: mace train {args.prior} --out {args.out} --resume")
        return 130
    print(t.summary(result), flush=True)
    if args.export:
        shutil.copyfile(f"{args.out}/{args.prior}.pt", args.export)
        print(f"copied weights to {args.export}", flush=True)
    return 0


def _common(p: argparse.ArgumentParser, steps_help: str) -> None:
    p.add_argument("--seed", type=int, default=0, help="observation and tuning seed (default 0)")
    p.add_argument("--steps", type=int, default=None, help=steps_help)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_domain_commands(
    demo: argparse._SubParsersAction,
    ev: argparse._SubParsersAction,
    infer: argparse._SubParsersAction,
    name: str,
) -> None:
    d = domains.get(name)
    steps = f"tuning steps (default: the seed's schedule, {d.schedule.describe()})"
    p = demo.add_parser(
        name,
        help=d.title,
        description=(
            f"{d.title}. One held-out observation: {', '.join(map(d.label, d.methods))}; "
            "prints the table and the tuning's time split, writes PNG figures."
        ),
    )
    _common(p, steps)
    p.add_argument("--out", default=f"mace-demo/{name}", help="figure folder (%(default)s)")
    d.add_arguments(p, "demo")
    p.set_defaults(func=_cmd_demo, domain=name)

    p = ev.add_parser(
        name,
        help=f"{d.title}: every method on held-out observations",
        description=(
            f"{d.title}. Every method ({', '.join(map(d.label, d.methods))}) on held-out "
            "observations × seeds; mean ± std of the domain's metrics, one table per group."
        ),
    )
    _common(p, steps)
    p.add_argument(
        "-n",
        "--observations",
        dest="n",
        type=int,
        default=None,
        help="held-out observations (default: the domain's)",
    )
    p.add_argument(
        "--seeds", type=int, default=None, help=f"seeds per observation (default {d.eval_seeds})"
    )
    p.add_argument(
        "--methods",
        nargs="+",
        default=None,
        choices=d.all_methods(),
        help=f"default: {' '.join(d.methods)}",
    )
    p.add_argument("--json", default=None, help="also write the results to this JSON file")
    p.add_argument(
        "--reference",
        type=int,
        default=None,
        metavar="DRAWS",
        help="also measure every method's energy distance to a rejection reference of DRAWS "
        "prior draws at the schedule's level (e.g. 200000), next to its noise floor",
    )
    p.add_argument(
        "--executor",
        choices=("serial", "ray"),
        default="serial",
        help="where the observation x seed runs go: this process (default) or a Ray cluster "
        "(pip install 'mace[ray]')",
    )
    p.add_argument(
        "--address",
        default=None,
        help="with --executor ray: the cluster to join (default RAY_ADDRESS, else a local Ray)",
    )
    d.add_arguments(p, "eval")
    p.set_defaults(func=_cmd_eval, domain=name)

    p = infer.add_parser(
        name,
        help=f"{d.title}: tune the prior to your own observation file",
        description=(
            f"{d.title}. Read an observation from FILE, tune the shipped prior to it and "
            "write the tuned model (model/), posterior samples and the figures into OUT. "
            + d.observation_help
        ),
    )
    _common(p, steps)
    p.add_argument("--observation", required=True, metavar="FILE", help=d.observation_help)
    p.add_argument("--method", default="mace", choices=[m for m in d.all_methods() if m != "prior"])
    p.add_argument("--out", default=f"mace-infer/{name}", help="output folder (%(default)s)")
    d.add_arguments(p, "infer")
    p.set_defaults(func=_cmd_infer, domain=name)


def _cmd_demo(args: argparse.Namespace) -> int:
    d, _ = domains.get(args.domain).from_arguments(args, "demo")
    d.demo(args.seed, args.out, steps=args.steps, progress=not args.no_progress)
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    d, _ = domains.get(args.domain).from_arguments(args, "eval")
    count = d.eval_seeds if args.seeds is None else v.positive_int("--seeds", args.seeds)
    seed = v.nonneg_int("--seed", args.seed)
    seeds = tuple(seed + i for i in range(count))
    executor = None
    if args.executor == "ray":
        from mace.executors import RayExecutor

        executor = RayExecutor(address=args.address)
        try:
            executor.connect()
        except ImportError as e:
            raise InputError(f"--executor: {e}") from None
    elif args.address is not None:
        raise InputError("--address: only with --executor ray")
    d.evaluate(
        args.n,
        seeds,
        args.methods,
        steps=args.steps,
        progress=not args.no_progress,
        json_path=args.json,
        reference_draws=args.reference,
        executor=executor,
    )
    return 0


def _cmd_infer(args: argparse.Namespace) -> int:
    d, options = domains.get(args.domain).from_arguments(args, "infer")
    o = d.load_observation(args.observation, **options)
    d.infer(
        o,
        method=args.method,
        seed=args.seed,
        steps=args.steps,
        out=args.out,
        progress=not args.no_progress,
    )
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (``mace demo: error: ...``) and exit status 2,
    like every other user error of the CLI (``mace <command> --help`` shows the usage)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``mace`` argument parser."""
    parser = _Parser(prog="mace", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="run a whole inference on a shipped prior")
    ev = sub.add_parser("eval", help="evaluate every method on held-out observations")
    infer = sub.add_parser("infer", help="tune a shipped prior to your own observation")
    subs = [p.add_subparsers(dest="domain", required=True) for p in (demo, ev, infer)]
    for name in domains.names():
        _add_domain_commands(*subs, name)
    train = sub.add_parser("train", help="reproduce a shipped prior")
    train_sub = train.add_subparsers(dest="prior", required=True)
    for name in _TRAIN:
        _add_train(train_sub, name)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mace`` script. A bad argument or file is a one-line message and
    exit status 2, never a traceback."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except InputError as err:
        print(f"mace {args.command}: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # a folder or file that cannot be made, read or written
        where = f"{err.filename}: " if err.filename else ""
        print(f"mace {args.command}: {where}{err.strerror or err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
