"""Data generators and loaders: procedural point clouds and meshes, the simulators' cuts,
depth-camera views (virtual and read from files), ShapeNet clouds."""

from __future__ import annotations

from mace.data.airplanes import airplane_meshes, airplanes, random_z_rotation
from mace.data.boxes import BoxParams, Plane, box_mesh, box_surface, boxes, random_cut
from mace.data.depth import Camera, DepthView, depth_view, read_depth, write_depth
from mace.data.io import (
    LARGE_CLOUD,
    MAX_POINTS,
    Contacts,
    LargeCloudWarning,
    read_cloud,
    read_contacts,
    write_cloud,
    write_contacts,
)
from mace.data.shapenet import ShapeNetClouds
from mace.tasks.scenes import read_scene

#: A seed of held-out objects: training draws its clouds with ``seed`` (0) and its held-out
#: reconstruction set with ``seed + 1_000_003``, so seeds from here on were never seen by a
#: shipped prior (the CVAE's checks use ``airplanes(n, seed=HELDOUT_SEED)``). The domains'
#: observations no longer read it: each derives its own seed sequence from (domain, seed, i),
#: apart from every training seed (:mod:`mace.domains._common`).
HELDOUT_SEED = 2_000_000

__all__ = [
    "HELDOUT_SEED",
    "LARGE_CLOUD",
    "MAX_POINTS",
    "BoxParams",
    "Camera",
    "Contacts",
    "DepthView",
    "LargeCloudWarning",
    "Plane",
    "ShapeNetClouds",
    "airplane_meshes",
    "airplanes",
    "box_mesh",
    "box_surface",
    "boxes",
    "depth_view",
    "random_cut",
    "random_z_rotation",
    "read_cloud",
    "read_contacts",
    "read_depth",
    "read_scene",
    "write_cloud",
    "write_contacts",
    "write_depth",
]
