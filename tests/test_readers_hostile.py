"""Hostile observation files (issue 19, part 3): every one is a clear ObservationError naming
the file and the field, found quickly and with bounded memory; none blocks, none is read
whole when its header already says it cannot be right, none is read silently wrong.

The files are written into ``tmp_path``; the memory bounds are checked in a subprocess that
may allocate at most 1 GiB more than it holds after its imports (``RLIMIT_AS``).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import struct
import subprocess
import sys
import textwrap
import time
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import trimesh

from mace.data import io as mio
from mace.data import read_cloud, read_contacts, read_scene, write_cloud
from mace.errors import ObservationError

CLOUD_SUFFIXES = [".xyz", ".txt", ".csv", ".pcd", ".npy", ".ply", ".off", ".obj", ".stl"]


@contextmanager
def deadline(seconds: float):
    """Fail (instead of hanging the suite) if the block takes longer than ``seconds``."""

    def expire(signum, frame):
        raise TimeoutError(f"took more than {seconds} s")

    old = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def refused(path, field=None, match=None, seconds=2.0, call=read_cloud, **kw) -> str:
    """``call(path)`` raises an ObservationError starting ``"<path>: <field>: "`` within
    ``seconds``; its message."""
    start = re.escape(f"{path}: {field}: " if field else f"{path}: ")
    t0 = time.perf_counter()
    with deadline(10 * seconds), pytest.raises(ObservationError, match=f"^{start}") as e:
        call(path, **kw)
    took = time.perf_counter() - t0
    assert took < seconds, f"{path}: took {took:.2f} s"
    assert e.value.path == str(path)
    if field is not None:
        assert e.value.field == field
    if match is not None:
        assert re.search(match, str(e.value)), str(e.value)
    return str(e.value)


# --- FIFOs, devices, directories, sizes ---------------------------------------------------------


@pytest.mark.parametrize("suffix", CLOUD_SUFFIXES)
def test_a_fifo_is_refused_unopened(tmp_path, suffix):
    fifo = tmp_path / f"scan{suffix}"
    os.mkfifo(fifo)
    refused(fifo, None, "FIFO")


@pytest.mark.parametrize("name", ["contacts.json", "contacts.yaml"])
def test_a_fifo_as_contacts_or_scene(tmp_path, name):
    fifo = tmp_path / name
    os.mkfifo(fifo)
    refused(fifo, None, "FIFO", call=read_contacts)
    refused(fifo, None, "FIFO", call=read_scene)


@pytest.mark.parametrize("suffix", CLOUD_SUFFIXES)
def test_devices_and_directories_are_refused(tmp_path, suffix):
    zero = tmp_path / f"zero{suffix}"
    zero.symlink_to("/dev/zero")
    refused(zero, None, "character device")
    folder = tmp_path / f"folder{suffix}"
    folder.mkdir()
    refused(folder, None, "directory")


def test_the_size_bound(tmp_path, monkeypatch):
    monkeypatch.setattr(mio, "MAX_CLOUD_BYTES", 1000)
    for suffix in (".xyz", ".pcd", ".npy", ".ply", ".off"):
        path = tmp_path / f"big{suffix}"
        path.write_bytes(b"1 2 3\n" * 200)
        refused(path, None, "at most 1,000 bytes")
    assert mio.MAX_CLOUD_BYTES == 1000  # documented and patchable: read at each call
    monkeypatch.setattr(mio, "MAX_TRIMESH_BYTES", 100)
    obj = tmp_path / "big.obj"
    obj.write_bytes(b"v 0 0 0\n" * 20)
    refused(obj, None, "at most 100 bytes")


# --- counts in headers --------------------------------------------------------------------------


def _pcd(
    fields="x y z", size="4 4 4", type_="F F F", count="1 1 1", width=1, points=1, data="binary"
):
    return (
        f"VERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {type_}\nCOUNT {count}\n"
        f"WIDTH {width}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n"
    ).encode()


def test_pcd_counts_are_bounded_before_allocation(tmp_path):
    path = tmp_path / "scan.pcd"
    big = 10**12
    for data in ("binary", "ascii", "binary_compressed"):
        path.write_bytes(_pcd(width=big, points=big, data=data) + b"\x00" * 12)
        refused(path, "POINTS", "at most 10,000,000 points")
    # a huge COUNT of another field (numpy: "dimension does not fit into a C int")
    path.write_bytes(
        _pcd("x y z n", "4 4 4 4", "F F F F", f"1 1 1 {big}", data="binary") + b"\x00" * 16
    )
    refused(path, "DATA", "bytes of binary data")
    path.write_bytes(
        _pcd("x y z n", "4 4 4 4", "F F F F", f"1 1 1 {big}", data="binary_compressed")
        + struct.pack("<II", 4, 99)
        + b"\x00" * 4
    )
    refused(path, "DATA", "uncompressed bytes")
    # POINTS and WIDTH × HEIGHT disagree; a line twice; numbers that are not integers
    path.write_bytes(_pcd(width=2, points=1) + b"\x00" * 12)
    refused(path, "POINTS", "WIDTH × HEIGHT")
    path.write_bytes(_pcd().replace(b"POINTS 1\n", b"POINTS 1\nPOINTS 1\n") + b"\x00" * 12)
    refused(path, "POINTS", "one such line")
    path.write_bytes(_pcd(width="1e12", points="1e12") + b"\x00" * 12)
    refused(path, "WIDTH", "an integer ≥ 0")
    path.write_bytes(_pcd().replace(b"WIDTH 1\nHEIGHT 1\n", b"") + b"\x00" * 12)
    assert read_cloud(path).shape == (1, 3)  # POINTS alone is enough
    path.write_bytes(_pcd().replace(b"POINTS 1\n", b"").replace(b"WIDTH 1\n", b"") + b"\x00" * 12)
    refused(path, "POINTS", "a POINTS")
    # binary data with more records than POINTS counts is not read silently short
    path.write_bytes(_pcd(width=1, points=1) + b"\x00" * 24)
    refused(path, "DATA", "more points than the header counts")
    # a header without DATA within its bound
    path.write_bytes(b"VERSION 0.7\n" + b"# comment\n" * 200_000)
    refused(path, "DATA")


def test_lzf_claims_are_bounded(tmp_path):
    path = tmp_path / "scan.pcd"
    n = 1_000_000
    head = _pcd(width=n, points=n, data="binary_compressed")
    # 12 MB announced from 5 compressed bytes: more than LZF can expand
    path.write_bytes(head + struct.pack("<II", 5, 12 * n) + b"\x00abcd")
    refused(path, "DATA", "bytes from 5 of LZF")
    # a corrupt stream
    path.write_bytes(
        head[:-1].replace(b"1000000", b"2")
        + b"\n"
        + struct.pack("<II", 3, 24)
        + bytes([2 << 5, 9, 0])
    )
    refused(path, "DATA", "corrupt data")


def test_lzf_decoder_is_the_rust_one_and_matches_the_reference(monkeypatch):
    from mace import _core

    rng = np.random.default_rng(0)
    for _ in range(50):
        raw = bytes(rng.integers(0, 4, rng.integers(1, 3000)).astype(np.uint8))
        stream = _lzf_compress(raw)
        assert mio._lzf_decompress_py(stream, len(raw)) == raw
        assert mio._lzf_decompress(stream, len(raw)) == raw
        assert bytes(_core.lzf_decompress(stream, len(raw))) == raw
        with pytest.raises(ValueError):
            _core.lzf_decompress(stream, len(raw) - 1)  # more than announced
        cut = stream[: rng.integers(0, len(stream))]
        try:
            got = bytes(_core.lzf_decompress(cut, len(raw)))
        except ValueError:
            continue
        assert raw.startswith(got)

    def slow(*args):
        raise AssertionError("the pure-Python decoder was used")

    monkeypatch.setattr(mio, "_lzf_decompress_py", slow)
    assert mio._lzf_decompress(_lzf_compress(b"abcabcabc"), 9) == b"abcabcabc"


def _lzf_compress(raw: bytes) -> bytes:
    """A small greedy LZF compressor (references of the previous 8 KiB), for the tests."""
    out = bytearray()
    lit = bytearray()
    i, n = 0, len(raw)

    def flush():
        for j in range(0, len(lit), 32):
            chunk = lit[j : j + 32]
            out.append(len(chunk) - 1)
            out.extend(chunk)
        lit.clear()

    while i < n:
        best, off = 0, 0
        for back in (1, 2, 3, 4, 7, 8, 13, 64, 1000):
            if back > i:
                break
            k = 0
            while i + k < n and k < 264 and raw[i + k] == raw[i + k - back]:
                k += 1
            if k > best:
                best, off = k, back
        if best >= 3:
            flush()
            length, o = best - 2, off - 1
            if length < 7:
                out += bytes([(length << 5) | (o >> 8), o & 0xFF])
            else:
                out += bytes([(7 << 5) | (o >> 8), length - 7, o & 0xFF])
            i += best
        else:
            lit.append(raw[i])
            i += 1
    flush()
    return bytes(out)


def _ply(body: bytes, header: str, fmt: str = "ascii") -> bytes:
    return f"ply\nformat {fmt} 1.0\n{header}end_header\n".encode() + body


VERTEX = "element vertex {}\nproperty float x\nproperty float y\nproperty float z\n"
FACE = "element face {}\nproperty list uchar int vertex_indices\n"


def test_ply_counts_are_enforced(tmp_path):
    path = tmp_path / "scan.ply"
    lines = b"".join(f"{i} 0 0\n".encode() for i in range(500))
    for count in (600, 499):  # more rows announced than there are; fewer
        path.write_bytes(_ply(lines, VERTEX.format(count)))
        refused(path, "element vertex" if count == 600 else "line 507")
    path.write_bytes(_ply(lines, VERTEX.format(-1)))
    refused(path, "element vertex", "count ≥ 0")
    path.write_bytes(_ply(lines, VERTEX.format(10**12)))
    refused(path, "element vertex", "at most 10,000,000 vertices")
    path.write_bytes(_ply(lines, VERTEX.format(500)))
    np.testing.assert_array_equal(read_cloud(path)[:, 0], np.arange(500))
    # a row with a missing or an extra number
    path.write_bytes(_ply(b"0 0 0\n1 1\n2 2 2\n", VERTEX.format(3)))
    refused(path, "line 9")
    # binary: the byte size must match the counts
    rows = np.arange(30, dtype="<f4").tobytes()
    path.write_bytes(_ply(rows, VERTEX.format(10), "binary_little_endian"))
    assert read_cloud(path).shape == (10, 3)
    path.write_bytes(_ply(rows, VERTEX.format(11), "binary_little_endian"))
    refused(path, "element vertex", "too few")
    path.write_bytes(_ply(rows, VERTEX.format(9), "binary_little_endian"))
    refused(path, "element vertex", "more bytes")
    path.write_bytes(_ply(rows, VERTEX.format(10**9), "binary_little_endian"))
    refused(path, "element vertex", "at most")
    big_endian = np.arange(30, dtype=">f4").tobytes()
    path.write_bytes(_ply(big_endian, VERTEX.format(10), "binary_big_endian"))
    np.testing.assert_array_equal(read_cloud(path).ravel(), np.arange(30))


def test_ply_face_indices_are_checked(tmp_path):
    path = tmp_path / "mesh.ply"
    verts = b"0 0 0\n1 0 0\n0 1 0\n"
    path.write_bytes(_ply(verts + b"3 0 1 3\n", VERTEX.format(3) + FACE.format(1)))
    refused(path, "element face", "vertex indices in 0 .. 2")
    path.write_bytes(_ply(verts + b"3 0 1 -1\n", VERTEX.format(3) + FACE.format(1)))
    refused(path, "element face", "vertex indices in 0 .. 2")
    path.write_bytes(_ply(verts + b"3 0 1 2.5\n", VERTEX.format(3) + FACE.format(1)))
    refused(path, "line 13", "integer vertex indices")
    path.write_bytes(_ply(verts + b"4 0 1 2\n", VERTEX.format(3) + FACE.format(1)))
    refused(path, "line 13")
    path.write_bytes(_ply(verts + b"2 0 1\n", VERTEX.format(3) + FACE.format(1)))
    refused(path, "element face", "at least 3")
    path.write_bytes(_ply(verts + b"3 0 1 2\n", VERTEX.format(3) + FACE.format(1)))
    pts = read_cloud(path, points=100)
    assert (
        pts.shape == (100, 3) and (pts[:, 2] == 0).all() and (pts[:, :2].sum(1) <= 1 + 1e-6).all()
    )
    # binary faces: uniform, mixed sizes, out of range, cut short
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype="<f4").tobytes()
    quad = bytes([4]) + np.array([0, 1, 2, 3], "<i4").tobytes()
    tri = bytes([3]) + np.array([0, 1, 2], "<i4").tobytes()
    fmt = "binary_little_endian"
    for faces, count in ((quad, 1), (tri + quad + tri, 3)):
        path.write_bytes(_ply(v + faces, VERTEX.format(4) + FACE.format(count), fmt))
        pts = read_cloud(path, points=200)
        assert (
            (pts[:, 2] == 0).all()
            and (pts[:, :2] >= -1e-6).all()
            and (pts[:, :2] <= 1 + 1e-6).all()
        )
    bad = bytes([3]) + np.array([0, 1, 4], "<i4").tobytes()
    for faces in (bad, tri + quad + bad):
        path.write_bytes(
            _ply(v + faces, VERTEX.format(4) + FACE.format(1 if faces is bad else 3), fmt)
        )
        refused(path, "element face", "vertex indices in 0 .. 3")
    path.write_bytes(_ply(v + tri + quad, VERTEX.format(4) + FACE.format(3), fmt))
    refused(path, "element face", "the file ends")
    path.write_bytes(_ply(v + bytes([200]) + b"\x00" * 8, VERTEX.format(4) + FACE.format(1), fmt))
    refused(path, "element face[0].vertex_indices", "a list within the file")


def test_ply_faces_with_other_lists_and_properties(tmp_path):
    path = tmp_path / "mesh.ply"
    head = (
        VERTEX.format(4)
        + "property uchar red\nelement face 2\nproperty list uchar int vertex_indices\n"
        + "property list uchar float texcoord\nproperty uchar flags\n"
    )
    body = b"0 0 0 9\n1 0 0 9\n1 1 0 9\n0 1 0 9\n3 0 1 2 6 0 0 1 0 1 1 7\n4 0 1 2 3 0 7\n"
    path.write_bytes(_ply(body, head))
    pts = read_cloud(path, points=300)
    assert (pts[:, 2] == 0).all() and (pts[:, :2] >= -1e-6).all() and (pts[:, :2] <= 1 + 1e-6).all()
    path.write_bytes(_ply(body.replace(b"3 0 1 2 6", b"3 0 1 2 7"), head))
    refused(path, "line 17")  # a list longer than its line
    # binary, the same mesh: each row walked (the lists differ in length)
    v = b"".join(
        np.array(r, "<f4").tobytes() + b"\x09" for r in [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
    )
    f1 = (
        b"\x03"
        + np.array([0, 1, 2], "<i4").tobytes()
        + b"\x02"
        + np.zeros(2, "<f4").tobytes()
        + b"\x07"
    )
    f2 = b"\x04" + np.array([0, 1, 2, 3], "<i4").tobytes() + b"\x00" + b"\x07"
    path.write_bytes(_ply(v + f1 + f2, head, "binary_little_endian"))
    got = read_cloud(path, points=300)
    assert (got[:, 2] == 0).all() and (got[:, :2] <= 1 + 1e-6).all()
    path.write_bytes(_ply(v + f1 + f2[:-3], head, "binary_little_endian"))
    refused(path, "element face[1].vertex_indices", "a list within the file")


def test_ply_headers(tmp_path):
    path = tmp_path / "scan.ply"
    path.write_bytes(b"ply\nformat ascii 1.0\n" + VERTEX.format(1).encode() + b"0 0 0\n")
    refused(path, "header", "end_header")
    path.write_bytes(_ply(b"0 0\n", "element vertex 1\nproperty float x\nproperty float y\n"))
    refused(path, "element vertex", "a property z")
    path.write_bytes(_ply(b"0 0 0\n", VERTEX.format(1) + "property float x\n"))
    refused(path, "element vertex", "one property x")
    path.write_bytes(_ply(b"0 0 0\n", VERTEX.format(1) + "property complex w\n"))
    refused(path, "line 7", "property")
    path.write_bytes(_ply(b"0 0 0\n", VERTEX.format(1)).replace(b"ascii", b"zip"))
    refused(path, "format")
    path.write_bytes(_ply(b"0 0 0\n", VERTEX.format(1) + "element face 1\nproperty int n\n"))
    refused(path, "element face", "vertex_indices")


def test_off_counts_are_enforced(tmp_path):
    path = tmp_path / "mesh.off"
    verts = "0 0 0\n1 0 0\n0 1 0\n"
    path.write_text(f"OFF\n-3 0 0\n{verts}")
    refused(path, "counts", "integers ≥ 0")
    path.write_text(f"OFF\n3 0 0\n{verts}")
    assert read_cloud(path).shape == (3, 3)
    path.write_text(f"OFF\n4 0 0\n{verts}")
    refused(path, "vertices", "4 rows")
    path.write_text(f"OFF\n2 0 0\n{verts}")
    refused(path, "line 5", "the end of the file")
    path.write_text(f"OFF\n{10**9} 0 0\n{verts}")
    refused(path, "counts", "at most 10,000,000 vertices")
    path.write_text(f"OFF\n3 1 0\n{verts}3 0 1 5\n")
    refused(path, "faces", "vertex indices in 0 .. 2")
    path.write_text(f"OFF\n3 1 0\n{verts}4 0 1 2\n")
    refused(path, "line 6", "a face")
    path.write_text(f"# a comment\nCOFF 3 1 0\n{verts}3 0 1 2 255 0 0\n")
    assert read_cloud(path, points=10).shape == (10, 3)
    path.write_text(f"PLY\n3 1 0\n{verts}")
    refused(path, "header", "OFF")


def test_npy_headers_are_checked_against_the_size(tmp_path):
    path = tmp_path / "scan.npy"
    np.savez(tmp_path / "two.npz", a=np.zeros((3, 3)), b=np.zeros(2))
    path.write_bytes((tmp_path / "two.npz").read_bytes())
    refused(path, None, "zip archive")
    np.save(path, np.zeros((4, 3)))
    data = path.read_bytes()
    path.write_bytes(data[:-8])
    refused(path, "array", "bytes of data")
    path.write_bytes(data + b"\x00" * 24)  # more data than the header's shape
    refused(path, "array", "bytes of data")
    path.write_bytes(_npy("<f8", (10**13, 3), b"\x00" * 96))
    refused(path, "array", "at most 10,000,000 points")
    path.write_bytes(_npy("|O", (4, 3), b"\x00" * 96))
    refused(path, "array", "real-valued")
    path.write_bytes(_npy([("a", "<f8")], (4, 3), b"\x00" * 96))
    refused(path, "array", "real-valued")
    path.write_bytes(_npy("<c16", (4, 3), b"\x00" * 192))
    refused(path, "array", "real-valued")
    path.write_bytes(_npy("<f8", (4, 3), b"\x00" * 96).replace(b"'<f8'", b"os.sy"))
    refused(path, "header")
    path.write_bytes(_npy("<f8", (4, 3), b"\x00" * 96).replace(b"(4, 3)", b"(4,-3)"))
    refused(path, "header")
    path.write_bytes(_npy("<f8", (4, 3), b"\x00" * 96))
    assert read_cloud(path).shape == (4, 3)
    path.write_bytes(b"\x93NUMPY\x01\x00" + struct.pack("<H", 60000) + b"{")
    refused(path, "header")


def _npy(descr, shape, body: bytes) -> bytes:
    """A .npy file (format 1.0) with the header given, whatever the data."""
    h = repr({"descr": descr, "fortran_order": False, "shape": shape}).encode()
    h += b" " * ((-(10 + len(h) + 1)) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(h)) + h + body


# --- JSON and YAML ------------------------------------------------------------------------------


def _depths(value: str) -> str:
    return '{"depths": [' + value + ", null, null, null, null]}"


@pytest.mark.parametrize(
    ("text", "field", "match"),
    [
        ('{"depths": ' + "[" * 100_000 + "]" * 100_000 + "}", None, "levels of nesting"),
        (_depths("1" * 5000), None, "at most 400 digits"),
        (_depths("1" * 399), "depths[0]", "a finite number"),  # beyond float's range
        (_depths("1e400"), "depths[0]", "a finite number"),
        ('{"radius": 0.04, "radius": 0.05, "depths": [1, null, null, null, null]}', None, "twice"),
    ],
)
def test_hostile_json_contacts(tmp_path, text, field, match):
    path = tmp_path / "contacts.json"
    path.write_text(text)
    refused(path, field, match, call=read_contacts)


BOMB = "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
    f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi", strict=True)
)


@pytest.mark.parametrize(
    ("text", "field", "match"),
    [
        (BOMB + "name: *i\ntarget: [0, 0, 1]\n", None, "without aliases"),
        ("name: " + "[" * 100_000 + "\n", None, "levels of nesting"),
        ("target: [0, 0, " + "9" * 5000 + "]\n", None, "at most 400 digits"),
        ("target: [0, 0, " + "9" * 399 + "]\n", "target", "3 finite numbers"),
        ("target: [0, 0, 1]\ntarget: [0, 0, 2]\n", None, "twice"),
        (
            "base: &b {center: [0, 0, 0]}\ntarget: [0, 0, 1]\nboxes: [{<<: *b, size: [1, 1, 1]}]\n",
            None,
            "alias",
        ),
        (
            "target: [0, 0, 1]\nboxes:\n"
            "  - {center: [0, 0, 0], size: [1, 1, 1], size: [2, 2, 2]}\n",
            None,
            "twice",
        ),
        ("target: !!python/object/apply:os.system [echo hi]\n", None, "YAML"),
    ],
)
def test_hostile_yaml_scenes(tmp_path, text, field, match):
    path = tmp_path / "scene.yaml"
    path.write_text(text)
    refused(path, field, match, call=read_scene)


def test_json_scene_duplicate_keys(tmp_path):
    path = tmp_path / "scene.json"
    path.write_text('{"target": [0, 0, 1], "target": [0, 0, 2]}')
    refused(path, None, "the key 'target' twice", call=read_scene)


def test_huge_quaternion_is_normalised_not_zeroed(tmp_path):
    path = tmp_path / "scene.json"
    doc = {
        "target": [0, 0, 1],
        "boxes": [{"center": [0, 0, 0], "size": [1, 1, 1], "quat_xyzw": [0, 0, 1e308, 1e308]}],
    }
    path.write_text(json.dumps(doc))
    q = read_scene(path).obstacles[0].quat_xyzw
    np.testing.assert_allclose(q, [0, 0, math.sqrt(0.5), math.sqrt(0.5)], rtol=1e-15)


# --- silent wrong reads -------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_huge_finger_directions_are_normalised(tmp_path, suffix):
    path = tmp_path / f"contacts{suffix}"
    path.write_text(
        json.dumps({"fingers": [[1e308, 1e308, 1e308], [1e-300, 0, 0]], "depths": [0.1, None]})
    )
    c = read_contacts(path)
    np.testing.assert_allclose(c.directions, [[1 / math.sqrt(3)] * 3, [1, 0, 0]], rtol=1e-15)
    assert np.isfinite(c.contacts[0]).all()


def test_ordinary_finger_directions_are_unchanged_to_the_bit():
    from mace.tasks.grasp import finger_layout

    d = np.random.default_rng(0).normal(size=(100, 3))
    np.testing.assert_array_equal(finger_layout(d), d / np.linalg.norm(d, axis=1)[:, None])


# --- size and time: text clouds, MAX_POINTS, max_points -----------------------------------------


def test_text_clouds_read_vectorised_match_loadtxt(tmp_path):
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(200_000, 3)).astype(np.float32)
    path = write_cloud(tmp_path / "scan.xyz", pts)
    t0 = time.perf_counter()
    got = read_cloud(path)
    assert time.perf_counter() - t0 < 2.0
    np.testing.assert_array_equal(got, pts)
    # ragged extra columns, commas, comments, blank lines, CRLF, a header: all in one file
    text = "x,y,z\r\n1,2,3,4\r\n\r\n# comment\r\n5 6 7  # more\r\n8\t9\t10\t11\t12\r\n"
    csv = tmp_path / "scan.csv"
    csv.write_bytes(text.encode())
    np.testing.assert_array_equal(read_cloud(csv), [[1, 2, 3], [5, 6, 7], [8, 9, 10]])
    # lines spanning the parser's blocks (4 MiB) read as whole lines
    long = tmp_path / "long.xyz"
    line = b"1.25 2.5 3.75 " + b"0 " * 1000 + b"\n"
    long.write_bytes(line * (2 * mio._BLOCK // len(line) + 3))
    got = read_cloud(long)
    assert got.shape == (2 * mio._BLOCK // len(line) + 3, 3) and (got == [1.25, 2.5, 3.75]).all()
    huge = tmp_path / "huge.xyz"
    huge.write_bytes(b"1 2 3 " * (mio._BLOCK // 5))
    refused(huge, "line 1", "a line of at most")


@pytest.mark.parametrize(
    "bad", [b"1 2 x", b"1.5.3 2 3", b"1 2 3\x00", b"0x10 1 2", b"1-2 3 4", b"\xc3\xa9 1 2"]
)
def test_text_clouds_refuse_words_that_are_not_numbers(tmp_path, bad):
    path = tmp_path / "scan.xyz"
    path.write_bytes(b"1 2 3\n" * 10 + bad + b"\n" + b"4 5 6\n")
    refused(path, "line 11", "3 numbers x y z first")


def test_max_points_bound_and_subsampling(tmp_path, monkeypatch):
    pts = np.arange(3000, dtype=np.float32).reshape(1000, 3)
    for suffix in (".xyz", ".npy", ".pcd", ".ply"):
        path = write_cloud(tmp_path / f"scan{suffix}", pts)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            sub = read_cloud(path, max_points=100, seed=3)
        assert sub.shape == (100, 3)
        assert (np.diff(sub[:, 0]) > 0).all()  # in file order, no repeats
        assert np.isin(sub[:, 0], pts[:, 0]).all()
        np.testing.assert_array_equal(read_cloud(path, max_points=100, seed=3), sub)
        assert not np.array_equal(read_cloud(path, max_points=100, seed=4), sub)
        np.testing.assert_array_equal(read_cloud(path, max_points=5000), pts)
        monkeypatch.setattr(mio, "LARGE_CLOUD", 999)
        with pytest.warns(mio.LargeCloudWarning, match="1,000 points"):
            read_cloud(path)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            read_cloud(path, max_points=999)
        monkeypatch.setattr(mio, "LARGE_CLOUD", 1000)
        monkeypatch.setattr(mio, "MAX_POINTS", 999)
        refused(path, None, "at most 999")
        monkeypatch.setattr(mio, "MAX_POINTS", 10_000_000)
    with pytest.raises(mio.InputError, match="^max_points: "):
        read_cloud(path, max_points=0)


# --- nothing is imported, evaluated or unpickled by a name in a file -----------------------------


def test_obj_material_libraries_are_not_opened(tmp_path):
    (tmp_path / "fifo.mtl").parent.mkdir(exist_ok=True)
    os.mkfifo(tmp_path / "fifo.mtl")
    obj = tmp_path / "mesh.obj"
    obj.write_text("mtllib fifo.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl m\nf 1 2 3\n")
    with deadline(10):
        assert read_cloud(obj, points=10).shape == (10, 3)


def test_no_pickle_eval_or_import_by_a_name_in_a_file():
    for module in (mio, files_module()):
        source = Path(module.__file__).read_text()
        for pattern in (
            r"\bimport pickle",
            r"\bpickle\.",
            r"(?<![\w.])eval\(",
            r"\bexec\(",
            r"__import__",
            r"import_module",
            r"allow_pickle=True",
            r"yaml\.load\(",
            r"unsafe_load|FullLoader|UnsafeLoader",
        ):
            assert not re.search(pattern, source), (module.__name__, pattern)
    assert "allow_pickle=False" in Path(mio.__file__).read_text()


def files_module():
    from mace import _files

    return _files


# --- memory: the named big cases allocate little -------------------------------------------------

MEMORY_CASES = r"""
import resource, struct, sys, time
from pathlib import Path
from mace.data import read_cloud
from mace.errors import ObservationError

