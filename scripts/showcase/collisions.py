"""Collisions on a Rigify human (IKD issue 21): a ponytail hanging down the back and a skirt of
short chains around the hips, all dynamic, against the body's capsules made by Body Colliders
from a procedural skin, in a breeze. The body walks: the hips sway, the thighs step forward and
back into the skirt, the head turns and tilts back, so the ponytail swings across the back and
is pressed onto it. The ponytail's tip is held where a rigid ponytail would be at one frame.

Every extra chain is a ``basic.copy_chain`` (its controls carry no constraints, so the solve
corrects their keys; see ``braid.py``)."""

from __future__ import annotations

import addon_utils
import bmesh
import bpy
import numpy as np
from mathutils import Vector

from scripts.scenes import empty_scene

from .common import Shot, add_constraint, add_sticks, key_pose, make_dynamic, rigify_generated

CONTACT = 30
END = 48
PONYTAIL = tuple("ponytail" if k == 0 else f"ponytail.{k:03d}" for k in range(6))
# Where the ponytail's bones end, from the back of the head down to the shoulder blades.
PONYTAIL_POINTS = (
    (0.0, 0.105, 1.87),
    (0.0, 0.15, 1.80),
    (0.0, 0.18, 1.72),
    (0.0, 0.19, 1.64),
    (0.0, 0.19, 1.56),
    (0.0, 0.185, 1.48),
    (0.0, 0.18, 1.40),
)
SKIRT_CHAINS = 8
SKIRT_BONES = 2
SKIRT = tuple(
    tuple(f"skirt{c}" if k == 0 else f"skirt{c}.{k:03d}" for k in range(SKIRT_BONES))
    for c in range(SKIRT_CHAINS)
)
PONYTAIL_RADIUS = 0.02
SKIRT_RADIUS = 0.015
# The skin's radius around each deform bone of the body (metres), which Body Colliders fits.
SKIN = {
    "DEF-spine": 0.13,
    "DEF-spine.001": 0.13,
    "DEF-spine.002": 0.13,
    "DEF-spine.003": 0.12,
    "DEF-spine.004": 0.055,
    "DEF-spine.005": 0.055,
    "DEF-spine.006": 0.1,
    "DEF-pelvis": 0.06,
    "DEF-breast": 0.05,
    "DEF-shoulder": 0.055,
    "DEF-upper_arm": 0.05,
    "DEF-forearm": 0.04,
    "DEF-hand": 0.03,
    "DEF-thigh": 0.08,
    "DEF-shin": 0.055,
    "DEF-foot": 0.04,
    "DEF-toe": 0.03,
}
# The deform bones drawn besides the skin: the ponytail and the skirt.
STICKS = ("DEF-ponytail", "DEF-skirt")
# The bones the pictures are framed on: the head, the shoulders, the knees, the ponytail.
FOCUS = (
    "DEF-spine",
    "DEF-spine.006",
    "DEF-shoulder.L",
    "DEF-shoulder.R",
    "DEF-thigh.L.001",
    "DEF-thigh.R.001",
    *(f"DEF-{name}" for name in PONYTAIL),
)


def _skirt_points(chain: int) -> list[Vector]:
    """A skirt chain's joints: from a ring around the hips down and out over the thighs (the
    body faces -Y)."""
    angle = 2.0 * np.pi * (chain + 0.5) / SKIRT_CHAINS
    rings = ((0.21, 0.2, 1.06), (0.25, 0.24, 0.9), (0.28, 0.27, 0.73))
    return [Vector((a * np.sin(angle), 0.04 - b * np.cos(angle), z)) for a, b, z in rings]


def _add_chain(metarig: bpy.types.Object, names, points, parent: str) -> None:
    bones = metarig.data.edit_bones
    previous = bones[parent]
    for k, name in enumerate(names):
        bone = bones.new(name)
        bone.head, bone.tail = Vector(points[k]), Vector(points[k + 1])
        bone.parent, bone.use_connect = previous, k > 0
        previous = bone


def generated_rig() -> bpy.types.Object:
    """The rig Rigify generates from the basic human metarig with the ponytail and the skirt
    chains (the metarig is removed)."""
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_basic_human_metarig_add()
    metarig = bpy.context.active_object
    bpy.ops.object.mode_set(mode="EDIT")
    _add_chain(metarig, PONYTAIL, PONYTAIL_POINTS, "spine.006")
    for c, names in enumerate(SKIRT):
        _add_chain(metarig, names, _skirt_points(c), "spine")
    bpy.ops.object.mode_set(mode="OBJECT")
    for names in (PONYTAIL, *SKIRT):
        metarig.pose.bones[names[0]].rigify_type = "basic.copy_chain"
    return rigify_generated(metarig, "CollisionsRig")


def _skin_radius(name: str) -> float | None:
    """The skin's radius around deform bone ``name`` (None: no skin): its own entry, else its
    limb's (``DEF-thigh.L.001`` has ``DEF-thigh``'s)."""
    if name in SKIN:
        return SKIN[name]
    return SKIN.get(name.removesuffix(".001").removesuffix(".L").removesuffix(".R"))


