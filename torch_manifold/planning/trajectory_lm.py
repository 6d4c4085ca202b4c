"""Levenberg-Marquardt on :class:`~torch_manifold.planning.to_manifold.ReachCost` (``method="gauss_newton"``).

The cost is a sum of squares ``1/2 sum_i r_i^2`` with

* terminal: ``r = sqrt(w_m) d(q_H)``, Jacobian ``sqrt(w_m) grad d`` (the field's analytic gradient);
* smoothness: ``r_t = sqrt(2 w_s) (q_t - q_{t-1})`` (the start fixed): the block-tridiagonal Laplacian;
* collision: ``r_p = sqrt(2 w_c) relu(safety + margin - c(x_p))`` at every waypoint and segment midpoint,
  Jacobian ``-sqrt(2 w_c) grad c(x_p)`` (one gradient pass gives every point's gradient: each point's
  clearance depends on its own configuration only; compiled with numba, else autograd), a midpoint's split
  half and half on its two waypoints;
* joint limits: ``r = sqrt(2 w_l) relu(q - upper)`` and ``relu(lower - q)``, diagonal.

One iteration assembles ``J^T J`` and ``J^T r`` as a dense ``(H n, H n)`` matrix per candidate (``H n`` is
small), solves ``(J^T J + lam diag + lam I) delta = -J^T r`` and keeps the step where the true cost went down
(``lam`` shrinks), else ``lam`` grows and the step is tried again; each candidate has its own ``lam``, and a
retry solves and evaluates only the candidates still without an accepted step. It needs one gradient pass of the
collision model per iteration where LBFGS needs one per line-search evaluation.
"""
from __future__ import annotations

import torch

Tensor = torch.Tensor


