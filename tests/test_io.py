"""mace.data.io: observation files (clouds, contacts, scenes) and the tasks built from them."""

from __future__ import annotations

import json
import re
import struct

import numpy as np
import pytest
import torch
import trimesh

import mace
from mace.data import (
    Contacts,
    airplanes,
    box_surface,
    boxes,
    random_cut,
    read_cloud,
    read_contacts,
    read_scene,
    write_cloud,
    write_contacts,
)
from mace.data.io import _lzf_decompress
from mace.errors import ObservationError
from mace.scoring import finger_contacts
from mace.tasks import CompletionTask, GraspTask, scenes


@pytest.fixture(scope="module")
def cloud() -> np.ndarray:
    return np.random.default_rng(0).normal(size=(257, 3)).astype(np.float32)


def raises_obs(path, field: str | None):
    """pytest.raises for an ObservationError naming ``path`` and ``field``."""
    start = re.escape(f"{path}: {field}: " if field else f"{path}: ")
    return pytest.raises(ObservationError, match=f"^{start}")


def test_observation_error_is_an_input_error():
    assert issubclass(ObservationError, mace.InputError)
    assert issubclass(ObservationError, ValueError)
    assert mace.ObservationError is ObservationError
    e = ObservationError("a.json: radius: expected x, got y", "a.json", "radius")
    assert (e.path, e.field, str(e)) == ("a.json", "radius", "a.json: radius: expected x, got y")


# --- clouds: round trips ------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".npy", ".ply", ".pcd", ".xyz", ".txt", ".csv", ".PLY"])
def test_write_then_read_is_exact(tmp_path, cloud, suffix):
    path = write_cloud(tmp_path / f"c{suffix}", cloud)
    got = read_cloud(path)
    assert got.dtype == np.float32 and got.flags.c_contiguous
    np.testing.assert_array_equal(got, cloud)
    # torch in, float64 in: written as float32
    np.testing.assert_array_equal(
        read_cloud(write_cloud(tmp_path / f"t{suffix}", torch.from_numpy(cloud).double())), cloud
    )


def test_ply_point_cloud_written_by_hand(tmp_path):
    path = tmp_path / "scan.ply"
    path.write_text(
        "ply\nformat ascii 1.0\ncomment a scanner\nelement vertex 3\n"
        "property float x\nproperty float y\nproperty float z\nproperty uchar intensity\n"
        "end_header\n0 0 0 7\n1 2 3 8\n-1.5 0.25 4 9\n"
    )
    np.testing.assert_array_equal(read_cloud(path), [[0, 0, 0], [1, 2, 3], [-1.5, 0.25, 4]])


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".stl", ".off"])
def test_mesh_is_sampled_on_its_surface_with_a_fixed_seed(tmp_path, suffix):
    mesh = trimesh.creation.box(extents=(1.0, 2.0, 0.5))
    path = tmp_path / f"box{suffix}"
    mesh.export(str(path))
    pts = read_cloud(path, points=500)
    assert pts.shape == (500, 3) and pts.dtype == np.float32
    # every point on the surface: on one of the faces, inside the box
    half = np.array([0.5, 1.0, 0.25])
    assert np.all(np.abs(pts) <= half + 1e-6)
    assert np.all(np.isclose(np.abs(pts), half, atol=1e-5).any(axis=1))
    np.testing.assert_array_equal(read_cloud(path, points=500), pts)  # deterministic
    assert not np.array_equal(read_cloud(path, points=500, seed=1), pts)
    assert read_cloud(path).shape == (2048, 3)


def _pcd_header(fields, sizes, types, counts, n, data):
    return (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
        f"FIELDS {' '.join(fields)}\nSIZE {' '.join(map(str, sizes))}\n"
        f"TYPE {' '.join(types)}\nCOUNT {' '.join(map(str, counts))}\n"
        f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    ).encode()


