"""Where traversals start: random initial guesses, the batched initial search and restart pools.

All of them solve with the shared least-squares loop (:func:`torch_manifold.solvers.solve`) in the
configuration space of the run (:class:`~torch_manifold.space.JointSpace`: periodic joints wrapped,
enforced limits clipped), so every start they return is a solution inside the enforced limits.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..arrays import Array, Kernel, namespace
from ..errors import UnreachableTargetError
from ..solvers import DampedStep, FinishedInGroups, solve
from ..space import JointSpace

Tensor = torch.Tensor


def seed_bounds(task) -> tuple[Tensor, Tensor]:
    """Finite ``(lower, upper)`` boxes ``(n,)`` to draw guesses from (``task.seed_bounds()`` when it exists)."""
    bounds = getattr(task, "seed_bounds", None)
    if callable(bounds):
        return bounds()
    return task.lower, task.upper


def random_configurations(task, count: int, generator: torch.Generator | None = None) -> Tensor:
    """``(count, n)`` configurations uniform in the task's seed box (its joint limits where finite)."""
    lower, upper = seed_bounds(task)
    device = generator.device if generator is not None else task.device
    u = torch.rand(count, task.n, dtype=task.dtype, device=device, generator=generator).to(task.device)
    return lower + (upper - lower) * u


@dataclass
class Guesses:
    """Solved guesses of ``T`` targets in the kernel's arrays: ``q (T, S, n)``, ``converged (T, S)``, best
    ``residual_norm (T,)`` (NaN residuals count as inf)."""

    q: Array
    converged: Array
    best_residual: Array
    iterations: int

    @property
    def reached(self) -> Array:
        """``(T,)`` bool: some guess of the target converged."""
        return self.converged.any(1)


def solve_guesses(kernel: Kernel, targets: Array, q: Array, tol: float, max_iter: int, damping: float,
                  space: JointSpace, need: int | None = None) -> Guesses:
    """Solve ``q: (T, S, n)`` guesses of ``targets: (T, value_dim)`` (the kernel's arrays in and out); with ``need``
    stop once every target has that many converged guesses."""
    T, S, n = q.shape
    xp = kernel.xp
    t = targets if T == 1 else xp.repeat(targets, S, 0)
    sp = space.for_arrays(xp)
    res = solve(kernel, sp.constrain(q.reshape(T * S, n)), t, tol, max_iter,
                DampedStep(damping=damping, max_step=0.5), "freeze", wrap=sp.constrain,
                enough=FinishedInGroups(S, S if need is None else need))
    rn = res.residual_norm
    best = xp.amin(xp.where(rn == rn, rn, float("inf")).reshape(T, S), -1)
    return Guesses(res.q.reshape(T, S, n), res.converged.reshape(T, S), best, res.iterations)


#: guesses per target solved in the first round of the initial search (the rest only where they are needed)
FIRST_ROUND = 4


def _merge(first: Guesses, rest: Guesses, lacking: Tensor, guesses: Tensor) -> Guesses:
    """The guesses of both rounds as one :class:`Guesses` over all ``S`` slots (unsolved slots: not converged)."""
    T, S, _ = guesses.shape
    k = first.q.shape[1]
    xp = namespace(guesses)
    q = xp.copy(guesses)
    q[:, :k] = first.q
    conv = xp.flags((T, S), guesses)
    conv[:, :k] = first.converged
    best = xp.copy(first.best_residual)
    q[lacking, k:] = rest.q
    conv[lacking, k:] = rest.converged
    best[lacking] = xp.where(rest.best_residual < best[lacking], rest.best_residual, best[lacking])
    return Guesses(q, conv, best, first.iterations + rest.iterations)


def _staged(kernel: Kernel, targets: Array, guesses: Array, tol: float, max_iter: int, damping: float,
            space: JointSpace, need: int) -> Guesses:
    """Solve the first :data:`FIRST_ROUND` guesses of every target, then the rest for the targets still short."""
    S = guesses.shape[1]
    k = min(S, FIRST_ROUND) if need == 1 else S  # several distinct starts need the guesses' spread
    first = solve_guesses(kernel, targets, guesses[:, :k], tol, max_iter, damping, space, need)
    if k == S:
        return first
    lacking = first.converged.sum(1) < need
    if not bool(lacking.any()):  # the unsolved slots would only add unconverged guesses
        return first
    t = targets if targets.shape[0] == 1 else targets[lacking]
    rest = solve_guesses(kernel, t, guesses[lacking, k:], tol, max_iter, damping, space, need)
    return _merge(first, rest, lacking, guesses)


