"""The exponential window integrator: ETDRK4 (Cox and Matthews 2002), each bone's spring-damper
integrated exactly, everything else (the coupling to the driver, the target's own motion, the
pivot, gravity, the rotation's nonlinearity) explicit.

Over one step each bone's state is taken relative to its spring target at the step's start,
``T0``: the left deviation ``D = q (x) conj(T0)`` (a fixed linear map of ``q``, so the right-hand
side carries over exactly) and ``w``. Linearised at the target the spring-damper is, per axis,
``x' = w / 2, w' = -2 w0^2 x - 2 zeta w0 w`` for the vector part ``x`` of ``D``; that 2x2 block is
the scheme's linear part ``L`` and the rest of the right-hand side is ``N = f - L u``. With the
matrix functions of ``hL`` the step is exact for a lone linear spring-damper and fourth order
otherwise, so a chain whose cost is its spring-damper runs at half RK4's rate for the same
accuracy (docs/physics.md, "Integrators").

The right-hand side is integrator.derivative unchanged, at the same sample times as RK4 (the
step's start, middle twice, end). Everything is elementwise over windows: one window alone and
the same window in any batch give bitwise identical results.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..numerics.rotations import QMUL, QMUL_CONJ
from .bilinear import Bilinear
from .integrator import (
    KEYED_ROWS,
    MAX_TURN_PER_STEP,
    ONE,
    STAGE_ROWS,
    STATE,
    TARGET,
    GroupParams,
    Q,
    StageTorque,
    Touch,
    W,
    _limit_spin,
    derivative,
    stage_rows,
    stage_torque,
)
from .pivots import AffineMaps

# Rows of the step's state u: the deviation D (scalar part, vector part X) and W.
D_ROWS, X, U_W = slice(0, 4), slice(1, 4), slice(4, 7)
# u with X and W swapped: a 2x2 block per axis is then two products and a sum.
_SWAPPED = np.array([0, 4, 5, 6, 1, 2, 3])

# What a frozen target T0 makes of a quaternion, and back: D = q (x) conj(T0), q = D (x) T0.
_TO_DEVIATION = Bilinear([[(float(s), i, j) for s, i, j in row] for row in QMUL_CONJ])
_FROM_DEVIATION = Bilinear([[(float(s), i, j) for s, i, j in row] for row in QMUL])


def phi_functions(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``exp(A)``, ``phi1(A)``, ``phi2(A)``, ``phi3(A)`` of square matrices ``a [..., n, n]``,
    ``phi_k(A) = sum_j A^j / (j + k)!``: the top block row of the exponential of the augmented
    matrix [[A, I, 0, 0], [0, 0, I, 0], [0, 0, 0, I], [0, 0, 0, 0]] (no division by A, so a
    singular A, the world column's, is fine)."""
    n = a.shape[-1]
    big = np.zeros((*a.shape[:-2], 4 * n, 4 * n))
    big[..., :n, :n] = a
    eye = np.eye(n)
    for k in range(3):
        big[..., k * n : (k + 1) * n, (k + 1) * n : (k + 2) * n] = eye
    e = _expm(big)
    return tuple(e[..., :n, k * n : (k + 1) * n] for k in range(4))  # type: ignore[return-value]


