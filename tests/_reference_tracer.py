"""A plain reference of the 1-D traversal (not a test module): one start, two walkers, no batching.

Written from the algorithm's description in ``torch_manifold/sampling/tracer.py`` (the tangent of a new
sample is the null direction of the Jacobian its final correction was taken from) with plain per-walker
Python loops, the public validated task API, ``torch.linalg.pinv`` corrections and SVD null directions,
so that it shares no code path with the library's batched tracer. Walkers advance in lockstep (every
walker takes step ``k`` before any sample of step ``k`` is tested for closure), as the algorithm says.
"""
from __future__ import annotations

import math

import torch


def _wrap(q, periodic):
    w = torch.remainder(q + math.pi, 2 * math.pi) - math.pi
    return torch.where(periodic, w, q)


def _null(J, v_ref=None):
    v = torch.linalg.svd(J.unsqueeze(0), full_matrices=True)[2][0, -1]
    if v_ref is None:  # canonical orientation: largest-magnitude entry positive
        return v * torch.sign(v[v.abs().argmax()])
    return v if float(v @ v_ref) > 0 else -v


def _chordal_sq(a, b, periodic):
    d = a - b
    per = (4 * torch.sin(d / 2) ** 2)
    return float(torch.where(periodic, per, d * d).sum())


def _correct(task, target, q, tol, iters, periodic):
    """Newton from ``q``: the accepted sample, its residual and the Jacobian for its tangent (the one the
    final correction was taken from, or the sample's own when the prediction needed no correction)."""
    J_step = None
    for it in range(iters + 1):
        r, J = task.residual_and_jacobian(q, target)
        if float(r.norm()) <= tol:
            return q, float(r.norm()), J if J_step is None else J_step
        if it == iters:
            return None
        J_step = J
        q = _wrap(q - torch.linalg.pinv(J) @ r, periodic)
    return None


def reference_trace(task, target, q_start, beta, tol=1e-6, max_steps=1000, newton_iter=10, closure_skip=3,
                    predictor="secant", periodic=None, lower=None, upper=None):
    """Samples ``(N, n)`` in path order (side 1 reversed, the start, side 0) of one 1-D traversal."""
    periodic = task.periodic if periodic is None else periodic
    _, J0 = task.residual_and_jacobian(q_start, target)
    v0 = _null(J0)
    walkers = [dict(q=q_start, v=v0, v_prev=v0, path=[q_start], alive=True),
               dict(q=q_start, v=-v0, v_prev=-v0, path=[], alive=True)]
    stored = [(0, 0, q_start)]  # (step, walker, sample)
    for k in range(1, max_steps + 1):
        new = {}
        for p, w in enumerate(walkers):
            if not w["alive"]:
                continue
            pred = w["q"] + (1.5 * beta * w["v"] - 0.5 * beta * w["v_prev"] if predictor == "secant" else beta * w["v"])
            out = _correct(task, target, pred, tol, newton_iter, periodic)
            if out is None or (lower is not None and not bool(((out[0] >= lower) & (out[0] <= upper)).all())):
                w["alive"] = False
                continue
            new[p] = out
        for p, (q, _, _) in new.items():
            for j, owner, s in stored:
                own_ok = owner == p and j <= k - closure_skip
                partner_ok = owner == (p ^ 1) and j + k >= closure_skip
                if (own_ok or partner_ok) and _chordal_sq(q, s, periodic) < beta * beta:
                    walkers[p]["alive"] = False
                    break
        for p, (q, _, J) in new.items():
            stored.append((k, p, q))
            w = walkers[p]
            w["path"].append(q)
            w["v_prev"], w["v"], w["q"] = w["v"], _null(J, w["v"]), q
        if not any(w["alive"] for w in walkers):
            break
    path = list(reversed(walkers[1]["path"])) + walkers[0]["path"]
    return _wrap(torch.stack(path), periodic)
