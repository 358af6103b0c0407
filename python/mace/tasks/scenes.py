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

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mace import _files, _validate
from mace.collision import Box
from mace.data import io as _io
from mace.errors import InputError, ObservationError
from mace.robots import BASE_POSITION, Panda, UrdfRobot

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
#: The most obstacles (or MoveIt primitives) a scene file may hold.
MAX_OBSTACLES = 100_000
#: The longest scene name a file may give.
MAX_NAME = 200


@dataclass(frozen=True)
class Scene:
    """Obstacles, an end-effector target and the robot placed for them.

    Attributes:
        name: the scene's name.
        obstacles: the obstacles (:class:`~mace.scoring.Box` and the other
            :mod:`mace.collision` shapes).
        target: ``(3,)`` float64, read-only: the hand's target position (world frame, m).
        robot: the arm (any :class:`~mace.robots.UrdfRobot`; the paper's scenes: the Panda).
        orientation: ``None`` (a position target) or the hand's target orientation, a unit
            ``(x, y, z, w)`` quaternion, float64, read-only (any non-zero one is normalised).
        floor: whether the plane ``z = 0`` is an obstacle.

    ``dataclasses.replace(scene, target=..., orientation=...)`` makes a scene with another
    target (the values are checked and normalised again).
    """

    name: str
    obstacles: list[Box]
    target: np.ndarray  # (3,) float64
    robot: UrdfRobot = field(repr=False)
    orientation: np.ndarray | None = None
    floor: bool = True

    def __post_init__(self) -> None:
        from mace.tasks.reach import quaternion

        t = np.array(_validate.vector("target", self.target), dtype=np.float64)
        t.setflags(write=False)
        object.__setattr__(self, "target", t)
        if self.orientation is not None:
            object.__setattr__(self, "orientation", quaternion("orientation", self.orientation))
        if not isinstance(self.robot, UrdfRobot):
            raise _validate.fail("robot", "a mace.robots.UrdfRobot", type(self.robot).__name__)
        object.__setattr__(self, "floor", bool(self.floor))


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

#: The keys of mace's scene format (``boxes`` and ``base_position``: the older format).
_KEYS = ("name", "target", "orientation", "robot", "floor", "obstacles", "boxes", "base_position")
_ROBOT_KEYS = ("urdf", "ee_link", "base_link", "base_position", "held")
_PYBULLET = "pybullet_data:"
_PANDA_URDF = "franka_panda/panda.urdf"
#: The top-level keys of a MoveIt planning scene (``moveit_msgs/PlanningScene``).
_MOVEIT_KEYS = (
    "name",
    "robot_model_name",
    "robot_state",
    "fixed_frame_transforms",
    "allowed_collision_matrix",
    "link_padding",
    "link_scale",
    "object_colors",
    "world",
    "is_diff",
)
_MOVEIT_OBJECT_KEYS = (
    "header",
    "id",
    "pose",
    "type",
    "primitives",
    "primitive_poses",
    "meshes",
    "mesh_poses",
    "planes",
    "plane_poses",
    "subframe_names",
    "subframe_poses",
    "operation",
)
#: ``shape_msgs/SolidPrimitive`` type numbers.
_PRIMITIVE_TYPES = {1: "box", 2: "sphere", 3: "cylinder", 4: "cone"}
#: ``moveit_msgs/CollisionObject`` operations: ADD, REMOVE, APPEND, MOVE.
_OPERATIONS = {0: "add", 1: "remove", 2: "append", 3: "move"}


