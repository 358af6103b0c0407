"""A virtual depth camera, and depth images read from files: observations like a real sensor.

A depth camera sees an object from one side. :func:`depth_view` renders what a
:class:`Camera` sees of a triangle mesh — the depth image and the partial cloud it measures —
by ray casting in the Rust core (parry's BVH, the machinery of the grasp domain's finger
contacts, one call per image, the GIL released); :func:`read_depth` reads a real one from a
16-bit PNG or an ``.npy`` with its intrinsics in JSON. Either is a :class:`DepthView`, the
observation of :class:`mace.tasks.ViewTask`.

Camera convention (OpenCV). The camera frame has **x to the right** of the image, **y down**
and **z forward** along the optical axis. A camera-frame point ``(x, y, z)``, ``z > 0``,
projects to ``u = fx·x/z + cx`` (column) and ``v = fy·y/z + cy`` (row); pixel ``(row r,
column c)`` is centred on ``u = c, v = r``. The pose maps camera to world,
``p_world = R·p_camera + position``, ``R`` the rotation of the unit quaternion
``quaternion = (x, y, z, w)`` (scalar last, as PyBullet and SciPy write it). A depth image
holds the **z-depth** of each pixel (the camera-frame z of the surface point seen through
the pixel's centre, not the ray's length), in metres; a pixel with no return holds NaN (0 in
a file). Units are the mesh's (metres for a metric mesh).

Noise. ``Camera(noise=σ)`` adds independent Gaussian noise of standard deviation σ (metres)
to the depth of every pixel with a return (seeded by ``Camera.seed``: the same camera, the
same noisy image); the cloud is back-projected from the noisy depth.

Depth files (:func:`read_depth`). ``image`` is a 16-bit single-channel PNG of raw sensor
values (metres = value × ``depth_scale``; 0 is no return) or an ``.npy`` 2-D float or
integer array (in metres unless ``depth_scale`` says otherwise; 0, NaN and negative values
are no return). The camera file is JSON::

    {
      "fx": 525.0, "fy": 525.0,          # focal lengths in pixels, > 0
      "cx": 319.5, "cy": 239.5,          # principal point in pixels
      "depth_scale": 0.001,              # metres per unit of the image (RealSense: 0.001;
                                         #   required for a PNG, default 1 for an .npy)
      "width": 640, "height": 480,       # optional: checked against the image
      "position": [0.0, 0.0, 0.0],       # optional camera pose, world frame (default: the
      "quaternion": [0.0, 0.0, 0.0, 1.0],  #   camera frame is the world frame); x, y, z, w
      "max_depth": 4.0                   # optional: farther values are no return
    }

Files are hostile until checked: only regular files of bounded size are read (64 MiB for a
PNG, 1 GiB for an ``.npy``, 1 MiB for the JSON), the PNG's size is checked from its header
before it is decoded (at most :data:`MAX_PIXELS` pixels, :data:`MAX_SIDE` a side), the
``.npy`` header is parsed without numpy evaluating anything and read with
``allow_pickle=False``; unknown JSON fields are refused. Every problem is an
:class:`mace.errors.ObservationError` naming the file and the field.
"""

from __future__ import annotations

import io
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mace import _files, _validate
from mace.errors import InputError, ObservationError

__all__ = [
    "MAX_PIXELS",
    "MAX_SIDE",
    "Camera",
    "DepthView",
    "depth_view",
    "read_depth",
    "write_depth",
]

#: The most pixels of one depth image (the Rust core's bound too).
MAX_PIXELS = 1 << 26
#: The most pixels along one side of a depth image.
MAX_SIDE = 1 << 16
#: The largest depth PNG :func:`read_depth` reads (bytes).
MAX_PNG_BYTES = 64 << 20
#: The largest depth ``.npy`` :func:`read_depth` reads (bytes).
MAX_NPY_BYTES = 1 << 30
#: The largest camera JSON :func:`read_depth` reads (bytes).
MAX_CAMERA_BYTES = 1 << 20

_CAMERA_KEYS = (
    "fx",
    "fy",
    "cx",
    "cy",
    "depth_scale",
    "width",
    "height",
    "position",
    "quaternion",
    "max_depth",
)


def _unit_quaternion(q: Any) -> np.ndarray:
    q = _validate.vector("quaternion", q, 4)
    big = float(np.max(np.abs(q)))
    if big == 0.0:
        raise _validate.fail("quaternion", "a non-zero quaternion (x, y, z, w)", q.tolist())
    q = q / big
    return q / np.linalg.norm(q)


