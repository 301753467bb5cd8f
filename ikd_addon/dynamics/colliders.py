"""Colliders as the window simulation sees them: shapes, their motion, and the distance from a
bone's capsule to each of them.

A collider is sampled once per frame as Blender plays it and interpolated between frames
(Catmull-Rom, so its position and velocity are continuous at any substep). Every collider keeps
twelve numbers a frame, in world space:

* ``SPHERE`` (an ellipsoid): its centre and the 3x3 matrix that maps world offsets into the
  unit sphere (a sphere of radius r is the identity over r);
* ``CAPSULE``: the two ends of its axis (a bone's head and tail), with head and tail radii;
* ``PLANE``: a point on it and its normal (the free side is where the normal points).

``inside`` turns a sphere or capsule into a container (the bones are kept within) and a plane
around. Arrays are component-major (``[3, ...]``) and only elementwise operations touch the
windows, so the history-free contract holds (docs/physics.md, "Contacts").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SPHERE, CAPSULE, PLANE = "SPHERE", "CAPSULE", "PLANE"
# Deeper than one thickness inside, the barrier's push levels off (C1) towards
# 7 + 9 DEEP_SCALE times its push at the surface.
DEEP_SCALE = 0.5
SHAPES = (SPHERE, CAPSULE, PLANE)
FEATURES = 12
# Distances below this (metres) count as zero where a direction is taken from them.
_TINY = 1e-12


@dataclass(frozen=True)
class Colliders:
    """Colliders sampled on whole frames ``first_frame, first_frame + 1, ...`` (``values``
    ``[F, C, 12]``); outside the sampled frames a collider holds its first or last sample."""

    names: tuple[str, ...]
    shape: tuple[str, ...]
    inside: np.ndarray  # [C] bool
    thickness: np.ndarray  # [C] metres: the barrier acts this far out
    friction: np.ndarray  # [C] Coulomb coefficient
    radius_head: np.ndarray  # [C] capsules: world radius at the axis start (0 otherwise)
    radius_tail: np.ndarray  # [C]
    first_frame: float
    fps: float
    values: np.ndarray  # [F, C, 12]

    def __post_init__(self) -> None:
        if len(self.shape) != len(self.names) or any(s not in SHAPES for s in self.shape):
            raise ValueError("Every collider needs a shape of " + ", ".join(SHAPES))
        if not np.all(np.isfinite(self.values)):
            raise ValueError("A collider's motion has NaN or infinite values")
        if np.any(np.asarray(self.thickness) <= 0.0):
            raise ValueError("A collider's thickness must be above 0")

    @property
    def count(self) -> int:
        return len(self.names)

    def of_shape(self, shape: str) -> np.ndarray:
        return np.array([k for k, s in enumerate(self.shape) if s == shape], dtype=int)

    def at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The features ``[12, C, N]`` at ``times`` (seconds) and the velocities of the first
        six ``[6, C, N]`` (a centre, an axis end or a plane point; metres per second)."""
        frames = np.asarray(times, float) * self.fps - self.first_frame
        value, rate = catmull_rom(self.values, frames)
        return value.swapaxes(0, 1), rate[:, :6].swapaxes(0, 1) * self.fps

    @property
    def reach(self) -> np.ndarray:
        """How far [C] (metres) each collider reaches from its centre over the shot: an
        ellipsoid's longest semi-axis, a capsule's half axis plus its larger radius (a plane
        reaches everywhere), so that pairs farther apart than this and the thickness are
        skipped."""
        out = np.full(self.count, np.inf)
        for k, shape in enumerate(self.shape):
            v = self.values[:, k]
            if shape == SPHERE:
                smallest = np.linalg.svd(v[:, 3:12].reshape(-1, 3, 3), compute_uv=False)[:, -1]
                out[k] = float(np.max(1.0 / np.maximum(smallest, _TINY)))
            elif shape == CAPSULE:
                half = 0.5 * np.linalg.norm(v[:, 3:6] - v[:, 0:3], axis=-1)
                out[k] = float(np.max(half)) + max(self.radius_head[k], self.radius_tail[k])
        return out

    def fastest_speed(self) -> float:
        """The fastest a collider's defining points move between frames (metres per second)."""
        if len(self.values) < 2 or not self.count:
            return 0.0
        step = np.diff(self.values, axis=0)
        speed = np.linalg.norm(step[..., 0:3], axis=-1)
        ends = np.linalg.norm(step[..., 3:6], axis=-1)
        capsule = np.array([s == CAPSULE for s in self.shape])
        speed = np.where(capsule[None, :], np.maximum(speed, ends), speed)
        return float(np.max(speed)) * self.fps


