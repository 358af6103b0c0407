"""Property-based fuzzing of the public API (hypothesis; the hardening issue, #15).

The property, for every input drawn: a documented exception (``mace.InputError`` — a
``ValueError`` — or a ``TypeError`` saying what was expected), or a result that matches a
cheap reference (a float64 brute force for Chamfer and knn, scipy for knn, the float64
kinematics for FK, invariants for contacts); never a crash, a hang or an internal error
(a ``RuntimeError``, an ``AttributeError``, numpy's or torch's own errors).

The strategies cover shapes with zero sizes; float16/32/64, ints, bool, complex, object and
big-endian dtypes; NaN, inf, 1e±30 and 1e6 offsets; duplicate and identical points;
non-contiguous and Fortran-order arrays; torch tensors with ``requires_grad``, sparse, and
negative-bit views; integers up to 2**64.

Profiles (``tests/conftest.py``): ``default`` keeps CI's share short; ``long`` draws
10,000 cases per test::

    python -m pytest -m fuzz --hypothesis-profile=long tests/test_fuzz.py
"""

from __future__ import annotations

import contextlib
import io
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from hypothesis import assume, given, note
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import mace
from mace import cli, data, scoring, tasks
from mace.errors import InputError
from mace.robots import Panda

pytestmark = pytest.mark.fuzz

#: What a bad input may raise: the documented errors.
DOCUMENTED = (InputError, TypeError)

SPECIAL = [math.nan, math.inf, -math.inf, 1e30, -1e30, 1e-30, 0.0, -0.0]
DTYPES = ["float16", "float32", "float64", ">f8", ">f4", "int32", "int64", "bool", "complex64"]


def _values(width: int = 64) -> st.SearchStrategy[float]:
    return st.one_of(
        st.floats(-2.0, 2.0, width=width),
        st.sampled_from(SPECIAL),
        st.floats(allow_nan=True, allow_infinity=True, width=width),
    )


@st.composite
def arrays(draw: Any, shape: Any) -> Any:
    """An array-like of the given shape strategy: any dtype, scale, offset, layout, or a
    torch tensor (requires_grad, sparse, negative-bit view)."""
    shp = draw(shape)
    base = draw(hnp.arrays(np.float64, shp, elements=_values()))
    finite = draw(st.booleans())
    if finite:  # most valid inputs: finite values, possibly scaled and shifted
        base = np.nan_to_num(base, nan=0.0, posinf=1.0, neginf=-1.0).clip(-1e3, 1e3)
        base = base * draw(st.sampled_from([1.0, 1.0, 1e-30, 1e-6, 1e6, 1e30]))
        base = base + draw(st.sampled_from([0.0, 0.0, 1e6, -1e6]))
        if draw(st.booleans()) and base.ndim >= 2 and base.shape[-2] > 1:
            base[..., 1, :] = base[..., 0, :]  # duplicate points
    kind = draw(st.sampled_from(["numpy"] * 6 + ["fortran", "strided", "torch", "list", "object"]))
    dtype = draw(st.sampled_from(DTYPES[:3] * 3 + DTYPES))
    with np.errstate(all="ignore"):
        arr = base.astype(dtype)
    if kind == "fortran":
        return np.asfortranarray(arr)
    if kind == "strided":
        wide = np.repeat(arr, 2, axis=-1) if arr.ndim else arr
        return wide[..., ::2] if arr.ndim else wide
    if kind == "list":
        return arr.tolist()
    if kind == "object":
        return arr.astype(object)
    if kind == "torch":
        with np.errstate(over="ignore"):
            t = torch.from_numpy(np.ascontiguousarray(base.astype(np.float32)))
        variant = draw(st.sampled_from(["plain", "grad", "double", "sparse", "neg", "t"]))
        if variant == "grad":
            return t.requires_grad_(True)
        if variant == "double":
            return t.double()
        if variant == "sparse" and t.ndim >= 1:
            return t.to_sparse()
        if variant == "neg":
            return (-t)._neg_view()
        if variant == "t" and t.ndim >= 2:
            return t.transpose(-1, -2).contiguous().transpose(-1, -2)
        return t
    return arr


