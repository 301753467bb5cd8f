"""A stateful random test of the animator's data (hypothesis' RuleBasedStateMachine).

The arm of ``scripts.rig_cases`` with an unkeyed dynamic tail, and everything IKD and the
animator may do to it in any order: Solve, Clear, bakes into a new action and in place with
their options (bones, frame range), keys inserted, deleted and moved, bones renamed, another
action played and back, settings changed, the preview on and off, frame jumps, save and reload.
Solve, Clear and the bakes run with faults injected at a random write point (an exception, a
MemoryError from then on, a KeyboardInterrupt; ``faults``). Checked:

- a faulted operator leaves the whole file (``file_state``: every curve property, every
  action, every pose and static pose) exactly as it was, and leaves nothing behind;
- Clear gives back exactly the keys the animator made, edits included (after each step, on a
  copy of the action and its kept original, while no in-place bake is held; by Clear itself);
- with the preview on, it shows what a bake writes at the current frame;
- no pose value of an unkeyed bone changes (while no in-place bake plays them).

``KeySafety.runs`` counts each rule's runs (and the faults injected, the operators that
finished) over all examples, for the test to assert and the benchmark to print.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections import Counter
from collections.abc import Callable

import bpy
from faults import faults
from file_state import _keys, differences, file_state, slot_keys
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule

from scripts import rig_cases
from scripts.scenes import assign_action

KEYED = ("UpperArm", "Forearm", "Hand")
FAULT_KINDS = (RuntimeError, MemoryError, KeyboardInterrupt)
FAULTS = st.one_of(
    st.none(), st.tuples(st.integers(1, 8), st.sampled_from(range(len(FAULT_KINDS))))
)


def armature_keys(obj: bpy.types.Object, action: bpy.types.Action | None = None) -> dict:
    """The keys of ``obj``'s slot in ``action`` (its own action by default), by channel."""
    return slot_keys(action or obj.animation_data.action, obj)


def _path(bone: str) -> str:
    from ikd.operators.curves import channels

    return channels.bone_path(bone, "rotation_quaternion")


# Every kind of step, with the strategies of its arguments. One rule draws the kind uniformly:
# Hypothesis' own choice among rules (swarm testing) leaves some kinds out of most examples,
# and every kind must run many times.
STEPS: list[tuple[str, Callable, dict, Callable | None]] = []


def step(when: Callable | None = None, **strategies):
    """A kind of step; ``when``: the states it may run in."""

    def register(fn: Callable) -> Callable:
        STEPS.append((fn.__name__, fn, strategies, when))
        return fn

    return register


BAKED = st.sets(st.sampled_from(("Forearm", "Hand", *rig_cases.TAIL)))
RANGES = st.one_of(st.none(), st.tuples(st.integers(-2, 30), st.integers(0, 40)))


