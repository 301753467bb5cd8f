"""Kinodynamics of scalar channels (shape keys): a spring-damper per channel, windowed.

A dynamic shape key's KD value at ``t`` is a one-degree-of-freedom simulation over
``[t - W, t]`` from its keyed value and rate at the window start, pulled toward the keyed value:

    v'' = -w0^2 (v - k) - 2 zeta w0 (v' - k') - gain * a_x

``a_x`` is the acceleration of an inertia bone's head along that bone's local X axis (a head
that sways sideways as the neck turns shakes the cheeks). The model is linear in the keys, so
the SHAPE solver (shape_solver.py) meets its targets in one linear solve. Windows, substep
rates, RK4 and the fourth-order finite differences follow the bone engine (simulation.py,
docs/physics.md); all windows and channels of a call run as one numpy batch, elementwise, so the
result is history-free bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..dynamics.echo import MAX_AUTO_WINDOW
from ..dynamics.simulation import (
    MIN_RATE_HZ,
    RATE_PER_MODE_HZ,
    STABILITY_LIMIT,
    KDSettings,
    window_steps,
)
from ..dynamics.simulation import window_times as _window_times
from ..errors import RigError
from ..numerics import stencils


@dataclass(frozen=True)
class ScalarChannels:
    """Dynamic scalar channels: names and per channel frequency (Hz), damping ratio and
    inertia gain (value per m/s^2). ``keyed_range [C, 3]`` (lowest and highest frequency,
    lowest damping) when the settings are keyed."""

    names: tuple[str, ...]
    frequency: np.ndarray
    damping_ratio: np.ndarray
    inertia_gain: np.ndarray
    keyed_range: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.names)
        for name in ("frequency", "damping_ratio", "inertia_gain"):
            value = np.broadcast_to(np.asarray(getattr(self, name), float), n).copy()
            object.__setattr__(self, name, value)
        arrays = (self.frequency, self.damping_ratio, self.inertia_gain)
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise RigError("The shape key dynamics settings have NaN or infinite values")
        for k, name in enumerate(self.names):
            if self.frequency[k] <= 0.0:
                raise RigError(f"Shape key '{name}' needs a frequency above 0 Hz")
            if self.damping_ratio[k] < 0.0:
                raise RigError(f"Shape key '{name}' has a negative damping ratio")

    @property
    def count(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise RigError(f"Shape key '{name}' is not a dynamic shape key") from None


@dataclass
class ScalarSamples:
    """Keyed values ``value [.., T, C]``; optional inertia bone heads ``inertia_head [T, C, 3]``
    (world) and rotations ``inertia_rotation [T, C, 4]``; optional keyed settings
    ``dynamics [T, C, 2]`` (frequency Hz, damping ratio)."""

    value: np.ndarray
    inertia_head: np.ndarray | None = None
    inertia_rotation: np.ndarray | None = None
    dynamics: np.ndarray | None = None


class ScalarTrajectory(Protocol):
    channel_count: int

    def sample(self, times: np.ndarray) -> ScalarSamples: ...


@dataclass(frozen=True)
class _Group:
    channels: np.ndarray
    steps: int
    dt: float


def settle_time(frequency: float, damping: float, tolerance: float) -> float:
    """When a damped oscillator's free response stays within ``tolerance`` of its start."""
    zeta = max(damping, 1e-3)
    w0 = 2.0 * math.pi * frequency
    if zeta >= 1.0:
        rate = w0 * (zeta - math.sqrt(zeta * zeta - 1.0))  # the slow real mode
        return min(math.log(2.0 / tolerance) / max(rate, 1e-9), MAX_AUTO_WINDOW)
    envelope = 1.0 / math.sqrt(1.0 - zeta * zeta)
    return min(math.log(envelope / tolerance) / (zeta * w0), MAX_AUTO_WINDOW)


