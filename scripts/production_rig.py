"""The production rig of issue 18, shared by its tests and the benchmark (needs bpy).

Rigify (it ships with Blender) generates it from the human metarig with three more chains on
the head and the spine: a ponytail (``limbs.simple_tentacle``), a braid (``basic.copy_chain``)
and a tail (``spines.basic_tail``), 754 bones in all. The torso and the head are keyed, the
left arm's FK controls punch (``scripts.demo_rigs.punch_arm``) and its ``IK_FK`` switch is
keyed from IK to FK over the first frames.
"""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Vector

from scripts.demo_rigs import punch_arm
from scripts.scenes import empty_scene

KEY_FRAMES = (0, 2, 12, 14, 24, 36)
ARM = ("upper_arm_fk.L", "forearm_fk.L", "hand_fk.L")
IK_FK = ("upper_arm_parent.L", "IK_FK")
BLEND_END = 6  # IK_FK goes from 0 (IK) at frame 0 to 1 (FK) here
# Each extra chain: its metarig name, Rigify type, parent, head and step per bone (metres).
CHAINS = {
    "ponytail": ("limbs.simple_tentacle", "spine.006", (0.0, 0.12, 1.75), (0.0, 0.04, -0.07)),
    "braid": ("basic.copy_chain", "spine.006", (0.06, 0.08, 1.72), (0.01, 0.03, -0.07)),
    "tail": ("spines.basic_tail", "spine", (0.0, 0.1, 1.0), (0.0, 0.1, -0.05)),
}
CHAIN_BONES = 4
# The controls an animator makes dynamic, and the deform bone at each chain's tip.
CONTROLS = {name: [name] + [f"{name}.{k:03d}" for k in range(1, CHAIN_BONES)] for name in CHAINS}
DEFORM_TIPS = {name: f"DEF-{name}.{CHAIN_BONES - 1:03d}" for name in CHAINS}


def _add_chain(metarig: bpy.types.Object, name: str) -> None:
    kind, parent, head, step = CHAINS[name]
    bones = metarig.data.edit_bones
    previous, at = bones[parent], Vector(head)
    for k in range(CHAIN_BONES):
        bone = bones.new(f"{name}.{k:03d}" if k else name)
        bone.head, bone.tail = at, at + Vector(step)
        bone.parent, bone.use_connect = previous, k > 0
        previous, at = bone, bone.tail.copy()


def generate() -> bpy.types.Object:
    """The generated rig in an empty scene, active, the metarig removed; nothing keyed."""
    import addon_utils  # Blender's, importable once bpy is

    empty_scene()
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    metarig = bpy.context.active_object
    bpy.ops.object.mode_set(mode="EDIT")
    for name in CHAINS:
        _add_chain(metarig, name)
    bpy.ops.object.mode_set(mode="POSE")
    for name, (kind, *_) in CHAINS.items():
        metarig.pose.bones[name].rigify_type = kind
    bpy.ops.object.mode_set(mode="OBJECT")
    bpy.ops.pose.rigify_generate()
    rig = next(o for o in bpy.data.objects if o.type == "ARMATURE" and o is not metarig)
    bpy.data.objects.remove(metarig)
    bpy.context.view_layer.objects.active = rig
    rig.select_set(True)
    return rig


def _quat(axis: tuple[float, float, float], angle: float) -> tuple[float, float, float, float]:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return (float(np.cos(0.5 * angle)), *(float(v) for v in a * np.sin(0.5 * angle)))


def key_shot(rig: bpy.types.Object) -> None:
    """Torso and head sway, the FK arm punches, ``IK_FK`` blends from IK to FK; frames 0-36."""
    pose = rig.pose.bones
    punch = punch_arm().trajectory.sample(np.array(KEY_FRAMES, float) / 24.0).rotation
    for k, frame in enumerate(KEY_FRAMES):
        phase = 2.0 * np.pi * frame / 36.0
        torso = pose["torso"]
        torso.location = (0.06 * np.sin(phase), 0.0, 0.03 * np.sin(2.0 * phase))
        torso.keyframe_insert("location", frame=frame, group="torso")
        for name, axis, angle in (
            ("torso", (0.0, 1.0, 0.0), 0.15 * np.sin(phase)),
            ("head", (1.0, 0.0, 0.3), 0.35 * np.sin(phase + 1.0)),
        ):
            pb = pose[name]
            pb.rotation_mode = "QUATERNION"
            pb.rotation_quaternion = _quat(axis, angle)
            pb.keyframe_insert("rotation_quaternion", frame=frame, group=name)
        for b, name in enumerate(ARM):
            pb = pose[name]
            pb.rotation_mode = "QUATERNION"
            pb.rotation_quaternion = punch[k, b]
            pb.keyframe_insert("rotation_quaternion", frame=frame, group=name)
    switch = pose[IK_FK[0]]
    for frame, value in ((0, 0.0), (BLEND_END, 1.0)):
        switch[IK_FK[1]] = value
        switch.keyframe_insert(f'["{IK_FK[1]}"]', frame=frame, group=IK_FK[0])
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 0, 36


def make_dynamic(
    rig: bpy.types.Object,
    bones: list[str],
    frequency: float = 3.0,
    damping: float = 0.3,
    gravity: float = 0.0,
) -> None:
    for name in bones:
        settings = rig.pose.bones[name].ikd
        settings.dynamic, settings.frequency, settings.damping_ratio = True, frequency, damping
        settings.gravity_factor = gravity


def production_file(path: str) -> str:
    """Generate, key and save the rig to ``path`` (generating takes a while: once per run)."""
    rig = generate()
    key_shot(rig)
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


def world_head(rig: bpy.types.Object, bone: str) -> np.ndarray:
    return np.array(rig.matrix_world @ rig.pose.bones[bone].head)


def world_tail(rig: bpy.types.Object, bone: str) -> np.ndarray:
    return np.array(rig.matrix_world @ rig.pose.bones[bone].tail)
