"""Tier 1: the window integrator against its oracle, its accuracy and order, chain windows."""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference_kd import simulate

from ikd_addon.dynamics.rig import Rig, RigError
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from ikd_addon.motion.trajectory import FunctionTrajectory, PoseSamples
from ikd_addon.numerics.rotations import quat_from_rotvec
from scripts.demo_rigs import punch_arm, smoothstep

pytestmark = pytest.mark.core

FPS = 24.0
FRAMES = np.arange(0, 37) / FPS


def mixed_rig() -> tuple[Rig, FunctionTrajectory]:
    """Keyed and passive bones, keyed bones between dynamic ones, location keys, gravity."""
    rng = np.random.default_rng(3)
    parents = [-1, 0, 1, 2, 3, 4, 0, 6]
    dynamic = np.array([True, False, True, True, False, True, True, False])
    keyed = np.array([True, True, False, True, True, False, False, True])
    rig = Rig(
        names=tuple(f"b{i}" for i in range(8)),
        parents=np.array(parents),
        rest_rotation=quat_from_rotvec(rng.normal(0, 0.4, (8, 3))),
        rest_offset=rng.normal(0, 0.2, (8, 3)),
        length=np.full(8, 0.2),
        dynamic=dynamic,
        keyed=keyed,
        frequency=rng.uniform(2, 6, 8),
        damping_ratio=rng.uniform(0.1, 0.9, 8),
        gravity_factor=rng.uniform(0, 2, 8),
    )
    amp, freq = rng.normal(0, 0.8, (8, 3)), rng.uniform(0.3, 2, (8, 3))

    def motion(t: np.ndarray) -> PoseSamples:
        rv = amp * np.sin(2 * np.pi * freq * t[..., None, None]) * keyed[:, None]
        loc = np.zeros((*t.shape, 8, 3))
        loc[..., 1, :] = 0.05 * np.cos(3.0 * t)[..., None]
        loc[..., 4, 1] = 0.04 * np.sin(5.0 * t)
        return PoseSamples(quat_from_rotvec(rv), loc)

    return rig, FunctionTrajectory(8, motion)


def hand_error(
    frequency: float, damping: float, rate: float, fine: float = 1920.0
) -> tuple[float, float]:
    """Largest hand-tail distance over the punch between ``rate`` (0: automatic at 24 fps) and
    a ``fine`` integration, and the hand's largest dynamic deviation from its keys."""
    scene = punch_arm(frequency=frequency, damping_ratio=damping, gravity_factor=0.0)
    window = 0.5
    ref = (
        KDSimulator(scene.rig, KDSettings(window, substep_hz=fine))
        .evaluate(scene.trajectory, FRAMES)
        .tail[:, 2]
    )
    got = (
        KDSimulator(scene.rig, KDSettings(window, substep_hz=rate, frame_rate=FPS))
        .evaluate(scene.trajectory, FRAMES)
        .tail[:, 2]
    )
    kin = KDSimulator(scene.rig, KDSettings(0.0)).evaluate(scene.trajectory, FRAMES).tail[:, 2]
    return (
        float(np.max(np.linalg.norm(got - ref, axis=-1))),
        float(np.max(np.linalg.norm(ref - kin, axis=-1))),
    )


def test_fast_integrator_matches_the_reference_integrator():
    rig, traj = mixed_rig()
    times = np.array([0.4, 0.9, 1.37, 2.0])
    window, rate = 0.3, 120.0
    sim = KDSimulator(rig, KDSettings(window, substep_hz=rate))
    steps = sim.plan.chains[0].steps
    fast = sim.evaluate(traj, times).rotation
    oracle = simulate(rig, traj, times, window, steps)
    dyn = rig.dynamic
    sign = np.sign(np.sum(fast[:, dyn] * oracle[:, dyn], axis=-1, keepdims=True))
    np.testing.assert_allclose(fast[:, dyn], sign * oracle[:, dyn], atol=1e-11)


def test_relaxed_punch_is_within_a_millimetre_at_the_default_rate():
    error, deviation = hand_error(2.0, 0.3, 0.0)
    assert deviation > 0.3, "the arm is relaxed: the hand swings far off its keys"
    assert error < 1e-3


def test_stiff_lightly_damped_punch_is_within_half_a_percent():
    error, deviation = hand_error(5.0, 0.2, 0.0)
    assert error < 0.005 * deviation


def test_fourth_order_convergence():
    coarse, _ = hand_error(2.0, 0.3, 48.0)
    fine, _ = hand_error(2.0, 0.3, 96.0)
    assert 11.0 < coarse / fine < 24.0  # 16 for a fourth-order scheme


