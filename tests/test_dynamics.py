"""Tier 1: the seven dynamics requirements of docs/physics.md, numpy only."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ikd_addon.dynamics.rig import Rig, RigError
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from ikd_addon.motion.trajectory import FunctionTrajectory, PoseSamples, SampledTrajectory
from ikd_addon.numerics.rotations import quat_angle_between, quat_from_rotvec, quat_multiply
from scripts.demo_rigs import punch_arm, smoothstep

pytestmark = pytest.mark.core

FPS = 24.0


def two_bone_swing(
    frequency: float = 3.0, damping: float = 0.3, gravity: float = 0.0, stop: float = 0.5
) -> tuple[Rig, FunctionTrajectory]:
    """A keyed, non-dynamic parent swings 1.2 rad and stops; a dynamic child hangs off it."""
    rig = Rig(
        names=("Parent", "Child"),
        parents=np.array([-1, 0]),
        rest_rotation=np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)),
        rest_offset=np.array([[0.0, 0.0, 1.0], [0.0, 0.5, 0.0]]),
        length=np.array([0.5, 0.4]),
        dynamic=np.array([False, True]),
        keyed=np.array([True, False]),
        frequency=frequency,
        damping_ratio=damping,
        gravity_factor=gravity,
    )

    def motion(t: np.ndarray) -> PoseSamples:
        angle = 1.2 * smoothstep(t / stop)
        rv = np.zeros((*t.shape, 2, 3))
        rv[..., 0, 2] = angle
        return PoseSamples(quat_from_rotvec(rv), np.zeros((*t.shape, 2, 3)))

    return rig, FunctionTrajectory(2, motion)


def child_deviation(
    rig: Rig, traj: FunctionTrajectory, window: float, times: np.ndarray
) -> np.ndarray:
    pose = KDSimulator(rig, KDSettings(window)).evaluate(traj, times)
    keyed = traj.sample(times).rotation[:, 1]
    return quat_angle_between(pose.local_rotation[:, 1], keyed)


def test_infinite_stiffness_and_zero_window_give_the_keys():
    scene = punch_arm()
    times = np.arange(0, 30) / FPS
    kin = KDSimulator(scene.rig, KDSettings(0.0)).evaluate(scene.trajectory, times)
    keyed = scene.trajectory.sample(times)
    np.testing.assert_array_equal(
        kin.local_rotation, keyed.rotation / np.linalg.norm(keyed.rotation, axis=-1, keepdims=True)
    )
    errors = []
    for frequency in (50.0, 200.0):
        rig = punch_arm(frequency=frequency, damping_ratio=1.0, gravity_factor=0.0).rig
        sim = KDSimulator(rig, KDSettings(0.05, substep_hz=20000.0))
        dyn = sim.evaluate(scene.trajectory, times)
        errors.append(np.max(np.linalg.norm(dyn.tail - kin.tail, axis=-1)))
    assert errors[1] < 2e-3
    # The damper tracks the keyed angular velocity, so what is left is the keyed acceleration
    # over the spring rate: the error falls like 1 / frequency^2 (16x for 4x the frequency).
    assert 10.0 < errors[0] / errors[1] < 22.0


@pytest.mark.parametrize("window", [0.1, 0.5, 2.0])
def test_held_pose_without_gravity_stays_put(window):
    scene = punch_arm(gravity_factor=0.0)
    held = scene.trajectory.sample(np.array([0.5]))

    def motion(t: np.ndarray) -> PoseSamples:
        return PoseSamples(np.repeat(held.rotation, len(t), 0), np.repeat(held.location, len(t), 0))

    traj = FunctionTrajectory(3, motion)
    times = np.array([0.0, 1.0, 10.0])
    pose = KDSimulator(scene.rig, KDSettings(window)).evaluate(traj, times)
    kin = KDSimulator(scene.rig, KDSettings(0.0)).evaluate(traj, times)
    assert np.max(np.abs(pose.tail - kin.tail)) < 1e-12
    assert np.max(quat_angle_between(pose.local_rotation, kin.local_rotation)) < 1e-12


def test_lag_then_follow_through_decays_with_its_damping():
    frequency, damping = 3.0, 0.15
    rig, traj = two_bone_swing(frequency, damping, stop=0.4)
    times = np.arange(0.0, 2.5, 1.0 / 240.0)
    window = 3.0  # long enough that every frame sees the whole history
    pose = KDSimulator(rig, KDSettings(window)).evaluate(traj, times)
    # The keyed parent follows its keys exactly (it swings the full 1.2 rad), so the child's
    # local rotation is its lag behind the parent.
    keyed_parent = traj.sample(times).rotation[:, 0]
    assert np.max(quat_angle_between(pose.local_rotation[:, 0], keyed_parent)) < 1e-12
    assert quat_angle_between(keyed_parent[-1], [1.0, 0.0, 0.0, 0.0]) == pytest.approx(1.2)
    # Signed lag about the swing axis (z): the child trails the parent while it accelerates.
    rel = quat_multiply(pose.local_rotation[:, 1], [1.0, 0.0, 0.0, 0.0])
    signed = 2.0 * np.arctan2(rel[:, 3], rel[:, 0])
    accelerating = (times > 0.05) & (times < 0.2)
    assert np.all(signed[accelerating] < 0.0), "the child must lag behind the parent"
    assert np.max(signed[(times > 0.3) & (times < 0.8)]) > 0.05, "and then overshoot"
    # After the parent stops, peaks of |deviation| decay like exp(-zeta w0 t).
    after = times > 0.5
    dev = np.abs(signed[after])
    t_after = times[after]
    peaks = [k for k in range(1, len(dev) - 1) if dev[k] >= dev[k - 1] and dev[k] > dev[k + 1]]
    assert len(peaks) >= 4
    rate = -np.polyfit(t_after[peaks], np.log(dev[peaks]), 1)[0]
    expected = damping * 2.0 * math.pi * frequency
    assert rate == pytest.approx(expected, rel=0.1)


def test_history_free_any_order_is_bitwise_identical():
    scene = punch_arm()
    sim = KDSimulator(scene.rig, KDSettings(5.0 / FPS))
    times = np.arange(0, 37) / FPS
    sequential = sim.evaluate(scene.trajectory, times)
    order = np.random.default_rng(7).permutation(len(times))
    shuffled = sim.evaluate(scene.trajectory, times[order])
    np.testing.assert_array_equal(shuffled.tail, sequential.tail[order])
    np.testing.assert_array_equal(shuffled.local_rotation, sequential.local_rotation[order])
    threaded = sim.evaluate(scene.trajectory, times[order], workers=2)
    np.testing.assert_array_equal(threaded.tail, shuffled.tail)
    np.testing.assert_array_equal(threaded.local_rotation, shuffled.local_rotation)
    for k in (0, 12, 36, 5):
        one = sim.evaluate(scene.trajectory, times[k : k + 1])
        np.testing.assert_array_equal(one.tail[0], sequential.tail[k])
        np.testing.assert_array_equal(one.local_rotation[0], sequential.local_rotation[k])


def test_key_edit_changes_only_frames_whose_window_reaches_it():
    scene = punch_arm()
    window = 5.0 / FPS
    sim = KDSimulator(scene.rig, KDSettings(window))
    tau, half = 20.0 / FPS, 1.0 / FPS

    def edited(t: np.ndarray) -> PoseSamples:
        base = scene.trajectory.sample(t)
        s = (t - tau) / half
        bump = np.where(np.abs(s) < 1.0, (1.0 - s * s) ** 3, 0.0) * 0.2
        rv = np.zeros((*t.shape, 3, 3))
        rv[..., 1, 0] = bump
        return PoseSamples(quat_multiply(base.rotation, quat_from_rotvec(rv)), base.location)

    times = np.arange(0, 37) / FPS
    a = sim.evaluate(scene.trajectory, times)
    b = sim.evaluate(FunctionTrajectory(3, edited), times)
    changed = np.any(a.tail != b.tail, axis=(1, 2))
    reaches = (times > tau - half) & (times - window < tau + half + 1e-9)
    assert np.all(changed <= reaches), "frames whose window misses the edit must not change"
    assert changed[reaches].sum() >= reaches.sum() - 2


def test_window_converges_to_the_full_simulation():
    frequency, damping = 2.0, 0.25
    rig, _ = two_bone_swing(frequency, damping)

    def motion(t: np.ndarray) -> PoseSamples:
        ramp = smoothstep(t / 0.5)  # held before the shot starts at t = 0
        angle = ramp * (0.8 * np.sin(2 * np.pi * 0.7 * t) + 0.4 * np.sin(2 * np.pi * 1.9 * t))
        rv = np.zeros((*t.shape, 2, 3))
        rv[..., 0, 2] = angle
        return PoseSamples(quat_from_rotvec(rv), np.zeros((*t.shape, 2, 3)))

    traj = FunctionTrajectory(2, motion)
    times = np.arange(3.0, 4.0, 1.0 / FPS)
    windows = np.array([0.25, 0.5, 0.75, 1.0])

    def tails(window: float) -> np.ndarray:
        return KDSimulator(rig, KDSettings(window)).evaluate(traj, times).tail[:, 1]

    gaps = np.array([np.max(np.linalg.norm(tails(w) - tails(2 * w), axis=-1)) for w in windows])
    assert np.all(np.diff(gaps) < 0.0)
    rate = -np.polyfit(windows, np.log(gaps), 1)[0]
    expected = damping * 2.0 * math.pi * frequency
    assert 0.5 * expected < rate < 2.0 * expected
    # Against the full simulation from the shot's first frame (window reaching back to t = 0).
    full = np.array(
        [KDSimulator(rig, KDSettings(t)).evaluate(traj, [t]).tail[0, 1] for t in times[::6]]
    )
    long_window = tails(2.0)[::6]
    short_window = tails(0.25)[::6]
    assert np.max(np.linalg.norm(long_window - full, axis=-1)) < 0.02 * np.max(
        np.linalg.norm(short_window - full, axis=-1)
    )


def test_frame_rate_independence_24_vs_60_fps():
    scene = punch_arm()
    window = 0.25
    sim = KDSimulator(scene.rig, KDSettings(window))
    common = np.arange(0, 31, 2) / FPS  # times that are frames at both rates
    # The same motion queried on 24 and 60 fps frames: substeps are in seconds, so the poses
    # at common times are the same simulation.
    at24 = sim.evaluate(scene.trajectory, np.arange(0, 31) / FPS).tail[::2]
    at60 = sim.evaluate(scene.trajectory, np.arange(0, 76) / 60.0).tail[::5]
    np.testing.assert_allclose(at24, at60, atol=1e-12)
    # Keys sampled at 24 and at 60 fps (the same motion keyed at two rates) agree within the
    # resampling error of the keys, and 60 fps is the closer one.
    results = []
    for fps in (24.0, 60.0):
        frames = np.arange(-10, int(2.0 * fps)) / fps
        s = scene.trajectory.sample(frames)
        traj = SampledTrajectory(frames[0], 1.0 / fps, s.rotation, s.location)
        results.append(sim.evaluate(traj, common).tail)
    exact = sim.evaluate(scene.trajectory, common).tail
    diff = np.max(np.linalg.norm(results[0] - results[1], axis=-1))
    e24 = np.max(np.linalg.norm(results[0] - exact, axis=-1))
    e60 = np.max(np.linalg.norm(results[1] - exact, axis=-1))
    assert diff < 5e-3
    assert e60 < e24


def test_scale_independence_rig_scaled_100x():
    small = punch_arm()
    big = punch_arm(scale=100.0)
    big.rig.world_scale = 0.01  # an armature in centimetres under a 0.01 scale, as glTF does
    times = np.arange(0, 30, 2) / FPS
    a = KDSimulator(small.rig, KDSettings(5 / FPS)).evaluate(small.trajectory, times)
    b = KDSimulator(big.rig, KDSettings(5 / FPS)).evaluate(big.trajectory, times)
    np.testing.assert_allclose(big.rig.to_world(b.tail), small.rig.to_world(a.tail), atol=1e-9)
    # Same rig in its own units (x100, gravity in those units): same angles, tails x100.
    own = punch_arm(scale=100.0)
    own.rig.gravity = own.rig.gravity * 100.0
    c = KDSimulator(own.rig, KDSettings(5 / FPS)).evaluate(own.trajectory, times)
    np.testing.assert_allclose(c.tail, 100.0 * a.tail, atol=1e-7)
    assert np.max(quat_angle_between(c.local_rotation, a.local_rotation)) < 1e-9


def test_too_stiff_for_the_substep_is_refused():
    rig = punch_arm(frequency=100.0).rig
    with pytest.raises(RigError, match="too stiff"):
        KDSimulator(rig, KDSettings(0.2, substep_hz=240.0))


def test_nan_keys_are_refused():
    scene = punch_arm()

    def bad(t: np.ndarray) -> PoseSamples:
        s = scene.trajectory.sample(t)
        s.rotation[..., 0, 0] = np.nan
        return s

    sim = KDSimulator(scene.rig, KDSettings(0.2))
    with pytest.raises(RigError, match="NaN"):
        sim.evaluate(FunctionTrajectory(3, bad), [0.5])


def test_rod_length_sets_the_inertia_not_the_tail():
    """A bone with a token length but a long limb (glTF) swings like the limb."""

    def hanging(rod: float) -> tuple[float, float]:
        rig = Rig(
            names=("Bone",),
            parents=np.array([-1]),
            rest_rotation=np.array([[1.0, 0.0, 0.0, 0.0]]),
            rest_offset=np.zeros((1, 3)),
            length=np.array([0.01]),
            rod_length=np.array([rod]),
            dynamic=np.array([True]),
            keyed=np.array([True]),
            frequency=3.0,
            damping_ratio=1.0,
            gravity_factor=1.0,
        )
        traj = FunctionTrajectory(
            1,
            lambda t: PoseSamples(
                np.tile([1.0, 0.0, 0.0, 0.0], (*t.shape, 1, 1)), np.zeros((*t.shape, 1, 3))
            ),
        )
        pose = KDSimulator(rig, KDSettings(3.0)).evaluate(traj, [5.0])
        sag = float(quat_angle_between(pose.local_rotation[0, 0], [1.0, 0.0, 0.0, 0.0]))
        return sag, float(np.linalg.norm(pose.tail[0, 0] - pose.head[0, 0]))

    short_sag, short_tail = hanging(0.2)
    long_sag, long_tail = hanging(0.4)
    # Gravity torque over rod inertia goes like 1 / l: twice the rod, about half the sag.
    assert long_sag == pytest.approx(short_sag / 2.0, rel=0.1)
    assert short_tail == pytest.approx(0.01) and long_tail == pytest.approx(0.01)
