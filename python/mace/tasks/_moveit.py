"""MoveIt planning scenes (``moveit_msgs/PlanningScene`` YAML, as MotionBenchMaker's
``scene*.yaml``) read as a :class:`~mace.tasks.Scene`: :func:`read_moveit`. Re-exported by
:mod:`mace.tasks.scenes`, whose :func:`~mace.tasks.scenes.read` tells such a file from mace's
own format.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mace import _validate
from mace.collision import Box
from mace.errors import InputError, ObservationError
from mace.robots import Panda, UrdfRobot
from mace.tasks._scene_base import (
    _MISSING,
    _MOVEIT_KEYS,
    _MOVEIT_OBJECT_KEYS,
    _OPERATIONS,
    _PRIMITIVE_TYPES,
    MAX_NAME,
    MAX_OBSTACLES,
    Scene,
    _Doc,
    _load,
)


def read_moveit(
    source: str | os.PathLike[str] | Mapping[str, Any],
    *,
    robot: UrdfRobot | None = None,
    target: Sequence[float] | np.ndarray | None = None,
    orientation: Sequence[float] | np.ndarray | None = None,
    name: str | None = None,
) -> Scene:
    """A :class:`Scene` from a MoveIt planning scene (``moveit_msgs/PlanningScene`` as YAML,
    e.g. MotionBenchMaker's ``scene*.yaml``): a file, or the mapping parsed from one.

    Read: ``world.collision_objects[*]`` with ``primitives`` of type box (dimensions
    ``[x, y, z]``, full edges), cylinder (``[height, radius]``: SolidPrimitive's
    CYLINDER_HEIGHT = 0, CYLINDER_RADIUS = 1; axis along the local z) and sphere
    (``[radius]``), types as names or SolidPrimitive numbers; each placed by its
    ``primitive_poses`` entry, composed with the object's own ``pose`` when it has one
    (MoveIt: then the primitive poses are relative to it). Poses are
    ``{position, orientation}`` with ``[x, y, z]`` / ``[x, y, z, w]`` lists or ``{x:, y:, ...}``
    mappings. An object's ``header.frame_id`` must be the world (``""``, ``world``, ``/world``,
    the robot's root link, or a ``fixed_frame_transforms`` frame whose transform is the
    identity); objects with operation ``remove`` / ``move`` are refused, ``add`` and
    ``append`` are read. The robot is placed by ``robot_state.multi_dof_joint_state``'s
    ``virtual_joint`` translation (its rotation must be the identity); the rest of
    ``robot_state`` and the ``allowed_collision_matrix`` are not used (mace's checker has
    its own self-collision set). ``floor`` is False: a MoveIt scene has no floor but its
    objects.

    Args:
        source: a ``.yaml`` / ``.yml`` / ``.json`` file, or an already parsed mapping.
        robot: the arm (default: the Panda at the origin, MotionBenchMaker's).
        target, orientation: the hand's target (a MoveIt scene has none). Default: the
            hand's position at the scene's ``robot_state.joint_state`` (joints it does not
            list at 0, clipped to the limits), no orientation; pass the pose of a request's
            goal here, or use ``dataclasses.replace(scene, target=..., orientation=...)``.
        name: the scene's name (default: its ``name`` field, else the file's stem).

    Raises:
        ObservationError: a malformed scene, naming the file (``<mapping>`` for a mapping)
            and the field; meshes, planes, octomaps and other primitive types (cone) are
            refused naming the object's id.
    """
    if isinstance(source, Mapping):
        d = _Doc("<moveit scene>", True, None)
        doc = source
        stem = "moveit"
    else:
        path = Path(source)
        doc, is_yaml = _load(path)
        d = _Doc(str(path), is_yaml, path.parent)
        stem = path.stem
    scene = _read_moveit(doc, d, robot, stem, target=target, orientation=orientation)
    if name is not None:
        scene = dataclasses.replace(scene, name=_validate_name(name))
    return scene


def _validate_name(name: Any) -> str:
    if not isinstance(name, str) or not name or len(name) > MAX_NAME:
        raise _validate.fail("name", f"a non-empty string of at most {MAX_NAME} characters", name)
    return name


def _vec(d: _Doc, value: Any, keys: str, field: str) -> list[float]:
    """A position ``[x, y, z]`` / quaternion ``[x, y, z, w]`` as a list or ``{x: ...}``."""
    if isinstance(value, dict):
        d.keys(value, tuple(keys), field)
        value = [value.get(k, 1.0 if k == "w" else 0.0) for k in keys]
    return d.numbers(value, len(keys), field)


def _pose(d: _Doc, value: Any, field: str) -> tuple[np.ndarray, np.ndarray]:
    """``(position (3,), rotation (3, 3))`` of a geometry_msgs/Pose."""
    from mace.tasks.reach import quaternion_to_matrix

    p = d.mapping(value, field, "a pose {position, orientation}")
    d.keys(p, ("position", "orientation"), field)
    pos = np.array(_vec(d, p.get("position", [0.0, 0.0, 0.0]), "xyz", f"{field}.position"))
    quat = _vec(d, p.get("orientation", [0.0, 0.0, 0.0, 1.0]), "xyzw", f"{field}.orientation")
    big = max(abs(v) for v in quat)
    if big < 1e-150:
        raise d.bad(f"{field}.orientation", "a quaternion of non-zero norm", quat)
    qn = np.array(quat) / big
    qn /= np.linalg.norm(qn)
    return pos, quaternion_to_matrix(qn)


def _matrix_quat(r: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion ``(x, y, z, w)`` of a rotation matrix (Shepperd's method)."""
    tr = float(np.trace(r))
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = (
            0.25 * s,
            (r[2, 1] - r[1, 2]) / s,
            (r[0, 2] - r[2, 0]) / s,
            (r[1, 0] - r[0, 1]) / s,
        )
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        w, x, y, z = (
            (r[2, 1] - r[1, 2]) / s,
            0.25 * s,
            (r[0, 1] + r[1, 0]) / s,
            (r[0, 2] + r[2, 0]) / s,
        )
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        w, x, y, z = (
            (r[0, 2] - r[2, 0]) / s,
            (r[0, 1] + r[1, 0]) / s,
            0.25 * s,
            (r[1, 2] + r[2, 1]) / s,
        )
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        w, x, y, z = (
            (r[1, 0] - r[0, 1]) / s,
            (r[0, 2] + r[2, 0]) / s,
            (r[1, 2] + r[2, 1]) / s,
            0.25 * s,
        )
    return (float(x), float(y), float(z), float(w))


