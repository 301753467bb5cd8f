"""Tier 1: the IKD layer's deltas (numpy only): a bone turned about its evaluated head into its
KD rotation keeps its scale and its head; levels and the member above come parents first."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon.motion.layer_deltas import (
    delta_channels,
    delta_onto,
    layer_levels,
    nearest_member_above,
    quat_matrix,
    rotation_part,
)
from ikd_addon.numerics.rotations import matrix_to_quat, quat_from_rotvec

pytestmark = pytest.mark.core


def scaled_pose(rotvec, head, scale) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = quat_matrix(quat_from_rotvec(np.array(rotvec))) @ np.diag(scale)
    m[:3, 3] = head
    return m


def test_the_delta_turns_the_bone_into_its_kd_rotation_about_its_head_keeping_its_scale():
    evaluated = scaled_pose((0.3, -0.2, 0.5), (0.1, 0.4, 1.2), (0.8, 1.3, 0.8))
    kd = quat_from_rotvec(np.array([-0.4, 0.1, 0.9]))
    shown = delta_onto(kd, evaluated) @ evaluated
    np.testing.assert_allclose(shown[:3, 3], evaluated[:3, 3], atol=1e-12)
    np.testing.assert_allclose(rotation_part(shown), quat_matrix(kd), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(shown[:3, :3], axis=0), (0.8, 1.3, 0.8), atol=1e-12)


def test_the_delta_of_a_bone_already_at_its_kd_rotation_is_the_identity():
    evaluated = scaled_pose((0.2, 0.1, -0.3), (0.0, 1.0, 0.5), (1.0, 1.0, 1.0))
    kd = matrix_to_quat(evaluated[:3, :3])
    np.testing.assert_allclose(delta_onto(kd, evaluated), np.eye(4), atol=1e-12)


def test_delta_channels_keep_the_quaternion_sign_continuous():
    turns = np.array(
        [
            delta_onto(quat_from_rotvec(np.array([0.0, 0.0, a])), np.eye(4))
            for a in np.linspace(0.0, 6.0, 13)
        ]
    )
    q = delta_channels(turns)[:, 3:]
    assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0.0)


def test_levels_and_the_member_above_skip_the_bones_between():
    parents = np.array([-1, 0, 1, 2, 3, 1])
    members = np.array([1, 3, 4, 5])  # bone 2 is not on the layer
    np.testing.assert_array_equal(layer_levels(parents, members), [0, 1, 2, 1])
    np.testing.assert_array_equal(nearest_member_above(parents, members), [-1, 0, 1, 0])
