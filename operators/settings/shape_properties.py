"""``Object.ikd.shape_keys`` items: which shape keys of a mesh are dynamic, and how.

The names are a contract (docs/contract.md). ``frequency`` and ``damping_ratio`` can be keyed
(``ikd.shape_keys[i].frequency`` F-curves in the mesh object's action).
"""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, FloatProperty, PointerProperty, StringProperty

from ..preview import bones as preview
from ..preview import shapes as shape_preview


def _settings_changed(self, context) -> None:
    preview.invalidate()
    shape_preview.invalidate()


def _is_armature(self, obj: bpy.types.Object) -> bool:
    return obj.type == "ARMATURE"


class IKD_PG_shape_key(bpy.types.PropertyGroup):
    """One dynamic shape key of a mesh (``name`` is the key block's name)."""

    name: StringProperty(
        name="Shape Key",
        description="The shape key this item makes dynamic",
        update=_settings_changed,
    )
    dynamic: BoolProperty(
        name="Dynamic",
        description="Give this shape key secondary motion: it lags its keys, overshoots and"
        " settles",
        default=True,
        update=_settings_changed,
    )
    frequency: FloatProperty(
        name="Frequency",
        description="How fast the shape springs back to its keyed value (cycles per second)."
        " Lower is looser",
        default=3.0,
        min=0.01,
        soft_max=20.0,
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
    inertia_object: PointerProperty(
        name="Inertia Armature",
        type=bpy.types.Object,
        poll=_is_armature,
        description="Armature whose bone shakes this shape key when it accelerates (a head"
        " turn makes the cheeks jiggle)",
        update=_settings_changed,
    )
    inertia_bone: StringProperty(
        name="Inertia Bone",
        description="The bone whose head's sideways acceleration (along its local X axis)"
        " pushes the shape key",
        update=_settings_changed,
    )
    inertia_gain: FloatProperty(
        name="Inertia Gain",
        description="How much the inertia bone's acceleration pushes the value (value change"
        " per m/s^2 before the spring: a push of gain x acceleration holds the value"
        " gain x acceleration / (2 pi frequency)^2 away; negative pushes the other way)",
        default=0.0,
        soft_min=-100.0,
        soft_max=100.0,
        precision=3,
        update=_settings_changed,
    )
    # The live preview's bookkeeping: the value of an unkeyed shape key before the preview
    # wrote it, put back before saving and when the preview stops.
    static_value: FloatProperty(
        name="Static Value",
        description="The animator's value of this unkeyed shape key",
        options={"HIDDEN"},
    )
    static_kept: BoolProperty(
        name="Static Value Kept",
        description="The live preview keeps the animator's value aside",
        default=False,
        options={"HIDDEN"},
    )
