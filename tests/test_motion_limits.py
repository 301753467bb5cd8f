"""Tier 1: the angle limit and drag of hair and tails (ikd_addon/dynamics/limits.py) and the
conditioning of deep chains they give (docs/physics.md, "Deep chains")."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ikd_addon.dynamics.limits import wall_ramp
from ikd_addon.dynamics.rig import RigError
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator, make_plan
from ikd_addon.motion.trajectory import FunctionTrajectory
from ikd_addon.numerics.rotations import quat_rotate
from ikd_addon.solver.constraints import Constraint
from ikd_addon.solver.solve import SolverSettings, solve
from scripts.demo_rigs import chain_rig

pytestmark = pytest.mark.core

FPS = 24.0
TIMES = 1.0 + np.arange(24) / FPS
# The bench's chains: 3 Hz, damping 0.3, a shaken root; hair drag and cone.
HAIR = {"drag": 20.0, "angle_limit": 0.5}


def _baked(
    chains: int, depth: int, shift: float, damping: float = 0.3, **limits: float
) -> np.ndarray:
    rig, trajectory = chain_rig(chains, depth, frequency=3.0, damping_ratio=damping)
    rig = dataclasses.replace(rig, world_translation=np.array([shift, 0.0, 0.0]), **limits)
    sim = KDSimulator(rig, KDSettings(0.0, auto_window=True, frame_rate=FPS))
    return sim.evaluate(trajectory, TIMES, workers=1).local_rotation


def _y_axis(q: np.ndarray) -> np.ndarray:
    return quat_rotate(q, np.broadcast_to([0.0, 1.0, 0.0], (*q.shape[:-1], 3)))


def _cone_angles(depth: int, **limits: float) -> np.ndarray:
    """Each bone's largest angle between its axis and its keyed direction (relative to its
    simulated parent), over the frames."""
    rig, trajectory = chain_rig(1, depth, frequency=3.0, damping_ratio=0.3)
    rig = dataclasses.replace(rig, **limits)
    sim = KDSimulator(rig, KDSettings(0.0, auto_window=True, frame_rate=FPS))
    kd = sim.evaluate(trajectory, TIMES, workers=1).local_rotation
    keyed = sim.kinematic().evaluate(trajectory, TIMES).local_rotation
    cos = np.sum(_y_axis(kd) * _y_axis(keyed), axis=-1)
    return np.arccos(np.clip(cos, -1.0, 1.0)).max(axis=0)[1:]


@pytest.mark.parametrize("shift", [0.001, 60.0])
def test_ten_bone_chains_are_well_conditioned_with_hair_drag(shift: float) -> None:
    at_origin = _baked(2, 10, 0.0, **HAIR)
    moved = _baked(2, 10, shift, **HAIR)
    assert np.abs(moved - at_origin).max() < 1e-6


def test_a_twenty_bone_chain_is_well_conditioned() -> None:
    """Long hair: stronger drag, a narrower cone and more damping (docs/physics.md)."""
    long_hair = {"drag": 40.0, "angle_limit": 0.3, "damping": 0.6}
    at_origin = _baked(1, 20, 0.0, **long_hair)
    for shift in (0.001, 60.0):
        assert np.abs(_baked(1, 20, shift, **long_hair) - at_origin).max() < 1e-6


def test_ten_bone_chains_without_drag_amplify_roundoff() -> None:
    """The measured problem (so the test above has teeth): 1 mm changes the loose chain's
    motion completely."""
    assert np.abs(_baked(2, 10, 0.001) - _baked(2, 10, 0.0)).max() > 0.1


def test_the_angle_limit_holds_its_cone() -> None:
    limit = 0.25
    free = _cone_angles(3)
    held = _cone_angles(3, angle_limit=limit)
    assert free.max() > 2.0 * limit
    assert held.max() <= limit
    assert held.max() > 0.5 * limit  # the bones still swing inside it


def test_hair_chains_stay_in_their_cone() -> None:
    limit = HAIR["angle_limit"]
    assert _cone_angles(10, **HAIR).max() <= limit
    assert _cone_angles(10, drag=HAIR["drag"]).max() > 2.0 * limit


def test_a_limited_chain_steps_fast_enough_for_its_wall() -> None:
    rig, _ = chain_rig(1, 3, frequency=3.0)
    free = make_plan(rig, KDSettings(0.0, auto_window=True, frame_rate=FPS))
    limited = make_plan(
        dataclasses.replace(rig, angle_limit=0.5), KDSettings(0.0, auto_window=True, frame_rate=FPS)
    )
    assert 1.0 / free.chains[0].dt == pytest.approx(48.0)
    assert 1.0 / limited.chains[0].dt == pytest.approx(96.0)
    with pytest.raises(RigError, match="angle limit of bone 'Chain0.0' needs at least"):
        make_plan(dataclasses.replace(rig, angle_limit=0.5), KDSettings(1.0, substep_hz=40.0))


def test_a_held_pose_stays_put_with_limits_and_drag() -> None:
    rig, trajectory = chain_rig(1, 5, frequency=3.0, damping_ratio=0.3)
    rig = dataclasses.replace(rig, gravity_factor=0.0, **HAIR)
    held = FunctionTrajectory(trajectory.bone_count, lambda t: trajectory.function(0.0 * t))
    sim = KDSimulator(rig, KDSettings(1.0))
    kd = sim.evaluate(held, TIMES, workers=1).local_rotation
    keyed = sim.kinematic().evaluate(held, TIMES).local_rotation
    assert np.abs(kd - keyed).max() < 1e-12


def test_limits_keep_frames_history_free() -> None:
    rig, trajectory = chain_rig(2, 6, frequency=3.0, damping_ratio=0.3)
    sim = KDSimulator(dataclasses.replace(rig, **HAIR), KDSettings(0.0, auto_window=True))
    order = np.random.default_rng(3).permutation(len(TIMES))
    in_order = sim.evaluate(trajectory, TIMES, workers=1).local_rotation
    shuffled = sim.evaluate(trajectory, TIMES[order], workers=1).local_rotation
    one = sim.evaluate(trajectory, TIMES[5:6], workers=1).local_rotation
    assert np.array_equal(shuffled, in_order[order])
    assert np.array_equal(one[0], in_order[5])


def test_limits_off_leave_the_kernel_as_it_was() -> None:
    rig, _ = chain_rig(1, 3)
    plan = make_plan(rig, KDSettings(0.5))
    assert all(g.params.kernel.limits is None for g in plan.groups)


def test_the_wall_is_smooth() -> None:
    x = np.linspace(-0.5, 2.0, 2501)
    shape, slope = wall_ramp(x)
    step = x[1] - x[0]
    assert np.all(shape[x <= 0.0] == 0.0) and np.all(np.diff(shape) >= 0.0)
    assert np.allclose(np.gradient(shape, step)[1:-1], slope[1:-1], atol=2e-3)
    assert np.abs(np.diff(np.gradient(slope, step))).max() < 0.02  # no jump in the curvature
    assert np.allclose(slope[x >= 1.0], 1.0)


def test_negative_limits_are_refused() -> None:
    rig, _ = chain_rig(1, 2)
    with pytest.raises(RigError, match="negative drag"):
        make_plan(dataclasses.replace(rig, drag=-1.0), KDSettings(0.5))
    with pytest.raises(RigError, match="negative angle limit"):
        make_plan(dataclasses.replace(rig, angle_limit=-0.1), KDSettings(0.5))


def test_a_six_bone_gravity_chain_solves_with_hair_limits() -> None:
    """The tip of a 6-bone chain under gravity led to its keyed place: CONVERGED with hair drag
    and cone (measured 0.44 mm; without them the solve stops UNREACHABLE 4.5 mm off, with drag
    alone 150 mm off)."""
    rig, trajectory = chain_rig(1, 6, frequency=3.0, damping_ratio=0.3)
    rig = dataclasses.replace(rig, keyed=np.ones(rig.bone_count, bool), **HAIR)
    sim = KDSimulator(rig, KDSettings(0.0, auto_window=True, frame_rate=FPS))
    target = sim.kinematic().evaluate(trajectory, [2.0]).world_tail[0, -1]
    con = Constraint("Chain0.5", "LOCATION", 2.0, 12 / FPS, chain_length=6, target=target)
    report = solve(sim, trajectory, [con], SolverSettings(tolerance_location=1e-3))
    assert report.results[0].initial_error > 0.1
    assert report.status == "CONVERGED"
    assert report.results[0].error < 1e-3
