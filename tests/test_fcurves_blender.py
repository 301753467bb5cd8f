"""ikd_addon.fcurves against Blender itself, and operators.curves.fcurve_io (needs bpy)."""

from __future__ import annotations

import numpy as np
import pytest
from _pkg import import_extension_module

pytestmark = pytest.mark.blender

fc = import_extension_module("ikd_addon.fcurves")
fio = import_extension_module("operators.curves.fcurve_io")
channels = import_extension_module("operators.curves.channels")
at = import_extension_module("ikd_addon.motion.action_trajectory")

SEED = 20250215
EPS32 = float(np.finfo(np.float32).eps)
HANDLE_TYPES = ["FREE", "ALIGNED", "VECTOR", "AUTO", "AUTO_CLAMPED"]


@pytest.fixture
def fcurve_bag():
    """A fresh scene with an armature and an action, and the F-curve collection the armature
    plays (the action's channelbag for its slot from Blender 4.4 on, ``action.fcurves``
    before)."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = bpy.data.armatures.new("IKDFcArm")
    ob = bpy.data.objects.new("IKDFcArm", arm)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    bone = arm.edit_bones.new("Bone")
    bone.head = (0.0, 0.0, 0.0)
    bone.tail = (0.0, 0.0, 1.0)
    bpy.ops.object.mode_set(mode="OBJECT")
    action = bpy.data.actions.new("IKDFcAction")
    ob.animation_data_create()
    ob.animation_data.action = action
    bag = channels.fcurve_collection(action, ob, create=True)
    if hasattr(ob.animation_data, "action_slot"):
        assert ob.animation_data.action_slot is not None, "the armature must play the new slot"
    yield ob, bag
    bpy.ops.wm.read_factory_settings(use_empty=True)


def _random_blender_curve(bag, rng, path, index, ipos, n=None, update=None):
    """Keys set one by one through the API as an animator's file may hold them."""
    fcurve = bag.new(path, index=index)
    n = int(rng.integers(1, 8)) if n is None else n
    x = np.cumsum(rng.uniform(0.7, 12.0, n)) - 20.0
    y = rng.normal(0.0, 2.0, n)
    kp = fcurve.keyframe_points
    kp.add(n)
    for i, k in enumerate(kp):
        k.co = (x[i], y[i])
        k.interpolation = str(rng.choice(ipos))
        k.easing = str(rng.choice(list(fc.EASINGS)))
        k.back = rng.uniform(0.0, 3.0)
        k.amplitude = float(rng.choice([0.0, rng.uniform(0.0, 6.0)]))
        k.period = float(rng.choice([0.0, rng.uniform(0.5, 6.0)]))
        left = str(rng.choice(HANDLE_TYPES))
        k.handle_left_type = left
        k.handle_right_type = left if rng.random() < 0.7 else str(rng.choice(["FREE", "VECTOR"]))
        k.handle_left = (x[i] - rng.uniform(0.0, 10.0), y[i] + rng.normal(0.0, 2.0))
        k.handle_right = (x[i] + rng.uniform(0.0, 10.0), y[i] + rng.normal(0.0, 2.0))
        k.type = str(rng.choice(["KEYFRAME", "BREAKDOWN", "EXTREME"]))
    fcurve.extrapolation = str(rng.choice(["CONSTANT", "LINEAR"]))
    if update if update is not None else rng.random() < 0.7:
        fcurve.update()  # computes AUTO / AUTO_CLAMPED / VECTOR / ALIGNED handles
    return fcurve


def _grid(keys, extra=12.0, count=2001):
    """Dense float32 frames around and beyond the keys, plus frames on and next to keys."""
    x = keys.frames
    lo, hi = (x[0], x[-1]) if len(keys) else (-10.0, 10.0)
    g = np.linspace(lo - extra, hi + extra, count)
    g = np.concatenate((g, x, x + 3e-4, x - 3e-4))
    return np.unique(g.astype(np.float32)).astype(np.float64)


def _blender_eval(fcurve, frames):
    return np.array([fcurve.evaluate(f) for f in frames])


