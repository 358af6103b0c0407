"""The best samples of a run: a running top-k of every scored sample, kept on the CPU."""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

from mace._samples import concat, to_cpu

__all__ = ["BestBuffer"]


class BestBuffer:
    """Running top-``keep`` of all scored samples, kept on the CPU (bounded memory).

    Stored as chunks ``(samples, scores, index_device)``; chunks of tensors (or of batch
    objects that can be concatenated) are merged into one after each update. Only samples
    that enter the buffer are copied off the device.
    """

    def __init__(self, keep: int) -> None:
        self.keep = max(1, keep)
        self.chunks: list[tuple[Any, Tensor, torch.device]] = []
        #: the type of the best samples of a loaded run that could not be saved
        self.unsaved: str | None = None
        self._mergeable = True
        self._worst = -math.inf  # lowest kept score

    def __len__(self) -> int:
        return sum(len(c[1]) for c in self.chunks)

    def update(self, x: Any, scores: Tensor, index_device: torch.device) -> None:
        new_scores = scores.detach().to("cpu", torch.float64)
        n_old = len(self)
        # candidates of the new draw: at most `keep`, and better than the worst kept one
        # when the buffer is full (late in a run, few new samples qualify)
        cand = torch.arange(len(new_scores))
        if n_old >= self.keep:
            cand = (new_scores > self._worst).nonzero().squeeze(1)
            if len(cand) == 0:
                return
        if len(cand) > self.keep:
            cand = cand[torch.topk(new_scores[cand], self.keep).indices]
        cand_scores = new_scores[cand]
        all_scores = torch.cat([*(c[1] for c in self.chunks), cand_scores])
        kept = torch.topk(all_scores, min(self.keep, len(all_scores))).indices
        mask = torch.zeros(len(all_scores), dtype=torch.bool)
        mask[kept] = True
        chunks: list[tuple[Any, Tensor, torch.device]] = []
        offset = 0
        for cx, cs, dev in self.chunks:  # a single chunk unless samples cannot be merged
            m = mask[offset : offset + len(cs)]
            offset += len(cs)
            if bool(m.all()):
                chunks.append((cx, cs, dev))
            elif bool(m.any()):
                sel = m.nonzero().squeeze(1)
                chunks.append((cx[sel.to(dev)], cs[sel], dev))
        sel = mask[offset:].nonzero().squeeze(1)
        if len(sel):
            sub, moved = to_cpu(x[cand[sel].to(index_device)])
            chunks.append((sub, cand_scores[sel], torch.device("cpu") if moved else index_device))
        self.chunks = chunks
        if self._mergeable and len(chunks) > 1:
            try:
                merged = concat([c[0] for c in chunks])
            except TypeError:
                self._mergeable = False
            else:
                self.chunks = [(merged, torch.cat([c[1] for c in chunks]), chunks[0][2])]
        self._worst = float(all_scores[kept].min())

    def merged(self) -> tuple[Any, Tensor]:
        if not self.chunks:
            return None, torch.empty(0, dtype=torch.float64)
        if len(self.chunks) == 1:
            return self.chunks[0][0], self.chunks[0][1]
        try:
            merged = concat([c[0] for c in self.chunks])
        except TypeError as e:
            raise TypeError(
                f"cannot concatenate sample batches of type {type(self.chunks[0][0]).__name__}: "
                "give the type a `cat(list)` class method or make it a dataclass of tensors"
            ) from e
        return merged, torch.cat([c[1] for c in self.chunks])

    def top(self, n: int) -> tuple[Any, Tensor]:
        samples, scores = self.merged()
        if samples is None:
            if self.unsaved is not None:
                raise RuntimeError(
                    f"the best samples (a {self.unsaved}) were not saved with this run: "
                    "only tensors, mace's own sample types (LatentSamples) and dataclasses "
                    "registered with mace.register_sample_type(cls) are"
                )
            raise RuntimeError("no samples were scored before the run stopped")
        order = torch.sort(scores, descending=True, stable=True).indices[:n]
        if isinstance(samples, Tensor):
            return samples[order], scores[order]
        dev = self.chunks[0][2] if len(self.chunks) == 1 else torch.device("cpu")
        return samples[order.to(dev)], scores[order]
