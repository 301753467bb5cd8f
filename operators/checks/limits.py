"""The limits every operation checks before it changes anything: a target that was deleted,
key values no simulation can use, and window settings beyond the memory and time budget.

The estimates come from the plan (``ikd_addon.budget``); bakes and the preview evaluate their
frames in batches that fit the memory budget, so only settings that need too much for a single
frame, or too long for the whole task, are refused.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import bpy
import numpy as np

from ...ikd_addon.dynamics import budget as costs
from ...ikd_addon.dynamics.budget import Budget
from ...ikd_addon.dynamics.simulation import KDPlan, KDSimulator
from ...ikd_addon.errors import IKDError
from ...ikd_addon.motion.trajectory import Trajectory
from ...ikd_addon.wording import plural
from ..curves import channels
from ..writing.bake_record import has_bake
from .context import animated_action

MAX_KEY_VALUE = 1e6
"""Keys beyond this (in any unit: radians, metres, quaternion components) are typing slips."""

_SIMULATED_PROPS = ("location", "rotation_quaternion", "rotation_euler", "rotation_axis_angle")

_override: Budget | None = None


def current_budget(obj: bpy.types.Object | None = None) -> Budget:
    """The budget of an operation on ``obj``: the one a block runs under (the batch
    command's ``--time-budget``), else the object's own Time Budget (0: no limit)."""
    if _override is not None:
        return _override
    if obj is None or not hasattr(obj, "ikd"):
        return Budget()
    seconds = float(obj.ikd.time_budget)
    return Budget(seconds=seconds if seconds > 0.0 else float("inf"))


@contextmanager
def budget(limit: Budget) -> Iterator[Budget]:
    """Run the block under another budget (the batch command's ``--time-budget``)."""
    global _override
    kept, _override = _override, limit
    try:
        yield limit
    finally:
        _override = kept


def check_targets(items) -> None:
    """A location constraint whose target object was deleted is an error that names it (the
    pointer reads None then, which would otherwise mean "where the keys put the tip")."""
    for item in items:
        if item.kind == "LOCATION" and item.target is None and item.target_name:
            raise IKDError(
                f"Constraint '{item.name or item.bone}': its target"
                f" '{item.target_name}' was deleted; pick a new target or clear"
                " the target field"
            )


def check_key_values(
    obj: bpy.types.Object, action: bpy.types.Action, bones: set[str] | None = None
) -> None:
    """Refuse NaN, infinite or absurd (beyond +-1e6) keys on the channels the simulation reads
    (``bones``: only these bones; all when None)."""
    names = bones if bones is not None else {pb.name for pb in obj.pose.bones}
    wanted = {channels.bone_path(name, prop): name for name in names for prop in _SIMULATED_PROPS}
    for fcurve in channels.fcurve_collection(action, obj) or []:
        bone = wanted.get(fcurve.data_path)
        if bone is None or not len(fcurve.keyframe_points):
            continue
        points = fcurve.keyframe_points
        arrays = []
        for attr in ("co", "handle_left", "handle_right"):
            buf = np.empty(2 * len(points), np.float32)
            points.foreach_get(attr, buf)
            arrays.append(buf.reshape(-1, 2).astype(np.float64))
        data = np.stack(arrays, axis=1)  # [keys, key / left / right, frame / value]
        finite = np.isfinite(data).all(axis=(1, 2))
        bad = ~finite | (np.abs(np.nan_to_num(data[:, :, 1])) > MAX_KEY_VALUE).any(axis=1)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            prop = fcurve.data_path.rsplit(".", 1)[-1]
            frame, value = data[k, 0]
            if not finite[k]:
                what = "has NaN or infinite values (frame, value or handles)"
            elif abs(value) > MAX_KEY_VALUE:
                what = f"is {value:g}, beyond +-{MAX_KEY_VALUE:g}"
            else:
                handle = float(data[k, 1:, 1][np.argmax(np.abs(data[k, 1:, 1]))])
                what = f"has a handle at {handle:g}, beyond +-{MAX_KEY_VALUE:g}"
            raise IKDError(
                f"Key {k + 1} of '{bone}' {prop}[{fcurve.array_index}] at frame"
                f" {frame:g} {what}: fix or delete it"
            )


def settings_text(plan: KDPlan, fps: float) -> str:
    """The window settings that decide the cost, for a refusal."""
    stepped = [c for c in plan.chains if c.steps]
    if not stepped:
        return "no window"
    window = max(c.window for c in stepped) * fps
    rate = max(1.0 / c.dt for c in stepped)
    if plan.settings.auto_window:
        return (
            f"automatic windows of up to {window:.0f} frames at up to {rate:.0f} substeps"
            " per second"
        )
    return f"a window of {window:.0f} frames at {rate:.0f} substeps per second"


def advice(plan: KDPlan, estimate: costs.Estimate, limit: Budget) -> str:
    """What to change, in the sidebar's words: the window settings the rig has, and the
    Time Budget when it is the time that is over."""
    if plan.settings.auto_window:
        window = "raise the Echo Tolerance (shorter automatic windows)"
    else:
        window = "shorten the Window (or turn on Automatic Window)"
    out = f"{window} or lower the Substeps (0 = automatic)"
    if estimate.memory <= limit.memory:
        out += ", or raise the Time Budget (Window and Solver panel; --time-budget in batch)"
    return out


def frame_batches(
    obj: bpy.types.Object, plan: KDPlan, frames: np.ndarray, fps: float
) -> list[np.ndarray]:
    """``frames`` split into batches that fit the memory budget; refused (with the figures)
    when even one frame does not fit or the whole would take longer than the budget."""
    limit = current_budget(obj)
    count = len(frames)
    estimate = costs.frames_estimate(plan, count, fps, limit)
    size = costs.chunk_size(plan, count, fps, limit)
    if size == 0 or not limit.allows_frames(estimate, count):
        task = f"Computing {plural(count, 'frame')} of '{obj.name}'"
        raise IKDError(
            costs.refusal(
                task,
                estimate,
                limit,
                settings_text(plan, fps),
                frames=count,
                advice=advice(plan, estimate, limit),
            )
        )
    return [frames[i : i + size] for i in range(0, count, size)]


def local_rotations(
    obj: bpy.types.Object, sim: KDSimulator, trajectory: Trajectory, frames: np.ndarray
) -> np.ndarray:
    """KD local rotations ``[F, B, 4]`` at ``frames``, once the keys and the budget are checked.

    Batches give bitwise the same poses as one call (every window is independent)."""
    return kd_rotations(obj, sim, trajectory, frames)[0]


def kd_rotations(
    obj: bpy.types.Object, sim: KDSimulator, trajectory: Trajectory, frames: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """KD local and armature-space rotations ``[F, B, 4]`` at ``frames``, once the keys and
    the budget are checked (batched as ``local_rotations``)."""
    check_key_values(obj, animated_action(obj))
    fps = trajectory.fps
    poses = [
        sim.evaluate(trajectory, batch / fps)
        for batch in frame_batches(obj, sim.plan, np.asarray(frames, float), fps)
    ]
    local = np.concatenate([p.local_rotation for p in poses])
    return local, np.concatenate([p.rotation for p in poses])


def check_solve(
    obj: bpy.types.Object,
    action: bpy.types.Action,
    items,
    cons,
    plan: KDPlan,
    max_iterations: int,
    bones: set[str],
    fps: float,
) -> None:
    """Everything a solve must refuse before it runs: deleted targets, unusable keys, and
    settings whose solve could take more than the budget (its largest batch, its iterations)."""
    if has_bake(action):
        raise IKDError(
            f"'{action.name}' holds an in-place bake: Clear IKD first (it gives back"
            " the keys from before the bake and any correction), or bake into a new"
            " action instead"
        )
    check_targets(items)
    check_key_values(obj, action, bones)
    times = np.concatenate([c.query_times for c in cons])
    unknowns = sum(3 * (c.chain_length + 1) for c in cons)
    estimate = costs.solve_estimate(
        plan, len(times), unknowns, max_iterations, float(times.max() - times.min())
    )
    limit = current_budget(obj)
    if not limit.allows(estimate):
        task = (
            f"Solving {plural(len(cons), 'constraint')} of"
            f" '{obj.name}' (up to {max_iterations} iterations)"
        )
        raise IKDError(
            costs.refusal(
                task,
                estimate,
                limit,
                settings_text(plan, fps),
                "up to",
                advice=advice(plan, estimate, limit),
            )
        )
