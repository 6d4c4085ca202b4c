"""First and second derivatives of the GP field agree with finite differences (float64)."""
import pytest
import torch
from torch.autograd import gradcheck, gradgradcheck

from torch_manifold import ManifoldGP

from _gp_data import F64, helix_samples


@pytest.fixture(params=[None, True], ids=["euclidean", "periodic"])
def gp(request):
    return ManifoldGP.fit(helix_samples(20), lengthscale=0.35, noise=1e-4, periodic=request.param)


def _queries():
    q = helix_samples(20)[::4] + 0.08 * torch.randn(5, 3, dtype=F64)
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


def test_analytic_gradient_equals_autograd(gp):
    q = _queries()
    auto = torch.autograd.grad(gp(q).sum(), q)[0]
    assert torch.allclose(gp.gradient(q.detach()), auto, atol=1e-12)
    out = gp.query(q.detach())
    d_auto = torch.autograd.grad(gp.distance(q).sum(), q)[0]
    assert torch.allclose(out.distance_gradient, d_auto, atol=1e-10)


def test_hessian_vector_without_graph_matches_double_backward(gp):
    q = _queries()
    v = torch.randn(5, 3, dtype=F64)
    g = gp.query(q).gradient
    (hv_fast,) = torch.autograd.grad((g * v).sum(), q)  # fast path: closed-form H v
    q2 = q.detach().requires_grad_()
    (g2,) = torch.autograd.grad(gp(q2).sum(), q2, create_graph=True)
    (hv_ref,) = torch.autograd.grad((g2 * v).sum(), q2)
    assert torch.allclose(hv_fast, hv_ref, atol=1e-10)


def test_float32_backward_and_no_nan_on_the_manifold(gp):
    X = helix_samples(20)
    q = X.clone().float().requires_grad_()
    d = gp.query(q).distance
    d.sum().backward()
    assert q.grad.dtype == torch.float32 and bool(torch.isfinite(q.grad).all())
