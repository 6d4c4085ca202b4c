"""Scalable fit: truncated-kernel PCG reproduces the exact model."""

import pytest
import torch
from _gp_data import F64, surface_samples

from torch_manifold import ManifoldGP
from torch_manifold.gp.sparse import kd_leaves, truncated_kernel


@pytest.fixture(scope="module")
def fits():
    X = surface_samples(22, 0.2)  # 484 samples on a curved 2-D manifold in R^5
    exact = ManifoldGP.fit(X, lengthscale=0.15, noise=1e-4)
    sparse = ManifoldGP.fit(X, lengthscale=0.15, noise=1e-4, method="sparse", leaf_size=64, tol=1e-8)
    return X, exact, sparse


def test_sparse_fit_matches_exact_distance_near_the_manifold(fits):
    X, exact, sparse = fits
    g = torch.Generator().manual_seed(0)
    q = X[torch.randint(0, len(X), (300,), generator=g)] + 0.1 * torch.randn(300, 5, generator=g, dtype=F64)
    a, b = exact.query(q), sparse.query(q)
    near = a.distance < 0.25
    assert int(near.sum()) > 100
    assert float((a.distance - b.distance)[near].abs().max()) < 1e-4
    assert torch.allclose(a.gradient, b.gradient, atol=1e-4)
    assert sparse.method == "sparse" and sparse.L.numel() == 0


def _dense_residual(X, alpha, lengthscale, noise):
    """``||K alpha - 1|| / ||1||`` with ``K`` built densely by plain torch (not the library's kernel code)."""
    K = torch.exp(-torch.cdist(X, X).square() / (2 * lengthscale**2)) + noise * torch.eye(len(X), dtype=F64)
    return float((K @ alpha - 1.0).norm() / len(X) ** 0.5)


def test_sparse_fit_solves_the_dense_system_with_few_cg_iterations(fits):
    X, exact, sparse = fits
    info = sparse.fit_info
    # the truncated kernel drops entries below exp(-cutoff^2 / 2) ~ 3.7e-6 (cutoff 5): that bounds the residual
    assert _dense_residual(X, sparse.alpha, 0.15, 1e-4) < 2e-5
    assert _dense_residual(X, exact.alpha, 0.15, 1e-4) < 1e-10
    wide = ManifoldGP.fit(X, lengthscale=0.15, noise=1e-4, method="sparse", leaf_size=64, tol=1e-8, cutoff=8.0)
    assert _dense_residual(X, wide.alpha, 0.15, 1e-4) < 5e-8  # nothing left to truncate: CG's own accuracy
    # the additive-Schwarz preconditioner: plain CG needs ~40 iterations here, block Jacobi ~21, it ~15
    assert 0 < info["cg_iterations"] <= 18 and 0 < wide.fit_info["cg_iterations"] <= 18
    assert info["relative_residual"] <= 1e-8


def test_sparse_variance_is_a_tight_upper_bound(fits):
    X, exact, sparse = fits
    q = X[::25] + 0.05
    v_exact, v_local = exact.variance(q), sparse.variance(q, neighbours=96)
    assert bool((v_local >= v_exact - 1e-9).all())
    assert float((v_local - v_exact).max()) < 1e-3


def test_kd_leaves_and_truncated_kernel():
    X = surface_samples(12, 0.2)
    perm, ranges = kd_leaves(X, 20)
    assert torch.equal(torch.sort(perm).values, torch.arange(len(X)))
    assert all(0 < b - a <= 20 for a, b in ranges) and ranges[-1][1] == len(X)
    P = X[perm]
    K = truncated_kernel(P, ranges, 0.2, 3.0, 1e-3).to_dense()
    d = torch.cdist(P, P)
    full = torch.exp(-d.square() / (2 * 0.04)) + 1e-3 * torch.eye(len(X), dtype=F64)
    inside = d <= 0.6
    assert torch.allclose(K[inside], full[inside], atol=1e-12)
    assert bool((K[~inside] == 0).all())


def test_sparse_state_dict_round_trip(fits):
    X, _, sparse = fits
    again = ManifoldGP.from_state_dict(sparse.state_dict())
    assert again.method == "sparse"
    assert torch.equal(again(X[:10] + 0.03), sparse(X[:10] + 0.03))


def test_local_queries_match_the_dense_sum():
    X = surface_samples(33, 0.2)  # 1089 samples: batched queries use the k-d leaf index
    gp = ManifoldGP.fit(X, lengthscale=0.15, noise=1e-4, keep_factor=False)
    g = torch.Generator().manual_seed(1)
    q = torch.cat((X[torch.randint(0, len(X), (500,), generator=g)] + 0.1 * torch.randn(500, 5, generator=g, dtype=F64),
                   X[:50] + 1.5, X[:10] + 40.0))
    local = gp.query(q)
    gp.local_queries = False
    gp._cache.clear()
    dense = gp.query(q)
    for a, b in zip(local, dense):
        assert torch.allclose(a, b, atol=1e-10)


def test_local_index_is_bypassed_under_vmap():
    X = surface_samples(33, 0.2)  # N >= 1024: batched queries of 64 or more rows use the k-d leaf index
    gp = ManifoldGP.fit(X, lengthscale=0.15, noise=1e-4, keep_factor=False)
    g = torch.Generator().manual_seed(4)
    q = X[torch.randint(0, len(X), (2, 80), generator=g)] + 0.05 * torch.randn(2, 80, 5, generator=g, dtype=F64)
    out = torch.func.vmap(gp.distance)(q)  # each vmapped call sees an (80, 5) batch
    assert torch.allclose(out, gp.distance(q.reshape(-1, 5)).reshape(2, 80), atol=1e-10)