def test_pcd_ascii_with_other_fields(tmp_path, cloud):
    # fields in another order, an rgb integer, a 3-count normal, comments in the header
    head = _pcd_header(
        ["rgb", "x", "normal", "y", "z"],
        [4, 4, 4, 4, 4],
        ["U", "F", "F", "F", "F"],
        [1, 1, 3, 1, 1],
        len(cloud),
        "ascii",
    )
    head = head.replace(b"VERSION", b"# a comment\nVERSION")
    lines = [f"4278190335 {x:.9g} 0.1 0.2 0.3 {y:.9g} {z:.9g}" for x, y, z in cloud.tolist()]
    path = tmp_path / "scan.pcd"
    path.write_bytes(head + "\n".join(lines).encode() + b"\n")
    np.testing.assert_array_equal(read_cloud(path), cloud)


def _binary_records(cloud):
    rec = np.dtype(
        [
            ("x", "<f8"),
            ("intensity", "<f4"),
            ("y", "<f8"),
            ("_", "u1", (3,)),
            ("z", "<f8"),
            ("ring", "<u2"),
        ]
    )
    arr = np.zeros(len(cloud), dtype=rec)
    arr["x"], arr["y"], arr["z"] = cloud.T
    arr["intensity"] = 5.0
    arr["ring"] = 7
    head = _pcd_header(
        ["x", "intensity", "y", "_", "z", "ring"],
        [8, 4, 8, 1, 8, 2],
        ["F", "F", "F", "U", "F", "U"],
        [1, 1, 1, 3, 1, 1],
        len(cloud),
        "binary",
    )
    return head, arr


def test_pcd_binary_with_padding_and_doubles(tmp_path, cloud):
    head, arr = _binary_records(cloud)
    path = tmp_path / "scan.pcd"
    path.write_bytes(head + arr.tobytes())
    np.testing.assert_array_equal(read_cloud(path), cloud)
    # truncated data
    path.write_bytes(head + arr.tobytes()[:-5])
    with raises_obs(path, "DATA"):
        read_cloud(path)


def _lzf_literals(raw: bytes) -> bytes:
    """A valid LZF stream of literal runs only (32 bytes each at most)."""
    out = bytearray()
    for i in range(0, len(raw), 32):
        chunk = raw[i : i + 32]
        out.append(len(chunk) - 1)
        out += chunk
    return bytes(out)


def test_lzf_decoder_back_references():
    # "abc", then 4 bytes from 3 back (overlapping the output), then a long reference:
    # 7 + 3 + 2 = 12 bytes from 3 back
    stream = bytes([2]) + b"abc" + bytes([(4 - 2) << 5, 2]) + bytes([7 << 5, 3, 2])
    assert _lzf_decompress(stream, 100) == b"abc" * 6 + b"a"
    assert _lzf_decompress(bytes([0]) + b"x" + bytes([1 << 5, 0]), 100) == b"xxxx"
    with pytest.raises(ValueError):
        _lzf_decompress(bytes([(4 - 2) << 5, 9]), 100)  # before the start
    with pytest.raises(ValueError):
        _lzf_decompress(bytes([5]) + b"ab", 100)  # literal run past the end


def test_pcd_binary_compressed(tmp_path, cloud):
    n = len(cloud)
    head = _pcd_header(
        ["x", "y", "z", "intensity"],
        [4, 4, 4, 4],
        ["F", "F", "F", "F"],
        [1] * 4,
        n,
        "binary_compressed",
    )
    soa = b"".join(col.astype("<f4").tobytes() for col in (*cloud.T, np.ones(n)))
    comp = _lzf_literals(soa)
    path = tmp_path / "scan.pcd"
    path.write_bytes(head + struct.pack("<II", len(comp), len(soa)) + comp)
    np.testing.assert_array_equal(read_cloud(path), cloud)
    path.write_bytes(head + struct.pack("<II", len(comp), len(soa)) + comp[:-40])
    with raises_obs(path, "DATA"):
        read_cloud(path)


