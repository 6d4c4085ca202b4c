"""``sample_manifold``: initial search, traversal, component reseeding and families in one call."""
from __future__ import annotations

import time
import warnings
from typing import Any

import torch

from ..errors import ManifoldError, ManifoldTypeError
from ..space import JointSpace, min_distance_within_groups, resolve_periodic
from ..tasks.base import TaskMap
from ..validation import as_batch, check_positive
from .explore import explore_frontier
from .samples import ManifoldSamples
from .solve import IKResult, gauss_newton, random_configurations
from .traverse import trace_curves

Tensor = torch.Tensor

METHODS = ("newton", "zigzag")


def _generator(seed: int | None, task: TaskMap) -> torch.Generator | None:
    if seed is None:
        return None
    g = torch.Generator(device=task.device)
    g.manual_seed(int(seed))
    return g


def initial_search(
    task: TaskMap,
    targets: Tensor,
    n_seeds: int,
    q0: Tensor | None,
    tol: float,
    max_iter: int,
    damping: float,
    first_only: bool,
    generator: torch.Generator | None,
    space: JointSpace,
    need: int = 1,
    skip_unreachable: bool = False,
) -> tuple[IKResult, int]:
    """Batched Gauss-Newton from ``S`` seeds per target (user seeds ``q0`` first, then random ones).

    ``targets: (T, value_dim)``. With ``first_only`` the solver stops once every target has one
    converged seeds (``need`` of them). Returns the result over ``(T * S)`` rows (target-major) and ``S``. Raises
    ``ValueError`` naming the best residual for a target that no seed reached (with
    ``skip_unreachable`` only if no target at all was reached).
    """
    T = targets.shape[0]
    seeds = random_configurations(task, T * n_seeds, generator).view(T, n_seeds, task.n)
    if q0 is not None:
        seeds = torch.cat((q0.unsqueeze(0).expand(T, -1, -1), seeds), 1)
    S = seeds.shape[1]
    q = space.wrap(seeds.reshape(T * S, task.n))
    t = targets if T == 1 else targets.repeat_interleave(S, 0)
    res = gauss_newton(task, q, t, tol, max_iter, damping, groups=T if first_only else None, wrap=space.wrap,
                       need=need)
    conv = res.converged.view(T, S)
    reached = conv.any(1)
    if not bool(reached.all()) and not (skip_unreachable and bool(reached.any())):
        bad = int((~reached).nonzero()[0, 0])
        best = float(torch.nan_to_num(res.residual_norm.view(T, S)[bad], nan=float("inf")).min())
        raise ManifoldError(
            f"target {bad} looks unreachable: best residual {best:.3g} (tol {tol:g}) after "
            f"{res.iterations} Gauss-Newton iterations from {S} seeds; check the target or raise "
            f"n_seeds / init_iter"
        )
    return res, S


