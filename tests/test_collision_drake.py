"""CollisionModel against Drake's exact signed distances on the true geometry (benchmarks/collision_reference.py).

Drake is a test dependency (the ``collision`` extra); these tests do not skip. Checked, per configuration:
conservative (model free => Drake free, for the world and for self-collision), a lower bound where Drake
says free, and within the stated overshoot of the truth (one link's for the world, two for a link pair).
"""
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_manifold import robots
from torch_manifold.collision import Box, Capsule, CollisionModel, PointCloud, Sphere

from _example_robot_data import robots_dir

ROOT = Path(__file__).resolve().parents[1]
FOLDED = [0.0, 0.3, 0.0, -2.9, 0.0, 0.4, 0.0]
READY = [0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398]


def _reference():
    spec = importlib.util.spec_from_file_location("collision_reference", ROOT / "benchmarks" / "collision_reference.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["collision_reference"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


ref = _reference()


def random_world(seed: int, count: int = 8) -> list:
    """Obstacles of every kind in the Panda's workspace."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        c = rng.uniform([-0.7, -0.7, 0.0], [0.7, 0.7, 1.0])
        kind = i % 4
        if kind == 0:
            out.append(Sphere(c, rng.uniform(0.03, 0.12)))
        elif kind == 1:
            R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
            out.append(Box(c, rng.uniform(0.02, 0.12, 3), R if np.linalg.det(R) > 0 else -R))
        elif kind == 2:
            out.append(Capsule(c, c + rng.uniform(-0.3, 0.3, 3), rng.uniform(0.02, 0.06)))
        else:
            out.append(PointCloud(c + rng.uniform(-0.1, 0.1, (6, 3)), 0.02))
    return out


def _configs(model, B, seed):
    g = torch.Generator().manual_seed(seed)
    lo, hi = model.chain.lower, model.chain.upper
    return lo + (hi - lo) * torch.rand(B, model.n, generator=g, dtype=torch.float64)


def _check_against(model, scene, q):
    world, self_ = ref.reference_distances(scene, q.numpy())
    d = model.distances(q)
    mw, ms = d.world.numpy(), d.self_.numpy()
    delta = model.max_overshoot
    tol = 1e-6  # Drake's GJK accuracy on cylinders
    assert not np.any((mw > 0) & (world < -tol)), "model free but Drake in collision (world)"
    assert not np.any((ms > 0) & (self_ < -tol)), "model free but Drake in collision (self)"
    free = world > 0
    assert np.all(mw[free] <= world[free] + tol), "model above the true distance (world)"
    assert np.all(world[free] - mw[free] <= delta + tol), "model further below the truth than the overshoot (world)"
    free = np.isfinite(self_) & (self_ > 0)
    assert np.all(ms[free] <= self_[free] + tol)
    assert np.all(self_[free] - ms[free] <= 2 * delta + tol)
    return world, self_, mw, ms


@pytest.fixture(scope="module")
def panda():
    model = CollisionModel.from_task(robots.load("panda"), obstacles=random_world(0))
    return model, ref.build_scene(model)


def test_panda_random_configurations_are_conservative(panda):
    model, scene = panda
    q = _configs(model, 250, seed=1)
    world, self_, mw, ms = _check_against(model, scene, q)
    assert (world < 0).any() and (world > 0).any() and (self_ < 0).any()  # both sides of contact were visited
    # and a different world through set_obstacles, same spheres
    model.set_obstacles(random_world(1))
    try:
        _check_against(model, ref.build_scene(model), q[:120])
    finally:
        model.set_obstacles(random_world(0))


def test_known_answers_touching_sphere_folded_and_stretched_arm(panda):
    model, _ = panda
    q = torch.tensor([READY], dtype=torch.float64)
    T7 = model.link_poses(q)[0, model.link_names.index("panda_link7")].numpy()
    p = T7[:3, :3] @ np.array([0.05, 0.0, 0.05]) + T7[:3, 3] + 0.04 * T7[:3, 0]
    touching = CollisionModel.from_task(robots.load("panda"), obstacles=[Sphere(p, 0.04)])
    world, self_ = ref.reference_distances(ref.build_scene(touching), q.numpy())
    assert abs(world[0]) < 1e-6  # Drake confirms: the sphere touches link 7's true cylinder
    assert -touching.overshoot["panda_link7"] - 1e-9 <= float(touching.distances(q).world) <= 0.0
    q = torch.tensor([FOLDED, READY], dtype=torch.float64)
    world, self_ = ref.reference_distances(ref.build_scene(touching), q.numpy())
    d = touching.distances(q).self_.numpy()
    assert self_[0] < 0 and d[0] < self_[0]  # folded: true self-collision, the model says so (deeper)
    assert self_[1] > 0 and 0 < d[1] <= self_[1] < d[1] + 2 * touching.max_overshoot


def test_gripper_in_a_box_is_a_penetration_for_both(panda):
    model, _ = panda
    q = torch.tensor([READY], dtype=torch.float64)
    Th = model.link_poses(q)[0, model.link_names.index("panda_hand")].numpy()
    box = Box(Th[:3, :3] @ np.array([0, 0, 0.05]) + Th[:3, 3], [0.12, 0.12, 0.12], Th[:3, :3])
    m = CollisionModel.from_task(robots.load("panda"), obstacles=[box])
    world, _ = ref.reference_distances(ref.build_scene(m), q.numpy())
    d = float(m.distances(q).world)
    assert world[0] < -0.05 and d < 0


def test_ur5_mesh_robot_against_drake_convex_hulls():
    model = CollisionModel.from_urdf(robots_dir() / "ur_description" / "urdf" / "ur5_robot.urdf", end_link="tool0",
                                     obstacles=[Sphere([0.4, 0.1, 0.3], 0.1), Box([0.0, 0.5, 0.4], [0.1, 0.1, 0.1]),
                                                Capsule([-0.4, -0.3, 0.0], [-0.4, -0.3, 0.8], 0.05)])
    scene = ref.build_scene(model)
    q = (torch.rand(40, model.n, generator=torch.Generator().manual_seed(3), dtype=torch.float64) * 2 - 1) * 3.0
    world, self_, mw, ms = _check_against(model, scene, q)
    assert (world < 0.05).any()
