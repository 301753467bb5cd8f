"""Tier 2: colliders inside the window simulation (IKD issue 21). A 5-bone chain swung past a
0.12 m ball, a ball moving 0.3 m a frame through a chain, the other shapes, a collider on a
keyed bone of the same rig: no capsule more than 1 mm inside any collider at any frame or
subframe, where without the collider the same scene goes deep inside; history-free, and the
bake plays what the preview shows."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from collider_rig import CHAIN, FRAMES, POST, carried_scene, deepest, kd_pose, ordered, swing_scene

from scripts.scenes import add_armature

pytestmark = pytest.mark.blender

EVERY = np.arange(FRAMES[0], FRAMES[1] + 0.01, 0.25)  # frames and quarter frames
MM = 1e-3


def both(make) -> tuple[float, float]:
    """How deep the chain goes into the colliders without and with them."""
    obj = make()
    collection = obj.ikd.collision_collection
    obj.ikd.collision_collection = None
    without = deepest(obj, EVERY)
    obj.ikd.collision_collection = collection
    return without, deepest(obj, EVERY)


def test_a_swung_chain_stays_out_of_the_ball(ikd):
    without, with_ball = both(swing_scene)
    assert without < -30 * MM  # teeth: without the collider it goes deep inside
    assert with_ball > -1 * MM


def _ball() -> bpy.types.Object:
    return bpy.data.objects["Ball"]


def _replace_ball(obj: bpy.types.Object, other: bpy.types.Object) -> None:
    collection = bpy.data.collections["Colliders"]
    collection.objects.unlink(_ball())
    for c in other.users_collection:
        c.objects.unlink(other)
    collection.objects.link(other)


def test_a_ball_moving_a_third_of_a_metre_a_frame_does_not_tunnel(ikd):
    def make():
        obj = swing_scene(turn=0.0)
        ball = _ball()
        ball.empty_display_size = 0.1
        for frame, x in ((1, -6.9), (47, 6.9)):
            ball.location = (x, 0.45, 1.0)
            ball.keyframe_insert("location", frame=frame)
        for fc in _fcurves(ball):
            for key in fc.keyframe_points:
                key.interpolation = "LINEAR"
        return obj

    without, with_ball = both(make)
    assert without < -50 * MM
    assert with_ball > -1 * MM


def _fcurves(obj):
    from ikd.operators.curves.channels import fcurve_collection

    return list(fcurve_collection(obj.animation_data.action, obj))


def test_an_ellipsoid(ikd):
    def make():
        obj = swing_scene()
        _ball().scale = (1.6, 0.7, 1.0)
        return obj

    without, with_ball = both(make)
    assert without < -30 * MM
    assert with_ball > -1 * MM


def test_a_capsule_of_another_armatures_bone(ikd):
    def make():
        obj = swing_scene()
        body = add_armature("Body", [("Spine", None, (0.0, 0.45, 0.8), (0.0, 0.45, 1.3))])
        body.data.bones["Spine"].head_radius = 0.06
        body.data.bones["Spine"].tail_radius = 0.04
        body.location.x = 0.0
        body.location.z = 0.0
        body.location.y = 0.0
        body.data.bones["Spine"].envelope_distance = 0.0
        _replace_ball(obj, body)
        bpy.context.view_layer.objects.active = obj
        return obj

    without, with_body = both(make)
    assert without < -30 * MM
    assert with_body > -1 * MM


def test_a_plane_holds_a_falling_chain(ikd):
    def make():
        obj = swing_scene(turn=0.3)
        for bone in CHAIN:
            obj.pose.bones[bone].ikd.gravity_factor = 1.0
        bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0.0, 0.3, 0.85))
        _replace_ball(obj, bpy.context.active_object)
        bpy.context.view_layer.objects.active = obj
        return obj

    without, with_floor = both(make)
    assert without < -30 * MM
    assert with_floor > -1 * MM


def test_inside_a_sphere(ikd):
    def make():
        obj = swing_scene(turn=1.2)
        ball = _ball()
        ball.location = (0.0, 0.0, 1.0)
        ball.empty_display_size = 0.5
        ball.ikd.collision_kind = "INSIDE"
        return obj

    without, with_ball = both(make)
    assert without < -30 * MM
    assert with_ball > -1 * MM


def test_a_collider_on_a_keyed_bone_of_the_same_rig(ikd):
    def make():
        obj = swing_scene(turn=0.0)
        arm = obj.pose.bones["Arm"]
        arm.rotation_mode = "XYZ"
        for frame, angle in ((1, 0.0), (12, 0.0), (36, 2.4), (48, 2.4)):
            arm.rotation_euler = (0.0, 0.0, angle)
            arm.keyframe_insert("rotation_euler", frame=frame)
        ball = _ball()
        ball.parent = obj
        ball.parent_type = "BONE"
        ball.parent_bone = "Arm"
        ball.matrix_parent_inverse.identity()
        ball.location = (0.0, 0.15, 0.0)  # from the arm's tail, in the bone's frame
        ball.empty_display_size = 0.1
        bpy.context.view_layer.update()
        return obj

    without, with_ball = both(make)
    assert without < -30 * MM
    assert with_ball > -1 * MM


def test_frames_in_any_order_equal_frames_in_order(ikd):
    from ikd.operators.reading.kd_pose import kd_frames

    obj = swing_scene()
    frames = np.arange(FRAMES[0], FRAMES[1] + 1, dtype=float)
    in_order = kd_frames(obj, frames)
    order = np.random.default_rng(5).permutation(len(frames))
    shuffled = kd_frames(obj, frames[order])
    for a, b in zip(in_order.values, shuffled.values, strict=True):
        np.testing.assert_array_equal(a[order], b)
    for k in order[:4]:
        alone = kd_frames(obj, frames[k : k + 1])
        for a, b in zip(in_order.values, alone.values, strict=True):
            np.testing.assert_array_equal(a[k : k + 1], b)


def _tails(obj) -> np.ndarray:
    bpy.context.view_layer.update()
    return np.array([np.array(obj.matrix_world @ obj.pose.bones[b].tail) for b in CHAIN])


def test_the_bake_plays_what_the_preview_shows(ikd):
    obj = swing_scene()
    scene = bpy.context.scene
    frames = (14, 22, 27, 33, 40)
    obj.ikd.live_preview = True
    shown = []
    for frame in frames:
        scene.frame_set(frame)
        shown.append(_tails(obj))
    obj.ikd.live_preview = False
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    played = []
    for frame in frames:
        scene.frame_set(frame)
        played.append(_tails(obj))
    np.testing.assert_allclose(played, shown, atol=1e-5)
    # and what is played stays out of the ball
    heads = np.array([[np.array(obj.matrix_world @ obj.pose.bones[b].head) for b in CHAIN]])
    assert deepest(obj, [40.0], heads, np.array(played[-1:])) > -1 * MM


def _constrain(obj, target):
    item = obj.ikd.constraints.add()
    item.name = "reach"
    item.kind = "LOCATION"
    item.bone, item.frame, item.chain_length = CHAIN[-1], 30.0, 0
    item.width = 8.0
    item.target = target
    return item


def test_a_target_inside_the_ball_is_unreachable_and_says_so(ikd):
    from ikd.operators.sides.armature import solve_armature

    from scripts.scenes import add_empty

    obj = swing_scene()
    target = add_empty("Inside", tuple(_ball().location))
    item = _constrain(obj, target)
    bpy.context.view_layer.objects.active = obj
    solve_armature(obj, bpy.context)
    assert item.status == "UNREACHABLE"
    assert "inside the collider 'Ball'" in item.message


def test_constraints_solve_with_the_colliders_on(ikd):
    from ikd.operators.sides.armature import solve_armature

    from scripts.scenes import add_empty

    obj = swing_scene()
    _, pose = kd_pose(obj, [30.0])
    names = [b.name for b in ordered(obj)]
    tip = pose.world_tail[0, names.index(CHAIN[-1])]
    target = add_empty("Near", tuple(tip + np.array([0.0, 0.0, -0.03])))
    item = _constrain(obj, target)
    bpy.context.view_layer.objects.active = obj
    solve_armature(obj, bpy.context)
    assert item.status == "CONVERGED", item.message
    assert deepest(obj, EVERY) > -1 * MM


def test_the_collisions_panel_draws_the_colliders(ikd):
    from types import SimpleNamespace

    from ui_recorder import draw_panel

    obj = swing_scene()
    _ball().ikd.collision_kind = "INSIDE"
    for bone in (None, CHAIN[2]):
        context = SimpleNamespace(
            active_object=obj,
            scene=bpy.context.scene,
            active_pose_bone=obj.pose.bones[bone] if bone else None,
        )
        calls = draw_panel(bpy.types.IKD_PT_collisions, context)
        assert any("collision_thickness" in str(c) for c in calls)


def test_body_colliders_fit_the_skin_and_hold_the_hair_off_the_back(ikd):
    """A back (two deform bones skinned by a cylinder of radius 0.1 m) and a chain hanging
    from the neck that gravity swings into it: the button fits capsules of about the
    cylinder's radius, and the chain stays out of them."""
    scene = bpy.context.scene
    obj = add_armature(
        "Body",
        [
            ("Spine", None, (0.0, -0.2, 0.6), (0.0, -0.2, 1.0)),
            ("Chest", "Spine", (0.0, -0.2, 1.0), (0.0, -0.2, 1.4)),
            ("Neck", None, (0.0, 0.0, 1.4), (0.0, 0.0, 1.5)),
            ("Tail.0", "Neck", (0.0, 0.0, 1.5), (0.0, -0.2, 1.5)),
            ("Tail.1", "Tail.0", (0.0, -0.2, 1.5), (0.0, -0.4, 1.5)),
        ],
    )
    bpy.ops.mesh.primitive_cylinder_add(radius=0.1, depth=0.8, location=(0.0, -0.2, 1.0))
    skin = bpy.context.active_object
    for name in ("Spine", "Chest"):
        skin.vertex_groups.new(name=name)
    for v in skin.data.vertices:
        skin.vertex_groups["Spine" if v.co.z < 0.0 else "Chest"].add([v.index], 1.0, "REPLACE")
    skin.modifiers.new("Armature", "ARMATURE").object = obj
    for name in ("Neck", "Tail.0", "Tail.1"):
        obj.data.bones[name].use_deform = False
    for name in ("Tail.0", "Tail.1"):
        s = obj.pose.bones[name].ikd
        s.dynamic, s.frequency, s.damping_ratio = True, 1.0, 0.5
    obj.ikd.auto_window = True
    obj.pose.bones["Neck"].keyframe_insert("rotation_quaternion", frame=1)
    scene.frame_start, scene.frame_end = 1, 24
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.ikd.body_colliders() == {"FINISHED"}
    for name in ("Spine", "Chest"):
        bone = obj.data.bones[name]
        assert bone.head_radius == pytest.approx(0.1, abs=0.01)
        assert bone.tail_radius == pytest.approx(0.1, abs=0.01)
    assert obj.ikd.collision_collection is not None
    assert obj.pose.bones["Tail.1"].ikd.collision_radius == pytest.approx(0.02)
    assert obj.name in obj.ikd.collision_collection.objects
    collection = obj.ikd.collision_collection
    obj.ikd.collision_collection = None
    without = _tail_depth(obj, collection)
    obj.ikd.collision_collection = collection
    assert without < -30 * MM
    assert _tail_depth(obj, collection) > -1 * MM


