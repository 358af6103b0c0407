"""Shipped pre-trained priors: ``mace.priors.load(name)`` always returns a :class:`mace.Model`.

Weights live in ``mace/priors/weights/`` inside the package. Each call returns a fresh model
(the file is read once per process and cached), so tuning one never changes another.

=========  ===================================================================================
name       model
=========  ===================================================================================
boxes      :class:`mace.models.LatentPriorVAE` over the point-cloud VAE trained on 10K
           procedural boxes (completion domain); reproduce with ``mace train boxes``.
airplanes  :class:`mace.models.LatentPriorVAE` over the point-cloud VAE trained on 4000
           procedural airplanes (grasping domain, σ_z = 0.2); ``mace train airplanes``.
objects    the point-cloud VAE trained on a fixed 900 of pybullet_data's 1000 ``random_urdfs``
           meshes (899 readable; ``mace train shapes --data <pybullet_data>/random_urdfs
           --metres-per-unit 0.015``, ``scripts/objects_training.md``); its
           ``metadata["convention"]`` is the data convention. ``--prior objects`` in the
           completion and grasp domains makes their held-out observations the 100 held-out
           objects (views or cuts; grasps on the meshes).
panda-ik   :class:`mace.models.AutoregressiveIK`, the Panda's inverse-kinematics prior trained
           on collision-free ``(q, ee(q))`` pairs (reach domain). It is conditional: pass the
           end-effector target at load time, ``load("panda-ik", target=(x, y, z))``, or later
           through its one documented method ``model.set_target(target)``. The base is at
           ``mace.robots.BASE_POSITION`` (the scenes') unless ``base_position=`` says
           otherwise; reproduce with ``mace train panda-ik``.
panda-pose The Panda's pose-conditioned IK prior (same robot: fingers open, hand
           ``panda_grasptarget``): ``load("panda-pose", target=(x, y, z),
           orientation=(qx, qy, qz, qw))`` or ``model.set_target(target, orientation)``
           (an xyzw quaternion of the hand); reproduce with ``mace train panda-pose``.
kuka-ik    The position IK prior of pybullet_data's ``kuka_iiwa/model.urdf`` (7 joints,
           hand ``lbr_iiwa_link_7``), its collision matrix made automatically; reproduce
           with ``mace train ik --urdf kuka_iiwa/model.urdf``.
=========  ===================================================================================

Shape priors of one's own objects: ``load(path)`` reads the point-cloud VAE file that
``mace train shapes --data DIR`` exported (``OUT/shapes.pt``; any ``mace-pointcloud-vae``
export) as a :class:`mace.models.LatentPriorVAE` whose ``metadata["convention"]`` is its data
convention (:func:`load_file`, :mod:`mace.data.folder`, ``docs/objects.md``).

IK priors of any arm: ``load(path)`` reads a weights file that ``mace train ik --urdf FILE``
exported (``OUT/ik.pt``) — the same keywords as the shipped ones (``target``,
``orientation`` for a pose prior, ``base_position``, and ``urdf``: refuse unless this URDF is
the one the prior was trained for). Every IK prior's ``metadata`` says what it was trained
for: ``metadata["robot"]`` (the URDF's file name, SHA-256 of its bytes and pybullet_data
path, ``ee_link``, ``base_link``, ``joint_names``, ``lower``, ``upper``, ``held``),
``metadata["condition"]`` (``"position"`` or ``"pose"``), ``metadata["collision_matrix"]``
(:meth:`mace.robots.CollisionMatrix.to_dict`) and ``metadata["training"]`` (held-out
log-likelihood, iterations, time). :func:`robot` builds that robot (``robot(model)``), with
the prior's collision matrix; given a URDF whose content or joints differ it refuses with an
:class:`~mace.errors.InputError` naming what differs.

Baselines that are not tunable priors (the grasping domain's CVAE) load from
:func:`mace.baselines.load`. Other modules register further priors with :func:`register`.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mace.errors import FormatError, InputError

#: Folder of the shipped weight files.
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"

_LOADERS: dict[str, Callable[..., Any]] = {}
#: Registered priors whose weights this release does not ship yet.
_UNSHIPPED: frozenset[str] = frozenset()


def register(name: str, loader: Callable[..., Any]) -> None:
    """Make ``load(name, **kwargs)`` call ``loader(**kwargs)``."""
    _LOADERS[name] = loader


def available() -> list[str]:
    """Names accepted by :func:`load`."""
    return sorted(_LOADERS)


def load(name: str | os.PathLike[str], **kwargs: Any) -> Any:
    """A fresh copy of the shipped prior ``name``, a :class:`mace.Model` (keyword arguments
    go to its loader).

    ``load("boxes" | "airplanes", proxy="latent" | "encoder")`` →
    :class:`mace.models.LatentPriorVAE` (frozen VAE, tunable latent prior starting at
    N(0, σ_z²)); ``load("panda-ik" | "kuka-ik", target=(x, y, z), base_position=None,
    urdf=None)`` and ``load("panda-pose", target=..., orientation=(qx, qy, qz, qw), ...)`` →
    :class:`mace.models.AutoregressiveIK` conditioned on the target (see :func:`load_ik`).
    ``name`` may also be the path of a weights file (a ``str`` ending in ``.pt`` or holding
    a ``/``, or a :class:`os.PathLike`; see :func:`load_file`): a shape prior (``mace train
    shapes``' ``OUT/shapes.pt``, or any point-cloud VAE export) with ``proxy`` and ``sigma``,
    or an IK prior (``mace train ik``'s ``OUT/ik.pt``) with the IK keywords.
    """
    if isinstance(name, os.PathLike) or (isinstance(name, str) and name not in _LOADERS and (
            name.endswith(".pt") or os.sep in name or "/" in name)):  # fmt: skip
        return load_file(name, **kwargs)
    if not isinstance(name, str):
        raise InputError(f"name: expected one of {available()} or a path, got {name!r}")
    try:
        loader = _LOADERS[name]
    except KeyError:
        hint = " (the CVAE baseline: mace.baselines.load)" if name.endswith("-cvae") else ""
        raise InputError(f"name: expected one of {available()}, got {name!r}{hint}") from None
    return loader(**kwargs)


@functools.cache
def read_file(filename: str, kind: str) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """``(config, state, metadata)`` of the shipped weights file ``filename`` of ``kind``
    (read once per process; callers must not modify what it returns)."""
    from mace import _files
    from mace._weights import read_weights

    if not _files.is_plain_name(filename):
        raise InputError(f"filename: expected a file name in {WEIGHTS_DIR}, got {filename!r}")
    path = WEIGHTS_DIR / filename
    if not path.exists():
        name = Path(filename).stem
        raise FileNotFoundError(
            f"{path} is missing: reinstall mace, or train the weights with `mace train {name} "
            f"--export {path}`"
            + (" (not shipped yet: see docs/grasping.md)" if name in _UNSHIPPED else "")
        )
    return read_weights(path, kind)


def load_vae(filename: str) -> Any:
    """The frozen :class:`mace.models.PointCloudVAE` stored in ``weights/filename``."""
    from mace._weights import build_model
    from mace.models.vae import WEIGHTS_KIND, PointCloudVAE

    config, state, metadata = read_file(filename, WEIGHTS_KIND)
    vae = build_model(PointCloudVAE, config, state, WEIGHTS_DIR / filename)
    vae.metadata = dict(metadata)
    vae.requires_grad_(False)
    return vae.eval()


def _load_boxes(proxy: str = "latent", sigma: float | None = None) -> Any:
    from mace.models.vae import LatentPriorVAE

    return LatentPriorVAE(load_vae("boxes.pt"), proxy=proxy, sigma=sigma)  # type: ignore[arg-type]


def _load_airplanes(proxy: str = "latent", sigma: float | None = None) -> Any:
    from mace.models.vae import LatentPriorVAE

    return LatentPriorVAE(load_vae("airplanes.pt"), proxy=proxy, sigma=sigma)  # type: ignore[arg-type]


def _load_objects(proxy: str = "latent", sigma: float | None = None) -> Any:
    from mace.models.vae import LatentPriorVAE

    vae = load_vae("objects.pt")
    model = LatentPriorVAE(vae, proxy=proxy, sigma=sigma)  # type: ignore[arg-type]
    model.metadata = getattr(vae, "metadata", {})
    return model


register("boxes", _load_boxes)
register("airplanes", _load_airplanes)
register("objects", _load_objects)


def load_file(path: str | os.PathLike[str], **kwargs: Any) -> Any:
    """The prior in the weights file ``path``, by the file's format:

    - a point-cloud VAE (``mace-pointcloud-vae``: ``mace train shapes``' ``OUT/shapes.pt``,
      ``mace train boxes|airplanes`` exports) → a fresh :class:`mace.models.LatentPriorVAE`
      (keywords ``proxy="latent" | "encoder"``, ``sigma``). Its ``metadata`` (also
      ``model.vae.metadata``) is the file's: for a ``mace train shapes`` prior,
      ``metadata["convention"]`` is the data convention (axes, centre, scale and units,
      points, the digest of the training files and split; :mod:`mace.data.folder`);
    - an autoregressive IK prior (``mace train ik``'s ``OUT/ik.pt``) → :func:`load_ik` with
      the IK keywords.

    Raises:
        FormatError: the file is missing, not a mace weights file of either kind, or damaged
            (naming the file and the entry).
        InputError: a keyword the prior does not take.
    """
    from mace._weights import build_model, read_weights
    from mace.models.vae import WEIGHTS_KIND, LatentPriorVAE, PointCloudVAE

    where = Path(path)
    config, state, metadata = read_weights(where, (WEIGHTS_KIND, IK_KIND))
    if not str(metadata.get("format", "")).startswith(f"mace-{WEIGHTS_KIND}/"):
        return load_ik(path=where, **kwargs)
    unknown = sorted(set(kwargs) - {"proxy", "sigma"})
    if unknown:
        raise InputError(f"{unknown[0]}: a point-cloud prior ({where}) takes only proxy and sigma")
    vae = build_model(PointCloudVAE, config, state, where)
    vae.metadata = dict(metadata, path=str(where))
    vae.requires_grad_(False)
    model = LatentPriorVAE(vae.eval(), **kwargs)
    model.metadata = vae.metadata
    return model


#: Kind tag of the autoregressive IK weights (format ``mace-autoregressive-ik/<version>``).
IK_KIND = "autoregressive-ik"

#: The shipped IK priors: name → weights file.
IK_PRIORS = {"panda-ik": "panda-ik.pt", "panda-pose": "panda-pose.pt", "kuka-ik": "kuka-ik.pt"}


def load_ik(
    filename: str | os.PathLike[str] = "panda-ik.pt",
    *,
    target: Any = None,
    orientation: Any = None,
    base_position: Any = None,
    urdf: Any = None,
    path: str | os.PathLike[str] | None = None,
) -> Any:
    """A fresh tunable :class:`~mace.models.AutoregressiveIK` with the weights in
    ``weights/filename`` (or in the file ``path``, e.g. a ``mace train ik`` export), float32,
    all weights tunable.

    The weights were trained with the robot's base at the origin and condition on
    ``target − base``, so they serve a base anywhere (no rotation): the condition is centred
    on ``base_position`` (default :data:`mace.robots.BASE_POSITION`, the scenes' base).
    ``target`` ``(3,)`` (world frame, m) conditions the model — with ``orientation`` (an xyzw
    quaternion) for a pose prior; without it, call ``model.set_target(target[, orientation])``
    before sampling. ``urdf``: refuse (:class:`~mace.errors.InputError`) unless that URDF is
    the one the prior was trained for (see :func:`robot`)."""
    from mace import _validate as v
    from mace._weights import build_model, read_weights
    from mace.models.autoregressive import AutoregressiveIK
    from mace.robots import BASE_POSITION

    base = v.vector("base_position", BASE_POSITION if base_position is None else base_position)
    if path is None:
        filename = str(filename)
        config, state, metadata = read_file(filename, IK_KIND)
        where = WEIGHTS_DIR / filename
    else:
        where = Path(path)
        config, state, metadata = read_weights(where, IK_KIND)
    trained_center = config.get("cond_center", [0.0, 0.0, 0.0])
    if not (
        isinstance(trained_center, list)
        and len(trained_center) == len(base)
        and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in trained_center)
    ):
        raise FormatError(
            f"{where}: config.cond_center: expected {len(base)} numbers, got "
            f"{trained_center!r:.80}",
            path=str(where),
        )
    center = [float(b + c) for b, c in zip(base, trained_center, strict=True)]
    skip = frozenset({"lower", "upper", "cond_center", "cond_scale", "min_std_u", "target"})
    m = build_model(AutoregressiveIK, dict(config, cond_center=center), state, where, ignore=skip)
    m.metadata = dict(metadata, base_position=tuple(float(b) for b in base))
    m.metadata.setdefault("condition", m.condition)
    m.metadata["path"] = str(where)
    if urdf is not None:
        robot(m, urdf=urdf)  # refuses a URDF the prior was not trained for
    if target is not None:
        m.set_target(v.vector("target", target), orientation)
    elif orientation is not None:
        raise InputError("orientation: only with target (the hand position)")
    return m


def _shipped_ik(name: str) -> Callable[..., Any]:
    def loader(
        target: Any = None, orientation: Any = None, base_position: Any = None, urdf: Any = None
    ) -> Any:
        return load_ik(
            IK_PRIORS[name],
            target=target,
            orientation=orientation,
            base_position=base_position,
            urdf=urdf,
        )

    loader.__name__ = f"_load_{name.replace('-', '_')}"
    return loader


for _name in IK_PRIORS:
    register(_name, _shipped_ik(_name))


# ------------------------------------------------------------------ the robot of a prior


def _meta_field(meta: dict[str, Any], key: str, check: Callable[[Any], bool], what: str,
                where: str) -> Any:  # fmt: skip
    value = meta.get(key)
    if not check(value):
        raise FormatError(f"{where}: metadata.robot.{key}: expected {what}, got {value!r:.80}",
                          path=where)  # fmt: skip
    return value


def _is_str(x: Any) -> bool:
    return isinstance(x, str) and 0 < len(x) <= 4096


def _is_numbers(x: Any) -> bool:
    return (
        isinstance(x, list)
        and len(x) <= 4096
        and all(isinstance(e, (int, float)) and not isinstance(e, bool) for e in x)
    )


def robot(model: Any, urdf: Any = None, base_position: Any = None) -> Any:
    """The :class:`mace.robots.UrdfRobot` an IK prior was trained for, with its collision
    matrix (``metadata["collision_matrix"]``) applied and its base at ``base_position``
    (default: the model's, ``model.metadata["base_position"]``).

    Without ``urdf`` the file is found from the prior's metadata: the Panda's priors give
    :class:`mace.robots.Panda`, a URDF of ``pybullet_data`` is looked up there; any other
    arm needs ``urdf=``. A URDF whose content (SHA-256 of its bytes) or joints (names, limits)
    differ from the prior's is refused.

    Raises:
        InputError: ``urdf`` differs from the prior's URDF (the message says whether the
            content digest, the joint names or which joint's limits), cannot be read, or is
            needed and missing.
        FormatError: the model's metadata lacks a field or has one of the wrong type.
    """
    from mace import _validate as v
    from mace.robots import BASE_POSITION, Panda, UrdfRobot
    from mace.training.ik import pybullet_data_dir, resolve_urdf, urdf_digest

    metadata = getattr(model, "metadata", None)
    if not isinstance(metadata, dict):
        raise InputError("model: expected an IK prior loaded by mace.priors.load (metadata)")
    where = str(metadata.get("path", "model.metadata"))
    if base_position is None:
        base_position = metadata.get("base_position", BASE_POSITION)
    base = v.vector("base_position", base_position)
    meta = metadata.get("robot")
    if isinstance(meta, str) and meta.startswith("panda"):  # panda-ik of earlier releases
        meta = {"kind": "panda"}
    if not isinstance(meta, dict):
        raise FormatError(f"{where}: metadata.robot: expected a dict, got {type(meta).__name__}",
                          path=where)  # fmt: skip
    kind = _meta_field(meta, "kind", lambda x: x in ("panda", "urdf"), "'panda' or 'urdf'", where)
    if kind == "panda":
        panda = Panda(base_position=tuple(float(b) for b in base))
        if urdf is not None:
            trained = meta.get("urdf_sha256")
            digest = trained if isinstance(trained, str) else urdf_digest(panda.urdf_path)
            given = resolve_urdf(urdf)
            _compare(given, urdf_digest(given), panda, meta, where, digest=digest)
        return panda
    name = _meta_field(meta, "urdf_name", _is_str, "a file name", where)
    digest = _meta_field(meta, "urdf_sha256", _is_str, "a SHA-256", where)
    rel = meta.get("pybullet_data_path")
    if urdf is None:
        data = pybullet_data_dir()
        if not (isinstance(rel, str) and _is_str(rel) and data is not None
                and ".." not in Path(rel).parts):  # fmt: skip
            raise InputError(
                f"urdf: the prior was trained for {name!r}, not a pybullet_data file: pass "
                "urdf=<its path>"
            )
        path = data / rel
    else:
        path = resolve_urdf(urdf)
    ee = _meta_field(meta, "ee_link", _is_str, "a link name", where)
    base_link = _meta_field(meta, "base_link", _is_str, "a link name", where)
    held = _meta_field(
        meta,
        "held",
        lambda x: isinstance(x, dict) and _is_numbers(list(x.values())),
        "a dict of joint → value",
        where,
    )
    got = urdf_digest(path)
    kw: dict[str, Any] = {"base_position": base, "held": held or None, "ee_link": ee}
    import inspect

    params = inspect.signature(UrdfRobot).parameters
    if "base_link" in params:
        kw["base_link"] = base_link
    cr = meta.get("continuous_range")
    if "continuous_range" in params and isinstance(cr, (int, float)) and not isinstance(cr, bool):
        kw["continuous_range"] = float(cr)
    matrix = metadata.get("collision_matrix")
    if "disabled_collisions" in params and isinstance(matrix, dict) and matrix.get("disabled"):
        from mace.robots import CollisionMatrix  # type: ignore[attr-defined]

        try:
            kw["disabled_collisions"] = CollisionMatrix.from_dict(
                matrix, where=f"{where}: metadata.collision_matrix"
            )
        except InputError as e:
            raise FormatError(str(e), path=where) from None
    try:
        arm = UrdfRobot(path, **kw)
    except InputError as e:
        if got != digest:
            raise InputError(
                f"urdf: {path}: not the URDF the prior was trained for ({name}): its content "
                f"digest differs (sha256 {got[:12]}… ≠ {digest[:12]}…) and {e}"
            ) from None
        raise
    _compare(path, got, arm, meta, where, digest=digest)
    return arm


def _compare(path: Path, got: str, arm: Any, meta: dict[str, Any], where: str, digest: str) -> None:
    """Refuse ``arm`` (read from ``path``, bytes digest ``got``) unless its digest, joint
    names and limits are the prior's (``meta``; ``digest``: the prior's URDF's)."""
    import numpy as np

    diffs = []
    if got != digest:
        diffs.append(f"its content digest differs (sha256 {got[:12]}… ≠ {digest[:12]}…)")
    names = meta.get("joint_names")
    lower, upper = meta.get("lower"), meta.get("upper")
    if names is not None or lower is not None:
        names = _meta_field(meta, "joint_names", lambda x: isinstance(x, list) and all(
            _is_str(e) for e in x), "joint names", where)  # fmt: skip
        lower = _meta_field(meta, "lower", _is_numbers, "numbers", where)
        upper = _meta_field(meta, "upper", _is_numbers, "numbers", where)
        if list(arm.joint_names) != names:
            diffs.append(f"its joints {list(arm.joint_names)} ≠ {names}")
        elif len(lower) != len(names) or len(upper) != len(names):
            raise FormatError(f"{where}: metadata.robot.lower/upper: expected {len(names)} "
                              "numbers each", path=where)  # fmt: skip
        else:
            for j, n in enumerate(names):
                lo, hi = float(arm.lower[j]), float(arm.upper[j])
                if not (
                    np.isclose(lo, lower[j], atol=1e-9) and np.isclose(hi, upper[j], atol=1e-9)
                ):
                    diffs.append(
                        f"joint {n!r} has limits [{lo:g}, {hi:g}] ≠ [{lower[j]:g}, {upper[j]:g}]"
                    )
    if diffs:
        name = meta.get("urdf_name", "panda.urdf")
        raise InputError(
            f"urdf: {path}: not the URDF the prior was trained for ({name}): " + "; ".join(diffs)
        )


__all__ = [
    "IK_KIND",
    "IK_PRIORS",
    "WEIGHTS_DIR",
    "available",
    "load",
    "load_ik",
    "load_vae",
    "read_file",
    "register",
    "robot",
]
