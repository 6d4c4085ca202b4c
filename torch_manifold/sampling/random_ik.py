"""The paper's baseline: solutions of IK from random seeds (no traversal)."""
from __future__ import annotations

import math
import time
import warnings

import torch

from ..arrays import Array, Kernel, kernel_for
from ..errors import ManifoldError, ManifoldWarning, UnreachableTargetError
from ..solvers import DampedStep, solve
from ..space import resolve_space
from ..tasks.base import TaskMap
from ..validation import check_positive
from .samples import ManifoldSamples
from .seeds import random_configurations

Tensor = torch.Tensor


def _solve_round(kernel: Kernel, q: Array, t: Array, per_target: bool, tol: float, step: DampedStep,
                 max_iter: int, space, sequential: bool) -> tuple[Array, Array, Array]:
    """Solve the guesses ``q: (R, n)`` of one round (the kernel's arrays in and out): configurations, residual
    norms and the converged mask."""
    if sequential:
        outs = [solve(kernel, q[i:i + 1], t[i:i + 1] if per_target else t, tol, max_iter, step, "freeze",
                      wrap=space.constrain) for i in range(q.shape[0])]
        return tuple(kernel.xp.concat([getattr(o, k) for o in outs]) for k in ("q", "residual_norm", "converged"))
    res = solve(kernel, q, t, tol, max_iter, step, "freeze", wrap=space.constrain)
    return res.q, res.residual_norm, res.converged


def _best_residual(tried: list[tuple[Array, Array]], target: int) -> float:
    """The smallest residual norm of ``target``'s guesses over the rounds ``(target index, residual norm)`` (NaN
    residuals never count; inf when there is none)."""
    best = math.inf
    for ti, rn in tried:
        r = rn[ti == target]
        r = r[r == r]
        if r.shape[0]:
            best = min(best, float(r.min()))
    return best


def random_ik_samples(
    task: TaskMap,
    target: Tensor,
    n_samples: int,
    *,
    tol: float = 1e-6,
    max_iter: int = 100,
    damping: float = 1e-3,
    max_step: float = 0.5,
    max_rounds: int = 10,
    sequential: bool = False,
    respect_limits: bool | None = None,
    periodic: Tensor | bool | None = None,
    seed: int | None = None,
    backend: str = "auto",
) -> ManifoldSamples:
    """``n_samples`` IK solutions per target from guesses uniform in the joint limits.

    Guesses are solved by the same damped Gauss-Newton as :func:`solve_ik` (the shared solver), inside the
    enforced joint limits (the ``respect_limits`` rule of :mod:`torch_manifold.space`); guesses that do not
    converge are replaced by fresh ones for up to ``max_rounds`` rounds.

    Args:
        task: the task map.
        target: ``(value_dim,)`` or ``(T, value_dim)``.
        n_samples: solutions wanted per target.
        sequential: solve the guesses one at a time in a Python loop (mirrors the per-solve cost of a
            non-batched IK as in the paper's timing); default is one batch per round.
        respect_limits, periodic: the configuration space (see :func:`~torch_manifold.sample_manifold`).
        seed: seed of the random number generator.
        backend: the array type of the solver loop, as in :func:`~torch_manifold.sample_manifold` (the same
            kernels as the traversal, so timings compare like with like).

    Returns:
        :class:`ManifoldSamples` with ``method="random_ik"`` (component ids are all 0: random IK does not
        know connectivity). Warns if fewer than ``n_samples`` converged.

    Raises:
        ManifoldError: bad ``n_samples`` / target; UnreachableTargetError: no guess converged for a target.
    """
    t0 = time.perf_counter()
    if int(n_samples) < 1:
        raise ManifoldError(f"n_samples must be >= 1, got {n_samples!r}")
    check_positive(tol, "tol")
    n_samples = int(n_samples)
    targets = task.check_target(target)
    T = targets.shape[0]
    if T == 0:
        raise ManifoldError("target holds no rows: pass at least one target (value_dim,) or (T, value_dim)")
    space = resolve_space(task, periodic, respect_limits)
    kernel = kernel_for(task, backend)
    gen = None
    if seed is not None:
        gen = torch.Generator(device=task.device)
        gen.manual_seed(int(seed))
    step = DampedStep(damping=float(damping), max_step=float(max_step))
    xp, ta, sp = kernel.xp, kernel.array(targets), space.for_arrays(kernel.xp)  # the loop runs in the kernel's arrays
    have = xp.indices((T,), ta)
    qs, rns, tis, tried = [], [], [], []
    rounds = 0
    for rounds in range(1, max_rounds + 1):  # noqa: B007 - the last value is reported
        need = n_samples - have
        total = int(need.sum())
        if total == 0:
            break
        ti = xp.repeat(xp.arange(T, ta), need, 0)
        q = sp.constrain(kernel.array(random_configurations(task, total, gen)))
        rq, rn, ok = _solve_round(kernel, q, ta if T == 1 else ta[ti], T > 1, tol, step, int(max_iter), sp,
                                  sequential)
        qs.append(rq[ok])
        rns.append(rn[ok])
        tis.append(ti[ok])
        tried.append((ti, rn))
        have = have + xp.bincount(ti[ok], minlength=T)
    if bool((have == 0).any()):
        bad = int(xp.nonzero(have == 0)[0])
        raise UnreachableTargetError(
            f"target {bad} looks unreachable: no random guess converged in {rounds} rounds; best residual "
            f"{_best_residual(tried, bad):.3g} (tol {tol:g})"
        )
    if bool((have < n_samples).any()):
        warnings.warn(f"random_ik_samples: only {int(have.min())} of {n_samples} guesses converged for some target",
                      ManifoldWarning, stacklevel=2)
    q, rn, ti = (kernel.tensor(xp.concat(x), targets) for x in (qs, rns, tis))
    return ManifoldSamples(
        q=q,
        residual_norm=rn,
        component=torch.zeros_like(ti),
        task_index=ti,
        targets=targets,
        n_components=1,
        method="random_ik",
        settings=dict(n_samples=n_samples, tol=tol, max_iter=max_iter, damping=damping, max_step=max_step,
                      max_rounds=max_rounds, sequential=sequential, seed=seed, rounds=rounds,
                      periodic=space.periodic, respect_limits=space.enforces_limits),
        elapsed=time.perf_counter() - t0,
        components_per_target=torch.ones(T, dtype=torch.long, device=task.device),
    )
