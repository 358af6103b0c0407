"""Command line: ``mace demo|eval|infer <domain>``, ``mace train <prior>`` and ``mace view DIR``.

Every command is a thin wrapper over :mod:`mace.domains`: ``mace demo completion`` is
``mace.domains.demo("completion")``, ``mace eval grasp`` is ``mace.domains.evaluate("grasp")``,
``mace infer reach --observation scene.yaml`` is ``mace.domains.infer("reach", "scene.yaml")``,
``mace train boxes`` runs the completion domain's trainer with the shipped settings, and
``mace view DIR`` shows a demo's or an inference's folder in 3D in the browser
(:mod:`mace.view`, ``pip install "mace[view]"``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import importlib
import shutil
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from mace import _validate as v
from mace import domains
from mace.domains._base import claimed_output, prepare_json
from mace.domains._common import MAX_SEED, count_arg, real_arg, seed_arg
from mace.errors import InputError

#: The domains whose shipped priors (or baselines) ``mace train`` reproduces, each command a
#: :class:`mace.training.registry.Trainer` of ``mace.domains.<domain>.train.TRAINERS``; the
#: library's own commands follow (:data:`mace.training.registry.TRAINERS`: ``shapes``, a
#: prior from the user's folder).
_TRAIN_DOMAINS = ("completion", "grasp", "reach")

#: Domains whose ``--prior PATH`` (a point-cloud prior's file, ``mace train shapes``'
#: ``OUT/shapes.pt``) the command line adds; the reach domain adds its own.
_SHAPE_PRIOR_DOMAINS = ("completion", "grasp")
#: The shipped point-cloud priors that ``--prior NAME`` takes.
_SHAPE_PRIORS = ("boxes", "airplanes", "objects")

#: IK settings that choose the robot: options of ``mace train ik`` only (the Panda priors'
#: robot is fixed).
_ROBOT_FIELDS = frozenset(
    {"urdf", "ee_link", "base_link", "held", "condition", "srdf", "collision_samples"}
)


#: Upper bounds of the command line's counts (each also in its --help).
MAX_STEPS = 1_000_000
MAX_SEEDS = 1000
MAX_REFERENCE_DRAWS = 10**7
#: The most (configuration, end effector) pairs ``mace train panda-ik`` makes (~2 GB).
MAX_IK_PAIRS = 50_000_000

#: ``mace train`` integer options: ``(least, most)``. The most keep one run within memory
#: (a model of 10^9 latent dimensions, 10^12 training clouds); the rest is checked by the
#: trainer's own ``config.validate()`` before it starts.
_TRAIN_INTS = {
    "n_train": (1, 10**8),
    "n_heldout": (0, 10**7),
    "points": (1, 10**6),
    "encoder_points": (0, 10**6),
    "latent_dim": (1, 4096),
    "batch_size": (1, 65536),
    "iterations": (0, 10**8),
    "seed": (0, MAX_SEED),
    "threads": (1, 1024),
    "log_every": (0, 10**8),
    "kl_warmup": (0, 10**8),
    "warmup": (0, 10**8),
    "hidden": (1, 4096),
    "layers": (0, 64),
    "components": (1, 64),
    "max_files": (1, 10**6),
    "max_file_mb": (1, 1024),
}
#: ``mace train`` real options: ``(least, open)`` (> least when open, else ≥ least).
_TRAIN_REALS = {
    "sigma_z": (0.0, True),
    "beta_rec": (0.0, False),
    "beta_kl": (0.0, False),
    "lr": (0.0, True),
    "rotation": (0.0, False),
    "checkpoint_every_s": (0.0, True),
    "radius": (0.0, True),
    "reach": (0.0, True),
    "final_lr_fraction": (0.0, True),
    "heldout_fraction": (0.0, False),
    "metres_per_unit": (0.0, True),
}
#: ``mace train`` string options and their choices.
_TRAIN_CHOICES = {
    "dataset": ("boxes", "airplanes"),
    "fingers": ("default", "ood"),
    "axes": ("z-up", "y-up"),
    "scale": ("dataset", "object"),
    "encoder_norm": ("none", "batch"),
}


@functools.cache
def _trainers() -> dict[str, Any]:
    """The ``mace train`` commands, by name, in the order ``mace train --help`` lists them
    (:func:`mace.training.registry.commands`)."""
    registry = _train_registry()
    groups = [importlib.import_module(f"mace.domains.{d}.train").TRAINERS for d in _TRAIN_DOMAINS]
    return registry.commands(*groups, registry.TRAINERS)


def _train_registry() -> Any:
    from mace.training import registry

    return registry


def _trainer(name: str) -> Any:
    return _trainers()[name]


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
    hidden = getattr(t.config, "CLI_HIDDEN", frozenset())  # fields the trainer sets itself
    for f in dataclasses.fields(t.config):
        value = getattr(t.config, f.name)
        if isinstance(value, bool) or f.name in _ROBOT_FIELDS or f.name in hidden:
            continue
        extra = " (0: none)" if f.name in t.zero_is_none else ""
        kw: dict[str, Any] = {}
        if isinstance(value, int) or (value is None and f.name in t.zero_is_none):
            lo, hi = _TRAIN_INTS.get(f.name, (-(2**63), 2**63 - 1))
            kw["type"] = count_arg(lo, hi)
            extra += f", an integer in [{lo}, {hi}]"
        elif isinstance(value, float):
            lo, lo_open = _TRAIN_REALS.get(f.name, (float("-inf"), False))
            kw["type"] = real_arg(lo, lo_open=lo_open)
        elif isinstance(value, str):
            kw["choices"] = _TRAIN_CHOICES.get(f.name)
            if f.name == "data":  # mace train shapes: the folder, required
                kw.update(required=True, metavar="DIR")
        else:
            continue
        if f.name == "init":
            kw["metavar"] = "PRIOR"
            what = "start from this prior file's weights (a warm start; default: random)"
        elif value == "":
            what = "the folder, searched recursively (required)"
        else:
            what = f"default {value}"
        p.add_argument(_flag(f.name), default=None, help=f"{what}{extra}", **kw)
    if name == "ik":
        _add_robot_options(p)
    p.add_argument("--export", default=None, help="also copy the weights to this path")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train, prior=name)


def _add_robot_options(p: argparse.ArgumentParser) -> None:
    """The options of ``mace train ik`` that choose the arm and the condition."""
    p.add_argument(
        "--urdf",
        required=True,
        metavar="FILE",
        help="the arm's URDF file (a path not found here is looked up in pybullet_data, "
        "e.g. kuka_iiwa/model.urdf)",
    )
    p.add_argument("--ee-link", default=None, metavar="NAME", help="end-effector link "
                   "(default: the leaf behind the most moving joints)")  # fmt: skip
    p.add_argument("--base-link", default=None, metavar="NAME", help="the arm's root link "
                   "(default: the URDF's root)")  # fmt: skip
    p.add_argument(
        "--held",
        action="append",
        default=None,
        metavar="JOINT=VALUE",
        help="hold a moving joint at a value (repeatable), e.g. --held finger_joint=0.04",
    )
    p.add_argument("--pose", action="store_true", help="condition on the hand pose (position "
                   "and orientation), not only its position")  # fmt: skip
    p.add_argument("--srdf", default=None, metavar="FILE", help="take the collision matrix "
                   "from this SRDF's <disable_collisions> instead of computing it")  # fmt: skip
    p.add_argument(
        "--collision-samples",
        type=count_arg(100_000, 10**8),
        default=None,
        help="random configurations the automatic collision matrix samples (default "
        "100000, at least 100000)",
    )


def _held_arg(items: list[str] | None) -> dict[str, float] | None:
    """``--held JOINT=VALUE`` options as a dict (None when none is given)."""
    if not items:
        return None
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise InputError(f"--held: expected JOINT=VALUE, got {item!r}")
        try:
            out[name] = real_arg()(value)
        except argparse.ArgumentTypeError as e:
            raise InputError(f"--held: {name}: {e}") from None
    return out


def _cmd_train(args: argparse.Namespace) -> int:
    t = _trainer(args.prior)
    changes = {}
    for f in dataclasses.fields(t.config):
        value = getattr(args, f.name, None)
        if value is not None:
            changes[f.name] = None if (f.name in t.zero_is_none and value == 0) else value
    if args.prior == "ik":
        changes.update(
            urdf=args.urdf,
            ee_link=args.ee_link,
            base_link=args.base_link,
            held=_held_arg(args.held),
            srdf=args.srdf,
            condition="pose" if args.pose else "position",
        )
    config = dataclasses.replace(t.config, **changes)
    _check_train(config)
    print(f"mace train {args.prior}: {config}", flush=True)
    # a fresh training writes only into a new or empty folder, or one mace wrote; --resume
    # continues in the folder of an earlier run (the trainer checks its checkpoint)
    claim = contextlib.nullcontext() if args.resume else claimed_output(args.out, "--out")
    try:
        with claim:
            result = t.train(config, args.out, resume=args.resume, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"stopped; continue with: mace train {args.prior} --out {args.out} --resume")
        return 130
    print(t.summary(result), flush=True)
    if args.export:
        shutil.copyfile(f"{args.out}/{args.prior}.pt", args.export)
        print(f"copied weights to {args.export}", flush=True)
    return 0


def _check_train(config: Any) -> None:
    """The trainer's own checks, before anything starts, naming the option (``--n-train``)."""
    try:
        config.validate()
        if getattr(config, "dataset", None) is not None:  # a point-cloud VAE: its clouds
            for name in ("n_train", "n_heldout"):
                n = getattr(config, name)
                if n * config.points > v.MAX_POINTS:
                    raise v.fail(
                        name,
                        f"{name} · points ≤ {v.MAX_POINTS} (points = {config.points})",
                        n,
                    )
        elif config.n_train + config.n_heldout > MAX_IK_PAIRS:  # the IK prior: its pairs
            raise v.fail(
                "n_train",
                f"n_train + n_heldout ≤ {MAX_IK_PAIRS} (n_heldout = {config.n_heldout})",
                config.n_train,
            )
    except InputError as e:
        name, sep, rest = str(e).partition(":")
        named = sep and name.isidentifier()
        raise InputError(f"{_flag(name)}:{rest}" if named else str(e)) from None