def _tail_depth(obj, collection) -> float:
    from ikd.ikd_addon.dynamics.colliders import distances
    from ikd.operators.reading.colliders import read_colliders

    frames = np.arange(1.0, 24.01, 0.5)
    _, pose = kd_pose(obj, frames)
    names = [b.name for b in ordered(obj)]
    rows = [names.index(n) for n in ("Tail.0", "Tail.1")]
    saved = obj.ikd.collision_collection
    obj.ikd.collision_collection = collection
    colliders = read_colliders(obj, 1.0, 24.0, 24.0)
    obj.ikd.collision_collection = saved
    features, _ = colliders.at(frames / 24.0)
    heads, tails = pose.world_head[:, rows], pose.world_tail[:, rows]
    return float(
        min(
            distances(colliders, features[:, :, k].T, heads[k], tails[k], np.full(2, 0.02)).min()
            for k in range(len(frames))
        )
    )


def _carried_ball(obj: bpy.types.Object, bone: str, location) -> None:
    """The ball, parented to ``bone`` (at ``location`` from its tail, in its frame) or, with
    no bone, left in the world at ``location``."""
    ball = _ball()
    ball.empty_display_size = 0.06
    if bone:
        ball.parent = obj
        ball.parent_type = "BONE"
        ball.parent_bone = bone
        ball.matrix_parent_inverse.identity()
    ball.location = location
    bpy.context.view_layer.update()


