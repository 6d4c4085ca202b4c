"""The row-by-row Newton projection (``solvers.rows``) against its reference twin, the batched solver loop.

``newton_rows`` must give the rows ``solve(LimitAware(kernel, space), ..., DampedStep(damping=0), "freeze",
wrap=space.constrain)`` gives: on the Panda pose task from near and far starts, with joints sitting on their
limits (where the held columns decide the step), for a target no row reaches (the iteration cap), and on a
planar arm with wrapped joints; ``project_rows`` sends small batches to it and larger ones to the loop.
"""
import numpy as np
import pytest
import torch
from _line_rows import rows_near_the_line_family

import torch_manifold as tm
from torch_manifold.arrays import NumpyOps, kernel_for
from torch_manifold.planning import densify
from torch_manifold.solvers import DampedStep, rows, solve
from torch_manifold.space import resolve_space

PANDA = tm.robots.load("panda", kind="pose")


@pytest.fixture(autouse=True)
def plain_numpy(monkeypatch):
    """Both twins on numpy's own linear algebra: the compiled damped step (numba) rounds differently, and far from
    a solution the iterates here carry round-off for several steps (it has its own equivalence tests)."""
    monkeypatch.setenv("TORCH_MANIFOLD_NUMBA", "0")


def _reference(task, q, target, tol, max_iter, space):
    kernel = kernel_for(task)
    xspace = space.for_arrays(kernel.xp)
    solver_task = densify.LimitAware(kernel, xspace) if space.enforces_limits else kernel
    res = solve(solver_task, q, target, tol, max_iter, DampedStep(damping=0.0), rule="freeze", wrap=xspace.constrain)
    return res.q, res.residual_norm


def _assert_twins(task, q, target, tol, max_iter, space):
    kernel = kernel_for(task)
    assert kernel.xp is NumpyOps
    q, target = space.constrain(q).numpy(), target.numpy()
    q_ref, rn_ref = _reference(task, q, target, tol, max_iter, space)
    q_row, rn_row, ok = rows.newton_rows(kernel.linearize, q, target, tol, max_iter, space.for_arrays(NumpyOps))
    np.testing.assert_array_equal(ok, rn_ref <= tol)
    np.testing.assert_allclose(q_row, q_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rn_row, rn_ref, rtol=1e-9, atol=1e-15)
    return q_row, rn_row


def _panda_rows():
    return rows_near_the_line_family(PANDA)


def test_row_by_row_projection_equals_the_batched_loop_at_the_joint_limits():
    q, fam, space = _panda_rows()
    lower, upper = space.lower, space.upper
    on_limit = ((q <= lower) | (q >= upper)).any(-1)
    assert int(on_limit.sum()) >= 3  # the held columns are exercised
    q_row, rn_row = _assert_twins(PANDA, q, fam, 1e-8, 25, space)
    assert float(rn_row.max()) <= 1e-8 and bool(space.inside(torch.from_numpy(q_row)).all())


def test_row_by_row_projection_equals_the_batched_loop_from_far_and_for_an_unreachable_target():
    space = resolve_space(PANDA)
    g = torch.Generator().manual_seed(1)
    q = space.lower + (space.upper - space.lower) * torch.rand(6, 7, generator=g, dtype=torch.float64)
    reach = PANDA.check_target(PANDA(q.flip(0)))  # each row aims at another row's pose
    _assert_twins(PANDA, q, reach, 1e-10, 25, space)
    far = PANDA.check_target(PANDA.pose_target(torch.tensor([3.0, 0.0, 0.5]), torch.eye(3)))
    q_row, rn_row = _assert_twins(PANDA, q[:2], far, 1e-8, 7, space)  # every row runs to the cap
    assert bool((rn_row > 1.0).all())


def test_row_by_row_projection_wraps_periodic_joints_like_the_loop():
    arm = tm.PlanarArm((0.3, 0.25, 0.2), backend="auto")
    space = resolve_space(arm, periodic=True)
    g = torch.Generator().manual_seed(2)
    q = (torch.rand(5, 3, generator=g, dtype=torch.float64) * 2 - 1) * 3.1
    target = arm.check_target(torch.tensor([0.3, 0.4], dtype=torch.float64))
    q_row, rn_row = _assert_twins(arm, q, target, 1e-10, 25, space)
    assert float(np.abs(q_row).max()) <= np.pi


def test_project_rows_sends_small_batches_row_by_row(monkeypatch):
    q, fam, space = _panda_rows()
    calls = []
    real = rows.newton_rows
    monkeypatch.setattr(rows, "newton_rows", lambda *a: calls.append(a[1].shape[0]) or real(*a))
    for B in (1, rows.ROW_BY_ROW_MAX, rows.ROW_BY_ROW_MAX + 1):
        p, rn, ok = densify.project_rows(PANDA, q[:B], fam[:B], 1e-8, space)
        assert p.shape == (B, 7) and ok.dtype == torch.bool and bool(ok.all())
        assert float(PANDA.residual(p, fam[:B]).norm(dim=-1).max()) <= 1e-8
    assert calls == [1, rows.ROW_BY_ROW_MAX]


def test_newton_step_is_the_minimum_norm_solution():
    g = torch.Generator().manual_seed(3)
    J = torch.randn(6, 7, generator=g, dtype=torch.float64).numpy()
    r = torch.randn(6, generator=g, dtype=torch.float64).numpy()
    np.testing.assert_allclose(rows.newton_step(J, r), -np.linalg.pinv(J) @ r, rtol=0, atol=1e-10)


@pytest.mark.parametrize("B", [0, 1])
def test_empty_and_single_batches_keep_their_shapes(B):
    q, fam, space = _panda_rows()
    out, rn, ok = rows.newton_rows(kernel_for(PANDA).linearize, q[:B].numpy(), fam[:1].numpy(), 1e-8, 25,
                               space.for_arrays(NumpyOps))
    assert out.shape == (B, 7) and rn.shape == ok.shape == (B,)
