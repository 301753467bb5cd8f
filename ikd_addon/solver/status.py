"""Solve statuses: how one is decided, which wins when several are combined, one summary line.

The core, the operator report, the sidebar and the batch JSON all go through here, so a
constraint that meets its tolerance is CONVERGED everywhere, whatever the iterations did.
"""

from __future__ import annotations

from collections.abc import Iterable

from ..wording import plural

NONE, CONVERGED, UNREACHABLE, FAILED = "NONE", "CONVERGED", "UNREACHABLE", "FAILED"

# Worst first: a combined status is the worst of its parts.
PRECEDENCE = (FAILED, UNREACHABLE, CONVERGED, NONE)

# Errors are compared with a hair of slack: a value stored as float32 (Blender properties)
# and read back must not flip a status.
_TOLERANCE_SLACK = 1e-6


def met(error: float, tolerance: float) -> bool:
    """True when an error (finite) meets its tolerance."""
    return bool(error == error) and error <= tolerance * (1.0 + _TOLERANCE_SLACK)


def from_error(error: float, tolerance: float, failed: bool = False) -> str:
    """A constraint's status from its final measured error."""
    if failed or error != error:
        return FAILED
    return CONVERGED if met(error, tolerance) else UNREACHABLE


def combined(statuses: Iterable[str]) -> str:
    """The worst of several statuses (CONVERGED for none)."""
    present = set(statuses)
    return next((s for s in PRECEDENCE if s in present), CONVERGED)


def summary(
    status: str,
    constraints: int,
    iterations: int,
    worst_error_m: float,
    seconds: float,
    message: str = "",
    source: str = "",
    subject: str = "constraint",
    unitless: bool = False,
) -> str:
    """The one-line report of a solve, e.g. for ``Operator.report`` and the batch JSON
    (``unitless``: shape-key values, not metres)."""
    where = f" ({source})" if source else ""
    worst = f"{worst_error_m:.2e}" if unitless else f"{worst_error_m * 1e3:.4f} mm"
    line = (
        f"IKD {status.lower()}: {plural(constraints, subject)}, "
        f"{plural(iterations, 'iteration')}, "
        f"max error {worst}{where}, {seconds * 1e3:.0f} ms"
    )
    return f"{line}; {message}" if message else line