def _chain_tails(obj: bpy.types.Object) -> np.ndarray:
    _, pose = kd_pose(obj, EVERY)
    names = [b.name for b in ordered(obj)]
    return pose.world_tail[:, [names.index(b) for b in CHAIN]]


def test_a_collider_on_a_dynamic_bone_leaves_its_own_chain_alone(ikd):
    obj = swing_scene()
    _carried_ball(obj, "", (0.0, 0.45, 1.0))  # around the middle of Hair.3
    pushed = _chain_tails(obj)
    obj.ikd.collision_collection = None
    alone = _chain_tails(obj)
    assert np.abs(alone - pushed).max() > 0.01  # teeth: the ball in place pushes
    obj.ikd.collision_collection = bpy.data.collections["Colliders"]
    # On the dynamic Hair.1, around Hair.3: its keyed ghost is where the chain is, it must not
    # push its own chain (never near it: the chain moves as with no collider at all).
    _carried_ball(obj, "Hair.1", (0.0, 0.15, 0.0))
    np.testing.assert_array_equal(_chain_tails(obj), alone)


def test_a_fast_keyed_swing_raises_the_speed_and_stays_out(ikd):
    """The root turns 2 rad in 8 frames: 2 m/s (the Collision Speed) is too low a stiffness
    for it (the chain went 23 mm into the ball); the speed read from the keys holds it out."""
    from ikd.operators.reading.colliders import contact_setup
    from ikd.operators.reading.kd_pose import kd_trajectory
    from ikd.operators.reading.scene_data import build_rig

    def make():
        obj = swing_scene()
        for fc in _fcurves(obj):
            fc.keyframe_points.clear()
        root = obj.pose.bones["Root"]
        for frame, angle in ((1, -1.0), (12, -1.0), (20, 1.0), (48, 1.0)):
            root.rotation_euler = (0.0, 0.0, angle)
            root.keyframe_insert("rotation_euler", frame=frame)
        obj.ikd.collision_speed = 2.0
        return obj

    without, with_ball = both(make)
    assert without < -30 * MM
    assert with_ball > -1 * MM
    obj = bpy.data.objects["Rig"]
    trajectory = kd_trajectory(obj, EVERY)
    keyed = contact_setup(obj, 1.0, 48.0, 24.0, (build_rig(obj, trajectory), trajectory))
    assert contact_setup(obj, 1.0, 48.0, 24.0).speed == 2.0
    assert keyed.speed > 5.0, "the keys move the chain faster than the Collision Speed"
    obj.ikd.collision_speed_from_keys = False
    rig = build_rig(obj, trajectory)
    assert contact_setup(obj, 1.0, 48.0, 24.0, (rig, trajectory)).speed == 2.0


