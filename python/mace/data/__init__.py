"""Data generators: procedural point clouds and the simulators' cuts."""

from __future__ import annotations

from mace.data.boxes import BoxParams, Plane, box_surface, boxes, random_cut

__all__ = ["BoxParams", "Plane", "box_surface", "boxes", "random_cut"]
