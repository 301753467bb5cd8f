"""The simulation of an armature as its IKD settings ask: the rig, the plan (chains, windows,
rates), the simulator and the solver settings. Everything that simulates a rig builds it here."""

from __future__ import annotations

from dataclasses import dataclass, replace

import bpy
import numpy as np

from ...ikd_addon.dynamics.carried import carried_features, carrier_motion, without
from ...ikd_addon.dynamics.contacts import ContactSetup
from ...ikd_addon.dynamics.rig import Rig
from ...ikd_addon.dynamics.simulation import KDPlan, KDSettings, KDSimulator, make_plan
from ...ikd_addon.solver.solve import SolverSettings
from .colliders import carrier_bones, carriers, contact_setup
from .fields import scene_fields
from .scene_data import ActionTrajectory, build_rig, influencing_bones, ordered_bones, scene_fps


@dataclass
class ChainWindow:
    """A dynamic chain as the simulation runs it: its top bone, size, window and rate."""

    top: str
    bones: int
    window_frames: float
    substep_hz: float


def kd_settings(obj: bpy.types.Object, fps: float) -> KDSettings:
    s = obj.ikd
    return KDSettings(
        s.window / fps,
        s.substep_hz,
        auto_window=s.auto_window,
        echo_tolerance=s.echo_tolerance,
        frame_rate=fps,
    )


def rig_plan(obj: bpy.types.Object, fps: float, dynamic: set[str] | None = None) -> KDPlan:
    """The simulation plan of ``obj``'s rig (chains, windows, rates: not the keys);
    ``dynamic``: only these bones swing (None: every dynamic bone)."""
    return make_plan(build_rig(obj, None, dynamic=dynamic), kd_settings(obj, fps))


def reached_dynamic(obj: bpy.types.Object, bones: list[str]) -> set[str]:
    """The dynamic bones whose motion can reach ``bones``: every dynamic chain that holds one
    of them or one of their ancestors, whole (a chain's bones swing together). A solve
    simulates only these: the other chains cannot move what its constraints measure."""
    pose = obj.pose.bones
    top: dict[str, str] = {}  # dynamic bone -> its chain's top-most dynamic bone
    for bone in ordered_bones(obj):
        if pose[bone.name].ikd.dynamic:
            parent = bone.parent
            while parent is not None and parent.name not in top:
                parent = parent.parent
            top[bone.name] = top[parent.name] if parent is not None else bone.name
    tops: set[str] = set()
    for name in bones:
        bone = obj.data.bones.get(name)
        while bone is not None:
            if bone.name in top:
                tops.add(top[bone.name])
            bone = bone.parent
    return {name for name, chain in top.items() if chain in tops}


def carried_keys(obj: bpy.types.Object, fps: float) -> tuple[set[str], float]:
    """What places the colliders ``obj``'s dynamic bones carry: the bones whose keys move
    their carriers, and the longest window of the carriers' chains (seconds); none: (), 0."""
    carrying = carrier_bones(obj)
    if not carrying:
        return set(), 0.0
    dynamic = reached_dynamic(obj, carrying)
    return influencing_bones(obj, carrying, dynamic), rig_plan(obj, fps, dynamic).max_window


def longest_window(obj: bpy.types.Object, fps: float) -> float:
    """Seconds of keys before a frame that its KD pose reads: the longest chain window."""
    return rig_plan(obj, fps).max_window


def chain_windows(obj: bpy.types.Object, scene: bpy.types.Scene) -> list[ChainWindow]:
    """Each dynamic chain's window (frames) and substep rate, for the sidebar."""
    fps = scene_fps(scene)
    plan = rig_plan(obj, fps)
    out = []
    for chain in plan.chains:
        top = plan.rig.names[int(plan.structure.bones[chain.members[0]])]
        rate = 1.0 / chain.dt if chain.steps else 0.0
        out.append(ChainWindow(top, int(chain.members.size), chain.window * fps, rate))
    return out