def _collision_gradients(cost, traj: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Hinge values and clearance gradients: ``h (B, 2H)``, ``grad (B, 2H, n)`` at waypoints then midpoints,
    and the active mask ``(B, 2H)``."""
    B, H, n = traj.shape
    full = torch.cat((cost.start.expand(B, 1, -1), traj), 1)
    pts = torch.cat((traj, 0.5 * (full[:, 1:] + full[:, :-1])), 1).reshape(-1, n).detach()
    c, grad = cost.clearance.smooth_distance_and_gradient(pts, cost.temperature)
    h = (cost.safety + cost.clearance.margin - c).reshape(B, 2 * H)
    return h.clamp_min(0.0), grad.reshape(B, 2 * H, n), h > 0


def normal_equations(cost, traj: Tensor) -> tuple[Tensor, Tensor]:
    """``A = J^T J (B, H n, H n)`` and ``g = J^T r (B, H n)`` of the sum-of-squares form (module docstring)."""
    B, H, n = traj.shape
    A = traj.new_zeros(B, H, n, H, n)
    g = traj.new_zeros(B, H, n)
    eye = torch.eye(n, dtype=traj.dtype, device=traj.device)
    t = torch.arange(H, device=traj.device)
    ws2 = 2.0 * cost.ws
    # smoothness (start fixed): 2 ws * Laplacian
    A[:, t, :, t, :] += ws2 * eye
    A[:, t[:-1], :, t[:-1], :] += ws2 * eye
    A[:, t[:-1], :, t[1:], :] -= ws2 * eye
    A[:, t[1:], :, t[:-1], :] -= ws2 * eye
    full = torch.cat((cost.start.expand(B, 1, -1), traj), 1)
    dq = torch.diff(full, dim=1)  # (B, H, n): q_t - q_{t-1}
    g += ws2 * dq
    g[:, :-1] -= ws2 * dq[:, 1:]
    # terminal field distance
    with torch.no_grad():
        from ..field import query_finite

        res = query_finite(cost.field, traj[:, -1])
    ok = torch.isfinite(res.distance)
    d = torch.where(ok, res.distance, torch.zeros_like(res.distance))
    gd = torch.where(ok.unsqueeze(-1), res.distance_gradient, torch.zeros_like(res.distance_gradient))
    A[:, -1, :, -1, :] += cost.wm * gd.unsqueeze(-1) * gd.unsqueeze(-2)
    g[:, -1] += cost.wm * d.unsqueeze(-1) * gd
    if cost.clearance.active and cost.wc > 0.0:
        _add_collision(cost, traj, A, g)
    if cost.space.enforces_limits:
        over = torch.relu(traj - cost.space.upper) - torch.relu(cost.space.lower - traj)
        active = (over != 0).to(traj.dtype)
        idx = torch.arange(n, device=traj.device)
        A[:, t[:, None], idx[None, :], t[:, None], idx[None, :]] += 2.0 * cost.wl * active
        g += 2.0 * cost.wl * over
    return A.reshape(B, H * n, H * n), g.reshape(B, H * n)


def _add_collision(cost, traj: Tensor, A: Tensor, g: Tensor) -> None:
    """Add the collision hinge terms of every waypoint and midpoint to ``A`` and ``g`` (in place)."""
    B, H, n = traj.shape
    h, grad, active = _collision_gradients(cost, traj)
    w2 = 2.0 * cost.wc
    t = torch.arange(H, device=traj.device)
    Jw = -grad[:, :H] * active[:, :H, None]  # waypoint t: d r / d q_t (up to sqrt(w2))
    A[:, t, :, t, :] += w2 * (Jw.unsqueeze(-1) * Jw.unsqueeze(-2)).permute(1, 0, 2, 3)
    g += w2 * h[:, :H, None] * Jw
    Jm = -0.5 * grad[:, H:] * active[:, H:, None]  # midpoint of segment t (q_{t-1}, q_t), t = 0..H-1
    outer = Jm.unsqueeze(-1) * Jm.unsqueeze(-2)  # (B, H, n, n)
    A[:, t, :, t, :] += w2 * outer.permute(1, 0, 2, 3)
    A[:, t[:-1], :, t[:-1], :] += w2 * outer[:, 1:].permute(1, 0, 2, 3)
    A[:, t[:-1], :, t[1:], :] += w2 * outer[:, 1:].permute(1, 0, 2, 3)
    A[:, t[1:], :, t[:-1], :] += w2 * outer[:, 1:].permute(1, 0, 2, 3)
    g += w2 * h[:, H:, None] * Jm
    g[:, :-1] += w2 * h[:, H + 1:, None] * Jm[:, 1:]


def gauss_newton_trajectory(cost, init: Tensor, iterations: int, lam: float = 1e-3, rtol: float = 1e-5,
                            tries: int = 5, stop_when_ready: bool = False) -> Tensor:
    """Levenberg-Marquardt from ``init: (B, H, n)``; returns the optimised ``(B, H, n)`` (module docstring).

    Each iteration assembles the normal equations once and tries up to ``tries`` damping values per candidate;
    the loop ends when no candidate lowers its cost by more than ``rtol`` (relative), or, with ``stop_when_ready``,
    as soon as some candidate is ready (checked before every iteration, from the evaluation that accepted the
    candidate's trajectory: ``cost.evaluate(traj) -> (value (B,), ready (B,) bool)``).
    """
    traj = init.detach().clone()
    B, H, n = traj.shape
    lam_b = traj.new_full((B,), lam)
    evaluate = cost.evaluate if stop_when_ready else (lambda x: (cost(x), None))
    with torch.no_grad():
        value, ready = evaluate(traj)
    eye = torch.eye(H * n, dtype=traj.dtype, device=traj.device)
    for _ in range(iterations):
        if ready is not None and bool(ready.any()):
            break
        A, g = normal_equations(cost, traj)
        D = torch.diag_embed(torch.diagonal(A, dim1=-2, dim2=-1)) + eye
        rows = torch.arange(B, device=traj.device)  # candidates still looking for a damping that lowers their cost
        progress = False
        for _ in range(tries):
            step = torch.linalg.solve(A[rows] + lam_b[rows, None, None] * D[rows], -g[rows].unsqueeze(-1))
            with torch.no_grad():
                trial = traj[rows] + step[..., 0].reshape(-1, H, n)
                v, r = evaluate(trial)  # only the pending candidates are evaluated
            ok = v < value[rows]
            progress = progress or bool((ok & ((value[rows] - v) > rtol * value[rows].abs())).any())
            done = rows[ok]
            traj[done], value[done] = trial[ok], v[ok]
            if ready is not None and r is not None:
                ready[done] = r[ok]
            lam_b[rows] = torch.where(ok, lam_b[rows] / 3.0, lam_b[rows] * 4.0).clamp(1e-9, 1e9)
            rows = rows[~ok]
            if rows.numel() == 0:
                break
        if not progress:
            break
    return traj