def test_text_clouds_comments_commas_and_extra_columns(tmp_path):
    path = tmp_path / "scan.xyz"
    path.write_text("# x y z r g b\n\n1 2 3 255 0 0\n4,5,6  # inline\n  7e-1\t8 9.5 1\n")
    np.testing.assert_array_equal(
        read_cloud(path), np.float32([[1, 2, 3], [4, 5, 6], [0.7, 8, 9.5]])
    )
    csv = tmp_path / "scan.csv"
    csv.write_text("x,y,z\n1,2,3\n4,5,6\n")
    np.testing.assert_array_equal(read_cloud(csv), [[1, 2, 3], [4, 5, 6]])
    # a header is allowed in .csv only
    txt = tmp_path / "scan.txt"
    txt.write_text("x y z\n1 2 3\n")
    with raises_obs(txt, "line 1"):
        read_cloud(txt)


def test_npy_of_integers_and_drop_nonfinite(tmp_path):
    path = tmp_path / "c.npy"
    np.save(path, np.arange(12).reshape(4, 3))
    np.testing.assert_array_equal(read_cloud(path), np.arange(12).reshape(4, 3))
    a = np.arange(12, dtype=np.float64).reshape(4, 3)
    a[1, 2] = np.nan
    a[3, 0] = np.inf
    np.save(path, a)
    np.testing.assert_array_equal(read_cloud(path, drop_nonfinite=True), a[[0, 2]])


# --- clouds: malformed files --------------------------------------------------------------------


def test_malformed_clouds_name_the_file_and_the_field(tmp_path):
    xyz = tmp_path / "bad.xyz"
    xyz.write_text("1 2 3\n4 5\n")
    with raises_obs(xyz, "line 2"):
        read_cloud(xyz)
    xyz.write_text("1 2 3\n4 five 6\n")
    with raises_obs(xyz, "line 2"):
        read_cloud(xyz)
    xyz.write_text("# only a comment\n\n")
    with raises_obs(xyz, "points") as e:
        read_cloud(xyz)
    assert e.value.field == "points" and e.value.path == str(xyz)
    xyz.write_text("1 2 3\nnan 0 0\n")
    with raises_obs(xyz, "points[1]"):
        read_cloud(xyz)
    xyz.write_text("1 2 3\n1e39 0 0\n")  # finite in float64, not in float32
    with raises_obs(xyz, "points[1]"):
        read_cloud(xyz)
    xyz.write_bytes(b"\xff\xfe\x00 1 2")
    with raises_obs(xyz, None):
        read_cloud(xyz)

    npy = tmp_path / "bad.npy"
    np.save(npy, np.zeros((4, 2)))
    with raises_obs(npy, "array"):
        read_cloud(npy)
    np.save(npy, np.zeros((0, 3)))
    with raises_obs(npy, "points"):
        read_cloud(npy)
    np.save(npy, np.array(["a", "b", "c"]).reshape(1, 3))
    with raises_obs(npy, "array"):
        read_cloud(npy)
    npy.write_bytes(b"not an npy file")
    with raises_obs(npy, None):
        read_cloud(npy)
    np.save(npy, np.array([{"a": 1}], dtype=object))  # pickled objects are refused
    with raises_obs(npy, None):
        read_cloud(npy)

    ply = tmp_path / "bad.ply"
    ply.write_bytes(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 10\n"
        b"property float x\nproperty float y\nproperty float z\nend_header\n\x00\x01"
    )
    with raises_obs(ply, None):
        read_cloud(ply)
    ply.write_text("this is not a ply file")
    with raises_obs(ply, None):
        read_cloud(ply)

    pcd = tmp_path / "bad.pcd"
    pcd.write_bytes(_pcd_header(["x", "y"], [4, 4], ["F", "F"], [1, 1], 1, "ascii") + b"1 2\n")
    with raises_obs(pcd, "FIELDS"):
        read_cloud(pcd)
    pcd.write_bytes(_pcd_header(["x", "y", "z"], [4, 4], ["F", "F", "F"], [1, 1, 1], 1, "ascii"))
    with raises_obs(pcd, "SIZE"):
        read_cloud(pcd)
    pcd.write_bytes(_pcd_header(list("xyz"), [4] * 3, ["F"] * 3, [1] * 3, 2, "ascii") + b"1 2 3\n")
    with raises_obs(pcd, "DATA"):
        read_cloud(pcd)
    pcd.write_bytes(_pcd_header(list("xyz"), [4] * 3, ["F"] * 3, [1] * 3, 1, "ascii") + b"1 2\n")
    with raises_obs(pcd, "line 12"):
        read_cloud(pcd)
    pcd.write_bytes(_pcd_header(list("xyz"), [4] * 3, ["F"] * 3, [1] * 3, 0, "binary"))
    with raises_obs(pcd, "points"):
        read_cloud(pcd)
    pcd.write_bytes(_pcd_header(list("xyz"), [4] * 3, ["F"] * 3, [1] * 3, 1, "zipped"))
    with raises_obs(pcd, "DATA"):
        read_cloud(pcd)
    pcd.write_text("hello world\n")
    with raises_obs(pcd, "header"):
        read_cloud(pcd)
    pcd.write_text("VERSION 0.7\nFIELDS x y z\n")
    with raises_obs(pcd, "DATA"):
        read_cloud(pcd)

    with raises_obs(tmp_path / "missing.ply", None):
        read_cloud(tmp_path / "missing.ply")
    with raises_obs(tmp_path / "missing.xyz", None):
        read_cloud(tmp_path / "missing.xyz")
    with raises_obs(tmp_path / "scan.las", None):
        read_cloud(tmp_path / "scan.las")
    with pytest.raises(mace.InputError, match="^points: "):
        read_cloud(xyz, points=0)


