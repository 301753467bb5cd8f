"""Conversions between Blender pose-bone rotation channels and unit quaternions.

The solver works on quaternions, but the animator's keys live in one of Blender's eight
rotation modes.  These functions translate both ways, vectorised over leading dimensions,
and reproduce Blender's own conventions (``BKE_pchan_rot_to_mat3`` and ``mathutils``) so a
pose evaluated here matches the pose Blender evaluates from the same keys.

Quaternions are ``[..., 4]`` arrays in Blender's ``(w, x, y, z)`` order.  This module is
pure numpy on purpose (it must run and be tested without Blender): never import ``bpy`` or
``mathutils`` here.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .rotations import qmul, to_aos

FloatArray = NDArray[np.float64]

ROTATION_MODES: tuple[str, ...] = (
    "QUATERNION",
    "XYZ",
    "XZY",
    "YXZ",
    "YZX",
    "ZXY",
    "ZYX",
    "AXIS_ANGLE",
)
EULER_MODES: tuple[str, ...] = ROTATION_MODES[1:7]

_DATA_PATHS: dict[str, str] = {
    "QUATERNION": "rotation_quaternion",
    "AXIS_ANGLE": "rotation_axis_angle",
    **dict.fromkeys(EULER_MODES, "rotation_euler"),
}

_TWO_PI = 2.0 * np.pi

# Below this |cos(middle angle)| the Euler decomposition is treated as gimbal locked.
# Blender uses 16 * FLT_EPSILON in float32; in float64 we can go much lower while staying
# accurate, and inside the locked region we keep the reference's last angle (see below).
_GIMBAL_EPS = 1e-12
# Axis-angle: if the rotation's vector part is this close to the reference axis line we
# keep the reference axis (identity, or rotation about the very same axis).
_AXIS_EPS = 1e-12


def _check_mode(mode: str) -> None:
    if mode not in _DATA_PATHS:
        raise ValueError(f"unknown rotation mode {mode!r}; expected one of {ROTATION_MODES}")


def channel_count(mode: str) -> int:
    """Number of F-Curve channels (array_index values) the mode's data path has."""
    _check_mode(mode)
    return 3 if mode in EULER_MODES else 4


def data_path(mode: str) -> str:
    """Pose-bone property that stores the channels of ``mode`` (for F-Curve data paths)."""
    _check_mode(mode)
    return _DATA_PATHS[mode]


def is_euler(mode: str) -> bool:
    """True for the six Euler orders (which share ``rotation_euler``)."""
    _check_mode(mode)
    return mode in EULER_MODES


# --------------------------------------------------------------------------- helpers


def _as_float(values: ArrayLike, n: int, name: str) -> FloatArray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != n:
        raise ValueError(f"{name} must have shape [..., {n}], got {arr.shape}")
    return arr


def _broadcast_last(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Broadcast the leading dimensions of two [..., n] / [..., m] arrays together."""
    lead = np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
    return (
        np.broadcast_to(a, (*lead, a.shape[-1])),
        np.broadcast_to(b, (*lead, b.shape[-1])),
    )


def _normalize_quat_blender(q: FloatArray) -> FloatArray:
    """Normalise like Blender's ``normalize_qt``: a zero quaternion becomes (0, 1, 0, 0).

    That is what ``BKE_pchan_rot_to_mat3`` does with a stored all-zero quaternion, so the
    bone shows a 180 degree turn about X, not the identity.
    """
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    zero = norm == 0.0
    out = q / np.where(zero, 1.0, norm)
    return np.where(zero, np.array([0.0, 1.0, 0.0, 0.0]), out)


def _qmul(a: FloatArray, b: FloatArray) -> FloatArray:
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def _axis_quat(axis: int, angle: FloatArray) -> FloatArray:
    q = np.zeros((*angle.shape, 4))
    q[..., 0] = np.cos(0.5 * angle)
    q[..., axis + 1] = np.sin(0.5 * angle)
    return q


def _quat_to_mat3(q: FloatArray) -> FloatArray:
    """Row-major rotation matrix R (v' = R v) of unit quaternions."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return np.stack(
        (
            np.stack((1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)), axis=-1),
            np.stack((2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)), axis=-1),
            np.stack((2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)), axis=-1),
        ),
        axis=-2,
    )


