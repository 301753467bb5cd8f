"""Tier 2: the production rig of issue 18 (Rigify's human metarig with a ponytail, a braid and
a tail, 754 bones; torso and head keyed, the FK arm punching, ``IK_FK`` keyed from IK to FK),
generated once for the module. A solve pays for its own constraints only; refusals speak the
rig's words."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from scripts import production_rig as pr
from scripts.scenes import add_empty

pytestmark = pytest.mark.blender

CONTACT = 12
ARM_DYNAMIC = ["forearm_fk.L", "hand_fk.L"]


@pytest.fixture(scope="module")
def production_file(ikd, tmp_path_factory):
    return pr.production_file(str(tmp_path_factory.mktemp("production") / "production.blend"))


def open_rig(path: str) -> bpy.types.Object:
    bpy.ops.wm.open_mainfile(filepath=path)
    rig = bpy.data.objects["rig"]
    bpy.context.view_layer.objects.active = rig
    return rig


def hand_constraint(rig: bpy.types.Object, bone: str = "hand_fk.L", frame: float = CONTACT):
    """A LOCATION constraint on ``bone`` at ``frame``, its target 2 cm from where Blender
    plays the hand's tip, towards the elbow."""
    scene = bpy.context.scene
    scene.frame_set(int(frame))
    played = pr.world_tail(rig, bone)
    elbow = pr.world_head(rig, "forearm_fk.L")
    target = add_empty("Target", played + 0.02 * (elbow - played) / np.linalg.norm(elbow - played))
    bpy.context.view_layer.objects.active = rig
    item = rig.ikd.constraints.add()
    item.name, item.bone, item.kind, item.frame = "Hand", bone, "LOCATION", frame
    item.width, item.chain_length, item.target = 8.0, 2, target
    return item, target


def solve(rig: bpy.types.Object):
    return ikd_module("sides.armature").solve_armature(rig, bpy.context)


def ikd_module(name: str):
    import sys

    package = bpy.types.IKD_OT_solve.__module__.split(".operators.")[0]
    return sys.modules[f"{package}.operators.{name}"]


def arm_keys(rig: bpy.types.Object) -> dict[tuple[str, int], np.ndarray]:
    out = {}
    for fc in ikd_module("curves.channels").fcurve_collection(rig.animation_data.action, rig):
        if "_fk.L" in fc.data_path:
            buf = np.empty(2 * len(fc.keyframe_points))
            fc.keyframe_points.foreach_get("co", buf)
            out[(fc.data_path, fc.array_index)] = buf
    return out


def test_a_dynamic_arm_solves_alone_beside_an_expensive_dynamic_braid(production_file):
    """The braid at 40 Hz needs hundreds of substeps a second: with it in the plan the arm's
    solve was refused by the time budget. Only the arm's chain is simulated now, and the
    solve writes what it writes without the braid."""
    results = []
    for braid in (False, True):
        rig = open_rig(production_file)
        ikd_module("reading.kd_setup")  # the extension is loaded
        pr.make_dynamic(rig, ARM_DYNAMIC, 4.0, 0.5)
        if braid:
            pr.make_dynamic(rig, pr.CONTROLS["braid"], 40.0, 0.05)
        item, _ = hand_constraint(rig)
        outcome = solve(rig)
        assert item.status == "CONVERGED", item.message
        assert outcome.simulated == tuple(ARM_DYNAMIC)
        results.append((item.error, arm_keys(rig)))
    (error_alone, keys_alone), (error_beside, keys_beside) = results
    assert error_beside == pytest.approx(error_alone, abs=1e-9)
    assert keys_alone.keys() == keys_beside.keys()
    for path, values in keys_alone.items():
        np.testing.assert_allclose(keys_beside[path], values, atol=1e-7)


