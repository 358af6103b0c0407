"""Property-based fuzzing of the observation readers (hypothesis; issue 19, part 3).

The property, for every file drawn — random bytes, PLY / PCD / OFF / npy headers with random
counts and types over random bodies, random text clouds, random JSON / YAML trees for
contacts and scenes: :func:`mace.data.read_cloud`, :func:`~mace.data.read_contacts` and
:func:`~mace.data.read_scene` raise an :class:`~mace.errors.ObservationError` naming the
file, or return a valid result (a finite ``(M, 3)`` float32 cloud, a :class:`Contacts`, a
:class:`~mace.tasks.Scene`); never another exception, each within 2 s, and none allocates
more than 64 MiB for these small files (a count trusted before it is checked would).

Profiles (``tests/conftest.py``): ``default`` draws the same 40 cases per test; ``long``
draws 10,000::

    python -m pytest -m fuzz --hypothesis-profile=long tests/test_fuzz_readers.py
"""

from __future__ import annotations

import json
import math
import struct
import tempfile
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, note
from hypothesis import strategies as st

from mace.data import Contacts, read_cloud, read_contacts, read_scene
from mace.errors import ObservationError
from mace.tasks import Scene

pytestmark = pytest.mark.fuzz

SECONDS = 2.0
PEAK_BYTES = 64 << 20

# --- pieces -------------------------------------------------------------------------------------

COUNTS = st.one_of(
    st.integers(0, 12),
    st.sampled_from([-1, -3, 2**31, 2**32 - 1, 2**63, 10**12, 10**30]),
    st.integers(-(2**70), 2**70),
)
NUMBERS = st.one_of(
    st.floats(-10, 10).map(lambda v: f"{v:.6g}"),
    st.integers(-5, 20).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e39", "1e400", "-0", ".5", "1.", "x", "1,5", "0x1"]),
)


def _int_text(draw: Any) -> str:
    return str(draw(COUNTS)) if draw(st.booleans()) else draw(st.sampled_from(["1e3", "", "a"]))


@st.composite
def number_lines(draw: Any, columns: int = 5, lines: int = 12) -> bytes:
    rows = []
    for _ in range(draw(st.integers(0, lines))):
        words = [draw(NUMBERS) for _ in range(draw(st.integers(0, columns)))]
        sep = draw(st.sampled_from([" ", "\t", ",", "  "]))
        rows.append(sep.join(words) + draw(st.sampled_from(["", " # c", "\r"])))
    return "\n".join(rows).encode() + draw(st.sampled_from([b"", b"\n"]))


@st.composite
def bodies(draw: Any) -> bytes:
    return draw(st.one_of(number_lines(), st.binary(max_size=600)))


PLY_TYPES = ["char", "uchar", "short", "ushort", "int", "uint", "float", "double", "int32", "f16"]


@st.composite
def ply_files(draw: Any) -> bytes:
    fmt = draw(st.sampled_from(["ascii", "binary_little_endian", "binary_big_endian", "zip"]))
    head = ["ply", f"format {fmt} 1.0"]
    for name in draw(st.lists(st.sampled_from(["vertex", "face", "edge", "vertex"]), max_size=3)):
        head.append(f"element {name} {_int_text(draw)}")
        for prop in draw(
            st.lists(st.sampled_from(["x", "y", "z", "w", "vertex_indices"]), max_size=5)
        ):
            if draw(st.booleans()) and prop == "vertex_indices":
                count, item = draw(st.sampled_from(PLY_TYPES)), draw(st.sampled_from(PLY_TYPES))
                head.append(f"property list {count} {item} {prop}")
            else:
                head.append(f"property {draw(st.sampled_from(PLY_TYPES))} {prop}")
    if draw(st.booleans()):
        head.append("end_header")
    body = draw(bodies())
    if fmt != "ascii" and draw(st.booleans()):  # well-sized binary rows of random values
        body = draw(st.binary(min_size=0, max_size=400))
    return ("\n".join(head) + "\n").encode() + body


PCD_FIELDS = ["x", "y", "z", "rgb", "normal_x", "intensity"]