def _common(p: argparse.ArgumentParser, steps_help: str) -> None:
    p.add_argument(
        "--seed",
        type=seed_arg,
        default=0,
        help=f"observation and tuning seed, an integer in [0, {MAX_SEED}] (default 0)",
    )
    p.add_argument(
        "--steps", type=count_arg(1, MAX_STEPS), default=None, help=f"{steps_help}, at most "
        f"{MAX_STEPS}",
    )  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _methods_option(p: argparse.ArgumentParser, d: Any, all_means: str) -> None:
    """``--methods M[,M...]`` of domain ``d`` (commas or spaces; ``all``: ``all_means``)."""
    p.add_argument(
        "--methods",
        type=_methods_arg(d),
        nargs="+",
        action=_Extend,
        default=None,
        metavar="M[,M...]",
        help=f"methods, separated by commas or spaces, of {', '.join(d.all_methods())}; all: "
        f"{all_means}",
    )


def _methods_arg(d: Any) -> Any:
    """The argparse ``type`` of ``--methods``: comma-separated method names or ``all``."""
    names = (*d.all_methods(), "all")

    def parse(text: str) -> list[str]:
        out = [m.strip() for m in text.split(",")]
        for m in out:
            if m not in names:
                raise argparse.ArgumentTypeError(
                    f"expected method names separated by commas, each one of "
                    f"{', '.join(names)}; got {m!r}"
                )
        return out

    parse.__name__ = "methods"
    return parse


