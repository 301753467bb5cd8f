"""IKD settings stored in the .blend: ``Object.ikd``, ``PoseBone.ikd``, ``Action.ikd``.

The names are a contract other scripts rely on (docs/contract.md); tooltips speak the
animator's language.
"""

from __future__ import annotations

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..preview import bones as preview
from ..preview import shapes as shape_preview
from .markers import follow_marker
from .shape_properties import IKD_PG_shape_key

KIND_ITEMS = (
    ("POSE", "Pose", "The dynamic bone reaches its keyed rotation at this frame (money shot)"),
    ("LOCATION", "Location", "The bone's tip reaches the target position at this frame"),
    ("VELOCITY", "Velocity", "The bone's tip moves with the target velocity (default: stops)"),
    (
        "SHAPE",
        "Shape Key",
        "The dynamic shape key reaches its keyed value (or the target value) at this frame",
    ),
)
SHAPE_ITEMS = (
    ("POLY", "Smooth", "Polynomial bell (1 - s^2)^3: smooth and compact"),
    ("GAUSS", "Gaussian", "Gaussian bell truncated at the width: a softer shoulder"),
)
STATUS_ITEMS = (
    ("NONE", "Not Solved", "Not solved yet"),
    ("CONVERGED", "Converged", "The target is met within the tolerance"),
    ("UNREACHABLE", "Unreachable", "The closest approach is kept; the target cannot be met"),
    ("FAILED", "Failed", "The solve failed; the keys were left untouched"),
)


def _settings_changed(self, context) -> None:
    preview.invalidate()
    shape_preview.invalidate()


def _target_changed(self, context) -> None:
    self.target_name = self.target.name if self.target is not None else ""


def _preview_toggled(self, context) -> None:
    if self.id_data.type == "MESH":
        shape_preview.on_toggle(self.id_data)
    else:
        preview.on_toggle(self.id_data)


def _marker_changed(self, context) -> None:
    follow_marker(self, context.scene if context else bpy.context.scene)


class IKD_PG_bone(bpy.types.PropertyGroup):
    """Per pose bone dynamics."""

    dynamic: BoolProperty(
        name="Dynamic",
        description="Give this bone secondary motion: it lags, follows through and settles",
        default=False,
        update=_settings_changed,
    )
    frequency: FloatProperty(
        name="Frequency",
        description="How fast the bone springs back to its keyed pose (cycles per second)."
        " Lower is looser",
        default=3.0,
        min=0.01,
        soft_max=20.0,
        unit="NONE",
        update=_settings_changed,
    )
    damping_ratio: FloatProperty(
        name="Damping",
        description="How quickly the wobble dies out: 0 rings forever, 1 settles without"
        " overshoot",
        default=0.5,
        min=0.0,
        soft_max=2.0,
        update=_settings_changed,
    )
    gravity_factor: FloatProperty(
        name="Gravity",
        description="How much gravity pulls the bone down (0 = weightless)",
        default=1.0,
        soft_min=0.0,
        soft_max=2.0,
        update=_settings_changed,
    )
    # The animator's static rotation of a dynamic bone, kept from the first time IKD or a bake
    # it made could write the bone; and what IKD or an action last put there, to tell a
    # leftover from the animator's edit (reading.static_pose).
    static_kept: BoolProperty(
        name="Static Pose Kept",
        description="IKD keeps the animator's static rotation of this bone",
        default=False,
        options={"HIDDEN"},
    )
    static_rotation: FloatVectorProperty(
        name="Static Rotation",
        description="The animator's rotation of the unkeyed channels (local, in its mode)",
        size=4,
        options={"HIDDEN"},
    )
    static_mode: StringProperty(
        name="Static Rotation Mode",
        description="The rotation mode the static rotation is kept in",
        options={"HIDDEN"},
    )
    shown_kept: BoolProperty(
        name="Shown Pose Kept",
        description="The rotation IKD last showed in this bone is saved",
        default=False,
        options={"HIDDEN"},
    )
    shown_rotation: FloatVectorProperty(
        name="Shown Rotation",
        description="The rotation IKD or a bake last put into the bone (local)",
        size=4,
        options={"HIDDEN"},
    )
    collision_radius: FloatProperty(
        name="Collision Radius",
        description="Make this dynamic bone a capsule of this radius from its head to its tail"
        " that the armature's colliders push away (metres; 0: it passes through them)",
        default=0.0,
        min=0.0,
        soft_max=0.5,
        unit="LENGTH",
        update=_settings_changed,
    )
    angle_limit: FloatProperty(
        name="Angle Limit",
        description="How far the bone may swing from its keyed direction (a cone; it stiffens"
        " smoothly from half this angle on). 0 = no limit",
        default=0.0,
        min=0.0,
        max=3.14159,
        subtype="ANGLE",
        update=_settings_changed,
    )
    drag: FloatProperty(
        name="Drag",
        description="Air drag on the bone's swing relative to the world (per second): calms"
        " long hair and tail chains. 0 = none",
        default=0.0,
        min=0.0,
        soft_max=60.0,
        update=_settings_changed,
    )
    wind_factor: FloatProperty(
        name="Wind Factor",
        description="How much the scene's force fields push this bone (with Force Fields on"
        " for the armature)",
        default=1.0,
        soft_min=0.0,
        soft_max=2.0,
        update=_settings_changed,
    )


