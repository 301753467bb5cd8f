"""Colliders carried by a dynamic bone, moved to where that bone is shown.

Blender reads such a collider where the keys put its carrier (a ghost). The dynamics move the
carrier by the rigid motion ``D K^-1`` (its KD world matrix times the inverse of its keyed one:
the bone's own scale cancels), and the collider with it, so that its shape, its offset and the
parents between stay as Blender has them: ``M_shown = D K^-1 M_keyed`` (docs/physics.md,
"Contacts").
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..numerics.rotations import quat_conjugate, quat_multiply, quat_rotate
from .colliders import CAPSULE, PLANE, SPHERE, Colliders
from .simulation import KDPose


def carrier_motion(
    kd: KDPose, keyed: KDPose, bones: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rigid motion from each carrier's keyed world place to its KD one, per query of
    both poses (the same times): the rotation ``[Q, n, 4]`` (a quaternion) and the keyed and
    KD world heads ``[Q, n, 3]`` it turns about and lands on."""
    bones = np.asarray(bones, int)

    def world(pose: KDPose) -> tuple[np.ndarray, np.ndarray]:
        rotation = pose.rotation[:, bones]
        if pose.object_rotation is not None:
            rotation = quat_multiply(pose.object_rotation[:, None], rotation)
        return rotation, pose.world_head[:, bones]

    shown, shown_head = world(kd)
    ghost, ghost_head = world(keyed)
    return quat_multiply(shown, quat_conjugate(ghost)), ghost_head, shown_head


def carried_features(
    colliders: Colliders,
    rows: np.ndarray,
    rotation: np.ndarray,
    ghost_head: np.ndarray,
    shown_head: np.ndarray,
) -> Colliders:
    """``colliders`` with the samples ``[F, 12]`` of each of ``rows`` moved by its carrier's
    motion (``carrier_motion`` at the samples' frames, one column per row)."""
    values = colliders.values.copy()
    for k, c in enumerate(np.asarray(rows, int)):
        q = rotation[:, k]
        v = values[:, c]

        def point(p: np.ndarray, k: int = k, q: np.ndarray = q) -> np.ndarray:
            return quat_rotate(q, p - ghost_head[:, k]) + shown_head[:, k]

        shape = colliders.shape[c]
        if shape == SPHERE:  # to_unit @ R^T: each row of the map turned by R
            to_unit = v[:, 3:12].reshape(-1, 3, 3)
            turned = quat_rotate(q[:, None], to_unit)
            values[:, c] = np.concatenate([point(v[:, 0:3]), turned.reshape(-1, 9)], axis=1)
        elif shape == CAPSULE:
            values[:, c, 0:3], values[:, c, 3:6] = point(v[:, 0:3]), point(v[:, 3:6])
        elif shape == PLANE:
            values[:, c, 0:3], values[:, c, 3:6] = point(v[:, 0:3]), quat_rotate(q, v[:, 3:6])
    return replace(colliders, values=values)


def without(colliders: Colliders, rows: np.ndarray) -> Colliders:
    """``colliders`` less the ``rows``."""
    keep = np.setdiff1d(np.arange(colliders.count), np.asarray(rows, int))
    return Colliders(
        tuple(colliders.names[k] for k in keep),
        tuple(colliders.shape[k] for k in keep),
        np.asarray(colliders.inside)[keep],
        np.asarray(colliders.thickness)[keep],
        np.asarray(colliders.friction)[keep],
        np.asarray(colliders.radius_head)[keep],
        np.asarray(colliders.radius_tail)[keep],
        colliders.first_frame,
        colliders.fps,
        colliders.values[:, keep],
    )
