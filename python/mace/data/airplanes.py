"""Procedural airplanes: the stand-in for ShapeNet's "airplane" class (02691156).

The grasping domain's prior is trained on 2048-point clouds of ShapeNet airplanes, which
cannot ship. This module builds airplanes from parts with trimesh instead — a fuselage
(cylinder) with a rounded nose cone and an upswept tail cone, swept and tapered main wings
with dihedral, horizontal and vertical stabilisers (sometimes a T-tail), and optional
under-wing engine nacelles (one or two pairs) — with random proportions
(:class:`AirplaneParams`, drawn by :func:`random_params`), and samples their surface
uniformly by area.

Convention (meshes and clouds alike):

- axes: fuselage along x with the nose towards +x, wings along y (left wing at +y),
  up is +z; the airplane is mirror-symmetric about the xz plane;
- centred: the area centroid of the surface (the mean of a uniform surface sample, in
  expectation) is at the origin — it lies on the fuselage, close to its axis and the wing
  roots, so fingers moving towards the origin meet the airplane;
- scaled: the farthest vertex is at distance 1 from the origin (the airplane fits the unit
  sphere, touching it).

The seed's training augmentation, a random rotation about z in [−π/4, π/4], is
:func:`random_z_rotation` (or ``airplanes(..., rotate=True)``). Airplane ``i`` of a given
``seed`` is the same whatever ``n`` is: ``airplanes(10, seed=s)[:4]`` equals
``airplanes(4, seed=s)``, and ``airplane_meshes(n, seed)[i]`` is the mesh
``airplanes(n, seed=seed)[i]`` was sampled from.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from mace import _validate
from mace.errors import InputError

if TYPE_CHECKING:  # trimesh is imported where meshes are built (0.6 s off `import mace`)
    import trimesh

__all__ = [
    "AirplaneParams",
    "airplane_mesh",
    "airplane_meshes",
    "airplanes",
    "random_params",
    "random_z_rotation",
    "rotate_z",
    "sample_surface",
]

#: Angle range (radians) of the seed's training augmentation about the z axis.
ROTATION_RANGE: float = math.pi / 4

_SECTIONS = 24  # facets around the fuselage and nacelles


@dataclass(frozen=True)
class AirplaneParams:
    """Proportions of one airplane, in units of the fuselage length (before normalisation).

    Angles are in radians. ``wing_x`` and ``tail_x`` are the x of the leading edge at the
    root, measured from the fuselage's centre (nose tip at x = +0.5, tail end at −0.5);
    ``wing_z`` is the wing root's height in units of the fuselage radius.
    """

    radius: float
    nose: float
    tail: float
    tail_rise: float
    wing_span: float
    wing_chord: float
    wing_taper: float
    wing_sweep: float
    wing_dihedral: float
    wing_thickness: float
    wing_x: float
    wing_z: float
    htail_span: float
    htail_chord: float
    htail_taper: float
    htail_sweep: float
    vtail_height: float
    vtail_chord: float
    vtail_taper: float
    vtail_sweep: float
    t_tail: bool
    engine_pairs: int
    engine_radius: float
    engine_length: float
    engine_span: float

    def as_dict(self) -> dict[str, float | int | bool]:
        """The parameters as a plain dict (e.g. to save alongside a data set)."""
        return asdict(self)


def random_params(rng: np.random.Generator) -> AirplaneParams:
    """Draw the proportions of one airplane (uniform ranges, see the source for bounds)."""
    u = rng.uniform
    wing_span = u(0.35, 0.6)
    pairs = int(rng.choice([0, 1, 2], p=[0.4, 0.45, 0.15]))
    return AirplaneParams(
        radius=u(0.035, 0.07),
        nose=u(0.07, 0.16),
        tail=u(0.15, 0.3),
        tail_rise=u(0.0, 0.7),
        wing_span=wing_span,
        wing_chord=u(0.12, 0.25),
        wing_taper=u(0.2, 0.7),
        wing_sweep=math.radians(u(0.0, 40.0)),
        wing_dihedral=math.radians(u(-3.0, 8.0)),
        wing_thickness=u(0.08, 0.14),
        wing_x=u(-0.05, 0.15),
        wing_z=u(-0.6, 0.6),
        htail_span=wing_span * u(0.25, 0.45),
        htail_chord=u(0.06, 0.13),
        htail_taper=u(0.3, 0.7),
        htail_sweep=math.radians(u(10.0, 40.0)),
        vtail_height=u(0.09, 0.2),
        vtail_chord=u(0.09, 0.2),
        vtail_taper=u(0.3, 0.7),
        vtail_sweep=math.radians(u(25.0, 50.0)),
        t_tail=bool(rng.uniform() < 0.2),
        engine_pairs=pairs,
        engine_radius=u(0.35, 0.6),
        engine_length=u(0.08, 0.15),
        engine_span=u(0.25, 0.45),
    )


def _rings(xs: np.ndarray, radii: np.ndarray, zs: np.ndarray, sections: int) -> np.ndarray:
    """Points on circles in planes x = xs[i] (radius radii[i], centre z = zs[i])."""
    a = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    x = np.repeat(xs, sections)
    y = np.outer(radii, np.cos(a)).ravel()
    z = (np.outer(radii, np.sin(a)) + zs[:, None]).ravel()
    return np.stack([x, y, z], axis=1)


def _hull(points: np.ndarray) -> trimesh.Trimesh:
    import trimesh

    return trimesh.convex.convex_hull(points)


def _surface(
    span: float,
    chord: float,
    taper: float,
    sweep: float,
    dihedral: float,
    thickness: float,
    root: np.ndarray,
    side: float,
    vertical: bool = False,
) -> trimesh.Trimesh:
    """One half lifting surface (a tapered, swept loft of a lens-shaped section).

    ``root`` is the leading edge at the root; the surface extends ``span`` along +y·side
    (or +z when ``vertical``), the leading edge swept back (−x) by ``sweep``.
    """
    # Section: leading edge at 0, thickest at 30 % chord, sharp trailing edge at 1.
    sx = np.array([0.0, 0.1, 0.3, 0.6, 1.0, 0.6, 0.3, 0.1])
    sz = np.array([0.0, 0.35, 0.5, 0.35, 0.0, -0.35, -0.5, -0.35]) * thickness
    tip_chord = chord * taper
    out = []
    for s, c in ((0.0, chord), (span, tip_chord)):
        x = root[0] - s * math.tan(sweep) - sx * c
        if vertical:
            # Span along +z; thickness along y.
            pts = np.stack([x, sz * c, np.full_like(sx, root[2] + s)], axis=1)
        else:
            y = np.full_like(sx, root[1] + side * s)
            z = root[2] + s * math.tan(dihedral) + sz * c
            pts = np.stack([x, y, z], axis=1)
        out.append(pts)
    return _hull(np.concatenate(out))


def airplane_mesh(p: AirplaneParams, normalize: bool = True) -> trimesh.Trimesh:
    """The mesh of one airplane (see the module doc for the convention).

    The parts are separate closed convex pieces that overlap where they join (no boolean
    union), the way many CAD models are built; with ``normalize=False`` the mesh stays in
    units of the fuselage length with the fuselage axis on the x axis.
    """
    r = p.radius
    nose_x, tail_x = 0.5 - p.nose, -0.5 + p.tail
    parts = [
        # Fuselage barrel.
        _hull(_rings(np.array([tail_x, nose_x]), np.array([r, r]), np.zeros(2), _SECTIONS)),
    ]
    # Nose: elliptical profile ending in a small blunt tip.
    s = np.linspace(0.0, 0.97, 7)
    parts.append(
        _hull(_rings(nose_x + s * p.nose, r * np.sqrt(1 - s**2), np.zeros_like(s), _SECTIONS))
    )
    # Tail cone: tapers to a quarter radius and rises by tail_rise · r.
    s = np.linspace(0.0, 1.0, 5)
    parts.append(
        _hull(
            _rings(
                tail_x - s * p.tail,
                r * (1 - 0.75 * s),
                p.tail_rise * r * s**1.5,
                _SECTIONS,
            )
        )
    )
    # Main wings, rooted inside the fuselage.
    wing_root = np.array([p.wing_x, 0.0, p.wing_z * r])
    root_y = 0.6 * r * math.sqrt(max(0.0, 1 - p.wing_z**2))
    for side in (1.0, -1.0):
        parts.append(
            _surface(
                p.wing_span,
                p.wing_chord,
                p.wing_taper,
                p.wing_sweep,
                p.wing_dihedral,
                p.wing_thickness,
                wing_root + np.array([0.0, side * root_y, 0.0]),
                side,
            )
        )
    # Vertical stabiliser on the tail cone, its trailing edge near the tail end.
    v_root = np.array([-0.5 + p.vtail_chord + 0.02, 0.0, 0.5 * r + 0.3 * p.tail_rise * r])
    parts.append(
        _surface(
            p.vtail_height + 0.5 * r,
            p.vtail_chord,
            p.vtail_taper,
            p.vtail_sweep,
            0.0,
            0.1,
            v_root,
            1.0,
            vertical=True,
        )
    )
    # Horizontal stabilisers: on the tail cone, or on top of the fin (T-tail).
    if p.t_tail:
        h = p.vtail_height + 0.5 * r
        h_root = np.array(
            [
                v_root[0] - h * math.tan(p.vtail_sweep),
                0.0,
                v_root[2] + h,
            ]
        )
        h_chord = min(p.htail_chord, p.vtail_chord * p.vtail_taper * 1.2)
    else:
        h_root = np.array([-0.5 + p.htail_chord + 0.03, 0.0, 0.4 * p.tail_rise * r])
        h_chord = p.htail_chord
    for side in (1.0, -1.0):
        parts.append(
            _surface(p.htail_span, h_chord, p.htail_taper, p.htail_sweep, 0.0, 0.1, h_root, side)
        )
    # Engine nacelles under the wings.
    for k in range(p.engine_pairs):
        eta = min(0.85, p.engine_span + 0.3 * k)
        y = root_y + eta * p.wing_span
        er = p.engine_radius * r
        le = wing_root[0] - eta * p.wing_span * math.tan(p.wing_sweep)
        wz = wing_root[2] + eta * p.wing_span * math.tan(p.wing_dihedral)
        x0 = le + 0.4 * p.engine_length
        for side in (1.0, -1.0):
            xs = x0 - np.array([0.0, 0.15, 0.85, 1.0]) * p.engine_length
            radii = er * np.array([0.85, 1.0, 1.0, 0.7])
            ring = _rings(xs, radii, np.full(4, wz - 1.05 * er), _SECTIONS)
            ring[:, 1] += side * y
            # A pylon joining the nacelle to the wing.
            pylon = np.array(
                [
                    [x0 - 0.2 * p.engine_length, side * y - 0.1 * er, wz],
                    [x0 - 0.2 * p.engine_length, side * y + 0.1 * er, wz],
                    [x0 - 0.7 * p.engine_length, side * y - 0.1 * er, wz],
                    [x0 - 0.7 * p.engine_length, side * y + 0.1 * er, wz],
                    [x0 - 0.2 * p.engine_length, side * y - 0.1 * er, wz - er],
                    [x0 - 0.2 * p.engine_length, side * y + 0.1 * er, wz - er],
                    [x0 - 0.7 * p.engine_length, side * y - 0.1 * er, wz - er],
                    [x0 - 0.7 * p.engine_length, side * y + 0.1 * er, wz - er],
                ]
            )
            parts += [_hull(ring), _hull(pylon)]
    import trimesh

    mesh = trimesh.util.concatenate(parts)
    if normalize:
        mesh = _normalized(mesh)
    return mesh


def _normalized(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Area centroid to the origin, farthest vertex to distance 1."""
    areas = mesh.area_faces
    centroid = (mesh.triangles_center * areas[:, None]).sum(axis=0) / areas.sum()
    v = mesh.vertices - centroid
    v /= np.linalg.norm(v, axis=1).max()
    import trimesh

    return trimesh.Trimesh(vertices=v, faces=mesh.faces, process=False)


