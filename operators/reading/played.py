"""The kinematic input as Blender plays it: keys, and everything else that moves the bones.

Bone constraints, IK chains, drivers, NLA strips and action blending, inherit options, bone
scale and the armature object's own motion all change the pose Blender shows. Where any of them
touches the bones a simulation reads, Blender's evaluated pose is read frame by frame and kept
as offsets on the keyed pose (``ikd_addon.played``); a rig moved by its keys alone skips all
of this and keeps the exact F-curve model.

A dynamic bone that something besides its keys moves is shown through the IKD layer
(``operators.layer``): its kinematic input is its evaluated pose, the KD motion is added after
its constraint stack. The checks here say what IKD cannot do honestly: a bone whose keys do not
drive it directly (a constraint or an IK chain stands between them and the pose, or a driver
sets its rotation): corrections go to the bones below it in the chain.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import bpy
import numpy as np

from ...ikd_addon.errors import IKDError
from ...ikd_addon.motion.action_trajectory import ActionTrajectory
from ...ikd_addon.motion.played import (
    PlayedOffsets,
    object_placement,
    offsets_between,
    played_local_poses,
)
from ...ikd_addon.numerics.rotation_modes import data_path
from ..curves import channels
from ..preview.engine import visiting_frames
from . import rig_words
from .scene_data import ordered_bones, rig_rest

_BONE_PATH = re.compile(r'^pose\.bones\["((?:[^"\\]|\\.)*)"\]\.(\w+)')
_TRANSFORM_PROPS = (
    "location",
    "rotation_quaternion",
    "rotation_euler",
    "rotation_axis_angle",
    "scale",
)
# Constraints that only touch scale: a correction of the rotation keys passes them unchanged.
_SCALE_ONLY = {"COPY_SCALE", "LIMIT_SCALE", "MAINTAIN_VOLUME"}
_WORLD_NOISE = 1e-6
_SCALE_NOISE = 1e-5


def _unescape(name: str) -> str:
    return re.sub(r"\\(.)", r"\1", name)


def _constraint_label(con: bpy.types.Constraint) -> str:
    kind = con.type.replace("_", " ").title().replace("Ik", "IK")
    return f"its {kind} constraint '{con.name}'"


def _active(con: bpy.types.Constraint) -> bool:
    return not con.mute and getattr(con, "enabled", True)


@dataclass
class PlayReport:
    """What moves each bone besides its own keys, and what moves the whole armature."""

    moved: dict[str, list[str]] = field(default_factory=dict)  # bone -> reasons
    # bone -> what stands between its keys and its pose (a correction of its keys would not
    # arrive as meant)
    unkeyable: dict[str, str] = field(default_factory=dict)
    scaled: set[str] = field(default_factory=set)  # bones with scale keys or a static scale
    everything: str = ""  # a reason that can move every bone (NLA, action blending)
    world: str = ""  # a reason the armature object can move

    def add(self, bone: str, reason: str) -> None:
        reasons = self.moved.setdefault(bone, [])
        if reason not in reasons:
            reasons.append(reason)

    def touches(self, bones: set[str] | None) -> bool:
        if self.everything or self.world:
            return True
        return any(bones is None or b in bones for b in self.moved)


def _ik_chains(obj: bpy.types.Object, report: PlayReport) -> None:
    for pb in obj.pose.bones:
        for con in pb.constraints:
            if con.type not in ("IK", "SPLINE_IK") or not _active(con):
                continue
            count = con.chain_count
            bone, depth = pb.bone, 0
            while bone is not None and (count == 0 or depth < count):
                reason = f"the {con.type.replace('_', ' ')} constraint '{con.name}' of '{pb.name}'"
                report.add(bone.name, reason)
                report.unkeyable.setdefault(bone.name, reason)
                bone, depth = bone.parent, depth + 1


def _drivers(obj: bpy.types.Object, report: PlayReport) -> None:
    anim = obj.animation_data
    for fc in anim.drivers if anim is not None else []:
        if fc.mute:
            continue
        hit = _BONE_PATH.match(fc.data_path)
        if hit is None:
            if fc.data_path.split(".")[0] in (
                "location",
                "rotation_euler",
                "rotation_quaternion",
                "rotation_axis_angle",
                "scale",
                "delta_location",
                "delta_rotation_euler",
                "delta_scale",
            ):
                report.world = report.world or f"a driver on its {fc.data_path}"
            continue
        bone, prop = _unescape(hit.group(1)), hit.group(2)
        if bone not in obj.pose.bones:
            continue
        if prop in _TRANSFORM_PROPS:
            report.add(bone, f"a driver on its {prop}")
            pb = obj.pose.bones[bone]
            if prop.startswith("rotation") and prop == _rotation_prop(pb):
                report.unkeyable.setdefault(bone, f"a driver on its {prop}[{fc.array_index}]")
        else:
            report.add(bone, f"a driver on {prop}")  # a constraint's influence, a custom prop


def _rotation_prop(pb: bpy.types.PoseBone) -> str:
    return data_path(pb.rotation_mode)


def _animation(obj: bpy.types.Object, report: PlayReport) -> None:
    anim = obj.animation_data
    if anim is None:
        return
    tracks = [t for t in anim.nla_tracks if not t.mute and len(t.strips)]
    if tracks and anim.use_nla:
        report.everything = f"the NLA track '{tracks[0].name}'"
    elif anim.action is not None and (
        anim.action_influence < 1.0 - 1e-6 or anim.action_blend_type != "REPLACE"
    ):
        report.everything = "the action's blending (influence or blend type)"
    action = anim.action
    curves = channels.fcurve_collection(action, obj) if action is not None else None
    for fc in curves or []:
        hit = _BONE_PATH.match(fc.data_path)
        if hit is None:
            if not fc.data_path.startswith(("pose.", '["')) and fc.data_path.split(".")[0] != "ikd":
                report.world = report.world or f"its own keys on {fc.data_path}"
            continue
        if hit.group(2) == "scale" and len(fc.keyframe_points):
            report.scaled.add(_unescape(hit.group(1)))


def play_report(obj: bpy.types.Object) -> PlayReport:
    """Everything besides the bones' own rotation and location keys that moves ``obj``."""
    report = PlayReport()
    for pb in obj.pose.bones:
        bone = pb.bone
        for con in pb.constraints:
            if _active(con) and con.type not in ("IK", "SPLINE_IK"):
                report.add(pb.name, _constraint_label(con))
                if con.type not in _SCALE_ONLY:
                    report.unkeyable.setdefault(pb.name, _constraint_label(con))
        if not bone.use_inherit_rotation:
            report.add(pb.name, rig_words.INHERIT_ROTATION_OFF)
        if not bone.use_local_location:
            report.add(pb.name, rig_words.LOCAL_LOCATION_OFF)
        if np.max(np.abs(np.array(pb.scale) - 1.0)) > 1e-6:
            report.scaled.add(pb.name)
    _ik_chains(obj, report)
    _drivers(obj, report)
    _animation(obj, report)
    for name in report.scaled:
        report.add(name, "its scale")
        for child in obj.data.bones[name].children:
            report.add(child.name, f"the scale of its parent '{name}'")
    if obj.parent is not None:
        report.world = report.world or f"its parent '{obj.parent.name}'"
    if any(_active(c) for c in obj.constraints):
        report.world = report.world or "its object constraints"
    return report