def _euler_axes(mode: str) -> tuple[int, int, int, bool]:
    """(first, second, third) axis indices of an Euler order, and its parity.

    Blender's order string lists the axes in the order they are applied, so 'XZY' means
    R = Ry @ Rz @ Rx.  Odd permutations of XYZ have parity (``RotOrderInfo.parity``).
    """
    i, j, k = ("XYZ".index(c) for c in mode)
    return i, j, k, (j - i) % 3 != 1


def _compatible_euler(eul: FloatArray, ref: FloatArray) -> FloatArray:
    """Blender's ``compatible_eul``: shift each angle by whole turns to be near ``ref``."""
    eul = eul.copy()
    d = eul - ref
    up = d > np.pi
    down = d < -np.pi
    eul = np.where(up, eul - np.floor(d / _TWO_PI + 0.5) * _TWO_PI, eul)
    eul = np.where(down, eul + np.floor(-d / _TWO_PI + 0.5) * _TWO_PI, eul)
    d = eul - ref
    # Second pass of the C code: a lone axis still more than half a turn away while the
    # other two are within a quarter turn gets one more full turn.
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        fix = (
            (np.abs(d[..., i]) > np.pi)
            & (np.abs(d[..., j]) < 0.5 * np.pi)
            & (np.abs(d[..., k]) < 0.5 * np.pi)
        )
        eul[..., i] = np.where(fix, eul[..., i] - np.sign(d[..., i]) * _TWO_PI, eul[..., i])
    return eul


def _nearest_turn(angle: FloatArray, ref: FloatArray) -> FloatArray:
    """Add the whole number of turns to ``angle`` that brings it closest to ``ref``."""
    return angle + np.round((ref - angle) / _TWO_PI) * _TWO_PI


# --------------------------------------------------------------------------- channels -> quat


def _euler_to_quat(mode: str, eul: FloatArray) -> FloatArray:
    """``Rk Rj Ri`` as quaternions; component-major products (contiguous, for long arrays)."""
    i, j, k, _ = _euler_axes(mode)
    parts = []
    for axis in (i, j, k):
        half = 0.5 * eul[..., axis]
        q = np.zeros((4, *half.shape))
        q[0] = np.cos(half)
        q[axis + 1] = np.sin(half)
        parts.append(q)
    return to_aos(qmul(parts[2], qmul(parts[1], parts[0])))


def _axis_angle_to_quat(values: FloatArray) -> FloatArray:
    angle = values[..., 0]
    axis = values[..., 1:4]
    norm = np.linalg.norm(axis, axis=-1)
    zero = norm == 0.0
    unit = axis / np.where(zero, 1.0, norm)[..., None]
    q = np.concatenate(
        (np.cos(0.5 * angle)[..., None], np.sin(0.5 * angle)[..., None] * unit), axis=-1
    )
    return np.where(zero[..., None], np.array([1.0, 0.0, 0.0, 0.0]), q)


def channels_to_quaternion(mode: str, values: ArrayLike) -> FloatArray:
    """Unit quaternion [..., 4] of the rotation Blender builds from the channel values.

    QUATERNION is normalised as the pose evaluation does (all-zero -> (0, 1, 0, 0), as
    Blender); Euler orders match ``Euler(v, order).to_quaternion()``; AXIS_ANGLE values are
    ``(angle, x, y, z)`` as ``rotation_axis_angle``, the axis normalised, a zero axis giving
    the identity.
    """
    n = channel_count(mode)
    vals = _as_float(values, n, "values")
    if mode == "QUATERNION":
        return _normalize_quat_blender(vals)
    if mode == "AXIS_ANGLE":
        return _axis_angle_to_quat(vals)
    return _euler_to_quat(mode, vals)


# --------------------------------------------------------------------------- quat -> channels


