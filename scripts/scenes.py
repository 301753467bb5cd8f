"""Procedural Blender scenes used by the demo, the benchmark and the tests (needs bpy)."""

from __future__ import annotations

import gc

import bpy
import numpy as np

from scripts.demo_rigs import punch_arm

PUNCH_KEY_FRAMES = (0, 2, 12, 14, 24, 36)
PUNCH_BONES = (("UpperArm", 0.30), ("Forearm", 0.28), ("Hand", 0.09))


def empty_scene() -> bpy.types.Scene:
    """A new empty file at 24 fps. Python's cyclic garbage is collected first, while the data
    its Blender structs point to still exists (docs/blender_api.md, "Garbage and a new file")."""
    gc.collect()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps = 24
    scene.render.fps_base = 1.0
    return scene


def add_armature(name: str, bones: list[tuple[str, str | None, tuple, tuple]]) -> bpy.types.Object:
    """Armature from (name, parent, head, tail) tuples, created through edit bones."""
    data = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    for bone_name, parent, head, tail in bones:
        eb = data.edit_bones.new(bone_name)
        eb.head, eb.tail = head, tail
        eb.roll = 0.0
        if parent:
            eb.parent = data.edit_bones[parent]
            eb.use_connect = tuple(data.edit_bones[parent].tail) == tuple(head)
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def punch_scene(
    frequency: float = 5.0, damping: float = 0.5, window: int = 5, reset: bool = True
) -> bpy.types.Object:
    """The 3-bone punch of ``scripts.demo_rigs`` keyed on a few key poses, all bones dynamic.

    ``reset`` starts from an empty factory scene (which also disables extensions).
    """
    scene = empty_scene() if reset else bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    heads = [(0.0, 0.0, 1.4)]
    y = 0.0
    for _, length in PUNCH_BONES:
        y += length
        heads.append((0.0, y, 1.4))
    spec = [
        (name, PUNCH_BONES[i - 1][0] if i else None, heads[i], heads[i + 1])
        for i, (name, _) in enumerate(PUNCH_BONES)
    ]
    obj = add_armature("PunchRig", spec)
    motion = punch_arm().trajectory
    frames = np.array(PUNCH_KEY_FRAMES, float)
    poses = motion.sample(frames / 24.0).rotation
    for pb in obj.pose.bones:
        pb.rotation_mode = "QUATERNION"
    for k, frame in enumerate(PUNCH_KEY_FRAMES):
        for b, (name, _) in enumerate(PUNCH_BONES):
            pb = obj.pose.bones[name]
            pb.rotation_quaternion = poses[k, b]
            pb.keyframe_insert("rotation_quaternion", frame=frame, group=name)
    for pb in obj.pose.bones:
        pb.ikd.dynamic = True
        pb.ikd.frequency = frequency
        pb.ikd.damping_ratio = damping
        pb.ikd.gravity_factor = 1.0
    obj.ikd.auto_window = False
    obj.ikd.window = window
    scene.frame_start, scene.frame_end = 0, 36
    scene.frame_set(0)
    return obj


def add_empty(name: str, location) -> bpy.types.Object:
    empty = bpy.data.objects.new(name, None)
    empty.location = location
    bpy.context.scene.collection.objects.link(empty)
    return empty


def world_tail(obj: bpy.types.Object, bone: str) -> np.ndarray:
    """The bone's tail in world space as Blender evaluates it now."""
    bpy.context.view_layer.update()
    return np.array(obj.matrix_world @ obj.pose.bones[bone].tail)


def assign_action(obj: bpy.types.Object, action: bpy.types.Action) -> None:
    """Play ``action`` on ``obj``, keeping the slot of the same identifier (Blender 4.4+)."""
    anim = obj.animation_data
    slot = getattr(anim, "action_slot", None)
    identifier = slot.identifier if slot is not None else None
    anim.action = action
    if identifier is not None and hasattr(action, "slots"):
        for candidate in action.slots:
            if candidate.identifier == identifier:
                anim.action_slot = candidate
                break


