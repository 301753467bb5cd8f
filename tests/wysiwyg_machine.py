"""A stateful random test of what you see (hypothesis' RuleBasedStateMachine).

The arm of ``scripts.rig_cases`` (keyed upper arm, dynamic forearm and hand) with an unkeyed
dynamic tail and boxes parented to the tail bones, and what an animator does with the live
preview around: keys moved in value and time (their neighbours' automatic handles follow),
inserted and deleted; whole frames and subframes visited in any order; bakes into a new
action (assigned or not) and in place, switched back and cleared; rotation-mode changes of
the tail; a small Workbench render; save and reload; the preview on and off. Checked after
every step:

- WYSIWYG: with the preview on, every shown pose of every dynamic bone equals a fresh
  one-frame evaluation of the current data (``kd_frames`` at the current frame, subframe
  included), compared as rotations (the quaternion sign free);
- the animator's keys are the ones the animator made (edits included), and the static poses
  of the unkeyed tail are the animator's rotations.

``Wysiwyg.runs`` counts each kind's runs over all examples, for the test to assert and the
benchmark to print.
"""

from __future__ import annotations

import os
import tempfile
from collections import Counter
from collections.abc import Callable

import bpy
import numpy as np
from file_state import slot_keys
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule
from test_blender_wysiwyg import add_camera

from scripts import rig_cases
from scripts.scenes import assign_action

KEYED = ("UpperArm", "Forearm", "Hand")
MODES = ("QUATERNION", "XYZ", "ZXY", "YXZ")
TOLERANCE = 1e-5  # radians between the shown and the evaluated pose of a bone

STEPS: list[tuple[str, Callable, dict, Callable | None]] = []


def step(when: Callable | None = None, **strategies):
    """A kind of step; ``when``: the states it may run in."""

    def register(fn: Callable) -> Callable:
        STEPS.append((fn.__name__, fn, strategies, when))
        return fn

    return register


def rotation_of(pb: bpy.types.PoseBone, values=None) -> np.ndarray:
    """The unit quaternion of ``values`` in ``pb``'s rotation mode (its channels by default)."""
    from ikd.ikd_addon.numerics import rotation_modes as rm

    if values is None:
        values = getattr(pb, rm.data_path(pb.rotation_mode))
    return rm.channels_to_quaternion(pb.rotation_mode, np.asarray(tuple(values), float))


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    return float(2.0 * np.arccos(np.clip(abs(float(np.dot(a, b))), 0.0, 1.0)))