def test_bad_write_cloud_arguments(tmp_path):
    with pytest.raises(mace.InputError, match="^points: "):
        write_cloud(tmp_path / "c.npy", np.zeros((4, 2)))
    with pytest.raises(mace.InputError, match="^points: "):
        write_cloud(tmp_path / "c.npy", np.full((4, 3), np.nan))
    with pytest.raises(mace.InputError, match="^path: "):
        write_cloud(tmp_path / "c.las", np.zeros((4, 3)))


# --- contacts -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ring() -> tuple[np.ndarray, list[list[float]]]:
    """A ring of radius 0.5 in the xy plane: the x and diagonal fingers touch it, the z finger
    (through the hole) misses."""
    t = np.linspace(0, 2 * np.pi, 2048, endpoint=False)
    pts = np.stack([0.5 * np.cos(t), 0.5 * np.sin(t), 0.01 * np.sin(3 * t)], axis=1)
    return pts, [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 0.0]]


def test_contacts_file_with_points_and_with_depths(tmp_path, ring):
    pts, fingers = ring
    c, depth, hit = finger_contacts(pts, fingers, 0.05)
    assert hit.tolist() == [True, False, True]
    doc = {
        "fingers": fingers,
        "radius": 0.05,
        "contacts": [p.tolist() if h else None for p, h in zip(c, hit, strict=True)],
    }
    path = tmp_path / "contacts.json"
    path.write_text(json.dumps(doc))
    obs = read_contacts(path)
    assert isinstance(obs, Contacts) and obs.measured and obs.fingers == 3
    np.testing.assert_array_equal(obs.hit, hit)
    np.testing.assert_array_equal(obs.depth, depth)  # the depth of finger_contacts, bit for bit
    np.testing.assert_array_equal(obs.contacts, c)
    np.testing.assert_allclose(np.linalg.norm(obs.directions, axis=1), 1.0)
    assert obs.radius == 0.05
    with pytest.raises(ValueError):
        obs.depth[0] = 1.0  # read-only

    doc2 = {
        "fingers": fingers,
        "radius": 0.05,
        "depths": [None if np.isnan(d) else float(d) for d in depth],
    }
    path2 = tmp_path / "depths.yaml"
    import yaml

    path2.write_text(yaml.safe_dump(doc2))
    obs2 = read_contacts(path2)
    assert not obs2.measured
    np.testing.assert_array_equal(obs2.depth, obs.depth)
    np.testing.assert_array_equal(obs2.hit, obs.hit)
    # derived contacts are the points on the axes at those depths
    np.testing.assert_allclose(obs2.contacts[0], [depth[0], 0, 0])
    assert np.isnan(obs2.contacts[1]).all()

    # defaults: the default layout and radius 0.04
    planes = airplanes(1, points=2048, seed=1)
    gt = GraspTask(planes[0])
    p3 = tmp_path / "plane.json"
    p3.write_text(json.dumps({"contacts": gt.contacts.tolist()}))
    obs3 = read_contacts(p3)
    assert obs3.radius == 0.04 and obs3.fingers == 5
    np.testing.assert_array_equal(obs3.depth, gt.observation[0])


