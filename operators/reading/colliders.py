"""An armature's colliders as Blender plays them: the objects of its collision collection,
sampled frame by frame (their keys, parents and constraints) into the core's ``Colliders``.

Empties displayed as ``SPHERE`` are spheres (ellipsoids when scaled unevenly); the deform bones
of an armature are capsules with their envelope radii; meshes and Empties displayed as plain axes,
arrows, a single arrow or a circle are planes through their origin, free on their local +Z
side. Each collider's ``Object.ikd`` gives its ``collision_kind`` (outside or inside),
``collision_thickness`` and ``collision_friction`` (docs/blender_api.md, "Colliders").
"""

from __future__ import annotations

import bpy
import numpy as np

from ...ikd_addon.dynamics.colliders import CAPSULE, FEATURES, PLANE, SPHERE, Colliders, fit_radii
from ...ikd_addon.dynamics.contacts import ContactSetup, chain_reach, keyed_speed
from ...ikd_addon.dynamics.rig import Rig
from ...ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from ..preview.engine import visiting_frames
from .rig_words import control_of, is_rigify
from .scene_data import ActionTrajectory, ordered_bones

_PLANE_EMPTIES = {"PLAIN_AXES", "ARROWS", "SINGLE_ARROW", "CIRCLE"}


def _shape(obj: bpy.types.Object) -> str | None:
    if obj.type == "EMPTY":
        if obj.empty_display_type == "SPHERE":
            return SPHERE
        return PLANE if obj.empty_display_type in _PLANE_EMPTIES else None
    if obj.type == "MESH":
        return PLANE
    if obj.type == "ARMATURE":
        return CAPSULE
    return None


def _capsule_bones(collider: bpy.types.Object, armature: bpy.types.Object) -> list[str]:
    """The bones of ``collider`` that collide: its deform bones (a rig's controls and
    mechanism bones do not), except on the simulated armature itself its dynamic bones (on a
    Rigify rig, the deform bones whose control is dynamic: they follow it) and the bones a
    dynamic bone hangs from (its head is in them)."""
    names = [b.name for b in ordered_bones(collider) if b.use_deform]
    if collider != armature:
        return names
    pose = collider.pose.bones
    rigify = is_rigify(collider)
    skip = {
        n
        for n in names
        if pose[n].ikd.dynamic
        or (rigify and (c := control_of(collider, n)) is not None and pose[c].ikd.dynamic)
    }
    skip |= {pose[n].parent.name for n in list(skip) if pose[n].parent is not None}
    return [n for n in names if n not in skip]


def _features(obj: bpy.types.Object, shape: str, bones: list[str]) -> np.ndarray:
    """This frame's features [n, 12] of one object (one row per capsule bone)."""
    world = np.array(obj.matrix_world)
    if shape == SPHERE:
        m = world[:3, :3] * obj.empty_display_size
        row = np.zeros(FEATURES)
        row[0:3] = world[:3, 3]
        row[3:12] = np.linalg.inv(m).ravel()
        return row[None]
    if shape == PLANE:
        row = np.zeros(FEATURES)
        row[0:3] = world[:3, 3]
        normal = world[:3, 2]
        row[3:6] = normal / max(float(np.linalg.norm(normal)), 1e-12)
        return row[None]
    rows = np.zeros((len(bones), FEATURES))
    for k, name in enumerate(bones):
        pb = obj.pose.bones[name]
        rows[k, 0:3] = (obj.matrix_world @ pb.head)[:]
        rows[k, 3:6] = (obj.matrix_world @ pb.tail)[:]
    return rows


def _moves(obj: bpy.types.Object) -> bool:
    """Whether anything can move the object between frames (then it is read every frame)."""
    while obj is not None:
        if obj.animation_data is not None or len(obj.constraints) or obj.type == "ARMATURE":
            return True
        obj = obj.parent
    return False


