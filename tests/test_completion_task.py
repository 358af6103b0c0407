"""The point-cloud completion task: planar-cut simulator + exp(−τ·CD_k) score."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import mace
from mace.data import Plane, box_surface, boxes, random_cut
from mace.models import LatentSamples
from mace.tasks import CompletionTask


def brute_cd_k(sample: torch.Tensor, target: torch.Tensor, k: int, one_sided: bool) -> float:
    """CD_k of one (already cut) sample against the target, by brute force."""
    if len(sample) < k:
        return float("inf")
    d = torch.cdist(sample.double(), target.double()).square()
    t2s = d.topk(k, dim=0, largest=False).values.mean(0).sum()
    s2t = d.topk(k, dim=1, largest=False).values.mean(1).sum()
    return float(t2s if one_sided else t2s + s2t)


@pytest.fixture(scope="module")
def scene() -> tuple[np.ndarray, object, CompletionTask]:
    clouds, params = boxes(1, 2048, seed=11, return_params=True)
    task = CompletionTask.from_cloud(clouds[0], seed=4)
    return clouds, params, task


def test_scores_in_unit_interval_and_match_brute_force(scene) -> None:
    _, _, task = scene
    x = torch.from_numpy(boxes(6, 2048, seed=5))
    s = task.score(x)
    assert s.shape == (6,) and s.dtype == torch.float32
    assert torch.all((s >= 0) & (s <= 1))
    for one_sided in (False, True):
        t = CompletionTask(task.partial, task.plane, one_sided=one_sided)
        got = t.score(x)
        for i in range(3):
            cut = x[i][task.plane.keep(x[i])]
            ref = np.exp(-0.1 * brute_cd_k(cut, task.partial, 5, one_sided))
            assert float(got[i]) == pytest.approx(ref, rel=1e-3, abs=1e-12)


def test_ground_truth_beats_random_boxes(scene) -> None:
    clouds, params, task = scene
    truth = torch.from_numpy(box_surface(params, 2048, seed=77))  # same box, fresh points
    others = torch.from_numpy(boxes(64, 2048, seed=12))
    s_truth = float(task.score(truth)[0])
    s_others = task.score(others)
    assert s_truth > 0.3
    assert s_truth > float(s_others.max())
    # the observed cloud itself (completed by its own points) scores about as well
    assert float(task.score(torch.from_numpy(clouds))[0]) > 0.3


def test_one_sided_is_more_forgiving(scene) -> None:
    _, _, task = scene
    x = torch.from_numpy(boxes(8, 2048, seed=6))
    sym = task.score(x)
    one = CompletionTask(task.partial, task.plane, one_sided=True).score(x)
    assert torch.all(one >= sym - 1e-6)


def test_accepts_latent_samples_and_numpy(scene) -> None:
    _, _, task = scene
    x = torch.from_numpy(boxes(3, 2048, seed=8))
    draw = LatentSamples(points=x, z=torch.zeros(3, 4))
    torch.testing.assert_close(task.score(draw), task.score(x))
    torch.testing.assert_close(task.score(x.numpy()), task.score(x))
    torch.testing.assert_close(task(x[0]), task.score(x[:1]))


def test_sample_off_the_kept_side_scores_zero() -> None:
    plane = Plane(normal=np.array([0.0, 0.0, 1.0]), offset=0.5)  # keep z > 0.5
    partial = torch.tensor([[0.0, 0.0, 0.6], [0.1, 0.0, 0.6], [0.0, 0.1, 0.6]] * 3)
    task = CompletionTask(partial, plane, k=5)
    low = torch.rand(2, 100, 3) * 0.4  # every point below the plane
    few = low.clone()
    few[1, :3, 2] = 0.6  # only 3 < k points on the kept side
    s = task.score(few)
    assert torch.equal(s, torch.zeros(2))
    assert not torch.isnan(s).any()


def test_bad_input_raises_input_error(scene) -> None:
    _, _, task = scene
    partial = task.partial.clone()
    partial[10, 0] = float("nan")
    with pytest.raises(mace.InputError, match="partial"):
        CompletionTask(partial, task.plane)
    with pytest.raises(mace.InputError, match="partial"):
        CompletionTask(torch.zeros(0, 3), task.plane)
    with pytest.raises(mace.InputError, match="partial"):
        CompletionTask(torch.zeros(10, 2), task.plane)
    with pytest.raises(mace.InputError, match="partial"):
        CompletionTask(torch.zeros(3, 3), task.plane, k=5)
    with pytest.raises(mace.InputError, match="plane"):
        CompletionTask(task.partial, "z > 0")
    with pytest.raises(mace.InputError, match="tau"):
        CompletionTask(task.partial, task.plane, tau=-1.0)
    with pytest.raises(mace.InputError, match="k"):
        CompletionTask(task.partial, task.plane, k=0)
    with pytest.raises(mace.InputError, match="x"):
        task.score(torch.zeros(2, 10, 4))
    with pytest.raises(mace.InputError, match="x"):
        task.score([1, 2, 3])


def test_random_cut_feeds_the_task() -> None:
    cloud = boxes(1, 2048, seed=21)[0]
    partial, plane = random_cut(cloud, seed=3)
    task = CompletionTask(partial, plane)
    assert task.partial.shape == (len(partial), 3)
    assert "symmetric" in repr(task)