def test_the_plan_of_a_solve_holds_only_the_chains_its_constraints_reach(production_file):
    rig = open_rig(production_file)
    setup = ikd_module("reading.kd_setup")
    pr.make_dynamic(rig, ARM_DYNAMIC, 4.0, 0.5)
    pr.make_dynamic(rig, pr.CONTROLS["braid"], 40.0, 0.05)
    assert setup.reached_dynamic(rig, ["hand_fk.L"]) == set(ARM_DYNAMIC)
    assert setup.reached_dynamic(rig, ["DEF-braid.003"]) == set()  # not below the controls
    assert setup.reached_dynamic(rig, ["braid.002"]) == set(pr.CONTROLS["braid"])
    plan = setup.rig_plan(rig, 24.0, setup.reached_dynamic(rig, ["hand_fk.L"]))
    simulated = {plan.rig.names[int(b)] for b in plan.structure.bones}
    assert simulated == set(ARM_DYNAMIC) and len(plan.chains) == 1
    assert len(setup.rig_plan(rig, 24.0).chains) == 2


def test_the_time_budget_is_the_armatures_and_its_refusal_says_where_to_raise_it(
    production_file,
):
    rig = open_rig(production_file)
    pr.make_dynamic(rig, ARM_DYNAMIC, 4.0, 0.5)
    item, _ = hand_constraint(rig)
    rig.ikd.time_budget = 0.2
    with pytest.raises(RuntimeError) as refused:
        bpy.ops.ikd.solve()
    message = str(refused.value)
    assert "the budget is 2.0 GB and 200 ms" in message
    assert "raise the Time Budget (Window and Solver panel" in message
    assert "use the automatic window" not in message  # it is on already
    assert "raise the Echo Tolerance" in message
    rig.ikd.time_budget = 0.0  # no limit
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert item.status == "CONVERGED", item.message


def refusal_of(operator) -> str:
    with pytest.raises(RuntimeError) as refused:
        operator()
    return str(refused.value)


def test_refusals_name_the_rigify_control_and_the_setting_an_animator_ticks(production_file):
    rig = open_rig(production_file)
    words = ikd_module("reading.rig_words")
    assert words.is_rigify(rig)
    assert words.control_of(rig, "DEF-tail.001") == "tail.001"
    assert words.control_of(rig, "ORG-braid.002") == "braid.002"
    assert words.control_of(rig, "DEF-hand.L") == "hand_fk.L"  # past the tweak
    assert words.control_of(rig, "hand_ik.L") == "hand_ik.L"
    assert words.chain_controls(rig, "ponytail") == pr.CONTROLS["ponytail"]
    rig.pose.bones["forearm_fk.L"].ikd.dynamic = True
    item = rig.ikd.constraints.add()
    # A LOCATION constraint there is solved through the control; a VELOCITY one is not.
    item.name, item.bone, item.kind, item.frame = "Deform", "DEF-hand.L", "VELOCITY", CONTACT
    message = refusal_of(bpy.ops.ikd.solve)
    assert "its control is 'hand_fk.L': put the constraint on the control" in message


def test_an_ik_control_with_local_location_off_swings_and_an_ik_chain_bone_is_refused(
    production_file,
):
    rig = open_rig(production_file)
    scene = bpy.context.scene
    pr.make_dynamic(rig, ["hand_ik.L"], 3.0, 0.3, 1.0)
    scene.frame_set(3)  # IK_FK still half IK: the deform hand follows the IK control partly
    still = pr.world_tail(rig, "hand_ik.L")
    rig.ikd.live_preview = True
    scene.frame_set(3)
    assert np.linalg.norm(pr.world_tail(rig, "hand_ik.L") - still) > 0.005
    rig.ikd.live_preview = False
    rig.pose.bones["hand_ik.L"].ikd.dynamic = False
    pr.make_dynamic(rig, ["MCH-forearm_ik.L"])
    message = refusal_of(bpy.ops.ikd.bake)
    assert "is posed by the IK constraint" in message
    assert "make the IK control" in message


def layer_objects() -> list[str]:
    return sorted(o.name for o in bpy.data.objects if o.get("ikd_layer_of"))


def ikd_constraints(rig: bpy.types.Object) -> list[str]:
    return [
        f"{pb.name}/{c.name}" for pb in rig.pose.bones for c in pb.constraints if "IKD" in c.name
    ]


SHOWN_FRAME = 20