class IKD_PG_constraint(bpy.types.PropertyGroup):
    """One IKD constraint and its last result."""

    name: StringProperty(name="Name", description="The constraint's name", default="Constraint")
    enabled: BoolProperty(name="Enabled", description="Solve this constraint", default=True)
    bone: StringProperty(name="Bone", description="The bone that must hit the target")
    kind: EnumProperty(
        name="Kind",
        description="What the constraint asks of the bone at its frame: a pose, a tip"
        " location or a tip velocity",
        items=KIND_ITEMS,
        default="LOCATION",
    )
    frame: FloatProperty(name="Frame", description="The frame where the target must be met")
    width: FloatProperty(
        name="Width",
        description="How many frames before the target the correction starts easing in",
        default=8.0,
        min=0.001,
        soft_min=1.0,
        soft_max=48.0,
    )
    width_after: FloatProperty(
        name="Width After",
        description="How many frames the correction takes to release after the target"
        " (0 = same as Width)",
        default=0.0,
        min=0.0,
        soft_max=48.0,
    )
    shape: EnumProperty(
        name="Shape",
        description="How the correction eases in and out around the frame",
        items=SHAPE_ITEMS,
        default="POLY",
    )
    chain_length: IntProperty(
        name="Chain",
        description="How many keyed parent bones may be adjusted too (0 = only this bone)",
        default=2,
        min=0,
        soft_max=8,
    )
    target: PointerProperty(
        name="Target",
        type=bpy.types.Object,
        description="Object whose position is the target (empty: stored location or the keyed"
        " position)",
        update=_target_changed,
    )
    # The target's name when it was set: a deleted target reads None, and the solve names it.
    target_name: StringProperty(
        name="Target Name",
        description="The name of the target object (kept while the object is renamed)",
        options={"HIDDEN"},
    )
    use_target_location: BoolProperty(
        name="Use Stored Location",
        description="Use the stored location below instead of where the keys put the tip",
        default=False,
    )
    target_location: FloatVectorProperty(
        name="Target Location",
        description="Where the bone's tip must be at the frame, in world space (scene units)",
        size=3,
        subtype="TRANSLATION",
    )
    target_velocity: FloatVectorProperty(
        name="Target Velocity",
        description="The velocity the bone's tip must have at the frame, in world space"
        " (scene units per second; zero: the tip stops)",
        size=3,
        subtype="VELOCITY",
    )
    marker: StringProperty(
        name="Marker",
        description="A timeline marker whose frame this constraint follows"
        " (drag the marker to move the constraint in time; empty: the frame above)",
        default="",
        update=_marker_changed,
    )
    shape_key: StringProperty(
        name="Shape Key",
        description="The dynamic shape key that must reach its value (SHAPE constraints)",
    )
    use_target_value: BoolProperty(
        name="Use Target Value",
        description="Reach the target value below instead of the keyed value (SHAPE)",
        default=False,
    )
    target_value: FloatProperty(
        name="Target Value",
        description="The shape key value to reach at this frame (SHAPE)",
        default=1.0,
    )
    status: EnumProperty(
        name="Status",
        description="The outcome of the last solve or refusal",
        items=STATUS_ITEMS,
        default="NONE",
    )
    error: FloatProperty(
        name="Error",
        description="Distance to the target after the last solve (m, rad or m/s)",
        default=0.0,
    )
    iterations: IntProperty(
        name="Iterations", description="Solver steps the last solve took", default=0
    )
    message: StringProperty(
        name="Message",
        description="What the last solve says about an unmet target, and what to try",
        default="",
    )
    error_history: StringProperty(
        name="Error History",
        description="The last solve's error per iteration (JSON list,"
        " in the constraint's units)",
        default="[]",
    )