def sample_manifold(
    task: TaskMap,
    target: Tensor,
    method: str = "newton",
    step: float = 0.5,
    *,
    tol: float = 1e-6,
    q0: Tensor | None = None,
    n_seeds: int = 16,
    init_iter: int = 100,
    max_components: int = 1,
    n_restarts: int = 32,
    n_starts: int = 1,
    respect_limits: bool | None = None,
    periodic: Tensor | bool | None = None,
    predictor: str = "secant",
    max_steps: int = 1000,
    max_samples: int = 20000,
    newton_iter: int = 10,
    gamma: float = 1.05,
    zigzag_iter: int = 10,
    closure_skip: int = 3,
    dedup: float = 0.5,
    damping: float = 1e-3,
    on_budget: str = "warn",
    on_unreachable: str = "raise",
    seed: int | None = None,
) -> ManifoldSamples:
    """Sample the solution manifold(s) ``{q : f(q) = p*}`` by Jacobian-guided traversal.

    1. Initial search: batched damped Gauss-Newton from ``n_seeds`` random seeds per target
       (plus the rows of ``q0``) until ``||r|| <= tol``.
    2. Traversal along ``Null(J)`` with step ``beta = step``: for a 1-D null space (``m = n - 1``)
       both directions from the start are walked as one batch until the walk comes back within
       ``beta`` of an earlier sample (closure, periodic distance) or leaves the joint limits; for a
       ``k``-D null space a frontier over the null-space basis at spacing ``beta`` is grown.
       ``method="newton"`` projects each step back with Gauss-Newton to ``tol``;
       ``method="zigzag"`` overshoots with gain ``gamma > 1`` until the manifold is crossed.
    3. Components (``max_components > 1``): ``n_restarts`` random seeds per target are solved;
       a converged seed farther than ``beta`` from every sample of its target starts a new
       component, until no such seed is left or ``max_components`` is reached.

    Args:
        task: the task map (``task.n > task.m``).
        target: ``(value_dim,)`` one target, or ``(T, value_dim)`` a family; all targets of a
            family are traversed in the same batched loop and ``task_index`` records the row.
        method: ``"newton"`` or ``"zigzag"``.
        step: the tangent step ``beta`` in radians (> 0).
        tol: residual tolerance of the projection and of the initial search.
        q0: optional seeds ``(n,)`` or ``(S, n)`` tried first for every target.
        n_seeds: random seeds per target for the initial search.
        init_iter: iteration budget of the initial search.
        max_components: components to look for per target (1 = trace the first one only).
        n_restarts: random seeds per target used to find further components.
        n_starts: 1-D traversal from up to this many distinct converged seeds per target at once
            (pairwise farther than ``2 beta``); walks close on every walk's samples, so the loop
            is covered in about ``1 / n_starts`` of the steps (each meeting point adds about one
            sample), and walks that meet count as one component. 1 (default) is the paper's
            single-start traversal.
        respect_limits: stop walks at ``[task.lower, task.upper]`` (open arcs are then traced
            in both directions from the start); otherwise periodic joints just wrap. ``None``
            (default) = on exactly when some joint neither wraps (under ``periodic``) nor is
            unlimited, e.g. the Panda's limited revolute joints: a walk there could otherwise run
            off to infinity. Pass ``periodic=True`` for the paper's wrapped space ``[-pi, pi]^n``.
        periodic: joints that wrap to ``[-pi, pi)`` (closure uses the wrapped distance): ``None``
            = the task's ``periodic`` buffer, ``True`` = every joint (the paper's configuration
            space ``[-pi, pi]^n``, e.g. for a chain whose revolute joints have limits), ``False``
            = none, or an ``(n,)`` mask.
        predictor: ``"secant"`` (default, ``q + beta (1.5 v_k - 0.5 v_{k-1})``: follows the
            curvature so the projection needs fewer iterations) or ``"tangent"`` (the paper's
            ``q + beta v_k``). 1-D traversal only; the k-D frontier always uses the tangent.
        max_steps: steps per walk direction (the budget of a 1-D traversal).
        max_samples: sample budget of a k-D exploration.
        newton_iter: Gauss-Newton iterations allowed per step.
        gamma: zigzag gain (> 1). On a linear residual one step maps ``r -> (1 - gamma) r``: it
            crosses the manifold at once and leaves ``|1 - gamma|`` of the residual. The default
            1.05 still crosses in one step on the planar benchmark at beta <= 1 and gives the
            paper's sample counts (11 / 15 / 29 / 141) with mean residuals 1e-2 .. 2e-6; larger
            gains save a few evaluations at large beta but leave far larger residuals
            (gamma = 1.5: 0.27 at beta = 1.5).
        zigzag_iter: zigzag corrections allowed per step.
        closure_skip: samples this many steps along the walk never count for closure.
        dedup: k-D exploration keeps a sample only if it is ``>= dedup * beta`` from the others.
        damping: Levenberg-Marquardt ``mu`` (``lam = mu ||r||^2``).
        on_budget: ``"warn"``, ``"raise"`` or ``"ignore"`` when a budget ends a traversal early.
        on_unreachable: ``"raise"`` (default) or ``"skip"``: leave out the targets of a family that
            no seed reached (with a warning; ``settings["unreachable"]`` lists them and their
            ``components_per_target`` is 0). A single unreachable target always raises.
        seed: seed of the random seeds (``None``: the global torch RNG).

    Returns:
        :class:`ManifoldSamples`.

    Raises:
        ValueError: bad method, step, target (shape, NaN), seed shape, no redundancy, or an
        unreachable target (the message names the best residual reached).
    """
    t_start = time.perf_counter()
    if not isinstance(task, TaskMap):
        raise ManifoldTypeError(f"task must be a TaskMap, got {type(task).__name__}")
    if method not in METHODS:
        raise ManifoldError(f"method must be one of {METHODS}, got {method!r}")
    beta = check_positive(step, "step (beta)")
    check_positive(tol, "tol")
    if task.n <= task.m:
        raise ManifoldError(
            f"the task has no redundancy (n={task.n} joints, m={task.m} task dimensions): the "
            f"solution set is not a manifold to traverse"
        )
    if method == "zigzag" and not float(gamma) > 1.0:
        raise ManifoldError(f"gamma must be > 1 for the zigzag method, got {gamma!r}")
    if predictor not in ("secant", "tangent"):
        raise ManifoldError(f"predictor must be 'secant' or 'tangent', got {predictor!r}")
    if on_unreachable not in ("raise", "skip"):
        raise ManifoldError(f"on_unreachable must be 'raise' or 'skip', got {on_unreachable!r}")
    if on_budget not in ("warn", "raise", "ignore"):
        raise ManifoldError(f"on_budget must be 'warn', 'raise' or 'ignore', got {on_budget!r}")
    for name, val in (("n_seeds", n_seeds), ("max_components", max_components), ("max_steps", max_steps),
                      ("max_samples", max_samples), ("n_starts", n_starts)):
        if int(val) < 1:
            raise ManifoldError(f"{name} must be >= 1, got {val!r}")
    targets = task.check_target(target)
    T = targets.shape[0]
    if q0 is not None:
        q0, _ = as_batch(q0, task.n, "q0")
        q0 = q0.to(device=task.device, dtype=task.dtype)
    gen = _generator(seed, task)
    space = resolve_periodic(task, periodic)
    if respect_limits is None:
        bounded = torch.isfinite(task.lower) & torch.isfinite(task.upper)
        respect_limits = bool((bounded & ~space.periodic).any())
    k = task.n - task.m

    n_starts = int(n_starts) if k == 1 else 1
    init, S = initial_search(task, targets, int(n_seeds), q0, tol, int(init_iter), damping, True, gen, space,
                             need=min(n_starts, int(n_seeds)), skip_unreachable=on_unreachable == "skip")
    conv = init.converged.view(T, S)
    reached = conv.any(1)
    unreachable = (~reached).nonzero().squeeze(-1).tolist()
    if unreachable:
        warnings.warn(f"sample_manifold: skipping {len(unreachable)} unreachable targets {unreachable[:10]}"
                      f"{'...' if len(unreachable) > 10 else ''}", RuntimeWarning, stacklevel=2)
    if respect_limits:
        within = ((init.q >= task.lower) & (init.q <= task.upper)).all(-1).view(T, S)
        if not bool((conv & within).any(1).all()):  # solutions found, but none inside the limits yet
            init, S = initial_search(task, targets, int(n_seeds), q0, tol, int(init_iter), damping, False, gen, space,
                                     skip_unreachable=on_unreachable == "skip")
            within = ((init.q >= task.lower) & (init.q <= task.upper)).all(-1).view(T, S)
        conv = init.converged.view(T, S) & within
        if not bool((conv.any(1) | ~reached).all()):
            bad = int((~conv.any(1)).nonzero()[0, 0])
            raise ManifoldError(f"target {bad}: no solution inside the joint limits was found from {S} seeds "
                             f"(respect_limits=True); raise n_seeds or check the target")
    starts, start_mask = _distinct_starts(init.q.view(T, S, task.n), conv, n_starts, 2.0 * beta, space)

    def traverse(q_start: Tensor, owner: Tensor, mask: Tensor | None = None):
        """Samples, residuals, target index, component within this round, pieces per owner, budget, info."""
        tg = targets if T == 1 else targets[owner]
        if k == 1:
            tr = trace_curves(task, q_start, tg, beta, method, tol, int(max_steps), int(newton_iter), float(gamma),
                              int(zigzag_iter), bool(respect_limits), int(closure_skip), damping, space, predictor,
                              mask)
            info = {"closed": tr.closed, "budget_hit": tr.budget_hit, "failed_walks": tr.failed,
                    "limit_stops": tr.at_limit, "steps": tr.steps}
            piece, n_pieces = tr.piece, tr.n_pieces
        else:
            tr = explore_frontier(task, q_start, tg, beta, method, tol, int(max_samples), int(newton_iter),
                                  float(gamma), int(zigzag_iter), bool(respect_limits), float(dedup), damping, space)
            info = {"budget_hit": tr.budget_hit, "waves": tr.waves}
            piece = torch.zeros_like(tr.start)
            n_pieces = torch.ones(q_start.shape[0], dtype=torch.long, device=task.device)
        return tr.q, tr.residual_norm, owner[tr.start], piece, n_pieces, tr.budget_hit, info

    comp_count = torch.zeros(T, dtype=torch.long, device=task.device)
    qs, rns, tis, cps, infos = [], [], [], [], []
    owner = reached.nonzero().squeeze(-1)
    if unreachable:
        starts = starts[owner]
        start_mask = None if start_mask is None else start_mask[owner]
    budget_targets = torch.zeros(T, dtype=torch.bool, device=task.device)
    pool = None
    mask = start_mask
    while True:
        q_s, rn_s, ti_s, piece, n_pieces, bh, info = traverse(starts, owner, mask)
        qs.append(q_s)
        rns.append(rn_s)
        tis.append(ti_s)
        cps.append(comp_count[ti_s] + piece)
        infos.append(info)
        budget_targets[owner[bh]] = True
        comp_count[owner] += n_pieces
        mask = None
        if bool((comp_count >= max_components)[reached].all()):
            break
        if pool is None:  # restart seeds, solved once for the whole component search
            pool = restart_pool(task, targets, int(n_restarts), tol, int(init_iter), damping, gen, space,
                                bool(respect_limits))
        pool_q, pool_t = pool
        if pool_q.shape[0] == 0:
            break
        dist = min_distance_within_groups(pool_q, pool_t, torch.cat(qs), torch.cat(tis), space)
        uncovered = (dist > beta) & (comp_count[pool_t] < max_components) & reached[pool_t]
        pool_q, pool_t = pool_q[uncovered], pool_t[uncovered]
        if pool_q.shape[0] == 0:
            break
        idx = torch.arange(pool_q.shape[0], device=task.device)
        pick = torch.full((T,), pool_q.shape[0], dtype=torch.long, device=task.device)
        pick = pick.scatter_reduce(0, pool_t, idx, "amin")
        owner = (pick < pool_q.shape[0]).nonzero().squeeze(-1)
        chosen = pick[owner]
        starts = pool_q[chosen]
        keep = torch.ones(pool_q.shape[0], dtype=torch.bool, device=task.device)
        keep[chosen] = False
        pool = (pool_q[keep], pool_t[keep])

    if bool(budget_targets.any()) and on_budget != "ignore":
        which = budget_targets.nonzero().squeeze(-1).tolist()
        msg = (f"sample_manifold: the budget (max_steps={max_steps} per direction for 1-D, "
               f"max_samples={max_samples} for k-D) ran out before the traversal closed for targets "
               f"{which[:10]}{'...' if len(which) > 10 else ''}; those samples cover only part of the "
               f"manifold (raise the budget or the step)")
        if on_budget == "raise":
            raise RuntimeError(msg)
        warnings.warn(msg, RuntimeWarning, stacklevel=2)

    settings: dict[str, Any] = dict(
        step=beta, tol=tol, n_seeds=int(n_seeds), init_iter=int(init_iter), max_components=int(max_components),
        n_restarts=int(n_restarts), respect_limits=bool(respect_limits), max_steps=int(max_steps),
        max_samples=int(max_samples), newton_iter=int(newton_iter), gamma=float(gamma),
        zigzag_iter=int(zigzag_iter), closure_skip=int(closure_skip), dedup=float(dedup), damping=float(damping),
        n_starts=n_starts, seed=seed, periodic=space.periodic, predictor=predictor, manifold_dim=k,
        init_iterations=init.iterations, budget_hit=budget_targets, traversals=infos, unreachable=unreachable,
    )
    return ManifoldSamples(
        q=torch.cat(qs),
        residual_norm=torch.cat(rns),
        component=torch.cat(cps),
        task_index=torch.cat(tis),
        targets=targets,
        n_components=int(comp_count.max()),
        method=method,
        settings=settings,
        elapsed=time.perf_counter() - t_start,
        components_per_target=comp_count,
    )