tmp = Path(sys.argv[1])
vm = next(int(x.split()[1]) for x in open("/proc/self/status") if x.startswith("VmSize:"))
limit = vm * 1024 + (1 << 30)  # 1 GiB more than the imports took
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def pcd(n, data, fields="x y z", size="4 4 4", type_="F F F", count="1 1 1"):
    head = f"VERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {type_}\nCOUNT {count}\n"
    return (head + f"WIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA {data}\n").encode()


def ply(fmt, elements):
    return f"ply\nformat {fmt} 1.0\n{elements}end_header\n".encode()


XYZ = "property {0} x\nproperty {0} y\nproperty {0} z\n"
npy_head = "{'descr': '<f8', 'fortran_order': False, 'shape': (9000000, 3), }"
binary = "binary_little_endian"
cases = {
    "zero.xyz": None,
    "zero.npy": None,
    "zero.pcd": None,
    "zero.ply": None,
    "points.pcd": pcd(10**12, "binary") + bytes(12),
    "lzf.pcd": pcd(9_000_000, "binary_compressed")
    + struct.pack("<II", 2**20, 108_000_000)
    + bytes(2**20),
    "ascii.pcd": pcd(9_000_000, "ascii") + b"1 2 3\n" * 1000,
    "count.pcd": pcd(1, "binary", "x y z w", "4 4 4 4", "F F F F", "1 1 1 4000000000")
    + bytes(16),
    "shape.npy": b"\x93NUMPY\x01\x00" + struct.pack("<H", 118)
    + npy_head.ljust(117).encode() + b"\n" + bytes(64),
    "vertex.ply": ply(binary, "element vertex 9000000\n" + XYZ.format("double")) + bytes(48),
    "face.ply": ply(
        binary,
        "element vertex 3\n" + XYZ.format("float")
        + "element face 4000000\nproperty list uint int vertex_indices\n",
    )
    + bytes(36) + struct.pack("<I", 4_000_000_000) + bytes(64),
    "off.off": b"OFF\n9000000 4000000 0\n" + b"0 0 0\n" * 1000,
    "lines.ply": ply("ascii", "element vertex 9000000\n" + XYZ.format("float"))
    + b"1 2 3\n" * 1000,
}
for name, data in cases.items():
    path = tmp / name
    if data is None:
        path.symlink_to("/dev/zero")
    else:
        path.write_bytes(data)
    t0 = time.perf_counter()
    try:
        read_cloud(path)
        print(name, "READ", flush=True)
    except ObservationError as e:
        took = round(time.perf_counter() - t0, 3)
        print(name, "ok", took, str(e)[:300].replace("\n", " "), flush=True)
    except BaseException as e:
        print(name, "RAISED", type(e).__name__, str(e)[:200], flush=True)
"""


def test_the_named_big_cases_allocate_little(tmp_path):
    script = tmp_path / "cases.py"
    script.write_text(textwrap.dedent(MEMORY_CASES))
    work = tmp_path / "files"
    work.mkdir()
    out = subprocess.run(
        [sys.executable, str(script), str(work)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 13, out.stdout + out.stderr[-3000:]
    for line in lines:
        name, status, *rest = line.split(" ", 3)
        assert status == "ok", line
        assert float(rest[0]) < 2.0, line


def test_trimesh_is_given_bytes_not_paths(tmp_path, monkeypatch):
    mesh = trimesh.creation.box()
    path = tmp_path / "box.stl"
    mesh.export(str(path))
    seen = []
    real = trimesh.load

    def spy(obj, *a, **k):
        seen.append(obj)
        return real(obj, *a, **k)

    monkeypatch.setattr(trimesh, "load", spy)
    read_cloud(path, points=10)
    assert seen and not isinstance(seen[0], (str, Path))
