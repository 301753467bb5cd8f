"""A braid on a rig generated from Rigify's human metarig: a ``basic.copy_chain`` chain behind
the head, its controls dynamic and keyed at rest (the solve corrects keys, and a passive chain's
ancestors here follow Rigify's constraints), swinging as the head nods; its tip is held where
a rigid braid would be at one frame.

(A ``limbs.simple_tentacle`` ponytail is refused by the solve: its controls carry Copy
Rotation constraints. ``basic.copy_chain`` controls carry none.)"""

from __future__ import annotations

import addon_utils
import bpy
from mathutils import Vector

from scripts.scenes import empty_scene

from .common import Shot, add_constraint, add_sticks, key_pose, make_dynamic, rigify_generated

CONTACT = 24
BRAID = tuple("braid" if k == 0 else f"braid.{k:03d}" for k in range(4))
# The deform bones drawn: the spine up to the head, the shoulders and upper arms, the braid.
STICKS = ("DEF-spine", "DEF-shoulder", "DEF-upper_arm", "DEF-braid")
# The bones the pictures are framed on: the head, the shoulders and the braid.
FOCUS = (
    "DEF-spine.003",
    "DEF-spine.006",
    "DEF-shoulder.L",
    "DEF-shoulder.R",
    *(f"DEF-{name}" for name in BRAID),
)
# (frame, Euler of the head control): a nod that settles.
KEYS = (
    (0, (0.0, 0.0, 0.0)),
    (6, (0.0, 0.0, 0.0)),
    (14, (0.45, 0.0, 0.1)),
    (24, (-0.35, 0.0, -0.1)),
    (34, (0.2, 0.0, 0.0)),
    (44, (0.0, 0.0, 0.0)),
)


def _metarig_with_braid() -> bpy.types.Object:
    """Rigify's basic human metarig with a four-bone braid behind the head."""
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_basic_human_metarig_add()
    metarig = bpy.context.active_object
    bpy.ops.object.mode_set(mode="EDIT")
    bones = metarig.data.edit_bones
    parent = bones["spine.006"]
    start = parent.head + (parent.tail - parent.head) * 0.6 + Vector((0.0, 0.1, 0.0))
    for k, name in enumerate(BRAID):
        bone = bones.new(name)
        bone.head, bone.tail = start, start + Vector((0.0, 0.03 - 0.01 * k, -0.075))
        bone.parent, bone.use_connect = parent, k > 0
        parent, start = bone, bone.tail
    bpy.ops.object.mode_set(mode="OBJECT")
    metarig.pose.bones[BRAID[0]].rigify_type = "basic.copy_chain"
    return metarig


def generated_rig() -> bpy.types.Object:
    """The rig Rigify generates from the metarig with the braid (the metarig is removed)."""
    metarig = _metarig_with_braid()
    return rigify_generated(metarig, "BraidRig")


def add_head_ball(rig: bpy.types.Object, radius: float = 0.1) -> None:
    """A ball on the head's deform bone, so the braid hangs from a head, not from a stick."""
    import bmesh

    mesh = bpy.data.meshes.new("HeadBall")
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=24, v_segments=12, radius=radius)
    bm.to_mesh(mesh)
    bm.free()
    ball = bpy.data.objects.new("HeadBall", mesh)
    bpy.context.scene.collection.objects.link(ball)
    bone = rig.data.bones["DEF-spine.006"]
    ball.parent, ball.parent_type, ball.parent_bone = rig, "BONE", bone.name
    # Bone parenting puts the child at the bone's tail; the ball sits at 60% of its length.
    ball.matrix_parent_inverse = ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1))
    ball.location = (0.0, -0.4 * bone.length, 0.0)


def build(small: bool = False) -> Shot:
    scene = empty_scene()
    rig = generated_rig()
    for frame, euler in KEYS:
        key_pose(rig, frame, {"head": euler})
    rest = {name: (0.0, 0.0, 0.0) for name in BRAID}
    for frame in (KEYS[0][0], KEYS[-1][0]):
        key_pose(rig, frame, rest)
    make_dynamic(rig, BRAID, frequency=4.0, damping=0.35)
    rig.ikd.auto_window = False
    rig.ikd.window = 16
    scene.frame_start, scene.frame_end = 0, CONTACT + 6 if small else 48
    add_constraint(
        rig, "Braid tip where a rigid braid would be", BRAID[-1], "LOCATION", CONTACT, 12.0, 4
    )
    add_head_ball(rig)
    add_sticks(rig, [b.name for b in rig.data.bones if b.name.startswith(STICKS)], radius=0.03)
    return Shot(
        "braid",
        "A Rigify braid (basic.copy_chain) on a nodding head",
        [rig],
        ("BraidRig", BRAID[-1]),
        CONTACT,
        view=(1.0, 0.2, 0.15),  # from the side: the braid swings across the picture
        focus=FOCUS,
    )
