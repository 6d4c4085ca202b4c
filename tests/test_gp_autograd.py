"""Derivatives of the GP field: analytic values against central finite differences, autograd to second order
(gradcheck / gradgradcheck) and the torch.func transforms (grad, jacrev, vmap)."""
import pytest
import torch
from _gp_data import F64, central_difference, helix_samples
from torch.autograd import gradcheck, gradgradcheck

from torch_manifold import ManifoldGP


@pytest.fixture(params=[(None, "paper"), (True, "paper"), (None, "two_scale")],
                ids=["euclidean", "periodic", "two_scale"])
def gp(request):
    periodic, distance = request.param
    return ManifoldGP.fit(helix_samples(20), lengthscale=0.35, noise=1e-4, periodic=periodic, distance=distance)


def _queries():
    g = torch.Generator().manual_seed(3)
    q = helix_samples(20)[::4] + 0.08 * torch.randn(5, 3, generator=g, dtype=F64)
    return q.requires_grad_()


def test_phi_first_and_second_derivatives(gp):
    q = _queries()
    assert gradcheck(lambda x: gp(x), (q,))
    assert gradgradcheck(lambda x: gp(x), (q,))


def test_distance_first_and_second_derivatives(gp):
    q = _queries()
    assert gradcheck(lambda x: gp.query(x).distance, (q,))
    assert gradgradcheck(lambda x: gp.query(x).distance, (q,))


def test_gradient_outputs_are_differentiable(gp):
    q = _queries()
    assert gradcheck(lambda x: gp.query(x).gradient, (q,))
    assert gradcheck(lambda x: gp.query(x).distance_gradient, (q,))
    # a projection-like composite: q - d * grad d
    assert gradcheck(lambda x: x - gp.query(x).distance.unsqueeze(-1) * gp.query(x).distance_gradient, (q,))


def test_analytic_gradients_match_central_differences(gp):
    """The analytic grad phi and grad d (no autograd involved) against finite differences of phi and d."""
    q = _queries().detach()
    out = gp.query(q)
    assert torch.allclose(out.gradient, central_difference(gp, q), atol=1e-8)
    assert torch.allclose(out.distance_gradient, central_difference(gp.distance, q), atol=1e-7)
    assert float(out.distance_gradient.abs().max()) > 0.1  # the rows are off the manifold: a real check
    for row in range(q.shape[0]):  # the single-query latency path too
        one = gp.query(q[row])
        assert torch.allclose(one.gradient, out.gradient[row], atol=1e-12)
        assert torch.allclose(one.distance_gradient, out.distance_gradient[row], atol=1e-12)


def test_autograd_gradients_match_central_differences(gp):
    q = _queries()
    (g_phi,) = torch.autograd.grad(gp(q).sum(), q)
    (g_d,) = torch.autograd.grad(gp.distance(q).sum(), q)
    assert torch.allclose(g_phi, central_difference(gp, q.detach()), atol=1e-8)
    assert torch.allclose(g_d, central_difference(gp.distance, q.detach()), atol=1e-7)


def test_hessian_vector_products_match_finite_differences_of_the_gradient(gp):
    q = _queries()
    v = torch.randn(5, 3, dtype=F64)
    g = gp.query(q).gradient
    (hv_fast,) = torch.autograd.grad((g * v).sum(), q)  # closed-form H v, no graph
    q2 = q.detach().requires_grad_()
    (g2,) = torch.autograd.grad(gp(q2).sum(), q2, create_graph=True)
    (hv_graph,) = torch.autograd.grad((g2 * v).sum(), q2)  # double backward through the plain twin
    h = 1e-6
    hv_fd = (gp.gradient(q.detach() + h * v) - gp.gradient(q.detach() - h * v)) / (2 * h)
    assert torch.allclose(hv_fast, hv_fd, atol=1e-6)
    assert torch.allclose(hv_graph, hv_fd, atol=1e-6)


def test_torch_func_grad_jacrev_vmap(gp):
    q = _queries().detach()
    fd_phi, fd_d = central_difference(gp, q), central_difference(gp.distance, q)
    g_phi = torch.stack([torch.func.grad(gp)(row) for row in q])
    g_d = torch.stack([torch.func.grad(gp.distance)(row) for row in q])
    assert torch.allclose(g_phi, fd_phi, atol=1e-8) and torch.allclose(g_d, fd_d, atol=1e-7)
    jac = torch.func.jacrev(gp.distance)(q)  # (B, B, n): rows are independent
    assert torch.allclose(torch.einsum("bbj->bj", jac), fd_d, atol=1e-7)
    assert float((jac.sum(1) - torch.einsum("bbj->bj", jac)).abs().max()) == 0.0
    assert torch.allclose(torch.func.vmap(gp.distance)(q), gp.distance(q), atol=1e-12)
    assert torch.allclose(torch.func.vmap(torch.func.grad(gp.distance))(q), fd_d, atol=1e-7)
    dg = torch.func.vmap(lambda x: gp.query(x).distance_gradient)(q)
    assert torch.allclose(dg, gp.query(q).distance_gradient, atol=1e-12)
    hess = torch.func.jacrev(torch.func.jacrev(gp))(q[0])  # second order through the transforms
    h = 1e-6
    eye = torch.eye(3, dtype=F64)
    fd_hess = torch.stack([(gp.gradient(q[0] + h * eye[j]) - gp.gradient(q[0] - h * eye[j])) / (2 * h)
                           for j in range(3)])
    assert torch.allclose(hess, fd_hess, atol=1e-6)


def test_float32_backward_and_no_nan_on_the_manifold(gp):
    X = helix_samples(20)
    q = X.clone().float().requires_grad_()
    d = gp.query(q).distance
    d.sum().backward()
    assert q.grad.dtype == torch.float32 and bool(torch.isfinite(q.grad).all())
