"""Tier 1: the exponential integrator (ETDRK4): exact on a lone linear spring-damper, fourth
order on the punch arm, within a millimetre at half RK4's rate, chosen by the automatic rate,
history-free."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ikd_addon.dynamics import exponential
from ikd_addon.dynamics.rig import RigError
from ikd_addon.dynamics.simulation import ETDRK4, RK4, KDSettings, KDSimulator
from scripts.demo_rigs import punch_arm

pytestmark = pytest.mark.core

FPS = 24.0
FRAMES = np.arange(0, 37) / FPS


def spring_damper(x0: float, w0: float, spring: float, damping: float, force: float, t: float):
    """The closed form of ``x' = w / 2, w' = -spring x - damping w + force`` (underdamped)."""
    omega2, gamma = spring / 2.0, damping / 2.0  # x'' + 2 gamma x' + omega2 x = force / 2
    rest = force / spring
    wd = math.sqrt(omega2 - gamma * gamma)
    a, v = x0 - rest, w0 / 2.0
    b = (v + gamma * a) / wd
    decay = math.exp(-gamma * t)
    x = rest + decay * (a * math.cos(wd * t) + b * math.sin(wd * t))
    dx = decay * (
        -gamma * (a * math.cos(wd * t) + b * math.sin(wd * t))
        + wd * (-a * math.sin(wd * t) + b * math.cos(wd * t))
    )
    return x, 2.0 * dx


def test_a_lone_linear_spring_damper_is_integrated_exactly_at_any_step():
    spring = np.array([[2.0 * (2 * math.pi * 5.0) ** 2]])
    damping = np.array([[2.0 * 0.1 * 2 * math.pi * 5.0]])
    force = 30.0
    for h in (1.0 / 24.0, 1.0 / 7.0):
        k = exponential.EtdCoefficients.of(spring, damping, h)
        u = np.zeros((7, 1, 1))
        u[0], u[1:4], u[4:7] = 1.0, 0.2, -1.5
        n = np.zeros((7, 1, 1))
        n[4:7] = force  # a constant N: ETDRK4 is exact for it too
        for _ in range(10):
            a = exponential.stage_state(k.half, u, k.half_phi, n, np.empty_like(u))
            c = exponential.stage_state(k.half, a, k.half_phi, n, np.empty_like(u))
            u = exponential.step_state(k, u, [n.copy() for _ in range(4)], np.empty_like(u))
        x, w = spring_damper(0.2, -1.5, float(spring[0, 0]), float(damping[0, 0]), force, 10 * h)
        assert c.shape == u.shape
        np.testing.assert_allclose(u[1:4, 0, 0], x, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(u[4:7, 0, 0], w, rtol=1e-10, atol=1e-10)
        assert u[0, 0, 0] == 1.0 + 10 * h * 0.0  # the scalar row: no linear part, no N


def test_phi_functions_match_their_series_on_a_singular_matrix():
    a = np.array([[0.0, 0.5], [0.0, 0.0]])  # the world column's linear part
    e, p1, p2, p3 = exponential.phi_functions(a)
    np.testing.assert_allclose(e, np.eye(2) + a, atol=1e-15)
    np.testing.assert_allclose(p1, np.eye(2) + a / 2.0, atol=1e-15)
    np.testing.assert_allclose(p2, np.eye(2) / 2.0 + a / 6.0, atol=1e-15)
    np.testing.assert_allclose(p3, np.eye(2) / 6.0 + a / 24.0, atol=1e-15)


def hand_error(frequency: float, damping: float, settings: KDSettings) -> float:
    scene = punch_arm(frequency=frequency, damping_ratio=damping, gravity_factor=0.0)
    ref = (
        KDSimulator(scene.rig, KDSettings(0.5, substep_hz=1920.0))
        .evaluate(scene.trajectory, FRAMES)
        .tail[:, 2]
    )
    got = KDSimulator(scene.rig, settings).evaluate(scene.trajectory, FRAMES).tail[:, 2]
    return float(np.max(np.linalg.norm(got - ref, axis=-1)))


def forced(rate: float) -> KDSettings:
    return KDSettings(0.5, substep_hz=rate, frame_rate=FPS, integrator=ETDRK4)


def test_exponential_integrator_is_fourth_order():
    coarse = hand_error(5.0, 0.2, forced(96.0))
    fine = hand_error(5.0, 0.2, forced(192.0))
    assert 11.0 < coarse / fine < 24.0  # 16 for a fourth-order scheme


def test_exponential_integrator_meets_a_millimetre_at_48_hz_where_rk4_misses():
    assert hand_error(5.0, 0.2, forced(48.0)) < 0.5e-3
    assert hand_error(2.0, 0.3, forced(48.0)) < 0.5e-3
    rk4 = KDSettings(0.5, substep_hz=48.0, frame_rate=FPS)
    assert hand_error(5.0, 0.2, rk4) > 1e-3


def test_the_automatic_rate_takes_the_exponential_integrator_at_half_the_rate():
    stiff = punch_arm(frequency=5.0, damping_ratio=0.2).rig
    relaxed = punch_arm(frequency=2.0, damping_ratio=0.3).rig
    auto = KDSettings(0.5, frame_rate=FPS)
    chain = KDSimulator(stiff, auto).plan.chains[0]
    rk4 = KDSimulator(stiff, KDSettings(0.5, frame_rate=FPS, integrator=RK4)).plan.chains[0]
    assert chain.scheme == ETDRK4 and rk4.scheme == RK4
    assert chain.steps * 2 == rk4.steps
    # Where RK4 already runs at the lowest rate, nothing is gained: RK4 stays.
    assert KDSimulator(relaxed, auto).plan.chains[0].scheme == RK4
    # A fixed rate is RK4's unless the settings say otherwise.
    assert KDSimulator(stiff, KDSettings(0.5, substep_hz=96.0)).plan.chains[0].scheme == RK4
    assert hand_error(5.0, 0.2, auto) < 0.005 * 0.167


def test_exponential_windows_are_history_free_bit_for_bit():
    scene = punch_arm(frequency=5.0, damping_ratio=0.2)
    sim = KDSimulator(scene.rig, KDSettings(0.5, frame_rate=FPS))
    assert sim.plan.chains[0].scheme == ETDRK4
    times = np.arange(0, 40) / FPS
    batch = sim.evaluate(scene.trajectory, times, workers=1).rotation
    for s in (0, 17, 39):
        alone = sim.evaluate(scene.trajectory, times[s : s + 1], workers=1).rotation
        assert np.array_equal(alone[0], batch[s])
    shuffled = sim.evaluate(scene.trajectory, times[::-1], workers=1).rotation
    assert np.array_equal(shuffled[::-1], batch)


def test_an_unknown_integrator_is_refused():
    with pytest.raises(RigError, match="integrator"):
        KDSettings(0.5, integrator="euler")


def test_keyed_settings_stay_on_rk4_and_a_forced_exponential_step_still_follows_them():
    from dataclasses import replace

    from test_keyed_dynamics import RELAXED, TENSE, keyed_range, tensing

    scene = punch_arm(frequency=RELAXED, damping_ratio=0.3, gravity_factor=0.0)
    rig = replace(scene.rig, keyed_range=keyed_range(scene.rig, RELAXED, TENSE, 0.3))
    trajectory = tensing(scene)
    auto = KDSimulator(rig, KDSettings(0.5, frame_rate=FPS))
    assert auto.plan.chains[0].scheme == RK4  # RK4 would take 96 Hz for the tense 6 Hz
    times = scene.contact_time + np.array([-0.2, 0.0, 0.2])
    ref = KDSimulator(rig, KDSettings(0.5, substep_hz=1920.0)).evaluate(trajectory, times)
    # Forced, its linear part is the rig's static 1.5 Hz while the keys say 1.5 to 6 Hz: the
    # rest goes through N, still right (but at 48 Hz 1.4 mm off, which is why RK4 is taken).
    forced = KDSimulator(rig, KDSettings(0.5, substep_hz=96.0, frame_rate=FPS, integrator=ETDRK4))
    assert forced.plan.chains[0].scheme == ETDRK4
    got = forced.evaluate(trajectory, times)
    assert float(np.max(np.linalg.norm(got.tail[:, 2] - ref.tail[:, 2], axis=-1))) < 1e-3
