"""Two-scale (curvature-corrected) distance: exact on flat manifolds, unbiased on a circle."""
import math

import torch
from _gp_data import F64, central_difference, line_samples
from torch.autograd import gradcheck, gradgradcheck

from torch_manifold import ManifoldGP


def _circle(radius=1.0, count=64):
    t = torch.arange(count, dtype=F64) * (2 * math.pi / count)
    return torch.stack((radius * torch.cos(t), radius * torch.sin(t), torch.zeros_like(t)), -1)


def test_two_scale_is_exact_on_a_line_and_keeps_the_paper_phi():
    l = 0.3
    X = line_samples(l, half_length=40.0)
    gp = ManifoldGP.fit(X, lengthscale=l, noise=1e-8, distance="two_scale", scale_ratio=1.5)
    paper = ManifoldGP.fit(X, lengthscale=l, noise=1e-8)
    q = torch.tensor([[0.1, 0.3, 0.0], [0.0, 0.0, 0.6], [0.5, -0.4, 0.3]], dtype=F64)
    truth = q[:, 1:].norm(dim=1)
    assert torch.allclose(gp.distance(q), truth, atol=1e-5)
    assert torch.equal(gp(q), paper(q)) and torch.equal(gp.gradient(q), paper.gradient(q))


def test_two_scale_removes_the_curvature_bias_on_a_circle():
    X = _circle()  # spacing ~0.098
    r = torch.tensor([0.85, 0.9, 1.1, 1.15], dtype=F64)
    q = torch.stack((r * math.cos(0.3), r * math.sin(0.3), torch.zeros_like(r)), -1)
    truth = (r - 1).abs()
    paper = ManifoldGP.fit(X, lengthscale=0.25, noise=1e-6).distance(q)
    two = ManifoldGP.fit(X, lengthscale=0.25, noise=1e-6, distance="two_scale").distance(q)
    err_paper, err_two = (paper - truth).abs().max(), (two - truth).abs().max()
    assert err_paper > 5e-3  # ~ l^2 / (2 R) bias of the single-scale inversion
    assert err_two < 0.2 * err_paper


def test_two_scale_derivatives_and_round_trip():
    X = _circle(count=24)
    gp = ManifoldGP.fit(X, lengthscale=0.4, noise=1e-4, distance="two_scale")
    q = (X[::6] * 1.1 + 0.02).requires_grad_()
    assert gradcheck(lambda x: gp.query(x).distance, (q,))
    assert gradgradcheck(lambda x: gp.distance(x), (q,))
    fd = central_difference(gp.distance, q.detach())  # independent of the analytic and autograd paths
    assert torch.allclose(gp.query(q.detach()).distance_gradient, fd, atol=1e-7)
    assert torch.allclose(torch.autograd.grad(gp.distance(q).sum(), q)[0], fd, atol=1e-7)
    again = ManifoldGP.from_state_dict(gp.state_dict())
    assert again.two_scale and torch.equal(again.distance(q.detach()), gp.distance(q.detach()))
    far = gp.query(X[:1] * 100)
    assert bool(torch.isfinite(far.distance).all()) and float(far.distance) == float(gp.max_distance)