class _Extend(argparse.Action):
    """``--methods a,b c``: one flat list ``[a, b, c]`` of the values' comma lists."""

    def __call__(self, parser: Any, namespace: Any, values: Any, option: Any = None) -> None:
        setattr(namespace, self.dest, [m for group in values for m in group])


def _methods(d: Any, given: list[str] | None, default: tuple[str, ...]) -> tuple[str, ...]:
    """``--methods`` (each value a comma list; ``all``: the domain's compared methods) as the
    methods to run, refused at once where a method needs another listed before it."""
    if given is None:
        return default
    methods = d._check_methods(given)
    if "mace+refine" in methods and (
        "mace" not in methods or methods.index("mace") > methods.index("mace+refine")
    ):
        raise InputError("--methods: 'mace+refine' refines MACE's samples: list 'mace' before it")
    return methods


def _add_domain_commands(
    demo: argparse._SubParsersAction,
    ev: argparse._SubParsersAction,
    infer: argparse._SubParsersAction,
    name: str,
) -> None:
    d = domains.get(name)
    steps = f"tuning steps (default: the seed's schedule, {d.schedule.describe()})"
    out_help = (
        "output folder (default %(default)s); a non-empty folder that mace did not write (no "
        ".mace-output file in it) is refused"
    )
    p = demo.add_parser(
        name,
        help=d.title,
        description=(
            f"{d.title}. One held-out observation: {', '.join(map(d.label, d.demo_methods))} "
            f"by default (--methods all: {', '.join(map(d.label, d.methods))}; the prior, the "
            "reference, always runs); prints the table and the tuning's time split, writes PNG "
            "figures."
        ),
    )
    _common(p, steps)
    p.add_argument("--out", default=f"mace-demo/{name}", help=out_help)
    _methods_option(p, d, f"{','.join(d.methods)} (default: {','.join(d.demo_methods)})")
    _view_option(p)
    d.add_arguments(p, "demo")
    _add_prior_option(p, d)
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
        type=count_arg(1, d.max_observations),
        default=None,
        help=f"held-out observations (default {d.eval_observations}, at most {d.max_observations})",
    )
    p.add_argument(
        "--seeds",
        type=count_arg(1, MAX_SEEDS),
        default=None,
        help=f"seeds per observation (default {d.eval_seeds}, at most {MAX_SEEDS})",
    )
    _methods_option(p, d, f"the default, {','.join(d.methods)}")
    p.add_argument(
        "--json",
        default=None,
        help="also write the results to this JSON file (an existing file only if mace wrote it)",
    )
    p.add_argument(
        "--reference",
        type=count_arg(1, MAX_REFERENCE_DRAWS),
        default=None,
        metavar="DRAWS",
        help="also measure every method's energy distance to a rejection reference of DRAWS "
        f"prior draws at the schedule's level (e.g. 200000, at most {MAX_REFERENCE_DRAWS}), "
        "next to its noise floor",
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
    _add_prior_option(p, d)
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
    p.add_argument(
        "--observation",
        required=d.observation_required,
        default=None,
        metavar="FILE",
        help=d.observation_help,
    )
    p.add_argument("--method", default="mace", choices=[m for m in d.all_methods() if m != "prior"])
    p.add_argument("--out", default=f"mace-infer/{name}", help=out_help)
    _view_option(p)
    d.add_arguments(p, "infer")
    _add_prior_option(p, d)
    p.set_defaults(func=_cmd_infer, domain=name)


def _view_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--view",
        action="store_true",
        help="then show OUT in 3D in the browser (mace view OUT, on 127.0.0.1:8080; pip install "
        "'mace[view]')",
    )


