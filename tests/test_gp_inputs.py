"""Unusual but valid input: empty batches, low precision, finite extremes, integer q, dtype/device pairs,
fits on tensors that carry an autograd graph."""
import copy

import pytest
import torch
from _gp_data import F64, helix_samples

from torch_manifold import ManifoldGP
from torch_manifold.errors import ManifoldError

METHODS = ("query", "forward", "distance", "gradient", "distance_gradient", "variance", "distance_variance", "far",
           "contains")


@pytest.fixture(scope="module")
def gp():
    return ManifoldGP.fit(helix_samples(), lengthscale=0.25)


def _near(count=12):
    g = torch.Generator().manual_seed(5)
    return helix_samples()[::3][:count] + 0.04 * torch.randn(count, 3, generator=g, dtype=F64)


@pytest.mark.parametrize("dtype", [F64, torch.float32, torch.float16])
@pytest.mark.parametrize("keep_factor", [True, False])
def test_empty_batches_give_empty_results(dtype, keep_factor):
    gp = ManifoldGP.fit(helix_samples(), lengthscale=0.25, keep_factor=keep_factor)
    q = torch.zeros(0, 3, dtype=dtype)
    for name in METHODS:
        out = getattr(gp, name)(q)
        for t in (out if isinstance(out, tuple) else (out,)):
            assert t.shape[0] == 0 and t.shape[1:] in ((), (3,)), name
            assert t.dtype in (dtype, torch.bool), name


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_half_precision_queries_are_computed_in_float32(gp, dtype):
    q = _near()
    ref = gp.query(q)
    out = gp.query(q.to(dtype))
    assert all(t.dtype == dtype for t in out)
    tol = 1e-2 if dtype == torch.float16 else 4e-2  # the input rounding, not the kernel
    q_rounded = q.to(dtype).double()
    ref_r = gp.query(q_rounded)
    assert torch.allclose(out.phi.double(), ref_r.phi, atol=tol)
    assert torch.allclose(out.distance.double(), ref_r.distance, atol=tol * gp.lengthscale)
    assert float(out.phi.double().min()) > 0.5 and float(out.phi.double().max()) < 1.1  # not ~18 as in float16 math
    assert torch.allclose(out.distance.double(), ref.distance, atol=0.05)
    assert torch.equal(gp.far(q.to(dtype)), torch.zeros(len(q), dtype=torch.bool))
    one = gp.query(q[0].to(dtype))
    assert one.phi.dtype == dtype
    assert torch.allclose(one.distance.double(), ref_r.distance[0], atol=tol * gp.lengthscale)
    x = q.to(dtype).requires_grad_()
    gp.distance(x).sum().backward()
    assert x.grad.dtype == dtype and bool(torch.isfinite(x.grad).all())
    assert gp.variance(q.to(dtype)).dtype == dtype


@pytest.mark.parametrize("value", [1e30, 3e38, -3e38])
def test_finite_float32_extremes_are_capped_never_nan(gp, value):
    q = torch.tensor([[value, 0.0, 0.0], [value, value, value], [0.1, -value, 0.2]], dtype=torch.float32)
    for batch in (q, q[1]):  # the batched and the single-query path
        out = gp.query(batch)
        for t in out:
            assert bool(torch.isfinite(t).all())
        assert bool((out.distance == gp.max_distance.float()).all())
        assert float(out.distance_gradient.abs().max()) == 0.0
        assert bool(gp.far(batch).all())
        assert bool(torch.isfinite(gp.variance(batch)).all())
        assert bool(torch.isfinite(gp.distance_variance(batch)).all())
    huge = torch.full((2, 3), 1e300, dtype=F64)
    assert bool((gp.distance(huge) == gp.max_distance).all()) and bool(gp.far(huge).all())


def test_integer_queries_are_converted_to_the_model_dtype(gp):
    qi = torch.tensor([[1, 0, 0], [0, 1, 1]])
    out = gp.query(qi)
    ref = gp.query(qi.to(F64))
    assert out.phi.dtype == F64
    for a, b in zip(out, ref):
        assert torch.equal(a, b)
    torch.testing.assert_close(gp.query(qi[0]).distance, ref.distance[0], rtol=1e-12, atol=1e-14)  # (n,) path
    assert gp.variance(qi).dtype == F64 and torch.equal(gp.far(qi), gp.far(qi.double()))
    g32 = copy.deepcopy(gp).to(torch.float32)
    assert g32.query(qi).phi.dtype == torch.float32


def test_float32_model_with_float64_queries(gp):
    g32 = copy.deepcopy(gp).to(torch.float32)
    q = _near()
    assert torch.allclose(g32.variance(q), gp.variance(q), atol=1e-5)
    assert torch.allclose(g32.distance_variance(q), gp.distance_variance(q), rtol=1e-3, atol=1e-6)
    assert torch.allclose(g32.query(q).distance, gp.query(q).distance, atol=1e-3)  # float32-rounded alpha
    assert g32.variance(q).dtype == F64


def test_query_on_another_device_names_both_devices(gp):
    q = torch.zeros(2, 3, dtype=F64, device="meta")
    for name in METHODS:
        with pytest.raises(ManifoldError, match="meta.*cpu"):
            getattr(gp, name)(q)
    with pytest.raises(ManifoldError, match="meta.*cpu"):
        gp.query(q[0])  # the single-query path


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_model_and_mismatched_queries(gp):
    g = copy.deepcopy(gp).cuda()
    q = _near()
    assert torch.allclose(g.query(q.cuda()).distance.cpu(), gp.query(q).distance, atol=1e-10)
    with pytest.raises(ManifoldError, match="cpu.*cuda"):
        g.query(q)
    with pytest.raises(ManifoldError, match="cuda.*cpu"):
        gp.query(q.cuda())


def test_fit_detaches_samples_that_carry_a_graph():
    base = helix_samples().requires_grad_()
    X = base * 1.0  # a non-leaf with a graph
    gp = ManifoldGP.fit(X, lengthscale=0.25)
    assert not any(t.requires_grad for t in gp.buffers())
    twin = copy.deepcopy(gp)
    (X.square().sum()).backward()  # the caller's graph is intact and still usable
    assert torch.allclose(base.grad, 2 * base.detach())
    assert torch.equal(twin.distance(_near()), gp.distance(_near()))

    class Samples:
        q = helix_samples().requires_grad_()
        settings = {"step": 0.3}

    assert not ManifoldGP.fit(Samples()).alpha.requires_grad
