"""Tier 1: every refusal of the core is an ``IKDError``, the one class the operators report."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon import fcurves
from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from ikd_addon.errors import ConstraintError, FCurveError, IKDError, RigError
from ikd_addon.solver.bells import Bell
from ikd_addon.solver.constraints import Constraint
from ikd_addon.solver.solve import solve
from scripts.demo_rigs import punch_arm

pytestmark = pytest.mark.core


def test_error_classes_share_the_base():
    for kind in (RigError, ConstraintError, FCurveError):
        assert issubclass(kind, IKDError)
    assert issubclass(IKDError, ValueError)


def test_core_refusals_are_ikd_errors():
    scene = punch_arm()
    sim = KDSimulator(scene.rig, KDSettings(5.0 / 24.0))
    refusals = [
        (RigError, lambda: scene.rig.index("NoSuchBone")),
        (RigError, lambda: KDSettings(-1.0)),
        (ConstraintError, lambda: Constraint("Hand", "LOCATION", 0.5, 0.0).validate()),
        (ConstraintError, lambda: Bell(0.5, -1.0)),
        (
            ConstraintError,
            lambda: solve(sim, scene.trajectory, [Constraint("Hand", "SIDEWAYS", 0.5, 0.2)]),
        ),
        (
            FCurveError,
            lambda: fcurves.FCurveKeys.from_points([0, 10], [0, 1], interpolation="NO_SUCH"),
        ),
        (
            FCurveError,
            lambda: fcurves.with_offset(
                fcurves.FCurveKeys.from_points([0, 10, 20], [0, 1, 0], interpolation="SINE"),
                2,
                8,
                lambda x: np.zeros_like(x),
                lambda x: np.zeros_like(x),
                np.arange(3, 8),
            ),
        ),
    ]
    for kind, refuse in refusals:
        with pytest.raises(kind) as caught:
            refuse()
        assert isinstance(caught.value, IKDError), caught.value
        assert str(caught.value), "the message is what the animator reads"