@pytest.mark.parametrize("chain", ["ponytail", "braid", "tail"])
def test_each_chain_is_dynamic_through_its_controls_and_the_bake_plays_the_preview(
    production_file, chain
):
    rig = open_rig(production_file)
    scene = bpy.context.scene
    tip = pr.DEFORM_TIPS[chain]
    pr.make_dynamic(rig, pr.CONTROLS[chain], 3.0, 0.3, 1.0)
    scene.frame_set(SHOWN_FRAME)
    kinematic = pr.world_tail(rig, tip)
    rig.ikd.live_preview = True
    scene.frame_set(SHOWN_FRAME)
    previewed = pr.world_tail(rig, tip)
    assert np.linalg.norm(previewed - kinematic) > 0.05, "the deform tip follows the swing"
    rig.ikd.live_preview = False
    scene.frame_set(SHOWN_FRAME)
    np.testing.assert_allclose(pr.world_tail(rig, tip), kinematic, atol=1e-6)
    assert layer_objects() == [] and ikd_constraints(rig) == []
    source = rig.animation_data.action
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    scene.frame_set(SHOWN_FRAME)
    np.testing.assert_allclose(pr.world_tail(rig, tip), previewed, atol=1e-4)
    if chain != "braid":  # (the braid's unkeyed channels keep the bake's last value)
        ikd_module("curves.channels").assign_action(rig, source)
        scene.frame_set(SHOWN_FRAME)
        np.testing.assert_allclose(pr.world_tail(rig, tip), kinematic, atol=1e-6)


def test_nothing_of_the_preview_is_saved_and_clear_removes_the_bake(production_file, tmp_path):
    rig = open_rig(production_file)
    scene = bpy.context.scene
    pr.make_dynamic(rig, pr.CONTROLS["tail"], 3.0, 0.3, 1.0)
    rig.ikd.live_preview = True
    scene.frame_set(SHOWN_FRAME)
    shown = pr.world_tail(rig, "DEF-tail.003")
    saved = str(tmp_path / "previewed.blend")
    bpy.ops.wm.save_as_mainfile(filepath=saved, copy=True)
    scene.frame_set(SHOWN_FRAME)
    np.testing.assert_allclose(pr.world_tail(rig, "DEF-tail.003"), shown, atol=1e-6)
    rig = open_rig(saved)
    assert layer_objects() == [] and ikd_constraints(rig) == []
    rig.ikd.live_preview = False
    assert bpy.ops.ikd.bake(target="IN_PLACE") == {"FINISHED"}
    assert ikd_constraints(rig) == [f"{b}/IKD bake" for b in pr.CONTROLS["tail"]]
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert layer_objects() == [] and ikd_constraints(rig) == []


def test_squash_and_stretch_and_inherit_rotation_off_swing_through_the_layer(production_file):
    rig = open_rig(production_file)
    scene = bpy.context.scene
    pose = rig.pose.bones
    rig.data.bones["braid.001"].use_inherit_rotation = False
    for frame, stretch in ((0, 1.0), (12, 1.4), (24, 0.8), (36, 1.0)):
        pose["braid.002"].scale = (1.0 / stretch**0.5, stretch, 1.0 / stretch**0.5)
        pose["braid.002"].keyframe_insert("scale", frame=frame, group="braid.002")
    pr.make_dynamic(rig, pr.CONTROLS["braid"], 3.0, 0.3, 1.0)
    scene.frame_set(12)
    kinematic = pr.world_tail(rig, "DEF-braid.003")
    rig.ikd.live_preview = True
    scene.frame_set(12)
    assert ikd_module("preview.bones").PREVIEW.errors == {}
    assert np.linalg.norm(pr.world_tail(rig, "DEF-braid.003") - kinematic) > 0.02
    stretched = pose["braid.002"]
    rest = rig.data.bones["braid.002"].length
    assert (stretched.tail - stretched.head).length == pytest.approx(1.4 * rest, rel=1e-3)
    shown = pr.world_tail(rig, "DEF-braid.003")
    rig.ikd.live_preview = False
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    scene.frame_set(12)
    np.testing.assert_allclose(pr.world_tail(rig, "DEF-braid.003"), shown, atol=1e-4)
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert layer_objects() == [] and ikd_constraints(rig) == []