class IKD_PG_settings(bpy.types.PropertyGroup):
    """Per object settings and constraints (armatures; meshes use ``shape_keys`` and
    ``constraints``, and the window settings)."""

    auto_window: BoolProperty(
        name="Automatic Window",
        description="Give each dynamic chain the shortest window that keeps the echo of a"
        " sudden key change below the Echo Tolerance, from the chain's own depth, frequencies"
        " and damping (deep, loose chains need long windows)",
        default=True,
        update=_settings_changed,
    )
    echo_tolerance: FloatProperty(
        name="Echo Tolerance",
        description="How much of a chain tip's response to a sudden key change a window may"
        " forget (0.02 = 2%); smaller means longer windows",
        default=0.02,
        min=0.001,
        max=0.5,
        precision=3,
        update=_settings_changed,
    )
    window: IntProperty(
        name="Window",
        description="How many frames of the past each frame's dynamics looks at, when the"
        " window is not automatic. Keep it at least 3 / (damping x 2 pi x frequency) seconds"
        " for one bone (chains need more), or an echo of sudden key changes can show one"
        " window later",
        default=8,
        min=0,
        soft_max=96,
        update=_settings_changed,
    )
    substep_hz: FloatProperty(
        name="Substeps",
        description="Simulation steps per second; 0 picks each chain's rate from its stiffness"
        " (accurate to about 0.2% of the dynamic motion)",
        default=0.0,
        min=0.0,
        soft_max=2000.0,
        update=_settings_changed,
    )
    tolerance: FloatProperty(
        name="Tolerance",
        description="How close is close enough (metres for location, radians for pose; ten"
        " times this in m/s for velocity)",
        default=1e-4,
        min=1e-9,
        soft_max=0.01,
        precision=6,
    )
    max_iterations: IntProperty(
        name="Max Iterations",
        description="How many solver steps a solve may take before it keeps the closest"
        " result it found",
        default=10,
        min=1,
        soft_max=50,
    )
    time_budget: FloatProperty(
        name="Time Budget",
        description="The longest a solve, a bake or the preview of this armature may take"
        " before IKD refuses its settings as a slip (seconds; 0: no limit). Raise it for a"
        " big rig whose solve is worth the wait",
        default=60.0,
        min=0.0,
        soft_max=600.0,
    )
    step_damping: FloatProperty(
        name="Step Damping",
        description="Fraction of each solver step taken (1 = full steps with line search;"
        " the IKD paper used 0.8)",
        default=1.0,
        min=0.05,
        max=1.0,
    )
    live_preview: BoolProperty(
        name="Live Preview",
        description="Show the dynamic motion in the viewport at every frame, however you get"
        " there (nothing is written into the action)",
        default=False,
        update=_preview_toggled,
    )
    show_overlay: BoolProperty(
        name="Show Paths",
        description="Draw each constrained bone's path in the viewport: keyed (grey), dynamic"
        " before the solve (orange) and after it (blue), the targets and each bell's span",
        default=False,
    )
    show_colliders: BoolProperty(
        name="Show Colliders",
        description="Draw this armature's colliders and its bones' collision capsules in the"
        " viewport, with a red cross where a bone is within a collider's thickness now",
        default=True,
    )
    constraints: CollectionProperty(
        type=IKD_PG_constraint, name="Constraints", description="The IKD targets of this armature"
    )
    active_constraint_index: IntProperty(
        name="Active Constraint", description="The constraint shown below the list", default=0
    )
    shape_keys: CollectionProperty(
        type=IKD_PG_shape_key,
        name="Dynamic Shape Keys",
        description="The shape keys of this mesh with dynamics",
    )
    active_shape_key_index: IntProperty(
        name="Active Dynamic Shape Key",
        description="The dynamic shape key shown below the list",
        default=0,
    )
    collision_collection: PointerProperty(
        type=bpy.types.Collection,
        name="Colliders",
        description="The objects in this collection push this armature's dynamic bones away"
        " (bones with a Collision Radius): Empties shown as spheres, the bones of armatures"
        " (their envelope radii), meshes and plain-axes Empties as planes (their Z side is free)",
        update=_settings_changed,
    )
    collision_speed: FloatProperty(
        name="Collision Speed",
        description="The fastest the dynamic bones come at a collider on their own (metres per"
        " second; the colliders' own motion is added), at least: with Speed from Keys, the"
        " keys' speed when higher. Substeps are raised so that nothing passes through between"
        " two of them",
        default=2.0,
        min=0.01,
        soft_max=20.0,
        unit="VELOCITY",
        update=_settings_changed,
    )
    collision_speed_from_keys: BoolProperty(
        name="Speed from Keys",
        description="Raise the Collision Speed to how fast the keys move the colliding bones"
        " (their ends, plus their chain's length times their fastest keyed turn): fast keyed"
        " motion stays out of the colliders, at the cost of more substeps",
        default=True,
        update=_settings_changed,
    )
    collision_kind: EnumProperty(
        name="Collide",
        description="Keep the dynamic bones out of this collider, or inside it",
        items=(
            ("OUTSIDE", "Outside", "The bones stay outside this collider"),
            ("INSIDE", "Inside", "The bones stay inside this sphere or capsule"),
        ),
        default="OUTSIDE",
        update=_settings_changed,
    )
    collision_thickness: FloatProperty(
        name="Collision Thickness",
        description="How far from this collider's surface its push starts (metres): it grows"
        " smoothly from nothing there to firm at the surface. Thicker is softer and needs"
        " fewer substeps",
        default=0.02,
        min=0.001,
        soft_max=0.2,
        unit="LENGTH",
        update=_settings_changed,
    )
    collision_friction: FloatProperty(
        name="Collision Friction",
        description="How much this collider holds back bones sliding along it (0: slippery,"
        " 1: as much as it pushes)",
        default=0.0,
        min=0.0,
        soft_max=1.0,
        update=_settings_changed,
    )
    use_force_fields: BoolProperty(
        name="Force Fields",
        description="The dynamic bones feel the scene's Wind, Force, Turbulence and Vortex"
        " fields as moving air",
        default=False,
        update=_settings_changed,
    )


