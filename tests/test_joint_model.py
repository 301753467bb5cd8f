"""Tier 1: the solver's joint-space model reproduces the simulation's residuals exactly, and
its inner loop respects the trust region and the amplitude limit (numpy only)."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from ikd_addon.solver.constraints import Constraint
from ikd_addon.solver.group_solver import Group
from ikd_addon.solver.solve import _chain_for, default_targets
from ikd_addon.solver.step_planner import plan_step
from scripts.demo_rigs import HARD_PUNCH_WINDOW, HARD_PUNCHES

pytestmark = pytest.mark.core


def clavicle_group(kinds: tuple[str, ...]) -> Group:
    scene = HARD_PUNCHES["1.5 Hz / 0.2 + clavicle"]()
    sim = KDSimulator(scene.rig, KDSettings(HARD_PUNCH_WINDOW))
    t = scene.contact_time
    cons = [
        Constraint(
            "Hand" if kind != "POSE" else "Forearm",
            kind,
            t + 0.02 * k,
            0.3,
            chain_length=3 if kind != "POSE" else 1,
            velocity_step=1 / 24,
        )
        for k, kind in enumerate(kinds)
    ]
    targets = default_targets(sim, scene.trajectory, cons)
    chains = [_chain_for(scene.rig, c) for c in cons]
    tolerances = np.array([1e-4, 1e-4, 1e-3][: len(cons)])
    return Group(sim, scene.trajectory, cons, targets, chains, tolerances)


@pytest.mark.parametrize("kinds", [("LOCATION",), ("LOCATION", "POSE", "VELOCITY")])
def test_model_reproduces_simulated_residuals(kinds):
    group = clavicle_group(kinds)
    rng = np.random.default_rng(7)
    params = rng.normal(scale=0.4, size=(4, group.unknowns.size))
    params[0] = 0.0
    sim = group.simulate(params)
    model = group.model
    model.set_base(sim.rotation[0], sim.head[0], sim.local[0])
    z = model.joint_offsets(model.reduce(sim.local, sim.raw))
    raw, _ = model.residuals(z)
    np.testing.assert_allclose(raw, sim.raw, rtol=0.0, atol=1e-12)


def test_plan_keeps_every_bone_in_its_trust_radius_and_under_the_limit():
    group = clavicle_group(("LOCATION",))
    n = group.unknowns.size
    eps = 1e-6
    sim = group.simulate(np.vstack([np.zeros(n), eps * np.eye(n)]))
    model = group.model
    model.set_base(sim.rotation[0], sim.head[0], sim.local[0])
    z = model.joint_offsets(model.reduce(sim.local, sim.raw))
    jz = (z[1:] - z[0]).T / eps
    start = np.full(n, 0.3)
    radius = np.array([0.05, 0.2, 0.4, 0.1])
    plan = plan_step(model, start, jz, radius, cap=0.6)
    change = np.linalg.norm(plan.change.reshape(-1, 3), axis=1)
    total = np.linalg.norm((start + plan.change).reshape(-1, 3), axis=1)
    assert np.all(change <= radius * (1 + 1e-9))
    assert np.all(total <= 0.6 * (1 + 1e-9))
    _, before = model.residuals(np.zeros((1, model.size)))
    assert plan.cost < float(before[0] @ before[0])