def test_write_contacts_round_trip(tmp_path, ring):
    pts, fingers = ring
    task = GraspTask(pts, fingers=fingers, radius=0.05)
    obs = Contacts.from_arrays(fingers, 0.05, contacts=task.contacts)
    back = read_contacts(write_contacts(tmp_path / "c.json", obs))
    for a, b in zip(
        (back.directions, back.depth, back.hit, back.contacts),
        (obs.directions, obs.depth, obs.hit, obs.contacts),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)
    dep = Contacts.from_arrays("ood", 0.04, depth=[0.1, np.nan, -0.2, 0.3, 0.4])
    back = read_contacts(write_contacts(tmp_path / "d.json", dep))
    assert not back.measured and json.loads((tmp_path / "d.json").read_text())["fingers"] == "ood"
    np.testing.assert_array_equal(back.depth, dep.depth)
    with pytest.raises(mace.InputError, match="^path: "):
        write_contacts(tmp_path / "c.yaml", obs)


def test_malformed_contacts_files(tmp_path):
    path = tmp_path / "contacts.json"

    def check(doc, field):
        path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
        with raises_obs(path, field) as e:
            read_contacts(path)
        assert e.value.field == field
        return str(e.value)

    five = [[0.1, 0.1, 0.0]] * 5
    check("{not json", None)
    check("[1, 2]", None)
    check("", None)
    check({"radius": 0.04}, "contacts")  # neither contacts nor depths
    check({"contacts": five, "depths": [0.1] * 5}, "contacts")  # both
    check({"contacts": five[:4]}, "contacts")  # wrong count
    check({"contacts": [[0.1, 0.1]] + five[1:]}, "contacts[0]")  # wrong length
    check({"contacts": [[0.1, "a", 0.0]] + five[1:]}, "contacts[0]")
    check('{"contacts": [[NaN, 0, 0], null, null, null, null]}', "contacts[0]")
    check({"depths": [0.1, 0.2, "deep", None, None]}, "depths[2]")
    check({"depths": [0.1] * 5, "radius": -1}, "radius")
    check({"depths": [0.1] * 5, "radius": True}, "radius")
    check({"depths": [0.1] * 5, "fingers": "sideways"}, "fingers")
    check({"depths": [0.1], "fingers": [[0, 0, 0]]}, "fingers[0]")
    check({"depths": [0.1], "fingers": [[1, 0]]}, "fingers[0]")
    check({"depths": [0.1] * 5, "finger": "default"}, "finger")  # unknown key
    # a contact farther from its finger's axis than the radius
    msg = check({"contacts": [[0.0, 0.3, 0.0]], "fingers": [[1, 0, 0]]}, "contacts[0]")
    assert "radius" in msg
    with raises_obs(tmp_path / "none.json", None):
        read_contacts(tmp_path / "none.json")
    bad_yaml = tmp_path / "c.yaml"
    bad_yaml.write_text("contacts: [1, 2\n")
    with raises_obs(bad_yaml, None):
        read_contacts(bad_yaml)
    with raises_obs(tmp_path / "c.txt", None):
        read_contacts(tmp_path / "c.txt")