def _world_frames(doc: Mapping[str, Any], d: _Doc, arm: UrdfRobot) -> set[str]:
    """Frame ids that are the world: the standard names, the robot's root link and the
    identity ``fixed_frame_transforms`` children."""
    frames = {"", "world", "/world", arm.link_names[0]}
    for i, t in enumerate(
        d.items(doc.get("fixed_frame_transforms"), "fixed_frame_transforms", "a list")
    ):
        field = f"fixed_frame_transforms[{i}]"
        t = d.mapping(t, field)
        child = t.get("child_frame_id")
        tf = d.mapping(t.get("transform", {}), f"{field}.transform")
        trans = _vec(
            d, tf.get("translation", [0.0, 0.0, 0.0]), "xyz", f"{field}.transform.translation"
        )
        rot = _vec(
            d, tf.get("rotation", [0.0, 0.0, 0.0, 1.0]), "xyzw", f"{field}.transform.rotation"
        )
        if (
            isinstance(child, str)
            and max(map(abs, trans)) < 1e-12
            and max(map(abs, rot[:3])) < 1e-12
        ):
            frames.add(child)
    return frames


def _base_translation(doc: Mapping[str, Any], d: _Doc) -> list[float] | None:
    """The ``virtual_joint`` translation of ``robot_state.multi_dof_joint_state`` (None if
    absent); a rotation other than the identity is refused."""
    state = doc.get("robot_state")
    if state is None:
        return None
    state = d.mapping(state, "robot_state")
    multi = state.get("multi_dof_joint_state")
    if multi is None:
        return None
    multi = d.mapping(multi, "robot_state.multi_dof_joint_state")
    names = multi.get("joint_names") or []
    transforms = multi.get("transforms") or []
    if not isinstance(names, list) or not isinstance(transforms, list):
        raise d.bad("robot_state.multi_dof_joint_state", "joint_names and transforms lists", multi)
    for k, (n, tf) in enumerate(zip(names, transforms, strict=False)):
        if n != "virtual_joint":
            continue
        field = f"robot_state.multi_dof_joint_state.transforms[{k}]"
        tf = d.mapping(tf, field)
        trans = _vec(d, tf.get("translation", [0.0, 0.0, 0.0]), "xyz", f"{field}.translation")
        rot = _vec(d, tf.get("rotation", [0.0, 0.0, 0.0, 1.0]), "xyzw", f"{field}.rotation")
        norm = math.sqrt(sum(v * v for v in rot))
        if norm == 0 or max(abs(v / norm) for v in rot[:3]) > 1e-9:
            raise d.bad(f"{field}.rotation", "the identity (mace places robots unrotated)", rot)
        return trans
    return None


