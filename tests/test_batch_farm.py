"""Tier 2: the farm bake. The OpenJD template passes ``openjd check``; ``openjd run`` of its
Merge step (with its chunk tasks) writes a file whose ``<action>.KD`` actions are key for key
those of a one-process ``ikd.bake`` of the same frames; the chunk and merge options of the batch
command, each in a fresh process, with their exit codes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import bpy
import pytest
from batch_command import run_batch
from file_state import slot_keys

from scripts.scenes import chain_scene, punch_scene

pytestmark = pytest.mark.blender

ROOT = Path(__file__).resolve().parents[1]
TEMPLATE = ROOT / "pipeline" / "openjd" / "ikd-bake.yaml"
OPENJD = Path(sys.executable).with_name("openjd")


def two_rigs(path: Path) -> Path:
    """A quaternion rig (the punch) and an Euler one (a chain) with dynamic bones, saved."""
    chain_scene(chains=2, depth=2, frames=60)
    punch_scene(reset=False)
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def one_process_bakes(shot: Path, first: int, last: int) -> dict:
    """Every armature's ``ikd.bake`` of ``first..last`` in this process: keys by armature."""
    bpy.ops.wm.open_mainfile(filepath=str(shot))
    out = {}
    for obj in [o for o in bpy.data.objects if o.type == "ARMATURE"]:
        bpy.context.view_layer.objects.active = obj
        result = bpy.ops.ikd.bake(frame_range="CUSTOM", frame_start=first, frame_end=last)
        assert result == {"FINISHED"}
        action = bpy.data.actions[obj.animation_data.action.name + ".KD"]
        out[obj.name] = (action.name, slot_keys(action, obj))
    return out


def saved_bakes(path: Path, names: dict) -> dict:
    bpy.ops.wm.open_mainfile(filepath=str(path))
    out = {}
    for armature, (action, _) in names.items():
        baked = bpy.data.actions[action]
        obj = bpy.data.objects[armature]
        assert baked.ikd.bake_source == obj.animation_data.action and baked.use_fake_user
        out[armature] = (action, slot_keys(baked, obj))
    return out


