"""Bad input gives a clear error naming the problem."""
import pytest
import torch
from _gp_data import F64, helix_samples

from torch_manifold import ManifoldGP


def test_empty_and_nan_samples():
    with pytest.raises(ValueError, match="empty"):
        ManifoldGP.fit(torch.zeros(0, 3, dtype=F64))
    X = helix_samples(5)
    X[2, 1] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        ManifoldGP.fit(X)
    with pytest.raises(ValueError, match=r"\(N, n\)"):
        ManifoldGP.fit(torch.zeros(4, dtype=F64))
    with pytest.raises(TypeError, match=".q"):
        ManifoldGP.fit([[0.0, 1.0]])


def test_non_positive_hyper_parameters():
    X = helix_samples(5)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="lengthscale"):
            ManifoldGP.fit(X, lengthscale=bad)
        with pytest.raises(ValueError, match="noise"):
            ManifoldGP.fit(X, noise=bad)
    with pytest.raises(ValueError, match="method"):
        ManifoldGP.fit(X, method="magic")
    with pytest.raises(ValueError, match="periodic mask"):
        ManifoldGP.fit(X, periodic=torch.tensor([True, False]))


def test_bad_queries():
    gp = ManifoldGP.fit(helix_samples(5), lengthscale=0.3)
    with pytest.raises(ValueError, match="3 columns"):
        gp.query(torch.zeros(4, 2, dtype=F64))
    with pytest.raises(ValueError, match="shape"):
        gp(torch.zeros(2, 2, 3, dtype=F64))
    with pytest.raises(ValueError, match="NaN"):
        gp.distance(torch.tensor([0.0, float("nan"), 0.0], dtype=F64))
    with pytest.raises(RuntimeError, match="not fitted"):
        ManifoldGP(3)(torch.zeros(1, 3, dtype=F64))


def test_bad_options_and_unfitted_diagnostics():
    X = helix_samples(8)
    gp = ManifoldGP.fit(X, lengthscale=0.3)
    with pytest.raises(ValueError, match="neighbours"):
        gp.variance(X[:2], neighbours=0)
    with pytest.raises(TypeError, match="unexpected options"):
        ManifoldGP.fit(X, tol=1e-6)  # a sparse-solver option given to the exact fit
    with pytest.raises(ValueError, match="distance must be"):
        ManifoldGP.fit(X, distance="geodesic")
    with pytest.raises(ValueError, match="scale_ratio"):
        ManifoldGP.fit(X, distance="two_scale", scale_ratio=0.8)
    unfitted = ManifoldGP(3)
    for call in (lambda: unfitted.variance(X[:2]), lambda: unfitted.conditioning(), lambda: unfitted.query(X[0])):
        with pytest.raises(RuntimeError, match="not fitted"):
            call()
