"""The torque colliders put on a dynamic bone's rod, inside the window integrator.

A bone with a collision radius is a capsule from its head to its tail. At every stage of every
step the integrator hands over its state; the heads are summed down each chain, every
collider's contacts with the whole segment are found (colliders.py), and each contact pushes
with a smooth barrier (``stiffness * barrier(gap / thickness)``) along its free direction, with
regularised Coulomb friction against the collider's own motion. The push is a force per unit
mass at the contact point, so it turns the rod by ``3 r x F / l^2`` (a uniform rod about its
head), as gravity does. Physics and its numbers: docs/physics.md, "Contacts".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import colliders as shapes
from .colliders import Colliders
from .integrator import MAT, OFFSET, VF, W
from .kinematics import FV

# The barrier's stiffness stops a rod whose tip comes at the contact speed within the
# thickness (a rod's kinetic energy m v^2 / 6 against 3 m K d / 4 at its tip) with this margin,
CONTACT_SAFETY = 1.0
# and holds this many times what gravity and the spring can push into the collider.
HOLD_MARGIN = 1.5
# The contact's fastest linear mode, sqrt(9 K / thickness) at a tip, times the step stays below
# this (the plan's stability margin; RK4 is stable to 2.8).
CONTACT_STEP_LIMIT = 2.5
# The barrier damps the approach (and slows the parting) at this fraction of the damping that
# would make a contact at unit lever critical: hair and tails land on a body, they do not bounce.
CONTACT_DAMPING = 1.0
# The barrier ramps in (C2) over this share of every window: a window that starts with a bone
# inside a collider pushes it out gently, in the part of the window its end forgets.
RAMP_SHARE = 0.25
# Friction is Coulomb's, regularised below this sliding speed (metres per second) and as much
# more as keeps its viscous limit stable at the step.
SLIP_SPEED = 0.02
# A window whose collider-free motion keeps each capsule's bounding sphere farther from every
# collider than its reach and thickness, plus this many times what the two move in a step,
# has no contact (Screen).
SCREEN_SAFETY = 1.5


@dataclass(frozen=True)
class ContactSetup:
    """What collides: the colliders as Blender plays them, each rig bone's capsule radius
    (world metres, 0: it does not collide) and the fastest the bones come at a collider
    besides the colliders' own motion (metres per second: the larger of the armature's
    Collision Speed and ``keyed_speed``), from which the barrier's stiffness and the
    substeps follow. An ignored pair has no barrier (a collider carried
    by a dynamic bone and the bones of that bone's chain)."""

    colliders: Colliders
    radius: np.ndarray  # [B]
    speed: float = 2.0
    ignored: np.ndarray | None = None  # [C, B]: collider c never touches rig bone b

    def pair_mask(self, bones: np.ndarray) -> np.ndarray:
        """[C, K] 1 where a collider touches the rig ``bones``, 0 where it is ignored."""
        if self.ignored is None:
            return np.ones((self.colliders.count, len(bones)))
        return (~np.asarray(self.ignored, bool)[:, bones]).astype(float)

    @property
    def contact_speed(self) -> float:
        return float(self.speed) + self.colliders.fastest_speed()

    def colliding(self) -> np.ndarray:
        return np.asarray(self.radius, float) > 0.0

    def stiffness(self, gravity: np.ndarray, rod: np.ndarray, w0: np.ndarray) -> np.ndarray:
        """Barrier stiffness [C, K] (metres per second squared at the surface) for bones of
        rod length ``rod`` [K] (world metres) and angular frequency ``w0`` [K]."""
        thickness = np.asarray(self.colliders.thickness, float)[:, None]
        v = self.contact_speed
        hold = HOLD_MARGIN * (float(np.linalg.norm(gravity)) + rod * w0 * w0)
        return CONTACT_SAFETY * v * v / thickness + hold[None, :]

    def rate(self, gravity: np.ndarray, rod: np.ndarray, w0: np.ndarray) -> np.ndarray:
        """Steps per second each bone [K] needs so that its contacts are resolved."""
        if not self.colliders.count:
            return np.zeros(len(rod))
        k = self.stiffness(gravity, rod, w0)
        thickness = np.asarray(self.colliders.thickness, float)[:, None]
        fastest = np.sqrt(9.0 * np.max(k / thickness, axis=0))
        return fastest / CONTACT_STEP_LIMIT


@dataclass(frozen=True)
class GroupContacts:
    """The contact constants of one integrator group: its colliding columns and their
    capsules, the pairs' stiffness, and the chain structure the heads are summed along."""

    colliders: Colliders
    columns: np.ndarray  # [K] group columns that collide
    radius: np.ndarray  # [K, 1]
    length: np.ndarray  # [K, 1] world segment length
    inertia: np.ndarray  # [K, 1] 3 / rod^2
    stiffness: np.ndarray  # [C, K, 1]
    thickness: np.ndarray  # [C, 1, 1]
    friction: np.ndarray  # [C, 1, 1]
    driver: np.ndarray  # [D] group column of each column's driver (D: the world)
    levels: tuple[slice, ...]
    dt: float
    kinds: tuple[shapes.ColliderKind, ...] = ()
    sliding: bool = False  # any friction
    damping: np.ndarray | None = None  # [C, K, 1] per unit barrier push, per metre per second
    reach: tuple[np.ndarray, ...] = ()  # per kind [c, 1, 1]: the colliders' reach and thickness
    half_reach: np.ndarray | None = None  # [1, K, 1]: half a segment plus its radius

    @staticmethod
    def of(
        setup: ContactSetup,
        bones: np.ndarray,
        driver: np.ndarray,
        levels: tuple[slice, ...],
        length: np.ndarray,
        rod: np.ndarray,
        w0: np.ndarray,
        gravity: np.ndarray,
        dt: float,
    ) -> GroupContacts | None:
        """For the group's rig ``bones`` [D] (world ``length``, ``rod`` and ``w0`` per
        column); None when none of them collides."""
        radius = np.asarray(setup.radius, float)[bones]
        columns = np.flatnonzero(radius > 0.0)
        if not columns.size or not setup.colliders.count:
            return None
        c = setup.colliders
        return GroupContacts(
            c,
            columns,
            radius[columns][:, None],
            length[columns][:, None],
            (3.0 / (rod[columns] ** 2))[:, None],
            (
                setup.stiffness(gravity, rod[columns], w0[columns])
                * setup.pair_mask(np.asarray(bones)[columns])
            )[:, :, None],
            np.asarray(c.thickness, float)[:, None, None],
            np.asarray(c.friction, float)[:, None, None],
            np.asarray(driver, int),
            levels,
            dt,
            shapes.kinds_of(c),
            bool(np.any(np.asarray(c.friction) > 0.0)),
            _damping(setup, rod[columns], w0[columns], gravity),
            tuple(
                (c.reach[k.pick] + np.asarray(c.thickness)[k.pick])[:, None, None]
                for k in shapes.kinds_of(c)
            ),
            (0.5 * length[columns] + radius[columns])[None, :, None],
        )

    def at(
        self,
        features: np.ndarray,
        velocity: np.ndarray,
        share: float,
        starts: np.ndarray | None = None,
        step_start: bool = False,
    ) -> StageContacts:
        """The colliders at one stage time (``share`` of the way through the window):
        ``features [12, C, S]``, ``velocity [6, C, S]`` (``starts``, ``step_start``: see
        Screen)."""
        u = min(max(share / RAMP_SHARE, 0.0), 1.0)
        ramp = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
        return StageContacts(self, features, velocity, ramp)


class Screen:
    """Which windows of one integration come near a collider: the collider-free pass of a
    group hands it every stage state, and it marks, per colliding column, the windows (named by
    their first sample, one of ``samples``) in which the bone's bounding sphere (its middle,
    half its length plus its radius) comes within a collider's reach and thickness plus
    ``SCREEN_SAFETY`` times the step's travel of both (the state is looked at once a step, at
    its start). An unmarked window met no barrier at
    all, so its collider-free motion is its motion with the colliders; a marked one is
    integrated again with them (simulation.py). Planes reach their thickness; inside shapes
    mark every window."""

    def __init__(self, model: GroupContacts, samples: int, bound: float) -> None:
        self.model = model
        self.bound = bound  # the fastest the bones can come (ContactSetup.contact_speed)
        self.near = np.zeros((model.columns.size, samples), bool)
        c = model.colliders
        reach = np.where(np.isinf(c.reach), 0.0, c.reach) + np.asarray(c.thickness, float)
        self.reach = tuple(reach[k.pick][:, None, None] for k in model.kinds)

    def at(
        self,
        features: np.ndarray,
        velocity: np.ndarray,
        share: float,
        starts: np.ndarray,
        step_start: bool,
    ) -> StageScreen | None:
        """A step's first stage is looked at (its state is the motion's); the trial states
        of the other stages are not (at a coarse step a whipping tip's can be far off)."""
        return StageScreen(self, features, velocity, starts) if step_start else None

    def windows(self, starts: np.ndarray) -> np.ndarray:
        """[K, S] whether the windows whose first samples are ``starts`` came near."""
        return self.near[:, starts]


@dataclass(frozen=True)
class StageScreen:
    screen: Screen
    features: np.ndarray  # [12, C, S]
    velocity: np.ndarray  # [6, C, S]
    starts: np.ndarray  # [S] each window's first sample

    def add(self, stage: np.ndarray, keyed: np.ndarray, kin: np.ndarray, alpha: np.ndarray) -> None:
        """Mark the windows near a collider at this stage; ``alpha`` is left as it is."""
        m = self.screen.model
        head, velocity = _heads(m, stage, keyed, kin)
        cols = m.columns
        half = 0.5 * stage[MAT.start + 3 : MAT.start + 6].take(cols, axis=1) * m.length
        middle = head.take(cols, axis=1) + half
        moving = velocity.take(cols, axis=1) + shapes.cross(stage[W].take(cols, axis=1), half)
        # No bone comes faster than the setup's bound.
        travel = np.minimum(np.sqrt(shapes.dot(moving, moving)), self.screen.bound)  # [K, S]
        ends = np.maximum(
            shapes.dot(self.velocity[0:3], self.velocity[0:3]),
            shapes.dot(self.velocity[3:6], self.velocity[3:6]),
        )
        carried = np.sqrt(ends)  # [C, S]
        near = np.zeros(travel.shape, bool)
        for kind, reach in zip(m.kinds, self.screen.reach, strict=True):
            margin = SCREEN_SAFETY * m.dt * (travel[None] + carried[kind.pick][:, None])
            features = self.features[:, kind.pick, None]
            hit = shapes.near(kind, features, middle[:, None], reach + m.half_reach + margin)
            hit &= m.stiffness[kind.pick] > 0.0  # an ignored pair never touches
            near |= np.any(hit, axis=0)
        self.screen.near[:, self.starts] |= near


def _damping(
    setup: ContactSetup, rod: np.ndarray, w0: np.ndarray, gravity: np.ndarray
) -> np.ndarray:
    """The barrier's damper [C, K, 1] relative to its push: ``2 zeta sqrt(3 K / d) / K``."""
    k = setup.stiffness(gravity, rod, w0)
    thickness = np.asarray(setup.colliders.thickness, float)[:, None]
    return (2.0 * CONTACT_DAMPING * np.sqrt(3.0 * k / thickness) / k)[:, :, None]


@dataclass(frozen=True)
class StageContacts:
    model: GroupContacts
    features: np.ndarray  # [12, C, S]
    velocity: np.ndarray  # [6, C, S]
    ramp: float = 1.0  # the barrier's share of its push at this stage

    def add(self, stage: np.ndarray, keyed: np.ndarray, kin: np.ndarray, alpha: np.ndarray) -> None:
        """Add the contacts' angular acceleration of the colliding bones to ``alpha``
        [3, D + 1, S], from the stage state, the driver table's rows (``keyed``) and the
        packed kinematic rows of the stage time."""
        m = self.model
        head, velocity = _heads(m, stage, keyed, kin)
        cols = m.columns
        h = head.take(cols, axis=1)
        segment = stage[MAT.start + 3 : MAT.start + 6].take(cols, axis=1) * m.length
        spin = stage[W].take(cols, axis=1)
        v_head = velocity.take(cols, axis=1)
        middle = (h + 0.5 * segment)[:, None]
        windows = h.shape[-1]
        total = np.zeros((3, cols.size * windows))
        for kind, reach in zip(m.kinds, m.reach, strict=True):
            features = self.features[:, kind.pick, None]
            pairs = np.nonzero(shapes.near(kind, features, middle, reach + m.half_reach))
            if not pairs[0].size:
                continue
            c, k, s = pairs
            which = kind.pick[c]
            found = shapes.shape_contacts(
                m.colliders,
                kind,
                which,
                h[:, k, s],
                segment[:, k, s],
                m.radius[k, 0],
                features[:, c, 0, s],
                self.velocity[:, which, s],
            )
            flat = k * windows + s
            for contact in found:
                torque = _torque(
                    m, contact, which, k, segment[:, k, s], spin[:, k, s], v_head[:, k, s]
                )
                for row in range(3):
                    total[row] += np.bincount(flat, torque[row], total.shape[1])
        total = total.reshape(3, cols.size, windows)
        total *= m.inertia * self.ramp
        alpha[:, cols] += total


def _torque(
    m: GroupContacts,
    contact: shapes.Contact,
    which: np.ndarray,
    bone: np.ndarray,
    segment: np.ndarray,
    spin: np.ndarray,
    v_head: np.ndarray,
) -> np.ndarray:
    """The torque per unit mass [3, n] of gathered contacts: the barrier's push, damped while
    it closes, and the friction against sliding."""
    stiffness = m.stiffness[which, bone, 0]
    push = stiffness * shapes.barrier(contact.gap, m.thickness[which, 0, 0])
    lever = contact.along * segment
    relative = v_head + shapes.cross(spin, lever) - contact.velocity
    approach = shapes.dot(relative, contact.normal)
    held = np.maximum(push * (1.0 - m.damping[which, bone, 0] * approach), 0.0)
    force = held * contact.normal
    if m.sliding:
        mu = m.friction[which, 0, 0]
        slide = relative - approach * contact.normal
        slip = SLIP_SPEED + 1.5 * mu * push * m.dt
        drag = mu * push / np.sqrt(shapes.dot(slide, slide) + slip * slip)
        force -= drag * slide
    return shapes.cross(lever, force)


def _heads(
    m: GroupContacts, stage: np.ndarray, keyed: np.ndarray, kin: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World heads [3, D, S] of the group's bones, summed down the chains from the keyed
    heads of their tops (each head is its driver's plus ``R_d F_t``), and their velocities (the
    driver's plus ``w_d x R_d F_t + R_d v_F``)."""
    offset = keyed[OFFSET]
    head = np.empty((3, m.driver.size, offset.shape[-1]))
    velocity = np.empty_like(head)
    for depth, level in enumerate(m.levels):
        if depth == 0:
            head[:, level] = offset[:, level]
            velocity[:, level] = kin[FV][:, level]
            continue
        d = m.driver[level]
        head[:, level] = head.take(d, axis=1) + offset[:, level]
        turn = shapes.cross(stage[W].take(d, axis=1), offset[:, level])
        velocity[:, level] = velocity.take(d, axis=1) + turn + keyed[VF][:, level]
    return head, velocity


def chain_reach(parents: np.ndarray, dynamic: np.ndarray, length: np.ndarray) -> np.ndarray:
    """How far [B] each bone's tail is from the head of the top of its dynamic run, along the
    bones (the lengths summed up the chain; a bone that is not dynamic: its own length)."""
    parents, dynamic = np.asarray(parents, int), np.asarray(dynamic, bool)
    out = np.asarray(length, float).copy()
    for b in range(len(out)):  # parents come first
        p = parents[b]
        if dynamic[b] and p >= 0 and dynamic[p]:
            out[b] += out[p]
    return out


def keyed_speed(heads: np.ndarray, tails: np.ndarray, reach: np.ndarray, fps: float) -> float:
    """How fast (metres per second) bones whose keyed world ``heads``/``tails`` on whole
    frames are ``[F, K, 3]`` can come at a collider: the fastest a keyed end moves, plus the
    most the swing can add on top of the keys, the chain's ``reach [K]`` times the fastest
    keyed turn of the bone (a chain left behind by a sudden turn moves that fast against its
    keys)."""
    heads, tails = np.asarray(heads, float), np.asarray(tails, float)
    if len(heads) < 2 or not heads.shape[1]:
        return 0.0
    moved = max(
        float(np.max(np.linalg.norm(np.diff(heads, axis=0), axis=-1))),
        float(np.max(np.linalg.norm(np.diff(tails, axis=0), axis=-1))),
    )
    direction = tails - heads
    direction = direction / np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-12)
    cos = np.clip(np.sum(direction[1:] * direction[:-1], axis=-1), -1.0, 1.0)
    turn = np.max(np.arccos(cos), axis=0)  # [K] radians a frame
    return (moved + float(np.max(np.asarray(reach, float) * turn))) * fps


def contact_rate_hz(
    setup: ContactSetup | None,
    rig_gravity: np.ndarray,
    rod: np.ndarray,
    w0: np.ndarray,
    bones: np.ndarray,
) -> float:
    """The substep rate the colliding ``bones`` (rig indices) of a chain need (0: none)."""
    if setup is None:
        return 0.0
    radius = np.asarray(setup.radius, float)[bones]
    hit = radius > 0.0
    if not hit.any() or not setup.colliders.count:
        return 0.0
    rates = setup.rate(rig_gravity, rod[bones][hit], w0[bones][hit])
    return float(math.ceil(float(np.max(rates))))
