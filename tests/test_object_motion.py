"""Tier 1: an animated armature object drives the dynamics with its world motion."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon.dynamics.rig import Rig
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from ikd_addon.motion.trajectory import FunctionTrajectory, PoseSamples, SampledTrajectory
from ikd_addon.numerics.rotations import quat_from_rotvec
from ikd_addon.solver.constraints import Constraint
from ikd_addon.solver.solve import SolverSettings, solve
from scripts.demo_rigs import smoothstep

pytestmark = pytest.mark.core

FPS = 24.0
ARM_OFFSETS = np.array([[0.1, 0.2, 0.3], [0.0, 0.35, 0.0]])
ARM_REST = quat_from_rotvec(np.array([[0.3, 0.0, -0.4], [0.0, 0.2, 0.0]]))


def carrier_motion(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A walk-like world motion: forward travel with a bob, a turn, a sway."""
    ramp = smoothstep(t / 0.8)
    location = np.stack(
        (
            1.5 * t * ramp,
            0.05 * np.sin(2 * np.pi * 2.0 * t),
            1.0 + 0.04 * np.cos(2 * np.pi * 2.0 * t),
        ),
        -1,
    )
    rv = np.stack((0.1 * np.sin(2 * np.pi * 1.0 * t), 0.0 * t, 0.8 * smoothstep(t - 0.5)), -1)
    return quat_from_rotvec(rv), location


def arm_keys(t: np.ndarray) -> np.ndarray:
    rv = np.zeros((*t.shape, 2, 3))
    rv[..., 0, 0] = 0.4 * np.sin(2 * np.pi * 0.7 * t)
    rv[..., 1, 2] = -0.6 * smoothstep((t - 0.3) / 0.4)
    return quat_from_rotvec(rv)


def arm_rig(with_root: bool) -> Rig:
    names = ("Root", "Upper", "Lower") if with_root else ("Upper", "Lower")
    parents = np.array([-1, 0, 1]) if with_root else np.array([-1, 0])
    count = len(names)
    rest = np.vstack(([[1.0, 0.0, 0.0, 0.0]] if with_root else []) + [ARM_REST])
    offsets = np.vstack(([[0.0, 0.0, 0.0]] if with_root else []) + [ARM_OFFSETS])
    dynamic = np.ones(count, bool)
    dynamic[0] = not with_root
    return Rig(
        names=names,
        parents=parents,
        rest_rotation=rest,
        rest_offset=offsets,
        length=np.full(count, 0.3),
        dynamic=dynamic,
        keyed=np.ones(count, bool),
        frequency=2.5,
        damping_ratio=0.35,
        gravity_factor=1.0,
    )


def moving_root() -> tuple[Rig, FunctionTrajectory]:
    """The motion carried by a keyed root bone of a still armature object."""

    def motion(t: np.ndarray) -> PoseSamples:
        rot_root, loc_root = carrier_motion(t)
        rot = np.concatenate((rot_root[..., None, :], arm_keys(t)), axis=-2)
        loc = np.zeros((*t.shape, 3, 3))
        loc[..., 0, :] = loc_root
        return PoseSamples(rot, loc)

    return arm_rig(True), FunctionTrajectory(3, motion)


def moving_object() -> tuple[Rig, FunctionTrajectory]:
    """The same motion carried by the armature object itself."""

    def motion(t: np.ndarray) -> PoseSamples:
        rot_obj, loc_obj = carrier_motion(t)
        return PoseSamples(arm_keys(t), np.zeros((*t.shape, 2, 3)), rot_obj, loc_obj)

    return arm_rig(False), FunctionTrajectory(2, motion)


def test_moving_the_object_is_moving_a_keyed_root_bone():
    times = np.arange(0, 60) / FPS
    settings = KDSettings(0.5, frame_rate=FPS)
    rig_a, traj_a = moving_root()
    rig_b, traj_b = moving_object()
    a = KDSimulator(rig_a, settings).evaluate(traj_a, times)
    b = KDSimulator(rig_b, settings).evaluate(traj_b, times)
    np.testing.assert_allclose(b.world_tail, a.world_tail[:, 1:], atol=1e-10)
    # The local pose Blender would show is the same too.
    np.testing.assert_allclose(
        np.abs(np.sum(b.local_rotation * a.local_rotation[:, 1:], -1)), 1.0, atol=1e-12
    )
    # And the world motion matters: with the object standing still the arm swings otherwise.
    still = KDSimulator(rig_b, settings).evaluate(
        FunctionTrajectory(2, lambda t: PoseSamples(arm_keys(t), np.zeros((*t.shape, 2, 3)))), times
    )
    assert np.max(np.abs(still.local_rotation - b.local_rotation)) > 0.05


def test_object_motion_reaches_the_pose_whatever_the_batch():
    rig, traj = moving_object()
    sim = KDSimulator(rig, KDSettings(0.5, frame_rate=FPS))
    times = np.arange(0, 60) / FPS
    together = sim.evaluate(traj, times)
    for k in (0, 31, 59):
        one = sim.evaluate(traj, times[k : k + 1])
        np.testing.assert_array_equal(one.world_tail[0], together.world_tail[k])
    threaded = sim.evaluate(traj, times, workers=2)
    np.testing.assert_array_equal(threaded.world_tail, together.world_tail)


def test_a_sampled_trajectory_carries_the_object_motion():
    rig, traj = moving_object()
    frames = np.arange(-24, 72) / FPS
    s = traj.sample(frames)
    sampled = SampledTrajectory(
        frames[0], 1.0 / FPS, s.rotation, s.location, s.object_rotation, s.object_location
    )
    sim = KDSimulator(rig, KDSettings(0.5, frame_rate=FPS))
    times = np.arange(10, 40) / FPS
    exact = sim.evaluate(traj, times).world_tail
    resampled = sim.evaluate(sampled, times).world_tail
    assert np.max(np.linalg.norm(exact - resampled, axis=-1)) < 5e-3


def test_a_location_target_is_met_in_the_world_on_a_moving_object():
    rig, traj = moving_object()
    sim = KDSimulator(rig, KDSettings(0.5, frame_rate=FPS))
    t = 30 / FPS
    keyed = KDSimulator(rig, KDSettings(0.0)).evaluate(traj, [t]).world_tail[0, 1]
    con = Constraint("Lower", "LOCATION", t, 8 / FPS, chain_length=1)
    report = solve(sim, traj, [con], SolverSettings(tolerance_location=1e-5))
    assert report.status == "CONVERGED", report.message
    corrected = report.correction.apply(traj)
    got = sim.evaluate(corrected, [t]).world_tail[0, 1]
    assert np.linalg.norm(got - keyed) < 1e-5
    uncorrected = sim.evaluate(traj, [t]).world_tail[0, 1]
    assert np.linalg.norm(uncorrected - keyed) > 0.01