def _quat_to_euler(mode: str, q: FloatArray, ref: FloatArray) -> FloatArray:
    """``Quaternion.to_euler(order, ref)``: both decompositions, whole-turn matched, nearest.

    Mirrors ``mat3_normalized_to_compatible_eulO``.  In gimbal lock (where only the sum or
    difference of the first and last angles is defined) Blender zeroes the last angle; we
    keep the reference's last angle instead and solve the first, so a curve passing through
    gimbal lock does not jump.
    """
    i, j, k, parity = _euler_axes(mode)
    r = _quat_to_mat3(q)
    # The C code indexes column-major mat[col][row]; mat[a][b] == r[..., b, a].
    m_ii, m_ij, m_ik = r[..., i, i], r[..., j, i], r[..., k, i]
    m_jk, m_kk = r[..., k, j], r[..., k, k]
    cy = np.hypot(m_ii, m_ij)
    sign = -1.0 if parity else 1.0

    eul1 = np.empty(q.shape[:-1] + (3,))
    eul2 = np.empty_like(eul1)
    eul1[..., i] = np.arctan2(m_jk, m_kk)
    eul1[..., j] = np.arctan2(-m_ik, cy)
    eul1[..., k] = np.arctan2(m_ij, m_ii)
    eul2[..., i] = np.arctan2(-m_jk, -m_kk)
    eul2[..., j] = np.arctan2(-m_ik, -cy)
    eul2[..., k] = np.arctan2(-m_ij, -m_ii)
    eul1 *= sign
    eul2 *= sign

    locked = cy <= _GIMBAL_EPS
    if np.any(locked):
        # Fix the middle angle from the matrix and the last one from the reference, then
        # read the first angle off the remaining rotation, which is about axis i only.
        lk = np.empty_like(eul1)
        lk[..., j] = sign * np.arctan2(-m_ik, cy)
        lk[..., k] = ref[..., k]
        rest = _qmul(
            _qmul(_axis_quat(j, -lk[..., j]), _axis_quat(k, -lk[..., k])),
            q,
        )
        lk[..., i] = 2.0 * np.arctan2(rest[..., i + 1], rest[..., 0])
        eul1 = np.where(locked[..., None], lk, eul1)
        eul2 = np.where(locked[..., None], lk, eul2)

    eul1 = _compatible_euler(eul1, ref)
    eul2 = _compatible_euler(eul2, ref)
    d1 = np.sum(np.abs(eul1 - ref), axis=-1)
    d2 = np.sum(np.abs(eul2 - ref), axis=-1)
    return np.where((d1 > d2)[..., None], eul2, eul1)


def _quat_to_axis_angle(q: FloatArray, ref: FloatArray) -> FloatArray:
    """Axis-angle of ``q`` closest to ``ref``: axis on the reference's side, angle unwrapped.

    The axis keeps the reference axis length (Blender does not normalise stored axes).
    """
    ref_angle = ref[..., 0]
    ref_axis = ref[..., 1:4]
    ref_len = np.linalg.norm(ref_axis, axis=-1)
    has_ref = ref_len > 0.0
    ref_dir = ref_axis / np.where(has_ref, ref_len, 1.0)[..., None]

    v = q[..., 1:4]
    v_len = np.linalg.norm(v, axis=-1)
    along = np.sum(v * ref_dir, axis=-1)
    perp = np.linalg.norm(v - along[..., None] * ref_dir, axis=-1)
    keep_ref = has_ref & (perp <= _AXIS_EPS)

    own_dir = v / np.where(v_len > 0.0, v_len, 1.0)[..., None]
    # Without a reference axis a near-identity rotation has no axis at all: use Y, the
    # axis Blender gives new bones.
    own_dir = np.where((v_len > 0.0)[..., None], own_dir, np.array([0.0, 1.0, 0.0]))
    flip = along < 0.0
    own_dir = np.where(flip[..., None], -own_dir, own_dir)
    axis = np.where(keep_ref[..., None], ref_dir, own_dir)

    angle = 2.0 * np.arctan2(np.sum(v * axis, axis=-1), q[..., 0])
    angle = _nearest_turn(angle, ref_angle)
    scale = np.where(has_ref, ref_len, 1.0)
    return np.concatenate((angle[..., None], axis * scale[..., None]), axis=-1)


def _quat_to_quat_channels(q: FloatArray, ref: FloatArray) -> FloatArray:
    """Same hemisphere and same norm as the reference key (keys may be unnormalised)."""
    ref_len = np.linalg.norm(ref, axis=-1)
    ref_unit = _normalize_quat_blender(ref)
    q = np.where((np.sum(q * ref_unit, axis=-1) < 0.0)[..., None], -q, q)
    return q * np.where(ref_len > 0.0, ref_len, 1.0)[..., None]


