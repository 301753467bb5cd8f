"""``ikd.solve``, ``ikd.clear`` and ``ikd.bake`` for a mesh's dynamic shape keys.

Everything is computed from the animator's keys before anything is written; corrections go
into the shape-key action through the same bookkeeping as bone corrections (``keys.py``: the
untouched action kept as ``<action>.IKD_original``, every solve starting from it, ``Clear``
restoring it bit for bit), and the written keys are re-read through Blender's own F-curve
evaluation before a result counts.
"""

from __future__ import annotations

import time

import bpy
import numpy as np

from ...ikd_addon.errors import IKDError
from ...ikd_addon.fcurves import FCurveKeys
from ...ikd_addon.motion.action_trajectory import ChannelCurve
from ...ikd_addon.shapes.shape_correction_keys import corrected_shape_keys
from ...ikd_addon.shapes.shape_solver import ShapeConstraint, solve_shapes
from ...ikd_addon.shapes.shape_trajectory import ShapeKeyTrajectory
from ...ikd_addon.solver import status as st
from ..checks.context import check_constraint_timing, require_editable
from ..curves import channels
from ..curves.fcurve_io import read_keys, write_samples
from ..reading.scene_data import scene_fps
from ..reading.shape_io import ShapeChannel, read_values, shape_action, shape_keys_of, shape_setup
from ..reading.shape_kd import shape_kd_frames
from ..writing import keys
from ..writing.transaction import atomic
from .outcome import SolveOutcome


def bake_mesh(
    obj: bpy.types.Object, scene: bpy.types.Scene, name: str = "", assign: bool = False
) -> bpy.types.Action:
    """A copy of the shape-key action with the dynamic shape keys keyed on every frame."""
    source = shape_action(obj)
    key = shape_keys_of(obj)
    frames = np.arange(scene.frame_start, scene.frame_end + 1, dtype=float)
    result = shape_kd_frames(obj, frames)
    name = name or f"{source.name}.KD"
    existing = bpy.data.actions.get(name)
    if existing is source:
        raise IKDError("The baked action cannot replace its own source")
    baked = source.copy()
    try:
        baked.ikd.original = None
        baked.ikd.written = "[]"
        baked.use_fake_user = True  # kept when the file is saved, even while not assigned
        curves = channels.fcurve_collection(baked, key, create=True)
        for c, shape in enumerate(result.names):
            path = ShapeChannel(shape).data_path
            fcurve = curves.find(path, index=0) or channels.new_fcurve(curves, path, 0, shape)
            write_samples(fcurve, frames, result.values[:, c])
    except BaseException:  # an interrupt too: no half-made copy is left behind
        bpy.data.actions.remove(baked)
        raise
    if existing is not None:
        existing.name = name + ".old"
        if existing.users == 0:
            bpy.data.actions.remove(existing)
    baked.name = name
    if assign:
        channels.assign_action(key, baked)
    return baked


def shape_constraints(
    obj: bpy.types.Object, base: bpy.types.Action, fps: float
) -> tuple[list, list[ShapeConstraint]]:
    """The enabled constraints of a mesh as core constraints, every input checked."""
    items = [c for c in obj.ikd.constraints if c.enabled]
    if not items:
        raise IKDError(f"'{obj.name}' has no enabled IKD constraint")
    dynamic = {i.name for i in obj.ikd.shape_keys if i.dynamic}
    key = shape_keys_of(obj)
    start, end = base.frame_range
    out = []
    for item in items:
        label = item.name or item.shape_key
        if item.kind != "SHAPE":
            raise IKDError(
                f"Constraint '{label}': a mesh takes Shape Key constraints only"
                f" (this one is {item.kind.title()})"
            )
        if item.shape_key not in key.key_blocks:
            raise IKDError(
                f"Constraint '{label}': shape key '{item.shape_key}' is not in '{obj.name}'"
            )
        if item.shape_key not in dynamic:
            raise IKDError(
                f"Constraint '{label}': shape key '{item.shape_key}' is not dynamic"
                " (add it to the dynamic shape keys)"
            )
        check_constraint_timing(item, label, start, end)
        target = None
        if item.use_target_value:
            target = float(item.target_value)
            if not np.isfinite(target) or abs(target) > 1e6:
                raise IKDError(f"Constraint '{label}': the target value {target:g} is not usable")
        out.append(
            ShapeConstraint(
                item.shape_key,
                item.frame / fps,
                item.width / fps,
                item.width_after / fps,
                item.shape,
                target,
            )
        )
    return items, out