def catmull_rom(values: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Uniform Catmull-Rom through ``values [F, ...]`` at fractional sample positions
    ``frames [N]`` (held at the first and last sample outside them): the value and its
    derivative per sample step, both ``[..., N]``."""
    count = len(values)
    x = np.clip(np.asarray(frames, float), 0.0, count - 1.0)
    if count == 1:
        value = np.moveaxis(np.repeat(values[:1], len(x), axis=0), 0, -1)
        return value, np.zeros_like(value)
    i = np.minimum(np.floor(x).astype(int), count - 2)
    u = (x - i).reshape((-1,) + (1,) * (values.ndim - 1))
    p0 = values[np.maximum(i - 1, 0)]
    p1 = values[i]
    p2 = values[i + 1]
    p3 = values[np.minimum(i + 2, count - 1)]
    # The end tangents are one-sided (the curve neither overshoots nor moves past the ends).
    m1 = np.where((i == 0).reshape(u.shape), p2 - p1, 0.5 * (p2 - p0))
    m2 = np.where((i + 2 > count - 1).reshape(u.shape), p2 - p1, 0.5 * (p3 - p1))
    u2, u3 = u * u, u * u * u
    value = (
        (2 * u3 - 3 * u2 + 1) * p1
        + (u3 - 2 * u2 + u) * m1
        + (-2 * u3 + 3 * u2) * p2
        + (u3 - u2) * m2
    )
    rate = (6 * u2 - 6 * u) * p1 + (3 * u2 - 4 * u + 1) * m1 + (-6 * u2 + 6 * u) * p2
    rate = rate + (3 * u2 - 2 * u) * m2
    held = (np.asarray(frames) < 0.0) | (np.asarray(frames) > count - 1.0)
    rate = np.where(held.reshape(u.shape), 0.0, rate)
    return np.moveaxis(value, 0, -1), np.moveaxis(rate, 0, -1)


_NEXT, _LAST = np.array([1, 2, 0]), np.array([2, 0, 1])


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products of component-major vectors (summed in component order)."""
    return np.add.reduce(a * b, axis=0)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a.take(_NEXT, axis=0) * b.take(_LAST, axis=0) - a.take(_LAST, axis=0) * b.take(
        _NEXT, axis=0
    )


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    length = np.sqrt(dot(v, v))
    return v / np.maximum(length, _TINY), length


@dataclass
class Contact:
    """Where a bone's segment meets a collider: the signed gap from its capsule's surface
    (metres, negative inside), the direction that frees it, the point's place along the
    segment (0 head, 1 tail) and the collider's velocity there."""

    gap: np.ndarray
    normal: np.ndarray
    along: np.ndarray
    velocity: np.ndarray
    collider: np.ndarray | None = None  # which colliders (positions in the set), axis 1


def _matvec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-major 3x3 matrices ``[9, ...]`` times vectors ``[3, ...]``."""
    return np.add.reduce(m.reshape(3, 3, *m.shape[1:]) * v[None], axis=1)


def _matvec_t(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.add.reduce(m.reshape(3, 3, *m.shape[1:]) * v[:, None], axis=0)


def _ellipsoid(
    point: np.ndarray, centre: np.ndarray, to_unit: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (first order in the level set, exact for a sphere) and outward normal
    of points from an ellipsoid's surface."""
    local = _matvec(to_unit, point - centre)
    rho = np.sqrt(dot(local, local))
    grad = _matvec_t(to_unit, local) / np.maximum(rho, _TINY)
    normal, size = _unit(grad)
    return (rho - 1.0) / np.maximum(size, _TINY), normal


def sphere_contacts(
    head: np.ndarray,
    segment: np.ndarray,
    radius: np.ndarray,
    features: np.ndarray,
    velocity: np.ndarray,
    inside: bool,
) -> list[Contact]:
    """Contacts of bone segments ``head + s segment`` (``[3, 1, K, S]``, capsule radius ``[K,
    1]``) with ellipsoids (``features [12, C, 1, S]``). Outside: the segment's point nearest the
    centre in the unit sphere's space. Inside: both ends (the farthest points of a segment from
    a centre are its ends)."""
    centre, to_unit = features[0:3], features[3:12]
    if inside:
        out = []
        for along in (0.0, 1.0):
            gap, normal = _ellipsoid(head + along * segment, centre, to_unit)
            s = np.full(gap.shape, along)
            out.append(Contact(-gap - radius, -normal, s, velocity[0:3]))
        return out
    h = _matvec(to_unit, head - centre)
    d = _matvec(to_unit, segment)
    s = np.clip(-dot(h, d) / np.maximum(dot(d, d), _TINY), 0.0, 1.0)
    gap, normal = _ellipsoid(head + s * segment, centre, to_unit)
    return [Contact(gap - radius, normal, s, velocity[0:3])]


def _closest_on_axis(point: np.ndarray, a: np.ndarray, axis: np.ndarray) -> np.ndarray:
    return np.clip(dot(point - a, axis) / np.maximum(dot(axis, axis), _TINY), 0.0, 1.0)


def capsule_contacts(
    head: np.ndarray,
    segment: np.ndarray,
    radius: np.ndarray,
    features: np.ndarray,
    velocity: np.ndarray,
    radii: tuple[np.ndarray, np.ndarray],
    inside: bool,
) -> list[Contact]:
    """Contacts with capsules (axis from ``features[0:3]`` to ``features[3:6]``, radius
    tapering from ``radii[0]`` to ``radii[1]`` ``[C, 1, 1]``). Outside: the closest points of
    the two segments; inside: both ends of the bone's segment."""
    a, b = features[0:3], features[3:6]
    axis = b - a
    r_a, r_b = radii

    def at(s: np.ndarray, t: np.ndarray, sign: float) -> Contact:
        point = head + s * segment
        near = a + t * axis
        normal, distance = _unit(point - near)
        reach = r_a + t * (r_b - r_a)
        gap = sign * (distance - reach) - radius
        v = velocity[0:3] + t * (velocity[3:6] - velocity[0:3])
        return Contact(gap, sign * normal, s + 0.0 * gap, v)

    if inside:
        out = []
        for along in (0.0, 1.0):
            point = head + along * segment
            out.append(at(np.full(point.shape[1:], along), _closest_on_axis(point, a, axis), -1.0))
        return out
    # Closest points of two segments (clamped, then re-projected once each way).
    r = head - a
    dd, ee, de = dot(segment, segment), dot(axis, axis), dot(segment, axis)
    dr, er = dot(segment, r), dot(axis, r)
    denominator = dd * ee - de * de
    parallel = denominator <= 1e-12 * np.maximum(dd * ee, _TINY)
    s = np.where(parallel, 0.0, (de * er - ee * dr) / np.where(parallel, 1.0, denominator))
    s = np.clip(s, 0.0, 1.0)
    t = np.clip((de * s + er) / np.maximum(ee, _TINY), 0.0, 1.0)
    s = np.clip((de * t - dr) / np.maximum(dd, _TINY), 0.0, 1.0)
    t = _closest_on_axis(head + s * segment, a, axis)
    return [at(s, t, 1.0)]


def plane_contacts(
    head: np.ndarray,
    segment: np.ndarray,
    radius: np.ndarray,
    features: np.ndarray,
    velocity: np.ndarray,
    inside: bool,
) -> list[Contact]:
    """Contacts with half-spaces (a point ``features[0:3]``, normal ``features[3:6]``): both
    ends of the segment (its deepest points)."""
    point, (normal, _) = features[0:3], _unit(features[3:6])
    if inside:
        normal = -normal
    out = []
    for along in (0.0, 1.0):
        gap = dot(head + along * segment - point, normal) - radius
        out.append(Contact(gap, normal + 0.0 * gap, np.full(gap.shape, along), velocity[0:3]))
    return out


def barrier(gap: np.ndarray, thickness: np.ndarray) -> np.ndarray:
    """The push of a contact, 0 from ``thickness`` out and 1 at the surface: ``(1 - x)^3`` for
    ``x = gap / thickness`` in [0, 1] (C2 where it starts), continued C2 by ``1 - 3x + 3x^2``
    down to one thickness inside, and beyond it C1 by a push that levels off (a pose started
    deep inside is pushed out firmly, not explosively)."""
    x = gap / thickness
    y = np.maximum(1.0 - x, 0.0)
    outer = y * y * y
    inner = 1.0 - 3.0 * x + 3.0 * x * x
    deep = 7.0 + 9.0 * DEEP_SCALE * -np.expm1(np.minimum(x + 1.0, 0.0) / DEEP_SCALE)
    return np.where(x >= 0.0, outer, np.where(x >= -1.0, inner, deep))


def distances(
    colliders: Colliders,
    features: np.ndarray,
    head: np.ndarray,
    tail: np.ndarray,
    radius: np.ndarray,
) -> np.ndarray:
    """The smallest signed gap ``[..., K]`` of capsules (``head``/``tail`` ``[..., K, 3]``,
    ``radius [K]``) to any collider at one time (``features [C, 12]``): what the tests check.
    Positive is clear; below zero is inside."""
    h = np.moveaxis(np.asarray(head, float), -1, 0)[:, None]
    seg = np.moveaxis(np.asarray(tail, float), -1, 0)[:, None] - h
    extra = (1,) * (h.ndim - 2)
    f = np.asarray(features, float).T.reshape(FEATURES, colliders.count, *extra)
    velocity = np.zeros((6, colliders.count, *extra))
    best = np.full(h.shape[2:], np.inf)
    found = contacts_of(
        colliders, kinds_of(colliders), f, velocity, h, seg, np.asarray(radius, float)
    )
    for contact in found:
        best = np.minimum(best, np.min(contact.gap, axis=0))
    return best


@dataclass(frozen=True)
class ColliderKind:
    """The colliders of one shape and side, found together."""

    shape: str
    inside: bool
    pick: np.ndarray  # positions in the set


def kinds_of(colliders: Colliders) -> tuple[ColliderKind, ...]:
    out = []
    for shape in SHAPES:
        for inside in (False, True):
            pick = [
                c
                for c in range(colliders.count)
                if colliders.shape[c] == shape and bool(colliders.inside[c]) == inside
            ]
            if pick:
                out.append(ColliderKind(shape, inside, np.array(pick, dtype=int)))
    return tuple(out)


def shape_contacts(
    colliders: Colliders,
    kind: ColliderKind,
    which: np.ndarray,
    head: np.ndarray,
    segment: np.ndarray,
    radius: np.ndarray,
    features: np.ndarray,
    velocity: np.ndarray,
) -> list[Contact]:
    """Contacts of gathered pairs (flat arrays, ``which``: each pair's collider) of one
    kind."""
    if kind.shape == SPHERE:
        return sphere_contacts(head, segment, radius, features, velocity, kind.inside)
    if kind.shape == CAPSULE:
        radii = (colliders.radius_head[which], colliders.radius_tail[which])
        return capsule_contacts(head, segment, radius, features, velocity, radii, kind.inside)
    return plane_contacts(head, segment, radius, features, velocity, kind.inside)


def near(
    kind: ColliderKind,
    features: np.ndarray,
    middle: np.ndarray,
    reach: np.ndarray,
) -> np.ndarray:
    """Which pairs can touch: bone segments of centre ``middle`` [3, 1, K, S] reaching
    ``reach`` [1, K, 1] plus the colliders' reach and thickness ``reach`` [c, 1, 1] against
    colliders ``features`` [12, c, 1, S] of one kind."""
    if kind.shape == PLANE:
        normal, _ = _unit(features[3:6])
        side = dot(middle - features[0:3], normal)
        return (-side if kind.inside else side) < reach
    centre = features[0:3] if kind.shape == SPHERE else 0.5 * (features[0:3] + features[3:6])
    offset = middle - centre
    if kind.inside:
        return np.ones(np.broadcast_shapes(offset.shape[1:], reach.shape), bool)
    return dot(offset, offset) < reach * reach


def contacts_of(
    colliders: Colliders,
    kinds: tuple[ColliderKind, ...],
    features: np.ndarray,
    velocity: np.ndarray,
    head: np.ndarray,
    segment: np.ndarray,
    radius: np.ndarray,
) -> list[Contact]:
    """Every contact of the bone segments with the colliders (``kinds_of``): ``features``
    ``[12, C, ...]`` and ``velocity`` ``[6, C, ...]`` broadcast against ``head`` and
    ``segment`` ``[3, 1, ...]`` (collider axis second)."""
    out: list[Contact] = []
    extra = (1,) * (head.ndim - 2)
    for kind in kinds:
        shape, inside, pick = kind.shape, kind.inside, kind.pick
        everything = pick.size == colliders.count
        f = features if everything else features[:, pick]
        v = velocity if everything else velocity[:, pick]
        if shape == SPHERE:
            found = sphere_contacts(head, segment, radius, f, v, inside)
        elif shape == CAPSULE:
            radii = (
                colliders.radius_head[pick].reshape(-1, *extra),
                colliders.radius_tail[pick].reshape(-1, *extra),
            )
            found = capsule_contacts(head, segment, radius, f, v, radii, inside)
        else:
            found = plane_contacts(head, segment, radius, f, v, inside)
        for contact in found:
            contact.collider = pick
        out.extend(found)
    return out


def deepest_collider(
    colliders: Colliders, point: np.ndarray, time: float, radius: float
) -> tuple[str, float] | None:
    """The collider a ball of ``radius`` at world ``point`` sits deepest inside at ``time``
    (seconds) and how deep (metres); None when it is clear of all of them."""
    features, _ = colliders.at(np.array([float(time)]))
    p = np.asarray(point, float)[None]
    depth = []
    for c in range(colliders.count):
        one = Colliders(
            colliders.names[c : c + 1],
            colliders.shape[c : c + 1],
            colliders.inside[c : c + 1],
            colliders.thickness[c : c + 1],
            colliders.friction[c : c + 1],
            colliders.radius_head[c : c + 1],
            colliders.radius_tail[c : c + 1],
            0.0,
            colliders.fps,
            features[:, c, 0][None, None],
        )
        depth.append(-float(distances(one, one.values[0], p, p, np.array([radius]))[0]))
    if not depth or max(depth) <= 0.0:
        return None
    k = int(np.argmax(depth))
    return colliders.names[k], depth[k]


def fit_radii(points: np.ndarray, head: np.ndarray, tail: np.ndarray) -> tuple[float, float]:
    """Head and tail radii of a capsule from ``head`` to ``tail`` that holds most of
    ``points [n, 3]`` (a limb's skin): the median distance from the axis of the points on
    each half (the other half's where one is empty)."""
    points = np.asarray(points, float)
    axis = np.asarray(tail, float) - np.asarray(head, float)
    s = np.clip((points - head) @ axis / max(float(axis @ axis), _TINY), 0.0, 1.0)
    distance = np.linalg.norm(points - (head + s[:, None] * axis), axis=1)
    near_head, near_tail = distance[s < 0.5], distance[s >= 0.5]
    r_head = float(np.median(near_head if near_head.size else near_tail))
    r_tail = float(np.median(near_tail if near_tail.size else near_head))
    return r_head, r_tail
