"""The fused orientation error equals scipy's log and the closed-form inverse left Jacobian on the whole of SO(3)."""
import math

import torch
from _kinematics_urdfs import left_jacobian_inverse, quaternion_wxyz, rotation_matrix, rotation_vector

from torch_manifold import so3
from torch_manifold.kinematics.orientation import OrientationError


def _case(angles):
    axis = torch.randn(angles.shape[0], 3, dtype=torch.float64)
    w = axis / axis.norm(dim=-1, keepdim=True) * angles.unsqueeze(-1)
    R = rotation_matrix(torch.randn(angles.shape[0], 3, dtype=torch.float64))
    R_star = rotation_matrix(w).transpose(-1, -2) @ R  # so that R R*^T = exp(w)
    return w, R, quaternion_wxyz(R_star)


def test_matches_so3_from_tiny_angles_to_near_pi():
    torch.manual_seed(0)
    angles = torch.cat((torch.rand(300, dtype=torch.float64) * 3.1 + 1e-3,
                        math.pi - torch.logspace(-7, -1, 20, dtype=torch.float64)))
    w, R, quat = _case(angles)
    J_omega = torch.randn(w.shape[0], 3, 7, dtype=torch.float64)
    e, J = OrientationError()(R, quat, J_omega)
    torch.testing.assert_close(e, w, atol=1e-8, rtol=0)
    e_ref = rotation_vector(R @ so3.from_quaternion(quat).transpose(-1, -2))
    torch.testing.assert_close(e, e_ref, atol=1e-10, rtol=0)
    torch.testing.assert_close(J, left_jacobian_inverse(e_ref) @ J_omega, atol=1e-9, rtol=0)


def test_tiny_angles_jacobian_matches_finite_differences_of_the_error():
    # d e / d t of e(exp(t omega) R R*^T) at t = 0 is J_l^{-1}(e) omega (world-frame angular velocity)
    torch.manual_seed(1)
    angles = torch.logspace(-12, -3, 10, dtype=torch.float64)
    w, R, quat = _case(angles)
    omega = torch.randn(10, 3, 1, dtype=torch.float64)
    module = OrientationError()
    e, J = module(R, quat, omega)
    torch.testing.assert_close(e, w, atol=1e-12, rtol=0)
    h = 1e-6
    plus = module(rotation_matrix(h * omega[..., 0]) @ R, quat)[0]
    minus = module(rotation_matrix(-h * omega[..., 0]) @ R, quat)[0]
    torch.testing.assert_close(J[..., 0], (plus - minus) / (2 * h), atol=1e-8, rtol=0)


def test_exact_half_turns_have_angle_pi():
    s = 1 / math.sqrt(2)
    axes = torch.tensor([[1, 0, 0], [0, 1, 0], [0, 0, 1], [s, -s, 0], [s, s, 0], [0, s, -s]], dtype=torch.float64)
    R_star = rotation_matrix(math.pi * axes).transpose(-1, -2)
    R = torch.eye(3, dtype=torch.float64).expand(6, 3, 3)
    e, _ = OrientationError()(R, quaternion_wxyz(R_star))
    torch.testing.assert_close(e.norm(dim=-1), torch.full((6,), math.pi, dtype=torch.float64), atol=1e-12, rtol=0)
    # the axis is +-the true one
    ones = torch.ones(6, dtype=torch.float64)
    torch.testing.assert_close((e / math.pi * axes).sum(-1).abs(), ones, atol=1e-12, rtol=0)


def test_target_rotation_and_broadcast_target():
    module = OrientationError()
    quat = torch.nn.functional.normalize(torch.randn(5, 4, dtype=torch.float64), dim=-1)
    torch.testing.assert_close(module.target_rotation(quat), so3.from_quaternion(quat), atol=1e-15, rtol=0)
    R = rotation_matrix(torch.randn(5, 3, dtype=torch.float64))
    e_one, _ = module(R, quat[:1])
    e_all, _ = module(R, quat[:1].expand(5, 4))
    torch.testing.assert_close(e_one, e_all, atol=0, rtol=0)


def test_float32_and_vmap():
    module = OrientationError().to(torch.float32)
    w, R, quat = _case(torch.rand(8, dtype=torch.float64) * 3)
    e, _ = module(R.float(), quat.float())
    assert e.dtype == torch.float32
    torch.testing.assert_close(e.double(), w, atol=1e-5, rtol=0)
    ev = torch.func.vmap(lambda r, q: OrientationError()(r[None], q[None])[0][0])(R, quat)
    torch.testing.assert_close(ev, w, atol=1e-10, rtol=0)
