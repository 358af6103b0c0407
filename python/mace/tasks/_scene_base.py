"""What every scene file reader shares: the :class:`Scene` record, the limits of a file, the
keys of mace's format and of a MoveIt planning scene, and the checked reading of one
document (:class:`_Doc`: every problem an :class:`~mace.errors.ObservationError` naming the
file and the field). Everything here is re-exported by :mod:`mace.tasks.scenes`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mace import _files, _validate
from mace.collision import Box
from mace.errors import InputError, ObservationError
from mace.robots import UrdfRobot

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
