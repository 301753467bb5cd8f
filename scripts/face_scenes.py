"""Procedural scenes for faces and tension (needs bpy): the demo's face.blend and
tension.blend, and the Blender tests of shape keys and keyed dynamics.

``face_scene``: a head mesh with three shape keys (Smile, JawOpen, CheekPuff) parented to a
small head rig (Neck, Head, a Face point in front of the head, a Jaw bone); the smile is keyed
on, the head turns, the cheeks puff from the Face point's acceleration, and the jaw is a
dynamic bone. ``tension_scene``: the punch arm of ``scenes.punch_scene`` with its frequency
keyed from relaxed to tense at the contact and back.
"""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix, Quaternion

from scripts.scenes import add_armature, empty_scene, punch_scene

SMILE_KEYS = ((8, 0.0), (18, 1.0), (40, 1.0), (50, 0.0))
SMILE_FRAME = 18
JAW_KEYS = ((0, 0.2), (26, 0.2), (32, 0.6), (44, 0.2))
HEAD_TURN = ((0, 0.0), (22, 0.0), (28, 0.7), (38, 0.7), (46, 0.0))  # yaw, radians
JAW_BONE_OPEN = ((0, 0.0), (24, 0.0), (30, 0.35), (40, 0.0))  # jaw bone, radians about X
JAW_BONE_FRAME = 30
FACE_FRAMES = (0, 60)
# Cheek puff per m/s^2 of the Face point's sideways acceleration: the head turn's 5 m/s^2
# or so puff the cheeks by about a tenth.
CHEEK_GAIN = 12.0

RELAXED, TENSE = 1.5, 6.0
# Frame, frequency (Hz): relaxed in the wind-up, tense from just before to just after the
# contact at frame 12, relaxed again in the follow-through.
TENSION_KEYS = ((3, RELAXED), (8, TENSE), (14, TENSE), (19, RELAXED))
CONTACT = 12
# Frames: 1.5 s, four time constants of the relaxed arm (the automatic window of the relaxed
# 3-bone chain is 3 s, which costs twice as much for the same picture).
TENSION_WINDOW = 36


def _head_rig() -> bpy.types.Object:
    rig = add_armature(
        "HeadRig",
        [
            ("Neck", None, (0.0, 0.0, 1.45), (0.0, 0.0, 1.58)),
            ("Head", "Neck", (0.0, 0.0, 1.58), (0.0, 0.0, 1.85)),
            ("Face", "Head", (0.0, -0.11, 1.70), (0.0, -0.11, 1.76)),
            ("Jaw", "Head", (0.0, -0.02, 1.64), (0.0, -0.10, 1.60)),
        ],
    )
    for pb in rig.pose.bones:
        pb.rotation_mode = "QUATERNION"
    head = rig.pose.bones["Head"]
    for frame, yaw in HEAD_TURN:
        # The Head bone points up, so a turn about its own Y axis is a yaw.
        head.rotation_quaternion = Quaternion((0.0, 1.0, 0.0), yaw)
        head.keyframe_insert("rotation_quaternion", frame=frame, group="Head")
    jaw = rig.pose.bones["Jaw"]
    for frame, angle in JAW_BONE_OPEN:
        jaw.rotation_quaternion = Quaternion((1.0, 0.0, 0.0), angle)
        jaw.keyframe_insert("rotation_quaternion", frame=frame, group="Jaw")
    jaw.ikd.dynamic = True
    jaw.ikd.frequency, jaw.ikd.damping_ratio, jaw.ikd.gravity_factor = 3.0, 0.3, 0.0
    rig.ikd.auto_window = True
    return rig


