"""The keyed motion as the integrator needs it: frames relative to each dynamic bone's driver.

Arrays are component-major (``[4 | 3, samples, bones]``, see rotations.py). For a bone driven by
the world the frame is its keyed armature-space rotation and head; for a bone on a dynamic
driver it is the keyed rotation and head *relative to the driver's keyed frame*, so keyed bones
in between (a clavicle between a dynamic spine and a dynamic arm) move the frame and their own
angular velocity and acceleration reach the bone below. Rates are fourth-order finite
differences (stencils.py) of the samples, taken only from inside each window.
"""

from __future__ import annotations

import numpy as np

from ..numerics import stencils
from ..numerics.rotations import qlog, qmul, qmul_conj, qrot
from .chains import ChainStructure
from .rig import Rig

# Rows of the packed kinematic array of a sample: frame rotation, head offset, the frame's
# angular velocity, the head's velocity and acceleration (all in the driver's frame).
FQ, FT, FW, FV, FA = slice(0, 4), slice(4, 7), slice(7, 10), slice(10, 13), slice(13, 16)
ROWS = 16
# With keyed dynamics settings three more rows follow: w0^2, 2 zeta w0 and the gravity factor.
SK, SC, SG = 16, 17, 18
ROWS_ANIMATED = 19


def bone_levels(rig: Rig) -> list[np.ndarray]:
    """Bones grouped by tree depth (roots first)."""
    depth = np.zeros(rig.bone_count, dtype=int)
    for b, p in enumerate(rig.parents):
        depth[b] = depth[p] + 1 if p >= 0 else 0
    top = int(depth.max()) + 1 if depth.size else 0
    return [np.flatnonzero(depth == k) for k in range(top)]


def head_offsets(
    rig: Rig, bones: np.ndarray, rest_q: np.ndarray, local_t: np.ndarray
) -> np.ndarray:
    """Heads of ``bones`` in their parents' frames: rest offset plus the keyed location turned
    into the parent's frame. Without location keys the offset is the rest offset exactly."""
    base = np.empty_like(local_t)
    base[...] = rig.rest_offset[bones].T[:, None, :]
    if not local_t.any():
        return base
    return base + qrot(rest_q, local_t)


