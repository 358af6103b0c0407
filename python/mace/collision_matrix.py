"""Self-collision matrices: which link pairs of an arm are never tested for self-collision.

MoveIt's setup assistant writes them into an SRDF; :func:`collision_matrix` computes one the
same way, with mace's own checker: it samples random configurations (uniform within the
joint limits, ``10**5`` by default), tests every pair of links with collision geometry on
each of them, and disables the pairs that are

- ``"Adjacent"``: links of one rigid body (fixed or held joints between them) or of two
  bodies joined by one moving joint — never tested by :class:`mace.robots.UrdfRobot` anyway;
- ``"Always"``: in collision in *every* sample (the criterion is all samples, not a
  fraction: a pair that is free in even one sample stays enabled);
- ``"Never"``: in collision in none of the samples.

A :class:`CollisionMatrix` goes into a robot with
``UrdfRobot(urdf, ..., disabled_collisions=matrix)``; :meth:`CollisionMatrix.to_dict` /
:meth:`CollisionMatrix.from_dict` keep it in JSON (a prior's file), :func:`read_srdf` reads
the ``<disable_collisions>`` of an SRDF (MoveIt's file) and :meth:`CollisionMatrix.to_srdf`
writes one.

"Never" is a sampling verdict: a pair that collides only in a sliver of the joint space
below ``1 / samples`` of its volume may be disabled although it can meet (MoveIt makes the
same trade). The default matrix of a robot (no ``disabled_collisions``) tests every
non-adjacent pair.
"""

from __future__ import annotations

import copy
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any
from xml.sax.saxutils import quoteattr

import numpy as np

from mace import _files, _validate
from mace._arm_core import SELF_COLLISION, arm_core
from mace._rebuilt import Arm
from mace.errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    import os

    from mace.robots import UrdfRobot

__all__ = [
    "FORMAT",
    "MAX_SRDF_BYTES",
    "REASONS",
    "CollisionMatrix",
    "collision_matrix",
    "read_srdf",
]

#: The ``format`` entry of :meth:`CollisionMatrix.to_dict`.
FORMAT = "mace.collision_matrix/1"

#: The reasons :func:`collision_matrix` gives (an SRDF may give others, e.g. ``"User"``).
REASONS = ("Adjacent", "Always", "Never")

#: The largest SRDF file :func:`read_srdf` reads (bytes).
MAX_SRDF_BYTES = 16 * 1024 * 1024

#: The most pairs a matrix may hold (from a file or a dict).
MAX_PAIRS = 1_000_000

_NAME_LIMIT = 1024
_REASON_LIMIT = 64


def _entry(item: Any, where: str) -> tuple[str, str, str]:
    """``(link_a, link_b, reason)`` from a pair or a triple of strings."""
    if isinstance(item, (str, bytes)) or not isinstance(item, Sequence) or len(item) not in (2, 3):
        raise _validate.fail(where, "a pair (link_a, link_b) or (link_a, link_b, reason)", item)
    a, b = item[0], item[1]
    reason = item[2] if len(item) == 3 else "User"
    for what, v, limit in (("link", a, _NAME_LIMIT), ("link", b, _NAME_LIMIT)):
        if not isinstance(v, str) or not v or len(v) > limit:
            raise _validate.fail(where, f"{what} names (non-empty strings)", item)
    if not isinstance(reason, str) or not reason or len(reason) > _REASON_LIMIT:
        raise _validate.fail(where, f"a reason string of 1 to {_REASON_LIMIT} characters", item)
    if a == b:
        raise _validate.fail(where, "two different links", item)
    return a, b, reason


