"""A mesh's dynamic shape keys to the core: channels, keyed values, inertia motion, settings.

The keyed values are the ``key_blocks["..."].value`` curves of the shape-key action (the
``Key`` datablock's own action, in the channelbag of its slot from Blender 4.4 on); the inertia
bones' world motion is read from Blender's evaluated pose once per frame; keyed frequency and
damping come from ``ikd.shape_keys[i]`` curves in the mesh object's action.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ...ikd_addon.errors import IKDError
from ...ikd_addon.fcurves import FCurveKeys
from ...ikd_addon.motion.action_trajectory import ChannelCurve
from ...ikd_addon.motion.trajectory import SampledTrajectory
from ...ikd_addon.shapes.scalar_kd import ScalarChannels, ScalarSimulator
from ...ikd_addon.shapes.shape_trajectory import ShapeKeyTrajectory, inertia_motion
from ..curves.channels import fcurve_collection
from ..curves.fcurve_io import read_keys
from ..preview.engine import visiting_frames
from . import keyed_settings
from .kd_setup import kd_settings
from .scene_data import scene_fps


@dataclass(frozen=True)
class ShapeChannel:
    """The value of one shape key (``bone`` names the key block, as in bone channels)."""

    bone: str
    prop: str = "value"
    index: int = 0

    @property
    def data_path(self) -> str:
        return f'key_blocks["{bpy.utils.escape_identifier(self.bone)}"].value'


def shape_keys_of(obj: bpy.types.Object) -> bpy.types.Key:
    key = obj.data.shape_keys if obj.type == "MESH" else None
    if key is None:
        raise IKDError(f"'{obj.name}' has no shape keys")
    return key


def shape_action(obj: bpy.types.Object) -> bpy.types.Action:
    """The action that animates the mesh's shape keys."""
    key = shape_keys_of(obj)
    anim = key.animation_data
    if anim is None or anim.action is None:
        raise IKDError(
            f"The shape keys of '{obj.name}' have no action to work on (key a shape"
            " key value first)"
        )
    if anim.use_nla and any(not t.mute and len(t.strips) for t in anim.nla_tracks):
        raise IKDError(
            f"The shape keys of '{obj.name}' are also moved by NLA strips: IKD reads"
            " the action alone (mute the NLA tracks or push the action down later)"
        )
    return anim.action


def _driven(key: bpy.types.Key) -> set[str]:
    anim = key.animation_data
    return {fc.data_path for fc in (anim.drivers if anim is not None else []) if not fc.mute}


def dynamic_items(obj: bpy.types.Object) -> list[tuple[int, bpy.types.PropertyGroup]]:
    """The dynamic shape key items (index in ``Object.ikd.shape_keys``, item), checked."""
    key = shape_keys_of(obj)
    driven = _driven(key)
    out, seen = [], set()
    for index, item in enumerate(obj.ikd.shape_keys):
        if not item.dynamic:
            continue
        if item.name not in key.key_blocks:
            raise IKDError(f"Dynamic shape key '{item.name}' is not a shape key of '{obj.name}'")
        if item.name == key.reference_key.name:
            raise IKDError(
                f"'{item.name}' is the basis shape of '{obj.name}'; it has no value"
                " to make dynamic"
            )
        if item.name in seen:
            raise IKDError(f"Shape key '{item.name}' is listed twice in the dynamic shape keys")
        seen.add(item.name)
        if ShapeChannel(item.name).data_path in driven:
            raise IKDError(
                f"Shape key '{item.name}' is set by a driver: the dynamics set its"
                " value, which the driver would override (make it non-dynamic)"
            )
        _check_inertia(item)
        out.append((index, item))
    return out


def _check_inertia(item) -> None:
    rig = item.inertia_object
    if rig is None or item.inertia_gain == 0.0:
        return
    label = f"Shape key '{item.name}'"
    if rig.type != "ARMATURE":
        raise IKDError(f"{label}: the inertia object '{rig.name}' is not an armature")
    if rig.name not in bpy.context.scene.objects:
        raise IKDError(f"{label}: the inertia armature '{rig.name}' is not in the scene")
    bone = rig.data.bones.get(item.inertia_bone)
    if bone is None:
        raise IKDError(
            f"{label}: bone '{item.inertia_bone}' is not in '{rig.name}' (pick the inertia bone)"
        )
    while bone is not None:
        if rig.pose.bones[bone.name].ikd.dynamic:
            raise IKDError(
                f"{label}: the inertia bone '{item.inertia_bone}' moves with the dynamic bone"
                f" '{bone.name}'; pick a bone that its keys move (the head, not a jiggle bone)"
            )
        bone = bone.parent


def _uses_inertia(item) -> bool:
    return item.inertia_object is not None and item.inertia_gain != 0.0


def static_value(key: bpy.types.Key, item) -> float:
    """The value an unkeyed shape key holds (the preview's own value never counts)."""
    return float(item.static_value) if item.static_kept else float(key.key_blocks[item.name].value)