def _distinct_starts(
    cand: Tensor, ok: Tensor, count: int, min_distance: float, space: JointSpace
) -> tuple[Tensor, Tensor | None]:
    """Up to ``count`` converged seeds per target, pairwise farther than ``min_distance``.

    ``cand: (T, S, n)``, ``ok: (T, S)`` -> starts ``(T, n)`` (``count == 1``) or ``(T, count, n)``
    with a ``(T, count)`` mask of the slots that found a seed (the first slot always does).
    """
    T = cand.shape[0]
    rows = torch.arange(T, device=cand.device)
    first = ok.to(torch.int8).argmax(1)
    if count == 1:
        return cand[rows, first], None
    chosen = [first]
    found = [torch.ones(T, dtype=torch.bool, device=cand.device)]
    free = ok.clone()
    for _ in range(1, count):
        last = cand[rows, chosen[-1]]  # (T, n)
        free = free & (space.sqdist(cand, last.unsqueeze(1)) > min_distance**2)
        has = free.any(1)
        pick = torch.where(has, free.to(torch.int8).argmax(1), first)
        chosen.append(pick)
        found.append(has & found[-1])
        free[rows, pick] = False
    idx = torch.stack(chosen, 1)
    return cand[rows[:, None], idx], torch.stack(found, 1)


def restart_pool(
    task: TaskMap, targets: Tensor, n_restarts: int, tol: float, max_iter: int, damping: float,
    generator: torch.Generator | None, space: JointSpace, respect_limits: bool,
) -> tuple[Tensor, Tensor]:
    """Solve ``n_restarts`` random seeds per target to convergence; return the converged
    configurations ``(Q, n)`` (inside the joint limits if ``respect_limits``) and their target
    index ``(Q,)``."""
    T = targets.shape[0]
    seeds = space.wrap(random_configurations(task, T * n_restarts, generator))
    t = targets if T == 1 else targets.repeat_interleave(n_restarts, 0)
    res = gauss_newton(task, seeds, t, tol, max_iter, damping, wrap=space.wrap)
    ti = torch.arange(T, device=task.device).repeat_interleave(n_restarts)
    ok = res.converged
    if respect_limits:
        ok = ok & ((res.q >= task.lower) & (res.q <= task.upper)).all(-1)
    return res.q[ok], ti[ok]
