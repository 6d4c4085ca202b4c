"""Paths from distant configurations to the manifold, following the field with fixed joint-space steps."""
import math

import pytest
import torch

from torch_manifold import ManifoldGP, path_to_manifold

from projection_fields import panda, planar


def _random_starts(count, n, seed):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(count, n, generator=g, dtype=torch.float64) * 2 - 1) * math.pi


def test_paths_end_on_the_manifold_with_bounded_steps():
    task, target, gp, samples = planar()
    q0 = _random_starts(40, 3, 0)
    p = path_to_manifold(gp, q0, step_size=0.05, task=task, target=target)
    assert p.points.shape[0] == 40 and p.points.shape[-1] == 3
    assert float(p.field_converged.double().mean()) > 0.9
    conv = p.field_converged
    assert float(p.distance[conv].max()) <= 1e-4
    assert not bool(p.converged.any())  # with a task: |f(q) - p*| <= task_tol (1e-6), which field-only ends miss
    assert float(p.residual_norm[conv].max()) < 2e-2  # the field's own accuracy; refinement gives 1e-8
    r0 = task.residual(q0, target).norm(dim=-1)
    assert p.residual_norm[conv].median() < 0.05 * r0[conv].median()
    for i, path in enumerate(p.as_list()):
        assert path.shape == (int(p.lengths[i]), 3)
        torch.testing.assert_close(path[0], q0[i])
        torch.testing.assert_close(path[-1], p.end[i])
        steps = (path[1:] - path[:-1]).norm(dim=-1)
        assert steps.numel() == 0 or float(steps.max()) <= 0.05 + 1e-12
    # ragged: different starts need different numbers of steps; padding repeats the end point
    assert int(p.lengths.max()) > int(p.lengths.min())
    i = int(torch.argmin(p.lengths))
    pad = p.points.shape[1] - int(p.lengths[i])
    torch.testing.assert_close(p.points[i, int(p.lengths[i]):], p.end[i].expand(pad, -1))
    assert torch.equal(p.accepted_steps, p.lengths - 1)


def test_field_distance_decreases_along_each_path():
    task, target, gp, samples = panda()
    q0 = samples.q[:10] + 0.4 * torch.randn(10, 7, dtype=torch.float64)
    p = path_to_manifold(gp, q0, step_size=0.05, max_steps=300)
    assert bool(p.converged.all())
    d = gp.distance(p.points.reshape(-1, 7)).reshape(p.points.shape[:2])
    assert bool((d[:, 1:] <= d[:, :-1] + 1e-12).all())


def test_single_start_and_max_steps_cap():
    task, target, gp, samples = planar()
    q0 = _random_starts(1, 3, 1)[0]
    p = path_to_manifold(gp, q0, step_size=0.01, max_steps=3)
    assert len(p) == 1 and p.path(0).shape[0] <= 4
    assert int(p.accepted_steps[0]) <= 3


def test_path_errors():
    task, target, gp, samples = planar()
    with pytest.raises(ValueError, match="dimension 3"):
        path_to_manifold(gp, torch.zeros(2, 4))
    with pytest.raises(ValueError, match="NaN"):
        path_to_manifold(gp, torch.full((3,), float("nan")))
    with pytest.raises(ValueError, match="step_size"):
        path_to_manifold(gp, torch.zeros(3), step_size=0.0)
    with pytest.raises(ValueError, match="max_steps"):
        path_to_manifold(gp, torch.zeros(3), max_steps=0)
    with pytest.raises(RuntimeError, match="not fitted"):
        path_to_manifold(ManifoldGP(3), torch.zeros(3))


def test_retried_steps_leave_no_repeated_waypoints():
    task, target, gp, samples = panda()
    q0 = samples.q[:10] + 0.4 * torch.randn(10, 7, dtype=torch.float64)
    p = path_to_manifold(gp, q0, step_size=0.3, max_steps=300)
    for path in p.as_list():
        assert bool(((path[1:] - path[:-1]).norm(dim=-1) > 0).all())
