"""theseus adapter: a CostFunction with error d(q), solved by theseus' Gauss-Newton and LM.

theseus-ai is part of the development install (scripts/install.sh), so these tests fail rather than skip
when it is missing; only an install made with ``TM_SKIP_THESEUS=1`` skips them, and says so.
"""
import os

import pytest
import torch

if os.environ.get("TM_SKIP_THESEUS", "0") == "1":
    pytest.skip("TM_SKIP_THESEUS=1: theseus-ai was not installed on purpose", allow_module_level=True)

import theseus as th  # noqa: E402  (an ImportError here is a broken install, not a reason to skip)

from torch_manifold.integrations import ManifoldDistanceCostFunction, closest_point, closest_point_layer  # noqa: E402

from projection_fields import near_manifold_starts, panda, planar  # noqa: E402


def test_cost_function_error_and_jacobian_match_the_field():
    task, target, gp, samples = planar()
    q0 = near_manifold_starts(samples, 5, 0.2, seed=0)
    q = th.Vector(tensor=q0.clone(), name="q")
    cost = ManifoldDistanceCostFunction(q, gp, th.ScaleCostWeight(torch.tensor(1.0, dtype=torch.float64)))
    assert cost.dim() == 1
    (J,), err = cost.jacobians()
    res = gp.query(q0)
    torch.testing.assert_close(err, res.distance.unsqueeze(-1))
    torch.testing.assert_close(cost.error(), res.distance.unsqueeze(-1))
    torch.testing.assert_close(J, res.distance_gradient.unsqueeze(1))
    twin = cost.copy(new_name="twin")
    assert twin.name == "twin" and twin.field is gp
    torch.testing.assert_close(twin.error(), cost.error())


@pytest.mark.parametrize("optimizer", ["gauss_newton", "levenberg_marquardt"])
@pytest.mark.parametrize("which", ["planar", "panda"])
def test_theseus_layer_solves_to_the_manifold(optimizer, which):
    task, target, gp, samples = planar() if which == "planar" else panda()
    q0 = near_manifold_starts(samples, 6, 0.15, seed=1)
    q0 = q0[gp.distance(q0) > 0.02]
    q = closest_point(gp, q0, optimizer=optimizer, max_iterations=10)
    # every start ends at least 5x closer to the manifold than it began (row by row)
    assert bool((gp.distance(q) < 0.2 * gp.distance(q0)).all())
    r0 = task.residual(q0, target).norm(dim=-1)
    r = task.residual(q, target).norm(dim=-1)
    assert bool((r < 0.5 * r0).all())
    # the reference term keeps the answer close to where it started
    assert float((q - q0).norm(dim=-1).max()) < 3.0 * float(gp.distance(q0).max())


def test_layer_runs_with_the_documented_inputs():
    task, target, gp, samples = planar()
    q0 = near_manifold_starts(samples, 3, 0.15, seed=2)
    layer = closest_point_layer(gp, max_iterations=5)
    out, info = layer.forward({"q": q0.clone(), "q_ref": q0.clone()}, optimizer_kwargs={"track_best_solution": True})
    assert out["q"].shape == q0.shape
    assert float(gp.distance(info.best_solution["q"]).max()) < float(gp.distance(q0).max())


def test_theseus_dimension_error():
    task, target, gp, samples = planar()
    with pytest.raises(ValueError, match="dof"):
        ManifoldDistanceCostFunction(th.Vector(4, name="q"), gp, th.ScaleCostWeight(1.0))
    with pytest.raises(ValueError, match="optimizer"):
        closest_point_layer(gp, optimizer="adam")


def test_closest_point_inputs_follow_the_library_rules():
    task, target, gp, samples = planar()
    empty = closest_point(gp, torch.zeros(0, 3, dtype=torch.float64))
    assert empty.shape == (0, 3)
    q0 = near_manifold_starts(samples, 2, 0.15, seed=3)
    single = closest_point(gp, q0[0], max_iterations=5)
    assert single.shape == (3,)
    torch.testing.assert_close(single, closest_point(gp, q0[:1], max_iterations=5)[0])
    half = closest_point(gp, q0.half(), max_iterations=5)
    assert half.dtype == torch.float16
    assert float(gp.distance(half.double()).max()) < float(gp.distance(q0).max())
    with pytest.raises(ValueError, match="q_ref"):
        closest_point(gp, q0, q_ref=q0[:1])
    with pytest.raises(ValueError, match="NaN"):
        closest_point(gp, torch.full((1, 3), float("nan")))
