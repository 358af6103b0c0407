"""Rejection-sampling references and the energy distance that measures samples against them
(mace.metrics.pairwise_chamfer / energy_distance, Domain.reference / energy_distance /
noise_floor)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import mace
from mace import domains
from mace.domains import Reference
from mace.metrics import chamfer_to_truth, energy_distance, pairwise_chamfer
from mace.models import LatentSamples
from mace.scoring import chamfer_k

# ---------------------------------------------------------------------- pairwise_chamfer


def _brute_chamfer(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    out = torch.empty(len(a), len(b), dtype=torch.float64)
    for i in range(len(a)):
        for j in range(len(b)):
            d = torch.cdist(a[i].double(), b[j].double()) ** 2
            out[i, j] = d.min(dim=1).values.sum() + d.min(dim=0).values.sum()
    return out


@pytest.mark.parametrize("max_bytes", [1, 10_000, 2**27])
def test_pairwise_chamfer_matches_a_loop(max_bytes):
    g = torch.Generator().manual_seed(0)
    a, b = torch.rand(5, 40, 3, generator=g), torch.rand(3, 25, 3, generator=g)
    d = pairwise_chamfer(a, b, max_bytes=max_bytes)
    assert d.shape == (5, 3)
    torch.testing.assert_close(d.double(), _brute_chamfer(a, b), rtol=1e-5, atol=1e-6)
    # the same as chamfer_to_truth / chamfer_k(k=1) column by column
    torch.testing.assert_close(d[:, 1], chamfer_to_truth(a, b[1]))
    torch.testing.assert_close(d[2], torch.as_tensor(chamfer_k(b, a[2], k=1)))


def test_pairwise_chamfer_inputs():
    g = torch.Generator().manual_seed(1)
    a = torch.rand(4, 30, 3, generator=g)
    draw = LatentSamples(a, torch.zeros(4, 2))
    np.testing.assert_allclose(
        pairwise_chamfer(draw, a.numpy().astype(np.float64)).numpy(),
        pairwise_chamfer(a, a).numpy(),
        rtol=1e-5,
    )
    assert torch.all(torch.diagonal(pairwise_chamfer(a, a)) == 0)
    with pytest.raises(mace.InputError, match=r"^a: expected clouds of shape \(n, N, 3\)"):
        pairwise_chamfer(a[0], a)


# ---------------------------------------------------------------------- energy_distance


def _direct_ed(x: np.ndarray, y: np.ndarray) -> float:
    def mean_d(p, q, skip_diagonal):
        total, count = 0.0, 0
        for i in range(len(p)):
            for j in range(len(q)):
                if skip_diagonal and i == j:
                    continue
                total += float(np.linalg.norm(p[i] - q[j]))
                count += 1
        return total / count

    return 2 * mean_d(x, y, False) - mean_d(x, x, True) - mean_d(y, y, True)


def test_energy_distance_direct_formula_and_symmetry():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(6, 3)), rng.normal(size=(5, 3)) + 0.5
    ed = energy_distance(x, y)
    assert ed == pytest.approx(_direct_ed(x, y), rel=1e-9)
    assert energy_distance(y, x) == pytest.approx(ed, rel=1e-12)
    assert energy_distance(torch.from_numpy(x), torch.from_numpy(y)) == pytest.approx(ed)
    # more dimensions are flattened to rows; a callable distance gives the same
    assert energy_distance(x.reshape(6, 3, 1), y.reshape(5, 1, 3)) == pytest.approx(ed)
    assert energy_distance(x, y, lambda p, q: torch.cdist(p, q)) == pytest.approx(ed)
    # chunked blocks give the same sums
    assert energy_distance(x, y, max_bytes=1) == pytest.approx(ed, rel=1e-12)


def test_energy_distance_chamfer_direct_formula():
    g = torch.Generator().manual_seed(2)
    a, b = torch.rand(5, 20, 3, generator=g), torch.rand(4, 20, 3, generator=g) + 0.2
    d_ab, d_aa, d_bb = _brute_chamfer(a, b), _brute_chamfer(a, a), _brute_chamfer(b, b)
    off = lambda m: m[~torch.eye(len(m), dtype=torch.bool)].mean()  # noqa: E731
    want = float(2 * d_ab.mean() - off(d_aa) - off(d_bb))
    ed = energy_distance(a, b, "chamfer")
    assert ed == pytest.approx(want, rel=1e-5)
    assert energy_distance(b, a, "chamfer") == pytest.approx(ed, rel=1e-6)
    assert energy_distance(LatentSamples(a, torch.zeros(5, 1)), b, "chamfer") == pytest.approx(ed)
    assert energy_distance(a, b, "chamfer", max_bytes=1) == pytest.approx(ed, rel=1e-6)


def test_energy_distance_same_distribution_and_shift():
    rng = np.random.default_rng(3)
    same = [energy_distance(rng.normal(size=(50, 4)), rng.normal(size=(40, 4))) for _ in range(200)]
    # unbiased (U-statistics): the mean over replications is 0 within its standard error
    assert abs(np.mean(same)) < 4 * np.std(same) / np.sqrt(len(same))
    assert abs(np.mean(same)) < 0.02
    x = rng.normal(size=(200, 4))
    shifted = [energy_distance(x, rng.normal(size=(200, 4)) + [s, 0, 0, 0]) for s in (0, 0.5, 1, 2)]
    assert abs(shifted[0]) < 0.05
    assert shifted[0] < shifted[1] < shifted[2] < shifted[3]


def test_energy_distance_errors():
    x = np.zeros((4, 3))
    with pytest.raises(mace.InputError, match="^y: expected at least 2 samples"):
        energy_distance(x, x[:1])
    with pytest.raises(mace.InputError, match="^y: expected rows of 3 values"):
        energy_distance(x, np.zeros((4, 2)))
    with pytest.raises(mace.InputError, match="^x: expected finite values"):
        energy_distance(np.full((4, 3), np.nan), x)
    with pytest.raises(mace.InputError, match="^distance: expected one of"):
        energy_distance(x, x, "manhattan")
    with pytest.raises(mace.InputError, match="^distance: expected a callable returning"):
        energy_distance(x, x, lambda p, q: np.zeros(3))


# ---------------------------------------------------------------------- Domain.reference


@pytest.fixture(scope="module")
def completion():
    d = domains.get("completion")
    o = d.observations(1)[0]
    with torch.no_grad():
        x = d.prior(o).sample(1024, generator=torch.Generator().manual_seed(1))
        s = d.task(o).score(x).double()
    level = float(torch.quantile(s, 0.9))
    return d, o, level, d.reference(o, level, draws=4096, batch=2048, seed=3)


def test_completion_reference(completion):
    d, o, level, ref = completion
    assert isinstance(ref, Reference)
    assert ref.draws == 4096 and ref.seed == 3 and ref.level == level
    assert ref.accepted == len(ref) == len(ref.samples) == len(ref.scores)
    assert ref.probability == ref.accepted / ref.draws
    assert 0.05 < ref.probability < 0.2  # the level is the prior's 0.9-quantile
    assert isinstance(ref.samples, LatentSamples)
    assert ref.samples.points.shape == (ref.accepted, 2048, 3)
    assert ref.samples.cache is None  # kept parts do not hold their whole batch
    assert torch.all(ref.scores >= level)
    torch.testing.assert_close(d.task(o).score(ref.samples).double(), ref.scores)
    # the same seed gives the same reference, whatever the batch size
    again = d.reference(o, level, draws=4096, batch=1024, seed=3)
    assert again.accepted == ref.accepted
    assert torch.equal(again.samples.points, ref.samples.points)
    assert torch.equal(again.scores, ref.scores)
    # max_accepted stops early; the draws count up to the last sample kept
    few = d.reference(o, level, draws=4096, batch=1024, seed=3, max_accepted=10)
    assert few.accepted == 10 and few.draws < 4096
    assert torch.equal(few.samples.points, ref.samples.points[:10])


def test_reference_of_a_rare_level_is_refused(completion):
    d, o, _, _ = completion
    with pytest.raises(mace.InputError, match=r"^level: expected a level whose prior event") as e:
        d.reference(o, 0.999, draws=1024)
    assert "(accepted 0 of 1024)" in str(e.value)
    rare = d.reference(o, 0.999, draws=1024, strict=False)
    assert rare.accepted == 0 and rare.probability == 0.0
    with pytest.raises(mace.InputError, match="^level: expected a number in"):
        d.reference(o, 1.5, draws=16)


def test_noise_floor_below_prior_distance(completion):
    d, o, _, ref = completion
    assert d.sample_distance == "chamfer"
    floor = d.noise_floor(ref, n=24)
    with torch.no_grad():
        prior = d.prior().sample(24, generator=torch.Generator().manual_seed(5))
    far = d.energy_distance(prior, ref, n=24)
    assert floor < far
    assert d.energy_distance(ref, ref, n=8, seed=1) == d.energy_distance(ref, ref, n=8, seed=1)
    with pytest.raises(mace.InputError, match=r"^reference: expected at least 2·n"):
        d.noise_floor(ref, n=ref.accepted)


def test_reach_reference_is_configurations():
    d = domains.get("reach", scenes=("box",))
    o = d.observations(1)[0]
    assert d.sample_distance == "euclidean"
    with torch.no_grad():
        x = d.prior(o).sample(1024, generator=torch.Generator().manual_seed(1))
        s = d.task(o).score(x).double()
    level = float(torch.quantile(s, 0.97))
    assert level > 0
    ref = d.reference(o, level, draws=16384)
    assert isinstance(ref.samples, torch.Tensor) and ref.samples.shape == (ref.accepted, 7)
    assert ref.accepted >= 200 and torch.all(ref.scores >= level)
    # a reach draw (batches, n, dof) counts as configurations
    draw = d.configured(batches=4, batch_size=256).draw(d.prior(o), o, seed=0)
    assert draw.shape == (4, 256, 7)
    assert d.noise_floor(ref, n=100) < d.energy_distance(draw, ref, n=100)


def test_sample_distances():
    assert [domains.get(n).sample_distance for n in domains.names()] == [
        "chamfer",
        "chamfer",
        "euclidean",
    ]
