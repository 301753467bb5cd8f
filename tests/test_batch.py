"""Tier 2/3: the documented headless batch command on a saved .blend, in a fresh process."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

from scripts.scenes import add_empty, assign_action, punch_scene, world_tail

pytestmark = pytest.mark.blender

ROOT = Path(__file__).resolve().parents[1]


def test_batch_solves_bakes_saves_and_reports(ikd, tmp_path):
    obj = punch_scene()
    bpy.context.scene.frame_set(12)
    target = add_empty("Target", world_tail(obj, "Hand") + np.array([0.0, -0.02, -0.03]))
    item = obj.ikd.constraints.add()
    item.name = "contact"
    item.bone, item.frame, item.width, item.chain_length, item.target = (
        "Hand", 12.0, 8.0, 2, target)
    shot = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    out_blend, out_json = tmp_path / "out.blend", tmp_path / "out.json"
    run = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "batch.py"), str(shot), "--solve", "--bake",
         "--output", str(out_blend), "--report", str(out_json)],
        capture_output=True, text=True, timeout=600, check=False)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    report = json.loads(out_json.read_text())
    assert report["ok"] is True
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
    run = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "batch.py"), str(shot), "--solve",
         "--report", str(out_json)], capture_output=True, text=True, timeout=600, check=False)
    assert run.returncode == 1
    report = json.loads(out_json.read_text())
    assert report["ok"] is False
    assert "NoSuchBone" in report["armatures"][0]["error"]
