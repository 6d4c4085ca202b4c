"""Fast kernels against their plain twins, the kernel inversion against plain math, and the renamed module."""
import math
import warnings

import pytest
import torch
from _gp_data import F64, surface_samples

from torch_manifold import ManifoldGP
from torch_manifold.gp import DistanceRule, invert, phi_floor
from torch_manifold.gp import evaluation as ev


@pytest.fixture(scope="module")
def constants():
    gp = ManifoldGP.fit(surface_samples(8), lengthscale=0.25)
    c = ev.make_constants(gp.X, gp.x_sq, gp.alpha, 1 / 0.25**2, chunk=7, dtype=F64)
    g = torch.Generator().manual_seed(2)
    e = gp.X[::3] + 0.1 * torch.randn(gp.X[::3].shape, generator=g, dtype=F64)
    return c, e


def test_fast_kernels_equal_their_plain_twins(constants):
    c, e = constants  # chunk = 7 rows: the chunked loop runs
    phi, grad = ev.phi_and_grad(e, c)
    phi_ref, grad_ref = ev.reference_phi_and_grad(e, c)
    assert torch.allclose(phi, phi_ref, atol=1e-13) and torch.allclose(grad, grad_ref, atol=1e-12)
    v = torch.randn(e.shape, dtype=F64)
    assert torch.allclose(ev.hessian_vector(e, v, c), ev.reference_hessian_vector(e, v, c), atol=1e-11)
    for row in range(4):
        p1, g1 = ev.phi_and_grad_single(e[row], c)
        assert torch.allclose(p1, phi[row], atol=1e-14) and torch.allclose(g1, grad[row], atol=1e-13)


def _plain_single(phi, l, cap):
    """The paper's inversion in Python floats, guards as documented."""
    floor = math.exp(-cap**2 / (2 * l * l))
    if phi <= floor:
        return cap, 0.0
    if phi >= 1.0:
        return 0.0, 0.0
    d = math.sqrt(-2 * l * l * math.log(phi))
    return d, -l * l / (phi * d)


def test_single_scale_inversion_matches_plain_math_with_its_guards():
    l, cap = 0.3, 2.4
    rule = DistanceRule.single(l, cap)
    floor = phi_floor(l, cap)
    phi = torch.tensor([1.2, 1.0, 0.999, 0.5, 1e-3, floor * 1.01, floor * (1 - 1e-9), floor * 0.7, 0.0, -0.3],
                       dtype=F64)
    out = invert(rule, phi)
    for i, p in enumerate(phi.tolist()):
        d, s = _plain_single(p, l, cap)
        assert float(out.distance[i]) == pytest.approx(d, rel=1e-12, abs=1e-15)
        assert float(out.slope[i]) == pytest.approx(s, rel=1e-10, abs=1e-15)
    assert out.slope2 is None


def test_two_scale_inversion_matches_plain_math_and_caps():
    l, l2, cap = 0.3, 0.45, 2.4
    rule = DistanceRule.two_scale(l, l2, cap)
    C = 1 / (1 / l**2 - 1 / l2**2)
    phi = torch.tensor([0.5, 0.2, 0.9, 0.95, 1e-20, 0.5], dtype=F64)
    phi2 = torch.tensor([0.7, 0.5, 0.9, 0.9, 0.5, 1e-30], dtype=F64)
    out = invert(rule, phi, phi2)
    for i in range(4):  # live rows and d^2 <= 0
        s = 2 * C * (math.log(phi2[i]) - math.log(phi[i]))
        d = math.sqrt(s) if s > 0 else 0.0
        assert float(out.distance[i]) == pytest.approx(d, rel=1e-12)
        if s > 0:
            assert float(out.slope[i]) == pytest.approx(-C / (float(phi[i]) * d), rel=1e-10)
            assert float(out.slope2[i]) == pytest.approx(C / (float(phi2[i]) * d), rel=1e-10)
    assert out.distance[4:].tolist() == [cap, cap]  # either field at its floor: capped, zero slopes
    assert out.slope[2:].abs().max() == 0 and out.slope2[2:].abs().max() == 0


def test_inversion_derivatives_are_finite_at_every_guard():
    rule = DistanceRule.two_scale(0.3, 0.45, 2.4)
    phi = torch.tensor([1.5, 1.0, 0.5, 1e-30, 0.0, 0.5], dtype=F64, requires_grad=True)
    phi2 = torch.tensor([0.9, 1.0, 0.7, 0.5, 0.5, 0.0], dtype=F64, requires_grad=True)
    d = invert(rule, phi, phi2).distance
    g, g2 = torch.autograd.grad(d.sum(), (phi, phi2), create_graph=True)
    (h,) = torch.autograd.grad(g.sum() + g2.sum(), phi)
    for t in (g, g2, h):
        assert bool(torch.isfinite(t).all())
    assert g[[0, 1, 3, 4, 5]].abs().max() == 0 and g[2] != 0


def test_renamed_module_keeps_a_deprecated_alias():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        from torch_manifold.gp import field as old

        assert old.FieldFunction is ev.PhiAndGradient and old.FieldConstants is ev.SampleConstants
        assert old.phi_and_grad is ev.phi_and_grad
    assert any(issubclass(w.category, DeprecationWarning) for w in caught)
    with pytest.raises(AttributeError):
        old.nothing_here  # noqa: B018
