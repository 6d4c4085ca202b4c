"""torch.optim adapter: trajectories with a smoothness term and a manifold terminal cost reach the manifold."""
import pytest
import torch

from torch_manifold.integrations import optimize_trajectory
from torch_manifold.projection import refine_to_task

from projection_fields import near_manifold_starts, panda, planar


@pytest.mark.parametrize("optimizer,iterations", [("lbfgs", 10), ("adam", 300)])
def test_trajectory_reaches_the_planar_manifold(optimizer, iterations):
    task, target, gp, samples = planar()
    start = near_manifold_starts(samples, 4, 0.6, seed=0)
    start = start[gp.distance(start) > 0.1]
    out = optimize_trajectory(gp, start, horizon=8, optimizer=optimizer, iterations=iterations)
    assert out.trajectory.shape == (start.shape[0], 8, 3)
    assert float(out.terminal_distance.max()) < 0.02
    end_residual = task.residual(out.trajectory[:, -1], target).norm(dim=-1)
    start_residual = task.residual(start, target).norm(dim=-1)
    assert bool((end_residual < 0.2 * start_residual).all())
    # smooth: waypoints evenly spread, no jump larger than a few times the mean step
    steps = torch.diff(torch.cat((start.unsqueeze(1), out.trajectory), 1), dim=1).norm(dim=-1)
    assert bool((steps.max(1).values < 3.0 * steps.mean(1)).all())
    # and the end point refines to an exact solution nearby
    ref = refine_to_task(task, target, out.trajectory[:, -1])
    assert bool(ref.converged.all())


def test_every_waypoint_cost_on_panda_holds_the_task():
    task, target, gp, samples = panda()
    start = samples.q[:2] + 0.05
    d0 = gp.distance(start)
    out = optimize_trajectory(gp, start, horizon=4, waypoints="all", iterations=5, manifold_weight=1000.0)
    d = gp.distance(out.trajectory.reshape(-1, 7))
    assert float(d.max()) < 0.05 * float(d0.min())


def test_optim_errors():
    task, target, gp, samples = planar()
    with pytest.raises(ValueError, match="optimizer"):
        optimize_trajectory(gp, samples.q[:1], optimizer="sgd")
    with pytest.raises(ValueError, match="horizon"):
        optimize_trajectory(gp, samples.q[:1], horizon=0)
    with pytest.raises(ValueError, match="init"):
        optimize_trajectory(gp, samples.q[:1], horizon=3, init=torch.zeros(1, 2, 3))
    with pytest.raises(ValueError, match="iterations"):
        optimize_trajectory(gp, samples.q[:1], iterations=-1)
    with pytest.raises(ValueError, match="smoothness_weight"):
        optimize_trajectory(gp, samples.q[:1], smoothness_weight=float("nan"))
    with pytest.raises(ValueError, match="NaN"):
        optimize_trajectory(gp, samples.q[:1], horizon=2, init=torch.full((1, 2, 3), float("nan")))
