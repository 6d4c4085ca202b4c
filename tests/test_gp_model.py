"""ManifoldGP: the paper's field, distance guards, hyper-parameter rule and module plumbing."""
import io
import math

import pytest
import torch
from _gp_data import F64, helix_samples, line_samples, surface_samples

from torch_manifold import ManifoldGP
from torch_manifold.gp import DEFAULT_NOISE, LENGTHSCALE_PER_STEP, FieldQuery


def test_phi_is_one_on_samples_and_vanishes_far_away():
    X = helix_samples()
    gp = ManifoldGP.fit(X, lengthscale=0.2, noise=1e-6)
    assert torch.allclose(gp(X), torch.ones(len(X), dtype=F64), atol=1e-4)
    far = X + torch.tensor([0.0, 0.0, 5.0], dtype=F64)
    assert gp(far).abs().max() < 1e-12
    assert bool(gp.far(far + 10.0).all())
    assert not bool(gp.far(X).any())


@pytest.mark.parametrize("d_over_l", [0.5, 1.0, 2.0, 3.0, 5.0])
def test_flat_manifold_distance_is_exact(d_over_l):
    l = 0.3
    gp = ManifoldGP.fit(line_samples(l, half_length=40.0), lengthscale=l, noise=1e-8)
    direction = torch.tensor([0.0, 0.6, 0.8], dtype=F64)
    x = torch.tensor([0.0, 0.37 * l, -1.2 * l, 2.5 * l], dtype=F64)  # on samples and between them
    q = torch.zeros(4, 3, dtype=F64)
    q[:, 0] = x
    q = q + d_over_l * l * direction
    out = gp.query(q)
    assert torch.allclose(out.distance, torch.full((4,), d_over_l * l, dtype=F64), atol=1e-5)
    # the distance gradient is the unit normal pointing away from the line
    assert torch.allclose(out.distance_gradient, direction.expand(4, 3), atol=1e-4)


def test_no_nan_from_manifold_to_far_field():
    X = helix_samples()
    gp = ManifoldGP.fit(X, lengthscale=0.25)
    ray = torch.logspace(-8, 2, 400, dtype=F64).unsqueeze(-1) * torch.tensor([0.0, 0.0, 1.0], dtype=F64)
    q = torch.cat((X, X[5] + ray, X[5] - ray, X[:1] * 1e3))
    for dtype in (F64, torch.float32):
        out = gp.query(q.to(dtype))
        for t in out:
            assert bool(torch.isfinite(t).all())
        assert bool((out.distance >= 0).all()) and bool((out.distance <= gp.max_distance.to(dtype) + 1e-6).all())
        assert bool(torch.isfinite(gp.variance(q.to(dtype))).all())
        assert bool(torch.isfinite(gp.distance_variance(q.to(dtype))).all())
    capped = gp.query(X[:1] * 1e3)
    assert float(capped.distance) == pytest.approx(8.0 * gp.lengthscale)
    assert float(capped.distance_gradient.abs().max()) == 0.0


def test_phi_above_one_gives_zero_distance_and_zero_gradient():
    X = line_samples(0.2)
    gp = ManifoldGP.fit(X, lengthscale=0.3, noise=1e-6)
    q = torch.cat((X[8:12], X[8:12] + torch.tensor([0.0, 0.05, 0.0], dtype=F64))).requires_grad_()
    before = gp(q.detach())
    gp.alpha.mul_(1.01)  # lift phi above 1 around the samples (the cached query constants follow in-place edits)
    out = gp.query(q)
    assert torch.allclose(out.phi, 1.01 * before, rtol=1e-12)
    above = out.phi >= 1.0
    assert 0 < int(above.sum()) < len(q)  # both kinds of rows are present
    assert torch.equal(out.distance[above], torch.zeros_like(out.distance[above]))
    assert torch.equal(out.distance_gradient[above], torch.zeros_like(out.distance_gradient[above]))
    out.distance.sum().backward()
    assert bool(torch.isfinite(q.grad).all())
    assert torch.equal(q.grad[above], torch.zeros_like(q.grad[above]))  # the sub-gradient at the manifold
    assert float(q.grad[~above].abs().max()) > 0.5  # and a real gradient off it


