"""Robot arms: kinematic trees read from URDF files, with batched forward kinematics in Rust.

:class:`Panda` is the Franka Emika Panda of ``pybullet_data`` (``franka_panda/panda.urdf``),
the arm of the paper's inverse-kinematics domain. Any arm in a URDF with fixed, revolute,
continuous (over a finite range), prismatic and mimic joints can be loaded with
:class:`UrdfRobot`: ``base_link`` and ``ee_link`` choose the arm, the moving joints on the
path between them are the configuration, links off the path stay attached with their joints
held. Its self-collision matrix is computed automatically, MoveIt-style, by
:func:`mace.collision_matrix.collision_matrix` (or read from an SRDF by
:func:`~mace.collision_matrix.read_srdf`) and given back with ``disabled_collisions=``.
``docs/robots.md`` tells how to bring your own arm.

How it is built: the URDF is parsed here, in Python (``xml.etree``), into flat arrays —
parent index, joint origin ``xyz``/``rpy``, axis and type per link, in topological order
(the order PyBullet numbers links in: URDF joint order) — and handed once to the Rust core
(``mace._core.KinematicChain``). Forward kinematics runs there: float64 throughout, batched,
multi-threaded, with the GIL released. Joints can be *held* at a constant value (the Panda's
fingers are held open at 0.04 m); the remaining moving joints are the configuration.

Collision geometry: PyBullet collides the convex hull of each link's collision mesh, grown
by a 1 mm margin. Every link with collision meshes gets that hull (:attr:`UrdfRobot.hulls`:
the hull's vertices, computed in Rust, grown by :data:`HULL_MARGIN`) and one or more
capsules around it (:attr:`UrdfRobot.capsules`: the smallest-volume capsule containing every
hull vertex, grown by :data:`HULL_MARGIN`). The capsules are the checker's fast broad phase,
the hulls its exact narrow phase (:class:`mace.scoring.ArmChecker`, ``geometry="hull"``);
both are conservative with respect to PyBullet's contacts. Both are computed in well under
a second and cached per process.
"""

from __future__ import annotations

import hashlib
import math
import os
import struct
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mace import _validate
from mace._arrays import Origin, float_array
from mace._link_geometry import (
    HULL_MARGIN,
    Capsules,
    Hulls,
    _degenerate,
    _fit_capsules,
    _hulls,
    _primitive_vertices,
    mesh_vertices,
)
from mace._rebuilt import Arm, Rebuilt, _rebuild  # noqa: F401 (pickles made before name them here)
from mace.collision_matrix import CollisionMatrix, collision_matrix, read_srdf
from mace.errors import InputError
from mace.urdf import MAX_URDF_BYTES, _floats, _origin, _rpy_matrix
from mace.urdf import read_urdf as _read_urdf

__all__ = [
    "BASE_POSITION",
    "HULL_MARGIN",
    "MAX_URDF_BYTES",
    "Capsules",
    "CollisionMatrix",
    "Hulls",
    "Panda",
    "UrdfRobot",
    "collision_matrix",
    "load_mesh_vertices",
    "read_srdf",
]

#: Where the paper's scenes (:mod:`mace.tasks.scenes`), the reach task, the numerical solver
#: and the shipped ``panda-ik`` prior place the Panda's base (``panda_link0``) by default.
BASE_POSITION: tuple[float, float, float] = (-0.6, 0.0, 0.0)

#: Link poses :meth:`UrdfRobot.ee_pose` computes per call of the chain's batched FK.
_POSE_CHUNK = 1 << 16

#: The largest collision mesh file a URDF may name (bytes).
MAX_MESH_BYTES = 1 << 28


def load_mesh_vertices(path: str | os.PathLike[str]) -> np.ndarray:
    """Vertices ``(N, 3)`` float64 of a Wavefront ``.obj`` or an ``.stl`` (binary or ASCII)
    mesh of at most :data:`MAX_MESH_BYTES` (read at each call). Faces are not needed:
    collision shapes are taken as the convex hull of the vertices, as PyBullet does."""
    return mesh_vertices(path, MAX_MESH_BYTES)


