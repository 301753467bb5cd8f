"""All or nothing: an operator keeps what it may change before it writes, and anything that
stops it (a refusal, an error, a MemoryError, a KeyboardInterrupt) puts all of it back.

Kept per curve: its keys exactly, their selection, its group, flags and colour (modifiers are
never touched by IKD; the writers remove curves only after their last write, so a rollback
finds every curve it kept still there). Kept per action: IKD's bookkeeping, its name and fake
user; actions made inside are removed. Kept per armature: every bone's pose values and IKD
settings (the static pose the preview keeps included).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import bpy
import numpy as np

from ...ikd_addon.fcurves import FCurveKeys
from ..curves import channels, fcurve_io
from ..reading import static_pose

_CURVE_FLAGS = (
    "lock",
    "mute",
    "hide",
    "select",
    "is_valid",
    "color_mode",
    "auto_smoothing",
    "color",
)
_HELD = "ikd_held."
_KEY_FLAGS = ("select_control_point", "select_left_handle", "select_right_handle")
_ACTION_FIELDS = ("written", "baked", "original", "before_bake", "bake_source")
_POSE_FIELDS = ("location", "rotation_quaternion", "rotation_euler", "rotation_axis_angle", "scale")
_BONE_FIELDS = ("dynamic", "static_kept", "static_rotation", "static_mode")
# The rollback's own writers, bound once: what stopped the operator's writes must not stop
# the rollback's.
_write_keys = fcurve_io.write_keys
_new_fcurve = channels.new_fcurve


@dataclass
class CurveState:
    """One curve as it was."""

    keys: FCurveKeys
    selection: dict[str, np.ndarray]
    flags: dict[str, object]
    group: str | None


def curve_state(fcurve) -> CurveState:
    points = fcurve.keyframe_points
    selection = {}
    for name in _KEY_FLAGS:
        buf = np.empty(len(points), np.int32)
        points.foreach_get(name, buf)
        selection[name] = buf
    flags = {name: _plain(getattr(fcurve, name)) for name in _CURVE_FLAGS}
    return CurveState(
        fcurve_io.read_keys(fcurve), selection, flags, fcurve.group.name if fcurve.group else None
    )


def _plain(value):
    return tuple(value) if hasattr(value, "__len__") and not isinstance(value, str) else value


def put_back(fcurve, state: CurveState) -> None:
    """``fcurve`` made exactly as ``state`` (keys first: writing them leaves the flags)."""
    _write_keys(fcurve, state.keys)
    for name, values in state.selection.items():
        fcurve.keyframe_points.foreach_set(name, values)
    for name, value in state.flags.items():
        if _plain(getattr(fcurve, name)) != value:
            setattr(fcurve, name, value)


class Transaction:
    """What an operator may change, as it was when first kept (the first state wins)."""

    def __init__(self) -> None:
        self._existing = {a.as_pointer() for a in bpy.data.actions}
        self._actions: dict[int, tuple[bpy.types.Action, dict]] = {}
        self._curves: dict[tuple, tuple[bpy.types.Action, bpy.types.ID, CurveState | None]] = {}
        self._owners: dict[tuple[int, int], set[tuple[str, int]] | None] = {}
        self._poses: dict[int, tuple[bpy.types.Object, dict]] = {}
        self._notes: dict[int, dict] = {}  # what the static-pose rule had noted per object
        self._paths: dict[int, tuple[str, int]] = {}  # curve -> its channel, in whole slots
        self._held: list[tuple[bpy.types.Action, bpy.types.ID, str, int]] = []
        self._whole: list[
            tuple[tuple[int, int], bpy.types.Action, bpy.types.ID]
        ] = []  # kept with every curve
        self._discarded: list[bpy.types.Action] = []
        self._renamed: list[tuple[bpy.types.Action, str]] = []

    def discard(self, action: bpy.types.Action) -> None:
        """Remove ``action`` once the operator's writes are done (:meth:`release`)."""
        self._discarded.append(action)

    def rename_on_release(self, action: bpy.types.Action, name: str) -> None:
        """Give ``action`` its name once the discarded actions are gone (a new copy that
        replaces a discarded one takes its name, not ``<name>.001``)."""
        self._renamed.append((action, name))

    def hold(self, action: bpy.types.Action, owner: bpy.types.ID, path: str, index: int) -> None:
        """Take a kept curve out of play (what Blender and IKD read) without removing it:
        :meth:`release` removes it once the operator's writes are done, a rollback puts it
        back where it was."""
        curves = channels.fcurve_collection(action, owner)
        fc = curves.find(path, index=index) if curves is not None else None
        if fc is None:
            return
        fc.data_path = _HELD + path
        self._held.append((action, owner, path, index))

    def held(self, path: str, index: int) -> bool:
        return any(p == path and i == index for _, _, p, i in self._held)

    def release(self) -> None:
        """The held curves and the discarded actions removed (the operator's last step)."""
        for action, owner, path, index in self._held:
            curves = channels.fcurve_collection(action, owner)
            fc = curves.find(_HELD + path, index=index) if curves is not None else None
            if fc is not None:
                curves.remove(fc)
        self._held.clear()
        for action in self._discarded:
            bpy.data.actions.remove(action)
        self._discarded.clear()
        for action, name in self._renamed:
            action.name = name
        self._renamed.clear()

    def keep_action(self, action: bpy.types.Action | None) -> None:
        if action is None or action.as_pointer() in self._actions:
            return
        fields = {name: getattr(action.ikd, name) for name in _ACTION_FIELDS}
        fields["name"] = action.name
        fields["use_fake_user"] = action.use_fake_user
        # Before slots (Blender 4.2, 4.3) a new curve's group stays when the curve goes.
        legacy = getattr(action, "groups", None) if not hasattr(action, "slots") else None
        fields["groups"] = {g.name for g in legacy} if legacy is not None else None
        self._actions[action.as_pointer()] = (action, fields)

    def keep_curves(
        self,
        action: bpy.types.Action | None,
        owner: bpy.types.ID,
        wanted: list[tuple[str, int]] | None = None,
    ) -> None:
        """The curves of ``owner``'s slot in ``action``: all of them, or the channels in
        ``wanted`` (a channel without a curve is removed again on rollback)."""
        if action is None:
            return
        self.keep_action(action)
        key = (action.as_pointer(), owner.as_pointer())
        if key in self._owners and self._owners[key] is None:
            return
        curves = channels.fcurve_collection(action, owner)
        if wanted is None:
            wanted = [(fc.data_path, fc.array_index) for fc in curves or []]
            self._owners[key] = None
            self._whole.append((key, action, owner))
            # A curve moved to another path (a bone renamed) is moved back, not made anew:
            # its place among the curves is part of what is put back.
            self._paths.update(
                {fc.as_pointer(): (fc.data_path, fc.array_index) for fc in curves or []}
            )
        else:
            self._owners.setdefault(key, set()).update(wanted)
        for path, index in wanted:
            where = (*key, path, index)
            if where in self._curves:
                continue
            fc = curves.find(path, index=index) if curves is not None else None
            self._curves[where] = (action, owner, curve_state(fc) if fc is not None else None)

    def keep_pose(self, obj: bpy.types.Object) -> None:
        if obj.as_pointer() in self._poses or obj.pose is None:
            return
        bones = {
            pb.name: (
                pb.rotation_mode,
                {name: tuple(getattr(pb, name)) for name in _POSE_FIELDS},
                {name: _plain(getattr(pb.ikd, name)) for name in _BONE_FIELDS},
            )
            for pb in obj.pose.bones
        }
        self._poses[obj.as_pointer()] = (obj, bones)
        self._notes[obj.as_pointer()] = static_pose.notes(obj.name)

    def rollback(self) -> None:
        """Everything kept put back; actions made since removed."""
        kept = {k: v for k, v in self._actions.items() if k in self._existing}
        for action, fields in kept.values():
            for name in _ACTION_FIELDS:
                if getattr(action.ikd, name) != fields[name]:
                    setattr(action.ikd, name, fields[name])
            if action.use_fake_user != fields["use_fake_user"]:
                action.use_fake_user = fields["use_fake_user"]
        made = [a for a in bpy.data.actions if a.as_pointer() not in self._existing]
        for action in made:
            bpy.data.actions.remove(action)
        for action, fields in kept.values():
            if action.name != fields["name"]:
                action.name = fields["name"]
        for action, owner, path, index in reversed(self._held):
            curves = channels.fcurve_collection(action, owner)
            fc = curves.find(_HELD + path, index=index) if curves is not None else None
            if fc is None:
                continue
            made = curves.find(path, index=index)
            if made is not None:  # written anew while this one was held
                curves.remove(made)
            fc.data_path = path
        self._held.clear()
        self._discarded.clear()
        self._renamed.clear()
        for key, action, owner in self._whole:  # curves made since in a slot kept whole
            if key[0] not in self._existing:
                continue
            curves = channels.fcurve_collection(action, owner)
            for fc in list(curves or []):
                path, index = self._paths.get(fc.as_pointer(), (fc.data_path, fc.array_index))
                if (fc.data_path, fc.array_index) != (path, index):
                    fc.data_path, fc.array_index = path, index
            for fc in list(curves or []):
                if (*key, fc.data_path, fc.array_index) not in self._curves:
                    curves.remove(fc)
        for (pointer, _, path, index), (action, owner, state) in self._curves.items():
            if pointer not in self._existing:
                continue
            curves = channels.fcurve_collection(action, owner, create=state is not None)
            fc = curves.find(path, index=index) if curves is not None else None
            if state is None:
                if fc is not None:
                    curves.remove(fc)
                continue
            if fc is None:  # a writer removed it before its last write: made again
                fc = _new_fcurve(curves, path, index, state.group or "")
            put_back(fc, state)
        for pointer, (obj, bones) in self._poses.items():
            static_pose.restore_notes(obj.name, self._notes.get(pointer, {}))
            for pb in obj.pose.bones:
                if pb.name not in bones:
                    continue
                mode, pose, settings = bones[pb.name]
                if pb.rotation_mode != mode:
                    pb.rotation_mode = mode
                for name, value in pose.items():
                    if tuple(getattr(pb, name)) != value:
                        setattr(pb, name, value)
                for name, value in settings.items():
                    if _plain(getattr(pb.ikd, name)) != value:
                        setattr(pb.ikd, name, value)
        for action, fields in kept.values():
            if fields.get("groups") is not None:
                for group in [g for g in action.groups if g.name not in fields["groups"]]:
                    if not len(group.channels):
                        action.groups.remove(group)
            action.update_tag()


@contextmanager
def atomic(transaction: Transaction | None = None) -> Iterator[Transaction]:
    """A transaction rolled back on anything that stops the block (re-raised), released when
    the block ends well. Inside an outer transaction (``transaction`` given), the outer one
    does both."""
    if transaction is not None:
        yield transaction
        return
    transaction = Transaction()
    try:
        yield transaction
    except BaseException:
        transaction.rollback()
        raise
    transaction.release()
