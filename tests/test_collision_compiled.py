"""The compiled smooth clearance (numba, the [fast] extra): world, self and combined smooth minima equal to the torch
kernels, and the gradient equal to autograd through them and to central differences, on the Panda among every kind
of obstacle (centres inside and outside boxes, capsule ends and sides), a robot you did not write (example-robot-
data's UR5, spheres from meshes), and models with nothing to check; the planner's gradient pass takes it."""
import numpy as np
import pytest
import torch
from _example_robot_data import robots_dir

from torch_manifold import robots
from torch_manifold.collision import Box, Capsule, CollisionModel, PointCloud, Sphere
from torch_manifold.kinematics import numba_available
from torch_manifold.planning.collision import Clearance

if not numba_available():
    pytest.skip("numba (the [fast] extra) is not installed or TORCH_MANIFOLD_NUMBA=0", allow_module_level=True)

T = 0.01  # temperature (m)


def _rotation(seed):
    Q = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))[0]
    return torch.tensor(Q if np.linalg.det(Q) > 0 else -Q)


def _world():
    cloud = PointCloud(torch.rand(12, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(7)), 0.02)
    return [Sphere([0.45, 0.1, 0.5], 0.1), Box([0.3, -0.35, 0.35], [0.05, 0.1, 0.05], _rotation(3)),
            Box([0.5, 0.0, 0.3], [0.15, 0.15, 0.15]),  # big: sphere centres inside it
            Capsule([0.5, 0.35, 0.1], [0.5, 0.3, 0.9], 0.04), cloud]


def _configs(model, B, seed=0):
    lo = model.chain.lower.clamp(min=-3.0)
    hi = model.chain.upper.clamp(max=3.0)
    return lo + (hi - lo) * torch.rand(B, model.n, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)


def _reference(model, q):
    """``world, self, combined (B,)`` and the combined one's gradient by the torch kernels and autograd."""
    x = q.clone().requires_grad_(True)
    c = model._batched(x, T, False)[0]
    from torch_manifold.collision.chunks import softmin

    total = softmin(torch.stack(c), T)
    (grad,) = torch.autograd.grad(total.sum(), x)
    return c[0].detach(), c[1].detach(), total.detach(), grad


def _check(model, q):
    twin = model._frames_twin
    assert twin.ready() and twin.compiled is not None
    from torch_manifold.collision.compiled_clearance import smooth_clearance

    world, self_d, total, grad = smooth_clearance(twin.compiled, model._array_buffers(), q.numpy(), T, True)
    w_ref, s_ref, c_ref, g_ref = _reference(model, q)
    for got, want in ((world, w_ref), (self_d, s_ref), (total, c_ref), (grad, g_ref)):
        np.testing.assert_allclose(got, want.numpy(), atol=1e-10, rtol=0)
    return world, total, grad


@pytest.mark.parametrize("self_collision", [True, False])
def test_compiled_clearance_equals_the_torch_kernels_and_autograd_on_the_panda(self_collision):
    model = CollisionModel.from_task(robots.load("panda"), obstacles=_world(), self_collision=self_collision)
    q = _configs(model, 200, seed=4)
    world, total, _ = _check(model, q)
    buf = model._array_buffers()
    X = model._centres(q).numpy()
    e = np.abs(np.einsum("ji,jsb->isb", buf["_ob_box_R"][1], X - buf["_ob_box_c"][1][:, None, None]))
    inside = (e < buf["_ob_box_h"][1][:, None, None]).all(0)
    assert inside.any() and (~inside).any()  # centres inside the big box and outside it
    assert (total < 0).any() and (total > 0).any()


def test_compiled_clearance_on_a_mesh_robot_you_did_not_write():
    path = robots_dir() / "ur_description" / "urdf" / "ur5_robot.urdf"
    model = CollisionModel.from_urdf(path, end_link="tool0", obstacles=_world())
    _check(model, _configs(model, 100, seed=1))


def test_compiled_gradient_equals_central_differences_of_the_clearance():
    model = CollisionModel.from_task(robots.load("panda"), obstacles=_world())
    q = _configs(model, 6, seed=9)
    c, grad = model.smooth_distance_and_gradient(q, T)
    h = 1e-6
    for j in range(model.n):
        dq = torch.zeros(model.n, dtype=torch.float64)
        dq[j] = h
        fd = (model(q + dq, smooth=T) - model(q - dq, smooth=T)) / (2 * h)
        torch.testing.assert_close(grad[:, j], fd, atol=1e-6, rtol=0)


def test_nothing_to_check_is_infinite_with_a_zero_gradient():
    bare = CollisionModel.from_task(robots.load("panda"), obstacles=[], self_collision=False)
    c, grad = bare.smooth_distance_and_gradient(_configs(bare, 3), T)
    assert bool(torch.isinf(c).all()) and bool((grad == 0).all())
    selfish = CollisionModel.from_task(robots.load("panda"), obstacles=[])  # self pairs only
    _check(selfish, _configs(selfish, 50, seed=2))