def test_duplicate_samples_and_single_sample():
    X = helix_samples(10)
    dup = torch.cat((X, X, X[:3]))
    with pytest.warns(RuntimeWarning, match="jitter"):
        gp = ManifoldGP.fit(dup, lengthscale=0.3, noise=1e-14)
    assert float(gp.jitter) > 0
    assert torch.allclose(gp(X), torch.ones(10, dtype=F64), atol=1e-3)
    one = ManifoldGP.fit(X[:1], lengthscale=0.5, noise=1e-4)
    q = X[:1] + torch.tensor([[0.3, 0.0, 0.4]], dtype=F64)
    # one sample: phi = k / (1 + noise), so d is the Euclidean distance up to the noise term
    expected = math.sqrt(0.25 - 2 * 0.25 * math.log(1 / (1 + 1e-4)))
    assert float(one.distance(q)) == pytest.approx(expected, rel=1e-9)
    assert one.lengthscale == 0.5


def test_state_dict_round_trip_into_unfitted_module():
    gp = ManifoldGP.fit(helix_samples(), lengthscale=0.25, periodic=True)
    buf = io.BytesIO()
    torch.save(gp.state_dict(), buf)
    buf.seek(0)
    state = torch.load(buf)
    q = helix_samples(7) + 0.05
    fresh = ManifoldGP(3, periodic=True)
    fresh.load_state_dict(state)
    assert torch.equal(fresh.query(q).distance, gp.query(q).distance)
    again = ManifoldGP.from_state_dict(state)
    assert torch.equal(again(q), gp(q)) and again.method == "exact"
    assert again.L.shape == (40, 40)


def test_float32_queries_of_float64_fit_and_to():
    gp = ManifoldGP.fit(helix_samples(), lengthscale=0.25)
    q = helix_samples(13) + 0.04
    ref = gp.query(q)
    out = gp.query(q.float())
    assert out.phi.dtype == torch.float32 and out.gradient.dtype == torch.float32
    assert torch.allclose(out.distance.double(), ref.distance, atol=1e-4)
    assert torch.allclose(out.gradient.double(), ref.gradient, atol=1e-3)
    g32 = ManifoldGP.fit(helix_samples(), lengthscale=0.25).to(torch.float32)
    assert g32.X.dtype == torch.float32
    assert torch.allclose(g32(q.float()).double(), ref.phi, atol=1e-4)


def test_single_query_drops_batch_dim():
    gp = ManifoldGP.fit(helix_samples(), lengthscale=0.25)
    q = helix_samples(3)[1] + 0.1
    out = gp.query(q)
    assert isinstance(out, FieldQuery)
    assert out.phi.shape == () and out.distance.shape == () and out.gradient.shape == (3,)
    assert gp.variance(q).shape == ()
    batch = gp.query(q.unsqueeze(0))
    assert torch.allclose(batch.gradient[0], out.gradient, atol=1e-12)


def test_chunked_queries_match_one_block():
    X = surface_samples(12)
    gp = ManifoldGP.fit(X, lengthscale=0.2)
    q = X[::3] + 0.05 * torch.randn(48, 5, dtype=F64)
    ref = gp.query(q)
    gp.chunk_elements = 7 * gp.num_samples  # 7 rows per block
    out = gp.query(q)
    for a, b in zip(out, ref):
        assert torch.allclose(a, b, atol=1e-12)
    assert torch.allclose(gp.variance(q), ManifoldGP.fit(X, lengthscale=0.2).variance(q), atol=1e-10)


class _Samples:
    def __init__(self, q, step):
        self.q = q
        self.settings = {"step": step}


def test_default_hyper_parameters_follow_the_sampling_step():
    X = helix_samples()
    gp = ManifoldGP.fit(_Samples(X, 0.4))
    assert gp.lengthscale == pytest.approx(LENGTHSCALE_PER_STEP * 0.4)
    assert float(gp.noise) == DEFAULT_NOISE
    spacing = float((X[1:] - X[:-1]).norm(dim=1).median())
    assert ManifoldGP.fit(X).lengthscale == pytest.approx(LENGTHSCALE_PER_STEP * spacing, rel=1e-6)


def _dense_posterior(X, q, lengthscale, noise):
    """``phi(q)`` and ``var phi(q)`` of the GP by a dense solve in plain torch (independent of the library)."""
    K = torch.exp(-torch.cdist(X, X) ** 2 / (2 * lengthscale**2)) + noise * torch.eye(len(X), dtype=F64)
    k = torch.exp(-torch.cdist(q, X) ** 2 / (2 * lengthscale**2))
    phi = k @ torch.linalg.solve(K, torch.ones(len(X), dtype=F64))
    return phi, 1 - (k * torch.linalg.solve(K, k.T).T).sum(1)


