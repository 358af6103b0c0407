"""The one training loop every trainer of :mod:`mace.training` runs on: one checkpoint file
per run, resume, SIGTERM handling, the loop itself (:func:`run_loop`) and the files written at
the end (:func:`finish`)."""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import torch
from tqdm.auto import tqdm

from mace.errors import FormatError, InputError

__all__ = [
    "RunState",
    "catch_sigterm",
    "done_line",
    "finish",
    "prepare_run",
    "run_loop",
    "save_atomically",
]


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
    """``torch.save`` with a checksum to a temporary file, then rename (a crash never leaves
    half a file; :meth:`RunState.resume` detects a damaged one)."""
    from mace._saves import save_checked

    save_checked(path, state)


def _plain(x: Any, depth: int = 0) -> bool:
    """A JSON-like value (what a run's config holds), at most a few levels deep."""
    if x is None or isinstance(x, (bool, int, float, str)):
        return True
    if depth < 4 and isinstance(x, (list, tuple)):
        return all(_plain(e, depth + 1) for e in x)
    if depth < 4 and isinstance(x, dict):
        return all(isinstance(k, str) and _plain(e, depth + 1) for k, e in x.items())
    return False


def _check_checkpoint(state: dict[str, Any], path: Path, model: torch.nn.Module) -> None:
    """Raise :class:`FormatError` naming ``path`` and the field unless every field of a
    checkpoint has its type, and its model tensors the model's names and shapes (checked
    before anything is restored)."""

    def bad(field: str, what: str, got: Any) -> FormatError:
        return FormatError(f"{path}: {field}: expected {what}, got {got}", path=str(path))

    for key in ("config", "model", "optimizer", "generator", "history", "iteration", "elapsed_s"):
        if key not in state:
            raise FormatError(f"{path}: {key}: missing", path=str(path))
    config = state["config"]
    if not isinstance(config, dict) or not _plain(config):
        raise bad("config", "a dict of settings", type(config).__name__)
    tensors = state["model"]
    if not isinstance(tensors, dict) or not all(
        isinstance(k, str) and isinstance(t, torch.Tensor) for k, t in tensors.items()
    ):
        raise bad("model", "a dict of name → tensor", type(tensors).__name__)
    own = model.state_dict()
    if set(own) != set(tensors):
        missing, extra = sorted(set(own) - set(tensors)), sorted(set(tensors) - set(own))
        raise bad("model", "this run's model", f"missing {missing[:5]}, unexpected {extra[:5]}")
    for k, t in own.items():
        if tuple(tensors[k].shape) != tuple(t.shape):
            raise bad(f"model[{k!r}]", f"shape {tuple(t.shape)}", tuple(tensors[k].shape))
    if not isinstance(state["optimizer"], dict):
        raise bad("optimizer", "a dict", type(state["optimizer"]).__name__)
    gen = state["generator"]
    if not (isinstance(gen, torch.Tensor) and gen.dtype == torch.uint8 and gen.ndim == 1):
        raise bad("generator", "a 1-D uint8 tensor (an RNG state)", type(gen).__name__)
    history = state["history"]
    if not isinstance(history, list) or not all(
        isinstance(r, dict)
        and all(isinstance(k, str) and isinstance(v, (int, float)) for k, v in r.items())
        for r in history
    ):
        raise bad("history", "a list of {name: number} records", type(history).__name__)
    it, elapsed = state["iteration"], state["elapsed_s"]
    if type(it) is not int or it < 0 or it != len(history):
        raise bad("iteration", f"the number of history records ({len(history)})", repr(it)[:40])
    if type(elapsed) not in (int, float) or not (0.0 <= elapsed < math.inf):
        raise bad("elapsed_s", "a finite number of seconds ≥ 0", repr(elapsed)[:40])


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
        from mace._saves import load_checked

        state = load_checked(self.path)
        _check_checkpoint(state, self.path, self.model)
        try:
            saved = dict(state["config"])
            diff = [k for k in fields if saved.get(k, defaults.get(k)) != self.config[k]]
            if diff:
                raise InputError(f"cannot resume {self.path}: settings differ in {diff}")
            self.model.load_state_dict(state["model"])
            self.optimizer.load_state_dict(state["optimizer"])
            self.generator.set_state(state["generator"])
            self.history = [dict(r) for r in state["history"]]
            self.start, self.elapsed = int(state["iteration"]), float(state["elapsed_s"])
        except InputError:
            raise
        except (KeyError, TypeError, ValueError, RuntimeError, IndexError) as e:
            raise FormatError(
                f"{self.path}: not a checkpoint of this run ({type(e).__name__}: {str(e)[:200]})",
                path=str(self.path),
            ) from e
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

    def restore() -> None:
        signal.signal(signal.SIGTERM, previous)

    return event, restore


