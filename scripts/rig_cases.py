"""Arms moved by more than their own keys (constraints, drivers, NLA, inherit options, scale,
a moving object): the scenes of issue 9, shared by its tests and the benchmark (needs bpy).

The rig: a keyed ``Shoulder`` that sways, a keyed ``UpperArm`` (kinematic), and a dynamic
``Forearm`` and ``Hand`` that punch; ``Ctrl`` is a separate keyed bone for constraints and
drivers to follow. One LOCATION constraint on the hand at the contact frame, its target a small
offset from where Blender plays the hand without IKD (towards the elbow, so the forearm and
hand alone can reach it).
"""

from __future__ import annotations

from collections.abc import Callable

import bpy
import numpy as np

from scripts.demo_rigs import punch_arm
from scripts.scenes import add_armature, add_empty, empty_scene, world_tail

CONTACT = 12
KEY_FRAMES = (0, 2, 12, 14, 24, 36)
TARGET_PULL = 0.03  # metres from the played hand tip towards the elbow, and 1 cm aside
ARM = (("UpperArm", 0.30), ("Forearm", 0.28), ("Hand", 0.09))


def _quat(axis: tuple[float, float, float], angle: float) -> tuple[float, float, float, float]:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    s = np.sin(0.5 * angle)
    return (float(np.cos(0.5 * angle)), *(float(v) for v in a * s))


TAIL = ("Tail.0", "Tail.1", "Tail.2")


def arm_scene(
    name: str = "ArmRig",
    reset: bool = True,
    dynamic: tuple[str, ...] = ("Forearm", "Hand"),
    tail: bool = False,
) -> bpy.types.Object:
    """The arm of this module, keyed, with ``dynamic`` bones at 5 Hz / 0.5 and a 5-frame
    window; the scene runs frames 0 to 36. ``tail``: an unkeyed dynamic chain of three bones
    hangs from the hand (a ribbon: no key, a static pose of its own)."""
    scene = empty_scene() if reset else bpy.context.scene
    spec = [
        ("Shoulder", None, (0.0, -0.1, 1.4), (0.0, 0.0, 1.4)),
        ("Ctrl", None, (0.3, 0.0, 1.0), (0.3, 0.1, 1.0)),
    ]
    parent, y = "Shoulder", 0.0
    for bone, length in ARM:
        spec.append((bone, parent, (0.0, y, 1.4), (0.0, y + length, 1.4)))
        parent, y = bone, y + length
    if tail:
        for bone in TAIL:
            spec.append((bone, parent, (0.0, y, 1.4), (0.0, y + 0.08, 1.4)))
            parent, y = bone, y + 0.08
    obj = add_armature(name, spec)
    poses = punch_arm().trajectory.sample(np.array(KEY_FRAMES, float) / 24.0).rotation
    for pb in obj.pose.bones:
        pb.rotation_mode = "QUATERNION"
    for k, frame in enumerate(KEY_FRAMES):
        sway = 0.25 * np.sin(2.0 * np.pi * frame / 36.0)
        for bone, value in (
            ("Shoulder", _quat((0.0, 0.0, 1.0), sway)),
            ("Ctrl", _quat((1.0, 0.0, 0.3), 0.6 * np.sin(np.pi * frame / 18.0))),
        ):
            pb = obj.pose.bones[bone]
            pb.rotation_quaternion = value
            pb.keyframe_insert("rotation_quaternion", frame=frame, group=bone)
        for b, (bone, _) in enumerate(ARM):
            pb = obj.pose.bones[bone]
            pb.rotation_quaternion = poses[k, b]
            pb.keyframe_insert("rotation_quaternion", frame=frame, group=bone)
    if tail:
        for k, bone in enumerate(TAIL):
            pb = obj.pose.bones[bone]
            pb.rotation_quaternion = _quat((1.0, 0.2, 0.0), 0.3 + 0.1 * k)  # its static pose
            dynamic = (*dynamic, bone)
    for bone in dynamic:
        settings = obj.pose.bones[bone].ikd
        settings.dynamic, settings.frequency, settings.damping_ratio = True, 5.0, 0.5
        settings.gravity_factor = 1.0
    obj.ikd.auto_window = False
    obj.ikd.window = 5
    scene.frame_start, scene.frame_end = 0, 36
    scene.frame_set(0)
    return obj


