"""The window integrator: classical fourth-order Runge-Kutta over every window at once.

State per dynamic bone: world rotation ``q`` (unit quaternion) and angular velocity ``w``, seven
rows of a stage's work array. A right-hand side is a fixed number of numpy calls for every bone
of every window, whatever the chains' depth: the products it needs (rotation matrices, spin,
targets, the keyed frame turned by the driver, the deviation, the pivots' rigid-body terms) are
product tables of a few calls each (bilinear.py); the drivers' values are gathered in one call
through a last column that stands for the world (identity rotation, no motion); and the pivot
accelerations of all levels are solved together (pivots.py).

Stage quaternions are not renormalised: the right-hand side is smooth off the unit sphere
(the deviation log is scale invariant), so RK4 keeps its order; the state is renormalised
after each full step. Only elementwise operations touch the windows, so one window alone and
the same window in any batch give bitwise identical results.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..numerics.rotations import QMUL, QMUL_CONJ
from .bilinear import Bilinear, Term, cross, cross_terms
from .kinematics import FA, FQ, FT, FV, FW, ROWS, ROWS_ANIMATED
from .limits import LimitConstants, add_limit_torques, head_velocity
from .pivots import AffineMaps, Round, rounds

# A bone never turns more than this (radians) in one step. Motion that fast cannot be
# resolved at the step anyway; it only happens where a long, loose chain amplifies its
# driver's motion without bound (docs/physics.md, "Deep chains"), and the limit keeps such a
# chain finite instead of letting RK4 diverge.
MAX_TURN_PER_STEP = 2.5

_SMALL_ANGLE = 1e-8

# Rows of a stage's work array: the bone axis times the pivot constant 3 / (2 l) (PU), the
# state (Q, W), the angular acceleration without the pivot term (FREE), what the rotation table
# makes of the state (the rotation matrix by columns, MAT, entry (i, j) at 3 j + i, and the spin
# dq/dt, SPIN), the angular acceleration (ALPHA) and a row of ones. SPIN and ALPHA together are
# the derivative of the state; the drivers' rows are gathered from PU to MAT.
PU, Q, W, FREE = slice(0, 3), slice(3, 7), slice(7, 10), slice(10, 13)
MAT, SPIN, ALPHA, ONE = slice(13, 22), slice(22, 26), slice(26, 29), 29
STAGE_ROWS = 30
AXIS = slice(MAT.start + 3, MAT.start + 6)  # the bone's Y axis, column 1 of the matrix
STATE, DERIVATIVE = slice(Q.start, W.stop), slice(SPIN.start, ALPHA.stop)
# The packed kinematic rows as the integrator keeps them: kinematics' rows, a row of ones,
# then with keyed settings twice the spring constant, the damper and the gravity factor.
KIN_ONE = ROWS
SETTINGS = slice(ROWS + 1, ROWS + 4)
# Rows of what the driver table makes: the spring target, the offset from the driver's head
# R_d F_t, the target angular velocity, R_d v_F and R_d a_F, then (filled afterwards) the
# head's velocity relative to the driver's, with the keyed part doubled (V).
TARGET, OFFSET, TARGET_W, VF, AF, V = (
    slice(0, 4),
    slice(4, 7),
    slice(7, 10),
    slice(10, 13),
    slice(13, 16),
    slice(16, 19),
)
KEYED_ROWS = 19
# With force fields the packed kinematic rows end in the air: its push and drag rate.
AIR_ROWS = 4


def _rotation_table() -> list[list[Term]]:
    """The rotation matrix of ``q`` and the spin ``(0, w) (x) q / 2``."""
    w, x, y, z = range(Q.start, Q.stop)
    entries = {
        (0, 0): [(-2.0, y, y), (-2.0, z, z), (1.0, ONE, ONE)],
        (1, 1): [(-2.0, x, x), (-2.0, z, z), (1.0, ONE, ONE)],
        (2, 2): [(-2.0, x, x), (-2.0, y, y), (1.0, ONE, ONE)],
        (0, 1): [(2.0, x, y), (-2.0, w, z)],
        (1, 0): [(2.0, x, y), (2.0, w, z)],
        (0, 2): [(2.0, x, z), (2.0, w, y)],
        (2, 0): [(2.0, x, z), (-2.0, w, y)],
        (1, 2): [(2.0, y, z), (-2.0, w, x)],
        (2, 1): [(2.0, y, z), (2.0, w, x)],
    }
    table = [entries[(i, j)] for j in range(3) for i in range(3)]
    o = W.start
    table.append([(-0.5, o, x), (-0.5, o + 1, y), (-0.5, o + 2, z)])
    table.append([(0.5, o + 1, z), (-0.5, o + 2, y), (0.5, o, w)])
    table.append([(0.5, o + 2, x), (-0.5, o, z), (0.5, o + 1, w)])
    table.append([(0.5, o, y), (-0.5, o + 1, x), (0.5, o + 2, w)])
    return table


def _driver_table(moving: bool) -> list[list[Term]]:
    """From the drivers' stage rows and the keyed rows: the spring target ``q_d (x) F_q``, the
    offset ``R_d F_t``, the target angular velocity ``R_d w_F + w_d`` and, when the keys move
    heads, ``R_d v_F`` and ``R_d a_F``."""
    table = [[(float(s), Q.start + i, FQ.start + j) for s, i, j in row] for row in QMUL]

    def turned(rows: slice) -> list[list[Term]]:
        return [[(1.0, MAT.start + 3 * j + i, rows.start + j) for j in range(3)] for i in range(3)]

    table += turned(FT)
    table += [[*row, (1.0, W.start + i, KIN_ONE)] for i, row in enumerate(turned(FW))]
    if moving:
        table += turned(FV) + turned(FA)
    return table


_ROTATION = Bilinear(_rotation_table())
_DRIVER = {moving: Bilinear(_driver_table(moving)) for moving in (False, True)}
_DEVIATION = Bilinear([[(float(s), Q.start + i, j) for s, i, j in row] for row in QMUL_CONJ])
# The pivot's rigid-body terms: w_d x V + free_d x r, from the gathered rows [w_d; free_d].
_RIGID = Bilinear(
    [
        a + b
        for a, b in zip(
            cross_terms(1.0, 0, V.start), cross_terms(1.0, 3, OFFSET.start), strict=False
        )
    ]
)


class StageTorque(Protocol):
    """An extra angular acceleration at one stage time (contacts.py: the colliders')."""

    def add(self, stage: np.ndarray, keyed: np.ndarray, kin: np.ndarray, alpha: np.ndarray) -> None:
        """Add to ``alpha`` [3, D + 1, S] from the stage rows, the driver table's rows and the
        packed kinematic rows."""


class Touch(Protocol):
    """Extra torques of a group: ``at`` gives the one of a stage time from its columns."""

    def at(
        self,
        features: np.ndarray,
        velocity: np.ndarray,
        share: float,
        starts: np.ndarray,
        step_start: bool,
    ) -> StageTorque | None:
        """The torque at a stage ``share`` (0 to 1) of the way through the windows whose first
        samples are ``starts`` [S] (what names a window: windows of a group that start on the
        same sample are the same window); ``step_start``: the stage is a step's first, whose
        state is the motion's (the others are the scheme's trial states)."""


@dataclass(frozen=True)
class GroupParams:
    """Constants of the dynamic bones integrated together (same step and step count).

    Columns are ordered by dynamic depth: ``levels[0]`` (the chain tops, driven by the world)
    first, then each deeper level, each a contiguous slice; ``driver[k]`` is the column of
    bone k's driver, ``count`` (the world column) for the tops.
    """

    stiffness: np.ndarray  # w0^2 [D, 1] (shaped to broadcast over windows)
    damping: np.ndarray  # 2 zeta w0 [D, 1]
    pivot: np.ndarray  # 3 / (2 l) [D, 1]
    gravity: np.ndarray  # [3, D, 1] gravity times each bone's gravity factor
    driver: np.ndarray  # [D]
    levels: tuple[slice, ...]
    dt: float
    steps: int
    scheme: str = "rk4"  # or "etdrk4" (exponential.py), chosen by the plan
    angle_limit: np.ndarray | None = None  # [D] radians, 0 = off (limits.py)
    drag: np.ndarray | None = None  # [D] 1/s, 0 = off
    wind_factor: np.ndarray | None = None  # [D]: with it, the kinematic rows end in the air

    @property
    def count(self) -> int:
        return int(self.driver.size)

    @property
    def tops(self) -> int:
        """Columns driven by the world (the first ``tops`` columns)."""
        return self.levels[0].stop if self.levels else 0

    @functools.cached_property
    def kernel(self) -> KernelConstants:
        return KernelConstants.of(self)


@dataclass(frozen=True)
class KernelConstants:
    """The group's constants with the world column appended (zero spring, damper, pivot and
    gravity: its state stays the identity at rest), and the pivot solve's doubling rounds. The
    spring constant is doubled: the kernel's deviation is the half-angle rotation vector."""

    spring: np.ndarray  # 2 w0^2 [D + 1, 1]
    damping: np.ndarray
    pivot: np.ndarray  # 3 / (2 l) [D + 1, 1]
    gravity: np.ndarray  # [3, D + 1, 1]
    driver: np.ndarray  # [D + 1], the world column its own driver
    rounds: tuple[Round, ...]
    limits: LimitConstants | None = None

    @staticmethod
    def of(p: GroupParams) -> KernelConstants:
        def padded(a: np.ndarray, axis: int) -> np.ndarray:
            shape = list(a.shape)
            shape[axis] = 1
            return np.concatenate([a, np.zeros(shape)], axis=axis)

        driver = np.append(p.driver, p.count).astype(int)
        return KernelConstants(
            spring=2.0 * padded(p.stiffness, 0),
            damping=padded(p.damping, 0),
            pivot=padded(p.pivot, 0),
            gravity=padded(p.gravity, 1),
            driver=driver,
            rounds=rounds(driver),
            limits=LimitConstants.of(
                np.zeros(p.count) if p.angle_limit is None else p.angle_limit,
                np.zeros(p.count) if p.drag is None else p.drag,
                p.stiffness,
                p.wind_factor,
                p.driver,
                p.levels,
            ),
        )


def derivative(
    c: KernelConstants,
    kin: np.ndarray,
    stage: np.ndarray,
    keyed: np.ndarray,
    maps: AffineMaps,
    moving: bool = True,
    animated: bool = False,
    touch: StageTorque | None = None,
) -> np.ndarray:
    """The state's derivative [7, D + 1, S] (a view of ``stage``) for all windows, from the
    packed kinematic rows ``kin`` at the stage time and the stage state ``stage[STATE]``
    (bone-major: each bone's windows are contiguous; the last column is the world); ``keyed``
    and ``maps`` are work arrays. ``moving`` False skips the head velocity and acceleration of
    driven bones (all zero: no location keys, no keyed bones in between); ``animated`` takes
    the spring, damper and gravity factor from the keyed-settings rows; ``touch`` adds the
    colliders' torque."""
    _ROTATION(stage, stage, out=stage[MAT.start : SPIN.stop])
    np.multiply(stage[MAT.start + 3 : MAT.start + 6], c.pivot, out=stage[PU])
    drivers = stage[: MAT.stop].take(c.driver, axis=1)
    _DRIVER[moving](drivers, kin, out=keyed[: AF.stop if moving else TARGET_W.stop])
    half_theta = _half_log(_DEVIATION(stage, keyed))
    free = stage[FREE]
    if animated:
        spring, damping = kin[SETTINGS.start], kin[SETTINGS.start + 1]
        cross(stage[PU], c.gravity * kin[SETTINGS.start + 2], out=free)
    else:
        spring, damping = c.spring, c.damping
        cross(stage[PU], c.gravity, out=free)
    free -= spring * half_theta
    w_rel = stage[W] - keyed[TARGET_W]
    w_rel *= damping
    free -= w_rel
    head = keyed[AF] if moving else kin[FA]
    if c.rounds:
        cross(drivers[W], keyed[OFFSET], out=keyed[V])
        if moving:
            keyed[V] += 2.0 * keyed[VF]
        rigid = _RIGID(stage[W.start : FREE.stop].take(c.driver, axis=1), keyed, maps.translation)
        rigid += head
        head = maps.solve(keyed[OFFSET], drivers[PU], c.rounds)
    tilt = cross(stage[PU], head)
    np.subtract(free, tilt, out=stage[ALPHA])
    if touch is not None:
        touch.add(stage, keyed, kin, stage[ALPHA])
    if c.limits is not None:
        heads = None
        if c.limits.wind is not None:  # each head's velocity relative to its driver's is known
            relative = None
            if c.rounds:
                relative = keyed[V] - keyed[VF] if moving else keyed[V]
            heads = head_velocity(c.limits, kin[FV], relative)
        add_limit_torques(
            c.limits,
            stage,
            keyed[TARGET],
            keyed[TARGET_W],
            kin[-AIR_ROWS:],
            heads,
            AXIS,
            W,
            ALPHA,
            PU,
        )
    return stage[DERIVATIVE]


def _half_log(q: np.ndarray) -> np.ndarray:
    """Half the rotation vector of quaternions (shortest arc): rotations.qlog / 2."""
    v = q[1:]
    s = np.sqrt(np.add.reduce(v * v, axis=0))
    half = np.arctan2(s, np.abs(q[0]))
    small = s < _SMALL_ANGLE
    half /= np.where(small, 1.0, s)
    scale = np.where(small, 1.0, half)
    np.copysign(scale, q[0], out=scale)
    return v * scale


BlockIntegrator = Callable[
    [GroupParams, np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool, bool, int, int],
    np.ndarray,
]
"""(params, kin, edges, flat, y0 [7, D + 1, S], moving, animated, first, last, touch) -> the
state [7, D + 1, S] after steps first..last."""

# Windows are integrated in blocks of about this many bone-windows, so that the working arrays
# of a stage stay in cache (the arithmetic is cheap; memory traffic is not).
BLOCK_ELEMENTS = 32768


def pack_rows(rows: np.ndarray, animated: bool | None = None) -> np.ndarray:
    """Kinematic rows [..., ROWS (+ 3) (+ 4), N, D] (sample-major, as kinematics.py makes
    them, with the air last when fields act) in the integrator's layout [..., ROWS + 1 (+ 3)
    (+ 4), D + 1, N]: bone-major, a row of ones after the frame rows, and the world column
    (identity frame, no motion, zero settings and air) last."""
    lead = rows.shape[:-3]
    count, samples, bones = rows.shape[-3:]
    out = np.zeros((*lead, count + 1, bones + 1, samples))
    out[..., :ROWS, :bones, :] = np.swapaxes(rows[..., :ROWS, :, :], -1, -2)
    out[..., KIN_ONE, :, :] = 1.0
    out[..., FQ.start, bones, :] = 1.0
    if count > ROWS:
        out[..., ROWS + 1 :, :bones, :] = np.swapaxes(rows[..., ROWS:, :, :], -1, -2)
    if animated is None:
        animated = count == ROWS_ANIMATED
    if animated:
        out[..., SETTINGS.start, :, :] *= 2.0
    return out


def integrate(
    p: GroupParams,
    kin: np.ndarray,
    edges: np.ndarray,
    flat: np.ndarray,
    q0: np.ndarray,
    w0: np.ndarray,
    touch: tuple[Touch, np.ndarray, np.ndarray] | None = None,
    block_integrator: BlockIntegrator | None = None,
    steps: tuple[int, int] | None = None,
    moving: bool | None = None,
) -> np.ndarray:
    """World rotations [4, S, D] at each window's end.

    ``kin`` [ROWS, N, D] holds every sample with central rates, ``edges`` [4, ROWS, S, D] the
    first two and last two samples of each window with one-sided rates (both as kinematics.py
    makes them), ``flat`` [S, 2n + 1] the sample of each half step of each window; ``q0``
    [4, S, D] and ``w0`` [3, S, D] the starting state. ``block_integrator`` steps a block of
    windows (RK4 here, ``_integrate_block``, unless another scheme is given).

    ``steps`` (first, last) runs only those steps of the windows, from the state [7, S, D]
    (``q0`` and ``w0``) at the first, and returns that state after the last: a window run in
    two spans gives the bits of one run (the solver shares the span its variants have in
    common). ``moving`` is what the windows' keys say unless given (both spans alike).
    ``touch``: the group's contacts and the colliders at every sample, features [12, C, N]
    and velocities [6, C, N].
    """
    block_integrator = block_integrator or _integrate_block
    air = AIR_ROWS if p.wind_factor is not None else 0
    assert kin.shape[0] - air in (ROWS, ROWS_ANIMATED)
    animated = kin.shape[0] - air == ROWS_ANIMATED
    if moving is None:
        moving = moving_heads(p, kin, edges)
    first_step, last_step = (0, p.steps) if steps is None else steps
    packed, packed_edges = pack_rows(kin, animated), pack_rows(edges, animated)
    s_count = flat.shape[0]
    d_count = p.count
    state = np.zeros((7, d_count + 1, s_count))
    state[0:4, :d_count] = np.swapaxes(q0, 1, 2)
    state[4:7, :d_count] = np.swapaxes(w0, 1, 2)
    state[0, d_count] = 1.0
    block = max(1, BLOCK_ELEMENTS // (d_count + 1))
    out = np.empty((4 if steps is None else 7, s_count, d_count))
    for first in range(0, s_count, block):
        sims = slice(first, min(first + block, s_count))
        end = block_integrator(
            p,
            packed,
            packed_edges[..., sims],
            flat[sims],
            state[..., sims],
            moving,
            animated,
            first_step,
            last_step,
            touch,
        )
        out[:, sims] = np.swapaxes(end[: out.shape[0], :d_count], 1, 2)
    return out


def moving_heads(p: GroupParams, kin: np.ndarray, edges: np.ndarray) -> bool:
    """Whether the keys move any driven bone's head (velocity or acceleration not zero)."""
    n0 = p.tops
    return bool(
        np.any(kin[FV.start : FA.stop, :, n0:]) or np.any(edges[:, FV.start : FA.stop, :, n0:])
    )


def stage_rows(kin: np.ndarray, edges: np.ndarray, columns: np.ndarray, k: int) -> np.ndarray:
    """The packed kinematic rows at half step ``k`` of the windows whose samples are ``columns``
    [2n + 1, S]: the first two and last two from ``edges`` (one-sided rates), the others
    gathered from ``kin``."""
    m = columns.shape[0]
    if k < 2:
        return edges[k]
    if k >= m - 2:
        return edges[k - m + 4]
    return kin.take(columns[k], axis=2)


def stage_torque(
    touch: tuple[Touch, np.ndarray, np.ndarray] | None,
    columns: np.ndarray,
    k: int,
    step_start: bool = False,
) -> StageTorque | None:
    """The extra torque at half step ``k`` of the windows whose samples are ``columns``
    [2n + 1, S] (None without ``touch``); ``step_start``: see Touch.at."""
    if touch is None:
        return None
    model, features, velocity = touch
    at = (features.take(columns[k], axis=2), velocity.take(columns[k], axis=2))
    return model.at(*at, k / (columns.shape[0] - 1), columns[0], step_start)


def _integrate_block(
    p: GroupParams,
    kin: np.ndarray,
    edges: np.ndarray,
    flat: np.ndarray,
    y0: np.ndarray,
    moving: bool,
    animated: bool,
    first: int = 0,
    last: int | None = None,
    touch: tuple[Touch, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Steps ``first`` to ``last`` (all by default) of RK4 from the state ``y0``; the state
    [7, D + 1, S] after them."""
    h = p.dt
    c = p.kernel
    columns = flat.T.copy()
    shape = y0.shape[1:]
    stages = [np.zeros((STAGE_ROWS, *shape)) for _ in range(4)]
    for stage in stages:
        stage[ONE] = 1.0
    keyed = np.zeros((KEYED_ROWS, *shape))
    maps = AffineMaps.empty(*shape)
    y = stages[0][STATE]
    y[...] = y0

    def rows(k: int) -> np.ndarray:
        return stage_rows(kin, edges, columns, k)

    def torque(k: int) -> StageTorque | None:
        return stage_torque(touch, columns, k)

    def rate(kin_rows: np.ndarray, stage: np.ndarray, at: StageTorque | None) -> np.ndarray:
        return derivative(c, kin_rows, stage, keyed, maps, moving, animated, at)

    def advanced(d: np.ndarray, by: float, stage: np.ndarray) -> np.ndarray:
        np.multiply(d, by, out=stage[STATE])
        stage[STATE] += y
        return stage

    start = rows(2 * first)
    for step in range(first, p.steps if last is None else last):
        k = 2 * step
        mid, end = rows(k + 1), rows(k + 2)
        touch_start = stage_torque(touch, columns, k, True)
        touch_mid, touch_end = torque(k + 1), torque(k + 2)
        d1 = rate(start, stages[0], touch_start)
        d2 = rate(mid, advanced(d1, 0.5 * h, stages[1]), touch_mid)
        d3 = rate(mid, advanced(d2, 0.5 * h, stages[2]), touch_mid)
        d4 = rate(end, advanced(d3, h, stages[3]), touch_end)
        start = end
        d2 += d3
        d2 *= 2.0
        d2 += d1
        d2 += d4
        d2 *= h / 6.0
        y += d2
        q = y[0:4]
        q /= np.sqrt(np.add.reduce(q * q, axis=0))
        _limit_spin(y[4:7], MAX_TURN_PER_STEP / h)
    return y


def _limit_spin(w: np.ndarray, limit: float) -> None:
    """Scale angular velocities above ``limit`` down to it, in place."""
    squared = np.add.reduce(w * w, axis=0)
    over = squared > limit * limit
    if over.any():
        speed = np.sqrt(squared)
        w *= np.where(over, limit / np.where(over, speed, 1.0), 1.0)
