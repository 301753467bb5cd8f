"""Tier 1: the IKD solver on procedural rigs (numpy only)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ikd_addon.dynamics.rig import Rig
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from ikd_addon.motion.trajectory import FunctionTrajectory, PoseSamples
from ikd_addon.numerics.rotations import quat_angle_between, quat_from_rotvec
from ikd_addon.solver.bells import Bell
from ikd_addon.solver.constraints import Constraint, ConstraintError
from ikd_addon.solver.correction import BellTerm, Correction
from ikd_addon.solver.solve import SolverSettings, solve
from scripts.demo_rigs import punch_arm, smoothstep

pytestmark = pytest.mark.core

FPS = 24.0
PUNCH_WINDOW = 5.0 / FPS
TIGHT = SolverSettings(tolerance_location=1e-5, tolerance_rotation=1e-4, tolerance_velocity=1e-3)


@pytest.fixture(scope="module")
def punch():
    scene = punch_arm()
    return scene, KDSimulator(scene.rig, KDSettings(PUNCH_WINDOW))


def tail_at(sim, traj, bone, time):
    return sim.rig.to_world(sim.evaluate(traj, [time]).tail[0, sim.rig.index(bone)])


def test_punch_misses_by_several_cm_without_ikd(punch):
    scene, sim = punch
    keyed = tail_at(
        KDSimulator(scene.rig, KDSettings(0.0)), scene.trajectory, "Hand", scene.contact_time
    )
    dynamic = tail_at(sim, scene.trajectory, "Hand", scene.contact_time)
    assert 0.03 < np.linalg.norm(dynamic - keyed) < 0.15


@pytest.mark.parametrize("width_frames", [4, 8, 12, 16, 24])
def test_punch_location_converges_in_four_iterations(punch, width_frames):
    scene, sim = punch
    con = Constraint("Hand", "LOCATION", scene.contact_time, width_frames / FPS, chain_length=2)
    report = solve(sim, scene.trajectory, [con], TIGHT)
    assert report.status == "CONVERGED"
    assert report.iterations <= 4
    assert report.results[0].error < 1e-5
    assert np.all(np.diff(report.error_history) <= 0.0)
    # The correction is real: re-simulate the corrected trajectory independently.
    corrected = report.correction.apply(scene.trajectory)
    keyed = tail_at(
        KDSimulator(scene.rig, KDSettings(0.0)), scene.trajectory, "Hand", scene.contact_time
    )
    assert np.linalg.norm(tail_at(sim, corrected, "Hand", scene.contact_time) - keyed) < 1e-5
    # Outside the bell the keys are untouched.
    far = np.array([scene.contact_time - width_frames / FPS - 0.01])
    np.testing.assert_array_equal(
        corrected.sample(far).rotation, scene.trajectory.sample(far).rotation
    )


def single_bone(frequency=3.0, damping=0.7):
    rig = Rig(
        names=("Bone",),
        parents=np.array([-1]),
        rest_rotation=np.array([[1.0, 0.0, 0.0, 0.0]]),
        rest_offset=np.zeros((1, 3)),
        length=np.array([0.5]),
        dynamic=np.array([True]),
        keyed=np.array([True]),
        frequency=frequency,
        damping_ratio=damping,
        gravity_factor=0.0,
    )

    def motion(t):
        rv = np.zeros((*t.shape, 1, 3))
        rv[..., 0, 0] = 0.1 * smoothstep(t / 0.4)
        return PoseSamples(quat_from_rotvec(rv), np.zeros((*t.shape, 1, 3)))

    return rig, FunctionTrajectory(1, motion)


def test_small_angle_linear_bone_converges_in_two_iterations():
    rig, traj = single_bone()
    sim = KDSimulator(rig, KDSettings(0.3))
    con = Constraint("Bone", "POSE", 0.25, 0.2)
    report = solve(sim, traj, [con], TIGHT)
    assert report.status == "CONVERGED"
    assert report.iterations <= 2
    assert report.results[0].initial_error > 1e-3


def test_pose_at_a_key_frame(punch):
    scene, sim = punch
    con = Constraint("Forearm", "POSE", scene.contact_time, 6 / FPS, chain_length=1)
    report = solve(sim, scene.trajectory, [con], TIGHT)
    assert report.status == "CONVERGED"
    corrected = report.correction.apply(scene.trajectory)
    kd = sim.evaluate(corrected, [scene.contact_time]).local_rotation[0, 1]
    keyed = scene.trajectory.sample(np.array([scene.contact_time])).rotation[0, 1]
    assert quat_angle_between(kd, keyed) < 1e-4
    assert report.results[0].initial_error > 1e-2


def test_velocity_zero_at_contact_with_position_held(punch):
    scene, sim = punch
    t = scene.contact_time
    keyed = tail_at(KDSimulator(scene.rig, KDSettings(0.0)), scene.trajectory, "Hand", t)
    cons = [
        Constraint("Hand", "LOCATION", t, 8 / FPS, chain_length=2, target=keyed),
        Constraint("Hand", "VELOCITY", t, 8 / FPS, chain_length=2, velocity_step=1 / FPS),
    ]
    report = solve(sim, scene.trajectory, cons, TIGHT)
    assert report.status == "CONVERGED", report.message
    corrected = report.correction.apply(scene.trajectory)
    before = tail_at(sim, corrected, "Hand", t - 1 / FPS)
    after = tail_at(sim, corrected, "Hand", t + 1 / FPS)
    velocity = (after - before) * FPS / 2.0
    assert np.linalg.norm(velocity) < 1e-3
    assert np.linalg.norm(tail_at(sim, corrected, "Hand", t) - keyed) < 1e-5
    assert report.results[1].initial_error > 0.1


def test_two_location_constraints_two_frames_apart_solved_jointly(punch):
    scene, sim = punch
    t0, t1 = scene.contact_time, scene.contact_time + 2 / FPS
    kin = KDSimulator(scene.rig, KDSettings(0.0))
    targets = [tail_at(kin, scene.trajectory, "Hand", t) for t in (t0, t1)]
    cons = [
        Constraint("Hand", "LOCATION", t, 6 / FPS, chain_length=2, target=p)
        for t, p in zip((t0, t1), targets, strict=True)
    ]
    report = solve(sim, scene.trajectory, cons, TIGHT)
    assert report.status == "CONVERGED"
    corrected = report.correction.apply(scene.trajectory)
    for t, p in zip((t0, t1), targets, strict=True):
        assert np.linalg.norm(tail_at(sim, corrected, "Hand", t) - p) < 1e-5
    assert len(report.jacobians) == 1, "overlapping constraints form one group"


def ponytail():
    """A keyed, non-dynamic head turning and bobbing, with a passive 3-bone chain behind it."""
    names = ("Head", "Tail1", "Tail2", "Tail3")
    rig = Rig(
        names=names,
        parents=np.array([-1, 0, 1, 2]),
        rest_rotation=np.array(
            [
                [1.0, 0.0, 0.0, 0.0],
                quat_from_rotvec(np.array([2.6, 0.0, 0.0])),
                [1.0, 0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0, 0.0],
            ]
        ),
        rest_offset=np.array(
            [[0.0, 0.0, 1.6], [0.0, 0.2, -0.05], [0.0, 0.1, 0.0], [0.0, 0.1, 0.0]]
        ),
        length=np.array([0.2, 0.1, 0.1, 0.1]),
        dynamic=np.array([False, True, True, True]),
        keyed=np.array([True, False, False, False]),
        frequency=2.0,
        damping_ratio=0.4,
        gravity_factor=1.0,
    )

    def motion(t):
        rv = np.zeros((*t.shape, 4, 3))
        rv[..., 0, 2] = 0.9 * smoothstep(t / 0.5) - 0.9 * smoothstep((t - 0.8) / 0.5)
        rv[..., 0, 0] = 0.2 * np.sin(2 * np.pi * 1.2 * t)
        rot = quat_from_rotvec(rv)
        return PoseSamples(rot, np.zeros((*t.shape, 4, 3)))

    return rig, FunctionTrajectory(4, motion)


def test_passive_chain_tip_meets_a_reachable_target():
    rig, traj = ponytail()
    sim = KDSimulator(rig, KDSettings(0.6))
    t = 0.9
    # Reachable by construction: where a known bell on the head puts the tip.
    known = Correction([BellTerm(Bell(t, 0.4), (0,), np.array([[0.15, -0.1, 0.1]]))])
    target = tail_at(sim, known.apply(traj), "Tail3", t)
    assert np.linalg.norm(target - tail_at(sim, traj, "Tail3", t)) > 0.02
    con = Constraint("Tail3", "LOCATION", t, 0.4, target=target)
    report = solve(sim, traj, [con], TIGHT)
    assert report.status == "CONVERGED", report.message
    assert report.correction.bones == [0], "only the keyed head can be corrected"
    corrected = report.correction.apply(traj)
    assert np.linalg.norm(tail_at(sim, corrected, "Tail3", t) - target) < 1e-5


def test_out_of_reach_target_is_unreachable_and_never_worse(punch):
    scene, sim = punch
    con = Constraint(
        "Hand",
        "LOCATION",
        scene.contact_time,
        8 / FPS,
        chain_length=2,
        target=np.array([0.0, 3.0, 1.4]),
    )
    report = solve(sim, scene.trajectory, [con], TIGHT)
    assert report.status == "UNREACHABLE"
    history = np.array(report.error_history)
    assert np.all(np.isfinite(history))
    assert np.all(np.diff(history) <= 0.0)
    result = report.results[0]
    assert result.error < result.initial_error
    assert result.error > 1.0  # the arm is 0.67 m long: the target is over 2 m away
    for term in report.correction.terms:
        assert np.all(np.isfinite(term.amplitude))
        assert np.all(np.linalg.norm(term.amplitude, axis=1) <= TIGHT.max_amplitude + 1e-12)


def test_bad_constraints_are_refused(punch):
    scene, sim = punch
    with pytest.raises(ConstraintError, match="width"):
        solve(sim, scene.trajectory, [Constraint("Hand", "LOCATION", 0.5, 0.0)])
    with pytest.raises(ValueError, match="not in the armature"):
        solve(sim, scene.trajectory, [Constraint("Foot", "LOCATION", 0.5, 0.2)])
    with pytest.raises(ConstraintError, match="finite"):
        solve(
            sim,
            scene.trajectory,
            [Constraint("Hand", "LOCATION", 0.5, 0.2, target=np.array([np.nan, 0.0, 0.0]))],
        )


def test_core_imports_without_blender():
    root = Path(__file__).resolve().parents[1]
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('bpy', 'mathutils', 'bmesh', 'bpy_extras'):\n"
        "            raise ImportError('blocked ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import pkgutil, importlib, ikd_addon\n"
        "for m in pkgutil.walk_packages(ikd_addon.__path__, 'ikd_addon.'):\n"
        "    importlib.import_module(m.name)\n"
        "print('ok')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=False
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
