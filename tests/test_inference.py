"""mace.inference: each method takes only its own settings (the others have documented
defaults), tune's signature and the argument table agree, and the old module names still
re-export the engine."""

from __future__ import annotations

import inspect

import pytest
import torch

import mace
from mace.errors import InputError
from mace.inference import arguments, methods
from mace.models import Gaussian


class Above:
    """S(x) = sigmoid(x₀): the event S ≥ 0.7 is x₀ ≥ logit(0.7) ≈ 0.85 (P ≈ 0.2)."""

    def score(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(x[:, 0])


def test_subset_needs_only_a_level() -> None:
    torch.manual_seed(0)
    res = mace.tune(Gaussian(2), Above(), method="subset", level=0.7, progress=False)
    defaults = methods.METHODS["subset"].defaults
    assert res.reached and res.method == "subset"
    assert res.config["samples"] == defaults["samples"] == 1000
    assert res.config["steps"] == defaults["steps"]
    assert res.config["simulations"] == methods.SUBSET_SIMULATIONS * 1000
    assert float(res.population[1].min()) >= 0.7
    # the same call with the defaults spelled out is the same run
    again = mace.tune(
        Gaussian(2), Above(), method="subset", level=0.7, progress=False, samples=1000,
        steps=500, quantile=0.5, lr=1e-3, simulations=100_000,
    )  # fmt: skip
    torch.testing.assert_close(again.population[0], res.population[0])
    with pytest.raises(InputError, match="level"):
        mace.tune(Gaussian(2), Above(), method="subset", progress=False)


def test_a_subset_budget_follows_the_mace_schedule_when_there_is_one() -> None:
    a = arguments.resolve_arguments(method="subset", level=0.5, samples=10, steps=30,
                                    resample_every=4)  # fmt: skip
    assert a["simulations"] == 10 * 8


def test_best_of_n_needs_no_learning_rate_and_mace_still_does() -> None:
    res = mace.tune(Gaussian(2), Above(), method="best", steps=3, samples=16, quantile=0.25,
                    progress=False)  # fmt: skip
    assert len(res.history) == 3 and res.config["lr"] == 1e-3
    for missing in ("steps", "samples", "resample_every", "quantile", "lr"):
        kw = dict(steps=3, samples=16, resample_every=1, quantile=0.25, lr=0.01)
        kw.pop(missing)
        with pytest.raises(InputError, match=missing):
            mace.tune(Gaussian(2), Above(), progress=False, **kw)


def test_the_argument_table_is_tunes_signature() -> None:
    params = inspect.signature(mace.tune).parameters
    keywords = {k: p.default for k, p in params.items() if p.kind is p.KEYWORD_ONLY}
    assert keywords.pop("executor") is None
    assert keywords == arguments.DEFAULTS
    with pytest.raises(TypeError, match="stepz"):
        arguments.resolve_arguments(stepz=3)


def test_the_old_modules_re_export_the_engine() -> None:
    import mace.subset
    import mace.tuning

    assert mace.tuning.tune is mace.tune and mace.tuning.TuneResult is mace.TuneResult
    assert mace.tuning.History is mace.inference.History
    assert mace.subset.MAX_NOISE_DIM == mace.inference.subset.MAX_NOISE_DIM