def _frame_precision_tol(keys, frames, ref):
    """Blender's float32 arithmetic: 1e-5 of the value scale plus |slope| * some frame ulps.

    Blender solves the Bezier cubic from float32 coefficients, so its frame-to-u step is off by
    up to ~1e-4 frames on ill-conditioned segments (the float32 mimic reproduces that exactly).
    """
    scale = max(1.0, float(np.abs(ref).max()))
    steep = np.maximum(np.abs(fc.slope(keys, frames, "left")), np.abs(fc.slope(keys, frames)))
    span = max(1.0, float(np.abs(keys.frames).max())) if len(keys) else 1.0
    return 1e-5 * scale + 64 * EPS32 * span * steep


def test_enum_codes_match_blender():
    import bpy

    props = bpy.types.Keyframe.bl_rna.properties
    for prop, table in (
        ("interpolation", fc.INTERPOLATIONS),
        ("easing", fc.EASINGS),
        ("handle_left_type", fc.HANDLE_TYPES),
        ("handle_right_type", fc.HANDLE_TYPES),
        ("type", fc.KEYFRAME_TYPES),
    ):
        items = {i.identifier: i.value for i in props[prop].enum_items}
        assert items == table
    items = bpy.types.FCurve.bl_rna.properties["extrapolation"].enum_items
    assert tuple(i.identifier for i in items) == fc.EXTRAPOLATIONS


def test_evaluate_matches_blender(fcurve_bag):
    _, bag = fcurve_bag
    rng = np.random.default_rng(SEED)
    all_types = list(fc.INTERPOLATIONS)
    worst64 = worst32 = 0.0
    seen_types: set[str] = set()
    for trial in range(160):
        ipos = (
            ["BEZIER"]
            if trial % 3 == 0
            else (["BEZIER", "LINEAR"] if trial % 3 == 1 else all_types)
        )
        fcurve = _random_blender_curve(bag, rng, "location", trial % 3, ipos)
        keys = fio.read_keys(fcurve)
        seen_types.update(fc.names(keys.interpolation, fc.INTERPOLATIONS))
        frames = _grid(keys)
        ref = _blender_eval(fcurve, frames)
        scale = max(1.0, float(np.abs(ref).max()))
        mine32 = fc.evaluate(keys, frames, float32=True)
        mine = fc.evaluate(keys, frames)
        # The float32 mimic reproduces Blender's arithmetic (easings are float64: ~1e-6).
        err32 = np.abs(mine32 - ref) / scale
        worst32 = max(worst32, float(err32.max()))
        assert err32.max() < 5e-6, (trial, float(err32.max()))
        # The exact (float64) curve differs by Blender's own float32 rounding only.
        err = np.abs(mine - ref)
        tol = _frame_precision_tol(keys, frames, ref)
        assert np.all(err <= tol), (trial, float((err / tol).max()))
        worst64 = max(worst64, float((err / scale).max()))
        bag.remove(fcurve)
    assert seen_types == set(all_types)
    print(f"max relative error: float32 mimic {worst32:.2e}, float64 {worst64:.2e}")


def test_evaluate_handles_on_the_wrong_side(fcurve_bag):
    """Handles past their key (possible from Python without update()): x(u) is not monotonic
    and Blender takes the first root its cubic solver finds; the float32 mimic follows it."""
    _, bag = fcurve_bag
    rng = np.random.default_rng(SEED + 5)
    worst = worst32 = 0.0
    for _ in range(60):
        fcurve = bag.new("location", index=0)
        x = np.cumsum(rng.uniform(1.0, 10.0, 4))
        y = rng.normal(0.0, 2.0, 4)
        kp = fcurve.keyframe_points
        kp.add(4)
        for i, k in enumerate(kp):
            k.co = (x[i], y[i])
            k.handle_left_type = k.handle_right_type = "FREE"
            k.handle_left = (x[i] + rng.uniform(-6.0, 3.0), y[i] + rng.normal(0.0, 2.0))
            k.handle_right = (x[i] + rng.uniform(-3.0, 6.0), y[i] + rng.normal(0.0, 2.0))
        keys = fio.read_keys(fcurve)
        frames = _grid(keys, count=1001)
        ref = _blender_eval(fcurve, frames)
        scale = max(1.0, float(np.abs(ref).max()))
        worst32 = max(worst32, float(np.abs(fc.evaluate(keys, frames, float32=True) - ref).max()))
        worst = max(worst, float(np.abs(fc.evaluate(keys, frames) - ref).max() / scale))
        bag.remove(fcurve)
    assert worst32 < 1e-6  # measured 0 (bit for bit)
    assert worst < 1e-4  # measured 2.4e-5


