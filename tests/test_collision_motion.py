"""The motion bound of CollisionModel (collision/motion.py) and the segment checks that skip what it certifies.

* the lever arms bound every sphere's true lever about every joint axis, with the axes and origins from
  yourdfpy's forward kinematics (not the model's chain), at random configurations, and are nearly reached, on
  our Panda and example-robot-data's UR5 (mesh geometry);
* along random straight segments the clearance stays above the certified value (sampled densely), and no
  sphere centre travels farther than its bound;
* ``check_segments`` with the waypoint distances flags the same segments as the plain dense check while
  sampling fewer points, and samples everything for a checker without a bound;
* chains with a prismatic joint get no bound.
"""
import io

import numpy as np
import pytest
import torch
import yourdfpy
from _example_robot_data import robots_dir
from _kinematics_urdfs import BRANCHED

from torch_manifold import robots
from torch_manifold.collision import Box, CollisionModel, Sphere
from torch_manifold.collision.motion import lever_arms
from torch_manifold.kinematics import spec_from_urdf
from torch_manifold.planning import Clearance, check_segments
from torch_manifold.space import resolve_space

PANDA = robots.load("panda")
LOWER = torch.tensor([-2.9, -1.76, -2.9, -3.07, -2.9, -0.01, -2.9], dtype=torch.float64)
UPPER = torch.tensor([2.9, 1.76, 2.9, -0.07, 2.9, 3.75, 2.9], dtype=torch.float64)


@pytest.fixture(scope="module")
def model():
    return CollisionModel.from_task(PANDA, obstacles=[Sphere([0.45, 0.1, 0.5], 0.1),
                                                      Box([0.3, -0.35, 0.35], [0.05, 0.1, 0.05])],
                                    narrow_phase=False)  # the spheres' decision, as the plain checkers below make


@pytest.fixture(scope="module")
def self_only():
    return CollisionModel.from_task(PANDA)


def _configs(B, seed):
    g = torch.Generator().manual_seed(seed)
    return LOWER + (UPPER - LOWER) * torch.rand(B, 7, generator=g, dtype=torch.float64)


def _yourdfpy_axes(urdf_path, joint_names, q):
    """World joint axes and origins ``(B, k, 3)`` of the chain's joints by yourdfpy's forward kinematics."""
    urdf = yourdfpy.URDF.load(str(urdf_path), load_meshes=False, build_collision_scene_graph=False)
    k = len(joint_names)
    z, o = np.zeros((len(q), k, 3)), np.zeros((len(q), k, 3))
    for b, row in enumerate(q.numpy()):
        urdf.update_cfg(dict(zip(joint_names, row.tolist())))
        for j, name in enumerate(joint_names):
            joint = urdf.joint_map[name]
            T = urdf.get_transform(joint.parent) @ joint.origin
            z[b, j], o[b, j] = T[:3, :3] @ (joint.axis / np.linalg.norm(joint.axis)), T[:3, 3]
    return z, o


def _ur5_urdf():
    return robots_dir() / "ur_description" / "urdf" / "ur5_robot.urdf"  # fails (or skips) without the data


@pytest.fixture(scope="module")
def ur5():
    return CollisionModel.from_urdf(_ur5_urdf(), end_link="tool0", obstacles=[Sphere([0.4, 0.1, 0.3], 0.1),
                                                                      Box([0.0, 0.5, 0.4], [0.1, 0.1, 0.1])])


def _robot(request, which):
    """The model and its URDF: our Panda (with obstacles or self-collision only) or example-robot-data's UR5."""
    if which == "ur5":
        return request.getfixturevalue("ur5"), _ur5_urdf()
    return request.getfixturevalue("model" if which == "world_and_self" else "self_only"), robots.urdf_path("panda")


def _random_configs(model, B, seed):
    if model.n == 7:
        return _configs(B, seed)
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(B, model.n, generator=g, dtype=torch.float64) * 2 - 1) * 3.0


@pytest.mark.parametrize("which", ["world_and_self", "ur5"])
def test_the_lever_arms_bound_every_true_lever_and_are_nearly_reached(request, which):
    model, urdf_path = _robot(request, which)
    q = torch.cat((torch.zeros(1, model.n, dtype=torch.float64), _random_configs(model, 40, 0)))
    z, o = _yourdfpy_axes(urdf_path, model.chain.spec.joint_names, q)
    c = model.sphere_centres(q).numpy()  # (B, S, 3)
    lever = np.linalg.norm(np.cross(z[:, :, None, :], c[:, None, :, :] - o[:, :, None, :]), axis=-1)  # (B, k, S)
    bound = model._levers.numpy()  # (k, S)
    geo, k = model.geometry, model.n
    carried = geo.anchors[geo.sphere_link][None, :] > np.arange(k)[:, None]  # (k, S): joint j moves sphere s
    assert bool(((lever <= bound[None] + 1e-12) | ~carried[None]).all())
    assert bool((bound[~carried] == 0).all())
    moving = carried
    assert float((lever.max(0)[moving] / bound[moving]).max()) > 0.95  # the bound is nearly reached
    assert float(np.median(lever.max(0)[moving] / bound[moving])) > 0.5


