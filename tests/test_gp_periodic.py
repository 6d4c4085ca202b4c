"""Periodic-aware (chordal) kernel on a manifold that crosses the +-pi seam."""
import math

import pytest
import torch
from _gp_data import F64, seam_samples

from torch_manifold import ManifoldGP
from torch_manifold.gp import SEKernel


def test_chordal_kernel_is_the_wrapped_sine_form():
    k = SEKernel(2, 0.5, periodic=torch.tensor([True, False]))
    a = torch.tensor([[3.0, 0.2]], dtype=F64)
    b = torch.tensor([[-3.0, -0.1]], dtype=F64)
    r2 = 4 * math.sin(0.5 * (6.0)) ** 2 + 0.3**2
    assert torch.allclose(k(a, b), torch.tensor([[math.exp(-r2 / (2 * 0.25))]], dtype=F64))


def test_loop_across_the_seam_is_closed_only_with_the_periodic_kernel():
    X = seam_samples()
    near_seam = torch.tensor([[math.pi - 1e-3, 0.3], [-math.pi + 1e-3, 0.3]], dtype=F64)
    periodic = ManifoldGP.fit(X, lengthscale=0.25, noise=1e-6, periodic=True)
    plain = ManifoldGP.fit(X, lengthscale=0.25, noise=1e-6)
    # on the loop at the seam: the periodic field sees samples on both sides
    assert torch.allclose(periodic(near_seam), torch.ones(2, dtype=F64), atol=1e-4)
    assert float(plain(near_seam).min()) < 0.99
    # the field is 2 pi periodic in joint 0, values and gradients
    q = torch.tensor([[math.pi - 0.05, 0.45], [0.4, 0.1]], dtype=F64)
    shifted = q + torch.tensor([2 * math.pi, 0.0], dtype=F64)
    a, b = periodic.query(q), periodic.query(shifted)
    assert torch.allclose(a.distance, b.distance, atol=1e-12)
    assert torch.allclose(a.gradient, b.gradient, atol=1e-12)
    # distance off the loop at the seam: the chordal offset 2 sin(0.2 / 2) in joint 1 (a flat direction)
    off = torch.tensor([[math.pi - 1e-3, 0.3 + 0.2], [-math.pi + 1e-3, 0.3 - 0.2]], dtype=F64)
    assert torch.allclose(periodic.distance(off), torch.full((2,), 2 * math.sin(0.1), dtype=F64), atol=1e-5)
    normal = torch.tensor([1.0, -1.0], dtype=F64) * math.cos(0.1)
    assert torch.allclose(periodic.query(off).distance_gradient[:, 1], normal, atol=1e-4)


def test_wrap_mode_gives_the_geodesic_offset_across_the_seam():
    X = seam_samples()
    gp = ManifoldGP.fit(X, lengthscale=0.25, noise=1e-6, periodic=True, periodic_mode="wrap")
    assert gp.num_samples == len(X) and gp.X.shape[0] > len(X)  # ghost images near the +-pi faces
    near_seam = torch.tensor([[math.pi - 1e-3, 0.3], [-math.pi + 1e-3, 0.3]], dtype=F64)
    assert torch.allclose(gp(near_seam), torch.ones(2, dtype=F64), atol=1e-4)
    off = torch.tensor([[math.pi - 1e-3, 0.5], [-math.pi + 1e-3, 0.1], [math.pi + 0.02, 0.6]], dtype=F64)
    out = gp.query(off)
    assert torch.allclose(out.distance, torch.tensor([0.2, 0.2, 0.3], dtype=F64), atol=1e-5)
    assert torch.allclose(out.distance_gradient[:, 1], torch.tensor([1.0, -1.0, 1.0], dtype=F64), atol=1e-4)
    # variance folds the images onto their samples: the uniform loop is shift-invariant by one spacing,
    # so the seam looks like anywhere else
    shifted = near_seam - torch.tensor([12 * 2 * math.pi / len(X), 0.0], dtype=F64)
    assert torch.allclose(gp.variance(near_seam), gp.variance(shifted), atol=1e-9)
    assert torch.allclose(gp.distance(near_seam), gp.distance(shifted), atol=1e-6)
    again = ManifoldGP.from_state_dict(gp.state_dict())
    assert torch.allclose(again.distance(off), out.distance, atol=1e-12) and again.kernel.wraps


