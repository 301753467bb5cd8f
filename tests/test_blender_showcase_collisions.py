"""Tier 2: the collisions showcase of issue 21 (``scripts/showcase/collisions.py``): on a Rigify
human, Body Colliders fits capsules to the skin (the thighs, the spine, the shoulders; not the
dynamic chains' own deform bones); the ponytail and the skirt stay out of them at every frame
and quarter frame while without the collection they go deep inside; the breeze moves the hair;
the ponytail's constraint converges, and the bake plays what the preview shows."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from collider_rig import deepest, kd_pose, ordered

from scripts.scenes import assign_action

pytestmark = pytest.mark.blender

MM = 1e-3


@pytest.fixture(scope="module")
def shot(ikd):
    """The scene, built once (Rigify generates the rig); each test puts back what it changes."""
    from scripts.showcase import collisions

    return collisions.build()


def _groups():
    from scripts.showcase import collisions

    return {
        "ponytail": collisions.PONYTAIL,
        "skirt": tuple(name for chain in collisions.SKIRT for name in chain),
    }


def _depths(rig, frames) -> dict[str, float]:
    """How deep each group's capsules go into the body at ``frames``, simulated once."""
    _, pose = kd_pose(rig, frames)
    names = [b.name for b in ordered(rig)]
    collection = f"{rig.name} Colliders"  # what Body Colliders made (unset here or not)
    out = {}
    for group, bones in _groups().items():
        rows = [names.index(b) for b in bones]
        heads, tails = pose.world_head[:, rows], pose.world_tail[:, rows]
        out[group] = deepest(rig, frames, heads, tails, bones=bones, collection=collection)
    return out


def test_body_colliders_made_capsules_of_the_body_and_not_of_the_chains(shot):
    from ikd.operators.reading.colliders import read_colliders

    (rig,) = shot.armatures
    scene = bpy.context.scene
    assert rig.ikd.collision_collection is not None
    assert rig.name in rig.ikd.collision_collection.objects
    bones = rig.data.bones
    for name, radius in (("DEF-thigh.L", 0.08), ("DEF-spine.003", 0.12), ("DEF-shoulder.R", 0.055)):
        assert bones[name].head_radius == pytest.approx(radius, abs=0.005)
    colliders = read_colliders(rig, scene.frame_start, scene.frame_start, scene.render.fps)
    names = {n.split(":", 1)[1] for n in colliders.names}
    assert {"DEF-thigh.L", "DEF-thigh.R.001", "DEF-spine.003", "DEF-shoulder.L"} <= names
    # The chains' own deform bones follow their dynamic controls: never colliders of them.
    assert not {n for n in names if n.startswith(("DEF-ponytail", "DEF-skirt"))}


def test_the_ponytail_and_the_skirt_stay_out_of_the_body(shot):
    (rig,) = shot.armatures
    scene = bpy.context.scene
    frames = np.arange(scene.frame_start, scene.frame_end + 0.01, 0.25)
    collection = rig.ikd.collision_collection
    rig.ikd.collision_collection = None
    try:
        without = _depths(rig, frames)
    finally:
        rig.ikd.collision_collection = collection
    with_body = _depths(rig, frames)
    # Teeth: the head tilted back presses the ponytail into the back, the steps the thighs
    # into the skirt.
    assert without["ponytail"] < -50 * MM and without["skirt"] < -30 * MM, without
    assert min(with_body.values()) > -1 * MM, with_body


def test_the_breeze_moves_the_hair(shot):
    (rig,) = shot.armatures
    from scripts.showcase import collisions

    wind = bpy.data.objects["Breeze"].field
    strength = wind.strength
    frames = np.array([0.0, 4.0, 8.0])
    tip = [b.name for b in ordered(rig)].index(collisions.PONYTAIL[-1])
    tips = {}
    try:
        for value in (0.0, strength):
            wind.strength = value
            tips[value] = kd_pose(rig, frames)[1].world_tail[:, tip]
    finally:
        wind.strength = strength
    assert strength > 0.0
    assert np.max(np.linalg.norm(tips[strength] - tips[0.0], axis=1)) > 10 * MM


def test_the_ponytail_constraint_converges_and_the_bake_plays_the_preview(shot):
    from scripts.batch import _solving

    (rig,) = shot.armatures
    scene = bpy.context.scene
    solving, baking = _solving()
    bpy.context.view_layer.objects.active = rig
    outcome = solving.solve_armature(rig, bpy.context)
    (item,) = rig.ikd.constraints
    assert item.status == "CONVERGED", (item.status, item.message)
    # the swing and the breeze take the tip away; the solved keys bring it back
    assert outcome.report.results[0].initial_error > 0.05
    assert max(outcome.reread_errors) <= rig.ikd.tolerance
    baked = baking.bake_armature(rig, scene)
    frames = (6, 12, 20, 29, 35, 41)
    tips = [f"DEF-{b}" for b in (_groups()["ponytail"][-1], *_groups()["skirt"][1::2])]

    def shown() -> np.ndarray:
        rows = []
        for frame in frames:
            scene.frame_set(frame)
            bpy.context.view_layer.update()
            rows.append([np.array(rig.matrix_world @ rig.pose.bones[b].tail) for b in tips])
        return np.array(rows)

    rig.ikd.live_preview = True
    previewed = shown()
    rig.ikd.live_preview = False
    keyed = shown()
    source = rig.animation_data.action
    assign_action(rig, baked)
    try:
        played = shown()
    finally:
        assign_action(rig, source)
    assert np.max(np.linalg.norm(previewed - keyed, axis=2)) > 0.02  # the preview is KD
    np.testing.assert_allclose(played, previewed, atol=1e-4)
