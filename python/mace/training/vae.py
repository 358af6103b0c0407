"""The point-cloud VAE trainer (and the contact CVAE baseline's): ``mace train boxes``,
``airplanes``, ``airplanes-cvae`` and, on a user's folder, ``shapes`` (:mod:`mace.training.shapes`),
over the one loop of :mod:`mace.training.loop` (checkpoints, resume, SIGTERM).

The completion-domain prior follows the seed (appendix, point-cloud completion): 10K procedural
boxes of 2048 points, latent 128, σ_z = 1, β_rec = 1, β_KL = 0.1, Adam 2e-4, batch 64, random
rotations about z in [−π, π].

CPU budget (2 cores, torch 2 threads). The seed trains for 2000 iterations on a GPU. Here the
encoder dominates a batch-64 step: its forward+backward costs ≈ 2.1 s with all 2048 points,
≈ 0.37 s with 512 and ≈ 0.17 s with 256 (idle machine); the Chamfer loss (Rust ``knn`` both ways,
64 × 2048 vs 2048) adds ≈ 0.1 s, decoder and Adam ≈ 0.05 s. The lever is to encode a random
subset of each cloud's points (``encoder_points``, fresh every step; PointNet's max-pool
tolerates it) while the decoder still reconstructs — and the Chamfer loss still compares
against — all 2048 points. 300-step runs with 512 and 256 encoder points gave the same training
loss (14.64 vs 14.66) and held-out Chamfer (26.5 vs 24.6), so the shipped prior uses
``encoder_points=256``: ≈ 0.25 s per step on an idle machine, 4.2 × the seed's iterations,
``iterations=8368`` (:data:`BOXES_ITERATIONS`, ≈ 35 min on an idle machine). The shipped run
reached a final training loss of 3.54 and a held-out reconstruction Chamfer of 2.00 (k = 1,
mean over 256 boxes; 2.68 at 6200 iterations, 6.74 at 4000).
Its log and summary are in ``scripts/boxes_training.log`` and ``scripts/boxes_summary.json``.

Reproduce the shipped weights with ``mace train boxes --out runs/boxes`` (defaults = the shipped
settings; ``--resume`` continues an interrupted run on the same random stream, so the result
matches an uninterrupted run).

The shipped priors' settings live with their domains: ``mace.domains.completion.train.BOXES``,
``mace.domains.grasp.train.AIRPLANES`` and ``AIRPLANES_CVAE`` (see
``scripts/airplanes_training.md``).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor
from tqdm.auto import tqdm

from mace import _validate
from mace.data import airplanes, boxes
from mace.errors import InputError
from mace.models.cvae import ContactCVAE, CVAELoss
from mace.models.vae import PointCloudVAE, VAELoss, chamfer_distance
from mace.training.loop import RunState, done_line, finish, prepare_run, run_loop

#: Iterations of the shipped "boxes" prior (fits in about an hour on 2 CPU cores).
BOXES_ITERATIONS = 8368
#: The datasets :func:`train_vae` generates (``dataset="folder"``: the clouds the caller
#: passes as ``data`` and ``heldout``, ``mace train shapes``, :mod:`mace.training.shapes`).
DATASETS = ("boxes", "airplanes")

#: Config fields that must match for ``resume`` to continue a run.
_RESUME_FIELDS = (
    "dataset",
    "n_train",
    "points",
    "encoder_points",
    "latent_dim",
    "sigma_z",
    "beta_rec",
    "beta_kl",
    "lr",
    "batch_size",
    "rotation",
    "seed",
    "model",
    "conditional",
    "fingers",
    "radius",
    "kl_warmup",
)


@dataclass
class TrainConfig:
    """Settings of :func:`train_vae` (defaults: the seed's completion-domain prior; the
    grasping domain's are :meth:`preset` ``("airplanes")`` and ``("airplanes-cvae")``).

    Attributes:
        dataset: the data generator, ``"boxes"`` (:func:`mace.data.boxes`) or
            ``"airplanes"`` (:func:`mace.data.airplanes`), or ``"folder"`` (clouds passed to
            :func:`train_vae` as ``data`` and ``heldout``).
        n_train: training clouds (seed: 10K).
        n_heldout: held-out clouds for the final reconstruction Chamfer.
        points: points per cloud (seed: 2048).
        encoder_points: points of each cloud fed to the encoder per step (random subset, fresh
            every step); None or >= points: all of them.
        latent_dim, sigma_z, beta_rec, beta_kl: VAE size, prior σ and loss weights.
        lr, batch_size, iterations: Adam learning rate, batch size, number of steps.
        rotation: training clouds are rotated about z by an angle ~ U[−rotation, rotation].
        seed: seeds the data, the initialisation and every random choice of the run.
        threads: torch intra-op threads (None: leave torch's setting).
        checkpoint_every_s: seconds between checkpoints (plus one at the end).
        log_every: iterations between plain-text log lines (0: none).
        model: extra model keyword arguments (e.g. smaller layers in tests).
        conditional: train the :class:`~mace.models.ContactCVAE` baseline instead of the
            VAE, conditioned on each (rotated) training cloud's finger contacts.
        fingers, radius: the contact layout of the condition (:class:`~mace.tasks.GraspTask`).
        kl_warmup: train a plain autoencoder (β_KL = 0, no reparameterisation noise) for
            ``kl_warmup`` steps, then ramp both linearly to their values over as many steps
            (0: none; the VAE only, the CVAE ignores it). The airplanes VAE needs it: with
            the seed's settings from the first step — and with ramps that start at once —
            runs collapsed onto the prior within 100 steps (KL 0.1–1 nats, reconstruction
            stuck at the mean airplane's Chamfer of 14.0, the encoder's pooled features
            constant across airplanes: their std 3.5e-4, half its ReLUs dead).
        init: a prior file (``mace.priors.load``) whose weights start the run instead of a
            random initialisation: a warm start, e.g. to train a shipped prior further. Its
            architecture must be the run's; Adam starts afresh. ``""``: none. A ``resume``
            reads the checkpoint's weights instead.
    """

    dataset: str = "boxes"
    n_train: int = 10_000
    n_heldout: int = 256
    points: int = 2048
    encoder_points: int | None = 256
    latent_dim: int = 128
    sigma_z: float = 1.0
    beta_rec: float = 1.0
    beta_kl: float = 0.1
    lr: float = 2e-4
    batch_size: int = 64
    iterations: int = BOXES_ITERATIONS
    rotation: float = math.pi
    seed: int = 0
    threads: int | None = 2
    checkpoint_every_s: float = 300.0
    log_every: int = 100
    model: dict[str, Any] = field(default_factory=dict)
    conditional: bool = False
    fingers: str = "default"
    radius: float = 0.04
    kl_warmup: int = 0
    init: str = ""

    def validate(self) -> None:
        """Raise :class:`~mace.InputError` on a setting that cannot work."""
        if self.dataset != "folder":  # a user's folder: data= and heldout= are given
            _validate.choice("dataset", self.dataset, DATASETS)
        _validate.positive_real("radius", self.radius)
        for name in ("n_train", "points", "latent_dim", "batch_size"):
            _validate.positive_int(name, getattr(self, name))
        for name in ("n_heldout", "iterations", "log_every", "kl_warmup"):
            _validate.nonneg_int(name, getattr(self, name))
        ep = self.encoder_points
        if ep is not None and (
            isinstance(ep, bool) or not isinstance(ep, numbers.Integral) or ep < 1
        ):
            raise _validate.fail("encoder_points", "an integer ≥ 1 or None", ep)
        for name in ("lr", "sigma_z"):
            _validate.positive_real(name, getattr(self, name))
        for name in ("beta_rec", "beta_kl", "rotation"):
            _validate.nonneg_real(name, getattr(self, name))
        _validate.seed("seed", self.seed)
        if self.threads is not None:
            _validate.positive_int("threads", self.threads)
        if not isinstance(self.init, (str, Path)):
            raise _validate.fail("init", "a prior file's path or ''", self.init)


@dataclass
class TrainResult:
    """What :func:`train_vae` returns.

    Attributes:
        model: the trained VAE (eval mode, float32).
        history: one dict per step: iteration, loss, rec, kl, time (s since the start).
        heldout_chamfer: mean symmetric Chamfer (k = 1, squared distances summed over the
            points) between the held-out clouds and their reconstructions from μ; None when
            ``n_heldout`` is 0.
        train_time_s: wall time spent in training steps (over resumes).
        out_dir: where checkpoints and the export were written (None: nowhere).
    """

    model: PointCloudVAE | ContactCVAE
    history: list[dict[str, float]]
    heldout_chamfer: float | None
    train_time_s: float
    out_dir: Path | None

    @property
    def final_loss(self) -> float:
        """Mean training loss over the last (up to) 50 steps."""
        tail = self.history[-50:]
        return float(np.mean([h["loss"] for h in tail])) if tail else float("nan")


def rotate_z(x: Tensor, angle: Tensor) -> Tensor:
    """Rotate clouds x (B, N, 3) about z by ``angle`` (B,) radians."""
    c, s = torch.cos(angle)[:, None], torch.sin(angle)[:, None]
    px, py, pz = x.unbind(-1)
    return torch.stack([c * px - s * py, s * px + c * py, pz], dim=-1)


def random_point_subset(x: Tensor, m: int, generator: torch.Generator | None = None) -> Tensor:
    """A random subset of m points of each cloud (B, N, 3) → (B, m, 3), without replacement."""
    if m >= x.shape[1]:
        return x
    keys = torch.rand(x.shape[0], x.shape[1], generator=generator)
    idx = keys.argsort(dim=1)[:, :m]
    return torch.gather(x, 1, idx[:, :, None].expand(-1, -1, 3))


@torch.no_grad()
def heldout_chamfer(model: PointCloudVAE, clouds: Tensor, chunk: int = 64) -> float:
    """Mean Chamfer (k = 1) between clouds (B, N, 3) and their reconstructions from μ."""
    was_training = model.training
    model.eval()
    parts = [
        chamfer_distance(model.reconstruct(clouds[i : i + chunk]), clouds[i : i + chunk])
        for i in range(0, len(clouds), chunk)
    ]
    model.train(was_training)
    return float(torch.cat(parts).mean())


def _make_data(config: TrainConfig) -> tuple[Tensor, Tensor]:
    if config.dataset == "folder":
        raise _validate.fail("data", "the clouds of a 'folder' dataset (and heldout)", None)
    make = boxes if config.dataset == "boxes" else airplanes
    train = torch.from_numpy(make(config.n_train, config.points, seed=config.seed))
    held = torch.from_numpy(make(config.n_heldout, config.points, seed=config.seed + 1_000_003))
    return train, held


class _Conditioner:
    """The CVAE's condition of clouds (B, N, 3): their finger contacts under a layout."""

    def __init__(self, config: TrainConfig) -> None:
        from mace.tasks.grasp import finger_layout

        self.directions = finger_layout(config.fingers)
        self.radius = config.radius

    def __call__(self, x: Tensor) -> Tensor:
        from mace.models.cvae import contact_condition
        from mace.scoring import finger_contacts

        points, _, hit = finger_contacts(x.detach().contiguous(), self.directions, self.radius)
        return contact_condition(points, hit)


@torch.no_grad()
def heldout_chamfer_cvae(
    model: ContactCVAE, clouds: Tensor, condition: _Conditioner, chunk: int = 64
) -> float:
    """Mean Chamfer (k = 1) between clouds and the CVAE's reconstructions from μ of q(z|x)."""
    was_training = model.training
    model.eval()
    parts = []
    for i in range(0, len(clouds), chunk):
        x = clouds[i : i + chunk]
        mu, _ = model.encode(x)
        pmu, _ = model.prior(condition(x))
        parts.append(chamfer_distance(model.decode(mu, pmu), x))
    model.train(was_training)
    return float(torch.cat(parts).mean())


def _warm_start(model: torch.nn.Module, path: str, say: Callable[[str], None]) -> None:
    """Copy the weights of the prior file ``path`` into ``model`` (``TrainConfig.init``)."""
    from mace import priors

    if not Path(path).is_file():
        raise _validate.fail("init", "a prior file (mace.priors.load)", path)
    source = priors.load(path)
    source = getattr(source, "vae", source)  # a point-cloud prior loads wrapped (MACE-VAE)
    if type(source) is not type(model):
        raise InputError(
            f"init: {path} holds a {type(source).__name__}, this run trains a "
            f"{type(model).__name__}"
        )
    mine, theirs = model.state_dict(), source.state_dict()
    diff = sorted(
        k for k in mine.keys() | theirs.keys()
        if k not in mine or k not in theirs or mine[k].shape != theirs[k].shape
    )  # fmt: skip
    if diff:
        raise InputError(
            f"init: {path} has another architecture than this run (first differences: "
            f"{diff[:3]}); use the settings it was trained with"
        )
    model.load_state_dict({k: v.to(mine[k].dtype) for k, v in theirs.items()})
    say(f"weights initialised from {path}")


def train_vae(
    config: TrainConfig | None = None,
    out_dir: str | Path | None = None,
    *,
    resume: bool = False,
    progress: bool = True,
    data: Tensor | None = None,
    heldout: Tensor | None = None,
    export_name: str | None = "auto",
    log: Callable[[str], None] | None = None,
    metadata: dict[str, Any] | None = None,
    summary: dict[str, Any] | None = None,
) -> TrainResult:
    """Train a :class:`PointCloudVAE` (or, with ``config.conditional``, the
    :class:`~mace.models.ContactCVAE` baseline) on procedural boxes or airplanes (or ``data``).

    Each step draws ``batch_size`` training clouds (with replacement), rotates each about z
    by a random angle in [−rotation, rotation], encodes a random ``encoder_points`` subset of
    its points, and minimises β_rec · Chamfer(reconstruction, full rotated cloud) +
    β_KL · KL(q(z|x) ‖ N(0, σ_z²)) with Adam. The CVAE's KL is to its conditional prior
    p(z | c), c = the rotated cloud's finger contacts (``config.fingers``, ``config.radius``).

    Args:
        config: the settings (default :class:`TrainConfig()` — the shipped prior's).
        out_dir: folder for ``checkpoint.pt`` (every ``checkpoint_every_s`` and at the end),
            ``history.json`` and the compact export ``export_name``; None: write nothing.
        resume: continue from ``out_dir/checkpoint.pt`` when it exists (same settings needed;
            ``iterations`` may be raised to train longer).
        progress: show a tqdm progress bar.
        data: training clouds (n, N, 3) instead of generating ``n_train`` boxes.
        heldout: held-out clouds instead of generating ``n_heldout`` boxes.
        export_name: file name of the weights export in ``out_dir`` (None: no export;
            ``"auto"``: ``<dataset>.pt``, ``<dataset>-cvae.pt`` for the CVAE).
        log: where plain-text progress lines go (default: ``tqdm.write``).
        metadata: more entries of the export's metadata (e.g. a data convention).
        summary: more entries of ``summary.json``.

    Returns:
        A :class:`TrainResult`.
    """
    config = dataclasses.replace(config) if config is not None else TrainConfig()
    config.validate()
    say = log if log is not None else tqdm.write
    out, ckpt_path = prepare_run(config.threads, out_dir)

    if data is None or (heldout is None and config.n_heldout > 0):
        gen_train, gen_held = _make_data(
            dataclasses.replace(config, n_train=1 if data is not None else config.n_train)
        )
        data = gen_train if data is None else data
        heldout = gen_held if heldout is None else heldout
    data = torch.as_tensor(data, dtype=torch.float32)
    if data.ndim != 3 or data.shape[-1] != 3 or len(data) == 0:
        raise _validate.fail_shape("data", "shape (n>0, N, 3)", data.shape)

    torch.manual_seed(config.seed)
    condition = _Conditioner(config) if config.conditional else None
    model: PointCloudVAE | ContactCVAE
    if condition is not None:
        model = ContactCVAE(
            fingers=len(condition.directions),
            latent_dim=config.latent_dim,
            num_points=data.shape[1],
            **config.model,
        )
    else:
        model = PointCloudVAE(
            latent_dim=config.latent_dim,
            num_points=data.shape[1],
            sigma_z=config.sigma_z,
            **config.model,
        )
    if config.init:
        _warm_start(model, config.init, say)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    gen = torch.Generator().manual_seed(config.seed)
    run = RunState(ckpt_path, model, opt, gen, dataclasses.asdict(config))
    if resume:  # defaults stand in for fields that older checkpoints lack
        run.resume(_RESUME_FIELDS, dataclasses.asdict(TrainConfig()), say)

    model.train()
    n = len(data)
    enc_points = config.encoder_points or data.shape[1]

    def step(it: int) -> dict[str, float]:
        idx = torch.randint(n, (config.batch_size,), generator=gen)
        angle = (torch.rand(config.batch_size, generator=gen) * 2 - 1) * config.rotation
        x = rotate_z(data[idx], angle)
        x_in = random_point_subset(x, enc_points, gen)
        beta_kl, noise = config.beta_kl, 1.0
        if config.kl_warmup > 0:
            noise = min(1.0, max(0.0, it / config.kl_warmup - 1.0))
            beta_kl *= noise
        terms: VAELoss | CVAELoss
        if isinstance(model, ContactCVAE):
            assert condition is not None
            terms = model.loss(
                x_in, condition(x), x, beta_rec=config.beta_rec, beta_kl=beta_kl, generator=gen
            )
        else:
            terms = model.loss(
                x_in, x, beta_rec=config.beta_rec, beta_kl=beta_kl, generator=gen, noise=noise
            )
        opt.zero_grad(set_to_none=True)
        terms.loss.backward()
        opt.step()
        return {
            "loss": terms.loss.detach().item(),
            "rec": terms.rec.detach().item(),
            "kl": terms.kl.detach().item(),
        }

    def log_line(tail: list[dict[str, float]]) -> str:
        return (
            f"loss {np.mean([h['loss'] for h in tail]):.4f}"
            f"  rec {np.mean([h['rec'] for h in tail]):.4f}"
            f"  kl {np.mean([h['kl'] for h in tail]):.2f}"
        )

    run_loop(
        run,
        step,
        iterations=config.iterations,
        desc="train vae",
        progress=progress,
        checkpoint_every_s=config.checkpoint_every_s,
        say=say,
        log_every=config.log_every,
        log_line=log_line,
        postfix=lambda r: {
            "loss": f"{r['loss']:.3f}",
            "rec": f"{r['rec']:.3f}",
            "kl": f"{r['kl']:.1f}",
        },
    )
    history = run.history

    model.eval()
    held = None
    if heldout is not None and len(heldout) > 0:
        held_clouds = torch.as_tensor(heldout, dtype=torch.float32)
        if condition is not None:
            held = heldout_chamfer_cvae(model, held_clouds, condition)  # type: ignore[arg-type]
        else:
            held = heldout_chamfer(model, held_clouds)  # type: ignore[arg-type]
        say(f"held-out reconstruction Chamfer (k=1, mean over {len(heldout)}): {held:.4f}")
    result = TrainResult(
        model=model, history=history, heldout_chamfer=held, train_time_s=run.elapsed, out_dir=out
    )
    if export_name == "auto":
        export_name = f"{config.dataset}{'-cvae' if config.conditional else ''}.pt"
    extra_summary = summary or {}
    summary = {
        "iterations": len(history),
        "final_loss": result.final_loss,
        "heldout_chamfer": held,
        "train_time_s": run.elapsed,
        "s_per_iteration": run.elapsed / max(len(history), 1),
        "config": dataclasses.asdict(config),
        **extra_summary,
    }
    extra_metadata = metadata or {}
    metadata = {
        "dataset": config.dataset,
        "train": dataclasses.asdict(config),
        "iterations_done": len(history),
        "final_loss": result.final_loss,
        "heldout_chamfer": held,
        "train_time_s": run.elapsed,
        **extra_metadata,
    }
    name = export_name
    export = None if name is None else lambda folder: model.export(folder / name, metadata=metadata)
    finish(out, history, summary, export, say)
    return result


def vae_summary(result: Any) -> str:
    """The closing line of ``mace train`` for a point-cloud VAE (or the CVAE)."""
    return done_line(
        result.history,
        result.train_time_s,
        f"final loss {result.final_loss:.4f}",
        f"held-out Chamfer {result.heldout_chamfer}",
    )


__all__ = [
    "BOXES_ITERATIONS",
    "DATASETS",
    "TrainConfig",
    "TrainResult",
    "heldout_chamfer",
    "heldout_chamfer_cvae",
    "random_point_subset",
    "rotate_z",
    "train_vae",
    "vae_summary",
]
