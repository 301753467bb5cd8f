"""Tier 1: the collider geometry (gaps against brute force), the barrier's smoothness, the
colliders' interpolation, and the window simulation with contacts: a swung chain stays out of
a ball it would go deep into, history-free to the bit, friction holds a sliding chain back."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon.dynamics.colliders import (
    CAPSULE,
    FEATURES,
    PLANE,
    SPHERE,
    Colliders,
    barrier,
    catmull_rom,
    distances,
)
from ikd_addon.dynamics.contacts import ContactSetup
from ikd_addon.dynamics.rig import Rig
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from ikd_addon.motion.trajectory import FunctionTrajectory, PoseSamples

pytestmark = pytest.mark.core

FPS = 24.0
MM = 1e-3


def colliders(shapes, rows, inside=None, thickness=0.02, friction=0.0, radii=None, frames=None):
    count = len(shapes)
    values = np.asarray(rows, float).reshape(1, count, FEATURES) if frames is None else frames
    radii = np.zeros((2, count)) if radii is None else np.asarray(radii, float)
    return Colliders(
        tuple(f"c{k}" for k in range(count)),
        tuple(shapes),
        np.zeros(count, bool) if inside is None else np.asarray(inside, bool),
        np.full(count, thickness),
        np.full(count, friction),
        radii[0],
        radii[1],
        0.0,
        FPS,
        values,
    )


def sphere_row(centre, axes):
    row = np.zeros(FEATURES)
    row[0:3] = centre
    row[3:12] = np.linalg.inv(np.asarray(axes, float)).ravel()
    return row


def random_segments(rng, count):
    heads = rng.uniform(-0.5, 0.5, (count, 3))
    tails = heads + rng.uniform(-0.3, 0.3, (count, 3))
    return heads, tails


def along(heads, tails, n=2001):
    s = np.linspace(0.0, 1.0, n)[:, None, None]
    return heads[None] + s * (tails - heads)[None]  # [n, count, 3]


def test_sphere_gap_is_the_exact_segment_distance():
    rng = np.random.default_rng(1)
    heads, tails = random_segments(rng, 200)
    c = colliders([SPHERE], sphere_row((0.1, -0.05, 0.0), np.eye(3) * 0.2))
    gap = distances(c, c.values[0], heads, tails, np.full(200, 0.01))
    points = along(heads, tails)
    brute = np.min(np.linalg.norm(points - (0.1, -0.05, 0.0), axis=-1), axis=0) - 0.2 - 0.01
    np.testing.assert_allclose(gap, brute, atol=1e-6)


def test_ellipsoid_gap_is_first_order_near_the_surface():
    axes = np.diag([0.3, 0.15, 0.1])
    c = colliders([SPHERE], sphere_row((0, 0, 0), axes))
    rng = np.random.default_rng(2)
    direction = rng.normal(size=(300, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    surface = direction / np.linalg.norm(direction / np.diag(axes), axis=1, keepdims=True)
    for offset in (-0.004, 0.0, 0.004):
        normal = surface / np.diag(axes) ** 2
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        points = surface + offset * normal
        gap = distances(c, c.values[0], points, points + 1e-9, np.zeros(300))
        np.testing.assert_allclose(gap, offset, atol=2e-4)


def test_capsule_gap_against_brute_force():
    rng = np.random.default_rng(3)
    heads, tails = random_segments(rng, 60)
    row = np.zeros(FEATURES)
    row[0:3], row[3:6] = (-0.2, 0.0, 0.05), (0.25, 0.1, -0.05)
    c = colliders([CAPSULE], row, radii=[[0.08], [0.04]])
    gap = distances(c, c.values[0], heads, tails, np.full(60, 0.02))
    points = along(heads, tails, 401)
    t = np.linspace(0.0, 1.0, 401)
    axis = row[0:3][None] + t[:, None] * (row[3:6] - row[0:3])[None]
    d = np.linalg.norm(points[:, None] - axis[None, :, None], axis=-1)  # [n, m, count]
    reach = 0.08 + t * (0.04 - 0.08)
    brute = np.min(d - reach[None, :, None], axis=(0, 1)) - 0.02
    # The taper is taken at the axis point nearest the segment: exact for a straight capsule,
    # within the taper's slope times the distance otherwise.
    np.testing.assert_allclose(gap, brute, atol=0.02)
    straight = colliders([CAPSULE], row, radii=[[0.06], [0.06]])
    gap = distances(straight, straight.values[0], heads, tails, np.full(60, 0.02))
    brute = np.min(d, axis=(0, 1)) - 0.06 - 0.02
    np.testing.assert_allclose(gap, brute, atol=5e-6)


def test_plane_and_inside_shapes_take_the_deepest_end():
    row = np.zeros(FEATURES)
    row[5] = 1.0  # the floor z = 0, free above
    floor = colliders([PLANE], row)
    heads = np.array([[0.0, 0.0, 0.3], [0.0, 0.0, 0.3]])
    tails = np.array([[0.0, 0.2, 0.1], [0.0, 0.2, -0.05]])
    np.testing.assert_allclose(
        distances(floor, floor.values[0], heads, tails, [0.01, 0.01]), [0.09, -0.06]
    )
    ball = colliders([SPHERE], sphere_row((0, 0, 0), np.eye(3) * 0.5), inside=[True])
    gap = distances(
        ball, ball.values[0], np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 0.45, 0.0]]), [0.02]
    )
    np.testing.assert_allclose(gap, [0.03])
    capsule_row = np.zeros(FEATURES)
    capsule_row[3:6] = (1.0, 0.0, 0.0)
    tube = colliders([CAPSULE], capsule_row, inside=[True], radii=[[0.2], [0.2]])
    gap = distances(
        tube, tube.values[0], np.array([[0.5, 0.0, 0.0]]), np.array([[0.5, 0.0, 0.25]]), [0.0]
    )
    np.testing.assert_allclose(gap, [-0.05])


def test_the_barrier_is_smooth_and_firm():
    d = 0.02
    x = np.linspace(-3 * d, 2 * d, 50001)
    b = barrier(x, d)
    h = x[1] - x[0]
    first = np.gradient(b, h)
    second = np.gradient(first, h)
    assert np.all(np.diff(b) <= 1e-15)  # never pulls, grows inward
    assert b[x >= d].max() == 0.0 and barrier(np.array(0.0), d) == 1.0
    for at, smooth in ((d, second), (0.0, second), (-d, first)):  # C2 at the edge and surface
        k = np.argmin(np.abs(x - at))
        assert abs(smooth[k + 3] - smooth[k - 3]) < 0.01 * np.abs(smooth).max()


def test_catmull_rom_passes_the_samples_and_holds_outside():
    values = np.array([[0.0], [1.0], [4.0], [9.0], [16.0]])
    value, rate = catmull_rom(values, np.array([0.0, 1.0, 2.0, 2.5, -3.0, 7.0]))
    np.testing.assert_allclose(value[0], [0.0, 1.0, 4.0, 6.25, 0.0, 16.0], atol=0.13)
    np.testing.assert_allclose(value[0, :3], [0.0, 1.0, 4.0])
    assert rate[0, 4] == 0.0 and rate[0, 5] == 0.0
    np.testing.assert_allclose(rate[0, 2], 4.0)


# A keyed root turning about Z from -1 to 1 rad swings five dynamic 0.1 m bones (capsules of
# 0.02 m) past a 0.12 m ball whose centre is 0.08 m off their path.
BONES = 6


def swing_rig(gravity: float = 0.0) -> Rig:
    mats = np.tile(np.eye(4), (BONES, 1, 1))
    mats[:, 1, 3] = 0.1 * np.arange(BONES)
    return Rig.from_rest_matrices(
        [f"b{i}" for i in range(BONES)],
        [-1, *range(BONES - 1)],
        mats,
        [0.1] * BONES,
        dynamic=[False] + [True] * (BONES - 1),
        keyed=[True] + [False] * (BONES - 1),
        frequency=3.0,
        damping_ratio=0.5,
        gravity_factor=gravity,
    )


def swing(t: np.ndarray) -> PoseSamples:
    u = np.clip(t - 0.5, 0.0, 1.0)
    angle = -1.0 + 2.0 * (3 * u**2 - 2 * u**3)
    rot = np.zeros((len(t), BONES, 4))
    rot[..., 0] = 1.0
    rot[:, 0, 0], rot[:, 0, 3] = np.cos(angle / 2), np.sin(angle / 2)
    return PoseSamples(rot, np.zeros((len(t), BONES, 3)))


TRAJECTORY = FunctionTrajectory(BONES, swing)
RADIUS = np.array([0.0] + [0.02] * (BONES - 1))
BALL = sphere_row((0.0, 0.45, 0.08), np.eye(3) * 0.12)
SETTINGS = KDSettings(0.0, auto_window=True, frame_rate=FPS)


def deepest(sim: KDSimulator, c: Colliders, times: np.ndarray) -> float:
    pose = sim.evaluate(TRAJECTORY, times)
    features, _ = c.at(times)
    gaps = [
        distances(c, features[:, :, k].T, pose.head[k, 1:], pose.tail[k, 1:], RADIUS[1:])
        for k in range(len(times))
    ]
    return float(np.min(gaps))


def test_a_swung_chain_stays_out_of_the_ball_to_a_millimetre():
    ball = colliders([SPHERE], BALL)
    times = np.arange(0, 48 * 4) / (4 * FPS)  # frames and quarter frames
    without = KDSimulator(swing_rig(), SETTINGS)
    assert deepest(without, ball, times) < -0.05
    sim = KDSimulator(swing_rig(), SETTINGS, ContactSetup(ball, RADIUS))
    assert deepest(sim, ball, times) > -1 * MM
    assert sim.plan.touching.chains[0].dt < without.plan.chains[0].dt  # contact substeps


def test_windows_that_never_come_near_move_as_without_colliders():
    """The swing passes the ball from frame 12 to 36: the windows of the frames before it
    never come near it and are its collider-free motion to the bit; later ones are pushed."""
    ball = colliders([SPHERE], BALL)
    times = np.arange(0, 48) / FPS
    free = KDSimulator(swing_rig(), SETTINGS).evaluate(TRAJECTORY, times).rotation
    sim = KDSimulator(swing_rig(), SETTINGS, ContactSetup(ball, RADIUS))
    touched = sim.evaluate(TRAJECTORY, times).rotation
    same = np.all(touched == free, axis=(1, 2))
    assert same[:12].all()
    assert not same[24:].any()


def test_contacts_are_history_free_to_the_bit():
    ball = colliders([SPHERE], BALL, friction=0.5)
    sim = KDSimulator(swing_rig(0.5), SETTINGS, ContactSetup(ball, RADIUS))
    frames = np.arange(0, 48) / FPS
    in_order = sim.evaluate(TRAJECTORY, frames, workers=1).rotation
    order = np.random.default_rng(4).permutation(48)
    shuffled = sim.evaluate(TRAJECTORY, frames[order], workers=2).rotation
    np.testing.assert_array_equal(shuffled, in_order[order])
    for k in order[:6]:
        np.testing.assert_array_equal(
            sim.evaluate(TRAJECTORY, frames[k : k + 1]).rotation[0], in_order[k]
        )


def test_a_collider_far_away_changes_nothing():
    far = colliders([SPHERE], sphere_row((5.0, 5.0, 5.0), np.eye(3) * 0.12))
    sim = KDSimulator(swing_rig(), SETTINGS, ContactSetup(far, RADIUS))
    fixed = KDSettings(
        0.0, auto_window=True, frame_rate=FPS, substep_hz=1.0 / sim.plan.chains[0].dt
    )
    plain = KDSimulator(swing_rig(), fixed)
    frames = np.arange(20, 48) / FPS
    np.testing.assert_array_equal(
        sim.evaluate(TRAJECTORY, frames).rotation, plain.evaluate(TRAJECTORY, frames).rotation
    )


def test_an_ignored_pair_changes_nothing():
    ball = colliders([SPHERE], BALL)
    ignored = np.zeros((1, BONES), bool)
    ignored[0, 1:] = True  # as if the ball hung from the chain's own first bone
    sim = KDSimulator(swing_rig(), SETTINGS, ContactSetup(ball, RADIUS, ignored=ignored))
    fixed = KDSettings(
        0.0, auto_window=True, frame_rate=FPS, substep_hz=1.0 / sim.plan.chains[0].dt
    )
    plain = KDSimulator(swing_rig(), fixed)
    frames = np.arange(20, 48) / FPS
    np.testing.assert_array_equal(
        sim.evaluate(TRAJECTORY, frames).rotation, plain.evaluate(TRAJECTORY, frames).rotation
    )
    ignored[0, 3:] = False  # the bones that pass it meet it again: they are pushed
    pushed = KDSimulator(swing_rig(), SETTINGS, ContactSetup(ball, RADIUS, ignored=ignored))
    assert (
        np.abs(
            pushed.evaluate(TRAJECTORY, frames).rotation
            - plain.evaluate(TRAJECTORY, frames).rotation
        ).max()
        > 1e-3
    )


def test_friction_holds_a_sliding_bone_back():
    """A bone falls onto a floor tilted sideways and slides down it: friction slows the slide,
    and the floor holds the bone out as well with friction as without."""
    row = np.zeros(FEATURES)
    row[0:3] = (0.0, 0.0, -0.03)
    normal = np.array([0.6, 0.0, 1.0])
    row[3:6] = normal / np.linalg.norm(normal)
    mats = np.tile(np.eye(4), (2, 1, 1))
    mats[1, 1, 3] = 0.1
    rig = Rig.from_rest_matrices(
        ["root", "bone"],
        [-1, 0],
        mats,
        [0.1, 0.3],
        dynamic=[False, True],
        keyed=[True, False],
        frequency=0.5,
        damping_ratio=0.5,
        gravity_factor=1.0,
    )
    still = FunctionTrajectory(
        2,
        lambda t: PoseSamples(
            np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 2, 1)), np.zeros((len(t), 2, 3))
        ),
    )
    radius = np.array([0.0, 0.02])
    tips = []
    for mu in (0.0, 0.6):
        floor = colliders([PLANE], row, friction=mu)
        sim = KDSimulator(rig, KDSettings(0.6, frame_rate=FPS), ContactSetup(floor, radius))
        pose = sim.evaluate(still, np.array([0.6]))
        gap = distances(floor, floor.values[0], pose.head[0, 1:], pose.tail[0, 1:], radius[1:])
        assert gap.min() > -1 * MM
        tips.append(pose.tail[0, 1])
    assert tips[0][0] > 0.05, tips  # without friction the tip slides well down the slope
    assert tips[1][0] < tips[0][0] - 0.02, tips  # with friction it slides less far


def test_a_ball_moving_a_third_of_a_metre_a_frame_does_not_tunnel():
    frames = np.arange(-40, 80, dtype=float)
    values = np.zeros((len(frames), 1, FEATURES))
    values[:, 0, 0:3] = np.stack(
        [0.3 * (frames - 24), np.full(len(frames), 0.35), np.zeros(len(frames))], -1
    )
    values[:, 0, 3:12] = (np.eye(3) / 0.1).ravel()
    ball = Colliders(
        ("ball",),
        (SPHERE,),
        np.zeros(1, bool),
        np.full(1, 0.02),
        np.zeros(1),
        np.zeros(1),
        np.zeros(1),
        -40.0,
        FPS,
        values,
    )
    still = FunctionTrajectory(BONES, lambda t: swing(np.zeros_like(t)))
    times = np.arange(18 * 4, 30 * 4) / (4 * FPS)
    without = KDSimulator(swing_rig(), SETTINGS)
    assert deepest_still(without, ball, times, still) < -0.05
    sim = KDSimulator(swing_rig(), SETTINGS, ContactSetup(ball, RADIUS))
    assert deepest_still(sim, ball, times, still) > -1 * MM


def deepest_still(sim, c, times, trajectory) -> float:
    pose = sim.evaluate(trajectory, times)
    features, _ = c.at(times)
    gaps = [
        distances(c, features[:, :, k].T, pose.head[k, 1:], pose.tail[k, 1:], RADIUS[1:])
        for k in range(len(times))
    ]
    return float(np.min(gaps))


def test_a_start_inside_the_ball_is_pushed_out_smoothly():
    """The resting chain starts 3 cm deep in a ball: the window's simulation pushes it out
    within a few frames, the tip moving no faster than a brisk swing on the way."""
    ball = colliders([SPHERE], sphere_row((0.0, 0.45, 0.11), np.eye(3) * 0.12))
    still = FunctionTrajectory(BONES, lambda t: swing(np.zeros_like(t) + 1.0))
    start = KDSimulator(swing_rig(), KDSettings(0.0)).evaluate(still, np.array([1.0]))
    gap = distances(ball, ball.values[0], start.head[0, 1:], start.tail[0, 1:], RADIUS[1:])
    assert gap.min() < -0.025
    tips, depth = [], []
    for frames in range(1, 13):
        settings = KDSettings(frames / FPS, frame_rate=FPS)
        pose = KDSimulator(swing_rig(), settings, ContactSetup(ball, RADIUS)).evaluate(
            still, np.array([1.0])
        )
        gap = distances(ball, ball.values[0], pose.head[0, 1:], pose.tail[0, 1:], RADIUS[1:])
        tips.append(pose.tail[0, -1])
        depth.append(gap.min())
        assert np.all(np.isfinite(pose.rotation))
    assert min(depth[6:]) > -1 * MM  # out after a quarter of a second
    speed = np.linalg.norm(np.diff(tips, axis=0), axis=1) * FPS
    assert speed.max() < 3.0, speed  # metres per second: pushed, not shot out