def test_evaluate_empty_and_single_key(fcurve_bag):
    _, bag = fcurve_bag
    fcurve = bag.new("location", index=0)
    keys = fio.read_keys(fcurve, default_value=0.25)
    assert len(keys) == 0 and keys.default_value == 0.25
    assert fc.evaluate(keys, [3.0])[0] == 0.25
    assert fcurve.evaluate(3.0) == 0.0  # Blender's own value for a curve without keys
    kp = fcurve.keyframe_points
    kp.insert(4.0, 1.5)
    fcurve.extrapolation = "LINEAR"
    kp[0].handle_left_type = kp[0].handle_right_type = "FREE"
    kp[0].handle_left = (3.0, 1.0)
    kp[0].handle_right = (6.0, 2.5)
    keys = fio.read_keys(fcurve)
    frames = np.array([-3.0, 0.0, 4.0, 5.5, 12.0])
    np.testing.assert_allclose(fc.evaluate(keys, frames), _blender_eval(fcurve, frames), atol=1e-6)
    kp[0].interpolation = "LINEAR"
    keys = fio.read_keys(fcurve)
    np.testing.assert_allclose(fc.evaluate(keys, frames), _blender_eval(fcurve, frames), atol=1e-6)


def test_round_trip_is_bit_exact(fcurve_bag):
    _, bag = fcurve_bag
    rng = np.random.default_rng(SEED + 1)
    for trial in range(40):
        src = _random_blender_curve(bag, rng, "rotation_euler", trial % 3, list(fc.INTERPOLATIONS))
        keys = fio.read_keys(src)
        dst = bag.new("scale", index=trial % 3)
        dst.keyframe_points.add(int(rng.integers(0, 9)))  # any previous content is replaced
        fio.write_keys(dst, keys)
        back = fio.read_keys(dst)
        assert back.same_data(keys), trial
        frames = _grid(keys, count=501)
        np.testing.assert_array_equal(_blender_eval(dst, frames), _blender_eval(src, frames))
        # Reading a keyframe attribute one by one agrees with the bulk read.
        k = dst.keyframe_points[-1]
        assert k.handle_left_type == fc.names(keys.handle_left_type[-1:], fc.HANDLE_TYPES)[0]
        assert k.interpolation == fc.names(keys.interpolation[-1:], fc.INTERPOLATIONS)[0]
        assert tuple(k.co) == tuple(keys.co[-1].astype(np.float32))
        bag.remove(src)
        bag.remove(dst)


def test_write_keeps_explicit_handles(fcurve_bag):
    """Handles written are not recalculated, even stale AUTO ones; restoring is bit for bit."""
    _, bag = fcurve_bag
    fcurve = bag.new("location", index=0)
    keys = fc.FCurveKeys.from_points(
        [0.0, 10.0, 20.0],
        [0.0, 1.0, 0.0],
        handle_left_type=["AUTO_CLAMPED", "ALIGNED", "VECTOR"],
        handle_right_type=["AUTO_CLAMPED", "FREE", "VECTOR"],
    )
    keys.handle_right[1] = (14.0, 3.0)  # not collinear with the left one
    keys.handle_left[2] = (19.0, 7.0)  # not what VECTOR would compute
    fio.write_keys(fcurve, keys)
    back = fio.read_keys(fcurve)
    assert back.same_data(keys.as_float32())
    # fcurve.update() recalculates AUTO and VECTOR handles but never FREE, nor ALIGNED next to
    # FREE: that is what with_offset relies on.
    fcurve.update()
    after = fio.read_keys(fcurve)
    np.testing.assert_array_equal(after.handle_left[1], back.handle_left[1])
    np.testing.assert_array_equal(after.handle_right[1], back.handle_right[1])
    assert not np.array_equal(after.handle_left[2], back.handle_left[2])
    fio.write_keys(fcurve, keys)
    assert fio.read_keys(fcurve).same_data(back)


