"""The compiled twin of the array kernel (numba, the [fast] extra): equal to the numpy twin and to the torch path on
the Panda, prismatic and mimic joints, an inner base and third-party URDFs, every array kind and a component subset;
rotations near a half turn and near the identity; its Jacobian against central differences of its residual; used
only when its kinematics match the torch chain, and switched off by TORCH_MANIFOLD_NUMBA=0."""
import math

import numpy as np
import pytest
import torch
from _kinematics_urdfs import chain_cases, random_configurations

from torch_manifold import robots, sample_manifold
from torch_manifold.tasks import ChainTask
from torch_manifold.tasks import fused_kernel as fused_module
from torch_manifold.tasks.array_kernel import ArrayLinearize
from torch_manifold.tasks.fused_kernel import FusedLinearize

if not fused_module.numba_available():
    pytest.skip("numba (the [fast] extra) is not installed or TORCH_MANIFOLD_NUMBA=0", allow_module_level=True)

# an elbow driven twice: j3 mimics j2 (multiplier -2, offset 0.3), both revolute, about different axes
REVOLUTE_MIMIC = """<robot name="m"><link name="a"/><link name="b"/><link name="c"/><link name="d"/><link name="e"/>
<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
  <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
<joint name="j2" type="revolute"><parent link="b"/><child link="c"/><origin xyz="0 0.1 0.3" rpy="0.2 0 0"/>
  <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
<joint name="j3" type="revolute"><parent link="c"/><child link="d"/><origin xyz="0.25 0 0"/><axis xyz="1 0 1"/>
  <limit lower="-3" upper="3" effort="1" velocity="1"/><mimic joint="j2" multiplier="-2" offset="0.3"/></joint>
<joint name="j4" type="revolute"><parent link="d"/><child link="e"/><origin xyz="0 0 0.2"/><axis xyz="0 1 0"/>
  <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>"""

CHAINS = {name: case for name, case in chain_cases({"revolute_mimic": (REVOLUTE_MIMIC, "e", None)}).items()
          if name not in ("panda_tcp", "one_tip")}


CASES = [(name, kind, None) for name in sorted(CHAINS) for kind in ("position", "orientation", "pose")]
CASES += [("panda", "pose", ["x", "z", "ry"]), ("branched_prismatic_mimic", "orientation", ["rz", "rx"])]


def _task(name, kind, components=None, backend="auto"):
    source, end, base = CHAINS[name]
    return ChainTask.from_urdf(source, end_link=end, base_link=base, kind=kind, components=components,
                               backend=backend)


def _random_q(task, B, seed):
    return random_configurations(task.chain, B, seed)


def _kernels(task) -> ArrayLinearize:
    arrays = task._arrays
    assert arrays is not None and arrays.ready() and arrays.engine == "numba"
    return arrays


@pytest.mark.parametrize("name,kind,components", CASES)
def test_fused_kernel_equals_the_numpy_twin_and_the_torch_path(name, kind, components):
    task, ref = _task(name, kind, components), _task(name, kind, components, backend="torch")
    arrays = _kernels(task)
    for B in (1, 7, 300):
        q = _random_q(task, B, B)
        for target in (ref.check_target(ref(torch.from_numpy(q[::-1].copy()))),  # one per row, shared
                       ref.check_target(ref(torch.from_numpy(q[:1])))):
            prepared = arrays.prepared(target.numpy())
            r, J = arrays.fused.rows(q, prepared)
            r_np, J_np = arrays.numpy_rows(q, prepared)
            r_ref, J_ref = ref.linearize(torch.from_numpy(q), target)
            assert r.shape == (B, ref.m) and J.shape == (B, ref.m, task.n)
            np.testing.assert_allclose(r, r_np, atol=1e-12, rtol=0)
            np.testing.assert_allclose(J, J_np, atol=1e-12, rtol=0)
            np.testing.assert_allclose(r, r_ref.numpy(), atol=1e-10, rtol=0)
            np.testing.assert_allclose(J, J_ref.numpy(), atol=1e-10, rtol=0)
    T, Jg = arrays.fused.fk_and_jacobian(q)
    T_ref, Jg_ref = task.chain.fk_and_jacobian(torch.from_numpy(q))
    np.testing.assert_allclose(T, T_ref.numpy(), atol=1e-14, rtol=0)
    np.testing.assert_allclose(Jg, Jg_ref.numpy(), atol=1e-14, rtol=0)