@st.composite
def pcd_files(draw: Any) -> bytes:
    fields = draw(st.lists(st.sampled_from(PCD_FIELDS), min_size=0, max_size=5))
    if draw(st.booleans()):
        fields = ["x", "y", "z", *fields[:2]]
    nf = len(fields) + draw(st.sampled_from([0, 0, 0, 1, -1]))
    sizes = [str(draw(st.sampled_from([1, 2, 4, 8, 3, 0]))) for _ in range(max(nf, 0))]
    types = [draw(st.sampled_from(["F", "I", "U", "X"])) for _ in range(max(nf, 0))]
    counts = [str(draw(st.sampled_from([1, 1, 1, 0, 3, 2**31, 10**12]))) for _ in range(max(nf, 0))]
    mode = draw(st.sampled_from(["ascii", "binary", "binary_compressed", "lzo"]))
    lines = [
        "# .PCD v0.7",
        "VERSION 0.7",
        f"FIELDS {' '.join(fields)}",
        f"SIZE {' '.join(sizes)}",
        f"TYPE {' '.join(types)}",
        f"COUNT {' '.join(counts)}",
        f"WIDTH {_int_text(draw)}",
        "HEIGHT 1",
        "VIEWPOINT 0 0 0 1 0 0 0",
        f"POINTS {_int_text(draw)}",
        f"DATA {mode}",
    ]
    drop = draw(st.sets(st.integers(0, len(lines) - 1), max_size=2))
    head = "\n".join(line for i, line in enumerate(lines) if i not in drop) + "\n"
    body = draw(bodies())
    if mode == "binary_compressed" and draw(st.booleans()):
        csize = draw(st.sampled_from([len(body), 0, 2**31, len(body) + 1]))
        usize = draw(st.sampled_from([0, 12, 2**32 - 1, 64 * len(body)]))
        body = struct.pack("<II", csize, usize) + body
    return head.encode() + body


@st.composite
def off_files(draw: Any) -> bytes:
    keyword = draw(st.sampled_from(["OFF", "COFF", "NOFF", "OFF BINARY", "PLY", ""]))
    counts = " ".join(_int_text(draw) for _ in range(draw(st.integers(0, 4))))
    sep = draw(st.sampled_from(["\n", " ", "\n# c\n"]))
    return f"{keyword}{sep}{counts}\n".encode() + draw(bodies())


NPY_DESCRS = ["<f4", "<f8", ">f8", "<i4", "|u1", "|b1", "<c8", "|O", "<U3", "<f2", "V8", "<f16"]


@st.composite
def npy_files(draw: Any) -> bytes:
    descr: Any = draw(st.sampled_from(NPY_DESCRS))
    if draw(st.integers(0, 9)) == 0:
        descr = [("x", "<f8"), ("y", "<f8")]
    shape = tuple(draw(st.lists(COUNTS, max_size=3)))
    head: Any = {"descr": descr, "fortran_order": draw(st.booleans()), "shape": shape}
    if draw(st.integers(0, 9)) == 0:
        head = draw(st.sampled_from(["[1, 2]", "{'descr': '<f8'}", "{{{{", "__import__('os')"]))
    h = (head if isinstance(head, str) else repr(head)).encode()
    h += b" " * ((-(10 + len(h) + 1)) % 64) + b"\n"
    version = draw(st.sampled_from([b"\x01\x00", b"\x02\x00", b"\x03\x00", b"\x07\x00"]))
    hlen = (len(h) + draw(st.sampled_from([0, 0, 5, -1]))) % 2**16
    size = struct.pack("<H" if version[0] == 1 else "<I", hlen)
    n = 1
    for s in shape:
        n *= max(int(s), 0) if abs(s) < 100 else 1
    try:
        item = np.dtype(descr).itemsize if isinstance(descr, str) and descr != "|O" else 8
    except TypeError:
        item = 8
    data = draw(st.sampled_from([n * item, n * item + 3, max(n * item - 1, 0), 0]))
    return b"\x93NUMPY" + version + size + h + bytes(min(data, 4096))


@st.composite
def text_clouds(draw: Any) -> bytes:
    return draw(number_lines(5, 30))


# --- the property -------------------------------------------------------------------------------