def animator_values(
    obj: bpy.types.Object, action: bpy.types.Action, trajectory: ShapeKeyTrajectory
) -> ShapeKeyTrajectory:
    """The animator's values: the action as it is now, with the channels IKD wrote taken from
    the kept original (a channel IKD created held the value its boundary keys carry)."""
    original = action.ikd.original
    if original is None:
        return trajectory
    key = shape_keys_of(obj)
    index = {c.channel.data_path: k for k, c in enumerate(trajectory.curves)}
    replaced: dict[int, object] = {}
    for path, array_index, created in keys.written_channels(action):
        k = index.get(path)
        if k is None:
            continue
        here = trajectory.curves[k]
        source = None if created else channels.find_fcurve(original, key, path, array_index)
        if source is not None:
            replaced[k] = ChannelCurve(
                here.channel,
                None,
                source,
                True,
                len(source.modifiers) > 0,
                reader=lambda fc=source: read_keys(fc),
            )
            continue
        current = channels.find_fcurve(action, key, path, array_index)
        points = current.keyframe_points if current is not None else []
        replaced[k] = FCurveKeys.empty(points[0].co[1] if len(points) else 0.0)
    return trajectory.with_keys(replaced)


def solve_mesh(obj: bpy.types.Object, context: bpy.types.Context) -> SolveOutcome:
    """Solve every enabled SHAPE constraint of ``obj``; write the correction into its
    shape-key action."""
    started = time.perf_counter()
    scene = context.scene
    action = require_editable(shape_action(obj))
    key = shape_keys_of(obj)
    fps = scene_fps(scene)
    items, cons = shape_constraints(obj, action.ikd.original or action, fps)
    first = min(c.time - c.width for c in cons) * fps
    last = max(c.time + c.bell().after for c in cons) * fps
    setup = shape_setup(obj, action, first, last, use_blender=True)
    trajectory = animator_values(obj, action, setup.trajectory)
    sim = setup.simulator
    tolerance = float(obj.ikd.tolerance)
    report = solve_shapes(sim, trajectory, cons, tolerance)
    new_keys = corrected_shape_keys(trajectory, report.correction)
    channel = [setup.channels.index(c.shape_key) for c in cons]
    times = np.array([c.time for c in cons])
    keyed = trajectory.sample(times).value
    targets = np.array(
        [
            keyed[i, ch] if c.target is None else c.target
            for i, (c, ch) in enumerate(zip(cons, channel, strict=True))
        ]
    )
    initial = np.array([r.initial_error for r in report.results])
    with atomic() as txn:  # any failure, and a correction that does worse, writes nothing
        keys.write_correction(action, key, new_keys, txn)
        reread = ShapeKeyTrajectory(
            read_values(obj, action, setup.items, use_blender=True),
            fps,
            setup.trajectory.inertia,
            setup.trajectory.settings,
        )
        errors = np.abs(sim.evaluate(reread, times)[np.arange(len(cons)), channel] - targets)
        worse = [
            i
            for i in range(len(cons))
            if errors[i] > max(initial[i], tolerance) * (1.0 + 1e-6) + 1e-12
        ]
        if worse:
            i = worse[0]
            raise IKDError(
                f"Constraint '{items[i].name or cons[i].shape_key}': the correction written as"
                f" keys misses by {errors[i]:.3g}, more than the uncorrected {initial[i]:.3g}, so"
                " nothing was written (keys sit on frames, so a bell needs at least 1 frame"
                " each side)"
            )
    for item, result, error in zip(items, report.results, errors, strict=True):
        item.status = st.from_error(float(error), tolerance)
        item.error = float(error)
        item.iterations = result.iterations
        item.message = result.message if item.status != st.CONVERGED else ""
        if item.status == st.UNREACHABLE and result.status == st.CONVERGED:
            item.message = (
                "the solve met it, but the keys as Blender plays them do not (keys"
                " sit on frames: a wider bell is carried more exactly)"
            )
    status = st.combined(item.status for item in items)
    message = next(
        (f"{item.name or item.shape_key}: {item.message}" for item in items if item.message), ""
    )
    return SolveOutcome(
        report,
        np.array([r.error for r in report.results]),
        errors,
        time.perf_counter() - started,
        len(new_keys),
        status,
        message,
        subject="shape key constraint",
        unitless=True,
    )


def clear_mesh(obj: bpy.types.Object) -> int:
    """Remove every IKD correction from the shape-key action: the animator's keys again."""
    action = require_editable(shape_action(obj))
    count = keys.clear(action, shape_keys_of(obj))
    for item in obj.ikd.constraints:
        item.status = st.NONE
        item.error = 0.0
        item.iterations = 0
        item.message = ""
    return count
