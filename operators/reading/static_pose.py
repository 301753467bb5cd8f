"""The static pose of a dynamic bone's unkeyed rotation channels comes only from the animator.

Blender leaves a channel no action plays at the last value written into it: the live
preview's pose, or what a bake played (assigned, scrubbed, rendered) before the armature went
back to its source action. Read as the static pose, that value would become the input of the
next simulation. So the rule is:

- IKD keeps the static rotation of a dynamic bone (``PoseBone.ikd.static_rotation``,
  ``static_kept``) from the first time IKD or a bake it made could write the bone: when IKD
  reads its KD pose (a bake, the preview) or while an IKD bake plays on the armature. The
  record stays with the bone (and the file) from then on.
- What IKD shows and what an action plays are noted per channel (:func:`note_shown`). An
  unkeyed channel that holds the last noted value is a leftover: the kept value is put back.
- Any other value of an unkeyed channel was set by the animator: it becomes the kept value.
- The kept value is in the rotation mode it was kept in (``static_mode``). A change of the
  bone's rotation mode is no pose edit: the kept rotation is converted to the new mode, and
  what Blender converted into the channels (the pose shown then) is a leftover.

Readers of static values (``channels.current_value``) take the kept value.
"""

from __future__ import annotations

import bpy
import numpy as np

from ...ikd_addon.numerics.rotation_modes import (
    channel_count,
    channels_to_quaternion,
    data_path,
    quaternion_to_channels,
)
from ..curves import channels

# (object, bone) -> the rotation IKD last wrote or an action last played into the bone.
_shown: dict[tuple[str, str], tuple[float, ...]] = {}
# object -> (what the animated channels depend on, the (bone, prop, index) channels animated)
_animated: dict[str, tuple[tuple, frozenset]] = {}


def note_shown(obj: bpy.types.Object, pb: bpy.types.PoseBone, value: tuple[float, ...]) -> None:
    """``value`` is in ``pb``'s rotation channels because IKD or an action put it there."""
    _shown[(obj.name, pb.name)] = value


def note_shown_rows(obj_name: str, bones: list[str], rows) -> None:
    """:func:`note_shown` for many bones at once: ``rows[k]`` is in ``bones[k]``'s channels."""
    for bone, row in zip(bones, rows.tolist(), strict=True):
        _shown[(obj_name, bone)] = tuple(row)


def notes(obj_name: str) -> dict[str, tuple[float, ...]]:
    """What is noted for the bones of one object (kept by a transaction with its pose)."""
    return {bone: value for (name, bone), value in _shown.items() if name == obj_name}


def restore_notes(obj_name: str, kept: dict[str, tuple[float, ...]]) -> None:
    """The notes of one object as :func:`notes` gave them (a rolled-back pose is what was
    shown before, not the animator's edit)."""
    for key in [k for k in _shown if k[0] == obj_name]:
        del _shown[key]
    _shown.update({(obj_name, bone): value for bone, value in kept.items()})


def shown(obj: bpy.types.Object, pb: bpy.types.PoseBone) -> tuple[float, ...] | None:
    """The value IKD or an action last put into the bone (kept in the file by :func:`persist`)."""
    value = _shown.get((obj.name, pb.name))
    if value is None and pb.ikd.shown_kept:
        value = tuple(pb.ikd.shown_rotation)
    return value


def forget() -> None:
    """Undo, redo or a load replaced the data: what was noted is read back from the file."""
    _shown.clear()
    _animated.clear()


def persist() -> None:
    """Before a save: what was noted goes into the file with the kept values."""
    for (obj_name, bone), value in _shown.items():
        obj = bpy.data.objects.get(obj_name)
        pb = obj.pose.bones.get(bone) if obj is not None and obj.pose is not None else None
        if pb is None or len(value) > 4:
            continue
        pb.ikd.shown_rotation = (*value, 0.0)[:4] if len(value) == 3 else value
        pb.ikd.shown_kept = True


def _four(values) -> tuple[float, ...]:
    values = tuple(float(v) for v in values)
    return (*values, 0.0)[:4] if len(values) == 3 else values


def _follow_mode(obj: bpy.types.Object, pb: bpy.types.PoseBone) -> bool:
    """The kept rotation of ``pb`` in the bone's rotation mode; True if the mode changed."""
    settings = pb.ikd
    mode = pb.rotation_mode
    if not settings.static_kept or settings.static_mode == mode:
        return False
    old, settings.static_mode = settings.static_mode, mode
    if not old:  # kept before the mode was recorded: taken as in the bone's mode
        return False
    kept = np.array(settings.static_rotation[: channel_count(old)], float)
    current = tuple(getattr(pb, data_path(mode)))
    converted = quaternion_to_channels(mode, channels_to_quaternion(old, kept), current)
    settings.static_rotation = _four(converted)
    _shown[(obj.name, pb.name)] = current  # the old mode's note: what Blender converted now
    return True


