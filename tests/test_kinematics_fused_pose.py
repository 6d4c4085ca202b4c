"""The fused end-pose error (ChainTask's pose/orientation hot path) equals the general path."""
import math

import pytest
import torch
from _kinematics_urdfs import left_jacobian_inverse, quaternion_wxyz, rotation_matrix

from torch_manifold import robots
from torch_manifold.kinematics.orientation import EndPoseError


def _poses(B, seed):
    g = torch.Generator().manual_seed(seed)
    R = rotation_matrix(torch.randn(B, 3, generator=g, dtype=torch.float64))
    T = torch.eye(4, dtype=torch.float64).repeat(B, 1, 1)
    T[:, :3, :3] = R
    T[:, :3, 3] = torch.randn(B, 3, generator=g, dtype=torch.float64)
    J = torch.randn(B, 6, 7, generator=g, dtype=torch.float64)
    return T, J, g


def _targets_at_angles(T, angles, g):
    """Pose targets whose rotation error against ``T`` has the given angles."""
    axis = torch.nn.functional.normalize(torch.randn(angles.shape[0], 3, generator=g, dtype=torch.float64), dim=-1)
    R_star = rotation_matrix(axis * angles.unsqueeze(-1)).transpose(-1, -2) @ T[:, :3, :3]  # R R*^T = exp(angle axis)
    p_star = T[:, :3, 3] + 0.1 * torch.randn(angles.shape[0], 3, generator=g, dtype=torch.float64)
    return torch.cat((p_star, quaternion_wxyz(R_star)), -1), axis * angles.unsqueeze(-1)


@pytest.mark.parametrize("with_position", [True, False])
def test_fused_matches_general_path_from_tiny_angles_to_the_fast_range_limit(with_position):
    angles = torch.cat((torch.logspace(-12, -2, 15, dtype=torch.float64),
                        torch.linspace(0.01, 2.65, 40, dtype=torch.float64)))
    T, J, g = _poses(angles.shape[0], 0)
    target, w = _targets_at_angles(T, angles, g)
    if not with_position:
        target = target[:, 3:]
    module = EndPoseError(with_position)
    r, Jr = module(T, target, J)
    r_ref, J_ref = module._general(T, target, J)
    torch.testing.assert_close(r, r_ref, atol=1e-13, rtol=0)
    torch.testing.assert_close(Jr, J_ref, atol=1e-12, rtol=0)
    torch.testing.assert_close(r[:, -3:], w, atol=1e-12, rtol=0)
    r_only, none = module(T, target)
    assert none is None
    torch.testing.assert_close(r_only, r, atol=0, rtol=0)


def test_one_target_broadcasts_and_a_near_half_turn_row_takes_the_general_path():
    T, J, g = _poses(6, 1)
    module = EndPoseError(True)
    target, _ = _targets_at_angles(T[:1], torch.tensor([0.3], dtype=torch.float64), g)
    r_one, J_one = module(T, target, J)
    r_all, J_all = module(T, target.expand(6, 7).clone(), J)
    torch.testing.assert_close(r_one, r_all, atol=1e-14, rtol=0)
    torch.testing.assert_close(J_one, J_all, atol=1e-14, rtol=0)
    # angles up to pi - 1e-7: the batch goes through OrientationError, which handles the half turn
    angles = torch.tensor([0.2, 1.0, 2.8, math.pi - 1e-7], dtype=torch.float64)
    T, J, g = _poses(4, 2)
    target, w = _targets_at_angles(T, angles, g)
    r, Jr = module(T, target, J)
    torch.testing.assert_close(r[:, 3:], w, atol=1e-8, rtol=0)
    e = r[:, 3:]
    torch.testing.assert_close(Jr[:, 3:], left_jacobian_inverse(e) @ J[:, 3:], atol=1e-9, rtol=0)


def test_target_cache_follows_in_place_changes_and_dtype():
    task = robots.load("panda")
    g = torch.Generator().manual_seed(3)
    q = (torch.rand(4, 7, generator=g, dtype=torch.float64) - 0.5)
    target = task.check_target(task(torch.zeros(7, dtype=torch.float64)))
    r1, _ = task.linearize(q, target)
    target[0, 0] += 0.25  # same tensor, new content: the cached map must not be reused
    r2, _ = task.linearize(q, target)
    torch.testing.assert_close(r2[:, 0], r1[:, 0] - 0.25, atol=1e-14, rtol=0)
    task32 = robots.load("panda").to(torch.float32)
    r32, J32 = task32.linearize(q.float(), task32.check_target(target))
    assert r32.dtype == J32.dtype == torch.float32
    torch.testing.assert_close(r32.double(), r2, atol=1e-5, rtol=0)


def test_fused_path_gradcheck_and_double_backward_on_the_panda():
    task = robots.load("panda")
    g = torch.Generator().manual_seed(4)
    q = (torch.rand(3, 7, generator=g, dtype=torch.float64) - 0.5).requires_grad_(True)
    for shift in (0.4, 1e-5):  # moderate and small orientation errors
        target = task.check_target(task(q.detach() + shift))
        fn = lambda x, target=target: task.linearize(x, target)  # noqa: E731
        assert torch.autograd.gradcheck(fn, (q,))
        assert torch.autograd.gradgradcheck(fn, (q,))
        # the returned Jacobian is the derivative of the returned residual
        residual_sum = lambda x, target=target: task._residual(x, target).sum(0)  # noqa: E731
        J_auto = torch.autograd.functional.jacobian(residual_sum, q.detach())
        torch.testing.assert_close(fn(q.detach())[1], J_auto.transpose(0, 1), atol=1e-10, rtol=0)
