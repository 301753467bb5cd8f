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

from ..ikd_addon.action_trajectory import ActionTrajectory, BoneCurves, ChannelCurve
from ..ikd_addon.errors import IKDError
from ..ikd_addon.fcurves import FCurveKeys
from ..ikd_addon.rig import Rig
from . import channels, keyed_settings
from .channels import Channel
from .fcurve_io import read_keys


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
    if not (np.all(np.isfinite(keys.co)) and np.all(np.isfinite(keys.handle_left))
            and np.all(np.isfinite(keys.handle_right))):
        raise IKDError(f"Keys of '{channel.bone}' ({channel.prop}) contain NaN or infinite values")
    return keys


def live_curve(fcurve, channel: Channel, default: float,
               span: tuple[float, float] | None = None) -> ChannelCurve:
    """A keyed channel Blender evaluates, its keys read only if asked for."""
    return ChannelCurve(channel, None, fcurve, True, len(fcurve.modifiers) > 0, span,
                        reader=lambda: checked_keys(fcurve, channel, default))


def _curve(curves: dict, channel: Channel, default: float, use_blender: bool,
           span: tuple[float, float] | None) -> ChannelCurve:
    fcurve = curves.get((channel.data_path, channel.index))
    if fcurve is None or len(fcurve.keyframe_points) == 0:
        return ChannelCurve(channel, FCurveKeys.empty(default), None)
    if use_blender:
        return live_curve(fcurve, channel, default, span)
    keys = checked_keys(fcurve, channel, default)
    modifiers = len(fcurve.modifiers) > 0
    return ChannelCurve(channel, keys, fcurve, modifiers, modifiers, span)


def read_trajectory(obj: bpy.types.Object, action: bpy.types.Action | None,
                    use_blender: bool = False, bones: set[str] | None = None,
                    span: tuple[float, float] | None = None) -> ActionTrajectory:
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
    out = []
    bones_in_order = ordered_bones(obj)
    for bone in bones_in_order:
        pb = obj.pose.bones[bone.name]
        source = curves if bones is None or bone.name in bones else {}
        rot = [_curve(source, ch, channels.current_value(pb, ch), use_blender, span)
               for ch in channels.rotation_channels(pb)]
        loc = [_curve(source, ch, channels.current_value(pb, ch), use_blender, span)
               for ch in channels.location_channels(pb)]
        out.append(BoneCurves(bone.name, pb.rotation_mode, rot, loc))
    dynamics = keyed_settings.bone_curves(obj, bones_in_order, curves, use_blender, span)
    return ActionTrajectory(out, fps, span, dynamics=dynamics)


def influencing_bones(obj: bpy.types.Object, bones: list[str]) -> set[str]:
    """``bones``, every dynamic bone, and all their ancestors: the bones whose keys a solve
    for constraints on ``bones`` can depend on."""
    out: set[str] = set()
    wanted = [*bones, *(pb.name for pb in obj.pose.bones if pb.ikd.dynamic)]
    for name in wanted:
        bone = obj.data.bones.get(name)
        while bone is not None and bone.name not in out:
            out.add(bone.name)
            bone = bone.parent
    return out


def build_rig(obj: bpy.types.Object, trajectory: ActionTrajectory | None) -> Rig:
    """The core rig of an armature object: rest frames, dynamics settings, world placement
    (without a trajectory no bone counts as keyed, which only the solver asks)."""
    bones = ordered_bones(obj)
    index = {b.name: i for i, b in enumerate(bones)}
    loc, rot, scale = obj.matrix_world.decompose()
    if max(scale) - min(scale) > 1e-4 * max(abs(max(scale)), 1e-12):
        raise IKDError(f"'{obj.name}' has non-uniform scale {tuple(round(s, 4) for s in scale)};"
                       " apply the scale first")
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
        dynamic=[s.dynamic for s in settings],
        keyed=([bc.keyed for bc in trajectory.bones] if trajectory is not None
               else [False] * len(bones)),
        frequency=[s.frequency for s in settings],
        damping_ratio=[s.damping_ratio for s in settings],
        gravity_factor=[s.gravity_factor for s in settings],
        world_rotation=np.array(rot),
        world_translation=np.array(loc),
        world_scale=float(sum(scale) / 3.0),
        gravity=gravity,
        keyed_range=keyed_settings.bone_range(obj, bones),
    )


def rod_length(bone: bpy.types.Bone) -> float:
    """The swinging length of a bone: to its tail, or to its farthest child's head if longer."""
    head = bone.head_local
    reach = [(child.head_local - head).length for child in bone.children]
    return max([bone.length, *reach])
