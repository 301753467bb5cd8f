"""The core's errors: one base class, so the Blender side reports every refusal the same way.

Each of these means input the core refused before changing anything, with a message meant for
the animator. They derive from ``ValueError``, so code that catches that still works.
"""

from __future__ import annotations


class IKDError(ValueError):
    """Bad input: the operator reports the message and the file is left as it was."""


class RigError(IKDError):
    """A rig or keyed motion the simulation cannot run."""


class ConstraintError(IKDError):
    """A constraint that cannot be solved as given."""


class FCurveError(IKDError):
    """Keys the F-curve model cannot represent or correct."""
