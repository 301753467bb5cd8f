"""Tier 1: the solver's variants share the steps before their bells (SharedPrefix), with the
bits of whole windows."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon.dynamics.simulation import ETDRK4, RK4, KDSettings, KDSimulator
from ikd_addon.solver.constraints import Constraint
from ikd_addon.solver.group_solver import Group
from scripts.demo_rigs import punch_arm

pytestmark = pytest.mark.core

FPS = 24.0


@pytest.mark.parametrize(("frequency", "damping", "scheme"), [(2.0, 0.3, RK4), (5.0, 0.2, ETDRK4)])
def test_variants_sharing_the_steps_before_the_bells_give_the_bits_of_whole_windows(
    frequency, damping, scheme
):
    scene = punch_arm(frequency=frequency, damping_ratio=damping)
    sim = KDSimulator(scene.rig, KDSettings(0.0, auto_window=True, frame_rate=FPS))
    assert sim.plan.groups[0].params.scheme == scheme
    cons = [
        Constraint("Hand", "LOCATION", scene.contact_time, 8 / FPS, chain_length=2),
        Constraint("Hand", "VELOCITY", scene.contact_time + 4 / FPS, 6 / FPS, chain_length=2),
    ]
    bones = [(1, 2), (1, 2)]
    group = Group(sim, scene.trajectory, cons, [np.zeros(3), np.zeros(3)], bones, np.ones(2))
    rng = np.random.default_rng(5)
    q = len(group.query_times)
    for count in (7, 2):
        params = rng.normal(0.0, 0.3, (count, group.unknowns.size))
        variant = np.repeat(np.arange(count), q)
        times = np.tile(group.query_times, count)
        sampler = group._sampler(params)
        whole = sim.evaluate_variants(sampler, variant, times).rotation
        shared = sim.evaluate_variants(sampler, variant, times, group.prefix).rotation
        assert np.array_equal(shared, whole)
    assert group.prefix.states, "the windows start well before the bells: steps were shared"
    (index, steps, _), (state, _) = next(iter(group.prefix.states.items()))
    assert steps > 10 and state.shape[:2] == (7, len(np.unique(group.query_times)))
