"""Tier 1: ikd_addon.numerics.rotation_modes against its own definitions (numpy only)."""

from __future__ import annotations

import numpy as np
import pytest
from rotation_samples import (
    SEED,
    euler_cos_middle,
    qmul,
    random_channels,
    random_unit_quats,
    same_rotation_error,
)

from ikd_addon.numerics import rotation_modes as rm

pytestmark = pytest.mark.core


def test_mode_tables() -> None:
    assert rm.ROTATION_MODES == (
        "QUATERNION",
        "XYZ",
        "XZY",
        "YXZ",
        "YZX",
        "ZXY",
        "ZYX",
        "AXIS_ANGLE",
    )
    assert [rm.channel_count(m) for m in rm.ROTATION_MODES] == [4, 3, 3, 3, 3, 3, 3, 4]
    assert rm.data_path("QUATERNION") == "rotation_quaternion"
    assert rm.data_path("AXIS_ANGLE") == "rotation_axis_angle"
    assert all(rm.data_path(m) == "rotation_euler" for m in rm.EULER_MODES)
    with pytest.raises(ValueError):
        rm.channel_count("QUAT")
    with pytest.raises(ValueError):
        rm.channels_to_quaternion("XYZ", np.zeros(4))


@pytest.mark.parametrize("mode", rm.ROTATION_MODES)
def test_round_trip(mode: str) -> None:
    rng = np.random.default_rng(SEED)
    values = random_channels(rng, mode, 5000)
    q = rm.channels_to_quaternion(mode, values)
    assert q.shape == (5000, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    back = rm.quaternion_to_channels(mode, q, values)
    assert np.abs(back - values).max() < 1e-9


@pytest.mark.parametrize("mode", rm.ROTATION_MODES)
def test_result_represents_rotation(mode: str) -> None:
    """With an unrelated reference the channels still encode exactly the given rotation."""
    rng = np.random.default_rng(SEED + 1)
    q = random_unit_quats(rng, 5000)
    ref = random_channels(rng, mode, 5000)
    chans = rm.quaternion_to_channels(mode, q, ref)
    assert same_rotation_error(rm.channels_to_quaternion(mode, chans), q).max() < 1e-12


@pytest.mark.parametrize("mode", rm.EULER_MODES)
def test_euler_is_closest_to_reference(mode: str) -> None:
    """Whole turns are matched per angle: every angle lies within pi of the reference."""
    rng = np.random.default_rng(SEED + 2)
    q = random_unit_quats(rng, 5000)
    ref = rng.uniform(-20.0, 20.0, size=(5000, 3))
    chans = rm.quaternion_to_channels(mode, q, ref)
    assert np.abs(chans - ref).max() <= np.pi + 1e-9


@pytest.mark.parametrize("mode", rm.ROTATION_MODES)
def test_continuity(mode: str) -> None:
    """A tiny change of the rotation gives a tiny change of the channels."""
    rng = np.random.default_rng(SEED + 3)
    n = 3000
    q = random_unit_quats(rng, n)
    chans = rm.quaternion_to_channels(mode, q, random_channels(rng, mode, n))
    step = 1e-7
    dq = np.concatenate((np.ones((n, 1)), 0.5 * step * rng.normal(size=(n, 3))), axis=-1)
    q2 = qmul(dq, q)
    chans2 = rm.quaternion_to_channels(mode, q2, chans)
    change = np.abs(chans2 - chans).max(axis=-1)
    if mode in rm.EULER_MODES:
        # Near gimbal lock Euler angles move by ~step / cos(middle).
        ok = euler_cos_middle(mode, chans) > 1e-2
        assert ok.sum() > 0.9 * n
        change = change[ok]
    scale = np.max(np.abs(chans), axis=-1).max() if mode == "QUATERNION" else 1.0
    assert change.max() < 1e3 * step * scale


def test_quaternion_hemisphere_and_norm() -> None:
    q = np.array([0.5, 0.5, -0.5, 0.5])
    ref = -2.5 * q + np.array([0.01, 0.0, 0.0, 0.0])
    out = rm.quaternion_to_channels("QUATERNION", q, ref)
    np.testing.assert_allclose(np.linalg.norm(out), np.linalg.norm(ref), atol=1e-12)
    assert out @ ref > 0.0
    np.testing.assert_allclose(out / np.linalg.norm(out), -q, atol=1e-12)
    # Same hemisphere: sign kept; zero reference: unit result.
    np.testing.assert_allclose(rm.quaternion_to_channels("QUATERNION", q, 3 * q), 3 * q)
    np.testing.assert_allclose(rm.quaternion_to_channels("QUATERNION", q, np.zeros(4)), q)


def test_quaternion_channels_normalised_like_blender() -> None:
    np.testing.assert_allclose(
        rm.channels_to_quaternion("QUATERNION", [2.0, 0.0, 0.0, 0.0]), [1, 0, 0, 0]
    )
    # Blender's normalize_qt turns the all-zero quaternion into (0, 1, 0, 0).
    np.testing.assert_allclose(rm.channels_to_quaternion("QUATERNION", np.zeros(4)), [0, 1, 0, 0])


def test_axis_angle_special_cases() -> None:
    # A zero axis is the identity, whatever the angle.
    np.testing.assert_allclose(
        rm.channels_to_quaternion("AXIS_ANGLE", [1.3, 0.0, 0.0, 0.0]), [1, 0, 0, 0]
    )
    # Identity keeps the reference axis (and its length) and the nearest whole turn.
    ref = np.array([6.0, 0.0, 0.0, 2.0])
    out = rm.quaternion_to_channels("AXIS_ANGLE", [1.0, 0.0, 0.0, 0.0], ref)
    np.testing.assert_allclose(out, [2 * np.pi, 0.0, 0.0, 2.0], atol=1e-15)
    # The axis flips to the reference's side, the angle with it; the axis length is kept.
    q = rm.channels_to_quaternion("AXIS_ANGLE", [0.5, 1.0, 0.0, 0.0])
    out = rm.quaternion_to_channels("AXIS_ANGLE", q, [-0.4, -0.6, 0.8, 0.0])
    np.testing.assert_allclose(out, [-0.5, -1.0, 0.0, 0.0], atol=1e-15)
    out = rm.quaternion_to_channels("AXIS_ANGLE", q, [-0.4, -3.0, 0.0, 4.0])
    np.testing.assert_allclose(out, [-0.5, -5.0, 0.0, 0.0], atol=1e-14)
    # No reference axis and no rotation: Blender's default Y axis.
    out = rm.quaternion_to_channels("AXIS_ANGLE", [1.0, 0.0, 0.0, 0.0], np.zeros(4))
    np.testing.assert_allclose(out, [0.0, 0.0, 1.0, 0.0])


@pytest.mark.parametrize("mode", rm.EULER_MODES)
def test_euler_gimbal_lock_keeps_reference_split(mode: str) -> None:
    """Exactly in gimbal lock the reference's last angle is kept, so nothing jumps."""
    j = "XYZ".index(mode[1])
    ref = np.array([0.4, -1.1, 0.9])
    for middle in (np.pi / 2, -np.pi / 2, 3 * np.pi / 2):
        ref[j] = middle
        q = rm.channels_to_quaternion(mode, ref)
        out = rm.quaternion_to_channels(mode, q, ref)
        assert np.abs(out - ref).max() < 1e-9
        # Slightly away from the lock the split is still well defined and near.
        near = ref.copy()
        near[j] += 1e-6
        out = rm.quaternion_to_channels(mode, rm.channels_to_quaternion(mode, near), ref)
        assert np.abs(out - near).max() < 1e-8


def test_broadcasting_and_shapes() -> None:
    rng = np.random.default_rng(SEED + 4)
    q = random_unit_quats(rng, 12).reshape(3, 4, 4)
    ref = np.array([0.1, 0.2, 0.3])
    for mode in rm.ROTATION_MODES:
        r = ref if mode in rm.EULER_MODES else np.array([0.1, 0.2, 0.3, 0.4])
        chans = rm.quaternion_to_channels(mode, q, r)
        assert chans.shape == (3, 4, rm.channel_count(mode))
        # Every element of the batch is what converting it on its own gives.
        for index in np.ndindex(3, 4):
            single = rm.quaternion_to_channels(mode, q[index], r)
            np.testing.assert_allclose(single, chans[index], atol=1e-15)
        back = rm.channels_to_quaternion(mode, chans)
        assert back.shape == (3, 4, 4)
        assert same_rotation_error(back, q).max() < 1e-12


def test_bone_channels_by_mode_are_each_bone_converted_on_its_own() -> None:
    rng = np.random.default_rng(SEED + 5)
    modes = ["XYZ", "QUATERNION", "ZXY", "XYZ", "AXIS_ANGLE", "QUATERNION"]
    q = random_unit_quats(rng, 7 * len(modes)).reshape(7, len(modes), 4)
    refs = [random_channels(rng, mode, 7) for mode in modes]
    out = rm.quaternions_to_bone_channels(modes, q, refs)
    assert len(out) == len(modes)
    for k, mode in enumerate(modes):
        np.testing.assert_array_equal(out[k], rm.quaternion_to_channels(mode, q[:, k], refs[k]))
        assert same_rotation_error(rm.channels_to_quaternion(mode, out[k]), q[:, k]).max() < 1e-12
    assert rm.quaternions_to_bone_channels([], q[:, :0], []) == []
    with pytest.raises(ValueError, match="6 modes for 5 bones"):
        rm.quaternions_to_bone_channels(modes, q[:, :5], refs)
