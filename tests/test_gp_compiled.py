"""The compiled small-batch path of the GP (:mod:`torch_manifold.gp.compiled_field`) against the torch path.

The torch path (``backend="torch"``) is the reference. Queries are compared on one fitted model with its backend
switched, so the two answer from the same ``alpha``: ``phi`` and both gradients to 1e-12, the distance to 1e-12
where it is inside its live band. Fits are compared against the torch fit of the same samples: features, centre,
length-scale (incl. the median-spacing rule), the factor and ``alpha`` to round-off times the conditioning, and the
fields they give to 1e-12. Kernels: Euclidean, chordal periodic (all joints and a mix), wrap mode (torch fit,
compiled queries); single- and two-scale distance; a ``state_dict`` round trip.
"""
import math
import warnings

import pytest
import torch
from _gp_data import F64, helix_samples, seam_samples

from torch_manifold import ManifoldGP
from torch_manifold.errors import ManifoldError
from torch_manifold.gp import compiled_field
from torch_manifold.jit import numba_available

pytestmark = pytest.mark.skipif(not numba_available(), reason="numba not installed or switched off")

CASES = {
    "euclidean": dict(periodic=False),
    "chordal": dict(periodic=True),
    "mixed": dict(periodic=torch.tensor([True, False, True])),
    "wrap": dict(periodic=True, periodic_mode="wrap"),
}


def _samples(case: str) -> torch.Tensor:
    if case == "euclidean":
        return helix_samples(35)
    X = helix_samples(35)
    X[:, 0] = torch.remainder(4 * X[:, 0] + math.pi, 2 * math.pi) - math.pi  # crosses the seam of joint 0
    return X


def _queries(X: torch.Tensor, count: int, seed: int, radius: float = 0.15) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    rows = X[torch.randint(0, X.shape[0], (count,), generator=g)]
    return rows + radius * torch.randn(rows.shape, generator=g, dtype=F64)


def _torch_answer(gp: ManifoldGP, q: torch.Tensor):
    gp.backend = "torch"
    try:
        return gp.query(q)
    finally:
        gp.backend = "auto"


def _assert_same(a, b, gp, tol=1e-12):
    phi, d, g, dg = a
    phi_r, d_r, g_r, dg_r = b
    torch.testing.assert_close(phi, phi_r, rtol=0, atol=tol)
    torch.testing.assert_close(g, g_r, rtol=0, atol=tol)
    live = (d_r > 0.05) & (d_r < float(gp.max_distance) * 0.99)  # where dd/dphi is moderate
    assert bool(live.any())
    torch.testing.assert_close(d[live], d_r[live], rtol=0, atol=tol)
    torch.testing.assert_close(dg[live], dg_r[live], rtol=tol, atol=tol)
    assert torch.equal(d >= float(gp.max_distance), d_r >= float(gp.max_distance))


@pytest.mark.parametrize("distance", ["paper", "two_scale"])
@pytest.mark.parametrize("case", list(CASES))
def test_compiled_queries_equal_the_torch_path(case, distance):
    X = _samples(case)
    gp = ManifoldGP.fit(X, distance=distance, lengthscale=0.3, **CASES[case])
    assert gp._plan(F64, X.device).compiled is not None
    q = _queries(X, 40, seed=1)
    q[:3] += 5.0  # far rows: the capped distance and its zero gradient
    _assert_same(gp.query(q), _torch_answer(gp, q), gp)
    for row in (0, 7):  # one (n,) configuration: 0-d and (n,) answers
        one, ref = gp.query(q[row]), _torch_answer(gp, q[row])
        assert one.phi.shape == () and one.gradient.shape == (3,)
        for a, b in zip(one, ref):
            torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(gp(q), gp.query(q).phi, rtol=0, atol=0)
    torch.testing.assert_close(gp.distance(q), gp.query(q).distance, rtol=0, atol=0)
    torch.testing.assert_close(gp.gradient(q), gp.query(q).gradient, rtol=0, atol=0)


