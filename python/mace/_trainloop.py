"""What the training scripts share: one checkpoint file per run, resume, SIGTERM handling."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import torch

from mace.errors import InputError


def prepare_run(threads: int | None, out_dir: str | Path | None) -> tuple[Path | None, Path | None]:
    """Set torch's thread count (None: leave it), create ``out_dir``; returns it and the
    run's checkpoint path (both None when nothing is written)."""
    if threads is not None:
        torch.set_num_threads(threads)
    if out_dir is None:
        return None, None
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return out, out / "checkpoint.pt"


def save_atomically(path: Path, state: dict[str, Any]) -> None:
    """``torch.save`` to a temporary file, then rename (a crash never leaves half a file)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(state, tmp)
    tmp.replace(path)


class RunState:
    """The resumable state of a training run: model, optimiser, RNG, history, step time.

    ``path`` is the checkpoint file (None: never written); ``config`` the run's settings as
    a dict (stored with every checkpoint, compared on resume).
    """

    def __init__(
        self,
        path: Path | None,
        model: torch.nn.Module,
        optimizer: torch.optim.Optimizer,
        generator: torch.Generator,
        config: Mapping[str, Any],
    ) -> None:
        self.path = path
        self.model, self.optimizer, self.generator = model, optimizer, generator
        self.config = dict(config)
        self.history: list[dict[str, float]] = []
        self.start = 0
        self.elapsed = 0.0

    def resume(
        self,
        fields: Iterable[str],
        defaults: Mapping[str, Any],
        say: Callable[[str], None],
    ) -> None:
        """Load the checkpoint if there is one; its ``fields`` must match this run's
        settings (``defaults`` stand in for fields older checkpoints lack)."""
        if self.path is None or not self.path.exists():
            return
        state = torch.load(self.path, map_location="cpu", weights_only=True)
        saved = state["config"]
        diff = [k for k in fields if saved.get(k, defaults.get(k)) != self.config[k]]
        if diff:
            raise InputError(f"cannot resume {self.path}: settings differ in {diff}")
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.history = list(state["history"])
        self.start, self.elapsed = int(state["iteration"]), float(state["elapsed_s"])
        say(f"resumed from {self.path} at iteration {self.start}")

    def checkpoint(self, iteration: int) -> None:
        """Write the state after ``iteration`` steps (nothing when ``path`` is None)."""
        if self.path is None:
            return
        save_atomically(
            self.path,
            {
                "iteration": iteration,
                "model": self.model.state_dict(),
                "optimizer": self.optimizer.state_dict(),
                "generator": self.generator.get_state(),
                "history": self.history,
                "elapsed_s": self.elapsed,
                "config": self.config,
            },
        )


def catch_sigterm() -> tuple[threading.Event, Callable[[], None]]:
    """An event that SIGTERM sets from now on (e.g. ``kill PID`` on a background run, where
    SIGINT is ignored), so a training loop can stop with a checkpoint as on Ctrl-C, and the
    function that puts the previous handler back. Off the main thread: a plain event."""
    event = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        return event, lambda: None
    previous = signal.signal(signal.SIGTERM, lambda *_: event.set())
    return event, lambda: signal.signal(signal.SIGTERM, previous)
