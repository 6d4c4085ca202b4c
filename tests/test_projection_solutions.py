"""Solutions drawn from the field alone, spread by farthest-point selection, refined to exact IK."""
import pytest
import torch

from torch_manifold import ManifoldGP, manifold_solutions
from torch_manifold.projection import farthest_point_indices

from projection_fields import panda, planar


@pytest.mark.parametrize("which", ["planar", "panda"])
def test_solutions_are_exact_and_spread(which):
    task, target, gp, samples = planar() if which == "planar" else panda()
    g = torch.Generator().manual_seed(0)
    sol = manifold_solutions(gp, 12, task=task, target=target, n_candidates=400, generator=g)
    assert len(sol) == 12 and sol.n_valid >= 12
    assert float(task.residual(sol.q, target).norm(dim=-1).max()) <= 1e-8
    # farthest-point selection spreads them: their closest pair is farther apart than in a random pick
    dmin = torch.pdist(sol.q).min()
    g2 = torch.Generator().manual_seed(1)
    sub = samples.q[torch.randperm(samples.q.shape[0], generator=g2)[:12]]
    assert dmin > 0.5 * torch.pdist(sub).min()
    assert dmin > 1e-3


def test_field_only_solutions_are_near_the_manifold():
    task, target, gp, samples = planar()
    sol = manifold_solutions(gp, 10, n_candidates=200, generator=torch.Generator().manual_seed(2))
    assert sol.residual_norm is None
    assert float(task.residual(sol.q, target).norm(dim=-1).max()) < 5e-2


def test_farthest_point_indices_ground_truth():
    pts = torch.tensor([[0.0], [1.0], [0.1], [5.0], [2.9]])
    assert farthest_point_indices(pts, 3).tolist() == [0, 3, 4]
    assert farthest_point_indices(pts, 10).numel() == 5


def test_solution_errors():
    task, target, gp, samples = planar()
    with pytest.raises(ValueError, match="n_solutions"):
        manifold_solutions(gp, 0)
    with pytest.raises(ValueError, match="n_candidates"):
        manifold_solutions(gp, 10, n_candidates=5)
    with pytest.raises(RuntimeError, match="not fitted"):
        manifold_solutions(ManifoldGP(3), 4)
    with pytest.raises(RuntimeError, match="none of"):
        manifold_solutions(gp, 2, n_candidates=4, lower=torch.full((3,), 50.0), upper=torch.full((3,), 51.0))