def _head_mesh(rig: bpy.types.Object) -> bpy.types.Object:
    """A head-sized sphere with Smile, JawOpen and CheekPuff shapes, riding on the Head bone."""
    import bmesh

    mesh = bpy.data.meshes.new("Face")
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=24, v_segments=16, radius=0.11)
    bm.to_mesh(mesh)
    bm.free()
    obj = bpy.data.objects.new("Face", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = (0.0, 0.0, 1.70)
    rest = np.array([v.co[:] for v in mesh.vertices])
    obj.shape_key_add(name="Basis")
    x, y, z = rest[:, 0], rest[:, 1], rest[:, 2]
    front = np.clip(-y / 0.11, 0.0, 1.0)  # the face looks along -Y
    shapes = {
        # Mouth corners up and out.
        "Smile": np.stack(
            (
                0.02 * np.sign(x) * front * np.exp(-(((z + 0.03) / 0.03) ** 2)),
                np.zeros_like(x),
                0.015 * front * np.exp(-(((z + 0.03) / 0.03) ** 2)) * (np.abs(x) / 0.11),
            ),
            -1,
        ),
        # The lower face drops.
        "JawOpen": np.stack(
            (np.zeros_like(x), np.zeros_like(x), -0.04 * front * np.clip(-z / 0.11, 0.0, 1.0)), -1
        ),
        # The cheeks push out sideways.
        "CheekPuff": np.stack(
            (
                0.025 * np.sign(x) * front * np.exp(-((z / 0.04) ** 2)) * (np.abs(x) / 0.11),
                np.zeros_like(x),
                np.zeros_like(x),
            ),
            -1,
        ),
    }
    for name, offset in shapes.items():
        block = obj.shape_key_add(name=name, from_mix=False)
        block.data.foreach_set("co", (rest + offset).ravel())
        block.slider_min, block.slider_max = -1.0, 2.0  # KD overshoot is shown, not clipped
        block.value = 0.0
    obj.parent = rig
    obj.parent_type = "BONE"
    obj.parent_bone = "Head"
    bone = rig.data.bones["Head"]
    at_tail = bone.matrix_local @ Matrix.Translation((0.0, bone.length, 0.0))
    obj.matrix_parent_inverse = (rig.matrix_world @ at_tail).inverted()
    return obj


def _key_values(obj: bpy.types.Object, name: str, keys) -> None:
    block = obj.data.shape_keys.key_blocks[name]
    for frame, value in keys:
        block.value = value
        block.keyframe_insert("value", frame=frame)


def _dynamic(
    obj: bpy.types.Object,
    name: str,
    frequency: float,
    damping: float,
    rig: bpy.types.Object | None = None,
    bone: str = "",
    gain: float = 0.0,
):
    item = obj.ikd.shape_keys.add()
    item.name = name
    item.frequency, item.damping_ratio = frequency, damping
    if rig is not None:
        item.inertia_object, item.inertia_bone, item.inertia_gain = rig, bone, gain
    return item


def face_scene() -> tuple[bpy.types.Object, bpy.types.Object]:
    """The face: (head mesh, head rig), smile keyed on, head turning, all shape keys dynamic."""
    scene = empty_scene()
    scene.frame_start, scene.frame_end = FACE_FRAMES
    rig = _head_rig()
    face = _head_mesh(rig)
    _key_values(face, "Smile", SMILE_KEYS)
    _key_values(face, "JawOpen", JAW_KEYS)
    _dynamic(face, "Smile", 2.0, 0.3)
    _dynamic(face, "JawOpen", 3.0, 0.4)
    _dynamic(face, "CheekPuff", 4.0, 0.2, rig, "Face", CHEEK_GAIN)
    face.ikd.auto_window = True
    scene.frame_set(scene.frame_start)
    bpy.context.view_layer.objects.active = face
    return face, rig


def add_shape_constraint(
    obj: bpy.types.Object,
    shape_key: str,
    frame: float,
    width: float = 6.0,
    target: float | None = None,
):
    item = obj.ikd.constraints.add()
    item.name = f"{shape_key} @ {frame:g}"
    item.kind, item.shape_key, item.frame, item.width = "SHAPE", shape_key, frame, width
    if target is not None:
        item.use_target_value, item.target_value = True, target
    return item


def add_pose_constraint(rig: bpy.types.Object, bone: str, frame: float, width: float = 6.0):
    item = rig.ikd.constraints.add()
    item.name = f"{bone} pose @ {frame:g}"
    item.bone, item.kind, item.frame, item.width, item.chain_length = (
        bone,
        "POSE",
        frame,
        width,
        0,
    )
    return item


def key_tension(rig: bpy.types.Object, keys=TENSION_KEYS) -> None:
    """Key every arm bone's frequency (``pose.bones["B"].ikd.frequency``)."""
    for pb in rig.pose.bones:
        for frame, frequency in keys:
            pb.ikd.frequency = frequency
            rig.keyframe_insert(f"{pb.path_from_id()}.ikd.frequency", frame=frame, group=pb.name)


def tension_scene(keyed: bool = True, frequency: float = RELAXED) -> bpy.types.Object:
    """The punch arm, relaxed (1.5 Hz, damping 0.3, no gravity, a 36-frame window) with its
    frequency keyed up to tense (6 Hz) around the contact at frame 12; ``keyed`` False:
    constant ``frequency``."""
    rig = punch_scene(frequency=frequency, damping=0.3, window=TENSION_WINDOW)
    for pb in rig.pose.bones:
        pb.ikd.gravity_factor = 0.0
    if keyed:
        key_tension(rig)
    bpy.context.scene.frame_set(0)
    return rig


def world_point(obj: bpy.types.Object, bone: str) -> np.ndarray:
    bpy.context.view_layer.update()
    return np.array(obj.matrix_world @ obj.pose.bones[bone].tail)


def shape_values(obj: bpy.types.Object, names, frames) -> np.ndarray:
    """Shape key values ``[F, len(names)]`` as Blender plays them at ``frames``."""
    scene = bpy.context.scene
    blocks = obj.data.shape_keys.key_blocks
    out = []
    for frame in frames:
        scene.frame_set(int(frame))
        out.append([blocks[n].value for n in names])
    return np.array(out)


def _play_shape(obj: bpy.types.Object, action: bpy.types.Action, frames) -> np.ndarray:
    """Values ``[F, 3]`` Blender plays with ``action`` on the shape keys (put back after)."""
    from scripts.scenes import assign_action

    key = obj.data.shape_keys
    source = key.animation_data.action
    static = {b.name: b.value for b in key.key_blocks}
    assign_action(key, action)
    try:
        return shape_values(obj, ("Smile", "JawOpen", "CheekPuff"), frames)
    finally:
        assign_action(key, source)
        for name, value in static.items():
            key.key_blocks[name].value = value


def write_face_demo(output) -> dict:
    """face.blend: the smile held at its key by a SHAPE constraint, the jaw bone by a POSE
    constraint, both solved and baked. Returns what Blender plays at the constraint frames."""
    from scripts.scenes import assign_action

    face, rig = face_scene()
    scene = bpy.context.scene
    source = face.data.shape_keys.animation_data.action
    bpy.context.view_layer.objects.active = face
    bpy.ops.ikd.bake(action_name=source.name + ".KD_unsolved")
    add_shape_constraint(face, "Smile", SMILE_FRAME, width=6.0)
    bpy.ops.ikd.solve()
    bpy.ops.ikd.bake()
    unsolved = _play_shape(face, bpy.data.actions[source.name + ".KD_unsolved"], [SMILE_FRAME])[
        0, 0
    ]
    solved = _play_shape(face, bpy.data.actions[source.name + ".KD"], [SMILE_FRAME])[0, 0]
    bpy.context.view_layer.objects.active = rig
    add_pose_constraint(rig, "Jaw", JAW_BONE_FRAME, width=6.0)
    bpy.ops.ikd.solve()
    rig_source = rig.animation_data.action
    bpy.ops.ikd.bake()
    assign_action(rig, rig_source)
    scene.frame_set(scene.frame_start)
    path = output / "face.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    print(
        f"face: smile at frame {SMILE_FRAME} keyed 1.0, KD {unsolved:.4f} without IKD,"
        f" {solved:.6f} with IKD (baked, through Blender); SHAPE"
        f" {face.ikd.constraints[0].status.lower()}, jaw POSE"
        f" {rig.ikd.constraints[0].status.lower()}"
    )
    return {
        "file": str(path),
        "smile_unsolved": float(unsolved),
        "smile_solved": float(solved),
        "statuses": [face.ikd.constraints[0].status, rig.ikd.constraints[0].status],
    }


