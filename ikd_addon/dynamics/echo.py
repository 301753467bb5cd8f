"""A chain's linearised dynamics: how long it remembers a start, and how fast its modes are.

Every KD window starts from the keyed pose, so whatever the chain would still carry from before
the window start is forgotten. How much that matters is the chain's response to a step in its
keyed driver: the window must be long enough for the tip to have settled to ``echo_tolerance``
of it. A cascade of oscillators settles much more slowly than one bone (identical bones decay
like t^(k-1) e^(-zeta w0 t) at depth k), so the window comes from the chain's own linear model,
not from a single-bone formula. The same model gives the fastest mode, which sets the substep
rate the integrator needs.

The model is the KD physics of docs/physics.md linearised about the rest pose without gravity:
per bone a joint rotation ``x`` (3-vector), world angular acceleration ``alpha_i = sum of the
x''`` along its path, and

    alpha_i + p_i u_i x (sum_j alpha_j x r_j) = -w0_i^2 x_i - 2 zeta_i w0_i x_i'

with ``p_i = 3 / (2 l_i)`` and ``r_j`` the rest offsets from each dynamic ancestor's head to the
next head on the path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..numerics.rotations import quat_multiply, quat_rotate
from .chains import ChainStructure
from .kinematics import bone_levels
from .rig import Rig

# Longest window the automatic rule gives (seconds): a chain with almost no damping rings for
# ever, and a window longer than this costs more than it can show.
MAX_AUTO_WINDOW = 10.0

# The test input: the keyed driver turns over this long (smoothstep), quick against any bone
# an animator calls loose, slow enough to stay a motion a rig can key.
ECHO_STEP_SECONDS = 0.08


@dataclass(frozen=True)
class ChainDynamics:
    """What the linear model says about one chain (``settle_time`` NaN: not analysed, as for
    a fixed window)."""

    settle_time: float  # seconds until the tip's step response stays within the tolerance
    fastest_mode: float  # largest |eigenvalue| of the linear model, rad/s
    depth: int


def rest_geometry(rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """Armature-space rest heads [B, 3] and unit bone axes [B, 3] (one tree level at a time)."""
    b_count = rig.bone_count
    rot = np.empty((b_count, 4))
    head = np.empty((b_count, 3))
    for depth, bones in enumerate(bone_levels(rig)):
        if depth == 0:
            rot[bones], head[bones] = rig.rest_rotation[bones], rig.rest_offset[bones]
            continue
        parents = rig.parents[bones]
        rot[bones] = quat_multiply(rot[parents], rig.rest_rotation[bones])
        head[bones] = head[parents] + quat_rotate(rot[parents], rig.rest_offset[bones])
    axis = quat_rotate(rot, np.array([0.0, 1.0, 0.0]))
    return head, axis


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small dense matrices)."""
    norm = float(np.max(np.sum(np.abs(a), axis=1))) if a.size else 0.0
    squarings = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    scaled = a / (2.0**squarings)
    out = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for k in range(1, 20):
        term = term @ scaled / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


def chain_dynamics(
    rig: Rig,
    structure: ChainStructure,
    chain: int,
    tolerance: float,
    max_time: float = MAX_AUTO_WINDOW,
    geometry: tuple[np.ndarray, np.ndarray] | None = None,
    settle: bool = True,
) -> ChainDynamics:
    """Settling time of the tip after a step of the chain's keyed driver, and fastest mode.

    ``geometry`` is the rig's :func:`rest_geometry` (computed here when not given); with
    ``settle`` False only the fastest mode is found (``settle_time`` is then NaN: a fixed
    window needs only the rate). Results are kept per chain signature (the chain's constants
    and rest geometry relative to its top's parent), so identical chains and rebuilt plans
    analyse a chain once.
    """
    members = structure.members(chain)
    head, axis = rest_geometry(rig) if geometry is None else geometry
    bones = structure.bones[members]
    parent = int(rig.parents[bones[0]])
    origin = head[parent] if parent >= 0 else np.zeros(3)
    local = np.searchsorted(members, structure.driver[members])
    key = b"".join(
        np.ascontiguousarray(a, dtype=float).tobytes()
        for a in (
            rig.frequency[bones],
            rig.damping_ratio[bones],
            rig.rod_length[bones],
            rig.length[bones],
            head[bones] - origin,
            head[bones[0]] - (head[parent] if parent >= 0 else head[bones[0]]),
            axis[bones],
            np.where(structure.driver[members] >= 0, local, -1),
            np.array([tolerance if settle else np.nan, max_time]),
        )
    )
    cached = _CACHE.get(key)
    if cached is None:
        cached = _chain_dynamics(rig, structure, members, tolerance, max_time, head, axis, settle)
        if len(_CACHE) >= CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = cached
    return cached


