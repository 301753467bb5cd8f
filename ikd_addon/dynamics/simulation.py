"""Kinodynamics: the dynamic pose at time t is a short simulation over the window [t - W, t].

Every query time gets its own window simulation started from the keyed pose and angular
velocity at ``t - W``, so the result depends only on the keys inside the window (history-free).
A :class:`KDPlan` is made once from the rig: the independent dynamic chains, each chain's
window (from its linearised dynamics when automatic, see echo.py) and substep rate, and the
integrator constants. Evaluation then samples the keys once for all windows, builds the keyed
frames (kinematics.py) and runs the integrator (integrator.py) for each group of chains that
share a step, all windows of a call in one batch. Physics: docs/physics.md.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ..motion.trajectory import PoseSamples, Trajectory
from ..numerics.rotations import qaxis_y, qconj, qmul, qnormalize, qrot, quat_rotate, to_aos, to_cm
from ..numerics.stencils import MIN_SAMPLES
from . import exponential, kinematics
from .chains import ChainStructure, chain_structure
from .contacts import ContactSetup, GroupContacts, Screen, contact_rate_hz
from .echo import ChainDynamics, chain_dynamics, rest_geometry
from .fields import air_rows
from .integrator import BlockIntegrator, GroupParams, integrate, moving_heads
from .limits import WALL_STEP, wall_mode
from .rig import Rig, RigError, check_keyed_settings

# RK4 is stable for |lambda| h below about 2.8 on the oscillatory modes of a spring-damper;
# settings beyond this margin are refused.
STABILITY_LIMIT = 2.5

# The automatic substep rate: at least MIN_RATE_HZ, and RATE_PER_MODE_HZ per Hz of the chain's
# fastest linear mode (measured in docs/physics.md: within 1 mm of an 8x finer integration on a
# relaxed punch arm, and 0.5% of the dynamic deviation on a 5 Hz arm with damping 0.2).
MIN_RATE_HZ = 48.0
RATE_PER_MODE_HZ = 15.0
# The exponential integrator (exponential.py) integrates each spring-damper exactly and meets
# the same accuracy at half RK4's rate per Hz of the fastest mode (docs/physics.md,
# "Integrators"), never below MIN_RATE_HZ (at 24 Hz it misses the 1 mm bound).
EXPONENTIAL_RATE_PER_MODE_HZ = 7.5
RK4, ETDRK4 = "rk4", "etdrk4"

# Batches at least this long are split over threads.
PARALLEL_MIN_TIMES = 64

VariantSampler = Callable[[np.ndarray], PoseSamples]
"""times [J] -> PoseSamples with rotation [P, J, B, 4] and location [P, J, B, 3]."""


@dataclass(frozen=True)
class KDSettings:
    """How the windows are simulated.

    ``window`` (seconds) is every chain's window unless ``auto_window`` gives each chain the
    shortest one that leaves at most ``echo_tolerance`` of its tip's step response.
    ``substep_hz`` 0 picks each chain's rate from its dynamics; a positive value fixes it.
    With ``frame_rate`` (frames per second) automatic windows are whole frames and substeps
    divide frames, so the windows of a bake share their samples of the keys. ``integrator``
    "" lets the plan pick each chain's integrator (RK4 at a fixed rate); "rk4" or "etdrk4"
    forces one.
    """

    window: float
    substep_hz: float = 0.0
    auto_window: bool = False
    echo_tolerance: float = 0.02
    frame_rate: float = 0.0
    integrator: str = ""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.window) and self.window >= 0.0):
            raise RigError("The window must be 0 or more seconds")
        if not (np.isfinite(self.substep_hz) and self.substep_hz >= 0.0):
            raise RigError("The substep rate must be 0 (automatic) or above 0 Hz")
        if not (np.isfinite(self.echo_tolerance) and 0.0 < self.echo_tolerance < 1.0):
            raise RigError("The echo tolerance must be between 0 and 1")
        if not (np.isfinite(self.frame_rate) and self.frame_rate >= 0.0):
            raise RigError("The frame rate must be 0 (unknown) or above 0")
        if self.integrator not in ("", RK4, ETDRK4):
            raise RigError(f"Unknown integrator '{self.integrator}'")


@dataclass
class KDPose:
    """KD poses at the query times, armature space. Arrays are ``[Q, B, ...]``.

    ``object_rotation [Q, 4]``, ``object_location [Q, 3]`` and ``object_scale`` place the
    armature in the world at each query time (``world_tail`` / ``world_head`` apply them).
    """

    times: np.ndarray
    rotation: np.ndarray
    head: np.ndarray
    tail: np.ndarray
    local_rotation: np.ndarray
    object_rotation: np.ndarray | None = None
    object_location: np.ndarray | None = None
    object_scale: float = 1.0

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """Armature-space points ``[Q, ..., 3]`` (one row per query) in world space."""
        points = np.asarray(points, float)
        if self.object_rotation is None:
            return points
        shape = (len(self.times),) + (1,) * (points.ndim - 2) + (4,)
        rot = self.object_rotation.reshape(shape)
        loc = self.object_location.reshape(shape[:-1] + (3,))
        return quat_rotate(rot, points) * self.object_scale + loc

    @property
    def world_tail(self) -> np.ndarray:
        return self.to_world(self.tail)

    @property
    def world_head(self) -> np.ndarray:
        return self.to_world(self.head)


@dataclass(frozen=True)
class ChainPlan:
    """One independent chain: its bones (positions in the structure) and how it is stepped."""

    members: np.ndarray
    window: float
    steps: int
    dt: float
    dynamics: ChainDynamics | None
    scheme: str = RK4


@dataclass(frozen=True)
class GroupPlan:
    """Chains stepped together: their bones (positions in the structure) and constants."""

    members: np.ndarray
    params: GroupParams
    contacts: GroupContacts | None = None
    screen: GroupContacts | None = None  # what marks the windows near a collider (Screen)

    @property
    def window(self) -> float:
        return self.params.dt * self.params.steps

    @functools.cached_property
    def block_integrator(self) -> BlockIntegrator | None:
        """The group's scheme (None: RK4), with its constants made once."""
        if self.params.scheme != ETDRK4:
            return None
        c = self.params.kernel
        coefficients = exponential.EtdCoefficients.of(c.spring, c.damping, self.params.dt)
        return functools.partial(exponential.integrate_block, coefficients=coefficients)


