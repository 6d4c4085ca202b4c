"""The paper's baseline: solutions of IK from random seeds (no traversal)."""
from __future__ import annotations

import time
import warnings

import torch

from ..errors import ManifoldError
from ..tasks.base import TaskMap
from ..validation import check_positive
from .samples import ManifoldSamples
from .solve import gauss_newton, random_configurations

Tensor = torch.Tensor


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
    seed: int | None = None,
) -> ManifoldSamples:
    """``n_samples`` IK solutions per target from seeds uniform in the joint limits.

    Seeds are solved by the same damped Gauss-Newton as :func:`solve_ik`; seeds that do not
    converge are replaced by fresh ones for up to ``max_rounds`` rounds.

    Args:
        task: the task map.
        target: ``(value_dim,)`` or ``(T, value_dim)``.
        n_samples: solutions wanted per target.
        sequential: solve the seeds one at a time in a Python loop (mirrors the per-solve cost of
            a non-batched IK as in the paper's timing); default is one batch per round.
        seed: seed of the random seeds.

    Returns:
        :class:`ManifoldSamples` with ``method="random_ik"`` (component ids are all 0: random
        IK does not know connectivity). Warns if fewer than ``n_samples`` converged.

    Raises:
        ValueError: bad ``n_samples`` / target, or no seed converged for some target.
    """
    t0 = time.perf_counter()
    if int(n_samples) < 1:
        raise ManifoldError(f"n_samples must be >= 1, got {n_samples!r}")
    check_positive(tol, "tol")
    n_samples = int(n_samples)
    targets = task.check_target(target)
    T = targets.shape[0]
    gen = None
    if seed is not None:
        gen = torch.Generator(device=task.device)
        gen.manual_seed(int(seed))
    have = torch.zeros(T, dtype=torch.long, device=task.device)
    qs, rns, tis = [], [], []
    best = torch.full((T,), float("inf"), dtype=task.dtype, device=task.device)
    rounds = 0
    for rounds in range(1, max_rounds + 1):
        need = (n_samples - have).clamp(min=0)
        total = int(need.sum())
        if total == 0:
            break
        ti = torch.repeat_interleave(torch.arange(T, device=task.device), need)
        q = task.wrap(random_configurations(task, total, gen))
        t = targets if T == 1 else targets[ti]
        if sequential:
            outs = [gauss_newton(task, q[i:i + 1], t if T == 1 else t[i:i + 1], tol, max_iter, damping, max_step)
                    for i in range(total)]
            rq = torch.cat([o.q for o in outs])
            rn = torch.cat([o.residual_norm for o in outs])
            ok = torch.cat([o.converged for o in outs])
        else:
            res = gauss_newton(task, q, t, tol, max_iter, damping, max_step)
            rq, rn, ok = res.q, res.residual_norm, res.converged
        best = best.scatter_reduce(0, ti, torch.nan_to_num(rn, nan=float("inf")), "amin")
        qs.append(rq[ok])
        rns.append(rn[ok])
        tis.append(ti[ok])
        have = have + torch.bincount(ti[ok], minlength=T)
    if bool((have == 0).any()):
        bad = int((have == 0).nonzero()[0, 0])
        raise ManifoldError(
            f"target {bad} looks unreachable: no random seed converged in {rounds} rounds; best residual "
            f"{float(best[bad]):.3g} (tol {tol:g})"
        )
    if bool((have < n_samples).any()):
        warnings.warn(f"random_ik_samples: only {int(have.min())} of {n_samples} seeds converged for some target",
                      RuntimeWarning, stacklevel=2)
    ti = torch.cat(tis)
    return ManifoldSamples(
        q=torch.cat(qs),
        residual_norm=torch.cat(rns),
        component=torch.zeros_like(ti),
        task_index=ti,
        targets=targets,
        n_components=1,
        method="random_ik",
        settings=dict(n_samples=n_samples, tol=tol, max_iter=max_iter, damping=damping, max_step=max_step,
                      max_rounds=max_rounds, sequential=sequential, seed=seed, rounds=rounds),
        elapsed=time.perf_counter() - t0,
        components_per_target=torch.ones(T, dtype=torch.long, device=task.device),
    )
