"""Models that break the protocol of :class:`mace.Model` (issue 19).

Each broken return value is reported as a :class:`mace.InputError` that names the model's
method ("model.sample: expected …", "model.log_prob: expected …"), for every method of
:func:`mace.tune` and with ``restarts``; never a raw AttributeError, TypeError or autograd
RuntimeError from inside the loop. The user's own exceptions (from ``task.score``, the
callback or the model's methods) come out unchanged. Tiny models, 3 steps.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch
from torch import Tensor

import mace
from mace.errors import InputError
from mace.models import Gaussian
from mace.subset import MAX_NOISE, MAX_NOISE_DIM

#: Every way :func:`mace.tune` runs: the four methods, and restarts of two of them.
RUNS: dict[str, dict[str, Any]] = {
    "mace": {"method": "mace"},
    "is": {"method": "is"},
    "best": {"method": "best"},
    "subset": {"method": "subset", "level": 0.5},
    "mace-restarts": {"method": "mace", "restarts": 2},
    "subset-restarts": {"method": "subset", "level": 0.5, "restarts": 2},
}
#: The runs that differentiate log_prob (best-of-N only samples and scores).
GRADIENT_RUNS = [k for k in RUNS if k != "best"]
SUBSET_RUNS = ["subset", "subset-restarts"]
SHORT = dict(steps=3, samples=16, resample_every=1, quantile=0.5, lr=0.05, progress=False)


class Score:
    """S(x) = exp(−‖x − 1‖²), on tensors only (a list or an array would break it)."""

    def score(self, x: Tensor) -> Tensor:
        return torch.exp(-((x - 1.0) ** 2).sum(-1))


def run(model: Any, name: str, task: Any = None, **kw: Any) -> mace.TuneResult:
    return mace.tune(model, task or Score(), **{**SHORT, **RUNS[name], **kw})


def draw_method(name: str) -> str:
    """The method that draws samples in run ``name``."""
    return "sample_from_noise" if name in SUBSET_RUNS else "sample"


class BrokenDraw(Gaussian):
    """``sample`` and ``sample_from_noise`` return ``convert(the right samples)``."""

    def __init__(self, convert: Any) -> None:
        super().__init__(2)
        self.convert = convert

    def sample(self, n: int) -> Any:
        return self.convert(super().sample(n))

    def sample_from_noise(self, eps: Tensor) -> Any:
        return self.convert(super().sample_from_noise(eps))


class BrokenLogProb(Gaussian):
    """``log_prob`` returns ``convert(the right log-likelihoods)``."""

    def __init__(self, convert: Any) -> None:
        super().__init__(2)
        self.convert = convert
        self.other = torch.zeros((), requires_grad=True)  # requires grad, not tunable

    def log_prob(self, x: Tensor) -> Any:
        return self.convert(super().log_prob(x), self)


class BrokenParameters(Gaussian):
    """``tunable_parameters`` returns ``params(self)``."""

    def __init__(self, params: Any) -> None:
        super().__init__(2)
        self.params = params

    def tunable_parameters(self) -> Any:
        return self.params(self)


class BrokenNoise(Gaussian):
    """A Gaussian whose ``noise_dim`` is ``value``."""

    def __init__(self, value: Any) -> None:
        super().__init__(2)
        self.value = value

    @property
    def noise_dim(self) -> Any:  # type: ignore[override]
        return self.value


# --------------------------------------------------------------------------------------------
# sample / sample_from_noise
# --------------------------------------------------------------------------------------------

DRAWS = {
    "list": (lambda x: x.tolist(), r"got list of length 16 \(convert it with torch\.as_tensor\)"),
    "list-of-tensors": (lambda x: list(x), "got list of length 16"),
    "numpy": (lambda x: x.numpy(), r"got numpy\.ndarray of shape \(16, 2\)"),
    "tuple": (lambda x: (x, x), r"got tuple of length 2 \(return a dataclass"),
    "none": (lambda x: None, "got None"),
    "float": (lambda x: 0.5, "got float 0.5"),
    "0-d": (lambda x: x.sum(), "got a 0-d tensor"),
    "sparse": (lambda x: x.to_sparse(), "got a torch.sparse_coo tensor"),
    "object": (lambda x: object(), "got object, which lacks __len__ or __getitem__"),
}


@pytest.mark.parametrize("name", RUNS)
@pytest.mark.parametrize("case", DRAWS)
def test_a_draw_that_is_not_a_tensor_or_batch_is_refused(case: str, name: str) -> None:
    convert, got = DRAWS[case]
    method = draw_method(name)
    expected = rf"^model\.{method}: expected a torch\.Tensor of shape \(16, \.\.\.\) or an "
    with pytest.raises(InputError, match=expected + rf"indexable batch object .*, {got}"):
        run(BrokenDraw(convert), name)


@pytest.mark.parametrize("name", RUNS)
def test_a_draw_of_the_wrong_length_is_refused(name: str) -> None:
    method = draw_method(name)
    with pytest.raises(InputError, match=rf"^model\.{method}: expected 16 samples .*, got 15"):
        run(BrokenDraw(lambda x: x[:15]), name)


# --------------------------------------------------------------------------------------------
# log_prob
# --------------------------------------------------------------------------------------------

LOG_PROBS = {
    "detached": (lambda lp, m: lp.detach(), "got a tensor without a graph"),
    "float": (lambda lp, m: float(lp.detach().sum()), "got float "),
    "numpy": (lambda lp, m: lp.detach().numpy(), r"got numpy\.ndarray of shape \(\d+,\)"),
    "list": (lambda lp, m: lp.tolist(), "got list of length"),
    "column": (lambda lp, m: lp[:, None], r"got tensor of shape \(\d+, 1\)"),
    "summed": (lambda lp, m: lp.sum(), r"got tensor of shape \(\)"),
    "integer": (lambda lp, m: lp.detach().long(), "got dtype torch.int64"),
    "untunable": (
        lambda lp, m: lp.detach() + m.other,
        "got a graph that reaches none of the 2 tunable parameters",
    ),
}


@pytest.mark.parametrize("name", GRADIENT_RUNS)
@pytest.mark.parametrize("case", LOG_PROBS)
def test_a_log_prob_without_a_graph_or_of_the_wrong_kind_is_refused(case: str, name: str) -> None:
    convert, got = LOG_PROBS[case]
    with pytest.raises(InputError, match=rf"^model\.log_prob: expected .*{got}"):
        run(BrokenLogProb(convert), name)


def test_the_messages_say_what_log_prob_must_be() -> None:
    with pytest.raises(InputError) as e:
        run(BrokenLogProb(LOG_PROBS["detached"][0]), "mace")
    assert str(e.value).startswith(
        "model.log_prob: expected a floating-point tensor of shape (4,) that depends on "
        "model.tunable_parameters() (requires grad), got a tensor without a graph"
    )
    with pytest.raises(InputError) as e:
        run(BrokenDraw(lambda x: x.tolist()), "mace")
    assert str(e.value).startswith(
        "model.sample: expected a torch.Tensor of shape (16, ...) or an indexable batch object "
        "(see mace.Model), got list of length 16"
    )


@pytest.mark.parametrize("case", LOG_PROBS)
def test_best_of_n_never_needs_log_prob(case: str) -> None:
    res = run(BrokenLogProb(LOG_PROBS[case][0]), "best")
    assert len(res.history) == 3


class FusedReturns(Gaussian):
    """A fused gradient step that returns ``value`` (and sets no gradient)."""

    def __init__(self, value: Any) -> None:
        super().__init__(2)
        self.value = value

    def nll_backward_(self, x: Tensor) -> Any:
        return self.value


@pytest.mark.parametrize("name", ["mace", "subset"])
@pytest.mark.parametrize(
    ("value", "got"),
    [
        (1.5, "got float 1.5"),
        (None, "got None"),
        (torch.ones(1), r"got tensor of shape \(1,\)"),
        (torch.ones((), dtype=torch.long), "got dtype torch.int64"),
        (torch.ones(()), "got a graph that reaches none of the 2 tunable parameters"),
    ],
)
def test_a_fused_step_that_breaks_the_protocol_is_refused(name: str, value: Any, got: str) -> None:
    with pytest.raises(InputError, match=rf"^model\.nll_backward_: expected .*{got}"):
        run(FusedReturns(value), name)


# --------------------------------------------------------------------------------------------
# tunable_parameters
# --------------------------------------------------------------------------------------------

PARAMETERS = {
    "empty": (lambda m: [], "got no tensors: nothing to tune"),
    "frozen": (
        lambda m: [m.mean.detach(), m.log_std.detach()],
        "got item 0 with requires_grad=False",
    ),
    "non-leaf": (lambda m: [m.mean * 2.0, m.log_std], "got item 0, a tensor computed from"),
    "single": (lambda m: m.mean, r"got a single tensor of shape \(2,\)"),
}
#: Refused by every method, best-of-N included.
NOT_TENSORS = {
    "floats": (lambda m: [0.0, 1.0], "got item 0: float 0.0"),
    "numpy": (lambda m: [m.mean.detach().numpy()], r"got item 0: numpy\.ndarray of shape"),
    "none": (lambda m: None, "failed: TypeError"),
}


@pytest.mark.parametrize("name", GRADIENT_RUNS)
@pytest.mark.parametrize("case", PARAMETERS)
def test_tunable_parameters_that_cannot_be_tuned_are_refused(case: str, name: str) -> None:
    params, got = PARAMETERS[case]
    with pytest.raises(InputError, match=rf"^model\.tunable_parameters: .*{got}"):
        run(BrokenParameters(params), name)


@pytest.mark.parametrize("name", RUNS)
@pytest.mark.parametrize("case", NOT_TENSORS)
def test_tunable_parameters_that_are_not_tensors_are_refused(case: str, name: str) -> None:
    params, got = NOT_TENSORS[case]
    with pytest.raises(InputError, match=rf"^model\.tunable_parameters: .*{got}"):
        run(BrokenParameters(params), name)


@pytest.mark.parametrize("case", PARAMETERS)
def test_best_of_n_needs_no_tunable_parameters(case: str) -> None:
    assert len(run(BrokenParameters(PARAMETERS[case][0]), "best").history) == 3


# --------------------------------------------------------------------------------------------
# noise_dim
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SUBSET_RUNS)
@pytest.mark.parametrize("value", [-1, 0, 10**12, True, 2.0, "2", np.float64(2.0)])
def test_a_noise_dim_out_of_bounds_is_refused(name: str, value: Any) -> None:
    expected = rf"^model\.noise_dim: expected a positive int ≤ {MAX_NOISE_DIM}, got {value!r}$"
    with pytest.raises(InputError, match=expected.replace("(", r"\(").replace(")", r"\)")):
        run(BrokenNoise(value), name)


@pytest.mark.parametrize("name", SUBSET_RUNS)
def test_a_population_of_noise_beyond_the_bound_is_refused(name: str) -> None:
    with pytest.raises(InputError, match=r"^model\.noise_dim: expected samples · noise_dim ≤ "):
        run(BrokenNoise(MAX_NOISE_DIM), name, samples=MAX_NOISE // MAX_NOISE_DIM + 1)


def test_a_numpy_integer_noise_dim_is_accepted() -> None:
    res = run(BrokenNoise(np.int64(2)), "subset")
    assert res.population is not None and res.population[0].shape[1] == 2


# --------------------------------------------------------------------------------------------
# The user's own exceptions pass through unchanged
# --------------------------------------------------------------------------------------------


class UserError(Exception):
    """Not a mace error: it must reach the caller as it was raised."""


class FailingScore(Score):
    def __init__(self, error: Exception, call: int = 0) -> None:
        self.error, self.call, self.calls = error, call, 0

    def score(self, x: Tensor) -> Tensor:
        self.calls += 1
        if self.calls > self.call:
            raise self.error
        return super().score(x)


@pytest.mark.parametrize("name", RUNS)
@pytest.mark.parametrize("call", [0, 1])
def test_an_exception_from_task_score_propagates_with_its_identity(name: str, call: int) -> None:
    error = UserError("the simulator broke")
    with pytest.raises(UserError) as e:
        run(Gaussian(2), name, task=FailingScore(error, call))
    assert e.value is error


@pytest.mark.parametrize("name", RUNS)
def test_an_exception_from_the_callback_propagates_with_its_identity(name: str) -> None:
    error = UserError("the callback broke")

    def callback(step: int, record: dict[str, Any]) -> None:
        if step == 1:
            raise error

    with pytest.raises(UserError) as e:
        run(Gaussian(2), name, callback=callback)
    assert e.value is error


#: The errors a :class:`RaisingModel` raises: kept outside it, since tune deep-copies the model.
MODEL_ERRORS: dict[str, Exception] = {}


class RaisingModel(Gaussian):
    def __init__(self, where: str) -> None:
        super().__init__(2)
        self.where = where

    @property
    def error(self) -> Exception:
        return MODEL_ERRORS[self.where]

    def sample(self, n: int) -> Tensor:
        if self.where == "sample":
            raise self.error
        return super().sample(n)

    def sample_from_noise(self, eps: Tensor) -> Tensor:
        if self.where == "sample":
            raise self.error
        return super().sample_from_noise(eps)

    def log_prob(self, x: Tensor) -> Tensor:
        if self.where == "log_prob" and torch.is_grad_enabled():  # not the diagnostics
            raise self.error
        return super().log_prob(x)


@pytest.mark.parametrize("name", GRADIENT_RUNS)
@pytest.mark.parametrize("where", ["sample", "log_prob"])
def test_an_exception_from_the_model_propagates_with_its_identity(name: str, where: str) -> None:
    error = MODEL_ERRORS[where] = UserError(f"{where} broke")
    with pytest.raises(UserError) as e:
        run(RaisingModel(where), name)
    assert e.value is error


# --------------------------------------------------------------------------------------------
# A model that keeps the protocol is not disturbed
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", RUNS)
def test_a_model_that_keeps_the_protocol_runs(name: str) -> None:
    a, b = run(Gaussian(2), name, seed=4), run(Gaussian(2), name, seed=4)
    assert len(a.history) >= 1
    assert np.array_equal(a.history.mean, b.history.mean)
