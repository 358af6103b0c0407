"""The two duck-typed protocols of :func:`mace.tune`: :class:`Model` and :class:`Task`, and
the types of its arguments. A leaf of :mod:`mace.inference`: nothing of mace is imported.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any, Literal, Protocol, runtime_checkable

from torch import Tensor

__all__ = ["MAX_SAMPLES", "MAX_STEPS", "Callback", "Method", "Model", "NanPolicy", "Task"]

Method = Literal["mace", "is", "best", "subset"]
NanPolicy = Literal["raise", "zero"]
#: ``callback(step, record)``; returning ``False`` (exactly) stops the run after that step.
Callback = Callable[[int, dict[str, Any]], "bool | None"]

#: The most steps (and restarts) of one run: its history is allocated up front.
MAX_STEPS = 10**7
#: The most samples per draw.
MAX_SAMPLES = 10**8


@runtime_checkable
class Model(Protocol):
    """A generative model :func:`tune` can fine-tune (duck-typed: no base class needed).

    ``sample(n)`` draws ``n`` samples. It is called under :func:`torch.no_grad` (not
    inference mode, so the samples can be fed to ``log_prob`` afterwards) and may return

    * a :class:`torch.Tensor` of any shape ``(n, ...)`` — joint vectors ``(n, 7)``, point
      clouds ``(n, 2048, 3)``, ...; or
    * any object that supports ``len(obj) == n`` and ``obj[index]`` with a 1-D
      ``torch.long`` index tensor, returning an object of the same kind — e.g. a dataclass
      holding the decoded samples *and* the latents that produced them, so that ``log_prob``
      can use a latent-space proxy. The engine never looks inside: it indexes the object to
      form minibatches and elites and hands the result to ``log_prob`` and ``task.score``.
      :meth:`TuneResult.best` additionally concatenates such objects: it uses a ``cat``
      class/static method of the type when there is one (``type(obj).cat(list_of_objs)``),
      concatenates the tensor fields of a dataclass otherwise, and moves them to the CPU
      with ``obj.cpu()`` when the type has that method.

    ``log_prob(x)`` returns the ``(len(x),)`` log-likelihoods (or a proxy) of samples ``x``
    (a result of ``sample`` indexed as above), differentiable in the tunable parameters.

    ``tunable_parameters()`` returns the leaf tensors (``requires_grad=True``) that Adam
    updates; everything else stays frozen. The parameters' device is where tuning runs.

    Optional: ``nll_backward_(x)``, a fused gradient step for ``method="mace"`` — set the
    ``.grad`` of every tunable parameter to the gradient of ``−mean log_prob(x)``
    (overwriting it) and return that loss. When the model has it, :func:`tune` calls it
    instead of ``log_prob`` + ``backward`` (:class:`mace.models.AutoregressiveIK` does it in
    one Rust call).

    Optional, for ``method="subset"``: the noise protocol, ``noise_dim`` (an int d,
    1 ≤ d ≤ :data:`mace.inference.subset.MAX_NOISE_DIM`, with ``samples · d`` ≤
    :data:`mace.inference.subset.MAX_NOISE`) and ``sample_from_noise(eps)``, which maps
    standard-normal noise ``eps`` ``(n, d)`` to ``n`` samples of the kind ``sample`` returns.

    The model must survive :func:`copy.deepcopy`: :func:`tune` tunes a copy.

    :func:`tune` checks the protocol once, on the first real call of each method (no extra
    calls: a seeded run is the same run): the first draw must be a tensor ``(n, ...)`` or a
    batch object — not a list, a tuple or a numpy array; the first ``log_prob`` a
    floating-point ``(n,)`` tensor whose graph reaches the tunable parameters. A model that
    breaks it gets a :class:`~mace.errors.InputError` naming the method, e.g.
    ``"model.sample: expected a torch.Tensor of shape (n, ...) …, got list of length n"``.
    Exceptions raised by the model's (or the task's, or the callback's) own code propagate
    unchanged.
    """

    def sample(self, n: int) -> Any:
        """Draw ``n`` samples (a Tensor ``(n, ...)`` or an indexable batch object)."""
        ...

    def log_prob(self, x: Any) -> Tensor:
        """Log-likelihood (or proxy) of each sample, shape ``(len(x),)``."""
        ...

    def tunable_parameters(self) -> Iterable[Tensor]:
        """The tensors to tune."""
        ...


@runtime_checkable
class Task(Protocol):
    """Simulator plus score: ``score(x)`` maps samples to scores in [0, 1] (1 = perfect).

    ``x`` is whatever the model's ``sample`` returned (all samples of a draw in one call).
    The result may be a Tensor or anything :func:`torch.as_tensor` accepts (e.g. a numpy
    array from the Rust scorers) of shape ``(len(x),)``.
    """

    def score(self, x: Any) -> Any:
        """Scores of shape ``(len(x),)`` in [0, 1]."""
        ...
