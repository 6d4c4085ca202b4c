"""The compiled twin of the tracer's steps: many steps of every walker in one machine-code call (numba, the
``[fast]`` extra). One plain step (:func:`torch_manifold.sampling.tracer.step`) is dozens of array calls around a
few microseconds of arithmetic per walker: on the Panda's pose manifold about 0.5 ms a step, against about 8 us here
(both walkers).

It serves when the run's kernel evaluates the task with the compiled array kernel (``Kernel.compiled``: the
position, orientation and pose kinds of a URDF chain and the planar arm, on float64 numpy arrays); otherwise every
step runs plain. It reads and writes the plain loop's own state (the walkers, the closure bank, the history), so
the two hand over at any step: when an active walker's bordered null-direction system is singular (the plain loop
then takes the SVD fallback) the compiled walk stops before that step and the plain step runs it. Tests hold the
samples, diagnostics and components of the two equal. With one start per group (the default) :meth:`CompiledWalk.trace`
runs the whole traversal compiled: the walkers' step 0, the steps and the assembly in path order (the start
direction comes in from the plain code); a run it cannot finish is traced plainly from the start.
``TORCH_MANIFOLD_NUMBA=0`` keeps it off.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..arrays import Array, Kernel, NumpyOps
from ..jit import lazy_loop, numba_available
from ..space import JointSpace
from .closure import ClosureBank, embedding_layout

_loop = lazy_loop("torch_manifold.compiled.walk", "walk_rows")
_first = lazy_loop("torch_manifold.compiled.walk", "first_step")
_paths = lazy_loop("torch_manifold.compiled.walk", "along_paths")
_FIRST_CHUNK = 64


def _copy(x: Array, dtype=np.float64) -> np.ndarray:
    return np.array(x, dtype=dtype, order="C")


def extended(x: np.ndarray, size: int, axis: int, most: int) -> np.ndarray:
    """``x`` with ``axis`` at least ``size`` long: when it grows, to twice its length or ``size`` if more, at most
    ``most`` (new entries zero)."""
    have = x.shape[axis]
    if have >= size:
        return x
    shape = list(x.shape)
    shape[axis] = min(max(size, 2 * have), most) - have
    return np.concatenate((x, np.zeros(shape, dtype=x.dtype)), axis)


class CompiledWalk:
    """The compiled steps of one run (built by :meth:`for_run`, which says whether it can serve)."""

    def __init__(self, task: tuple, opts: Any, space: JointSpace, P: int) -> None:
        self._task = task
        self._opts = opts
        step, rule, iters = opts.corrector()
        self._solver = (float(opts.tol), int(iters), float(step.damping), float(step.damping_floor), float(step.gain),
                        rule == "crossing", opts.method == "zigzag")
        self._wrap = (0 if space.none else 1 if space.mask is None else 2,
                      np.zeros(0, dtype=np.bool_) if space.mask is None else np.asarray(space.mask, dtype=np.bool_))
        limits = bool(opts.respect_limits) and space.enforces_limits
        self._limits = (limits, _copy(space.lower) if limits else np.zeros(0), _copy(space.upper) if limits
                        else np.zeros(0))
        self._P = P

    @classmethod
    def for_run(cls, kernel: Kernel, target: Array, opts: Any, space: JointSpace, P: int) -> CompiledWalk | None:
        """The compiled walk of a run with walkers' targets ``target (1 or W, value_dim)`` and ``P`` walkers per
        group, or None when it cannot serve (module docstring)."""
        step, rule, _ = opts.corrector()
        if kernel.compiled is None or rule not in ("freeze", "crossing") or step.max_step is not None \
                or not isinstance(target, np.ndarray) or not numba_available():
            return None
        args = kernel.compiled(target)
        if args is None:
            return None
        return cls((args.chain, args.position, args.orientation, args.readers, args.p_star, args.rows), opts, space, P)

    def trace(self, start: Array, v0: Array, rn0: Array, periodic: Array) -> tuple | None:
        """The whole traversal of one start per group, the plain code's setup and assembly compiled too (the walkers'
        step 0, the steps in growing chunks as :meth:`steps` runs them, the samples in path order): ``start (G, n)``,
        their start directions ``v0 (G, n)`` and residual norms ``rn0 (G,)``, ``periodic (n,)`` bool. Returns ``q (N,
        n)``, ``rn (N,)``, ``group (N,)``, per group ``closed``, ``budget_hit``, ``failed``, ``at_limit`` and the steps
        run, or None when an active walker's bordered null-direction system was singular (the plain trace then
        runs)."""
        opts = self._opts
        G, n = start.shape
        W, P, beta, secant = 2 * G, 2, float(opts.step), opts.predictor == "secant"
        per_idx, lin_idx, all_periodic, const = embedding_layout(NumpyOps, periodic)
        rows = self._chunk_end(0) + 1  # the bank and the histories hold steps 0 .. the first chunk's last
        q, v, q_pred, embT, sq, qh, rh, vh = _first()(_copy(start), _copy(v0), _copy(rn0), per_idx, lin_idx, const,
                                                      all_periodic, rows * P, rows, beta, secant)
        v_prev, active = v.copy(), np.ones(W, dtype=np.bool_)
        closed, at_limit, met = np.zeros(W, dtype=np.bool_), np.zeros(W, dtype=np.bool_), np.zeros((G, P, P), np.bool_)
        state, k, bailed = (q, v, v_prev, active, closed, at_limit, met), 0, False
        while k < opts.max_steps and not bailed and active.any():
            k_end = self._chunk_end(k)
            if qh.shape[0] <= k_end:  # the bank grows with the histories: P columns per row
                cols, most = (k_end + 1) * P, (opts.max_steps + 1) * P
                embT, sq = extended(embT, cols, -1, most), sq if all_periodic else extended(sq, cols, -1, most)
                qh, rh, vh = (extended(x, k_end + 1, 0, opts.max_steps + 1) for x in (qh, rh, vh))
            k, bailed = self._chunk(q_pred, state, (embT, sq, all_periodic, per_idx, lin_idx, const), k, k_end, P,
                                    (qh[k + 1:k_end + 1], rh[k + 1:k_end + 1], vh[k + 1:k_end + 1]))
        if bailed:
            return None
        return (*_paths()(qh, rh, vh, k, *self._wrap, closed, active, at_limit), k)

    def _chunk_end(self, k: int) -> int:
        """The last step of the chunk after step ``k`` (chunks double, so a long walk makes few calls)."""
        return min(self._opts.max_steps, k + max(_FIRST_CHUNK, k))

    def _chunk(self, q_pred: np.ndarray, state: Sequence[np.ndarray], bank: tuple, k: int, k_end: int, P: int,
               hist: tuple) -> tuple[int, bool]:
        """Steps ``k + 1 .. k_end`` (:func:`~torch_manifold.compiled.walk.walk_rows`): ``state`` the walkers'
        ``q, v, v_prev, active, closed, at_limit, met``, ``bank`` the closure bank's ``embT, sq, all_periodic, per_idx,
        lin_idx, const``, ``hist`` the histories' rows of those steps. Returns the last step done and whether the
        walk stopped for a singular bordered system."""
        opts = self._opts
        return _loop()(self._task, q_pred, *state, *bank, k, k_end, P, int(opts.closure_skip), float(opts.step),
                       opts.predictor == "secant", *self._solver, *self._wrap, *self._limits, *hist)

    def steps(self, w: Any, bank: ClosureBank, h: Any, q_pred: Array, k: int) -> tuple[int, Array]:
        """Walk on from step ``k`` (next predictions ``q_pred (W, n)``) until every walker has stopped, the budget is
        spent or a step must run plain; updates the walkers ``w``, the bank and the history ``h`` as the plain steps
        do. Returns the last step completed and the next predictions."""
        W, n = q_pred.shape
        q_pred = _copy(q_pred)
        state = [_copy(w.q), _copy(w.v), _copy(w.v_prev)] + [_copy(x, np.bool_) for x in
                                                               (w.active, w.closed, w.at_limit, w.met)]
        bailed = False
        while k < self._opts.max_steps and not bailed and bool(state[3].any()):
            k_end = self._chunk_end(k)
            bank.reserve(k_end)
            hist = np.empty((k_end - k, W, n)), np.empty((k_end - k, W)), np.zeros((k_end - k, W), dtype=np.bool_)
            sq = bank.sq if bank.sq is not None else np.zeros((1, 1, 0))
            done, bailed = self._chunk(q_pred, state, (bank.embT, sq, bank.sq is None, bank.per_idx, bank.lin_idx,
                                                       bank.const), k, k_end, self._P, hist)
            for hx, blocks in zip(hist, (h.q, h.rn, h.valid)):
                blocks.append(hx[: done - k])
            k = done
        w.q, w.v, w.v_prev, w.active, w.closed, w.at_limit, w.met = state
        return k, q_pred
