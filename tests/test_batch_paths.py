"""Tier 1: the batch command's file names from untrusted armature names, and its comparison of
paths that may name one file (``scripts/batch_paths.py``)."""

from __future__ import annotations

import os

import pytest

from scripts.batch_paths import (
    FALLBACK_STEM,
    MAX_STEM,
    clash,
    inside,
    picture_stem,
    picture_stems,
    same_file,
)

pytestmark = pytest.mark.core


@pytest.mark.parametrize(
    ("name", "stem"),
    [
        ("PunchRig", "PunchRig"),
        ("Rig.001", "Rig.001"),
        ("Bras gauche é", "Bras gauche é"),
        ("../../x", "_.._x"),
        ("/etc/passwd", "_etc_passwd"),
        ("a/b", "a_b"),
        ("a\\b:c*?", "a_b_c__"),
        ("nul\x00byte", "nul_byte"),
        ("tab\there\n", "tab_here_"),
        ("CON", "_CON"),
        ("con.png", "_con.png"),
        ("LPT1", "_LPT1"),
        ("COMPUTER", "COMPUTER"),
        ("..", FALLBACK_STEM),
        ("", FALLBACK_STEM),
        (" . ", FALLBACK_STEM),
        (".hidden", "hidden"),
    ],
)
def test_picture_stem(name, stem):
    assert picture_stem(name) == stem
    assert "/" not in stem and "\\" not in stem and "\x00" not in stem
    assert not stem.startswith(".") and stem not in ("", "..")


def test_a_long_name_is_cut():
    assert len(picture_stem("x" * 300)) == MAX_STEM


def test_names_that_sanitise_alike_get_their_own_stems():
    stems = picture_stems(["a/b", "a_b", "A_B", "a:b", "a_b-2"])
    assert stems == {
        "a/b": "a_b",
        "a_b": "a_b-2",
        "A_B": "A_B-3",
        "a:b": "a_b-4",
        "a_b-2": "a_b-2-2",
    }
    assert len({s.casefold() for s in stems.values()}) == len(stems)


def test_same_file_sees_through_links_and_dots(tmp_path):
    shot = tmp_path / "shot.blend"
    shot.write_bytes(b"BLENDER")
    (tmp_path / "sub").mkdir()
    (tmp_path / "link.blend").symlink_to(shot)
    os.link(shot, tmp_path / "hard.blend")
    assert same_file(shot, tmp_path / "sub" / ".." / "shot.blend")
    assert same_file(shot, tmp_path / "link.blend")
    assert same_file(tmp_path / "hard.blend", shot)
    assert not same_file(shot, tmp_path / "other.blend")
    assert not same_file(shot, None)
    assert clash(tmp_path / "link.blend", [("--output", None), ("input file", shot)]) == (
        "input file"
    )
    assert clash(tmp_path / "new.json", [("input file", shot)]) is None


def test_inside_refuses_a_link_planted_in_the_folder(tmp_path):
    folder = tmp_path / "pictures"
    folder.mkdir()
    (tmp_path / "victim.txt").write_text("keep")
    (folder / "Rig_still.png").symlink_to(tmp_path / "victim.txt")
    assert inside(folder, folder / "Rig_path.png")
    assert not inside(folder, folder / "Rig_still.png")
    assert not inside(folder, folder / ".." / "Rig_path.png")