def test_wrap_mode_derivatives_and_limits():
    from torch.autograd import gradcheck

    X = seam_samples(spacing=0.3)
    gp = ManifoldGP.fit(X, lengthscale=0.3, periodic=True, periodic_mode="wrap")
    q = torch.tensor([[3.0, 0.45], [-3.1, 0.2], [0.5, 0.1]], dtype=F64, requires_grad=True)
    assert gradcheck(lambda x: gp.query(x).distance, (q,))
    with pytest.raises(ValueError, match="exact' only"):
        ManifoldGP.fit(X, periodic=True, periodic_mode="wrap", method="sparse")
    with pytest.raises(ValueError, match="periodic mode"):
        ManifoldGP.fit(X, periodic=True, periodic_mode="mirror")


def _planar_samples():
    from torch_manifold import PlanarArm
    from torch_manifold.sampling import sample_manifold

    return sample_manifold(PlanarArm((0.3, 0.25, 0.2)), torch.tensor([0.1, -0.4], dtype=F64), method="newton", step=0.5,
                           seed=0)


def test_samples_traced_with_wrapped_joints_give_a_2pi_invariant_field_by_default():
    from _gp_data import planar_ik

    samples = _planar_samples()
    assert bool(samples.settings["periodic"].all())  # the sampler wrapped every joint
    gp = ManifoldGP.fit(samples)
    assert torch.equal(gp.kernel.periodic, samples.settings["periodic"])
    exact = planar_ik(psi=torch.linspace(-3.0, 3.0, 7, dtype=F64))  # closed-form IK, not the samples
    for j in range(3):
        shift = torch.zeros(3, dtype=F64)
        shift[j] = 2 * math.pi
        for sign in (1.0, -1.0):
            d0, d1 = gp.distance(exact), gp.distance(exact + sign * shift)
            assert torch.allclose(d1, d0, atol=1e-9)
            assert float(d1.max()) < 0.05 * float(gp.max_distance)  # near the manifold, not at the cap
            assert not bool(gp.far(exact + sign * shift).any())
    one = gp.query(exact[0] + 2 * math.pi)  # every joint shifted, single-query path
    assert float(one.distance) == pytest.approx(float(gp.distance(exact[0])), abs=1e-9)


def test_a_raw_tensor_or_periodic_false_keeps_the_euclidean_kernel():
    from _gp_data import planar_ik

    samples = _planar_samples()
    exact = planar_ik(psi=torch.linspace(-3.0, 3.0, 7, dtype=F64))
    shifted = exact + torch.tensor([2 * math.pi, 0.0, 0.0], dtype=F64)
    for gp in (ManifoldGP.fit(samples.q), ManifoldGP.fit(samples, periodic=False)):
        assert not gp.kernel.is_periodic
        assert bool(gp.far(shifted).all())  # q + 2 pi is another point for the paper's kernel
    partial = ManifoldGP.fit(samples, periodic=torch.tensor([True, False, False]))
    assert partial.kernel.periodic.tolist() == [True, False, False]
    assert torch.allclose(partial.distance(shifted), partial.distance(exact), atol=1e-9)


def test_a_partial_or_malformed_periodic_setting():
    class Samples:
        def __init__(self, q, periodic):
            self.q, self.settings = q, {"step": 0.25, "periodic": periodic}

    X = seam_samples()
    gp = ManifoldGP.fit(Samples(X, torch.tensor([True, False])))
    assert gp.kernel.periodic.tolist() == [True, False]
    assert ManifoldGP.fit(Samples(X, torch.tensor([False, False]))).kernel.is_periodic is False
    with pytest.raises(ValueError, match="settings\\['periodic'\\]"):
        ManifoldGP.fit(Samples(X, torch.tensor([True, False, True])))
