"""Batched traversal of 1-D solution manifolds (``m = n - 1``): predict, correct, close, join, assemble.

Every start configuration is walked in both directions at once, so ``G`` groups of ``S`` starts make
``W = 2 G S`` walkers (walker ``p = 2 s + side`` of its group; side 0 along ``+v``, side 1 along ``-v``).
One Python iteration advances every walker by one step:

1. *predict*: ``q~ = q_k + beta v_k`` (the paper's tangent step) or the secant
   ``q~ = q_k + beta (1.5 v_k - 0.5 v_{k-1})`` (a second-order Adams-Bashforth step that follows the
   curvature, so the corrector usually needs one iteration less);
2. *correct*: back onto the manifold with the shared solver (:func:`torch_manifold.solvers.solve`):
   Newton (minimum-norm Gauss-Newton ``-J^+ r`` to ``tol``, rule ``"freeze"``) or zigzag (the same step
   times ``gamma > 1`` until the step direction reverses, rule ``"crossing"``);
3. *tangent*: the unit null direction of the Jacobian the final correction was taken from (or at the new
   sample when the prediction needed no correction), sign-continuous (``v_{k+1} . v_k > 0``); every
   correction is evaluated in one task call with the next prediction made from it with that tangent, so
   an accepted sample usually comes with its next prediction already evaluated (one task call per step);
4. *close*: a walker stops when its new sample comes within ``beta`` of an eligible stored sample of its
   group (:class:`~torch_manifold.sampling.closure.ClosureBank`): the loop has closed or two walks met.
   It also stops when it leaves the joint limits (``respect_limits``), when its correction fails, or when
   the step budget runs out; the partner keeps going, so an open arc is covered in both directions.
5. *join* the walks of a group that met into components, and *assemble* the samples in path order.

Steps 1-4 are :func:`step`, written in the array vocabulary (torch or numpy); with the compiled array kernel they
run as one compiled call per run instead (:mod:`.compiled_walk`, held equal to :func:`step` by tests), and with one
start per group the walkers' setup and the assembly are compiled too (:func:`_trace_compiled`).
"""
from __future__ import annotations

from dataclasses import dataclass

from ..arrays import Array, Kernel
from ..solvers import DampedStep, solve
from ..solvers.linalg import null_direction, start_direction
from ..space import JointSpace
from .closure import ClosureBank
from .compiled_walk import CompiledWalk

METHODS = ("newton", "zigzag")
PREDICTORS = ("secant", "tangent")


@dataclass(frozen=True)
class TraceOptions:
    """Settings of one traversal (validated by :func:`~torch_manifold.sample_manifold`).

    Attributes:
        step: the tangent step ``beta`` (radians).
        method: ``"newton"`` or ``"zigzag"``.
        tol: residual norm a Newton correction must reach (and a zigzag correction may stop at).
        max_steps: steps per walker (the budget).
        newton_iter: Gauss-Newton corrections per step before the walker is stopped as failed.
        gamma: zigzag overshoot gain (``1 < gamma < 2``).
        zigzag_iter: zigzag corrections per step.
        respect_limits: stop a walker that leaves the enforced joint limits of the run's space.
        closure_skip: samples within this many steps along the path never count for closure.
        predictor: ``"secant"`` or ``"tangent"``.
        damping: Levenberg-Marquardt damping of the k-D frontier's projection (the 1-D corrector is undamped).
    """

    step: float
    method: str = "newton"
    tol: float = 1e-6
    max_steps: int = 1000
    newton_iter: int = 10
    gamma: float = 1.05
    zigzag_iter: int = 10
    respect_limits: bool = False
    closure_skip: int = 3
    predictor: str = "secant"
    damping: float = 1e-3

    def corrector(self) -> tuple[DampedStep, str, int]:
        """The solver step, rule and iteration budget of the *correct* stage."""
        if self.method == "zigzag":
            return DampedStep(damping=0.0, gain=self.gamma), "crossing", self.zigzag_iter
        return DampedStep(damping=0.0), "freeze", self.newton_iter


@dataclass
class CurveTrace:
    """Raw output of :func:`trace_curves` (``G`` groups), in the kernel's arrays.

    Attributes:
        q: ``(N, n)`` samples in path order per start; residual_norm: ``(N,)``; start: ``(N,)`` group index.
        piece: ``(N,)`` component of the sample within its group (``0 .. n_pieces[g] - 1``).
        n_pieces: ``(G,)`` components traced in each group (walks that met are one).
        closed: ``(G,)`` some walker of the group met earlier samples.
        budget_hit: ``(G,)`` a walker was still moving when ``max_steps`` ran out.
        failed: ``(G,)`` walkers stopped by a failed correction.
        at_limit: ``(G,)`` walkers stopped by a joint limit.
        conditioning: ``(G,)`` smallest ``sigma_min / sigma_max`` of the Jacobian over the group's starts.
        steps: Python iterations run.
    """

    q: Array
    residual_norm: Array
    start: Array
    piece: Array
    n_pieces: Array
    closed: Array
    budget_hit: Array
    failed: Array
    at_limit: Array
    conditioning: Array
    steps: int


