"""Data generators and loaders: procedural point clouds and meshes, the simulators' cuts,
ShapeNet clouds."""

from __future__ import annotations

from mace.data.airplanes import airplane_meshes, airplanes, random_z_rotation
from mace.data.boxes import BoxParams, Plane, box_surface, boxes, random_cut
from mace.data.io import (
    Contacts,
    read_cloud,
    read_contacts,
    read_scene,
    write_cloud,
    write_contacts,
)
from mace.data.shapenet import ShapeNetClouds

__all__ = [
    "BoxParams",
    "Contacts",
    "Plane",
    "ShapeNetClouds",
    "airplane_meshes",
    "airplanes",
    "box_surface",
    "boxes",
    "random_cut",
    "random_z_rotation",
    "read_cloud",
    "read_contacts",
    "read_scene",
    "write_cloud",
    "write_contacts",
]