@pytest.fixture(scope="module", autouse=True)
def _warm() -> None:
    """Import what the readers import lazily (trimesh's loaders, yaml) before anything is
    timed: an import under tracemalloc takes seconds."""
    import trimesh

    with tempfile.TemporaryDirectory() as tmp:
        mesh = trimesh.creation.box()
        for suffix in (".stl", ".obj", ".ply", ".off"):
            mesh.export(str(Path(tmp) / f"m{suffix}"))
            read_cloud(Path(tmp) / f"m{suffix}", points=8)
        (Path(tmp) / "s.yaml").write_text("target: [0, 0, 1]\n")
        read_scene(Path(tmp) / "s.yaml")


def _check(call: Any, path: Path, traced: bool = True) -> Any:
    """``call(path)``: an ObservationError naming the file, or its result; within the time
    and (``traced``) memory bounds. Documents are not traced: tracemalloc makes PyYAML five
    times slower, and their sizes are bounded by the parser's limits, not by counts."""
    if traced:
        tracemalloc.start()
    t0 = time.perf_counter()
    try:
        out = call(path)
    except ObservationError as e:
        assert str(e).startswith(f"{path}: "), e
        assert e.path == str(path)
        out = None
    finally:
        took = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1] if traced else 0
        tracemalloc.stop()
    assert took < SECONDS, f"took {took:.2f} s"
    assert peak < PEAK_BYTES, f"allocated {peak / 2**20:.0f} MiB"
    return out


def _read(data: bytes, suffix: str) -> np.ndarray | None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"fuzz{suffix}"
        path.write_bytes(data)
        note(repr(data[:400]))
        out = _check(lambda p: read_cloud(p, points=64), path)
    if out is not None:
        assert isinstance(out, np.ndarray) and out.dtype == np.float32
        assert out.ndim == 2 and out.shape[1] == 3 and out.shape[0] >= 1
        assert out.flags.c_contiguous and np.isfinite(out).all()
    return out


SUFFIXES = [".ply", ".pcd", ".off", ".npy", ".xyz", ".csv", ".txt", ".obj", ".stl"]


@given(st.binary(max_size=3000), st.sampled_from(SUFFIXES))
def test_random_bytes(data: bytes, suffix: str) -> None:
    _read(data, suffix)


@given(ply_files())
def test_ply_headers(data: bytes) -> None:
    _read(data, ".ply")


@given(pcd_files())
def test_pcd_headers(data: bytes) -> None:
    _read(data, ".pcd")


@given(off_files())
def test_off_headers(data: bytes) -> None:
    _read(data, ".off")


@given(npy_files())
def test_npy_headers(data: bytes) -> None:
    _read(data, ".npy")


@given(text_clouds(), st.sampled_from([".xyz", ".csv", ".txt"]))
def test_text_clouds(data: bytes, suffix: str) -> None:
    out = _read(data, suffix)
    if out is not None and suffix != ".csv":  # every line that is not blank is a point
        lines = [w for w in data.split(b"\n") if w.split(b"#")[0].strip()]
        assert out.shape[0] == len(lines)


# --- JSON and YAML trees ------------------------------------------------------------------------

LEAVES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.sampled_from([10**399, -(10**399), 0, 1, -1]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e308, -1e308, 1e-308, 0.04, 0.5]),
    st.sampled_from(["default", "ood", "1e-3", "x", ""]),
    st.text(max_size=8),
)
KEYS = st.sampled_from(
    ["fingers", "radius", "contacts", "depths", "name", "target", "base_position", "boxes",
     "center", "size", "quat_xyzw", "other"]
)  # fmt: skip


def trees(keys: Any = KEYS) -> st.SearchStrategy[Any]:
    return st.recursive(
        LEAVES,
        lambda kids: st.one_of(
            st.lists(kids, max_size=6),
            st.dictionaries(keys, kids, max_size=5),
        ),
        max_leaves=30,
    )


@st.composite
def triples(draw: Any) -> list[Any]:
    return [
        draw(st.one_of(LEAVES, st.floats(-1, 1)))
        for _ in range(draw(st.sampled_from([3, 3, 2, 4])))
    ]