class Wysiwyg(RuleBasedStateMachine):
    """One previewed armature and what an animator does around it."""

    checked = 0  # poses compared over all runs
    runs: Counter = Counter()

    def __init__(self) -> None:
        super().__init__()
        obj = rig_cases.arm_scene(tail=True)
        add_camera(bpy.context.scene)
        bpy.context.scene.render.resolution_x, bpy.context.scene.render.resolution_y = 32, 24
        bpy.context.view_layer.objects.active = obj
        self.name = obj.name
        action = obj.animation_data.action
        action.use_fake_user = True  # kept by a save while a bake plays
        self.source = action.name
        self.animator = slot_keys(action, obj)
        self.static = {b: rotation_of(obj.pose.bones[b]) for b in rig_cases.TAIL}
        self.folder = tempfile.mkdtemp(prefix="ikd-wysiwyg-")
        self.turn = 0
        self.saves = 0
        obj.ikd.live_preview = True

    @property
    def obj(self) -> bpy.types.Object:
        return bpy.data.objects[self.name]

    def _in_place(self) -> bool:
        return bpy.data.actions[self.source].ikd.baked

    def _plays_source(self) -> bool:
        return self.obj.animation_data.action.name == self.source

    def _editable(self) -> bool:
        return self._plays_source() and not self._in_place()

    def _curve(self, bone: str, channel: int):
        from ikd.operators.curves import channels

        obj = self.obj
        path = channels.bone_path(bone, "rotation_quaternion")
        return channels.find_fcurve(obj.animation_data.action, obj, path, channel)

    def _edited(self) -> None:
        """An animator's edit: its keys (neighbouring handles included) are the animator's."""
        bpy.context.view_layer.update()
        self.animator = slot_keys(bpy.data.actions[self.source], self.obj)

    # -- the animator's keys -----------------------------------------------------------

    @step(
        when=_editable,
        bone=st.sampled_from(KEYED),
        channel=st.integers(0, 3),
        key=st.integers(0, 5),
        delta=st.floats(-0.3, 0.3).filter(lambda d: abs(d) > 1e-3),
    )
    def move_key(self, bone: str, channel: int, key: int, delta: float) -> None:
        fc = self._curve(bone, channel)
        point = fc.keyframe_points[min(key, len(fc.keyframe_points) - 1)]
        point.co[1] += delta
        fc.update()  # automatic handles of the key and its neighbours follow
        self._edited()

    @step(
        when=_editable,
        bone=st.sampled_from(KEYED),
        channel=st.integers(0, 3),
        key=st.integers(1, 4),
        shift=st.floats(-0.45, 0.45),
    )
    def move_key_in_time(self, bone: str, channel: int, key: int, shift: float) -> None:
        fc = self._curve(bone, channel)
        points = fc.keyframe_points
        k = min(key, len(points) - 2)
        before, after = points[k - 1].co[0], points[k + 1].co[0]
        point = points[k]
        # between its neighbours, so the order of the keys stays
        target = point.co[0] + shift * (after - before) / 2.0
        target = min(max(target, before + 0.25), after - 0.25)
        offset = target - point.co[0]
        point.co[0] += offset
        point.handle_left[0] += offset
        point.handle_right[0] += offset
        fc.update()
        self._edited()

    @step(
        when=_editable,
        bone=st.sampled_from(KEYED),
        channel=st.integers(0, 3),
        frame=st.floats(0.5, 35.5),
        lift=st.floats(-0.2, 0.2),
    )
    def insert_key(self, bone: str, channel: int, frame: float, lift: float) -> None:
        fc = self._curve(bone, channel)
        fc.keyframe_points.insert(frame, fc.evaluate(frame) + lift)
        self._edited()

    @step(
        when=_editable,
        bone=st.sampled_from(KEYED),
        channel=st.integers(0, 3),
        key=st.integers(1, 6),
    )
    def delete_key(self, bone: str, channel: int, key: int) -> None:
        fc = self._curve(bone, channel)
        if len(fc.keyframe_points) > 3:
            fc.keyframe_points.remove(fc.keyframe_points[min(key, len(fc.keyframe_points) - 2)])
            fc.update()
        self._edited()

    # -- visits --------------------------------------------------------------------------

    @step(frame=st.integers(-3, 40))
    def visit_frame(self, frame: int) -> None:
        bpy.context.scene.frame_set(frame)

    @step(frame=st.integers(-1, 37), subframe=st.floats(0.05, 0.95))
    def visit_subframe(self, frame: int, subframe: float) -> None:
        bpy.context.scene.frame_set(frame, subframe=subframe)

    # -- bakes ---------------------------------------------------------------------------

    @step(when=_editable)
    def bake_new(self) -> None:
        self._bake_new(assign=False)

    @step(when=_editable)
    def bake_assigned(self) -> None:
        self._bake_new(assign=True)

    def _bake_new(self, assign: bool) -> None:
        bpy.context.view_layer.objects.active = self.obj
        assert bpy.ops.ikd.bake(target="NEW", assign=assign) == {"FINISHED"}

    @step(when=_editable, bones=st.sets(st.sampled_from(("Forearm", "Hand", *rig_cases.TAIL))))
    def bake_in_place(self, bones: set) -> None:
        obj = self.obj
        kwargs = {"target": "IN_PLACE"}
        if bones:
            for pb in obj.pose.bones:
                if hasattr(pb, "select"):
                    pb.select = pb.name in bones
                else:
                    pb.bone.select = pb.name in bones
            kwargs["bones"] = "SELECTED"
        bpy.context.view_layer.objects.active = obj
        bpy.ops.ikd.bake(**kwargs)

    @step(when=lambda self: not self._plays_source())
    def switch_back(self) -> None:
        assign_action(self.obj, bpy.data.actions[self.source])
        bpy.context.view_layer.update()

    @step(when=lambda self: self._plays_source() and self._in_place())
    def clear(self) -> None:
        bpy.context.view_layer.objects.active = self.obj
        assert bpy.ops.ikd.clear() == {"FINISHED"}

    # -- the rig, the file, the preview ----------------------------------------------------

    @step(bone=st.sampled_from(rig_cases.TAIL), mode=st.sampled_from(MODES))
    def rotation_mode(self, bone: str, mode: str) -> None:
        # The animator's static rotation in the new mode: what the bone shows is not it
        # while the preview is on.
        pb = self.obj.pose.bones[bone]
        pb.rotation_mode = mode
        q = self.static[bone]
        from mathutils import Quaternion

        rotation = Quaternion(tuple(q))
        if mode == "QUATERNION":
            pb.rotation_quaternion = rotation
        else:
            pb.rotation_euler = rotation.to_euler(mode)
        bpy.context.view_layer.update()

    @step(frame=st.integers(0, 36))
    def render(self, frame: int) -> None:
        scene = bpy.context.scene
        scene.frame_set(frame)
        bpy.ops.render.render(write_still=False)

    @step()
    def save_and_reload(self) -> None:
        self.saves += 1
        path = os.path.join(self.folder, f"shot{self.saves}.blend")
        bpy.ops.wm.save_as_mainfile(filepath=path)
        bpy.ops.wm.open_mainfile(filepath=path)
        scene = bpy.context.scene
        scene.frame_set(scene.frame_current, subframe=scene.frame_subframe)

    @step()
    def toggle_preview(self) -> None:
        self.obj.ikd.live_preview = not self.obj.ikd.live_preview

    @rule(data=st.data())
    def one_step(self, data) -> None:
        # Every kind in turn, the drawn offset skipping ahead: each kind runs about as often
        # as any other, in orders that differ from example to example.
        offset = data.draw(st.integers(0, len(STEPS) - 1), label="skip")
        self.turn += 1
        for k in range(len(STEPS)):  # the next kind this state allows
            name, fn, strategies, when = STEPS[(self.turn + offset + k) % len(STEPS)]
            if when is None or when(self):
                break
        Wysiwyg.runs[name] += 1
        fn(self, **{key: data.draw(strategy, label=key) for key, strategy in strategies.items()})

    # -- invariants ----------------------------------------------------------------------

    @invariant()
    def the_shown_pose_is_the_kd_pose(self) -> None:
        from ikd.operators.preview import bones
        from ikd.operators.reading.kd_pose import kd_frames

        obj = self.obj
        if not obj.ikd.live_preview or not self._plays_source():
            return  # (an in-place bake: the bones it baked play their keys, the rest shows)
        scene = bpy.context.scene
        assert obj.name not in bones.PREVIEW.errors, bones.PREVIEW.errors[obj.name]
        frame = scene.frame_current_final
        shown = {b: rotation_of(obj.pose.bones[b]) for b in ("Forearm", "Hand", *rig_cases.TAIL)}
        fresh = kd_frames(obj, np.array([frame]), continuous=False)
        for bone, values in zip(fresh.bones, fresh.values, strict=True):
            want = rotation_of(obj.pose.bones[bone], values[0])
            off = angle_between(shown[bone], want)
            assert off < TOLERANCE, (bone, frame, off)
            Wysiwyg.checked += 1

    @invariant()
    def the_animators_data_stays(self) -> None:
        from ikd.ikd_addon.numerics import rotation_modes as rm

        obj = self.obj
        if self._in_place():
            return  # the baked bones play their keys; Clear gives the animator's data back
        assert slot_keys(bpy.data.actions[self.source], obj) == self.animator
        for bone in rig_cases.TAIL:
            pb = obj.pose.bones[bone]
            if pb.ikd.static_kept:
                mode = pb.ikd.static_mode or pb.rotation_mode
                kept = tuple(pb.ikd.static_rotation)[: 4 if mode == "QUATERNION" else 3]
                static = rm.channels_to_quaternion(mode, np.array(kept, float))
            else:
                static = rotation_of(pb)
            assert angle_between(static, self.static[bone]) < TOLERANCE, bone