def solver_settings(obj: bpy.types.Object) -> SolverSettings:
    s = obj.ikd
    return SolverSettings(
        tolerance_location=s.tolerance,
        tolerance_rotation=s.tolerance,
        tolerance_velocity=10.0 * s.tolerance,
        max_iterations=s.max_iterations,
        step_damping=s.step_damping,
        fps=scene_fps(bpy.context.scene),
    )


def _rig(
    obj: bpy.types.Object,
    trajectory: ActionTrajectory,
    uncorrectable: set[str] | None = None,
    dynamic: set[str] | None = None,
) -> Rig:
    rig = build_rig(obj, trajectory, uncorrectable, dynamic)
    if obj.ikd.use_force_fields:
        scene = bpy.context.scene
        reach = longest_window(obj, trajectory.fps) * trajectory.fps
        rig.force_fields = scene_fields(obj, scene.frame_start - reach, scene.frame_end + 1)
    return rig


def simulator(
    obj: bpy.types.Object,
    trajectory: ActionTrajectory,
    uncorrectable: set[str] | None = None,
    dynamic: set[str] | None = None,
) -> KDSimulator:
    """The simulator of ``obj``; ``uncorrectable`` bones count as unkeyed for the solver (no
    key can move them, so it corrects the next keyed bone up the chain instead); ``dynamic``:
    only these bones swing (None: every dynamic bone)."""
    rig = _rig(obj, trajectory, uncorrectable, dynamic)
    settings = kd_settings(obj, trajectory.fps)
    contact = None
    if obj.ikd.collision_collection is not None:
        first, last = collision_span(obj, trajectory, make_plan(rig, settings).max_window)
        contact = contact_setup(obj, first, last, trajectory.fps, (rig, trajectory))
    if contact is not None:
        contact = carried_as_shown(obj, trajectory, settings, contact)
    return KDSimulator(rig, settings, contact)


def carried_as_shown(
    obj: bpy.types.Object,
    trajectory: ActionTrajectory,
    settings: KDSettings,
    contact: ContactSetup,
) -> ContactSetup:
    """``contact`` with each collider a dynamic bone carries moved from where the keys put
    its carrier to where the dynamics do, frame by frame: a first simulation of the carriers'
    chains (whatever a solve restricts) among the other colliders gives their KD pose. Exact
    when no carried collider pushes a carrier's chain (docs/limits.md, "Colliders")."""
    bones = carriers(obj, contact.colliders)
    rows = np.array([c for c, bone in enumerate(bones) if bone], int)
    if not rows.size:
        return contact
    carrying = [bones[c] for c in rows]
    rig = _rig(obj, trajectory, dynamic=reached_dynamic(obj, carrying))
    others = without(contact.colliders, rows)
    alone = replace(contact, colliders=others, ignored=None) if others.count else None
    first_pass = KDSimulator(rig, settings, alone)
    frames = contact.colliders.first_frame + np.arange(len(contact.colliders.values))
    times = frames / contact.colliders.fps
    kd = first_pass.evaluate(trajectory, times)
    keyed = first_pass.kinematic().evaluate(trajectory, times)
    motion = carrier_motion(kd, keyed, np.array([rig.index(b) for b in carrying]))
    return replace(contact, colliders=carried_features(contact.colliders, rows, *motion))


def collision_span(
    obj: bpy.types.Object, trajectory: ActionTrajectory, window: float
) -> tuple[float, float]:
    """The frames the colliders are read over: the scene's range (and the trajectory's span),
    from one window before it; outside it a collider holds its first or last sample."""
    scene = bpy.context.scene
    first, last = float(scene.frame_start), float(scene.frame_end)
    if trajectory.span is not None:
        first, last = min(first, trajectory.span[0]), max(last, trajectory.span[1])
    return first - window * trajectory.fps - 2.0, last + 2.0