def check_followers(obj: bpy.types.Object, bones: set[str]) -> None:
    """Refuse a bone the simulation composes (``bones``) whose constraint follows a dynamic
    bone or a bone below one: Blender would carry the dynamics through the constraint, the
    simulation cannot, so the two would show different poses."""
    dynamic_tree: set[str] = set()
    for pb in obj.pose.bones:
        if pb.ikd.dynamic:
            dynamic_tree.update(b.name for b in (pb.bone, *pb.bone.children_recursive))
    for name in bones:
        pb = obj.pose.bones.get(name)
        for con in pb.constraints if pb is not None else []:
            target = getattr(con, "subtarget", "")
            if _active(con) and getattr(con, "target", None) == obj and target in dynamic_tree:
                hint = rig_words.rigify_hint(
                    obj, name, "a constraint on the control is solved through it"
                )
                raise IKDError(
                    f"Bone '{name}' follows '{target}', which the dynamics move, through"
                    f" {_constraint_label(con)[4:]}: Blender would carry the dynamics through"
                    f" the constraint and IKD cannot; follow a bone above the dynamic ones{hint}"
                )


def check_not_editing(obj: bpy.types.Object) -> None:
    if obj.mode == "EDIT":
        raise IKDError(
            f"'{obj.name}' is in Edit Mode: leave Edit Mode first (IKD reads the"
            " bones as Blender plays them, which Edit Mode holds back)"
        )


