"""Kinodynamics: the dynamic pose at time t is a short simulation over the window [t - W, t].

Every query time gets its own window simulation started from the kinematic state at ``t - W``,
so the result depends only on the keys inside that window (history-free). All windows of a call,
and all trajectory variants the solver asks for, run as one numpy batch; dynamic bones update
together at each substep, each driven by its nearest dynamic ancestor's state at that substep.

Physics per dynamic bone (a rigid rod pivoting about its moving head, see docs/physics.md)::

    alpha = -w0^2 theta - 2 zeta w0 (omega - omega*) + 3 / (2 l) * u x (g_f g - a_head)

integrated with substeps set in seconds: symplectic in the spring (no numerical damping, so the
decay is the animator's damping ratio) and implicit in the damper.
"""

from __future__ import annotations

import math
from collections.abc import Callable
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
        self._c_keep = inv
        self._c_theta = dt * k * inv
        self._c_target = dt * c * inv
        self._c_force = dt * inv
        self._c_pivot = 1.5 / np.where(rig.length[dyn] > 0, rig.length[dyn], 1.0)
        g = rig.gravity_in_armature()
        self._gravity = (g[:, None] * rig.gravity_factor[dyn][None, :])[:, None, :]
        drivers = np.array([drv for drv, _ in self._drivers], dtype=int)
        self._params = KernelParams(
            drivers=drivers, c_keep=self._c_keep, c_theta=self._c_theta,
            c_target=self._c_target, c_force=self._c_force, c_pivot=self._c_pivot,
            gravity=np.ascontiguousarray(self._gravity[:, 0, :]), dt=dt)
        self._levels = self._depth_levels()
        self._root_driven = np.flatnonzero(drivers < 0)
        self._driven = np.flatnonzero(drivers >= 0)
        self._world_bones = self._ancestor_closure(dyn[self._root_driven])
        self._path_steps = self._group_paths()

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
        """Bones grouped by tree depth (roots first), so FK runs one level at a time."""
        parents = self.rig.parents
        depth = np.zeros(self.rig.bone_count, dtype=int)
        for b, p in enumerate(parents):
            depth[b] = depth[p] + 1 if p >= 0 else 0
        return [np.flatnonzero(depth == k) for k in range(int(depth.max()) + 1)] if depth.size \
            else []

    def _ancestor_closure(self, bones: np.ndarray) -> np.ndarray:
        """Mask of ``bones`` and all their ancestors."""
        mask = np.zeros(self.rig.bone_count, dtype=bool)
        for b in bones:
            b = int(b)
            while b >= 0 and not mask[b]:
                mask[b] = True
                b = int(self.rig.parents[b])
        return mask

    def _group_paths(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Driven bones' paths, step by step: (which driven bones have a step k, their bone)."""
        paths = [path for drv, path in self._drivers if drv >= 0]
        steps = []
        for k in range(max((len(p) for p in paths), default=0)):
            members = np.array([i for i, p in enumerate(paths) if len(p) > k], dtype=int)
            steps.append((members, np.array([paths[i][k] for i in members], dtype=int)))
        return steps

    # ---- public API ----

    def evaluate(self, trajectory: Trajectory, times: np.ndarray) -> KDPose:
        """KD pose at every time in ``times`` (seconds)."""
        times = np.atleast_1d(np.asarray(times, dtype=float))

        def sampler(t: np.ndarray) -> PoseSamples:
            s = trajectory.sample(t)
            return PoseSamples(s.rotation[None], s.location[None])

        return self.evaluate_variants(sampler, np.zeros(len(times), dtype=int), times)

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
        self.simulations_run += len(times)
        if n == 0 or self._dyn.size == 0:
            state = None
        else:
            state = self._simulate(local_q, local_t, flat, inverse, j_count, variants, n, dt)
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
        flat: np.ndarray,
        inverse: np.ndarray,
        j_count: int,
        variants: int,
        n: int,
        dt: float,
    ) -> np.ndarray:
        """Dynamic bones' rotations ``[4, S, D]`` at the end of every window."""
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
        frame_q, frame_t, acc_kin, acc_kin_start = self._frames(
            local_q, local_t, back_flat, fwd_flat, fwd2_flat, has_back, has_fwd2, inv_dt2)
        frame_w = qlog(qmul_conj(frame_q, frame_q[:, back_flat])) / dt
        # Initial state: the kinematic pose and angular velocity at the window start.
        start = flat[:, 0]
        start_next = fwd_flat[start]
        third = fwd_flat[start_next]
        picked, where = np.unique(np.concatenate([start, start_next, third]), return_inverse=True)
        s_count = len(start)
        world_q, world_p = self._kinematic_fk(local_q[:, picked], local_t[:, picked], None)
        wq = world_q[:, :, self._dyn]
        p = world_p[:, :, self._dyn]
        at_start, at_next, at_third = (where[:s_count], where[s_count:2 * s_count],
                                       where[2 * s_count:])
        q0 = wq[:, at_start]
        w0 = qlog(qmul_conj(wq[:, at_next], q0)) / dt
        if n >= 2:
            acc0 = (p[:, at_third] - 2.0 * p[:, at_next] + p[:, at_start]) * inv_dt2
        else:
            acc0 = np.zeros((3, s_count, self._dyn.size))
        data = KernelInput(
            frame_q=frame_q, frame_w=frame_w, frame_t=frame_t, acc_kin=acc_kin,
            acc_kin_start=acc_kin_start, flat=flat, q0=q0, w0=w0, acc0=acc0)
        return kernel.run(self._params, data)

    def _frames(
        self,
        local_q: np.ndarray,
        local_t: np.ndarray,
        back: np.ndarray,
        fwd: np.ndarray,
        fwd2: np.ndarray,
        has_back: np.ndarray,
        has_fwd2: np.ndarray,
        inv_dt2: float,
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
        """Per sample and dynamic bone: the spring's target frame relative to the driver, the
        pivot offset in it (None if no bone has a dynamic driver) and the pivot acceleration of
        kinematic drivers (backward difference, and forward at a window start)."""
        count = local_q.shape[1]
        d_count = self._dyn.size
        frame_q = np.empty((4, count, d_count))
        acc_kin = np.zeros((3, count, d_count))
        acc_kin_start = np.zeros((3, count, d_count))
        rooted = self._root_driven
        if rooted.size:
            world_q, world_p = self._kinematic_fk(local_q, local_t, self._world_bones)
            bones = self._dyn[rooted]
            frame_q[:, :, rooted] = world_q[:, :, bones]
            p = world_p[:, :, bones]
            acc_kin[:, :, rooted] = np.where(
                has_back[:, None], (p[:, fwd] - 2.0 * p + p[:, back]) * inv_dt2, 0.0)
            acc_kin_start[:, :, rooted] = np.where(
                has_fwd2[:, None], (p[:, fwd2] - 2.0 * p[:, fwd] + p) * inv_dt2, 0.0)
        if not self._path_steps:
            return frame_q, None, acc_kin, acc_kin_start
        # Dynamic drivers: compose the keyed bones from below the driver down to the bone.
        t = q = None
        for members, bones in self._path_steps:
            off, bone_q = self._local_frames(local_q, local_t, bones)
            if t is None:
                t, q = off, bone_q
            else:
                t[:, :, members] = t[:, :, members] + qrot(q[:, :, members], off)
                q[:, :, members] = qmul(q[:, :, members], bone_q)
        frame_q[:, :, self._driven] = q
        frame_t = np.zeros((3, count, d_count))
        frame_t[:, :, self._driven] = t
        return frame_q, frame_t, acc_kin, acc_kin_start

    def _local_frames(
        self, local_q: np.ndarray, local_t: np.ndarray, bones: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Head offset and rotation of ``bones`` in their parents' frames, every sample."""
        rig = self.rig
        rest_q = rig.rest_rotation[bones].T[:, None, :]
        off = rig.rest_offset[bones].T[:, None, :] + qrot(rest_q, local_t[:, :, bones])
        return off, qmul(rest_q, local_q[:, :, bones])

    def _kinematic_fk(
        self, local_q: np.ndarray, local_t: np.ndarray, needed: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """World (armature-space) rotation and head of the ``needed`` bones (an ancestor-closed
        mask; None for all) at every sample, one tree depth at a time."""
        rig = self.rig
        count = local_q.shape[1]
        world_q = np.empty((4, count, rig.bone_count))
        world_p = np.empty((3, count, rig.bone_count))
        for depth, level in enumerate(self._levels):
            bones = level if needed is None else level[needed[level]]
            if not bones.size:
                continue
            off, bone_q = self._local_frames(local_q, local_t, bones)
            if depth == 0:
                world_q[:, :, bones] = bone_q
                world_p[:, :, bones] = off
            else:
                parents = rig.parents[bones]
                parent_q = world_q[:, :, parents]
                world_q[:, :, bones] = qmul(parent_q, bone_q)
                world_p[:, :, bones] = world_p[:, :, parents] + qrot(parent_q, off)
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
        lq = local_q[:, sample]
        lt = local_t[:, sample]
        for depth, bones in enumerate(self._levels):
            rest_q = np.broadcast_to(rig.rest_rotation[bones].T[:, None, :],
                                     (4, s_count, bones.size))
            off = rig.rest_offset[bones].T[:, None, :] + qrot(rest_q, lt[:, :, bones])
            if depth == 0:
                base_q = rest_q
                head[:, :, bones] = off
            else:
                parents = rig.parents[bones]
                parent_q = rot[:, :, parents]
                base_q = qmul(parent_q, rest_q)
                head[:, :, bones] = head[:, :, parents] + qrot(parent_q, off)
            dynamic = rig.dynamic[bones] if state is not None else np.zeros(bones.size, bool)
            if dynamic.any():
                dyn_bones = bones[dynamic]
                q = state[:, :, [self._dyn_pos[int(b)] for b in dyn_bones]]
                rot[:, :, dyn_bones] = q
                local[:, :, dyn_bones] = qnormalize(qmul(qconj(base_q[:, :, dynamic]), q))
            if not dynamic.all():
                kin = ~dynamic
                kin_bones = bones[kin]
                local[:, :, kin_bones] = lq[:, :, kin_bones]
                rot[:, :, kin_bones] = qmul(base_q[:, :, kin], lq[:, :, kin_bones])
        y_axis = qaxis_y(rot)
        tail = head + y_axis * rig.length[None, None, :]
        return KDPose(times, to_aos(rot), to_aos(head), to_aos(tail), to_aos(local))