def test_contacts_from_arrays_checks():
    with pytest.raises(mace.InputError, match="^contacts: .*exactly one"):
        Contacts.from_arrays("default", 0.04)
    with pytest.raises(mace.InputError, match="^contacts: .*exactly one"):
        Contacts.from_arrays("default", 0.04, contacts=np.zeros((5, 3)), depth=np.zeros(5))
    with pytest.raises(mace.InputError, match="^contacts: "):
        Contacts.from_arrays("default", 0.04, contacts=np.zeros((4, 3)))
    with pytest.raises(mace.InputError, match=r"^contacts\[0\]: "):
        Contacts.from_arrays([[1, 0, 0]], 0.04, contacts=[[np.nan, 0, 0]], hit=[True])
    with pytest.raises(mace.InputError, match="^depth: "):
        Contacts.from_arrays("default", 0.04, depth=np.zeros(4))
    with pytest.raises(mace.InputError, match="^hit: "):
        Contacts.from_arrays("default", 0.04, depth=np.zeros(5), hit=np.ones(5))
    with pytest.raises(mace.InputError, match="^radius: "):
        Contacts.from_arrays("default", 0.0, depth=np.zeros(5))
    with pytest.raises(mace.InputError, match="^fingers: "):
        Contacts.from_arrays("sideways", 0.04, depth=np.zeros(5))
    # hit False masks whatever is there
    c = Contacts.from_arrays([[1, 0, 0]], 0.04, contacts=[[0.2, 0, 0]], hit=[False])
    assert not c.hit[0] and np.isnan(c.depth[0]) and np.isnan(c.contacts[0]).all()


# --- GraspTask from an observation --------------------------------------------------------------


@pytest.mark.parametrize("form", ["depth", "points"])
def test_grasp_task_from_contacts_scores_as_the_ground_truth(tmp_path, ring, form):
    planes = airplanes(9, points=2048, seed=1)
    rng = np.random.default_rng(3)
    for gt, fingers, radius in ((planes[0], "default", 0.04), (ring[0], ring[1], 0.05)):
        task = GraspTask(gt, fingers=fingers, radius=radius, form=form)
        samples = np.concatenate(
            [planes[1:], planes[1:5] + rng.normal(scale=0.02, size=(4, 1, 3)), ring[0][None]]
        )
        expected = task.score(samples)
        from_arrays = GraspTask.from_contacts(fingers, radius, contacts=task.contacts, form=form)
        obs = Contacts.from_arrays(fingers, radius, contacts=task.contacts)
        assert obs.hit.tolist() == task.observation[1].tolist()
        file = write_contacts(tmp_path / "obs.json", obs)
        from_file = GraspTask.from_observation(read_contacts(file), form=form)
        for other in (from_arrays, from_file):
            assert other.ground_truth_kind == "observation"
            torch.testing.assert_close(other.score(samples), expected, rtol=0, atol=0)
            torch.testing.assert_close(
                other.score(torch.from_numpy(samples).float()),
                task.score(torch.from_numpy(samples).float()),
                rtol=0,
                atol=0,
            )
            np.testing.assert_array_equal(other.observation[0], task.observation[0])
            np.testing.assert_array_equal(other.contacts, task.contacts)
        assert float(expected.max()) > float(expected.min())  # the samples score differently


def test_grasp_task_from_depths(ring):
    pts, fingers = ring
    task = GraspTask(pts, fingers=fingers, radius=0.05)
    by_depth = GraspTask.from_contacts(fingers, 0.05, depth=task.observation[0])
    samples = airplanes(6, points=1024, seed=4)
    torch.testing.assert_close(by_depth.score(samples), task.score(samples), rtol=0, atol=0)
    assert "observation" in repr(by_depth)
    with pytest.raises(mace.InputError, match="^form: "):
        GraspTask.from_contacts(fingers, 0.05, depth=task.observation[0], form="points")
    with pytest.raises(mace.InputError, match="^observation: "):
        GraspTask.from_observation(task.contacts)
    with pytest.raises(mace.InputError, match="^tau: "):
        GraspTask.from_contacts(fingers, 0.05, depth=task.observation[0], tau=-1.0)