def _add_view_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "view",
        help="show a demo's or an inference's folder in 3D in the browser",
        description=(
            "Show DIR (what mace demo|infer or TuneResult.save wrote) in 3D in the browser: "
            "the observation, the truth, each method's samples as layers with a slider and "
            "colours by score, the reach robot with its obstacles, target and solutions, and "
            "a panel of the scores and timing. Needs the extra: pip install 'mace[view]'. "
            "Listens on 127.0.0.1 unless --host says otherwise; Ctrl-C stops it."
        ),
    )
    p.add_argument("dir", metavar="DIR", help="the folder to show")
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default %(default)s; any other prints a warning: the "
        "page is then open to the network)",
    )
    p.add_argument(
        "--port",
        type=count_arg(0, 65535),
        default=8080,
        help="port (default %(default)s, the next free one if taken; 0: any free port)",
    )
    p.add_argument(
        "--html",
        default=None,
        metavar="FILE",
        help="write a self-contained page that replays the scene offline (no server) and exit",
    )
    p.set_defaults(func=_cmd_view)


def _cmd_view(args: argparse.Namespace) -> int:
    return _show(args.dir, args.host, args.port, args.html)


def _show(folder: str, host: str = "127.0.0.1", port: int = 8080, html: str | None = None) -> int:
    """``mace view``: start the viewer on ``folder``; with ``html`` write the page and stop,
    else serve until Ctrl-C."""
    import time

    t0 = time.perf_counter()
    try:
        from mace import view

        viewer = view.open_view(folder, host=host, port=0 if html else port, warn=html is None)
    except ImportError as e:
        print(f"mace view: {e}", file=sys.stderr)
        return 2
    try:
        if html is not None:
            path = viewer.write_html(html)
            print(f"mace view: wrote {path} (opens offline in a browser)", flush=True)
            return 0
        ready = time.perf_counter() - t0
        print(f"mace view: {viewer.url} (scene ready in {ready:.2f} s); Ctrl-C stops", flush=True)
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            return 0
    finally:
        viewer.stop()