class _Walkers:
    """State of every walker: sample ``q``, tangents ``v`` / ``v_prev`` and why it stopped (arrays of the kernel)."""

    def __init__(self, kernel: Kernel, q0: Array, target: Array, use: Array) -> None:
        xp = kernel.xp
        G, S, n = q0.shape
        self.xp, self.G, self.P = xp, G, 2 * S
        start = q0.reshape(G * S, n)
        t0 = target if target.shape[0] == 1 else xp.repeat(target, S, 0)
        r0, J0 = kernel.linearize(start, t0)
        v0, self.conditioning = start_direction(J0)
        self.q = xp.repeat(start, 2, 0)
        self.v = xp.stack((v0, -v0), 1).reshape(-1, n)
        self.v_prev = self.v
        self.rn0 = xp.repeat(xp.norm(r0), 2, 0)
        self.target = target if target.shape[0] == 1 else xp.repeat(target, self.P, 0)
        self.used = xp.repeat(use, 2, 1).reshape(-1)
        self.active = xp.copy(self.used)
        W = self.q.shape[0]
        self.closed = xp.flags((W,), q0)
        self.at_limit = xp.flags((W,), q0)
        self.met = xp.flags((G, self.P, self.P), q0)


def predict_from(q: Array, v: Array, v_prev: Array, opts: TraceOptions) -> Array:
    """The next iterate predicted from samples ``q (W, n)`` with tangents ``v`` (and ``v_prev`` for the secant)."""
    if opts.predictor == "secant":
        return q + (1.5 * opts.step) * v - (0.5 * opts.step) * v_prev
    return q + opts.step * v


def predict(w: _Walkers, opts: TraceOptions) -> Array:
    """The predicted iterate of every walker ``(W, n)``."""
    return predict_from(w.q, w.v, w.v_prev, opts)


def correct(kernel: Kernel, q_pred: Array, w: _Walkers, opts: TraceOptions, space: JointSpace, start=None):
    """Project the predictions back onto the manifold; only active walkers decide when to stop.

    Every correction is evaluated together with the prediction of the *next* step from it (the solver's
    look-ahead): the tangent there is the null direction of the Jacobian the correction was taken from, so
    an accepted sample comes with its next prediction already evaluated. ``start``: ``(r, J)`` at ``q_pred``.
    """
    step, rule, iters = opts.corrector()
    inactive = ~w.active
    v_now = w.v

    def lookahead(q_try, J_before):
        v_next = null_direction(J_before, v_now, w.active)
        return predict_from(q_try, v_next, v_now, opts), v_next

    return solve(kernel, q_pred, w.target, opts.tol, iters, step, rule, wrap=space.wrap,
                 enough=lambda finished: bool((finished | inactive).all()), start=start, lookahead=lookahead)


def advance(w: _Walkers, res, opts: TraceOptions):
    """New tangents and the next predictions ``(q, start)`` after a step: from the look-ahead rows when every
    active walker has one (no further evaluation), else from the null direction at the new samples (a
    correction that needed no iteration has no look-ahead: its prediction was already a sample)."""
    look = res.lookahead
    if look is not None and bool((look[4] | ~w.active).all()):
        q_look, r_look, J_look, v_look, _ = look
        w.v_prev, w.v = w.v, v_look
        w.q = res.q
        return q_look, (r_look, J_look)
    v_new = null_direction(res.jacobian, w.v, w.active)
    if look is not None:
        v_new = w.xp.where(look[4][..., None], look[3], v_new)
    w.v_prev, w.v = w.v, v_new
    w.q = res.q
    return predict(w, opts), None


def accept(w: _Walkers, res, opts: TraceOptions, space: JointSpace) -> Array:
    """Walkers whose new sample is kept ``(W,)``; those that left the enforced joint limits are marked.

    A zigzag correction must end nearer the manifold than its prediction (an overshoot that grows the
    residual is a failed step, not a sample).
    """
    ok = w.active & res.finished  # NaN rows are never finished
    if opts.method == "zigzag":
        ok = ok & (res.residual_norm <= res.start_residual_norm)
    if opts.respect_limits:
        inside = space.inside(res.q)
        w.at_limit |= ok & ~inside
        ok = ok & inside
    return ok