# --- scenes -------------------------------------------------------------------------------------


def _scene_doc(scene) -> dict:
    return {
        "name": scene.name,
        "target": scene.target.tolist(),
        "boxes": [
            {"center": list(b.center), "size": list(b.size), "quat_xyzw": list(b.quat_xyzw)}
            for b in scene.obstacles
        ],
    }


@pytest.mark.parametrize("suffix", [".json", ".yaml", ".yml"])
def test_scene_files_match_the_built_in_scenes(tmp_path, suffix):
    import yaml

    for ref in (scenes.wall(), scenes.box()):
        doc = _scene_doc(ref)
        path = tmp_path / f"scene{suffix}"
        path.write_text(json.dumps(doc) if suffix == ".json" else yaml.safe_dump(doc))
        scene = read_scene(path)
        assert isinstance(scene, mace.tasks.Scene) and scene.name == ref.name
        assert scene.obstacles == ref.obstacles
        np.testing.assert_array_equal(scene.target, ref.target)
        assert not scene.target.flags.writeable
        assert tuple(scene.robot.base_position) == tuple(ref.robot.base_position)
        assert tuple(scene.robot.base_position) == scenes.BASE_POSITION


def test_scene_defaults_and_yaml_numbers(tmp_path):
    path = tmp_path / "shelf.yaml"
    path.write_text(
        "target: [0.1, 0, 0.5]\nbase_position: [0, 0, 0]\n"
        "boxes:\n  - center: [0.3, 0, 0.2]\n    size: [1e-1, 0.5, 4e-2]\n"
    )
    scene = read_scene(path)
    assert scene.name == "shelf"
    assert scene.obstacles[0].size == (0.1, 0.5, 0.04)
    assert scene.obstacles[0].quat_xyzw == (0.0, 0.0, 0.0, 1.0)
    assert tuple(scene.robot.base_position) == (0.0, 0.0, 0.0)
    empty = tmp_path / "empty.json"
    empty.write_text('{"target": [0.3, 0, 0.4]}')
    assert read_scene(empty).obstacles == []


def test_malformed_scene_files(tmp_path):
    def check(text, field, suffix=".yaml"):
        path = tmp_path / f"scene{suffix}"
        path.write_text(text)
        with raises_obs(path, field) as e:
            read_scene(path)
        assert e.value.field == field
        return str(e.value)

    box = "boxes:\n  - {center: [0, 0, 0.5], size: [0.1, 0.1, 0.1]}\n"
    msg = check(
        "target: [0, 0, 0.5]\nboxes:\n  - {center: [0, 0, 0.5], size: [0.1, 0.1, 0.1]}\n"
        "  - {center: [0, 0, 0.5], size: [0.1, 0.2]}\n",
        "boxes[1].size",
    )
    assert msg.endswith("scene.yaml: boxes[1].size: expected 3 finite numbers, got [0.1, 0.2]")
    assert "missing" in check(box, "target")  # missing field
    check("target: [0, 0]\n", "target")
    check("target: [0, 0, .nan]\n", "target")
    check('{"target": [0, 0, NaN]}', "target", ".json")
    check('{"target": [0, 0, 1], ', None, ".json")  # not JSON
    check("target: [0, 0, 1\n", None)  # not YAML
    check("- 1\n- 2\n", None)
    check("", None)
    check("target: [0, 0, 1]\nboxes:\n  - {size: [0.1, 0.1, 0.1]}\n", "boxes[0].center")
    check(
        "target: [0, 0, 1]\nboxes:\n  - {center: [0, 0, 0], size: [0.1, 0, 0.1]}\n", "boxes[0].size"
    )
    check(
        "target: [0, 0, 1]\nboxes:\n"
        "  - {center: [0, 0, 0], size: [1, 1, 1], quat_xyzw: [0, 0, 0, 0]}\n",
        "boxes[0].quat_xyzw",
    )
    check(
        "target: [0, 0, 1]\nboxes:\n  - {center: [0, 0, 0], size: [1, 1, 1], colour: red}\n",
        "boxes[0].colour",
    )
    check("target: [0, 0, 1]\nboxes: {center: [0, 0, 0]}\n", "boxes")
    check("target: [0, 0, 1]\nboxes: [3]\n", "boxes[0]")
    check("target: [0, 0, 1]\nobstacles: []\n", "obstacles")  # unknown key
    check("target: [0, 0, 1]\nname: 3\n", "name")
    check("target: [0, 0, 1]\nbase_position: [true, 0, 0]\n", "base_position")
    with raises_obs(tmp_path / "none.yaml", None):
        read_scene(tmp_path / "none.yaml")
    with raises_obs(tmp_path / "scene.toml", None):
        read_scene(tmp_path / "scene.toml")