def _expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (batched, numpy only)."""
    norm = float(np.max(np.sum(np.abs(m), axis=-1))) if m.size else 0.0
    squarings = max(0, int(np.ceil(np.log2(norm / 0.25))) if norm > 0.25 else 0)
    scaled = m / 2.0**squarings
    term = np.broadcast_to(np.eye(m.shape[-1]), m.shape).copy()
    total = term.copy()
    for j in range(1, 20):
        term = term @ scaled / j
        total += term
    for _ in range(squarings):
        total = total @ total
    return total


@dataclass(frozen=True)
class EtdCoefficients:
    """The step's matrix functions of ``hL`` for every bone (and the world column), each as
    the pair of row factors ``[2, 7, D + 1, 1]`` that act on ``u`` and on ``u`` swapped.

    ``half`` is ``exp(hL/2)``, ``half_phi`` ``(h/2) phi1(hL/2)``, ``full`` ``exp(hL)``;
    ``f1``, ``f2``, ``f3`` the final combination of the four ``N`` (Cox and Matthews):
    ``h (phi1 - 3 phi2 + 4 phi3)``, ``h (2 phi2 - 4 phi3)``, ``h (4 phi3 - phi2)``.
    """

    half: np.ndarray
    half_phi: np.ndarray
    full: np.ndarray
    f1: np.ndarray
    f2: np.ndarray
    f3: np.ndarray
    spring: np.ndarray  # [D + 1, 1], the linear part's entries
    damping: np.ndarray

    @staticmethod
    def of(spring: np.ndarray, damping: np.ndarray, h: float) -> EtdCoefficients:
        """For ``x' = w / 2, w' = -spring x - damping w`` (spring, damping [D + 1, 1]); the
        matrix functions are made once per distinct pair of constants (a rig has few)."""
        pairs, inverse = np.unique(
            np.concatenate([spring, damping], axis=1), axis=0, return_inverse=True
        )
        lin = np.zeros((len(pairs), 2, 2))
        lin[:, 0, 1] = 0.5
        lin[:, 1, 0] = -pairs[:, 0]
        lin[:, 1, 1] = -pairs[:, 1]
        e_half, p1_half, _, _ = phi_functions(0.5 * h * lin)
        e_full, p1, p2, p3 = phi_functions(h * lin)
        # On the deviation's scalar part L is zero: phi_k(0) = 1 / k!.
        blocks = (
            (e_half, 1.0),
            (0.5 * h * p1_half, 0.5 * h),
            (e_full, 1.0),
            (h * (p1 - 3.0 * p2 + 4.0 * p3), h / 6.0),
            (h * (2.0 * p2 - 4.0 * p3), h / 3.0),
            (h * (4.0 * p3 - p2), h / 6.0),
        )
        per_bone = np.ravel(inverse)
        return EtdCoefficients(*(_row_factors(m[per_bone], s) for m, s in blocks), spring, damping)


def _row_factors(m: np.ndarray, scalar: float) -> np.ndarray:
    """A per-bone 2x2 block (and the scalar row's factor) as factors of u and u swapped."""
    out = np.zeros((2, 7, m.shape[0], 1))
    out[0, 0] = scalar
    out[0, X] = m[None, :, 0, 0, None]
    out[1, X] = m[None, :, 0, 1, None]
    out[0, U_W] = m[None, :, 1, 1, None]
    out[1, U_W] = m[None, :, 1, 0, None]
    return out


def apply(factors: np.ndarray, u: np.ndarray, swapped: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out = M u`` for the block matrices ``factors`` (row factors of u and u swapped)."""
    np.multiply(factors[0], u, out=out)
    out += factors[1] * swapped
    return out


def swapped(u: np.ndarray) -> np.ndarray:
    """``u`` with its vector rows X and W swapped (what the second row factors act on)."""
    return u.take(_SWAPPED, axis=0)


def step_state(
    k: EtdCoefficients,
    u: np.ndarray,
    nonlinear: list[np.ndarray],
    out: np.ndarray,
    u_swapped: np.ndarray | None = None,
) -> np.ndarray:
    """The end of a step, ``exp(hL) u + f1 N_u + f2 (N_a + N_b) + f3 N_c``, into ``out``."""
    n_u, n_a, n_b, n_c = nonlinear
    apply(k.full, u, swapped(u) if u_swapped is None else u_swapped, out)
    out += apply(k.f1, n_u, swapped(n_u), np.empty_like(u))
    n_a += n_b
    out += apply(k.f2, n_a, swapped(n_a), n_b)
    out += apply(k.f3, n_c, swapped(n_c), n_a)
    return out


def stage_state(
    e: np.ndarray,
    base: np.ndarray,
    q: np.ndarray,
    n: np.ndarray,
    out: np.ndarray,
    base_swapped: np.ndarray | None = None,
) -> np.ndarray:
    """``exp(hL/2) base + (h/2) phi1(hL/2) n`` (the factors ``e`` and ``q``) into ``out``."""
    apply(e, base, swapped(base) if base_swapped is None else base_swapped, out)
    out += apply(q, n, swapped(n), np.empty_like(out))
    return out


def integrate_block(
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
    coefficients: EtdCoefficients | None = None,
) -> np.ndarray:
    """integrator._integrate_block's contract, stepped by ETDRK4: the state [7, D + 1, S]
    after steps ``first`` to ``last`` (all by default) from the state ``y0``; the group's
    ``coefficients`` are made here unless given (the plan keeps them per group)."""
    h = p.dt
    c = p.kernel
    k = coefficients if coefficients is not None else EtdCoefficients.of(c.spring, c.damping, h)
    columns = flat.T.copy()
    shape = y0.shape[1:]
    stage = np.zeros((STAGE_ROWS, *shape))
    stage[ONE] = 1.0
    keyed = np.zeros((KEYED_ROWS, *shape))
    maps = AffineMaps.empty(*shape)
    y = y0.copy()
    target = np.empty((4, *shape))
    u = np.empty((7, *shape))
    a, b, end_stage = (np.empty((7, *shape)) for _ in range(3))
    nonlinear = [np.empty((7, *shape)) for _ in range(4)]
    twice = np.empty((7, *shape))

    def rows(j: int) -> np.ndarray:
        return stage_rows(kin, edges, columns, j)

    def nonlinear_part(
        kin_rows: np.ndarray, state: np.ndarray, out: np.ndarray, at: StageTorque | None
    ) -> None:
        """N = f - L u at the stage state ``stage[STATE]``, which is ``state`` (deviation
        coordinates) in the world frame."""
        d = derivative(c, kin_rows, stage, keyed, maps, moving, animated, at)
        _TO_DEVIATION(d, target, out=out[D_ROWS])
        out[X] -= 0.5 * state[U_W]
        out[U_W] = d[4:7]
        out[U_W] += k.spring * state[X]
        out[U_W] += k.damping * state[U_W]

    def to_world(state: np.ndarray) -> None:
        """The stage state in the world frame from deviation coordinates."""
        _FROM_DEVIATION(state, target, out=stage[Q])
        stage[W] = state[U_W]

    start = rows(2 * first)
    for step in range(first, p.steps if last is None else last):
        j = 2 * step
        mid, end = rows(j + 1), rows(j + 2)
        touch_mid = stage_torque(touch, columns, j + 1)
        stage[STATE] = y
        # The step's frame: the spring target at its start (after the first right-hand side,
        # which reads only the state), signed so that the deviation's scalar part is positive.
        d = derivative(
            c, start, stage, keyed, maps, moving, animated, stage_torque(touch, columns, j, True)
        )
        target[...] = keyed[TARGET]
        _TO_DEVIATION(y, target, out=u[D_ROWS])
        sign = np.copysign(1.0, u[0])
        u[D_ROWS] *= sign
        target *= sign
        u[U_W] = y[4:7]
        n_u = nonlinear[0]
        _TO_DEVIATION(d, target, out=n_u[D_ROWS])
        n_u[X] -= 0.5 * u[U_W]
        n_u[U_W] = d[4:7]
        n_u[U_W] += k.spring * u[X]
        n_u[U_W] += k.damping * u[U_W]
        u_swapped = swapped(u)
        stage_state(k.half, u, k.half_phi, n_u, a, u_swapped)
        to_world(a)
        nonlinear_part(mid, a, nonlinear[1], touch_mid)
        stage_state(k.half, u, k.half_phi, nonlinear[1], b, u_swapped)
        to_world(b)
        nonlinear_part(mid, b, nonlinear[2], touch_mid)
        np.multiply(nonlinear[2], 2.0, out=twice)
        twice -= n_u
        stage_state(k.half, a, k.half_phi, twice, end_stage)
        to_world(end_stage)
        nonlinear_part(end, end_stage, nonlinear[3], stage_torque(touch, columns, j + 2))
        start = end
        new = step_state(k, u, nonlinear, a, u_swapped)
        _FROM_DEVIATION(new, target, out=y[0:4])
        y[4:7] = new[U_W]
        q = y[0:4]
        q /= np.sqrt(np.add.reduce(q * q, axis=0))
        _limit_spin(y[4:7], MAX_TURN_PER_STEP / h)
    return y
