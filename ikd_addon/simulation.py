"""Kinodynamics: the dynamic pose at time t is a short simulation over the window [t - W, t].

Every query time gets its own window simulation started from the kinematic state at ``t - W``,
so the result depends only on the keys inside that window (history-free). All windows of a call,
and all trajectory variants the solver asks for, run as one numpy batch; dynamic bones update
together at each substep, each driven by its nearest dynamic ancestor's state at that substep.

Physics per dynamic bone (a rigid rod pivoting about its moving head, see docs/physics.md)::

    alpha = -w0^2 theta - 2 zeta w0 (omega - omega*) + 3 / (2 l) * u x (g_f g - a_head)

integrated with substeps set in seconds: symplectic in the spring (no numerical damping, so the
decay is the animator's damping ratio) and implicit in the damper.

This module prepares the kinematic data of a batch (per-sample target frames, their angular
velocities, pivot accelerations and the initial states, vectorised over bones one tree level
at a time) and hands the substep loop to ``kernel.py``. Passive bones (the same keys at every
sample, as hair or tail chains usually are) get their local frames computed once: identical
inputs give identical outputs, so this changes no bit.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from . import kernel
from .kernel import KernelInput, KernelParams
from .rig import Rig, RigError
from .rotations import (
    qaxis_y,
    qconj,
    qlog,
    qmul,
    qmul_conj,
    qnormalize,
    qrot,
    to_aos,
    to_cm,
)
from .trajectory import PoseSamples, Trajectory

# Highest spring rate per substep (w0 * dt) the integrator is trusted with.
MAX_STIFFNESS_PER_SUBSTEP = 1.0

# Batches at least this long are split over threads.
PARALLEL_MIN_TIMES = 64

VariantSampler = Callable[[np.ndarray], PoseSamples]
"""times [J] -> PoseSamples with rotation [P, J, B, 4] and location [P, J, B, 3]."""


@dataclass(frozen=True)
class KDSettings:
    """Window length and substep rate, both in seconds-based units."""

    window: float
    substep_hz: float = 240.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.window) and self.window >= 0.0):
            raise RigError("The window must be 0 or more seconds")
        if not (np.isfinite(self.substep_hz) and self.substep_hz > 0.0):
            raise RigError("The substep rate must be above 0 Hz")

    @property
    def substeps(self) -> int:
        if self.window == 0.0:
            return 0
        return max(1, math.ceil(self.window * self.substep_hz - 1e-9))

    @property
    def dt(self) -> float:
        n = self.substeps
        return self.window / n if n else 0.0


@dataclass
class KDPose:
    """KD poses at the query times, armature space. Arrays are ``[Q, B, ...]``."""

    times: np.ndarray
    rotation: np.ndarray
    head: np.ndarray
    tail: np.ndarray
    local_rotation: np.ndarray


_CONSTANT_CHECK_MIN = 16384  # samples x bones from which passive bones are computed once


def _constant_bones(samples: np.ndarray) -> np.ndarray:
    """Mask of bones whose samples ``[P, J, B, k]`` are bitwise the same at every (P, J):
    compared as bit patterns, so -0.0 and 0.0 differ."""
    a = np.ascontiguousarray(samples, dtype=float)
    bits = a.reshape(-1, a.shape[-2] * a.shape[-1]).view(np.int64)
    return np.all(bits == bits[:1], axis=0).reshape(a.shape[-2], a.shape[-1]).all(axis=1)


def _expand(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``a`` broadcast to ``shape`` as a contiguous array: numpy runs an operation with a
    broadcast operand one last-axis row at a time, which is slow for short rows."""
    out = np.empty(shape)
    out[...] = a
    return out


def _head_offsets(rest_offset: np.ndarray, rest_q: np.ndarray, local_t: np.ndarray
                  ) -> np.ndarray:
    """Heads in the parents' frames, ``rest_offset + rest_q v`` for the keyed locations
    ``v [3, T, b]``.

    Without location keys (every ``v`` is +-0) the rotated vector is +-0 too, and adding it
    leaves a rest offset bit for bit unchanged unless the offset has a -0.0 component: then the
    rotation is skipped (most rigs have no location keys but the root's).
    """
    base = rest_offset.T[:, None, :]
    if not local_t.any() and not np.signbit(rest_offset[rest_offset == 0.0]).any():
        return _expand(base, local_t.shape)
    return _expand(base, local_t.shape) + qrot(rest_q, local_t)