def initial_search(task, kernel: Kernel, targets: Array, n_guesses: int, q0: Tensor | None, tol: float,
                   max_iter: int, damping: float, space: JointSpace, generator: torch.Generator | None,
                   need: int = 1, skip_unreachable: bool = False) -> Guesses:
    """Batched Gauss-Newton from ``S`` guesses per target (``q0``'s first: ``(S0, n)`` shared or ``(T, S0, n)``
    per target, then random ones), stopping as soon as every target has ``need`` converged guesses. ``targets``
    and the result are in the kernel's arrays (the guesses are drawn with torch's generator). With
    ``need = 1`` the first :data:`FIRST_ROUND` guesses are solved first and the others only for the targets
    still unreached (most targets are reached from a few guesses, and every guess costs kinematics).

    Raises :class:`~torch_manifold.errors.UnreachableTargetError` naming the best residual for a target no
    guess reached (with ``skip_unreachable``, only when no target at all was reached).
    """
    T = targets.shape[0]
    guesses = random_configurations(task, T * n_guesses, generator).view(T, n_guesses, task.n)
    if q0 is not None:  # (S, n) shared by the targets or (T, S, n) per target
        guesses = torch.cat((q0 if q0.dim() == 3 else q0.unsqueeze(0).expand(T, -1, -1), guesses), 1)
    found = _staged(kernel, targets, kernel.array(guesses), tol, max_iter, damping, space, need)
    reached = found.reached
    if not bool(reached.all()) and not (skip_unreachable and bool(reached.any())):
        bad = int(kernel.xp.nonzero(~reached)[0])
        limits = " inside the enforced joint limits" if space.enforces_limits else ""
        raise UnreachableTargetError(
            f"target {bad} looks unreachable{limits}: best residual {float(found.best_residual[bad]):.3g} "
            f"(tol {tol:g}) after {found.iterations} Gauss-Newton iterations from {guesses.shape[1]} guesses; "
            f"check the target, raise n_guesses / init_iter, or loosen tol"
        )
    return found


def distinct_starts(found: Guesses, count: int, min_distance: float, space: JointSpace) -> tuple[Array, Array]:
    """Up to ``count`` converged guesses per target, pairwise farther than ``min_distance`` (the guesses' arrays).

    Returns starts ``(T, count, n)`` and a ``(T, count)`` mask of the slots that found a guess (the first slot
    of every reached target does).
    """
    cand, ok = found.q, found.converged
    xp = namespace(cand)
    T = cand.shape[0]
    rows = xp.arange(T, cand)
    first = xp.argmax(ok * 1, 1)
    if count == 1:
        return cand[rows, first][:, None], ok.any(1)[:, None]
    chosen, have = [first], [ok.any(1)]
    free = xp.copy(ok)
    sp = space.for_arrays(xp)
    for _ in range(1, count):
        last = cand[rows, chosen[-1]]
        free = free & (sp.sqdist(cand, last[:, None]) > min_distance**2)
        has = free.any(1)
        pick = xp.where(has, xp.argmax(free * 1, 1), first)
        chosen.append(pick)
        have.append(has & have[-1])
        free[rows, pick] = False
    idx = xp.stack(chosen, 1)
    return cand[rows[:, None], idx], xp.stack(have, 1)


def restart_pool(task, kernel: Kernel, targets: Array, n_guesses: int, tol: float, max_iter: int,
                 damping: float, space: JointSpace, generator: torch.Generator | None) -> tuple[Array, Array]:
    """Solve ``n_guesses`` random guesses per target to convergence; the converged configurations ``(Q, n)``
    and their target index ``(Q,)`` in the kernel's arrays (candidates for further components)."""
    T = targets.shape[0]
    guesses = random_configurations(task, T * n_guesses, generator).view(T, n_guesses, task.n)
    found = solve_guesses(kernel, targets, kernel.array(guesses), tol, max_iter, damping, space)
    xp = kernel.xp
    ti = xp.repeat(xp.arange(T, found.q), n_guesses, 0)
    ok = found.converged.reshape(-1)
    return found.q.reshape(-1, task.n)[ok], ti[ok]
