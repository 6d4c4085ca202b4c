"""Solutions drawn from the field alone, spread by farthest-point selection, refined to exact IK."""
import pytest
import torch

from torch_manifold import ManifoldGP, manifold_solutions
from torch_manifold.projection import farthest_point_indices
from torch_manifold.projection.solutions import farthest_rows_torch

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


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_farthest_point_ground_truth_on_both_paths(dtype):
    pts = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.1, 0.0], [5.0, 0.0], [2.9, 0.0], [0.0, 2.8]], dtype=dtype)
    # from 0: (5, 0) at 5; then (0, 2.8) at 2.8 beats (2.9, 0), now 2.1 from (5, 0); then (2.9, 0)
    assert farthest_point_indices(pts, 4).tolist() == [0, 3, 5, 4]
    assert farthest_point_indices(pts, 2, first=3).tolist() == [3, 5]  # sqrt(5^2 + 2.8^2) > 5
    with pytest.raises(ValueError, match="first"):
        farthest_point_indices(pts, 2, first=6)


def test_the_numpy_farthest_points_are_the_torch_picks():
    g = torch.Generator().manual_seed(3)
    for N, n, k in ((1, 7, 1), (40, 3, 40), (200, 7, 32), (500, 7, 8)):
        pts = torch.randn(N, n, dtype=torch.float64, generator=g)
        first = int(torch.randint(N, (1,), generator=g))
        numpy_picks = farthest_point_indices(pts, k, first)
        torch_picks = farthest_rows_torch(pts, k, first)
        assert numpy_picks.dtype == torch.long and numpy_picks.tolist() == torch_picks.tolist()
        assert len(set(numpy_picks.tolist())) == k
        # each pick is the point farthest from those before it (a brute-force check of the greedy rule)
        d = torch.cdist(pts, pts)
        for i in range(1, k):
            gap = d[:, numpy_picks[:i]].min(1).values
            assert gap[numpy_picks[i]] == gap.max()


def test_farthest_points_break_rounding_ties_by_index_on_both_paths():
    # a point and a permutation of its coordinates are equally far from the origin; summed in another order their
    # squared norms can differ in the last bit, which must not decide the pick on either path
    g = torch.Generator().manual_seed(4)
    for _ in range(100):
        v = torch.randn(7, dtype=torch.float64, generator=g)
        pts = torch.stack((torch.zeros(7, dtype=torch.float64), 0.1 * v, v, v[torch.randperm(7, generator=g)]))
        assert farthest_point_indices(pts, 2).tolist() == [0, 2]
        assert farthest_rows_torch(pts, 2, 0).tolist() == [0, 2]