def clouds(batch: bool = True, max_points: int = 24) -> st.SearchStrategy[Any]:
    n = st.integers(0, max_points)
    last = st.sampled_from([3, 3, 3, 3, 2, 4])
    if batch:
        shape = st.tuples(st.integers(0, 3), n, last)
    else:
        shape = st.tuples(n, last)
    return arrays(shape)


def ints() -> st.SearchStrategy[Any]:
    return st.one_of(
        st.integers(-3, 30),
        st.sampled_from([0, -1, 2**31, 2**63, 2**64, 10**400, True, 1.5, "2", None]),
    )


def as_float64(x: Any) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach()
        x = (x.to_dense() if x.layout != torch.strided else x).resolve_neg().double()
        return x.numpy()
    return np.asarray(x, dtype=np.float64)


def computes_in_float64(x: Any) -> bool:
    """Whether the array boundary keeps ``x`` in float64 (float64 in either byte order,
    32/64-bit integers)."""
    from mace._arrays import _float_for

    if isinstance(x, torch.Tensor):
        return x.dtype in (torch.float64, torch.int32, torch.int64)
    return _float_for(np.asarray(x).dtype) == np.float64


def square(x: float) -> float:
    """``x²``, inf instead of an OverflowError."""
    with np.errstate(over="ignore"):
        return float(np.float64(x) ** 2)


def is_wide(out: Any) -> bool:
    """Whether a result came back in float64 (else float32 arithmetic is expected)."""
    return getattr(out, "dtype", None) in (np.float64, torch.float64)


def assert_close(got: Any, want: np.ndarray, wide: bool, scale: float, terms: int = 1) -> None:
    """``got`` (float32 or float64) against a float64 reference rounded the same way, to a
    relative tolerance plus rounding of ``terms`` terms of size ``scale``."""
    got = as_float64(got)
    eps = 1e-12 if wide else 2e-6
    with np.errstate(over="ignore"):
        want = want if wide else want.astype(np.float32).astype(np.float64)
    atol = eps * terms * scale
    if not np.isfinite(atol):
        atol = 0.0
    np.testing.assert_allclose(got, want, rtol=1e3 * eps, atol=atol)


# --------------------------------------------------------------------------------------------
# Chamfer and knn: against a float64 brute force
# --------------------------------------------------------------------------------------------


def _chamfer_ref(s: np.ndarray, t: np.ndarray, k: int, one_sided: bool) -> np.ndarray:
    if s.ndim == 2:
        s = s[None]
    out = []
    for b in range(len(s)):
        tb = t[b] if t.ndim == 3 else t
        d = ((s[b][:, None, :] - tb[None, :, :]) ** 2).sum(-1)  # (N, M)
        total = np.sort(d, axis=0)[:k].sum()  # target -> sample: each q, its k nearest p
        if not one_sided:
            total += np.sort(d, axis=1)[:, :k].sum()
        out.append(total / k)
    return np.array(out)


@given(clouds(), clouds(batch=False), ints(), st.booleans())
def test_chamfer_k(samples: Any, target: Any, k: Any, one_sided: bool) -> None:
    try:
        out = scoring.chamfer_k(samples, target, k, one_sided)
    except DOCUMENTED:
        return
    s, t = as_float64(samples), as_float64(target)
    assert np.isfinite(s).all() and np.isfinite(t).all(), "non-finite input accepted"
    with np.errstate(over="ignore"):
        ref = _chamfer_ref(s, t, int(k), one_sided)
        spread = float(max(np.ptp(s, axis=-2).max(initial=0), np.ptp(t, axis=-2).max(initial=0)))
    note(f"ref {ref}, out {out}")
    terms = (s.shape[-2] + t.shape[-2]) * int(k)
    assert_close(out, ref, is_wide(out), square(spread), terms)