class _Doc:
    """Reading one document: the file (or a label) that errors name, YAML-ness, base dir."""

    def __init__(self, where: str, is_yaml: bool, base_dir: Path | None) -> None:
        self.where = where
        self.is_yaml = is_yaml
        self.base_dir = base_dir

    def bad(self, field: str | None, expected: str, got: Any) -> ObservationError:
        place = f"{self.where}: {field}: " if field else f"{self.where}: "
        return ObservationError(f"{place}expected {expected}, got {_show(got)}", self.where, field)

    def keys(self, doc: Mapping[Any, Any], allowed: Sequence[str], field: str = "") -> None:
        unknown = [str(k) for k in doc if k not in allowed]
        if unknown:
            first = f"{field}.{unknown[0][:60]}" if field else unknown[0][:60]
            more = ""
            if len(unknown) > 1:
                others = ", ".join(repr(k[:60]) for k in unknown[1:4])
                more = f" (and {len(unknown) - 1} more: {others})"
            raise ObservationError(
                f"{self.where}: {first}: unknown field{more}; expected only the fields "
                f"{', '.join(allowed)}",
                self.where,
                first,
            )

    def mapping(self, value: Any, field: str, what: str = "a mapping") -> Mapping[str, Any]:
        if not isinstance(value, dict):
            raise self.bad(field, what, value)
        return value

    def items(self, value: Any, field: str, what: str) -> list[Any]:
        if value is None:
            return []
        if not isinstance(value, list):
            raise self.bad(field, what, value)
        if len(value) > MAX_OBSTACLES:
            raise self.bad(field, f"at most {MAX_OBSTACLES} items", f"{len(value)} items")
        return value

    def number(self, value: Any) -> float | None:
        if self.is_yaml and isinstance(value, str):  # PyYAML reads 1e-3 as a string
            try:
                value = float(value)
            except ValueError:
                return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return None
        try:
            v = float(value)
        except OverflowError:
            return None
        return v if math.isfinite(v) else None

    def numbers(self, value: Any, n: int, field: str) -> list[float]:
        expected = f"{n} finite numbers"
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise self.bad(field, expected, value)
        out = [self.number(v) for v in value]
        if any(v is None for v in out):
            raise self.bad(field, expected, value)
        return out  # type: ignore[return-value]

    def string(self, value: Any, field: str, limit: int = MAX_NAME) -> str:
        if not isinstance(value, str) or not value or len(value) > limit:
            raise self.bad(field, f"a non-empty string of at most {limit} characters", value)
        return value

    def wrap(self, err: InputError, field: str) -> ObservationError:
        """An InputError of a constructor (message ``"<arg>: ..."``) naming file and field."""
        if isinstance(err, ObservationError):
            return err
        return ObservationError(f"{self.where}: {field}.{err}", self.where, field)


_MISSING: Any = object()


def _show(value: Any, limit: int = 80) -> str:
    import reprlib

    if value is _MISSING:
        return "nothing (the field is missing)"
    r = reprlib.Repr()
    r.maxlist = r.maxtuple = r.maxdict = 6
    r.maxstring = r.maxother = 60
    text = r.repr(value)
    return text if len(text) <= limit else text[: limit - 5] + " ...]"


def _load(path: Path) -> tuple[dict[str, Any], bool]:
    """The top-level mapping of a JSON / YAML file (mace._files: a regular file of at most
    64 MiB, bounded nesting and integers, no duplicate keys or aliases), and whether YAML."""
    suffix = path.suffix.lower()
    if suffix not in (".json", ".yaml", ".yml"):
        raise ObservationError(
            f"{path}: expected a scene file ending in .json, .yaml or .yml, got {path.suffix!r}",
            str(path),
        )
    is_yaml = suffix != ".json"
    try:
        text = _files.read_text(path)
        doc = _files.parse_yaml(text) if is_yaml else _files.parse_json(text)
    except _files.FileProblem as e:
        raise ObservationError(f"{path}: {e}", str(path), e.field) from None
    if not isinstance(doc, dict):
        got = "an empty document" if doc is None else f"{type(doc).__name__} {_show(doc, 40)}"
        raise ObservationError(
            f"{path}: expected a mapping (a JSON object) at the top level, got {got}", str(path)
        )
    return doc, is_yaml


def _is_moveit(doc: Mapping[str, Any]) -> bool:
    return "world" in doc or "robot_state" in doc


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


# --- MoveIt -----------------------------------------------------------------------------------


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