def test_the_template_passes_openjd_check():
    run = subprocess.run(
        [str(OPENJD), "check", str(TEMPLATE)], capture_output=True, text=True, check=False
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "passes validation checks" in run.stdout


def test_farm_bake_equals_one_process_bake(ikd, tmp_path):
    shot = two_rigs(tmp_path / "shot.blend")
    out = tmp_path / "farm" / "out.blend"
    out.parent.mkdir()
    command = [str(OPENJD), "run", str(TEMPLATE), "--step", "Merge", "--run-dependencies"]
    for name, value in {
        "BlendFile": shot,
        "OutputFile": out,
        "Frames": "1-40",
        "ChunkSize": 15,
        "Python": sys.executable,
    }.items():
        command += ["-p", f"{name}={value}"]
    run = subprocess.run(command, capture_output=True, text=True, timeout=900, check=False)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    chunks = sorted((out.parent / "out.blend.chunks" / "1-40-by-15").glob("*.ikdchunk.json"))
    assert len(chunks) >= 3  # one per task: 40 frames, at most 15 a task
    report = json.loads(out.with_name("out.blend.json").read_text())
    assert report["ok"] is True and report["exit_code"] == 0 and report["frames"] == [1, 40]
    assert report["file"] == str(shot) and report["output"] == str(out)
    expected = one_process_bakes(shot, 1, 40)
    assert set(expected) == {"PunchRig", "ChainRig"}
    merged = saved_bakes(out, expected)
    for armature, (action, keys) in expected.items():
        assert merged[armature][0] == action
        assert merged[armature][1].keys() == keys.keys()
        for channel, exact in keys.items():
            assert merged[armature][1][channel] == exact, (armature, channel)
    assert any("rotation_euler" in c[0] for c in expected["ChainRig"][1])
    assert len(chunks[0].read_text()) > 0


def chunk(shot: Path, frames: str, path: Path) -> tuple[int, dict, str]:
    return run_batch(
        str(shot), "--bake", "--frames", frames, "--chunk-out", str(path), report=Path(f"{path}.r")
    )


def test_chunks_and_merge_in_fresh_processes(ikd, tmp_path):
    shot = two_rigs(tmp_path / "shot.blend")
    folder = tmp_path / "chunks"
    for frames in ("3-9", "10-10", "11-20"):
        code, report, stderr = chunk(shot, frames, folder / f"{frames}.ikdchunk.json")
        assert code == 0, stderr[-2000:]
        assert report["ok"] is True and report["chunk"].endswith(f"{frames}.ikdchunk.json")
        assert report["scripts"] == "off"
    document = json.loads((folder / "3-9.ikdchunk.json").read_text())
    assert document["format"] == "ikd-bake-chunk" and document["frames"] == [3, 9]
    assert {a["armature"] for a in document["armatures"]} == {"PunchRig", "ChainRig"}
    assert all(len(c["values"]) == 7 for a in document["armatures"] for c in a["curves"])
    out = tmp_path / "merged.blend"
    code, report, stderr = run_batch(
        str(shot), "--merge", str(folder), "--frames", "3-20", "--output", str(out),
        report=tmp_path / "m.json",
    )  # fmt: skip
    assert code == 0, stderr[-2000:]
    assert report["frames"] == [3, 20] and len(report["chunks"]) == 3
    expected = one_process_bakes(shot, 3, 20)
    assert saved_bakes(out, expected) == expected
    # The range alone (no chunk) bakes those frames only: the merge of one chunk equals it.
    code, report, _ = run_batch(
        str(shot), "--bake", "--frames", "3-20", "--output", str(tmp_path / "r.blend"),
        report=tmp_path / "r.json",
    )  # fmt: skip
    assert code == 0 and report["frames"] == [3, 20]
    assert saved_bakes(tmp_path / "r.blend", expected) == expected


def test_merge_refuses_chunks_that_are_not_one_whole_bake(ikd, tmp_path):
    shot = two_rigs(tmp_path / "shot.blend")
    pieces = {f: tmp_path / f"{f}.ikdchunk.json" for f in ("1-5", "6-9", "4-8")}
    for frames, path in pieces.items():
        assert chunk(shot, frames, path)[0] == 0
    out = tmp_path / "out.blend"

    def merge(*paths, frames=None):
        extra = ["--frames", frames] if frames else []
        args = [str(shot), "--merge", *map(str, paths), *extra, "--output", str(out)]
        return run_batch(*args, report=tmp_path / "m.json")

    code, report, stderr = merge(pieces["1-5"], pieces["4-8"])
    assert code == 5 and "overlap" in report["error"] and "overlap" in stderr
    code, report, _ = merge(pieces["1-5"], pieces["6-9"], frames="1-12")
    assert code == 5 and "cover frames 1-9, not 1-12" in report["error"]
    code, report, _ = merge(pieces["1-5"], tmp_path / "missing.ikdchunk.json")
    assert code == 5 and "cannot be read" in report["error"]
    assert not out.exists()
    other = tmp_path / "other.blend"
    punch_scene()
    bpy.ops.wm.save_as_mainfile(filepath=str(other))
    code, report, _ = run_batch(
        str(other), "--merge", str(pieces["1-5"]), "--output", str(out), report=tmp_path / "o.json"
    )
    assert code == 5 and "baked from another file" in report["error"] and report["ok"] is False
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--solve", "--bake", "--chunk-out", "c.ikdchunk.json"], "--chunk-out needs --bake"),
        (["--bake", "--chunk-out", "c.ikdchunk.json", "--output", "o.blend"], "writes no .blend"),
        (["--bake", "--frames", "9-5"], "end before they start"),
        (["--bake", "--frames", "1..9"], "are not A-B"),
        (["--solve", "--frames", "1-9"], "--frames needs --bake"),
        (["--merge", "c.ikdchunk.json"], "--merge needs --output"),
        (["--merge", "c.ikdchunk.json", "--bake", "--output", "o.blend"], "--merge runs alone"),
    ],
)
def test_chunk_and_merge_usage_errors(ikd, tmp_path, args, message):
    punch_scene()
    shot = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    args = [str(tmp_path / a) if a.endswith(("json", "blend")) else a for a in args]
    code, report, stderr = run_batch(str(shot), *args, report=tmp_path / "r.json")
    assert code == 2 and message in report["error"] and message in stderr
    assert report["ok"] is False and report["exit_code"] == 2
    assert not (tmp_path / "c.ikdchunk.json").exists() and not (tmp_path / "o.blend").exists()
