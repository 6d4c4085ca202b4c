"""The compiled traversal corrector (numba) against its plain twin, the masked solve loop with its look-ahead.

References: the plain ``tracer.correct`` (every output of one correction, incl. the look-ahead rows) and whole
traversals with the compiled corrector switched off (identical samples to round-off), on the Panda (its own URDF
and example-robot-data's), a component subset on a third-party UR5 and a chain with prismatic and mimic joints.
"""
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from _kinematics_urdfs import BRANCHED, third_party

import torch_manifold as tm
from torch_manifold import ChainTask, robots
from torch_manifold.arrays import NumpyOps, kernel_for
from torch_manifold.jit import numba_available
from torch_manifold.sampling import tracer
from torch_manifold.solvers import DampedStep
from torch_manifold.space import resolve_space

pytestmark = pytest.mark.skipif(not numba_available(), reason="numba not installed or switched off")

PANDA = robots.load("panda", kind="pose")
Q0 = torch.tensor([0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.6], dtype=torch.float64)


def _plain(monkeypatch):
    monkeypatch.setattr(tracer, "compiled_correct", lambda *a, **k: None)


def _setup(task, W=12, seed=0, per_row=False, noise=0.05):
    """A kernel, walkers near the manifold of ``task`` through ``Q0``-like rows, and their predictions."""
    kernel = kernel_for(task)
    assert kernel.compiled is not None
    rng = np.random.default_rng(seed)
    n = task.n
    q = np.tile(Q0.numpy()[:n], (W, 1)) + 0.3 * rng.standard_normal((W, n))
    target = task(torch.from_numpy(q[:1])).numpy()
    if per_row:
        target = task(torch.from_numpy(q)).numpy()
    q_pred = q + noise * rng.standard_normal((W, n))
    _, J = kernel.linearize(q, target)
    v = np.stack([np.linalg.svd(J[b])[2][-1] for b in range(W)])
    active = rng.random(W) > 0.2
    return kernel, q_pred, SimpleNamespace(target=target, v=v, active=active)


def _both(monkeypatch, kernel, q_pred, w, opts, space, start=None):
    fast = tracer.correct(kernel, q_pred, w, opts, space, start)
    with monkeypatch.context() as m:
        _plain(m)
        slow = tracer.correct(kernel, q_pred, w, opts, space, start)
    return fast, slow


def _assert_same(fast, slow, atol=1e-10):
    assert fast.iterations == slow.iterations
    for name in ("q", "residual", "jacobian", "residual_norm", "start_residual_norm"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), rtol=0, atol=atol, err_msg=name)
    np.testing.assert_array_equal(fast.converged, slow.converged)
    np.testing.assert_array_equal(fast.finished, slow.finished)
    assert (fast.lookahead is None) == (slow.lookahead is None)
    if fast.lookahead is not None:
        valid = slow.lookahead[4]
        np.testing.assert_array_equal(fast.lookahead[4], valid)
        for a, b in zip(fast.lookahead[:4], slow.lookahead[:4]):
            np.testing.assert_allclose(a[valid], b[valid], rtol=0, atol=atol)


@pytest.mark.parametrize("method", ["newton", "zigzag"])
@pytest.mark.parametrize("periodic", [True, False, "mask"])
@pytest.mark.parametrize("per_row", [False, True])
def test_one_correction_equals_the_plain_loop(monkeypatch, method, periodic, per_row):
    kernel, q_pred, w = _setup(PANDA, per_row=per_row)
    q_pred[::2, 0] += 2 * np.pi  # a turn away: the wrap brings the periodic joint 0 back into [-pi, pi)
    mask = torch.tensor([True, False, True, False, True, False, True]) if periodic == "mask" else periodic
    space = resolve_space(PANDA, periodic=mask).for_arrays(NumpyOps)
    for predictor in ("secant", "tangent"):
        opts = tracer.TraceOptions(step=0.3, method=method, predictor=predictor)
        fast, slow = _both(monkeypatch, kernel, q_pred, w, opts, space)
        assert fast.iterations >= (3 if method == "newton" else 1) and bool(fast.finished[w.active].any())
        _assert_same(fast, slow)