class UrdfRobot(Arm):
    """A robot arm read from a URDF file.

    The arm runs from ``base_link`` (default: the URDF's root link) to ``ee_link``; links
    above ``base_link`` (or beside it) are dropped. The configuration ``q`` is the moving
    joints on the path from ``base_link`` to ``ee_link``, in URDF order (plus the joint a
    mimic joint on that path follows, if it lies off the path). Links hanging off the path
    (fingers, sensors, tools) stay attached: their own moving joints are held, at
    ``held[name]`` if given, else at 0 clamped into the joint's limits. Joints:

    - ``revolute`` and ``prismatic``: their ``<limit lower upper>`` (±inf without a
      ``<limit>``: such an arm cannot be sampled);
    - ``continuous``: sampled and checked over ``[-continuous_range, continuous_range]``
      (default ``[-π, π]``, the whole circle);
    - ``fixed``: folded into the parent's body;
    - ``<mimic joint="j" multiplier="m" offset="o"/>``: value ``m · q_j + o`` (followed
      through chains of mimics; the mimic joint's own limits are not checked). A mimic
      joint listed in ``held`` is held instead;
    - ``floating`` and ``planar``: refused.

    Args:
        urdf: path of the URDF file.
        base_position: world position of ``base_link`` (no rotation).
        held: joint name → value for moving joints held in place (not part of ``q``).
        ee_link: name of the link whose origin is the end effector. Default: the one leaf
            link that moves (the last link if nothing moves); an arm with several leaves
            behind moving joints (fingers, a tool and a camera frame) needs it.
        adjacent_exclusions: extra link-name pairs never tested for self-collision.
        capsule_pieces: link name → number of capsules to cover it with (default 1); the
            hull is cut into that many slabs across its axis, one capsule per slab.
        base_link: the arm's root link (default the URDF's root).
        disabled_collisions: link pairs never tested for self-collision: a
            :class:`~mace.collision_matrix.CollisionMatrix` (from
            :func:`~mace.collision_matrix.collision_matrix` or
            :func:`~mace.collision_matrix.read_srdf`), its ``to_dict()``, pairs
            ``(link_a, link_b)`` / triples ``(link_a, link_b, reason)``, or an SRDF path.
            Default: none beyond the adjacent ones (every other pair is tested).
        continuous_range: half-width (rad, finite, > 0) of the range of continuous joints.

    Attributes:
        link_names: every link, in PyBullet's order (base first, then URDF joint order).
        joint_names: the joints of the configuration vector ``q``, in order.
        lower, upper: joint limits ``(dof,)`` float64 (radians or metres).
        base_link, ee_link: the arm's root and end-effector links.
        held_values: every moving joint below ``base_link`` that is not in ``q`` and does
            not follow it → the value it is held at.
        mimic: mimic joint → ``(joint, multiplier, offset)`` as the file states it.
        continuous_joints: the joints of ``q`` that are continuous.
        disabled_collisions: the :class:`~mace.collision_matrix.CollisionMatrix` given
            (``None``: none).

    Raises:
        InputError: an unreadable or malformed URDF (``"urdf: <path>: ..."``, naming the
            element), an unknown link or joint name, a branching arm without ``ee_link``.
    """

    # set by mace.urdf.read_urdf, which reads the file
    link_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    base_link: str
    ee_link: str
    held_values: dict[str, float]
    mimic: dict[str, tuple[str, float, float]]
    continuous_joints: tuple[str, ...]
    disabled_collisions: CollisionMatrix | None
    _chain: Any
    _held: dict[str, float]
    _root_link: str
    _parents: np.ndarray
    _group: np.ndarray
    _links_xml: dict[str, ET.Element]
    _ee_index: int
    _extra_exclusions: tuple[tuple[str, str], ...]

    def __init__(
        self,
        urdf: str | os.PathLike[str],
        base_position: Sequence[float] = (0.0, 0.0, 0.0),
        held: dict[str, float] | None = None,
        ee_link: str | None = None,
        adjacent_exclusions: Sequence[tuple[str, str]] = (),
        capsule_pieces: dict[str, int] | None = None,
        base_link: str | None = None,
        disabled_collisions: Any = None,
        continuous_range: float = math.pi,
    ) -> None:
        self.urdf_path = Path(urdf)
        if capsule_pieces is not None and not isinstance(capsule_pieces, dict):
            raise _validate.fail("capsule_pieces", "a dict of link name → pieces", capsule_pieces)
        self.capsule_pieces: dict[str, int] = {
            str(k): _validate.bounded_int(f"capsule_pieces[{k!r}]", x, 1, 64, "at most 64")
            for k, x in (capsule_pieces or {}).items()
        }
        base = _validate.vector("base_position", base_position)
        self.base_position: tuple[float, float, float] = (
            float(base[0]),
            float(base[1]),
            float(base[2]),
        )
        if held is not None and not isinstance(held, dict):
            raise _validate.fail("held", "a dict of joint name → value", held)
        held = {str(k): _validate.finite_real(f"held[{k!r}]", x) for k, x in (held or {}).items()}
        self.continuous_range = _validate.positive_real("continuous_range", continuous_range)
        if not math.isfinite(self.continuous_range):
            raise _validate.fail("continuous_range", "a finite number > 0", continuous_range)
        _read_urdf(
            self,
            base,
            held,
            ee_link,
            base_link,
            adjacent_exclusions,
            disabled_collisions,
        )

    # ---------------------------------------------------------------- kinematics

    @property
    def dof(self) -> int:
        """Length of a configuration vector."""
        return len(self.joint_names)

    @property
    def num_links(self) -> int:
        return len(self.link_names)

    def link_index(self, name: str) -> int:
        """Index of link ``name`` in :attr:`link_names` (and in :meth:`fk`'s output)."""
        try:
            return self.link_names.index(name)
        except ValueError:
            raise _validate.fail("link", "the name of a link", name) from None

    def _configs(self, q: Any) -> tuple[np.ndarray, Origin, bool, np.dtype]:
        arr, origin = float_array(q, "q")
        dtype = arr.dtype
        single = arr.ndim == 1
        if single:
            arr = arr[None]
        if arr.ndim != 2 or arr.shape[1] != self.dof:
            raise _validate.fail_shape("q", f"shape (B, {self.dof}) or ({self.dof},)", np.shape(q))
        return np.ascontiguousarray(arr, dtype=np.float64), origin, single, dtype

    def fk(self, q: Any) -> Any:
        """World poses of every link: ``(B, L, 4, 4)`` homogeneous matrices for ``q``
        ``(B, dof)`` (``(L, 4, 4)`` for a single ``(dof,)`` configuration), in the order
        of :attr:`link_names`. float64, or the float dtype of ``q``; torch in, torch out.

        Raises:
            InputError: wrong shape, non-numeric or non-finite joint values.
        """
        arr, origin, single, dtype = self._configs(q)
        out = self._chain.fk(arr).astype(dtype, copy=False)
        return origin.back(out[0] if single else out)

    def link_positions(self, q: Any, link: str | int) -> Any:
        """World position ``(B, 3)`` of one link's origin (faster than :meth:`fk`)."""
        i = link if isinstance(link, int) else self.link_index(link)
        if not 0 <= i < self.num_links:
            raise _validate.fail("link", f"a link name or an index in [0, {self.num_links})", i)
        arr, origin, single, dtype = self._configs(q)
        out = self._chain.link_positions(arr, i).astype(dtype, copy=False)
        return origin.back(out[0] if single else out)

    def ee(self, q: Any) -> Any:
        """End-effector positions ``(B, 3)`` (the origin of :attr:`ee_link`)."""
        return self.link_positions(q, self._ee_index)

    def ee_pose(self, q: Any) -> Any:
        """World poses of the end effector (:attr:`ee_link`): ``(B, 4, 4)`` float64
        homogeneous matrices for ``q`` ``(B, dof)`` (``(4, 4)`` for one ``(dof,)``
        configuration); torch in, torch out (float64).

        Raises:
            InputError: wrong shape, non-numeric or non-finite joint values.
        """
        arr, origin, single, _ = self._configs(q)
        out = np.empty((arr.shape[0], 4, 4), dtype=np.float64)
        step = max(1, _POSE_CHUNK // self.num_links)  # bounds fk's (B, L, 4, 4) output
        for s in range(0, arr.shape[0], step):
            out[s : s + step] = self._chain.fk(arr[s : s + step])[:, self._ee_index]
        return origin.back(out[0] if single else out)

    def describe(self) -> dict[str, Any]:
        """What the robot is, as a JSON-able dict (for a prior's file): ``urdf`` (the file's
        name), ``urdf_sha256`` (of its bytes), ``digest`` (:meth:`content_digest`),
        ``base_link``, ``ee_link``, ``base_position``, ``dof``, ``joint_names``, ``lower``,
        ``upper`` (``None`` for an unbounded limit), ``continuous`` (the continuous joints
        of ``q``), ``continuous_range``, ``held`` (:attr:`held_values`), ``mimic`` (joint →
        ``{"joint", "multiplier", "offset"}``) and ``disabled_collisions`` (the matrix's
        :meth:`~mace.collision_matrix.CollisionMatrix.to_dict`, or ``None``).

        Raises:
            InputError: the URDF file can no longer be read.
        """

        def finite(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        try:
            urdf_sha = hashlib.sha256(self.urdf_path.read_bytes()).hexdigest()
        except OSError as e:
            raise InputError(
                f"urdf: {self.urdf_path}: cannot be read ({e.strerror or e})"
            ) from None
        matrix = self.disabled_collisions
        return {
            "urdf": self.urdf_path.name,
            "urdf_sha256": urdf_sha,
            "digest": self.content_digest(),
            "base_link": self.base_link,
            "ee_link": self.ee_link,
            "base_position": list(self.base_position),
            "dof": self.dof,
            "joint_names": list(self.joint_names),
            "lower": [finite(x) for x in self.lower],
            "upper": [finite(x) for x in self.upper],
            "continuous": list(self.continuous_joints),
            "continuous_range": self.continuous_range,
            "held": dict(self.held_values),
            "mimic": {
                k: {"joint": j, "multiplier": m, "offset": o} for k, (j, m, o) in self.mimic.items()
            },
            "disabled_collisions": None if matrix is None else matrix.to_dict(),
        }

    def within_limits(self, q: Any) -> Any:
        """``(B,)`` bool (``()`` for one ``(dof,)`` configuration): every joint value within
        ``[lower, upper]`` (inclusive)."""
        arr, origin, single, _ = self._configs(q)
        if not np.all(np.isfinite(arr)):
            raise InputError("q: expected finite joint values, got NaN or inf")
        out = np.all((arr >= self.lower) & (arr <= self.upper), axis=1)
        return origin.back(np.asarray(out[0]) if single else out)

    def random_configurations(self, n: int, seed: int | None = None) -> np.ndarray:
        """``(n, dof)`` float64 configurations uniform within the joint limits."""
        if not np.all(np.isfinite(self.lower) & np.isfinite(self.upper)):
            raise InputError("robot: uniform sampling needs finite joint limits")
        rng = np.random.default_rng(seed)
        return rng.uniform(self.lower, self.upper, size=(int(n), self.dof))

    # ---------------------------------------------------------------- collision geometry

    def link_vertices(self, link: str) -> np.ndarray | None:
        """Collision vertices ``(N, 3)`` of one link in its frame (``None`` if it has
        none): every ``<collision>`` mesh (scaled, placed by its ``<origin>``) or primitive."""
        el = self._links_xml.get(link)
        if el is None:
            raise _validate.fail("link", "the name of a link", link)
        return self._collision_vertices(link, el, meshes=True)

    def _mesh_path(self, filename: str) -> Path:
        """Where a ``<mesh filename>`` is: an absolute path as it is, a relative one beside
        the URDF file; ``package://NAME/rest`` at ``NAME/rest`` beside the URDF file, or
        else at ``rest`` in the nearest folder above the URDF file that is named ``NAME``
        (a ROS package's layout: ``NAME/urdf/arm.urdf`` and ``NAME/meshes/...``)."""
        if not filename.startswith("package://"):
            fn = Path(filename)
            return fn if fn.is_absolute() else self.urdf_path.parent / fn
        fn = Path(filename[len("package://") :])
        first = self.urdf_path.parent / fn
        if first.exists() or not fn.parts:
            return first
        name, rest = fn.parts[0], Path(*fn.parts[1:])
        for folder in self.urdf_path.resolve().parents:
            if folder.name == name and (folder / rest).exists():
                return folder / rest
        return first

    def _collision_vertices(self, link: str, el: ET.Element, meshes: bool) -> np.ndarray | None:
        """:meth:`link_vertices` of link ``link`` (element ``el``); without ``meshes``, only
        its primitives are read (and checked): the cheap check made at construction."""
        parts = []

        def refuse(what: str, why: str) -> InputError:
            return InputError(
                f"urdf: {self.urdf_path}: link {link!r}: collision {what} {why}; expected "
                "finite geometry with a non-zero volume"
            )

        for col in el.findall("collision"):
            geom = col.find("geometry")
            if geom is None:
                continue
            try:
                xyz, rpy = _origin(col.find("origin"))
            except ValueError as e:
                raise refuse("<origin>", f"is unreadable ({e})") from None
            mesh = geom.find("mesh")
            if mesh is not None and not meshes:
                continue
            if mesh is not None:
                fn = mesh.get("filename", "")
                what = f"mesh {fn!r}"
                path = self._mesh_path(fn)
                try:
                    scale = np.array(_floats(mesh.get("scale"), (1.0, 1.0, 1.0)))
                    v = load_mesh_vertices(path) * scale
                except InputError as e:
                    raise refuse(what, f"cannot be read ({e})") from None
                except (OSError, ValueError, struct.error) as e:
                    raise refuse(what, f"cannot be read ({type(e).__name__}: {e})") from None
            else:
                try:
                    prim = _primitive_vertices(geom)
                except ValueError as e:
                    raise refuse("geometry", f"has bad sizes ({e})") from None
                if prim is None:
                    continue
                what, v = prim
            # degenerate geometry is refused here, before any convex hull is taken of it
            why = _degenerate(v)
            if why is not None:
                raise refuse(what, why)
            parts.append(v @ _rpy_matrix(rpy).T + np.array(xyz))
        return np.vstack(parts) if parts else None

    @property
    def capsules(self) -> Capsules:
        """Fitted capsules of every link with collision geometry (cached per URDF file):
        one per link, or ``capsule_pieces[link]`` whose union holds the link's hull."""
        key = f"{self.urdf_path.resolve()}|{sorted(self.capsule_pieces.items())}"
        link, a, b, r = _fit_capsules(key, self.link_names, self)
        return Capsules(link=link, a=a, b=b, radius=r)

    @property
    def hulls(self) -> Hulls:
        """Convex hulls of every link with collision geometry (cached per URDF file): the
        vertices of the hull of :meth:`link_vertices`, the shape PyBullet collides."""
        link, offsets, verts, pad = _hulls(str(self.urdf_path.resolve()), self.link_names, self)
        return Hulls(link=link, offsets=offsets, vertices=verts, pad=pad)

    @property
    def adjacent_pairs(self) -> list[tuple[str, str]]:
        """Pairs of links with collision geometry that are *adjacent*, never tested for
        self-collision: links rigidly attached to each other (fixed or held joints between
        them: for the Panda, link7, hand and fingers are one body) and links in adjacent
        rigid bodies (one moving joint between them)."""
        with_geom = sorted(set(self.capsules.link.tolist()))
        group = self._group
        parent_group = {
            int(group[i]): int(group[self._parents[i]])
            for i in range(1, self.num_links)
            if group[i] != group[self._parents[i]]
        }
        out = []
        for x, i in enumerate(with_geom):
            for j in with_geom[x + 1 :]:
                gi, gj = int(group[i]), int(group[j])
                if gi == gj or parent_group.get(gi) == gj or parent_group.get(gj) == gi:
                    out.append((self.link_names[i], self.link_names[j]))
        return out

    @property
    def self_collision_pairs(self) -> list[tuple[str, str]]:
        """Link pairs tested for self-collision.

        All pairs of links with collision geometry, except the :attr:`adjacent_pairs`, the
        robot's ``adjacent_exclusions`` (pairs whose capsules overlap over much of the
        joint range although the real meshes cannot meet) and the pairs of its
        ``disabled_collisions`` (e.g. an automatic
        :func:`~mace.collision_matrix.collision_matrix` or an SRDF's).
        """
        only = getattr(self, "_only_pairs", None)
        if only is not None:  # collision_matrix's probe: one pair at a time
            return list(only)
        with_geom = sorted(set(self.capsules.link.tolist()))
        excluded = {frozenset(p) for p in self._extra_exclusions}
        excluded |= {frozenset(p) for p in self.adjacent_pairs}
        if self.disabled_collisions is not None:
            excluded |= self.disabled_collisions.pairs
        out = []
        for x, i in enumerate(with_geom):
            for j in with_geom[x + 1 :]:
                pair = (self.link_names[i], self.link_names[j])
                if frozenset(pair) not in excluded:
                    out.append(pair)
        return out

    def content_digest(self) -> str:
        """A SHA-256 (hex) of what the robot is: the bytes of its URDF file and of every
        collision mesh it names, its base position, held joints, end-effector link,
        extra self-collision exclusions and capsule pieces (and its base link, continuous
        range and disabled collisions when they are not the defaults). The same in every
        process that builds the same robot (campaign checkpoints record it); computed once
        per robot.

        Raises:
            InputError: the URDF file can no longer be read.
        """
        cached = getattr(self, "_content_digest", None)
        if cached is not None:
            return cached
        h = hashlib.sha256()

        def put(label: str, data: bytes) -> None:
            h.update(f"{label}:{len(data)}:".encode())
            h.update(data)

        try:
            put("urdf", self.urdf_path.read_bytes())
        except OSError as e:
            raise InputError(
                f"urdf: {self.urdf_path}: cannot be read ({e.strerror or e})"
            ) from None
        for name in sorted(self._links_xml):
            for col in self._links_xml[name].findall("collision"):
                mesh = col.find("geometry/mesh")
                if mesh is None:
                    continue
                fn = mesh.get("filename", "")
                path = self._mesh_path(fn)
                if fn.startswith("package://"):
                    fn = fn[len("package://") :]
                try:
                    put(f"mesh {name} {fn}", path.read_bytes())
                except OSError:
                    put(f"mesh {name} {fn}", b"<unreadable>")
        held = self.held_values  # every held joint, named or held by default
        put("class", f"{type(self).__module__}.{type(self).__qualname__}".encode())
        put("base", repr(tuple(float(x) for x in self.base_position)).encode())
        put("held", repr(sorted(held.items())).encode())
        put("ee", self.ee_link.encode())
        put("exclusions", repr(sorted(tuple(p) for p in self._extra_exclusions)).encode())
        put("pieces", repr(sorted(self.capsule_pieces.items())).encode())
        # entries added with base_link, continuous_range and disabled_collisions: only when
        # they differ from the defaults, so that the digests of earlier robots stay the same
        if self.base_link != self._root_link:
            put("base_link", self.base_link.encode())
        if self.continuous_joints and self.continuous_range != math.pi:
            put("continuous_range", repr(self.continuous_range).encode())
        if self.disabled_collisions is not None:
            pairs = sorted(tuple(sorted(p)) for p in self.disabled_collisions.pairs)
            put("disabled", repr(pairs).encode())
        self._content_digest: str = h.hexdigest()
        return self._content_digest

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(urdf={str(self.urdf_path)!r}, dof={self.dof}, "
            f"base_position={self.base_position})"
        )


def panda_urdf() -> Path:
    """Path of ``franka_panda/panda.urdf`` in ``pybullet_data``."""
    try:
        import pybullet_data
    except ImportError as e:  # pragma: no cover - pybullet is a dependency
        raise ImportError("mace.robots.Panda needs pybullet (pip install pybullet)") from e
    return Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"


class Panda(UrdfRobot):
    """The Franka Emika Panda of ``pybullet_data``: 7 revolute joints, fingers held open.

    Links (``link_names``, PyBullet's numbering shifted by one: index 0 is the base):
    ``panda_link0`` … ``panda_link7``, ``panda_link8``, ``panda_hand``,
    ``panda_leftfinger``, ``panda_rightfinger``, ``panda_grasptarget``. The end effector is
    ``panda_grasptarget`` (10.5 cm beyond the hand flange, between the fingertips).

    Self-collision: every pair of links is tested except links rigidly attached to each
    other (link7, link8, the hand and the fingers are one body) and links of adjacent bodies
    — no further Panda-specific exclusions (39 link pairs; :attr:`self_collision_pairs`).
    The capsules alone are conservative but loose: on uniform random configurations
    PyBullet's convex hulls self-collide in about 17% of them, the capsules in about 36%
    (never fewer), most of the surplus being the wrist (link5 against link7 / the hand) at
    small joint-6 angles; the checker's default ``geometry="hull"`` confirms each capsule
    contact on the hulls (:attr:`hulls`), as PyBullet does. Link7 (a squat flange, badly
    served by one capsule) is covered by two capsules by default.
    ``capsule_pieces={"panda_link5": 2, ...}`` chooses the number per link (replacing the
    default; tighter, slower to fit and check).

    Args:
        base_position: world position of ``panda_link0`` (no rotation).
        finger_opening: the value both finger joints are held at (0 … 0.04 m; 0.04 = open).
        capsule_pieces: link name → number of capsules covering it (default: one each).
    """

    def __init__(
        self,
        base_position: Sequence[float] = (0.0, 0.0, 0.0),
        finger_opening: float = 0.04,
        capsule_pieces: dict[str, int] | None = None,
    ) -> None:
        finger_opening = _validate.real_in("finger_opening", finger_opening, 0.0, 0.04)
        super().__init__(
            panda_urdf(),
            base_position=base_position,
            held={"panda_finger_joint1": finger_opening, "panda_finger_joint2": finger_opening},
            ee_link="panda_grasptarget",
            adjacent_exclusions=_PANDA_EXCLUSIONS,
            capsule_pieces=capsule_pieces if capsule_pieces is not None else _PANDA_PIECES,
        )
        self.finger_opening = float(finger_opening)

    def __repr__(self) -> str:
        return f"Panda(base_position={self.base_position})"


#: Non-adjacent Panda link pairs not tested for self-collision (see :class:`Panda`).
_PANDA_EXCLUSIONS: tuple[tuple[str, str], ...] = ()

#: Capsules per Panda link (see :class:`Panda`): one each by default.
_PANDA_PIECES: dict[str, int] = {"panda_link7": 2}
