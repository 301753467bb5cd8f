"""What Blender plays besides a bone's own keys, as offsets on the keyed local pose.

Constraints, drivers, NLA strips, inherit options and a scaled parent all move bones in ways the
F-curve model of the action cannot know. Blender's evaluated pose at every frame tells what they
do; the difference to the keys is kept per bone as a left rotation and an added location,

    played rotation(t) = offset_rotation(t) * keyed rotation(t)
    played location(t) = offset_location(t) + keyed location(t)

interpolated between frames (Catmull-Rom). Bones moved by their keys alone get no offset, so the
exact F-curve model stays theirs; a correction composed on the right of the keyed rotation moves
the played pose the same way. The Blender side (``operators/played.py``) reads the pose; this
module is numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..numerics.rotations import matrix_to_quat, quat_conjugate, quat_multiply, quat_rotate
from .trajectory import SampledTrajectory

# Offsets below these are Blender's float32 rounding of a bone moved by its keys alone.
ROTATION_NOISE = 2e-6  # quaternion components
LOCATION_NOISE = 2e-6  # relative to the rig's size


@dataclass
class PlayedOffsets:
    """Per-frame offsets of ``bones`` (rig indices) from ``first_frame`` on, one per frame."""

    first_frame: float
    fps: float
    bones: np.ndarray
    rotation: np.ndarray  # [F, n, 4]
    location: np.ndarray  # [F, n, 3]
    # The armature object's world placement per frame, when it moves (None: it stands still).
    object_rotation: np.ndarray | None = None  # [F, 4]
    object_location: np.ndarray | None = None  # [F, 3]
    object_scale: float = 1.0

    def __post_init__(self) -> None:
        self.bones = np.asarray(self.bones, dtype=int)
        self._spline = SampledTrajectory(
            self.first_frame / self.fps,
            1.0 / self.fps,
            self.rotation,
            self.location,
            self.object_rotation,
            self.object_location,
        )

    @property
    def empty(self) -> bool:
        return self.bones.size == 0 and self.object_rotation is None

    def placement(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The object's world rotation ``[*times.shape, 4]`` and location at ``times``."""
        if self.object_rotation is None:
            return None
        flat = np.asarray(times, float).ravel()
        s = self._spline.sample(flat)
        shape = np.shape(times)
        return s.object_rotation.reshape(*shape, 4), s.object_location.reshape(*shape, 3)

    @property
    def frame_range(self) -> tuple[float, float]:
        return self.first_frame, self.first_frame + len(self.rotation) - 1

    def apply(self, times: np.ndarray, rotation: np.ndarray, location: np.ndarray) -> None:
        """Compose the offsets onto keyed local poses ``[*times.shape, B, 4 | 3]`` in place."""
        if self.bones.size == 0:
            return
        flat = np.asarray(times, float).ravel()
        s = self._spline.sample(flat)
        shape = (*np.shape(times), self.bones.size)
        rot = s.rotation.reshape(*shape, 4)
        loc = s.location.reshape(*shape, 3)
        rotation[..., self.bones, :] = quat_multiply(rot, rotation[..., self.bones, :])
        location[..., self.bones, :] += loc


def played_local_poses(
    matrices: np.ndarray, parents: np.ndarray, rest_rotation: np.ndarray, rest_offset: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Local poses ``[F, B, 4]``, ``[F, B, 3]`` (the rig's convention) of evaluated
    armature-space pose matrices ``[F, B, 4, 4]``.

    Scale is taken out of each matrix (the rotation of its normalised axes); what a scaled
    parent does to a child's head shows up in the child's location instead, so heads land
    where Blender puts them.
    """
    m = np.asarray(matrices, float)
    axes = m[..., :3, :3] / np.linalg.norm(m[..., :3, :3], axis=-2, keepdims=True)
    world_q = matrix_to_quat(axes)
    heads = m[..., :3, 3]
    frames, count = world_q.shape[:2]
    parent_q = np.empty_like(world_q)
    parent_q[...] = (1.0, 0.0, 0.0, 0.0)
    parent_head = np.zeros_like(heads)
    has = parents >= 0
    parent_q[:, has] = world_q[:, parents[has]]
    parent_head[:, has] = heads[:, parents[has]]
    inv_parent = quat_conjugate(parent_q)
    rest_inv = quat_conjugate(np.broadcast_to(rest_rotation, (frames, count, 4)))
    local_q = quat_multiply(rest_inv, quat_multiply(inv_parent, world_q))
    in_parent = quat_rotate(inv_parent, heads - parent_head)
    local_t = quat_rotate(rest_inv, in_parent - rest_offset[None])
    return local_q, local_t


def object_placement(world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotations ``[F, 4]``, locations ``[F, 3]`` and per-axis scales ``[F, 3]`` of world
    matrices ``[F, 4, 4]``."""
    m = np.asarray(world, float)
    scale = np.linalg.norm(m[:, :3, :3], axis=-2)
    return matrix_to_quat(m[:, :3, :3] / scale[:, None, :]), m[:, :3, 3].copy(), scale


def offsets_between(
    first_frame: float,
    fps: float,
    played: tuple[np.ndarray, np.ndarray],
    keyed: tuple[np.ndarray, np.ndarray],
    candidates: np.ndarray,
    size: float,
    world: tuple[np.ndarray, np.ndarray, float] | None = None,
) -> PlayedOffsets:
    """Offsets from keyed to played local poses (both ``[F, B, ...]``) for the ``candidates``
    whose played pose differs from the keys beyond Blender's rounding (``size``: the rig's
    extent, for the location threshold)."""
    p_rot, p_loc = played
    k_rot, k_loc = keyed
    candidates = np.asarray(candidates, dtype=int)
    rot = quat_multiply(p_rot[:, candidates], quat_conjugate(k_rot[:, candidates]))
    rot *= np.where(rot[..., :1] < 0.0, -1.0, 1.0)
    loc = p_loc[:, candidates] - k_loc[:, candidates]
    moved_rot = np.max(np.abs(rot - (1.0, 0.0, 0.0, 0.0)), axis=(0, 2)) > ROTATION_NOISE
    moved_loc = np.max(np.abs(loc), axis=(0, 2)) > LOCATION_NOISE * max(size, 1e-9)
    keep = np.flatnonzero(moved_rot | moved_loc)
    obj_rot, obj_loc, obj_scale = world if world is not None else (None, None, 1.0)
    return PlayedOffsets(
        first_frame, fps, candidates[keep], rot[:, keep], loc[:, keep], obj_rot, obj_loc, obj_scale
    )
