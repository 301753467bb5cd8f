"""The fast kernels agree bit for bit: small and big batches take different code paths (the
packed and the row form of the substep loop, gathered and per-row quaternion products), and the
history-free contract needs every path to perform the same IEEE operations."""

from __future__ import annotations

import numpy as np
import pytest

from ikd_addon import kernel, rotations
from ikd_addon.demo_rigs import chain_rig, punch_arm
from ikd_addon.rig import Rig
from ikd_addon.rotations import quat_from_rotvec
from ikd_addon.simulation import KDSettings, KDSimulator
from ikd_addon.trajectory import FunctionTrajectory, PoseSamples

pytestmark = pytest.mark.core


def bits(a: np.ndarray) -> bytes:
    """Exact bytes (so -0.0 and 0.0 differ, unlike array_equal)."""
    return np.ascontiguousarray(a).tobytes()


def mixed_rig() -> tuple[Rig, FunctionTrajectory]:
    """Keyed and passive bones, kinematic bones between dynamic ones, location keys."""
    rng = np.random.default_rng(3)
    parents = [-1, 0, 1, 2, 3, 4, 0, 6]
    dynamic = np.array([True, False, True, True, False, True, True, False])
    keyed = np.array([True, True, False, True, True, False, False, True])
    rig = Rig(
        names=tuple(f"b{i}" for i in range(8)), parents=np.array(parents),
        rest_rotation=quat_from_rotvec(rng.normal(0, 0.4, (8, 3))),
        rest_offset=rng.normal(0, 0.2, (8, 3)), length=np.full(8, 0.2), dynamic=dynamic,
        keyed=keyed, frequency=rng.uniform(2, 6, 8), damping_ratio=rng.uniform(0.1, 0.9, 8),
        gravity_factor=rng.uniform(0, 2, 8),
    )
    amp, freq = rng.normal(0, 0.8, (8, 3)), rng.uniform(0.3, 2, (8, 3))

    def motion(t: np.ndarray) -> PoseSamples:
        rv = amp * np.sin(2 * np.pi * freq * t[..., None, None]) * keyed[:, None]
        loc = np.zeros((*t.shape, 8, 3))
        loc[..., 1, :] = 0.05 * np.cos(3.0 * t)[..., None]
        return PoseSamples(quat_from_rotvec(rv), loc)

    return rig, FunctionTrajectory(8, motion)


def kernel_inputs(rig: Rig, trajectory: FunctionTrajectory, times: np.ndarray,
                  window: float) -> tuple[KDSimulator, list]:
    sim = KDSimulator(rig, KDSettings(window))
    captured = []
    run = kernel.run

    def capture(params: kernel.KernelParams, data: kernel.KernelInput) -> np.ndarray:
        captured.append((params, data))
        return run(params, data)

    kernel.run = capture
    try:
        sim.evaluate(trajectory, times)
    finally:
        kernel.run = run
    return sim, captured


@pytest.mark.parametrize("case", ["punch", "hand_only", "chain", "mixed"])
def test_packed_and_row_forms_are_bitwise_equal(case):
    if case in ("punch", "hand_only"):
        scene = punch_arm()
        rig, traj = scene.rig, scene.trajectory
        if case == "hand_only":  # no dynamic drivers: no pivot terms
            rig.dynamic = np.array([False, False, True])
    elif case == "chain":
        rig, traj = chain_rig(3, 4)
    else:
        rig, traj = mixed_rig()
    times = np.concatenate([np.arange(0, 30) / 24.0, [0.777, 0.1234]])
    _, captured = kernel_inputs(rig, traj, times, 0.21)
    params, data = captured[0]
    sims = np.arange(data.flat.shape[0])
    n = data.flat.shape[1] - 1
    packed = kernel._run_packed(params, data, sims, n)
    rows = kernel._run_rows(params, data, sims, n)
    assert bits(packed) == bits(rows)


def test_one_frame_equals_a_big_batch_across_the_path_switch():
    rig, traj = chain_rig(10, 10)  # 100 dynamic bones: 8 frames already take the row form
    sim = KDSimulator(rig, KDSettings(8 / 24))
    times = np.arange(40, 60) / 24.0
    assert times.size * 100 > kernel.PACKED_MAX
    batch = sim.evaluate(traj, times)
    for k in (0, 7, 19):
        one = sim.evaluate(traj, times[k:k + 1])
        assert bits(one.rotation[0]) == bits(batch.rotation[k])
        assert bits(one.tail[0]) == bits(batch.tail[k])
        assert bits(one.local_rotation[0]) == bits(batch.local_rotation[k])


def test_gathered_and_per_row_products_are_bitwise_equal(monkeypatch):
    rng = np.random.default_rng(0)
    shapes = [((4, 5), (4, 5)), ((4, 1, 3), (4, 7, 3)), ((4,), (4, 9)), ((4, 2), (4, 6, 2))]
    for shape_a, shape_b in shapes:
        a, b = rng.normal(size=shape_a), rng.normal(size=shape_b)
        a[rng.random(a.shape) < 0.2] = 0.0
        b[rng.random(b.shape) < 0.2] = -0.0
        unit = a / np.linalg.norm(a, axis=0)
        results = []
        for limit in (10**9, -1):  # everything gathered, then everything per row
            monkeypatch.setattr(rotations, "_GATHERED_MAX", limit)
            out = [rotations.qmul(a, b), rotations.qmul_conj(a, b), rotations.cross(a[1:], b[1:])]
            if np.broadcast_shapes(a.shape[1:], b.shape[1:]) == b.shape[1:]:
                out.append(rotations.qrot(unit, b[1:]))
            results.append([bits(x) for x in out])
        assert results[0] == results[1]
