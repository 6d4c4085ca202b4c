"""The library's one least-squares loop for ``f(q) = p*``, with a pluggable step and acceptance rule.

Every iterative solve of a task equation (initial search, random IK, refinement, frontier projection,
the tracer's corrector) runs :func:`solve`. One iteration evaluates the task at the current rows, asks
the *step* for a displacement and the *rule* which rows take it and which are finished:

* step (:class:`DampedStep`): the Levenberg-Marquardt displacement ``-gain J^T (J J^T + lam I)^{-1} r``,
  ``lam = damping ||r||^2 + damping_floor``, clipped to ``max_step``. ``gain = 1`` is Gauss-Newton;
  ``gain > 1`` is the zigzag overshoot.
* rule:

  - ``"freeze"``: rows with ``||r|| <= tol`` are finished and frozen; the others always step;
  - ``"halving"``: a step that does not reduce ``||r||`` is not taken and the row's step scale halves (it
    doubles back, up to 1, after a success); finished at ``||r|| <= tol``;
  - ``"crossing"``: every step is taken; a row is finished at ``||r|| <= tol`` or at the first iterate whose
    step points against the previous one (``d_prev . d < 0``: the manifold was crossed, the zigzag test).

The loop ends when every row is finished (or an ``enough`` test on the finished mask says so, e.g.
:class:`FinishedInGroups`) or after ``max_iter`` steps. ``active_set=True`` evaluates only unfinished rows (worth
it for large batches where most rows finish early); otherwise rows are masked, which costs fewer ops on small
batches. Both give the same rows.

Where the task is a compiled array kernel (``Kernel.compiled``), the loop without a look-ahead runs as one
compiled call (:mod:`.compiled_solve`, numba), the loop below its reference twin.

Two hooks let a caller that needs more evaluations of the same task batch them into the loop's calls (the
tracer uses both; they never change the rows the loop returns): ``start=(r, J)`` at ``q`` skips the first
evaluation, and ``lookahead(q_try, J) -> (q_look, aux)`` names, for every trial, a second row evaluated in
the same task call (``J`` is the Jacobian the trial's step was taken from); the result's ``lookahead`` holds
the look-ahead rows of each row's final iterate.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from ..arrays import Array, namespace
from ..errors import ManifoldError
from .compiled_solve import compiled_solve
from .linalg import clamp_norm, damped_step

Tensor = Array  # torch tensors or numpy arrays (torch_manifold.arrays)

RULES = ("freeze", "halving", "crossing")


@dataclass(frozen=True)
class DampedStep:
    """The displacement of one iteration: ``-gain J^T (J J^T + lam I)^{-1} r``.

    ``lam = damping ||r||^2 + damping_floor``.

    Args:
        damping: factor of ``||r||^2`` in ``lam`` (Levenberg-Marquardt; vanishes at a solution).
        damping_floor: constant part of ``lam`` (keeps singular configurations solvable).
        max_step: largest joint-space norm of a displacement (``None``: unclipped).
        gain: ``1`` for Gauss-Newton, ``gamma > 1`` for the zigzag overshoot.
    """

    damping: float = 1e-3
    damping_floor: float = 1e-12
    max_step: float | None = None
    gain: float = 1.0

    def __call__(self, J: Tensor, r: Tensor) -> Tensor:
        """``J: (B, m, n)``, ``r: (B, m)`` -> displacement ``(B, n)``."""
        dq = damped_step(J, r, self.damping, self.damping_floor)
        if self.max_step is not None:
            dq = clamp_norm(dq, self.max_step)
        return dq if self.gain == 1.0 else dq * self.gain


@dataclass
class SolveResult:
    """Outcome of :func:`solve`.

    Attributes:
        q: ``(B, n)`` final configurations.
        residual: ``(B, m)`` task residual at ``q``.
        jacobian: ``(B, m, n)`` its Jacobian at ``q``.
        residual_norm: ``(B,)`` its norm.
        converged: ``(B,)`` bool, ``residual_norm <= tol`` (and finite).
        finished: ``(B,)`` bool, the rule's stopping test was met (``converged``, or crossed for ``"crossing"``).
        iterations: iterations run.
        start_residual_norm: ``(B,)`` ``||r||`` at the starting rows.
        lookahead: with a ``lookahead`` hook, ``(q, r, J, aux, valid)`` of the look-ahead row evaluated with each
            row's final iterate (``valid (B,)``: the final iterate came from a step, so it has one); ``None``
            when no iteration ran (every starting row was already finished).
    """

    q: Tensor
    residual: Tensor
    jacobian: Tensor
    residual_norm: Tensor
    converged: Tensor
    finished: Tensor
    iterations: int
    start_residual_norm: Tensor
    lookahead: tuple | None = None


def _identity(q: Tensor) -> Tensor:
    return q


def _all(finished: Tensor) -> bool:
    return bool(finished.all())


@dataclass(frozen=True)
class FinishedInGroups:
    """An ``enough`` test of :func:`solve`: every group of ``size`` consecutive rows has ``need`` finished rows
    (e.g. ``size`` guesses per target, ``need`` solutions of each). The compiled loop reads it as data."""

    size: int
    need: int

    def __call__(self, finished: Tensor) -> bool:
        counts = finished.reshape(-1, self.size).sum(1)
        return bool((counts >= self.need).all())


def _groups(enough: Callable[[Tensor], bool], rows: int) -> tuple[int, int] | None:
    """``(size, need)`` of the tests the compiled loop reads, None for any other."""
    if enough is _all:
        return rows, rows
    if isinstance(enough, FinishedInGroups) and enough.size >= 1 and rows % enough.size == 0:
        return enough.size, enough.need
    return None


def _rows(x: Tensor | None, idx: Tensor | None) -> Tensor | None:
    return x if x is None or idx is None else x[idx]


def solve(
    task: Any,
    q: Tensor,
    target: Tensor,
    tol: float,
    max_iter: int,
    step: DampedStep = DampedStep(),
    rule: str = "freeze",
    wrap: Callable[[Tensor], Tensor] | None = None,
    enough: Callable[[Tensor], bool] = _all,
    active_set: bool = False,
    start: tuple[Tensor, Tensor] | None = None,
    lookahead: Callable[[Tensor, Tensor], tuple[Tensor, Tensor]] | None = None,
) -> SolveResult:
    """Solve ``task.linearize(q, target)`` residuals to ``tol`` from every row of ``q`` at once (unchecked).

    Args:
        task: a :class:`~torch_manifold.TaskMap` (only its hot path ``linearize`` is called), or any object
            with ``linearize(q, target) -> (r, J)``, e.g. a :class:`~torch_manifold.arrays.Kernel` whose
            arrays are numpy (the whole loop then runs on numpy).
        q: ``(B, n)`` starting rows in the task's dtype and device (not modified).
        target: ``(1 or B, value_dim)`` from ``task.check_target``.
        tol: residual norm at which a row has converged.
        max_iter: most steps per row.
        step: the displacement (see :class:`DampedStep`).
        rule: ``"freeze"``, ``"halving"`` or ``"crossing"`` (module docstring).
        wrap: applied to every new iterate (e.g. ``JointSpace.wrap``); default none.
        enough: ``finished (B,) -> bool``, ends the loop early (default: every row finished).
        active_set: evaluate only unfinished rows.
        start: ``(r (B, m), J (B, m, n))`` already evaluated at ``q`` (the first evaluation is skipped).
        lookahead: ``(q_try (B, n), J (B, m, n)) -> (q_look (B, n), aux (B, k))``, evaluated with every trial in one
            task call (masked rows only, not with ``active_set``).
    """
    if rule not in RULES:
        raise ManifoldError(f"rule must be one of {RULES}, got {rule!r}")
    if lookahead is not None and active_set:
        raise ManifoldError("lookahead evaluations need the masked loop (active_set=False)")
    if lookahead is None:
        fast = compiled_solve(task, q, target, tol, max_iter, step, rule, wrap, _groups(enough, q.shape[0]), start)
        if fast is not None:
            return SolveResult(*fast)
    with namespace(q).quiet():
        return _loop(task, q, target, tol, max_iter, step, rule, _identity if wrap is None else wrap, enough,
                     active_set, start, lookahead)


def _evaluate(task, q: Tensor, t: Tensor, t_pair: Tensor, look: Tensor | None):
    """``r, J`` at ``q`` (targets ``t``) and, when ``look`` is given, at ``look`` too, in one task call
    (targets ``t_pair`` for both halves)."""
    if look is None:
        return task.linearize(q, t), None
    R, JJ = task.linearize(namespace(q).concat((q, look)), t_pair)
    B = q.shape[0]
    return (R[:B], JJ[:B]), (R[B:], JJ[B:])


def _loop(task, q, target, tol, max_iter, step, rule, wrap, enough, active_set, start=None,
          lookahead=None) -> SolveResult:
    """The loop of :func:`solve` on validated arguments."""
    per_row_target = target.shape[0] > 1
    # the look-ahead rows share their trial's targets: one array for every call (its preparation is cached)
    t_pair = namespace(q).concat((target, target)) if lookahead is not None and per_row_target else target
    r, J = task.linearize(q, target) if start is None else start
    st = _State(q, r, J, tol, step if rule == "crossing" else None, rule)
    rn0 = st.rn
    it = 0
    while it < max_iter and not enough(st.finished):
        it += 1
        if active_set:
            idx = st.xp.nonzero(~st.finished)
            d = step(st.J[idx], st.r[idx]) if st.d is None else st.d[idx]
            q_try = st.q[idx] + d if rule != "halving" else st.q[idx] + st.scale[idx][..., None] * d
            t = target[idx] if per_row_target else target
        else:
            idx = None
            d = step(st.J, st.r) if st.d is None else st.d
            q_try = st.q + d if rule != "halving" else st.q + st.scale[..., None] * d
            t = target
        q_try = wrap(q_try)
        look = None if lookahead is None else lookahead(q_try, st.J)
        (r_try, J_try), looked = _evaluate(task, q_try, t, t_pair, None if look is None else look[0])
        st.update(idx, rule, q_try, r_try, J_try, d, step, None if look is None else (look, looked))
    finite = st.xp.isfinite(st.rn)
    return SolveResult(st.q, st.r, st.J, st.rn, (st.rn <= tol) & finite, st.finished & finite, it, rn0,
                       st.lookahead_result())


class _State:
    """Rows of the loop: ``q, r, J, rn, finished, scale`` and, for the crossing rule, the last step ``d``."""

    def __init__(self, q: Tensor, r: Tensor, J: Tensor, tol: float, crossing_step: DampedStep | None,
                 rule: str) -> None:
        self.xp = xp = namespace(q)
        self.q, self.r, self.J = q, r, J
        self.rn = xp.norm(r)
        self.tol = tol
        self.finished = self.rn <= tol
        self.scale: Any = xp.zeros(self.rn.shape, self.rn) + 1.0 if rule == "halving" else None
        self.d = None if crossing_step is None else crossing_step(J, r)
        self.look: list | None = None  # [q, r, J, aux, valid] of the look-ahead rows of each row's iterate
        self._owned = False

    def lookahead_result(self) -> tuple | None:
        return None if self.look is None else tuple(self.look)

    def _update_look(self, take, look) -> None:
        """Keep the look-ahead rows of the trials that were taken (masked loop only)."""
        (q_look, aux), (r_look, J_look) = look
        xp = self.xp
        new = [q_look, r_look, J_look, aux, xp.flags(q_look.shape[:1], q_look, True)]
        if self.look is None:
            self.look = [q_look * 0.0, r_look * 0.0, J_look * 0.0, aux * 0.0, xp.flags(q_look.shape[:1], q_look)]
        if take is None:
            self.look = new
            return
        self.look = [xp.where(take.reshape(-1, *([1] * (a.ndim - 1))), a, b) for a, b in zip(new, self.look)]

    def update(self, idx: Tensor | None, rule: str, q: Tensor, r: Tensor, J: Tensor, d: Tensor,
               step: DampedStep, look=None) -> None:
        """Apply the rule to the trial rows ``idx`` (all rows when None) evaluated at ``q``; ``look`` holds the
        look-ahead rows evaluated with them (masked loop only)."""
        xp = self.xp
        rn = xp.norm(r)
        old_rn, old_scale = _rows(self.rn, idx), self.scale if idx is None or self.scale is None else self.scale[idx]
        d_try = None
        if rule == "freeze":
            take, stop = None, rn <= self.tol
        elif rule == "halving":
            take = xp.isfinite(rn) & (rn < old_rn)
            stop = take & (rn <= self.tol)
            self._set("scale", idx, xp.where(take, xp.clip(old_scale * 2.0, None, 1.0), old_scale * 0.5))
        else:
            d_try = step(J, r)
            take, stop = None, (rn <= self.tol) | ((d * d_try).sum(-1) < 0)
        if idx is None:  # masked rows: finished rows keep their values
            if take is not None:
                take = take & ~self.finished
            elif bool(self.finished.any()):
                take = ~self.finished
        if look is not None:
            self._update_look(take, look)
        if take is None:  # every trial row is taken
            self._take_all(idx, q, r, J, rn, d_try)
        else:
            t1 = take[..., None]
            self._set("q", idx, xp.where(t1, q, _rows(self.q, idx)))
            self._set("r", idx, xp.where(t1, r, _rows(self.r, idx)))
            self._set("J", idx, xp.where(t1[..., None], J, _rows(self.J, idx)))
            self._set("rn", idx, xp.where(take, rn, old_rn))
            if d_try is not None:
                self._set("d", idx, xp.where(t1, d_try, _rows(self.d, idx)))
        self._set("finished", idx, _rows(self.finished, idx) | stop)

    def _take_all(self, idx, q, r, J, rn, d) -> None:
        for name, value in (("q", q), ("r", r), ("J", J), ("rn", rn), ("d", d)):
            if value is not None:
                self._set(name, idx, value)

    def _set(self, name: str, idx: Tensor | None, value: Tensor) -> None:
        if idx is None:
            setattr(self, name, value)
            return
        if not self._owned:  # first in-place write: copy the caller's tensors once
            for key in ("q", "r", "J", "rn", "finished", "scale", "d"):
                t = getattr(self, key)
                if t is not None:
                    setattr(self, key, self.xp.copy(t))
            self._owned = True
        getattr(self, name)[idx] = value