def test_the_fallback_paths_give_the_compiled_answers(monkeypatch):
    model = CollisionModel.from_task(robots.load("panda"), obstacles=_world())
    q = _configs(model, 30, seed=3)
    c, grad = model.smooth_distance_and_gradient(q, T)
    value = model(q, smooth=T)  # the smooth query on arrays takes the compiled loop too
    monkeypatch.setattr(model._frames_twin, "compiled", None)  # numpy / autograd
    c_ref, g_ref = model.smooth_distance_and_gradient(q, T)
    torch.testing.assert_close(c, c_ref, atol=1e-12, rtol=0)
    torch.testing.assert_close(grad, g_ref, atol=1e-10, rtol=0)
    torch.testing.assert_close(value, model(q, smooth=T), atol=1e-12, rtol=0)
    with pytest.raises(Exception, match="temperature"):
        CollisionModel.from_task(robots.load("panda"), obstacles=_world()).smooth_distance_and_gradient(q)


def test_the_planners_gradient_pass_uses_the_models_own(monkeypatch):
    model = CollisionModel.from_task(robots.load("panda"), obstacles=_world())
    q = _configs(model, 8, seed=5)
    calls = []
    original = model.smooth_distance_and_gradient
    monkeypatch.setattr(model, "smooth_distance_and_gradient", lambda x, t: calls.append(x.shape) or original(x, t))
    c, grad = Clearance(model, 0.0).smooth_distance_and_gradient(q, T)
    assert calls == [(8, 7)]
    c_auto, g_auto = Clearance(lambda x: model(x, smooth=T), 0.0).smooth_distance_and_gradient(q, T)  # autograd
    torch.testing.assert_close(c, c_auto, atol=1e-12, rtol=0)
    torch.testing.assert_close(grad, g_auto, atol=1e-10, rtol=0)


# prismatic and revolute joints, a mimic of each kind (multiplier and offset), primitive collision geometry off every
# joint axis
SLIDER = """<robot name="slider">
<link name="base"><collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
<link name="carriage"><collision><geometry><sphere radius="0.06"/></geometry></collision></link>
<link name="arm"><collision><origin xyz="0.15 0 0"/><geometry><cylinder radius="0.03" length="0.3"/></geometry>
  </collision></link>
<link name="wrist"><collision><origin xyz="0.08 0 0.05"/><geometry><sphere radius="0.04"/></geometry></collision>
  </link>
<link name="tip"><collision><origin xyz="0.05 0.02 0"/><geometry><box size="0.05 0.05 0.12"/></geometry></collision>
  </link>
<joint name="slide" type="prismatic"><parent link="base"/><child link="carriage"/><origin xyz="0 0 0.1"/>
  <axis xyz="0.6 0 0.8"/><limit lower="-0.3" upper="0.5" effort="1" velocity="1"/></joint>
<joint name="shoulder" type="revolute"><parent link="carriage"/><child link="arm"/><origin xyz="0 0 0.08" rpy="0.2 0 0"/>
  <axis xyz="0 1 0"/><limit lower="-2.5" upper="2.5" effort="1" velocity="1"/></joint>
<joint name="elbow" type="revolute"><parent link="arm"/><child link="wrist"/><origin xyz="0.3 0 0"/>
  <axis xyz="0 0 1"/><limit lower="-2.5" upper="2.5" effort="1" velocity="1"/>
  <mimic joint="shoulder" multiplier="-1.5" offset="0.2"/></joint>
<joint name="lift" type="prismatic"><parent link="wrist"/><child link="tip"/><origin xyz="0 0 0.1"/>
  <axis xyz="0 0 1"/><limit lower="0" upper="0.2" effort="1" velocity="1"/>
  <mimic joint="slide" multiplier="0.5" offset="0.05"/></joint>
</robot>"""


def test_compiled_clearance_with_prismatic_and_mimic_joints():
    model = CollisionModel.from_urdf(SLIDER, end_link="tip", obstacles=_world(), allowed_collisions=[])
    assert model.n == 2 and model.num_self_pairs > 0
    q = _configs(model, 120, seed=6)
    _check(model, q)
    c, grad = model.smooth_distance_and_gradient(q[:4], T)
    h = 1e-6
    for j in range(model.n):
        dq = torch.zeros(model.n, dtype=torch.float64)
        dq[j] = h
        fd = (model(q[:4] + dq, smooth=T) - model(q[:4] - dq, smooth=T)) / (2 * h)
        torch.testing.assert_close(grad[:, j], fd, atol=1e-6, rtol=0)
