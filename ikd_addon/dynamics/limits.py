"""Motion limits of hair and tails: a smooth angle limit around the keyed direction and drag
relative to the world (docs/physics.md, "Deep chains"), and the push of the force fields' air
(fields.py).

All are torques added to the integrator's angular acceleration, elementwise over every window,
so they keep the kernel history-free and bitwise identical alone or in a batch.

- **Angle limit** ``phi_L`` (radians, 0 = off): the bone's axis may leave the keyed direction
  (the spring target's axis) by up to ``phi_L``. From ``phi_L / 2`` on, a wall torque stiffens
  smoothly (C2 in the angle) until, past the limit, it adds ``WALL_STIFFNESS`` times the bone's
  own spring stiffness, with a wall damper that grows the same way; its chain steps fast enough
  for the wall (``wall_mode``). A cone like Source 2's jiggle bones, but smooth, so the
  solver's linearisation stays usable.
- **Drag** ``c`` (1/s, 0 = off): a uniform rod turning through still air, linear drag along its
  length, about its head: ``alpha = -c (omega - (u . omega) u)``. Unlike the joint damper it
  acts on the world spin, so a chain cannot pile up motion level by level.
- **Air** ``a_air`` at the bone (force fields): a uniform push along the rod, like gravity,
  ``alpha += wind_factor 3 / (2 l) u x a_air``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Past the limit the wall adds this many times the bone's spring stiffness: its own frequency
# is sqrt(1 + WALL_STIFFNESS) = 7 times the bone's. Chains with an angle limit step fast enough
# for it: |lambda| h at most WALL_STEP for the wall's mode (measured on the bench's 10-bone
# chains: the cone then holds; at 48 Hz a wall 16 times the spring let the tip reach 1.66
# times its limit).
WALL_STIFFNESS = 48.0
WALL_STEP = 1.4
# The wall starts at this fraction of the limit.
WALL_START = 0.5
# The wall damper's ratio at the limit (relative to the wall's own frequency).
WALL_DAMPING = 0.5


@dataclass(frozen=True)
class LimitConstants:
    """Per column (the world column last, off): the wall's start and band (radians), its
    stiffness and damper at full strength, and the drag (1/s). Arrays [D + 1, 1]."""

    start: np.ndarray
    band: np.ndarray
    stiffness: np.ndarray
    damper: np.ndarray
    drag: np.ndarray
    limited: bool
    dragged: bool
    wind: np.ndarray | None = None  # the wind factor per column: the air rows are there

    @staticmethod
    def of(
        angle_limit: np.ndarray,
        drag: np.ndarray,
        stiffness: np.ndarray,
        wind_factor: np.ndarray | None = None,
    ) -> LimitConstants | None:
        """From per-bone limits, drags, spring constants ``w0^2`` and wind factors [D] (None
        when all are off and no air is given)."""
        angle_limit = np.asarray(angle_limit, float).reshape(-1)
        drag = np.asarray(drag, float).reshape(-1)
        limited, dragged = bool(np.any(angle_limit > 0.0)), bool(np.any(drag > 0.0))
        if not (limited or dragged or wind_factor is not None):
            return None
        on = angle_limit > 0.0
        band = np.where(on, angle_limit * (1.0 - WALL_START), 1.0)
        wall = np.where(on, WALL_STIFFNESS * np.asarray(stiffness, float).reshape(-1), 0.0)

        def column(a: np.ndarray) -> np.ndarray:
            return np.append(a, 0.0)[:, None]

        return LimitConstants(
            start=column(np.where(on, angle_limit * WALL_START, 0.0)),
            band=np.append(band, 1.0)[:, None],
            stiffness=column(wall),
            damper=column(2.0 * WALL_DAMPING * np.sqrt(wall)),
            drag=column(drag),
            limited=limited,
            dragged=dragged,
            wind=None if wind_factor is None else column(np.asarray(wind_factor, float)),
        )


def wall_mode(frequency: np.ndarray, angle_limit: np.ndarray) -> float:
    """The fastest wall's angular frequency (rad/s) among bones with an angle limit (0: none)."""
    on = np.asarray(angle_limit) > 0.0
    if not on.any():
        return 0.0
    return float(np.sqrt(1.0 + WALL_STIFFNESS) * 2.0 * np.pi * np.max(np.asarray(frequency)[on]))


def wall_ramp(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The wall's shape and slope at ``x`` (0 at the wall's start, 1 at the limit): 0 before,
    ``x^3 - x^4 / 2`` in the band, linear (slope 1) past it; C2 everywhere."""
    inside = np.clip(x, 0.0, 1.0)
    slope = inside * inside * (3.0 - 2.0 * inside)
    shape = inside * inside * inside * (1.0 - 0.5 * inside) + np.maximum(x - 1.0, 0.0)
    return shape, slope


def target_axis(q: np.ndarray) -> np.ndarray:
    """The Y axis of quaternions [4, ...] (not necessarily unit: divided by the squared norm)."""
    w, x, y, z = q
    axis = np.stack((2.0 * (x * y - w * z), w * w - x * x + y * y - z * z, 2.0 * (y * z + w * x)))
    return axis / (w * w + x * x + y * y + z * z)


def add_limit_torques(
    c: LimitConstants,
    stage: np.ndarray,
    target_q: np.ndarray,
    target_w: np.ndarray,
    air: np.ndarray,
    axis_rows: slice,
    w_rows: slice,
    alpha_rows: slice,
    pivot_rows: slice,
) -> None:
    """Add the angle limit's wall, the drag and the push of the air to the stage's angular
    acceleration in place. ``stage`` holds the bone axis, angular velocity, angular
    acceleration and axis times the pivot constant at the given rows; ``target_q`` and
    ``target_w`` are the spring target and its angular velocity; ``air`` [3, D + 1, S] the air
    acceleration at each bone (read only when the constants have a wind factor)."""
    axis, w, alpha = stage[axis_rows], stage[w_rows], stage[alpha_rows]
    if c.wind is not None:
        alpha += c.wind * np.cross(stage[pivot_rows], air, axis=0)
    if c.dragged:
        along = np.add.reduce(axis * w, axis=0)
        alpha -= c.drag * (w - along * axis)
    if not c.limited:
        return
    keyed = target_axis(target_q)
    normal = np.cross(axis, keyed, axis=0)
    sine = np.sqrt(np.add.reduce(normal * normal, axis=0))
    angle = np.arctan2(sine, np.add.reduce(axis * keyed, axis=0))
    shape, slope = wall_ramp((angle - c.start) / c.band)
    normal /= np.maximum(sine, 1e-12)
    # The opening rate of the angle: turning about -normal moves the axis away from the target.
    opening = -np.add.reduce((w - target_w) * normal, axis=0)
    alpha += normal * (c.stiffness * c.band * shape + c.damper * slope * opening)