def run_loop(
    run: RunState,
    step: Callable[[int], Mapping[str, float]],
    *,
    iterations: int,
    desc: str,
    progress: bool,
    checkpoint_every_s: float,
    say: Callable[[str], None],
    log_every: int = 0,
    log_line: Callable[[list[dict[str, float]]], str] | None = None,
    postfix: Callable[[dict[str, float]], Mapping[str, str]] | None = None,
) -> None:
    """Run steps ``run.start .. iterations - 1`` (0-based), appending one record per step to
    ``run.history``, with a progress bar, checkpoints and a clean stop.

    ``step(it)`` does training step ``it`` and returns its values, ``loss`` among them; the
    record is ``{"iteration": it + 1, **values, "time": run.elapsed}`` (``run.elapsed``
    counts the time spent in ``step``). A non-finite loss raises ``FloatingPointError``.
    Every ``log_every`` steps (0: never), ``say`` gets the line ``"it N/iterations  "``,
    ``log_line(tail)`` and the time per step, where ``tail`` holds the last ``log_every``
    records; ``log_line`` may add entries to the last one (this step's record), e.g. a
    held-out estimate. ``postfix(record)`` gives the bar's postfix. A checkpoint is written
    every ``checkpoint_every_s`` seconds and after the last step.

    Ctrl-C (``KeyboardInterrupt``, also from ``step``) or SIGTERM (which stops after the
    current step) writes a checkpoint of the steps done and re-raises ``KeyboardInterrupt``.
    An interrupt from inside ``step`` first puts ``run.generator`` back where the step began,
    so that a resume draws that step's randomness again (exact unless the optimiser had
    started to update the weights).
    """
    history = run.history
    bar = tqdm(
        total=iterations,
        initial=run.start,
        disable=not progress,
        desc=desc,
        mininterval=5.0,
        dynamic_ncols=True,
    )
    last_ckpt = time.monotonic()
    terminate, restore_sigterm = catch_sigterm()
    try:
        for it in range(run.start, iterations):
            if terminate.is_set():
                raise KeyboardInterrupt
            rng = run.generator.get_state()
            t0 = time.perf_counter()
            try:
                values = step(it)
            except KeyboardInterrupt:
                run.generator.set_state(rng)
                raise
            run.elapsed += time.perf_counter() - t0
            rec = {"iteration": it + 1, **values, "time": run.elapsed}
            if not math.isfinite(rec["loss"]):
                raise FloatingPointError(f"non-finite loss at iteration {it + 1}: {rec}")
            history.append(rec)
            if postfix is not None:
                bar.set_postfix(postfix(rec), refresh=False)
            bar.update(1)
            if log_every and log_line is not None and (it + 1) % log_every == 0:
                body = log_line(history[-log_every:])
                say(
                    f"it {it + 1}/{iterations}  {body}"
                    f"  {run.elapsed / max(len(history), 1):.3f} s/it"
                    f"  {run.elapsed / 60:.1f} min"
                )
            if time.monotonic() - last_ckpt >= checkpoint_every_s:
                run.checkpoint(it + 1)
                last_ckpt = time.monotonic()
    except KeyboardInterrupt:
        say(f"interrupted at iteration {len(history)}; writing a checkpoint")
        run.checkpoint(len(history))
        raise
    finally:
        restore_sigterm()
        bar.close()
    run.checkpoint(iterations)


def finish(
    out: Path | None,
    history: list[dict[str, float]],
    summary: Mapping[str, Any],
    export: Callable[[Path], Path] | None,
    say: Callable[[str], None],
    what: str = "weights",
) -> None:
    """The end of a run in ``out`` (None: nothing): write ``history.json`` (the records) and
    ``summary.json`` (``summary``, indented), then ``export(out)`` (None: no export), which
    writes the weights file into ``out`` and returns its path; ``say`` reports it as
    ``"exported <what> to <path> (<size> MB)"``."""
    if out is None:
        return
    (out / "history.json").write_text(json.dumps(history))
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if export is not None:
        path = export(out)
        say(f"exported {what} to {path} ({path.stat().st_size / 1e6:.2f} MB)")


def done_line(history: list[dict[str, float]], train_time_s: float, *figures: str) -> str:
    """The closing line of ``mace train``: ``done: N iterations, M min, S s/it``, then the
    ``figures`` (e.g. ``final loss 3.5412``, ``held-out Chamfer 2.0``)."""
    n = max(len(history), 1)
    head = (
        f"done: {len(history)} iterations, {train_time_s / 60:.1f} min, {train_time_s / n:.3f} s/it"
    )
    return ", ".join([head, *figures])