def close(bank: ClosureBank, w: _Walkers, emb: Array, k: int, accepted: Array, beta: float) -> Array:
    """Walkers whose accepted sample of step ``k`` closes ``(W,)``; records which walks met."""
    hits = bank.hits(emb, k, beta)  # (G, P, k, P)
    if not bool(hits.any()):  # most steps: one reduction over everything is far cheaper than one over the steps
        return w.xp.flags(accepted.shape, accepted)
    pair = hits.any(2) & accepted.reshape(w.G, w.P, 1)
    w.met |= pair
    return pair.any(-1).reshape(-1)


def join_components(w: _Walkers) -> tuple[Array, Array]:
    """Component of each walker within its group ``(G, P)`` and components per group ``(G,)``."""
    xp, G, P = w.xp, w.G, w.P
    p = xp.arange(P, w.q)
    if P == 2:  # one start per group: its two walks are one component (the closure below gives the same)
        count = xp.astype_like(w.used.reshape(G, P)[:, 0], p)
        return xp.repeat(count[:, None] - 1, 2, 1), count
    pairs = (p[:, None] == p[None, :]) | ((p[:, None] ^ 1) == p[None, :])  # same start: connected
    reach = xp.astype_like(w.met | xp.mT(w.met) | pairs, w.q)
    for _ in range(max(1, (P - 1).bit_length())):  # transitive closure by repeated squaring
        reach = xp.astype_like((reach @ reach) > 0, w.q)
    label = xp.argmax(reach, -1)  # lowest connected walker
    root = (label == p) & w.used.reshape(G, P)
    rank = xp.cumsum(xp.astype_like(root, label), -1) - 1
    return xp.take(rank, label, 1), root.sum(-1)


@dataclass
class _History:
    """Samples ``(k_i, W, n)``, residual norms ``(k_i, W)`` and validity ``(k_i, W)`` of the steps, one block per
    stretch of steps (a plain step adds a block of one, the compiled walk one per call)."""

    q: list
    rn: list
    valid: list


def assemble(h: _History, w: _Walkers, steps: int, space: JointSpace) -> CurveTrace:
    """Samples in path order per start (side 1 reversed, then side 0) and the per-group diagnostics."""
    xp, G, P = w.xp, w.G, w.P
    S = P // 2

    def along_path(blocks):  # [(k_i, W, ...)] -> (G, S, 2 kk, ...)
        x = xp.swapaxes(blocks[0] if len(blocks) == 1 else xp.concat(blocks), 0, 1)
        x = x.reshape(G, S, 2, *x.shape[1:])
        return xp.concat((xp.flip(x[:, :, 1], 2), x[:, :, 0]), 2)

    mask = along_path(h.valid)
    piece_w, n_pieces = join_components(w)
    kk = mask.shape[-1]  # 2 x the steps stored
    start = xp.repeat(xp.repeat(xp.arange(G, w.q).reshape(G, 1, 1), S, 1), kk, 2)
    piece = xp.repeat(piece_w.reshape(G, S, 2)[:, :, :1], kk, 2)
    closed, active = w.closed.reshape(G, P), w.active.reshape(G, P)
    failed = ~w.closed & ~w.active & ~w.at_limit & w.used
    conditioning = xp.amin(xp.where(w.used.reshape(G, S, 2)[:, :, 0], w.conditioning.reshape(G, S), 1.0), -1)
    return CurveTrace(q=space.for_arrays(xp).wrap(along_path(h.q)[mask]), residual_norm=along_path(h.rn)[mask],
                      start=start[mask], piece=piece[mask], n_pieces=n_pieces, closed=closed.any(-1),
                      budget_hit=active.any(-1), failed=failed.reshape(G, P).sum(-1),
                      at_limit=w.at_limit.reshape(G, P).sum(-1), conditioning=conditioning, steps=steps)


