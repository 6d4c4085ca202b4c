"""``sample_manifold``: resolve settings, initial search, trace, components, assemble."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import torch

from ..space import min_distance_within_groups
from .diagnostics import budget_message, degeneracy_warnings, emit
from .free_arcs import mark_free
from .frontier import explore_frontier
from .progress import progress_bar
from .samples import ManifoldSamples
from .seeds import Guesses, distinct_starts, initial_search, restart_pool
from .settings import Run, apply_renames, resolve_run
from .tracer import trace_curves

Tensor = torch.Tensor


@dataclass
class _Pieces:
    """Samples collected over the rounds of the component search."""

    q: list[Tensor] = field(default_factory=list)
    rn: list[Tensor] = field(default_factory=list)
    target: list[Tensor] = field(default_factory=list)
    component: list[Tensor] = field(default_factory=list)
    info: list[dict[str, Any]] = field(default_factory=list)
    closed: Tensor | None = None  # (T,) some 1-D walk of the target closed
    starts: Tensor | None = None  # (T_reached, S, n) the starts of the first round
    conditioning: Tensor | None = None  # (T,) sigma_min / sigma_max of the Jacobian at the first start


def sample_manifold(task, target: Tensor, method: str = "newton", step: float = 0.5, *, tol: float = 1e-6,
                    q0: Tensor | None = None, n_guesses: int = 16, init_iter: int = 100, max_components: int = 1,
                    n_component_guesses: int = 32, n_walk_starts: int = 1, respect_limits: bool | None = None,
                    periodic: Tensor | bool | None = None, predictor: str = "secant", max_steps: int = 1000,
                    max_samples: int = 20000, newton_iter: int = 10, gamma: float = 1.05, zigzag_iter: int = 10,
                    closure_skip: int = 3, dedup: float = 0.7, damping: float = 1e-3, on_budget: str = "warn",
                    on_unreachable: str = "raise", seed: int | None = None, progress: bool = False,
                    backend: str = "auto", collision: Any = None, collision_margin: float = 0.0,
                    **deprecated: Any) -> ManifoldSamples:
    """Sample the solution manifold(s) ``{q : f(q) = p*}`` by Jacobian-guided traversal.

    1. Initial search: batched damped Gauss-Newton from ``n_guesses`` random guesses per target (plus the
       rows of ``q0``) until ``||r|| <= tol``, inside the enforced joint limits.
    2. Traversal along ``Null(J)`` with step ``beta = step``: for a 1-D null space (``m = n - 1``) both
       directions from the start are walked as one batch until the walk comes back within ``beta`` of an
       earlier sample (closure, periodic distance) or leaves the enforced joint limits; for a ``k``-D null
       space a frontier over the null-space basis at spacing ``beta`` is grown. ``method="newton"``
       projects each step back with Gauss-Newton to ``tol``; ``method="zigzag"`` overshoots with gain
       ``gamma`` until the manifold is crossed.
    3. Components (``max_components > 1``): ``n_component_guesses`` random guesses per target are solved; a
       converged guess farther than ``beta`` from every sample of its target starts a new component, until
       none is left or ``max_components`` is reached.

    Args:
        task: the task map (``task.n > task.m``).
        target: ``(value_dim,)`` one target, or ``(T, value_dim)`` a family; all targets of a family are
            traversed in the same batched loop and ``task_index`` records the row.
        method: ``"newton"`` or ``"zigzag"``.
        step: the tangent step ``beta`` in radians (> 0).
        tol: residual tolerance of the correction and of the initial search.
        q0: optional initial guesses tried first: ``(n,)`` or ``(S, n)`` for every target, or ``(T, S, n)``
            per target (e.g. a tracking of the family: each target's walk starts from its own solution).
        n_guesses: random initial guesses per target (was ``n_seeds``).
        init_iter: iteration budget of the initial search.
        max_components: components to look for per target (1 = trace the first one only).
        n_component_guesses: random guesses per target used to find further components (was ``n_restarts``).
        n_walk_starts: 1-D traversal from up to this many distinct converged guesses per target at once
            (pairwise farther than ``2 beta``; was ``n_starts``); walks close on every walk's samples, so the
            loop is covered in about ``1 / n_walk_starts`` of the steps, and walks that meet count as one
            component. 1 (default) is the paper's single-start traversal.
        respect_limits: enforce the joint limits (walks stop at them, guesses are kept inside): ``None``
            (default) = exactly when some joint has finite limits and does not wrap (e.g. the Panda); see
            :mod:`torch_manifold.space`. Pass ``periodic=True`` for the paper's wrapped space ``[-pi, pi]^n``.
        periodic: joints that wrap to ``[-pi, pi)``: ``None`` = the task's ``periodic`` buffer, ``True`` =
            every joint, ``False`` = none, or an ``(n,)`` mask. Recorded in ``settings["periodic"]`` (the GP
            fit reads it).
        predictor: ``"secant"`` (default, ``q + beta (1.5 v_k - 0.5 v_{k-1})``) or ``"tangent"`` (the paper's
            ``q + beta v_k``). 1-D traversal only.
        max_steps: steps per walk direction (the budget of a 1-D traversal).
        max_samples: sample budget of a k-D exploration.
        newton_iter: Gauss-Newton corrections allowed per step.
        gamma: zigzag gain, ``1 < gamma < 2``. One step maps a linear residual ``r -> (1 - gamma) r``: it
            crosses the manifold at once and leaves ``|1 - gamma|`` of the residual.
        zigzag_iter: zigzag corrections allowed per step.
        closure_skip: samples this many steps along the walk never count for closure.
        dedup: k-D exploration keeps a sample only if it is ``>= dedup * beta`` from the others. The default
            0.7 grows about one sample per ``beta^k`` of manifold volume with every point of the manifold
            within ``beta`` of a sample; smaller values pack samples denser (0.5: about twice as many).
        damping: Levenberg-Marquardt damping (``lam = damping ||r||^2``) of the initial search and frontier.
        on_budget: ``"warn"``, ``"raise"`` or ``"ignore"`` when a budget ends a traversal early.
        on_unreachable: ``"raise"`` (default) or ``"skip"``: leave out the targets of a family that no guess
            reached (warned; ``settings["unreachable"]`` lists them). A single unreachable target always raises.
        seed: seed of the random number generator (``None``: the global torch RNG).
        progress: show a progress bar (tqdm, if installed) for runs longer than a second.
        collision: a :class:`~torch_manifold.collision.CollisionModel` or any callable ``q -> (B,)`` (bools:
            free; floats: signed distance in metres). The walk goes on through collisions so the free arcs
            beyond are found; every sample is then marked (``free``, ``clearance``) and the free arcs become
            ``free_component`` (see :mod:`torch_manifold.sampling.free_arcs`).
        collision_margin: a sample is free when its signed distance is above this (metres).
        backend: ``"auto"`` (default: the small-batch loops run on numpy when the task offers a numpy kernel
            and lives on the CPU in float64, see :mod:`torch_manifold.arrays`), ``"torch"`` or ``"numpy"``.
            Both give the same samples.

    Returns:
        :class:`ManifoldSamples`.

    Raises:
        ManifoldError: bad method, step, target (shape, NaN), guess shape, or no redundancy;
        UnreachableTargetError: no guess reached a target (the message names the best residual);
        BudgetExceededError: with ``on_budget="raise"``.

    Warns:
        ManifoldWarning: a budget ran out, walks failed, a loop closed after very few samples (the step is
        coarse against the manifold), a start is near a singular configuration, ``tol`` is below the
        floating-point resolution, or targets of a family were skipped.
    """
    t_start = time.perf_counter()
    options = apply_renames(dict(
        tol=tol, q0=q0, n_guesses=n_guesses, init_iter=init_iter, max_components=max_components,
        n_component_guesses=n_component_guesses, n_walk_starts=n_walk_starts, respect_limits=respect_limits,
        periodic=periodic, predictor=predictor, max_steps=max_steps, max_samples=max_samples,
        newton_iter=newton_iter, gamma=gamma, zigzag_iter=zigzag_iter, closure_skip=closure_skip, dedup=dedup,
        damping=damping, on_budget=on_budget, on_unreachable=on_unreachable, seed=seed, progress=progress,
        backend=backend, **deprecated))
    unknown = set(options) - set(_KEYWORDS)
    if unknown:
        from ..errors import ManifoldTypeError

        raise ManifoldTypeError(f"sample_manifold() got unexpected keyword arguments {sorted(unknown)}")
    run = resolve_run(task, target, method, step, options)
    found = initial_search(task, run.kernel, run.targets, run.n_guesses, run.q0, run.trace.tol, run.init_iter,
                           run.damping, run.space, run.generator, need=min(run.n_walk_starts, run.n_guesses),
                           skip_unreachable=run.on_unreachable == "skip")
    pieces, counts, budget = _trace_components(run, found)
    samples = _assemble(run, found, pieces, counts, budget, t_start)
    if collision is not None:
        by_path = run.manifold_dim == 1 and run.n_walk_starts == 1  # one path per component: split into runs
        samples = mark_free(samples, collision, run.space, float(collision_margin), by_path=by_path)
        samples.elapsed = time.perf_counter() - t_start
    return samples


_KEYWORDS = ("tol", "q0", "n_guesses", "init_iter", "max_components", "n_component_guesses", "n_walk_starts",
             "respect_limits", "periodic", "predictor", "max_steps", "max_samples", "newton_iter", "gamma",
             "zigzag_iter", "closure_skip", "dedup", "damping", "on_budget", "on_unreachable", "seed", "progress",
             "backend")


def _traverse(run: Run, starts: Tensor, owner: Tensor, mask: Tensor | None):
    """One round: samples, residuals, target index, component within the round, pieces per owner, info."""
    targets = run.targets if run.targets.shape[0] == 1 else run.targets[owner]
    if run.manifold_dim == 1:
        with progress_bar(run.progress, "tracing", run.trace.max_steps) as bar:
            tr = trace_curves(run.kernel, starts, targets, run.trace, run.space, mask)
            bar(tr.steps)
        info = {"closed": tr.closed, "budget_hit": tr.budget_hit, "failed_walks": tr.failed,
                "limit_stops": tr.at_limit, "steps": tr.steps, "conditioning": tr.conditioning}
        return tr.q, tr.residual_norm, owner[tr.start], tr.piece, tr.n_pieces, tr.budget_hit, info
    with progress_bar(run.progress, "exploring", run.max_samples) as bar:
        fr = explore_frontier(run.task, starts.reshape(-1, run.task.n), targets, run.trace, run.max_samples,
                              run.dedup, run.space, progress=bar)
    info = {"budget_hit": fr.budget_hit, "waves": fr.waves, "conditioning": fr.conditioning}
    n_pieces = torch.ones(starts.shape[0], dtype=torch.long, device=starts.device)
    return fr.q, fr.residual_norm, owner[fr.start], torch.zeros_like(fr.start), n_pieces, fr.budget_hit, info


def _trace_components(run: Run, found: Guesses) -> tuple[_Pieces, Tensor, Tensor]:
    """Trace the first component of every reached target, then further ones from the restart pool."""
    T = run.targets.shape[0]
    dev = run.task.device
    reached = found.reached
    starts, mask = distinct_starts(found, run.n_walk_starts, 2.0 * run.trace.step, run.space)
    owner = reached.nonzero().squeeze(-1)
    starts, smask = starts[owner], mask[owner]
    first_starts = starts
    smask_opt: Tensor | None = smask if run.n_walk_starts > 1 else None
    counts = torch.zeros(T, dtype=torch.long, device=dev)
    budget = torch.zeros(T, dtype=torch.bool, device=dev)
    closed = torch.zeros(T, dtype=torch.bool, device=dev)
    pieces = _Pieces()
    pool = None
    while True:
        q, rn, ti, piece, n_pieces, bh, info = _traverse(run, starts, owner, smask_opt)
        pieces.q.append(q)
        pieces.rn.append(rn)
        pieces.target.append(ti)
        pieces.component.append(counts[ti] + piece)
        pieces.info.append(info)
        budget[owner[bh]] = True
        if "closed" in info:
            closed[owner[info["closed"]]] = True
        counts[owner] += n_pieces
        if bool((counts >= run.max_components)[reached].all()):
            break
        if pool is None:  # restart guesses, solved once for the whole component search
            pool = restart_pool(run.task, run.kernel, run.targets, run.n_component_guesses, run.trace.tol,
                                run.init_iter, run.damping, run.space, run.generator)
        pool, picked = _next_starts(run, pool, pieces, counts, reached)
        if picked is None:
            break
        owner, starts = picked
        smask_opt = None
    pieces.closed = closed
    pieces.starts = first_starts
    pieces.conditioning = torch.full((T,), float("nan"), dtype=run.task.dtype, device=dev)
    pieces.conditioning[reached] = pieces.info[0]["conditioning"].to(run.task.dtype)
    return pieces, counts, budget


def _next_starts(run: Run, pool: tuple[Tensor, Tensor], pieces: _Pieces, counts: Tensor, reached: Tensor):
    """The first pool configuration per target farther than ``beta`` from its samples (a new component)."""
    pool_q, pool_t = pool
    if pool_q.shape[0] == 0:
        return pool, None
    dist = min_distance_within_groups(pool_q, pool_t, torch.cat(pieces.q), torch.cat(pieces.target), run.space)
    uncovered = (dist > run.trace.step) & (counts[pool_t] < run.max_components) & reached[pool_t]
    pool_q, pool_t = pool_q[uncovered], pool_t[uncovered]
    if pool_q.shape[0] == 0:
        return (pool_q, pool_t), None
    T = run.targets.shape[0]
    idx = torch.arange(pool_q.shape[0], device=pool_q.device)
    pick = torch.full((T,), pool_q.shape[0], dtype=torch.long, device=pool_q.device)
    pick = pick.scatter_reduce(0, pool_t, idx, "amin")
    owner = (pick < pool_q.shape[0]).nonzero().squeeze(-1)
    chosen = pick[owner]
    keep = torch.ones(pool_q.shape[0], dtype=torch.bool, device=pool_q.device)
    keep[chosen] = False
    return (pool_q[keep], pool_t[keep]), (owner, pool_q[chosen])


def _assemble(run: Run, found: Guesses, pieces: _Pieces, counts: Tensor, budget: Tensor,
              t_start: float) -> ManifoldSamples:
    """The :class:`ManifoldSamples` of the run, after its warnings."""
    unreachable = (~found.reached).nonzero().squeeze(-1).tolist()
    samples = ManifoldSamples(
        q=torch.cat(pieces.q), residual_norm=torch.cat(pieces.rn), component=torch.cat(pieces.component),
        task_index=torch.cat(pieces.target), targets=run.targets, n_components=int(counts.max()),
        method=run.trace.method, settings=_settings(run, found, pieces, budget, unreachable), elapsed=0.0,
        components_per_target=counts)
    if bool(budget.any()):
        emit(budget_message(run, budget), run.on_budget)
    for message in degeneracy_warnings(run, samples, unreachable):
        emit(message, "warn")
    samples.elapsed = time.perf_counter() - t_start
    return samples


def _settings(run: Run, found: Guesses, pieces: _Pieces, budget: Tensor, unreachable: list[int]) -> dict:
    t = run.trace
    return dict(
        step=t.step, tol=t.tol, n_guesses=run.n_guesses, init_iter=run.init_iter, max_components=run.max_components,
        n_component_guesses=run.n_component_guesses, respect_limits=t.respect_limits, max_steps=t.max_steps,
        max_samples=run.max_samples, newton_iter=t.newton_iter, gamma=t.gamma, zigzag_iter=t.zigzag_iter,
        closure_skip=t.closure_skip, dedup=run.dedup, damping=run.damping, n_walk_starts=run.n_walk_starts,
        seed=run.seed, backend=run.kernel.xp.name, periodic=run.space.periodic, predictor=t.predictor,
        manifold_dim=run.manifold_dim,
        init_iterations=found.iterations, budget_hit=budget, traversals=pieces.info, unreachable=unreachable,
        closed=pieces.closed, starts=pieces.starts, start_conditioning=pieces.conditioning,
    )
