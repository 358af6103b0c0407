"""A folder prior's held-out objects as observations (issue #21 part 3): depth views and cuts
of the held-out meshes in the completion domain, grasps on them in the grasp domain, the
retrieval baseline over the training objects, the shipped ``objects`` prior, and the
benchmarks' completion metrics checked against scipy.

pybullet_data's ``random_urdfs`` are used at run time only; a tiny prior trained for two
steps on 12 of them keeps the file fast."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from _shape_runs import TINY

import mace
from mace import domains
from mace.domains import _objects
from mace.metrics import completion_metrics
from mace.shape_training import ShapesConfig, train_shapes
from mace.tasks import ViewTask

pybullet_data = pytest.importorskip("pybullet_data")
RANDOM_URDFS = Path(pybullet_data.getDataPath()) / "random_urdfs"


@pytest.fixture(scope="module")
def folder_prior(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """12 random_urdfs objects, a quarter held out, a prior trained for 2 steps."""
    if not RANDOM_URDFS.is_dir():
        pytest.skip("pybullet_data has no random_urdfs")
    base = tmp_path_factory.mktemp("objects")
    data = base / "data"
    for i in range(20, 32):
        (data / f"{i:03d}").mkdir(parents=True)
        shutil.copyfile(RANDOM_URDFS / f"{i:03d}" / f"{i:03d}.obj", data / f"{i:03d}/{i:03d}.obj")
    config = ShapesConfig(data=str(data), iterations=2, heldout_fraction=0.25, **TINY)
    train_shapes(config, base / "run", progress=False, log=lambda _: None)
    return data, base / "run" / "shapes.pt"


def test_completion_metrics_match_scipy() -> None:
    cKDTree = pytest.importorskip("scipy.spatial").cKDTree
    rng = np.random.default_rng(0)
    x = rng.normal(size=(3, 300, 3)).astype(np.float32)
    t = rng.normal(size=(400, 3)).astype(np.float32) * 2 + 5
    m = completion_metrics(x * 2 + 5, t, (0.01, 0.3))
    c = t.astype(np.float64).mean(axis=0)
    r = np.linalg.norm(t - c, axis=1).max()
    for i in range(3):
        xs, ts = (x[i] * 2 + 5 - c) / r, (t - c) / r
        d1, d2 = cKDTree(ts).query(xs)[0], cKDTree(xs).query(ts)[0]
        assert m["CD-L1"][i] == pytest.approx(0.5 * (d1.mean() + d2.mean()), rel=1e-5)
        assert m["CD-L2"][i] == pytest.approx((d1**2).mean() + (d2**2).mean(), rel=1e-5)
        p, q = (d1 < 0.3).mean(), (d2 < 0.3).mean()
        assert m["F@30%"][i] == pytest.approx(2 * p * q / (p + q))
    same = completion_metrics(t[None], t)
    assert float(same["CD-L1"][0]) == 0.0 and float(same["F@1%"][0]) == 1.0
    with pytest.raises(mace.InputError, match="truth"):
        completion_metrics(x, t[:0])
    with pytest.raises(mace.InputError, match="clouds"):
        completion_metrics(np.full((1, 4, 3), np.nan, np.float32), t)


def test_heldout_objects_are_views_of_the_heldout_meshes(folder_prior: tuple[Path, Path]) -> None:
    data, prior = folder_prior
    d = domains.get("completion").configured(
        prior_source=str(prior), data=str(data), observation="view"
    )
    assert d.objects
    held = _objects.heldout_files(str(prior), str(data))
    assert len(held) == 3 and all(f.endswith(".obj") for f in held)
    obs = d.observations(4)
    # two views of each held-out object, each from its own camera
    assert [o.name.split(" (")[0] for o in obs] == [f"object {held[i // 2]}" for i in range(4)]
    assert not np.allclose(obs[0].partial[:5], obs[1].partial[:5])
    shapes = _objects.shape_set(str(prior), str(data))
    for o in obs:
        assert o.group == "viewed objects" and o.truth.shape == (128, 3)
        np.testing.assert_array_equal(
            o.truth, shapes.clouds[shapes.files.index(held[o.index // 2])]
        )
        # the view's points lie on the surface the truth was sampled from (prior units)
        cd = torch.as_tensor(mace.scoring.chamfer_k(o.partial[None], o.truth, k=1, one_sided=True))
        assert float(cd[0]) / len(o.partial) < 0.05
    assert d.schedule_for(obs[0]).level == mace.domains.completion.domain.OBJECTS_VIEW_LEVEL
    cut = d.configured(observation="cut").observations(1)[0]
    assert cut.group == "cut objects" and cut.plane is not None


def test_retrieval_ranks_the_training_objects(folder_prior: tuple[Path, Path]) -> None:
    data, prior = folder_prior
    d = domains.get("completion").configured(
        prior_source=str(prior), data=str(data), observation="view", draws=16
    )
    o = d.observations(1)[0]
    run = d.run(o, ["retrieval"])["retrieval"]
    train = _objects.training_clouds(str(prior), str(data))
    assert len(train) == 9 and run.output.shape == (9, 128, 3)
    score = torch.as_tensor(
        ViewTask(o.view, k=d.k, tau=d.tau, free_space=False, points=o.partial).score(train)
    )
    best = int(torch.argmax(score))
    np.testing.assert_array_equal(run.output[0].numpy(), train[best])
    # only training objects, never the held-out truth
    assert not any(np.array_equal(x, o.truth) for x in run.output.numpy())


def test_grasp_closes_on_the_heldout_mesh(folder_prior: tuple[Path, Path]) -> None:
    data, prior = folder_prior
    d = domains.get("grasp").configured(prior_source=str(prior), data=str(data))
    obs = d.observations(2)
    assert d._check_methods(None) == ("prior", "mace", "subset")
    task = d.task(obs[0])
    assert task.ground_truth_kind == "mesh" and obs[0].mesh is not None
    runs = d.run(obs[0], ["prior", "mace"], steps=2)
    assert np.isfinite(d.run_metrics(runs["mace"], obs[0], 0)["mean score"])
    with pytest.raises(mace.InputError, match="CVAE"):
        d.run(obs[0], ["cvae"])


def test_a_folder_that_is_not_the_priors_is_refused(
    folder_prior: tuple[Path, Path], tmp_path: Path
) -> None:
    data, prior = folder_prior
    other = tmp_path / "other"
    shutil.copytree(data, other)
    f = next(other.rglob("*.obj"))
    f.write_text(f.read_text() + "\nv 0 0 0\n")
    d = domains.get("completion").configured(prior_source=str(prior), data=str(other))
    with pytest.raises(mace.InputError, match="not the folder the prior was trained on"):
        d.observations(1)
    boxes = domains.get("completion").configured(data=str(data))
    with pytest.raises(mace.InputError, match="not a prior trained on a folder"):
        boxes.observations(1)
    with pytest.raises(mace.InputError, match="retrieval"):
        domains.get("completion").run(domains.get("completion").observations(1)[0], ["retrieval"])


def test_the_shipped_objects_prior() -> None:
    weights = Path(mace.priors.__file__).parent / "weights" / "objects.pt"
    assert weights.stat().st_size <= 10 * 2**20
    prior = mace.priors.load("objects")
    conv = prior.metadata["convention"]
    assert conv["source"] == "random_urdfs" and conv["split"]["train"] == 899
    assert conv["split"]["heldout"] == 100 and conv["metres_per_unit"] == 0.015
    assert prior.sample(2).points.shape == (2, 2048, 3)


def test_demo_on_the_objects_prior(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``mace demo completion --prior objects --views`` and ``mace demo grasp --prior
    objects``: a held-out random_urdfs object, seen or grasped."""
    from mace import cli

    out = tmp_path / "c"
    argv = ["demo", "completion", "--prior", "objects", "--views", "--steps", "2"]
    assert cli.main([*argv, "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "object 001/001.obj (1 of 2) of seed 0, view" in text
    assert (out / "posterior.png").exists()
    argv = ["demo", "grasp", "--prior", "objects", "--steps", "2", "--out", str(tmp_path / "g")]
    assert cli.main([*argv, "--no-progress"]) == 0
    assert "object 001/001.obj of seed 0, default fingers" in capsys.readouterr().out