def _add_prior_option(p: argparse.ArgumentParser, d: Any) -> None:
    if d.name in _SHAPE_PRIOR_DOMAINS:
        p.add_argument(
            "--prior",
            default=None,
            metavar="PATH",
            help=f"a point-cloud prior's file (mace train shapes' OUT/shapes.pt), or a shipped "
            f"point-cloud prior's name ({', '.join(_SHAPE_PRIORS)}), instead of "
            f"{d.prior_source!r}",
        )


def _with_prior(d: Any, args: argparse.Namespace) -> Any:
    """The domain with ``--prior PATH`` as its prior, the file checked before any work."""
    path = getattr(args, "prior", None)
    if path is None or d.name not in _SHAPE_PRIOR_DOMAINS:
        return d
    from mace import priors

    if path in _SHAPE_PRIORS:
        return d.configured(prior_source=path)
    try:
        model = priors.load_file(path)
    except InputError as e:
        raise InputError(f"--prior: {e}") from None
    if not hasattr(model, "vae"):
        raise InputError(
            f"--prior: expected a point-cloud prior (mace train shapes' OUT/shapes.pt), got "
            f"{type(model).__name__} from {path}"
        )
    return d.configured(prior_source=str(path))


def _cmd_demo(args: argparse.Namespace) -> int:
    d, _ = domains.get(args.domain).from_arguments(args, "demo")
    d = _with_prior(d, args)
    methods = _methods(d, args.methods, d.demo_methods)
    with claimed_output(args.out, "--out"):  # checked and made before any work
        d.demo(
            args.seed, args.out, steps=args.steps, methods=methods, progress=not args.no_progress
        )
    return _show(args.out) if args.view else 0


def _cmd_eval(args: argparse.Namespace) -> int:
    d, _ = domains.get(args.domain).from_arguments(args, "eval")
    d = _with_prior(d, args)
    methods = _methods(d, args.methods, d.methods)
    if args.n is not None and args.n > d.max_observations:  # reach: the scenes chosen
        raise v.fail("-n", f"at most {d.max_observations} held-out observation(s)", args.n)
    count = d.eval_seeds if args.seeds is None else args.seeds
    seeds = tuple(args.seed + i for i in range(count))
    if args.json is not None:
        prepare_json(args.json, "--json")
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
        methods,
        steps=args.steps,
        progress=not args.no_progress,
        json_path=args.json,
        reference_draws=args.reference,
        executor=executor,
    )
    return 0


def _cmd_infer(args: argparse.Namespace) -> int:
    d, options = domains.get(args.domain).from_arguments(args, "infer")
    d = _with_prior(d, args)
    with claimed_output(args.out, "--out"):  # checked and made before the file is read
        o = d.load_observation(args.observation, **options)
        d.infer(
            o,
            method=args.method,
            seed=args.seed,
            steps=args.steps,
            out=args.out,
            progress=not args.no_progress,
        )
    return _show(args.out) if args.view else 0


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
    train = sub.add_parser(
        "train",
        help="reproduce a shipped prior, or train an IK prior for any arm (train ik)",
        description=_train_registry().overview(_trainers()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    train_sub = train.add_subparsers(dest="prior", required=True)
    for name in _trainers():
        _add_train(train_sub, name)
    _add_view_command(sub)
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
