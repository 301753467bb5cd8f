"""The KD values of a mesh's dynamic shape keys over frames: shared by bake and live preview,
so both show exactly the same numbers."""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from .shape_io import shape_action, shape_setup


@dataclass
class ShapeFrames:
    """KD values of the dynamic shape keys per frame, and which keys have keys."""

    frames: np.ndarray
    names: list[str]
    values: np.ndarray  # [F, C]
    keyed: list[bool]
    window_frames: float = 0.0  # frames of keys before a frame that its value reads
    inertia: bool = False  # an inertia bone moves some key (read as Blender poses it)


def shape_kd_frames(obj: bpy.types.Object, frames: np.ndarray) -> ShapeFrames:
    """KD values of ``obj``'s dynamic shape keys at ``frames``."""
    frames = np.atleast_1d(np.asarray(frames, float))
    setup = shape_setup(obj, shape_action(obj), float(frames.min()), float(frames.max()))
    fps = setup.trajectory.fps
    values = setup.simulator.evaluate(setup.trajectory, frames / fps)
    return ShapeFrames(
        frames,
        list(setup.channels.names),
        values,
        [c.keyed for c in setup.trajectory.curves],
        float(np.max(setup.simulator.windows, initial=0.0)) * fps,
        setup.trajectory.inertia is not None,
    )