def read_colliders(
    armature: bpy.types.Object, first: float, last: float, fps: float, now: bool = False
) -> Colliders | None:
    """The colliders of ``armature`` sampled on the whole frames from ``first`` to ``last``
    (None: no collection, or nothing in it collides); ``now``: only where they are at the
    current frame, without changing it (what the overlay draws)."""
    collection = armature.ikd.collision_collection
    if collection is None:
        return None
    found: list[tuple[bpy.types.Object, str, list[str]]] = []
    for obj in collection.all_objects:
        shape = _shape(obj)
        if shape is None:
            continue
        bones = _capsule_bones(obj, armature) if shape == CAPSULE else []
        if shape != CAPSULE or bones:
            found.append((obj, shape, bones))
    if not found:
        return None
    names, kinds, inside, thickness, friction, r_head, r_tail = [], [], [], [], [], [], []
    for obj, shape, bones in found:
        scale = float(np.mean(obj.matrix_world.to_scale()))
        for name in bones or [""]:
            names.append(f"{obj.name}:{name}" if name else obj.name)
            kinds.append(shape)
            inside.append(obj.ikd.collision_kind == "INSIDE")
            thickness.append(obj.ikd.collision_thickness)
            friction.append(obj.ikd.collision_friction)
            bone = obj.data.bones[name] if name else None
            r_head.append(bone.head_radius * scale if bone else 0.0)
            r_tail.append(bone.tail_radius * scale if bone else 0.0)
    moving = not now and any(_moves(obj) for obj, _, _ in found)
    frames = np.arange(np.floor(first), np.ceil(last) + 1.0) if moving else np.array([first])
    values = np.empty((len(frames), len(names), FEATURES))
    scene = bpy.context.scene

    def read(k: int) -> None:
        values[k] = np.concatenate([_features(obj, s, b) for obj, s, b in found])

    if moving:
        with visiting_frames(scene):
            for k, frame in enumerate(frames):
                scene.frame_set(int(frame))
                read(k)
    else:
        read(0)
    return Colliders(
        tuple(names),
        tuple(kinds),
        np.array(inside, bool),
        np.array(thickness, float),
        np.array(friction, float),
        np.array(r_head, float),
        np.array(r_tail, float),
        float(frames[0]),
        fps,
        values,
    )


def bones_keyed_speed(
    rig: Rig,
    trajectory: ActionTrajectory,
    names: list[str],
    first: float,
    last: float,
) -> float:
    """``keyed_speed`` of the bones ``names`` of ``rig``, from their keyed pose on the whole
    frames from ``first`` to ``last``."""
    frames = np.arange(np.floor(first), np.ceil(last) + 1.0)
    pose = KDSimulator(rig, KDSettings(0.0)).evaluate(trajectory, frames / trajectory.fps)
    rows = [rig.index(n) for n in names]
    reach = chain_reach(rig.parents, rig.dynamic, rig.length * rig.world_scale)[rows]
    heads, tails = pose.world_head[:, rows], pose.world_tail[:, rows]
    return keyed_speed(heads, tails, reach, trajectory.fps)


def contact_setup(
    armature: bpy.types.Object,
    first: float,
    last: float,
    fps: float,
    keyed: tuple[Rig, ActionTrajectory] | None = None,
) -> ContactSetup | None:
    """What collides with ``armature``'s dynamic bones over frames ``first`` to ``last``
    (None: nothing). With the ``keyed`` rig and its keys (and Speed from Keys on), the bones'
    speed is the larger of the armature's Collision Speed and how fast the keys move them
    (``bones_keyed_speed``); else the Collision Speed."""
    bones = ordered_bones(armature)
    radius = np.array([armature.pose.bones[b.name].ikd.collision_radius for b in bones])
    if not np.any(radius > 0.0):
        return None
    colliders = read_colliders(armature, first, last, fps)
    if colliders is None:
        return None
    speed = armature.ikd.collision_speed
    if keyed is not None and armature.ikd.collision_speed_from_keys:
        names = [b.name for b, r in zip(bones, radius, strict=True) if r > 0.0]
        speed = max(speed, bones_keyed_speed(*keyed, names, first, last))
    return ContactSetup(colliders, radius, speed, ignored_pairs(armature, colliders))