def test_on_a_rig_with_constraints_a_cached_frame_change_writes_nothing(production_file):
    """The braid's controls have no constraint, but the rig has: the preview shows them
    through the layer too, so a frame change runs no write (each would make Blender evaluate
    the whole rig again) and their channels keep the animator's values."""
    rig = open_rig(production_file)
    scene = bpy.context.scene
    pr.make_dynamic(rig, pr.CONTROLS["braid"], 3.0, 0.3, 1.0)
    channels = {b: tuple(rig.pose.bones[b].rotation_quaternion) for b in pr.CONTROLS["braid"]}
    scene.frame_set(SHOWN_FRAME)
    kinematic = pr.world_tail(rig, "DEF-braid.003")
    rig.ikd.live_preview = True
    for frame in (SHOWN_FRAME - 1, SHOWN_FRAME):
        scene.frame_set(frame)
    assert np.linalg.norm(pr.world_tail(rig, "DEF-braid.003") - kinematic) > 0.05
    assert {b: tuple(rig.pose.bones[b].rotation_quaternion) for b in channels} == channels
    assert ikd_constraints(rig) == [f"{b}/IKD preview" for b in pr.CONTROLS["braid"]]
    rig.ikd.live_preview = False


BLEND = 3  # IK_FK halfway from IK to FK


def test_on_a_control_during_the_ik_fk_blend_the_deform_bone_that_misses_is_named(
    production_file,
):
    rig = open_rig(production_file)
    pr.make_dynamic(rig, ARM_DYNAMIC, 4.0, 0.5)
    item, target = hand_constraint(rig, "hand_fk.L", BLEND)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert item.status == "CONVERGED"
    rig.ikd.live_preview = True
    bpy.context.scene.frame_set(BLEND)
    goal = np.array(target.location)
    assert np.linalg.norm(pr.world_tail(rig, "hand_fk.L") - goal) <= 1e-4
    off = np.linalg.norm(pr.world_tail(rig, "DEF-hand.L") - goal)
    assert off > 0.01, "the blend puts the deform hand elsewhere"
    assert "'DEF-hand.L', which the mesh follows, is" in item.message
    assert f"{off * 1e3:.3g} mm away" in item.message
    rig.ikd.live_preview = False


@pytest.mark.parametrize("frame", [CONTACT, BLEND])
def test_a_constraint_on_the_deform_hand_is_measured_as_the_viewport_shows_it(
    production_file, frame
):
    """Solved through its FK control; where the arm is all FK it converges. In the IK/FK
    blend the deform hand follows the FK control only in part and by turns: whatever the
    solve reaches, its status and error are the viewport's."""
    rig = open_rig(production_file)
    pr.make_dynamic(rig, ARM_DYNAMIC, 4.0, 0.5)
    item, target = hand_constraint(rig, "DEF-hand.L", frame)
    goal = np.array(target.location)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    rig.ikd.live_preview = True
    bpy.context.scene.frame_set(frame)
    shown = np.linalg.norm(pr.world_tail(rig, "DEF-hand.L") - goal)
    rig.ikd.live_preview = False
    assert abs(shown - item.error) < 2e-6, "the reported error is the one the viewport shows"
    assert (item.status == "CONVERGED") == (shown <= rig.ikd.tolerance), item.message
    if frame == CONTACT:
        assert item.status == "CONVERGED", item.message
        assert "solved through its control 'hand_fk.L'" in item.message


def test_posing_an_unkeyed_bone_the_layer_shows_rebuilds_the_preview_from_that_pose(
    production_file,
):
    rig = open_rig(production_file)
    scene = bpy.context.scene
    pr.make_dynamic(rig, pr.CONTROLS["braid"], 3.0, 0.3, 1.0)
    rig.ikd.live_preview = True
    scene.frame_set(SHOWN_FRAME)
    before = pr.world_tail(rig, "DEF-braid.003")
    pb = rig.pose.bones["braid.001"]
    pb.rotation_mode = "QUATERNION"
    scene.frame_set(SHOWN_FRAME)
    posed = (0.955, 0.296, 0.0, 0.0)  # the animator's new static pose
    pb.rotation_quaternion = posed
    scene.frame_set(SHOWN_FRAME)
    after = pr.world_tail(rig, "DEF-braid.003")
    assert np.linalg.norm(after - before) > 0.01, "the new static pose is the input"
    np.testing.assert_allclose(tuple(pb.rotation_quaternion), posed, atol=1e-6)
    rig.ikd.live_preview = False
    np.testing.assert_allclose(tuple(pb.rotation_quaternion), posed, atol=1e-6)
