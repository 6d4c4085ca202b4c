"""One-step / iterated projection on real ManifoldGP fields: formulas, progress, refinement, gradients, errors."""
import copy
import math

import pytest
import torch

from torch_manifold import ManifoldGP, ManifoldProjection, project
from torch_manifold.projection import projection_step, refine_to_task

from projection_fields import CircleField, HoleyCircleField, near_manifold_starts, panda, planar


def test_step_formulas_match_their_definitions():
    task, target, gp, samples = planar()
    q = near_manifold_starts(samples, 64, 0.15, seed=1)
    res = gp.query(q)
    moving = res.distance > 1e-6
    d, g, gd = res.distance[moving], res.gradient[moving], res.distance_gradient[moving]
    qm = q[moving]
    # paper: length d along grad(phi)/|grad(phi)|
    dq = projection_step(gp, qm, method="field") - qm
    torch.testing.assert_close(dq.norm(dim=-1), d)
    torch.testing.assert_close(dq, d.unsqueeze(-1) * g / g.norm(dim=-1, keepdim=True))
    # Gauss-Newton on d: the linearisation d + grad d . dq vanishes, and dq is parallel to grad d
    dq = projection_step(gp, qm, method="gauss_newton") - qm
    torch.testing.assert_close(d + (gd * dq).sum(-1), torch.zeros_like(d), atol=1e-10, rtol=0)
    torch.testing.assert_close(dq, -d.unsqueeze(-1) * gd / gd.square().sum(-1, keepdim=True))
    # mean shift: the kernel-weighted mean move l^2 grad(phi) / phi
    dq = projection_step(gp, qm, method="mean_shift") - qm
    torch.testing.assert_close(dq, gp.lengthscale**2 * g / res.phi[moving].unsqueeze(-1))


def test_mean_shift_lands_exactly_on_a_single_sample():
    sample = torch.tensor([[0.3, -0.2, 0.5]], dtype=torch.float64)
    gp = ManifoldGP.fit(sample, lengthscale=0.4)
    q = sample + 0.3 * torch.randn(10, 3, dtype=torch.float64)
    torch.testing.assert_close(projection_step(gp, q, method="mean_shift"), sample.expand(10, -1))


@pytest.mark.parametrize("method", ["field", "gauss_newton", "mean_shift"])
def test_projection_reduces_distance_and_residual_near_the_manifold(method):
    task, target, gp, samples = planar()
    q0 = near_manifold_starts(samples, 200, 0.1, seed=2)
    r0 = task.residual(q0, target).norm(dim=-1)
    d0 = gp.distance(q0)
    out = project(gp, q0, max_steps=3, method=method, task=task, target=target)
    assert out.q.shape == q0.shape
    assert bool((out.distance <= d0 + 1e-12).all())  # the safeguard never accepts a worse point
    assert out.residual_norm.median() < 0.1 * r0.median()
    assert out.residual_norm.median() < 1e-2


def test_projection_reduces_the_residual_of_perturbed_samples_on_panda():
    task, target, gp, samples = panda()
    q0 = near_manifold_starts(samples, 100, 0.15, seed=3)
    out = project(gp, q0, max_steps=2, task=task, target=target)
    r0 = task.residual(q0, target).norm(dim=-1)
    assert out.residual_norm.median() < 0.2 * r0.median()


@pytest.mark.parametrize("which", ["planar", "panda"])
def test_refinement_reaches_1e_8(which):
    task, target, gp, samples = planar() if which == "planar" else panda()
    q0 = near_manifold_starts(samples, 50, 0.2, seed=4)
    out = project(gp, q0, max_steps=2, task=task, target=target, refine=True)
    assert bool(out.converged.all())
    assert float(task.residual(out.q, target).norm(dim=-1).max()) <= 1e-8
    # the refined point stays near the field's answer (minimum-norm Gauss-Newton)
    field_only = project(gp, q0, max_steps=2)
    assert float((out.q - field_only.q).norm(dim=-1).median()) < 0.1


@pytest.mark.parametrize("which", ["planar", "panda"])
def test_refinement_on_the_numpy_kernel_equals_the_torch_loop(which):
    """refine_to_task runs on the task's numpy kernel (planar arm, pinocchio Panda); the torch backend is its twin."""
    from torch_manifold import PlanarArm, robots

    task, target, gp, samples = planar() if which == "planar" else panda()
    twin = PlanarArm(task.link_lengths.tolist(), backend="torch") if which == "planar" else robots.load(
        "panda", kind=task.kind, backend="torch")
    q0 = near_manifold_starts(samples, 40, 0.2, seed=8)
    fast, ref = refine_to_task(task, target, q0, tol=1e-12), refine_to_task(twin, target, q0, tol=1e-12)
    assert bool(fast.converged.all()) and torch.equal(fast.converged, ref.converged)
    assert fast.iterations == ref.iterations and fast.q.dtype == ref.q.dtype == torch.float64
    torch.testing.assert_close(fast.q, ref.q, rtol=0, atol=1e-10)
    torch.testing.assert_close(fast.residual, ref.residual, rtol=0, atol=1e-12)


def test_refine_to_task_single_vector_and_residuals():
    task, target, gp, samples = planar()
    q = samples.q[0] + 0.05
    ref = refine_to_task(task, target, q, tol=1e-12)
    assert ref.q.shape == (3,)
    assert bool(ref.converged) and float(ref.residual_norm) <= 1e-12


