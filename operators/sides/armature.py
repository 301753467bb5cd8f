"""``ikd.solve`` and friends, Blender side: checks, core calls, keys written, results filled.

Everything is computed from the animator's original keys before anything is written, so a
failed or refused solve leaves the file as it was.
"""

from __future__ import annotations

import logging
import time

import bpy
import numpy as np

from ...ikd_addon.errors import IKDError
from ...ikd_addon.keys.correction_keys import corrected_keys
from ...ikd_addon.solver import status as st
from ...ikd_addon.solver.bells import width_after_of
from ...ikd_addon.solver.constraints import Constraint
from ...ikd_addon.solver.correction import Correction
from ...ikd_addon.solver.played_refine import refine_played
from ...ikd_addon.solver.solve import (
    SolveReport,
    SolverSettings,
    constraint_errors,
    refine,
    sample_span,
    solve,
)
from ..checks import limits
from ..checks.context import animated_action, check_constraint_timing, require_editable
from ..layer import carriers
from ..preview import bones as preview
from ..preview import engine
from ..preview.engine import visiting_frames
from ..reading import rig_words
from ..reading.kd_setup import (
    carried_keys,
    reached_dynamic,
    rig_plan,
    simulator,
    solver_settings,
)
from ..reading.played import (
    PlayReport,
    check_followers,
    check_not_editing,
    play_report,
    played,
)
from ..reading.scene_data import ActionTrajectory, influencing_bones, read_trajectory, scene_fps
from ..writing import keys
from ..writing.bake_record import unbake
from ..writing.transaction import Transaction, atomic
from . import shown
from .outcome import SolveOutcome

log = logging.getLogger(__name__)

_SPAN_MARGIN = 2.0  # frames of keys read beyond what the windows and bells touch


def core_constraints(
    obj: bpy.types.Object,
    scene: bpy.types.Scene,
    action: bpy.types.Action,
    fps: float,
    aims: dict | None = None,
) -> tuple[list, list[Constraint]]:
    """The enabled constraints as core constraints, with every input checked (``aims``: per
    item position, a bone and a world target that stand in for its own, a constraint solved
    through the control that moves its bone)."""
    items = [c for c in obj.ikd.constraints if c.enabled]
    if not items:
        raise IKDError(f"'{obj.name}' has no enabled IKD constraint")
    start, end = action.frame_range
    positions = target_positions(scene, items)
    out = []
    for k, item in enumerate(items):
        label = item.name or item.bone
        if item.kind == "SHAPE":
            raise IKDError(
                f"Constraint '{label}': Shape Key constraints go on the mesh whose"
                " shape keys they constrain"
            )
        if item.bone not in obj.pose.bones:
            raise IKDError(f"Constraint '{label}': bone '{item.bone}' is not in '{obj.name}'")
        check_constraint_timing(item, label, start, end)
        target = None
        if item.kind == "LOCATION":
            if item.target is not None:
                if item.target.name not in scene.objects or item.target.users == 0:
                    raise IKDError(
                        f"Constraint '{label}': target '{item.target.name}' was"
                        " deleted from the scene"
                    )
                target = positions[k]
            elif item.use_target_location:
                target = np.array(item.target_location, float)
        elif item.kind == "VELOCITY":
            target = np.array(item.target_velocity, float)
        bone = item.bone
        if aims and k in aims:
            bone, target = aims[k]
        out.append(
            Constraint(
                bone=bone,
                kind=item.kind,
                time=item.frame / fps,
                width=item.width / fps,
                width_after=item.width_after / fps,
                shape=item.shape,
                chain_length=item.chain_length,
                target=target,
                velocity_step=1.0 / fps,
                name=item.name,
            )
        )
    return items, out


