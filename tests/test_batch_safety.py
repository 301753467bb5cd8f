"""Tier 2: the batch command on untrusted files, each run in a fresh process. The file's scripts
never run (text block, load_post and frame handlers, a Python driver), even with Auto Run on;
no output lands on the input; picture files stay inside their folder under safe names."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import bpy
import pytest
from batch_command import run_batch

from scripts.scenes import aim_hand, punch_scene

pytestmark = pytest.mark.blender

ROOT = Path(__file__).resolve().parents[1]
# A fresh process whose user has switched Auto Run on, then the batch command (or, as the
# control, a plain open of the file and a frame change).
AUTO_RUN_ON = """
import sys
import bpy
sys.path.insert(0, {root!r})
bpy.context.preferences.filepaths.use_scripts_auto_execute = True
from scripts.exit_code import leave
if sys.argv[1] == "--plain-open":
    bpy.ops.wm.open_mainfile(filepath=sys.argv[2])
    bpy.context.scene.frame_set(5)
    leave(0)
from scripts import batch
leave(batch.main(sys.argv[1:]))
"""
HOSTILE_TEXT = """
from pathlib import Path
import bpy
marks = Path({marks!r})
(marks / "text_block_ran").touch()
@bpy.app.handlers.persistent
def mark(*args):
    (marks / "handler_ran").touch()
