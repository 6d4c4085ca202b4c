"""Batched traversal of 1-D solution manifolds (``m = n - 1``): Newton-based and zigzag.

Every start configuration is traced in both directions at once, so ``G`` starts make a batch of
``2 G`` walkers (walker ``2 g + s``, side ``s = 0`` along ``+v``, ``s = 1`` along ``-v``). One
Python iteration advances all walkers by one step of length ``beta`` along their null direction
and projects them back (the paper's tangent update ``q~ = q_k + beta v_k``, ``q_{k+1} = Pi(q~)``):

* Newton: minimum-norm Gauss-Newton corrections ``dq = -J^+ r`` until ``||r|| <= tol``;
* zigzag: ``q_l = q_{l-1} + gamma d(q_{l-1})`` with ``d = -J^+ r`` until
  ``d(q_{l-1}) . d(q_l) < 0`` (the manifold was crossed) or ``||r|| <= tol``.

Each correction's task evaluation is batched with a speculative prediction of the next step
from the corrected iterate, made with the null direction of the iterate before the correction
(it differs from the sample's own tangent by O(|dq|) and is the reference that keeps the sign
continuous: ``v_k . v_{k-1} > 0`` always). If the iterate is accepted the next step starts from
that prediction without another evaluation, so a step costs one evaluation per correction.

A walker stops when its new sample comes within ``beta`` (periodic distance) of an earlier sample
of its own start (either side, except the samples within ``closure_skip`` steps along the path:
its own last few and, near the start, the partner's first few) - the loop has closed, or the two
sides have met. A walker also stops when it leaves the joint limits (``respect_limits``), when
its projection fails, or when the step budget runs out; the partner side keeps going, so an open
arc is covered in both directions from the start.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..tasks.base import TaskMap
from ._periodic import JointSpace
from .linalg import null_basis, step_and_null_direction, step_and_null_direction_svd

Tensor = torch.Tensor


@dataclass
class CurveTrace:
    """Raw output of :func:`trace_curves` (``G`` starts).

    Attributes:
        q: ``(N, n)`` samples; residual_norm: ``(N,)``; start: ``(N,)`` long start index ``g``.
        closed: ``(G,)`` bool, some walker of the start met earlier samples.
        budget_hit: ``(G,)`` bool, a walker was still moving when ``max_steps`` ran out.
        failed: ``(G,)`` long, walkers stopped by a failed projection.
        at_limit: ``(G,)`` long, walkers stopped by a joint limit.
        steps: Python iterations run.
    """

    q: Tensor
    residual_norm: Tensor
    start: Tensor
    closed: Tensor
    budget_hit: Tensor
    failed: Tensor
    at_limit: Tensor
    steps: int


def _directions(J: Tensor, r: Tensor, v_ref: Tensor, mu: float, inactive: Tensor) -> tuple[Tensor, Tensor]:
    d, v, ok = step_and_null_direction(J, r, v_ref)
    if not bool((ok | inactive).all()):  # rare: an active walker lost rank; redo bad rows with the SVD
        d2, v2 = step_and_null_direction_svd(torch.nan_to_num(J), torch.nan_to_num(r), v_ref, mu)
        okc = ok.unsqueeze(-1)
        d, v = torch.where(okc, d, d2), torch.where(okc, v, v2)
    return d, v


def trace_curves(
    task: TaskMap,
    q0: Tensor,
    target: Tensor,
    beta: float,
    method: str = "newton",
    tol: float = 1e-6,
    max_steps: int = 1000,
    newton_iter: int = 10,
    gamma: float = 1.2,
    zigzag_iter: int = 10,
    respect_limits: bool = False,
    closure_skip: int = 3,
    mu: float = 1e-3,
    space: JointSpace | None = None,
    predictor: str = "secant",
) -> CurveTrace:
    """Trace the 1-D manifolds through ``G`` starts, all in one batched loop.

    Args:
        task: task map with ``m = n - 1``.
        q0: ``(G, n)`` start configurations on the manifold (``||r|| <= tol``).
        target: ``(1 or G, value_dim)`` validated targets of the starts.
        beta: step length along the tangent (radians).
        method: ``"newton"`` or ``"zigzag"``.
        tol: projection tolerance on ``||r||``.
        max_steps: steps per walker (the budget).
        newton_iter: Gauss-Newton iterations allowed per step before the walker is stopped.
        gamma: zigzag overshoot gain (> 1).
        zigzag_iter: zigzag corrections allowed per step.
        respect_limits: stop a walker that leaves ``[task.lower, task.upper]``.
        closure_skip: samples within this many steps along the path never count for closure.
        mu: LM damping used by the singular-row fallback.
        space: which joints wrap (default: the task's ``periodic``).
        predictor: ``"tangent"`` (the paper's ``q + beta v_k``) or ``"secant"`` (default:
            ``q + beta (1.5 v_k - 0.5 v_{k-1})``, a second-order Adams-Bashforth step that follows
            the curvature, so the projection usually needs one Gauss-Newton iteration less).
    """
    G, n = q0.shape
    W = 2 * G
    dev, dt = q0.device, q0.dtype
    space = JointSpace(task.periodic) if space is None else space
    wrap = space.wrap
    secant = predictor == "secant"
    zigzag = method == "zigzag"
    beta2 = beta * beta

    tw = target if target.shape[0] == 1 else target.repeat_interleave(2, 0)
    r0, J0 = task._residual_and_jacobian(q0, target)
    v0 = null_basis(J0, 1)[..., 0]
    q = q0.repeat_interleave(2, 0)
    v = torch.stack((v0, -v0), 1).reshape(W, n)
    v_prev = v
    rn0 = torch.linalg.vector_norm(r0, dim=-1)

    cap = min(max_steps + 1, 64)
    H = q0.new_empty(G, 2, cap, n)
    Hrn = q0.new_empty(G, 2, cap)
    valid = torch.zeros(G, 2, cap, dtype=torch.bool, device=dev)
    H[:, :, 0] = q.view(G, 2, n)
    Hrn[:, :, 0] = rn0.unsqueeze(-1)
    valid[:, 0, 0] = True  # the start is stored once (side 0)

    active = torch.ones(W, dtype=torch.bool, device=dev)
    closed = torch.zeros(W, dtype=torch.bool, device=dev)
    at_limit = torch.zeros(W, dtype=torch.bool, device=dev)
    same_side = torch.eye(2, dtype=torch.bool, device=dev).unsqueeze(-1)  # (2, 2, 1)
    jidx = torch.arange(max_steps + 1, device=dev)
    lower, upper = task.lower, task.upper

    gain = float(gamma) if zigzag else 1.0
    max_iter = int(zigzag_iter) if zigzag else int(newton_iter)
    tw2 = tw if tw.shape[0] == 1 else torch.cat((tw, tw))

    def predict(q_from: Tensor, v_now: Tensor, v_before: Tensor) -> Tensor:
        if secant:
            return wrap(torch.add(q_from, v_now, alpha=1.5 * beta).add_(v_before, alpha=-0.5 * beta))
        return wrap(torch.add(q_from, v_now, alpha=beta))

    # Each Gauss-Newton / zigzag iteration evaluates, in ONE batched task call, the corrected
    # iterate (to test it) and a speculative next prediction from it (used if the iterate is
    # accepted), so a step costs one task evaluation per correction instead of one more.
    qt = predict(q, v, v_prev)
    r, J = task._residual_and_jacobian(qt, tw)
    k = 0
    for k in range(1, max_steps + 1):
        done = torch.zeros(W, dtype=torch.bool, device=dev) if zigzag else None
        d_prev = None
        spec = None
        inactive = ~active
        for it in range(max_iter + 1):
            rn = torch.linalg.vector_norm(r, dim=-1)
            if zigzag:  # the correction direction at every iterate decides whether the manifold was crossed
                d, vn = _directions(J, r, v, mu, inactive)
                now = rn <= tol
                if d_prev is not None:
                    now = now | ((d_prev * d).sum(-1) < 0)
                done = done | now
                if it == max_iter or bool((done | inactive).all()):
                    break
            else:  # Newton: test first, solve only if some walker still has to move
                done = rn <= tol
                if it == max_iter or bool((done | inactive).all()):
                    break
                d, vn = _directions(J, r, v, mu, inactive)
            q_c = torch.where(done.unsqueeze(-1), qt, qt + gain * d)
            q_s = predict(q_c, vn, v)
            R, JJ = task._residual_and_jacobian(torch.cat((q_c, q_s)), tw2)
            r, r_s, J, J_s = R[:W], R[W:], JJ[:W], JJ[W:]  # (slicing is cheaper than Tensor.split)
            qt = q_c
            spec = (q_s, r_s, J_s)
            if zigzag:
                d_prev = d
        if spec is None and not zigzag:  # accepted at the prediction: no direction was computed this step
            vn = _directions(J, r, v, mu, inactive)[1]
        accepted = done  # NaN never passes `rn <= tol` nor the crossing test
        qn = wrap(qt)
        accepted = accepted & active
        if respect_limits:
            inside = ((qn >= lower) & (qn <= upper)).all(-1)
            limit_now = accepted & ~inside
            accepted = accepted & inside
            at_limit |= limit_now
        else:
            limit_now = None

        # closure: the new sample against the stored samples of the same start (both sides)
        d2 = space.sqdist(qn.view(G, 2, 1, 1, n), H[:, :, :k].unsqueeze(1))  # (G, 2, 2, k)
        j = jidx[:k]
        eligible = torch.where(same_side, j <= k - closure_skip, j >= closure_skip - k)  # (2, 2, k)
        hit = ((d2 < beta2) & eligible & valid[:, :, :k].unsqueeze(1)).flatten(2).any(-1).view(W)
        closed_now = accepted & hit

        if k >= H.shape[2]:
            grow = min(H.shape[2], max_steps + 1 - H.shape[2])
            H = torch.cat((H, H.new_empty(G, 2, grow, n)), 2)
            Hrn = torch.cat((Hrn, Hrn.new_empty(G, 2, grow)), 2)
            valid = torch.cat((valid, valid.new_zeros(G, 2, grow)), 2)
        H[:, :, k] = qn.view(G, 2, n)
        Hrn[:, :, k] = rn.view(G, 2)
        valid[:, :, k] = accepted.view(G, 2)

        closed |= closed_now
        acc = accepted.unsqueeze(-1)
        q = torch.where(acc, qn, q)
        v_prev = v
        v = torch.where(acc, vn, v)
        active = accepted & ~closed_now
        if not bool(active.any()):
            break
        if spec is not None:
            qt, r, J = spec
        else:  # accepted at the prediction itself: evaluate the next prediction now
            qt = predict(q, v, v_prev)
            r, J = task._residual_and_jacobian(qt, tw)

    kk = k + 1
    # path order per start: side 1 reversed, then side 0 (the start sits between them)
    def along_path(x: Tensor) -> Tensor:
        return torch.cat((x[:, 1, :kk].flip(1), x[:, 0, :kk]), 1)

    mask = along_path(valid)
    start = torch.arange(G, device=dev).view(G, 1).expand(G, 2 * kk)
    return CurveTrace(
        q=along_path(H)[mask],
        residual_norm=along_path(Hrn)[mask],
        start=start[mask],
        closed=closed.view(G, 2).any(-1),
        budget_hit=active.view(G, 2).any(-1),
        failed=(~closed & ~active & ~at_limit).view(G, 2).sum(-1),  # stopped for no other reason
        at_limit=at_limit.view(G, 2).sum(-1),
        steps=k,
    )