def target_positions(scene: bpy.types.Scene, items: list) -> dict:
    """World positions of target objects at their constraint frames (targets may move).

    Evaluated by visiting each frame; the scene's current frame is put back afterwards.
    """
    out: dict[int, np.ndarray] = {}
    with_target = [
        k
        for k, i in enumerate(items)
        if i.kind == "LOCATION" and i.target is not None and i.target.name in scene.objects
    ]
    if not with_target:
        return out
    with visiting_frames(scene):
        for k in with_target:
            item = items[k]
            whole = int(np.floor(item.frame))
            scene.frame_set(whole, subframe=float(item.frame - whole))
            out[k] = np.array(item.target.matrix_world.translation, float)
    return out


def solve_armature(obj: bpy.types.Object, context: bpy.types.Context) -> SolveOutcome:
    """Solve every enabled constraint of ``obj`` and write the correction into its action.

    The preview is held back meanwhile: the solve reads what Blender plays frame by frame,
    and those frame changes neither show nor rebuild it. A constraint on a bone its keys do
    not move (a Rigify deform bone) is solved through the control that moves it, measured on
    the bone it names as Blender shows it (``shown``). Everything the solve changes, the
    hold's putting back of static poses included, is one transaction: a refusal or any
    failure leaves the file as it was."""
    txn = Transaction()
    txn.keep_pose(obj)

    def one_solve(obj, context, aims=None, as_shown=False) -> SolveOutcome:
        return _solve(obj, context, txn, aims, as_shown)

    try:
        with engine.held():
            try:
                outcome = shown.solve_as_shown(obj, context, one_solve)
            except BaseException:
                txn.rollback()
                raise
        txn.release()
        return outcome
    finally:
        preview.invalidate(obj.name)
        preview.refresh(context.scene)


