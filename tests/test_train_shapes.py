"""``mace train shapes --data DIR``: a prior from a folder of meshes or clouds — reading,
preparation, training with checkpoint and resume, the prior file and its convention,
``--prior PATH`` in the point-cloud domains, broken files skipped and listed, bad arguments.

pybullet_data's ``random_urdfs`` (1000 procedural .obj, ``168/168.obj`` with NaN vertices)
is used at run time only (nothing of it is copied into the repository); tiny models and a few
steps keep the file fast."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from _shape_runs import TINY

import mace
from mace import cli
from mace.data import folder
from mace.shape_training import ShapesConfig, train_shapes

pybullet_data = pytest.importorskip("pybullet_data")
RANDOM_URDFS = Path(pybullet_data.getDataPath()) / "random_urdfs"

TINY_ARGS = ["--points", "128", "--latent-dim", "8", "--batch-size", "8",
             "--encoder-points", "32", "--threads", "1", "--no-progress"]  # fmt: skip


def _copy_urdfs(dst: Path, names: range | list[int]) -> Path:
    if not RANDOM_URDFS.is_dir():
        pytest.skip("pybullet_data has no random_urdfs")
    for i in names:
        sub = dst / f"{i:03d}"
        sub.mkdir(parents=True)
        shutil.copyfile(RANDOM_URDFS / f"{i:03d}" / f"{i:03d}.obj", sub / f"{i:03d}.obj")
    return dst


@pytest.fixture(scope="module")
def urdf_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """24 random_urdfs objects (168, NaN vertices, among them) trained 4 + 3 steps with a
    resume in between."""
    base = tmp_path_factory.mktemp("urdfs")
    data = _copy_urdfs(base / "data", range(160, 184))
    out = base / "run"
    config = ShapesConfig(data=str(data), iterations=4, **TINY)
    lines: list[str] = []
    first = train_shapes(config, out, progress=False, log=lines.append)
    assert len(first.history) == 4 and (out / "checkpoint.pt").exists()
    assert [s.path for s in first.skipped] == ["168/168.obj"]
    assert any("skipped 168/168.obj" in line and "finite" in line for line in lines)
    lines.clear()
    again = train_shapes(
        ShapesConfig(data=str(data), iterations=7, **TINY), out, resume=True, progress=False,
        log=lines.append,
    )  # fmt: skip
    assert any("prepared data read from" in line for line in lines)  # not read again
    assert any("resumed from" in line and "iteration 4" in line for line in lines)
    assert [h["iteration"] for h in again.history] == list(range(1, 8))
    assert again.history[:4] == first.history[:4]
    return data, out


def test_prepared_set_convention_and_split(urdf_run: tuple[Path, Path]) -> None:
    data, out = urdf_run
    doc = json.loads((out / "prepared" / "shapes.json").read_text())
    files, split = doc["files"], doc["split"]
    assert len(files) == 23 and "168/168.obj" not in files and files == sorted(files)
    assert split.count("heldout") == 2  # round(0.1 · 24 listed files)
    with np.load(out / "prepared" / "shapes.npz") as z:
        clouds, centres, radii = z["clouds"], z["centres"], z["radii"]
    assert clouds.shape == (23, 128, 3) and clouds.dtype == np.float32
    np.testing.assert_allclose(clouds.mean(axis=1), 0.0, atol=1e-5)  # centred
    conv = doc["convention"]
    s = conv["scale_file_units"]
    train = np.array([x == "train" for x in split])
    assert s == pytest.approx(float(np.median(radii[train])))
    # each cloud times the scale plus its centre is the object in file units: the radius kept
    r = np.linalg.norm(clouds, axis=2).max(axis=1) * s
    np.testing.assert_allclose(r, radii, rtol=1e-5)
    # against trimesh's own reading of the file: every point back in file units lies on the
    # surface, and the centre is the surface's area centroid up to the sampling error
    import trimesh

    i = files.index("170/170.obj")
    mesh = trimesh.load(data / files[i], process=False, force="mesh")
    world = clouds[i].astype(np.float64) * s + centres[i]
    _, dist, _ = trimesh.proximity.closest_point(mesh, world)
    assert dist.max() < 1e-4 * radii[i]
    area = mesh.area_faces
    centroid = (mesh.triangles_center * area[:, None]).sum(axis=0) / area.sum()
    assert np.linalg.norm(centres[i] - centroid) < 0.15 * radii[i]
    # the digest covers file list, contents and split
    sha = [folder.hashlib.sha256((data / f).read_bytes()).hexdigest() for f in files]
    assert conv["digest"] == folder.files_digest(files, split, sha)
    assert conv["split"] == {"by": "file", "seed": 0, "heldout_fraction": 0.1, "train": 21,
                             "heldout": 2, "skipped": 1}  # fmt: skip


def test_prior_file_loads_and_carries_its_convention(urdf_run: tuple[Path, Path]) -> None:
    _, out = urdf_run
    path = out / "shapes.pt"
    raw = torch.load(path, weights_only=True)  # plain tensors and containers only
    assert raw["format"] == "mace-pointcloud-vae/2"
    m = mace.priors.load(str(path))
    assert isinstance(m, mace.models.LatentPriorVAE)
    conv = m.metadata["convention"]
    assert conv["points"] == 128 and conv["axes"] == "z-up" and conv["scale"] == "dataset"
    assert len(conv["digest"]) == 64 and conv["rotation_augmentation"] == pytest.approx(np.pi)
    assert m.sample(5).points.shape == (5, 128, 3)
    assert mace.priors.load(path, proxy="encoder").proxy == "encoder"
    with pytest.raises(mace.InputError, match="target"):
        mace.priors.load(path, target=(0, 0, 0))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["iterations"] == 7 and summary["heldout_chamfer"] > 0
    assert summary["files"] == {"train": 21, "heldout": 2, "skipped": 1}
    assert summary["skipped"][0]["path"] == "168/168.obj"
    assert summary["heldout_chamfer_file_units"] == pytest.approx(
        summary["heldout_chamfer"] * conv["scale_file_units"] ** 2
    )


def test_infer_completion_with_the_prior(urdf_run: tuple[Path, Path], tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    _, out = urdf_run
    with np.load(out / "prepared" / "shapes.npz") as z:
        cloud = z["clouds"][0]
    scan = tmp_path / "scan.npy"
    np.save(scan, cloud[cloud[:, 0] > 0])  # half an object, in prior units
    argv = ["infer", "completion", "--prior", str(out / "shapes.pt"), "--observation",
            str(scan), "--steps", "2", "--out", str(tmp_path / "inf"), "--no-progress"]  # fmt: skip
    assert cli.main(argv) == 0
    assert "MACE" in capsys.readouterr().out
    assert np.load(tmp_path / "inf" / "samples.npy").shape[1:] == (128, 3)
    d = mace.domains.get("completion").configured(prior_source=str(out / "shapes.pt"))
    assert d.prior().vae.num_points == 128
    g = mace.domains.get("grasp").configured(prior_source=str(out / "shapes.pt"))
    assert g.prior().metadata["convention"]["points"] == 128
    assert mace.domains.get("grasp").prior().vae.num_points == 2048  # the shipped one still


def test_prior_option_refuses_other_files(urdf_run: tuple[Path, Path], tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    ik = mace.priors.WEIGHTS_DIR / "panda-ik.pt"
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a torch file")
    for prior, message in ((ik, "expected a point-cloud prior"), (junk, "--prior:"),
                           (tmp_path / "none.pt", "--prior:")):  # fmt: skip
        argv = ["demo", "grasp", "--prior", str(prior), "--steps", "1",
                "--out", str(tmp_path / "o"), "--no-progress"]  # fmt: skip
        assert cli.main(argv) == 2
        assert message in capsys.readouterr().err


BROKEN_PCD_HEADER = b"# .PCD v0.7\n" + b"# " + b"x" * (2 << 20) + b"\n"


def _write_folder(root: Path) -> list[str]:
    """Good meshes and clouds of several formats, and one broken file of each kind."""
    import trimesh

    root.mkdir()
    rng = np.random.default_rng(0)
    for i in range(6):
        box = trimesh.creation.box(extents=rng.uniform(0.5, 2.0, 3))
        box.export(root / f"box{i}.obj")
    trimesh.creation.icosphere().export(root / "ball.stl")
    trimesh.creation.cylinder(radius=0.5, height=1.0).export(root / "can.off")
    trimesh.creation.capsule().export(root / "pill.glb")
    (root / "nested" / "deeper").mkdir(parents=True)
    np.save(root / "nested" / "cloud.npy", rng.normal(size=(500, 3)).astype(np.float32))
    mace.data.write_cloud(root / "nested" / "deeper" / "cloud.pcd", rng.normal(size=(300, 3)))
    mace.data.write_cloud(root / "nested" / "cloud.xyz", rng.normal(size=(3000, 3)))
    mace.data.write_cloud(root / "nested" / "cloud.ply", rng.normal(size=(64, 3)))
    broken = {
        "empty.obj": b"",
        "nan.obj": b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        "garbage.ply": bytes(range(256)) * 8,
        "flat.obj": b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n",  # collinear: zero area
        "huge.pcd": BROKEN_PCD_HEADER,
        "pickle.npy": b"\x93NUMPY\x01\x00v\x00{'descr': '|O', 'fortran_order': False, "
        b"'shape': (3,), }" + b" " * 50 + b"\n" + b"\x80\x04K\x01.",
        "one_point.xyz": b"1 2 3\n" * 40,
    }
    for name, content in broken.items():
        (root / name).write_bytes(content)
    (root / "big.xyz").write_bytes(b"0.5 0.25 0.125\n" * 220_000)  # 3.3 MB > --max-file-mb 3
    os.mkfifo(root / "pipe.ply")  # a FIFO: refused unopened (reading it would block)
    (root / ".hidden.obj").write_bytes(b"")  # hidden: not listed at all
    (root / "notes.txt").write_text("not a shape suffix")
    return sorted([*broken, "big.xyz", "pipe.ply"])


def test_broken_files_are_skipped_and_listed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "mine"
    broken = _write_folder(root)
    out = tmp_path / "run"
    argv = ["train", "shapes", "--data", str(root), "--out", str(out), "--iterations", "2",
            "--heldout-fraction", "0.2", "--max-file-mb", "3", *TINY_ARGS]  # fmt: skip
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    listed = {s["path"]: s["reason"] for s in summary["skipped"]}
    assert sorted(listed) == broken
    for name in broken:
        assert f"skipped {name}: " in text
    assert "finite" in listed["nan.obj"] and "empty" in listed["empty.obj"]
    assert "area" in listed["flat.obj"] and "DATA" in listed["huge.pcd"]
    assert "one place" in listed["one_point.xyz"]
    assert summary["files"]["train"] + summary["files"]["heldout"] == 13
    assert "3,145,728 bytes" in listed["big.xyz"] and "FIFO" in listed["pipe.ply"]
    assert "9 file(s) skipped" in text
    m = mace.priors.load(out / "shapes.pt")
    assert m.metadata["convention"]["split"]["skipped"] == 9


def test_prepare_options(tmp_path: Path) -> None:
    import trimesh

    root = tmp_path / "d"
    root.mkdir()
    for i, size in enumerate((1.0, 2.0, 4.0)):
        trimesh.creation.box(extents=(size, size / 2, size / 4)).export(root / f"b{i}.obj")
    obj = folder.prepare_shapes(root, points=256, scale="object", heldout_fraction=0.0)
    np.testing.assert_allclose(np.linalg.norm(obj.clouds, axis=2).max(axis=1), 1.0, rtol=1e-5)
    ds = folder.prepare_shapes(root, points=256, scale="dataset", heldout_fraction=0.0)
    r = np.linalg.norm(ds.clouds, axis=2).max(axis=1)
    np.testing.assert_allclose(r / r[0], [1, 2, 4], rtol=0.05)  # relative sizes kept
    y = folder.prepare_shapes(root, points=256, axes="y-up", heldout_fraction=0.0)
    np.testing.assert_allclose(y.clouds[..., 2], ds.clouds[..., 1], atol=1e-6)  # y → z
    again = folder.prepare_shapes(root, points=256, heldout_fraction=0.0)
    np.testing.assert_array_equal(again.clouds, ds.clouds)  # seeded
    assert ds.digest == again.digest and len(ds.digest) == 64


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--data", "{missing}"], "--data: expected a folder"),
        (["--data", "{empty}"], "no shape files"),
        (["--data", "{root}", "--heldout-fraction", "1"], "--heldout-fraction"),
        (["--data", "{root}", "--max-files", "2"], "more than 2 shape files"),
    ],
)
def test_bad_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str],
                       message: str) -> None:  # fmt: skip
    import trimesh

    root, empty = tmp_path / "root", tmp_path / "empty"
    root.mkdir()
    empty.mkdir()
    for i in range(3):
        trimesh.creation.box(extents=(1, 2, 3)).export(root / f"b{i}.obj")
    fill = {"missing": tmp_path / "nope", "empty": empty, "root": root}
    argv = [a.format(**fill) for a in argv]
    code = cli.main(["train", "shapes", "--out", str(tmp_path / "o"), *argv, *TINY_ARGS])
    assert code == 2
    assert message in capsys.readouterr().err


def test_bad_arguments_in_python(tmp_path: Path) -> None:
    with pytest.raises(mace.InputError, match="data"):
        train_shapes(ShapesConfig(), None)
    for bad in ({"axes": "x-up"}, {"scale": "huge"}, {"metres_per_unit": 0.0},
                {"points": 0}, {"heldout_fraction": -0.1}):  # fmt: skip
        with pytest.raises(mace.InputError, match=next(iter(bad))):
            train_shapes(ShapesConfig(data=str(tmp_path), **bad), None)
    with pytest.raises(mace.InputError, match="data"):
        folder.prepare_shapes(tmp_path / "nope")


def test_resume_refuses_other_settings(urdf_run: tuple[Path, Path], tmp_path: Path) -> None:
    data, out = urdf_run
    copy = tmp_path / "run"
    shutil.copytree(out, copy)
    with pytest.raises(mace.InputError, match="heldout_fraction"):
        config = ShapesConfig(data=str(data), iterations=8, heldout_fraction=0.3, **TINY)
        train_shapes(config, copy, resume=True, progress=False, log=lambda s: None)
    (data / "999").mkdir()
    shutil.copyfile(RANDOM_URDFS / "000" / "000.obj", data / "999" / "999.obj")
    try:
        with pytest.raises(mace.InputError, match="changed"):
            train_shapes(ShapesConfig(data=str(data), iterations=8, **TINY), copy, resume=True,
                         progress=False, log=lambda s: None)  # fmt: skip
    finally:
        shutil.rmtree(data / "999")


def test_shapenet_point_cloud_layout(tmp_path: Path) -> None:
    """shape_net_core_uniform_samples_2048/<synset>/<model>.ply clouds, y-up, read as they are
    laid out: every cloud found, turned to z-up, its 2048 points used whole."""
    rng = np.random.default_rng(1)
    root = tmp_path / "shape_net_core_uniform_samples_2048"
    for synset in ("02691156", "03001627"):
        (root / synset).mkdir(parents=True)
        for m in range(3):
            pts = rng.normal(size=(2048, 3)) * (1.0, 3.0, 0.5)  # long along y: ShapeNet's up
            mace.data.write_cloud(root / synset / f"model{m}.ply", pts)
    shapes = folder.prepare_shapes(root, points=2048, axes="y-up", heldout_fraction=0.0)
    assert len(shapes.files) == 6 and shapes.files[0] == "02691156/model0.ply"
    spread = shapes.clouds.std(axis=1).mean(axis=0)
    assert spread[2] > 2 * spread[0] and spread[0] > 1.5 * spread[1]  # y → z, z → −y


@pytest.mark.slow
def test_all_random_urdfs() -> None:
    """The real set: pybullet_data's 1000 random_urdfs, 168/168.obj (NaN vertices) skipped."""
    if not RANDOM_URDFS.is_dir():
        pytest.skip("pybullet_data has no random_urdfs")
    shapes = folder.prepare_shapes(RANDOM_URDFS, points=2048, metres_per_unit=0.015)
    assert [s.path for s in shapes.skipped] == ["168/168.obj"]
    assert len(shapes.files) == 999 and shapes.split.count("heldout") in (99, 100)
    assert shapes.clouds.shape == (999, 2048, 3) and np.isfinite(shapes.clouds).all()
    assert shapes.convention["scale_m"] == pytest.approx(
        0.015 * shapes.convention["scale_file_units"]
    )


