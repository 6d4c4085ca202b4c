"""The compiled damped step (numba, the [fast] extra) equals its plain twin on numpy and on torch and a dense
per-row solve written here, for full-rank, rank-deficient and badly scaled Jacobians of several shapes; the
solver takes it for float64 arrays only."""
import numpy as np
import pytest
import torch

from torch_manifold.jit import numba_available
from torch_manifold.solvers import linalg

if not numba_available():
    pytest.skip("numba (the [fast] extra) is not installed or TORCH_MANIFOLD_NUMBA=0", allow_module_level=True)

from torch_manifold.compiled.linalg import damped_rows  # noqa: E402


def _dense(J, r, lam):
    """``-J^T (J J^T + lam I)^{-1} r`` row by row with numpy's solve."""
    return np.stack([-J[b].T @ np.linalg.solve(J[b] @ J[b].T + lam[b] * np.eye(J.shape[1]), r[b])
                     for b in range(J.shape[0])]) if J.shape[0] else np.zeros((0, J.shape[2]))


@pytest.mark.parametrize("m,n", [(6, 7), (3, 7), (2, 3), (5, 9), (1, 2)])
def test_compiled_damped_step_equals_its_twins_and_a_dense_solve(m, n):
    rng = np.random.default_rng(m * 10 + n)
    J = rng.normal(size=(40, m, n))
    J[5, -1] = J[5, 0]  # rank-deficient rows: only the floor keeps J J^T + lam I invertible
    J[6] = 0.0
    J[7] *= 1e4  # badly scaled
    r = rng.normal(size=(40, m)) * np.logspace(-8, 0, 40)[:, None]
    for damping, floor in ((1e-3, 1e-12), (0.0, 1e-6), (10.0, 0.0)):
        lam = damping * (r * r).sum(-1) + floor
        got = damped_rows(J, r, lam)
        ref_torch = linalg.damped_solve(torch.from_numpy(J), torch.from_numpy(r), torch.from_numpy(lam)).numpy()
        for want in (_dense(J, r, lam), linalg.damped_solve(J, r, lam), ref_torch):
            scale = 1.0 + np.abs(want).max(-1, keepdims=True)
            well = np.ones(40, dtype=bool)
            well[5] = False  # J J^T + lam I has condition ~1 / lam there: every solver rounds differently
            np.testing.assert_allclose(got[well] / scale[well], want[well] / scale[well], atol=1e-11, rtol=0)
            np.testing.assert_allclose(got[5], want[5], rtol=0, atol=1e-2 * np.abs(want[5]).max())
        assert np.isfinite(got).all() and not got[6].any()
        np.testing.assert_array_equal(linalg.damped_step(J, r, damping, floor), got)  # the solver's entry point
    assert damped_rows(np.zeros((0, m, n)), np.zeros((0, m)), np.zeros(0)).shape == (0, n)


def test_only_float64_arrays_take_the_compiled_step(monkeypatch):
    calls = []
    original = linalg._damped_rows

    def spy():
        calls.append(1)
        return original()

    monkeypatch.setattr(linalg, "_damped_rows", spy)
    J, r = np.random.default_rng(0).normal(size=(3, 2, 4)), np.ones((3, 2))
    linalg.damped_step(J, r)
    linalg.damped_step(J.astype(np.float32), r.astype(np.float32))
    linalg.damped_step(torch.from_numpy(J), torch.from_numpy(r))
    assert calls == [1]
    monkeypatch.setenv("TORCH_MANIFOLD_NUMBA", "0")
    linalg.damped_step(J, r)
    assert calls == [1]


@pytest.mark.parametrize("n", [2, 3, 7, 9])
def test_the_compiled_bordered_null_direction_equals_the_plain_one_and_the_svd(n):
    from torch_manifold.compiled.linalg import bordered_null_row

    rng = np.random.default_rng(n)
    J = rng.normal(size=(30, n - 1, n))
    v_ref = rng.normal(size=(30, n))
    plain = linalg.null_direction(J, v_ref)
    A, out, piv = np.empty((n, n)), np.empty(n), np.empty(n, dtype=np.int64)
    for b in range(30):
        assert bordered_null_row(J[b], v_ref[b], A, out, piv)
        np.testing.assert_allclose(out, plain[b], rtol=0, atol=1e-12)
        w = np.linalg.svd(J[b])[2][-1]  # the SVD's null direction, on v_ref's side
        np.testing.assert_allclose(out, w * np.sign(w @ v_ref[b]), rtol=0, atol=1e-10)
        assert out @ v_ref[b] > 0 and abs(np.linalg.norm(out) - 1.0) < 1e-14
    assert not bordered_null_row(J[0], np.zeros(n), A, out, piv)  # [J; 0] is singular: left to the SVD fallback
    bad = J[0].copy()
    bad[0, -1] = np.nan
    assert not bordered_null_row(bad, v_ref[0], A, out, piv)  # not finite: the fallback too