@pytest.mark.parametrize("case", list(CASES))
def test_compiled_variance_equals_the_torch_path(case):
    X = _samples(case)
    gp = ManifoldGP.fit(X, lengthscale=0.3, **CASES[case])
    q = _queries(X, 30, seed=8, radius=0.4)
    q[:2] += 5.0  # far: the prior variance 1
    q[2] = X[5]  # on a sample: about the noise
    fast = gp.variance(q)
    gp.backend = "torch"
    ref = gp.variance(q)
    torch.testing.assert_close(fast, ref, rtol=0, atol=1e-12)
    assert float(ref.max()) > 0.99 and float(ref.min()) < 1e-3  # far rows and rows on the manifold
    gp.backend = "auto"
    torch.testing.assert_close(gp.variance(q[5]), ref[5], rtol=0, atol=1e-12)
    with pytest.raises(ManifoldError, match="neighbours"):
        gp.variance(q, neighbours=0)


@pytest.mark.parametrize("distance", ["paper", "two_scale"])
@pytest.mark.parametrize("case", ["euclidean", "chordal", "mixed"])
def test_compiled_fit_equals_the_torch_fit(case, distance):
    g = torch.Generator().manual_seed(7)
    X = _samples(case) + 0.03 * torch.rand(35, 3, generator=g, dtype=F64)  # uneven spacings: the median is a choice
    X = X[:34]  # an even count: the lower middle value, as torch.median
    fast = ManifoldGP.fit(X, distance=distance, **CASES[case])  # no step: the median-spacing rule
    ref = ManifoldGP.fit(X, distance=distance, backend="torch", **CASES[case])
    assert fast.lengthscale == pytest.approx(ref.lengthscale, rel=1e-14)
    for name in ("X", "center", "x_sq"):
        torch.testing.assert_close(getattr(fast, name), getattr(ref, name), rtol=0, atol=1e-14)
    torch.testing.assert_close(fast.L, ref.L, rtol=0, atol=1e-12)
    scale = float(ref.alpha.abs().max())
    torch.testing.assert_close(fast.alpha, ref.alpha, rtol=0, atol=1e-10 * scale)
    torch.testing.assert_close(fast.alpha2, ref.alpha2, rtol=0, atol=1e-10 * max(1.0, scale))
    q = _queries(X, 30, seed=2)
    ref.backend = "torch"
    _assert_same(fast.query(q), ref.query(q), ref, tol=1e-10)


def test_jitter_ladder_and_its_warning_as_the_torch_fit():
    X = torch.cat((helix_samples(20), helix_samples(20)))  # every sample twice
    with pytest.warns(RuntimeWarning, match="added jitter") as fast_warnings:
        fast = ManifoldGP.fit(X, lengthscale=0.3, noise=1e-14)
    with pytest.warns(RuntimeWarning, match="added jitter") as ref_warnings:
        ref = ManifoldGP.fit(X, lengthscale=0.3, noise=1e-14, backend="torch")
    assert float(fast.jitter) == float(ref.jitter) > 0
    assert str(fast_warnings[0].message) == str(ref_warnings[0].message)
    q = _queries(X, 10, seed=3)
    torch.testing.assert_close(fast.query(q).phi, ref.query(q).phi, rtol=0, atol=1e-8)


def test_state_dict_round_trip_keeps_backend_and_answers():
    X = seam_samples()
    gp = ManifoldGP.fit(X, periodic=True, distance="two_scale")
    gp.backend = "torch"
    back = ManifoldGP.from_state_dict(gp.state_dict())
    assert back.backend == "torch"
    back.backend = "auto"
    q = _queries(X, 20, seed=4)
    _assert_same(back.query(q), gp.query(q), gp)


def test_calls_the_compiled_path_does_not_serve_take_the_torch_path(monkeypatch):
    X = helix_samples(35)
    gp = ManifoldGP.fit(X, lengthscale=0.3)
    calls = []
    real = compiled_field.query_rows
    monkeypatch.setattr(compiled_field, "query_rows", lambda *a: calls.append(1) or real(*a))
    gp.query(X[:4])
    assert calls == [1]
    gp.query(X[:4].float())  # float32: torch
    gp.query(X.repeat(2, 1)[:compiled_field.COMPILED_MAX_BATCH + 1])  # a large batch: torch
    gp.query(X[:4].clone().requires_grad_())  # autograd: torch
    torch.func.vmap(gp.distance)(X[:4])  # torch.func: torch
    gp.backend = "torch"
    gp.query(X[:4])
    assert calls == [1]
    big = ManifoldGP.fit(torch.randn(compiled_field.COMPILED_MAX_SAMPLES + 1, 3, dtype=F64), lengthscale=0.5)
    assert big._plan(F64, X.device).compiled is None


