"""The compiled twin of :func:`torch_manifold.sampling.tracer.correct`: one traversal correction of every walker
in one machine-code call (numba, the ``[fast]`` extra), where the plain loop makes ~20 array calls per iteration.

It serves when the tracer's kernel evaluates the task with the compiled array kernel (``Kernel.compiled``: the
position, orientation and pose kinds of a URDF chain on float64 numpy arrays) and the corrector is the Newton
(``"freeze"``) or zigzag (``"crossing"``) step without a step clip; otherwise, and whenever an active walker's
bordered null-direction system is singular (the plain loop then takes the SVD fallback), ``correct`` runs the
masked :func:`~torch_manifold.solvers.solve` loop, its reference twin (tests hold the two equal to round-off).
``TORCH_MANIFOLD_NUMBA=0`` keeps it off.
"""
from __future__ import annotations

import numpy as np

from ..arrays import Array, Kernel
from ..jit import lazy_loop, numba_available
from ..solvers import DampedStep, SolveResult
from ..space import JointSpace

_loop = lazy_loop("torch_manifold.sampling._numba_corrector", "correct_rows")
_NO_START = np.zeros((0, 0)), np.zeros((0, 0, 0))


def compiled_correct(kernel: Kernel, q_pred: Array, target: Array, v: Array, active: Array, step: DampedStep,
                     rule: str, iterations: int, tol: float, space: JointSpace, beta: float, secant: bool,
                     start: tuple[Array, Array] | None = None) -> SolveResult | None:
    """The :class:`~torch_manifold.solvers.SolveResult` of ``tracer.correct`` (with its look-ahead rows) of
    ``q_pred (W, n)`` toward ``target (1 or W, value_dim)``, walker tangents ``v (W, n)`` and ``active (W,)``;
    None when the compiled loop cannot serve this call (module docstring)."""
    if kernel.compiled is None or rule not in ("freeze", "crossing") or step.max_step is not None \
            or not isinstance(q_pred, np.ndarray) or not numba_available():
        return None
    args = kernel.compiled(target)
    if args is None:
        return None
    mode = 0 if space.none else 1 if space.mask is None else 2
    mask = np.zeros(q_pred.shape[1], dtype=np.bool_) if space.mask is None else np.asarray(space.mask)
    r0, J0 = _NO_START if start is None else (np.ascontiguousarray(start[0]), np.ascontiguousarray(start[1]))
    out = _loop()(np.ascontiguousarray(q_pred, dtype=np.float64), r0, J0, start is not None, args.chain,
                  args.position, args.orientation, args.readers, args.p_star, args.rows, float(tol), int(iterations),
                  float(step.damping), float(step.damping_floor), float(step.gain), rule == "crossing", mode, mask,
                  np.ascontiguousarray(v, dtype=np.float64), np.ascontiguousarray(active, dtype=np.bool_),
                  bool(secant), float(beta))
    q, r, J, rn, finished, it, rn0, q_look, r_look, J_look, v_look, valid, ok = out
    if not ok:
        return None
    finite = np.isfinite(rn)
    look = None if it == 0 else (q_look, r_look, J_look, v_look, valid)
    return SolveResult(q, r, J, rn, (rn <= tol) & finite, finished & finite, int(it), rn0, look)