def test_a_given_start_a_finished_row_and_an_exhausted_budget(monkeypatch):
    kernel, q_pred, w = _setup(PANDA, noise=0.3)
    q_pred[2] = np.tile(Q0.numpy(), 1)  # on the manifold: finished before the first iteration
    w.target = PANDA(Q0[None]).numpy()
    start = kernel.linearize(q_pred, w.target)
    space = resolve_space(PANDA, periodic=True).for_arrays(NumpyOps)
    for iters in (1, 2, 10):
        opts = tracer.TraceOptions(step=0.3, newton_iter=iters)
        fast, slow = _both(monkeypatch, kernel, q_pred, w, opts, space, start)
        assert fast.iterations == min(iters, slow.iterations) and bool(fast.finished[2])
        _assert_same(fast, slow)
    w.active[:] = False  # nothing to correct: no iteration runs, no look-ahead
    fast, slow = _both(monkeypatch, kernel, q_pred, w, tracer.TraceOptions(step=0.3), space, start)
    assert fast.iterations == 0 and fast.lookahead is None
    _assert_same(fast, slow)


def test_a_singular_bordered_system_of_an_active_walker_is_left_to_the_plain_loop(monkeypatch):
    from torch_manifold.sampling.compiled_corrector import compiled_correct

    kernel, q_pred, w = _setup(PANDA)
    w.v[3] = 0.0  # [J; v^T] with a zero row: exactly singular (LAPACK and the compiled LU both see a zero pivot)
    w.active[3] = True
    space = resolve_space(PANDA, periodic=True).for_arrays(NumpyOps)
    opts = tracer.TraceOptions(step=0.3)
    step, rule, iters = opts.corrector()
    assert compiled_correct(kernel, q_pred, w.target, w.v, w.active, step, rule, iters, opts.tol, space, 0.3,
                            True) is None
    fast, slow = _both(monkeypatch, kernel, q_pred, w, opts, space)
    _assert_same(fast, slow, atol=0)  # the same loop ran
    w.active[3] = False  # an inactive walker's answer does not matter: the compiled loop serves
    assert compiled_correct(kernel, q_pred, w.target, w.v, w.active, step, rule, iters, opts.tol, space, 0.3,
                            True) is not None


def test_it_stays_off_where_it_cannot_serve(monkeypatch):
    from torch_manifold.sampling.compiled_corrector import compiled_correct

    kernel, q_pred, w = _setup(PANDA)
    space = resolve_space(PANDA, periodic=True).for_arrays(NumpyOps)
    call = lambda step, rule="freeze", k=kernel: compiled_correct(  # noqa: E731
        k, q_pred, w.target, w.v, w.active, step, rule, 10, 1e-6, space, 0.3, True)
    assert call(DampedStep(damping=0.0)) is not None
    assert call(DampedStep(damping=0.0, max_step=0.1)) is None  # a clipped step
    assert call(DampedStep(damping=0.0), "halving") is None
    assert call(DampedStep(damping=0.0), k=kernel_for(PANDA, "torch")) is None  # torch tensors
    monkeypatch.setenv("TORCH_MANIFOLD_NUMBA", "0")
    assert call(DampedStep(damping=0.0)) is None


def _traversals(monkeypatch, task, target, **kw):
    served, compiled = [], tracer.compiled_correct
    with monkeypatch.context() as m:
        m.setattr(tracer, "compiled_correct", lambda *a, **k: served.append(compiled(*a, **k)) or served[-1])
        fast = tm.sample_manifold(task, target, seed=0, **kw)
    assert any(r is not None for r in served)  # the compiled loop took the corrections
    with monkeypatch.context() as m:
        _plain(m)
        slow = tm.sample_manifold(task, target, seed=0, **kw)
    assert fast.q.shape == slow.q.shape and len(fast) > 10
    torch.testing.assert_close(fast.q, slow.q, rtol=0, atol=1e-9)
    if kw.get("method", "newton") == "newton":  # zigzag samples stop at the crossing, not at tol
        assert float(fast.residual_norm.max()) <= 1e-6
    return fast