def test_bad_queries_are_refused_by_name():
    gp = ManifoldGP.fit(helix_samples(35), lengthscale=0.3)
    q = helix_samples(35)[:3].clone()
    q[1, 2] = float("nan")
    with pytest.raises(ManifoldError, match="NaN or inf"):
        gp.query(q)
    with pytest.raises(ManifoldError, match="3 columns"):
        gp.query(torch.zeros(2, 4, dtype=F64))
    with pytest.raises(ManifoldError, match="backend"):
        gp.backend = "numba"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert gp.query(torch.zeros(0, 3, dtype=F64)).phi.shape == (0,)


def _signed_field() -> tuple[ManifoldGP, torch.Tensor]:
    """Three samples with weights of both signs (set by hand): a field whose mean-shift steps can lower ``phi``
    while shortening the next step, which the progress test refuses; and random starts around it."""
    X = torch.tensor([[0.0, 0.0, 0.0], [0.5, 0.0, 0.1], [1.0, 0.2, 0.0]], dtype=F64)
    gp = ManifoldGP.fit(X, lengthscale=0.3, periodic=False)
    with torch.no_grad():
        gp.alpha.copy_(torch.tensor([1.0, -0.6, 0.5], dtype=F64))
    g = torch.Generator().manual_seed(6)
    return gp, torch.rand(48, 3, generator=g, dtype=F64) * 1.6 - 0.3


@pytest.mark.parametrize("max_steps", [1, 4])
@pytest.mark.parametrize("method", ["mean_shift", "field", "gauss_newton"])
@pytest.mark.parametrize("case", ["euclidean", "chordal", "two_scale", "signed"])
def test_compiled_projection_iteration_equals_the_torch_loop(case, method, max_steps):
    from torch_manifold.projection import project
    from torch_manifold.projection.status import RowVerdict

    if case == "signed":
        gp, q = _signed_field()
    else:
        X = _samples("euclidean" if case == "euclidean" else "chordal")
        kw = dict(periodic=case != "euclidean", distance="two_scale" if case == "two_scale" else "paper")
        gp = ManifoldGP.fit(X, lengthscale=0.3, **kw)
        q = _queries(X, 24, seed=5, radius=0.3)
        q[:2] += 6.0  # beyond the field's reach: no usable gradient
        q[2:4] += 1.5  # beyond the cap with a usable gradient: Gauss-Newton falls back to the paper's step
        q[4] = X[4]  # on the manifold: done before the first step
    for cap in (None, 0.05):
        run = gp.iterate_projection(q, method, max_steps, 1e-6, cap)
        gp.backend = "torch"
        assert gp.iterate_projection(q, method, max_steps, 1e-6, cap) is None
        ref = project(gp, q, max_steps=max_steps, method=method, max_step_length=cap)
        gp.backend = "auto"
        torch.testing.assert_close(run.q, ref.q, rtol=0, atol=1e-12)
        torch.testing.assert_close(run.query.distance, ref.distance, rtol=1e-12, atol=1e-12)
        assert torch.equal(run.accepted, ref.accepted_steps) and bool((run.accepted > 0).any())
        assert torch.equal(run.field_converged, ref.field_converged)
        verdict = RowVerdict(run.field_converged, run.near, run.on, run.moving, run.stalled)
        assert torch.equal(verdict.codes(), ref.status_code)