def _copy_rotation(obj: bpy.types.Object) -> None:
    con = obj.pose.bones["UpperArm"].constraints.new("COPY_ROTATION")
    con.target, con.subtarget = obj, "Ctrl"


def _inherit_rotation_off(obj: bpy.types.Object) -> None:
    obj.data.bones["UpperArm"].use_inherit_rotation = False


def _ik_half(obj: bpy.types.Object) -> None:
    con = obj.pose.bones["UpperArm"].constraints.new("IK")
    con.target, con.subtarget = obj, "Ctrl"
    con.chain_count = 1
    con.influence = 0.5


def _driver(obj: bpy.types.Object) -> None:
    fcurve = obj.pose.bones["UpperArm"].driver_add("rotation_quaternion", 3)
    driver = fcurve.driver
    driver.type = "SCRIPTED"
    var = driver.variables.new()
    var.name = "ctrl"
    var.type = "TRANSFORMS"
    var.targets[0].id = obj
    var.targets[0].bone_target = "Ctrl"
    var.targets[0].transform_type = "ROT_X"
    var.targets[0].transform_space = "LOCAL_SPACE"
    driver.expression = "0.4 * ctrl"


def _nla(obj: bpy.types.Object) -> None:
    """The shoulder's sway moves into an NLA strip under the action."""
    from ikd.operators.curves import channels

    anim = obj.animation_data
    action = anim.action
    sway = bpy.data.actions.new("Sway")
    sway_obj_slot = None
    curves = channels.fcurve_collection(action, obj)
    path = channels.bone_path("Shoulder", "rotation_quaternion")
    source = [curves.find(path, index=i) for i in range(4)]
    values = [[tuple(p.co) for p in fc.keyframe_points] for fc in source]
    for fc in source:
        curves.remove(fc)
    anim.action = sway
    if hasattr(sway, "slots"):
        sway_obj_slot = sway.slots.new(id_type="OBJECT", name=obj.name)
        anim.action_slot = sway_obj_slot
    target = channels.fcurve_collection(sway, obj, create=True)
    for i, keys in enumerate(values):
        fc = channels.new_fcurve(target, path, i, "Shoulder")
        for frame, value in keys:
            fc.keyframe_points.insert(frame, value)
    track = anim.nla_tracks.new()
    strip = track.strips.new("Sway", 0, sway)
    if sway_obj_slot is not None and hasattr(strip, "action_slot"):
        strip.action_slot = sway_obj_slot
    from scripts.scenes import assign_action

    anim.action = None
    assign_action(obj, action)
    if hasattr(action, "slots") and anim.action_slot is None:
        anim.action_slot = action.slots[0]


def _object_rotation(obj: bpy.types.Object) -> None:
    obj.rotation_mode = "XYZ"
    for frame, angle in ((0, 0.0), (12, 0.5), (24, 0.1), (36, 0.0)):
        obj.rotation_euler = (0.0, 0.0, angle)
        obj.keyframe_insert("rotation_euler", frame=frame)


def _object_scale(obj: bpy.types.Object) -> None:
    for frame, s in ((0, 1.0), (18, 1.3), (36, 1.0)):
        obj.scale = (s, s, s)
        obj.keyframe_insert("scale", frame=frame)


def _bone_scale(obj: bpy.types.Object) -> None:
    pb = obj.pose.bones["UpperArm"]
    for frame, s in ((0, 1.0), (8, 1.2), (16, 0.9), (36, 1.0)):
        pb.scale = (s, s, s)
        pb.keyframe_insert("scale", frame=frame, group="UpperArm")