def _streams(seed: int, i: int) -> tuple[np.random.Generator, np.random.Generator]:
    """(shape, sampling) generators of airplane ``i``: independent of how many are made."""
    seed = _validate.nonneg_int("seed", seed)
    shape, points = np.random.SeedSequence(seed, spawn_key=(i,)).spawn(2)
    return np.random.default_rng(shape), np.random.default_rng(points)


def airplane_meshes(n: int, seed: int = 0) -> list[trimesh.Trimesh]:
    """``n`` normalised airplane meshes (see the module doc), reproducible by ``seed``."""
    n = _validate.nonneg_int("n", n)
    return [airplane_mesh(random_params(_streams(seed, i)[0])) for i in range(n)]


def sample_surface(
    mesh: trimesh.Trimesh, points: int, rng: np.random.Generator | int | None = None
) -> np.ndarray:
    """``points`` points uniformly distributed over the surface of ``mesh`` (by area).

    Faces are drawn with probability proportional to their area, then a point uniformly
    inside each drawn triangle. Returns ``(points, 3)`` float32.
    """
    _, points = _validate.cloud_count(1, points)
    rng = _validate.rng("rng", rng)
    areas = np.asarray(mesh.area_faces, dtype=np.float64)
    cdf = np.cumsum(areas)
    face = np.searchsorted(cdf, rng.uniform(0.0, cdf[-1], points), side="right")
    face = np.minimum(face, len(areas) - 1)
    tri = np.asarray(mesh.triangles)[face]  # (points, 3, 3)
    uv = rng.uniform(size=(points, 2))
    flip = uv.sum(axis=1) > 1
    uv[flip] = 1 - uv[flip]
    out = tri[:, 0] + uv[:, :1] * (tri[:, 1] - tri[:, 0]) + uv[:, 1:] * (tri[:, 2] - tri[:, 0])
    return out.astype(np.float32)