def test_project_runs_the_compiled_iteration_and_answers_as_the_torch_loop(monkeypatch):
    """The public ``project`` hands a served batch to the field's own compiled iteration (counted here) and returns
    what the torch loop returns on the torch backend: rows, distances, steps, verdicts and statuses; batches the
    compiled path does not serve (float32, autograd) run the torch loop."""
    from torch_manifold.projection import project

    X = _samples("chordal")
    gp = ManifoldGP.fit(X, lengthscale=0.3, periodic=True, distance="two_scale")
    q = _queries(X, 12, seed=9, radius=0.3)
    q[:2] += 6.0  # far
    calls = []
    real = compiled_field.iterate_projection
    monkeypatch.setattr(compiled_field, "iterate_projection", lambda *a: calls.append(1) or real(*a))
    for method, steps, cap in (("auto", 1, None), ("gauss_newton", 3, 0.05), ("field", 2, None)):
        fast = project(gp, q, max_steps=steps, method=method, max_step_length=cap)
        one = project(gp, q[5], max_steps=steps, method=method, max_step_length=cap)
        gp.backend = "torch"
        ref = project(gp, q, max_steps=steps, method=method, max_step_length=cap)
        gp.backend = "auto"
        torch.testing.assert_close(fast.q, ref.q, rtol=0, atol=1e-12)
        torch.testing.assert_close(fast.distance, ref.distance, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(one.q, ref.q[5], rtol=0, atol=1e-12)
        assert torch.equal(fast.accepted_steps, ref.accepted_steps)
        assert torch.equal(fast.converged, ref.converged) and torch.equal(fast.field_converged, ref.field_converged)
        assert fast.status == ref.status and one.status == ref.status[5]
    assert len(calls) == 6
    project(gp, q.float(), max_steps=1)
    project(gp, q.clone().requires_grad_(), max_steps=1)
    assert len(calls) == 6
    with pytest.raises(ManifoldError, match="q contains NaN or inf"):
        project(gp, torch.full((1, 3), float("nan"), dtype=F64))


_LEAF_SCRIPT = """
import gc, json, torch
from numba.core import types
from numba.core.runtime import rtsys
from torch_manifold import ManifoldGP
from torch_manifold.jit import LEAVES
from torch_manifold.projection import project

t = torch.linspace(0.0, 4.0, 30, dtype=torch.float64)
X = torch.stack((torch.cos(t), torch.sin(t), 0.3 * t), -1)

def work():
    for kw in ({"periodic": False}, {"periodic": True, "distance": "two_scale"}):
        gp = ManifoldGP.fit(X, **kw)
        ManifoldGP.fit(X[:20], **kw)  # no step, no length-scale: the median-spacing rule
        gp.query(X[3] + 0.1), gp.query(X[:5] + 0.1), gp.variance(X[:5] + 0.1)
        for method in ("mean_shift", "field", "gauss_newton"):
            project(gp, X[:4] + 0.2, max_steps=3, method=method, max_step_length=0.05)
            gp.iterate_projection(X[:4] + 0.2, method, 3, 1e-6, None)

def outstanding():
    gc.collect()
    s = rtsys.get_allocation_stats()
    return [s.alloc - s.free, s.mi_alloc - s.mi_free]

def arrays_in(t):
    return isinstance(t, types.Array) or (isinstance(t, types.BaseTuple) and any(arrays_in(x) for x in t.types))

work()
before = outstanding()
for _ in range(3):
    work()
gp_leaves = {d.py_func.__qualname__: [arrays_in(s.return_type) for s in d.nopython_signatures]
             for d in LEAVES if d.py_func.__module__.startswith("torch_manifold.compiled.")}
print(json.dumps({"before": before, "after": outstanding(), "leaves": gp_leaves}))
"""


def test_the_gp_kernels_are_leaves_that_return_no_array_and_leak_nothing(tmp_path):
    """The GP kernels are built without reference counting (:func:`torch_manifold.jit.leaf`): none may hand back
    an array, and numba's allocation counts balance over repeated fits, queries and projections (a fresh process and
    cache, so every kernel is compiled there and its signatures can be read)."""
    import json
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), NUMBA_NRT_STATS="1")
    out = subprocess.run([sys.executable, "-c", _LEAF_SCRIPT], capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(out.stdout.strip().splitlines()[-1])
    leaves = report["leaves"]
    assert {"field_rows", "project_rows", "fit_samples", "median_spacing", "variance_rows"} <= set(leaves)
    assert all(sigs for sigs in leaves.values()), leaves  # every kernel ran
    assert not any(any(sigs) for sigs in leaves.values())
    assert report["after"] == report["before"]
