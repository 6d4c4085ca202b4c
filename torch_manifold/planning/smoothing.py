"""Step 4 of :func:`~torch_manifold.planning.plan_task_path`: the layer waypoints smoothed on their manifolds.

The moves in the waypoints' null spaces that minimise the path energy ``sum_t |q_{t+1} - q_t|^2`` of the
linearised manifolds (one block-tridiagonal solve), then the minimum-norm Newton projection of every waypoint
onto its target; a waypoint's move is kept only if it converged, is free and keeps its clearance.
"""
from __future__ import annotations

import torch

from ..space import JointSpace
from .collision import Clearance
from .densify import project_rows

Tensor = torch.Tensor


def path_energy(q: Tensor, space: JointSpace) -> Tensor:
    """``sum_t |q_{t+1} - q_t|^2`` of ``q: (T, n)`` (periodic joints wrapped)."""
    return space.wrap(torch.diff(q, dim=0)).square().sum()


class _EnergyStep:
    """Null-space displacements ``(T - 1, n)`` of waypoints ``1..T-1`` of ``q: (T, n)`` minimising the path energy
    of the linearised manifolds: block-tridiagonal normal equations ``H a = -g`` in null coordinates ``a``.

    ``step(pinned)``: ``pinned (T - 1,)`` waypoints are held where they are (their basis is zeroed, so the others
    adapt to them). The bases are computed once, and each set of pinned waypoints is solved once: the pinned
    rounds and the halvings of one refinement iteration ask again for the same few at the same ``q``.
    """

    def __init__(self, task, q: Tensor, family: Tensor, space: JointSpace) -> None:
        from ..solvers.linalg import null_basis

        _, J = task.linearize(q[1:], family[1:])
        self.N = null_basis(J, q.shape[1] - J.shape[-2])  # (T-1, n, k)
        self.D = space.wrap(q[1:] - q[:-1])  # (T-1, n): segment t = waypoint t -> t+1
        self._solved: dict[tuple[bool, ...], Tensor] = {}

    def __call__(self, pinned: Tensor) -> Tensor:
        key = tuple(pinned.tolist())
        if key not in self._solved:
            self._solved[key] = _energy_solve(self.N * (~pinned).to(self.N.dtype)[:, None, None], self.D)
        return self._solved[key]


def _energy_solve(N: Tensor, D: Tensor) -> Tensor:
    """The displacements ``N a`` ``(V, n)`` of bases ``N: (V, n, k)`` that minimise the energy of the segments
    ``D: (V, n)`` (segment ``t`` ends at waypoint ``t``; the last waypoint has no segment out)."""
    V, k = N.shape[0], N.shape[-1]
    H = N.new_zeros(V, k, V, k)
    g = N.new_zeros(V, k)
    eye = torch.eye(k, dtype=N.dtype, device=N.device)
    idx = torch.arange(V, device=N.device)
    H[idx, :, idx, :] = eye  # segment into each waypoint
    H[idx[:-1], :, idx[:-1], :] += eye  # segment out of every waypoint but the last
    C = -(N[:-1].transpose(-1, -2) @ N[1:])  # (V-1, k, k) coupling of consecutive waypoints
    H[idx[:-1], :, idx[1:], :] = C
    H[idx[1:], :, idx[:-1], :] = C.transpose(-1, -2)
    g += (N.transpose(-1, -2) @ D.unsqueeze(-1))[..., 0]  # segment t-1 ends at waypoint t
    g[:-1] -= (N[:-1].transpose(-1, -2) @ D[1:].unsqueeze(-1))[..., 0]  # segment t starts at waypoint t
    Hm = H.reshape(V * k, V * k) + 1e-9 * torch.eye(V * k, dtype=N.dtype, device=N.device)
    a = torch.linalg.solve(Hm, -g.reshape(-1)).reshape(V, k)
    return (N @ a.unsqueeze(-1))[..., 0]


