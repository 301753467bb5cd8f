"""What every showcase scene shares: the shot description, bone sticks to render, the solve,
bake and measure step, and the summary row (needs bpy)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import bpy
import numpy as np

from scripts.batch import _solving
from scripts.scenes import add_armature, world_tail


@dataclass
class Shot:
    """A built scene: its armatures (constraints set), the bone whose path the pictures follow,
    the contact frame, and the side the still is seen from."""

    name: str
    title: str
    armatures: list[bpy.types.Object]
    effector: tuple[str, str]  # (armature name, bone)
    contact: int
    view: tuple[float, float, float] = (1.0, 0.0, 0.0)  # direction from the subject to the camera
    props: list[bpy.types.Object] = field(default_factory=list)
    focus: tuple[str, ...] = ()  # bones the still is framed on (empty: all of them)


@dataclass
class ShotResult:
    """Solve outcome of a shot, armature by armature, with the uncorrected bake kept."""

    shot: Shot
    constraints: int
    initial: dict[str, float]  # kind -> worst uncorrected error
    final: dict[str, float]  # kind -> worst re-read error after the solve
    iterations: int
    seconds: float
    statuses: list[str]
    histories: dict[str, list[float]]  # armature -> error per iteration
    unsolved: dict[str, str]  # armature -> name of the uncorrected KD bake
    baked: dict[str, str]  # armature -> name of the solved KD bake
    outcomes: dict[str, object] = field(default_factory=dict, repr=False)

    @property
    def converged(self) -> bool:
        return all(s == "CONVERGED" for s in self.statuses)


_UNITS = {"LOCATION": ("cm", 100.0), "POSE": ("deg", 180.0 / np.pi), "VELOCITY": ("cm/s", 100.0)}


def key_pose(obj: bpy.types.Object, frame: int, rotations: dict[str, tuple]) -> None:
    """Key the Euler rotations (radians) of the named bones at ``frame``."""
    for name, euler in rotations.items():
        pb = obj.pose.bones[name]
        pb.rotation_mode = "XYZ"
        pb.rotation_euler = euler
        pb.keyframe_insert("rotation_euler", frame=frame, group=name)


def keyed_arm(
    name: str, bones: tuple[tuple[str, float], ...], keys: tuple[tuple[int, dict], ...]
) -> bpy.types.Object:
    """An arm of ``bones`` ((name, length), each the child of the one before) along +Y at
    shoulder height, keyed with the Euler poses of ``keys`` ((frame, rotations))."""
    spec, y, parent = [], 0.0, None
    for bone, length in bones:
        spec.append((bone, parent, (0.0, y, 1.3), (0.0, y + length, 1.3)))
        y, parent = y + length, bone
    obj = add_armature(name, spec)
    for frame, pose in keys:
        key_pose(obj, frame, pose)
    return obj


def make_dynamic(
    obj: bpy.types.Object, bones, frequency: float, damping: float, gravity: float = 0.0
) -> None:
    for name in bones:
        settings = obj.pose.bones[name].ikd
        settings.dynamic = True
        settings.frequency, settings.damping_ratio, settings.gravity_factor = (
            frequency,
            damping,
            gravity,
        )


def add_constraint(
    obj: bpy.types.Object,
    name: str,
    bone: str,
    kind: str,
    frame: float,
    width: float,
    chain: int,
    target: bpy.types.Object | None = None,
) -> bpy.types.PropertyGroup:
    item = obj.ikd.constraints.add()
    item.name, item.bone, item.kind, item.frame = name, bone, kind, float(frame)
    item.width, item.chain_length, item.target = float(width), chain, target
    return item


def stick_mesh(name: str, length: float, radius: float) -> bpy.types.Mesh:
    """A tapered four-sided stick along +Y from 0 to ``length`` (a bone's own axis)."""
    r0, r1 = radius, radius * 0.45
    verts = [
        (-r0, 0.0, -r0),
        (r0, 0.0, -r0),
        (r0, 0.0, r0),
        (-r0, 0.0, r0),
        (-r1, length, -r1),
        (r1, length, -r1),
        (r1, length, r1),
        (-r1, length, r1),
    ]
    faces = [(0, 1, 2, 3), (7, 6, 5, 4), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    return mesh


def add_sticks(obj: bpy.types.Object, bones=None, radius: float = 0.02) -> None:
    """A stick mesh per bone, bone-parented, so Workbench renders what the bones do."""
    names = bones if bones is not None else [b.name for b in obj.data.bones]
    for name in names:
        bone = obj.data.bones[name]
        stick = bpy.data.objects.new(
            f"{obj.name}.{name}.stick",
            stick_mesh(f"{name}.stick", bone.length, min(radius, 0.25 * bone.length)),
        )
        bpy.context.scene.collection.objects.link(stick)
        stick.parent = obj
        stick.parent_type = "BONE"
        stick.parent_bone = name
        # Bone parenting puts the child at the bone's tail; the stick starts at its head.
        stick.matrix_parent_inverse = np.eye(4).tolist()
        stick.location = (0.0, -bone.length, 0.0)


def add_box(name: str, location, size) -> bpy.types.Object:
    """A box mesh (props: buttons, a panel, a cup) at ``location`` with half sizes ``size``."""
    sx, sy, sz = size
    verts = [(x * sx, y * sy, z * sz) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    obj.location = location
    bpy.context.scene.collection.objects.link(obj)
    return obj


def rigify_generated(metarig: bpy.types.Object, name: str) -> bpy.types.Object:
    """The rig Rigify generates from ``metarig``, named ``name``, active and alone selected
    (the metarig is removed)."""
    bpy.ops.pose.rigify_generate()
    rig = next(o for o in bpy.data.objects if o.type == "ARMATURE" and o is not metarig)
    bpy.data.objects.remove(metarig)
    bpy.ops.object.select_all(action="DESELECT")
    bpy.context.view_layer.objects.active = rig
    rig.select_set(True)
    rig.name = name
    return rig


def tail_at(obj: bpy.types.Object, bone: str, frame: int) -> np.ndarray:
    bpy.context.scene.frame_set(frame)
    return world_tail(obj, bone)


def solve_shot(shot: Shot) -> ShotResult:
    """Bake the uncorrected KD motion, solve every armature, bake the solved motion."""
    solving, baking = _solving()
    scene = bpy.context.scene
    initial: dict[str, float] = {}
    final: dict[str, float] = {}
    statuses, iterations, seconds, count = [], 0, 0.0, 0
    histories, unsolved, baked, outcomes = {}, {}, {}, {}
    for obj in shot.armatures:
        bpy.context.view_layer.objects.active = obj
        source = obj.animation_data.action
        unsolved[obj.name] = baking.bake_armature(
            obj, scene, name=source.name + ".KD_unsolved"
        ).name
        started = time.perf_counter()
        outcome = solving.solve_armature(obj, bpy.context)
        seconds += time.perf_counter() - started
        baked[obj.name] = baking.bake_armature(obj, scene).name
        outcomes[obj.name] = outcome
        histories[obj.name] = list(outcome.report.error_history)
        iterations = max(iterations, outcome.report.iterations)
        for result, error in zip(outcome.report.results, outcome.reread_errors, strict=True):
            kind = result.constraint.kind
            initial[kind] = max(initial.get(kind, 0.0), float(result.initial_error))
            final[kind] = max(final.get(kind, 0.0), float(error))
            count += 1
        statuses += [item.status for item in obj.ikd.constraints if item.enabled]
    return ShotResult(
        shot,
        count,
        initial,
        final,
        iterations,
        seconds,
        statuses,
        histories,
        unsolved,
        baked,
        outcomes,
    )


def errors_text(errors: dict[str, float], precision: str = ".2f") -> str:
    return ", ".join(
        f"{errors[k] * _UNITS[k][1]:{precision}} {_UNITS[k][0]}"
        for k in ("LOCATION", "POSE", "VELOCITY")
        if k in errors
    )


TABLE_HEADER = (
    f"{'scene':<16} {'constraints':>11}  {'uncorrected miss':<22} "
    f"{'final error':<26} {'iters':>5} {'time (s)':>8}  status"
)


def table_row(result: ShotResult) -> str:
    status = "CONVERGED" if result.converged else "/".join(sorted(set(result.statuses)))
    return (
        f"{result.shot.name:<16} {result.constraints:>11}  "
        f"{errors_text(result.initial):<22} {errors_text(result.final, '.2e'):<26} "
        f"{result.iterations:>5} {result.seconds:>8.2f}  {status}"
    )
