"""A sound reach bound: poses no configuration can reach, told apart before any search (they cost the most).

For a chain of revolute joints ``T(q) = O_0 J_0(q_0) O_1 J_1(q_1) ... O_{n-1} J_{n-1}(q_{n-1}) T_tail`` (``O_j`` the
joints' fixed origins, ``J_j`` rotations about axes through their frame's origin) the origin of the last joint's
frame, the wrist ``w``, is where the end frame ``(p, R)`` puts the fixed point ``c = -R_tail^T t_tail``:
``w = p + R c`` whatever ``q_{n-1}``; and ``|w - o_0| <= sum_{j >= 1} |t(O_j)|`` (every joint rotation keeps the
lengths of the origins' translations; ``o_0 = t(O_0)`` stays put). A pose whose wrist lies farther than that (with a
margin far above the proof tolerance) is not reachable: the search of such a pose would find nothing, so leaving it
out does not change what the atlas stores. Checked once per task on random configurations (the wrist invariant
under the last joint, inside the bound, the task's residual zero at its own forward kinematics); any other task
(prismatic joints, a partial pose, a position task, a task map that is not a chain) gets no bound.
"""
from __future__ import annotations

import contextlib
import weakref

import numpy as np
import torch

MARGIN = 1e-4
"""Metres beyond the bound before a pose is left out (the proof tolerance is 1e-6)."""


class ReachBound:
    """``unreachable(positions (K, 3), rotations (K, 3, 3)) -> (K,) bool``: surely not reachable."""

    def __init__(self, base: np.ndarray, c: np.ndarray, radius: float) -> None:
        self.base, self.c, self.radius = base, c, radius

    def unreachable(self, positions: np.ndarray, rotations: np.ndarray) -> np.ndarray:
        wrist = positions + np.einsum("kij,j->ki", rotations, self.c)
        return np.linalg.norm(wrist - self.base, axis=1) > self.radius + MARGIN


_BOUNDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def reach_bound(task) -> ReachBound | None:
    """The :class:`ReachBound` of a full-pose revolute chain task, or None (module docstring); worked out once
    per task object."""
    try:
        return _BOUNDS[task]
    except (KeyError, TypeError):
        pass
    bound = _reach_bound(task)
    with contextlib.suppress(TypeError):  # not weakly referenceable: worked out each time
        _BOUNDS[task] = bound
    return bound


def _reach_bound(task) -> ReachBound | None:
    chain = getattr(task, "chain", None)
    if getattr(task, "kind", None) != "pose" or not getattr(task, "_all_rows", False) or chain is None:
        return None
    origin_t, tail_t, revolute = (getattr(chain, a, None) for a in ("_origin_t", "_tail_t", "_revolute"))
    if origin_t is None or tail_t is None or revolute is None or bool(getattr(chain, "_has_prismatic", True)):
        return None
    if not bool(torch.as_tensor(revolute).all()) or origin_t.shape[0] != task.n:
        return None
    origins = origin_t.detach().cpu().double().numpy().transpose(0, 2, 1)
    tail = tail_t.detach().cpu().double().numpy().T
    base = origins[0, :3, 3].copy()
    radius = float(np.linalg.norm(origins[1:, :3, 3], axis=1).sum())
    c = -tail[:3, :3].T @ tail[:3, 3]
    bound = ReachBound(base, c, radius)
    return bound if _holds(task, bound) else None


def _holds(task, bound: ReachBound, count: int = 64) -> bool:
    """The bound's assumptions checked on random configurations (module docstring)."""
    gen = torch.Generator().manual_seed(0)
    lo = torch.where(torch.isfinite(task.lower), task.lower, torch.full_like(task.lower, -np.pi)).cpu().double()
    hi = torch.where(torch.isfinite(task.upper), task.upper, torch.full_like(task.upper, np.pi)).cpu().double()
    q = lo + (hi - lo) * torch.rand(count, task.n, generator=gen, dtype=torch.float64)
    q2 = q.clone()
    q2[:, -1] = lo[-1] + (hi[-1] - lo[-1]) * torch.rand(count, generator=gen, dtype=torch.float64)
    try:
        with torch.no_grad():
            T, T2 = (task.chain(x.to(task.dtype)).cpu().double().numpy() for x in (q, q2))
            target = task.pose_target(torch.as_tensor(T[:, :3, 3]).to(task.dtype),
                                      torch.as_tensor(T[:, :3, :3]).to(task.dtype))
            residual = task.residual(q.to(task.dtype), target).norm(dim=-1).cpu().double().numpy()
    except Exception:  # a chain of another shape: no bound
        return False
    w = T[:, :3, 3] + np.einsum("kij,j->ki", T[:, :3, :3], bound.c)
    w2 = T2[:, :3, 3] + np.einsum("kij,j->ki", T2[:, :3, :3], bound.c)
    inside = np.linalg.norm(w - bound.base, axis=1) <= bound.radius + 1e-9
    return bool(np.abs(w - w2).max() <= 1e-9 and inside.all() and residual.max() <= 1e-9)


__all__ = ["ReachBound", "reach_bound", "MARGIN"]