# --- CompletionTask without a plane -------------------------------------------------------------


def _one_sided(sample: torch.Tensor, target: torch.Tensor, k: int) -> float:
    d = torch.cdist(target.double(), sample.double()).square()
    return float(d.topk(k, dim=1, largest=False).values.mean(1).sum())


def test_completion_without_a_plane_is_the_one_sided_chamfer_to_the_whole_sample(tmp_path):
    clouds, params = boxes(1, 2048, seed=11, return_params=True)
    partial, plane = random_cut(clouds[0], seed=4)
    path = write_cloud(tmp_path / "scan.ply", partial)
    task = CompletionTask(read_cloud(path))
    assert task.plane is None and task.one_sided and "no plane" in repr(task)
    x = torch.from_numpy(boxes(5, 2048, seed=5))
    s = task.score(x)
    assert s.shape == (5,) and s.dtype == torch.float32
    for i in range(5):
        ref = np.exp(-0.1 * _one_sided(x[i], task.partial, 5))
        assert float(s[i]) == pytest.approx(ref, rel=1e-3, abs=1e-12)
    # the whole sample, unmasked: a box cut away on the hidden side scores as the whole box
    truth = torch.from_numpy(box_surface(params, 2048, seed=77))
    others = torch.from_numpy(boxes(32, 2048, seed=12))
    assert float(task.score(truth)[0]) > float(task.score(others).max())
    torch.testing.assert_close(task.score(x.numpy()), s)
    # same as one_sided=True explicitly; a symmetric score needs a plane
    torch.testing.assert_close(CompletionTask(partial, None, one_sided=True).score(x), s)
    with pytest.raises(mace.InputError, match="^one_sided: "):
        CompletionTask(partial, one_sided=False)


def test_completion_with_a_plane_is_unchanged():
    clouds = boxes(1, 2048, seed=11)
    partial, plane = random_cut(clouds[0], seed=4)
    x = torch.from_numpy(boxes(4, 2048, seed=5))
    default = CompletionTask(partial, plane)
    assert not default.one_sided and "symmetric" in repr(default) and "plane" not in repr(default)
    sym = CompletionTask(partial, plane, one_sided=False).score(x)
    torch.testing.assert_close(default.score(x), sym, rtol=0, atol=0)
    for i in range(2):
        cut = x[i][plane.keep(x[i])]
        d = torch.cdist(cut.double(), torch.as_tensor(partial).double()).square()
        cd = (
            d.topk(5, dim=0, largest=False).values.mean(0).sum()
            + d.topk(5, dim=1, largest=False).values.mean(1).sum()
        )
        assert float(sym[i]) == pytest.approx(float(torch.exp(-0.1 * cd)), rel=1e-3)
    with pytest.raises(mace.InputError, match="^plane: "):
        CompletionTask(partial, "z > 0")
    with pytest.raises(mace.InputError, match="^k: "):
        CompletionTask(partial, plane, k=0)
    with pytest.raises(mace.InputError, match="^tau: "):
        CompletionTask(partial, None, tau=0.0)
    with pytest.raises(mace.InputError, match="^partial: "):
        CompletionTask(np.zeros((3, 3)), None)