def scalar_channels(obj: bpy.types.Object, items: list) -> ScalarChannels:
    """The core's channels, with the keyed range of any keyed frequency or damping."""
    names = tuple(item.name for _, item in items)
    anim = obj.animation_data
    action = anim.action if anim is not None else None
    curves = keyed_settings.curves_by_path(action, obj)
    rows, static, any_keyed = [], [], False
    for index, item in items:
        row = tuple(
            keyed_settings.keyed_curve(curves, ch)
            for ch in keyed_settings.shape_setting_channels(index, item.name)
        )
        any_keyed = any_keyed or any(fc is not None for fc in row)
        rows.append(row)
        static.append((item.frequency, item.damping_ratio))
    keyed_range = None
    if any_keyed:
        labels = [f"shape key '{n}'" for n in names]
        keyed_range = keyed_settings.settings_range(
            rows, static, keyed_settings.shot_frames(bpy.context.scene, action), labels
        )
        for name, (low, _, loose) in zip(names, keyed_range, strict=True):
            if low <= 0.0 or loose < 0.0:
                raise IKDError(
                    f"Shape key '{name}': the keyed frequency must stay above 0 Hz"
                    " and the keyed damping at 0 or above"
                )
    return ScalarChannels(
        names,
        frequency=np.array([i.frequency for _, i in items]),
        damping_ratio=np.array([i.damping_ratio for _, i in items]),
        inertia_gain=np.array([i.inertia_gain if _uses_inertia(i) else 0.0 for _, i in items]),
        keyed_range=keyed_range,
    )


def shape_simulator(obj: bpy.types.Object, channels: ScalarChannels) -> ScalarSimulator:
    return ScalarSimulator(channels, kd_settings(obj, scene_fps(bpy.context.scene)))


def value_curve(key: bpy.types.Key, item, fcurve, use_blender: bool) -> ChannelCurve:
    """One shape key's keyed value: its curve (checked for NaN), or its static value."""
    channel = ShapeChannel(item.name)
    if fcurve is None or len(fcurve.keyframe_points) == 0:
        return ChannelCurve(channel, FCurveKeys.empty(static_value(key, item)), None)

    def reader() -> FCurveKeys:
        keys = read_keys(fcurve, static_value(key, item))
        if not (
            np.all(np.isfinite(keys.co))
            and np.all(np.isfinite(keys.handle_left))
            and np.all(np.isfinite(keys.handle_right))
        ):
            raise IKDError(f"Keys of shape key '{item.name}' contain NaN or infinite values")
        if np.any(np.abs(keys.co[:, 1]) > 1e6):
            raise IKDError(f"Keys of shape key '{item.name}' have absurd values (above 1e6)")
        return keys

    modifiers = len(fcurve.modifiers) > 0
    if use_blender or modifiers:
        curve = ChannelCurve(channel, None, fcurve, True, modifiers, reader=reader)
        reader()  # refuse bad keys up front, also where Blender evaluates the curve
        return curve
    return ChannelCurve(channel, reader(), fcurve)


def read_values(
    obj: bpy.types.Object, action: bpy.types.Action, items: list, use_blender: bool = False
) -> list[ChannelCurve]:
    key = shape_keys_of(obj)
    collection = fcurve_collection(action, key)
    curves = {(fc.data_path, fc.array_index): fc for fc in collection or []}
    return [
        value_curve(key, item, curves.get((ShapeChannel(item.name).data_path, 0)), use_blender)
        for _, item in items
    ]


def setting_curves(obj: bpy.types.Object, items: list) -> list[list[ChannelCurve]] | None:
    """Keyed frequency and damping per dynamic shape key (None when none is keyed)."""
    anim = obj.animation_data
    curves = keyed_settings.curves_by_path(anim.action if anim is not None else None, obj)
    owners = [
        (
            keyed_settings.shape_setting_channels(index, item.name),
            [float(item.frequency), float(item.damping_ratio)],
        )
        for index, item in items
    ]
    return keyed_settings.setting_curves(curves, owners, use_blender=True)


def sample_inertia(items: list, first: float, last: float) -> SampledTrajectory | None:
    """The inertia bones' world heads and rotations per frame over ``first``..``last``
    (frames, one more each side), as Blender poses them; None when no item has one. The
    scene's frame is put back afterwards."""
    if not any(_uses_inertia(item) for _, item in items):
        return None
    scene = bpy.context.scene
    frames = np.arange(np.floor(first) - 1.0, np.ceil(last) + 2.0)
    heads = np.zeros((len(frames), len(items), 3))
    rotations = np.zeros((len(frames), len(items), 4))
    rotations[..., 0] = 1.0
    with visiting_frames(scene):
        for k, f in enumerate(frames):
            scene.frame_set(int(f))
            for c, (_, item) in enumerate(items):
                if not _uses_inertia(item):
                    continue
                rig = item.inertia_object
                world = rig.matrix_world @ rig.pose.bones[item.inertia_bone].matrix
                heads[k, c] = world.translation
                rotations[k, c] = world.to_quaternion()
    if not (np.all(np.isfinite(heads)) and np.all(np.isfinite(rotations))):
        raise IKDError("The inertia bones' motion has NaN or infinite values")
    return inertia_motion(frames[0], scene_fps(scene), heads, rotations)


@dataclass
class ShapeSetup:
    """Everything a shape key simulation of a mesh needs."""

    items: list
    channels: ScalarChannels
    simulator: ScalarSimulator
    trajectory: ShapeKeyTrajectory


def shape_setup(
    obj: bpy.types.Object,
    action: bpy.types.Action,
    first: float,
    last: float,
    use_blender: bool = False,
) -> ShapeSetup:
    """The dynamic shape keys of ``obj`` ready to simulate frames ``first``..``last``."""
    items = dynamic_items(obj)
    if not items:
        raise IKDError(f"'{obj.name}' has no dynamic shape key")
    channels = scalar_channels(obj, items)
    sim = shape_simulator(obj, channels)
    fps = scene_fps(bpy.context.scene)
    inertia = sample_inertia(items, first - sim.window * fps, last)
    trajectory = ShapeKeyTrajectory(
        read_values(obj, action, items, use_blender), fps, inertia, setting_curves(obj, items)
    )
    return ShapeSetup(items, channels, sim, trajectory)
