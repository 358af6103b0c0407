"""Object shape from grasping (seed appendix A): infer a cloud from where fingers stopped.

The simulator closes a hand of F fingers on a sampled cloud: finger f moves along its fixed
direction d_f towards the origin and stops at the first point within its radius of its axis
(:func:`mace.scoring.finger_contacts`). The observation o is what the same hand reports on the
real object — the depth of each finger's contact along its axis, and whether it touched
anything at all. The default score compares depths::

    S(x) = clip(1 − Σ_f c_f, 0, 1),   c_f = |depth_f(x) − depth_f(gt)|   both touched
                                      c_f = 0                            neither touched
                                      c_f = miss_cost (1)                only one touched

so a finger that misses on one side only costs a whole point of score by default (a grasp
that closes on air where the object had a surface, or the other way round, is a gross
mismatch). ``form="points"`` is the SPEC's alternative on contact points,
S = exp(−τ · Σ_f c_f) with c_f = ‖c_f(x) − c_f(gt)‖² and the same miss rule.

Finger layouts (all horizontal, through the origin): ``"default"`` is the four diagonals
(±1, ±1, 0)/√2 and (−1, 0, 0) — a finger that comes from the +x side, onto the nose;
``"ood"`` swaps the last for (+1, 0, 0), a finger onto the tail, where the training layout
never had one (the paper's out-of-distribution experiment for the CVAE).

The ground truth may be a cloud or a triangle mesh (``trimesh.Trimesh``, anything with
``.vertices`` and ``.faces``, or a ``(vertices, faces)`` pair); a mesh is observed with disc
fingers (:func:`mace.scoring.finger_contacts_mesh`). Samples are always clouds.

Without a ground truth — a real grasp — the task is built from the observed contacts
themselves (:meth:`GraspTask.from_observation`, :meth:`GraspTask.from_contacts`, e.g. from a
file read by :func:`mace.data.read_contacts`); it scores exactly as the ground-truth form does
when given the same contacts.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import torch
from torch import Tensor

from mace import _validate
from mace._arrays import float_array
from mace._fingers import DEFAULT_FINGERS, OOD_FINGERS, finger_layout
from mace._samples import points_of
from mace.scoring import finger_contacts, finger_contacts_mesh

if TYPE_CHECKING:
    from mace.tasks.contacts_file import Contacts

__all__ = ["DEFAULT_FINGERS", "OOD_FINGERS", "GraspTask", "finger_layout"]


def _mesh_arrays(gt: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """(vertices, faces) of a mesh-like ground truth, or None for a cloud."""
    if hasattr(gt, "vertices") and hasattr(gt, "faces"):
        return np.asarray(gt.vertices), np.asarray(gt.faces)
    if isinstance(gt, tuple) and len(gt) == 2:
        return np.asarray(gt[0]), np.asarray(gt[1])
    return None


def _as_points(x: Any) -> Tensor | np.ndarray:
    """The (n, N, 3) points of a raw tensor / array or of an object with ``.points``."""
    pts = points_of(x)
    if not isinstance(pts, (Tensor, np.ndarray)):
        raise _validate.fail(
            "x", "a tensor or array (n, N, 3) or an object with .points", type(x).__name__
        )
    if pts.ndim != 3 or pts.shape[-1] != 3:
        raise _validate.fail("x", "shape (n, N, 3)", tuple(pts.shape))
    return pts


class GraspTask:
    """Score sampled clouds by how well a fixed hand's contacts match those on the ground truth.

    Args:
        ground_truth: the real object: an ``(N, 3)`` cloud (numpy or torch) or a mesh
            (see the module doc).
        fingers: ``"default"``, ``"ood"`` or an ``(F, 3)`` array of directions.
        radius: finger radius (seed: "a certain radius"; 0.04 for unit-sphere objects).
        form: ``"depth"`` (default, the SPEC's clip(1 − Σ|Δdepth|)) or ``"points"``
            (exp(−τ Σ‖Δcontact‖²)).
        tau: temperature of the ``"points"`` form.
        miss_cost: cost of a finger that touches on one side only.
        rays: rays per disc finger for a mesh ground truth
            (see :func:`mace.scoring.finger_contacts_mesh`).

    Attributes:
        directions: ``(F, 3)`` unit finger directions.
        observation: ``(depth (F,), hit (F,))`` float64 / bool numpy arrays of the ground
            truth (depth NaN where a finger missed).
        contacts: ``(F, 3)`` contact points on the ground truth (NaN for misses).
        ground_truth_kind: ``"cloud"``, ``"mesh"``, or ``"observation"`` for a task built
            from observed contacts (:meth:`from_observation`, :meth:`from_contacts`).

    ``score(x)`` takes ``(n, N, 3)`` tensors or arrays, or any object with ``.points`` (e.g.
    a :class:`mace.models.LatentSamples` draw), scores the whole batch with one
    :func:`~mace.scoring.finger_contacts` call and returns an ``(n,)`` float32 torch tensor
    in [0, 1], on the input's device.
    """

    def __init__(
        self,
        ground_truth: Any,
        fingers: str | Any = "default",
        radius: float = 0.04,
        *,
        form: Literal["depth", "points"] = "depth",
        tau: float = 10.0,
        miss_cost: float = 1.0,
        rays: int = 61,
    ) -> None:
        self._configure(finger_layout(fingers), radius, form, tau, miss_cost)
        mesh = _mesh_arrays(ground_truth)
        if mesh is not None:
            points, depth, hit = finger_contacts_mesh(
                mesh[0], mesh[1], self.directions, self.radius, rays=rays
            )
            self.ground_truth_kind = "mesh"
        else:
            gt, _ = float_array(ground_truth, "ground_truth", dtype=np.dtype(np.float64))
            if gt.ndim != 2 or gt.shape[1] != 3 or gt.shape[0] == 0:
                raise _validate.fail(
                    "ground_truth",
                    "a cloud of shape (N, 3) with N ≥ 1, or a mesh",
                    tuple(gt.shape),
                )
            if not np.all(np.isfinite(gt)):
                raise _validate.fail("ground_truth", "finite coordinates", "NaN or inf")
            points, depth, hit = finger_contacts(gt, self.directions, self.radius)
            self.ground_truth_kind = "cloud"
        self.contacts = np.asarray(points, dtype=np.float64)
        self.observation = (np.asarray(depth, dtype=np.float64), np.asarray(hit, dtype=bool))

    def _configure(
        self, directions: np.ndarray, radius: Any, form: Any, tau: Any, miss_cost: Any
    ) -> None:
        """The settings shared by every constructor, checked."""
        self.form = _validate.choice("form", form, ("depth", "points"))
        self.tau = _validate.nonneg_real("tau", tau)
        self.miss_cost = _validate.nonneg_real("miss_cost", miss_cost)
        self.radius = _validate.positive_real("radius", radius)
        self.directions = directions

    @classmethod
    def from_observation(
        cls,
        observation: Contacts,
        *,
        form: Literal["depth", "points"] = "depth",
        tau: float = 10.0,
        miss_cost: float = 1.0,
    ) -> GraspTask:
        """The task of an observed grasp, without a ground-truth object.

        ``observation`` (a :class:`mace.data.Contacts`, e.g. from
        :func:`mace.data.read_contacts`) gives the fingers, the radius and what they touched;
        the task scores exactly as ``GraspTask(ground_truth, ...)`` does when the ground truth
        produces the same contacts. ``form="points"`` needs measured contact points: an
        observation of depths only (``observation.measured`` False) raises.

        Raises:
            InputError: not a :class:`~mace.data.Contacts`; ``form``, ``tau``, ``miss_cost``
                out of range; ``form="points"`` without measured points.
        """
        from mace.tasks.contacts_file import Contacts

        if not isinstance(observation, Contacts):
            raise _validate.fail("observation", "a mace.data.Contacts", type(observation).__name__)
        task = cls.__new__(cls)
        task._configure(
            np.array(observation.directions, dtype=np.float64),
            observation.radius,
            form,
            tau,
            miss_cost,
        )
        if task.form == "points" and not observation.measured:
            raise _validate.fail(
                "form", "'depth' for an observation of depths only (no contact points)", form
            )
        task.contacts = np.array(observation.contacts, dtype=np.float64)
        task.observation = (
            np.array(observation.depth, dtype=np.float64),
            np.array(observation.hit, dtype=bool),
        )
        task.ground_truth_kind = "observation"
        return task

    @classmethod
    def from_contacts(
        cls,
        fingers: str | Any = "default",
        radius: float = 0.04,
        contacts: Any | None = None,
        depth: Any | None = None,
        hit: Any | None = None,
        **kwargs: Any,
    ) -> GraspTask:
        """:meth:`from_observation` of ``Contacts.from_arrays(fingers, radius, contacts,
        depth, hit)``: contact points ``(F, 3)`` (NaN rows for misses) or depths ``(F,)``
        (NaN for misses), exactly one of the two; ``kwargs`` as for :meth:`from_observation`.
        """
        from mace.tasks.contacts_file import Contacts

        observation = Contacts.from_arrays(fingers, radius, contacts=contacts, depth=depth, hit=hit)
        return cls.from_observation(observation, **kwargs)

    @property
    def fingers(self) -> int:
        """Number of fingers F."""
        return int(self.directions.shape[0])

    def simulate(self, x: Any) -> tuple[Tensor, Tensor, Tensor]:
        """The simulator on CPU: ``(points (n, F, 3), depth (n, F), hit (n, F))`` tensors."""
        pts = _as_points(x)
        if isinstance(pts, Tensor):
            pts = pts.detach()
            if pts.device.type != "cpu":
                pts = pts.cpu()
        points, depth, hit = finger_contacts(pts, self.directions, self.radius)
        return torch.as_tensor(points), torch.as_tensor(depth), torch.as_tensor(hit)

    def costs(self, x: Any) -> Tensor:
        """Per-finger costs ``(n, F)`` float64 (the c_f of the module doc), on CPU."""
        points, depth, hit = self.simulate(x)
        gt_depth, gt_hit = (torch.from_numpy(a) for a in self.observation)
        both = hit & gt_hit
        if self.form == "depth":
            delta = (depth.to(torch.float64) - gt_depth).abs()
        else:
            gt_points = torch.from_numpy(self.contacts)
            delta = (points.to(torch.float64) - gt_points).square().sum(dim=-1)
        mismatch = torch.tensor(self.miss_cost, dtype=torch.float64)
        cost = torch.where(hit == gt_hit, torch.zeros((), dtype=torch.float64), mismatch)
        return torch.where(both, torch.nan_to_num(delta), cost)

    def score(self, x: Any) -> Tensor:
        """Scores ``(n,)`` float32 in [0, 1], on the device of ``x`` (CPU for numpy)."""
        total = self.costs(x).sum(dim=1)
        if self.form == "depth":
            s = (1.0 - total).clamp(0.0, 1.0)
        else:
            s = torch.exp(-self.tau * total)
        s = s.to(torch.float32)
        pts = points_of(x)
        if isinstance(pts, Tensor) and pts.device.type != "cpu":
            s = s.to(pts.device)
        return s

    __call__ = score

    def diversity(self, x: Any) -> float:
        """The mean pairwise Chamfer distance (k = 1) between the sampled clouds ``x``: the
        optional per-task diversity figure of :class:`mace.Task`."""
        from mace.metrics import diversity

        return diversity(points_of(x))

    def __repr__(self) -> str:
        return (
            f"GraspTask({self.ground_truth_kind}, fingers={self.fingers}, radius={self.radius}, "
            f"form={self.form!r}, hits={int(self.observation[1].sum())}/{self.fingers})"
        )