def smooth_on_manifolds(task, q: Tensor, family: Tensor, space: JointSpace, clearance: Clearance, tol: float,
                        iterations: int, max_move: float = 0.3, keep_clearance: float = 0.02, rtol: float = 1e-3
                        ) -> tuple[Tensor, int]:
    """Step 4 of the module docstring on ``q: (T, n)`` (row ``t`` on ``family[t]``'s manifold, row 0 fixed).

    Each iteration solves for the null-space displacements that minimise the path energy of the linearised
    manifolds (:class:`_EnergyStep`, each row's move capped at ``max_move``), projects the moved waypoints back
    onto their targets and accepts a waypoint's move only if the projection converged, it is free and its
    clearance stays above ``min(old clearance, keep_clearance)`` (so the smoothing does not pull the path onto
    the obstacles); refused waypoints are pinned and the step solved again for the others. A step that moves
    waypoints but does not lower the energy is halved (up to 3 times); one whose every move is refused ends
    the smoothing (shorter moves toward the same obstacles gained < 0.3% of the energy on the planning
    benchmark, at up to 3 more projections and collision checks each), as does a step that moves less than
    1e-4 rad or lowers the energy by less than ``rtol`` of itself.
    """
    done = 0
    energy = path_energy(q, space)
    for done in range(1, iterations + 1):  # noqa: B007
        floor = _clearance_floor(clearance, q, keep_clearance)
        step = _EnergyStep(task, q, family, space)
        trial = _pinned_step(step, task, q, family, space, clearance, tol, max_move, floor)
        e = path_energy(trial, space)
        scale = 1.0
        while not bool(e < energy) and scale > 0.125 and not torch.equal(trial, q):
            scale *= 0.5
            trial = _pinned_step(step, task, q, family, space, clearance, tol, max_move * scale, floor)
            e = path_energy(trial, space)
        if not bool(e < energy):
            break
        moved = float(torch.linalg.vector_norm(space.wrap(trial - q), dim=-1).max())
        q, energy, gain = trial, e, float(energy - e)
        if moved < 1e-4 or gain < rtol * float(e):
            break
    return q, done


def _clearance_floor(clearance: Clearance, q: Tensor, keep_clearance: float) -> Tensor | None:
    """``(T - 1,)`` signed distance a moved waypoint ``1..T-1`` of ``q`` must keep: its current one, capped at
    ``keep_clearance`` above the margin (``None`` without distances)."""
    if not clearance.active:
        return None
    _, dist = clearance.check(q[1:])
    return None if dist is None else torch.clamp(dist, max=keep_clearance + clearance.margin)


def _pinned_step(step: _EnergyStep, task, q: Tensor, family: Tensor, space: JointSpace, clearance: Clearance,
                 tol: float, max_move: float, floor: Tensor | None, rounds: int = 3) -> Tensor:
    """One energy step; waypoints whose move is refused are pinned and the step re-solved (``rounds`` times)."""
    pinned = torch.zeros(q.shape[0] - 1, dtype=torch.bool, device=q.device)
    trial = q
    for _ in range(rounds):
        d = step(pinned)
        d = d * (max_move / torch.linalg.vector_norm(d, dim=-1, keepdim=True).clamp_min(max_move))
        trial, ok = _accepted_moves(task, q, d, family, space, clearance, tol, floor)
        refused = ~ok & ~pinned
        if not bool(refused.any()):
            break
        pinned |= refused
    return trial


def _accepted_moves(task, q: Tensor, d: Tensor, family: Tensor, space: JointSpace, clearance: Clearance,
                    tol: float, floor: Tensor | None) -> tuple[Tensor, Tensor]:
    """``q`` with waypoints ``1..T-1`` moved by ``d`` and projected where the move is acceptable (converged, free,
    signed distance at least ``floor``), and the acceptance ``(T - 1,)``."""
    proj, _, ok = project_rows(task, space.constrain(q[1:] + d), family[1:], tol, space)
    if clearance.active:
        free_new, dist_new = clearance.check(proj)
        ok = ok & free_new
        if dist_new is not None and floor is not None:
            ok = ok & (dist_new >= floor)
    out = q.clone()
    out[1:][ok] = proj[ok]
    return out, ok
