"""The inverse-kinematics trainer: the autoregressive IK priors (``mace train panda-ik``,
``mace train panda-pose`` and, for any serial arm, ``mace train ik --urdf FILE``), over the
one loop of :mod:`mace.training.loop`.

Any arm: :class:`IKTrainConfig` ``urdf`` names the URDF (None: mace's
:class:`~mace.robots.Panda`, the shipped Panda priors' robot), ``ee_link``, ``base_link`` and
``held`` choose the chain, ``condition`` whether the prior conditions on the hand position
or its pose. The self-collision filter of the data is the robot's collision matrix, made
the way MoveIt's setup assistant does (:func:`mace.robots.collision_matrix`:
``collision_samples`` random configurations; adjacent, always- and never-colliding pairs
disabled) or read from ``srdf``. The exported file's metadata records what the prior was
trained for (:func:`prior_metadata`), which :func:`mace.priors.load` and
:func:`mace.priors.robot` check.

Data (appendix B): pairs ``(q, ee(q))`` with ``q`` uniform within the Panda's joint limits,
kept when free of self-collision and of the floor by mace's conservative capsule check (no
obstacles), the robot's base at the origin. The pairs are generated once
(:func:`mace.models.ik_training_data`, a few seconds for millions of pairs with the Rust
checker); every step draws a fresh random minibatch from them. The condition is the
end-effector position relative to the base, so the weights serve a base anywhere
(:func:`mace.priors.load` ``("panda-ik", base_position=...)``).

Model: :class:`~mace.models.AutoregressiveIK` with the paper's architecture (per joint a
2-component Gaussian mixture from a 5 × 200 LeakyReLU MLP). Loss: the mean negative
log-likelihood of the minibatch; Adam with a linear warm-up and a cosine decay of the learning
rate to ``lr · final_lr_fraction``. The held-out mean log-likelihood (nats per configuration,
of ``q`` in radians) is measured on pairs generated with another seed.

CPU budget: one step at batch 2048 costs ≈ 0.23 s with one torch thread on a quiet core
(forward + backward of the 7 MLPs) and ≈ 0.5 s on the shared 2-core machine the shipped
prior was trained on: its 2800 steps (5.7M pairs seen out of 4M generated; the paper used 10M
points) took 22 minutes and reached a held-out mean log-likelihood of −2.455 nats (a uniform
distribution over the limits: −10.9). The run is written down in
``scripts/panda_ik_training.md``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from mace import _validate
from mace.errors import InputError
from mace.models.autoregressive import CONDITIONS, AutoregressiveIK, ik_training_data
from mace.robots import Panda, UrdfRobot
from mace.training.loop import RunState, done_line, finish, prepare_run, run_loop

#: Config fields that must match for ``resume`` to continue a run.
_RESUME_FIELDS = (
    "n_train",
    "batch_size",
    "lr",
    "warmup",
    "final_lr_fraction",
    "hidden",
    "layers",
    "components",
    "reach",
    "seed",
    "urdf",
    "ee_link",
    "base_link",
    "held",
    "condition",
    "srdf",
    "collision_samples",
)
#: What checkpoints of earlier releases (the Panda's position prior) had for the new fields.
_RESUME_DEFAULTS: dict[str, Any] = {
    "urdf": None,
    "ee_link": None,
    "base_link": None,
    "held": None,
    "condition": "position",
    "srdf": None,
    "collision_samples": 100_000,
}

#: The file of a run's folder that keeps its collision matrix (for ``resume``).
MATRIX_FILE = "collision_matrix.json"

#: The fewest random configurations the automatic collision matrix may sample (MoveIt's
#: setup assistant's default density is 10^5 too).
MIN_COLLISION_SAMPLES = 100_000


@dataclass
class IKTrainConfig:
    """Settings of :func:`train_ik` (defaults: the shipped ``panda-ik`` prior's).

    Attributes:
        n_train: training pairs generated once.
        n_heldout: held-out pairs (another seed) for the log-likelihood.
        batch_size: pairs per step (drawn with replacement).
        iterations: Adam steps.
        lr: peak learning rate; warm-up over ``warmup`` steps, then cosine decay to
            ``lr · final_lr_fraction`` at ``iterations``.
        hidden, layers, components: the model (the paper: 200, 5, 2).
        reach: the condition is ``(target − base) / reach``.
        seed: data, initialisation and minibatch seed.
        threads: torch intra-op threads (None: leave torch's setting).
        checkpoint_every_s: seconds between checkpoints (plus one at the end).
        log_every: iterations between log lines (with a held-out estimate on 8192 pairs).
        urdf: the robot's URDF file (None: :class:`mace.robots.Panda`); a path that does
            not exist here is looked up in ``pybullet_data`` (``kuka_iiwa/model.urdf``).
        ee_link, base_link: the chain's end-effector and root links (None: the URDF's
            last link and its root).
        held: moving joints held at a value (name → value), not part of ``q``.
        condition: ``"position"`` (the hand position) or ``"pose"`` (position and
            orientation, see :class:`~mace.models.AutoregressiveIK`).
        srdf: a MoveIt SRDF whose ``<disable_collisions>`` pairs are the collision matrix
            (None: made automatically from ``collision_samples`` random configurations;
            only with ``urdf`` — the Panda keeps its own).
        collision_samples: configurations the automatic collision matrix samples (≥ 10^5).
    """

    n_train: int = 4_000_000
    n_heldout: int = 100_000
    batch_size: int = 2048
    iterations: int = 2800
    lr: float = 1e-3
    warmup: int = 100
    final_lr_fraction: float = 0.01
    hidden: int = 200
    layers: int = 5
    components: int = 2
    reach: float = 1.0
    seed: int = 0
    threads: int | None = 1
    checkpoint_every_s: float = 120.0
    log_every: int = 250
    urdf: str | None = None
    ee_link: str | None = None
    base_link: str | None = None
    held: dict[str, float] | None = None
    condition: str = "position"
    srdf: str | None = None
    collision_samples: int = MIN_COLLISION_SAMPLES

    def validate(self) -> None:
        """Raise :class:`~mace.InputError` on a setting that cannot work."""
        for name in ("n_train", "batch_size", "iterations", "hidden", "components"):
            _validate.positive_int(name, getattr(self, name))
        for name in ("n_heldout", "warmup", "layers", "log_every"):
            _validate.nonneg_int(name, getattr(self, name))
        for name in ("lr", "reach", "checkpoint_every_s"):
            _validate.positive_real(name, getattr(self, name))
        _validate.real_in("final_lr_fraction", self.final_lr_fraction, 0, 1, lo_open=True)
        _validate.seed("seed", self.seed)
        if self.threads is not None:
            _validate.positive_int("threads", self.threads)
        _validate.choice("condition", self.condition, tuple(CONDITIONS))
        _validate.int_in("collision_samples", self.collision_samples, MIN_COLLISION_SAMPLES, 10**8)
        for name in ("urdf", "ee_link", "base_link", "srdf"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, str) or not value):
                raise _validate.fail(name, "a non-empty string or None", value)
        if self.held is not None:
            if not isinstance(self.held, dict) or not all(isinstance(k, str) for k in self.held):
                raise _validate.fail("held", "a dict of joint name → value", self.held)
            for k, x in self.held.items():
                _validate.finite_real(f"held[{k!r}]", x)
        if self.urdf is None:
            for name in ("ee_link", "base_link", "held", "srdf"):
                if getattr(self, name) is not None:
                    raise InputError(
                        f"{name}: only with urdf (without it the robot is mace.robots.Panda)"
                    )
        else:  # the arm is read now, so that a bad file is refused before anything starts
            path = resolve_urdf(self.urdf)
            try:
                UrdfRobot(path, **_robot_kwargs(self))
            except InputError as e:
                if str(path) in str(e):
                    raise
                raise InputError(f"{e} (in {path})") from None
        if self.srdf is not None:
            from mace import _files

            try:
                _files.check_regular(self.srdf)
            except _files.FileProblem as e:
                raise InputError(f"srdf: {self.srdf}: {e}") from None


def pybullet_data_dir() -> Path | None:
    """``pybullet_data.getDataPath()`` (None without pybullet)."""
    try:
        import pybullet_data
    except ImportError:  # pragma: no cover - pybullet is a dependency
        return None
    return Path(pybullet_data.getDataPath()).resolve()


def resolve_urdf(urdf: str | Path) -> Path:
    """The URDF file ``urdf`` names: the path itself when it is a file, else the file of
    that relative path in ``pybullet_data`` (``"kuka_iiwa/model.urdf"``).

    Raises:
        InputError: neither is a regular file (the message names ``urdf``).
    """
    from mace import _files

    path = Path(urdf)
    try:
        _files.check_regular(path)
        return path
    except _files.FileProblem as e:
        data = pybullet_data_dir()
        if data is not None and not path.is_absolute() and ".." not in path.parts:
            candidate = data / path
            try:
                _files.check_regular(candidate)
                return candidate
            except _files.FileProblem:
                pass
        raise InputError(f"urdf: {urdf}: {e}") from None


def pybullet_data_relative(path: str | Path) -> str | None:
    """``path`` relative to ``pybullet_data.getDataPath()`` (posix), None when outside."""
    data = pybullet_data_dir()
    if data is None:
        return None
    try:
        return Path(path).resolve().relative_to(data).as_posix()
    except ValueError:
        return None


def urdf_digest(path: str | Path) -> str:
    """SHA-256 (hex) of a URDF file's bytes: what a prior records and checks (the file's
    content, whatever its name or place)."""
    import hashlib

    from mace import _files

    try:
        return hashlib.sha256(_files.read_regular(path, 64 << 20)).hexdigest()
    except (OSError, _files.FileProblem) as e:
        raise InputError(f"urdf: {path}: cannot be read ({e})") from None


def _matrix_tools() -> tuple[Any, Any, Any] | None:
    """``(collision_matrix, read_srdf, CollisionMatrix)`` of :mod:`mace.robots` (None when
    this build of mace has no automatic collision matrix)."""
    from mace import robots

    names = ("collision_matrix", "read_srdf", "CollisionMatrix")
    if not all(hasattr(robots, n) for n in names):
        return None
    return tuple(getattr(robots, n) for n in names)  # type: ignore[return-value]


def _robot_kwargs(config: IKTrainConfig) -> dict[str, Any]:
    kw: dict[str, Any] = {}
    if config.ee_link is not None:
        kw["ee_link"] = config.ee_link
    if config.held:
        kw["held"] = dict(config.held)
    if config.base_link is not None:
        import inspect

        if "base_link" not in inspect.signature(UrdfRobot).parameters:
            raise InputError("base_link: this build of mace.robots.UrdfRobot takes no base_link")
        kw["base_link"] = config.base_link
    return kw


def matrix_dict(robot: UrdfRobot, matrix: Any = None) -> dict[str, Any]:
    """The collision matrix a prior's data was filtered with, as a plain dict:
    ``matrix.to_dict()``, or — for a robot without one (the Panda) — the link pairs its
    :attr:`~mace.robots.UrdfRobot.self_collision_pairs` leave out (rigidly attached or
    adjacent links, the robot's own exclusions), in the same layout."""
    if matrix is not None:
        return dict(matrix.to_dict())
    tested = {frozenset(p) for p in robot.self_collision_pairs}
    links = sorted({str(robot.link_names[int(i)]) for i in robot.capsules.link.tolist()})
    disabled = [
        [a, b, "Adjacent"]
        for x, a in enumerate(links)
        for b in links[x + 1 :]
        if frozenset((a, b)) not in tested
    ]
    return {"format": "mace.collision_matrix/1", "samples": 0, "seed": None, "disabled": disabled}


def data_geometry(config: IKTrainConfig) -> str:
    """The collision geometry of a run's data filter: ``"capsules"`` for the Panda (its
    shipped priors'), ``"hull"`` for a URDF arm (its collision matrix's)."""
    return "capsules" if config.urdf is None else "hull"


def build_robot(
    config: IKTrainConfig, say: Callable[[str], None] = print, saved: Path | None = None
) -> tuple[UrdfRobot, Any]:
    """The robot of a training run (base at the origin) and its collision matrix (None for
    the Panda, which keeps its own self-collision pairs): read from ``config.srdf``, or
    made from ``config.collision_samples`` random configurations — or, when resuming,
    read back from the run's ``saved`` :data:`MATRIX_FILE` (if it exists), so that the
    data are filtered as before."""
    if config.urdf is None:
        return Panda(), None
    path = resolve_urdf(config.urdf)
    kw = _robot_kwargs(config)
    robot = UrdfRobot(path, **kw)
    tools = _matrix_tools()
    if tools is None:
        if config.srdf is not None:
            raise InputError("srdf: this build of mace.robots reads no SRDF (read_srdf)")
        say("collision matrix: mace.robots.collision_matrix missing; adjacent pairs only")
        return robot, None
    collision_matrix, read_srdf, matrix_cls = tools
    t0 = time.perf_counter()
    if saved is not None and saved.exists():
        from mace import _files

        try:
            data = _files.parse_json(_files.read_text(saved, 64 << 20))
        except (OSError, _files.FileProblem) as e:
            raise InputError(f"{saved}: not a collision matrix ({e})") from None
        matrix = matrix_cls.from_dict(data, robot, where=str(saved))
        what = f"from {saved}"
    elif config.srdf is not None:
        matrix = read_srdf(config.srdf)
        what = f"from {config.srdf}"
    else:
        matrix = collision_matrix(robot, samples=config.collision_samples, seed=config.seed)
        what = f"from {config.collision_samples} random configurations"
    say(
        f"collision matrix {what}: {len(matrix.disabled)} pairs disabled "
        f"in {time.perf_counter() - t0:.1f} s"
    )
    return UrdfRobot(path, disabled_collisions=matrix, **kw), matrix


def robot_metadata(robot: UrdfRobot) -> dict[str, Any]:
    """What a prior records about its robot (see :func:`prior_metadata`)."""
    path = Path(robot.urdf_path)
    held = dict(getattr(robot, "held_values", getattr(robot, "_held", {})))
    describe = getattr(robot, "describe", None)
    d = describe() if callable(describe) else {}
    base_link = d.get("base_link", robot.link_names[0])
    extra = {k: d[k] for k in ("continuous", "mimic") if k in d}
    return {
        "kind": "panda" if isinstance(robot, Panda) else "urdf",
        "urdf_name": path.name,
        "urdf_sha256": urdf_digest(path),
        "pybullet_data_path": pybullet_data_relative(path),
        "ee_link": robot.ee_link,
        "base_link": str(base_link),
        "joint_names": list(robot.joint_names),
        "lower": [float(x) for x in robot.lower],
        "upper": [float(x) for x in robot.upper],
        "held": {str(k): float(x) for k, x in held.items()},
        "base_position_trained": [float(x) for x in robot.base_position],
        "continuous_range": float(getattr(robot, "continuous_range", math.pi)),
        **extra,
    }


def prior_metadata(
    robot: UrdfRobot,
    condition: str,
    matrix: Any,
    training: dict[str, Any],
    config: IKTrainConfig,
) -> dict[str, Any]:
    """The metadata of an exported IK prior: ``robot`` (:func:`robot_metadata`: URDF file
    name, content SHA-256 and pybullet_data-relative path, ee and base links, joint names
    and limits, held joints), ``condition``, ``collision_matrix`` (:func:`matrix_dict`),
    ``training`` (held-out log-likelihood, iterations, time) and ``train`` (the settings)."""
    return {
        "robot": robot_metadata(robot),
        "condition": condition,
        "collision_matrix": matrix_dict(robot, matrix),
        "training": dict(training),
        "data_geometry": data_geometry(config),
        "train": dataclasses.asdict(config),
        # the keys of earlier releases' panda-ik metadata
        "iterations_done": training.get("iterations"),
        "final_loss": training.get("final_loss"),
        "heldout_log_likelihood": training.get("heldout_log_likelihood"),
        "train_time_s": training.get("train_time_s"),
    }


@dataclass
class IKTrainResult:
    model: AutoregressiveIK
    history: list[dict[str, float]]
    heldout_log_likelihood: float | None
    train_time_s: float
    out_dir: Path | None

    @property
    def final_loss(self) -> float:
        tail = self.history[-100:]
        return float(np.mean([h["loss"] for h in tail])) if tail else math.nan


def learning_rate(config: IKTrainConfig, it: int) -> float:
    """The learning rate of step ``it`` (0-based): linear warm-up, then cosine decay."""
    if it < config.warmup:
        return config.lr * (it + 1) / config.warmup
    span = max(config.iterations - config.warmup, 1)
    t = min((it - config.warmup) / span, 1.0)
    lo = config.lr * config.final_lr_fraction
    return lo + 0.5 * (config.lr - lo) * (1 + math.cos(math.pi * t))


@torch.no_grad()
def heldout_log_likelihood(model: AutoregressiveIK, q: Any, ee: Any, chunk: int = 16384) -> float:
    """Mean ``log p(q | ee)`` (nats per configuration, ``q`` in radians) over the pairs."""
    qt = torch.as_tensor(q, dtype=torch.float32)
    et = torch.as_tensor(ee, dtype=torch.float32)
    total = 0.0
    for i in range(0, len(qt), chunk):
        total += float(model.log_prob(qt[i : i + chunk], et[i : i + chunk]).sum())
    return total / max(len(qt), 1)


def train_ik(
    config: IKTrainConfig | None = None,
    out_dir: str | Path | None = None,
    *,
    resume: bool = False,
    progress: bool = True,
    export_name: str | None = "panda-ik.pt",
    log: Callable[[str], None] | None = None,
) -> IKTrainResult:
    """Train an arm's :class:`~mace.models.AutoregressiveIK` prior by maximum likelihood
    (default settings: the Panda's shipped ``panda-ik``; see :class:`IKTrainConfig` for any
    URDF and for pose priors). The export's metadata is :func:`prior_metadata`.

    Args:
        config: the settings (default :class:`IKTrainConfig()` — the shipped prior's).
        out_dir: folder for ``checkpoint.pt`` (every ``checkpoint_every_s`` and at the end),
            ``history.json``, ``summary.json`` and the float16 export ``export_name``;
            None: write nothing.
        resume: continue from ``out_dir/checkpoint.pt`` when it exists (same settings;
            ``iterations`` may differ, which changes the schedule's remaining decay).
        progress: show a tqdm progress bar.
        export_name: file name of the float16 export in ``out_dir`` (None: no export).
        log: where plain-text progress lines go (default: ``tqdm.write``).

    Ctrl-C or SIGTERM stops after the current step with a checkpoint and re-raises
    ``KeyboardInterrupt``.
    """
    config = dataclasses.replace(config) if config is not None else IKTrainConfig()
    config.validate()
    say = log if log is not None else tqdm.write
    saved_matrix = None
    if resume and out_dir is not None and (Path(out_dir) / "checkpoint.pt").exists():
        saved_matrix = Path(out_dir) / MATRIX_FILE
    robot, matrix = build_robot(config, say, saved=saved_matrix)
    out, ckpt_path = prepare_run(config.threads, out_dir)
    if out is not None and matrix is not None:
        (out / MATRIX_FILE).write_text(json.dumps(matrix.to_dict()))

    t0 = time.perf_counter()
    cond = config.condition
    # the Panda's priors keep the capsule check they were trained with; any other arm is
    # checked on its convex hulls, the geometry its collision matrix was made with
    geometry = data_geometry(config)
    kw: dict[str, Any] = {"condition": cond, "geometry": geometry}
    q_np, ee_np = ik_training_data(robot, config.n_train, seed=config.seed, **kw)
    qh, eh = (
        ik_training_data(robot, config.n_heldout, seed=config.seed + 7_777_777, **kw)
        if config.n_heldout
        else (q_np[:0], ee_np[:0])
    )
    data_s = time.perf_counter() - t0
    say(f"data: {config.n_train} + {config.n_heldout} pairs in {data_s:.1f} s")
    q = torch.from_numpy(q_np)
    ee = torch.from_numpy(ee_np)

    torch.manual_seed(config.seed)
    model = AutoregressiveIK.for_robot(
        robot,
        reach=config.reach,
        hidden=config.hidden,
        layers=config.layers,
        components=config.components,
        condition=cond,
    )
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    gen = torch.Generator().manual_seed(config.seed)
    run = RunState(ckpt_path, model, opt, gen, dataclasses.asdict(config))
    if resume:
        run.resume(_RESUME_FIELDS, _RESUME_DEFAULTS, say)

    n = len(q)
    probe = slice(0, min(8192, len(qh)))

    def step(it: int) -> dict[str, float]:
        lr = learning_rate(config, it)
        for group in opt.param_groups:
            group["lr"] = lr
        idx = torch.randint(n, (config.batch_size,), generator=gen)
        loss = -model.log_prob(q[idx], ee[idx]).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return {"loss": loss.item(), "lr": lr}

    def log_line(tail: list[dict[str, float]]) -> str:
        rec = tail[-1]
        if len(qh):
            rec["heldout_ll"] = heldout_log_likelihood(model, qh[probe], eh[probe])
        return (
            f"nll {np.mean([h['loss'] for h in tail]):.4f}"
            f"  held-out ll {rec.get('heldout_ll', math.nan):.4f}  lr {rec['lr']:.2e}"
        )

    run_loop(
        run,
        step,
        iterations=config.iterations,
        desc=f"train {Path(export_name).stem if export_name else 'ik'}",
        progress=progress,
        checkpoint_every_s=config.checkpoint_every_s,
        say=say,
        log_every=config.log_every,
        log_line=log_line,
        postfix=lambda r: {"nll": f"{r['loss']:.3f}"},
    )
    history = run.history

    model.eval()
    held = heldout_log_likelihood(model, qh, eh) if len(qh) else None
    if held is not None:
        say(f"held-out mean log-likelihood ({len(qh)} pairs): {held:.4f} nats")
    result = IKTrainResult(
        model=model,
        history=history,
        heldout_log_likelihood=held,
        train_time_s=run.elapsed,
        out_dir=out,
    )
    summary = {
        "iterations": len(history),
        "pairs_seen": len(history) * config.batch_size,
        "final_loss": result.final_loss,
        "heldout_log_likelihood": held,
        "train_time_s": run.elapsed,
        "data_time_s": data_s,
        "s_per_iteration": run.elapsed / max(len(history), 1),
        "config": dataclasses.asdict(config),
    }
    training = {
        "iterations": len(history),
        "pairs_seen": len(history) * config.batch_size,
        "final_loss": result.final_loss,
        "heldout_log_likelihood": held,
        "heldout_pairs": len(qh),
        "train_time_s": run.elapsed,
        "data_time_s": data_s,
    }
    metadata = prior_metadata(robot, cond, matrix, training, config)
    summary["robot"] = metadata["robot"]
    summary["collision_pairs_disabled"] = len(metadata["collision_matrix"]["disabled"])
    name = export_name
    export = None if name is None else lambda folder: model.export(folder / name, metadata=metadata)
    finish(out, history, summary, export, say, what="float16 weights")
    return result


def ik_summary(result: Any) -> str:
    """The closing line of ``mace train panda-ik`` (and of every IK prior's training)."""
    return done_line(
        result.history,
        result.train_time_s,
        f"final nll {result.final_loss:.4f}",
        f"held-out log-likelihood {result.heldout_log_likelihood}",
    )


__all__ = [
    "MIN_COLLISION_SAMPLES",
    "IKTrainConfig",
    "IKTrainResult",
    "build_robot",
    "heldout_log_likelihood",
    "ik_summary",
    "learning_rate",
    "matrix_dict",
    "prior_metadata",
    "pybullet_data_relative",
    "resolve_urdf",
    "robot_metadata",
    "train_ik",
    "urdf_digest",
]
