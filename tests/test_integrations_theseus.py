"""theseus adapter: a CostFunction with error d(q), solved by theseus' Gauss-Newton and LM."""
import pytest
import torch

th = pytest.importorskip("theseus")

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
    assert float(gp.distance(q).max()) < 0.2 * float(gp.distance(q0).min())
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
