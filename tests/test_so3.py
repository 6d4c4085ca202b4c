"""SO(3) helpers against scipy, including the delicate angles near 0 and pi; deprecated names warn."""
import math

import pytest
import torch
from _kinematics_urdfs import quaternion_wxyz, rotation_matrix, rotation_vector

from torch_manifold import so3


def _random_rotvecs(n, max_angle=math.pi, seed=0):
    g = torch.Generator().manual_seed(seed)
    axis = torch.nn.functional.normalize(torch.randn(n, 3, generator=g, dtype=torch.float64), dim=-1)
    angle = torch.rand(n, 1, generator=g, dtype=torch.float64) * max_angle
    return axis * angle


def test_log_matches_scipy_everywhere():
    g = torch.Generator().manual_seed(1)
    axes = torch.nn.functional.normalize(torch.randn(40, 3, generator=g, dtype=torch.float64), dim=-1)
    near_pi = axes[:20] * (math.pi - torch.logspace(-9, -1, 20, dtype=torch.float64)).unsqueeze(-1)
    tiny = axes[20:] * torch.logspace(-12, -3, 20, dtype=torch.float64).unsqueeze(-1)
    for w in (_random_rotvecs(300, math.pi - 1e-6), near_pi, tiny):
        R = rotation_matrix(w)
        torch.testing.assert_close(so3.log(R), w, atol=1e-9, rtol=0)
        torch.testing.assert_close(so3.log(R), rotation_vector(R), atol=1e-9, rtol=0)


def test_log_of_exact_half_turns_has_angle_pi():
    s = 1 / math.sqrt(2)
    axes = torch.tensor([[1, 0, 0], [0, 1, 0], [0, 0, 1], [s, -s, 0], [0, s, s]], dtype=torch.float64)
    w = so3.log(rotation_matrix(math.pi * axes))
    torch.testing.assert_close(w.norm(dim=-1), torch.full((5,), math.pi, dtype=torch.float64), atol=1e-12, rtol=0)
    ones = torch.ones(5, dtype=torch.float64)
    torch.testing.assert_close((w / math.pi * axes).sum(-1).abs(), ones, atol=1e-12, rtol=0)


def test_quaternions_match_scipy_and_the_wxyz_convention():
    R = rotation_matrix(_random_rotvecs(50, seed=2))
    quat = so3.to_quaternion(R)
    torch.testing.assert_close(quat, quaternion_wxyz(R), atol=1e-12, rtol=0)
    assert bool((quat[:, 0] >= 0).all())
    torch.testing.assert_close(so3.from_quaternion(quat), R, atol=1e-12, rtol=0)
    torch.testing.assert_close(so3.from_quaternion(3.0 * quat), R, atol=1e-12, rtol=0)  # normalised first
    flip_x = so3.from_quaternion(torch.tensor([0.0, 1.0, 0.0, 0.0], dtype=torch.float64))
    torch.testing.assert_close(flip_x, torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64)))


@pytest.mark.parametrize("name", ["hat", "exp", "left_jacobian_inverse"])
def test_deprecated_helpers_warn_and_still_work(name):
    w = _random_rotvecs(4, 3.0, seed=3)
    with pytest.warns(DeprecationWarning, match=f"so3.{name} is deprecated"):
        fn = getattr(so3, name)
    out = fn(w)
    assert out.shape == (4, 3, 3)
    if name == "exp":
        torch.testing.assert_close(out, rotation_matrix(w), atol=1e-12, rtol=0)
    assert name not in so3.__all__
    with pytest.raises(AttributeError):
        so3.not_a_helper  # noqa: B018
