"""Tier 2: ikd_addon.numerics.rotation_modes against mathutils and Blender's own pose evaluation."""

from __future__ import annotations

import numpy as np
import pytest
from rotation_samples import (
    SEED,
    euler_cos_middle,
    random_channels,
    random_unit_quats,
    same_rotation_error,
)

from ikd_addon.numerics import rotation_modes as rm

pytestmark = pytest.mark.blender


def _mathutils():
    """mathutils only becomes importable once the bpy module is loaded."""
    import bpy  # noqa: F401
    import mathutils

    return mathutils


@pytest.mark.parametrize("mode", rm.EULER_MODES)
def test_euler_matches_mathutils(mode: str) -> None:
    mu = _mathutils()

    rng = np.random.default_rng(SEED + 10)
    # float32-representable inputs, so only mathutils' float32 arithmetic differs.
    eul = rng.uniform(-3 * np.pi, 3 * np.pi, size=(2000, 3)).astype(np.float32).astype(float)
    mine = rm.channels_to_quaternion(mode, eul)
    ref_q = np.array([tuple(mu.Euler(e, mode).to_quaternion()) for e in eul])
    err_to_quat = np.abs(mine - ref_q).max()
    assert err_to_quat < 1e-6

    q = random_unit_quats(rng, 4000).astype(np.float32).astype(float)
    for span, tol in ((np.pi, 1e-6), (3 * np.pi, 2e-6)):
        ref = rng.uniform(-span, span, size=(4000, 3)).astype(np.float32).astype(float)
        mine = rm.quaternion_to_channels(mode, q, ref)
        theirs = np.array(
            [
                tuple(mu.Quaternion(qq).to_euler(mode, mu.Euler(rr, mode)))
                for qq, rr in zip(q, ref, strict=True)
            ]
        )
        err = np.abs(mine - theirs).max(axis=-1)
        cos_mid = euler_cos_middle(mode, mine)
        # mathutils is float32: atan2f of a float32 matrix is good to a few 1e-7, growing as
        # 1 / cos(middle angle); multi-turn results add the float32 spacing near 10 (1e-6)
        # and the float32 error of 2 pi (1.7e-7 a turn).
        assert err[cos_mid > 0.5].max() < tol
        # Same branch and same whole turns everywhere away from the float32 gimbal region.
        assert err[cos_mid > 1e-3].max() < 1e-3


def test_axis_angle_matches_mathutils() -> None:
    mu = _mathutils()

    rng = np.random.default_rng(SEED + 11)
    values = random_channels(rng, "AXIS_ANGLE", 2000).astype(np.float32).astype(float)
    mine = rm.channels_to_quaternion("AXIS_ANGLE", values)
    theirs = np.array([tuple(mu.Quaternion(v[1:], v[0])) for v in values])
    # Quaternion(axis, angle) wraps the angle into [-pi, pi] first (a sign flip of the
    # quaternion for odd turns); axis_angle_to_quat and the pose evaluation do not.
    assert same_rotation_error(mine, theirs).max() < 1e-6
    small = np.abs(values[:, 0]) < np.pi - 1e-3
    assert small.sum() > 100
    assert np.abs(mine[small] - theirs[small]).max() < 1e-6
    assert tuple(mu.Quaternion((0.0, 0.0, 0.0), 1.0)) == (1.0, 0.0, 0.0, 0.0)

    # Our inverse encodes the same rotation as mathutils' (axis, angle) reading of it.
    q = random_unit_quats(rng, 500)
    chans = rm.quaternion_to_channels("AXIS_ANGLE", q, random_channels(rng, "AXIS_ANGLE", 500))
    theirs = np.array([tuple(mu.Quaternion(c[1:], c[0])) for c in chans])
    assert same_rotation_error(theirs, q).max() < 1e-6


def test_quaternion_normalisation_matches_mathutils() -> None:
    mu = _mathutils()

    rng = np.random.default_rng(SEED + 12)
    values = random_channels(rng, "QUATERNION", 500).astype(np.float32).astype(float)
    theirs = np.array([tuple(mu.Quaternion(v).normalized()) for v in values])
    assert np.abs(rm.channels_to_quaternion("QUATERNION", values) - theirs).max() < 1e-6
    zero = np.array(tuple(mu.Quaternion((0.0, 0.0, 0.0, 0.0)).normalized()))
    np.testing.assert_allclose(rm.channels_to_quaternion("QUATERNION", np.zeros(4)), zero)


@pytest.fixture(scope="module")
def pose_bone():
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = bpy.data.armatures.new("IKDTestArm")
    ob = bpy.data.objects.new("IKDTestArm", arm)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    eb = arm.edit_bones.new("Bone")
    eb.head = (0.0, 0.0, 0.0)
    eb.tail = (0.3, 1.0, 0.2)
    eb.roll = 0.7
    bpy.ops.object.mode_set(mode="OBJECT")
    yield ob.pose.bones["Bone"]
    bpy.ops.wm.read_factory_settings(use_empty=True)


def _set_channels(pb, mode: str, values: np.ndarray) -> None:
    pb.rotation_mode = mode
    setattr(pb, rm.data_path(mode), tuple(float(v) for v in values))


def _pose_quat(pb) -> np.ndarray:
    import bpy

    bpy.context.view_layer.update()
    return np.array(tuple(pb.matrix_basis.to_quaternion()))


@pytest.mark.parametrize("mode", rm.ROTATION_MODES)
def test_matches_pose_bone(pose_bone, mode: str) -> None:
    rng = np.random.default_rng(SEED + 20)
    values = random_channels(rng, mode, 100).astype(np.float32).astype(float)
    for v in values:
        _set_channels(pose_bone, mode, v)
        expected = _pose_quat(pose_bone)
        assert same_rotation_error(rm.channels_to_quaternion(mode, v), expected) < 1e-6

    # Writing our channels back onto the bone reproduces the requested rotation.
    q = random_unit_quats(rng, 100)
    chans = rm.quaternion_to_channels(mode, q, random_channels(rng, mode, 100))
    for qq, c in zip(q, chans, strict=True):
        _set_channels(pose_bone, mode, c)
        assert same_rotation_error(_pose_quat(pose_bone), qq) < 1e-6


def test_pose_bone_degenerate_channels(pose_bone) -> None:
    """All-zero quaternion and zero axis, as the pose evaluation really treats them."""
    cases = [
        ("QUATERNION", np.zeros(4)),
        ("QUATERNION", np.array([0.0, 0.0, 3.0, 0.0])),
        ("AXIS_ANGLE", np.array([1.2, 0.0, 0.0, 0.0])),
        ("AXIS_ANGLE", np.array([1.2, 0.0, 0.0, 5.0])),
    ]
    for mode, v in cases:
        _set_channels(pose_bone, mode, v)
        expected = _pose_quat(pose_bone)
        assert same_rotation_error(rm.channels_to_quaternion(mode, v), expected) < 1e-6
