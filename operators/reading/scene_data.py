"""Armature and action to the core's rig and kinematic trajectory.

Keys are read once in bulk; sampling them (``ikd_addon.action_trajectory``) is numpy only, so
every substep of every window costs a few array operations per channel. Curves the model cannot
represent (modifiers) keep their live F-curve and are evaluated through ``FCurve.evaluate``. A
solve reads only the bones and the span its windows need, and lets Blender evaluate the curves
(``use_blender``), reading the keys of only the channels it writes.
"""

from __future__ import annotations

import bpy
import numpy as np

from ...ikd_addon.dynamics.rig import Rig
from ...ikd_addon.errors import IKDError
from ...ikd_addon.fcurves import FCurveKeys
from ...ikd_addon.motion.action_trajectory import ActionTrajectory, BoneCurves, ChannelCurve
from ..curves import channels
from ..curves.channels import Channel
from ..curves.fcurve_io import read_keys
from . import keyed_settings


def scene_fps(scene: bpy.types.Scene) -> float:
    return scene.render.fps / scene.render.fps_base


def ordered_bones(obj: bpy.types.Object) -> list[bpy.types.Bone]:
    """Armature bones, parents first."""
    out: list[bpy.types.Bone] = []

    def visit(bone: bpy.types.Bone) -> None:
        out.append(bone)
        for child in bone.children:
            visit(child)

    for bone in obj.data.bones:
        if bone.parent is None:
            visit(bone)
    return out


def checked_keys(fcurve, channel: Channel, default: float) -> FCurveKeys:
    """The curve's keys, refused with a clear message if any is NaN or infinite."""
    keys = read_keys(fcurve, default)
    if not (
        np.all(np.isfinite(keys.co))
        and np.all(np.isfinite(keys.handle_left))
        and np.all(np.isfinite(keys.handle_right))
    ):
        raise IKDError(f"Keys of '{channel.bone}' ({channel.prop}) contain NaN or infinite values")
    return keys


def live_curve(
    fcurve, channel: Channel, default: float, span: tuple[float, float] | None = None
) -> ChannelCurve:
    """A keyed channel Blender evaluates, its keys read only if asked for."""
    return ChannelCurve(
        channel,
        None,
        fcurve,
        True,
        len(fcurve.modifiers) > 0,
        span,
        reader=lambda: checked_keys(fcurve, channel, default),
    )


def _plain_cycles(fcurve) -> bool:
    """The curve's only modifier is a Cycles that repeats its keys forever both ways."""
    mods = list(fcurve.modifiers)
    if len(mods) != 1 or mods[0].type != "CYCLES":
        return False
    m = mods[0]
    return (
        m.mode_before == m.mode_after == "REPEAT"
        and m.cycles_before == 0
        and m.cycles_after == 0
        and not m.use_restricted_range
        and not m.mute
        and not m.use_influence
    )


def cycle_of(action: bpy.types.Action | None, curves: list) -> tuple[float, float] | None:
    """The loop an action plays, in frames: its manual frame range marked Cyclic Animation,
    or the one key range every keyed curve repeats with a plain Cycles modifier."""
    if action is None:
        return None
    if (
        getattr(action, "use_frame_range", False)
        and getattr(action, "use_cyclic", False)
        and action.frame_end > action.frame_start
    ):
        return float(action.frame_start), float(action.frame_end)
    keyed = [fc for fc in curves if len(fc.keyframe_points) >= 2]
    if not keyed or not all(_plain_cycles(fc) for fc in keyed):
        return None
    ranges = {(fc.keyframe_points[0].co[0], fc.keyframe_points[-1].co[0]) for fc in keyed}
    if len(ranges) != 1:
        return None
    start, end = ranges.pop()
    return (float(start), float(end)) if end > start else None


def _curve(
    curves: dict,
    channel: Channel,
    default: float,
    use_blender: bool,
    span: tuple[float, float] | None,
    cyclic: bool = False,
) -> ChannelCurve:
    fcurve = curves.get((channel.data_path, channel.index))
    if fcurve is None or len(fcurve.keyframe_points) == 0:
        return ChannelCurve(channel, FCurveKeys.empty(default), None)
    # In a loop, a plain Cycles modifier is the loop itself: the trajectory wraps the times,
    # so the keys model the curve and corrections can be written into them.
    modifiers = len(fcurve.modifiers) > 0 and not (cyclic and _plain_cycles(fcurve))
    if use_blender:
        curve = live_curve(fcurve, channel, default, span)
        curve.has_modifiers = modifiers
        return curve
    keys = checked_keys(fcurve, channel, default)
    return ChannelCurve(channel, keys, fcurve, modifiers, modifiers, span)


