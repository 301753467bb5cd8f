"""The scene's force fields as the core feels them (``Object.ikd.use_force_fields``): each
Wind, Force, Turbulence and Vortex field's placement and strength sampled once a frame over the
frames a simulation reads (keyed strength, parents and constraints as Blender plays them), and
its settings, handed to the core as ``fields.ForceField`` (docs/physics.md, "Force fields")."""

from __future__ import annotations

import math

import bpy
import numpy as np

from ...ikd_addon.dynamics.fields import ForceField
from ..preview.engine import visiting_frames
from .scene_data import scene_fps

FIELD_KINDS = ("WIND", "FORCE", "TURBULENCE", "VORTEX")


def field_objects(scene: bpy.types.Scene) -> list[bpy.types.Object]:
    """The scene's objects with a field of a kind the dynamic bones feel."""
    return [
        o
        for o in scene.objects
        if o.field is not None and o.field.type in FIELD_KINDS and o.visible_get()
    ]


def scene_fields(obj: bpy.types.Object, first: float, last: float) -> tuple[ForceField, ...]:
    """The fields ``obj``'s dynamic bones feel from frame ``first`` to ``last`` (none unless
    its ``use_force_fields`` is on)."""
    if not obj.ikd.use_force_fields:
        return ()
    scene = bpy.context.scene
    objects = field_objects(scene)
    if not objects:
        return ()
    frames = np.arange(math.floor(first) - 1, math.ceil(last) + 2)
    origin = np.empty((len(objects), frames.size, 3))
    axis = np.empty_like(origin)
    strength = np.empty((len(objects), frames.size))
    with visiting_frames(scene):
        for j, frame in enumerate(frames):
            scene.frame_set(int(frame))
            for i, o in enumerate(objects):
                m = np.array(o.matrix_world)
                origin[i, j] = m[:3, 3]
                axis[i, j] = m[:3, 2]
                strength[i, j] = o.field.strength
    times = frames / scene_fps(scene)
    return tuple(_field(o, times, origin[i], axis[i], strength[i]) for i, o in enumerate(objects))


def _field(
    o: bpy.types.Object,
    times: np.ndarray,
    origin: np.ndarray,
    axis: np.ndarray,
    strength: np.ndarray,
) -> ForceField:
    f = o.field
    return ForceField(
        f.type,
        times,
        origin,
        axis,
        strength,
        shape="PLANE" if f.shape == "PLANE" else "POINT",
        falloff="TUBE" if f.falloff_type == "TUBE" else "SPHERE",
        power=float(f.falloff_power) if f.falloff_type != "NONE" else 0.0,
        min_distance=float(f.distance_min) if f.use_min_distance else 0.0,
        max_distance=float(f.distance_max) if f.use_max_distance else None,
        noise=float(f.noise),
        seed=int(f.seed),
        size=float(f.size),
        flow=float(f.flow),
    )