def forward_kinematics(
    rig: Rig, levels: list[np.ndarray], local_q: np.ndarray, local_t: np.ndarray, needed: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Armature-space rotations [4, N, B] and heads [3, N, B] with every bone on its keys;
    only the ``needed`` bones (closed under ancestors) are filled in."""
    count = local_q.shape[1]
    world_q = np.zeros((4, count, rig.bone_count))
    world_p = np.zeros((3, count, rig.bone_count))
    for depth, level in enumerate(levels):
        bones = level[needed[level]]
        if not bones.size:
            continue
        rest_q = np.empty((4, count, bones.size))
        rest_q[...] = rig.rest_rotation[bones].T[:, None, :]
        local = qmul(rest_q, local_q.take(bones, axis=2))
        offset = head_offsets(rig, bones, rest_q, local_t.take(bones, axis=2))
        if depth == 0:
            world_q[:, :, bones] = local
            world_p[:, :, bones] = offset
        else:
            parents = rig.parents[bones]
            parent_q = world_q.take(parents, axis=2)
            world_q[:, :, bones] = qmul(parent_q, local)
            world_p[:, :, bones] = world_p.take(parents, axis=2) + qrot(parent_q, offset)
    return world_q, world_p


def ancestors_mask(rig: Rig, bones: np.ndarray) -> np.ndarray:
    """Mask of ``bones`` and all their ancestors."""
    mask = np.zeros(rig.bone_count, dtype=bool)
    for b in bones:
        b = int(b)
        while b >= 0 and not mask[b]:
            mask[b] = True
            b = int(rig.parents[b])
    return mask


def driver_frames(
    structure: ChainStructure,
    members: np.ndarray,
    world_q: np.ndarray,
    world_p: np.ndarray,
    settings: np.ndarray | None = None,
) -> np.ndarray:
    """Packed kinematic rows [ROWS, N, D] with the frames filled in (rates left empty); with
    keyed ``settings`` [3, N, B] (w0^2, 2 zeta w0, gravity factor) [ROWS_ANIMATED, N, D]."""
    bones = structure.bones[members]
    drivers = structure.driver[members]
    out = np.empty((ROWS if settings is None else ROWS_ANIMATED, world_q.shape[1], members.size))
    if settings is not None:
        out[SK:] = settings.take(bones, axis=2)
    out[FQ] = world_q.take(bones, axis=2)
    out[FT] = world_p.take(bones, axis=2)
    driven = np.flatnonzero(drivers >= 0)
    if driven.size:
        d_bones = structure.bones[drivers[driven]]
        dq = world_q.take(d_bones, axis=2)
        conj = dq.copy()
        conj[1:] *= -1.0
        out[FQ][:, :, driven] = qmul(conj, out[FQ][:, :, driven])
        out[FT][:, :, driven] = qrot(conj, out[FT][:, :, driven] - world_p.take(d_bones, axis=2))
    return out


def _relative_rotvecs(q: np.ndarray, others: list[np.ndarray]) -> list[np.ndarray]:
    """``log(o q^-1)`` for each array of rotations in ``others``."""
    return [qlog(qmul_conj(o, q)) for o in others]


def central_rates(kin: np.ndarray, neighbours: np.ndarray, h: float) -> None:
    """Fill the rate rows of ``kin`` [ROWS, N, D] in place with central stencils; neighbours
    [4, N] are the samples at -2h, -h, +h, +2h (any index where a sample has none: those
    samples take edge stencils instead)."""
    fq, ft = kin[FQ], kin[FT]
    near = [ft.take(nb, axis=1) for nb in neighbours]
    c1 = stencils.D1_CENTRAL
    values = [near[0], near[1], ft, near[2], near[3]]
    kin[FV] = stencils.combine(c1, values, 12.0 * h)
    kin[FA] = stencils.combine(stencils.D2_CENTRAL, values, 12.0 * h * h)
    rel = _relative_rotvecs(fq, [fq.take(nb, axis=1) for nb in neighbours])
    zero = np.zeros_like(rel[0])
    kin[FW] = stencils.combine(c1, [rel[0], rel[1], zero, rel[2], rel[3]], 12.0 * h)


def edge_rates(kin: np.ndarray, flat: np.ndarray, h: float) -> np.ndarray:
    """Packed rows [4 edges, ROWS, S, D] at each window's first two and last two samples,
    with one-sided stencils over the window's own samples ``flat`` [S, m]."""
    m = flat.shape[1]
    positions = stencils.edge_positions(m)
    out = np.empty((len(positions), kin.shape[0], flat.shape[0], kin.shape[2]))
    for e, pos in enumerate(positions):
        here = kin.take(flat[:, pos], axis=1)
        out[e, 0:7] = here[0:7]
        out[e, ROWS:] = here[ROWS:]
        c1, first1 = stencils.edge_stencil(pos, m, 1)
        c2, first2 = stencils.edge_stencil(pos, m, 2)
        ft = [kin[FT].take(flat[:, first2 + j], axis=1) for j in range(len(c2))]
        out[e, FA] = stencils.combine(c2, ft, 12.0 * h * h)
        ft1 = [kin[FT].take(flat[:, first1 + j], axis=1) for j in range(len(c1))]
        out[e, FV] = stencils.combine(c1, ft1, 12.0 * h)
        fq = [kin[FQ].take(flat[:, first1 + j], axis=1) for j in range(len(c1))]
        rel = _relative_rotvecs(here[FQ], fq)
        out[e, FW] = stencils.combine(c1, rel, 12.0 * h)
    return out


def start_velocity(world_q: np.ndarray, flat: np.ndarray, h: float) -> np.ndarray:
    """Keyed angular velocity [3, S, D] of rotations [4, N, D] at each window's first sample."""
    coeffs, _ = stencils.edge_stencil(0, flat.shape[1], 1)
    q0 = world_q.take(flat[:, 0], axis=1)
    rel = _relative_rotvecs(q0, [world_q.take(flat[:, j], axis=1) for j in range(len(coeffs))])
    return stencils.combine(coeffs, rel, 12.0 * h)