@st.composite
def contacts_docs(draw: Any) -> Any:
    doc: dict[str, Any] = {}
    fingers = draw(
        st.one_of(st.sampled_from(["default", "ood"]), st.lists(triples(), max_size=6), trees())
    )
    if draw(st.booleans()):
        doc["fingers"] = fingers
    if draw(st.booleans()):
        doc["radius"] = draw(st.one_of(st.floats(0, 1), LEAVES))
    n = len(fingers) if isinstance(fingers, list) else 5
    key = draw(st.sampled_from(["contacts", "depths", "both"]))
    if key in ("contacts", "both"):
        doc["contacts"] = [draw(st.one_of(st.none(), triples())) for _ in range(n)]
    if key in ("depths", "both"):
        doc["depths"] = [draw(st.one_of(st.none(), st.floats(-1, 1), LEAVES)) for _ in range(n)]
    return draw(st.one_of(st.just(doc), trees()))


@st.composite
def scene_docs(draw: Any) -> Any:
    doc: dict[str, Any] = {"target": draw(triples())}
    if draw(st.booleans()):
        doc["name"] = draw(LEAVES)
    if draw(st.booleans()):
        doc["base_position"] = draw(triples())
    boxes = []
    for _ in range(draw(st.integers(0, 3))):
        box = {
            "center": draw(triples()),
            "size": draw(st.one_of(triples(), st.just([0.1, 0.2, 0.3]))),
        }
        if draw(st.booleans()):
            box["quat_xyzw"] = draw(st.one_of(triples(), st.just([0, 0, 1e308, 1e308])))
        boxes.append(box)
    doc["boxes"] = boxes
    return draw(st.one_of(st.just(doc), trees()))


def _dump(doc: Any, suffix: str, draw_text: str | None) -> str:
    if draw_text is not None:
        return draw_text
    if suffix == ".json":
        return json.dumps(doc, allow_nan=True)
    return yaml.safe_dump(doc)


DOC_TEXTS = st.one_of(
    st.none(),
    st.none(),
    st.sampled_from(
        [
            "[" * 5000,
            "a: &a [1, 2]\nb: *a\n",
            '{"a": 1, "a": 2}',
            "a: 1\na: 2\n",
            "target: !!python/object/apply:os.system [echo]\n",
            "{" * 200 + "}" * 200,
            "depths: [" + "9" * 5000 + "]\n",
        ]
    ),
    st.text(max_size=200),
)


def _read_doc(call: Any, doc: Any, suffix: str, text: str | None) -> Any:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"fuzz{suffix}"
        path.write_text(_dump(doc, suffix, text), encoding="utf-8", errors="surrogatepass")
        note(path.read_text(errors="replace")[:400])
        return _check(call, path, traced=False)


@given(contacts_docs(), st.sampled_from([".json", ".yaml"]), DOC_TEXTS)
def test_contacts_documents(doc: Any, suffix: str, text: str | None) -> None:
    out = _read_doc(read_contacts, doc, suffix, text)
    if out is not None:
        assert isinstance(out, Contacts)
        d = out.directions
        assert d.ndim == 2 and d.shape[1] == 3 and np.isfinite(d).all()
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=1e-12)
        assert math.isfinite(out.radius) and out.radius > 0
        assert out.hit.shape == (d.shape[0],) and out.depth.shape == (d.shape[0],)
        assert np.isfinite(out.depth[out.hit]).all() and np.isnan(out.depth[~out.hit]).all()


@given(scene_docs(), st.sampled_from([".json", ".yaml", ".yml"]), DOC_TEXTS)
def test_scene_documents(doc: Any, suffix: str, text: str | None) -> None:
    out = _read_doc(read_scene, doc, suffix, text)
    if out is not None:
        assert isinstance(out, Scene) and isinstance(out.name, str) and out.name
        assert out.target.shape == (3,) and np.isfinite(out.target).all()
        for box in out.obstacles:
            assert all(math.isfinite(v) for v in (*box.center, *box.size, *box.quat_xyzw))
            assert min(box.size) > 0
            assert abs(math.hypot(*box.quat_xyzw) - 1) < 1e-9
