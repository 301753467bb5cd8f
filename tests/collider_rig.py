"""A 5-bone chain swung past a ball (the scene of IKD issue 21): a keyed root turning about Z,
five dynamic bones of 0.1 m with capsules of 0.02 m, and an Empty sphere of 0.12 m the chain
passes through 0.08 m off its centre; and how deep the capsules go into any collider."""

from __future__ import annotations

import bpy
import numpy as np

from scripts.scenes import add_armature, add_empty, empty_scene

CHAIN = tuple(f"Hair.{k}" for k in range(5))
RADIUS = 0.02
FRAMES = (1, 48)


def swing_scene(collide: bool = True, turn: float = 1.0) -> bpy.types.Object:
    scene = empty_scene()
    spec = [
        ("Root", None, (0.0, 0.0, 1.0), (0.0, 0.1, 1.0)),
        ("Arm", None, (0.0, 0.0, 1.0), (0.3, 0.0, 1.0)),
    ]
    parent, y = "Root", 0.1
    for bone in CHAIN:
        spec.append((bone, parent, (0.0, y, 1.0), (0.0, y + 0.1, 1.0)))
        parent, y = bone, y + 0.1
    obj = add_armature("Rig", spec)
    root = obj.pose.bones["Root"]
    root.rotation_mode = "XYZ"
    for frame, angle in ((1, -turn), (12, -turn), (36, turn), (48, turn)):
        root.rotation_euler = (0.0, 0.0, angle)
        root.keyframe_insert("rotation_euler", frame=frame)
    for bone in CHAIN:
        s = obj.pose.bones[bone].ikd
        s.dynamic, s.frequency, s.damping_ratio, s.gravity_factor = True, 3.0, 0.5, 0.0
        s.collision_radius = RADIUS
    obj.ikd.auto_window = True
    ball = add_empty("Ball", (0.0, 0.45, 1.08))
    ball.empty_display_type = "SPHERE"
    ball.empty_display_size = 0.12
    colliders = bpy.data.collections.new("Colliders")
    scene.collection.children.link(colliders)
    scene.collection.objects.unlink(ball)
    colliders.objects.link(ball)
    if collide:
        obj.ikd.collision_collection = colliders
    scene.frame_start, scene.frame_end = FRAMES
    scene.frame_set(FRAMES[0])
    bpy.context.view_layer.objects.active = obj
    return obj


def kd_pose(obj: bpy.types.Object, frames):
    """The KD pose at ``frames`` (subframes too) as IKD simulates it."""
    from ikd.operators.reading.kd_pose import kd_trajectory
    from ikd.operators.reading.kd_setup import simulator

    frames = np.asarray(frames, float)
    trajectory = kd_trajectory(obj, frames)
    sim = simulator(obj, trajectory)
    return sim, sim.evaluate(trajectory, frames / trajectory.fps)


def deepest(
    obj: bpy.types.Object,
    frames,
    heads=None,
    tails=None,
    bones: tuple[str, ...] = CHAIN,
    collection: str = "Colliders",
) -> float:
    """How far (metres) the capsules of ``bones`` (their collision radii) go into the colliders
    of ``collection`` at ``frames``, at most: below zero is inside. ``heads``/``tails``
    [F, len(bones), 3] (world): given, else simulated."""
    from ikd.ikd_addon.dynamics.colliders import distances
    from ikd.operators.reading.colliders import read_colliders

    frames = np.asarray(frames, float)
    if heads is None:
        _, pose = kd_pose(obj, frames)
        names = [b.name for b in ordered(obj)]
        rows = [names.index(b) for b in bones]
        heads, tails = pose.world_head[:, rows], pose.world_tail[:, rows]
    radii = np.array([obj.pose.bones[b].ikd.collision_radius for b in bones])
    collection = bpy.data.collections[collection]
    saved = obj.ikd.collision_collection
    obj.ikd.collision_collection = collection
    colliders = read_colliders(
        obj, float(np.floor(frames.min())), float(np.ceil(frames.max())), 24.0
    )
    obj.ikd.collision_collection = saved
    features, _ = colliders.at(frames / 24.0)
    gaps = [
        distances(colliders, features[:, :, k].T, heads[k], tails[k], radii)
        for k in range(len(frames))
    ]
    return float(np.min(gaps))


def ordered(obj):
    from ikd.operators.reading.scene_data import ordered_bones

    return ordered_bones(obj)


POST = ("Post.0", "Post.1")


def carried_scene(post_radius: float = 0.0) -> bpy.types.Object:
    """``swing_scene`` with a second chain (IKD issue 21, a collider on a dynamic bone): a
    keyed Mast along x, 0.5 m left of the ball, turning over frames 16 to 32 so that the
    ball's keyed place goes down 0.15 m through the hair's path; two dynamic Post bones (2 Hz,
    half damped) hang from it and lag (the ball is shown up to 5 cm above its keyed place),
    and the ball sits 0.2 m beyond Post.1's tail, parented to it. The hair chain swings into
    the ball as it comes down. ``post_radius``: the Post
    bones' own collision radius (0: they do not collide)."""
    obj = swing_scene()
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    bones = obj.data.edit_bones
    spec = [
        ("Mast", None, (-0.5, 0.45, 1.08), (-0.4, 0.45, 1.08)),
        (POST[0], "Mast", (-0.4, 0.45, 1.08), (-0.3, 0.45, 1.08)),
        (POST[1], POST[0], (-0.3, 0.45, 1.08), (-0.2, 0.45, 1.08)),
    ]
    for name, parent, head, tail in spec:
        eb = bones.new(name)
        eb.head, eb.tail, eb.roll = head, tail, 0.0
        if parent:
            eb.parent, eb.use_connect = bones[parent], True
    bpy.ops.object.mode_set(mode="OBJECT")
    mast = obj.pose.bones["Mast"]
    mast.rotation_mode = "XYZ"
    for frame, angle in ((1, 0.15), (16, 0.15), (32, -0.15), (48, -0.15)):
        mast.rotation_euler = (angle, 0.0, 0.0)  # about the bone's x: world -y
        mast.keyframe_insert("rotation_euler", frame=frame)
    for name in POST:
        s = obj.pose.bones[name].ikd
        s.dynamic, s.frequency, s.damping_ratio, s.gravity_factor = True, 2.0, 0.5, 0.0
        s.collision_radius = post_radius
    ball = bpy.data.objects["Ball"]
    ball.parent, ball.parent_type, ball.parent_bone = obj, "BONE", POST[1]
    ball.matrix_parent_inverse.identity()
    ball.location = (0.0, 0.2, 0.0)  # from Post.1's tail, along the bone
    bpy.context.scene.frame_set(FRAMES[0])
    bpy.context.view_layer.update()
    return obj
