"""ManifoldGP.samples: the configurations a fit was given, recovered from the stored features (the input data is
the reference); SEKernel.configurations inverts the feature map; field_samples validates the optional member."""
import math

import pytest
import torch

from torch_manifold import ManifoldGP
from torch_manifold.errors import ManifoldError, ManifoldTypeError
from torch_manifold.field import field_samples
from torch_manifold.gp import SEKernel

F64 = torch.float64


def _data(n=3, count=40, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (2 * torch.rand(count, n, generator=g, dtype=F64) - 1) * 3.0  # inside (-pi, pi)


@pytest.mark.parametrize("options", [
    {}, {"method": "sparse"}, {"scale_ratio": 2.0, "distance": "two_scale"},
    {"periodic": torch.tensor([True, False, True])}, {"periodic": True},
    {"periodic": torch.tensor([False, True, False]), "periodic_mode": "wrap"},
], ids=["euclidean", "sparse", "two_scale", "chordal_mask", "chordal_all", "wrap"])
def test_samples_are_the_fitted_configurations(options):
    X = _data()
    gp = ManifoldGP.fit(X, lengthscale=0.4, **options)
    torch.testing.assert_close(gp.samples, X, rtol=0, atol=1e-13)
    assert gp.samples.shape == (gp.num_samples, 3)
    again = ManifoldGP.from_state_dict(gp.state_dict())
    torch.testing.assert_close(again.samples, X, rtol=0, atol=1e-13)


def test_wrap_mode_leaves_the_periodic_images_out():
    X = _data()
    X[:5, 1] = math.pi - 0.01  # near the seam: these get images
    gp = ManifoldGP.fit(X, lengthscale=0.4, periodic=torch.tensor([False, True, False]), periodic_mode="wrap")
    assert gp.X.shape[0] > X.shape[0]
    torch.testing.assert_close(gp.samples, X, rtol=0, atol=1e-13)


def test_periodic_joints_come_back_as_the_same_angle_in_minus_pi_pi():
    X = _data()
    X[0, 0], X[1, 0] = 3.5, -4.0  # outside (-pi, pi]: the same angles modulo 2 pi
    gp = ManifoldGP.fit(X, lengthscale=0.4, periodic=torch.tensor([True, False, False]))
    expected = X.clone()
    expected[:, 0] = torch.remainder(X[:, 0] + math.pi, 2 * math.pi) - math.pi
    torch.testing.assert_close(gp.samples, expected, rtol=0, atol=1e-13)


def test_an_unfitted_model_has_no_samples():
    assert ManifoldGP(4).samples.shape == (0, 4)


@pytest.mark.parametrize("periodic", [None, [True, False, True], True])
def test_configurations_invert_the_feature_map(periodic):
    k = SEKernel(3, 0.5, periodic=periodic if not isinstance(periodic, list) else torch.tensor(periodic))
    q = _data(count=25, seed=3)
    torch.testing.assert_close(k.configurations(k.features(q)), q, rtol=0, atol=1e-14)
    e = k.features(q)
    torch.testing.assert_close(k.features(k.configurations(e)), e, rtol=0, atol=1e-14)


class _Field:
    n = 2

    def __init__(self, samples):
        self.samples = samples

    def query(self, q):  # never called here
        raise AssertionError


def test_field_samples_reads_and_validates_the_optional_member():
    pts = torch.zeros(3, 2, dtype=F64)
    assert field_samples(object(), 2) is None
    assert field_samples(_Field(None), 2) is None
    assert torch.equal(field_samples(_Field(pts), 2), pts)
    assert torch.equal(field_samples(_Field(lambda: pts), 2), pts)  # a method works too
    with pytest.raises(ManifoldTypeError, match=r"samples must be a floating \(N, 2\)"):
        field_samples(_Field(torch.zeros(3, 5)), 2)
    with pytest.raises(ManifoldTypeError, match="samples"):
        field_samples(_Field([[0.0, 0.0]]), 2)
    with pytest.raises(ManifoldError, match="NaN or inf"):
        field_samples(_Field(torch.tensor([[0.0, math.nan]])), 2)
