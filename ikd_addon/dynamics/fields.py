"""Force fields in the core: the scene's Wind, Force, Vortex and Turbulence fields as the air
acceleration they give a point at a position and an absolute time (docs/physics.md, "Force
fields").

Every field is a pure function of position and time: its placement and strength are sampled by
the Blender side (keyed strength works) and interpolated here, and its noise is seeded from the
field, so a frame's window sees the same air however the frame was reached (history-free).
A bone feels the air at its keyed midpoint as a uniform push along its rod, like gravity:
``alpha += wind_factor 3 / (2 l) u x a_air``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

KINDS = ("WIND", "FORCE", "VORTEX", "TURBULENCE")
# The noise of a field: this many seeded sines in time (strength noise) or space and time
# (turbulence), smooth so that the integrator keeps its order.
NOISE_TERMS = 4
_TINY = 1e-9


@dataclass(frozen=True)
class ForceField:
    """One field sampled at ``times`` (seconds, increasing): its world origin [T, 3], Z axis
    [T, 3] and strength [T]; the rest as Blender's field settings name them. ``shape`` PLANE
    measures distance along the axis (Blender's Wind default), POINT from the origin;
    ``falloff`` TUBE measures it from the axis line. The falloff is ``(1 + max(d - min, 0))^-power``
    (``min_distance`` 0 when unused), and 0 beyond ``max_distance`` (None: unbounded). With
    ``flow`` above 0 the field's value is an air velocity (m/s) pulling at that rate (1/s), so
    the acceleration is ``flow`` times it; otherwise it is an acceleration, as particles of
    mass 1 feel it."""

    kind: str
    times: np.ndarray
    origin: np.ndarray
    axis: np.ndarray
    strength: np.ndarray
    shape: str = "POINT"
    falloff: str = "SPHERE"
    power: float = 0.0
    min_distance: float = 0.0
    max_distance: float | None = None
    noise: float = 0.0
    seed: int = 0
    size: float = 1.0
    flow: float = 0.0
    _waves: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Unknown force field kind {self.kind!r}")
        rng = np.random.default_rng([abs(int(self.seed)), KINDS.index(self.kind)])
        self._waves["time"] = (
            rng.uniform(0.3, 2.0, NOISE_TERMS),
            rng.uniform(0, 2 * np.pi, NOISE_TERMS),
        )
        directions = rng.normal(size=(NOISE_TERMS, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        pushes = rng.normal(size=(NOISE_TERMS, 3))
        pushes -= np.sum(pushes * directions, axis=1, keepdims=True) * directions
        self._waves["space"] = (directions, pushes, rng.uniform(0, 2 * np.pi, NOISE_TERMS))

    def at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Origin [3, N], unit axis [3, N] and strength [N] at ``times`` [N] (linear between
        samples, held outside them)."""
        t = np.asarray(times, float)
        origin = np.stack([np.interp(t, self.times, self.origin[:, i]) for i in range(3)])
        axis = np.stack([np.interp(t, self.times, self.axis[:, i]) for i in range(3)])
        axis /= np.maximum(np.linalg.norm(axis, axis=0), _TINY)
        strength = np.interp(t, self.times, self.strength)
        return origin, axis, strength

    def strength_noise(self, times: np.ndarray) -> np.ndarray:
        """1 + noise n(t), n smooth in [-1, 1], seeded from the field."""
        if self.noise == 0.0:
            return np.ones_like(np.asarray(times, float))
        rates, phases = self._waves["time"]
        t = np.asarray(times, float)[..., None]
        wave = np.sin(2.0 * np.pi * rates * t + phases).sum(axis=-1) / NOISE_TERMS
        return 1.0 + self.noise * wave

    def acceleration(self, points: np.ndarray, times: np.ndarray) -> np.ndarray:
        """The air acceleration [3, N, D] at world points [3, N, D] and times [N]."""
        origin, axis, strength = self.at(times)
        rel = points - origin[:, :, None]
        along = np.sum(rel * axis[:, :, None], axis=0)
        radial = rel - along * axis[:, :, None]
        if self.falloff == "TUBE":
            distance = np.linalg.norm(radial, axis=0)
        elif self.shape == "PLANE":
            distance = np.abs(along)
        else:
            distance = np.linalg.norm(rel, axis=0)
        scale = (strength * self.strength_noise(times))[:, None] * self._falloff(distance)
        if self.flow > 0.0:
            scale = scale * self.flow
        if self.kind == "WIND":
            direction = np.broadcast_to(axis[:, :, None], rel.shape)
        elif self.kind == "FORCE":
            direction = rel / np.maximum(np.linalg.norm(rel, axis=0), _TINY)
        elif self.kind == "VORTEX":
            turn = np.cross(axis[:, :, None], radial, axis=0)
            direction = turn / np.maximum(np.linalg.norm(turn, axis=0), _TINY)
        else:
            direction = self._turbulence(points, np.asarray(times, float))
        return direction * scale

    def _falloff(self, distance: np.ndarray) -> np.ndarray:
        factor = np.ones_like(distance)
        if self.power != 0.0:
            factor = (1.0 + np.maximum(distance - self.min_distance, 0.0)) ** -self.power
        if self.max_distance is not None:
            factor = np.where(distance <= self.max_distance, factor, 0.0)
        return factor

    def _turbulence(self, points: np.ndarray, times: np.ndarray) -> np.ndarray:
        directions, pushes, phases = self._waves["space"]
        size = max(self.size, _TINY)
        out = np.zeros_like(points)
        for k in range(NOISE_TERMS):
            arg = np.tensordot(directions[k], points, axes=(0, 0)) / size + phases[k]
            arg = arg + 2.0 * np.pi * (0.5 + 0.25 * k) * times[:, None]
            out += pushes[k][:, None, None] * np.sin(arg)
        return out / np.sqrt(NOISE_TERMS)


def air_acceleration(
    fields: tuple[ForceField, ...], points: np.ndarray, times: np.ndarray
) -> np.ndarray:
    """The sum of the fields' air accelerations [3, N, D] at world points [3, N, D], times [N]."""
    total = np.zeros_like(points)
    for f in fields:
        total += f.acceleration(points, times)
    return total
