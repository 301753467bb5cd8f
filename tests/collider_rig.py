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