def test_single_vector_and_dtype_follow_input():
    task, target, gp, samples = planar()
    q = samples.q[3] + 0.05
    out = project(gp, q.float(), max_steps=2)
    assert out.q.shape == (3,) and out.q.dtype == torch.float32 and out.distance.dim() == 0


def test_manifold_projection_gradcheck():
    task, target, gp, samples = planar()
    layer = ManifoldProjection(gp, max_steps=2, method="mean_shift")
    q = near_manifold_starts(samples, 3, 0.1, seed=5).requires_grad_(True)
    assert torch.autograd.gradcheck(layer, (q,), eps=1e-6, atol=1e-5)
    layer_gn = ManifoldProjection(gp, max_steps=1, method="gauss_newton")
    q = near_manifold_starts(samples, 3, 0.15, seed=6)
    q = q[gp.distance(q) > 1e-3].detach().requires_grad_(True)
    assert q.shape[0] > 0
    assert torch.autograd.gradcheck(layer_gn, (q,), eps=1e-6, atol=1e-5)


def test_manifold_projection_module_moves_with_to_and_refines():
    task, target, gp, samples = planar()
    layer = ManifoldProjection(gp, max_steps=2, task=task, target=target, refine=True)
    q = near_manifold_starts(samples, 8, 0.1, seed=7)
    out = layer(q)
    assert float(task.residual(out, target).norm(dim=-1).max()) <= 1e-8
    assert "refine=True" in repr(layer)
    # .to() moves the field with the module; the field-only layer then runs in float32
    layer32 = ManifoldProjection(copy.deepcopy(gp), max_steps=2).to(torch.float32)
    assert layer32.field.alpha.dtype == torch.float32
    out32 = layer32(q.float())
    assert out32.dtype == torch.float32
    torch.testing.assert_close(out32.double(), ManifoldProjection(gp, max_steps=2)(q), atol=1e-4, rtol=0)


def test_errors_name_the_problem():
    task, target, gp, samples = planar()
    with pytest.raises(ValueError, match="dimension 3"):
        project(gp, torch.zeros(4, 7, dtype=torch.float64))
    with pytest.raises(ValueError, match="NaN"):
        project(gp, torch.tensor([[0.0, float("nan"), 0.0]], dtype=torch.float64))
    with pytest.raises(RuntimeError, match="not fitted"):
        project(ManifoldGP(3), torch.zeros(2, 3))
    with pytest.raises(TypeError, match="query"):
        project(object(), torch.zeros(2, 3))
    with pytest.raises(ValueError, match="method"):
        project(gp, torch.zeros(2, 3), method="newton")
    with pytest.raises(ValueError, match="task"):
        project(gp, torch.zeros(2, 3), refine=True)
    with pytest.raises(ValueError, match="together"):
        project(gp, torch.zeros(2, 3), task=task)
    with pytest.raises(ValueError, match="max_steps"):
        project(gp, torch.zeros(2, 3), max_steps=0)
    with pytest.raises(ValueError, match="task_tol"):
        project(gp, torch.zeros(2, 3), task=task, target=target, task_tol=0.0)
    with pytest.raises(ValueError, match="max_step_length"):
        project(gp, torch.zeros(2, 3), max_step_length=-1.0)
    with pytest.raises(ValueError, match="joints"):
        project(gp, torch.zeros(2, 3), task=panda()[0], target=panda()[1])
    with pytest.raises(RuntimeError, match="not fitted"):
        ManifoldProjection(ManifoldGP(3))


@pytest.mark.parametrize("method", ["mean_shift", "gauss_newton", "field"])
def test_far_starts_use_the_field_beyond_its_distance_cap(method):
    task, target, gp, samples = planar()
    g = torch.Generator().manual_seed(8)
    q0 = (torch.rand(300, 3, generator=g, dtype=torch.float64) * 2 - 1) * math.pi
    beyond = gp.distance(q0) >= float(gp.max_distance) * (1 - 1e-9)  # starts where d is capped and flat
    assert int(beyond.sum()) > 50
    out = project(gp, q0, max_steps=6, task=task, target=target, method=method)
    r0 = task.residual(q0, target).norm(dim=-1)
    assert float((out.residual_norm < 1e-2).double().mean()) > 0.9
    assert float((out.residual_norm[beyond] < 1e-2).double().mean()) > 0.9  # the capped starts get there too
    assert not bool((out.converged & (out.residual_norm > 1e-6)).any())
    assert out.residual_norm.median() < 0.05 * r0.median()


@pytest.mark.parametrize("method", ["field", "gauss_newton", "mean_shift"])
def test_one_step_is_exact_on_a_true_distance_field(method):
    field = CircleField()
    q = torch.tensor([[2.0, 0.0], [0.3, -0.4], [-1.5, 2.0]], dtype=torch.float64)
    out = project(field, q, max_steps=1, method=method)
    torch.testing.assert_close(out.q.norm(dim=-1), torch.ones(3, dtype=torch.float64))
    torch.testing.assert_close(out.q, q / q.norm(dim=-1, keepdim=True))  # the closest point
    assert bool(out.converged.all()) and out.status == ["converged"] * 3


def test_rows_the_field_cannot_answer_stay_put_without_nan():
    q = torch.tensor([[6.0, 0.0], [2.0, 0.0]], dtype=torch.float64)
    out = project(HoleyCircleField(), q, max_steps=2, method="gauss_newton")
    torch.testing.assert_close(out.q[0], q[0])
    assert out.distance[0] == float("inf") and not bool(out.converged[0])
    torch.testing.assert_close(out.q[1], torch.tensor([1.0, 0.0], dtype=torch.float64))
    assert out.status == ["far", "converged"]