def test_metric_units_of_a_prior(urdf_run: tuple[Path, Path]) -> None:
    _, out = urdf_run
    conv = mace.priors.load(out / "shapes.pt").metadata["convention"]
    with np.load(out / "prepared" / "shapes.npz") as z:
        cloud, centre = z["clouds"][3], z["centres"][3]
    metres = folder.from_prior_units(cloud, dict(conv, scale_m=0.015 * conv["scale_file_units"]),
                                     centre * 0.015)  # fmt: skip
    file_units = folder.from_prior_units(cloud, conv, centre, unit="file")
    np.testing.assert_allclose(metres, file_units * 0.015, rtol=1e-6, atol=1e-9)
    back = folder.to_prior_units(file_units, conv, centre, unit="file")
    np.testing.assert_allclose(back, cloud, atol=1e-5)
    with pytest.raises(mace.InputError, match="scale 'object'"):
        folder.to_prior_units(cloud, dict(conv, scale="object"))
    with pytest.raises(mace.InputError, match="points"):
        folder.to_prior_units(np.full((4, 3), np.nan), conv)
    with pytest.raises(mace.InputError, match="unit"):
        folder.to_prior_units(cloud, conv, unit="inch")


def test_init_warm_starts_from_a_prior_file(urdf_run: tuple[Path, Path], tmp_path: Path) -> None:
    """``init``: the run starts from the weights of a prior file (how the shipped objects prior
    was trained on from its first export); another architecture is refused, naming it."""
    data, out = urdf_run
    lines: list[str] = []
    source = out / "shapes.pt"
    config = ShapesConfig(data=str(data), iterations=1, lr=1e-12, init=str(source), **TINY)
    result = train_shapes(config, tmp_path / "warm", progress=False, log=lines.append)
    assert f"weights initialised from {source}" in lines
    warm = mace.priors.load(tmp_path / "warm" / "shapes.pt").vae.state_dict()
    before = mace.priors.load(source).vae.state_dict()
    for k, v in before.items():  # one step at lr 1e-12: the source's weights, as exported
        torch.testing.assert_close(warm[k], v, atol=0.02 * float(v.abs().max()) + 1e-6, rtol=0)
    assert len(result.history) == 1
    other = dict(TINY, latent_dim=4)
    with pytest.raises(mace.InputError, match="init: .* another architecture"):
        train_shapes(ShapesConfig(data=str(data), iterations=1, init=str(source), **other),
                     tmp_path / "other", progress=False, log=lambda s: None)  # fmt: skip
    missing = ShapesConfig(data=str(data), iterations=1, init=str(tmp_path / "none.pt"), **TINY)
    with pytest.raises(mace.InputError, match="init"):
        train_shapes(missing, tmp_path / "none", progress=False, log=lambda s: None)
