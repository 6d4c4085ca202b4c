"""World objects: validation errors, and their SDFs against trimesh / brute force (independent references)."""
import numpy as np
import pytest
import torch
import trimesh

from torch_manifold.collision import Box, Capsule, CollisionError, PointCloud, Sphere
from torch_manifold.collision.shapes import check_obstacles, pack_obstacles
from torch_manifold.errors import ManifoldError


def _rotation(seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    R = torch.linalg.qr(torch.randn(3, 3, generator=g, dtype=torch.float64))[0]
    return R if torch.det(R) > 0 else -R


@pytest.mark.parametrize("make, match", [
    (lambda: Sphere([0, 0, 0], -0.1), "radius"),
    (lambda: Sphere([0, 0, 0], 0.0), "radius"),
    (lambda: Sphere([0, float("nan"), 0], 0.1), "NaN"),
    (lambda: Sphere([0, 0], 0.1), r"shape \(3,\)"),
    (lambda: Box([0, 0, 0], [0.1, -0.1, 0.1]), "half_extents"),
    (lambda: Box([0, 0, 0], [0.1, 0.1]), "half_extents"),
    (lambda: Box([0, 0, 0], [0.1, 0.1, 0.1], torch.eye(3) * 2), "orthonormal"),
    (lambda: Box([0, 0, 0], [0.1, 0.1, 0.1], torch.diag(torch.tensor([1.0, 1.0, -1.0]))), "det"),
    (lambda: Box([0, 0, 0], [0.1, 0.1, 0.1], torch.eye(4)), "rotation"),
    (lambda: Capsule([0, 0, 0], [0, 0, float("inf")], 0.1), "NaN or inf"),
    (lambda: Capsule([0, 0, 0], [0, 0, 1], float("nan")), "radius"),
    (lambda: PointCloud(torch.zeros(5, 2), 0.01), r"\(N, 3\)"),
    (lambda: PointCloud(torch.zeros(0, 4), 0.01), r"\(N, 3\)"),  # an empty (0, 3) cloud is no obstacle
    (lambda: PointCloud(torch.zeros(4, 3), -1), "radius"),
    (lambda: check_obstacles([Sphere([0, 0, 0], 0.1), "box"]), r"obstacles\[1\]"),
])
def test_bad_shapes_raise_clear_errors(make, match):
    with pytest.raises(CollisionError, match=match) as info:
        make()
    assert isinstance(info.value, ManifoldError) and isinstance(info.value, ValueError)


def test_box_sdf_matches_trimesh_outside_and_inside():
    R = _rotation(3)
    box = Box([0.2, -0.1, 0.3], [0.1, 0.2, 0.05], R)
    g = torch.Generator().manual_seed(0)
    x = (torch.rand(400, 3, generator=g, dtype=torch.float64) - 0.5) * 0.8 + box.center
    mesh = box.to_trimesh()
    ref = -trimesh.proximity.signed_distance(mesh, x.numpy())  # trimesh: positive inside
    assert np.allclose(box.sdf(x).numpy(), ref, atol=1e-9)
    assert (box.sdf(x) < 0).any() and (box.sdf(x) > 0).any()


def test_capsule_and_sphere_sdf_against_brute_force():
    cap = Capsule([0.1, 0.0, 0.2], [0.3, 0.2, 0.5], 0.05)
    g = torch.Generator().manual_seed(1)
    x = torch.rand(300, 3, generator=g, dtype=torch.float64) * 0.8 - 0.2
    t = torch.linspace(0, 1, 20001, dtype=torch.float64)[:, None]
    seg = cap.a + t * (cap.b - cap.a)
    ref = torch.cdist(x, seg).amin(1) - cap.radius
    assert torch.allclose(cap.sdf(x), ref, atol=1e-8)
    ball = Sphere([0.1, 0.2, 0.3], 0.2)
    assert torch.allclose(ball.sdf(x), (x - ball.center).norm(dim=-1) - 0.2, atol=1e-14)
    cloud = PointCloud([[0, 0, 0], [1, 0, 0]], 0.1)
    got = cloud.sdf(torch.tensor([[0.5, 0.0, 0.0], [1.2, 0, 0]]))
    assert torch.allclose(got, torch.tensor([0.4, 0.1], dtype=torch.float64))


def test_pack_keeps_owner_indices_and_dtype():
    world = [Box([0, 0, 0], [1, 1, 1]), PointCloud(torch.zeros(3, 3), 0.1), Sphere([1, 1, 1], 0.2),
             Capsule([0, 0, 0], [1, 0, 0], 0.1)]
    packed = pack_obstacles(world, torch.float32)
    assert packed["owner"].tolist() == [1, 1, 1, 2, 0, 3]  # spheres (cloud points, sphere), boxes, capsules
    assert packed["sphere_c"].dtype == torch.float32 and packed["box_R"].shape == (1, 3, 3)
    assert check_obstacles(None) == [] and len(check_obstacles(world[0])) == 1