def sample_pose(obj: bpy.types.Object, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Blender's evaluated pose matrices ``[F, B, 4, 4]`` (parents-first bone order, armature
    space) and the object's world matrices ``[F, 4, 4]`` at whole ``frames``, with the live
    preview held back; the scene's frame is put back afterwards."""
    scene = bpy.context.scene
    order = {b.name: i for i, b in enumerate(ordered_bones(obj))}
    pose_order = np.array([order[pb.name] for pb in obj.pose.bones])
    count = len(pose_order)
    mats = np.empty((len(frames), count, 4, 4))
    world = np.empty((len(frames), 4, 4))
    buf = np.empty(count * 16, np.float32)
    with visiting_frames(scene):
        for k, f in enumerate(frames):
            scene.frame_set(int(f))
            obj.pose.bones.foreach_get("matrix", buf)
            # foreach_get gives each matrix column by column.
            mats[k, pose_order] = buf.reshape(count, 4, 4).transpose(0, 2, 1)
            world[k] = np.array(obj.matrix_world)
    return mats, world


@dataclass
class Played:
    """A trajectory as Blender plays it, and the armature's world matrix over the shot."""

    trajectory: ActionTrajectory
    world: np.ndarray | None  # 4x4 at the first frame read (None: not read)
    report: PlayReport
    scaled: dict[str, float] = field(default_factory=dict)  # bone -> largest scale - 1 seen

    def refuse_scaled(self, bones: list[str], role: str) -> None:
        """Refuse ``bones`` (dynamic or measured at their tip) that Blender shows scaled:
        the simulation swings and measures bones at their rest length."""
        for bone in bones:
            if bone in self.scaled:
                raise IKDError(
                    f"{role} '{bone}' is shown scaled ({100.0 * self.scaled[bone]:.3g}% off its"
                    " rest length, by its own or a parent's scale): IKD swings and measures"
                    " bones at their rest length; keep the scale off this bone and the bones"
                    " above it"
                )


def played(
    obj: bpy.types.Object,
    trajectory: ActionTrajectory,
    first: float,
    last: float,
    bones: set[str] | None = None,
    report: PlayReport | None = None,
) -> Played:
    """``trajectory`` (the keys) with the offsets of what else Blender plays over frames
    ``first`` to ``last`` for ``bones`` (None: all); unchanged when only keys move them."""
    report = report or play_report(obj)
    if not report.touches(bones):
        return Played(trajectory.with_offsets(None), None, report)
    if trajectory.cycle is not None:  # wrapped times read the loop only
        first, last = trajectory.cycle
    frames = np.arange(np.floor(first) - 1.0, np.ceil(last) + 2.0)
    mats, world = sample_pose(obj, frames)
    moving = np.max(np.abs(world - world[0])) > _WORLD_NOISE * (1.0 + np.max(np.abs(world[0])))
    placement = None
    if moving:
        obj_rot, obj_loc, obj_scale = object_placement(world)
        if np.max(np.abs(obj_scale - obj_scale[0, 0])) > _SCALE_NOISE * obj_scale[0, 0]:
            raise IKDError(
                f"'{obj.name}' changes its scale, or is scaled unevenly, during the shot"
                f" ({report.world or 'its own animation'}): IKD simulates an armature at one"
                " uniform scale; key the scale off the object"
            )
        placement = (obj_rot, obj_loc, float(np.mean(obj_scale[0])))
    names = [b.name for b in ordered_bones(obj)]
    axis_scale = np.linalg.norm(mats[..., :3, :3], axis=-2)
    worst = np.max(np.abs(axis_scale - 1.0), axis=(0, 2))
    scaled = {names[i]: float(worst[i]) for i in np.flatnonzero(worst > _SCALE_NOISE)}
    parents, rest_q, rest_t = rig_rest(obj)
    played_pose = played_local_poses(mats, parents, rest_q, rest_t)
    keyed = trajectory.with_offsets(None).sample(frames / trajectory.fps)
    if report.everything or bones is None:
        candidates = np.arange(len(names))
    else:
        candidates = np.array([i for i, n in enumerate(names) if n in bones], dtype=int)
    size = float(np.max(np.abs(rest_t))) if rest_t.size else 1.0
    offsets: PlayedOffsets = offsets_between(
        float(frames[0]),
        trajectory.fps,
        played_pose,
        (keyed.rotation, keyed.location),
        candidates,
        size,
        placement,
    )
    return Played(
        trajectory.with_offsets(None if offsets.empty else offsets), world[0], report, scaled
    )
