"""URDF files read into kinematic trees: the joints of a ``<robot>`` (``xml.etree``, no DOCTYPE
or ENTITY declarations), put in topological order (PyBullet's link numbering) as the flat
arrays the Rust core's ``KinematicChain`` takes. Used by :class:`mace.robots.UrdfRobot`,
which documents the joints it understands.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mace import _core, _files, _validate
from mace.collision_matrix import as_matrix, parse_xml
from mace.errors import InputError

#: The largest URDF file read (bytes).
MAX_URDF_BYTES = 64 * 1024 * 1024

_FIXED, _REVOLUTE, _PRISMATIC = 0, 1, 2
_KINDS = {"fixed": _FIXED, "revolute": _REVOLUTE, "continuous": _REVOLUTE, "prismatic": _PRISMATIC}


@dataclass(frozen=True)
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float
    upper: float
    mimic: tuple[str, float, float] | None = None


def _floats(text: str | None, default: tuple[float, ...], where: str = "urdf") -> tuple[float, ...]:
    """The numbers of a URDF attribute (``default`` when it is absent): as many as
    ``default`` has, finite; otherwise an InputError naming ``where``."""
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        values = ()
    if len(values) != len(default) or not all(math.isfinite(v) for v in values):
        raise InputError(f"{where}: expected {len(default)} finite numbers, got {text!r}")
    return values


def _origin(
    el: ET.Element | None, where: str = "urdf"
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    if el is None:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    xyz = _floats(el.get("xyz"), (0.0, 0.0, 0.0), f"{where} origin xyz")
    return xyz, _floats(el.get("rpy"), (0.0, 0.0, 0.0), f"{where} origin rpy")


def _number(text: str | None, default: str, where: str) -> float:
    try:
        v = float(text if text is not None else default)
    except ValueError:
        raise InputError(f"{where}: expected a number, got {text!r}") from None
    if math.isnan(v):
        raise InputError(f"{where}: expected a number, got {text!r}")
    return v


def _rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """URDF convention: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _joint(el: ET.Element, file: str) -> _Joint:
    where = f"{file}: joint {el.get('name')!r}"
    xyz, rpy = _origin(el.find("origin"), where)
    axis_el = el.find("axis")
    axis_xyz = axis_el.get("xyz") if axis_el is not None else None
    axis = _floats(axis_xyz, (1.0, 0.0, 0.0), f"{where} axis xyz")
    kind = el.get("type", "fixed")
    if kind not in _KINDS:
        raise InputError(f"{where}: unsupported type {kind!r} (one of {sorted(_KINDS)})")
    lim = el.find("limit")
    if kind == "continuous" or lim is None:
        lo, hi = -math.inf, math.inf
    else:
        lo = _number(lim.get("lower"), "0", f"{where} limit lower")
        hi = _number(lim.get("upper"), "0", f"{where} limit upper")
        if lo > hi:
            raise InputError(f"{where} limit: expected lower ≤ upper, got {lo} > {hi}")
    parent = el.find("parent")
    child = el.find("child")
    if parent is None or child is None:
        raise InputError(f"{where}: lacks a parent or child")
    mimic = None
    mim = el.find("mimic")
    if mim is not None and kind != "fixed":
        lead = mim.get("joint")
        if not lead:
            raise InputError(f"{where}: <mimic> lacks its joint attribute")
        m = _number(mim.get("multiplier"), "1", f"{where} mimic multiplier")
        o = _number(mim.get("offset"), "0", f"{where} mimic offset")
        if not (math.isfinite(m) and math.isfinite(o)):
            raise InputError(f"{where} mimic: expected a finite multiplier and offset")
        mimic = (lead, m, o)
    return _Joint(
        name=el.get("name", ""),
        kind=kind,
        parent=parent.get("link", ""),
        child=child.get("link", ""),
        xyz=xyz,  # type: ignore[arg-type]
        rpy=rpy,  # type: ignore[arg-type]
        axis=axis,  # type: ignore[arg-type]
        lower=lo,
        upper=hi,
        mimic=mimic,
    )