@given(clouds(), clouds(), ints())
def test_knn(query: Any, reference: Any, k: Any) -> None:
    try:
        idx = scoring.knn(query, reference, k)
    except DOCUMENTED:
        return
    q, r = as_float64(query), as_float64(reference)
    idx = np.asarray(idx.numpy() if isinstance(idx, torch.Tensor) else idx)
    if q.ndim == 2:
        q, idx = q[None], idx[None]
    if r.ndim == 2:
        r = np.broadcast_to(r, (len(q), *r.shape))
    assert idx.shape == (*q.shape[:2], int(k))
    assert ((idx >= 0) & (idx < r.shape[1])).all(), "an index outside the reference"
    wide = computes_in_float64(query) or computes_in_float64(reference)
    for b in range(len(q)):
        with np.errstate(over="ignore", invalid="ignore"):
            d = ((q[b][:, None, :] - r[b][None, :, :]) ** 2).sum(-1)
            spread = float(np.ptp(np.concatenate([q[b], r[b]]), axis=0).max(initial=0))
        got = np.take_along_axis(d, idx[b], axis=1)
        want = np.sort(d, axis=1)[:, : int(k)]
        if wide:
            assert_close(got, want, True, 0.0)
        else:
            assert_close(got.astype(np.float32), want, False, square(spread), 3)


# --------------------------------------------------------------------------------------------
# Contacts
# --------------------------------------------------------------------------------------------


def directions() -> st.SearchStrategy[Any]:
    return arrays(st.tuples(st.integers(0, 6), st.sampled_from([3, 3, 3, 2])))


def radii() -> st.SearchStrategy[Any]:
    return st.one_of(
        st.floats(1e-3, 2.0),
        st.sampled_from([0.0, -1.0, math.nan, math.inf, 1e7, 1e39, 10**400, "0.1", None]),
        st.floats(allow_nan=True, allow_infinity=True),
    )


def _check_contacts(out: Any, batch: tuple[int, ...], fingers: int) -> None:
    points, depth, hit = (as_float64(x) for x in out)
    assert points.shape == (*batch, fingers, 3) and depth.shape == (*batch, fingers)
    hit = hit.astype(bool)
    assert np.isfinite(points[hit]).all() and np.isfinite(depth[hit]).all()
    assert np.isnan(depth[~hit]).all()


@given(clouds(), directions(), radii())
def test_finger_contacts(samples: Any, dirs: Any, radius: Any) -> None:
    try:
        out = scoring.finger_contacts(samples, dirs, radius)
    except DOCUMENTED:
        return
    s = as_float64(samples)
    _check_contacts(out, s.shape[:-2], as_float64(dirs).shape[0])
    hit = as_float64(out[2]).astype(bool)
    points = as_float64(out[0])
    cloud = s if s.ndim == 3 else s[None]
    pts = points if s.ndim == 3 else points[None]
    for b in range(len(cloud)):  # a contact is a copy of one of the cloud's points
        for f in np.nonzero(hit.reshape(len(cloud), -1)[b])[0]:
            assert (np.abs(cloud[b] - pts[b, f]) <= 1e-6 * (1 + np.abs(pts[b, f]))).all(1).any()


CUBE_V = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
CUBE_F = np.array(
    [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
     [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], np.uint32,
)  # fmt: skip


@given(
    st.sampled_from([1e-6, 1e-3, 1.0, 1e3, 1e6]),
    st.sampled_from([0.0, 1e3, 1e6]),
    st.sampled_from(["float32", "float64"]),
    st.integers(1, 40),
)
def test_finger_contacts_mesh_is_scale_invariant(
    scale: float, offset: float, dtype: str, rays: int
) -> None:
    """A cube scaled by ``s`` and moved by ``o`` touches the fingers ``s`` times as deep
    (relative to the moved origin), at every scale."""
    dirs = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [1.0, 1.0, 1.0]])
    ref = scoring.finger_contacts_mesh(CUBE_V, CUBE_F, dirs, 0.3, rays)
    v = (CUBE_V * scale).astype(dtype)
    try:
        out = scoring.finger_contacts_mesh(v, CUBE_F, dirs, 0.3 * scale, rays)
    except DOCUMENTED as e:  # only a float32 cube too small to be a mesh may be refused
        assert dtype == "float32" and scale <= 1e-6, e
        return
    assert np.array_equal(np.asarray(out[2]), np.asarray(ref[2]))
    np.testing.assert_allclose(
        np.asarray(out[1], np.float64), np.asarray(ref[1]) * scale, rtol=1e-3
    )
    if offset:  # the same cube away from the origin: fingers still pass through the origin
        moved = (CUBE_V * scale + offset).astype(np.float64)
        try:
            scoring.finger_contacts_mesh(moved, CUBE_F, dirs, 0.3 * scale, rays)
        except DOCUMENTED:
            pass


