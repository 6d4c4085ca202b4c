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

A walker stops when its new sample comes within ``beta`` (periodic distance, in its chordal form
``sum 4 sin^2(dq / 2)`` on wrapped joints so that one batched matmul tests all stored samples) of an earlier sample
of its own start (either side, except the samples within ``closure_skip`` steps along the path:
its own last few and, near the start, the partner's first few) - the loop has closed, or the two
sides have met. A walker also stops when it leaves the joint limits (``respect_limits``), when
its projection fails, or when the step budget runs out; the partner side keeps going, so an open
arc is covered in both directions from the start.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..space import JointSpace
from ..tasks.base import TaskMap
from ..solvers.linalg import null_basis, step_and_null_direction, step_and_null_direction_svd

Tensor = torch.Tensor


@dataclass
class CurveTrace:
    """Raw output of :func:`trace_curves` (``G`` starts).

    Attributes:
        q: ``(N, n)`` samples; residual_norm: ``(N,)``; start: ``(N,)`` long group index ``g``.
        piece: ``(N,)`` long component of the sample within its group (``0 .. n_pieces[g] - 1``).
        n_pieces: ``(G,)`` long, components traced in each group (walks that met are one).
        closed: ``(G,)`` bool, some walker of the start met earlier samples.
        budget_hit: ``(G,)`` bool, a walker was still moving when ``max_steps`` ran out.
        failed: ``(G,)`` long, walkers stopped by a failed projection.
        at_limit: ``(G,)`` long, walkers stopped by a joint limit.
        steps: Python iterations run.
    """

    q: Tensor
    residual_norm: Tensor
    start: Tensor
    piece: Tensor
    n_pieces: Tensor
    closed: Tensor
    budget_hit: Tensor
    failed: Tensor
    at_limit: Tensor
    steps: int


class _ClosureBank:
    """Stored samples of every walker, embedded for fast closure tests.

    Periodic joints are embedded as ``(cos q, sin q)`` and the others kept as they are, so
    ``|e(a) - e(b)|^2 = sum_periodic 4 sin^2(dq / 2) + sum_other dq^2``: the chordal form of the
    wrapped distance (equal to it to within ``dq^2 / 12`` relative, i.e. 2% at 0.5 rad, never
    larger). All squared distances of the new samples to the stored ones then come from one
    batched matmul. Layout ``(G, E, step * P + walker)`` (transposed, so a step prefix is one
    slice); samples that are not valid are stored as NaN, which never tests as close.
    """

    def __init__(self, space: JointSpace, G: int, P: int, cap: int, n: int, dtype, device) -> None:
        per = space.periodic.to(device)
        self.per_idx = per.nonzero().squeeze(-1)
        self.lin_idx = (~per).nonzero().squeeze(-1)
        self.all_periodic = space.all
        self.const = 2.0 * float(per.sum())  # |e|^2 over the periodic part
        E = 2 * self.per_idx.numel() + self.lin_idx.numel()
        self.G, self.P, self.E = G, P, E
        self.embT = torch.empty(G, E, cap * P, dtype=dtype, device=device)
        self.sq = None if self.all_periodic else torch.empty(G, 1, cap * P, dtype=dtype, device=device)
        self.nan = torch.tensor(float("nan"), dtype=dtype, device=device)

    def embed(self, q: Tensor) -> Tensor:
        if self.all_periodic:
            return torch.cat((torch.cos(q), torch.sin(q)), -1)
        qp, ql = q.index_select(-1, self.per_idx), q.index_select(-1, self.lin_idx)
        return torch.cat((torch.cos(qp), torch.sin(qp), ql), -1)

    def _lin_sq(self, e: Tensor) -> Tensor:  # |e|^2 of the non-periodic part, plus the periodic constant
        lin = e[..., 2 * self.per_idx.numel():]
        return (lin * lin).sum(-1) + 0.5 * self.const

    def store(self, k: int, e: Tensor, valid: Tensor | None) -> None:
        """Store embedded samples ``e = embed(q): (G, P, E)`` as step ``k``; ``valid: (G, P, 1)`` or None (all)."""
        if valid is not None:
            e = torch.where(valid, e, self.nan)
        cols = slice(k * self.P, (k + 1) * self.P)
        self.embT[:, :, cols] = e.mT
        if self.sq is not None:
            self.sq[:, 0, cols] = self._lin_sq(e)

    def grow(self, extra: int) -> None:
        self.embT = torch.cat((self.embT, self.embT.new_empty(self.G, self.E, extra * self.P)), -1)
        if self.sq is not None:
            self.sq = torch.cat((self.sq, self.sq.new_empty(self.G, 1, extra * self.P)), -1)

    def close(self, e: Tensor, k: int, beta2: float) -> Tensor:
        """Which of the first ``k`` stored steps are within ``sqrt(beta2)`` of ``e: (G, P, E)`` -> ``(G, P, k P)`` bool."""
        dots = torch.bmm(e, self.embT[:, :, : k * self.P])  # (G, P, k P)
        if self.sq is None:  # |e|^2 = const for every sample: d^2 = const - 2 e.e' < beta^2
            return dots > 0.5 * (self.const - beta2)
        d2 = (self._lin_sq(e).unsqueeze(-1) + self.sq[:, :, : k * self.P]).sub_(dots, alpha=2.0)
        return d2 < beta2


def _directions(J: Tensor, r: Tensor, v_ref: Tensor, mu: float, inactive: Tensor | None) -> tuple[Tensor, Tensor]:
    """Correction and null direction of every walker; ``inactive`` is None when all walkers are active."""
    d, v, ok = step_and_null_direction(J, r, v_ref)
    if not bool((ok if inactive is None else ok | inactive).all()):  # rare: an active walker lost rank; redo with the SVD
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
    gamma: float = 1.05,
    zigzag_iter: int = 10,
    respect_limits: bool = False,
    closure_skip: int = 3,
    mu: float = 1e-3,
    space: JointSpace | None = None,
    predictor: str = "secant",
    start_mask: Tensor | None = None,
) -> CurveTrace:
    """Trace the 1-D manifolds through ``G`` groups of starts, all in one batched loop.

    Args:
        task: task map with ``m = n - 1``.
        q0: ``(G, n)`` or ``(G, S, n)`` start configurations on the manifold (``||r|| <= tol``);
            the ``S`` starts of a group share one target and close on each other's samples, so
            ``S`` starts spread over a loop cut the number of steps about ``S``-fold. Walks that
            meet are joined into one component (``CurveTrace.piece``).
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
        start_mask: ``(G, S)`` bool, starts to use (others are padding and never walk).
    """
    if q0.dim() == 2:
        q0 = q0.unsqueeze(1)
    G, S, n = q0.shape
    P = 2 * S  # walkers per group: walker p = 2 s + side
    W = G * P
    dev = q0.device
    space = JointSpace(task.periodic) if space is None else space
    wrap = space.wrap
    secant = predictor == "secant"
    zigzag = method == "zigzag"
    beta2 = beta * beta

    tw = target if target.shape[0] == 1 else target.repeat_interleave(P, 0)
    t0 = target if target.shape[0] == 1 else target.repeat_interleave(S, 0)
    q0f = q0.reshape(G * S, n)
    r0, J0 = task.linearize(q0f, t0)
    v0 = null_basis(J0, 1)[..., 0]
    q = q0f.repeat_interleave(2, 0)
    v = torch.stack((v0, -v0), 1).reshape(W, n)
    v_prev = v
    rn0 = torch.linalg.vector_norm(r0, dim=-1)
    use = torch.ones(G, S, dtype=torch.bool, device=dev) if start_mask is None else start_mask.to(dev)
    use_w = use.repeat_interleave(2, 1).reshape(W)

    cap = min(max_steps + 1, 64)
    # history, step-major so that storing a step is one copy: samples, residuals, which are returned
    H = q0.new_empty(cap, W, n)
    Hrn = q0.new_empty(cap, W)
    valid = torch.ones(cap, W, dtype=torch.bool, device=dev)  # rows are set whenever a walker is not accepted
    H[0] = q
    Hrn[0] = rn0.repeat_interleave(2, 0)
    # closure bank: samples embedded so that one batched matmul gives all squared distances
    bank = _ClosureBank(space, G, P, cap, n, q0.dtype, dev)
    start_valid = torch.zeros(G, P, dtype=torch.bool, device=dev)
    start_valid[:, 0::2] = use  # each start is stored once (side 0)
    valid[0] = start_valid.view(W)
    bank.store(0, bank.embed(q.view(G, P, n)), start_valid.unsqueeze(-1))

    active = use_w.clone()
    all_active = bool(active.all())
    closed = torch.zeros(W, dtype=torch.bool, device=dev)
    at_limit = torch.zeros(W, dtype=torch.bool, device=dev)
    pidx = torch.arange(P, device=dev)
    same_walker = (pidx[:, None] == pidx[None, :]).unsqueeze(-1)  # (P, P, 1)
    partner = ((pidx[:, None] ^ 1) == pidx[None, :]).unsqueeze(-1)  # same start, other direction
    # the same relations in the bank's (query walker, step, stored walker) layout
    same_b, partner_b = same_walker.transpose(1, 2), partner.transpose(1, 2)  # (P, 1, P)
    other_b = ~(same_b | partner_b)
    # from step closure_skip on, a stored step j is eligible for every walker but its own while
    # j > k - closure_skip: the mask of step k is the last k P columns of `window`
    tail = max(closure_skip - 1, 0)
    window = torch.cat((torch.ones(P, max_steps * P, dtype=torch.bool, device=dev),
                        (~same_walker.squeeze(-1)).repeat(1, tail)), -1)
    met = torch.zeros(G, P, P, dtype=torch.bool, device=dev) if S > 1 else None
    jidx = torch.arange(max_steps + 1, device=dev)
    lower, upper = task.lower, task.upper

    gain = float(gamma) if zigzag else 1.0
    max_iter = int(zigzag_iter) if zigzag else int(newton_iter)
    tw2 = tw if tw.shape[0] == 1 else torch.cat((tw, tw))

    def predict(q_from: Tensor, v_now: Tensor, v_before: Tensor) -> Tensor:
        # not wrapped here: the task is periodic in wrapped joints and samples are wrapped when stored
        if secant:
            return torch.add(q_from, v_now, alpha=1.5 * beta).add_(v_before, alpha=-0.5 * beta)
        return torch.add(q_from, v_now, alpha=beta)

    # Each Gauss-Newton / zigzag iteration evaluates, in ONE batched task call, the corrected
    # iterate (to test it) and a speculative next prediction from it (used if the iterate is
    # accepted), so a step costs one task evaluation per correction instead of one more.
    qt = predict(q, v, v_prev)
    r, J = task.linearize(qt, tw)
    k = 0
    for k in range(1, max_steps + 1):
        done = torch.zeros(W, dtype=torch.bool, device=dev) if zigzag else None
        all_done = False  # Newton: every active walker passed `rn <= tol` (then done = active)
        d_prev = None
        spec = None
        inactive = None if all_active else ~active  # (None: skip the masking ops while every walker moves)
        for it in range(max_iter + 1):
            rn = torch.linalg.vector_norm(r, dim=-1)
            if zigzag:  # the correction direction at every iterate decides whether the manifold was crossed
                d, vn = _directions(J, r, v, mu, inactive)
                now = rn <= tol
                if d_prev is not None:
                    now = now | ((d_prev * d).sum(-1) < 0)
                done = done | now
                if it == max_iter or bool((done if inactive is None else done | inactive).all()):
                    break
                q_c = torch.where(done.unsqueeze(-1), qt, torch.add(qt, d, alpha=gain))
            else:  # Newton: test first, solve only if some walker still has to move
                if it == max_iter:
                    done = rn <= tol
                    break
                # the largest active residual decides (NaN propagates through max and fails the test)
                if float((rn if inactive is None else rn.masked_fill(inactive, 0.0)).max()) <= tol:
                    all_done = True
                    break
                d, vn = _directions(J, r, v, mu, inactive)
                # walkers already within tol are corrected too (an O(tol^2) change, not frozen): `done`
                # is re-tested on the evaluation below, so every accepted iterate has ||r|| <= tol
                q_c = qt + d
            q_s = predict(q_c, vn, v)
            R, JJ = task.linearize(torch.cat((q_c, q_s)), tw2)
            r, r_s = R.chunk(2)
            J, J_s = JJ.chunk(2)
            qt = q_c
            spec = (q_s, r_s, J_s)
            if zigzag:
                d_prev = d
        if spec is None and not zigzag:  # accepted at the prediction: no direction was computed this step
            vn = _directions(J, r, v, mu, inactive)[1]
        # samples are wrapped when returned (and here only for the limit test): the task is periodic in
        # the wrapped joints and the closure test embeds them as (cos, sin)
        qn = wrap(qt) if respect_limits else qt
        # the common case: every walker is moving and accepted its new sample (no masks needed)
        all_accepted = all_done and all_active and not respect_limits
        accepted = active if all_done else done & active  # NaN never passes `rn <= tol` nor the crossing test
        if respect_limits:
            inside = ((qn >= lower) & (qn <= upper)).all(-1)
            limit_now = accepted & ~inside
            accepted = accepted & inside
            at_limit |= limit_now
        else:
            limit_now = None

        # closure: the new sample against the stored samples of its group (all walkers)
        emb = bank.embed(qn.view(G, P, n))
        if k >= closure_skip:  # past the start: only a walker's own last few samples are excluded
            eligible = window[:, (max_steps + tail - k) * P:]  # (P, k P)
        else:
            j = jidx[:k].view(1, k, 1)
            eligible = partner_b & (j >= closure_skip - k)  # (own samples: j <= k - closure_skip < 0, none)
            if S > 1:
                eligible = eligible | other_b
            eligible = eligible.reshape(P, k * P)
        hits = bank.close(emb, k, beta2) & eligible  # (G, P, k P); invalid stored samples are NaN
        if met is None:
            hit = hits.any(-1).view(W)
        else:
            pair_hit = hits.view(G, P, k, P).any(2)  # (G, P, P)
            hit = pair_hit.any(-1).view(W)
            met |= pair_hit if all_accepted else pair_hit & accepted.view(G, P, 1)

        if k >= H.shape[0]:
            grow = min(H.shape[0], max_steps + 1 - H.shape[0])
            H = torch.cat((H, H.new_empty(grow, W, n)))
            Hrn = torch.cat((Hrn, Hrn.new_empty(grow, W)))
            valid = torch.cat((valid, valid.new_ones(grow, W)))
            bank.grow(grow)
        H[k] = qn
        Hrn[k] = rn
        # stopped walkers keep computing (batched) but are never stored again: no need to freeze them
        q, v_prev, v = qn, v, vn
        if all_accepted:  # `valid` rows start True; `active` only changes if some walker closed
            bank.store(k, emb, None)
            if bool(hit.any()):
                closed |= hit
                active = ~hit
                all_active = False
                if bool(hit.all()):
                    break
        else:
            valid[k] = accepted
            bank.store(k, emb, accepted.view(G, P, 1))
            closed_now = accepted & hit
            closed |= closed_now
            active = accepted & ~closed_now
            n_active = int(active.sum())
            if n_active == 0:
                break
            all_active = n_active == W
        if spec is not None:
            qt, r, J = spec
        else:  # accepted at the prediction itself: evaluate the next prediction now
            qt = predict(q, v, v_prev)
            r, J = task.linearize(qt, tw)

    kk = k + 1
    # components: walkers of a group that met (or share a start) are connected
    if met is not None:
        reach = met | met.mT | (same_walker | partner).squeeze(-1)
        for _ in range(max(1, (P - 1).bit_length())):
            reach = (reach.to(q0.dtype) @ reach.to(q0.dtype)) > 0
        label = reach.to(torch.int8).argmax(-1)  # (G, P): lowest connected walker
        root = (label == pidx) & use_w.view(G, P)
        rank = root.long().cumsum(-1) - 1
        piece_w = rank.gather(1, label)  # (G, P)
        n_pieces = root.sum(-1)
    else:
        piece_w = torch.zeros(G, P, dtype=torch.long, device=dev)
        n_pieces = use.sum(-1).long()

    # path order per start: side 1 reversed, then side 0 (the start sits between them)
    def along_path(x: Tensor) -> Tensor:  # (step, W, ...) -> (G, S, 2 kk, ...)
        x = x[:kk].movedim(0, 1).reshape(G, S, 2, kk, *x.shape[2:])
        return torch.cat((x[:, :, 1].flip(2), x[:, :, 0]), 2)

    mask = along_path(valid)
    start = torch.arange(G, device=dev).view(G, 1, 1).expand(G, S, 2 * kk)
    piece = piece_w.view(G, S, 2)[:, :, :1].expand(G, S, 2 * kk)
    closed_w, active_w = closed.view(G, P), active.view(G, P)
    return CurveTrace(
        q=wrap(along_path(H)[mask]),
        residual_norm=along_path(Hrn)[mask],
        start=start[mask],
        piece=piece[mask],
        n_pieces=n_pieces,
        closed=closed_w.any(-1),
        budget_hit=active_w.any(-1),
        failed=(~closed & ~active & ~at_limit & use_w).view(G, P).sum(-1),  # stopped for no other reason
        at_limit=at_limit.view(G, P).sum(-1),
        steps=k,
    )