class ScalarSimulator:
    """KD values of scalar channels at any set of times."""

    def __init__(self, channels: ScalarChannels, settings: KDSettings) -> None:
        self.channels = channels
        self.settings = settings
        self.simulations_run = 0
        low = channels.frequency if channels.keyed_range is None else channels.keyed_range[:, 0]
        high = channels.frequency if channels.keyed_range is None else channels.keyed_range[:, 1]
        loose = (
            channels.damping_ratio if channels.keyed_range is None else channels.keyed_range[:, 2]
        )
        by_step: dict[tuple[int, float], list[int]] = {}
        self.windows = np.zeros(channels.count)
        for c in range(channels.count):
            window = settings.window
            if settings.auto_window:
                window = settle_time(float(low[c]), float(loose[c]), settings.echo_tolerance)
                if settings.frame_rate > 0.0:
                    window = max(1, math.ceil(window * settings.frame_rate - 1e-9)) / (
                        settings.frame_rate
                    )
            w0 = 2.0 * math.pi * float(high[c])
            rate = settings.substep_hz or max(MIN_RATE_HZ, RATE_PER_MODE_HZ * float(high[c]))
            steps, dt = window_steps(window, rate, settings.frame_rate)
            if steps and w0 * dt > STABILITY_LIMIT:
                raise RigError(
                    f"Shape key '{channels.names[c]}' is too stiff for {1.0 / dt:.0f} substeps"
                    f" per second: it needs at least {w0 / STABILITY_LIMIT:.0f} (raise the "
                    "substep rate, or set it to 0 for automatic)"
                )
            self.windows[c] = steps * dt
            if steps:
                by_step.setdefault((steps, dt), []).append(c)
        self.groups = tuple(
            _Group(np.array(chs), steps, dt) for (steps, dt), chs in sorted(by_step.items())
        )

    @property
    def window(self) -> float:
        return float(self.windows.max(initial=0.0))

    def evaluate(self, trajectory: ScalarTrajectory, times: np.ndarray) -> np.ndarray:
        """KD values [Q, C] at ``times`` (seconds)."""
        times = np.atleast_1d(np.asarray(times, float))

        def sampler(t: np.ndarray) -> ScalarSamples:
            s = trajectory.sample(t)
            return ScalarSamples(
                np.asarray(s.value)[None], s.inertia_head, s.inertia_rotation, s.dynamics
            )

        return self.evaluate_variants(sampler, np.zeros(len(times), int), times)

    def evaluate_variants(self, sampler, variant: np.ndarray, times: np.ndarray) -> np.ndarray:
        """KD values [Q, C] for query ``s`` at ``times[s]`` on variant ``variant[s]`` (the
        sampler gives ``value [P, J, C]``; inertia and settings are shared by variants)."""
        times = np.asarray(times, float)
        variant = np.asarray(variant, int)
        if not np.all(np.isfinite(times)):
            raise RigError("Query times must be finite")
        self.simulations_run += len(times)
        grids = [_window_times(times, g.steps, g.dt) for g in self.groups]
        every = np.concatenate([times[:, None], *grids], axis=1)
        unique, inverse = np.unique(every, return_inverse=True)
        inverse = inverse.reshape(every.shape)
        samples = sampler(unique)
        value = np.asarray(samples.value, float)
        if not np.all(np.isfinite(value)):
            raise RigError("The keyed shape key values have NaN or infinite values")
        variants, j_count = value.shape[0], value.shape[1]
        flat_all = variant[:, None] * j_count + inverse
        keyed = value.reshape(variants * j_count, -1).T  # [C, N]
        push = _inertia_push(samples, self.channels, variants)  # [C, N] or None
        settings = _keyed_settings(samples, self.channels, variants)
        out = keyed[:, flat_all[:, 0]].T.copy()
        column = 1
        for group, grid in zip(self.groups, grids, strict=True):
            flat = flat_all[:, column : column + grid.shape[1]]
            column += grid.shape[1]
            out[:, group.channels] = _simulate(self.channels, group, keyed, push, settings, flat).T
        return out


def _inertia_push(
    samples: ScalarSamples, channels: ScalarChannels, variants: int
) -> np.ndarray | None:
    """Per channel and sample: the inertia bone's head position [C, N, 3] and its local X axis
    [C, N, 3], packed [2, C, N, 3] (the acceleration is taken inside each window)."""
    if samples.inertia_head is None or not np.any(channels.inertia_gain):
        return None
    head = np.asarray(samples.inertia_head, float)
    rot = np.asarray(samples.inertia_rotation, float)
    if not (np.all(np.isfinite(head)) and np.all(np.isfinite(rot))):
        raise RigError("The inertia bone's motion has NaN or infinite values")
    j_count = head.shape[0]
    rot = rot / np.linalg.norm(rot, axis=-1, keepdims=True)
    w, x, y, z = (rot[..., i] for i in range(4))
    x_axis = np.stack(
        (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)), -1
    )  # the bone's local X in the world [T, C, 3]
    packed = np.empty((2, channels.count, variants * j_count, 3))
    packed[0] = np.tile(np.moveaxis(head, 1, 0), (1, variants, 1))
    packed[1] = np.tile(np.moveaxis(x_axis, 1, 0), (1, variants, 1))
    return packed


