"""The numbers behind the overlay's colliders at the current frame: the outlines of the
armature's colliders and of its colliding bones' capsules as the viewport shows them (the
live preview's pose when it runs, else the keyed one), and a cross where a bone's segment
comes within a collider's thickness."""

from __future__ import annotations

import bpy
import numpy as np

from ...ikd_addon.collider_outlines import bone_lines, collider_lines, contact_points, crosses
from ...ikd_addon.overlay_geometry import OverlayGeometry
from ..reading.colliders import ignored_pairs, read_colliders
from ..reading.scene_data import ordered_bones, scene_fps

LAYERS = ("colliders", "capsules", "touching")


def _capsules(obj: bpy.types.Object) -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray]:
    """The rig positions (bones parents first) of the bones with a collision radius, their
    world heads and tails as posed now, and their radii."""
    world = np.array(obj.matrix_world)
    rows, heads, tails, radius = [], [], [], []
    for k, bone in enumerate(ordered_bones(obj)):
        pb = obj.pose.bones[bone.name]
        if pb.ikd.collision_radius <= 0.0:
            continue
        rows.append(k)
        heads.append(world[:3, :3] @ np.array(pb.head) + world[:3, 3])
        tails.append(world[:3, :3] @ np.array(pb.tail) + world[:3, 3])
        radius.append(pb.ikd.collision_radius)
    shape = (-1, 3)
    return rows, np.reshape(heads, shape), np.reshape(tails, shape), np.array(radius, float)


def collider_overlay(obj: bpy.types.Object, scene: bpy.types.Scene) -> OverlayGeometry:
    """The colliders' layers of ``obj``'s overlay at the scene's current frame."""
    geometry = OverlayGeometry({k: np.zeros((0, 3)) for k in LAYERS})
    rows, heads, tails, radius = _capsules(obj)
    geometry.lines["capsules"] = bone_lines(heads, tails, radius)
    if obj.ikd.collision_collection is None:
        return geometry
    frame = float(scene.frame_current)
    colliders = read_colliders(obj, frame, frame, scene_fps(scene), now=True)
    if colliders is None:
        return geometry
    features = colliders.values[0]
    geometry.lines["colliders"] = collider_lines(colliders, features)
    ignored = ignored_pairs(obj, colliders)
    touches = None if ignored is None else ~ignored[:, rows]
    points = contact_points(colliders, features, heads, tails, radius, touches)
    geometry.lines["touching"] = crosses(points)
    return geometry
