"""Tests for ikd_addon.rotation_modes: numpy-only core, then checks against Blender itself."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon import rotation_modes as rm

SEED = 20250101


def _random_unit_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _same_rotation_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance between unit quaternions modulo sign (0 for the same rotation)."""
    return np.minimum(np.abs(a - b).max(axis=-1), np.abs(a + b).max(axis=-1))


def _random_channels(rng: np.random.Generator, mode: str, n: int) -> np.ndarray:
    """Random channel values as an animator may key them: multi-turn, unnormalised."""
    if mode == "QUATERNION":
        q = _random_unit_quats(rng, n)
        return q * rng.uniform(0.3, 3.0, size=(n, 1))
    if mode == "AXIS_ANGLE":
        axis = rng.normal(size=(n, 3))
        axis *= rng.uniform(0.5, 2.0, size=(n, 1)) / np.linalg.norm(axis, axis=-1, keepdims=True)
        angle = rng.uniform(-4 * np.pi, 4 * np.pi, size=(n, 1))
        return np.concatenate((angle, axis), axis=-1)
    return rng.uniform(-25.0, 25.0, size=(n, 3))


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product, (w, x, y, z), broadcast over leading dimensions."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def _euler_cos_middle(mode: str, eul: np.ndarray) -> np.ndarray:
    """|cos| of the middle Euler angle; small means near gimbal lock (ill-conditioned)."""
    return np.abs(np.cos(eul[..., "XYZ".index(mode[1])]))