def test_evaluate_channels_model_and_blender_fallback(fcurve_bag):
    """One evaluate_many call for the model channels; flagged ones go through FCurve.evaluate."""
    _, bag = fcurve_bag
    rng = np.random.default_rng(SEED + 3)
    curves = [_random_blender_curve(bag, rng, "location", i, ["BEZIER", "LINEAR"], n=6)
              for i in range(3)]  # fmt: skip
    curves[1].modifiers.new("NOISE")
    keys = [fio.read_keys(c) for c in curves]
    assert all(k.co.dtype == np.float64 and k.interpolation.dtype == np.int8 for k in keys)
    chans = [
        at.ChannelCurve(None, k, c, use_blender=i == 1)
        for i, (k, c) in enumerate(zip(keys, curves, strict=True))
    ]
    # Unkeyed: its static value.
    chans.append(at.ChannelCurve(None, fc.FCurveKeys.empty(0.75), None, use_blender=True))
    frames = np.linspace(-30.0, 60.0, 91).reshape(7, 13)
    values = at.evaluate_channels(chans, frames)
    assert values.shape == (4, 7, 13)
    for i in (0, 2):
        np.testing.assert_array_equal(values[i], fc.evaluate(keys[i], frames))
    np.testing.assert_array_equal(values[1], chans[1].evaluate(frames))
    assert not np.allclose(values[1], fc.evaluate(keys[1], frames))  # the noise is there
    np.testing.assert_array_equal(values[3], 0.75)
    model = [at.ChannelCurve(None, k, c, False) for k, c in zip(keys, curves, strict=True)]
    np.testing.assert_array_equal(
        at.evaluate_channels(model, frames), fc.evaluate_many(keys, frames)
    )


def _bump(center, half_width, amplitude):
    def delta(x):
        s = (np.asarray(x, dtype=float) - center) / half_width
        return np.where(np.abs(s) < 1, amplitude * (1 - s * s) ** 3, 0.0)

    def delta_slope(x):
        s = (np.asarray(x, dtype=float) - center) / half_width
        return np.where(np.abs(s) < 1, -6 * amplitude * s * (1 - s * s) ** 2 / half_width, 0.0)

    return delta, delta_slope