def test_fused_orientation_error_near_a_half_turn_and_near_the_identity():
    """Targets rotated from the pose by angles from 0 to pi about several axes: the small-angle series, the closed
    form and the half-turn branch (cos < -0.9) each equal the torch path's."""
    task, ref = _task("panda", "pose"), _task("panda", "pose", backend="torch")
    arrays = _kernels(task)
    q = np.tile(_random_q(task, 1, 3), (24, 1))
    T = ref.end_pose(torch.from_numpy(q)).numpy()
    rng = np.random.default_rng(5)
    axes = rng.normal(size=(24, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.array([0.0, 1e-9, 1e-6, 5e-5, 2e-4, 0.3, 1.0, 2.0, 2.6, 2.7, 3.0, 3.1, 3.14, math.pi - 1e-7,
                       math.pi, 2.5, 2.9, 3.13, 0.05, 1.5, 2.2, 2.75, 3.05, 3.141])
    from scipy.spatial.transform import Rotation

    R_star = Rotation.from_rotvec(axes * angles[:, None]).as_matrix() @ T[:, :3, :3]
    target = torch.from_numpy(np.concatenate([T[:, :3, 3], Rotation.from_matrix(R_star).as_quat(scalar_first=True)],
                                             1))
    target = ref.check_target(target)
    r, J = arrays.fused.rows(q, arrays.prepared(target.numpy()))
    r_ref, J_ref = ref.linearize(torch.from_numpy(q), target)
    assert (np.cos(angles) < -0.9).sum() >= 8 and (angles < 1e-4).sum() >= 4
    np.testing.assert_allclose(np.abs(r[:, 3:]), np.abs(r_ref.numpy()[:, 3:]), atol=1e-10, rtol=0)
    np.testing.assert_allclose(r, r_ref.numpy(), atol=1e-10, rtol=0)
    np.testing.assert_allclose(J, J_ref.numpy(), atol=1e-9, rtol=0)
    np.testing.assert_allclose(np.linalg.norm(r[:, 3:], axis=1), angles, atol=1e-9)


def test_fused_rotation_log_of_exact_rotations():
    """The identity (the small-angle series: the closed form is 0/0 there) and exact half turns."""
    from torch_manifold.compiled import task_error

    e, Jinv = np.empty(3), np.empty((3, 3))
    task_error.rotation_log(np.eye(3), e, Jinv, np.empty(3))
    np.testing.assert_array_equal(e, np.zeros(3))
    np.testing.assert_allclose(Jinv, np.eye(3), atol=1e-15, rtol=0)
    for axis, M in ((0, np.diag([1.0, -1.0, -1.0])), (1, np.diag([-1.0, 1.0, -1.0])), (2, np.diag([-1.0, -1.0, 1.0]))):
        task_error.rotation_log(M, e, Jinv, np.empty(3))
        np.testing.assert_allclose(np.abs(e), math.pi * np.eye(3)[axis], atol=1e-15, rtol=0)


@pytest.mark.parametrize("name", ["panda", "branched_prismatic_mimic", "revolute_mimic"])
def test_fused_jacobian_equals_central_differences_of_its_residual(name):
    task = _task(name, "pose")
    arrays = _kernels(task)
    q = _random_q(task, 3, 1)
    prepared = arrays.prepared(task.check_target(task(torch.from_numpy(_random_q(task, 3, 2)))).numpy())
    _, J = arrays.fused.rows(q, prepared)
    h = 1e-6
    for j in range(task.n):
        dq = np.zeros(task.n)
        dq[j] = h
        diff = (arrays.fused.rows(q + dq, prepared)[0] - arrays.fused.rows(q - dq, prepared)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, :, j], diff, atol=1e-7, rtol=0)


def test_the_fused_kernel_serves_only_when_its_kinematics_match(monkeypatch):
    task = robots.load("panda")
    assert _kernels(task).fused is not None
    original = FusedLinearize.fk_and_jacobian

    def shifted(self, q):
        T, J = original(self, q)
        T[:, 0, 3] += 1e-6
        return T, J

    monkeypatch.setattr(FusedLinearize, "fk_and_jacobian", shifted)
    wrong = robots.load("panda")
    arrays = wrong._arrays
    assert arrays.ready() and arrays.engine == "numpy" and arrays.fused is None  # the numpy kernel stays
    q = np.full((2, 7), 0.3)
    target = wrong.check_target(wrong(torch.zeros(7, dtype=torch.float64))).numpy()
    calls = []
    monkeypatch.setattr(arrays.kinematics, "fk_and_jacobian",
                        lambda q, f=arrays.kinematics.fk_and_jacobian: calls.append(q.shape) or f(q))
    arrays(q, target)
    assert calls == [(2, 7)]


def test_numba_can_be_switched_off(monkeypatch):
    monkeypatch.setenv("TORCH_MANIFOLD_NUMBA", "0")
    assert not fused_module.numba_available()
    task = robots.load("panda")
    assert task._arrays.ready() and task._arrays.engine == "numpy"
    monkeypatch.setenv("TORCH_MANIFOLD_NUMBA", "1")
    assert fused_module.numba_available()


def test_sampling_on_the_fused_kernel_equals_the_torch_loops():
    panda = robots.load("panda", kind="pose")
    assert _kernels(panda).fused is not None
    target = panda(torch.tensor([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.78], dtype=torch.float64))
    a = sample_manifold(panda, target, step=0.5, periodic=True, seed=0, backend="torch")
    b = sample_manifold(panda, target, step=0.5, periodic=True, seed=0)
    assert a.q.shape == b.q.shape and len(b) > 20
    assert float((a.q - b.q).abs().max()) <= 1e-9
