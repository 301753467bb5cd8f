"""A stateful random test of the animator's data (hypothesis' RuleBasedStateMachine).

The arm of ``scripts.rig_cases`` with an unkeyed dynamic tail: solves, key edits, bone renames,
width changes, Clear, bake, preview on and off, frame jumps, and save and reload, in any
order. After every step:

- Clear would give back exactly the keys the animator made, edits included (checked on a copy
  of the action and of its kept original, so the run goes on undisturbed);
- with the preview on, it shows what a bake writes at the current frame;
- no pose value of an unkeyed bone has changed (the tail's static pose, every location and
  scale).

Shared by the test suite (a fixed seed, 200 steps) and the benchmark (a longer run).
"""

from __future__ import annotations

import contextlib
import os
import tempfile

import bpy
import numpy as np
from file_state import _keys, slot_keys
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule

from scripts import rig_cases
from scripts.scenes import assign_action

KEYED = ("UpperArm", "Forearm", "Hand")


def armature_keys(obj: bpy.types.Object, action: bpy.types.Action | None = None) -> dict:
    """The keys of ``obj``'s slot in ``action`` (its own action by default), by channel."""
    return slot_keys(action or obj.animation_data.action, obj)


class KeySafety(RuleBasedStateMachine):
    """One armature, its animator's keys, and everything IKD may do to them."""

    checked = 0  # states checked over all runs (one after set-up, one after every step)

    def __init__(self) -> None:
        super().__init__()
        obj, _ = rig_cases.case_scene("plain", tail=True)
        self.name = obj.name
        self.names = {b: b for b in KEYED}  # original name -> current name
        self.animator = armature_keys(obj)
        self.static = self._unkeyed_values(obj)
        self.folder = tempfile.mkdtemp(prefix="ikd-key-safety-")
        self.saves = 0

    @property
    def obj(self) -> bpy.types.Object:
        return bpy.data.objects[self.name]

    def _unkeyed_values(self, obj: bpy.types.Object) -> dict:
        out = {}
        for pb in obj.pose.bones:
            rotation = None
            if pb.name in rig_cases.TAIL:
                settings = pb.ikd
                rotation = (
                    tuple(settings.static_rotation)
                    if settings.static_kept
                    else tuple(pb.rotation_quaternion)
                )
            out[self._original_name(pb.name)] = (tuple(pb.location), tuple(pb.scale), rotation)
        return out

    def _original_name(self, name: str) -> str:
        return next((k for k, v in self.names.items() if v == name), name)

    def _run(self, op) -> None:
        bpy.context.view_layer.objects.active = self.obj
        # A refusal is allowed; the invariants say whether it changed anything.
        with contextlib.suppress(RuntimeError):
            op()

    # -- rules ---------------------------------------------------------------------------

    @rule()
    def solve(self) -> None:
        self._run(bpy.ops.ikd.solve)

    @rule()
    def clear(self) -> None:
        self._run(bpy.ops.ikd.clear)
        assert armature_keys(self.obj) == self.animator

    @rule()
    def bake(self) -> None:
        self._run(bpy.ops.ikd.bake)

    @rule(width=st.floats(2.0, 12.0))
    def change_width(self, width: float) -> None:
        self.obj.ikd.constraints[0].width = width

    @rule(
        bone=st.sampled_from(KEYED),
        channel=st.integers(0, 3),
        key=st.integers(0, 5),
        delta=st.floats(-0.2, 0.2).filter(lambda d: abs(d) > 1e-3),
    )
    def edit_key(self, bone: str, channel: int, key: int, delta: float) -> None:
        from ikd.operators.curves import channels

        obj = self.obj
        path = channels.bone_path(self.names[bone], "rotation_quaternion")
        fc = channels.find_fcurve(obj.animation_data.action, obj, path, channel)
        point = fc.keyframe_points[min(key, len(fc.keyframe_points) - 1)]
        for attr in ("co", "handle_left", "handle_right"):
            getattr(point, attr)[1] += delta
        self.animator[(path, channel)] = _keys(fc)

    @rule(bone=st.sampled_from(KEYED))
    def rename(self, bone: str) -> None:
        obj = self.obj
        old = self.names[bone]
        new = bone + ".r" if old == bone else bone
        obj.data.bones[old].name = new
        self.names[bone] = new
        for item in obj.ikd.constraints:
            if item.bone == old:
                item.bone = new
        self.animator = {
            (p.replace(f'["{old}"]', f'["{new}"]'), i): v for (p, i), v in self.animator.items()
        }

    @rule()
    def toggle_preview(self) -> None:
        self.obj.ikd.live_preview = not self.obj.ikd.live_preview

    @rule(frame=st.integers(-2, 40))
    def jump(self, frame: int) -> None:
        bpy.context.scene.frame_set(frame)

    @rule()
    def save_and_reload(self) -> None:
        self.saves += 1
        path = os.path.join(self.folder, f"shot{self.saves}.blend")
        bpy.ops.wm.save_as_mainfile(filepath=path)
        bpy.ops.wm.open_mainfile(filepath=path)
        bpy.context.scene.frame_set(bpy.context.scene.frame_current)

    # -- invariants ----------------------------------------------------------------------

    @invariant()
    def clear_gives_back_the_animators_keys(self) -> None:
        obj = self.obj
        action = obj.animation_data.action
        items = [(i.status, i.error, i.iterations, i.message) for i in obj.ikd.constraints]
        trial = action.copy()
        if action.ikd.original is not None:
            trial.ikd.original = action.ikd.original.copy()
        try:
            assign_action(obj, trial)
            bpy.context.view_layer.objects.active = obj
            bpy.ops.ikd.clear()
            assert armature_keys(obj, trial) == self.animator
        finally:
            assign_action(obj, action)
            if trial.ikd.original is not None:
                bpy.data.actions.remove(trial.ikd.original)
            bpy.data.actions.remove(trial)
            for item, fields in zip(obj.ikd.constraints, items, strict=True):
                item.status, item.error, item.iterations, item.message = fields
            bpy.context.scene.frame_set(bpy.context.scene.frame_current)

    @invariant()
    def the_preview_shows_the_bake(self) -> None:
        obj = self.obj
        if not obj.ikd.live_preview:
            return
        from ikd.operators.reading.kd_pose import kd_frames

        scene = bpy.context.scene
        frame = scene.frame_current
        baked = kd_frames(obj, np.array([float(frame)]))
        for bone, values in zip(baked.bones, baked.values, strict=True):
            shown = np.array(obj.pose.bones[bone].rotation_quaternion)
            assert np.max(np.abs(shown - values[0])) < 1e-6, (bone, frame)

    @invariant()
    def unkeyed_pose_values_stay(self) -> None:
        assert self._unkeyed_values(self.obj) == self.static
        KeySafety.checked += 1