@dataclass(frozen=True)
class KDPlan:
    """Everything about a rig's window simulation that does not depend on the keys."""

    rig: Rig
    settings: KDSettings
    structure: ChainStructure
    chains: tuple[ChainPlan, ...]
    groups: tuple[GroupPlan, ...]
    levels: tuple[np.ndarray, ...]
    needed: np.ndarray  # bones whose keyed world frames the simulation reads
    contact: ContactSetup | None = None  # what collides (None: nothing)
    # With colliders: the plan that integrates the contacts, for the windows this plan's
    # collider-free pass marks as near a collider (its groups screen, they do not push).
    touching: KDPlan | None = None

    @property
    def max_window(self) -> float:
        return max((c.window for c in self.chains), default=0.0)

    def chain_of(self, bone: int) -> ChainPlan | None:
        """The chain a rig bone belongs to (None for a bone that is not dynamic)."""
        hit = np.flatnonzero(self.structure.bones == bone)
        if not hit.size:
            return None
        chain = int(self.structure.chain[int(hit[0])])
        return self.chains[chain]


def recommended_window(frequency: float, damping_ratio: float) -> float:
    """Single-bone rule of thumb (seconds): 3 / (zeta * w0). Chains need more (echo.py)."""
    return 3.0 / (max(damping_ratio, 1e-3) * 2.0 * math.pi * frequency)