def recommended_window(frequency: float, damping_ratio: float) -> float:
    """Shortest window (seconds) that keeps the window-start echo small: 3 / (zeta * w0)."""
    return 3.0 / (max(damping_ratio, 1e-3) * 2.0 * math.pi * frequency)


class KDSimulator:
    """Evaluates the KD state of a rig for a trajectory at any set of times."""

    def __init__(self, rig: Rig, settings: KDSettings) -> None:
        rig.validate()
        self.rig = rig
        self.settings = settings
        self.simulations_run = 0
        self._count_lock = threading.Lock()
        self._kinematic: KDSimulator | None = None
        dyn = np.flatnonzero(rig.dynamic)
        w0 = 2.0 * math.pi * rig.frequency[dyn]
        if settings.substeps and dyn.size:
            worst = float(np.max(w0)) * settings.dt
            if worst > MAX_STIFFNESS_PER_SUBSTEP:
                bone = rig.names[int(dyn[int(np.argmax(w0))])]
                limit = MAX_STIFFNESS_PER_SUBSTEP / (2.0 * math.pi * settings.dt)
                raise RigError(
                    f"Bone '{bone}' is too stiff for the substep rate: frequency "
                    f"{rig.frequency[dyn].max():.1f} Hz needs at most {limit:.1f} Hz at "
                    f"{settings.substep_hz:.0f} substeps per second (raise the substep rate)"
                )
        self._dyn = dyn
        self._dyn_pos = {int(b): k for k, b in enumerate(dyn)}
        self._drivers = self._find_drivers()
        dt = settings.dt
        k = w0 * w0
        c = 2.0 * rig.damping_ratio[dyn] * w0
        inv = 1.0 / (1.0 + dt * c)
        g = rig.gravity_in_armature()
        drivers = np.array([drv for drv, _ in self._drivers], dtype=int)
        # The kernel orders dynamic bones with a kinematic driver first (their frame is a world
        # pose), then those with a dynamic driver (their frame is composed from the keyed bones
        # below the driver), so per-sample frames are assembled from two blocks.
        self._root_driven = np.flatnonzero(drivers < 0)
        self._driven = np.flatnonzero(drivers >= 0)
        order = np.concatenate([self._root_driven, self._driven])
        self._rank = np.empty(dyn.size, dtype=int)
        self._rank[order] = np.arange(dyn.size)
        self._order = order
        self._params = KernelParams(
            drivers=np.where(drivers[order] >= 0, self._rank[drivers[order]], -1),
            c_keep=inv[order],
            c_theta=(dt * k * inv)[order],
            c_target=(dt * c * inv)[order],
            c_force=(dt * inv)[order],
            c_pivot=1.5 / rig.rod_length[dyn][order],
            gravity=(g[:, None] * rig.gravity_factor[dyn][None, :])[:, order],
            dt=dt,
        )
        # Bones by tree depth; the kinematic ancestors of kinematically driven bones (their world
        # pose at every sample); the paths of dynamically driven bones; and all bones the setup
        # needs local frames of (both groups; they never overlap).
        self._levels = self._depth_levels()
        self._world_bones = self._ancestor_closure(dyn[self._root_driven])
        self._world_list = np.flatnonzero(self._world_bones)
        self._world_col = np.full(rig.bone_count, -1)
        self._world_col[self._world_list] = np.arange(self._world_list.size)
        self._rooted_cols = self._world_col[dyn[self._root_driven]]
        self._path_steps = self._group_paths()
        needed = self._world_bones.copy()
        for drv, path in self._drivers:
            if drv >= 0:
                needed[path] = True
        self._frame_bones = np.flatnonzero(needed)
        self._frame_col = np.full(rig.bone_count, -1)
        self._frame_col[self._frame_bones] = np.arange(self._frame_bones.size)
        # Per kernel bone: the bones whose keys its frame depends on.
        self._frame_deps = [
            np.flatnonzero(self._ancestor_closure(dyn[d:d + 1])) if self._drivers[d][0] < 0
            else np.array(self._drivers[d][1]) for d in order]
        self._local_groups = ([self._world_list] if self._root_driven.size else []) + [
            bones for _, bones in self._path_steps]
        self._local_all = (np.concatenate(self._local_groups) if self._local_groups
                           else np.zeros(0, dtype=int))
        self._fk_all = self._fk_plan(needed, self._frame_col)
        self._fk_world = self._fk_plan(self._world_bones, self._world_col)
        self._pose_plan = self._final_plan()

    # ---- structure ----

    def _find_drivers(self) -> list[tuple[int, list[int]]]:
        """Per dynamic bone: (index of its nearest dynamic ancestor in the dynamic list or -1,
        the bones from below that ancestor down to the bone itself)."""
        rig = self.rig
        out = []
        for b in self._dyn:
            path = [int(b)]
            p = int(rig.parents[b])
            while p >= 0 and not rig.dynamic[p]:
                path.append(p)
                p = int(rig.parents[p])
            if p < 0:
                out.append((-1, [int(b)]))
            else:
                out.append((self._dyn_pos[p], path[::-1]))
        return out

    def _depth_levels(self) -> list[np.ndarray]:
        """Bones grouped by tree depth (roots first): forward kinematics runs a level at a time."""
        depth = np.zeros(self.rig.bone_count, dtype=int)
        for b, p in enumerate(self.rig.parents):
            depth[b] = depth[p] + 1 if p >= 0 else 0
        top = int(depth.max()) + 1 if depth.size else 0
        return [np.flatnonzero(depth == k) for k in range(top)]

    def _ancestor_closure(self, bones: np.ndarray) -> np.ndarray:
        """Mask of ``bones`` and all their ancestors."""
        mask = np.zeros(self.rig.bone_count, dtype=bool)
        for b in bones:
            b = int(b)
            while b >= 0 and not mask[b]:
                mask[b] = True
                b = int(self.rig.parents[b])
        return mask

    def _fk_plan(self, needed: np.ndarray, col: np.ndarray
                 ) -> list[tuple[bool, np.ndarray, np.ndarray]]:
        """Per tree level with ``needed`` bones (ancestor-closed): (root level?, their columns,
        their parents' columns), columns by the map ``col``."""
        plan = []
        for depth, level in enumerate(self._levels):
            bones = level[needed[level]]
            if bones.size:
                parents = col[self.rig.parents[bones]] if depth else bones
                plan.append((depth == 0, col[bones], parents))
        return plan

    def _final_plan(self) -> list[tuple]:
        """Per tree level of the final pose: bones, parents, and the dynamic (positions in the
        level, bones, state columns) and kinematic (positions, bones) subsets."""
        plan = []
        for bones in self._levels:
            dynamic = self.rig.dynamic[bones]
            dyn_bones = bones[dynamic]
            plan.append((bones, self.rig.parents[bones], np.flatnonzero(dynamic), dyn_bones,
                         np.array([self._dyn_pos[int(b)] for b in dyn_bones], dtype=int),
                         np.flatnonzero(~dynamic), bones[~dynamic]))
        return plan

    def _group_paths(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Driven bones' paths step by step: (driven bones that have step k, their k-th bone)."""
        paths = [path for drv, path in self._drivers if drv >= 0]
        steps = []
        for k in range(max((len(p) for p in paths), default=0)):
            members = np.array([i for i, p in enumerate(paths) if len(p) > k], dtype=int)
            steps.append((members, np.array([paths[i][k] for i in members], dtype=int)))
        return steps

    # ---- public API ----

    def kinematic(self) -> KDSimulator:
        """A simulator of the same rig with no window: the keyed pose (made once)."""
        if self._kinematic is None:
            self._kinematic = self if self.settings.window == 0.0 else KDSimulator(
                self.rig, KDSettings(0.0))
        return self._kinematic

    def evaluate(self, trajectory: Trajectory, times: np.ndarray,
                 workers: int | None = None) -> KDPose:
        """KD pose at every time in ``times`` (seconds).

        Long batches are split over ``workers`` threads (default: one per core, two at most):
        numpy releases the GIL in its loops, and every window is independent, so the result is
        bitwise the same as one batch. The keys are sampled in the calling thread, once, unless
        the trajectory says it is ``thread_safe`` (sampling every time by itself, in numpy).
        """
        times = np.atleast_1d(np.asarray(times, dtype=float))
        if workers is None:
            workers = min(2, os.cpu_count() or 1) if len(times) >= PARALLEL_MIN_TIMES else 1
        workers = max(1, min(workers, len(times)))
        if workers == 1:

            def sampler(t: np.ndarray) -> PoseSamples:
                s = trajectory.sample(t)
                return PoseSamples(s.rotation[None], s.location[None])

            return self.evaluate_variants(sampler, np.zeros(len(times), dtype=int), times)
        if getattr(trajectory, "thread_safe", False):

            def cached(t: np.ndarray) -> PoseSamples:
                s = trajectory.sample(t)
                return PoseSamples(s.rotation[None], s.location[None])
        else:
            n, dt = self.settings.substeps, self.settings.dt
            needed = np.unique(self._window_times(times, n, dt))
            samples = trajectory.sample(needed)

            def cached(t: np.ndarray) -> PoseSamples:
                idx = np.searchsorted(needed, t)
                return PoseSamples(samples.rotation[idx][None], samples.location[idx][None])

        chunks = np.array_split(np.arange(len(times)), workers)
        with ThreadPoolExecutor(workers) as pool:
            parts = list(pool.map(lambda c: self.evaluate_variants(
                cached, np.zeros(len(c), dtype=int), times[c]), chunks))
        return KDPose(times, *(np.concatenate([getattr(p, name) for p in parts])
                               for name in ("rotation", "head", "tail", "local_rotation")))

    def evaluate_variants(
        self, sampler: VariantSampler, variant: np.ndarray, times: np.ndarray
    ) -> KDPose:
        """KD poses for query ``s`` at ``times[s]`` on trajectory variant ``variant[s]``."""
        times = np.asarray(times, dtype=float)
        variant = np.asarray(variant, dtype=int)
        if not np.all(np.isfinite(times)):
            raise RigError("Query times must be finite")
        n = self.settings.substeps
        dt = self.settings.dt
        sample_times = self._window_times(times, n, dt)
        unique, inverse = np.unique(sample_times, return_inverse=True)
        inverse = inverse.reshape(sample_times.shape)
        samples = sampler(unique)
        rot = np.asarray(samples.rotation, float)
        if not (np.all(np.isfinite(rot)) and np.all(np.isfinite(samples.location))):
            raise RigError("The keyed motion has NaN or infinite values")
        variants, j_count = rot.shape[0], rot.shape[1]
        local_q = qnormalize(to_cm(rot.reshape(variants * j_count, -1, 4)))
        local_t = to_cm(np.asarray(samples.location, float).reshape(variants * j_count, -1, 3))
        flat = variant[:, None] * j_count + inverse
        with self._count_lock:
            self.simulations_run += len(times)
        if n == 0 or self._dyn.size == 0:
            state = None
        else:
            # Passive bones only matter for big batches; for small ones the check costs more.
            if local_q[0].size > _CONSTANT_CHECK_MIN:
                const = _constant_bones(rot) & _constant_bones(samples.location)
            else:
                const = np.zeros(self.rig.bone_count, dtype=bool)
            state = self._simulate(local_q, local_t, const, flat, inverse, j_count, variants, n,
                                   dt)
        return self._final_pose(local_q, local_t, flat[:, -1], state, times)

    # ---- internals ----

    @staticmethod
    def _window_times(times: np.ndarray, n: int, dt: float) -> np.ndarray:
        """Substep times ``[S, n + 1]``, from the window start to the query time.

        Windows that start on the global substep grid share sample times exactly, so samples are
        taken once for all of them.
        """
        if n == 0:
            return times[:, None].copy()
        k = np.arange(0, n + 1, dtype=float)
        grid = times / dt - n
        start = np.round(grid)
        on_grid = np.abs(grid - start) < 1e-7
        snapped = (start[:, None] + k[None, :]) * dt
        free = (times - n * dt)[:, None] + k[None, :] * dt
        return np.where(on_grid[:, None], snapped, free)

    def _simulate(
        self,
        local_q: np.ndarray,
        local_t: np.ndarray,
        const: np.ndarray,
        flat: np.ndarray,
        inverse: np.ndarray,
        j_count: int,
        variants: int,
        n: int,
        dt: float,
    ) -> np.ndarray:
        """Dynamic bones' rotations ``[4, S, D]`` at the end of every window; ``const`` marks
        bones whose keys are the same at every sample."""
        count = local_q.shape[1]
        # Finite differences use only samples inside each window: backward differences, and
        # forward ones at the window start. Neighbours are found per unique time, so a value
        # never depends on which other windows share the batch.
        back = np.arange(j_count)
        fwd = np.arange(j_count)
        fwd2 = np.arange(j_count)
        back[inverse[:, 1:]] = inverse[:, :-1]
        fwd[inverse[:, :-1]] = inverse[:, 1:]
        if n >= 2:
            fwd2[inverse[:, :-2]] = inverse[:, 2:]
        offs = (np.arange(variants) * j_count)[:, None]
        back_flat = (offs + back[None, :]).ravel()
        fwd_flat = (offs + fwd[None, :]).ravel()
        fwd2_flat = (offs + fwd2[None, :]).ravel()
        has_back = back_flat != np.arange(count)
        has_fwd2 = fwd2_flat != np.arange(count)
        inv_dt2 = 1.0 / (dt * dt)
        # Kinematic frames in kernel order. Passive bones (no keys of their own) have the same
        # local pose at every sample: their local frames are computed once, bit-identical.
        d_count = self._dyn.size
        frame_q, frame_t, rooted_p, groups = self._frames(local_q, local_t, const)
        rooted = self._root_driven.size
        acc_kin = np.zeros((3, count, d_count))
        acc_kin_start = np.zeros((3, count, d_count))
        if rooted:
            p = rooted_p
            p_fwd = p.take(fwd_flat, axis=1)
            acc_kin[:, :, :rooted] = np.where(
                has_back[:, None], (p_fwd - 2.0 * p + p.take(back_flat, axis=1)) * inv_dt2, 0.0)
            acc_kin_start[:, :, :rooted] = np.where(
                has_fwd2[:, None], (p.take(fwd2_flat, axis=1) - 2.0 * p_fwd + p) * inv_dt2, 0.0)
        # Angular velocity of the target frame; a constant frame needs one sample.
        frame_w = np.empty((3, count, d_count))
        fixed = np.array([bool(const[deps].all()) for deps in self._frame_deps], dtype=bool)
        moving = np.flatnonzero(~fixed)
        if moving.size:
            fq = frame_q.take(moving, axis=2)
            frame_w[:, :, moving] = qlog(qmul_conj(fq, fq.take(back_flat, axis=1))) / dt
        if fixed.any():
            fq = frame_q[:, :1].take(np.flatnonzero(fixed), axis=2)
            frame_w[:, :, fixed] = qlog(qmul_conj(fq, fq)) / dt
        # Initial state: the kinematic pose and angular velocity at the window start.
        start = flat[:, 0]
        start_next = fwd_flat[start]
        third = fwd_flat[start_next]
        picked, where = np.unique(np.concatenate([start, start_next, third]), return_inverse=True)
        s_count = len(start)
        dyn_cols = self._frame_col[self._dyn[self._order]]
        off = np.empty((3, picked.size, self._frame_bones.size))
        bone_q = np.empty((4, picked.size, self._frame_bones.size))
        for bones, group_off, group_q in groups:
            cols = self._frame_col[bones]
            if group_off.shape[1] > 1:
                group_off, group_q = group_off.take(picked, axis=1), group_q.take(picked, axis=1)
            off[:, :, cols] = group_off
            bone_q[:, :, cols] = group_q
        world_q, world_p = self._compose(off, bone_q, self._fk_all)
        wq = world_q.take(dyn_cols, axis=2)
        p = world_p.take(dyn_cols, axis=2)
        at_start, at_next, at_third = (where[:s_count], where[s_count:2 * s_count],
                                       where[2 * s_count:])
        q0 = wq.take(at_start, axis=1)
        w0 = qlog(qmul_conj(wq.take(at_next, axis=1), q0)) / dt
        if n >= 2:
            acc0 = (p.take(at_third, axis=1) - 2.0 * p.take(at_next, axis=1)
                    + p.take(at_start, axis=1)) * inv_dt2
        else:
            acc0 = np.zeros((3, s_count, self._dyn.size))
        data = KernelInput(
            frame_q=frame_q, frame_w=frame_w, frame_t=frame_t, acc_kin=acc_kin,
            acc_kin_start=acc_kin_start, flat=flat, q0=q0, w0=w0, acc0=acc0)
        return kernel.run(self._params, data).take(self._rank, axis=2)

    def _frames(
        self, local_q: np.ndarray, local_t: np.ndarray, const: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, list[tuple]]:
        """Per sample and kernel bone: the spring's target frame relative to the driver
        ``[4, T, D]``, the pivot offset in it (None if no bone has a dynamic driver), the world
        head of kinematically driven bones (their pivot acceleration is its second difference),
        and the local frames computed on the way, as (bones, offsets, rotations)."""
        count = local_q.shape[1]
        d_count = self._dyn.size
        rooted = self._root_driven.size
        frame_q = np.empty((4, count, d_count))
        rooted_p = np.empty((3, count, 0))
        groups = self._group_frames(local_q, local_t, const)
        if rooted:
            _, off, bone_q = groups[0]
            world_q, world_p = self._compose(off, bone_q, self._fk_world)
            frame_q[:, :, :rooted] = world_q.take(self._rooted_cols, axis=2)
            rooted_p = world_p.take(self._rooted_cols, axis=2)
        if not self._path_steps:
            return frame_q, None, rooted_p, groups
        # Dynamic drivers: compose the keyed bones from below the driver down to the bone.
        t = q = None
        for (members, _), (_, off, bone_q) in zip(self._path_steps, groups[1 if rooted else 0:],
                                                  strict=True):
            if t is None:
                t, q = off.copy(), bone_q.copy()  # composed in place below; groups keep these
            else:
                if t.shape[1] < count:
                    t, q = _expand(t, off.shape[:1] + (count,) + t.shape[2:]), _expand(
                        q, (4, count) + q.shape[2:])
                q_m = q.take(members, axis=2)
                t[:, :, members] = t.take(members, axis=2) + qrot(q_m, off)
                q[:, :, members] = qmul(q_m, bone_q)
        frame_q[:, :, rooted:] = q
        frame_t = np.zeros((3, count, d_count))
        frame_t[:, :, rooted:] = t
        return frame_q, frame_t, rooted_p, groups

    def _group_frames(
        self, local_q: np.ndarray, local_t: np.ndarray, const: np.ndarray
    ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Local frames (bones, offsets, rotations) of the world group (if any) and of each
        path step. Without passive bones they are one computation (fewer numpy calls)."""
        groups = self._local_groups
        every = self._local_all
        if const[every].any():
            return [(bones, *self._local_frames(local_q, local_t, bones, const,
                                                full=k == 0 and self._root_driven.size > 0))
                    for k, bones in enumerate(groups)]
        off, bone_q = self._bone_frames(local_q.take(every, axis=2),
                                        local_t.take(every, axis=2), every)
        out, start = [], 0
        for bones in groups:
            cols = slice(start, start + bones.size)
            out.append((bones, off[:, :, cols], bone_q[:, :, cols]))
            start += bones.size
        return out

    def _local_frames(
        self, local_q: np.ndarray, local_t: np.ndarray, bones: np.ndarray, const: np.ndarray,
        full: bool = False,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Head offsets ``[3, T, b]`` and rotations ``[4, T, b]`` of ``bones`` in their parents'
        frames, from the local keys of all bones ``[4|3, T, B]``.

        Bones with the same keys at every sample (``const``) are computed from the first
        sample only (bit-identical); if all of them are, the sample axis has length 1 unless
        ``full``.
        """
        same = const[bones]
        if same.all() and not full:
            return self._bone_frames(local_q[:, :1].take(bones, axis=2),
                                     local_t[:, :1].take(bones, axis=2), bones)
        if not same.any():
            return self._bone_frames(local_q.take(bones, axis=2), local_t.take(bones, axis=2),
                                     bones)
        count = local_q.shape[1]
        off = np.empty((3, count, bones.size))
        bone_q = np.empty((4, count, bones.size))
        for cols, samples in ((np.flatnonzero(~same), slice(None)),
                              (np.flatnonzero(same), slice(0, 1))):
            if cols.size:
                o, q = self._bone_frames(local_q[:, samples].take(bones[cols], axis=2),
                                         local_t[:, samples].take(bones[cols], axis=2),
                                         bones[cols])
                off[:, :, cols] = o
                bone_q[:, :, cols] = q
        return off, bone_q

    def _bone_frames(
        self, local_q: np.ndarray, local_t: np.ndarray, bones: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Head offsets and rotations of ``bones`` in their parents' frames from their keys."""
        rig = self.rig
        rest_q = _expand(rig.rest_rotation[bones].T[:, None, :], local_q.shape)
        off = _head_offsets(rig.rest_offset[bones], rest_q, local_t)
        return off, qmul(rest_q, local_q)

    def _compose(
        self, off: np.ndarray, bone_q: np.ndarray, plan: list[tuple[bool, np.ndarray, np.ndarray]]
    ) -> tuple[np.ndarray, np.ndarray]:
        """World (armature-space) rotations and heads from local frames, one tree depth at a
        time over the levels of ``plan`` (see ``_fk_plan``). Arrays are by setup column."""
        world_q = np.empty_like(bone_q)
        world_p = np.empty_like(off)
        for root, cols, parents in plan:
            if root:
                world_q[:, :, cols] = bone_q.take(cols, axis=2)
                world_p[:, :, cols] = off.take(cols, axis=2)
            else:
                parent_q = world_q.take(parents, axis=2)
                world_q[:, :, cols] = qmul(parent_q, bone_q.take(cols, axis=2))
                world_p[:, :, cols] = (world_p.take(parents, axis=2)
                                       + qrot(parent_q, off.take(cols, axis=2)))
        return world_q, world_p

    def _final_pose(
        self,
        local_q: np.ndarray,
        local_t: np.ndarray,
        sample: np.ndarray,
        state: np.ndarray | None,
        times: np.ndarray,
    ) -> KDPose:
        """Forward kinematics at the query times, with dynamic bones taken from the state."""
        rig = self.rig
        s_count = len(sample)
        b_count = rig.bone_count
        rot = np.empty((4, s_count, b_count))
        local = np.empty((4, s_count, b_count))
        head = np.empty((3, s_count, b_count))
        lq = local_q.take(sample, axis=1)
        rest_all = _expand(rig.rest_rotation.T[:, None, :], lq.shape)
        lt = local_t.take(sample, axis=1)
        off = _head_offsets(rig.rest_offset, rest_all, lt)
        for depth, (bones, parents, dyn_at, dyn_bones, dyn_cols, kin_at, kin_bones) in (
                enumerate(self._pose_plan)):
            rest_q = rest_all.take(bones, axis=2)
            if depth == 0:
                base_q = rest_q
                head[:, :, bones] = off.take(bones, axis=2)
            else:
                parent_q = rot.take(parents, axis=2)
                base_q = qmul(parent_q, rest_q)
                head[:, :, bones] = (head.take(parents, axis=2)
                                     + qrot(parent_q, off.take(bones, axis=2)))
            if state is None:  # no simulation: every bone follows its keys
                kin_bones, base_kin = bones, base_q
            else:
                base_kin = base_q.take(kin_at, axis=2)
                if dyn_bones.size:
                    q = state.take(dyn_cols, axis=2)
                    rot[:, :, dyn_bones] = q
                    base_dyn = base_q.take(dyn_at, axis=2)
                    local[:, :, dyn_bones] = qnormalize(qmul(qconj(base_dyn), q))
            if kin_bones.size:
                lq_kin = lq.take(kin_bones, axis=2)
                local[:, :, kin_bones] = lq_kin
                rot[:, :, kin_bones] = qmul(base_kin, lq_kin)
        y_axis = qaxis_y(rot)
        tail = head + y_axis * rig.length[None, None, :]
        return KDPose(times, to_aos(rot), to_aos(head), to_aos(tail), to_aos(local))