class IKD_PG_action(bpy.types.PropertyGroup):
    """Bookkeeping on a corrected action: the animator's untouched keys and what IKD wrote."""

    original: PointerProperty(
        type=bpy.types.Action,
        name="Original Keys",
        description="The animator's keys before IKD corrected them (Clear puts them back)",
    )
    written: StringProperty(
        name="Written Channels",
        description="The channels a solve wrote (JSON)",
        default="[]",
    )
    bake_source: PointerProperty(
        type=bpy.types.Action,
        name="Baked From",
        description="The action this one is the KD bake of",
    )
    before_bake: PointerProperty(
        type=bpy.types.Action,
        name="Keys Before the Bake",
        description="The action as it was before an in-place bake",
    )
    baked: StringProperty(
        name="Baked Channels",
        default="",
        description="The bones and channels an in-place bake wrote (JSON)",
    )


classes = (IKD_PG_bone, IKD_PG_constraint, IKD_PG_shape_key, IKD_PG_settings, IKD_PG_action)
_register, _unregister = bpy.utils.register_classes_factory(classes)


def register() -> None:
    _register()
    bpy.types.Object.ikd = PointerProperty(type=IKD_PG_settings)
    bpy.types.PoseBone.ikd = PointerProperty(type=IKD_PG_bone)
    bpy.types.Action.ikd = PointerProperty(type=IKD_PG_action)


def unregister() -> None:
    del bpy.types.Action.ikd
    del bpy.types.PoseBone.ikd
    del bpy.types.Object.ikd
    _unregister()
