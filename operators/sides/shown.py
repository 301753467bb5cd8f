"""Solving on what the mesh shows: a constraint's error measured on the bone it names, as
Blender shows it with the dynamics, whatever moves that bone.

A constraint on a bone no key moves directly (a Rigify deform bone, which copies an original
bone, which copies a control, perhaps blended with another limb's by an ``IK_FK`` switch) is
solved through the control that moves it: the control is aimed so that the named bone lands on
the target. The first aim is the target shifted by how far the control's tip is from the named
bone's; after each solve the named bone is measured as Blender shows it and the aim moves by
its miss over the measured response (a half IK / half FK blend moves the deform hand half as
far as the FK control), until it meets the tolerance or stops improving. Its status comes from
that measured miss: never CONVERGED while the named bone misses.

A constraint on a Rigify control whose deform bone is elsewhere (the blend again) keeps its own
status, and its message says how far the deform bone is.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import bpy
import numpy as np

from ...ikd_addon.errors import IKDError
from ...ikd_addon.solver import status as st
from ...ikd_addon.wording import plural
from ..checks.context import animated_action
from ..layer import carriers
from ..preview.engine import visiting_frames
from ..reading import rig_words
from ..reading.kd_pose import kd_frames
from ..reading.played import play_report
from ..writing import keys

log = logging.getLogger(__name__)

MAX_ROUNDS = 6
_STEP_LIMIT = 2.0  # a round moves the control at most this many times the named bone's miss
_WARN_FACTOR = 10.0  # a deform bone this many tolerances off its control's target is named


def shown_tips(obj: bpy.types.Object, bones: list[str], frame: float) -> np.ndarray:
    """World tips ``[n, 3]`` of ``bones`` at whole ``frame`` as Blender shows them with the KD
    motion (the channels and the layer of that frame), the file left as it was."""
    scene = bpy.context.scene
    whole = float(round(frame))
    pose = obj.pose.bones
    with visiting_frames(scene):
        scene.frame_set(int(whole))
        result = kd_frames(obj, np.array([whole]))
        kept = []
        for name, mode_values in zip(result.bones, result.values, strict=True):
            pb = pose[name]
            prop = _rotation_prop(pb)
            kept.append((pb, prop, tuple(getattr(pb, prop))))
            setattr(pb, prop, tuple(mode_values[0]))
        if result.layer is not None:
            carriers.set_active(obj, True, carriers.PREVIEW, result.layer.bones)
        bpy.context.view_layer.update()
        tips = np.array([np.array(obj.matrix_world @ pose[b].tail) for b in bones])
        for pb, prop, value in kept:
            setattr(pb, prop, value)
        carriers.set_active(obj, False, carriers.PREVIEW)
    if not obj.ikd.live_preview:
        carriers.remove(obj, carriers.PREVIEW)
    return tips


def _rotation_prop(pb: bpy.types.PoseBone) -> str:
    mode = pb.rotation_mode
    if mode == "QUATERNION":
        return "rotation_quaternion"
    return "rotation_axis_angle" if mode == "AXIS_ANGLE" else "rotation_euler"


def _target_at(item, scene: bpy.types.Scene) -> np.ndarray | None:
    if item.target is not None:
        with visiting_frames(scene):
            whole = int(np.floor(item.frame))
            scene.frame_set(whole, subframe=float(item.frame - whole))
            return np.array(item.target.matrix_world.translation, float)
    if item.use_target_location:
        return np.array(item.target_location, float)
    return None


def _keyed_tip(obj: bpy.types.Object, bone: str, frame: float) -> np.ndarray:
    """Where the keys put the tip, as Blender plays them without the dynamics."""
    scene = bpy.context.scene
    with visiting_frames(scene):
        scene.frame_set(int(round(frame)))
        return np.array(obj.matrix_world @ obj.pose.bones[bone].tail)


def _through_controls(obj: bpy.types.Object) -> dict[int, str]:
    """Enabled LOCATION constraints (positions among the enabled ones) on Rigify bones that
    no key moves directly, and the control each is solved through."""
    if not rig_words.is_rigify(obj):
        return {}
    report = play_report(obj)
    out = {}
    items = [c for c in obj.ikd.constraints if c.enabled]
    for k, item in enumerate(items):
        if item.kind != "LOCATION" or not rig_words.layer_of(item.bone):
            continue
        if item.bone not in report.unkeyable:
            continue
        control = rig_words.control_of(obj, item.bone)
        if control is not None and control != item.bone:
            out[k] = control
    return out


def _scaled_chains(obj: bpy.types.Object) -> dict[int, str] | None:
    """Enabled LOCATION constraints (positions) on a bone that is, or hangs from, a scaled
    bone: the solve swings and measures at the rest length, so the aim is found on the tip
    as Blender shows it (the bone is its own control). None if any other kind of
    constraint is under scale (that one is refused as before)."""
    scaled = play_report(obj).scaled
    out = {}
    for k, item in enumerate(c for c in obj.ikd.constraints if c.enabled):
        bone = obj.data.bones.get(item.bone)
        under = False
        while bone is not None and not under:
            under = bone.name in scaled
            bone = bone.parent
        if under and item.kind != "LOCATION":
            return None
        if under:
            out[k] = item.bone
    return out


def solve_as_shown(obj: bpy.types.Object, context: bpy.types.Context, solve: Callable):
    """``solve(obj, context, aims, as_shown)`` with the constraints on deform bones aimed
    through their controls, and those under scale aimed on themselves, until the named bones,
    as Blender shows them, meet their targets."""
    scaled = _scaled_chains(obj)
    through = {**(scaled or {}), **_through_controls(obj)}
    if not through:
        outcome = solve(obj, context)
        _name_deform_misses(obj, context.scene, outcome)
        return outcome
    scene = context.scene
    items = [c for c in obj.ikd.constraints if c.enabled]
    tolerance = obj.ikd.tolerance
    goals, aims, before, response = {}, {}, {}, {}
    uncorrected: dict[int, float] = {}
    for k, control in through.items():
        item = items[k]
        goal = _target_at(item, scene)
        if goal is None:
            goal = _keyed_tip(obj, item.bone, item.frame)
        named, moved = shown_tips(obj, [item.bone, control], item.frame)
        goals[k], before[k], response[k] = goal, (named, moved), np.eye(3)  # (named, aim)
        uncorrected[k] = float(np.linalg.norm(goal - named))
        aims[k] = (control, goal + (moved - named))
    action = animated_action(obj)
    fresh = action.ikd.original is None  # no correction yet: each round starts from the keys
    misses: dict[int, float] = {}
    best: tuple[float, dict, int] | None = None  # worst miss, aims, round
    rounds = 0
    outcome = None
    for rounds in range(1, MAX_ROUNDS + 1):
        if fresh and rounds > 1:
            keys.clear(action, obj)  # what Blender plays must not hold the last round's keys
        try:
            outcome = solve(obj, context, aims, scaled is not None)
        except IKDError:
            if outcome is None:
                raise
            break  # an aim its keys cannot carry: the best round so far is kept below
        done = True
        measured = {}
        for k in through:
            named = shown_tips(obj, [items[k].bone], items[k].frame)[0]
            measured[k] = (named, goals[k] - named)
        worst = max(float(np.linalg.norm(m)) for _, m in measured.values())
        if best is None or worst < best[0]:
            best = (worst, dict(aims), rounds)
        for k, control in through.items():
            named, miss = measured[k]
            misses[k] = float(np.linalg.norm(miss))
            if misses[k] <= tolerance:
                continue
            # Broyden: the named tip's response to the aim, learnt from each round.
            named_before, aim_before = before[k]
            step, answer = aims[k][1] - aim_before, named - named_before
            if np.dot(step, step) > 1e-18:
                jac = response[k]
                response[k] = jac + np.outer(answer - jac @ step, step) / np.dot(step, step)
            before[k] = (named, aims[k][1])
            move = np.linalg.lstsq(response[k], miss, rcond=1e-3)[0]
            reach = _STEP_LIMIT * max(misses[k], 1e-3)
            if np.linalg.norm(move) > reach:
                move *= reach / np.linalg.norm(move)
            log.debug("round %d: '%s' misses by %.3g mm", rounds, items[k].bone, misses[k] * 1e3)
            aims[k] = (control, aims[k][1] + move)
            done = False
        if done:
            break
    if best is not None and best[0] > max(uncorrected.values()) * (1.0 + 1e-6) + 1e-12:
        if fresh:
            keys.clear(action, obj)
        raise IKDError(
            f"Aimed through {', '.join(repr(c) for c in sorted(set(through.values())))}, the"
            f" best of {rounds} rounds misses by {best[0] * 1e3:.3g} mm as Blender shows it,"
            f" more than the uncorrected {max(uncorrected.values()) * 1e3:.3g} mm, so"
            " nothing was written"
        )
    if (best is not None and best[2] != rounds) or outcome is None:
        if fresh:
            keys.clear(action, obj)
        outcome = solve(obj, context, best[1], scaled is not None)  # the best round again
        rounds = best[2]
        for k in through:
            named = shown_tips(obj, [items[k].bone], items[k].frame)[0]
            misses[k] = float(np.linalg.norm(goals[k] - named))
    for k, control in through.items():
        item = items[k]
        item.error = misses[k]
        item.status = st.from_error(misses[k], tolerance)
        via = f"through its control '{control}'" if control != item.bone else "at its scale"
        item.message = (
            f"solved {via}, measured on '{item.bone}' as Blender shows it"
            f" ({plural(rounds, 'round')})"
        )
        if item.status != st.CONVERGED:
            item.message = (
                f"'{item.bone}' stays {misses[k] * 1e3:.3g} mm from the target as Blender shows"
                f" it after {plural(rounds, 'round')} through its control"
                f" '{control}': the rig moves it with that control only in part there (an"
                " IK/FK blend); constrain it where the limb follows one control, or key the"
                " switch"
            )
            if control == item.bone:
                item.message = (
                    f"'{item.bone}' stays {misses[k] * 1e3:.3g} mm from the target as Blender"
                    f" shows it at its scale after {plural(rounds, 'round')}"
                )
    outcome.status = st.combined(item.status for item in items)
    outcome.message = next(
        (f"{i.name or i.bone}: {i.message}" for i in items if i.status != st.CONVERGED),
        outcome.message,
    )
    outcome.reread_errors = np.array([item.error for item in items])
    return outcome


def _name_deform_misses(obj: bpy.types.Object, scene: bpy.types.Scene, outcome) -> None:
    """A met constraint on a Rigify control whose deform bone, which the mesh follows, is
    elsewhere as Blender shows it (an IK/FK blend): its message says so."""
    if not rig_words.is_rigify(obj):
        return
    items = [c for c in obj.ikd.constraints if c.enabled]
    deform = [b.name for b in obj.data.bones if b.name.startswith("DEF-")]
    for item in items:
        if item.kind != "LOCATION" or item.status != st.CONVERGED or rig_words.layer_of(item.bone):
            continue
        stem = item.bone.split("_")[0].split(".")[0]
        followers = sorted(
            (b for b in deform if rig_words.control_of(obj, b) == item.bone),
            key=lambda b: stem not in b,
        )
        goal = _target_at(item, scene)
        if not followers or goal is None:
            continue
        tip = shown_tips(obj, followers[:1], item.frame)[0]
        off = float(np.linalg.norm(tip - goal))
        if off > _WARN_FACTOR * obj.ikd.tolerance:
            item.message = (
                f"met on '{item.bone}'; '{followers[0]}', which the mesh follows, is"
                f" {off * 1e3:.3g} mm away at frame {item.frame:g} (the rig blends this"
                f" control with another there): constrain '{followers[0]}' to place what the"
                " mesh shows"
            )
            outcome.message = f"{item.name or item.bone}: {item.message}"
