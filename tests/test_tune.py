"""Behaviour of the tuning engine, :func:`mace.tune` (issue 3).

The reference problem is analytic: prior N(0, I) in 2-D, score S(x) = exp(−‖x − a‖²/(2s²)).
Prior × score is proportional to the Gaussian N(a/(1+s²), s²/(1+s²)·I), so a diagonal
Gaussian model can represent the posterior exactly and the importance-sampling baseline
must converge to it, while MACE (the cross-entropy method) must concentrate near a.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch
from torch import Tensor

import mace
from mace.errors import InputError, SimulationError
from mace.models import Gaussian

A = torch.tensor([1.5, -1.0])
S2 = 0.25  # s² of the score
POST_MEAN = A / (1.0 + S2)  # (1.2, -0.8)
POST_STD = math.sqrt(S2 / (1.0 + S2))  # 0.447

# A short standard run, used where only the engine's bookkeeping matters.
FAST: dict[str, Any] = dict(
    steps=12, samples=16, resample_every=4, quantile=0.25, lr=0.05, progress=False
)


class GaussianScore:
    """S(x) = exp(−‖x − a‖² / (2s²)) in [0, 1], batched."""

    def __init__(self, a: Tensor = A, s2: float = S2) -> None:
        self.a = a
        self.s2 = s2
        self.calls = 0

    def score(self, x: Tensor) -> Tensor:
        self.calls += 1
        return torch.exp(-((x - self.a.to(x.device)) ** 2).sum(-1) / (2.0 * self.s2))


class ScriptedScore(GaussianScore):
    """GaussianScore whose ``call``-th call (0-based) is replaced by ``fault(scores)``."""

    def __init__(self, call: int, fault: Any) -> None:
        super().__init__()
        self.fault_call = call
        self.fault = fault

    def score(self, x: Tensor) -> Any:
        call = self.calls
        s = super().score(x)
        return self.fault(s) if call == self.fault_call else s


def params(model: Any) -> list[Tensor]:
    return [p.detach().clone() for p in model.tunable_parameters()]


def assert_same_params(a: Any, b: Any) -> None:
    pa, pb = params(a), params(b)
    assert len(pa) == len(pb)
    for x, y in zip(pa, pb, strict=True):
        assert torch.equal(x, y)


# --------------------------------------------------------------------------------------------
# Correctness on the analytic problem
# --------------------------------------------------------------------------------------------


class TracedGaussian(Gaussian):
    """A Gaussian that records (mean, std) each time log_prob is called (once per step)."""

    def __init__(self, dim: int) -> None:
        super().__init__(dim)
        self.trace: list[Tensor] = []

    def log_prob(self, x: Tensor) -> Tensor:
        self.trace.append(torch.cat([self.mean, self.std]).detach().clone())
        return super().log_prob(x)


def test_is_recovers_the_analytic_posterior() -> None:
    prior = TracedGaussian(2)
    result = mace.tune(
        prior,
        GaussianScore(),
        steps=400,
        samples=512,
        batch=256,
        resample_every=1,
        quantile=1.0,
        lr=0.01,
        method="is",
        progress=False,
    )
    # Polyak average of the parameters over the second half of the run (the first 100
    # steps bring the model from the prior to the posterior: it moves 1.2 / 0.8 in the mean
    # and 0.55 in the std). Tolerance: with exactly these settings the averaged parameters
    # varied by a seed-to-seed standard deviation <= 0.002 over 20 seeds (the Monte-Carlo
    # error of 256-sample self-normalised IS gradients: near the posterior the weights are
    # ~1, so the effective sample size is ~256, averaged over 200 Adam steps), with a largest
    # error of 0.0053. 0.015 is ~7 of those standard deviations, yet it fails for a wrong
    # fixed point off by more than 0.015 — such as the 0.02 bias of std[0] that minibatch
    # permutations correlated with the samples (one seed for both generators) once caused.
    trace = torch.stack(result.model.trace[200:])
    avg = trace.mean(0)
    assert torch.allclose(avg[:2], POST_MEAN, atol=0.015), avg
    assert torch.allclose(avg[2:], torch.full((2,), POST_STD), atol=0.015), avg
    # The history agrees: in 2-D, E[S] under N(m, v·I) is s²/(s²+v)·exp(−‖m−a‖²/(2(s²+v))):
    # 0.054 under the prior, 0.481 under the posterior. The last 50 steps see 50 minibatches
    # of 256 fresh samples (sd of S ≈ 0.3): a standard error ≈ 0.003; 0.02 is ~7 of them.
    post_score = (
        S2
        / (S2 + POST_STD**2)
        * math.exp(-float(((POST_MEAN - A) ** 2).sum()) / (2 * (S2 + POST_STD**2)))
    )
    assert post_score == pytest.approx(0.481, abs=1e-3)
    assert result.history.mean[-50:].mean() == pytest.approx(post_score, abs=0.02)
    assert result.history.mean[:3].mean() < 0.15
    assert np.isfinite(result.history.loss).all()


def test_mace_concentrates_where_the_score_is_high() -> None:
    result = mace.tune(
        Gaussian(2),
        GaussianScore(),
        steps=300,
        samples=256,
        resample_every=4,
        quantile=1 / 16,
        lr=0.02,
        progress=False,
    )
    h = result.history
    # Prior expected score: (s²/(1+s²))·exp(−‖a‖²/(2(1+s²))) = 0.2·exp(−1.3) ≈ 0.054.
    assert h.mean[:4].mean() < 0.15
    assert h.mean[-20:].mean() > 0.9
    assert torch.allclose(result.model.mean.detach(), A, atol=0.05)
    assert (result.model.std.detach() < 0.2).all()
    samples, scores = result.best(5)
    assert samples.shape == (5, 2)
    assert scores[0] >= scores[-1] and scores[0] > 0.99
    # every column has one entry per step, and the elite threshold sits between mean and max
    assert len(h) == 300 and h.step.tolist() == list(range(300))
    assert (h.threshold <= h.max + 1e-12).all() and (h.threshold >= h.mean - 1e-12).all()
    assert h.resampled.sum() == 300 // 4 and h.resampled[::4].all()
    assert np.all(np.diff(h.elapsed) >= 0)


def test_input_model_is_untouched() -> None:
    prior = Gaussian(2, mean=[0.1, -0.2], std=0.9)
    before = copy.deepcopy(prior)
    for method in ("mace", "is", "best"):
        result = mace.tune(prior, GaussianScore(), method=method, **FAST)
        assert result.model is not prior
        assert_same_params(prior, before)
        assert all(p.grad is None for p in prior.parameters())
    tuned = mace.tune(prior, GaussianScore(), **FAST).model
    assert not torch.equal(tuned.mean, prior.mean)


# --------------------------------------------------------------------------------------------
# Reproducibility, callback, faults
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["mace", "is", "best"])
def test_same_seed_same_run_and_global_rng_untouched(method: Any) -> None:
    torch.manual_seed(123)
    state = torch.get_rng_state()
    runs = [mace.tune(Gaussian(2), GaussianScore(), method=method, seed=7, **FAST) for _ in "ab"]
    assert torch.equal(torch.get_rng_state(), state)
    a, b = runs
    for name in ("mean", "max", "threshold", "loss", "n_bad", "resampled"):
        np.testing.assert_array_equal(getattr(a.history, name), getattr(b.history, name))
    assert_same_params(a.model, b.model)
    assert torch.equal(a.best(4)[0], b.best(4)[0])
    other = mace.tune(Gaussian(2), GaussianScore(), method=method, seed=8, **FAST)
    assert not np.array_equal(other.history.mean, a.history.mean)


def test_callback_sees_every_step_and_can_stop() -> None:
    seen: list[tuple[int, dict[str, Any]]] = []

    def callback(step: int, record: dict[str, Any]) -> bool | None:
        seen.append((step, record))
        return False if step == 4 else None

    result = mace.tune(Gaussian(2), GaussianScore(), callback=callback, **FAST)
    assert [s for s, _ in seen] == [0, 1, 2, 3, 4]
    assert len(result.history) == 5
    assert result.stopped_early and not result.interrupted
    assert seen[2][1]["mean"] == pytest.approx(result.history.mean[2])
    assert set(seen[0][1]) == set(mace.tuning.History.COLUMNS)


def test_nan_scores_raise_naming_count_and_step() -> None:
    def poison(s: Tensor) -> Tensor:
        s = s.clone()
        s[[1, 5, 9]] = float("nan")
        return s

    # the third call of score happens at step 2 · resample_every = 8
    with pytest.raises(SimulationError, match=r"3 bad scores.* at step 8.*3 NaN"):
        mace.tune(Gaussian(2), ScriptedScore(2, poison), **FAST)


def test_nan_policy_zero_counts_bad_scores() -> None:
    def poison(s: Tensor) -> Tensor:
        s = s.clone()
        s[[0, 3]] = float("nan")
        s[7] = float("inf")
        return s

    result = mace.tune(Gaussian(2), ScriptedScore(1, poison), nan_policy="zero", **FAST)
    h = result.history
    assert h.n_bad.tolist() == [0, 0, 0, 0, 3] + [0] * 7
    assert np.isfinite(h.mean).all() and np.isfinite(h.loss).all()
    assert torch.isfinite(result.best(16)[1]).all()


@pytest.mark.parametrize("bad", [1.5, -0.25, float("inf")])
def test_scores_outside_unit_interval_raise(bad: float) -> None:
    def corrupt(s: Tensor) -> Tensor:
        return s.index_fill(0, torch.tensor([2]), bad)

    with pytest.raises(SimulationError, match="1 bad scores of 16 at step 0"):
        mace.tune(Gaussian(2), ScriptedScore(0, corrupt), **FAST)
    # ...and count as 0 under nan_policy="zero"
    r = mace.tune(Gaussian(2), ScriptedScore(0, corrupt), nan_policy="zero", **FAST)
    assert r.history.n_bad[0] == 1


@pytest.mark.parametrize(
    "fault", [lambda s: s[:-1], lambda s: s[:, None], lambda s: s.reshape(4, 4), lambda s: "x"]
)
def test_scores_of_the_wrong_shape_raise(fault: Any) -> None:
    with pytest.raises(SimulationError, match=r"task\.score .*step 0"):
        mace.tune(Gaussian(2), ScriptedScore(0, fault), **FAST)


def test_ctrl_c_returns_the_partial_result() -> None:
    def interrupt(s: Tensor) -> Tensor:
        raise KeyboardInterrupt

    prior = Gaussian(2)
    result = mace.tune(prior, ScriptedScore(2, interrupt), **FAST)  # the draw of step 8
    assert result.interrupted and not result.stopped_early
    assert len(result.history) == 8
    assert not torch.equal(result.model.mean, prior.mean)  # 8 steps were taken
    assert result.best(3)[0].shape == (3, 2)

    def callback(step: int, record: dict[str, Any]) -> None:
        if step == 5:
            raise KeyboardInterrupt

    result = mace.tune(prior, GaussianScore(), callback=callback, **FAST)
    assert result.interrupted and len(result.history) == 6


# --------------------------------------------------------------------------------------------
# Minibatches
# --------------------------------------------------------------------------------------------


class CountingModel:
    """A plain-Python model whose samples are their own ids: x[i] = [id, id]."""

    def __init__(self) -> None:
        self.theta = torch.zeros(2, requires_grad=True)
        self.next_id = 0
        self.seen: list[list[int]] = []

    def sample(self, n: int) -> Tensor:
        ids = torch.arange(self.next_id, self.next_id + n, dtype=torch.float32)
        self.next_id += n
        return torch.stack([ids, ids], dim=1)

    def log_prob(self, x: Tensor) -> Tensor:
        if torch.is_grad_enabled():  # the training steps (the per-draw diagnostics: no grad)
            self.seen.append(x[:, 0].long().tolist())
        return -((x - self.theta) ** 2).sum(-1) * 1e-6

    def tunable_parameters(self) -> list[Tensor]:
        return [self.theta]


class ConstantScore:
    def score(self, x: Tensor) -> Tensor:
        return torch.full((len(x),), 0.5)


def test_minibatches_cycle_through_permutations_of_each_draw() -> None:
    # N=8, B=3, K=6: 18 indices per draw = two full permutations of the draw + 2 of a third
    result = mace.tune(
        CountingModel(),
        ConstantScore(),
        steps=12,
        samples=8,
        batch=3,
        resample_every=6,
        quantile=1.0,
        lr=0.1,
        progress=False,
    )
    seen = result.model.seen
    assert [len(b) for b in seen] == [3] * 12
    for draw in range(2):
        stream = [i for batch in seen[6 * draw : 6 * draw + 6] for i in batch]
        ids = set(range(8 * draw, 8 * draw + 8))
        assert sorted(stream[:8]) == sorted(ids)  # the first permutation covers the draw
        assert sorted(stream[8:16]) == sorted(ids)  # so does the second one
        assert set(stream[16:]) <= ids
        assert stream[:8] != stream[8:16]  # ...and it is a fresh permutation


def test_elites_are_the_best_of_the_minibatch() -> None:
    class IdScore:
        def score(self, x: Tensor) -> Tensor:
            return x[:, 0] / 100.0  # a higher id scores higher

    result = mace.tune(
        CountingModel(),
        IdScore(),
        steps=4,
        samples=16,
        batch=8,
        resample_every=4,
        quantile=0.25,
        lr=0.1,
        progress=False,
        seed=3,
    )
    seen = result.model.seen
    assert [len(b) for b in seen] == [2] * 4  # ⌊0.25 · 8⌋ elites
    # the two minibatches of the first permutation hold all 16 ids; the elites of the two
    # are the best two of each half, so together they contain the overall best, id 15
    assert 15 in seen[0] + seen[1]
    h = result.history
    assert h.max[0] == pytest.approx(max(seen[0]) / 100.0)
    assert h.threshold[0] == pytest.approx(min(seen[0]) / 100.0)


# --------------------------------------------------------------------------------------------
# Bad arguments
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "kwargs", "what"),
    [
        ("quantile", {"quantile": 0.0}, r"a number in \(0, 1\]"),
        ("quantile", {"quantile": 1.5}, r"a number in \(0, 1\]"),
        ("quantile", {"quantile": float("nan")}, r"a number in \(0, 1\]"),
        ("batch", {"batch": 17}, r"an integer ≤ samples \(16\)"),
        ("batch", {"batch": 0}, "an integer ≥ 1"),
        ("steps", {"steps": 0}, "an integer ≥ 1"),
        ("steps", {"steps": 2.5}, "an integer ≥ 1"),
        ("samples", {"samples": 0}, "an integer ≥ 1"),
        ("resample_every", {"resample_every": 0}, "an integer ≥ 1"),
        ("lr", {"lr": 0.0}, "a finite number > 0"),
        ("lr", {"lr": -1e-3}, "a finite number > 0"),
        ("method", {"method": "sgd"}, "one of 'mace', 'is', 'best', 'subset'"),
        ("nan_policy", {"nan_policy": "ignore"}, "one of 'raise', 'zero'"),
        ("seed", {"seed": 1.5}, r"an integer seed in \[-2\*\*63, 2\*\*64\)"),
        ("callback", {"callback": 3}, "a callable or None"),
    ],
)
def test_bad_arguments_raise_input_error_naming_them(
    name: str, kwargs: dict[str, Any], what: str
) -> None:
    args = {**FAST, **kwargs}
    with pytest.raises(InputError, match=rf"^{name}: expected {what}, got "):
        mace.tune(Gaussian(2), GaussianScore(), **args)
    assert issubclass(InputError, ValueError)


def test_objects_without_the_protocol_methods_are_refused() -> None:
    class NoLogProb:
        def sample(self, n: int) -> Tensor:
            return torch.zeros(n, 2)

        def tunable_parameters(self) -> list[Tensor]:
            return []

    expected = r"^model: expected an object with the methods .*, which lacks log_prob$"
    with pytest.raises(InputError, match=expected):
        mace.tune(NoLogProb(), GaussianScore(), **FAST)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"^task: expected an object with the methods score\(\)"):
        mace.tune(Gaussian(2), object(), **FAST)  # type: ignore[arg-type]
    assert isinstance(Gaussian(2), mace.Model) and isinstance(GaussianScore(), mace.Task)
    assert not isinstance(NoLogProb(), mace.Model)


def test_a_model_that_breaks_the_protocol_at_runtime_is_reported() -> None:
    class WrongCount(Gaussian):
        def sample(self, n: int) -> Tensor:
            return super().sample(n - 1)

    with pytest.raises(
        InputError, match=r"^model\.sample: expected 16 samples .*, got 15 at step 0"
    ):
        mace.tune(WrongCount(2), GaussianScore(), **FAST)

    class SummedLogProb(Gaussian):
        def log_prob(self, x: Tensor) -> Tensor:
            return super().log_prob(x).sum()

    with pytest.raises(InputError, match=r"^model\.log_prob: expected a .*tensor of shape \(2,\)"):
        mace.tune(SummedLogProb(2), GaussianScore(), **FAST)

    frozen = Gaussian(2).requires_grad_(False)
    with pytest.raises(InputError, match=r"^model\.tunable_parameters: .*requires_grad=False"):
        mace.tune(frozen, GaussianScore(), **FAST)


# --------------------------------------------------------------------------------------------
# Duck typing, batch objects, baselines
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Draw:
    """A batch object: decoded points plus the latents that produced them."""

    points: Tensor
    z: Tensor

    def __len__(self) -> int:
        return len(self.z)

    def __getitem__(self, index: Tensor) -> Draw:
        return Draw(self.points[index], self.z[index])


class LatentModel:
    """Plain class (no nn.Module): x = 2·z, log p(x) proxied by log N(z; μ, 0.25²)."""

    def __init__(self) -> None:
        self.mu = torch.zeros(2, requires_grad=True)

    def sample(self, n: int) -> Draw:
        z = self.mu + 0.25 * torch.randn(n, 2)
        return Draw(points=2.0 * z, z=z)

    def log_prob(self, x: Draw) -> Tensor:
        return -0.5 * ((x.z - self.mu) ** 2).sum(-1) / 0.25**2

    def tunable_parameters(self) -> list[Tensor]:
        return [self.mu]


class NumpyTask:
    """Plain class returning numpy scores of the decoded points."""

    def score(self, x: Draw) -> np.ndarray:
        return np.exp(-(((x.points.numpy() - np.array([2.0, 2.0])) ** 2).sum(-1)) / 2.0)


def test_duck_typed_model_and_task_with_a_batch_object() -> None:
    model = LatentModel()
    result = mace.tune(
        model,
        NumpyTask(),
        steps=150,
        samples=64,
        resample_every=2,
        quantile=0.125,
        lr=0.05,
        progress=False,
    )
    assert torch.equal(model.mu, torch.zeros(2))
    assert torch.allclose(result.model.mu.detach(), torch.ones(2), atol=0.15)  # z≈1 ⇔ x≈2
    # E[S] with x ~ N(m, 0.5²·I): 0.8·exp(−‖m − 2‖²/2.5): 0.033 at the start, 0.8 at the end
    assert result.history.mean[-10:].mean() > 0.6
    assert result.history.mean[:2].mean() < 0.2
    best, scores = result.best(4)
    assert isinstance(best, Draw) and best.z.shape == (4, 2)
    assert torch.allclose(best.points, 2.0 * best.z)
    expected = torch.as_tensor(NumpyTask().score(best), dtype=torch.float64)
    assert torch.allclose(scores, expected)
    assert scores[0] == pytest.approx(result.history.max.max())


class RecordingScore(GaussianScore):
    """GaussianScore that keeps every batch it scored."""

    def __init__(self) -> None:
        super().__init__()
        self.batches: list[Tensor] = []

    def score(self, x: Tensor) -> Tensor:
        self.batches.append(x.clone())
        return super().score(x)


@pytest.mark.parametrize("method", ["mace", "best"])
def test_best_buffer_matches_brute_force(method: Any) -> None:
    task = RecordingScore()
    result = mace.tune(Gaussian(2), task, method=method, **{**FAST, "steps": 40})
    everything = torch.cat(task.batches)
    scores = GaussianScore().score(everything).double()
    order = torch.sort(scores, descending=True, stable=True).indices
    samples, best = result.best(16)
    assert len(best) == 16 == FAST["samples"]  # the buffer keeps `samples` of them
    assert torch.equal(best, scores[order[:16]])
    assert torch.equal(samples, everything[order[:16]])


class OpaqueBatch:
    """A batch object with only __len__ and __getitem__ (cannot be concatenated)."""

    def __init__(self, x: Tensor) -> None:
        self.x = x

    def __len__(self) -> int:
        return len(self.x)

    def __getitem__(self, index: Tensor) -> OpaqueBatch:
        return OpaqueBatch(self.x[index])


class OpaqueModel(Gaussian):
    def sample(self, n: int) -> OpaqueBatch:  # type: ignore[override]
        return OpaqueBatch(super().sample(n))

    def log_prob(self, x: OpaqueBatch) -> Tensor:  # type: ignore[override]
        return super().log_prob(x.x)


class OpaqueTask:
    def score(self, x: OpaqueBatch) -> Tensor:
        return GaussianScore().score(x.x)


def test_minimal_batch_objects_tune_and_best_explains_what_it_needs() -> None:
    result = mace.tune(OpaqueModel(2), OpaqueTask(), **FAST)
    assert np.isfinite(result.history.loss).all()
    with pytest.raises(TypeError, match="cat"):
        result.best(3)


def test_method_best_keeps_the_best_of_all_draws() -> None:
    prior = Gaussian(2)
    result = mace.tune(
        prior,
        GaussianScore(),
        steps=20,
        samples=50,
        resample_every=1,
        quantile=0.1,
        lr=1.0,
        method="best",
        progress=False,
    )
    assert_same_params(result.model, prior)
    h = result.history
    assert len(h) == 20 and h.resampled.all() and np.isnan(h.loss).all()
    samples, scores = result.best(10)
    assert samples.shape == (10, 2)
    assert torch.all(scores[:-1] >= scores[1:])
    assert scores[0].item() == pytest.approx(h.max.max())
    assert torch.allclose(GaussianScore().score(samples).double(), scores)
    assert len(result.best(1000)[1]) == 50  # at most `samples` kept
    assert result.timings["total"] > 0 and result.timings["score"] > 0
    assert result.timings["optimizer"] == 0.0


# --------------------------------------------------------------------------------------------
# Save / load, plot, progress
# --------------------------------------------------------------------------------------------


def test_save_load_round_trip(tmp_path: Any) -> None:
    result = mace.tune(Gaussian(2), GaussianScore(), **FAST)
    path = result.save(tmp_path / "run")
    meta = json.loads((path / "result.json").read_text())
    assert meta["format_version"] == mace.tuning.FORMAT_VERSION
    assert meta["mace_version"] == mace.__version__
    assert meta["config"]["samples"] == 16
    # the tensors load without executing pickled code
    assert "model" in torch.load(path / "state.pt", weights_only=True)

    loaded = mace.TuneResult.load(path, Gaussian(2))
    assert_same_params(loaded.model, result.model)
    for name in mace.tuning.History.COLUMNS:
        np.testing.assert_array_equal(getattr(loaded.history, name), getattr(result.history, name))
    assert torch.equal(loaded.best(5)[0], result.best(5)[0])
    assert torch.equal(loaded.best(5)[1], result.best(5)[1])
    assert loaded.config == result.config and loaded.method == result.method

    with pytest.raises(InputError, match="^model: does not match"):
        mace.TuneResult.load(path, Gaussian(3))


def test_save_load_round_trip_without_state_dict(tmp_path: Any) -> None:
    result = mace.tune(LatentModel(), NumpyTask(), **FAST)
    result.save(tmp_path / "run")
    loaded = mace.TuneResult.load(tmp_path / "run", LatentModel())
    assert torch.equal(loaded.model.mu, result.model.mu)
    np.testing.assert_array_equal(loaded.history.loss, result.history.loss)


def test_load_refuses_unknown_format(tmp_path: Any) -> None:
    path = mace.tune(Gaussian(2), GaussianScore(), **FAST).save(tmp_path / "run")
    meta = json.loads((path / "result.json").read_text())
    meta["format_version"] = 99
    (path / "result.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="^path: .* has format_version 99"):
        mace.TuneResult.load(path, Gaussian(2))
    with pytest.raises(InputError, match="^path: .* holds no saved TuneResult"):
        mace.TuneResult.load(tmp_path / "nowhere", Gaussian(2))


def test_plot_returns_figure_and_axes() -> None:
    plt.switch_backend("Agg")
    result = mace.tune(Gaussian(2), GaussianScore(), **FAST)
    fig, axes = result.plot()
    assert len(axes) == len(mace.TuneResult.PANELS) == 7
    assert len(axes[0].lines) == 3 and len(axes[1].lines) == 1
    np.testing.assert_array_equal(axes[0].lines[0].get_ydata(), result.history.mean)
    draws = result.history.resampled
    np.testing.assert_array_equal(axes[3].lines[0].get_ydata(), result.history.ess[draws])
    plt.close(fig)
    fig2, ax = plt.subplots()
    fig_out, ax_out = result.plot(axes=ax)
    assert fig_out is fig2 and ax_out is ax and len(ax.lines) == 3
    plt.close(fig2)


def test_progress_bar_shows_scores_and_can_be_silenced(capsys: Any) -> None:
    mace.tune(Gaussian(2), GaussianScore(), **{**FAST, "progress": True})
    err = capsys.readouterr().err
    assert "12/12" in err and "elite=" in err and "mean=" in err
    mace.tune(Gaussian(2), GaussianScore(), **FAST)
    out = capsys.readouterr()
    assert out.err == "" and out.out == ""


# --------------------------------------------------------------------------------------------
# Gaussian model and devices
# --------------------------------------------------------------------------------------------


def test_gaussian_model() -> None:
    g = Gaussian(3, mean=[1.0, 2.0, 3.0], std=2.0)
    assert [tuple(p.shape) for p in g.tunable_parameters()] == [(3,), (3,)]
    x = torch.randn(5, 3)
    expected = torch.distributions.Normal(g.mean, g.std).log_prob(x).sum(-1)
    assert torch.allclose(g.log_prob(x), expected)
    torch.manual_seed(0)
    big = g.sample(20000)
    assert big.shape == (20000, 3)
    assert torch.allclose(big.mean(0), g.mean.detach(), atol=0.06)
    assert torch.allclose(big.std(0), g.std.detach(), atol=0.06)
    with pytest.raises(InputError, match="^std: expected numbers > 0"):
        Gaussian(2, std=0.0)
    with pytest.raises(InputError, match="^dim: expected an integer ≥ 1"):
        Gaussian(0)
    with pytest.raises(InputError, match=r"^mean: expected a number or shape \(2,\)"):
        Gaussian(2, mean=[1.0, 2.0, 3.0])
    with pytest.raises(InputError, match=r"^x: expected shape \(\.\.\., 3\)"):
        g.log_prob(torch.zeros(4, 2))


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_tuning_runs_on_cuda() -> None:
    prior = Gaussian(2).to("cuda")
    for method in ("mace", "is", "best"):
        result = mace.tune(prior, GaussianScore(), method=method, **FAST)
        assert all(p.device.type == "cuda" for p in result.model.tunable_parameters())
        assert np.isfinite(result.history.mean).all()
        samples, scores = result.best(3)
        assert samples.device.type == "cpu" and scores.device.type == "cpu"
    cpu = mace.tune(
        Gaussian(2),
        GaussianScore(),
        steps=200,
        samples=256,
        resample_every=4,
        quantile=1 / 16,
        lr=0.02,
        progress=False,
    )
    gpu = mace.tune(
        prior,
        GaussianScore(),
        steps=200,
        samples=256,
        resample_every=4,
        quantile=1 / 16,
        lr=0.02,
        progress=False,
    )
    assert torch.allclose(gpu.model.mean.cpu(), cpu.model.mean, atol=0.1)


def test_update_threads_is_restored_and_validated():
    before = torch.get_num_threads()
    model = mace.models.Gaussian(2)

    class Task:
        def score(self, x):
            assert torch.get_num_threads() == before  # draws keep the caller's setting
            return torch.exp(-x.square().sum(dim=1))

    mace.tune(model, Task(), steps=8, samples=32, resample_every=4, quantile=0.25, lr=0.01,
              progress=False, update_threads=1)  # fmt: skip
    assert torch.get_num_threads() == before
    with pytest.raises(mace.InputError, match="^update_threads: expected an integer ≥ 1"):
        mace.tune(model, Task(), steps=8, samples=32, resample_every=4, quantile=0.25, lr=0.01,
                  progress=False, update_threads=0)  # fmt: skip