def test_variance_small_on_samples_one_far_and_conditioning_report():
    X = helix_samples()
    gp = ManifoldGP.fit(X, lengthscale=0.2, noise=1e-4)
    v_on, v_far = gp.variance(X), gp.variance(X + 4.0)
    assert float(v_on.max()) < 1e-3 and torch.allclose(v_far, torch.ones_like(v_far), atol=1e-9)
    q = X[:5] + 0.07
    _, direct = _dense_posterior(X, q, 0.2, 1e-4)
    assert torch.allclose(gp.variance(q), direct, atol=1e-9)
    rep = gp.conditioning()
    K = torch.exp(-torch.cdist(X, X) ** 2 / (2 * 0.2**2)) + 1e-4 * torch.eye(len(X), dtype=F64)
    ev = torch.linalg.eigvalsh(K)
    assert rep["cond"] == pytest.approx(float(ev[-1] / ev[0]), rel=1e-6)
    assert rep["jitter"] == 0.0 and rep["n_samples"] == 40 and not rep["estimated"]
    est = gp.conditioning(exact_up_to=10)  # power / inverse-power iteration
    assert est["estimated"] and est["cond"] == pytest.approx(rep["cond"], rel=0.05)  # 50 iterations each
    lean = ManifoldGP.fit(X, lengthscale=0.2, noise=1e-4, keep_factor=False)
    assert lean.L.numel() == 0  # variance then conditions on the 64 nearest samples (all 40 here)
    assert torch.allclose(lean.variance(q), direct, atol=1e-9)


def test_distance_variance_is_the_delta_method_through_the_inversion():
    """Reference: var(d^2) ~ (d d^2 / d phi)^2 var(phi), the slope by central differences of the inversion
    d^2(phi) = -2 l^2 log phi, phi and var(phi) by a dense solve; var(d) = v2 / (4 d^2 + 2 sqrt(v2))."""
    l, noise = 0.2, 1e-4
    X = helix_samples()
    gp = ManifoldGP.fit(X, lengthscale=l, noise=noise)
    up = torch.tensor([0.0, 0.0, 1.0], dtype=F64)
    q = torch.cat((X[10] + torch.tensor([0.01, 0.03, 0.06, 0.1, 0.2, 0.3], dtype=F64)[:, None] * up, X[3:5]))
    phi, var = _dense_posterior(X, q, l, noise)
    assert bool((phi < 1).any()) and bool((phi >= 1).any())  # off the manifold and on it
    p = phi.clamp(max=1.0)
    h = 1e-7
    slope = ((-2 * l * l * torch.log(p + h)) - (-2 * l * l * torch.log(p - h))) / (2 * h)
    d2 = -2 * l * l * torch.log(p)
    v2 = slope**2 * var
    expected = v2 / (4 * d2 + 2 * v2.sqrt())
    out = gp.distance_variance(q)
    assert torch.allclose(out, expected, rtol=1e-5)
    # the two regimes: (dd/dphi)^2 var(phi) bounds it where d > 0 (dd/dphi by differences of d(phi)),
    # and on the manifold it is the spread sqrt(var(d^2)) / 2
    dd = (torch.sqrt(-2 * l * l * torch.log(p + h)) - torch.sqrt(-2 * l * l * torch.log(p - h))) / (2 * h)
    off = phi < 1 - 1e-3
    assert bool((out[off] <= dd[off] ** 2 * var[off]).all())
    assert torch.allclose(out[~off & (phi >= 1)], (v2.sqrt() / 2)[~off & (phi >= 1)], rtol=1e-5)
    two = ManifoldGP.fit(X, lengthscale=l, noise=noise, distance="two_scale")
    assert torch.allclose(two.distance_variance(q), expected, rtol=1e-5)  # the same posterior phi


@pytest.mark.parametrize("distance", ["paper", "two_scale"])
@pytest.mark.parametrize("periodic", [None, True])
def test_single_query_latency_path_matches_batched_path(distance, periodic):
    X = helix_samples(34)
    gp = ManifoldGP.fit(X, lengthscale=0.3, distance=distance, periodic=periodic)
    for q in (X[3] + 0.05, X[3], X[3] + 1.0, X[3] + 50.0):
        one, of_one = gp.query(q), gp.query(q.unsqueeze(0))  # the latency path
        batch = gp.query(torch.stack((q, X[5])))  # the batched path
        for a, b, c in zip(one, of_one, batch):
            assert b.shape == (1,) + a.shape
            assert torch.allclose(a, c[0], atol=1e-12) and torch.allclose(b[0], c[0], atol=1e-12)
    with pytest.raises(ValueError, match="NaN"):
        gp.query(torch.tensor([0.0, float("inf"), 0.0], dtype=F64))
    with pytest.raises(ValueError, match="3 columns"):
        gp.query(torch.zeros(2, dtype=F64))