CASES: dict[str, tuple[str, Callable[[bpy.types.Object], None]]] = {
    "plain": ("the keys alone", lambda obj: None),
    "copy_rotation": ("Copy Rotation on the upper arm", _copy_rotation),
    "inherit_rotation_off": ("inherit rotation off", _inherit_rotation_off),
    "ik_half": ("IK constraint, influence 0.5", _ik_half),
    "driver": ("driver on the upper arm", _driver),
    "nla": ("NLA strip under the action", _nla),
    "object_rotation": ("armature object rotation keys", _object_rotation),
    "bone_scale": ("bone scale keys", _bone_scale),
    "object_scale": ("armature object scale keys", _object_scale),
}


def case_scene(case: str, tail: bool = False) -> tuple[bpy.types.Object, bpy.types.Object]:
    """The arm with ``case`` applied, a target Empty and a LOCATION constraint on the hand
    (``tail``: with the unkeyed dynamic tail of :func:`arm_scene`)."""
    obj = arm_scene(tail=tail)
    CASES[case][1](obj)
    scene = bpy.context.scene
    scene.frame_set(CONTACT)
    played = np.array(world_tail(obj, "Hand"))
    elbow = np.array(obj.matrix_world @ obj.pose.bones["Forearm"].head)
    inward = (elbow - played) / np.linalg.norm(elbow - played)
    aside = np.cross(inward, (0.0, 0.0, 1.0))
    aside /= np.linalg.norm(aside)
    target = add_empty("Target", played + TARGET_PULL * inward + 0.01 * aside)
    item = obj.ikd.constraints.add()
    item.name, item.bone, item.kind, item.frame = "Hand", "Hand", "LOCATION", CONTACT
    item.width, item.chain_length, item.target = 8.0, 2, target
    bpy.context.view_layer.objects.active = obj
    scene.frame_set(0)
    return obj, target


def viewport_miss(
    obj: bpy.types.Object, target: bpy.types.Object, frame: int = CONTACT, bone: str = "Hand"
) -> float:
    """Metres between the target and the tail Blender shows with live preview on at
    ``frame`` (the preview is switched off again)."""
    scene = bpy.context.scene
    was = obj.ikd.live_preview
    obj.ikd.live_preview = True
    scene.frame_set(frame)
    miss = float(np.linalg.norm(world_tail(obj, bone) - np.array(target.matrix_world.translation)))
    obj.ikd.live_preview = was
    return miss


LOOP_FRAMES = 24


def loop_scene(loop: str) -> bpy.types.Object:
    """The arm swinging in a 24-frame cycle (the pose at frame 24 is the pose at 0), as a game
    cycle is keyed. ``loop``: "range" (the action's manual frame range with Cyclic Animation),
    "cycles" (a Cycles modifier on every curve) or "none" (keys only: no loop)."""
    obj = arm_scene()
    action = obj.animation_data.action
    from ikd.operators.curves import channels

    curves = channels.fcurve_collection(action, obj)
    for fc in list(curves):
        curves.remove(fc)
    for frame in range(0, LOOP_FRAMES + 1, 6):
        phase = 2.0 * np.pi * frame / LOOP_FRAMES
        for bone, axis, amplitude in (
            ("Shoulder", (0, 0, 1), 0.3),
            ("UpperArm", (1, 0, 0), 0.8),
            ("Forearm", (1, 0, 0), 0.6),
            ("Hand", (1, 0, 0), 0.3),
        ):
            pb = obj.pose.bones[bone]
            pb.rotation_quaternion = _quat(axis, amplitude * np.sin(phase))
            pb.keyframe_insert("rotation_quaternion", frame=frame, group=bone)
    if loop == "range":
        action.use_frame_range = True
        action.frame_start, action.frame_end = 0, LOOP_FRAMES
        action.use_cyclic = True
    elif loop == "cycles":
        for fc in channels.fcurve_collection(action, obj):
            fc.modifiers.new("CYCLES")
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 0, LOOP_FRAMES
    scene.frame_set(0)
    return obj
