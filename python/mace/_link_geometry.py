"""The collision geometry of a robot's links: URDF primitives as points, degenerate
geometry refused, and the capsules and convex hulls fitted around each link (in Rust,
cached per URDF file)."""

from __future__ import annotations

import math
import os
import struct
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mace import _core, _files, _validate
from mace.errors import InputError

#: Padding added to every fitted capsule and every hull (m): PyBullet's 1 mm collision
#: margin on convex hulls plus 0.1 mm of slack for rounding.
HULL_MARGIN = 0.0011


@dataclass(frozen=True)
class Capsules:
    """Collision capsules in link frames: capsule ``i`` is the set of points within
    ``radius[i]`` of the segment ``a[i]``–``b[i]`` (link ``link[i]``'s coordinates)."""

    link: np.ndarray  # (C,) int64
    a: np.ndarray  # (C, 3) float64
    b: np.ndarray  # (C, 3) float64
    radius: np.ndarray  # (C,) float64


@dataclass(frozen=True)
class Hulls:
    """Convex hulls in link frames: hull ``i`` belongs to link ``link[i]`` and is the convex
    hull of ``vertices[offsets[i]:offsets[i + 1]]`` (link coordinates), grown by ``pad[i]``
    (:data:`HULL_MARGIN`, plus the float32 hull's worst excess — ≈ 0)."""

    link: np.ndarray  # (H,) int64
    offsets: np.ndarray  # (H + 1,) int64
    vertices: np.ndarray  # (V, 3) float64
    pad: np.ndarray  # (H,) float64

    def of(self, i: int) -> np.ndarray:
        """Vertices ``(n, 3)`` of hull ``i``."""
        return self.vertices[self.offsets[i] : self.offsets[i + 1]]


