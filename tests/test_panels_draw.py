"""Tier 2: every sidebar panel's and the constraint list's ``draw`` runs in each state (no
armature, no bone, each constraint kind, each result) against a layout that checks every
property and operator name against Blender's RNA; a misspelt name fails."""

from __future__ import annotations

import json
from types import SimpleNamespace

import bpy
import pytest
from ui_recorder import UIError, draw_list_item, draw_panel

from scripts.scenes import add_empty, punch_scene

pytestmark = pytest.mark.blender

PANELS = ("IKD_PT_main", "IKD_PT_dynamics", "IKD_PT_solver", "IKD_PT_constraints")


def context_for(obj, bone=None) -> SimpleNamespace:
    """What the panels read from the context, with real data behind it."""
    return SimpleNamespace(
        active_object=obj,
        scene=bpy.context.scene,
        active_pose_bone=obj.pose.bones[bone] if obj is not None and bone else None,
    )


def draw_all(context) -> list:
    calls = []
    for name in PANELS:
        panel = getattr(bpy.types, name)
        assert panel.poll(context)
        calls += draw_panel(panel, context)
    return calls


@pytest.fixture
def rig(ikd):
    obj = punch_scene()
    bpy.context.view_layer.objects.active = obj
    return obj


def test_no_armature_no_panel(rig):
    empty = add_empty("NotAnArmature", (0.0, 0.0, 0.0))
    for context in (
        context_for(None),
        SimpleNamespace(active_object=empty, scene=bpy.context.scene, active_pose_bone=None),
    ):
        for name in PANELS:
            assert not getattr(bpy.types, name).poll(context)


def test_every_panel_in_every_state(rig):
    from ikd.ui.panels import IKD_UL_constraints

    states = 0
    for bone in (None, "Hand"):
        for dynamic in (False, True):
            rig.pose.bones["Hand"].ikd.dynamic = dynamic
            for auto in (True, False):
                rig.ikd.auto_window = auto
                calls = draw_all(context_for(rig, bone))
                assert ("operator", "ikd.solve") in calls
                assert ("prop", "IKD_PG_bone", "frequency") in calls or bone is None
                states += 1
    target = add_empty("Target", (0.0, 0.5, 1.4))
    scene = bpy.context.scene
    scene.timeline_markers.new("Hit", frame=12)
    kinds = [
        ("LOCATION", target, False),
        ("LOCATION", None, False),
        ("LOCATION", None, True),
        ("POSE", None, False),
        ("VELOCITY", None, False),
    ]
    results = [
        ("NONE", ""),
        ("CONVERGED", ""),
        ("UNREACHABLE", "needs a width of at least 9" " frames, or a longer chain to reach it"),
        ("FAILED", "the solve failed"),
    ]
    for kind, target_object, stored in kinds:
        for status, message in results:
            for marker in ("", "Hit"):
                rig.ikd.constraints.clear()
                item = rig.ikd.constraints.add()
                item.bone, item.kind, item.target = "Hand", kind, target_object
                item.use_target_location, item.marker = stored, marker
                item.status, item.message, item.error, item.iterations = (status, message, 1e-5, 3)
                item.error_history = json.dumps([0.1, 0.01, 1e-5] if status != "NONE" else [])
                calls = draw_all(context_for(rig, "Hand"))
                assert ("template_list", "IKD_UL_constraints", "constraints") in calls
                assert ("prop", "IKD_PG_constraint", "kind") in calls
                assert any(c[0] == "label" and c[1].startswith("Last result") for c in calls)
                row = draw_list_item(
                    IKD_UL_constraints, bpy.context, rig.ikd, item, "active_constraint_index"
                )
                assert ("prop", "IKD_PG_constraint", "enabled") in row
                states += 1
    rig.ikd.active_constraint_index = 5  # out of range: the list only
    draw_all(context_for(rig, "Hand"))
    rig.scale = (1.0, 2.0, 1.0)  # the chain summary shows the refusal instead
    bpy.context.view_layer.update()
    calls = draw_all(context_for(rig, "Hand"))
    assert any(c[0] == "label" and "non-uniform scale" in c[1] for c in calls)
    assert states == 8 + 5 * 4 * 2


def test_a_misspelt_name_fails(rig):
    from ikd.ui import panels

    context = context_for(rig, "Hand")

    class Misspelt(panels.IKD_PT_main):
        def draw(self, context):
            self.layout.prop(panels._armature(context).ikd, "live_previw")

    with pytest.raises(UIError, match="no property 'live_previw'"):
        draw_panel(Misspelt, context)

    class WrongOperator(panels.IKD_PT_main):
        def draw(self, context):
            self.layout.operator("ikd.solvee")

    with pytest.raises(UIError, match="'ikd.solvee' is not registered"):
        draw_panel(WrongOperator, context)

    class WrongOperatorProperty(panels.IKD_PT_main):
        def draw(self, context):
            self.layout.operator("ikd.constraint_jump").indx = 0

    with pytest.raises(UIError, match="no property 'indx'"):
        draw_panel(WrongOperatorProperty, context)

    class WrongSearch(panels.IKD_PT_main):
        def draw(self, context):
            item = panels._armature(context).ikd.constraints.add()
            self.layout.prop_search(item, "bone", context.active_object.pose, "bone")

    with pytest.raises(UIError, match="no property 'bone'"):
        draw_panel(WrongSearch, context)

    class WrongList(panels.IKD_PT_main):
        def draw(self, context):
            settings = panels._armature(context).ikd
            self.layout.template_list(
                "IKD_UL_constraint",
                "",
                settings,
                "constraints",
                settings,
                "active_constraint_index",
            )

    with pytest.raises(UIError, match="no UIList 'IKD_UL_constraint'"):
        draw_panel(WrongList, context)