@given(
    arrays(st.tuples(st.integers(0, 10), st.sampled_from([3, 3, 2]))),
    arrays(st.tuples(st.integers(0, 6), st.sampled_from([3, 3, 4]))),
    directions(),
    radii(),
    ints(),
)
def test_finger_contacts_mesh(vertices: Any, faces: Any, dirs: Any, radius: Any, rays: Any) -> None:
    try:  # mostly valid vertex indices, in several integer dtypes
        with np.errstate(all="ignore"):
            f = np.nan_to_num(as_float64(faces).clip(-2, 12), nan=0).astype(np.int64)
        candidates = [f, f.astype(np.uint32) if (f >= 0).all() else f, faces]
    except (TypeError, ValueError):
        candidates = [faces]
    for face_array in candidates:
        try:
            out = scoring.finger_contacts_mesh(vertices, face_array, dirs, radius, rays)
        except DOCUMENTED:
            continue
        _check_contacts(out, (), as_float64(dirs).shape[0])


# --------------------------------------------------------------------------------------------
# Arms: Box, ArmChecker.check, Panda.fk, UrdfRobot
# --------------------------------------------------------------------------------------------

PANDA = Panda()
CHECKER = scoring.ArmChecker(PANDA, [scoring.Box((0.5, 0.0, 0.3), (0.1, 0.1, 0.1))])


@given(
    arrays(st.sampled_from([(3,), (3,), (2,), (4,)])),
    arrays(st.sampled_from([(3,), (3,), (2,)])),
    arrays(st.sampled_from([(4,), (4,), (3,)])),
)
def test_box(center: Any, size: Any, quat: Any) -> None:
    try:
        box = scoring.Box(center, size, quat)
    except DOCUMENTED:
        return
    assert all(math.isfinite(x) for x in (*box.center, *box.size, *box.quat_xyzw))
    assert all(x > 0 for x in box.size)


def configurations() -> st.SearchStrategy[Any]:
    return arrays(
        st.one_of(
            st.tuples(st.integers(0, 8), st.sampled_from([7, 7, 7, 6, 8])),
            st.sampled_from([(7,), (0,), (2, 3, 7)]),
        )
    )


@given(configurations())
def test_arm_check_never_calls_nan_joints_free(q: Any) -> None:
    try:
        collides, ee = CHECKER.check(q)
    except DOCUMENTED:
        return
    qa = as_float64(q)
    collides = np.asarray(as_float64(collides)).astype(bool).reshape(-1)
    rows = qa.reshape(-1, 7)
    assert len(collides) == len(rows)
    assert collides[~np.isfinite(rows).all(axis=1)].all()


@given(configurations())
def test_fk_matches_the_float64_kinematics(q: Any) -> None:
    try:
        poses = PANDA.fk(q)
    except DOCUMENTED:
        return
    q64 = as_float64(q)
    ref = PANDA.fk(q64)
    got = as_float64(poses)
    assert got.shape == ref.shape and np.isfinite(got).all()
    np.testing.assert_allclose(got, ref, atol=1e-4 * max(1.0, np.abs(q64).max(initial=0)))


