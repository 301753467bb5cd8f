"""Random rotations shared by the rotation-mode tests (numpy only)."""

from __future__ import annotations

import numpy as np

SEED = 20250101


def random_unit_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def same_rotation_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance between unit quaternions modulo sign (0 for the same rotation)."""
    return np.minimum(np.abs(a - b).max(axis=-1), np.abs(a + b).max(axis=-1))


def random_channels(rng: np.random.Generator, mode: str, n: int) -> np.ndarray:
    """Random channel values as an animator may key them: multi-turn, unnormalised."""
    if mode == "QUATERNION":
        q = random_unit_quats(rng, n)
        return q * rng.uniform(0.3, 3.0, size=(n, 1))
    if mode == "AXIS_ANGLE":
        axis = rng.normal(size=(n, 3))
        axis *= rng.uniform(0.5, 2.0, size=(n, 1)) / np.linalg.norm(axis, axis=-1, keepdims=True)
        angle = rng.uniform(-4 * np.pi, 4 * np.pi, size=(n, 1))
        return np.concatenate((angle, axis), axis=-1)
    return rng.uniform(-25.0, 25.0, size=(n, 3))


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product, (w, x, y, z), broadcast over leading dimensions."""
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


def euler_cos_middle(mode: str, eul: np.ndarray) -> np.ndarray:
    """|cos| of the middle Euler angle; small means near gimbal lock (ill-conditioned)."""
    return np.abs(np.cos(eul[..., "XYZ".index(mode[1])]))


# ------------------------------------------------------------------ core (numpy only)
