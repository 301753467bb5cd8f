"""Keyed dynamics settings: tension and relaxation over a shot.

``pose.bones["B"].ikd.frequency``, ``damping_ratio`` and ``gravity_factor`` F-curves in an
armature's action, and ``ikd.shape_keys[i].frequency`` and ``damping_ratio`` in a mesh object's
action, become per-sample settings of the window simulation (``PoseSamples.dynamics``,
``ScalarSamples.dynamics``) and the range over the shot that windows and substep rates are
planned from (``Rig.keyed_range``, ``ScalarChannels.keyed_range``).
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ...ikd_addon.errors import IKDError
from ...ikd_addon.fcurves import FCurveKeys
from ...ikd_addon.motion.action_trajectory import ChannelCurve
from ..curves import channels
from ..curves.fcurve_io import read_keys

BONE_SETTINGS = ("frequency", "damping_ratio", "gravity_factor")
SHAPE_SETTINGS = ("frequency", "damping_ratio")
# Samples per frame when looking for a keyed setting's extremes (Bezier keys overshoot).
_RANGE_SAMPLES_PER_FRAME = 4


@dataclass(frozen=True)
class SettingChannel:
    """One keyable dynamics setting (``owner`` is a bone or a shape key item)."""

    bone: str
    prop: str
    data_path: str
    index: int = 0


def bone_setting_channels(pose_bone: bpy.types.PoseBone) -> list[SettingChannel]:
    return [
        SettingChannel(pose_bone.name, name, channels.bone_path(pose_bone.name, f"ikd.{name}"))
        for name in BONE_SETTINGS
    ]


def shape_setting_channels(index: int, item_name: str) -> list[SettingChannel]:
    return [
        SettingChannel(item_name, name, f"ikd.shape_keys[{index}].{name}")
        for name in SHAPE_SETTINGS
    ]


def keyed_curve(curves: dict, channel: SettingChannel):
    """The F-curve keying ``channel``, or None (no curve, no keys, or muted)."""
    fc = curves.get((channel.data_path, channel.index))
    return fc if fc is not None and len(fc.keyframe_points) and not fc.mute else None


def setting_curves(
    curves: dict,
    owners: list[tuple[list[SettingChannel], list[float]]],
    use_blender: bool,
    span: tuple[float, float] | None = None,
) -> list[list[ChannelCurve]] | None:
    """Per owner, a curve for each of its settings (constant where none is keyed); None when
    nothing is keyed. ``curves``: (data path, index) to F-curve; ``owners``: each owner's
    channels and static values."""
    if not any(keyed_curve(curves, ch) for chans, _ in owners for ch in chans):
        return None
    out = []
    for chans, static in owners:
        row = []
        for ch, value in zip(chans, static, strict=True):
            fc = keyed_curve(curves, ch)
            if fc is None:
                row.append(ChannelCurve(ch, FCurveKeys.empty(value), None))
            elif use_blender or len(fc.modifiers):
                row.append(
                    ChannelCurve(
                        ch,
                        None,
                        fc,
                        True,
                        len(fc.modifiers) > 0,
                        span,
                        reader=lambda fc=fc: read_keys(fc),
                    )
                )
            else:
                row.append(ChannelCurve(ch, read_keys(fc), fc, span=span))
        out.append(row)
    return out


def curves_by_path(action: bpy.types.Action | None, owner: bpy.types.ID) -> dict:
    collection = channels.fcurve_collection(action, owner) if action is not None else None
    return {(fc.data_path, fc.array_index): fc for fc in collection or []}


def bone_curves(
    obj: bpy.types.Object,
    bones: list[bpy.types.Bone],
    curves: dict,
    use_blender: bool,
    span: tuple[float, float] | None = None,
) -> list[list[ChannelCurve]] | None:
    """The armature's keyed bone settings, bones in ``bones`` order (None: none keyed)."""
    owners = []
    for bone in bones:
        pb = obj.pose.bones[bone.name]
        owners.append(
            (bone_setting_channels(pb), [float(getattr(pb.ikd, name)) for name in BONE_SETTINGS])
        )
    return setting_curves(curves, owners, use_blender, span)


def shot_frames(scene: bpy.types.Scene, action: bpy.types.Action | None) -> np.ndarray:
    """Where keyed settings are looked at for their extremes: the scene range and the
    action's, a frame beyond each end."""
    first, last = float(scene.frame_start), float(scene.frame_end)
    if action is not None:
        start, end = action.frame_range
        first, last = min(first, start), max(last, end)
    return np.arange(first - 1.0, last + 1.0 + 1e-9, 1.0 / _RANGE_SAMPLES_PER_FRAME)


def settings_range(
    rows: list[list], static: list[tuple[float, float]], frames: np.ndarray, label: str
) -> np.ndarray:
    """Lowest and highest frequency and lowest damping ``[owners, 3]`` over ``frames``, as
    Blender evaluates the curves (``rows``: per owner its frequency and damping F-curves or
    None), refused if a keyed value is NaN or infinite."""
    out = np.empty((len(rows), 3))
    for k, ((freq, damp), (f_static, d_static)) in enumerate(zip(rows, static, strict=True)):
        f = _evaluated(freq, frames) if freq is not None else np.array([f_static])
        d = _evaluated(damp, frames) if damp is not None else np.array([d_static])
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(d))):
            raise IKDError(f"The keyed dynamics of {label[k]} have NaN or infinite values")
        out[k] = (f.min(), f.max(), d.min())
    return out


def _evaluated(fcurve, frames: np.ndarray) -> np.ndarray:
    ev = fcurve.evaluate
    return np.fromiter((ev(float(x)) for x in frames), float, len(frames))


def bone_range(obj: bpy.types.Object, bones: list[bpy.types.Bone]) -> np.ndarray | None:
    """``Rig.keyed_range`` of the armature: None when no bone setting is keyed."""
    anim = obj.animation_data
    action = anim.action if anim is not None else None
    curves = curves_by_path(action, obj)
    rows, static, labels, any_keyed = [], [], [], False
    for bone in bones:
        pb = obj.pose.bones[bone.name]
        freq, damp, _ = (keyed_curve(curves, ch) for ch in bone_setting_channels(pb))
        any_keyed = any_keyed or freq is not None or damp is not None
        rows.append((freq, damp))
        static.append((pb.ikd.frequency, pb.ikd.damping_ratio))
        labels.append(f"bone '{pb.name}'")
    if not any_keyed:
        return None
    return settings_range(rows, static, shot_frames(bpy.context.scene, action), labels)