def clavicle_rig() -> tuple[Rig, FunctionTrajectory]:
    """A dynamic spine held still, a keyed clavicle that swings, a dynamic arm below it."""
    rig = Rig(
        names=("Spine", "Clavicle", "Arm"),
        parents=np.array([-1, 0, 1]),
        rest_rotation=np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)),
        rest_offset=np.array([[0.0, 0.0, 1.2], [0.0, 0.3, 0.0], [0.0, 0.2, 0.0]]),
        length=np.array([0.3, 0.2, 0.3]),
        dynamic=np.array([True, False, True]),
        keyed=np.array([False, True, False]),
        frequency=3.0,
        damping_ratio=0.3,
        gravity_factor=0.0,
    )

    def motion(t: np.ndarray) -> PoseSamples:
        rv = np.zeros((*t.shape, 3, 3))
        rv[..., 1, 0] = 0.8 * smoothstep(t / 0.3) - 0.8 * smoothstep((t - 0.5) / 0.3)
        return PoseSamples(quat_from_rotvec(rv), np.zeros((*t.shape, 3, 3)))

    return rig, FunctionTrajectory(3, motion)


def test_a_keyed_clavicle_swinging_alone_whips_the_dynamic_arm_below_it():
    rig, traj = clavicle_rig()
    times = np.arange(1, 25) / FPS
    window, rate = 0.5, 240.0
    sim = KDSimulator(rig, KDSettings(window, substep_hz=rate))
    pose = sim.evaluate(traj, times)
    kin = KDSimulator(rig, KDSettings(0.0)).evaluate(traj, times)
    # The spine has nothing to move it; the arm lags the clavicle's swing and overshoots it.
    np.testing.assert_allclose(pose.rotation[:, 0], kin.rotation[:, 0], atol=1e-12)
    lag = np.linalg.norm(pose.tail[:, 2] - kin.tail[:, 2], axis=-1)
    assert lag.max() > 0.05
    oracle = simulate(rig, traj, times, window, sim.plan.chains[0].steps)
    sign = np.sign(np.sum(pose.rotation[:, 2] * oracle[:, 2], axis=-1, keepdims=True))
    np.testing.assert_allclose(pose.rotation[:, 2], sign * oracle[:, 2], atol=1e-11)
    # The whip comes from the clavicle's own angular velocity and acceleration: with the same
    # swing keyed on a bone that is not between the two, the arm would only see the spring.
    rigid = KDSimulator(rig, KDSettings(window, substep_hz=rate)).plan
    assert rigid.structure.path[1] == (1, 2), "the arm's keyed path runs through the clavicle"


def two_chain_rig() -> tuple[Rig, FunctionTrajectory]:
    """A keyed root with a loose 3-bone chain and a stiff 2-bone chain."""
    names = ("Root", "A1", "A2", "A3", "B1", "B2")
    rig = Rig(
        names=names,
        parents=np.array([-1, 0, 1, 2, 0, 4]),
        rest_rotation=np.tile([1.0, 0.0, 0.0, 0.0], (6, 1)),
        rest_offset=np.array(
            [[0, 0, 1.0], [0, 0.2, 0], [0, 0.2, 0], [0, 0.2, 0], [0.1, 0, 0], [0, 0.15, 0]], float
        ),
        length=np.array([0.2, 0.2, 0.2, 0.2, 0.15, 0.15]),
        dynamic=np.array([False, True, True, True, True, True]),
        keyed=np.array([True, False, False, False, False, False]),
        frequency=np.array([1.0, 1.5, 1.5, 1.5, 8.0, 8.0]),
        damping_ratio=np.array([1.0, 0.3, 0.3, 0.3, 0.6, 0.6]),
        gravity_factor=1.0,
    )

    def motion(t: np.ndarray) -> PoseSamples:
        rv = np.zeros((*t.shape, 6, 3))
        rv[..., 0, 2] = 0.7 * np.sin(2 * np.pi * 0.6 * t)
        return PoseSamples(quat_from_rotvec(rv), np.zeros((*t.shape, 6, 3)))

    return rig, FunctionTrajectory(6, motion)


def test_chains_get_their_own_window_and_rate_and_stay_history_free():
    rig, traj = two_chain_rig()
    sim = KDSimulator(rig, KDSettings(0.0, auto_window=True, frame_rate=FPS))
    loose, stiff = sim.plan.chains
    assert loose.window > 2.0 * stiff.window
    assert stiff.dt < loose.dt, "the stiff chain steps finer"
    assert len(sim.plan.groups) == 2
    times = np.arange(0, 90) / FPS
    sequential = sim.evaluate(traj, times, workers=1)
    order = np.random.default_rng(5).permutation(len(times))
    shuffled = sim.evaluate(traj, times[order], workers=1)
    threaded = sim.evaluate(traj, times[order], workers=2)
    for name in ("rotation", "tail", "local_rotation"):
        np.testing.assert_array_equal(getattr(shuffled, name), getattr(sequential, name)[order])
        np.testing.assert_array_equal(getattr(threaded, name), getattr(shuffled, name))
    for k in (0, 17, 89):
        one = sim.evaluate(traj, times[k : k + 1])
        np.testing.assert_array_equal(one.rotation[0], sequential.rotation[k])


