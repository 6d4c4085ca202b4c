"""The criteria of torch_manifold.redundancy: closed forms, gradients against finite differences, batching, dtype,
and the refusals of bad criteria."""
import math

import pytest
import torch

import torch_manifold as tm
from torch_manifold.collision import CollisionModel, Sphere
from torch_manifold.errors import ManifoldError
from torch_manifold.redundancy import (
    Clearance,
    InverseCondition,
    JointLimitMargin,
    Manipulability,
    Minimum,
    PostureDistance,
    WeightedSum,
    evaluate,
    value_and_gradient,
)
from torch_manifold.robots import PLANAR3_LINK_LENGTHS


def planar_manipulability(q: torch.Tensor, lengths) -> torch.Tensor:
    """sqrt(det(J J^T)) of a planar arm's tip position by Cauchy-Binet: the 2x2 minors of J are the cross products
    (p - o_i) x (p - o_j) of the tip p and the joint positions o_i (written out, no task code)."""
    angles = torch.cumsum(q, -1)
    links = torch.stack((torch.cos(angles), torch.sin(angles)), -1) * torch.as_tensor(lengths, dtype=q.dtype)[:, None]
    joints = torch.cat((torch.zeros_like(links[:, :1]), torch.cumsum(links, 1)[:, :-1]), 1)  # (B, n, 2)
    tip = links.sum(1, keepdim=True)
    a = tip - joints
    n = q.shape[-1]
    total = torch.zeros(q.shape[0], dtype=q.dtype)
    for i in range(n):
        for j in range(i + 1, n):
            total = total + (a[:, i, 0] * a[:, j, 1] - a[:, i, 1] * a[:, j, 0]) ** 2
    return total.sqrt()


def central_difference(f, q: torch.Tensor, h: float = 1e-6) -> torch.Tensor:
    """(B, n) gradient of f: (B, n) -> (B,) by central differences, one joint at a time."""
    cols = []
    for j in range(q.shape[1]):
        e = torch.zeros_like(q)
        e[:, j] = h
        with torch.no_grad():
            cols.append((f(q + e) - f(q - e)) / (2 * h))
    return torch.stack(cols, -1)


@pytest.fixture(scope="module")
def panda():
    return tm.robots.load("panda", kind="pose")


@pytest.fixture(scope="module")
def arm():
    return tm.robots.load("planar3")


def test_planar_manipulability_matches_cauchy_binet(arm):
    q = (torch.rand(64, 3, dtype=torch.float64) * 2 - 1) * math.pi
    ref = planar_manipulability(q, PLANAR3_LINK_LENGTHS)
    got = Manipulability(arm)(q)
    assert got.shape == (64,)
    torch.testing.assert_close(got, ref, rtol=1e-12, atol=1e-14)


def _panda_rows(panda, B=6, seed=1):
    g = torch.Generator().manual_seed(seed)
    lo, hi = panda.lower, panda.upper
    return lo + (hi - lo) * (0.1 + 0.8 * torch.rand(B, 7, dtype=torch.float64, generator=g))


@pytest.mark.parametrize("make", [
    lambda t: Manipulability(t),
    lambda t: Manipulability(t, rows=(0, 1, 2)),
    lambda t: InverseCondition(t),
    lambda t: JointLimitMargin(t, smooth=0.02),
    lambda t: PostureDistance(torch.zeros(7, dtype=torch.float64)),
    lambda t: Manipulability(t, link="panda_link6"),
    lambda t: 2.0 * Manipulability(t) + PostureDistance(torch.zeros(7, dtype=torch.float64)),
], ids=["manip", "manip_rows", "inv_cond", "margin_smooth", "posture", "manip_link", "sum"])
def test_gradients_match_finite_differences(panda, make):
    c = make(panda)
    q = _panda_rows(panda)
    value, grad = value_and_gradient(c, q)
    assert value.shape == (6,) and grad.shape == (6, 7)
    fd = central_difference(c, q)
    torch.testing.assert_close(grad, fd, rtol=1e-6, atol=1e-8)


def test_fast_path_equals_the_torch_path(panda):
    """The closed-form Jacobian derivative (numba chain) against autograd through the torch chain."""
    q = _panda_rows(panda, B=5, seed=3)
    for c in (Manipulability(panda), InverseCondition(panda), Manipulability(panda, rows=(3, 4, 5))):
        assert c.fast is not None
        v_fast, g_fast = c.value_and_gradient(q)
        x = q.clone().requires_grad_(True)
        v_torch = c(x)  # a graph is wanted: the torch path
        (g_torch,) = torch.autograd.grad(v_torch.sum(), x)
        torch.testing.assert_close(v_fast, v_torch.detach(), rtol=1e-12, atol=1e-14)
        torch.testing.assert_close(g_fast, g_torch, rtol=1e-10, atol=1e-12)


