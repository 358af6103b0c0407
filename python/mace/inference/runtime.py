"""What a run needs from torch and the process: seeding without leaking the RNG state,
derived seeds, the intra-op thread count, the Ctrl-C guard, Adam (and :func:`warm_up`), and
the minibatch index stream."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "BAR_INTERVAL",
    "adam",
    "derived_seed",
    "index_stream",
    "interrupt_guard",
    "seeded",
    "torch_threads",
    "warm_up",
]

BAR_INTERVAL = 0.1  # seconds between progress-bar refreshes


def warm_up() -> float:
    """Pay torch's one-time optimiser set-up now: the first step of any ``torch.optim``
    optimiser imports ``torch._dynamo`` (≈ 1.5 s with torch 2.15), which would otherwise land
    in the first :func:`tune` of a process. Benchmarks call this before starting the clock.
    Returns the seconds it took (≈ 0 after the first call)."""
    t0 = time.perf_counter()
    p = torch.zeros(1, requires_grad=True)
    p.grad = torch.zeros(1)
    adam([p], 1e-3).step()
    return time.perf_counter() - t0


def adam(params: list[Tensor], lr: float) -> torch.optim.Optimizer:
    """Adam, fused (one kernel for all parameters) where torch supports it for these
    tensors: on the CPU it is ~10x faster than the per-tensor loop for a model of ~1M
    weights (the IK prior: 2 ms instead of 20 ms a step), which dominated the IK tunings."""
    if params and all(p.is_floating_point() for p in params):
        try:
            return torch.optim.Adam(params, lr=lr, fused=True)
        except (RuntimeError, TypeError, ValueError):
            pass
    return torch.optim.Adam(params, lr=lr)


@contextlib.contextmanager
def interrupt_guard() -> Iterator[dict[str, bool]]:
    """While :func:`tune` runs in the main thread with Python's default SIGINT handler, a
    Ctrl-C is also recorded in the yielded dict, so that one swallowed by a library (torch's
    lazy imports catch everything) still stops the run at the next step."""
    import signal
    import threading

    hit = {"sigint": False}
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield hit
        return

    def handler(signum: int, frame: Any) -> None:
        hit["sigint"] = True
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        yield hit
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def index_stream(gen: torch.Generator, n: int, batch: int, rows: int) -> Tensor:
    """``rows`` minibatches of ``batch`` indices from concatenated random permutations of n."""
    need = rows * batch
    perms = [torch.randperm(n, generator=gen) for _ in range(-(-need // n))]
    return torch.cat(perms)[:need].view(rows, batch)


def derived_seed(seed: int, stream: int) -> int:
    """A seed for an auxiliary generator, decorrelated from ``seed`` itself.

    Two mt19937 generators seeded alike produce the same bits: the minibatch permutations
    would then be correlated with the samples (and bias the fit). SeedSequence mixes them.
    """
    state = np.random.SeedSequence([seed % 2**64, stream]).generate_state(1, np.uint64)
    return int(state[0])


@contextlib.contextmanager
def seeded(seed: int, device: torch.device) -> Iterator[None]:
    """Seed torch's CPU generator (and ``device``'s, if CUDA) without leaking the state."""
    cuda = device.type == "cuda"
    index = (
        (device.index if device.index is not None else torch.cuda.current_device()) if cuda else 0
    )
    with torch.random.fork_rng(devices=[index] if cuda else []):
        torch.random.default_generator.manual_seed(seed)
        if cuda:
            with torch.cuda.device(index):
                torch.cuda.manual_seed(seed)
        yield


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch intra-op threads (``None``: unchanged)."""
    before = torch.get_num_threads()
    if n is None or n == before:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
