"""Training of the autoregressive inverse-kinematics prior (``mace train panda-ik``).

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
from mace._trainloop import RunState, finish, prepare_run, run_loop
from mace.models.autoregressive import AutoregressiveIK, ik_training_data
from mace.robots import Panda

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
)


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
    """Train the Panda's :class:`~mace.models.AutoregressiveIK` prior by maximum likelihood.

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
    out, ckpt_path = prepare_run(config.threads, out_dir)

    robot = Panda()
    t0 = time.perf_counter()
    q_np, ee_np = ik_training_data(robot, config.n_train, seed=config.seed)
    qh, eh = (
        ik_training_data(robot, config.n_heldout, seed=config.seed + 7_777_777)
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
    )
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    gen = torch.Generator().manual_seed(config.seed)
    run = RunState(ckpt_path, model, opt, gen, dataclasses.asdict(config))
    if resume:
        run.resume(_RESUME_FIELDS, {}, say)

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
        desc="train panda-ik",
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
    metadata = {
        "robot": "panda (pybullet_data franka_panda/panda.urdf), base at origin",
        "train": dataclasses.asdict(config),
        "iterations_done": len(history),
        "final_loss": result.final_loss,
        "heldout_log_likelihood": held,
        "train_time_s": run.elapsed,
    }
    name = export_name
    export = None if name is None else lambda folder: model.export(folder / name, metadata=metadata)
    finish(out, history, summary, export, say, what="float16 weights")
    return result


__all__ = ["IKTrainConfig", "IKTrainResult", "heldout_log_likelihood", "learning_rate", "train_ik"]