def test_with_offset_in_blender(fcurve_bag):
    _, bag = fcurve_bag
    rng = np.random.default_rng(SEED + 2)
    worst_out = worst_in = worst_update = 0.0
    short_handles = 0
    for trial in range(60):
        fcurve = _random_blender_curve(bag, rng, "location", trial % 3, ["BEZIER", "LINEAR"])
        keys = fio.read_keys(fcurve)
        frames = _grid(keys, extra=15.0, count=3001)
        before = _blender_eval(fcurve, frames)
        x = keys.frames
        f0 = float(rng.uniform(x[0] - 12.0, x[-1] + 4.0))
        if trial % 5 == 0:
            f0 = float(x[rng.integers(x.size)])
        f1 = f0 + 8.0
        delta, dslope = _bump(0.5 * (f0 + f1), 4.0, 0.1 * max(1.0, float(np.abs(before).max())))
        new = fc.with_offset(keys, f0, f1, delta, dslope, np.arange(np.ceil(f0), f1))
        fio.write_keys(fcurve, new)
        after = _blender_eval(fcurve, frames)
        scale = max(1.0, float(np.abs(before).max()))
        outside = (frames < f0) | (frames > f1)
        # Blender snaps frames within 1e-4 of a key to it: skip those next to the new keys.
        near_new = np.abs(frames[:, None] - np.setdiff1d(new.frames, x)[None, :]).min(axis=1)
        check = outside & (near_new > 2e-4)
        tol = _frame_precision_tol(keys, frames, before)
        err_out = np.abs(after - before)[check]
        assert np.all(err_out <= tol[check] + 1e-6 * scale), trial
        worst_out = max(worst_out, float(err_out.max() / scale))
        # Inside: original + delta up to the Hermite error (exact at the keys).
        inside = ~outside
        err_in = np.abs(after - before - delta(frames))[inside] / scale
        worst_in = max(worst_in, float(err_in.max()))
        assert err_in.max() < 1e-2, trial
        on_keys = np.isin(frames, new.frames) & inside
        np.testing.assert_allclose(
            after[on_keys], before[on_keys] + delta(frames[on_keys]), atol=1e-5 * scale
        )
        # Blender reads back the model's curve.
        np.testing.assert_allclose(after, fc.evaluate(new, frames), atol=2e-5 * scale)
        # A later handle recalculation (any edit in the Graph Editor) keeps the curve, except
        # that Blender then lengthens handles shorter than 0.001 frames (exact splits next to
        # a vertical tangent of segments with extreme handles).
        fcurve.update()
        err_update = np.abs(_blender_eval(fcurve, frames) - after) / scale
        short = min(
            (new.frames - new.handle_left[:, 0]).min(), (new.handle_right[:, 0] - new.frames).min()
        )
        if short >= 0.0011:
            worst_update = max(worst_update, float(err_update.max()))
            assert err_update.max() < 1e-5, trial
        else:
            short_handles += 1
            assert err_update.max() < 1e-2, trial
        # Restoring the animator's keys is bit for bit.
        fio.write_keys(fcurve, keys)
        assert fio.read_keys(fcurve).same_data(keys)
        np.testing.assert_array_equal(_blender_eval(fcurve, frames), before)
        bag.remove(fcurve)
    print(
        f"outside {worst_out:.2e}, inside {worst_in:.2e}, after update() {worst_update:.2e}"
        f" ({short_handles} curves with handles < 0.001 frame)"
    )


def test_with_offset_on_unkeyed_channel_drives_the_pose(fcurve_bag):
    import bpy

    ob, bag = fcurve_bag
    path = 'pose.bones["Bone"].location'
    fcurve = bag.new(path, index=2)
    keys = fio.read_keys(fcurve, default_value=0.0)
    delta, dslope = _bump(14.0, 4.0, 0.3)
    new = fc.with_offset(keys, 10.0, 18.0, delta, dslope, np.arange(11, 18), label="Bone Z")
    fio.write_keys(fcurve, new)
    assert len(fcurve.keyframe_points) == 9
    assert fcurve.extrapolation == "CONSTANT"
    scene = bpy.context.scene
    for frame in (5, 10, 12, 14, 17, 25):
        scene.frame_set(frame)
        assert ob.pose.bones["Bone"].location.z == pytest.approx(float(delta(frame)), abs=1e-6)
    scene.frame_set(14, subframe=0.5)
    assert ob.pose.bones["Bone"].location.z == pytest.approx(float(delta(14.5)), abs=2e-3 * 0.3)


def test_unsupported_interpolation_message(fcurve_bag):
    _, bag = fcurve_bag
    fcurve = bag.new("location", index=1)
    for frame, value in ((0.0, 0.0), (10.0, 1.0), (20.0, 0.0)):
        fcurve.keyframe_points.insert(frame, value)
    fcurve.keyframe_points[1].interpolation = "CONSTANT"
    keys = fio.read_keys(fcurve)
    delta, dslope = _bump(14.0, 4.0, 0.3)
    with pytest.raises(ValueError, match="between frames 10 and 20 use Constant interpolation"):
        fc.with_offset(keys, 10.0, 18.0, delta, dslope, np.arange(11, 18), label="X Location")
    assert fio.read_keys(fcurve).same_data(keys)