def read_trajectory(
    obj: bpy.types.Object,
    action: bpy.types.Action | None,
    use_blender: bool = False,
    bones: set[str] | None = None,
    span: tuple[float, float] | None = None,
) -> ActionTrajectory:
    """Kinematic trajectory of the bones of ``obj`` from ``action`` (bulk key reads).

    ``bones``: only these are read (the others hold their current pose, which is right for
    anything that does not depend on them); ``span`` (frames): model sampling uses only the
    keys deciding it. ``use_blender``: every keyed channel is evaluated by Blender itself, and
    its keys are read only if asked for.
    """
    fps = scene_fps(bpy.context.scene)
    collection = channels.fcurve_collection(action, obj) if action is not None else None
    # One pass over the curves: looking each channel up with find() is linear per call.
    curves = {(fc.data_path, fc.array_index): fc for fc in collection or []}
    cycle = cycle_of(action, list(curves.values()))
    if cycle is not None:
        span = None  # wrapped times read the whole loop
    out = []
    bones_in_order = ordered_bones(obj)
    for bone in bones_in_order:
        pb = obj.pose.bones[bone.name]
        source = curves if bones is None or bone.name in bones else {}
        cyclic = cycle is not None
        rot = [
            _curve(source, ch, channels.current_value(pb, ch), use_blender, span, cyclic)
            for ch in channels.rotation_channels(pb)
        ]
        loc = [
            _curve(source, ch, channels.current_value(pb, ch), use_blender, span, cyclic)
            for ch in channels.location_channels(pb)
        ]
        out.append(BoneCurves(bone.name, pb.rotation_mode, rot, loc))
    dynamics = keyed_settings.bone_curves(obj, bones_in_order, curves, use_blender, span)
    return ActionTrajectory(out, fps, span, cycle=cycle, dynamics=dynamics)


def influencing_bones(
    obj: bpy.types.Object, bones: list[str], dynamic: set[str] | None = None
) -> set[str]:
    """``bones``, the ``dynamic`` bones (None: every dynamic bone), and all their ancestors:
    the bones whose keys a solve for constraints on ``bones`` can depend on."""
    out: set[str] = set()
    if dynamic is None:
        dynamic = {pb.name for pb in obj.pose.bones if pb.ikd.dynamic}
    wanted = [*bones, *sorted(dynamic)]
    for name in wanted:
        bone = obj.data.bones.get(name)
        while bone is not None and bone.name not in out:
            out.add(bone.name)
            bone = bone.parent
    return out


def build_rig(
    obj: bpy.types.Object,
    trajectory: ActionTrajectory | None,
    uncorrectable: set[str] | None = None,
    dynamic: set[str] | None = None,
) -> Rig:
    """The core rig of an armature object: rest frames, dynamics settings, world placement
    (without a trajectory no bone counts as keyed, which only the solver asks; nor do the
    ``uncorrectable`` bones, which no key can move). ``dynamic``: only these of the dynamic
    bones swing (None: all of them)."""
    bones = ordered_bones(obj)
    index = {b.name: i for i, b in enumerate(bones)}
    loc, rot, scale = obj.matrix_world.decompose()
    offsets = trajectory.offsets if trajectory is not None else None
    if offsets is not None and offsets.object_rotation is not None:
        # A moving object: one fixed placement (its first frame read), not the playhead's.
        rot, loc = offsets.object_rotation[0], offsets.object_location[0]
        scale = (offsets.object_scale,) * 3
    if max(scale) - min(scale) > 1e-4 * max(abs(max(scale)), 1e-12):
        raise IKDError(
            f"'{obj.name}' has non-uniform scale {tuple(round(s, 4) for s in scale)};"
            " apply the scale first"
        )
    if min(scale) <= 0.0:
        raise IKDError(f"'{obj.name}' has a zero or negative scale")
    pose = obj.pose.bones
    settings = [pose[b.name].ikd for b in bones]
    scene = bpy.context.scene
    gravity = np.array(scene.gravity) if scene.use_gravity else np.zeros(3)
    return Rig.from_rest_matrices(
        rod_length=[rod_length(b) for b in bones],
        names=[b.name for b in bones],
        parents=[index[b.parent.name] if b.parent else -1 for b in bones],
        rest_matrices=np.array([np.array(b.matrix_local) for b in bones]),
        length=[b.length for b in bones],
        dynamic=[
            s.dynamic and (dynamic is None or b.name in dynamic)
            for s, b in zip(settings, bones, strict=True)
        ],
        keyed=(
            [bc.keyed and bc.name not in (uncorrectable or ()) for bc in trajectory.bones]
            if trajectory is not None
            else [False] * len(bones)
        ),
        frequency=[s.frequency for s in settings],
        damping_ratio=[s.damping_ratio for s in settings],
        gravity_factor=[s.gravity_factor for s in settings],
        angle_limit=[s.angle_limit for s in settings],
        drag=[s.drag for s in settings],
        wind_factor=[s.wind_factor for s in settings],
        world_rotation=np.array(rot),
        world_translation=np.array(loc),
        world_scale=float(sum(scale) / 3.0),
        gravity=gravity,
        keyed_range=keyed_settings.bone_range(obj, bones),
    )


def rig_rest(obj: bpy.types.Object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parents, rest rotations and rest offsets of the bones (parents first, rig convention)."""
    bones = ordered_bones(obj)
    index = {b.name: i for i, b in enumerate(bones)}
    rig = Rig.from_rest_matrices(
        names=[b.name for b in bones],
        parents=[index[b.parent.name] if b.parent else -1 for b in bones],
        rest_matrices=np.array([np.array(b.matrix_local) for b in bones]),
        length=[b.length for b in bones],
        dynamic=[False] * len(bones),
        keyed=[False] * len(bones),
        frequency=1.0,
        damping_ratio=1.0,
        gravity_factor=0.0,
    )
    return rig.parents, rig.rest_rotation, rig.rest_offset


def rod_length(bone: bpy.types.Bone) -> float:
    """The swinging length of a bone: to its tail, or to its farthest child's head if longer."""
    head = bone.head_local
    reach = [(child.head_local - head).length for child in bone.children]
    return max([bone.length, *reach])