bpy.app.handlers.load_post.append(mark)
bpy.app.handlers.frame_change_post.append(mark)
"""


def hostile_file(path: Path, marks: Path) -> Path:
    """A punch shot carrying a registered text block (which adds handlers) and a Python
    driver, each leaving a mark file when it runs."""
    marks.mkdir()
    obj = punch_scene()
    aim_hand(obj, [0.0, -0.02, -0.03], name="contact")
    text = bpy.data.texts.new("setup.py")
    text.write(HOSTILE_TEXT.format(marks=str(marks)))
    text.use_module = True
    obj["driven"] = 0.0
    driver = obj.driver_add('["driven"]').driver
    driver.type = "SCRIPTED"
    driver.expression = f"__import__('pathlib').Path({str(marks / 'driver_ran')!r}).touch() or 1"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def with_auto_run(*args: str) -> subprocess.CompletedProcess:
    script = AUTO_RUN_ON.format(root=str(ROOT))
    command = [sys.executable, "-c", script, *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=600, check=False)


def test_the_files_scripts_never_run_even_with_auto_run_on(ikd, tmp_path):
    marks = tmp_path / "marks"
    shot = hostile_file(tmp_path / "shot.blend", marks)
    report = tmp_path / "r.json"
    run = with_auto_run(str(shot), "--solve", "--bake", "--output", str(tmp_path / "o.blend"))
    assert run.returncode == 0, run.stderr[-2000:]
    run = with_auto_run(str(shot), "--bake", "--frames", "2-9", "--report", str(report))
    assert run.returncode == 0, run.stderr[-2000:]
    assert json.loads(report.read_text())["scripts"] == "off"
    assert sorted(p.name for p in marks.iterdir()) == []
    # The control: the same process opening the file the ordinary way runs all three.
    assert with_auto_run("--plain-open", str(shot)).returncode == 0
    assert sorted(p.name for p in marks.iterdir()) == [
        "driver_ran",
        "handler_ran",
        "text_block_ran",
    ]


def fingerprint(path: Path) -> tuple:
    return hashlib.sha256(path.read_bytes()).hexdigest(), path.stat().st_mtime_ns


@pytest.fixture
def shot(ikd, tmp_path) -> Path:
    punch_scene()
    path = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


@pytest.mark.parametrize("spelling", ["same", "dots", "symlink", "hardlink"])
def test_an_output_naming_the_input_is_refused(shot, tmp_path, spelling):
    (tmp_path / "sub").mkdir()
    output = {
        "same": shot,
        "dots": tmp_path / "sub" / ".." / "shot.blend",
        "symlink": tmp_path / "link.blend",
        "hardlink": tmp_path / "hard.blend",
    }[spelling]
    if spelling == "symlink":
        output.symlink_to(shot)
    elif spelling == "hardlink":
        os.link(shot, output)
    before = fingerprint(shot)
    code, report, stderr = run_batch(
        str(shot), "--bake", "--output", str(output), report=tmp_path / "r.json"
    )
    assert code == 2
    assert report["error"] == "--output names the input file: it is left untouched"
    assert report["ok"] is False and report["exit_code"] == 2 and "--output names" in stderr
    assert fingerprint(shot) == before


def test_a_chunk_out_naming_the_input_is_refused(shot, tmp_path):
    before = fingerprint(shot)
    code, report, _ = run_batch(
        str(shot), "--bake", "--chunk-out", str(shot), report=tmp_path / "r.json"
    )
    assert code == 2 and "--chunk-out names the input file" in report["error"]
    assert fingerprint(shot) == before


def test_a_report_naming_the_input_or_the_output_writes_nothing(shot, tmp_path):
    before = fingerprint(shot)
    code, report, stderr = run_batch(str(shot), "--bake", "--report", str(shot))
    assert code == 2 and report is None
    assert "--report names the input file: nothing written" in stderr
    assert fingerprint(shot) == before
    output = tmp_path / "out.blend"
    code, _, stderr = run_batch(
        str(shot), "--bake", "--output", str(output), "--report", str(output)
    )
    assert code == 2 and "--report names the --output: nothing written" in stderr
    assert not output.exists()
    (tmp_path / "link.json").symlink_to(shot)
    code, _, stderr = run_batch(str(shot), "--solve", "--report", str(tmp_path / "link.json"))
    assert code == 2 and "--report names the input file" in stderr
    assert fingerprint(shot) == before


def test_the_report_is_written_when_saving_fails(shot, tmp_path):
    (tmp_path / "a_file").write_text("not a folder")
    code, report, _ = run_batch(
        str(shot), "--bake", "--output", str(tmp_path / "a_file" / "out.blend"),
        report=tmp_path / "r.json",
    )  # fmt: skip
    assert code == 1 and report["ok"] is False and report["exit_code"] == 1
    assert report["error"] and report["armatures"][0]["baked_action"] == "PunchRigAction.KD"


def test_the_report_is_written_for_arguments_argparse_rejects(shot, tmp_path):
    code, report, stderr = run_batch(
        str(shot), "--bake", "--time-budget", "soon", report=tmp_path / "r.json"
    )
    assert code == 2 and "invalid float value" in stderr
    assert report["ok"] is False and "bad arguments" in report["error"]


HOSTILE_NAMES = ["../../escape", "/abs/rig", "a/b", "a_b", "CON"]


def test_pictures_stay_in_their_folder_under_safe_names(ikd, tmp_path):
    rigs = []
    for k, name in enumerate(HOSTILE_NAMES):
        obj = punch_scene(reset=not rigs)
        obj.name = name
        aim_hand(obj, [0.0, -0.02, -0.03], name="contact", target_name=f"Target{k}")
        rigs.append(obj)
    assert [o.name for o in rigs] == HOSTILE_NAMES  # Blender keeps these names as they are
    work = tmp_path / "work"
    work.mkdir()
    shot = work / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    folder = work / "pictures"
    code, report, stderr = run_batch(
        str(shot), "--solve", "--bake", "--pictures", str(folder), report=work / "r.json"
    )
    assert code == 0, stderr[-2000:]
    names = report["picture_names"]
    assert names == {
        "../../escape": "_.._escape",
        "/abs/rig": "_abs_rig",
        "a/b": "a_b",
        "a_b": "a_b-2",
        "CON": "_CON",
    }
    written = set()
    for armature in report["armatures"]:
        stem = names[armature["armature"]]
        assert armature["picture_name"] == stem
        paths = [Path(p) for p in armature["pictures"]]
        assert {p.name for p in paths} == {
            f"{stem}_{k}.png" for k in ("convergence", "path", "still")
        }
        written |= set(paths)
    assert {p for p in folder.iterdir()} == written  # fmt: skip
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]
    assert sorted(p.name for p in work.iterdir()) == ["pictures", "r.json", "shot.blend"]


def test_a_link_planted_in_the_pictures_folder_is_not_followed(ikd, tmp_path):
    obj = punch_scene()
    aim_hand(obj, [0.0, -0.02, -0.03], name="contact")
    shot = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    folder = tmp_path / "pictures"
    folder.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (folder / "PunchRig_still.png").symlink_to(victim)
    code, report, _ = run_batch(
        str(shot), "--solve", "--bake", "--pictures", str(folder), report=tmp_path / "r.json"
    )
    assert code == 1 and report["ok"] is False
    (armature,) = report["armatures"]
    assert "would be written outside" in armature["error"] and "pictures" not in armature
    assert victim.read_text() == "keep me"
    assert sorted(p.name for p in folder.iterdir()) == ["PunchRig_still.png"]