def read_urdf(
    robot: Any,
    base: np.ndarray,
    held: dict[str, float],
    ee_link: str | None,
    base_link: str | None,
    adjacent_exclusions: Sequence[tuple[str, str]],
    disabled_collisions: Any,
) -> None:
    """Reads ``robot.urdf_path`` into ``robot``'s kinematic tree: its link and joint names,
    limits, held values, groups of rigidly attached links and its ``_chain`` (base at
    ``base``); then checks its collision primitives (``robot._collision_vertices``), its
    ``adjacent_exclusions`` and ``disabled_collisions``."""
    file = f"urdf: {robot.urdf_path}"
    try:
        text = _files.read_text(robot.urdf_path, MAX_URDF_BYTES)
    except _files.FileProblem as e:
        raise InputError(f"{file}: cannot be read ({e})") from None
    root = parse_xml(text, file)
    if root.tag != "robot":
        raise InputError(f"{file}: expected a <robot> root element, got <{root.tag}>")
    links: dict[str, ET.Element] = {}
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise InputError(f"{file}: a <link> has no name")
        if name in links:
            raise InputError(f"{file}: link {name!r}: defined twice")
        links[name] = el
    joints = [_joint(el, file) for el in root.findall("joint")]
    jmap: dict[str, _Joint] = {}
    joint_of: dict[str, _Joint] = {}
    for j in joints:
        where = f"{file}: joint {j.name!r}"
        if not j.name:
            raise InputError(f"{where}: has no name")
        if j.name in jmap:
            raise InputError(f"{where}: defined twice")
        jmap[j.name] = j
        for role, link in (("parent", j.parent), ("child", j.child)):
            if link not in links:
                raise InputError(f"{where}: {role} link {link!r} is not a <link> of the file")
        if j.child in joint_of:
            raise InputError(
                f"{where}: link {j.child!r} is already the child of joint "
                f"{joint_of[j.child].name!r}"
            )
        joint_of[j.child] = j
    roots = [n for n in links if n not in joint_of]
    if len(roots) != 1:
        raise InputError(f"{file}: expected one root link, got {roots}")
    # topological order, joints in file order (PyBullet's link numbering)
    full_order = [roots[0]]
    placed = {roots[0]}
    pending = list(joints)
    while pending:
        rest = [j for j in pending if j.parent not in placed]
        ready = [j for j in pending if j.parent in placed]
        if not ready:
            raise InputError(f"{file}: joints do not form a tree rooted at the root link")
        for j in ready:
            full_order.append(j.child)
            placed.add(j.child)
        pending = rest
    # the arm: base_link and every link below it
    base_name = roots[0] if base_link is None else base_link
    if not isinstance(base_name, str) or base_name not in links:
        raise _validate.fail("base_link", f"the name of a link of {robot.urdf_path}", base_link)
    kept = {base_name}
    for n in full_order:
        if n in joint_of and joint_of[n].parent in kept:
            kept.add(n)
    order = [n for n in full_order if n in kept]
    kept_joints = {joint_of[n].name for n in order[1:]}
    below = f"below base_link {base_name!r}"
    for name in held:
        if name not in jmap:
            raise _validate.fail("held", "names of moving joints", name)
        if name not in kept_joints:
            raise _validate.fail("held", f"names of moving joints {below}", name)
        if jmap[name].kind == "fixed":
            raise _validate.fail("held", "names of moving joints (not fixed ones)", name)

    # mimic joints: each resolved to (leader, scale, offset), leader a joint that is
    # neither a mimic nor held (then it may be in q) or a held one (then constant)
    def resolve(name: str) -> tuple[str, float, float]:
        scale, offset, seen = 1.0, 0.0, [name]
        cur = jmap[name]
        while cur.mimic is not None and cur.name not in held:
            lead, m, o = cur.mimic
            where = f"{file}: joint {cur.name!r}"
            if lead not in jmap:
                raise InputError(f"{where}: mimics unknown joint {lead!r}")
            if lead not in kept_joints:
                raise InputError(f"{where}: mimics joint {lead!r}, which is not {below}")
            if jmap[lead].kind == "fixed":
                raise InputError(f"{where}: mimics fixed joint {lead!r}")
            if lead in seen:
                raise InputError(f"{where}: mimic joints form a cycle ({' → '.join(seen)})")
            seen.append(lead)
            scale, offset = scale * m, scale * o + offset
            cur = jmap[lead]
        return cur.name, scale, offset

    moving = [joint_of[n] for n in order[1:] if joint_of[n].kind != "fixed"]
    driver = {j.name: resolve(j.name) for j in moving}
    position = {n: i for i, n in enumerate(order)}

    def drivers_to(link: str) -> set[str]:
        out = set()
        while link != base_name:
            j = joint_of[link]
            if j.kind != "fixed":
                lead = driver[j.name][0]
                if lead not in held:
                    out.add(lead)
            link = j.parent
        return out

    if ee_link is None:
        parents_of = {joint_of[n].parent for n in order[1:]}
        leaves = [n for n in order if n not in parents_of]
        moved = [n for n in leaves if drivers_to(n)]  # leaves behind a moving joint
        if len(moved) > 1:
            listed = ", ".join(repr(n) for n in moved[:4]) + (", ..." if len(moved) > 4 else "")
            raise InputError(
                f"{file}: the arm branches: {len(moved)} leaf links move with its joints "
                f"({listed}); pass ee_link (the end-effector link) to choose one"
            )
        ee = moved[0] if moved else order[-1]
    else:
        if not isinstance(ee_link, str) or ee_link not in links:
            raise _validate.fail("ee_link", "the name of a link", ee_link)
        if ee_link not in kept:
            raise _validate.fail("ee_link", f"a link {below}", ee_link)
        ee = ee_link
    config = sorted(drivers_to(ee), key=lambda n: position[jmap[n].child])

    def limits(j: _Joint) -> tuple[float, float]:
        if j.kind == "continuous":
            return -robot.continuous_range, robot.continuous_range
        return j.lower, j.upper

    def rest_value(name: str) -> float:
        if name in held:
            return held[name]
        lo, hi = limits(jmap[name])
        return min(max(0.0, lo), hi)

    robot.link_names = tuple(order)
    index = position
    L = len(order)
    parents = np.full(L, -1, dtype=np.int64)
    xyz = np.zeros((L, 3))
    rpy = np.zeros((L, 3))
    axes = np.zeros((L, 3))
    kinds = np.zeros(L, dtype=np.int64)
    dof_index = np.full(L, -1, dtype=np.int64)
    held_v = np.zeros(L)
    scale_v = np.ones(L)
    xyz[0] = base
    dof_of = {n: k for k, n in enumerate(config)}
    robot.held_values = {}
    # links rigidly attached to each other (fixed or held joints) form one group
    group = list(range(L))
    for i, name in enumerate(order[1:], start=1):
        j = joint_of[name]
        parents[i] = index[j.parent]
        xyz[i], rpy[i], axes[i] = j.xyz, j.rpy, j.axis
        kinds[i] = _KINDS[j.kind]
        if kinds[i] == _FIXED:
            group[i] = group[parents[i]]
            continue
        lead, s, o = driver[j.name]
        if lead in dof_of:
            dof_index[i], scale_v[i], held_v[i] = dof_of[lead], s, o
        else:
            held_v[i] = s * rest_value(lead) + o
            robot.held_values[j.name] = float(held_v[i])
            group[i] = group[parents[i]]
    robot.joint_names = tuple(config)
    robot._held = held  # the holds named by the caller
    robot.base_link = base_name
    robot.mimic = {j.name: j.mimic for j in moving if j.mimic is not None}
    robot.continuous_joints = tuple(n for n in config if jmap[n].kind == "continuous")
    robot._root_link = roots[0]
    robot.lower = np.array([limits(jmap[n])[0] for n in config], dtype=np.float64)
    robot.upper = np.array([limits(jmap[n])[1] for n in config], dtype=np.float64)
    follows = bool(np.any((dof_index >= 0) & ((scale_v != 1.0) | (held_v != 0.0))))
    args = (parents, xyz, rpy, axes, kinds, dof_index, held_v, robot.lower, robot.upper)
    try:
        if follows:
            robot._chain = _core.KinematicChain(*args, scale_v)
        else:
            robot._chain = _core.KinematicChain(*args)
    except InputError as e:  # e.g. a moving joint with a zero axis
        raise InputError(f"{file}: {e}") from None
    except TypeError:  # an extension built before mimic joints were supported
        raise InputError(
            f"{file}: mimic joints need a newer mace._core (rebuild the extension)"
        ) from None
    robot._parents = parents
    robot._group = np.array(group, dtype=np.int64)
    robot._links_xml = {n: links[n] for n in order}
    # degenerate or unreadable primitives are refused now, naming the file and link
    # (meshes are read, and checked, when the collision geometry is first needed)
    for name, el in robot._links_xml.items():
        robot._collision_vertices(name, el, meshes=False)
    robot.ee_link = ee
    robot._ee_index = index[ee]
    robot._extra_exclusions = tuple(adjacent_exclusions)
    for a, b in robot._extra_exclusions:
        if a not in index or b not in index:
            raise _validate.fail("adjacent_exclusions", "pairs of link names", (a, b))
    robot.disabled_collisions = None
    if disabled_collisions is not None:
        matrix = as_matrix(disabled_collisions)
        matrix.check_links(robot.link_names)
        robot.disabled_collisions = matrix
