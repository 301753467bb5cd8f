"""The batches kept in ``data/kd_reference.npz``: rigs, settings and query times."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from test_integrator import clavicle_rig, mixed_rig, step_chain, two_chain_rig

from ikd_addon.dynamics.simulation import RK4, KDSettings, KDSimulator
from ikd_addon.motion.trajectory import Trajectory
from scripts.demo_rigs import chain_rig, punch_arm

FPS = 24.0
# The kept batches are RK4's: the automatic rate would take the exponential integrator for
# some of these chains (tests/test_exponential.py checks it against a fine integration).
AUTO = KDSettings(0.0, auto_window=True, frame_rate=FPS, integrator=RK4)


def _cases() -> dict[str, tuple[Callable[[], KDSimulator], Trajectory, np.ndarray]]:
    mixed, mixed_motion = mixed_rig()
    clavicle, clavicle_motion = clavicle_rig()
    two, two_motion = two_chain_rig()
    chains, chains_motion = chain_rig(3, 6)
    punch = punch_arm()
    calm, calm_motion = step_chain(10)
    frames = np.arange(0, 60, 3) / FPS
    return {
        "mixed": (
            lambda: KDSimulator(mixed, KDSettings(0.3, substep_hz=120.0)),
            mixed_motion,
            np.array([0.4, 0.9, 1.37, 2.0]),
        ),
        "clavicle": (
            lambda: KDSimulator(clavicle, KDSettings(0.5, substep_hz=240.0)),
            clavicle_motion,
            np.arange(1, 25) / FPS,
        ),
        "two_chains_auto": (
            lambda: KDSimulator(two, AUTO),
            two_motion,
            frames,
        ),
        "chains_6_deep": (
            lambda: KDSimulator(chains, KDSettings(12 / FPS, frame_rate=FPS)),
            chains_motion,
            frames,
        ),
        "step_10_deep": (
            lambda: KDSimulator(calm, KDSettings(1.0, frame_rate=FPS)),
            calm_motion,
            1.0 + np.arange(0, 48, 2) / FPS,
        ),
        "punch": (
            lambda: KDSimulator(punch.rig, AUTO),
            punch.trajectory,
            frames,
        ),
    }


CASES = _cases()