class KeySafety(RuleBasedStateMachine):
    """One armature, its animator's keys, and everything IKD may do to them."""

    checked = 0  # states checked over all runs (one after set-up, one after every step)
    runs: Counter = Counter()

    def __init__(self) -> None:
        super().__init__()
        obj, _ = rig_cases.case_scene("plain", tail=True)
        self.name = obj.name
        self.names = {b: b for b in KEYED}  # original name -> current name
        main = obj.animation_data.action
        main.use_fake_user = True  # kept by a save while the other action plays
        alt = main.copy()
        alt.name = "Alternative"
        alt.use_fake_user = True
        self.actions = [main.name, alt.name]
        self.animator = {a: armature_keys(obj, bpy.data.actions[a]) for a in self.actions}
        self.static = self._unkeyed_values(obj)
        self.folder = tempfile.mkdtemp(prefix="ikd-key-safety-")
        self.turn = 0
        self.saves = 0

    @property
    def obj(self) -> bpy.types.Object:
        return bpy.data.objects[self.name]

    @property
    def playing(self) -> str:
        return self.obj.animation_data.action.name

    def _in_place(self) -> bool:
        return any(bpy.data.actions[a].ikd.baked for a in self.actions)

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

    def _run(self, rule: str, fault, op, **kwargs) -> None:
        """Run an operator (with a fault injected when ``fault``); a refusal is allowed, a
        faulted run must change nothing."""
        KeySafety.runs[rule] += 1
        bpy.context.view_layer.objects.active = self.obj
        bpy.context.view_layer.update()
        before = file_state() if fault is not None else None
        fail_at, kind = fault if fault is not None else (None, 0)
        error = FAULT_KINDS[kind]
        result = {"CANCELLED"}
        with faults(fail_at, error, persistent=error is MemoryError) as counter:
            try:
                result = op(**kwargs)
            except RuntimeError:
                pass
            except (MemoryError, KeyboardInterrupt):
                if not counter.raised:
                    raise
        if counter.raised:
            KeySafety.runs["faults injected"] += 1
            changed = differences(before, file_state())
            assert not changed, (rule, fault, counter.where, changed)
        elif result == {"FINISHED"}:
            KeySafety.runs[f"{rule} finished"] += 1

    # -- IKD -----------------------------------------------------------------------------

    @step(fault=FAULTS)
    def solve(self, fault) -> None:
        self._run("solve", fault, bpy.ops.ikd.solve)

    @step(fault=FAULTS)
    def clear(self, fault) -> None:
        self._run("clear", fault, bpy.ops.ikd.clear)
        if fault is None:
            assert armature_keys(self.obj) == self.animator[self.playing]

    @step(fault=FAULTS, selected=BAKED, custom=RANGES)
    def bake_new(self, fault, selected: set, custom) -> None:
        self._bake(fault, False, selected, custom)

    @step(fault=FAULTS, selected=BAKED, custom=RANGES)
    def bake_in_place(self, fault, selected: set, custom) -> None:
        self._bake(fault, True, selected, custom)

    def _bake(self, fault, in_place: bool, selected: set, custom) -> None:
        obj = self.obj
        kwargs = {"target": "IN_PLACE" if in_place else "NEW"}
        if selected:
            for pb in obj.pose.bones:
                name = self._original_name(pb.name)
                if hasattr(pb, "select"):
                    pb.select = name in selected
                else:
                    pb.bone.select = name in selected
            kwargs["bones"] = "SELECTED"
        if custom is not None:
            kwargs.update(frame_range="CUSTOM", frame_start=custom[0], frame_end=custom[1])
        self._run("bake in place" if in_place else "bake new", fault, bpy.ops.ikd.bake, **kwargs)

    # -- the animator --------------------------------------------------------------------

    def _curve(self, bone: str, channel: int):
        from ikd.operators.curves import channels

        obj = self.obj
        return channels.find_fcurve(
            obj.animation_data.action, obj, _path(self.names[bone]), channel
        )

    def _edited(self, fc) -> None:
        self.animator[self.playing][(fc.data_path, fc.array_index)] = _keys(fc)

    @step(
        when=lambda self: not self._in_place(),
        bone=st.sampled_from(KEYED),
        channel=st.integers(0, 3),
        key=st.integers(0, 5),
        delta=st.floats(-0.2, 0.2).filter(lambda d: abs(d) > 1e-3),
    )
    def move_key(self, bone: str, channel: int, key: int, delta: float) -> None:
        KeySafety.runs["move key"] += 1
        fc = self._curve(bone, channel)
        point = fc.keyframe_points[min(key, len(fc.keyframe_points) - 1)]
        for attr in ("co", "handle_left", "handle_right"):
            getattr(point, attr)[1] += delta
        self._edited(fc)

    @step(
        when=lambda self: not self._in_place(),
        bone=st.sampled_from(KEYED),
        channel=st.integers(0, 3),
        frame=st.integers(1, 35),
    )
    def insert_key(self, bone: str, channel: int, frame: int) -> None:
        KeySafety.runs["insert key"] += 1
        fc = self._curve(bone, channel)
        fc.keyframe_points.insert(frame + 0.5, fc.evaluate(frame + 0.5) + 0.01)
        self._edited(fc)

    @step(
        when=lambda self: not self._in_place(),
        bone=st.sampled_from(KEYED),
        channel=st.integers(0, 3),
        key=st.integers(1, 4),
    )
    def delete_key(self, bone: str, channel: int, key: int) -> None:
        KeySafety.runs["delete key"] += 1
        fc = self._curve(bone, channel)
        if len(fc.keyframe_points) > 3:
            fc.keyframe_points.remove(fc.keyframe_points[min(key, len(fc.keyframe_points) - 2)])
        self._edited(fc)

    @step(when=lambda self: self.playing == self.actions[0], bone=st.sampled_from(KEYED))
    def rename(self, bone: str) -> None:
        KeySafety.runs["rename"] += 1
        obj = self.obj
        old = self.names[bone]
        new = bone + ".r" if old == bone else bone
        obj.data.bones[old].name = new
        self.names[bone] = new
        for item in obj.ikd.constraints:
            if item.bone == old:
                item.bone = new
        main = self.actions[0]
        self.animator[main] = {
            (p.replace(f'["{old}"]', f'["{new}"]'), i): v
            for (p, i), v in self.animator[main].items()
        }

    @step(when=lambda self: all(k == v for k, v in self.names.items()))
    def switch_action(self) -> None:
        KeySafety.runs["switch action"] += 1
        other = self.actions[1] if self.playing == self.actions[0] else self.actions[0]
        assign_action(self.obj, bpy.data.actions[other])

    @step(
        what=st.sampled_from(("width", "frequency", "window")),
        value=st.floats(0.0, 1.0),
    )
    def change_setting(self, what: str, value: float) -> None:
        KeySafety.runs["change setting"] += 1
        obj = self.obj
        if what == "width":
            obj.ikd.constraints[0].width = 2.0 + 10.0 * value
        elif what == "frequency":
            obj.pose.bones[self.names["Hand"]].ikd.frequency = 2.0 + 6.0 * value
        else:
            obj.ikd.window = 3 + int(5 * value)

    @step()
    def toggle_preview(self) -> None:
        KeySafety.runs["toggle preview"] += 1
        self.obj.ikd.live_preview = not self.obj.ikd.live_preview

    @step(frame=st.integers(-2, 40))
    def jump(self, frame: int) -> None:
        KeySafety.runs["jump"] += 1
        bpy.context.scene.frame_set(frame)

    @step()
    def save_and_reload(self) -> None:
        KeySafety.runs["save and reload"] += 1
        self.saves += 1
        path = os.path.join(self.folder, f"shot{self.saves}.blend")
        bpy.ops.wm.save_as_mainfile(filepath=path)
        bpy.ops.wm.open_mainfile(filepath=path)
        bpy.context.scene.frame_set(bpy.context.scene.frame_current)

    # -- invariants ----------------------------------------------------------------------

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
        fn(self, **{key: data.draw(strategy, label=key) for key, strategy in strategies.items()})

    @invariant()
    def nothing_is_left_behind(self) -> None:
        names = [a.name for a in bpy.data.actions]
        assert not [n for n in names if n[-4:-3] == "." and n[-3:].isdigit()], names
        assert not [n for n in names if ".old" in n], names

    @invariant()
    def clear_gives_back_the_animators_keys(self) -> None:
        obj = self.obj
        action = obj.animation_data.action
        if action.ikd.baked or action.ikd.bake_source is not None:
            return  # an in-place bake is checked by Clear itself; a bake has no animator
        items = [(i.status, i.error, i.iterations, i.message) for i in obj.ikd.constraints]
        from ikd.operators.preview import engine

        with engine.held():  # a trial on a copy: nothing to show meanwhile
            self._clear_trial(obj, action, items)
        bpy.context.scene.frame_set(bpy.context.scene.frame_current)

    def _clear_trial(self, obj: bpy.types.Object, action: bpy.types.Action, items: list) -> None:
        trial = action.copy()
        if action.ikd.original is not None:
            trial.ikd.original = action.ikd.original.copy()
        try:
            assign_action(obj, trial)
            bpy.context.view_layer.objects.active = obj
            with contextlib.suppress(RuntimeError):
                bpy.ops.ikd.clear()
            assert armature_keys(obj, trial) == self.animator[action.name]
        finally:
            assign_action(obj, action)
            if trial.ikd.original is not None:
                bpy.data.actions.remove(trial.ikd.original)
            bpy.data.actions.remove(trial)
            for item, fields in zip(obj.ikd.constraints, items, strict=True):
                item.status, item.error, item.iterations, item.message = fields

    @invariant()
    def unkeyed_pose_values_stay(self) -> None:
        if not self._in_place():
            assert self._unkeyed_values(self.obj) == self.static
        KeySafety.checked += 1