@pytest.mark.parametrize("kw", [dict(step=0.5, periodic=True), dict(step=0.2, periodic=True),
                                dict(step=0.3, method="zigzag", periodic=True), dict(step=0.3, periodic=False)],
                         ids=["beta0.5", "beta0.2", "zigzag", "limits"])
def test_traversals_give_the_plain_samples_on_the_panda(monkeypatch, kw):
    _traversals(monkeypatch, PANDA, PANDA(Q0[None]), **kw)


def test_traversals_on_third_party_urdfs_a_component_subset_and_mimic_joints(monkeypatch):
    erd = third_party("erd_panda")
    if erd is not None:
        other = ChainTask.from_urdf(erd[0], end_link=erd[2], kind="pose")
        _traversals(monkeypatch, other, other(Q0[None]), step=0.4, periodic=True)
    ur5 = third_party("ur5")
    if ur5 is not None:  # six joints, five residual rows (yaw about z free): a 1-D manifold
        arm = ChainTask.from_urdf(ur5[0], base_link=ur5[1], end_link=ur5[2], kind="pose",
                                  components=("x", "y", "z", "rx", "ry"))
        q = torch.tensor([[0.4, -1.2, 1.4, -0.8, 1.1, 0.3]], dtype=torch.float64)
        _traversals(monkeypatch, arm, arm(q), step=0.3, periodic=True)
    branched = ChainTask.from_urdf(BRANCHED, end_link="finger_b", kind="pose",  # prismatic and mimic joints
                                   components=("x", "y", "z", "rz"))
    assert branched.n == 5
    q = (0.6 * branched.lower.clamp(min=-3.0) + 0.4 * branched.upper.clamp(max=3.0))[None]
    _traversals(monkeypatch, branched, branched(q), step=0.1, respect_limits=False, max_steps=200, on_budget="ignore")


@pytest.mark.parametrize("links,components,target", [((0.3, 0.25, 0.2), ("x", "y"), (0.3, 0.4)),
                                                      ((0.5, 0.4), ("x",), (0.3,)),
                                                      ((0.3, 0.25, 0.2), ("y", "x"), (0.2, 0.35))])
def test_planar_arm_traversals_take_the_compiled_corrector(monkeypatch, links, components, target):
    arm = tm.PlanarArm(links, components=components)
    for step in (1.0, 0.1):
        _traversals(monkeypatch, arm, torch.tensor(target, dtype=torch.float64), step=step)


def test_the_planar_arms_chain_description_is_checked_against_its_arrays(monkeypatch):
    from torch_manifold.tasks import _fused_numba, planar

    arm = tm.PlanarArm((0.3, 0.25, 0.2))
    kernel = arm.numpy_kernel()
    desc = kernel.compiled_error(np.array([[0.3, 0.4]]))
    assert desc is not None and desc.p_star.tolist() == [[0.3, 0.4, 0.0]] and desc.rows.tolist() == [0, 1]
    q = np.random.default_rng(3).uniform(-3, 3, size=(20, 3))
    r, J = kernel(q, np.array([[0.3, 0.4]]))
    r_c, J_c = _fused_numba.end_error_rows(q, *desc.chain, True, False, desc.readers, desc.p_star)
    np.testing.assert_allclose(r_c[:, :2], r, rtol=0, atol=1e-14)
    np.testing.assert_allclose(J_c[:, :2], J, rtol=0, atol=1e-14)
    wrong = planar.PlanarArrays(np.array([0.3, 0.25, 0.2]), np.array([0, 1]))
    chain = wrong._chain_arrays()
    monkeypatch.setattr(wrong, "_chain_arrays", lambda: (chain[0], chain[1], chain[2], chain[3], chain[4],
                                                         np.eye(4)))  # the tip link dropped
    assert wrong.compiled_error(np.array([[0.3, 0.4]])) is None