STEP_END = 1.08  # the driver turns over echo.ECHO_STEP_SECONDS


def step_chain(
    depth: int, frequency: float = 2.0, damping: float = 0.3
) -> tuple[Rig, FunctionTrajectory]:
    """A keyed driver that turns 0.002 rad quickly (from t = 1 s to STEP_END), with a dynamic
    chain below it: a small step, where the chain's linearised dynamics hold (a loose 5-deep
    chain amplifies a quick turn about 15 times at its tip)."""
    count = depth + 1
    rig = Rig(
        names=tuple(f"b{i}" for i in range(count)),
        parents=np.arange(-1, depth),
        rest_rotation=np.tile([1.0, 0.0, 0.0, 0.0], (count, 1)),
        rest_offset=np.array([[0.0, 0.0, 1.0]] + [[0.0, 0.2, 0.0]] * depth),
        length=np.full(count, 0.2),
        dynamic=np.arange(count) > 0,
        keyed=np.arange(count) == 0,
        frequency=frequency,
        damping_ratio=damping,
        gravity_factor=0.0,
    )

    def motion(t: np.ndarray) -> PoseSamples:
        rv = np.zeros((*t.shape, count, 3))
        rv[..., 0, 0] = 0.002 * smoothstep((t - 1.0) / (STEP_END - 1.0))
        return PoseSamples(quat_from_rotvec(rv), np.zeros((*t.shape, count, 3)))

    return rig, FunctionTrajectory(count, motion)


def whole_history(rig: Rig, times: np.ndarray) -> KDSimulator:
    """Windows that start before the step (t = 1 s, the chain at rest until then) for every
    time in ``times``: the chain's whole response, which no longer window changes."""
    frames = math.ceil((times.max() - 1.0) * FPS) + 1
    return KDSimulator(rig, KDSettings(frames / FPS, frame_rate=FPS))


@pytest.mark.parametrize("depth", [1, 3, 5])
def test_automatic_window_leaves_at_most_the_echo_tolerance(depth):
    """After a step of the keyed driver, a window that starts once the step is over forgets
    the lag the chain still carries: what it misses is the echo."""
    rig, traj = step_chain(depth)
    tolerance = 0.02
    sim = KDSimulator(
        rig, KDSettings(0.0, auto_window=True, echo_tolerance=tolerance, frame_rate=FPS)
    )
    window = sim.window
    kin = KDSimulator(rig, KDSettings(0.0))
    swing = np.arange(1.0, 1.0 + window, 1.0 / 240.0)  # fine enough to catch the peaks
    response = np.linalg.norm(
        whole_history(rig, swing).evaluate(traj, swing).tail[:, -1]
        - kin.evaluate(traj, swing).tail[:, -1],
        axis=-1,
    ).max()
    times = STEP_END + np.arange(0.5 * window, 2.0 * window, 1.0 / 120.0)
    settled = whole_history(rig, times).evaluate(traj, times).tail[:, -1]

    def echo(w: float) -> float:
        after = times - w >= STEP_END - 1e-9  # the windows that start once the step is over
        pose = KDSimulator(rig, KDSettings(w, frame_rate=FPS)).evaluate(traj, times[after])
        return float(np.linalg.norm(pose.tail[:, -1] - settled[after], axis=-1).max())

    assert echo(window) <= tolerance * response
    # A much shorter window leaves more than the tolerance: the automatic one is not padded.
    assert echo(round(0.6 * window * FPS) / FPS) > tolerance * response


def test_automatic_windows_grow_with_chain_depth():
    windows = [
        KDSimulator(step_chain(d)[0], KDSettings(0.0, auto_window=True)).window for d in (1, 3, 5)
    ]
    assert windows[0] < windows[1] < windows[2]
    assert windows[2] > 2.0 * windows[0]


def test_a_substep_rate_too_low_for_a_stiff_bone_is_refused_with_the_rate_needed():
    rig = punch_arm(frequency=40.0).rig
    with pytest.raises(RigError, match=r"too stiff.*at least \d+ substeps per second"):
        KDSimulator(rig, KDSettings(0.2, substep_hz=60.0))
    KDSimulator(rig, KDSettings(0.2))  # the automatic rate takes it