def _rotation(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _quaternion_of(r: np.ndarray) -> np.ndarray:
    """The unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    t = np.trace(r)
    if t > 0:
        s = 2.0 * math.sqrt(t + 1.0)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0, 0.0, 0.0, (r[k, j] - r[j, k]) / s]
        q[i] = s / 4
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
    out = np.asarray(q, dtype=np.float64)
    return out / np.linalg.norm(out)


@dataclass(frozen=True)
class Camera:
    """A pinhole depth camera: intrinsics, resolution, pose and depth noise.

    The conventions (OpenCV axes, camera-to-world pose, z-depth) are the module doc's.

    Attributes:
        fx, fy: focal lengths in pixels, finite and > 0.
        cx, cy: principal point in pixels (finite).
        width, height: image size in pixels, each in [1, :data:`MAX_SIDE`], at most
            :data:`MAX_PIXELS` in all.
        position: (3,) the camera's centre in the world.
        quaternion: (4,) camera-to-world rotation ``(x, y, z, w)``, normalised here.
        noise: standard deviation (metres, ≥ 0) of the Gaussian depth noise of
            :func:`depth_view`.
        seed: seed of that noise (an integer ≥ 0).

    Bad values raise :class:`mace.InputError` naming the attribute.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    position: Any = (0.0, 0.0, 0.0)
    quaternion: Any = (0.0, 0.0, 0.0, 1.0)
    noise: float = 0.0
    seed: int = 0
    rotation: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "fx", _validate.positive_real("fx", self.fx))
        put(self, "fy", _validate.positive_real("fy", self.fy))
        put(self, "cx", _validate.finite_real("cx", self.cx))
        put(self, "cy", _validate.finite_real("cy", self.cy))
        for name in ("width", "height"):
            put(self, name, _validate.int_in(name, getattr(self, name), 1, MAX_SIDE))
        if self.width * self.height > MAX_PIXELS:
            raise _validate.fail(
                "width", f"width × height ≤ {MAX_PIXELS}", f"{self.width} × {self.height}"
            )
        position = _validate.vector("position", self.position, 3)
        quaternion = _unit_quaternion(self.quaternion)
        position.setflags(write=False)
        quaternion.setflags(write=False)
        rotation = _rotation(quaternion)
        rotation.setflags(write=False)
        put(self, "position", position)
        put(self, "quaternion", quaternion)
        put(self, "rotation", rotation)
        put(self, "noise", _validate.nonneg_real("noise", self.noise))
        put(self, "seed", _validate.nonneg_int("seed", self.seed))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Camera):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(tuple(map(str, self.to_dict().values())))

    @classmethod
    def look_at(
        cls,
        eye: Any,
        target: Any = (0.0, 0.0, 0.0),
        up: Any = (0.0, 0.0, 1.0),
        *,
        width: int = 160,
        height: int = 120,
        fx: float | None = None,
        fy: float | None = None,
        cx: float | None = None,
        cy: float | None = None,
        fov: float = 60.0,
        noise: float = 0.0,
        seed: int = 0,
    ) -> Camera:
        """A camera at ``eye`` whose optical axis points at ``target``, with ``up`` (world)
        towards the top of the image (camera −y). Without ``fx`` / ``fy`` both come from the
        horizontal field of view ``fov`` (degrees): ``fx = fy = (width / 2) / tan(fov / 2)``;
        the principal point defaults to the image centre ``((width − 1) / 2, (height − 1) /
        2)``. ``up`` parallel to the line of sight, or ``eye == target``, is refused."""
        eye = _validate.vector("eye", eye, 3)
        target = _validate.vector("target", target, 3)
        up = _validate.vector("up", up, 3)
        forward = target - eye
        n = float(np.linalg.norm(forward))
        if not n > 0.0 or not math.isfinite(n):
            raise _validate.fail("target", "a point other than eye", target.tolist())
        z = forward / n
        x = np.cross(z, up)
        nx = float(np.linalg.norm(x))
        if not nx > 1e-9 * max(float(np.linalg.norm(up)), 1e-300):
            raise _validate.fail("up", "a direction not parallel to the line of sight", up.tolist())
        x = x / nx
        y = np.cross(z, x)
        r = np.stack([x, y, z], axis=1)  # columns: the camera's axes in the world
        width = _validate.int_in("width", width, 1, MAX_SIDE)
        height = _validate.int_in("height", height, 1, MAX_SIDE)
        if fx is None or fy is None:
            fov = _validate.real_in("fov", fov, 0.0, 180.0, lo_open=True, hi_open=True)
            f = (width / 2) / math.tan(math.radians(fov) / 2)
            fx = f if fx is None else fx
            fy = f if fy is None else fy
        return cls(
            fx=fx,
            fy=fy,
            cx=(width - 1) / 2 if cx is None else cx,
            cy=(height - 1) / 2 if cy is None else cy,
            width=width,
            height=height,
            position=eye,
            quaternion=_quaternion_of(r),
            noise=noise,
            seed=seed,
        )

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        """``(fx, fy, cx, cy)``."""
        return (self.fx, self.fy, self.cx, self.cy)

    def to_camera(self, points: Any) -> np.ndarray:
        """World points (..., 3) in the camera frame (float64)."""
        p = np.asarray(points, dtype=np.float64)
        return (p - self.position) @ self.rotation

    def backproject(self, depth: Any) -> np.ndarray:
        """The world points (n, 3) float64 of the pixels of a depth image ``(height, width)``
        with a return (finite, > 0), row by row."""
        d = np.asarray(depth, dtype=np.float64)
        if d.shape != (self.height, self.width):
            raise _validate.fail_shape(
                "depth", f"shape (height, width) = ({self.height}, {self.width})", d.shape
            )
        rows, cols = np.nonzero(np.isfinite(d) & (d > 0))
        z = d[rows, cols]
        cam = np.stack([(cols - self.cx) / self.fx * z, (rows - self.cy) / self.fy * z, z], 1)
        return cam @ self.rotation.T + self.position

    def to_dict(self) -> dict[str, Any]:
        """The camera as JSON-ready values (the keys of the camera file, plus noise, seed)."""
        return {
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
            "position": self.position.tolist(),
            "quaternion": self.quaternion.tolist(),
            "noise": self.noise,
            "seed": self.seed,
        }

    def _core_args(self) -> tuple[list[float], list[float], list[float]]:
        return list(self.intrinsics), self.position.tolist(), self.quaternion.tolist()


