"""k-D manifolds: the frontier explorer on the 3-link arm with the 1-D task x = 0.05 (a 2-D manifold)."""
import pytest
import torch

from torch_manifold import PlanarArm
from torch_manifold.sampling import sample_manifold

from _sampling_truth import LINKS, nearest_distance, wrap, x_task_area, x_task_surface

BETA = 0.6


def test_frontier_covers_the_surface_without_holes():
    task = PlanarArm(LINKS, components=("x",))
    s = sample_manifold(task, torch.tensor([0.05]), step=BETA, seed=0)
    assert s.settings["manifold_dim"] == 2
    assert not bool(s.settings["budget_hit"].any())
    assert float(task.residual(s.q, torch.tensor([0.05])).abs().max()) <= 1e-6
    truth = x_task_surface(0.05, count=64)
    gap = nearest_distance(truth, s.q)
    # no hole wider than ~2 beta: every analytic point is within beta of a sample
    assert float(gap.max()) <= BETA, float(gap.max())
    # deduplication: no two samples closer than beta / 2
    d = wrap(s.q[:, None, :] - s.q[None, :, :]).norm(dim=-1) + torch.eye(len(s), dtype=s.q.dtype) * 10
    assert float(d.min()) >= 0.5 * BETA - 1e-9
    # sample count ~ area / beta^2 (a lattice of spacing between beta/2 and beta)
    assert 100 < len(s) < 4000


def test_the_paper_2d_example_is_covered_with_one_sample_per_step_squared():
    task = PlanarArm(LINKS, components=("x",))
    beta = 0.25
    s = sample_manifold(task, torch.tensor([0.05]), step=beta, max_samples=100000, seed=0)
    assert not bool(s.settings["budget_hit"].any())
    expected = x_task_area(0.05) / beta**2  # area by quadrature, independent of the sampler
    assert expected / 1.5 <= len(s) <= 1.5 * expected
    gap = nearest_distance(x_task_surface(0.05, count=100), s.q)
    assert float(gap.max()) <= beta  # every point of the manifold within a step of a sample


def test_frontier_zigzag_projection_stays_near():
    task = PlanarArm(LINKS, components=("x",))
    with pytest.warns(RuntimeWarning, match="budget"):
        s = sample_manifold(task, torch.tensor([0.05]), method="zigzag", step=0.7, seed=0, max_samples=200)
    assert len(s) == 200 and bool(s.settings["budget_hit"].all())
    r = task.residual(s.q, torch.tensor([0.05])).abs()
    assert float(r.max()) < 0.1 and float(r.mean()) < 0.03


def test_panda_position_task_explores_a_4d_manifold():
    from torch_manifold import robots

    panda = robots.load("panda", kind="position")
    target = torch.tensor([0.4, 0.1, 0.5])
    with pytest.warns(RuntimeWarning, match="budget"):
        s = sample_manifold(panda, target, step=0.5, periodic=True, max_samples=120, seed=0)
    assert s.settings["manifold_dim"] == 4 and len(s) == 120
    assert float(panda.residual(s.q, target).norm(dim=-1).max()) <= 1e-6
    d = wrap(s.q[:, None, :] - s.q[None, :, :]).norm(dim=-1) + torch.eye(len(s), dtype=s.q.dtype) * 10
    assert float(d.min()) >= 0.25 - 1e-9
