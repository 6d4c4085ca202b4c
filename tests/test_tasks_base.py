"""PlanarArm, FunctionTask and the TaskMap contract: values, Jacobians, validation."""
import math

import pytest
import torch
from torch.autograd import gradcheck

from torch_manifold import FunctionTask, PlanarArm, TaskMap

LENGTHS = (0.3, 0.25, 0.2)


def test_planar_arm_known_values():
    arm = PlanarArm(LENGTHS)
    q = torch.tensor([[0.0, 0.0, 0.0], [math.pi / 2, 0.0, 0.0], [0.0, math.pi / 2, -math.pi / 2]], dtype=torch.float64)
    expected = torch.tensor([[0.75, 0.0], [0.0, 0.75], [0.5, 0.25]], dtype=torch.float64)
    torch.testing.assert_close(arm(q), expected, atol=1e-15, rtol=0)


@pytest.mark.parametrize("components", [("x", "y"), ("x",), ("y",)])
def test_planar_arm_jacobian_gradcheck(components):
    arm = PlanarArm(LENGTHS, components=components)
    target = torch.zeros(len(components), dtype=torch.float64)
    q = torch.randn(4, 3, dtype=torch.float64, requires_grad=True)
    assert gradcheck(lambda x: arm.residual(x, target), (q,))
    J = arm.jacobian(q.detach())
    J_ad = torch.func.vmap(torch.func.jacrev(lambda x: arm.residual(x, target)))(q.detach())
    torch.testing.assert_close(J, J_ad, atol=1e-14, rtol=0)


def test_single_vector_and_broadcast_targets():
    arm = PlanarArm(LENGTHS)
    q = torch.randn(5, 3, dtype=torch.float64)
    r_batch = arm.residual(q, torch.tensor([0.1, 0.2]))
    r_one = arm.residual(q[2], torch.tensor([0.1, 0.2]))
    torch.testing.assert_close(r_one, r_batch[2])
    per_row = torch.randn(5, 2, dtype=torch.float64)
    torch.testing.assert_close(arm.residual(q, per_row), arm(q) - per_row)
    assert arm.jacobian(q[0]).shape == (2, 3)


def test_float32_module_and_state_dict():
    arm = PlanarArm(LENGTHS).to(torch.float32)
    assert arm.link_lengths.dtype == torch.float32 and arm.lower.dtype == torch.float32
    out = arm(torch.zeros(2, 3, dtype=torch.float64))
    assert out.dtype == torch.float32
    arm2 = PlanarArm((1.0, 1.0, 1.0))
    arm2.load_state_dict(PlanarArm(LENGTHS).state_dict())
    torch.testing.assert_close(arm2.link_lengths, torch.tensor(LENGTHS, dtype=torch.float64))


def test_wrap_only_periodic_joints():
    task = FunctionTask(lambda x: x[:1] + x[1:], 2, 1, periodic=torch.tensor([True, False]))
    q = torch.tensor([[3 * math.pi / 2, 3 * math.pi / 2]], dtype=torch.float64)
    w = task.wrap(q)
    torch.testing.assert_close(w, torch.tensor([[-math.pi / 2, 3 * math.pi / 2]], dtype=torch.float64))


def centre_of_mass(q):
    """Planar arm's centre of mass (uniform links of masses 3, 2, 1): a non-kinematic task map."""
    lengths = torch.tensor(LENGTHS, dtype=q.dtype)
    masses = torch.tensor([3.0, 2.0, 1.0], dtype=q.dtype)
    phi = torch.cumsum(q, 0)
    seg = torch.stack((lengths * torch.cos(phi), lengths * torch.sin(phi)), -1)
    joints = torch.cat((torch.zeros(1, 2, dtype=q.dtype), torch.cumsum(seg, 0)[:-1]), 0)
    centres = joints + 0.5 * seg
    return (masses[:, None] * centres).sum(0) / masses.sum()