# ------------------------------------------------------------------ core (numpy only)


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
    values = _random_channels(rng, mode, 5000)
    q = rm.channels_to_quaternion(mode, values)
    assert q.shape == (5000, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    back = rm.quaternion_to_channels(mode, q, values)
    assert np.abs(back - values).max() < 1e-9


@pytest.mark.parametrize("mode", rm.ROTATION_MODES)
def test_result_represents_rotation(mode: str) -> None:
    """With an unrelated reference the channels still encode exactly the given rotation."""
    rng = np.random.default_rng(SEED + 1)
    q = _random_unit_quats(rng, 5000)
    ref = _random_channels(rng, mode, 5000)
    chans = rm.quaternion_to_channels(mode, q, ref)
    assert _same_rotation_error(rm.channels_to_quaternion(mode, chans), q).max() < 1e-12


@pytest.mark.parametrize("mode", rm.EULER_MODES)
def test_euler_is_closest_to_reference(mode: str) -> None:
    """Whole turns are matched per angle: every angle lies within pi of the reference."""
    rng = np.random.default_rng(SEED + 2)
    q = _random_unit_quats(rng, 5000)
    ref = rng.uniform(-20.0, 20.0, size=(5000, 3))
    chans = rm.quaternion_to_channels(mode, q, ref)
    assert np.abs(chans - ref).max() <= np.pi + 1e-9


@pytest.mark.parametrize("mode", rm.ROTATION_MODES)
def test_continuity(mode: str) -> None:
    """A tiny change of the rotation gives a tiny change of the channels."""
    rng = np.random.default_rng(SEED + 3)
    n = 3000
    q = _random_unit_quats(rng, n)
    chans = rm.quaternion_to_channels(mode, q, _random_channels(rng, mode, n))
    step = 1e-7
    dq = np.concatenate((np.ones((n, 1)), 0.5 * step * rng.normal(size=(n, 3))), axis=-1)
    q2 = _qmul(dq, q)
    chans2 = rm.quaternion_to_channels(mode, q2, chans)
    change = np.abs(chans2 - chans).max(axis=-1)
    if mode in rm.EULER_MODES:
        # Near gimbal lock Euler angles move by ~step / cos(middle).
        ok = _euler_cos_middle(mode, chans) > 1e-2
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
    q = _random_unit_quats(rng, 12).reshape(3, 4, 4)
    ref = np.array([0.1, 0.2, 0.3])
    for mode in rm.ROTATION_MODES:
        r = ref if mode in rm.EULER_MODES else np.array([0.1, 0.2, 0.3, 0.4])
        chans = rm.quaternion_to_channels(mode, q, r)
        assert chans.shape == (3, 4, rm.channel_count(mode))
        assert rm.channels_to_quaternion(mode, chans).shape == (3, 4, 4)
        single = rm.quaternion_to_channels(mode, q[1, 2], r)
        np.testing.assert_allclose(single, chans[1, 2], atol=1e-15)


# ------------------------------------------------------------------ against Blender


def _mathutils():
    """mathutils only becomes importable once the bpy module is loaded."""
    import bpy  # noqa: F401
    import mathutils

    return mathutils


@pytest.mark.blender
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

    q = _random_unit_quats(rng, 4000).astype(np.float32).astype(float)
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
        cos_mid = _euler_cos_middle(mode, mine)
        # mathutils is float32: atan2f of a float32 matrix is good to a few 1e-7, growing as
        # 1 / cos(middle angle); multi-turn results add the float32 spacing near 10 (1e-6)
        # and the float32 error of 2 pi (1.7e-7 a turn).
        assert err[cos_mid > 0.5].max() < tol
        # Same branch and same whole turns everywhere away from the float32 gimbal region.
        assert err[cos_mid > 1e-3].max() < 1e-3


@pytest.mark.blender
def test_axis_angle_matches_mathutils() -> None:
    mu = _mathutils()

    rng = np.random.default_rng(SEED + 11)
    values = _random_channels(rng, "AXIS_ANGLE", 2000).astype(np.float32).astype(float)
    mine = rm.channels_to_quaternion("AXIS_ANGLE", values)
    theirs = np.array([tuple(mu.Quaternion(v[1:], v[0])) for v in values])
    # Quaternion(axis, angle) wraps the angle into [-pi, pi] first (a sign flip of the
    # quaternion for odd turns); axis_angle_to_quat and the pose evaluation do not.
    assert _same_rotation_error(mine, theirs).max() < 1e-6
    small = np.abs(values[:, 0]) < np.pi - 1e-3
    assert small.sum() > 100
    assert np.abs(mine[small] - theirs[small]).max() < 1e-6
    assert tuple(mu.Quaternion((0.0, 0.0, 0.0), 1.0)) == (1.0, 0.0, 0.0, 0.0)

    # Our inverse encodes the same rotation as mathutils' (axis, angle) reading of it.
    q = _random_unit_quats(rng, 500)
    chans = rm.quaternion_to_channels("AXIS_ANGLE", q, _random_channels(rng, "AXIS_ANGLE", 500))
    theirs = np.array([tuple(mu.Quaternion(c[1:], c[0])) for c in chans])
    assert _same_rotation_error(theirs, q).max() < 1e-6


@pytest.mark.blender
def test_quaternion_normalisation_matches_mathutils() -> None:
    mu = _mathutils()

    rng = np.random.default_rng(SEED + 12)
    values = _random_channels(rng, "QUATERNION", 500).astype(np.float32).astype(float)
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


@pytest.mark.blender
@pytest.mark.parametrize("mode", rm.ROTATION_MODES)
def test_matches_pose_bone(pose_bone, mode: str) -> None:
    rng = np.random.default_rng(SEED + 20)
    values = _random_channels(rng, mode, 100).astype(np.float32).astype(float)
    for v in values:
        _set_channels(pose_bone, mode, v)
        expected = _pose_quat(pose_bone)
        assert _same_rotation_error(rm.channels_to_quaternion(mode, v), expected) < 1e-6

    # Writing our channels back onto the bone reproduces the requested rotation.
    q = _random_unit_quats(rng, 100)
    chans = rm.quaternion_to_channels(mode, q, _random_channels(rng, mode, 100))
    for qq, c in zip(q, chans, strict=True):
        _set_channels(pose_bone, mode, c)
        assert _same_rotation_error(_pose_quat(pose_bone), qq) < 1e-6


@pytest.mark.blender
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
        assert _same_rotation_error(rm.channels_to_quaternion(mode, v), expected) < 1e-6
