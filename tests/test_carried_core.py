"""Tier 1: a collider carried by a dynamic bone moved to where the bone is shown
(``ikd_addon/dynamics/carried.py``): the samples equal ``D K^-1 M`` in 4x4 matrices for a
sphere (an ellipsoid, turned), a capsule and a plane, with the armature placed and scaled in
the world; the others left as they are."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon.dynamics.carried import carried_features, carrier_motion, without
from ikd_addon.dynamics.colliders import CAPSULE, FEATURES, PLANE, SPHERE, Colliders
from ikd_addon.dynamics.simulation import KDPose
from ikd_addon.numerics.rotations import quat_from_rotvec, quat_multiply, quat_rotate

pytestmark = pytest.mark.core

FRAMES, BONES = 3, 2


def _matrix(q: np.ndarray, t: np.ndarray, scale: float = 1.0) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = quat_rotate(q[None], np.eye(3)).T * scale
    m[:3, 3] = t
    return m


def _pose(rng, object_q, object_t, scale) -> KDPose:
    rotation = quat_from_rotvec(rng.normal(size=(FRAMES, BONES, 3)))
    head = rng.normal(size=(FRAMES, BONES, 3))
    zeros = np.zeros((FRAMES, BONES, 3))
    return KDPose(np.arange(FRAMES), rotation, head, zeros, rotation, object_q, object_t, scale)


def _colliders(rng) -> tuple[Colliders, list[np.ndarray]]:
    """A sphere, a capsule, a plane and a second sphere left alone, with their keyed world
    matrices (the sphere's an ellipsoid's: scaled unevenly, turned)."""
    values = np.zeros((FRAMES, 4, FEATURES))
    keyed = []
    for f in range(FRAMES):
        q = quat_from_rotvec(rng.normal(size=3))
        m = _matrix(q, rng.normal(size=3)) @ np.diag([0.3, 0.1, 0.2, 1.0])
        keyed.append(m)
        values[f, 0, 0:3] = m[:3, 3]
        values[f, 0, 3:12] = np.linalg.inv(m[:3, :3]).ravel()
        values[f, 1, 0:6] = rng.normal(size=6)
        values[f, 2, 0:3] = rng.normal(size=3)
        normal = rng.normal(size=3)
        values[f, 2, 3:6] = normal / np.linalg.norm(normal)
        values[f, 3, 0:3] = rng.normal(size=3)
        values[f, 3, 3:12] = np.eye(3).ravel() * 5.0
    count = 4
    colliders = Colliders(
        tuple(f"c{k}" for k in range(count)),
        (SPHERE, CAPSULE, PLANE, SPHERE),
        np.zeros(count, bool),
        np.full(count, 0.02),
        np.zeros(count),
        np.zeros(count),
        np.zeros(count),
        0.0,
        24.0,
        values,
    )
    return colliders, keyed


def test_carried_samples_are_the_keyed_ones_times_d_k_inverse():
    rng = np.random.default_rng(21)
    object_q = quat_from_rotvec(rng.normal(size=(FRAMES, 3)))
    object_t = rng.normal(size=(FRAMES, 3))
    kd, keyed = _pose(rng, object_q, object_t, 1.7), _pose(rng, object_q, object_t, 1.7)
    colliders, spheres = _colliders(rng)
    rows = np.array([0, 1, 2])
    carrier = np.array([1, 0, 1])
    moved = carried_features(colliders, rows, *carrier_motion(kd, keyed, carrier))
    for f in range(FRAMES):

        def world(pose: KDPose, b: int, f: int = f) -> np.ndarray:
            q = quat_multiply(object_q[f], pose.rotation[f, b])
            return _matrix(q, pose.world_head[f, b], 1.7)

        shift = [world(kd, b) @ np.linalg.inv(world(keyed, b)) for b in carrier]
        shown = shift[0] @ spheres[f]
        np.testing.assert_allclose(moved.values[f, 0, 0:3], shown[:3, 3], atol=1e-12)
        np.testing.assert_allclose(
            moved.values[f, 0, 3:12], np.linalg.inv(shown[:3, :3]).ravel(), atol=1e-10
        )
        ends = colliders.values[f, 1, 0:6].reshape(2, 3)
        for e in range(2):
            expected = shift[1][:3, :3] @ ends[e] + shift[1][:3, 3]
            np.testing.assert_allclose(moved.values[f, 1, 3 * e : 3 * e + 3], expected, atol=1e-12)
        point, normal = colliders.values[f, 2, 0:3], colliders.values[f, 2, 3:6]
        np.testing.assert_allclose(
            moved.values[f, 2, 0:3], shift[2][:3, :3] @ point + shift[2][:3, 3], atol=1e-12
        )
        np.testing.assert_allclose(moved.values[f, 2, 3:6], shift[2][:3, :3] @ normal, atol=1e-12)
    np.testing.assert_array_equal(moved.values[:, 3], colliders.values[:, 3])
    assert np.abs(moved.values[:, :3] - colliders.values[:, :3]).max() > 0.1  # teeth


def test_a_carrier_that_did_not_move_leaves_the_samples():
    rng = np.random.default_rng(3)
    pose = _pose(rng, None, None, 1.0)
    colliders, _ = _colliders(rng)
    moved = carried_features(colliders, np.array([0, 1, 2]), *carrier_motion(pose, pose, [0, 1, 0]))
    np.testing.assert_allclose(moved.values, colliders.values, atol=1e-12)


def test_without_leaves_the_others_in_order():
    colliders, _ = _colliders(np.random.default_rng(4))
    rest = without(colliders, np.array([0, 2]))
    assert rest.names == ("c1", "c3")
    assert rest.shape == (CAPSULE, SPHERE)
    np.testing.assert_array_equal(rest.values, colliders.values[:, [1, 3]])