def mesh_vertices(path: str | os.PathLike[str], max_bytes: int) -> np.ndarray:
    """Vertices ``(N, 3)`` float64 of a Wavefront ``.obj`` or an ``.stl`` (binary or ASCII)
    mesh. Faces are not needed: collision shapes are taken as the convex hull of the
    vertices, as PyBullet does. A regular file of at most ``max_bytes``."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".obj", ".stl"):
        raise _validate.fail("path", "an .obj or .stl file", str(path))
    try:
        data = _files.read_regular(path, max_bytes)
    except _files.FileProblem as e:
        raise InputError(f"path: {path}: {e}") from None
    if suffix == ".obj":
        verts = [
            [float(v) for v in line.split()[1:4]]
            for line in data.decode("utf-8", errors="replace").splitlines()
            if line.startswith("v ")
        ]
        out = np.array(verts, dtype=np.float64).reshape(-1, 3)
    else:
        n = struct.unpack_from("<I", data, 80)[0] if len(data) >= 84 else -1
        if len(data) == 84 + 50 * n:  # binary: 80-byte header, count, 50 bytes per facet
            rec = np.frombuffer(data, dtype=np.uint8, offset=84).reshape(n, 50)
            tri = rec[:, 12:48].copy().view("<f4").reshape(n * 3, 3)
            out = tri.astype(np.float64)
        else:
            verts = [
                [float(v) for v in line.split()[1:4]]
                for line in data.decode("utf-8", errors="replace").splitlines()
                if line.strip().startswith("vertex")
            ]
            out = np.array(verts, dtype=np.float64).reshape(-1, 3)
    if out.shape[0] == 0:
        raise InputError(f"path: {path} holds no vertices")
    return out


def _primitive_vertices(geom: ET.Element) -> tuple[str, np.ndarray] | None:
    """Points whose convex hull holds a URDF primitive (box, sphere, cylinder), with the
    primitive's description; ``None`` for none. Raises ``ValueError`` (saying what is wrong)
    for unreadable or non-positive sizes."""

    def sizes(el: ET.Element, attr: str, n: int, default: str) -> tuple[float, ...]:
        text = el.get(attr, default)
        try:
            vals = tuple(float(v) for v in text.split())
        except ValueError:
            raise ValueError(f"{attr}={text!r} is not {n} number(s)") from None
        if len(vals) != n or not all(math.isfinite(v) and v > 0 for v in vals):
            raise ValueError(f"{attr}={text!r}: expected {n} finite number(s) > 0")
        return vals

    box = geom.find("box")
    if box is not None:
        h = np.array(sizes(box, "size", 3, "")) / 2
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        return f"<box size={box.get('size', '')!r}>", corners * h
    sphere = geom.find("sphere")
    if sphere is not None:
        (r,) = sizes(sphere, "radius", 1, "")
        return f"<sphere radius={sphere.get('radius')!r}>", np.vstack(
            [np.eye(3) * r, -np.eye(3) * r]
        )
    cyl = geom.find("cylinder")
    if cyl is not None:
        (r,) = sizes(cyl, "radius", 1, "")
        (length,) = sizes(cyl, "length", 1, "")
        half = length / 2
        n = 32
        rr = r / math.cos(math.pi / n)  # circumscribed polygon: its hull holds the circle
        th = np.arange(n) * 2 * math.pi / n
        ring = np.stack([rr * np.cos(th), rr * np.sin(th)], axis=1)
        what = f"<cylinder radius={cyl.get('radius')!r} length={cyl.get('length')!r}>"
        return what, np.vstack([np.c_[ring, np.full(n, z)] for z in (-half, half)])
    return None


#: Relative thickness (to the largest extent) at or below which collision geometry counts
#: as degenerate — a point, a segment or a flat patch: its convex hull has no volume.
DEGENERATE = 1e-9


def _degenerate(v: np.ndarray) -> str | None:
    """Why the convex hull of the points ``v`` ``(N, 3)`` has no volume (``None`` if it has
    one): non-finite, a single point, collinear or flat (up to :data:`DEGENERATE`)."""
    if v.shape[0] == 0:
        return "has no vertices"
    if not np.all(np.isfinite(v)):
        return "has non-finite coordinates"
    c = v - v.mean(axis=0)
    with np.errstate(all="ignore"):
        _, _, vt = np.linalg.svd(c, full_matrices=False)
        proj = c @ vt.T
    spans = np.pad(np.ptp(proj, axis=0), (0, 3 - proj.shape[1]))
    if not np.all(np.isfinite(spans)):
        return "has coordinates too large to handle"
    if not spans[0] > 0:
        return "is a single point (zero volume)"
    if spans[1] <= DEGENERATE * spans[0]:
        return "is collinear (a segment: zero volume)"
    if spans[2] <= DEGENERATE * spans[0]:
        return "is flat (zero volume)"
    return None


_CAPSULE_CACHE: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}


def _fit_capsules(
    key: str, link_names: tuple[str, ...], robot: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    if key not in _CAPSULE_CACHE:
        links, a_s, b_s, r_s = [], [], [], []
        for i, name in enumerate(link_names):
            v = robot.link_vertices(name)
            if v is None:
                continue
            pieces = robot.capsule_pieces.get(name, 1)
            a, b, r = _core.fit_capsules(
                np.ascontiguousarray(v, dtype=np.float64), pieces, HULL_MARGIN
            )
            links.extend([i] * len(r))
            a_s.append(a)
            b_s.append(b)
            r_s.append(r)
        none = [np.zeros((0, 3))]  # a robot without collision geometry has no capsules
        out = (
            np.array(links, dtype=np.int64),
            np.concatenate(a_s or none).reshape(-1, 3),
            np.concatenate(b_s or none).reshape(-1, 3),
            np.concatenate(r_s or [np.zeros(0)]),
        )
        for arr in out:
            arr.setflags(write=False)
        _CAPSULE_CACHE[key] = out
    return _CAPSULE_CACHE[key]


_HULL_CACHE: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}


def _hulls(
    key: str, link_names: tuple[str, ...], robot: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    if key not in _HULL_CACHE:
        links, parts, pads = [], [], []
        for i, name in enumerate(link_names):
            v = robot.link_vertices(name)
            if v is None:
                continue
            verts, excess = _core.hull_vertices(np.ascontiguousarray(v, dtype=np.float64))
            links.append(i)
            parts.append(verts)
            pads.append(HULL_MARGIN + excess)
        sizes = [len(p) for p in parts]
        out = (
            np.array(links, dtype=np.int64),
            np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
            np.concatenate(parts).reshape(-1, 3) if parts else np.zeros((0, 3)),
            np.array(pads, dtype=np.float64),
        )
        for arr in out:
            arr.setflags(write=False)
        _HULL_CACHE[key] = out
    return _HULL_CACHE[key]


# named by mace.robots, which re-exports them (where they were first defined): pickles
# and digests of them stay the same
for _cls in (Capsules, Hulls):
    _cls.__module__ = "mace.robots"