# Chain analyses kept (oldest dropped first); a few kilobytes each.
CACHE_SIZE = 4096
_CACHE: dict[bytes, ChainDynamics] = {}


def clear_cache() -> None:
    """Forget every chain analysis (the bench times cold plans with it)."""
    _CACHE.clear()


def _chain_dynamics(
    rig: Rig,
    structure: ChainStructure,
    members: np.ndarray,
    tolerance: float,
    max_time: float,
    head: np.ndarray,
    axis: np.ndarray,
    settle: bool,
) -> ChainDynamics:
    k = members.size
    local = {int(m): i for i, m in enumerate(members)}
    bones = structure.bones[members]
    w0 = 2.0 * np.pi * rig.frequency[bones]
    zeta = rig.damping_ratio[bones]
    pivot = 1.5 / rig.rod_length[bones]
    # path[i]: chain positions from the top bone down to bone i.
    paths: list[list[int]] = []
    for i, m in enumerate(members):
        d = int(structure.driver[m])
        paths.append((paths[local[d]] if d >= 0 else []) + [i])
    offset = np.zeros((k, 3))  # from the driver's head to this bone's head
    for i, m in enumerate(members):
        d = int(structure.driver[m])
        if d >= 0:
            offset[i] = head[bones[i]] - head[structure.bones[d]]
    # Angular accelerations alpha = S x'' (S sums the joint terms along each path), and the
    # pivot coupling  alpha_i + p_i u_i x (sum over ancestors j of alpha_j x r_(j -> next)).
    s = np.zeros((3 * k, 3 * k))
    coupling = np.eye(3 * k)
    for i in range(k):
        for j in paths[i]:
            s[3 * i : 3 * i + 3, 3 * j : 3 * j + 3] = np.eye(3)
        u = _skew(axis[bones[i]])
        for below, j in zip(paths[i][1:], paths[i][:-1], strict=True):
            r = _skew(offset[below])
            coupling[3 * i : 3 * i + 3, 3 * j : 3 * j + 3] += pivot[i] * (u @ -r)
    mass = coupling @ s
    stiff = np.kron(np.diag(w0 * w0), np.eye(3))
    damp = np.kron(np.diag(2.0 * zeta * w0), np.eye(3))
    inv = np.linalg.solve(mass, np.eye(3 * k))
    system = np.block([[np.zeros((3 * k, 3 * k)), np.eye(3 * k)], [-inv @ stiff, -inv @ damp]])
    fastest = float(np.max(np.abs(np.linalg.eigvals(system))))
    depth = int(max(len(p) for p in paths))
    if not settle:
        return ChainDynamics(math.nan, fastest, depth)
    # The driver's turn psi moves every bone's target (alpha_i gains psi'') and accelerates
    # the top bone's head by psi'' x lever, which kicks every rod below through its pivot.
    parent = int(rig.parents[bones[0]])
    lever = head[bones[0]] - head[parent] if parent >= 0 else np.zeros(3)
    pivot_map = np.vstack([pivot[i] * _skew(axis[bones[i]]) for i in range(k)])
    every = np.tile(np.eye(3), (k, 1))
    drive = -inv @ (coupling @ every - pivot_map @ _skew(lever))  # per unit psi'' (3 axes)
    settle_time = _settle_time(
        system,
        drive,
        _tip_readout(structure, members, paths, head, axis * rig.length[:, None], bones),
        axis[bones[0]],
        tolerance,
        max_time,
        fastest,
    )
    return ChainDynamics(settle_time, fastest, depth)


def _tip_readout(
    structure: ChainStructure,
    members: np.ndarray,
    paths: list[list[int]],
    head: np.ndarray,
    bone_vector: np.ndarray,
    bones: np.ndarray,
) -> list[np.ndarray]:
    """Per tip, the map [3, 6k] from the state to the tip's deviation from its keyed place:
    the sum over its path of (world rotation error of bone j) x (segment of j)."""
    k = members.size
    chain = int(structure.chain[members[0]])
    out = []
    for leaf in structure.leaves(chain):
        path = paths[int(np.flatnonzero(members == leaf)[0])]
        row = np.zeros((3, 6 * k))
        for n, j in enumerate(path):
            end = (
                head[bones[path[n + 1]]]
                if n + 1 < len(path)
                else head[bones[j]] + bone_vector[bones[j]]
            )
            seg = -_skew(end - head[bones[j]])  # (delta phi) x seg == -seg x delta phi
            for m in path[: n + 1]:  # bone j's world rotation error sums the joints above it
                row[:, 3 * m : 3 * m + 3] += seg
        out.append(row)
    return out


