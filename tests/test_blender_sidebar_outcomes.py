"""Tier 2: the sidebar and the viewport say what happened, read through their draw data
(``ui.outcomes``, real bpy): each constraint's last outcome and its message, a refused
solve instead of "Not Solved", and a line in the viewport while the preview is stopped."""

from __future__ import annotations

from types import SimpleNamespace

import bpy
import pytest
from ui_recorder import draw_list_item, draw_panel

from scripts import rig_cases

pytestmark = pytest.mark.blender


def _drawn_labels(obj, item) -> list[str]:
    """The labels the constraints panel and the constraint's list row draw."""
    from ikd.ui.panels import IKD_UL_constraints

    context = SimpleNamespace(active_object=obj, scene=bpy.context.scene, active_pose_bone=None)
    calls = draw_panel(bpy.types.IKD_PT_constraints, context)
    calls += draw_list_item(
        IKD_UL_constraints, bpy.context, obj.ikd, item, "active_constraint_index"
    )
    return [c[1] for c in calls if c[0] == "label"]


@pytest.fixture
def solved_rig(ikd):
    obj, _ = rig_cases.case_scene("plain", tail=True)
    bpy.context.view_layer.objects.active = obj
    return obj


def test_each_constraint_shows_its_last_outcome_a_refusal_too(solved_rig):
    from ikd.ui.outcomes import constraint_outcome

    obj = solved_rig
    item = obj.ikd.constraints[0]
    before = constraint_outcome(obj, item)
    assert (before.status, before.message) == ("Not Solved", "Not solved yet")
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    solved = constraint_outcome(obj, item)
    assert solved.status in ("Converged", "Unreachable"), solved
    assert solved.message
    item.bone = "Missing"
    with pytest.raises(RuntimeError):
        bpy.ops.ikd.solve()  # no such bone: refused
    refused = constraint_outcome(obj, item)
    assert refused.status == "Refused", refused
    assert "nothing changed" in refused.message and len(refused.message) > 30
    labels = _drawn_labels(obj, item)
    assert "Last result: Refused" in labels and "Refused" in labels, labels
    assert not [t for t in labels if "Not Solved" in t], labels
    item.bone = "Hand"
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert constraint_outcome(obj, item).status in ("Converged", "Unreachable")


def test_the_viewport_says_the_preview_is_stopped(solved_rig):
    from ikd.ui.outcomes import stopped_preview

    obj = solved_rig
    obj.ikd.live_preview = True
    bpy.context.scene.frame_set(5)
    assert stopped_preview(obj) is None
    obj.ikd.substep_hz = 24.0  # far too few substeps for a stiff bone: the preview cannot run
    obj.pose.bones["Forearm"].ikd.frequency = 40.0
    bpy.context.scene.frame_set(6)
    line = stopped_preview(obj)
    assert line is not None and "stopped, showing the keys" in line and "stiff" in line
    obj.ikd.live_preview = False
    assert stopped_preview(obj) is None


def test_a_new_file_does_not_show_another_files_refusal(solved_rig):
    # Found by the suite: the refusal of a test's "ArmRig" showed on the next test's
    # "ArmRig" (the sidebar's words are kept by object name, for the session).
    from ikd.operators.checks.context import last_refusal
    from ikd.operators.preview import bones
    from ikd.ui.outcomes import constraint_outcome

    obj = solved_rig
    obj.ikd.constraints[0].bone = "Missing"
    with pytest.raises(RuntimeError):
        bpy.ops.ikd.solve()
    assert obj.name in last_refusal
    bones.PREVIEW.errors[obj.name] = "a stopped preview"
    obj, _ = rig_cases.case_scene("plain", tail=True)  # a new file, the same names
    assert obj.name not in last_refusal and obj.name not in bones.PREVIEW.errors
    assert constraint_outcome(obj, obj.ikd.constraints[0]).status == "Not Solved"
