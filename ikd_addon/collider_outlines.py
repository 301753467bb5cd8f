"""What the viewport overlay draws of the colliders at one frame, as plain line segments
(numpy only, so it is tested without Blender): an ellipsoid as its three principal circles, a
capsule as a circle at each end and four lines along its sides, a plane as a square, the
dynamic bones' capsules the same way, and a small cross where a bone's segment comes within a
collider's thickness (the closest point on the segment)."""

from __future__ import annotations

import numpy as np

from .dynamics.colliders import CAPSULE, PLANE, SPHERE, Colliders, contacts_of, kinds_of

CIRCLE_POINTS = 32
# A plane is drawn as a square this many metres across around its point.
PLANE_SIZE = 1.0
# A contact's cross reaches this far (metres) from the point each way.
CROSS_SIZE = 0.015
_TINY = 1e-12


def _ring(centre: np.ndarray, u: np.ndarray, v: np.ndarray, n: int = CIRCLE_POINTS) -> np.ndarray:
    """The closed curve ``centre + cos t u + sin t v`` as segment endpoints ``[2n, 3]``."""
    t = np.linspace(0.0, 2.0 * np.pi, n + 1)
    points = centre + np.cos(t)[:, None] * u + np.sin(t)[:, None] * v
    return np.stack((points[:-1], points[1:]), axis=1).reshape(-1, 3)


def _perpendicular(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors at right angles to ``axis`` and to each other."""
    a = axis / max(float(np.linalg.norm(axis)), _TINY)
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(a, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def ellipsoid_outline(centre, to_unit) -> np.ndarray:
    """Three circles of the ellipsoid ``|to_unit (x - centre)| = 1``: the unit sphere's great
    circles mapped back to the world (for a sphere, circles of its radius in the three
    planes of its axes)."""
    centre = np.asarray(centre, float)
    back = np.linalg.inv(np.asarray(to_unit, float).reshape(3, 3))
    axes = back.T  # row k: where the unit sphere's axis k lands
    return np.concatenate([_ring(centre, axes[i], axes[j]) for i, j in ((0, 1), (1, 2), (2, 0))])


def capsule_outline(head, tail, radius_head: float, radius_tail: float) -> np.ndarray:
    """A circle of each radius around each end, across the axis, and four lines joining
    them along the sides."""
    head, tail = np.asarray(head, float), np.asarray(tail, float)
    u, v = _perpendicular(tail - head)
    rings = [
        _ring(head, radius_head * u, radius_head * v),
        _ring(tail, radius_tail * u, radius_tail * v),
    ]
    sides = [np.stack((head + radius_head * d, tail + radius_tail * d)) for d in (u, -u, v, -v)]
    return np.concatenate([*rings, *sides])


def plane_outline(point, normal, size: float = PLANE_SIZE) -> np.ndarray:
    """A square of side ``size`` in the plane, centred on ``point``."""
    point = np.asarray(point, float)
    u, v = _perpendicular(np.asarray(normal, float))
    h = 0.5 * size
    corners = [point + h * (a * u + b * v) for a, b in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
    return np.array([c for k in range(4) for c in (corners[k], corners[(k + 1) % 4])])


def collider_lines(colliders: Colliders, features: np.ndarray) -> np.ndarray:
    """Every collider's outline at one time, ``features [C, 12]``: segment endpoints ``[2S,
    3]``."""
    parts = []
    for c, shape in enumerate(colliders.shape):
        f = np.asarray(features[c], float)
        if shape == SPHERE:
            parts.append(ellipsoid_outline(f[0:3], f[3:12]))
        elif shape == CAPSULE:
            r_head, r_tail = colliders.radius_head[c], colliders.radius_tail[c]
            parts.append(capsule_outline(f[0:3], f[3:6], r_head, r_tail))
        elif shape == PLANE:
            parts.append(plane_outline(f[0:3], f[3:6]))
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def bone_lines(heads: np.ndarray, tails: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """The capsules of bones (``heads``/``tails [K, 3]``, ``radius [K]``)."""
    parts = [capsule_outline(h, t, r, r) for h, t, r in zip(heads, tails, radius, strict=True)]
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def contact_points(
    colliders: Colliders,
    features: np.ndarray,
    heads: np.ndarray,
    tails: np.ndarray,
    radius: np.ndarray,
    touches: np.ndarray | None = None,
) -> np.ndarray:
    """The points ``[P, 3]`` on the bones' segments (``heads``/``tails [K, 3]``, capsule
    ``radius [K]``) closest to each collider that they come within its thickness of, at one
    time (``features [C, 12]``); ``touches [C, K]`` (bools) leaves out the pairs that never
    collide."""
    heads, tails = np.asarray(heads, float), np.asarray(tails, float)
    if not len(heads) or not colliders.count:
        return np.zeros((0, 3))
    h = heads.T[:, None]
    segment = tails.T[:, None] - h
    f = np.asarray(features, float).T[:, :, None]
    velocity = np.zeros((6, colliders.count, 1))
    thickness = np.asarray(colliders.thickness, float)
    out = []
    for contact in contacts_of(colliders, kinds_of(colliders), f, velocity, h, segment, radius):
        pick = contact.collider
        gap = np.broadcast_to(contact.gap, (len(pick), len(heads)))
        along = np.broadcast_to(contact.along, gap.shape)
        hit = gap < thickness[pick][:, None]
        if touches is not None:
            hit &= np.asarray(touches, bool)[pick]
        for c, k in zip(*np.nonzero(hit), strict=True):
            out.append(heads[k] + along[c, k] * (tails[k] - heads[k]))
    return np.array(out).reshape(-1, 3)


def crosses(points: np.ndarray, size: float = CROSS_SIZE) -> np.ndarray:
    """A cross of three lines along the world axes through each point: ``[6P, 3]``."""
    points = np.asarray(points, float).reshape(-1, 3)
    arms = np.eye(3) * size
    pairs = [(p - a, p + a) for p in points for a in arms]
    return np.array(pairs).reshape(-1, 3)