# The free response is checked for dying out in blocks of this many steps, and computed this
# many steps at a time from the powers of the step's matrix (one product per group of steps:
# more powers would cost more than the steps they batch).
BLOCK_STEPS = 256
GROUP_STEPS = 16


def _powers(step: np.ndarray, count: int) -> np.ndarray:
    """``step^1 .. step^count`` [count, n, n], by doubling (a few batched products)."""
    n = step.shape[0]
    out = np.empty((count, n, n))
    out[0] = step
    done = 1
    while done < count:
        take = min(done, count - done)
        flat = out[:take].reshape(take * n, n) @ out[done - 1]
        out[done : done + take] = flat.reshape(take, n, n)
        done += take
    return out


def _settle_time(
    system: np.ndarray,
    drive: np.ndarray,
    readout: list[np.ndarray],
    top_axis: np.ndarray,
    tolerance: float,
    max_time: float,
    fastest: float,
) -> float:
    """Time after a quick turn of the keyed driver (ECHO_STEP_SECONDS, smoothstep) from which
    every tip stays within ``tolerance`` of its largest deviation, for both bend axes.

    Both bends run together; the free response after the turn is computed a group of steps at
    a time through the powers of the step's matrix exponential, read for all tips and bends at
    once, and stops once it has died out (below 1e-9 of its start for a whole block)."""
    n = system.shape[0] // 2
    dt = min(1.0 / 240.0, 0.25 / max(fastest, 1e-9))
    ramp = max(1, math.ceil(ECHO_STEP_SECONDS / dt))
    dt_ramp = ECHO_STEP_SECONDS / ramp
    free = _expm(system * dt)
    count = math.ceil(max_time / dt)
    helper = np.array([1.0, 0.0, 0.0]) if abs(top_axis[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    bend1 = np.cross(top_axis, helper)
    bend1 /= np.linalg.norm(bend1)
    force = drive @ np.stack([bend1, np.cross(top_axis, bend1)], axis=1)  # [n, 2 bends]
    tips = np.concatenate(readout)  # [3 tips, 2n]

    def rate(y: np.ndarray, t: float) -> np.ndarray:
        x = t / ECHO_STEP_SECONDS  # smoothstep'' = 60 x - 180 x^2 + 120 x^3 (per T^2)
        accel = (60.0 * x - 180.0 * x * x + 120.0 * x**3) / ECHO_STEP_SECONDS**2
        out = system @ y
        out[n:] += force * accel
        return out

    def deviation(states: np.ndarray) -> np.ndarray:
        """Tip deviations [tips, steps, bends] of states [steps, 2n, bends]."""
        steps = states.shape[0]
        seen = tips @ states.transpose(1, 0, 2).reshape(2 * n, steps * 2)
        return np.linalg.norm(seen.reshape(-1, 3, steps, 2), axis=1)

    y = np.zeros((2 * n, 2))
    peak = np.zeros(2)
    for i in range(ramp):
        t = i * dt_ramp
        k1 = rate(y, t)
        k2 = rate(y + 0.5 * dt_ramp * k1, t + 0.5 * dt_ramp)
        k3 = rate(y + 0.5 * dt_ramp * k2, t + 0.5 * dt_ramp)
        k4 = rate(y + dt_ramp * k3, t + dt_ramp)
        y = y + (dt_ramp / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        peak = np.maximum(peak, deviation(y[None]).max(axis=(0, 1)))
    powers = _powers(free, min(GROUP_STEPS, count))
    flat_powers = powers.reshape(-1, 2 * n)
    start = np.linalg.norm(y, axis=0)
    start[start == 0.0] = 1.0
    blocks = [deviation(y[None])]
    alive = np.ones(2, dtype=bool)
    done = 0
    while done < count and alive.any():
        block = min(BLOCK_STEPS, count - done)
        states = np.empty((block, 2 * n, 2))
        for first in range(0, block, GROUP_STEPS):
            group = min(GROUP_STEPS, block - first)
            part = flat_powers[: group * 2 * n] @ y
            states[first : first + group] = part.reshape(group, 2 * n, 2)
            y = states[first + group - 1]
        dev = deviation(states)
        dev[:, :, ~alive] = 0.0
        blocks.append(dev)
        alive &= np.abs(states).max(axis=(0, 1)) >= 1e-9 * start
        done += block
    dev = np.concatenate(blocks, axis=1)  # [tips, 1 + steps, bends]
    peak = np.maximum(peak, dev.max(axis=(0, 1)))
    last = 0.0
    for b in range(2):
        above = np.flatnonzero((dev[:, :, b] > tolerance * peak[b]).any(axis=0))
        if above.size:
            last = max(last, (int(above[-1]) + 1) * dt)
    return min(last, max_time)
