"""mace.tasks.GraspTask: observation, score and the finger layouts."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import mace
from mace.data import airplane_meshes, airplanes
from mace.scoring import finger_contacts
from mace.tasks import GraspTask
from mace.tasks.grasp import DEFAULT_FINGERS, OOD_FINGERS, finger_layout


@pytest.fixture(scope="module")
def planes():
    return airplanes(8, points=2048, seed=1)


def test_layouts():
    s = 1 / np.sqrt(2)
    np.testing.assert_allclose(
        DEFAULT_FINGERS, [[s, s, 0], [s, -s, 0], [-s, s, 0], [-s, -s, 0], [-1, 0, 0]]
    )
    np.testing.assert_allclose(OOD_FINGERS[:4], DEFAULT_FINGERS[:4])
    np.testing.assert_allclose(OOD_FINGERS[4], [1, 0, 0])
    np.testing.assert_allclose(finger_layout([[0, 0, 2.0]]), [[0, 0, 1.0]])
    with pytest.raises(mace.InputError, match="^fingers: "):
        finger_layout("sideways")
    with pytest.raises(mace.InputError, match="^fingers: .*nonzero"):
        finger_layout([[0.0, 0.0, 0.0]])


def test_ground_truth_scores_one_and_others_less(planes):
    task = GraspTask(planes[0])
    depth, hit = task.observation
    assert depth.shape == (5,) and hit.all()
    s = task.score(torch.from_numpy(planes))
    assert s.shape == (8,) and s.dtype == torch.float32
    assert s[0] == 1.0
    assert (s[1:] < 1).all() and ((s >= 0) & (s <= 1)).all()
    # The score is the clipped sum of per-finger depth differences.
    _, d, _ = finger_contacts(planes, DEFAULT_FINGERS, 0.04)
    want = np.clip(1 - np.abs(d - depth).sum(axis=1), 0, 1)
    np.testing.assert_allclose(s.numpy(), want, rtol=1e-5, atol=1e-6)


def test_a_shifted_cloud_scores_less_the_more_it_is_shifted(planes):
    task = GraspTask(planes[2])
    shifts = np.array([0.0, 0.01, 0.05, 0.1])[:, None, None] * np.array([1.0, 0.3, 0.0])
    x = torch.from_numpy((planes[2][None] + shifts).astype(np.float32))
    s = task.score(x)
    assert s[0] == 1 and (torch.diff(s) < 0).all()


def test_misses_cost_one():
    # A thin cloud on the x axis, off the origin: only the finger along x touches it.
    line = np.stack([np.linspace(0.2, 0.7, 200), np.zeros(200), np.zeros(200)], 1)
    task = GraspTask(line, fingers=[[1.0, 0, 0], [0, 1.0, 0]], radius=0.05)
    assert task.observation[1].tolist() == [True, False]
    same = task.score(line[None])
    assert same.tolist() == [1.0]
    # Shifted 0.03 along y: still touched along x at the same depth, still missed along y
    # → score 1. Shifted 0.5 along y: the x finger misses (cost 1) → 0. A point added on
    # the y axis: the y finger touches where the ground truth had nothing (cost 1) → 0.
    far = line + [0, 0.5, 0]
    tee = line.copy()
    tee[-20:] = [0.0, 0.3, 0.0]
    s = task.score(np.stack([line + [0, 0.03, 0], far, tee]))
    np.testing.assert_allclose(s.numpy(), [1.0, 0.0, 0.0])
    task2 = GraspTask(line, fingers=[[1.0, 0, 0], [0, 1.0, 0]], radius=0.05, miss_cost=0.25)
    np.testing.assert_allclose(task2.score(tee[None]).numpy(), [0.75])


def test_points_form(planes):
    task = GraspTask(planes[0], form="points", tau=10.0)
    s = task.score(planes[:3])
    assert s[0] == 1 and (s[1:] < 1).all()
    p, _, _ = finger_contacts(planes[:3], DEFAULT_FINGERS, 0.04)
    want = np.exp(-10 * np.square(p - task.contacts).sum(axis=(1, 2)))
    np.testing.assert_allclose(s.numpy(), want, rtol=1e-5)


def test_mesh_ground_truth_and_the_ood_layout():
    mesh = airplane_meshes(1, seed=1)[0]
    task = GraspTask(mesh)
    ood = GraspTask(mesh, fingers="ood")
    assert task.ground_truth_kind == "mesh" and task.observation[1].all()
    # The diagonals are shared; the fifth finger touches the nose (+x) or the tail (−x).
    np.testing.assert_allclose(task.observation[0][:4], ood.observation[0][:4])
    assert task.contacts[4, 0] > 0.5 and ood.contacts[4, 0] < -0.5
    # A dense sample of the same mesh scores nearly 1.
    dense = airplanes(1, points=200_000, seed=1)
    assert task.score(dense) > 0.9
    pair = GraspTask((mesh.vertices, mesh.faces))
    np.testing.assert_array_equal(pair.observation[0], task.observation[0])


class Samples:
    def __init__(self, points):
        self.points = points


def test_accepts_objects_with_points_and_keeps_the_device(planes):
    task = GraspTask(planes[0])
    x = torch.from_numpy(planes[:4]).double()
    s = task.score(Samples(x))
    assert s.shape == (4,) and s.device == x.device and s[0] == pytest.approx(1.0)
    if torch.cuda.is_available():
        s = task.score(x.cuda())
        assert s.device.type == "cuda"


@pytest.mark.parametrize(
    ("kwargs", "arg"),
    [
        ({"ground_truth": np.zeros((0, 3))}, "ground_truth"),
        ({"ground_truth": np.full((4, 3), np.nan)}, "ground_truth"),
        ({"ground_truth": np.zeros((4, 2))}, "ground_truth"),
        ({"ground_truth": np.zeros((4, 3)), "radius": -1}, "radius"),
        ({"ground_truth": np.zeros((4, 3)), "fingers": np.zeros((2, 3))}, "fingers"),
        ({"ground_truth": np.zeros((4, 3)), "form": "volume"}, "form"),
        ({"ground_truth": np.zeros((4, 3)), "tau": -1.0}, "tau"),
    ],
)
def test_bad_task_arguments(kwargs, arg):
    with pytest.raises(mace.InputError, match=rf"^{arg}: "):
        GraspTask(**kwargs)


def test_bad_samples(planes):
    task = GraspTask(planes[0])
    with pytest.raises(mace.InputError, match="^x: "):
        task.score(planes[0])
    with pytest.raises(mace.InputError, match="^x: "):
        task.score([1, 2, 3])
    bad = planes[:2].copy()
    bad[1, 3, 0] = np.nan
    with pytest.raises(mace.InputError, match="^samples: .*finite"):
        task.score(bad)
