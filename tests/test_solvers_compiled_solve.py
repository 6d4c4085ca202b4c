"""The compiled solve loop (numba) against its plain twin, the masked solve loop: every output of a solve for each
rule, step and projection, per-row and shared targets, a given start, group stops; whole initial searches and
random IK on the Panda, a third-party UR5 and a planar arm give the plain loop's answers."""
import numpy as np
import pytest
import torch
from _kinematics_urdfs import third_party

import torch_manifold as tm
from torch_manifold import ChainTask, robots
from torch_manifold.arrays import NumpyOps, kernel_for
from torch_manifold.jit import numba_available
from torch_manifold.solvers import DampedStep, FinishedInGroups, LimitAware, least_squares, solve
from torch_manifold.solvers.compiled_solve import compiled_solve
from torch_manifold.space import resolve_space

pytestmark = pytest.mark.skipif(not numba_available(), reason="numba not installed or switched off")

PANDA = robots.load("panda", kind="pose")


def _plain(m):
    m.setattr(least_squares, "compiled_solve", lambda *a, **k: None)


def _both(monkeypatch, *args, **kw):
    served, compiled = [], least_squares.compiled_solve
    with monkeypatch.context() as m:
        m.setattr(least_squares, "compiled_solve", lambda *a, **k: served.append(compiled(*a, **k)) or served[-1])
        fast = solve(*args, **kw)
    assert served and served[-1] is not None  # the compiled loop answered
    with monkeypatch.context() as m:
        _plain(m)
        slow = solve(*args, **kw)
    return fast, slow


def _same(fast, slow, atol=1e-10):
    assert fast.iterations == slow.iterations
    for name in ("q", "residual", "jacobian", "residual_norm", "start_residual_norm"):
        a, b = getattr(fast, name), getattr(slow, name)
        ok = np.isfinite(b)
        np.testing.assert_array_equal(np.isfinite(a), ok, err_msg=name)
        np.testing.assert_allclose(a[ok], b[ok], rtol=0, atol=atol, err_msg=name)
    np.testing.assert_array_equal(fast.converged, slow.converged)
    np.testing.assert_array_equal(fast.finished, slow.finished)


def _rows(task, B=24, seed=0, spread=1.0):
    rng = np.random.default_rng(seed)
    lo, hi = task.lower.clamp(min=-3.0).numpy(), task.upper.clamp(max=3.0).numpy()
    q = lo + (hi - lo) * rng.random((B, task.n))
    target = task(torch.from_numpy(q)).numpy()
    return q + spread * 0.3 * rng.standard_normal(q.shape), target


@pytest.mark.parametrize("rule", ["freeze", "halving", "crossing"])
@pytest.mark.parametrize("step", [DampedStep(), DampedStep(damping=0.0, max_step=0.3),
                                  DampedStep(damping=0.1, max_step=0.5, gain=1.05)], ids=["lm", "clip", "gain"])
@pytest.mark.parametrize("space", ["none", "wrap", "mask", "limits"])
def test_a_solve_equals_the_plain_loop(monkeypatch, rule, step, space):
    kernel = kernel_for(PANDA)
    q, target = _rows(PANDA)
    sp = resolve_space(PANDA, periodic=torch.tensor([True, False] * 3 + [True]) if space == "mask" else
                       space == "wrap", respect_limits=space == "limits").for_arrays(NumpyOps)
    wrap = None if space == "none" else sp.constrain if space == "limits" else sp.wrap
    if space == "limits":
        q = np.clip(q, sp.lower, sp.upper)
    for t in (target, target[:1]):  # per-row targets and one shared target
        fast, slow = _both(monkeypatch, kernel, q, t, 1e-9, 15, step, rule, wrap=wrap)
        assert fast.iterations >= 2
        _same(fast, slow)


@pytest.mark.parametrize("rule", ["freeze", "halving", "crossing"])
def test_a_limit_aware_solve_equals_the_plain_loop(monkeypatch, rule):
    """LimitAware's held columns inside the machine code: the plain loop on LimitAware rows, iterate by iterate."""
    kernel = kernel_for(PANDA)
    sp = resolve_space(PANDA, respect_limits=True).for_arrays(NumpyOps)
    q, target = _rows(PANDA, B=32, seed=3, spread=3.0)
    q = np.clip(q, sp.lower, sp.upper)
    _, J = LimitAware(kernel, sp).linearize(q, target)
    assert (np.abs(J).sum(1) == 0).any()  # some joints start held at a limit
    for t in (target, target[:1]):
        fast, slow = _both(monkeypatch, LimitAware(kernel, sp), q, t, 1e-9, 25, DampedStep(max_step=0.5), rule,
                           wrap=sp.constrain)
        _same(fast, slow)
        assert ((fast.q >= sp.lower) & (fast.q <= sp.upper)).all()
    assert compiled_solve(LimitAware(kernel, sp), q, target, 1e-9, 5, DampedStep(), "freeze", sp.wrap, (32, 32),
                          None) is None  # held columns without the clip: the plain loop's business


