"""The KD motion as a delta on top of the pose Blender plays (numpy only).

A bone whose pose comes from more than its channels (constraints, drivers, inherit options,
keyed scale) is shown by composing a delta on the left of its evaluated armature-space matrix
``K`` (the pose after its constraint stack, before IKD's stage):

    shown = delta K,   delta = T(h) R_kd R_k^T T(-h)

``R_kd`` is the KD rotation of the bone (armature space), ``R_k`` the rotation of ``K`` with its
scale taken out and ``h`` its head: the bone turns about its evaluated head into the KD
rotation, keeping its evaluated scale, so a scaled bone swings at its scaled length and a
child's head stays on its parent's tail.

Parents come first: a child's evaluated pose already carries its parent's delta. Where the
child hangs from its parent rigidly (no constraint, inherit rotation on) that carry is the
parent's total motion ``M = shown K_played^-1``, so ``K = M_parent K_played``; anywhere else
Blender is asked (the Blender side samples the pose with the parent's delta applied).
"""

from __future__ import annotations

import numpy as np

from ..numerics.rotations import matrix_to_quat, quat_rotate


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """3x3 matrices ``[..., 3, 3]`` of AoS unit quaternions."""
    q = np.asarray(q, float)
    basis = np.eye(3)
    cols = [quat_rotate(q, np.broadcast_to(basis[k], (*q.shape[:-1], 3))) for k in range(3)]
    return np.stack(cols, axis=-1)


def rotation_part(m: np.ndarray) -> np.ndarray:
    """The rotation of 4x4 matrices ``[..., 4, 4]`` with their scale taken out."""
    r = np.asarray(m, float)[..., :3, :3]
    return r / np.linalg.norm(r, axis=-2, keepdims=True)


def delta_onto(kd_rotation: np.ndarray, evaluated: np.ndarray) -> np.ndarray:
    """Deltas ``[..., 4, 4]`` that turn ``evaluated`` matrices about their heads into the KD
    rotations ``kd_rotation [..., 4]``."""
    turn = quat_matrix(kd_rotation) @ np.swapaxes(rotation_part(evaluated), -1, -2)
    head = np.asarray(evaluated, float)[..., :3, 3]
    out = np.zeros((*turn.shape[:-2], 4, 4))
    out[..., :3, :3] = turn
    out[..., :3, 3] = head - np.einsum("...ij,...j->...i", turn, head)
    out[..., 3, 3] = 1.0
    return out


def rigid_inverse(m: np.ndarray) -> np.ndarray:
    """Inverse of 4x4 matrices whose 3x3 part may carry scale (general inverse)."""
    return np.linalg.inv(np.asarray(m, float))


def delta_channels(delta: np.ndarray) -> np.ndarray:
    """Location and rotation quaternion ``[F, 7]`` of rigid deltas ``[F, 4, 4]``, the
    quaternion's sign kept continuous over frames (linear keys between frames then turn the
    short way)."""
    q = matrix_to_quat(delta[..., :3, :3])
    for k in range(1, len(q)):
        if np.dot(q[k], q[k - 1]) < 0.0:
            q[k] = -q[k]
    return np.concatenate([delta[..., :3, 3], q], axis=-1)


def layer_levels(parents: np.ndarray, members: np.ndarray) -> np.ndarray:
    """For each of ``members`` (rig indices, parents first), how many other members are above
    it: bones of one level can be computed together once the levels above are shown."""
    inside = {int(b): k for k, b in enumerate(members)}
    level = np.zeros(len(members), int)
    for k, b in enumerate(members):
        p = int(parents[b])
        while p >= 0 and p not in inside:
            p = int(parents[p])
        level[k] = level[inside[p]] + 1 if p >= 0 else 0
    return level


def nearest_member_above(parents: np.ndarray, members: np.ndarray) -> np.ndarray:
    """For each member, the position (in ``members``) of the nearest member above it, -1 for
    none."""
    inside = {int(b): k for k, b in enumerate(members)}
    out = np.full(len(members), -1, int)
    for k, b in enumerate(members):
        p = int(parents[b])
        while p >= 0 and p not in inside:
            p = int(parents[p])
        out[k] = inside[p] if p >= 0 else -1
    return out
