"""The machine a timing was taken on, in one line: every quoted time names its CPU and SIMD
level (timings of the same run differ 2-3x between an AVX-512 and an AVX2-only CPU)."""

from __future__ import annotations

import os
import platform
from functools import cache

__all__ = ["cpu_model", "machine_line"]


@cache
def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, ``platform`` elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine_line() -> str:
    """``"AMD EPYC, 2 CPUs, kernels avx512, torch 2.13.0 on 2 threads"``."""
    import torch

    from mace import _core

    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (
        f"{cpu_model()}, {cpus} CPUs, kernels {_core.simd_level()}, "
        f"torch {torch.__version__} on {torch.get_num_threads()} threads"
    )
