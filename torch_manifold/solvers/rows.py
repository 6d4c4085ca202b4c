"""Minimum-norm Newton projection of a handful of rows on numpy, one row at a time (a fast-path kernel).

The planners project a few configurations at a time (the tracking of a family, one waypoint per target; short
densification rounds) with the minimum-norm Newton step ``dq = -J^T (J J^T + 1e-12 I)^{-1} r``, joints held at
an enforced limit kept out of the step. The batched loop (:func:`~torch_manifold.solvers.solve`, rule
``"freeze"``, on :class:`~torch_manifold.solvers.LimitAware` rows) is its reference twin: under the
freeze rule every row iterates on its own, so the same arithmetic can run row after row on ``(m, n)`` matrices,
without the batched loop's masks and selections, which cost several times the few microseconds of a 7-joint
Jacobian and a 6 x 6 solve. The tests hold the two equal to round-off.
"""
from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from ..arrays import solve_vector
from ..space import JointSpace

NEWTON_FLOOR = 1e-12
"""Constant damping of the undamped Newton step (``DampedStep(damping=0.0)``'s ``damping_floor``)."""

ROW_BY_ROW_MAX = 2
"""Largest batch the planners send row by row; beyond it the batched loop costs less (measured on the Panda pose
task with pinocchio, alternating in one process: 0.6x of the batched loop's time at one row, 0.8-0.9x at two,
1.2-1.4x at three)."""


def newton_rows(linearize: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]], q: np.ndarray,
                target: np.ndarray, tol: float, max_iter: int, space: JointSpace
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project float64 ``q: (B, n)`` onto ``f(q) = target`` (``(1 or B, value_dim)``) row by row.

    Args:
        linearize: ``(q (1, n), target (1, value_dim)) -> (r (1, m), J (1, m, n))`` on numpy arrays.
        tol, max_iter: a row stops at ``||r|| <= tol`` or after ``max_iter`` steps.
        space: the numpy joint space (:meth:`JointSpace.for_arrays`): every iterate is constrained by it, and a joint
            on an enforced limit whose full step points outward is held (its Jacobian column is zeroed).

    Returns ``q (B, n)``, ``||r|| (B,)`` at the final iterates and ``converged (B,)`` (``||r|| <= tol``, finite).
    """
    out, rn = np.empty_like(q), np.empty(q.shape[0])
    per_row = target.shape[0] > 1
    with np.errstate(all="ignore"):  # as the batched loop: a singular row becomes NaN silently
        for i in range(q.shape[0]):
            out[i], rn[i] = _newton_row(linearize, q[i:i + 1], target[i:i + 1] if per_row else target, tol,
                                        max_iter, space)
    return out, rn, (rn <= tol) & np.isfinite(rn)


def newton_step(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``-J^T (J J^T + 1e-12 I)^{-1} r`` of ``J: (m, n)``, ``r: (m,)`` -> ``(n,)``."""
    A = J @ J.T
    A.ravel()[::A.shape[0] + 1] += NEWTON_FLOOR  # a view of the fresh product's diagonal
    return -(J.T @ solve_vector(A, r))


def held_columns(J: np.ndarray, r: np.ndarray, x: np.ndarray, space: JointSpace) -> np.ndarray:
    """``J (m, n)`` with the columns of joints held at an enforced limit zeroed (LimitAware's rule at ``x (n,)``)."""
    at_lo, at_hi = x <= space.lower, x >= space.upper
    if not (at_lo | at_hi).any():
        return J
    dq = newton_step(J, r)
    held = (at_lo & (dq < 0)) | (at_hi & (dq > 0))
    return np.where(held[None, :], 0.0, J)


def _newton_row(linearize, x: Any, t: np.ndarray, tol: float, max_iter: int,
                space: JointSpace) -> tuple[np.ndarray, float]:
    """Final iterate ``(n,)`` and ``||r||`` of one row ``x: (1, n)`` (a NaN residual never stops before the cap)."""
    limits = space.enforces_limits
    r, J = (a[0] for a in linearize(x, t))
    rn, it = _norm(r), 0
    while it < max_iter and not rn <= tol:
        it += 1
        if limits:
            J = held_columns(J, r, x[0], space)
        x = space.constrain(x + newton_step(J, r))
        r, J = (a[0] for a in linearize(x, t))
        rn = _norm(r)
    return x[0], rn


def _norm(r: np.ndarray) -> float:
    return math.sqrt(r.dot(r))