def trace_curves(kernel: Kernel, q0: Array, target: Array, opts: TraceOptions, space: JointSpace,
                 start_mask: Array | None = None) -> CurveTrace:
    """Trace the 1-D manifolds through ``G`` groups of starts in one batched loop (module docstring).

    Args:
        kernel: the task's residual-and-Jacobian kernel (:func:`torch_manifold.arrays.kernel_for`); the loop runs
            in its array type (numpy on the small-batch fast path).
        q0: ``(G, n)`` or ``(G, S, n)`` starts on the manifold; the ``S`` starts of a group share a target and
            close on each other's samples, so starts spread over a loop cut the steps about ``S``-fold.
        target: ``(1 or G, value_dim)`` validated targets.
        opts: the traversal settings.
        space: which joints wrap and which limits are enforced.
        start_mask: ``(G, S)`` bool, starts to use (the others are padding and never walk).

    Every array (in and out) is of the kernel's type.
    """
    xp = kernel.xp
    q0 = q0[:, None] if q0.ndim == 2 else q0
    G, S, n = q0.shape
    sp = space.for_arrays(xp)
    if S == 1 and start_mask is None:
        traced = _trace_compiled(kernel, q0[:, 0], target, opts, sp)
        if traced is not None:
            return traced
    use = xp.flags((G, S), q0, True) if start_mask is None else start_mask
    w = _Walkers(kernel, q0, target, use)
    bank = ClosureBank(xp, sp.periodic, G, w.P, opts.max_steps, opts.closure_skip, w.q)
    first = xp.flags((G, w.P), w.q)
    first[:, 0::2] = w.used.reshape(G, w.P)[:, 0::2]  # each start is stored once (side 0)
    h = _History([w.q[None]], [w.rn0[None]], [first.reshape(1, -1)])
    bank.store(0, bank.embed(w.q.reshape(G, w.P, n)), first)
    with xp.quiet():
        k = _walk(kernel, w, bank, h, opts, sp, G, n)
    return assemble(h, w, k, space)


def _trace_compiled(kernel: Kernel, start: Array, target: Array, opts: TraceOptions,
                    sp: JointSpace) -> CurveTrace | None:
    """One start per group ``start (G, n)`` traced by the compiled walk with the walkers' setup and the assembly
    compiled too (:meth:`CompiledWalk.trace`); None when the compiled walk cannot serve or must hand a step to the plain
    one (the plain trace then runs, with the same samples)."""
    xp = kernel.xp
    fast = CompiledWalk.for_run(kernel, target if target.shape[0] == 1 else xp.repeat(target, 2, 0), opts, sp, 2)
    if fast is None:
        return None
    r0, J0 = kernel.linearize(start, target)
    v0, conditioning = start_direction(J0)
    out = fast.trace(start, v0, xp.norm(r0), sp.periodic)
    if out is None:
        return None
    q, rn, group, closed, budget_hit, failed, at_limit, steps = out
    return CurveTrace(q=q, residual_norm=rn, start=group, piece=xp.indices(group.shape, q),
                      n_pieces=xp.indices(closed.shape, q) + 1, closed=closed, budget_hit=budget_hit, failed=failed,
                      at_limit=at_limit, conditioning=conditioning, steps=steps)


def _walk(kernel: Kernel, w: _Walkers, bank: ClosureBank, h: _History, opts: TraceOptions, sp: JointSpace,
          G: int, n: int) -> int:
    """Advance every walker until all have stopped or the budget is spent; the steps taken.

    With the compiled array kernel the steps run as one compiled call (:mod:`.compiled_walk`), :func:`step` its
    twin; a step the compiled walk leaves (a singular bordered system) runs plain and the compiled walk goes on.
    """
    k = 0
    q_pred, start = predict(w, opts), None
    fast = CompiledWalk.for_run(kernel, w.target, opts, sp, w.P)
    while k < opts.max_steps and bool(w.active.any()):
        if fast is not None:
            k, q_pred = fast.steps(w, bank, h, q_pred, k)
            start = None  # the plain step evaluates the predictions itself
            if k >= opts.max_steps or not bool(w.active.any()):
                break
        k += 1
        q_pred, start = step(kernel, w, bank, h, k, q_pred, start, opts, sp)
    return k


def step(kernel: Kernel, w: _Walkers, bank: ClosureBank, h: _History, k: int, q_pred: Array, start,
         opts: TraceOptions, sp: JointSpace):
    """Step ``k`` of every walker from its predictions ``q_pred (W, n)`` (``start``: ``(r, J)`` there, or None):
    correct, accept, close, store; returns the next predictions and their evaluation (or None)."""
    res = correct(kernel, q_pred, w, opts, sp, start)
    ok = accept(w, res, opts, sp)
    emb = bank.embed(res.q.reshape(w.G, w.P, -1))
    closes = close(bank, w, emb, k, ok, opts.step)
    bank.store(k, emb, ok.reshape(w.G, w.P))
    h.q.append(res.q[None])
    h.rn.append(res.residual_norm[None])
    h.valid.append(ok[None])
    w.closed |= closes
    w.active = ok & ~closes
    if not bool(w.active.any()):
        return q_pred, None
    return advance(w, res, opts)
