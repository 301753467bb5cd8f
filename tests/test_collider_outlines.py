"""Tier 1: what the overlay draws of the colliders (outlines and contact crosses), computed
without Blender."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon.collider_outlines import (
    CIRCLE_POINTS,
    bone_lines,
    capsule_outline,
    collider_lines,
    contact_points,
    crosses,
    ellipsoid_outline,
    plane_outline,
)
from ikd_addon.dynamics.colliders import Colliders

pytestmark = pytest.mark.core


def _colliders(shapes, values, radii=(0.0, 0.0), thickness=0.02) -> Colliders:
    n = len(shapes)
    return Colliders(
        tuple(f"C{k}" for k in range(n)),
        tuple(shapes),
        np.zeros(n, bool),
        np.full(n, thickness),
        np.zeros(n),
        np.full(n, radii[0]),
        np.full(n, radii[1]),
        1.0,
        24.0,
        np.asarray(values, float)[None],
    )


def _sphere(centre, radius) -> np.ndarray:
    row = np.zeros(12)
    row[0:3] = centre
    row[3:12] = (np.eye(3) / radius).ravel()
    return row


def test_a_sphere_is_three_circles_at_its_radius():
    centre = np.array([1.0, -2.0, 0.5])
    lines = ellipsoid_outline(centre, (np.eye(3) / 0.3).ravel())
    assert lines.shape == (3 * 2 * CIRCLE_POINTS, 3)
    np.testing.assert_allclose(np.linalg.norm(lines - centre, axis=1), 0.3, atol=1e-12)
    # one circle in each plane of the axes: each has a coordinate that stays at the centre's
    rings = lines.reshape(3, -1, 3)
    flat = [int(np.argmin(np.ptp(ring, axis=0))) for ring in rings]
    assert sorted(flat) == [0, 1, 2]


def test_an_ellipsoid_reaches_its_semi_axes():
    to_unit = np.diag([1 / 0.5, 1 / 0.2, 1 / 0.1])
    lines = ellipsoid_outline(np.zeros(3), to_unit.ravel())
    np.testing.assert_allclose(np.abs(lines).max(axis=0), [0.5, 0.2, 0.1], atol=1e-12)
    local = lines @ to_unit.T
    np.testing.assert_allclose(np.linalg.norm(local, axis=1), 1.0, atol=1e-12)


def test_a_capsule_is_two_circles_and_four_sides():
    head, tail = np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
    lines = capsule_outline(head, tail, 0.1, 0.05)
    assert lines.shape == (2 * 2 * CIRCLE_POINTS + 8, 3)
    ring_head = lines[: 2 * CIRCLE_POINTS]
    ring_tail = lines[2 * CIRCLE_POINTS : 4 * CIRCLE_POINTS]
    np.testing.assert_allclose(ring_head[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ring_head[:, :2], axis=1), 0.1, atol=1e-12)
    np.testing.assert_allclose(ring_tail[:, 2], 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ring_tail[:, :2], axis=1), 0.05, atol=1e-12)
    sides = lines[4 * CIRCLE_POINTS :].reshape(4, 2, 3)
    np.testing.assert_allclose(np.linalg.norm(sides[:, 0, :2], axis=1), 0.1, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(sides[:, 1, :2], axis=1), 0.05, atol=1e-12)


def test_a_plane_is_a_square_in_the_plane():
    normal = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)
    point = np.array([0.0, 0.0, 2.0])
    lines = plane_outline(point, normal, size=2.0)
    assert lines.shape == (8, 3)
    np.testing.assert_allclose((lines - point) @ normal, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(lines - point, axis=1), np.sqrt(2.0), atol=1e-12)
    edges = lines.reshape(4, 2, 3)
    np.testing.assert_allclose(np.linalg.norm(edges[:, 1] - edges[:, 0], axis=1), 2.0)


def test_collider_lines_of_every_shape_and_the_bones():
    plane = np.zeros(12)
    plane[3:6] = (0.0, 0.0, 1.0)
    capsule = np.zeros(12)
    capsule[3:6] = (1.0, 0.0, 0.0)
    set_ = _colliders(
        ("SPHERE", "CAPSULE", "PLANE"), [_sphere((0, 0, 1), 0.2), capsule, plane], (0.1, 0.1)
    )
    lines = collider_lines(set_, set_.values[0])
    ring = 2 * CIRCLE_POINTS
    assert lines.shape == (3 * ring + 2 * ring + 8 + 8, 3)
    bones = bone_lines(np.zeros((2, 3)), np.array([[0, 0, 1.0], [1.0, 0, 0]]), np.full(2, 0.02))
    assert bones.shape == (2 * (2 * ring + 8), 3)
    assert collider_lines(_colliders((), np.zeros((0, 12))), np.zeros((0, 12))).shape == (0, 3)


def test_a_contact_is_marked_at_the_segments_closest_point():
    ball = _colliders(("SPHERE",), [_sphere((0.0, 0.0, 0.0), 0.1)], thickness=0.02)
    heads = np.array([[-0.5, 0.125, 0.0], [-0.5, 0.5, 0.0]])
    tails = np.array([[0.5, 0.125, 0.0], [0.5, 0.5, 0.0]])
    radius = np.array([0.01, 0.01])
    # the first bone's capsule is 15 mm from the ball (within 20 mm), the second far away
    points = contact_points(ball, ball.values[0], heads, tails, radius)
    np.testing.assert_allclose(points, [[0.0, 0.125, 0.0]], atol=1e-12)
    thin = _colliders(("SPHERE",), [_sphere((0.0, 0.0, 0.0), 0.1)], thickness=0.01)
    assert contact_points(thin, thin.values[0], heads, tails, radius).shape == (0, 3)
    ignored = np.array([[False, False]])
    assert contact_points(ball, ball.values[0], heads, tails, radius, ignored).shape == (0, 3)


def test_crosses_are_three_short_lines_through_each_point():
    lines = crosses(np.array([[1.0, 2.0, 3.0]]), size=0.01)
    assert lines.shape == (6, 3)
    np.testing.assert_allclose(lines.reshape(3, 2, 3).mean(axis=1), [[1.0, 2.0, 3.0]] * 3)
    np.testing.assert_allclose(np.linalg.norm(lines[1] - lines[0]), 0.02)