def rotate_z(clouds: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotate each cloud ``(n, N, 3)`` about the z axis by its angle ``(n,)`` (radians)."""
    clouds = np.asarray(clouds)
    angles = np.asarray(angles, dtype=np.float64).reshape(-1)
    if clouds.ndim != 3 or clouds.shape[-1] != 3:
        raise _validate.fail_shape("clouds", "shape (n, N, 3)", clouds.shape)
    if angles.shape[0] != clouds.shape[0]:
        raise InputError(
            f"angles: expected one angle per cloud ({clouds.shape[0]}), got {angles.shape[0]}"
        )
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    x, y = clouds[..., 0], clouds[..., 1]
    out = np.stack([c * x - s * y, s * x + c * y, clouds[..., 2]], axis=-1)
    return out.astype(clouds.dtype, copy=False)


def random_z_rotation(
    clouds: np.ndarray,
    seed: int | np.random.Generator | None = None,
    max_angle: float = ROTATION_RANGE,
) -> np.ndarray:
    """The seed's augmentation: rotate each cloud about z by an angle uniform in
    ``[−max_angle, max_angle]`` (default π/4)."""
    rng = _validate.rng("seed", seed)
    clouds = np.asarray(clouds)
    return rotate_z(clouds, rng.uniform(-max_angle, max_angle, clouds.shape[0]))


def airplanes(n: int, points: int = 2048, seed: int = 0, rotate: bool = False) -> np.ndarray:
    """``n`` procedural airplane clouds of ``points`` points each, ``(n, points, 3)`` float32.

    Each airplane's surface is sampled uniformly by area and normalised as the module doc
    says (centred at the surface's area centroid, inside the unit sphere, fuselage along x,
    wings along y, up z). With ``rotate`` each cloud is also rotated about z by an angle
    uniform in [−π/4, π/4] (the seed's training augmentation), drawn from its own stream
    so the shapes do not change with the flag.
    """
    n, points = _validate.cloud_count(n, points)
    seed = _validate.nonneg_int("seed", seed)
    out = np.empty((n, points, 3), dtype=np.float32)
    for i in range(n):
        shape_rng, point_rng = _streams(seed, i)
        out[i] = sample_surface(airplane_mesh(random_params(shape_rng)), points, point_rng)
    if rotate:
        rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(2**32,)))
        out = rotate_z(out, rng.uniform(-ROTATION_RANGE, ROTATION_RANGE, n))
    return out