def test_joint_limit_margin_closed_form(panda):
    mid = 0.5 * (panda.lower + panda.upper)
    q = torch.stack((mid, panda.lower, mid.clone()))
    q[2, 3] = panda.lower[3] + 0.1 * (panda.upper[3] - panda.lower[3])  # joint 4 at a tenth of its range
    m = JointLimitMargin(panda)(q)
    torch.testing.assert_close(m, torch.tensor([0.5, 0.0, 0.1], dtype=torch.float64), rtol=0, atol=1e-12)
    smooth = JointLimitMargin(panda, smooth=0.01)(q)
    assert bool((smooth <= m + 1e-15).all()) and bool((smooth >= m - 0.01 * math.log(7)).all())


def test_joint_limit_margin_ignores_unlimited_joints():
    arm = tm.PlanarArm((1.0, 1.0, 1.0), lower=torch.tensor([-math.pi, -1.0, -math.pi]),
                       upper=torch.tensor([math.pi, 1.0, math.pi]))  # joints 1, 3: full turns (periodic)
    q = torch.tensor([[3.0, 0.5, -3.0]], dtype=torch.float64)
    torch.testing.assert_close(JointLimitMargin(arm)(q), torch.tensor([0.25], dtype=torch.float64))
    with pytest.raises(ManifoldError, match="no limited joint"):
        JointLimitMargin(tm.robots.load("planar3"))


def test_posture_distance_wraps_periodic_joints():
    ref = torch.tensor([3.0, 0.0], dtype=torch.float64)
    q = torch.tensor([[-3.0, 0.5]], dtype=torch.float64)  # 3 -> -3 is 2 pi - 6 the short way round
    short = 2 * math.pi - 6.0
    torch.testing.assert_close(PostureDistance(ref, periodic=True)(q), -torch.tensor([math.hypot(short, 0.5)]).double())
    torch.testing.assert_close(PostureDistance(ref)(q), -torch.tensor([math.hypot(6.0, 0.5)]).double())
    torch.testing.assert_close(PostureDistance(ref, "linf", periodic=True)(q), torch.tensor([-0.5]).double())
    with pytest.raises(ManifoldError, match="norm"):
        PostureDistance(ref, norm="l1")


def test_clearance_and_minimum_gradients(panda):
    world = CollisionModel.from_task(panda, obstacles=[Sphere([0.45, 0.0, 0.45], 0.08)], self_collision=False,
                                     narrow_phase=False)
    q = _panda_rows(panda, B=4, seed=5)
    c = Clearance(world, smooth=0.01)
    v, g = value_and_gradient(c, q)
    torch.testing.assert_close(v, world(q, smooth=0.01))
    torch.testing.assert_close(g, central_difference(c, q), rtol=1e-5, atol=1e-7)
    both = Minimum([c, JointLimitMargin(panda, smooth=0.02)])
    vb, gb = value_and_gradient(both, q)
    torch.testing.assert_close(vb, torch.minimum(v, JointLimitMargin(panda, smooth=0.02)(q)))
    torch.testing.assert_close(gb, central_difference(both, q), rtol=1e-5, atol=1e-7)


def test_criteria_follow_the_task_dtype():
    arm = tm.robots.load("planar3").float()
    q = torch.rand(8, 3)
    for c in (Manipulability(arm), InverseCondition(arm), PostureDistance(torch.zeros(3), periodic=True)):
        out = c(q)
        assert out.dtype == torch.float32 and out.shape == (8,)
    ref = planar_manipulability(q.double(), PLANAR3_LINK_LENGTHS)
    torch.testing.assert_close(Manipulability(arm)(q).double(), ref, rtol=1e-5, atol=1e-6)


def test_weighted_sum_operators(arm):
    q = torch.rand(5, 3, dtype=torch.float64)
    a, b = Manipulability(arm), PostureDistance(torch.zeros(3, dtype=torch.float64))
    torch.testing.assert_close((0.5 * a + b)(q), 0.5 * a(q) + b(q))
    torch.testing.assert_close(WeightedSum([(2.0, a), (-1.0, b)])(q), 2 * a(q) - b(q))
    torch.testing.assert_close((a & b)(q), torch.minimum(a(q), b(q)))


def test_bad_criteria_are_refused_by_name():
    q = torch.rand(4, 3, dtype=torch.float64)
    with pytest.raises(ManifoldError, match=r"to shape \(4,\), got \(4, 1\)"):
        evaluate(lambda x: x[:, :1], q)
    with pytest.raises(ManifoldError, match="NaN or inf at 1 of 4"):
        evaluate(lambda x: torch.where(torch.arange(4) == 2, torch.nan, x.sum(-1)), q)
    with pytest.raises(ManifoldError, match="not differentiable"):
        value_and_gradient(lambda x: (x.sum(-1) > 0).double(), q)
    with pytest.raises(ManifoldError, match="rows"):
        Manipulability(tm.robots.load("planar3"), rows=(0, 5))