@dataclass(frozen=True)
class CollisionMatrix:
    """Link pairs disabled for self-collision, with why.

    Attributes:
        disabled: ``(link_a, link_b, reason)`` triples, one per pair (unordered; the first
            entry of a pair named twice is kept), reasons among :data:`REASONS` when computed.
        samples: the number of random configurations it was computed from (0: not sampled,
            e.g. read from an SRDF).
        seed: the sampling seed (``None``: not sampled).
    """

    disabled: tuple[tuple[str, str, str], ...] = ()
    samples: int = 0
    seed: int | None = None

    def __post_init__(self) -> None:
        items = self.disabled
        if isinstance(items, (str, bytes)) or not isinstance(items, Iterable):
            raise _validate.fail("disabled", "a sequence of link pairs", items)
        seen: set[frozenset[str]] = set()
        out = []
        for k, item in enumerate(items):
            if k >= MAX_PAIRS:
                raise _validate.fail("disabled", f"at most {MAX_PAIRS:,} pairs", "more")
            a, b, reason = _entry(item, f"disabled[{k}]")
            key = frozenset((a, b))
            if key in seen:
                continue
            seen.add(key)
            out.append((a, b, reason))
        object.__setattr__(self, "disabled", tuple(out))
        object.__setattr__(self, "samples", _validate.nonneg_int("samples", self.samples))
        if self.seed is not None:
            object.__setattr__(self, "seed", _validate.seed("seed", self.seed))

    # ------------------------------------------------------------------------ queries

    @property
    def pairs(self) -> frozenset[frozenset[str]]:
        """The disabled pairs, unordered."""
        return frozenset(frozenset((a, b)) for a, b, _ in self.disabled)

    def reason(self, link_a: str, link_b: str) -> str | None:
        """Why the pair is disabled, or ``None`` if it is tested."""
        key = {link_a, link_b}
        for a, b, r in self.disabled:
            if {a, b} == key:
                return r
        return None

    def count(self, reason: str) -> int:
        """How many pairs are disabled for ``reason``."""
        return sum(1 for *_, r in self.disabled if r == reason)

    def check_links(self, link_names: Iterable[str], where: str = "disabled_collisions") -> None:
        """Raises :class:`~mace.InputError` naming the first pair with a link that is not
        in ``link_names``."""
        names = list(link_names)
        known = set(names)
        for k, (a, b, _) in enumerate(self.disabled):
            for name in (a, b):
                if name not in known:
                    listed = ", ".join(names[:12]) + (", ..." if len(names) > 12 else "")
                    raise InputError(
                        f"{where}: pair {k} ({a!r}, {b!r}): unknown link {name!r} "
                        f"(the robot's links: {listed})"
                    )

    # ------------------------------------------------------------------------ files

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict: ``{"format", "samples", "seed", "disabled"}``, ``disabled``
        a list of ``[link_a, link_b, reason]``."""
        return {
            "format": FORMAT,
            "samples": self.samples,
            "seed": self.seed,
            "disabled": [[a, b, r] for a, b, r in self.disabled],
        }

    @classmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        robot: UrdfRobot | None = None,
        where: str = "collision_matrix",
    ) -> CollisionMatrix:
        """The matrix of :meth:`to_dict`'s dict, every field checked (read from a file: the
        dict is hostile). With ``robot``, every link must be one of its links.

        Raises:
            InputError: a missing or wrong field, or an unknown link, named after ``where``.
        """
        if not isinstance(data, Mapping):
            raise _validate.fail(where, "a dict", _validate.describe(data))
        unknown = set(data) - {"format", "samples", "seed", "disabled"}
        if unknown:
            raise _validate.fail(where, "only format, samples, seed, disabled", sorted(unknown))
        fmt = data.get("format", FORMAT)
        if fmt != FORMAT:
            raise _validate.fail(f"{where}.format", repr(FORMAT), fmt)
        disabled = data.get("disabled")
        if not isinstance(disabled, list):
            raise _validate.fail(f"{where}.disabled", "a list", _validate.describe(disabled))
        if len(disabled) > MAX_PAIRS:
            raise _validate.fail(f"{where}.disabled", f"at most {MAX_PAIRS:,} pairs", "more")
        entries = []
        for k, item in enumerate(disabled):
            if not isinstance(item, list) or len(item) != 3:
                raise _validate.fail(
                    f"{where}.disabled[{k}]", "a list [link_a, link_b, reason]", item
                )
            entries.append(_entry(item, f"{where}.disabled[{k}]"))
        samples = data.get("samples", 0)
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
            raise _validate.fail(f"{where}.samples", "an int ≥ 0", samples)
        seed = data.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise _validate.fail(f"{where}.seed", "an int or null", seed)
        try:
            out = cls(tuple(entries), samples, seed)
        except InputError as e:
            raise InputError(f"{where}: {e}") from None
        if robot is not None:
            out.check_links(robot.link_names, where)
        return out

    def to_srdf(self, robot_name: str = "robot") -> str:
        """An SRDF document holding the ``<disable_collisions>`` of this matrix."""
        lines = ['<?xml version="1.0" ?>', f"<robot name={quoteattr(str(robot_name))}>"]
        if self.samples:
            lines.append(
                f"  <!-- mace.collision_matrix: {self.samples} samples, seed {self.seed} -->"
            )
        for a, b, r in self.disabled:
            lines.append(
                f"  <disable_collisions link1={quoteattr(a)} link2={quoteattr(b)} "
                f"reason={quoteattr(r)}/>"
            )
        lines.append("</robot>")
        return "\n".join(lines) + "\n"


_DECLARATION = re.compile(r"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)


def parse_xml(text: str, where: str) -> ET.Element:
    """The root element of an XML document read from a user's file: DOCTYPE and ENTITY
    declarations are refused (no entity expansion, internal or external), then
    ``xml.etree`` parses it. Raises :class:`~mace.InputError` starting with ``where``."""
    m = _DECLARATION.search(text)
    if m is not None:
        line = text.count("\n", 0, m.start()) + 1
        raise InputError(
            f"{where}: line {line}: holds a <!{m.group(1).upper()}> declaration (refused: "
            "entities are not expanded)"
        )
    try:  # whitespace (or a byte-order mark) before the XML declaration is tolerated
        return ET.fromstring(text.lstrip("\ufeff \t\r\n"))
    except ET.ParseError as e:
        raise InputError(f"{where}: not valid XML ({e})") from None


def read_srdf(path: str | os.PathLike[str], robot: UrdfRobot | None = None) -> CollisionMatrix:
    """The ``<disable_collisions link1=... link2=... reason=...>`` elements of an SRDF file
    (MoveIt's semantic robot description) as a :class:`CollisionMatrix` (``samples=0``,
    ``seed=None``; a missing ``reason`` reads as ``"User"``). Other elements are ignored.

    The file is read as a hostile one: a regular file of at most :data:`MAX_SRDF_BYTES`,
    UTF-8, no DOCTYPE or ENTITY declarations, at most :data:`MAX_PAIRS` pairs. With
    ``robot``, every link must be one of its links.

    Raises:
        InputError: ``"srdf: <path>: ..."`` naming the problem and the element.
    """
    where = f"srdf: {path}"
    try:
        text = _files.read_text(path, MAX_SRDF_BYTES)
    except _files.FileProblem as e:
        raise InputError(f"{where}: cannot be read ({e})") from None
    root = parse_xml(text, where)
    if root.tag != "robot":
        raise InputError(f"{where}: expected a <robot> root element, got <{root.tag}>")
    entries = []
    for k, el in enumerate(root.iter("disable_collisions")):
        if k >= MAX_PAIRS:
            raise InputError(f"{where}: more than {MAX_PAIRS:,} <disable_collisions>")
        here = f"{where}: <disable_collisions> #{k + 1}"
        a, b = el.get("link1"), el.get("link2")
        if not a or not b:
            raise InputError(f"{here}: lacks link1 or link2 (got link1={a!r}, link2={b!r})")
        reason = el.get("reason") or "User"
        try:
            entries.append(_entry((a, b, reason), "pair"))
        except InputError as e:
            raise InputError(f"{here} ({a!r}, {b!r}): {e}") from None
    out = CollisionMatrix(tuple(entries))
    if robot is not None:
        out.check_links(robot.link_names, where)
    return out


def as_matrix(value: Any, where: str = "disabled_collisions") -> CollisionMatrix:
    """A :class:`CollisionMatrix` from one, from pairs / triples of link names, or from a
    path of an SRDF file."""
    if isinstance(value, CollisionMatrix):
        return value
    if isinstance(value, (str, Path)):
        return read_srdf(value)
    if isinstance(value, Mapping):
        return CollisionMatrix.from_dict(value, where=where)
    if isinstance(value, (bytes, bytearray)) or not isinstance(value, Iterable):
        raise _validate.fail(
            where, "a CollisionMatrix, link pairs or an SRDF path", _validate.describe(value)
        )
    items = list(value)
    entries = [_entry(item, f"{where}[{k}]") for k, item in enumerate(items)]
    return CollisionMatrix(tuple(entries))


def collision_matrix(
    robot: UrdfRobot,
    samples: int = 100_000,
    seed: int | None = 0,
    progress: bool = False,
) -> CollisionMatrix:
    """The self-collision matrix of ``robot``, computed the way MoveIt's setup assistant
    does (see the module's docstring): adjacent pairs, pairs in collision in every sample
    and pairs in collision in none are disabled.

    Every non-adjacent pair of links with collision geometry is tested with mace's checker
    (:class:`mace.collision.ArmChecker`, ``geometry="hull"``: PyBullet's convex hulls and
    margin) with that one pair enabled, over the whole batch in Rust. The samples are drawn
    uniformly within the joint limits (``robot.random_configurations(samples, seed)``);
    held joints stay where the robot holds them. A pair is first tested on the first
    ``min(samples, 2000)`` samples; only pairs found always or never in collision there are
    tested on the rest (a pair seen both free and colliding stays enabled whatever the rest
    says).

    Args:
        robot: the arm (any :class:`mace.robots.UrdfRobot`; its own ``disabled_collisions``
            are ignored).
        samples: number of random configurations (≥ 1; MoveIt's default is 10**4, mace's
            10**5).
        seed: sampling seed.
        progress: show a progress bar over the pairs.

    Raises:
        InputError: a bad argument, or a robot without finite joint limits.
    """
    from tqdm.auto import tqdm

    if not isinstance(robot, Arm):  # a mace.robots.UrdfRobot (Arm's one subclass)
        raise _validate.fail("robot", "a mace.robots.UrdfRobot", type(robot))
    samples = _validate.positive_int("samples", samples)
    seed = None if seed is None else _validate.seed("seed", seed)
    names = robot.link_names
    with_geom = sorted(set(robot.capsules.link.tolist()))
    adjacent = {frozenset(p) for p in robot.adjacent_pairs}
    disabled: list[tuple[str, str, str]] = []
    candidates: list[tuple[str, str]] = []
    for x, i in enumerate(with_geom):
        for j in with_geom[x + 1 :]:
            pair = (names[i], names[j])
            if frozenset(pair) in adjacent:
                disabled.append((*pair, "Adjacent"))
            else:
                candidates.append(pair)
    if candidates and robot.dof:
        q = robot.random_configurations(samples, seed)
    else:
        q = np.zeros((samples if candidates else 0, robot.dof))
    first = min(samples, 2000)
    probe = copy.copy(robot)
    verdicts: dict[tuple[str, str], str] = {}

    def collides(pair: tuple[str, str], batch: np.ndarray) -> np.ndarray:
        probe._only_pairs = (pair,)  # type: ignore[attr-defined]
        # the checker of mace.collision.ArmChecker(probe, obstacles=(), floor=False), built
        # here: the robot is handed down to the core, not up to mace.collision
        core = arm_core(probe, floor=False, self_collision=True, margin=0.0, geometry="hull")
        _, _, verdict = core.check(np.ascontiguousarray(batch, dtype=np.float64))
        return np.asarray(verdict) == SELF_COLLISION

    bar = tqdm(total=len(candidates), desc="collision matrix", disable=not progress)
    try:
        for pair in candidates:
            hit = collides(pair, q[:first])
            n = int(hit.sum())
            if 0 < n < first:
                bar.update(1)
                continue
            if first < samples:
                rest = collides(pair, q[first:])
                m = int(rest.sum())
                n += m
            if n == samples:
                verdicts[pair] = "Always"
            elif n == 0:
                verdicts[pair] = "Never"
            bar.update(1)
    finally:
        bar.close()
    for pair in candidates:
        if pair in verdicts:
            disabled.append((*pair, verdicts[pair]))
    return CollisionMatrix(tuple(disabled), samples, seed)
