"""The per-joint networks of the IK prior: :class:`StackedMLP`, one MLP per joint batched
into stacked weights. Re-exported by :mod:`mace.models.autoregressive`.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

__all__ = ["StackedMLP"]


class StackedMLP(nn.Module):
    """``J`` MLPs of the same shape evaluated together: net ``j`` takes ``inputs[j]`` inputs
    (``≤ max(inputs)``), has ``layers`` hidden layers of ``hidden`` LeakyReLU units and
    ``outputs`` outputs. Weights are stacked ``(J, fan_in, fan_out)`` so that all nets run as
    one batched matrix product per layer (:meth:`forward_all`, used by the log-likelihood and
    its gradient) — 6 kernels instead of 42 for the paper's 7 nets, and 12 parameter tensors
    for the optimiser instead of 84. The first layer's rows beyond a net's own inputs are zero
    and are always fed zeros, so they get zero gradients and never change.
    Initialisation as ``nn.Linear`` (uniform in ±1/√fan_in, fan_in the net's own).
    """

    def __init__(self, inputs: Sequence[int], hidden: int, layers: int, outputs: int) -> None:
        super().__init__()
        self.inputs = [int(i) for i in inputs]
        j = len(self.inputs)
        sizes = [max(self.inputs)] + [hidden] * layers + [outputs]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        own = torch.tensor(self.inputs, dtype=torch.float32)
        for k in range(len(sizes) - 1):
            fan_in = own if k == 0 else torch.full((j,), float(sizes[k]))
            bound = (1.0 / fan_in.sqrt())[:, None, None]
            w = (torch.rand(j, sizes[k], sizes[k + 1]) * 2 - 1) * bound
            if k == 0:
                rows = torch.arange(sizes[0])[None, :, None]
                w = w * (rows < own[:, None, None]).float()
            b = (torch.rand(j, 1, sizes[k + 1]) * 2 - 1) * bound
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))

    def forward_all(self, x: Tensor) -> Tensor:
        """``x`` ``(J, n, max(inputs))`` (zeros beyond each net's inputs) → ``(J, n, outputs)``."""
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w)
            if k < last:
                x = nn.functional.leaky_relu(x)
        return x

    def forward_one(self, j: int, x: Tensor) -> Tensor:
        """Net ``j`` alone: ``x`` ``(n, inputs[j])`` → ``(n, outputs)``."""
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            wj = w[j, : x.shape[1]] if k == 0 else w[j]
            x = torch.addmm(b[j], x, wj)
            if k < last:
                x = nn.functional.leaky_relu(x)
        return x

    def inference_nets(self, multiple: int = 16) -> list[list[tuple[Tensor, Tensor]]]:
        """Detached per-net copies of the weights for fast forward passes without autograd
        (:meth:`forward_into`): net ``j``'s first layer keeps only its own ``inputs[j]`` rows,
        and the hidden width is zero-padded to a multiple of ``multiple`` (exact: a padded
        unit is always 0 and feeds nothing; the matrix products run on aligned widths)."""
        width = self.weights[0].shape[2]
        padded = -(-width // multiple) * multiple
        last = len(self.weights) - 1
        nets = []
        with torch.no_grad():
            for j, fan_in in enumerate(self.inputs):
                layers = []
                for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
                    wj = w[j, :fan_in] if k == 0 else w[j]
                    rows = wj.shape[0] if k == 0 else padded
                    cols = wj.shape[1] if k == last else padded
                    wp = wj.new_zeros(rows, cols)
                    wp[: wj.shape[0], : wj.shape[1]] = wj
                    bp = wj.new_zeros(cols)
                    bp[: wj.shape[1]] = b[j, 0]
                    layers.append((wp, bp))
                nets.append(layers)
        return nets

    @staticmethod
    def forward_into(net: list[tuple[Tensor, Tensor]], x: Tensor, scratch: Tensor) -> Tensor:
        """One net of :meth:`inference_nets` on ``x`` ``(n, fan_in)``, with the hidden
        activations written into ``scratch`` ``(2, ≥ n, padded width)`` (no allocations but
        the output's); returns ``(n, outputs)``."""
        n = x.shape[0]
        for k, (w, b) in enumerate(net[:-1]):
            dst = scratch[k % 2, :n]
            torch.addmm(b, x, w, out=dst)
            nn.functional.leaky_relu_(dst)
            x = dst
        w, b = net[-1]
        return torch.addmm(b, x, w)
