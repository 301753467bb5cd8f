"""Tier 1: the solver on loose, fast punches, and the honesty of its outcomes (numpy only)."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from ikd_addon.solver import status
from ikd_addon.solver.constraints import Constraint
from ikd_addon.solver.solve import SolverSettings, solve
from scripts.demo_rigs import HARD_PUNCH_WINDOW, HARD_PUNCHES, hard_punch_chain, punch_arm

pytestmark = pytest.mark.core

SETTINGS = SolverSettings(max_iterations=10)
# At 0.1 s these need more than the amplitude limit allows. The other punches meet their
# targets even then: two whose hands are still moving at contact, so a short bell suffices, and
# the stiffest (3 Hz / 0.5), which lags least.
HOPELESS_AT_A_TENTH = ("2 Hz / 0.3", "1.5 Hz / 0.2", "1.5 Hz / 0.2 + clavicle")


@pytest.fixture(scope="module", params=list(HARD_PUNCHES))
def hard(request):
    scene = HARD_PUNCHES[request.param]()
    return request.param, scene, KDSimulator(scene.rig, KDSettings(HARD_PUNCH_WINDOW))


def hand_tail(sim, trajectory, time):
    return sim.rig.to_world(sim.evaluate(trajectory, [time]).tail[0, sim.rig.index("Hand")])


def hand_constraint(scene, width):
    return Constraint(
        "Hand", "LOCATION", scene.contact_time, width, chain_length=hard_punch_chain(scene)
    )


def test_hard_punches_miss_by_16_to_37_cm_uncorrected(hard):
    _, scene, sim = hard
    keyed = hand_tail(sim.kinematic(), scene.trajectory, scene.contact_time)
    miss = np.linalg.norm(hand_tail(sim, scene.trajectory, scene.contact_time) - keyed)
    assert 0.16 <= miss <= 0.37


@pytest.mark.parametrize("width", [0.25, 0.4])
def test_hard_punch_converges_within_eight_iterations(hard, width):
    name, scene, sim = hard
    report = solve(sim, scene.trajectory, [hand_constraint(scene, width)], SETTINGS)
    result = report.results[0]
    assert report.status == status.CONVERGED, (name, report.message)
    assert report.iterations <= 8
    assert result.error <= 1e-4
    assert np.all(np.diff(report.error_history) <= 0.0)
    # Independent check: simulate the corrected keys from scratch.
    corrected = report.correction.apply(scene.trajectory)
    keyed = hand_tail(sim.kinematic(), scene.trajectory, scene.contact_time)
    assert np.linalg.norm(hand_tail(sim, corrected, scene.contact_time) - keyed) <= 1e-4
    for term in report.correction.terms:
        assert np.all(np.linalg.norm(term.amplitude, axis=1) <= SETTINGS.max_amplitude + 1e-12)


def test_tenth_of_a_second_is_flagged_early_and_never_worse(hard):
    name, scene, sim = hard
    report = solve(sim, scene.trajectory, [hand_constraint(scene, 0.1)], SETTINGS)
    result = report.results[0]
    assert result.error <= result.initial_error
    assert np.all(np.diff(report.error_history) <= 0.0)
    if name in HOPELESS_AT_A_TENTH:
        assert report.status == status.UNREACHABLE
        assert report.iterations <= 4
        assert result.message, "an unmet constraint says what to try"
        assert "wider bell" in result.message or "width of at least" in result.message
    else:
        assert report.status == status.CONVERGED


def test_width_hint_is_a_width_that_the_solver_then_meets():
    scene = HARD_PUNCHES["2 Hz / 0.3"]()
    sim = KDSimulator(scene.rig, KDSettings(HARD_PUNCH_WINDOW))
    narrow = solve(sim, scene.trajectory, [hand_constraint(scene, 0.1)], SETTINGS)
    message = narrow.results[0].message
    assert "needs a width of at least" in message
    frames = int(message.split("at least ")[1].split(" frames")[0])
    assert frames > 0.1 * SETTINGS.fps
    # The hint is a lower bound: at 2.5x that width the target is met.
    wide = solve(
        sim, scene.trajectory, [hand_constraint(scene, 2.5 * frames / SETTINGS.fps)], SETTINGS
    )
    assert wide.status == status.CONVERGED


@pytest.mark.parametrize("which", ["width", "width_after"])
def test_tiny_widths_never_make_things_worse(which):
    scene = punch_arm()
    sim = KDSimulator(scene.rig, KDSettings(5.0 / 24.0))
    tiny = 0.001 / 24.0
    widths = (
        {"width": tiny, "width_after": 0.0}
        if which == "width"
        else {"width": 8.0 / 24.0, "width_after": tiny}
    )
    con = Constraint(
        "Hand",
        "LOCATION",
        scene.contact_time,
        widths["width"],
        width_after=widths["width_after"],
        chain_length=2,
    )
    report = solve(sim, scene.trajectory, [con], SETTINGS)
    result = report.results[0]
    assert result.error <= result.initial_error
    corrected = report.correction.apply(scene.trajectory)
    keyed = hand_tail(sim.kinematic(), scene.trajectory, scene.contact_time)
    replayed = np.linalg.norm(hand_tail(sim, corrected, scene.contact_time) - keyed)
    assert replayed <= result.initial_error + 1e-12
    assert report.status == status.from_error(result.error, 1e-4)


def test_target_beyond_reach_says_by_how_much():
    scene = punch_arm()
    sim = KDSimulator(scene.rig, KDSettings(5.0 / 24.0))
    shoulder = scene.rig.to_world(scene.rig.rest_offset[0])
    reach = float(np.sum(scene.rig.length))
    target = shoulder + np.array([0.0, reach + 0.12, 0.0])
    con = Constraint(
        "Hand", "LOCATION", scene.contact_time, 8 / 24.0, chain_length=2, target=target
    )
    report = solve(sim, scene.trajectory, [con], SETTINGS)
    assert report.status == status.UNREACHABLE
    assert report.iterations <= 4
    assert "12 cm beyond the chain's reach" in report.results[0].message
    assert report.results[0].message in report.message
    assert report.results[0].message in report.summary()


def test_status_comes_from_the_final_error():
    assert status.from_error(1e-4, 1e-4) == status.CONVERGED
    assert status.from_error(1.01e-4, 1e-4) == status.UNREACHABLE
    assert status.from_error(float("nan"), 1e-4) == status.FAILED
    assert status.from_error(0.0, 1e-4, failed=True) == status.FAILED
    assert status.combined(["CONVERGED", "UNREACHABLE", "CONVERGED"]) == "UNREACHABLE"
    assert status.combined(["CONVERGED", "FAILED", "UNREACHABLE"]) == "FAILED"
    assert status.combined([]) == "CONVERGED"


@pytest.mark.parametrize("iterations", [1, 2, 10])
def test_every_status_matches_its_final_error(iterations):
    scene = HARD_PUNCHES["3 Hz / 0.5"]()
    sim = KDSimulator(scene.rig, KDSettings(HARD_PUNCH_WINDOW))
    for width in (0.1, 0.4):
        settings = SolverSettings(max_iterations=iterations)
        report = solve(sim, scene.trajectory, [hand_constraint(scene, width)], settings)
        result = report.results[0]
        assert result.status == status.from_error(result.error, 1e-4)
        assert report.status == result.status
        assert (result.message == "") == (result.status == status.CONVERGED)


def test_paper_fixed_step_damping_still_converges():
    scene = punch_arm()
    sim = KDSimulator(scene.rig, KDSettings(5.0 / 24.0))
    con = Constraint("Hand", "LOCATION", scene.contact_time, 8 / 24.0, chain_length=2)
    report = solve(
        sim, scene.trajectory, [con], SolverSettings(tolerance_location=1e-5, step_damping=0.8)
    )
    assert report.status == status.CONVERGED
    history = np.array(report.error_history)
    # Each step closes about 80% of the gap, as the paper's damping does.
    ratios = history[1:4] / history[:3]
    assert np.all((ratios > 0.1) & (ratios < 0.35))