def _used_and_ghost(obj):
    """The simulator, the ball's samples it uses and the ones Blender reads (the keyed pose)."""
    from ikd.operators.reading.colliders import read_colliders

    sim, pose = kd_pose(obj, EVERY)
    used = sim.plan.contact.colliders
    last = used.first_frame + len(used.values) - 1
    ghost = read_colliders(obj, used.first_frame, last, used.fps)
    return sim, pose, used, ghost


def test_a_collider_on_a_dynamic_bone_is_where_its_carrier_is_shown(ikd):
    """(a) The ball's centre the simulation uses at each frame is the point 0.2 m beyond
    Post.1's tail under the chain's KD pose, not where the keys put it."""
    from ikd.ikd_addon.numerics.rotations import quat_rotate

    obj = carried_scene()
    _, _, used, ghost = _used_and_ghost(obj)
    frames = np.arange(FRAMES[0], FRAMES[1] + 1.0)
    sim, pose = kd_pose(obj, frames)
    bone = sim.rig.index(POST[1])
    along = np.array([0.0, 0.1 + 0.2, 0.0])  # the bone's length, then the ball's offset
    carried = pose.world_head[:, bone] + quat_rotate(pose.rotation[:, bone], along)
    rows = (frames - used.first_frame).astype(int)
    np.testing.assert_allclose(used.values[rows, 0, 0:3], carried, atol=1e-6)
    apart = np.linalg.norm(ghost.values[rows, 0, 0:3] - carried, axis=1)
    assert apart.max() > 0.04  # teeth: the keyed place is up to 5 cm off
    # the ball keeps its size (it turns with its carrier)
    size = 1.0 / np.linalg.svd(used.values[rows, 0, 3:12].reshape(-1, 3, 3), compute_uv=False)
    np.testing.assert_allclose(size, 0.12, atol=1e-6)


def test_the_other_chain_meets_the_carried_collider_where_it_is_shown(ikd):
    """(b) The hair stays out of the ball where it is shown; measured against the keyed place
    it is deep inside, and without the ball it would go into the shown one."""
    from ikd.ikd_addon.dynamics.colliders import distances

    obj = carried_scene()
    _, pose, used, ghost = _used_and_ghost(obj)
    names = [b.name for b in ordered(obj)]
    rows = [names.index(b) for b in CHAIN]
    heads, tails = pose.world_head[:, rows], pose.world_tail[:, rows]

    def depth(colliders, heads, tails):
        features, _ = colliders.at(EVERY / 24.0)
        radius = np.full(len(CHAIN), 0.02)
        return min(
            distances(colliders, features[:, :, k].T, heads[k], tails[k], radius).min()
            for k in range(len(EVERY))
        )

    assert depth(used, heads, tails) > -1 * MM
    assert depth(ghost, heads, tails) < -20 * MM
    obj.ikd.collision_collection = None
    _, free = kd_pose(obj, EVERY)
    assert depth(used, free.world_head[:, rows], free.world_tail[:, rows]) < -20 * MM