def test_function_task_non_kinematic_jacobian():
    task = FunctionTask(centre_of_mass, n=3, m=2)
    q = torch.randn(6, 3, dtype=torch.float64)
    J = task.jacobian(q)
    eps = 1e-6
    fd = torch.stack([(task(q + eps * e) - task(q - eps * e)) / (2 * eps) for e in torch.eye(3, dtype=torch.float64)],
                     -1)
    torch.testing.assert_close(J, fd, atol=1e-8, rtol=0)
    assert gradcheck(lambda x: task.residual(x, torch.zeros(2)), (q.clone().requires_grad_(),))


def test_function_task_batched_and_user_jacobian():
    arm = PlanarArm(LENGTHS)
    batched = FunctionTask(arm, n=3, m=2, batched=True)
    user = FunctionTask(arm, n=3, m=2, batched=True, jacobian_fn=arm.jacobian)
    q = torch.randn(7, 3, dtype=torch.float64)
    torch.testing.assert_close(batched.jacobian(q), arm.jacobian(q), atol=1e-14, rtol=0)
    torch.testing.assert_close(user.jacobian(q), arm.jacobian(q))


def test_bad_inputs_are_named():
    arm = PlanarArm(LENGTHS)
    with pytest.raises(ValueError, match="3 columns"):
        arm(torch.zeros(4, 2))
    with pytest.raises(ValueError, match=r"shape \(B, 3\)"):
        arm(torch.zeros(2, 2, 3))
    with pytest.raises(ValueError, match="NaN"):
        arm(torch.tensor([0.0, float("nan"), 0.0]))
    with pytest.raises(ValueError, match="target must have shape"):
        arm.residual(torch.zeros(1, 3), torch.zeros(3))
    with pytest.raises(ValueError, match="target contains NaN"):
        arm.residual(torch.zeros(1, 3), torch.tensor([0.0, float("inf")]))
    with pytest.raises(ValueError, match="does not match q batch"):
        arm.residual(torch.zeros(4, 3), torch.zeros(3, 2))
    with pytest.raises(TypeError, match="torch.Tensor"):
        arm([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="link_lengths"):
        PlanarArm((0.3, -1.0))
    with pytest.raises(ValueError, match="components"):
        PlanarArm(LENGTHS, components=("z",))
    with pytest.raises(ValueError, match="lower < upper"):
        TaskMap(2, 1, lower=torch.zeros(2), upper=torch.zeros(2))
    bad = FunctionTask(lambda x: x, n=3, m=2)
    with pytest.raises(ValueError, match="fn returned shape"):
        bad(torch.zeros(1, 3))


# ---------------------------------------------------------------------------- planar small-batch kernel
@pytest.mark.parametrize("components", [("x", "y"), ("y",), ("y", "x")])
def test_planar_small_batch_kernel_equals_the_torch_path(components):
    from torch_manifold.tasks.planar import PLANAR_MAX_BATCH

    fast, ref = PlanarArm(LENGTHS, components=components), PlanarArm(LENGTHS, components=components, backend="torch")
    g = torch.Generator().manual_seed(0)
    for B in (1, 5, PLANAR_MAX_BATCH):
        q = (torch.rand(B, 3, generator=g, dtype=torch.float64) * 2 - 1) * 4  # angles beyond +-pi too
        for target in (fast.check_target(torch.rand(len(components), generator=g)),
                       fast.check_target(torch.rand(B, len(components), generator=g, dtype=torch.float64))):
            r, J = fast.linearize(q, target)
            r_ref, J_ref = ref.linearize(q, target)
            assert r.shape == r_ref.shape and J.shape == J_ref.shape and r.dtype == J.dtype == torch.float64
            torch.testing.assert_close(r, r_ref, atol=1e-12, rtol=0)
            torch.testing.assert_close(J, J_ref, atol=1e-12, rtol=0)


def test_planar_small_batch_kernel_is_used_only_where_it_may_be(monkeypatch):
    from torch_manifold.tasks.planar import PLANAR_MAX_BATCH

    arm = PlanarArm(LENGTHS)
    calls = []
    original = arm._numpy_linearize
    monkeypatch.setattr(arm, "_numpy_linearize", lambda: calls.append(1) or original())
    target = arm.check_target(torch.tensor([0.3, 0.4]))
    q = torch.zeros(2, 3, dtype=torch.float64)
    arm.linearize(q, target)
    arm.linearize(torch.zeros(PLANAR_MAX_BATCH + 1, 3, dtype=torch.float64), target)  # big batch: torch
    r, _ = arm.linearize(q.clone().requires_grad_(), target)  # autograd: torch
    assert r.requires_grad
    torch.func.vmap(lambda x: arm.linearize(x[None], target)[0])(q)  # torch.func: torch
    arm.float()
    arm.linearize(q.float(), arm.check_target(torch.tensor([0.3, 0.4])))  # float32: torch
    assert calls == [1]


def test_planar_small_batch_kernel_follows_new_link_lengths():
    arm, ref = PlanarArm((1.0, 1.0, 1.0)), PlanarArm((1.0, 1.0, 1.0), backend="torch")
    q = torch.tensor([[0.3, -0.2, 0.9]], dtype=torch.float64)
    target = arm.check_target(torch.zeros(2))
    arm.linearize(q, target)
    for task in (arm, ref):
        task.load_state_dict(PlanarArm(LENGTHS).state_dict())  # in-place copy into the buffer
    torch.testing.assert_close(arm.linearize(q, target)[1], ref.linearize(q, target)[1], atol=1e-15, rtol=0)
    for task in (arm, ref):
        task.float().double()  # new buffers, rounded to float32 on the way
    torch.testing.assert_close(arm.linearize(q, target)[0], ref.linearize(q, target)[0], atol=1e-15, rtol=0)
    with pytest.raises(ValueError, match="unknown backend"):
        PlanarArm(LENGTHS, backend="numpy")


def test_check_target_remembers_a_tensor_and_sees_in_place_changes():
    arm = PlanarArm(LENGTHS)
    target = torch.tensor([0.3, 0.4], dtype=torch.float64)
    first = arm.check_target(target)
    assert arm.check_target(target) is first  # the same tensor again: the remembered result
    target[0] = 0.5  # the caller changes it in place
    second = arm.check_target(target)
    assert second is not first and second.tolist() == [[0.5, 0.4]]
    given = torch.tensor([0.25, 0.5], dtype=torch.float32)  # converted: the result is a copy, not a view
    checked = arm.check_target(given)
    checked[0, 1] = 9.0  # the caller changes the checked result in place: it is not served again
    assert arm.check_target(given).tolist() == [[0.25, 0.5]]
    with pytest.raises(ValueError, match="does not match q batch"):  # the batch check runs on every call
        arm.check_target(target.expand(3, 2), 2)
    target[1] = float("nan")
    with pytest.raises(ValueError, match="target contains NaN"):
        arm.check_target(target)
    fresh = torch.tensor([0.3, 0.4], dtype=torch.float64)
    assert arm.check_target(fresh).dtype == torch.float64
    arm.float()  # a move forgets: the same tensor now gives a float32 result
    assert arm.check_target(fresh).dtype == torch.float32


def test_values_derived_from_the_limits_follow_every_change_of_them():
    """``TaskMap.derived`` (the seed box, the joint space) is served from its cache only while the limit buffers
    are the same: changed in place, replaced, or moved by ``.to()``, the value is built again from them."""
    from torch_manifold import robots
    from torch_manifold.space import resolve_space

    panda = robots.load("panda")
    lower, upper = panda.seed_bounds()
    assert panda.seed_bounds()[0] is lower  # unchanged buffers: the cached value
    panda.lower[0] = -1.0  # in place
    assert float(panda.seed_bounds()[0][0]) == -1.0
    panda.upper = panda.upper.clone()  # replaced
    panda.upper[1] = 0.5
    assert float(panda.seed_bounds()[1][1]) == 0.5
    q = torch.full((1, 7), 3.5, dtype=torch.float64)
    assert float(resolve_space(panda).wrap(q)[0, 0]) == 3.5
    panda.periodic[0] = True  # in place: joint 0 now wraps
    assert float(resolve_space(panda).wrap(q)[0, 0]) == pytest.approx(3.5 - 2 * math.pi)
    panda.to(torch.float32)
    assert panda.seed_bounds()[0].dtype == torch.float32 and panda.dtype == torch.float32