@dataclass(frozen=True, eq=False)
class DepthView:
    """What a depth camera measured: the observation of :class:`mace.tasks.ViewTask`.

    Attributes:
        depth: (height, width) float32 z-depth in metres, NaN where there is no return.
        points: (n, 3) float32, the pixels with a return back-projected into the world frame.
        camera: the :class:`Camera` (its pose places ``points`` in the world).
    """

    depth: np.ndarray = field(repr=False)
    points: np.ndarray = field(repr=False)
    camera: Camera

    def __repr__(self) -> str:
        c = self.camera
        return f"DepthView({c.width}×{c.height}, {len(self.points)} points)"


def _mesh_arrays(mesh: Any) -> tuple[np.ndarray, np.ndarray]:
    """(vertices float64 (V, 3), faces uint32 (T, 3)) of a trimesh-like mesh or a tuple."""
    if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        v, f = mesh.vertices, mesh.faces
    elif isinstance(mesh, tuple) and len(mesh) == 2:
        v, f = mesh
    else:
        raise _validate.fail(
            "mesh", "a trimesh.Trimesh or a (vertices, faces) tuple", type(mesh).__name__
        )
    from mace._arrays import float_array
    from mace.scoring import _faces

    v, _ = float_array(v, "vertices", dtype=np.dtype(np.float64))
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        raise _validate.fail_shape("vertices", "shape (V, 3) with V ≥ 1", v.shape)
    if not np.all(np.isfinite(v)):
        raise _validate.fail("vertices", "finite coordinates", "NaN or inf")
    f = _faces(f, v.shape[0])
    if f.shape[0] == 0:
        raise _validate.fail_shape("faces", "shape (T, 3) with T ≥ 1", f.shape)
    return np.ascontiguousarray(v), f


def _noisy(depth: np.ndarray, camera: Camera) -> np.ndarray:
    if camera.noise == 0.0:
        return depth
    hit = np.isfinite(depth)
    rng = np.random.default_rng(camera.seed)
    out = depth.copy()
    out[hit] += rng.normal(0.0, camera.noise, size=int(hit.sum()))
    out[out <= 0] = np.nan  # noise cannot put a return behind the camera
    return out