def quaternion_to_channels(mode: str, quats: ArrayLike, reference: ArrayLike) -> FloatArray:
    """Channel values [..., n] for the rotations ``quats`` that are closest to ``reference``.

    ``reference`` holds the animator's channel values at the same frames; choosing the
    representation nearest to them (hemisphere, Euler branch and whole turns, axis side)
    means writing the result back as keys never makes a curve jump.  Euler modes give the
    same result as ``Quaternion.to_euler(order, reference)``.
    """
    n = channel_count(mode)
    q = _normalize_quat_blender(_as_float(quats, 4, "quats"))
    ref = _as_float(reference, n, "reference")
    q, ref = _broadcast_last(q, ref)
    if mode == "QUATERNION":
        return _quat_to_quat_channels(q, ref)
    if mode == "AXIS_ANGLE":
        return _quat_to_axis_angle(q, ref)
    return _quat_to_euler(mode, q, ref)


def quaternions_to_bone_channels(
    modes: list[str], quats: ArrayLike, references: list[ArrayLike]
) -> list[FloatArray]:
    """Channel values of several bones, each in its own rotation mode.

    ``quats`` is ``[..., n, 4]`` (bone axis second to last), ``modes`` and ``references`` one per
    bone (``references[k]`` ``[..., channel_count(modes[k])]``, e.g. the keyed channels, so the
    result stays continuous with them). Bones of one mode are converted in one call: the
    conversion is per element, so the result is what converting each bone on its own gives.
    """
    quats = np.asarray(quats, dtype=np.float64)
    if quats.shape[-2] != len(modes) or len(references) != len(modes):
        raise ValueError(
            f"{len(modes)} modes for {quats.shape[-2]} bones and {len(references)} references"
        )
    out: list[FloatArray] = [np.empty(0)] * len(modes)
    by_mode: dict[str, list[int]] = {}
    for k, mode in enumerate(modes):
        by_mode.setdefault(mode, []).append(k)
    for mode, ks in by_mode.items():
        converted = quaternion_to_channels(
            mode,
            quats[..., ks, :],
            np.stack([np.asarray(references[k], float) for k in ks], axis=-2),
        )
        for col, k in enumerate(ks):
            out[k] = np.ascontiguousarray(converted[..., col, :])
    return out


def continuous_channels(mode: str, quats: ArrayLike, reference: ArrayLike) -> FloatArray:
    """Channel values ``[F, ..., n]`` of the rotations ``quats`` ``[F, ..., 4]`` (frames first)
    that make a continuous curve: the first frame nearest ``reference[0]``, each next one the
    equivalent nearest the frame before (an Euler filter; quaternions keep a continuous sign).

    Keys written from these interpolate through the short way between frames, where values
    nearest a fixed reference can jump a whole branch (a turn, or the other Euler triple).
    """
    n = channel_count(mode)
    q = _normalize_quat_blender(_as_float(quats, 4, "quats"))
    ref = _as_float(reference, n, "reference")
    q, ref = _broadcast_last(q, ref)
    if q.shape[0] == 0:
        return np.empty(ref.shape)
    if mode == "QUATERNION":
        out = _quat_to_quat_channels(q, ref)
        flip = np.sum(out[1:] * out[:-1], axis=-1) < 0.0
        sign = np.cumprod(np.where(flip, -1.0, 1.0), axis=0)
        out[1:] *= sign[..., None]
        return out
    out = np.empty(ref.shape)
    previous = ref[0]
    for f in range(q.shape[0]):
        previous = quaternion_to_channels(mode, q[f], previous)
        out[f] = previous
    return out


def continuous_bone_channels(
    modes: list[str], quats: ArrayLike, references: list[ArrayLike]
) -> list[FloatArray]:
    """:func:`quaternions_to_bone_channels` for keys a frame apart: each bone's curve made
    continuous over the frames (``quats`` ``[F, bones, 4]``, ``references[k]`` ``[F, n]``)."""
    quats = np.asarray(quats, dtype=np.float64)
    if quats.ndim != 3 or quats.shape[1] != len(modes) or len(references) != len(modes):
        raise ValueError(
            f"{len(modes)} modes for quaternions {quats.shape} and {len(references)} references"
        )
    out: list[FloatArray] = [np.empty(0)] * len(modes)
    by_mode: dict[str, list[int]] = {}
    for k, mode in enumerate(modes):
        by_mode.setdefault(mode, []).append(k)
    for mode, ks in by_mode.items():
        converted = continuous_channels(
            mode,
            quats[:, ks, :],
            np.stack([np.asarray(references[k], float) for k in ks], axis=-2),
        )
        for col, k in enumerate(ks):
            out[k] = np.ascontiguousarray(converted[:, col, :])
    return out
