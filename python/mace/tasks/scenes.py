"""Obstacle scenes: the paper's inverse-kinematics experiments (wall, window, box), and scene
files — mace's own JSON / YAML format and MoveIt planning-scene YAML.

World frame of the paper's scenes: the robot's base (``panda_link0``) stands at
``(−0.6, 0, 0)``; the floor is ``z = 0``. Box sizes are full edge lengths. Each function
returns a fresh :class:`Scene`.

Scene files (:func:`read`, :func:`write`): mace's format, JSON or YAML::

    name: my_shelf                       # optional (default: the file's stem)
    target: [0.4, 0.1, 0.5]              # the hand's target position, world frame (m)
    orientation: [0, 1, 0, 0]            # optional: the hand's orientation (x, y, z, w):
                                         #   a pose target (scored as a pose)
    robot:                               # optional: default the Panda at BASE_POSITION
      urdf: arm/model.urdf               #   (or the robot read() is given, e.g. a prior's);
      ee_link: tool0                     #   a path relative to the scene file, or
      base_link: base                    #   "pybullet_data:kuka_iiwa/model.urdf"
      base_position: [0, 0, 0]
    floor: true                          # optional: the plane z = 0 is an obstacle
    obstacles:                           # optional: mace.collision.obstacle_to_dict's dicts
      - {type: box, center: [0.4, 0, 0.2], size: [0.2, 0.2, 0.4]}
      - {type: sphere, center: [0.3, 0.3, 0.3], radius: 0.05}

``boxes`` (``{center, size, quat_xyzw}`` items) and a top-level ``base_position`` (the
Panda's) are read too: the format of :func:`mace.data.read_scene`. Unknown keys are refused.

A MoveIt planning scene (a YAML with ``world`` / ``robot_state`` keys, as
``moveit_msgs/PlanningScene``; MotionBenchMaker's ``scene*.yaml``) is read by
:func:`read_moveit` — :func:`read` tells the two apart by those keys.

Every problem with a file is an :class:`~mace.errors.ObservationError` (an
:class:`~mace.InputError`) naming the file and the field.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mace import _files, _validate
from mace.collision import Box
from mace.data import io as _io
from mace.errors import InputError, ObservationError
from mace.robots import BASE_POSITION, Panda, UrdfRobot
from mace.tasks._moveit import (  # noqa: F401 (re-exported: mace.tasks.scenes keeps every name)
    _base_translation,
    _joint_positions,
    _matrix_quat,
    _pose,
    _read_moveit,
    _validate_name,
    _vec,
    _world_frames,
    read_moveit,
)
from mace.tasks._scene_base import (  # noqa: F401 (re-exported: mace.tasks.scenes keeps every name)
    _KEYS,
    _MISSING,
    _MOVEIT_KEYS,
    _MOVEIT_OBJECT_KEYS,
    _OPERATIONS,
    _PANDA_URDF,
    _PRIMITIVE_TYPES,
    _PYBULLET,
    _ROBOT_KEYS,
    MAX_NAME,
    MAX_OBSTACLES,
    Scene,
    _Doc,
    _is_moveit,
    _load,
    _show,
)

__all__ = [
    "BASE_POSITION",
    "MAX_OBSTACLES",
    "NAMES",
    "WALL_FEASIBLE_TARGET",
    "WALL_REFERENCE_TARGET",
    "Scene",
    "box",
    "get",
    "read",
    "read_moveit",
    "read_scene",
    "wall",
    "window",
    "write",
]

#: The scenes by name: the CLI's ``--scene``, the functions below and ``Scene.name`` agree.
NAMES = ("wall", "window", "box")


def _scene(name: str, obstacles: list[Box], target: tuple[float, float, float]) -> Scene:
    t = np.array(target, dtype=np.float64)
    return Scene(name=name, obstacles=obstacles, target=t, robot=Panda(base_position=BASE_POSITION))


#: The wall scene's target as the seed specifies it, ``scenes.wall(target="reference")``: it
#: has no collision-free solution (see :func:`wall`).
WALL_REFERENCE_TARGET = (-0.17, 0.0, 0.56)
#: The wall scene's default target, ``scenes.wall()``: the point nearest to
#: :data:`WALL_REFERENCE_TARGET` where ≥ 1 % of the IK solutions are collision-free per
#: PyBullet (``scripts/wall_target_search.py``, see :func:`wall`); 8 cm below it.
WALL_FEASIBLE_TARGET = (-0.17, 0.0, 0.48)
_WALL_TARGETS = {"feasible": WALL_FEASIBLE_TARGET, "reference": WALL_REFERENCE_TARGET}


def wall(target: str | Sequence[float] | np.ndarray = "feasible") -> Scene:
    """A shelf-like wall: a thin horizontal plate (x −0.2…0, z 0.495…0.505, y ±0.4) with a
    block standing on its near edge (x −0.305…−0.195, z 0.5…1.1, y ±0.4), between the
    robot's base and the plate; the obstacles are the same for every ``target``.

    Args:
        target: ``"feasible"`` (default) — :data:`WALL_FEASIBLE_TARGET` (−0.17, 0, 0.48),
            1.5 cm under the plate's underside; ``"reference"`` — the seed's target
            :data:`WALL_REFERENCE_TARGET` (−0.17, 0, 0.56), above the plate, 2.5 cm from the
            block's face; or any ``(3,)`` point (world frame, m).

    The reference target has no collision-free solution: of 4000 damped-least-squares solves
    from random starts (``scripts/reach_feasibility.py``), 3607 end within 1 mm of it and all
    3607 touch the block or the plate per PyBullet (per mace's hulls and capsules too), and
    449 full-pose solutions into its pocket (``scripts/wall_pose_feasibility.py``) all hit
    them. The feasible target is the nearest to it, on a 5 mm grid in the plane y = 0 searched
    outward by distance (``scripts/wall_target_search.py``), where at least 1 % of ≥ 1000 DLS
    solutions within 1 mm are collision-free per PyBullet (boxes, floor, self-collision):
    80 mm straight down, 17 of 1024 = 1.66 % free per PyBullet and the same 17 per mace's
    hull checker; none of the 796 nearer candidates, those above the plate included, reaches
    1 %. ``Scene.name`` is ``"wall"`` whatever the target.

    Raises:
        InputError: ``target`` is neither name nor 3 finite numbers.
    """
    if isinstance(target, str):
        if target not in _WALL_TARGETS:
            raise _validate.fail("target", _WALL_TARGET_WHAT, target)
        point = _WALL_TARGETS[target]
    else:
        try:
            xyz = _validate.vector("target", target)
        except InputError:
            raise _validate.fail("target", _WALL_TARGET_WHAT, target) from None
        point = (float(xyz[0]), float(xyz[1]), float(xyz[2]))
    return _scene(
        "wall",
        [
            Box((-0.1, 0.0, 0.5), (0.2, 0.8, 0.01)),
            Box((-0.25, 0.0, 0.8), (0.11, 0.8, 0.6)),
        ],
        point,
    )


_WALL_TARGET_WHAT = "'feasible', 'reference' or 3 finite numbers (x, y, z)"


def window() -> Scene:
    """A window frame of four bars in the plane x = −0.2; the target is just beyond it."""
    return _scene(
        "window",
        [
            Box((-0.2, 0.0, 0.4), (0.02, 0.5, 0.1)),
            Box((-0.2, 0.0, 0.8), (0.02, 0.5, 0.1)),
            Box((-0.2, 0.2, 0.6), (0.02, 0.1, 0.3)),
            Box((-0.2, -0.2, 0.6), (0.02, 0.1, 0.3)),
        ],
        (0.015, 0.0, 0.558),
    )


def box(
    length: float = 0.26, width: float = 0.2, thickness: float = 0.0025, yaw: float = -math.pi / 4
) -> Scene:
    """A thin-walled box open on its local −x side, standing on the floor, rotated by
    ``yaw`` about z around its centre ``(−0.1, −0.1, t + w/2)``; the target is its centre.

    Inner length ``l``, width ``w`` and height ``w``, walls ``t`` thick: plates of size
    ``(l, w, t)`` at local ``(0, 0, ±(w/2 + t/2))`` (bottom, top), ``(t, w, w)`` at
    ``(l/2, 0, 0)`` (the closed end) and ``(l, t, w)`` at ``(0, ±w/2, 0)`` (the sides).
    """
    ln, w, t = length, width, thickness
    center = np.array([-0.1, -0.1, t + w / 2])
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    quat = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    plates = [
        ((0.0, 0.0, w / 2 + t / 2), (ln, w, t)),
        ((0.0, 0.0, -(w / 2 + t / 2)), (ln, w, t)),
        ((ln / 2, 0.0, 0.0), (t, w, w)),
        ((0.0, w / 2, 0.0), (ln, t, w)),
        ((0.0, -w / 2, 0.0), (ln, t, w)),
    ]
    boxes = [Box(center + rot @ np.array(p), size, quat) for p, size in plates]
    return _scene("box", boxes, (float(center[0]), float(center[1]), float(center[2])))


def get(name: str) -> Scene:
    """The paper's scene ``name``, one of :data:`NAMES` (a fresh :class:`Scene`; files are
    read by :func:`read`)."""
    _validate.choice("scene", name, NAMES)
    return {"wall": wall, "window": window, "box": box}[name]()


# --- scene files ------------------------------------------------------------------------------


def read(path: str | os.PathLike[str], *, robot: Any = None) -> Scene:
    """A :class:`Scene` from a scene file: mace's JSON / YAML format (see the module doc) or
    a MoveIt planning-scene YAML (:func:`read_moveit`; told apart by its ``world`` /
    ``robot_state`` keys).

    Args:
        path: the file (``.json``, ``.yaml`` or ``.yml``).
        robot: the robot of a file that names none (default: the Panda at
            :data:`BASE_POSITION` for mace's format — the paper's placement; the Panda at the
            origin for a MoveIt scene, whose world frame is the robot's) — a
            :class:`~mace.robots.UrdfRobot`, or a function of that default base position
            that makes one (e.g. ``lambda base: mace.priors.robot(prior, base_position=base)``).

    Raises:
        ObservationError: a missing, unreadable or malformed file, naming the file and the
            field (``scene.yaml: obstacles[1].size: expected 3 finite numbers, ...``).
    """
    path = Path(path)
    doc, is_yaml = _load(path)
    moveit = _is_moveit(doc)
    if robot is not None and not isinstance(robot, UrdfRobot) and callable(robot):
        if moveit:
            base = _base_translation(doc, _Doc(str(path), is_yaml, path.parent))
            robot = robot(tuple(base) if base is not None else (0.0, 0.0, 0.0))
        elif not moveit and doc.get("robot") is None and "base_position" not in doc:
            robot = robot(BASE_POSITION)
        else:
            robot = None
    if robot is not None and not isinstance(robot, UrdfRobot):
        raise _validate.fail("robot", "a mace.robots.UrdfRobot or a function making one", robot)
    if moveit:
        return _read_moveit(doc, _Doc(str(path), is_yaml, path.parent), robot, path.stem)
    return _read_mace(doc, _Doc(str(path), is_yaml, path.parent), robot, path.stem)


def _read_mace(doc: Mapping[str, Any], d: _Doc, robot: UrdfRobot | None, stem: str) -> Scene:
    d.keys(doc, _KEYS)
    name = d.string(doc.get("name", stem or "scene"), "name")
    target = d.numbers(doc.get("target", _MISSING), 3, "target")
    orientation = None
    if doc.get("orientation") is not None:
        orientation = d.numbers(doc["orientation"], 4, "orientation")
        if max(abs(v) for v in orientation) < 1e-150:
            raise d.bad("orientation", "a quaternion (x, y, z, w) of non-zero norm", orientation)
    floor = doc.get("floor", True)
    if not isinstance(floor, bool):
        raise d.bad("floor", "true or false", floor)
    if "robot" in doc and "base_position" in doc:
        raise d.bad("base_position", "robot.base_position (with a robot, not beside it)", "both")
    if doc.get("robot") is not None:
        arm = _robot(doc["robot"], d)
    elif "base_position" in doc:
        arm = Panda(base_position=d.numbers(doc["base_position"], 3, "base_position"))
    else:
        arm = robot if robot is not None else Panda(base_position=BASE_POSITION)
    obstacles: list[Any] = []
    for i, b in enumerate(d.items(doc.get("boxes"), "boxes", "a list of boxes")):
        obstacles.append(_box_dict(b, d, f"boxes[{i}]", legacy=True))
    raw = d.items(doc.get("obstacles"), "obstacles", "a list of obstacles")
    if len(obstacles) + len(raw) > MAX_OBSTACLES:
        raise d.bad("obstacles", f"at most {MAX_OBSTACLES} obstacles in all", len(raw))
    for i, o in enumerate(raw):
        obstacles.append(_obstacle(o, d, f"obstacles[{i}]"))
    try:
        quat = None if orientation is None else np.array(orientation)
        return Scene(name, obstacles, np.array(target), arm, quat, floor)
    except InputError as e:
        raise d.wrap(e, "scene") from None


def _resolve_urdf(text: str, d: _Doc) -> Path:
    if text.startswith(_PYBULLET):
        import pybullet_data

        rel = text[len(_PYBULLET) :]
        root = Path(pybullet_data.getDataPath()).resolve()
        p = (root / rel).resolve()
        if root not in p.parents:
            raise d.bad("robot.urdf", "a file inside pybullet_data", text)
    else:
        p = Path(text)
        if not p.is_absolute():
            p = (d.base_dir or Path(".")) / p
    try:
        _files.check_regular(p, _files.MAX_DOCUMENT_BYTES)
    except _files.FileProblem as e:
        raise d.bad("robot.urdf", f"a URDF file ({e.expected})", f"{text!r}: {e.got}") from None
    return p


def _robot(value: Any, d: _Doc) -> UrdfRobot:
    spec = d.mapping(value, "robot", "a mapping with urdf (and ee_link, base_position, ...)")
    d.keys(spec, _ROBOT_KEYS, "robot")
    urdf_text = d.string(spec.get("urdf", _MISSING), "robot.urdf", 4096)
    base = d.numbers(spec.get("base_position", [0.0, 0.0, 0.0]), 3, "robot.base_position")
    ee = spec.get("ee_link")
    if ee is not None:
        ee = d.string(ee, "robot.ee_link")
    base_link = spec.get("base_link")
    if base_link is not None:
        base_link = d.string(base_link, "robot.base_link")
    held: dict[str, float] | None = None
    if spec.get("held") is not None:
        raw = d.mapping(spec["held"], "robot.held", "a mapping of joint name to value")
        held = {}
        for k, x in raw.items():
            v = d.number(x)
            if v is None:
                raise d.bad(f"robot.held.{k}", "a finite number", x)
            held[d.string(k, "robot.held")] = v
    path = _resolve_urdf(urdf_text, d)
    kwargs: dict[str, Any] = {"base_position": base}
    if held is not None:
        kwargs["held"] = held
    if ee is not None:
        kwargs["ee_link"] = ee
    if base_link is not None:
        kwargs["base_link"] = base_link
    try:
        if urdf_text == _PYBULLET + _PANDA_URDF and ee in (None, "panda_grasptarget"):
            if held is None and base_link in (None, "panda_link0"):
                return Panda(base_position=base)
        return UrdfRobot(path, **kwargs)
    except TypeError:
        raise d.bad("robot", "fields this version's UrdfRobot takes", sorted(kwargs)) from None
    except InputError as e:
        raise d.wrap(e, "robot") from None


def _box_dict(value: Any, d: _Doc, field: str, legacy: bool) -> Box:
    b = d.mapping(value, field, "a mapping with center and size")
    d.keys(
        b,
        ("center", "size", "quat_xyzw") if legacy else ("type", "center", "size", "quat_xyzw"),
        field,
    )
    center = d.numbers(b.get("center", _MISSING), 3, f"{field}.center")
    size = d.numbers(b.get("size", _MISSING), 3, f"{field}.size")
    if min(size) <= 0:
        raise d.bad(f"{field}.size", "3 finite numbers > 0 (full edge lengths)", b["size"])
    quat = d.numbers(b.get("quat_xyzw", [0.0, 0.0, 0.0, 1.0]), 4, f"{field}.quat_xyzw")
    if max(abs(v) for v in quat) < 1e-150:
        raise d.bad(f"{field}.quat_xyzw", "a quaternion (x, y, z, w) of non-zero norm", quat)
    try:
        return Box(center, size, quat)
    except InputError as e:
        raise d.wrap(e, field) from None


def _obstacle(value: Any, d: _Doc, field: str) -> Any:
    """One obstacle of mace's format (:func:`mace.collision.obstacle_from_dict`'s dicts)."""
    from mace import collision

    o = d.mapping(value, field, "a mapping with a type (box, sphere, cylinder, ...)")
    from_dict = getattr(collision, "obstacle_from_dict", None)
    if from_dict is None:  # this version's mace.collision has boxes only
        if o.get("type", "box") != "box":
            raise d.bad(f"{field}.type", "'box' (the shapes this version has)", o.get("type"))
        return _box_dict(o, d, field, legacy=False)
    try:
        return from_dict(dict(o), base_dir=d.base_dir)
    except ObservationError:
        raise
    except InputError as e:
        raise d.wrap(e, field) from None


# --- writing ----------------------------------------------------------------------------------


def _urdf_text(robot: UrdfRobot, folder: Path) -> str:
    path = Path(robot.urdf_path).resolve()
    try:
        import pybullet_data

        root = Path(pybullet_data.getDataPath()).resolve()
        if root in path.parents:
            return _PYBULLET + path.relative_to(root).as_posix()
    except ImportError:  # pragma: no cover - pybullet is a dependency
        pass
    try:
        return os.path.relpath(path, folder.resolve())
    except ValueError:  # another drive (Windows)
        return str(path)


def _obstacle_dict(o: Any) -> dict[str, Any]:
    from mace import collision

    to_dict = getattr(collision, "obstacle_to_dict", None)
    if to_dict is not None:
        return dict(to_dict(o))
    if isinstance(o, Box):
        return {
            "type": "box",
            "center": list(o.center),
            "size": list(o.size),
            "quat_xyzw": list(o.quat_xyzw),
        }
    raise _validate.fail("scene.obstacles", "obstacles this version can write", type(o).__name__)


def write(scene: Scene, path: str | os.PathLike[str]) -> Path:
    """Write ``scene`` in mace's format (see the module doc): JSON for ``.json``, YAML for
    ``.yaml`` / ``.yml``; floats in full, so :func:`read` gives the same scene back. The
    robot's URDF is written relative to the file's folder (or as ``pybullet_data:...``).
    Returns the path."""
    if not isinstance(scene, Scene):
        raise _validate.fail("scene", "a mace.tasks.Scene", type(scene).__name__)
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".json", ".yaml", ".yml"):
        raise _validate.fail("path", "a file ending in .json, .yaml or .yml", str(path))
    arm = scene.robot
    spec: dict[str, Any] = {
        "urdf": _urdf_text(arm, path.parent),
        "base_position": [float(v) for v in arm.base_position],
    }
    if not isinstance(arm, Panda):
        spec["ee_link"] = arm.ee_link
        base_link = getattr(arm, "base_link", None)
        if isinstance(base_link, str):
            spec["base_link"] = base_link
        held = getattr(arm, "_held", None)
        if held:
            spec["held"] = {str(k): float(v) for k, v in held.items()}
    doc: dict[str, Any] = {"name": scene.name, "target": [float(v) for v in scene.target]}
    if scene.orientation is not None:
        doc["orientation"] = [float(v) for v in scene.orientation]
    doc["robot"] = spec
    doc["floor"] = bool(scene.floor)
    doc["obstacles"] = [_obstacle_dict(o) for o in scene.obstacles]
    if suffix == ".json":
        import json

        text = json.dumps(doc, indent=1) + "\n"
    else:
        import yaml

        text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
    path.write_text(text, encoding="utf-8")
    return path


def read_scene(path: str | Path) -> Scene:
    """Read an obstacle scene (the format in :mod:`mace.data.io`'s module doc) as a
    :class:`mace.tasks.Scene`, with the Panda placed at ``base_position`` (default
    :data:`mace.tasks.scenes.BASE_POSITION`, where the paper's scenes put it).

    Raises:
        ObservationError: a missing or malformed file, naming the field
            (``scene.yaml: boxes[1].size: expected 3 finite numbers, got [0.1, 0.2]``).
    """
    path = Path(path)
    doc, is_yaml = _io._load_document(path)
    _io._check_keys(path, doc, ("name", "target", "base_position", "boxes"))
    name = doc.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise _io._bad(path, "name", "a non-empty string", _io._show(name))
    target = np.array(_io._numbers(path, "target", doc.get("target", _io._MISSING), 3, is_yaml))
    target.setflags(write=False)
    base = tuple(
        _io._numbers(
            path, "base_position", doc.get("base_position", list(BASE_POSITION)), 3, is_yaml
        )
    )
    raw_boxes = doc.get("boxes", [])
    if raw_boxes is None:
        raw_boxes = []
    if not isinstance(raw_boxes, list):
        raise _io._bad(path, "boxes", "a list of boxes", _io._show(raw_boxes))
    boxes = []
    for i, b in enumerate(raw_boxes):
        where = f"boxes[{i}]"
        if not isinstance(b, dict):
            raise _io._bad(path, where, "a mapping with center and size", _io._show(b))
        _io._check_keys(path, b, ("center", "size", "quat_xyzw"), where)
        center = _io._numbers(path, f"{where}.center", b.get("center", _io._MISSING), 3, is_yaml)
        size = _io._numbers(path, f"{where}.size", b.get("size", _io._MISSING), 3, is_yaml)
        if min(size) <= 0:
            raise _io._bad(
                path,
                f"{where}.size",
                "3 finite numbers > 0 (full edge lengths)",
                _io._show(b["size"]),
            )
        quat = _io._numbers(
            path, f"{where}.quat_xyzw", b.get("quat_xyzw", [0.0, 0.0, 0.0, 1.0]), 4, is_yaml
        )
        if math.hypot(*quat) < 1e-12:
            raise _io._bad(
                path,
                f"{where}.quat_xyzw",
                "a quaternion (x, y, z, w) of nonzero norm",
                _io._show(b["quat_xyzw"]),
            )
        norm2 = math.fsum(q * q for q in quat)
        if not 1e-200 < norm2 < 1e200:  # its squares would overflow: scaled first (Box squares)
            top = max(abs(q) for q in quat)
            quat = [q / top for q in quat]
        try:
            boxes.append(Box(center, size, quat))
        except InputError as e:
            raise ObservationError(f"{path}: {where}.{e}", str(path), where) from None
    return Scene(name=name, obstacles=boxes, target=target, robot=Panda(base_position=base))