def _joint_positions(doc: Mapping[str, Any], d: _Doc, arm: UrdfRobot) -> np.ndarray:
    q = np.clip(np.zeros(arm.dof), arm.lower, arm.upper)
    state = doc.get("robot_state")
    js = d.mapping(state, "robot_state").get("joint_state") if isinstance(state, dict) else None
    if isinstance(js, dict):
        names, pos = js.get("name") or [], js.get("position") or []
        if isinstance(names, list) and isinstance(pos, list) and len(names) == len(pos):
            index = {n: i for i, n in enumerate(arm.joint_names)}
            for n, x in zip(names, pos, strict=True):
                v = d.number(x)
                if isinstance(n, str) and n in index and v is not None:
                    q[index[n]] = v
    return np.clip(q, arm.lower, arm.upper)


def _read_moveit(
    doc: Mapping[str, Any],
    d: _Doc,
    robot: UrdfRobot | None,
    stem: str,
    *,
    target: Any = None,
    orientation: Any = None,
) -> Scene:
    from mace import collision

    d.keys(doc, _MOVEIT_KEYS)
    raw_name = doc.get("name")
    name = raw_name if isinstance(raw_name, str) and raw_name else (stem or "moveit")
    name = d.string(name[:MAX_NAME], "name")
    base = _base_translation(doc, d)
    if robot is None:
        arm: UrdfRobot = Panda(base_position=base or (0.0, 0.0, 0.0))
    elif base is not None and any(
        abs(a - b) > 1e-9 for a, b in zip(base, robot.base_position, strict=True)
    ):
        raise d.bad(
            "robot_state.multi_dof_joint_state",
            f"the given robot's base position {list(robot.base_position)}",
            base,
        )
    else:
        arm = robot
    frames = _world_frames(doc, d, arm)
    world = d.mapping(doc.get("world", {}) or {}, "world")
    d.keys(world, ("collision_objects", "octomap"), "world")
    if world.get("octomap"):
        octo = world["octomap"]
        if isinstance(octo, dict) and (octo.get("octomap") or {}).get("data"):
            raise d.bad("world.octomap", "no octomap (not read; use a point cloud)", "an octomap")
    objects = d.items(world.get("collision_objects"), "world.collision_objects", "a list")
    obstacles: list[Any] = []
    for i, raw in enumerate(objects):
        field = f"world.collision_objects[{i}]"
        obj = d.mapping(raw, field, "a collision object")
        d.keys(obj, _MOVEIT_OBJECT_KEYS, field)
        oid = obj.get("id", str(i))
        label = f"{field} (id {str(oid)[:60]!r})"
        op = obj.get("operation", 0)
        op = _OPERATIONS.get(op, op) if isinstance(op, int) and not isinstance(op, bool) else op
        if op not in ("add", "append", "ADD", "APPEND", None):
            raise d.bad(f"{label}.operation", "add or append (a full scene)", op)
        header = obj.get("header") or {}
        frame = d.mapping(header, f"{label}.header").get("frame_id", "")
        if frame not in frames:
            raise d.bad(
                f"{label}.header.frame_id", f"a world frame (one of {sorted(frames)})", frame
            )
        for part in ("meshes", "planes"):
            if obj.get(part):
                raise d.bad(f"{label}.{part}", "box, cylinder and sphere primitives only", part)
        if obj.get("pose") is not None:
            opos, orot = _pose(d, obj["pose"], f"{label}.pose")
        else:
            opos, orot = np.zeros(3), np.eye(3)
        prims = d.items(obj.get("primitives"), f"{label}.primitives", "a list of primitives")
        poses = d.items(obj.get("primitive_poses"), f"{label}.primitive_poses", "a list of poses")
        if len(poses) != len(prims):
            raise d.bad(
                f"{label}.primitive_poses", f"{len(prims)} poses (one per primitive)", len(poses)
            )
        if len(obstacles) + len(prims) > MAX_OBSTACLES:
            raise d.bad("world.collision_objects", f"at most {MAX_OBSTACLES} primitives", "more")
        for j, (prim, ppose) in enumerate(zip(prims, poses, strict=True)):
            pf = f"{label}.primitives[{j}]"
            prim = d.mapping(prim, pf, "a primitive {type, dimensions}")
            d.keys(prim, ("type", "dimensions"), pf)
            kind = prim.get("type")
            if isinstance(kind, int) and not isinstance(kind, bool):
                kind = _PRIMITIVE_TYPES.get(kind, kind)
            if isinstance(kind, str):
                kind = kind.lower()
            pos, rot = _pose(d, ppose, f"{label}.primitive_poses[{j}]")
            pos, rot = opos + orot @ pos, orot @ rot
            center = [float(v) for v in pos]
            quat = _matrix_quat(rot)
            dims = prim.get("dimensions", _MISSING)
            try:
                if kind == "box":
                    size = d.numbers(dims, 3, f"{pf}.dimensions")
                    if min(size) <= 0:
                        raise d.bad(f"{pf}.dimensions", "3 edge lengths > 0", dims)
                    obstacles.append(Box(center, size, quat))
                elif kind == "cylinder":
                    h, r = d.numbers(dims, 2, f"{pf}.dimensions")
                    if h <= 0 or r <= 0:
                        raise d.bad(f"{pf}.dimensions", "[height, radius], both > 0", dims)
                    cyl = getattr(collision, "Cylinder", None)
                    if cyl is None:
                        raise d.bad(f"{pf}.type", "box (this version has no cylinders)", kind)
                    obstacles.append(cyl(center, r, h, quat))
                elif kind == "sphere":
                    (r,) = d.numbers(dims, 1, f"{pf}.dimensions")
                    if r <= 0:
                        raise d.bad(f"{pf}.dimensions", "[radius] > 0", dims)
                    sph = getattr(collision, "Sphere", None)
                    if sph is None:
                        raise d.bad(f"{pf}.type", "box (this version has no spheres)", kind)
                    obstacles.append(sph(center, r))
                else:
                    raise d.bad(f"{pf}.type", "box, cylinder or sphere", prim.get("type"))
            except ObservationError:
                raise
            except InputError as e:
                raise d.wrap(e, pf) from None
    if target is None:
        q = _joint_positions(doc, d, arm)
        target = np.asarray(arm.ee(q[None]), dtype=np.float64)[0]
    try:
        return Scene(name, obstacles, np.asarray(target), arm, orientation, floor=False)
    except InputError as e:
        raise d.wrap(e, "scene") from None