@pytest.mark.parametrize("which", ["world_and_self", "self_only", "ur5"])
def test_the_clearance_stays_above_the_certified_value_along_random_segments(request, which):
    model, _ = _robot(request, which)
    a = _random_configs(model, 60, 1)
    b = a + 0.3 * torch.randn(a.shape, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    b = torch.clamp(b, LOWER, UPPER) if model.n == 7 else b
    t = torch.linspace(0, 1, 101, dtype=torch.float64)
    pts = a[:, None] + t[None, :, None] * (b - a)[:, None]  # (60, 101, n)
    d = model(pts.reshape(-1, model.n)).reshape(60, 101)
    bound = model.motion_bound(b - a)
    certified = (d[:, 0] + d[:, -1] - bound) / 2
    assert bool((d.min(1).values >= certified - 1e-12).all())
    assert bool((bound >= (d[:, 0] - d[:, -1]).abs()).all())
    # no sphere centre travels farther than its share of the bound
    X = model.sphere_centres(pts.reshape(-1, model.n)).reshape(60, 101, -1, 3)
    travel = (X[:, 1:] - X[:, :-1]).norm(dim=-1).sum(1)  # (60, S)
    share = ((b - a).abs() @ model._rates) @ model._levers
    assert bool((travel <= share + 1e-12).all())
    assert float((travel[share > 0] / share[share > 0]).max()) > 0.5


def test_check_segments_skips_only_what_the_bound_certifies(model, monkeypatch):
    space = resolve_space(PANDA)
    g = torch.Generator().manual_seed(4)
    path = torch.cumsum(0.04 * torch.randn(200, 7, generator=g, dtype=torch.float64), 0) + _configs(1, 5)
    path = torch.clamp(path, LOWER, UPPER)
    clearance = Clearance(model, margin=0.01)
    free, ends = clearance.check(path)
    assert 0 < int((~free).sum()) < 150  # some of the path collides
    checked = []
    real = clearance.check
    monkeypatch.setattr(clearance, "check", lambda q: checked.append(q.shape[0]) or real(q))
    dense_bad, dense_min = check_segments(path, clearance, space, 0.005)
    fast_bad, fast_min = check_segments(path, clearance, space, 0.005, ends=ends)
    assert torch.equal(dense_bad, fast_bad) and bool(dense_bad.any()) and bool((~dense_bad).any())
    assert checked[1] < 0.8 * checked[0] and fast_min >= dense_min
    plain = Clearance(lambda q: model(q), margin=0.01)  # no bound known: everything sampled
    monkeypatch.setattr(plain, "check", lambda q: checked.append(q.shape[0]) or Clearance.check(plain, q))
    assert torch.equal(check_segments(path, plain, space, 0.005, ends=ends)[0], dense_bad)
    assert checked[2] == checked[0]


@pytest.mark.parametrize("end", ["l2", "camera"])
def test_lever_arms_hold_for_tilted_axes_and_an_offset_end_frame(end):
    # BRANCHED up to l2: two revolute joints with rotated origins and an unnormalised axis; up to camera: one
    # joint and a fixed offset end frame. Points are given in the end link's frame (anchor k + 1).
    spec = spec_from_urdf(BRANCHED, end_link=end)
    k = len(spec.joint_names)
    rng = np.random.default_rng(6)
    points = rng.uniform(-0.2, 0.2, (25, 3))
    rho = lever_arms(spec, np.full(25, k + 1), points)
    urdf = yourdfpy.URDF.load(io.StringIO(BRANCHED), load_meshes=False, build_collision_scene_graph=False)
    worst = 0.0
    for q in rng.uniform(-2.0, 2.0, (30, k)):
        urdf.update_cfg(dict(zip(spec.joint_names, q.tolist())))
        T_end = urdf.get_transform(end)
        p = points @ T_end[:3, :3].T + T_end[:3, 3]
        for j, name in enumerate(spec.joint_names):
            joint = urdf.joint_map[name]
            T = urdf.get_transform(joint.parent) @ joint.origin
            axis = T[:3, :3] @ (joint.axis / np.linalg.norm(joint.axis))
            lever = np.linalg.norm(np.cross(axis, p - T[:3, 3]), axis=-1)
            assert bool((lever <= rho[:, j] + 1e-12).all())
            worst = max(worst, float((lever / rho[:, j]).max()))
    assert worst > 0.6


def test_a_chain_with_a_prismatic_joint_gets_no_bound():
    spec = spec_from_urdf(BRANCHED, end_link="l4")
    assert lever_arms(spec, np.array([3]), np.zeros((1, 3))) is None
    revolute = spec_from_urdf(BRANCHED, end_link="l2")
    rho = lever_arms(revolute, np.array([0, 1, 2, 3]), np.ones((4, 3)))
    assert rho is not None and rho.shape == (4, 2) and bool((rho[0] == 0).all()) and rho[1, 1] == 0