def test_a_given_start_group_stops_and_an_unfinished_budget(monkeypatch):
    kernel = kernel_for(PANDA)
    q, target = _rows(PANDA, B=24, spread=2.0)
    start = kernel.linearize(q, target)
    for enough in (FinishedInGroups(6, 2), FinishedInGroups(4, 4), FinishedInGroups(24, 1)):
        for iters in (0, 1, 3, 50):
            fast, slow = _both(monkeypatch, kernel, q, target, 1e-9, iters, DampedStep(max_step=0.5), "freeze",
                               enough=enough, start=start)
            _same(fast, slow)
    fast, slow = _both(monkeypatch, kernel, q, target, 1e-9, 50, DampedStep(), "freeze", active_set=True)
    _same(fast, slow)
    q_bad = q.copy()
    q_bad[3] = np.nan  # a NaN row stays unconverged on both
    fast, slow = _both(monkeypatch, kernel, q_bad, target, 1e-9, 20, DampedStep(), "halving")
    _same(fast, slow)
    assert not fast.converged[3] and fast.converged[[0, 1, 2]].all()


def test_it_stays_off_where_it_cannot_serve(monkeypatch):
    from torch_manifold.solvers.compiled_solve import compiled_solve

    kernel = kernel_for(PANDA)
    q, target = _rows(PANDA, B=4)
    sp = resolve_space(PANDA, periodic=True).for_arrays(NumpyOps)
    call = lambda k=kernel, wrap=None, groups=(4, 4), x=q: compiled_solve(  # noqa: E731
        k, x, target, 1e-9, 10, DampedStep(), "freeze", wrap, groups, None)
    assert call() is not None and call(wrap=sp.wrap) is not None
    assert call(wrap=lambda x: x) is None  # a projection it cannot read
    assert call(groups=None) is None  # an enough test it cannot read
    assert call(k=kernel_for(PANDA, "torch"), x=torch.from_numpy(q)) is None
    assert call(x=q[:0]) is None
    monkeypatch.setenv("TORCH_MANIFOLD_NUMBA", "0")
    assert call() is None


def _same_samples(monkeypatch, make):
    served, compiled = [], least_squares.compiled_solve
    with monkeypatch.context() as m:
        m.setattr(least_squares, "compiled_solve", lambda *a, **k: served.append(compiled(*a, **k)) or served[-1])
        fast = make()
    assert any(r is not None for r in served)  # the compiled loop took the solves
    with monkeypatch.context() as m:
        _plain(m)
        slow = make()
    assert fast.q.shape == slow.q.shape
    torch.testing.assert_close(fast.q, slow.q, rtol=0, atol=1e-9)
    return fast


@pytest.mark.filterwarnings("ignore:random_ik_samples")
def test_traversals_and_random_ik_give_the_plain_loops_answers(monkeypatch):
    q0 = torch.tensor([[0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.6]], dtype=torch.float64)
    target = PANDA(q0)
    assert len(_same_samples(monkeypatch, lambda: tm.sample_manifold(PANDA, target, seed=0, step=0.5))) > 10
    assert len(_same_samples(monkeypatch, lambda: tm.random_ik_samples(PANDA, target, 20, seed=1))) >= 15
    arm = tm.PlanarArm((0.3, 0.25, 0.2))
    xy = torch.tensor([0.3, 0.4], dtype=torch.float64)
    _same_samples(monkeypatch, lambda: tm.sample_manifold(arm, xy, seed=0, step=0.5))
    _same_samples(monkeypatch, lambda: tm.random_ik_samples(arm, xy, 15, seed=1))
    ur5 = third_party("ur5")
    if ur5 is not None:
        other = ChainTask.from_urdf(ur5[0], base_link=ur5[1], end_link=ur5[2], kind="position")
        q = torch.tensor([[0.4, -1.2, 1.4, -0.8, 1.1, 0.3]], dtype=torch.float64)
        _same_samples(monkeypatch, lambda: tm.random_ik_samples(other, other(q), 12, seed=2))