def window_steps(window: float, rate: float, frame_rate: float) -> tuple[int, float]:
    """Step count and step (seconds) for a window at a rate of at least ``rate``: with a
    frame rate and a whole-frame window, an integer number of steps per frame."""
    if window == 0.0:
        return 0, 0.0
    frames = window * frame_rate
    if frame_rate > 0.0 and abs(frames - round(frames)) < 1e-6 and round(frames) > 0:
        per_frame = max(1, math.ceil(rate / frame_rate - 1e-9))
        steps = int(round(frames)) * per_frame
        while 2 * steps + 1 < MIN_SAMPLES:
            per_frame += 1
            steps = int(round(frames)) * per_frame
        return steps, 1.0 / (frame_rate * per_frame)
    steps = max(math.ceil(window * rate - 1e-9), (MIN_SAMPLES - 1) // 2)
    return steps, window / steps


def _chain_plan(
    rig: Rig,
    structure: ChainStructure,
    chain: int,
    settings: KDSettings,
    geometry: tuple[np.ndarray, np.ndarray],
    contact: ContactSetup | None = None,
) -> ChainPlan:
    members = structure.members(chain)
    needs_dynamics = settings.auto_window or settings.window > 0.0
    dynamics = None
    if needs_dynamics:
        # Keyed settings: the window from the loosest values, the rate from the stiffest. A
        # fixed window needs only the rate (the fastest mode), not the settling analysis.
        tolerance = settings.echo_tolerance
        loose = chain_dynamics(
            rig.loosest(),
            structure,
            chain,
            tolerance,
            geometry=geometry,
            settle=settings.auto_window,
        )
        stiff = (
            loose
            if rig.keyed_range is None
            else chain_dynamics(
                rig.stiffest(), structure, chain, tolerance, geometry=geometry, settle=False
            )
        )
        dynamics = ChainDynamics(
            loose.settle_time, max(loose.fastest_mode, stiff.fastest_mode), loose.depth
        )
    if settings.auto_window:
        assert dynamics is not None
        window = dynamics.settle_time
        if settings.frame_rate > 0.0:
            window = max(1, math.ceil(window * settings.frame_rate - 1e-9)) / settings.frame_rate
    else:
        window = settings.window
    if window == 0.0 or dynamics is None:
        return ChainPlan(members, 0.0, 0, 0.0, dynamics)
    fastest = dynamics.fastest_mode
    bones = structure.bones[members]
    wall = wall_mode(rig.stiffest().frequency[bones], rig.angle_limit[bones])
    scheme, steps, dt = _rate_and_scheme(
        window,
        fastest,
        settings,
        keyed_settings=rig.keyed_range is not None,
        floor_hz=_contact_rate(rig, bones, contact),
        automatic_floor_hz=wall / WALL_STEP,
    )
    if wall * dt > STABILITY_LIMIT:
        limited = bones[rig.angle_limit[bones] > 0.0]
        bone = int(limited[int(np.argmax(rig.stiffest().frequency[limited]))])
        raise RigError(
            f"The angle limit of bone '{rig.names[bone]}' needs at least "
            f"{wall / STABILITY_LIMIT:.0f} substeps per second, not {1.0 / dt:.0f} (raise the "
            "substep rate, or set it to 0 for automatic)"
        )
    if fastest * dt > STABILITY_LIMIT:
        stiff = int(bones[int(np.argmax(rig.stiffest().frequency[bones]))])
        needed = fastest / STABILITY_LIMIT
        raise RigError(
            f"Bone '{rig.names[stiff]}' is too stiff for {1.0 / dt:.0f} substeps per second "
            f"({rig.stiffest().frequency[stiff]:.1f} Hz): its chain needs at least {needed:.0f} "
            "substeps "
            f"per second (raise the substep rate, or set it to 0 for automatic)"
        )
    return ChainPlan(members, steps * dt, steps, dt, dynamics, scheme)


def _rate_and_scheme(
    window: float,
    fastest: float,
    settings: KDSettings,
    keyed_settings: bool,
    floor_hz: float = 0.0,
    automatic_floor_hz: float = 0.0,
) -> tuple[str, int, float]:
    """The integrator, step count and step of a chain whose fastest linear mode is ``fastest``
    (rad/s), at ``floor_hz`` at least (what its contacts need; ``automatic_floor_hz`` only
    where the rate is automatic: what its angle limits' wall needs): a fixed substep rate is RK4's
    unless the settings force the integrator; the automatic rate takes the exponential
    integrator where it needs at most half RK4's steps (one of its steps costs about 1.4 of
    RK4's), not with keyed settings (its linear part is the rig's constant spring-damper,
    which keys would change)."""
    mode_hz = fastest / (2.0 * math.pi)
    forced = settings.integrator
    if settings.substep_hz:
        rate = max(settings.substep_hz, floor_hz)
        return (forced or RK4, *window_steps(window, rate, settings.frame_rate))
    floor_hz = max(floor_hz, automatic_floor_hz)
    rk4_rate = max(MIN_RATE_HZ, RATE_PER_MODE_HZ * mode_hz, floor_hz)
    rk4 = window_steps(window, rk4_rate, settings.frame_rate)
    rate = max(MIN_RATE_HZ, EXPONENTIAL_RATE_PER_MODE_HZ * mode_hz, floor_hz)
    etd = window_steps(window, rate, settings.frame_rate)
    if forced:
        return (forced, *(rk4 if forced == RK4 else etd))
    if keyed_settings or 2 * etd[0] > rk4[0]:
        return (RK4, *rk4)
    return (ETDRK4, *etd)


def _contact_rate(rig: Rig, bones: np.ndarray, contact: ContactSetup | None) -> float:
    """The substeps a chain's colliding bones need, so that nothing tunnels (contacts.py)."""
    if contact is None:
        return 0.0
    stiff = rig.stiffest()
    gravity = rig.gravity * float(np.max(np.abs(stiff.gravity_factor[bones]), initial=1.0))
    rod = rig.rod_length * rig.world_scale
    return contact_rate_hz(contact, gravity, rod, 2.0 * np.pi * stiff.frequency, bones)


def _group_contacts(
    rig: Rig, contact: ContactSetup | None, bones: np.ndarray, params: GroupParams
) -> GroupContacts | None:
    if contact is None:
        return None
    gravity = rig.gravity * float(np.max(np.abs(rig.gravity_factor[bones]), initial=1.0))
    return GroupContacts.of(
        contact,
        bones,
        params.driver,
        params.levels,
        rig.length[bones] * rig.world_scale,
        rig.rod_length[bones] * rig.world_scale,
        2.0 * np.pi * rig.frequency[bones],
        gravity,
        params.dt,
    )


def _group_params(
    rig: Rig,
    structure: ChainStructure,
    members: np.ndarray,
    dt: float,
    steps: int,
    scheme: str = RK4,
) -> GroupParams:
    bones = structure.bones[members]
    column = {int(m): k for k, m in enumerate(members)}
    count = members.size
    driver = np.array(
        [column[int(d)] if d >= 0 else count for d in structure.driver[members]], dtype=int
    )
    levels = structure.level[members]
    assert np.all(np.diff(levels) >= 0), "group columns go by dynamic depth"
    edges = np.searchsorted(levels, np.arange(int(levels.max()) + 2))
    w0 = 2.0 * np.pi * rig.frequency[bones]
    gravity = rig.gravity[:, None] * rig.gravity_factor[bones][None, :]  # world space
    return GroupParams(
        stiffness=(w0 * w0)[:, None],
        damping=(2.0 * rig.damping_ratio[bones] * w0)[:, None],
        pivot=(1.5 / (rig.rod_length[bones] * rig.world_scale))[:, None],
        gravity=gravity[:, :, None],
        driver=driver,
        levels=tuple(slice(int(a), int(b)) for a, b in itertools.pairwise(edges)),
        dt=dt,
        steps=steps,
        scheme=scheme,
        angle_limit=rig.angle_limit[bones],
        drag=rig.drag[bones],
        wind_factor=rig.wind_factor[bones] if rig.force_fields else None,
    )


def make_plan(rig: Rig, settings: KDSettings, contact: ContactSetup | None = None) -> KDPlan:
    """Chains, windows, rates and constants of a rig (checked: refuses what would not run);
    ``contact``: what collides with its bones. With colliders, the plan steps every window
    collider-free at the chains' own rates and screens it, and its ``touching`` plan (the
    substeps the contacts need) integrates again the windows that come near a collider."""
    rig.validate()
    if contact is not None and (not contact.colliders.count or not contact.colliding().any()):
        contact = None
    if contact is None:
        return _plan(rig, settings, None, screened=False)
    touching = _plan(rig, settings, contact, screened=False)
    return dataclasses.replace(_plan(rig, settings, contact, screened=True), touching=touching)


def _plan(rig: Rig, settings: KDSettings, contact: ContactSetup | None, screened: bool) -> KDPlan:
    """``make_plan``'s plan with the contacts integrated, or (``screened``) only screened."""
    structure = chain_structure(rig)
    geometry = rest_geometry(rig)
    chains = tuple(
        _chain_plan(rig, structure, c, settings, geometry, None if screened else contact)
        for c in range(structure.chain_count)
    )
    by_step: dict[tuple[int, float, str], list[np.ndarray]] = {}
    for c in chains:
        if c.steps:
            by_step.setdefault((c.steps, c.dt, c.scheme), []).append(c.members)
    groups = []
    for (steps, dt, scheme), parts in sorted(by_step.items()):
        members = np.sort(np.concatenate(parts))
        members = members[np.argsort(structure.level[members], kind="stable")]
        params = _group_params(rig, structure, members, dt, steps, scheme)
        touch = _group_contacts(rig, contact, structure.bones[members], params)
        if screened:
            groups.append(GroupPlan(members, params, None, touch))
        else:
            groups.append(GroupPlan(members, params, touch))
    levels = tuple(kinematics.bone_levels(rig))
    needed = kinematics.ancestors_mask(rig, structure.bones)
    return KDPlan(rig, settings, structure, chains, tuple(groups), levels, needed, contact)


def window_times(times: np.ndarray, steps: int, dt: float) -> np.ndarray:
    """Half-step sample times ``[S, 2 steps + 1]`` from each window's start to its end.

    Windows that start on the global half-step grid share their sample times exactly, so keys
    are sampled once for all of them.
    """
    if steps == 0:
        return times[:, None].copy()
    half = 0.5 * dt
    k = np.arange(0, 2 * steps + 1, dtype=float)
    grid = times / half - 2 * steps
    start = np.round(grid)
    on_grid = np.abs(grid - start) < 1e-7
    snapped = (start[:, None] + k[None, :]) * half
    free = (times - steps * dt)[:, None] + k[None, :] * half
    return np.where(on_grid[:, None], snapped, free)


def _neighbours(flat: np.ndarray, count: int) -> np.ndarray:
    """Per sample (of ``count``), the samples 2 and 1 before and 1 and 2 after it in the
    windows ``flat`` [S, m] that hold it; a sample's own index where it has none."""
    out = np.tile(np.arange(count), (4, 1))
    for row, shift in ((0, -2), (1, -1), (2, 1), (3, 2)):
        if shift < 0:
            out[row, flat[:, -shift:]] = flat[:, :shift]
        else:
            out[row, flat[:, :-shift]] = flat[:, shift:]
    return out


@dataclass
class SharedPrefix:
    """What every variant of a trajectory has in common: its keys before ``until`` (seconds).

    The solver's variants differ only inside the bells, so the steps of a window whose samples
    (and their neighbours, which the keyed rates read) lie before the bells are the same for
    all of them, and for every batch of the same base trajectory. They are integrated once, for
    the first variant of the first batch, and kept here per query times; each batch integrates
    only the rest. The result is bitwise that of whole windows (integrator.integrate).
    """

    until: float
    # per (group, steps shared, query times): the state after them and, for a screening group,
    # which windows came near a collider in them
    states: dict[tuple[int, int, bytes], tuple[np.ndarray, np.ndarray | None]] = field(
        default_factory=dict
    )

    def steps(self, grid: np.ndarray, steps: int) -> int:
        """Steps every window of ``grid`` [S, 2 steps + 1] (sample times) can share: rows
        ``2 k`` to ``2 k + 4`` of step k's end (its rates read two samples on) before ``until``."""
        before = int(np.min(np.sum(grid < self.until, axis=1)))
        return int(np.clip((before - 5) // 2, 0, steps))


def evaluate_plan(
    plan: KDPlan,
    sampler: VariantSampler,
    variant: np.ndarray,
    times: np.ndarray,
    prefix: SharedPrefix | None = None,
) -> KDPose:
    """KD poses for query ``s`` at ``times[s]`` on trajectory variant ``variant[s]``; with a
    ``prefix``, the variants are the same before its time (see SharedPrefix). With colliders,
    the chains whose collider-free windows come near one are integrated again with them."""
    times = np.asarray(times, dtype=float)
    variant = np.asarray(variant, dtype=int)
    if not np.all(np.isfinite(times)):
        raise RigError("Query times must be finite")
    run = _run(plan, sampler, variant, times, prefix)
    if run.near is not None and run.near.any():
        _integrate_near(plan, sampler, variant, times, run)
    return _final_pose(plan, run.local_q, run.local_t, run.sample, run.state, times, run.placement)


@dataclass
class _Run:
    """One pass over a batch of windows: the keyed local pose of every sample, each query's
    own sample, the placement, the simulated world rotations [4, S, count] and, when screened,
    which chains [S, chains] came near a collider."""

    local_q: np.ndarray
    local_t: np.ndarray
    sample: np.ndarray
    placement: Placement
    state: np.ndarray
    near: np.ndarray | None


def _integrate_near(
    plan: KDPlan, sampler: VariantSampler, variant: np.ndarray, times: np.ndarray, run: _Run
) -> None:
    """Replace, in ``run``, the chains of the windows that came near a collider by their
    motion with the contacts (``plan.touching``): one pass, of those chains, for every window
    with one of them near (an integration's cost is its steps' fixed overhead and its windows'
    bones)."""
    assert plan.touching is not None and run.near is not None
    rows = np.flatnonzero(run.near.any(axis=1))
    chains = np.flatnonzero(run.near[rows].any(axis=0))
    touching = _chains_only(plan.touching, chains)
    again = _run(touching, sampler, variant[rows], times[rows], None).state
    quaternion = np.arange(4)
    for chain in chains:
        hit = np.flatnonzero(run.near[rows, chain])
        members = plan.structure.members(int(chain))
        run.state[np.ix_(quaternion, rows[hit], members)] = again[np.ix_(quaternion, hit, members)]


def _chains_only(plan: KDPlan, chains: np.ndarray) -> KDPlan:
    """``plan`` stepping only ``chains`` (the chains are independent: the others' windows need
    not run again; each chain's columns are elementwise, so its bits are the same)."""
    if len(chains) == plan.structure.chain_count:
        return plan
    groups = []
    for g in plan.groups:
        members = g.members[np.isin(plan.structure.chain[g.members], chains)]
        if not members.size:
            continue
        p = g.params
        params = _group_params(plan.rig, plan.structure, members, p.dt, p.steps, p.scheme)
        bones = plan.structure.bones[members]
        touch = _group_contacts(plan.rig, plan.contact, bones, params)
        groups.append(GroupPlan(members, params, touch))
    return dataclasses.replace(plan, groups=tuple(groups))


def _run(
    plan: KDPlan,
    sampler: VariantSampler,
    variant: np.ndarray,
    times: np.ndarray,
    prefix: SharedPrefix | None,
) -> _Run:
    grids = [window_times(times, g.params.steps, g.params.dt) for g in plan.groups]
    every = np.concatenate([times[:, None], *grids], axis=1)
    unique, inverse = np.unique(every, return_inverse=True)
    inverse = inverse.reshape(every.shape)
    samples = sampler(unique)
    rot = np.asarray(samples.rotation, float)
    loc = np.asarray(samples.location, float)
    if not (np.all(np.isfinite(rot)) and np.all(np.isfinite(loc))):
        raise RigError("The keyed motion has NaN or infinite values")
    variants, j_count = rot.shape[0], rot.shape[1]
    local_q = qnormalize(to_cm(rot.reshape(variants * j_count, -1, 4)))
    local_t = to_cm(loc.reshape(variants * j_count, -1, 3))
    placement = _placement(plan.rig, samples, variants, j_count)
    keyed_settings = _keyed_settings(plan.rig, samples, variants, j_count)
    flat_all = variant[:, None] * j_count + inverse
    state = np.empty((4, len(times), plan.structure.count))
    screened = any(g.screen is not None for g in plan.groups)
    near = np.zeros((len(times), plan.structure.chain_count), bool) if screened else None
    if plan.groups:
        arm_q, arm_p = kinematics.forward_kinematics(
            plan.rig, list(plan.levels), local_q, local_t, plan.needed
        )
        world_q, world_p = placement.to_world(arm_q, arm_p)
        colliders = None
        if plan.contact is not None:
            colliders = plan.contact.colliders.at(unique)
        column = 1
        for index, (group, grid) in enumerate(zip(plan.groups, grids, strict=True)):
            flat = flat_all[:, column : column + grid.shape[1]]
            column += grid.shape[1]
            shared = None
            if prefix is not None:
                count = prefix.steps(grid, group.params.steps)
                if count > 0:
                    shared = (prefix, index, count, times)
            rotations, marked = _simulate_group(
                plan,
                group,
                world_q,
                world_p,
                flat,
                keyed_settings,
                colliders,
                unique.size,
                shared,
                np.tile(unique, variants),
            )
            state[:, :, group.members] = rotations
            if marked is not None and near is not None:
                chain = plan.structure.chain[group.members[group.screen.columns]]
                for c in np.unique(chain):
                    near[:, c] |= np.any(marked[chain == c], axis=0)
    return _Run(local_q, local_t, flat_all[:, 0], placement, state, near)


@dataclass(frozen=True)
class Placement:
    """The armature object's world placement per sample, component-major: rotation [4, N],
    location [3, N], and the (constant, uniform) scale. The simulation runs in world space."""

    rotation: np.ndarray
    location: np.ndarray
    scale: float

    def to_world(self, q: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Armature-space rotations [4, N, B] and points [3, N, B] in world space."""
        rot = np.empty_like(q)
        rot[...] = self.rotation[:, :, None]
        world_p = qrot(rot[:, :, : p.shape[2]], p)
        world_p *= self.scale
        world_p += self.location[:, :, None]
        return qmul(rot, q), world_p

    def take(self, samples: np.ndarray) -> Placement:
        return Placement(
            self.rotation.take(samples, axis=1), self.location.take(samples, axis=1), self.scale
        )


def _keyed_settings(rig: Rig, samples: PoseSamples, variants: int, count: int) -> np.ndarray | None:
    """Keyed dynamics settings as the integrator's constants per sample, component-major
    [3, N, B]: w0^2, 2 zeta w0 and the gravity factor (None when nothing is keyed)."""
    if samples.dynamics is None:
        return None
    values = np.asarray(samples.dynamics, float)
    values = np.broadcast_to(values, (variants, count, *values.shape[-2:]))
    values = values.reshape(variants * count, -1, 3)
    check_keyed_settings(rig, values)
    w0 = 2.0 * np.pi * values[..., 0]
    out = np.empty((3, *w0.shape))
    np.multiply(w0, w0, out=out[0])
    np.multiply(2.0 * values[..., 1], w0, out=out[1])
    out[2] = values[..., 2]
    return out


def _placement(rig: Rig, samples: PoseSamples, variants: int, count: int) -> Placement:
    """Per-sample placement from the samples' object motion, or the rig's fixed one."""
    if samples.object_rotation is None:
        rotation = np.broadcast_to(rig.world_rotation, (variants * count, 4))
        location = np.broadcast_to(rig.world_translation, (variants * count, 3))
    else:
        rotation = np.broadcast_to(
            np.asarray(samples.object_rotation, float), (variants, count, 4)
        ).reshape(-1, 4)
        location = np.broadcast_to(
            np.asarray(samples.object_location, float), (variants, count, 3)
        ).reshape(-1, 3)
        if not (np.all(np.isfinite(rotation)) and np.all(np.isfinite(location))):
            raise RigError("The armature object's motion has NaN or infinite values")
        rotation = rotation / np.linalg.norm(rotation, axis=-1, keepdims=True)
    return Placement(to_cm(rotation), to_cm(location), rig.world_scale)


def _simulate_group(
    plan: KDPlan,
    group: GroupPlan,
    world_q: np.ndarray,
    world_p: np.ndarray,
    flat: np.ndarray,
    keyed_settings: np.ndarray | None,
    colliders: tuple[np.ndarray, np.ndarray] | None = None,
    times: int = 0,
    shared: tuple[SharedPrefix, int, int, np.ndarray] | None = None,
    sample_times: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """World rotations [4, S, D] of the group's bones at the end of each window and, when the
    group screens, which windows each colliding column [K, S] came near a collider in
    (``colliders``: their features and velocities at each of the ``times`` sample times; the
    force fields' air, when any, at each bone's keyed midpoint and each of the
    ``sample_times``); with ``shared`` (the prefix, the group's index, the steps shared, the
    query times) the first steps come from the prefix's states, integrated on a miss for the
    first window of each query time."""
    used, local = np.unique(flat, return_inverse=True)
    local = local.reshape(flat.shape)
    half = 0.5 * group.params.dt
    kin = kinematics.driver_frames(
        plan.structure,
        group.members,
        world_q.take(used, axis=1),
        world_p.take(used, axis=1),
        None if keyed_settings is None else keyed_settings.take(used, axis=1),
    )
    if group.params.wind_factor is not None:
        kin = np.concatenate([kin, _air(plan, group, world_q, world_p, used, sample_times)])
    kinematics.central_rates(kin, _neighbours(local, used.size), half)
    edges = kinematics.edge_rates(kin, local, half)
    bones = plan.structure.bones[group.members]
    bone_q = world_q.take(used, axis=1).take(bones, axis=2)
    q0 = bone_q.take(local[:, 0], axis=1)
    w0 = kinematics.start_velocity(bone_q, local, half)
    model = group.contacts if group.screen is None else group.screen
    at = None
    if model is not None and colliders is not None:
        at_time = used % times
        at = (colliders[0].take(at_time, axis=2), colliders[1].take(at_time, axis=2))

    def touch() -> tuple[GroupContacts | Screen, np.ndarray, np.ndarray] | None:
        if at is None or model is None:
            return None
        if group.screen is None:
            return (model, *at)
        assert plan.contact is not None
        return (Screen(model, used.size, plan.contact.contact_speed), *at)

    def marked(touched: tuple | None, starts: np.ndarray) -> np.ndarray | None:
        if touched is None or group.screen is None:
            return None
        return touched[0].windows(starts)

    block = group.block_integrator
    if shared is None:
        whole = touch()
        rotations = integrate(group.params, kin, edges, local, q0, w0, whole, block)
        return rotations, marked(whole, local[:, 0])
    prefix, index, count, query_times = shared
    unique, first, query = np.unique(query_times, return_index=True, return_inverse=True)
    key = (index, count, unique.tobytes())
    moving = moving_heads(group.params, kin, edges)
    kept = prefix.states.get(key)
    if kept is None:
        early = touch()
        start = integrate(
            group.params,
            kin,
            edges[..., first, :],
            local[first],
            q0[:, first],
            w0[:, first],
            early,
            block,
            (0, count),
            moving,
        )
        kept = (start, marked(early, local[first, 0]))
        prefix.states[key] = kept
    start, early_near = kept
    start = start[:, query.ravel()]
    late = touch()
    rotations = integrate(
        group.params,
        kin,
        edges,
        local,
        start[0:4],
        start[4:7],
        late,
        block,
        (count, group.params.steps),
        moving,
    )[0:4]
    near = marked(late, local[:, 0])
    if near is not None and early_near is not None:
        near |= early_near[:, query.ravel()]
    return rotations, near


def _air(
    plan: KDPlan,
    group: GroupPlan,
    world_q: np.ndarray,
    world_p: np.ndarray,
    used: np.ndarray,
    sample_times: np.ndarray,
) -> np.ndarray:
    """The fields' push and drag rate [4, N, D] at the keyed midpoints of the group's bones."""
    bones = plan.structure.bones[group.members]
    half_rod = 0.5 * plan.rig.rod_length[bones] * plan.rig.world_scale
    q = world_q.take(used, axis=1).take(bones, axis=2)
    mid = world_p.take(used, axis=1).take(bones, axis=2) + qaxis_y(q) * half_rod
    return air_rows(plan.rig.force_fields, mid, sample_times.take(used))


def _final_pose(
    plan: KDPlan,
    local_q: np.ndarray,
    local_t: np.ndarray,
    sample: np.ndarray,
    state: np.ndarray,
    times: np.ndarray,
    placement: Placement,
) -> KDPose:
    """Forward kinematics at the query times, dynamic bones taken from the simulated (world)
    state; the pose is in armature space, with the placement at each query time."""
    rig = plan.rig
    s_count, b_count = len(sample), rig.bone_count
    at = placement.take(sample)
    simulated = np.zeros(b_count, dtype=bool)
    for g in plan.groups:
        simulated[plan.structure.bones[g.members]] = True
    state_col = np.full(b_count, -1)
    state_col[plan.structure.bones] = np.arange(plan.structure.count)
    if simulated.any():
        inv = np.empty((4, s_count, plan.structure.count))
        inv[...] = qconj(at.rotation)[:, :, None]
        state = qmul(inv, state)  # world to armature
    lq = local_q.take(sample, axis=1)
    lt = local_t.take(sample, axis=1)
    rot = np.empty((4, s_count, b_count))
    local = np.empty((4, s_count, b_count))
    head = np.empty((3, s_count, b_count))
    for depth, bones in enumerate(plan.levels):
        rest_q = np.empty((4, s_count, bones.size))
        rest_q[...] = rig.rest_rotation[bones].T[:, None, :]
        offset = kinematics.head_offsets(rig, bones, rest_q, lt.take(bones, axis=2))
        if depth == 0:
            base = rest_q
            head[:, :, bones] = offset
        else:
            parent_q = rot.take(rig.parents[bones], axis=2)
            base = qmul(parent_q, rest_q)
            head[:, :, bones] = head.take(rig.parents[bones], axis=2) + qrot(parent_q, offset)
        dyn = simulated[bones]
        kin_at, dyn_at = np.flatnonzero(~dyn), np.flatnonzero(dyn)
        if kin_at.size:
            keyed = lq.take(bones[kin_at], axis=2)
            local[:, :, bones[kin_at]] = keyed
            rot[:, :, bones[kin_at]] = qmul(base.take(kin_at, axis=2), keyed)
        if dyn_at.size:
            q = state.take(state_col[bones[dyn_at]], axis=2)
            rot[:, :, bones[dyn_at]] = q
            local[:, :, bones[dyn_at]] = qnormalize(qmul(qconj(base.take(dyn_at, axis=2)), q))
    tail = head + qaxis_y(rot) * rig.length[None, None, :]
    return KDPose(
        times,
        to_aos(rot),
        to_aos(head),
        to_aos(tail),
        to_aos(local),
        to_aos(at.rotation),
        to_aos(at.location),
        at.scale,
    )


class KDSimulator:
    """Evaluates the KD state of a rig for a trajectory at any set of times (a plan made once,
    plus the count of window simulations run, which the solver reports)."""

    def __init__(self, rig: Rig, settings: KDSettings, contact: ContactSetup | None = None) -> None:
        self.plan = make_plan(rig, settings, contact)
        self.simulations_run = 0
        self._count_lock = threading.Lock()
        self._kinematic: KDSimulator | None = None

    @property
    def rig(self) -> Rig:
        return self.plan.rig

    @property
    def settings(self) -> KDSettings:
        return self.plan.settings

    @property
    def window(self) -> float:
        """The longest chain window (seconds): how far back a KD frame reads the keys."""
        return self.plan.max_window

    def kinematic(self) -> KDSimulator:
        """A simulator of the same rig with no window: the keyed pose (made once)."""
        if self._kinematic is None:
            self._kinematic = self if self.window == 0.0 else KDSimulator(self.rig, KDSettings(0.0))
        return self._kinematic

    def evaluate(
        self, trajectory: Trajectory, times: np.ndarray, workers: int | None = None
    ) -> KDPose:
        """KD pose at every time in ``times`` (seconds).

        Long batches are split over ``workers`` threads (default: one per core, two at most):
        numpy releases the GIL in its loops, and every window is independent, so the result is
        bitwise the same as one batch. The keys are sampled in the calling thread, once, unless
        the trajectory says it is ``thread_safe`` (with colliders, one thread unless it is).
        """
        times = np.atleast_1d(np.asarray(times, dtype=float))
        if workers is None:
            workers = min(2, os.cpu_count() or 1) if len(times) >= PARALLEL_MIN_TIMES else 1
        workers = max(1, min(workers, len(times)))
        thread_safe = getattr(trajectory, "thread_safe", False)
        if self.plan.touching is not None and not thread_safe:
            workers = 1  # a window near a collider samples the keys again, at the contacts' rate
        if workers == 1:
            return self.evaluate_variants(_single(trajectory), np.zeros(len(times), int), times)
        if thread_safe:
            sampler = _single(trajectory)
        else:
            needed = _sample_times(self.plan, times)
            samples = trajectory.sample(needed)

            def sampler(t: np.ndarray) -> PoseSamples:
                idx = np.searchsorted(needed, t)
                obj_rot, obj_loc = samples.object_rotation, samples.object_location
                return PoseSamples(
                    samples.rotation[idx][None],
                    samples.location[idx][None],
                    None if obj_rot is None else np.asarray(obj_rot)[idx],
                    None if obj_loc is None else np.asarray(obj_loc)[idx],
                )

        chunks = np.array_split(np.arange(len(times)), workers)
        with ThreadPoolExecutor(workers) as pool:
            parts = list(
                pool.map(
                    lambda c: self.evaluate_variants(
                        sampler, np.zeros(len(c), dtype=int), times[c]
                    ),
                    chunks,
                )
            )
        return KDPose(
            times,
            *(
                np.concatenate([getattr(p, name) for p in parts])
                for name in (
                    "rotation",
                    "head",
                    "tail",
                    "local_rotation",
                    "object_rotation",
                    "object_location",
                )
            ),
            parts[0].object_scale,
        )

    def evaluate_variants(
        self,
        sampler: VariantSampler,
        variant: np.ndarray,
        times: np.ndarray,
        prefix: SharedPrefix | None = None,
    ) -> KDPose:
        """KD poses for query ``s`` at ``times[s]`` on trajectory variant ``variant[s]``
        (``prefix``: what the variants share, see SharedPrefix)."""
        with self._count_lock:
            self.simulations_run += len(np.atleast_1d(times))
        return evaluate_plan(self.plan, sampler, variant, times, prefix)


def _sample_times(plan: KDPlan, times: np.ndarray) -> np.ndarray:
    """Every sample time a batch at ``times`` reads (without colliders)."""
    grids = [window_times(times, g.params.steps, g.params.dt) for g in plan.groups]
    return np.unique(np.concatenate([times[:, None], *grids], axis=1))


def _single(trajectory: Trajectory) -> VariantSampler:
    def sampler(t: np.ndarray) -> PoseSamples:
        s = trajectory.sample(t)
        return s.with_pose(np.asarray(s.rotation)[None], np.asarray(s.location)[None])

    return sampler