def _carrier(obj: bpy.types.Object, armature: bpy.types.Object) -> str:
    """The bone of ``armature`` that ``obj`` is parented to, itself or through its parents
    ("" if none)."""
    while obj is not None:
        if obj.parent == armature and obj.parent_type == "BONE":
            return obj.parent_bone
        obj = obj.parent
    return ""


def _dynamic_chain(armature: bpy.types.Object, bone: str) -> set[str]:
    """The dynamic bones of the chain that moves ``bone`` (empty if no dynamic bone does):
    from the top of the dynamic run above it, every dynamic bone hanging from it."""
    pose = armature.pose.bones
    top = None
    pb = pose.get(bone)
    while pb is not None:
        if pb.ikd.dynamic:
            top = pb
        elif top is not None:
            break
        pb = pb.parent
    if top is None:
        return set()
    chain, todo = set(), [top]
    while todo:
        pb = todo.pop()
        chain.add(pb.name)
        todo += [c for c in pb.children if c.ikd.dynamic]
    return chain


def carriers(armature: bpy.types.Object, colliders: Colliders) -> list[str]:
    """The bone of ``armature`` that carries each collider where a dynamic bone moves it
    (itself or one above it; "" where none does): the collider is read where the keys put
    that bone, and ``kd_setup`` moves it to where the dynamics put it."""
    out = []
    for name in colliders.names:
        obj = bpy.data.objects.get(name) or bpy.data.objects.get(name.rsplit(":", 1)[0])
        carrier = "" if obj is None or obj == armature else _carrier(obj, armature)
        out.append(carrier if _dynamic_chain(armature, carrier) else "")
    return out


def carrier_bones(armature: bpy.types.Object) -> list[str]:
    """The bones of ``armature`` that carry a collider of its collection where a dynamic bone
    moves it (``carriers``, read without a frame change: what a solve must read the keys of)."""
    collection = armature.ikd.collision_collection
    if collection is None:
        return []
    found = {
        _carrier(obj, armature)
        for obj in collection.all_objects
        if obj != armature and _shape(obj) is not None
    }
    return sorted(b for b in found if b and _dynamic_chain(armature, b))


def ignored_pairs(armature: bpy.types.Object, colliders: Colliders) -> np.ndarray | None:
    """[C, B] (bones parents first): a collider carried by a dynamic bone of ``armature``
    never touches the bones of that bone's chain (its own chain would otherwise push it, and
    be pushed by it, at every step); other chains meet it where its carrier is shown."""
    order = [b.name for b in ordered_bones(armature)]
    ignored = np.zeros((colliders.count, len(order)), bool)
    for c, carrier in enumerate(carriers(armature, colliders)):
        if carrier:
            chain = _dynamic_chain(armature, carrier)
            ignored[c] = [b in chain for b in order]
    return ignored if ignored.any() else None


def body_radii(armature: bpy.types.Object) -> dict[str, tuple[float, float]]:
    """Envelope radii (armature units) for the deform bones of ``armature`` that a body can
    collide with, from the rest positions of the skin the bones move most (weight at least
    0.5) in every mesh an Armature modifier binds to it; bones without such skin are left
    out."""
    keep = set(_capsule_bones(armature, armature))
    to_armature = np.array(armature.matrix_world.inverted())
    points: dict[str, list[np.ndarray]] = {}
    for mesh in bpy.data.objects:
        if mesh.type != "MESH" or not any(
            m.type == "ARMATURE" and m.object == armature for m in mesh.modifiers
        ):
            continue
        matrix = to_armature @ np.array(mesh.matrix_world)
        groups = {g.index: g.name for g in mesh.vertex_groups if g.name in keep}
        if not groups:
            continue
        co = np.empty(len(mesh.data.vertices) * 3)
        mesh.data.vertices.foreach_get("co", co)
        co = co.reshape(-1, 3) @ matrix[:3, :3].T + matrix[:3, 3]
        for v in mesh.data.vertices:
            for g in v.groups:
                if g.weight >= 0.5 and g.group in groups:
                    points.setdefault(groups[g.group], []).append(co[v.index])
    out = {}
    for name, found in points.items():
        bone = armature.data.bones[name]
        out[name] = fit_radii(np.array(found), np.array(bone.head_local), np.array(bone.tail_local))
    return out
