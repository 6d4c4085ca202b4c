"""``sample_manifold``: resolve settings, initial search, trace, components, assemble.

Between the validated arguments and the returned :class:`ManifoldSamples` every stage works in the arrays of the
run's kernel (numpy on the small-batch fast path, torch otherwise): on a small run the glue between the stages
costs what a numpy call costs, and the result is converted to torch once, in :func:`_assemble`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import torch

from ..arrays import Array
from ..space import min_distance_within_groups
from .diagnostics import Outcome, budget_message, degeneracy_warnings, emit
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
    """Samples collected over the rounds of the component search (the kernel's arrays)."""

    q: list[Array] = field(default_factory=list)
    rn: list[Array] = field(default_factory=list)
    target: list[Array] = field(default_factory=list)
    component: list[Array] = field(default_factory=list)
    info: list[dict[str, Any]] = field(default_factory=list)
    closed: Array | None = None  # (T,) some 1-D walk of the target closed
    starts: Array | None = None  # (T_reached, S, n) the starts of the first round
    conditioning: Array | None = None  # (T,) sigma_min / sigma_max of the Jacobian at the first start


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
    found = initial_search(task, run.kernel, run.target_array, run.n_guesses, run.q0, run.trace.tol, run.init_iter,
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


def _traverse(run: Run, starts: Array, owner: Array, mask: Array | None):
    """One round: samples, residuals, target index, component within the round, pieces per owner, info (the
    kernel's arrays)."""
    xp = run.kernel.xp
    targets = run.target_array if run.targets.shape[0] == 1 else run.target_array[owner]
    if run.manifold_dim == 1:
        with progress_bar(run.progress, "tracing", run.trace.max_steps) as bar:
            tr = trace_curves(run.kernel, starts, targets, run.trace, run.space, mask)
            bar(tr.steps)
        info = {"closed": tr.closed, "budget_hit": tr.budget_hit, "failed_walks": tr.failed,
                "limit_stops": tr.at_limit, "steps": tr.steps, "conditioning": tr.conditioning}
        return tr.q, tr.residual_norm, owner[tr.start], tr.piece, tr.n_pieces, tr.budget_hit, info
    tensor = run.kernel.tensor
    with progress_bar(run.progress, "exploring", run.max_samples) as bar:  # the frontier runs on torch
        fr = explore_frontier(run.task, tensor(starts, run.targets).reshape(-1, run.task.n),
                              tensor(targets, run.targets), run.trace, run.max_samples, run.dedup, run.space,
                              progress=bar)
    q, rn, start, budget_hit, cond = (run.kernel.array(x) for x in (fr.q, fr.residual_norm, fr.start, fr.budget_hit,
                                                                     fr.conditioning))
    info = {"budget_hit": budget_hit, "waves": fr.waves, "conditioning": cond}
    return q, rn, owner[start], xp.indices(start.shape, q), xp.indices(owner.shape, q) + 1, budget_hit, info


def _trace_components(run: Run, found: Guesses) -> tuple[_Pieces, Array, Array]:
    """Trace the first component of every reached target, then further ones from the restart pool (the kernel's
    arrays: the bookkeeping of a small run costs what numpy's calls cost, not torch's)."""
    T = run.targets.shape[0]
    xp = run.kernel.xp
    reached = found.reached
    starts, mask = distinct_starts(found, run.n_walk_starts, 2.0 * run.trace.step, run.space)
    owner = xp.nonzero(reached)
    if owner.shape[0] < T:
        starts, mask = starts[owner], mask[owner]
    first_starts = starts
    smask: Array | None = mask if run.n_walk_starts > 1 else None
    counts = xp.indices((T,), starts)
    budget, closed = xp.flags((T,), starts), xp.flags((T,), starts)
    pieces = _Pieces()
    pool = None
    while True:
        q, rn, ti, piece, n_pieces, bh, info = _traverse(run, starts, owner, smask)
        pieces.q.append(q)
        pieces.rn.append(rn)
        pieces.target.append(ti)
        pieces.component.append(counts[ti] + piece)
        pieces.info.append(info)
        budget[owner[bh]] = True
        if "closed" in info:
            closed[owner[info["closed"]]] = True
        counts[owner] += n_pieces
        if bool((counts[reached] >= run.max_components).all()):
            break
        if pool is None:  # restart guesses, solved once for the whole component search
            pool = restart_pool(run.task, run.kernel, run.target_array, run.n_component_guesses, run.trace.tol,
                                run.init_iter, run.damping, run.space, run.generator)
        pool, picked = _next_starts(run, pool, pieces, counts, reached)
        if picked is None:
            break
        owner, starts = picked
        smask = None
    pieces.closed = closed
    pieces.starts = first_starts
    pieces.conditioning = xp.zeros((T,), starts) + float("nan")
    pieces.conditioning[reached] = pieces.info[0]["conditioning"]
    return pieces, counts, budget


def _next_starts(run: Run, pool: tuple[Array, Array], pieces: _Pieces, counts: Array, reached: Array):
    """The first pool configuration per target farther than ``beta`` from its samples (a new component); the pool
    ``(Q, n)`` configurations, ``(Q,)`` targets is sorted by target and stays so."""
    pool_q, pool_t = pool
    if pool_q.shape[0] == 0:
        return pool, None
    xp, tensor, like = run.kernel.xp, run.kernel.tensor, run.targets
    dist = run.kernel.array(min_distance_within_groups(
        tensor(pool_q, like), tensor(pool_t, like), tensor(xp.concat(pieces.q), like),
        tensor(xp.concat(pieces.target), like), run.space))
    uncovered = (dist > run.trace.step) & (counts[pool_t] < run.max_components) & reached[pool_t]
    pool_q, pool_t = pool_q[uncovered], pool_t[uncovered]
    if pool_q.shape[0] == 0:
        return (pool_q, pool_t), None
    first = xp.flags(pool_t.shape, pool_t, True)  # the pool is sorted by target: its first row per target
    first[1:] = pool_t[1:] != pool_t[:-1]
    chosen = xp.nonzero(first)
    owner = pool_t[chosen]
    keep = xp.flags((pool_q.shape[0],), pool_q, True)
    keep[chosen] = False
    return (pool_q[keep], pool_t[keep]), (owner, pool_q[chosen])


def _assemble(run: Run, found: Guesses, pieces: _Pieces, counts: Array, budget: Array,
              t_start: float) -> ManifoldSamples:
    """The :class:`ManifoldSamples` of the run (torch, converted once here), after its warnings."""
    xp = run.kernel.xp
    cat = xp.concat
    q, rn, component, target = cat(pieces.q), cat(pieces.rn), cat(pieces.component), cat(pieces.target)
    unreachable = xp.nonzero(~found.reached).tolist()
    failed = sum(int(i["failed_walks"].sum()) for i in pieces.info if "failed_walks" in i)
    outcome = Outcome(target, component, int(counts.max()), pieces.closed if run.manifold_dim == 1 else None,
                      pieces.conditioning, failed, unreachable)
    if bool(budget.any()):
        emit(budget_message(run, budget), run.on_budget)
    for message in degeneracy_warnings(run, outcome):
        emit(message, "warn")
    q, rn, component, target, counts_t, budget_t = _torch(run, q, rn, component, target, counts, budget)
    samples = ManifoldSamples(
        q=q, residual_norm=rn, component=component, task_index=target, targets=run.targets,
        n_components=outcome.n_components, method=run.trace.method,
        settings=_settings(run, found, pieces, budget_t, unreachable), elapsed=0.0, components_per_target=counts_t)
    samples.elapsed = time.perf_counter() - t_start
    return samples


def _torch(run: Run, *arrays: Array) -> list[Tensor]:
    """The kernel's arrays as torch tensors on the task's device."""
    return [run.kernel.tensor(x, run.targets) for x in arrays]


def _info(run: Run, info: dict[str, Any]) -> dict[str, Any]:
    """A traversal's diagnostics with its arrays as torch tensors."""
    return {k: v if isinstance(v, int) else run.kernel.tensor(v, run.targets) for k, v in info.items()}


def _settings(run: Run, found: Guesses, pieces: _Pieces, budget: Tensor, unreachable: list[int]) -> dict:
    t = run.trace
    closed, starts, conditioning = _torch(run, pieces.closed, pieces.starts, pieces.conditioning)
    return dict(
        step=t.step, tol=t.tol, n_guesses=run.n_guesses, init_iter=run.init_iter, max_components=run.max_components,
        n_component_guesses=run.n_component_guesses, respect_limits=t.respect_limits, max_steps=t.max_steps,
        max_samples=run.max_samples, newton_iter=t.newton_iter, gamma=t.gamma, zigzag_iter=t.zigzag_iter,
        closure_skip=t.closure_skip, dedup=run.dedup, damping=run.damping, n_walk_starts=run.n_walk_starts,
        seed=run.seed, backend=run.kernel.xp.name, periodic=run.space.periodic, predictor=t.predictor,
        manifold_dim=run.manifold_dim,
        init_iterations=found.iterations, budget_hit=budget, traversals=[_info(run, i) for i in pieces.info],
        unreachable=unreachable, closed=closed, starts=starts, start_conditioning=conditioning,
    )
