"""The compiled twin of :func:`torch_manifold.solvers.solve` for the compiled array kernel: the whole loop in one
machine-code call (numba, the ``[fast]`` extra), where the plain loop makes ~20 array calls per iteration.

It serves a :class:`~torch_manifold.arrays.Kernel` whose ``compiled`` member describes the task (the position,
orientation and pose kinds of a URDF chain, a ``PlanarArm``), or a :class:`~torch_manifold.solvers.LimitAware` of
one with its space's ``constrain`` as the projection (the held columns zeroed in the machine code), on float64
numpy rows, without a look-ahead, when
the iterate projection is none, a ``JointSpace``'s ``wrap`` or ``constrain`` and the early stop is none or
:class:`~torch_manifold.solvers.least_squares.FinishedInGroups`; everything else runs the plain loop, its reference
twin (tests hold the two equal to round-off). ``TORCH_MANIFOLD_NUMBA=0`` keeps it off.
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..arrays import Kernel
from ..jit import lazy_loop, numba_available
from ..space import JointSpace
from .limits import LimitAware

_loop = lazy_loop("torch_manifold.compiled.solve", "solve_rows")
_RULES = {"freeze": 0, "halving": 1, "crossing": 2}
_NO_START = np.zeros((0, 0)), np.zeros((0, 0, 0))


def projection(wrap: Callable | None, n: int) -> tuple | None:
    """``(mode, mask, clip, lower, upper)`` of the compiled loops for ``wrap``: None (identity), a numpy
    ``JointSpace.wrap`` or ``JointSpace.constrain`` bound method; None for any other callable."""
    if wrap is None:
        return 0, np.zeros(n, dtype=np.bool_), False, np.zeros(n), np.zeros(n)
    space, func = getattr(wrap, "__self__", None), getattr(wrap, "__func__", None)
    if not isinstance(space, JointSpace) or func not in (JointSpace.wrap, JointSpace.constrain) \
            or not isinstance(space.periodic, np.ndarray):
        return None
    mode = 0 if space.none else 1 if space.mask is None else 2
    mask = np.zeros(n, dtype=np.bool_) if space.mask is None else np.asarray(space.mask, dtype=np.bool_)
    clip = func is JointSpace.constrain and space.limited is not None
    lower, upper = (np.asarray(space.lower, dtype=np.float64), np.asarray(space.upper, dtype=np.float64)) if clip \
        else (np.zeros(n), np.zeros(n))
    return mode, mask, clip, lower, upper


def compiled_solve(task: Any, q: Any, target: Any, tol: float, max_iter: int, step: Any, rule: str,
                   wrap: Callable | None, groups: tuple[int, int] | None, start: tuple | None) -> tuple | None:
    """The fields of ``solve``'s :class:`~torch_manifold.solvers.SolveResult` (``q, residual, jacobian,
    residual_norm, converged, finished, iterations, start_residual_norm``; arguments as there, ``groups``: ``(size,
    need)`` of the early stop, None for an ``enough`` test the loop cannot read) or None when the compiled loop
    cannot serve this call (module docstring)."""
    hold = isinstance(task, LimitAware)
    if hold:
        if getattr(wrap, "__self__", None) is not task.space or getattr(wrap, "__func__", None) is not \
                JointSpace.constrain:
            return None
        task = task.task
    if not isinstance(task, Kernel) or task.compiled is None or groups is None or rule not in _RULES \
            or not isinstance(q, np.ndarray) or q.dtype != np.float64 or q.ndim != 2 or q.shape[0] == 0 \
            or not numba_available():
        return None
    proj = projection(wrap, q.shape[1])
    if proj is None or (hold and not proj[2]):
        return None
    args = task.compiled(target)
    if args is None:
        return None
    r0, J0 = _NO_START if start is None else (np.ascontiguousarray(start[0]), np.ascontiguousarray(start[1]))
    max_step = -1.0 if step.max_step is None else float(step.max_step)
    q, r, J, rn, finished, it, rn0 = _loop()(
        np.ascontiguousarray(q), r0, J0, start is not None, args.chain, args.position, args.orientation,
        args.readers, args.p_star, args.rows, float(tol), int(max_iter), float(step.damping),
        float(step.damping_floor), max_step, float(step.gain), _RULES[rule], *proj, int(groups[0]), int(groups[1]),
        hold)
    finite = np.isfinite(rn)
    return q, r, J, rn, (rn <= tol) & finite, finished & finite, int(it), rn0