def test_with_offset_tolerance_in_blender(fcurve_bag):
    """With ``tolerance`` the corrected curve is original + delta to ~1e-5 in Blender too."""
    _, bag = fcurve_bag
    rng = np.random.default_rng(SEED + 2)
    worst = 0.0
    for trial in range(30):
        fcurve = _random_blender_curve(bag, rng, "location", trial % 3, ["BEZIER", "LINEAR"])
        keys = fio.read_keys(fcurve)
        frames = _grid(keys, extra=15.0, count=3001)
        before = _blender_eval(fcurve, frames)
        scale = max(1.0, float(np.abs(before).max()))
        x = keys.frames
        f0 = float(rng.uniform(x[0] - 12.0, x[-1] + 4.0))
        f1 = f0 + 8.0
        delta, dslope = _bump(0.5 * (f0 + f1), 4.0, 0.1 * scale)
        sparse = np.arange(np.ceil(f0), f1, 2.0)
        new = fc.with_offset(keys, f0, f1, delta, dslope, sparse, tolerance=5e-6 * scale)
        fio.write_keys(fcurve, new)
        after = _blender_eval(fcurve, frames)
        inside = (frames >= f0) & (frames <= f1)
        err = np.abs(after - before - delta(frames))[inside]
        # Refinement stops at 0.08-frame intervals; next to a vertical tangent (very long
        # handles) that leaves up to ~2e-5.
        assert np.all(err <= 2e-5 * scale + _frame_precision_tol(keys, frames, before)[inside])
        worst = max(worst, float(err.max() / scale))
        bag.remove(fcurve)
    print(f"inside with tolerance=5e-6: {worst:.2e}")


def test_trajectory_sample_is_channel_by_channel(fcurve_bag):
    """``ActionTrajectory.sample`` (all channels in one call, bones grouped by rotation mode)
    gives what evaluating each channel and converting each bone on its own gives."""
    import bpy

    sd = import_extension_module("operators.reading.scene_data")
    rm = import_extension_module("ikd_addon.numerics.rotation_modes")
    ob, _ = fcurve_bag
    bpy.ops.object.mode_set(mode="EDIT")
    for i in range(1, 6):
        eb = ob.data.edit_bones.new(f"B{i}")
        eb.head, eb.tail = (0.0, 0.0, float(i)), (0.0, 0.0, i + 1.0)
        eb.parent = ob.data.edit_bones["Bone" if i < 3 else "B1"]
    bpy.ops.object.mode_set(mode="OBJECT")
    rng = np.random.default_rng(SEED + 4)
    modes = ["XYZ", "QUATERNION", "ZXY", "XYZ", "AXIS_ANGLE", "QUATERNION"]
    for name, mode in zip(["Bone", "B1", "B2", "B3", "B4", "B5"], modes, strict=True):
        pb = ob.pose.bones[name]
        pb.rotation_mode = mode
        path = rm.data_path(mode)
        for frame in rng.choice(np.arange(0, 40), 4, replace=False):
            setattr(pb, path, rng.normal(0.0, 1.0, rm.channel_count(mode)))
            pb.keyframe_insert(path, frame=float(frame))
        if mode == "ZXY":
            pb.location = (0.1, 0.2, 0.3)
            pb.keyframe_insert("location", frame=5.0)
    action = ob.animation_data.action
    noisy = sd.channels.find_fcurve(action, ob, 'pose.bones["B2"].rotation_euler', 1)
    noisy.modifiers.new("NOISE")
    tr = sd.read_trajectory(ob, action)
    assert sum(c.use_blender for b in tr.bones for c in b.rotation) == 1
    times = np.linspace(-0.5, 2.0, 96).reshape(8, 12)
    frames = times * tr.fps
    got = tr.sample(times)
    for b, bone in enumerate(tr.bones):
        values = np.stack([c.evaluate(frames) for c in bone.rotation], axis=-1)
        want = rm.channels_to_quaternion(bone.mode, values)
        np.testing.assert_array_equal(got.rotation[..., b, :], want)
        loc = np.stack([c.evaluate(frames) for c in bone.location], axis=-1)
        np.testing.assert_array_equal(got.location[..., b, :], loc)
        np.testing.assert_array_equal(tr.channel_values(b, frames), values)