def test_a_carried_collider_frames_in_any_order_and_the_bake(ikd):
    """(c) Frames in random order equal frames in order, one alone too; the bake plays what
    the preview shows, both chains."""
    from ikd.operators.reading.kd_pose import kd_frames

    obj = carried_scene()
    frames = np.arange(FRAMES[0], FRAMES[1] + 1, dtype=float)
    in_order = kd_frames(obj, frames)
    order = np.random.default_rng(7).permutation(len(frames))
    shuffled = kd_frames(obj, frames[order])
    for a, b in zip(in_order.values, shuffled.values, strict=True):
        np.testing.assert_array_equal(a[order], b)
    for k in order[:2]:
        alone = kd_frames(obj, frames[k : k + 1])
        for a, b in zip(in_order.values, alone.values, strict=True):
            np.testing.assert_array_equal(a[k : k + 1], b)
    scene = bpy.context.scene
    shown_frames = (18, 22, 25, 30)
    obj.ikd.live_preview = True
    shown = []
    for frame in shown_frames:
        scene.frame_set(frame)
        shown.append(_tails_of(obj, CHAIN + POST))
    obj.ikd.live_preview = False
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    played = []
    for frame in shown_frames:
        scene.frame_set(frame)
        played.append(_tails_of(obj, CHAIN + POST))
    np.testing.assert_allclose(played, shown, atol=1e-5)


def _tails_of(obj, bones) -> np.ndarray:
    bpy.context.view_layer.update()
    return np.array([np.array(obj.matrix_world @ obj.pose.bones[b].tail) for b in bones])


def test_a_solve_of_the_other_chain_still_carries_the_collider_as_shown(ikd):
    """A solve simulates only the chains its constraints feel (the hair): the ball on the
    Post chain is still placed from the Post chain's KD pose, as the preview and bake place it."""
    from ikd.operators.reading.kd_pose import kd_trajectory
    from ikd.operators.reading.kd_setup import reached_dynamic, simulator

    obj = carried_scene()
    frames = np.arange(FRAMES[0], FRAMES[1] + 1.0)
    trajectory = kd_trajectory(obj, frames)
    everything = simulator(obj, trajectory).plan.contact.colliders
    hair = reached_dynamic(obj, [CHAIN[-1]])
    assert hair == set(CHAIN)
    solving = simulator(obj, trajectory, dynamic=hair)
    assert not solving.rig.dynamic[solving.rig.index(POST[1])]
    used = solving.plan.contact.colliders
    rows = (frames - used.first_frame).astype(int)
    same = (frames - everything.first_frame).astype(int)
    np.testing.assert_allclose(used.values[rows], everything.values[same], atol=1e-9)
    _, _, _, ghost = _used_and_ghost(obj)
    keyed = (frames - ghost.first_frame).astype(int)
    assert np.abs(ghost.values[keyed, 0, 0:3] - used.values[rows, 0, 0:3]).max() > 0.04


def test_a_solve_reads_the_keys_that_carry_the_collider(ikd, monkeypatch):
    """The solve reads only the keys its constraints depend on, and the ones that place the
    carried ball (the Mast's): its simulator has the ball where the preview has it over the
    constraint's windows, and the hair's tip meets its target (3 cm below, at frame 30)."""
    from ikd.operators.sides import armature

    from scripts.scenes import add_empty

    obj = carried_scene()
    frames = np.arange(14.0, 39.0)
    preview_sim, pose = kd_pose(obj, [30.0])
    names = [b.name for b in ordered(obj)]
    tip = pose.world_tail[0, names.index(CHAIN[-1])]
    target = add_empty("Below", tuple(tip + np.array([0.0, 0.0, -0.03])))
    item = _constrain(obj, target)
    built, real = [], armature.simulator

    def recorded(*args, **kwargs):  # the real simulator, kept to compare
        built.append(real(*args, **kwargs))
        return built[-1]

    monkeypatch.setattr(armature, "simulator", recorded)
    bpy.context.view_layer.objects.active = obj
    armature.solve_armature(obj, bpy.context)
    monkeypatch.undo()
    shown_ball = preview_sim.plan.contact.colliders.at(frames / 24.0)[0][:3, 0]
    solved_ball = built[0].plan.contact.colliders.at(frames / 24.0)[0][:3, 0]
    np.testing.assert_allclose(solved_ball, shown_ball, atol=1e-6)
    assert item.status == "CONVERGED", item.message
