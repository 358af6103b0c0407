"""Data generators and loaders: procedural point clouds and meshes, ShapeNet clouds."""

from __future__ import annotations

from mace.data.airplanes import airplane_meshes, airplanes, random_z_rotation
from mace.data.shapenet import ShapeNetClouds

__all__ = ["ShapeNetClouds", "airplane_meshes", "airplanes", "random_z_rotation"]