def _solve(
    obj: bpy.types.Object,
    context: bpy.types.Context,
    txn: Transaction,
    aims: dict | None = None,
    as_shown: bool = False,
) -> SolveOutcome:
    """One solve, its writes in ``txn`` (``aims``: stand-in bones and targets, see
    ``core_constraints``; ``as_shown``: the caller measures the result as Blender shows it, so
    scaled bones, which the simulation swings at their rest length, are not refused)."""
    started = time.perf_counter()
    scene = context.scene
    check_not_editing(obj)
    action = require_editable(animated_action(obj))
    keys.check_not_shared(action, obj)
    report_play = play_report(obj)
    book = keys.ledger(action, obj)
    for item in obj.ikd.constraints:  # constraints follow a renamed bone as the keys do
        if item.bone in book.renames:
            item.bone = book.renames[item.bone]
    base_action = action.ikd.original or action
    fps = scene_fps(scene)
    items, cons = core_constraints(obj, scene, base_action, fps, aims)
    # A solve pays for its own constraints: only the dynamic chains that can move the
    # constrained bones are simulated, and only the keys the solve can depend on are read
    # and sampled (a long capture costs what its constraint windows touch).
    dynamic = reached_dynamic(obj, [con.bone for con in cons])
    bones = influencing_bones(obj, [con.bone for con in cons], dynamic)
    check_followers(obj, bones)
    plan = rig_plan(obj, fps, dynamic)
    limits.check_solve(obj, action, items, cons, plan, obj.ikd.max_iterations, bones, fps)
    first, last = sample_span(cons, plan.max_window)
    # A collider a dynamic bone carries is placed from its chain's KD pose: its keys too.
    carrying, carried_window = carried_keys(obj, fps)
    span = ((first - carried_window) * fps - _SPAN_MARGIN, last * fps + _SPAN_MARGIN)
    playing = played(
        obj,
        keys.animator_trajectory(obj, action, bones | carrying, span, book),
        *span,
        bones=bones | carrying,
        report=report_play,
    )
    if not as_shown:
        playing.refuse_scaled(sorted(dynamic), "Dynamic bone")
        playing.refuse_scaled([c.bone for c in cons if c.kind != "POSE"], "Constrained bone")
    trajectory = playing.trajectory
    _cap_chains(obj, items, cons, trajectory, report_play)
    _check_loop(items, cons, trajectory)
    sim = simulator(obj, trajectory, set(report_play.unkeyable), dynamic)
    settings = solver_settings(obj)
    try:
        report = solve(sim, trajectory, cons, settings)
    except IKDError as exc:
        raise IKDError(_with_unkeyable(str(exc), report_play)) from None
    if report.status == st.FAILED:
        _fill(items, report, np.array([r.error for r in report.results]), settings)
        raise IKDError(f"IKD solve failed: {report.message}; the keys were left untouched")

    written: dict[bytes, dict] = {}

    def keys_for(correction: Correction) -> dict:
        """Keys for a correction, remembered: refine() asks again for the one it keeps."""
        tag = b"".join(t.amplitude.tobytes() for t in correction.terms)
        if tag not in written:
            written.clear()
            written[tag] = corrected_keys(trajectory, correction)
        return written[tag]

    correction, errors = refine(sim, report, lambda c: trajectory.with_keys(keys_for(c)), settings)
    initial = np.array([r.initial_error for r in report.results])
    _refuse_if_worse(cons, errors, initial, settings, "would miss")

    def realize(c: Correction):
        """Write the keys of ``c`` and read back what Blender plays."""
        keys.write_correction(action, obj, keys_for(c), txn)
        reread = read_trajectory(obj, action, use_blender=True, bones=bones)
        return played(obj, reread, *span, bones=bones, report=report_play).trajectory

    blender_played = realize(correction)
    if blender_played.offsets is not None:
        correction, _, _ = refine_played(sim, report, correction, realize, settings, blender_played)
        # A played trajectory reads the live curves: read the kept correction again.
        blender_played = realize(correction)
    new_keys = keys_for(correction)
    log.debug("IKD wrote %d channel(s) of '%s'", len(new_keys), action.name)
    reread_errors = constraint_errors(sim, blender_played, cons, report.targets, settings)
    _refuse_if_worse(cons, reread_errors, initial, settings, "miss")
    report.correction = correction
    _fill(items, report, reread_errors, settings)
    status = st.combined(item.status for item in items)
    message = next(
        (f"{item.name or item.bone}: {item.message}" for item in items if item.message), ""
    )
    if book.edited:
        kept = ", ".join(book.edited_labels)
        message = f"{message}; " if message else ""
        message += f"your edits since the last solve were kept as the original of: {kept}"
    simulated = tuple(sim.rig.names[int(b)] for b in np.flatnonzero(sim.rig.dynamic))
    return SolveOutcome(
        report,
        errors,
        reread_errors,
        time.perf_counter() - started,
        len(new_keys),
        status,
        message,
        simulated=simulated,
    )


def _cap_chains(
    obj: bpy.types.Object,
    items: list,
    cons: list[Constraint],
    trajectory: ActionTrajectory,
    report: PlayReport,
) -> None:
    """Each constraint corrects keyed bones up to the first one whose keys do not drive it
    directly (a constraint, an IK chain or a driver between keys and pose): what a
    correction above it does to the pose is not what the solver could know. A constraint
    left with no bone to correct is refused, naming what drives the bones."""
    keyed = {bc.name for bc in trajectory.bones if bc.keyed}
    for item, con in zip(items, cons, strict=True):
        bone = obj.data.bones[con.bone]
        own = bone.name in keyed and bone.name not in report.unkeyable
        blocked = report.unkeyable.get(bone.name)
        blocker = bone.name if blocked else ""
        count = 0
        wanted = con.chain_length if own else max(con.chain_length, 1)
        parent = bone.parent
        while parent is not None and count < wanted and not blocked:
            if parent.name in report.unkeyable:
                blocked, blocker = report.unkeyable[parent.name], parent.name
                break
            if parent.name in keyed:
                count += 1
            parent = parent.parent
        if not own and count == 0:
            why = f": '{blocker}' follows {blocked}" if blocked else ""
            hint = rig_words.rigify_hint(obj, con.bone, "put the constraint on the control")
            raise IKDError(
                f"Constraint '{item.name or item.bone}': no bone whose keys drive"
                f" it directly is left to correct{why}{hint}"
            )
        con.chain_length = min(con.chain_length, count) if own else count