def depth_view(mesh: Any, camera: Camera) -> DepthView:
    """Render what ``camera`` sees of a triangle mesh: its depth image and partial cloud.

    One ray through the centre of every pixel is cast against the mesh (both faces of every
    triangle count) in the Rust core — parry's BVH in float32 on the mesh centred and scaled
    to unit size, rows of the image in parallel, the GIL released; the depth is the z, in
    the camera frame, of the first hit (module doc). Then ``camera.noise`` is added and the
    pixels with a return are back-projected into the world frame.

    Args:
        mesh: a ``trimesh.Trimesh`` (anything with ``vertices`` and ``faces``) or a
            ``(vertices (V, 3), faces (T, 3))`` tuple.
        camera: the :class:`Camera`.

    Returns:
        a :class:`DepthView` (depth NaN where no ray hit; possibly no points at all when the
        mesh is out of sight).

    Raises:
        InputError: not a mesh, NaN/inf vertices, faces indexing missing vertices, an empty
            mesh, not a :class:`Camera`.
    """
    from mace import _core

    if not isinstance(camera, Camera):
        raise _validate.fail("camera", "a mace.data.Camera", type(camera).__name__)
    v, f = _mesh_arrays(mesh)
    intr, pos, quat = camera._core_args()
    depth = _core.depth_render(v, f, intr, camera.width, camera.height, pos, quat)
    depth = _noisy(depth, camera).astype(np.float32)
    # the cloud is the float32 image's (as read_depth would give it back from an .npy)
    points = camera.backproject(depth).astype(np.float32)
    return DepthView(depth=depth, points=points, camera=camera)


# --- files ----------------------------------------------------------------------------------


def _bad(path: Path, where: str | None, expected: str, got: str) -> ObservationError:
    from mace._documents import _bad as bad

    return bad(path, where, expected, got)


def _read(path: Path, limit: int) -> bytes:
    from mace._documents import _read_file

    return _read_file(path, limit)


def _read_camera(path: Path) -> dict[str, Any]:
    from mace._documents import _check_keys, _number, _numbers, _problem

    if path.suffix.lower() != ".json":
        raise _bad(path, None, "a camera file ending in .json", repr(path.suffix))
    try:
        doc = _files.parse_json(_files.read_text(path, MAX_CAMERA_BYTES))
    except _files.FileProblem as e:
        raise _problem(path, e) from None
    if not isinstance(doc, dict):
        raise _bad(path, None, "a JSON object at the top level", type(doc).__name__)
    _check_keys(path, doc, _CAMERA_KEYS)
    out: dict[str, Any] = {}
    for key in ("fx", "fy", "cx", "cy", "depth_scale", "max_depth"):
        if key not in doc:
            continue
        value = _number(doc[key], False)
        positive = key != "cx" and key != "cy"
        if value is None or (positive and not value > 0):
            what = "a finite number > 0" if positive else "a finite number"
            raise _bad(path, key, what, repr(doc[key])[:60])
        out[key] = value
    for key in ("fx", "fy", "cx", "cy"):
        if key not in out:
            raise _bad(path, key, "a finite number", "nothing (the field is missing)")
    for key in ("width", "height"):
        if key in doc:
            value = doc[key]
            if type(value) is not int or not 1 <= value <= MAX_SIDE:
                raise _bad(path, key, f"an integer in [1, {MAX_SIDE}]", repr(value)[:60])
            out[key] = value
    if "position" in doc:
        out["position"] = _numbers(path, "position", doc["position"], 3, False)
    if "quaternion" in doc:
        q = _numbers(path, "quaternion", doc["quaternion"], 4, False, " (x, y, z, w)")
        if not any(q):
            raise _bad(path, "quaternion", "a non-zero quaternion (x, y, z, w)", repr(q))
        out["quaternion"] = q
    return out


def _read_png(path: Path) -> np.ndarray:
    from PIL import Image

    data = _read(path, MAX_PNG_BYTES)
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise _bad(path, None, "a PNG image", "a file without the PNG signature")
    if len(data) < 24 or data[12:16] != b"IHDR":
        raise _bad(path, None, "a PNG image starting with its IHDR chunk", "none")
    # the size the header claims, bounded before anything is decoded
    w, h = struct.unpack(">II", data[16:24])
    if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE and w * h <= MAX_PIXELS):
        raise _bad(
            path, "size", f"at most {MAX_SIDE} pixels a side, {MAX_PIXELS} in all", f"{w} × {h}"
        )
    try:
        with Image.open(io.BytesIO(data), formats=["PNG"]) as im:
            if im.size != (w, h):
                raise _bad(path, "size", f"the IHDR's {w} × {h}", f"{im.size}")
            if im.mode not in ("I;16", "I;16B", "I;16L", "I"):
                raise _bad(path, "mode", "a 16-bit single-channel (grayscale) PNG", im.mode)
            arr = np.asarray(im)
    except ObservationError:
        raise
    except Exception as e:  # PIL's decoding errors (truncated data, bad chunks, bombs)
        raise _bad(path, None, "a readable PNG", f"{type(e).__name__}: {e}") from None
    if arr.shape != (h, w):
        raise _bad(path, "size", f"a ({h}, {w}) single-channel image", f"shape {arr.shape}")
    if arr.dtype.kind not in "iu" or (arr.size and (arr.min() < 0 or arr.max() > 65535)):
        raise _bad(path, "mode", "16-bit values (0 to 65535)", f"dtype {arr.dtype}")
    return arr.astype(np.float64)


