"""The query layer with a real collision model: ``CollisionModel.is_free`` as the ``collision=`` test of
``project`` and ``manifold_solutions`` on the Panda pose manifold, with an obstacle on the elbow's arc."""
import pytest
import torch

import torch_manifold as tm
from torch_manifold import manifold_solutions, project
from torch_manifold.collision import CollisionModel, Sphere

from projection_fields import near_manifold_starts, panda


@pytest.fixture(scope="module")
def blocked_panda():
    task, target, gp, samples = panda()
    elbow = tm.ChainTask.from_urdf(tm.robots.urdf_path("panda"), end_link="panda_link4", kind="position")
    centre = elbow(samples.q[10, : elbow.n]).tolist()  # the elbow of one sample: part of the manifold is blocked
    model = CollisionModel.from_task(task, obstacles=[Sphere(centre, 0.08)])
    free = model.is_free(samples.q)
    assert 0.2 < float(free.double().mean()) < 0.9
    return task, target, gp, samples, model


def test_projected_rows_in_collision_are_not_converged(blocked_panda):
    task, target, gp, samples, model = blocked_panda
    q0 = near_manifold_starts(samples, 60, 0.05, seed=31)
    out = project(gp, q0, max_steps=2, task=task, target=target, refine=True, collision=model.is_free)
    free = model.is_free(out.q)
    exact = task.residual(out.q, target).norm(dim=-1) <= 1e-10
    assert torch.equal(out.free, free)
    assert torch.equal(out.converged, exact & free)
    assert bool((exact & ~free).any()) and bool((exact & free).any())
    assert torch.equal(out.has_status("in_collision"), exact & ~free)


def test_manifold_solutions_are_free(blocked_panda):
    task, target, gp, samples, model = blocked_panda
    sol = manifold_solutions(gp, 8, task=task, target=target, n_candidates=200,
                             generator=torch.Generator().manual_seed(4), collision=model.is_free)
    assert len(sol) == 8 and sol.n_in_collision > 0
    assert bool(model.is_free(sol.q).all())
    assert float(task.residual(sol.q, target).norm(dim=-1).max()) <= 1e-8