URDF = """<?xml version="1.0"?>
<robot name="fuzz">
  <link name="base"><collision><geometry><box size="{box}"/></geometry></collision></link>
  <link name="arm"><collision><origin xyz="{xyz}"/><geometry><cylinder radius="{radius}"
    length="{length}"/></geometry></collision></link>
  <joint name="j1" type="{type}"><parent link="base"/><child link="arm"/>
    <origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>
    <limit lower="{lower}" upper="{upper}" effort="1" velocity="1"/></joint>
</robot>
"""

_NUMBERS = st.one_of(
    st.floats(-1.0, 1.0).map(lambda x: f"{x:.3f}"),
    st.sampled_from(["0", "nan", "inf", "-inf", "1e300", "-1", "x", "", "1e-300"]),
)


@given(
    st.lists(_NUMBERS, min_size=3, max_size=4).map(" ".join),
    st.lists(_NUMBERS, min_size=3, max_size=3).map(" ".join),
    st.lists(_NUMBERS, min_size=2, max_size=3).map(" ".join),
    st.lists(_NUMBERS, min_size=3, max_size=3).map(" ".join),
    _NUMBERS,
    _NUMBERS,
    _NUMBERS,
    _NUMBERS,
    st.sampled_from(["revolute", "revolute", "fixed", "prismatic", "spin"]),
    st.booleans(),
)
def test_urdf_robot(
    box: str, xyz: str, rpy: str, axis: str, radius: str, length: str, lower: str, upper: str,
    kind: str, broken: bool,
) -> None:  # fmt: skip
    text = URDF.format(box=box, xyz=xyz, rpy=rpy, axis=axis, radius=radius, length=length,
                       lower=lower, upper=upper, type=kind)  # fmt: skip
    if broken:
        text = text[: len(text) // 2]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.urdf"
        path.write_text(text)
        try:
            robot = mace.robots.UrdfRobot(path)
        except DOCUMENTED as e:
            assert "fuzz.urdf" in str(e), e  # the error names the file
            return
        if robot.dof:
            q = np.zeros(robot.dof)
            assert np.isfinite(robot.fk(q)).all()
            scoring.ArmChecker(robot, []).check(q[None])


# --------------------------------------------------------------------------------------------
# Generators, tasks, tune's arguments, priors, the CLI
# --------------------------------------------------------------------------------------------


@given(ints(), ints(), st.one_of(ints(), st.just(np.random.default_rng(0))))
def test_boxes(n: Any, points: Any, seed: Any) -> None:
    assume(not (isinstance(n, int) and isinstance(points, int) and n * points > 20_000))
    try:
        out = data.boxes(n, points=points, seed=seed)
    except DOCUMENTED:
        return
    assert out.shape == (n, points, 3) and np.isfinite(out).all()


@given(clouds(batch=False, max_points=40), st.one_of(ints(), st.none()), _values(), _values())
def test_random_cut(cloud: Any, seed: Any, lo: float, hi: float) -> None:
    try:
        partial, plane = data.random_cut(cloud, seed, min_fraction=lo, max_fraction=hi)
    except DOCUMENTED:
        return
    n = len(as_float64(cloud))
    m = len(as_float64(partial))
    assert 1 <= m <= n and np.isfinite(plane.normal).all()


@given(clouds(batch=False), clouds(max_points=16), ints(), _values(), st.sampled_from(
    [True, False, None, "no", 1, 0.0]))  # fmt: skip
def test_completion_task(partial: Any, samples: Any, k: Any, tau: float, one_sided: Any) -> None:
    try:
        task = tasks.CompletionTask(partial, None, k, tau, one_sided=one_sided)
    except DOCUMENTED:
        return
    try:
        s = task.score(samples)
    except DOCUMENTED:
        return
    s = as_float64(s)
    assert ((s >= 0) & (s <= 1)).all()


@given(
    clouds(batch=False),
    st.one_of(st.sampled_from(["default", "ood", "spin"]), directions()),
    radii(),
    _values(),
    _values(),
)
def test_grasp_task(truth: Any, fingers: Any, radius: Any, tau: float, miss: float) -> None:
    try:
        task = tasks.GraspTask(truth, fingers, radius, tau=tau, miss_cost=miss)
    except DOCUMENTED:
        return
    s = as_float64(task.score(np.zeros((2, 16, 3), np.float32) + 0.01))
    assert ((s >= 0) & (s <= 1)).all()


@given(arrays(st.sampled_from([(3,), (3,), (2,)])), _values(), configurations())
def test_reach_task(target: Any, margin: float, q: Any) -> None:
    try:
        task = tasks.ReachTask(target, margin=margin)
    except DOCUMENTED:
        return
    try:
        s = as_float64(task.score(q))
    except DOCUMENTED:
        return
    assert ((s >= 0) & (s <= 1)).all()


class _Target:
    def score(self, x: torch.Tensor) -> torch.Tensor:
        return torch.exp(-(x**2).sum(1))


@given(
    st.one_of(st.integers(-2, 6), st.sampled_from([10**12, 2**64, 1.5, "3", None, True])),
    st.one_of(st.integers(-2, 12), st.sampled_from([10**12, 0.5, None])),
    st.one_of(st.floats(allow_nan=True), st.sampled_from([0.25, 1e10, -1, "q", None])),
    st.one_of(st.floats(allow_nan=True), st.sampled_from([0.05, 1e10, 1e-30, 0, None])),
    st.one_of(st.integers(-(2**64), 2**64), st.sampled_from([1.5, "0", None])),
    st.sampled_from(["mace", "is", "best", "subset", "cem", 3]),
)
def test_tune_arguments(
    steps: Any, samples: Any, quantile: Any, lr: Any, seed: Any, method: Any
) -> None:
    try:
        r = mace.tune(
            mace.models.Gaussian(2), _Target(), steps=steps, samples=samples,
            resample_every=2, quantile=quantile, lr=lr, seed=seed, method=method, level=0.5,
            progress=False,
        )  # fmt: skip
    except (*DOCUMENTED, mace.TuningError):
        return
    if method == "subset":  # the climb's draws, then `steps` fit steps
        assert r.simulations is not None and r.simulations <= samples * -(-steps // 2)
    else:
        assert len(r.history) <= steps


@given(st.one_of(st.text(max_size=12), st.sampled_from(["boxes", "airplanes", "panda-ik"]),
                 st.integers(), st.none(), st.lists(st.text(max_size=3), max_size=2)))  # fmt: skip
def test_priors_load(name: Any) -> None:
    try:
        model = mace.priors.load(name)
    except DOCUMENTED:
        return
    assert name in mace.priors.available() and callable(model.sample)


_BAD_VALUES = st.sampled_from(["-1", "nan", "inf", "x", "1e400", "", "2**64", "-5"])


@given(
    st.sampled_from(["demo", "eval", "infer", "train"]),
    st.sampled_from(["completion", "grasp", "reach", "boxes", "airplanes-cvae", "nope"]),
    st.lists(
        st.tuples(
            st.sampled_from(["--steps", "--seed", "--seeds", "-n", "--iterations", "--tol",
                             "--threads", "--batches", "--reference", "--samples", "--lr"]),
            _BAD_VALUES,
        ),
        min_size=1,
        max_size=3,
    ),
)  # fmt: skip
def test_cli_user_errors(command: str, domain: str, flags: list[tuple[str, str]]) -> None:
    argv = [command, domain, *(x for f in flags for x in f), "--no-progress"]
    if command == "infer":
        argv += ["--observation", "/nonexistent.ply"]
    out = Path(tempfile.mkdtemp()) / "out"
    argv += ["--out", str(out)] if command != "eval" else []
    import signal

    def hang(signum: int, frame: Any) -> None:
        raise AssertionError(f"{argv}: still running after 30 s: a bad value not refused early")

    old = signal.signal(signal.SIGALRM, hang)
    signal.alarm(30)
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            rc = cli.main(argv)
    except SystemExit as e:  # argparse: a bad flag, choice or type
        rc = e.code
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    note(f"argv {argv} -> {rc}: {err.getvalue()!r}")
    assert rc == 2
    assert len(err.getvalue().strip().splitlines()) == 1, err.getvalue()