def _read_npy_image(path: Path) -> np.ndarray:
    from mace.data.io import npy_header, npy_load

    data = _read(path, MAX_NPY_BYTES)
    dtype, shape, start = npy_header(path, data)
    if len(shape) == 3 and shape[2] == 1:
        pass  # (H, W, 1): one channel
    elif len(shape) != 2:
        raise _bad(path, "array", "a 2-D (height, width) depth array", f"shape {shape}")
    h, w = shape[0], shape[1]
    if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE and w * h <= MAX_PIXELS):
        raise _bad(
            path, "array", f"at most {MAX_SIDE} pixels a side, {MAX_PIXELS} in all",
            f"shape {shape}",
        )  # fmt: skip
    return npy_load(path, data, dtype, shape, start).reshape(h, w).astype(np.float64)


def read_depth(image: str | Path, camera: str | Path) -> DepthView:
    """A depth image and its camera file as a :class:`DepthView` (formats: the module doc).

    Args:
        image: a 16-bit single-channel ``.png`` (raw units, × ``depth_scale``; 0 = no
            return) or a 2-D ``.npy`` (metres, or × ``depth_scale`` when given).
        camera: the camera's ``.json`` (fx, fy, cx, cy, depth_scale, optional width /
            height, pose and max_depth).

    Raises:
        ObservationError: a missing, unreadable, oversized or malformed file, naming it and
            the field; an image with no pixel with a return.
    """
    image, camera = Path(image), Path(camera)
    cam = _read_camera(camera)
    suffix = image.suffix.lower()
    if suffix == ".png":
        if "depth_scale" not in cam:
            raise _bad(
                camera, "depth_scale", "metres per unit of the PNG (e.g. 0.001 for mm)",
                "nothing (the field is missing)",
            )  # fmt: skip
        raw = _read_png(image)
    elif suffix == ".npy":
        raw = _read_npy_image(image)
    else:
        raise _bad(image, None, "a depth image ending in .png or .npy", repr(image.suffix))
    depth = raw * cam.get("depth_scale", 1.0)
    h, w = depth.shape
    for key, n in (("width", w), ("height", h)):
        if key in cam and cam[key] != n:
            raise _bad(camera, key, f"the image's {key}, {n} ({image.name})", str(cam[key]))
    valid = np.isfinite(depth) & (depth > 0)
    if "max_depth" in cam:
        valid &= depth <= cam["max_depth"]
    if not valid.any():
        raise _bad(image, None, "a depth image with at least one return", "none (all 0 or NaN)")
    depth = np.where(valid, depth, np.nan)
    try:
        c = Camera(
            fx=cam["fx"],
            fy=cam["fy"],
            cx=cam["cx"],
            cy=cam["cy"],
            width=w,
            height=h,
            position=cam.get("position", (0.0, 0.0, 0.0)),
            quaternion=cam.get("quaternion", (0.0, 0.0, 0.0, 1.0)),
        )
    except InputError as e:
        from mace._documents import _from_input_error

        raise _from_input_error(camera, e) from None
    points = c.backproject(depth).astype(np.float32)
    return DepthView(depth=depth.astype(np.float32), points=points, camera=c)


def write_depth(path: str | Path, depth: Any, depth_scale: float = 0.001) -> Path:
    """Write a depth image ``(height, width)`` in metres (NaN: no return): a ``.png`` of
    16-bit units of ``depth_scale`` metres (rounded; 0 for no return; a depth beyond
    65535 units is refused) or an ``.npy`` of float32 metres. Returns the path."""
    path = Path(path)
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2 or d.size == 0:
        raise _validate.fail_shape("depth", "shape (height, width)", d.shape)
    valid = np.isfinite(d) & (d > 0)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        np.save(path, np.where(valid, d, np.nan).astype(np.float32), allow_pickle=False)
        return path
    if suffix != ".png":
        raise _validate.fail("path", "a file name ending in .png or .npy", str(path))
    from PIL import Image

    scale = _validate.positive_real("depth_scale", depth_scale)
    units = np.where(valid, np.rint(np.where(valid, d, 0.0) / scale), 0.0)
    if units.max() > 65535:
        raise _validate.fail(
            "depth", f"depths ≤ 65535 × depth_scale = {65535 * scale:g} m", float(d[valid].max())
        )
    Image.fromarray(units.astype(np.uint16)).save(path, format="PNG")
    return path
