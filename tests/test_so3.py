"""SO(3) helpers against closed forms, including the delicate angles near 0 and pi."""
import math

import torch

from torch_manifold import so3


def _random_rotvecs(n, max_angle=math.pi):
    axis = torch.nn.functional.normalize(torch.randn(n, 3, dtype=torch.float64), dim=-1)
    angle = torch.rand(n, 1, dtype=torch.float64) * max_angle
    return axis * angle


def test_exp_log_round_trip_everywhere():
    w = torch.cat((_random_rotvecs(200, math.pi - 1e-6), _random_rotvecs(20, 1e-6)))
    w_near_pi = torch.nn.functional.normalize(torch.randn(20, 3, dtype=torch.float64), dim=-1) * (math.pi - 1e-9)
    for vecs in (w, w_near_pi):
        R = so3.exp(vecs)
        torch.testing.assert_close(R @ R.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand_as(R), atol=1e-12, rtol=0)
        torch.testing.assert_close(so3.exp(so3.log(R)), R, atol=1e-9, rtol=0)
    torch.testing.assert_close(so3.log(so3.exp(w)), w, atol=1e-10, rtol=0)


def test_left_jacobian_inverse_matches_derivative_of_log():
    w = _random_rotvecs(10, 3.0)
    R = so3.exp(w)
    omega = torch.randn(10, 3, dtype=torch.float64)
    h = 1e-6
    d_log = (so3.log(so3.exp(h * omega) @ R) - so3.log(so3.exp(-h * omega) @ R)) / (2 * h)
    expected = (so3.left_jacobian_inverse(w) @ omega.unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(d_log, expected, atol=1e-7, rtol=0)


def test_quaternion_round_trip_and_convention():
    R = so3.exp(_random_rotvecs(50))
    torch.testing.assert_close(so3.from_quaternion(so3.to_quaternion(R)), R, atol=1e-12, rtol=0)
    flip_x = so3.from_quaternion(torch.tensor([0.0, 1.0, 0.0, 0.0], dtype=torch.float64))
    torch.testing.assert_close(flip_x, torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64)))
    assert bool((so3.to_quaternion(R)[:, 0] >= 0).all())