def _keyed_settings(
    samples: ScalarSamples, channels: ScalarChannels, variants: int
) -> np.ndarray | None:
    """Keyed w0^2 and 2 zeta w0 per channel and sample [2, C, N], or None."""
    if samples.dynamics is None:
        return None
    values = np.asarray(samples.dynamics, float)
    if not np.all(np.isfinite(values)):
        raise RigError("The keyed shape key settings have NaN or infinite values")
    if np.any(values[..., 0] <= 0.0) or np.any(values[..., 1] < 0.0):
        raise RigError(
            "A keyed shape key frequency must stay above 0 Hz and its damping at 0 or above"
        )
    values = np.tile(values, (variants, 1, 1))  # [N, C, 2]
    w0 = 2.0 * np.pi * values[..., 0].T
    return np.stack((w0 * w0, 2.0 * values[..., 1].T * w0))


def _window_rates(f: np.ndarray, flat: np.ndarray, h: float, order: int) -> np.ndarray:
    """Rates [C, S, m] of samples ``f [C, N]`` at every position of every window."""
    m = flat.shape[1]
    out = np.empty((f.shape[0], *flat.shape))
    scale = 12.0 * h**order
    central = stencils.D1_CENTRAL if order == 1 else stencils.D2_CENTRAL
    edges = stencils.edge_positions(m)
    for k in range(m):
        if k in edges:
            coeffs, first = stencils.edge_stencil(k, m, order)
            values = [f[:, flat[:, first + j]] for j in range(len(coeffs))]
        else:
            coeffs = central
            values = [f[:, flat[:, k - 2 + j]] for j in range(5)]
        out[:, :, k] = stencils.combine(coeffs, values, scale)
    return out


def _simulate(
    channels: ScalarChannels,
    group: _Group,
    keyed: np.ndarray,
    push: np.ndarray | None,
    settings: np.ndarray | None,
    flat: np.ndarray,
) -> np.ndarray:
    """RK4 over the group's windows; KD values [Cg, S] at their ends."""
    ch = group.channels
    h = group.dt
    half = 0.5 * h
    key = keyed[ch][:, flat]  # [Cg, S, m]
    key_rate = _window_rates(keyed[ch], flat, half, 1)
    w0 = 2.0 * np.pi * channels.frequency[ch]
    if settings is None:
        k = np.broadcast_to((w0 * w0)[:, None, None], key.shape)
        c = np.broadcast_to((2.0 * channels.damping_ratio[ch] * w0)[:, None, None], key.shape)
    else:
        k, c = settings[0][ch][:, flat], settings[1][ch][:, flat]
    force = np.zeros(key.shape)
    if push is not None:
        gain = channels.inertia_gain[ch][:, None, None]
        for axis in range(3):
            acc = _window_rates(push[0, ch, :, axis], flat, half, 2)
            force += acc * push[1, ch][:, flat, axis]
        force *= -gain
    v = key[:, :, 0].copy()
    dv = key_rate[:, :, 0].copy()

    def accel(j: int, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        return (
            force[:, :, j] - k[:, :, j] * (x - key[:, :, j]) - c[:, :, j] * (dx - key_rate[:, :, j])
        )

    for step in range(group.steps):
        j = 2 * step
        a1 = accel(j, v, dv)
        v2, dv2 = v + half * dv, dv + half * a1
        a2 = accel(j + 1, v2, dv2)
        v3, dv3 = v + half * dv2, dv + half * a2
        a3 = accel(j + 1, v3, dv3)
        v4, dv4 = v + h * dv3, dv + h * a3
        a4 = accel(j + 2, v4, dv4)
        v = v + (h / 6.0) * (dv + 2.0 * dv2 + 2.0 * dv3 + dv4)
        dv = dv + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return v