def write_tension_demo(output) -> dict:
    """tension.blend: the tensing punch, its hand on a target at the contact, solved and
    baked. Returns the hand's dynamic deviation before, at and after the contact."""
    from scripts.scenes import aim_hand, assign_action, world_tail

    rig = tension_scene()
    scene = bpy.context.scene
    item, _ = aim_hand(rig, [0.02, -0.01, -0.03], CONTACT, "Hand hits the target", "PunchTarget")
    frames = (CONTACT - 6, CONTACT, CONTACT + 12)
    source = rig.animation_data.action
    bpy.ops.ikd.bake(action_name=source.name + ".KD_unsolved")
    keyed, loose = [], []
    for frame in frames:
        scene.frame_set(frame)
        keyed.append(world_tail(rig, "Hand"))
    assign_action(rig, bpy.data.actions[source.name + ".KD_unsolved"])
    for frame in frames:
        scene.frame_set(frame)
        loose.append(world_tail(rig, "Hand"))
    assign_action(rig, source)
    bpy.ops.ikd.solve()
    bpy.ops.ikd.bake()
    scene.frame_set(scene.frame_start)
    path = output / "tension.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    deviation = np.linalg.norm(np.array(loose) - np.array(keyed), axis=1)
    print(
        "tension: hand off its keys "
        + ", ".join(
            f"{d * 100:.1f} cm at frame {f}" for f, d in zip(frames, deviation, strict=True)
        )
        + f" (relaxed, tense at the contact, relaxed); solve {item.status.lower()},"
        f" error {item.error * 1e3:.4f} mm"
    )
    return {"file": str(path), "deviation_m": deviation.tolist(), "status": item.status}


def write_demos(output) -> bool:
    """Write face.blend and tension.blend into ``output``; True when every solve converged."""
    face = write_face_demo(output)
    tension = write_tension_demo(output)
    for path in (face["file"], tension["file"]):
        print(f"wrote {path}")
    return (
        all(s == "CONVERGED" for s in face["statuses"])
        and tension["status"] == "CONVERGED"
        and abs(face["smile_solved"] - 1.0) < 1e-4
    )