def chain_scene(
    chains: int,
    depth: int,
    frames: int = 250,
    key_every: int = 10,
    frequency: float = 3.0,
    damping: float = 0.5,
) -> bpy.types.Object:
    """``chains`` dynamic chains of ``depth`` keyed bones on a swinging, travelling root."""
    scene = empty_scene()
    spec: list[tuple[str, str | None, tuple, tuple]] = [
        ("Root", None, (0.0, 0.0, 1.0), (0.0, 0.1, 1.0))
    ]
    for c in range(chains):
        angle = 2.0 * np.pi * c / max(chains, 1)
        direction = np.array([np.cos(angle), np.sin(angle), 0.0])
        head = np.array([0.0, 0.0, 1.0]) + 0.1 * direction
        parent = "Root"
        for d in range(depth):
            tail = head + 0.1 * direction
            name = f"Chain{c}.{d}"
            spec.append((name, parent, tuple(head), tuple(tail)))
            parent, head = name, tail
    obj = add_armature("ChainRig", spec)
    rng = np.random.default_rng(1)
    for frame in range(0, frames + 1, key_every):
        t = frame / 24.0
        root = obj.pose.bones["Root"]
        root.rotation_mode = "QUATERNION"
        root.location = (0.4 * np.sin(2 * np.pi * 0.5 * t), 0.0, 0.0)
        root.rotation_quaternion = (
            np.cos(0.3 * np.sin(2 * np.pi * 0.8 * t)),
            0.0,
            0.0,
            np.sin(0.3 * np.sin(2 * np.pi * 0.8 * t)),
        )
        root.keyframe_insert("location", frame=frame)
        root.keyframe_insert("rotation_quaternion", frame=frame)
        for pb in obj.pose.bones[1:]:
            pb.rotation_mode = "XYZ"
            pb.rotation_euler = tuple(rng.normal(scale=0.1, size=3))
            pb.keyframe_insert("rotation_euler", frame=frame)
    for pb in obj.pose.bones[1:]:
        pb.ikd.dynamic = True
        pb.ikd.frequency = frequency
        pb.ikd.damping_ratio = damping
    obj.ikd.auto_window = False
    obj.ikd.window = 8
    scene.frame_start, scene.frame_end = 0, frames - 1
    return obj


def aim_hand(
    obj: bpy.types.Object,
    offset,
    frame: int = 12,
    name: str = "",
    target_name: str = "Target",
) -> tuple[object, bpy.types.Object]:
    """A LOCATION constraint on the punch's hand at ``frame`` (width 8, chain 2) whose target
    Empty stands ``offset`` (metres) from where the keys put the hand then; ``obj`` is made
    active. The constraint item and the target."""
    bpy.context.scene.frame_set(frame)
    target = add_empty(target_name, world_tail(obj, "Hand") + np.asarray(offset, float))
    item = obj.ikd.constraints.add()
    if name:
        item.name = name
    item.bone, item.frame, item.width, item.chain_length = "Hand", float(frame), 8.0, 2
    item.target = target
    bpy.context.view_layer.objects.active = obj
    return item, target


def start_gpu(scene: bpy.types.Scene) -> None:
    """The bpy module starts without a GPU context; a tiny Workbench render of ``scene``
    creates one, after which the gpu module draws into offscreen buffers."""
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x = scene.render.resolution_y = 4
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    scene.camera = camera
    bpy.ops.render.render()


def imported_capture(path: str) -> bpy.types.Object:
    """A fresh file with the BVH at ``path`` imported in CMU units (0.056444 m per unit), its
    rotation modes and frame rate; the armature."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(
        filepath=path,
        rotate_mode="NATIVE",
        update_scene_fps=True,
        update_scene_duration=True,
        global_scale=0.056444,
    )
    return next(o for o in bpy.data.objects if o.type == "ARMATURE")


def clip_action(obj: bpy.types.Object, clip: str) -> bpy.types.Action:
    """The glTF clip's action: one per clip (with slots, 4.4 on) or ``<clip>_<object>``."""
    action = bpy.data.actions.get(clip) or bpy.data.actions.get(f"{clip}_{obj.name}")
    if action is None:
        raise LookupError(f"no action for the clip {clip!r} on {obj.name}")
    return action


def imported_clip(path: str, clip: str) -> tuple[bpy.types.Object, bpy.types.Action]:
    """A fresh file with the glTF at ``path`` imported, its armature playing ``clip`` over the
    scene range of the clip."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=path)
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    action = clip_action(obj, clip)
    assign_action(obj, action)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = (int(f) for f in action.frame_range)
    return obj, action


def tiled_capture(path: str, copies: int) -> bpy.types.Object:
    """A long capture: the BVH at ``path`` (CMU units) with every curve's keys repeated
    ``copies`` times back to back, as linear keys; the scene range covers it all."""
    from ikd_addon.fcurves import INTERPOLATIONS

    obj = imported_capture(path)
    action = obj.animation_data.action
    anim = obj.animation_data
    slot = getattr(anim, "action_slot", None)
    if slot is not None:
        from bpy_extras import anim_utils

        curves = anim_utils.action_get_channelbag_for_slot(action, slot).fcurves
    else:
        curves = action.fcurves
    for fc in curves:
        points = fc.keyframe_points
        n = len(points)
        co = np.empty(2 * n, np.float32)
        points.foreach_get("co", co)
        co = co.reshape(n, 2)
        period = co[-1, 0] - co[0, 0] + 1.0
        shift = np.array([period, 0.0])
        tiled = np.concatenate([co + k * shift for k in range(copies)])
        points.add(n * (copies - 1))
        points.foreach_set("co", tiled.ravel())
        points.foreach_set("interpolation", np.full(len(tiled), INTERPOLATIONS["LINEAR"], np.int32))
        fc.update()
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = (int(f) for f in action.frame_range)
    return obj
