"""The grasp task's observation: :class:`Contacts`, read from and written to contacts
files (JSON; YAML with the same keys is read too)::

    {
      "fingers": "default",            # optional: "default" (the default), "ood",
                                       #   or [[dx, dy, dz], ...], one direction per finger
      "radius": 0.04,                  # optional: finger radius > 0 (default 0.04)
      "contacts": [[x, y, z], null, ...]   # one entry per finger, null where it missed
    }

or, instead of ``"contacts"``, ``"depths": [d, null, ...]`` — the depth of each finger's
contact along its axis, null where it missed (exactly one of the two). Depth is the one of
:func:`mace.scoring.finger_contacts`: ``depth_f = c_f · d_f`` with ``d_f`` the unit direction
(the signed position of the contact along the finger's axis, negative before the origin),
so a file of contacts and one of their depths make the same observation. A contact must lie
within ``radius`` of its finger's axis (the simulator's fingers touch nothing farther).

Every problem with a file raises :class:`mace.errors.ObservationError` naming the file
and the field.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mace import _validate
from mace._arrays import bool_array, float_array
from mace._documents import (
    _bad,
    _check_keys,
    _from_input_error,
    _load_document,
    _number,
    _numbers,
    _show,
)
from mace._fingers import DEFAULT_FINGERS, OOD_FINGERS, finger_layout
from mace.errors import InputError, ObservationError

__all__ = ["Contacts", "read_contacts", "write_contacts"]


@dataclass(frozen=True)
class Contacts:
    """Where the F fingers of a grasp touched the object: the grasping task's observation.

    Attributes:
        directions: ``(F, 3)`` float64 unit finger directions (as
            :func:`mace.tasks.grasp.finger_layout` makes them).
        radius: the finger radius.
        depth: ``(F,)`` float64 depth of each contact along its finger's axis,
            ``c_f · d_f`` as :func:`mace.scoring.finger_contacts` reports it; NaN for misses.
        hit: ``(F,)`` bool, whether each finger touched.
        contacts: ``(F, 3)`` float64 contact points, NaN for misses. For an observation of
            depths only (``measured`` False) these are the points ``depth_f · d_f`` on the
            axes, not measured points.
        measured: whether ``contacts`` were observed (False: derived from depths).

    Build one with :meth:`from_arrays` or read it with :func:`read_contacts`; the arrays are
    read-only.
    """

    directions: np.ndarray
    radius: float
    depth: np.ndarray
    hit: np.ndarray
    contacts: np.ndarray
    measured: bool = True

    @property
    def fingers(self) -> int:
        """Number of fingers F."""
        return int(self.directions.shape[0])

    @classmethod
    def from_arrays(
        cls,
        fingers: str | Any = "default",
        radius: float = 0.04,
        contacts: Any | None = None,
        depth: Any | None = None,
        hit: Any | None = None,
    ) -> Contacts:
        """Contacts from contact points or from depths (exactly one of the two).

        Args:
            fingers: ``"default"``, ``"ood"`` or an ``(F, 3)`` array of directions (as for
                :class:`mace.tasks.GraspTask`).
            radius: finger radius > 0.
            contacts: ``(F, 3)`` contact points, a NaN row where a finger missed; each must
                lie within ``radius`` of its finger's axis.
            depth: ``(F,)`` depths along the axes, NaN where a finger missed.
            hit: optional ``(F,)`` bool; where False the finger missed whatever the
                contacts / depth say there, where True they must be finite. Default: hit
                where the contact / depth is finite.

        Raises:
            InputError: a message starting with the argument's name (``contacts[2]: ...``).
        """
        d = finger_layout(fingers)
        if not isinstance(fingers, str):
            # directions already of unit length are kept bit for bit (finger_layout would
            # renormalise them, off by an ulp), so that a written observation reads back
            # with the very directions it was written with
            raw, _ = float_array(fingers, "fingers", dtype=np.dtype(np.float64))
            with np.errstate(over="ignore", under="ignore"):
                unit = np.abs(np.linalg.norm(raw, axis=1) - 1.0) < 1e-12
            d[unit] = raw[unit]
        r = _validate.positive_real("radius", radius)
        f = d.shape[0]
        if (contacts is None) == (depth is None):
            got = "both" if contacts is not None else "neither"
            raise _validate.fail("contacts", "exactly one of contacts or depth", got)
        # the unit directions exactly as the Rust core normalises them, so that depths from
        # contact points equal the ones finger_contacts reports to the last bit
        n = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
        du = d / n[:, None]
        if contacts is not None:
            c, _ = float_array(contacts, "contacts", dtype=np.dtype(np.float64))
            if c.shape != (f, 3):
                raise _validate.fail("contacts", f"shape ({f}, 3), one row per finger", c.shape)
            c = c.copy()
            h = _hits(hit, f, np.isfinite(c).all(axis=1))
            c[~h] = np.nan
            for i in np.flatnonzero(h):
                if not np.isfinite(c[i]).all():
                    raise _validate.fail(
                        f"contacts[{i}]", "3 finite numbers (a finger that hit)", c[i].tolist()
                    )
            depth_arr = c[:, 0] * du[:, 0] + c[:, 1] * du[:, 1] + c[:, 2] * du[:, 2]
            depth_arr[~h] = np.nan
            off = np.linalg.norm(np.nan_to_num(c - depth_arr[:, None] * du), axis=1)
            for i in np.flatnonzero(h & (off > r * (1 + 1e-6) + 1e-9)):
                raise _validate.fail(
                    f"contacts[{i}]",
                    f"a point at most the radius {r:g} from finger {i}'s axis "
                    f"(this one is {off[i]:.3g} from it)",
                    c[i].tolist(),
                )
            measured = True
        else:
            depth_arr, _ = float_array(depth, "depth", dtype=np.dtype(np.float64))
            if depth_arr.shape != (f,):
                raise _validate.fail(
                    "depth", f"shape ({f},), one depth per finger", depth_arr.shape
                )
            depth_arr = depth_arr.copy()
            h = _hits(hit, f, np.isfinite(depth_arr))
            depth_arr[~h] = np.nan
            for i in np.flatnonzero(h):
                if not math.isfinite(depth_arr[i]):
                    raise _validate.fail(
                        f"depth[{i}]", "a finite number (a finger that hit)", float(depth_arr[i])
                    )
            c = depth_arr[:, None] * du
            measured = False
        for a in (d, depth_arr, h, c):
            a.setflags(write=False)
        return cls(directions=d, radius=r, depth=depth_arr, hit=h, contacts=c, measured=measured)


def _hits(hit: Any | None, f: int, default: np.ndarray) -> np.ndarray:
    if hit is None:
        return default.copy()
    h = bool_array(hit, "hit")
    if h.shape != (f,):
        raise _validate.fail("hit", f"shape ({f},), one per finger", h.shape)
    return h.copy()


def read_contacts(path: str | Path) -> Contacts:
    """Read an observed grasp (see the module doc for the format) as :class:`Contacts`.

    Raises:
        ObservationError: a missing or malformed file, naming the field
            (``contacts.json: contacts[2]: expected 3 finite numbers or null, got [1, 2]``).
    """
    path = Path(path)
    doc, is_yaml = _load_document(path)
    _check_keys(path, doc, ("fingers", "radius", "contacts", "depths"))
    fingers: Any = doc.get("fingers", "default")
    if isinstance(fingers, str):
        if fingers not in ("default", "ood"):
            raise _bad(
                path, "fingers", "'default', 'ood' or a list of [dx, dy, dz]", _show(fingers)
            )
    elif isinstance(fingers, list) and fingers:
        fingers = [_numbers(path, f"fingers[{i}]", v, 3, is_yaml) for i, v in enumerate(fingers)]
        for i, v in enumerate(fingers):
            if not any(v):
                raise _bad(path, f"fingers[{i}]", "a direction of nonzero length", _show(v))
    else:
        raise _bad(path, "fingers", "'default', 'ood' or a list of [dx, dy, dz]", _show(fingers))
    nf = finger_layout(fingers).shape[0] if isinstance(fingers, str) else len(fingers)
    radius = doc.get("radius", 0.04)
    r = _number(radius, is_yaml)
    if r is None or r <= 0:
        raise _bad(path, "radius", "a finite number > 0", _show(radius))
    has_c, has_d = "contacts" in doc, "depths" in doc
    if has_c == has_d:
        got = "both" if has_c else "neither"
        raise _bad(path, "contacts", "exactly one of the fields contacts or depths", got)
    key = "contacts" if has_c else "depths"
    entries = doc[key]
    if not isinstance(entries, list) or len(entries) != nf:
        got = f"a list of {len(entries)}" if isinstance(entries, list) else _show(entries)
        raise _bad(path, key, f"a list of {nf} entries (one per finger)", got)
    try:
        if has_c:
            pts = np.full((nf, 3), np.nan)
            for i, v in enumerate(entries):
                if v is not None:
                    pts[i] = _numbers(path, f"contacts[{i}]", v, 3, is_yaml, " or null")
            return Contacts.from_arrays(fingers, r, contacts=pts)
        depth = np.full(nf, np.nan)
        for i, v in enumerate(entries):
            if v is not None:
                x = _number(v, is_yaml)
                if x is None:
                    raise _bad(path, f"depths[{i}]", "a finite number or null", _show(v))
                depth[i] = x
        return Contacts.from_arrays(fingers, r, depth=depth)
    except ObservationError:
        raise
    except InputError as e:
        raise _from_input_error(path, e) from None


def write_contacts(path: str | Path, contacts: Contacts) -> Path:
    """Write :class:`Contacts` as the JSON :func:`read_contacts` reads (``.json``).

    Measured contacts are written as ``"contacts"``, depth-only observations as ``"depths"``;
    the layout as ``"default"`` / ``"ood"`` when it is one of them. Floats are written in
    full (``repr``), so the file reads back to the same arrays. Returns the path.
    """
    if not isinstance(contacts, Contacts):
        raise _validate.fail("contacts", "a mace.data.Contacts", type(contacts).__name__)
    path = Path(path)
    if path.suffix.lower() != ".json":
        raise _validate.fail("path", "a file ending in .json", str(path))
    d = contacts.directions
    fingers: Any = d.tolist()
    if d.shape == DEFAULT_FINGERS.shape and np.array_equal(d, DEFAULT_FINGERS):
        fingers = "default"
    elif d.shape == OOD_FINGERS.shape and np.array_equal(d, OOD_FINGERS):
        fingers = "ood"
    doc: dict[str, Any] = {"fingers": fingers, "radius": contacts.radius}
    if contacts.measured:
        doc["contacts"] = [
            c.tolist() if h else None for c, h in zip(contacts.contacts, contacts.hit, strict=True)
        ]
    else:
        doc["depths"] = [
            float(x) if h else None for x, h in zip(contacts.depth, contacts.hit, strict=True)
        ]
    key = "contacts" if contacts.measured else "depths"
    head = ",\n".join(f"  {json.dumps(k)}: {json.dumps(v)}" for k, v in doc.items() if k != key)
    rows = ",\n".join(f"    {json.dumps(v)}" for v in doc[key])
    path.write_text(f"{{\n{head},\n  {json.dumps(key)}: [\n{rows}\n  ]\n}}\n", encoding="utf-8")
    return path


# named by mace.data.io, which re-exports it (where it was first defined): pickles and
# digests of it stay the same
Contacts.__module__ = "mace.data.io"
