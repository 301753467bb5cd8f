"""Tier 2: every property and operator of the extension says what it does (a tooltip), in
one line without a closing period, and the numbers a user types say their unit and space."""

from __future__ import annotations

import bpy
import pytest

pytestmark = pytest.mark.blender

BLENDER_OWN = {"rna_type"}


def property_groups():
    from ikd.operators.settings import properties

    return list(properties.classes)


def operators():
    return [getattr(bpy.ops.ikd, name).get_rna_type() for name in dir(bpy.ops.ikd)]


def _problem(text: str) -> str | None:
    if not text.strip():
        return "no description"
    if text != text.strip() or "\n" in text or "  " in text:
        return "stray space or line break"
    if text.endswith("."):
        return "a closing period (Blender adds none, other tooltips have none)"
    if "(s)" in text:
        return "a plural written as (s)"
    return None


def test_every_property_and_operator_has_a_tooltip(ikd):
    problems = []
    for cls in property_groups():
        for prop in cls.bl_rna.properties:
            if prop.identifier not in BLENDER_OWN:
                why = _problem(prop.description)
                if why:
                    problems.append((cls.__name__, prop.identifier, why))
    ops = operators()
    assert len(ops) >= 10
    for rna in ops:
        why = _problem(rna.description)
        if why:
            problems.append((rna.identifier, "", why))
        for prop in rna.properties:
            if prop.identifier not in BLENDER_OWN:
                why = _problem(prop.description)
                if why:
                    problems.append((rna.identifier, prop.identifier, why))
    assert not problems, problems


@pytest.mark.parametrize(
    "owner, prop, words",
    [
        ("IKD_PG_constraint", "target_location", ("world space", "scene units")),
        ("IKD_PG_constraint", "target_velocity", ("world space", "per second")),
        ("IKD_PG_constraint", "width", ("frames",)),
        ("IKD_PG_constraint", "error", ("m, rad or m/s",)),
        ("IKD_PG_bone", "frequency", ("per second",)),
        ("IKD_PG_settings", "tolerance", ("metres", "radians", "m/s")),
        ("IKD_PG_settings", "time_budget", ("seconds",)),
        ("IKD_PG_bone", "static_rotation", ("local",)),
    ],
)
def test_numbers_say_their_unit_and_space(ikd, owner, prop, words):
    cls = next(c for c in property_groups() if c.__name__ == owner)
    text = cls.bl_rna.properties[prop].description
    for word in words:
        assert word in text, (prop, word, text)
