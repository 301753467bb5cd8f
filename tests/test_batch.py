"""Tier 2/3: the documented headless batch command on a saved .blend, in a fresh process."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from batch_command import run_batch

from scripts.scenes import add_empty, aim_hand, assign_action, punch_scene, world_tail

pytestmark = pytest.mark.blender


def test_batch_solves_bakes_saves_and_reports(ikd, tmp_path):
    obj = punch_scene()
    aim_hand(obj, [0.0, -0.02, -0.03], name="contact")
    shot = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    out_blend, out_json = tmp_path / "out.blend", tmp_path / "out.json"
    code, report, stderr = run_batch(
        str(shot), "--solve", "--bake", "--output", str(out_blend), report=out_json
    )
    assert code == 0, stderr[-2000:]
    assert report["ok"] is True and report["exit_code"] == 0 and report["scripts"] == "off"
    assert report["file"] == str(shot) and report["output"] == str(out_blend)
    assert report["missed_targets"] == []
    (armature,) = report["armatures"]
    assert armature["armature"] == "PunchRig"
    (constraint,) = armature["constraints"]
    assert constraint["name"] == "contact"
    assert constraint["status"] == "CONVERGED"
    assert constraint["error"] < 1e-4
    assert armature["solve"]["iterations"] >= 1
    assert armature["baked_action"] == "PunchRigAction.KD"
    # The saved result plays the solved shot: check it through Blender's own evaluation.
    bpy.ops.wm.open_mainfile(filepath=str(out_blend))
    obj = bpy.data.objects["PunchRig"]
    assign_action(obj, bpy.data.actions["PunchRigAction.KD"])
    bpy.context.scene.frame_set(12)
    target = np.array(bpy.data.objects["Target"].matrix_world.translation)
    assert np.linalg.norm(world_tail(obj, "Hand") - target) < 1e-4
    assert shot.stat().st_size > 0 and bpy.data.filepath == str(out_blend)


def test_batch_reports_refused_armatures(ikd, tmp_path):
    obj = punch_scene()
    item = obj.ikd.constraints.add()
    item.bone, item.frame, item.width = "NoSuchBone", 12.0, 8.0
    shot = tmp_path / "bad.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    out_json = tmp_path / "bad.json"
    code, report, _ = run_batch(str(shot), "--solve", report=out_json)
    assert code == 1
    assert report["ok"] is False
    assert "NoSuchBone" in report["armatures"][0]["error"]


def test_batch_bakes_every_armature_with_dynamic_bones(ikd, tmp_path):
    """A rig with dynamic bones and no constraint is baked and reported; one with constraints
    is solved too."""
    obj = punch_scene()
    item = obj.ikd.constraints.add()
    item.bone, item.frame, item.width = "Hand", 12.0, 8.0
    loose = punch_scene(reset=False)
    loose.name = "LooseRig"
    shot = tmp_path / "two.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    code, report, _ = run_batch(str(shot), "--solve", "--bake", report=tmp_path / "r.json")
    assert code == 0
    by_name = {a["armature"]: a for a in report["armatures"]}
    assert set(by_name) == {"PunchRig", "LooseRig"}
    assert by_name["LooseRig"]["baked_action"] == loose.animation_data.action.name + ".KD"
    assert "solve" not in by_name["LooseRig"]
    assert by_name["PunchRig"]["solve"]["status"] == "CONVERGED"
    assert by_name["PunchRig"]["baked_action"] == "PunchRigAction.KD"
    assert report["ok"] is True and "nothing_to_do" not in report


def test_batch_without_a_task_is_a_usage_error(ikd, tmp_path):
    punch_scene()
    shot = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    code, report, stderr = run_batch(str(shot), report=tmp_path / "r.json")
    assert code == 2
    assert "nothing asked" in stderr and "nothing asked" in report["error"]
    assert report["ok"] is False


@pytest.mark.parametrize("content", [b"not a blend file at all" * 50, b"BLENDER-v500\x00\x01"])
def test_batch_on_an_unreadable_file_reports_the_error(ikd, tmp_path, content):
    shot = tmp_path / "broken.blend"
    shot.write_bytes(content)
    code, report, stderr = run_batch(str(shot), "--solve", "--bake", report=tmp_path / "r.json")
    assert code == 2
    assert "cannot be read" in report["error"] and report["ok"] is False
    assert report["armatures"] == []
    assert "Traceback" not in stderr
    code, report, _ = run_batch(
        str(tmp_path / "missing.blend"), "--bake", report=tmp_path / "m.json"
    )
    assert code == 2 and "does not exist" in report["error"]


def test_batch_with_nothing_to_do_says_so(ikd, tmp_path):
    obj = punch_scene()
    for pb in obj.pose.bones:
        pb.ikd.dynamic = False
    shot = tmp_path / "static.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    code, report, stderr = run_batch(str(shot), "--solve", "--bake", report=tmp_path / "r.json")
    assert code == 3
    assert report["armatures"] == [] and report["ok"] is False
    assert report["nothing_to_do"] == [
        "--solve: no armature has an enabled IKD constraint",
        "--bake: no armature has a dynamic bone",
    ]
    assert "nothing to do: --solve" in stderr and "nothing to do: --bake" in stderr


def test_batch_time_budget(ikd, tmp_path):
    punch_scene()
    shot = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    code, report, _ = run_batch(
        str(shot), "--bake", "--time-budget", "0.001", report=tmp_path / "r.json"
    )
    assert code == 1
    (armature,) = report["armatures"]
    assert "the budget is" in armature["error"] and "baked_action" not in armature


def test_batch_reads_each_armatures_own_time_budget(ikd, tmp_path):
    """Without --time-budget the Time Budget saved with the armature applies (the sidebar's)."""
    obj = punch_scene()
    obj.ikd.time_budget = 0.001
    shot = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    code, report, _ = run_batch(str(shot), "--bake", report=tmp_path / "r.json")
    assert code == 1
    (armature,) = report["armatures"]
    assert "the budget is 2.0 GB and 1 ms" in armature["error"]
    code, report, _ = run_batch(
        str(shot), "--bake", "--time-budget", "0", report=tmp_path / "r2.json"
    )
    assert code == 0, report


def test_batch_missed_target_exits_4_unless_allowed(ikd, tmp_path):
    """A target beyond the chain's reach is UNREACHABLE: the solve did its best, the command
    says it missed (exit 4, ok false) unless --allow-missed-targets; the result is saved."""
    obj = punch_scene()
    shoulder = np.array(obj.matrix_world @ obj.data.bones["UpperArm"].head_local)
    far = add_empty("Far", shoulder + np.array([0.0, 0.97, 0.0]))
    item = obj.ikd.constraints.add()
    item.name, item.bone, item.frame, item.width, item.chain_length = "reach", "Hand", 12.0, 8.0, 2
    item.target = far
    shot = tmp_path / "far.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    out = tmp_path / "out.blend"
    code, report, _ = run_batch(
        str(shot), "--solve", "--bake", "--output", str(out), report=tmp_path / "r.json"
    )
    assert code == 4
    assert report["ok"] is False and report["exit_code"] == 4
    missed = [{"armature": "PunchRig", "constraint": "reach", "status": "UNREACHABLE"}]
    assert report["missed_targets"] == missed
    assert report["armatures"][0]["baked_action"] == "PunchRigAction.KD" and out.exists()
    code, report, _ = run_batch(
        str(shot), "--solve", "--allow-missed-targets", report=tmp_path / "a.json"
    )
    assert code == 0 and report["ok"] is True and report["missed_targets"] == missed
