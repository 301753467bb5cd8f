"""Tier 1: bakes write continuous curves (``rotation_modes.continuous_channels``): each frame
the equivalent nearest the frame before, the same rotations as the per-frame conversion."""

from __future__ import annotations

import numpy as np
import pytest
from rotation_samples import same_rotation_error

from ikd_addon.numerics import rotation_modes as rm

pytestmark = pytest.mark.core


def spin(axis, angles) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    half = 0.5 * np.asarray(angles)
    return np.concatenate((np.cos(half)[:, None], np.sin(half)[:, None] * axis), axis=1)


def largest_step(values: np.ndarray) -> float:
    return float(np.max(np.abs(np.diff(values, axis=0))))


@pytest.mark.parametrize("mode", rm.EULER_MODES)
def test_a_turn_and_a_half_is_one_continuous_euler_curve(mode):
    angles = np.linspace(0.0, 3.0 * np.pi, 97)  # 0.1 rad a frame about a tilted axis
    quats = spin((0.3, 0.2, 1.0), angles)
    reference = np.zeros((len(angles), 3))  # an unkeyed bone: its static pose every frame
    nearest = rm.quaternion_to_channels(mode, quats, reference)
    filtered = rm.continuous_channels(mode, quats, reference)
    assert largest_step(nearest) > 3.0, "nearest the static pose jumps a branch"
    # 0.1 rad a frame; passing near gimbal lock an Euler angle moves faster, never a branch
    assert largest_step(filtered) < 1.0
    back = rm.channels_to_quaternion(mode, filtered)
    assert np.max(same_rotation_error(back, quats)) < 1e-9


def test_quaternion_curves_keep_a_continuous_sign():
    angles = np.linspace(0.0, 4.0 * np.pi, 121)
    quats = spin((1.0, 0.0, 0.0), angles)
    reference = np.tile([1.0, 0.0, 0.0, 0.0], (len(angles), 1))
    nearest = rm.quaternion_to_channels("QUATERNION", quats, reference)
    filtered = rm.continuous_channels("QUATERNION", quats, reference)
    assert largest_step(nearest) > 1.0
    assert largest_step(filtered) < 0.06
    assert np.max(same_rotation_error(filtered, quats)) < 1e-12


def test_axis_angle_curves_unwrap():
    angles = np.linspace(0.1, 3.0 * np.pi, 91)
    quats = spin((0.0, 1.0, 1.0), angles)
    reference = np.tile([0.0, 0.0, 1.0, 0.0], (len(angles), 1))
    filtered = rm.continuous_channels("AXIS_ANGLE", quats, reference)
    assert largest_step(filtered) < 0.2
    back = rm.channels_to_quaternion("AXIS_ANGLE", filtered)
    assert np.max(same_rotation_error(back, quats)) < 1e-9


def test_the_first_frame_is_nearest_the_reference_and_bones_are_independent():
    quats = np.stack([spin((0, 0, 1), [0.1, 0.2]), spin((1, 0, 0), [2.0, 2.1])], axis=1)
    refs = [np.array([[0.0, 0.0, 2 * np.pi], [0.0, 0.0, 0.0]]), np.zeros((2, 3))]
    out = rm.continuous_bone_channels(["XYZ", "ZXY"], quats, refs)
    np.testing.assert_allclose(out[0][0], [0.0, 0.0, 2 * np.pi + 0.1], atol=1e-12)
    np.testing.assert_allclose(out[0][1], [0.0, 0.0, 2 * np.pi + 0.2], atol=1e-12)
    alone = rm.continuous_channels("ZXY", quats[:, 1], refs[1])
    np.testing.assert_array_equal(out[1], alone)
