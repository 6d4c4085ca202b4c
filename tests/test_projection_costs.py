"""Trajectory costs: distance-to-manifold (terminal / every waypoint) with analytic gradients, smoothness."""
import pytest
import torch
from _numeric import central_differences
from projection_fields import CircleField, near_manifold_starts, planar

from torch_manifold import ManifoldDistanceCost, ManifoldGP, TrajectoryCost, manifold_distance, smoothness_cost


def _traj(samples, B=4, H=5, scale=0.2, seed=0):
    return near_manifold_starts(samples, B * H, scale, seed=seed).reshape(B, H, -1)


def test_manifold_distance_value_and_gradient_match_the_field():
    task, target, gp, samples = planar()
    q = near_manifold_starts(samples, 6, 0.2, seed=1)
    q = q[gp.distance(q) > 1e-3].requires_grad_(True)
    d = manifold_distance(gp, q)
    torch.testing.assert_close(d, gp.distance(q.detach()))
    (grad,) = torch.autograd.grad(d.sum(), q)
    torch.testing.assert_close(grad, gp.query(q.detach()).distance_gradient)
    # the squared form agrees with finite differences of d^2 / 2
    assert torch.autograd.gradcheck(lambda x: manifold_distance(gp, x, squared=True), (q,), eps=1e-6, atol=1e-6)



def test_squared_distance_gradient_vanishes_on_the_manifold():
    # exact field: d = 0 on the circle, so the gradient of d^2 / 2 is exactly 0 there (and nowhere NaN)
    field = CircleField()
    on = torch.tensor([[1.0, 0.0], [0.6, -0.8]], dtype=torch.float64, requires_grad=True)
    manifold_distance(field, on, squared=True).sum().backward()
    assert torch.equal(on.grad, torch.zeros_like(on))
    # the GP: at the samples the gradient matches finite differences of d^2 / 2 and is >10x smaller than
    # at points 0.2 rad away (d ~ 3e-3 at a sample: it is the GP's noise floor, not exactly 0)
    task, target, gp, samples = planar()
    half_sq = lambda x: 0.5 * gp.distance(x) ** 2  # noqa: E731
    near = samples.q[:6].clone().requires_grad_(True)
    manifold_distance(gp, near, squared=True).sum().backward()
    torch.testing.assert_close(near.grad, central_differences(half_sq, near.detach()), atol=1e-7, rtol=1e-4)
    off = near_manifold_starts(samples, 6, 0.2, seed=3).requires_grad_(True)
    manifold_distance(gp, off, squared=True).sum().backward()
    assert float(near.grad.norm(dim=-1).max()) < 0.1 * float(off.grad.norm(dim=-1).median())


def test_terminal_and_all_waypoint_costs():
    task, target, gp, samples = planar()
    traj = _traj(samples)
    d = gp.distance(traj.reshape(-1, 3)).reshape(4, 5)
    term = ManifoldDistanceCost(gp, "terminal", weight=2.0)(traj)
    torch.testing.assert_close(term, 2.0 * 0.5 * d[:, -1] ** 2)
    every = ManifoldDistanceCost(gp, "all")(traj)
    torch.testing.assert_close(every, 0.5 * (d**2).sum(-1))
    l1 = ManifoldDistanceCost(gp, "all", squared=False)(traj[0])
    torch.testing.assert_close(l1, d[0].sum())
    traj = traj.clone().requires_grad_(True)
    ManifoldDistanceCost(gp, "terminal")(traj).sum().backward()
    assert float(traj.grad[:, :-1].abs().max()) == 0.0 and float(traj.grad[:, -1].abs().max()) > 0.0


def test_smoothness_cost_ground_truth():
    traj = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]]])
    assert float(smoothness_cost(traj)) == 1.0 + 4.0
    start = torch.tensor([0.0, -1.0])
    assert float(smoothness_cost(traj, start)) == 1.0 + 1.0 + 4.0
    assert float(smoothness_cost(traj, order=2)) == (-1.0) ** 2 + 2.0**2  # (0,2) - (1,0)
    total = TrajectoryCost(planar()[2], smoothness_weight=3.0)
    t = _traj(planar()[3])
    torch.testing.assert_close(total(t), ManifoldDistanceCost(planar()[2])(t) + 3.0 * smoothness_cost(t))


def test_cost_errors():
    task, target, gp, samples = planar()
    with pytest.raises(ValueError, match="waypoints"):
        ManifoldDistanceCost(gp, "middle")
    with pytest.raises(ValueError, match="dimension 3"):
        ManifoldDistanceCost(gp)(torch.zeros(2, 4, 5))
    with pytest.raises(ValueError, match=r"\(B, H, n\)"):
        ManifoldDistanceCost(gp)(torch.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        ManifoldDistanceCost(gp)(torch.full((2, 3, 3), float("nan")))
    with pytest.raises(RuntimeError, match="not fitted"):
        ManifoldDistanceCost(ManifoldGP(3))
    with pytest.raises(ValueError, match="order"):
        smoothness_cost(torch.zeros(1, 3, 2), order=3)