def add_skin(rig: bpy.types.Object, segments: int = 12, rings: int = 4) -> bpy.types.Object:
    """A body mesh: a tube of the ``SKIN`` radius around each deform bone of the body, weighted
    to it, bound to the rig by an Armature modifier (what Body Colliders fits)."""
    mesh = bpy.data.meshes.new("Body")
    body = bpy.data.objects.new("Body", mesh)
    bpy.context.scene.collection.objects.link(body)
    bm = bmesh.new()
    groups: list[tuple[str, list[int]]] = []
    for bone in rig.data.bones:
        radius = _skin_radius(bone.name) if bone.use_deform else None
        if radius is None:
            continue
        head, tail = np.array(bone.head_local), np.array(bone.tail_local)
        axis = (tail - head) / np.linalg.norm(tail - head)
        side = np.cross(axis, (1.0, 0.0, 0.0) if abs(axis[0]) < 0.9 else (0.0, 1.0, 0.0))
        side /= np.linalg.norm(side)
        other = np.cross(axis, side)
        first = len(bm.verts)
        for r in range(rings):
            centre = head + (tail - head) * r / (rings - 1)
            for s in range(segments):
                t = 2.0 * np.pi * s / segments
                bm.verts.new(centre + radius * (np.cos(t) * side + np.sin(t) * other))
        bm.verts.ensure_lookup_table()
        for end in (first, first + (rings - 1) * segments):
            bm.faces.new([bm.verts[end + s] for s in range(segments)])
        for r in range(rings - 1):
            for s in range(segments):
                a, b = first + r * segments + s, first + r * segments + (s + 1) % segments
                bm.faces.new([bm.verts[i] for i in (a, b, b + segments, a + segments)])
        groups.append((bone.name, list(range(first, len(bm.verts)))))
    bm.to_mesh(mesh)
    bm.free()
    for name, indices in groups:
        body.vertex_groups.new(name=name).add(indices, 1.0, "REPLACE")
    body.parent = rig
    body.modifiers.new("Armature", "ARMATURE").object = rig
    return body


def key_walk(rig: bpy.types.Object) -> None:
    """The body's keys over frames 0 to ``END``: the hips sway and bob, the legs (in FK) step,
    the head turns one way, tilts back and turns the other way; the ponytail and the skirt are
    keyed at rest at the first and last frame (the solve corrects keys)."""
    pose = rig.pose.bones
    for side in ("L", "R"):
        switch = pose[f"thigh_parent.{side}"]
        switch["IK_FK"] = 1.0
        switch.keyframe_insert('["IK_FK"]', frame=0, group=switch.name)
    for frame in range(0, END + 1, 6):
        phase = 2.0 * np.pi * frame / 24.0
        torso = pose["torso"]
        torso.location = (0.04 * np.sin(phase), 0.0, 0.015 * np.cos(2.0 * phase))
        torso.keyframe_insert("location", frame=frame, group="torso")
        step = 0.4 * np.sin(phase) if 0 < frame < END else 0.0
        key_pose(
            rig,
            frame,
            {
                "torso": (0.0, 0.0, 0.12 * np.sin(phase)),
                "thigh_fk.L": (step, 0.0, 0.0),
                "thigh_fk.R": (-step, 0.0, 0.0),
            },
        )
    head = ((0, 0.0, 0.0), (8, 0.0, 0.0), (18, 0.05, 0.45), (28, -0.35, 0.0), (38, 0.0, -0.45))
    for frame, tilt, turn in (*head, (END, 0.0, 0.0)):
        key_pose(rig, frame, {"head": (tilt, 0.0, turn)})
    rest = {name: (0.0, 0.0, 0.0) for name in (*PONYTAIL, *(b for c in SKIRT for b in c))}
    for frame in (0, END):
        key_pose(rig, frame, rest)


def add_breeze(strength: float = 0.15) -> bpy.types.Object:
    """A Wind blowing across the body from its left side, with some noise."""
    bpy.ops.object.effector_add(
        type="WIND", location=(1.0, 0.3, 1.3), rotation=(0.0, -0.5 * np.pi, 0.0)
    )
    wind = bpy.context.active_object
    wind.name = "Breeze"
    wind.field.strength, wind.field.noise, wind.field.seed = strength, 1.0, 3
    return wind


def build(small: bool = False) -> Shot:
    """The scene, its rig active; ``small``: frames 0 to 36 instead of 48."""
    scene = empty_scene()
    rig = generated_rig()
    add_skin(rig)
    key_walk(rig)
    make_dynamic(rig, PONYTAIL, frequency=3.0, damping=0.5)
    for names in SKIRT:
        make_dynamic(rig, names, frequency=3.0, damping=0.4)
    for name in PONYTAIL:  # hair: drag and an angle limit keep a deep chain from flailing
        settings = rig.pose.bones[name].ikd
        settings.drag, settings.angle_limit = 20.0, 0.5
        settings.collision_radius = PONYTAIL_RADIUS
    for names in SKIRT:
        for name in names:
            rig.pose.bones[name].ikd.collision_radius = SKIRT_RADIUS
    rig.ikd.auto_window = False
    rig.ikd.window = 12
    rig.ikd.use_force_fields = True
    add_breeze()
    bpy.context.view_layer.objects.active = rig
    if bpy.ops.ikd.body_colliders() != {"FINISHED"}:
        raise RuntimeError("Body Colliders found no skin on the rig")
    rig.ikd.collision_thickness = 0.03
    scene.frame_start, scene.frame_end = 0, CONTACT + 6 if small else END
    add_constraint(
        rig, "Ponytail tip where a rigid one would be", PONYTAIL[-1], "LOCATION", 12, 12.0, 6
    )
    add_sticks(
        rig,
        [b.name for b in rig.data.bones if b.name.startswith(STICKS)],
        radius=0.02,
    )
    return Shot(
        "collisions",
        "A Rigify ponytail and skirt against Body Colliders, in a breeze",
        [rig],
        ("CollisionsRig", PONYTAIL[-1]),
        CONTACT,
        view=(1.0, 0.2, 0.1),  # from the side: the ponytail against the back, the skirt
        focus=FOCUS,
    )