def _playing_actions(obj: bpy.types.Object) -> list[bpy.types.Action]:
    anim = obj.animation_data
    if anim is None:
        return []
    out = [anim.action] if anim.action is not None else []
    for track in anim.nla_tracks:
        if not track.mute:
            out += [s.action for s in track.strips if s.action is not None and not s.mute]
    return out


def animated_channels(obj: bpy.types.Object) -> frozenset:
    """The (bone, prop, index) rotation channels an action, an NLA strip or a driver sets."""
    anim = obj.animation_data
    actions = _playing_actions(obj)
    curves = [channels.fcurve_collection(a, obj) for a in actions]
    drivers = anim.drivers if anim is not None else ()
    stamp = (
        tuple(a.name for a in actions),
        tuple(len(c) if c is not None else -1 for c in curves),
        len(drivers),
    )
    cached = _animated.get(obj.name)
    if cached is not None and cached[0] == stamp:
        return cached[1]
    out = set()
    for collection in [*(c for c in curves if c is not None), drivers]:
        for fc in collection:
            path = fc.data_path
            if not path.startswith('pose.bones["') or ".rotation_" not in path:
                continue
            bone, _, prop = path[len('pose.bones["') :].rpartition('"].')
            out.add((bone.replace('\\"', '"').replace("\\\\", "\\"), prop, fc.array_index))
    result = frozenset(out)
    _animated[obj.name] = (stamp, result)
    return result


def bake_plays(obj: bpy.types.Object) -> bool:
    """An action IKD baked plays on ``obj`` (the armature's own or an NLA strip)."""
    return any(a.ikd.bake_source is not None for a in _playing_actions(obj))


def settle(obj: bpy.types.Object, keep: bool, restore: bool = True) -> bool:
    """Apply the rule to every dynamic bone of ``obj``: note what actions play, take the
    animator's edits as kept values and (``restore``) put kept values back over leftovers.
    ``keep``: start a record for bones without one. True if a kept value changed (an
    animator's edit: what depends on it is stale)."""
    if obj.pose is None:
        return False
    animated = None
    changed = False
    for pb in obj.pose.bones:
        settings = pb.ikd
        if not settings.dynamic:
            continue
        if animated is None:
            animated = animated_channels(obj)
        prop = data_path(pb.rotation_mode)
        current = tuple(getattr(pb, prop))
        free = [i for i in range(len(current)) if (pb.name, prop, i) not in animated]
        if len(free) < len(current):
            note_shown(obj, pb, current)
        if not free:
            continue
        if not settings.static_kept:
            if keep:
                settings.static_rotation = _four(current)
                settings.static_mode = pb.rotation_mode
                settings.static_kept = True
            continue
        changed |= _follow_mode(obj, pb)
        kept = list(settings.static_rotation)[: len(current)]
        last = shown(obj, pb)
        value = list(current)
        edit = False
        for i in free:
            if current[i] == kept[i]:
                continue
            if last is not None and len(last) == len(current) and current[i] == last[i]:
                value[i] = kept[i]  # what IKD or a bake left: the animator's value again
            else:
                kept[i] = current[i]  # the animator's edit
                edit = True
        if edit:
            settings.static_rotation = _four(kept)
            changed = True
        if restore and tuple(value) != current:
            # A whole-tuple assignment keeps the rotation mode on every version (see bones).
            setattr(pb, prop, tuple(value))
            note_shown(obj, pb, tuple(getattr(pb, prop)))
    return changed


def put_back(obj: bpy.types.Object) -> None:
    """Every unkeyed channel of a dynamic bone of ``obj`` holds its kept value again."""
    if obj.pose is None:
        return
    animated = None
    for pb in obj.pose.bones:
        settings = pb.ikd
        if not settings.static_kept:
            continue
        if animated is None:
            animated = animated_channels(obj)
        prop = data_path(pb.rotation_mode)
        current = tuple(getattr(pb, prop))
        if not settings.dynamic:  # no longer IKD's: only a value IKD left goes back
            if current == shown(obj, pb):
                setattr(pb, prop, tuple(settings.static_rotation)[: len(current)])
            settings.static_kept = settings.shown_kept = False
            _shown.pop((obj.name, pb.name), None)
            continue
        _follow_mode(obj, pb)
        kept = tuple(settings.static_rotation)[: len(current)]
        value = tuple(
            current[i] if (pb.name, prop, i) in animated else kept[i] for i in range(len(current))
        )
        if value != current:
            setattr(pb, prop, value)  # a whole tuple: keeps the rotation mode (see bones)
            note_shown(obj, pb, tuple(getattr(pb, prop)))


def could_write(obj: bpy.types.Object) -> bool:
    """IKD or a bake it made could have written the bones of ``obj``."""
    return obj.type == "ARMATURE" and (obj.ikd.live_preview or bake_plays(obj))