def _check_loop(items: list, cons: list[Constraint], trajectory: ActionTrajectory) -> None:
    """In a loop the keys of one cycle play forever: a bell must fit inside it (one crossing
    the loop point would need keys at both ends)."""
    if trajectory.cycle is None:
        return
    start, end = trajectory.cycle
    fps = trajectory.fps
    for item, con in zip(items, cons, strict=True):
        first, last = con.support[0] * fps, con.support[1] * fps
        if first < start - 1e-6 or last > end + 1e-6:
            raise IKDError(
                f"Constraint '{item.name or item.bone}': its bell (frames {first:g} to"
                f" {last:g}) crosses the loop point of the cycle ({start:g} to {end:g}); move"
                " the constraint or narrow the bell so it fits inside one cycle"
            )


def _with_unkeyable(message: str, report: PlayReport) -> str:
    """A refusal for want of keys names the bones no key can move, and what moves them."""
    if "no keys to correct" not in message or not report.unkeyable:
        return message
    named = "; ".join(f"'{b}' follows {why}" for b, why in report.unkeyable.items())
    return f"{message} ({named})"


def _refuse_if_worse(
    cons: list[Constraint],
    errors: np.ndarray,
    initial: np.ndarray,
    settings: SolverSettings,
    verb: str,
) -> None:
    """Keys that do worse than the uncorrected motion are never written (the file is left
    as it was): typically a bell narrower than the frames the keys sit on."""
    for con, error, before in zip(cons, errors, initial, strict=True):
        allowed = max(before, settings.tolerance(con.kind))
        if error > allowed * (1.0 + 1e-6) + 1e-12:
            unit, scale = _UNITS[con.kind]
            after = width_after_of(con.width, con.width_after)
            side, narrow = ("width", con.width) if con.width <= after else ("width after", after)
            raise IKDError(
                f"Constraint '{con.name or con.bone}': the correction written as keys {verb} by"
                f" {error * scale:.3g} {unit}, more than the uncorrected {before * scale:.3g}"
                f" {unit}, so nothing was written (the {side} is {narrow * settings.fps:.3g}"
                " frames; keys sit on frames, so a bell needs at least 1 frame each side)"
            )


_UNITS = {"LOCATION": ("mm", 1e3), "POSE": ("mrad", 1e3), "VELOCITY": ("mm/s", 1e3)}


def _fill(items: list, report: SolveReport, errors: np.ndarray, settings: SolverSettings) -> None:
    """Results onto the constraint items. ``errors`` are the re-read ones: the status comes
    from them, so a constraint is CONVERGED exactly when the keys as Blender plays them meet
    it."""
    failed = report.status == st.FAILED
    for item, result, error in zip(items, report.results, errors, strict=True):
        status = st.from_error(float(error), settings.tolerance(item.kind), failed)
        message = result.message if status != st.CONVERGED else ""
        if status == st.UNREACHABLE and result.status == st.CONVERGED:
            message = (
                "the solve met it, but the keys as Blender plays them do not (keys"
                " sit on frames: a wider bell is carried more exactly)"
            )
        if failed:
            message = report.message
        item.status = status
        item.error = float(error)
        item.iterations = result.iterations
        item.message = message


def clear_armature(obj: bpy.types.Object) -> int:
    """Clear an in-place bake and the corrections of ``obj``: all of it, or (on any failure)
    nothing."""
    action = require_editable(animated_action(obj))
    with atomic() as txn:
        txn.keep_pose(obj)
        count = unbake(obj, action, txn) + keys.clear(action, obj, txn)
        count += carriers.remove(obj, None)
    for item in obj.ikd.constraints:
        item.status = st.NONE
        item.error = 0.0
        item.iterations = 0
        item.message = ""
    return count
