"""``plan_task_path``: follow a task-space path (a family of targets), choosing the redundancy.

1. *onto*: the start is brought onto the manifold of the first target and checked free;
1b. *track*: plain minimum-norm Newton tracking of the family from the start (:func:`track_family`); when it
   reaches every target with free waypoints and its densified path passes step 6, it is the plan
   (``info["route"] = "tracked"``: the obstacles were not in the way) and steps 2-4 are skipped;
2. *sample*: the family's manifolds, one batched collision-aware :func:`~torch_manifold.sample_manifold` call,
   each target's walk starting from its own solution of the start's Newton tracking along the family
   (:func:`track_family`: the branch that continues the start's), up to ``max_components`` components per
   target;
3. *layers*: layer 0 is the start, layer ``t`` the free samples of target ``t``; a shortest path by joint
   motion through the layers (dynamic programming: ``cost_t(j) = min_i cost_{t-1}(i) + |q_j - q_i|``, steps
   longer than ``max_jump`` excluded);
4. *refine*: the chosen waypoints are smoothed while each stays on its own target's manifold: the moves in
   the waypoints' null spaces that minimise the path energy ``sum_t |q_{t+1} - q_t|^2`` of the linearised
   manifolds (one block-tridiagonal solve), then the minimum-norm Newton projection of every waypoint onto
   its target; a waypoint's move is kept only if it converged, is free and keeps its clearance
   (:func:`smooth_on_manifolds`). If the smoothed path fails step 6, the layer samples themselves are tried;
5. *densify*: between layers waypoints are inserted on the manifolds of the interpolated targets
   (:mod:`.targets`: position on the segment, orientation on the great-circle arc) until consecutive ones
   are at most ``max_gap`` apart (and, with ``between_tol``, chord midpoints within it);
6. *check*: every waypoint free and inside the limits, every segment free at ``check_resolution``. A layer
   transition that fails 5 or 6 is forbidden and 3-6 repeat, up to ``max_repairs`` times.
7. *grow*: when no route passed, 2-6 run again with more coverage (:mod:`.coverage`: every component and a longer
   trace, then finer steps, then intermediate layers between the targets with transitions of any length judged by
   their densification) before the planner gives up, saying which layer and stretch of the family blocked it.

What is held: waypoint ``k`` with parameter ``s_k`` satisfies ``|f(q_k) - target_at(s_k)| <= tol``, where
``target_at(t) = targets[t]`` at the layers and the interpolation of the two neighbouring targets between
them (``plan.targets`` lists the value of every waypoint).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import torch

from ..errors import ManifoldError
from ..space import JointSpace, resolve_space
from .collision import Clearance
from .common import (
    check_configuration,
    check_count,
    check_move_limit,
    check_options,
    check_path,
    check_task,
    collision_problem,
    endpoint_problem,
    moved_problem,
    onto_manifold,
)
from .coverage import Coverage, coverage_levels, index_to_parameter, reparametrised, stretch
from .densify import densify_path, track_rows
from .layers import level_layers, sample_family
from .plan import ManifoldPlan, StageClock, failed_plan, unwrap_path
from .preference import (
    DEFAULT_WEIGHT,
    check_criterion,
    check_weight,
    criterion_values,
    edge_costs,
    record_minimum,
    value_range,
)
from .smoothing import _EnergyStep, path_energy, smooth_on_manifolds  # noqa: F401  (re-exported)
from .targets import align_family, family_interpolator

Tensor = torch.Tensor

PLANNER = "task_path"
ON_UNREACHABLE = ("raise", "fail", "skip")


def plan_task_path(task, targets: Tensor, q_start: Tensor, collision: Any = None, *, step: float = 0.1,
                   max_gap: float = 0.05, tol: float = 1e-6, between_tol: float | None = 1e-4,
                   collision_margin: float = 0.0, max_components: int = 1, smooth_iterations: int = 10,
                   on_unreachable: str = "raise", check_resolution: float | None = None,
                   periodic: Tensor | bool | None = None, respect_limits: bool | None = None,
                   max_jump: float = 1.0, max_steps: int = 30, max_repairs: int = 10,
                   max_endpoint_move: float | None = 0.1, grow: bool = True, seed: int | None = 0,
                   criterion: Any = None, criterion_weight: float = DEFAULT_WEIGHT) -> ManifoldPlan:
    """A path from ``q_start`` through the manifolds of ``targets`` in order (module docstring).

    Args:
        task: a redundant task map; targets: ``(T, value_dim)`` with ``T >= 2`` (e.g.
            :func:`torch_manifold.sampling.paper_line_targets`).
        q_start: ``(n,)`` on (or near) the manifold of ``targets[0]``, inside the enforced limits.
        collision: ``None``, a ``CollisionModel`` or a callable ``q (B, n) -> (B,)`` (see :mod:`.collision`).
        step: sampling step ``beta`` of the layers (rad).
        max_gap: largest joint-space distance between consecutive waypoints.
        tol: residual every waypoint meets against its own target.
        between_tol: a segment is also cut while its chord midpoint's residual exceeds this (``None``: gaps only).
        collision_margin: free means signed distance ``> collision_margin`` (m).
        max_components: components sampled per target (more choices for the layers).
        smooth_iterations: iterations of the refinement (step 4); 0 keeps the layer samples.
        on_unreachable: a target no guess reached: ``"raise"`` (default, :class:`UnreachableTargetError`),
            ``"fail"`` (a plan with ``success=False`` naming it) or ``"skip"`` (warned; left out, the path holds
            the interpolation of its neighbours instead; ``info["skipped_targets"]``; an unreachable first or last
            target is a failure, the path would not start or end where the family does).
        check_resolution: spacing of the collision checks inside segments (default ``max_gap / 5``).
        periodic, respect_limits: the joint space, as in :func:`~torch_manifold.sample_manifold`.
        max_jump: longest joint-space step (rad) allowed between the samples of consecutive layers (longer ones
            would switch branches of the manifolds rather than follow them).
        max_steps: tracing steps per direction of every layer's manifold (the layers cover about
            ``max_steps * step`` of self-motion either way of the tracked configuration).
        max_repairs: DP routes tried after a transition fails (each failed transition is forbidden; they are
            listed in ``info["forbidden"]`` as ``(t, i, j)``: sample ``i`` of layer ``t - 1`` to sample ``j`` of
            layer ``t``, layer 0 the start and layer ``t`` the kept target ``t``).
        grow: when the layers at the settings above give no route, sample them again with more coverage before
            giving up (:func:`.coverage.coverage_levels`: every component, finer steps, intermediate layers, and
            transitions judged by their densification rather than by ``max_jump``); ``info["coverage"]`` says which
            level planned (0: the settings above). False: the settings above only.
        max_endpoint_move: the most (rad) the start may move when it is brought onto the first target's manifold;
            farther is a failure saying so (``None``: any move, ``info["start_moved"]``).
        seed: random seed of the sampler's guesses.
        criterion: ``None`` (the shortest route) or a :class:`~torch_manifold.redundancy.Criterion` / callable
            ``q (B, n) -> (B,)``, larger is better, to keep high along the path: the layer programme weighs each
            transition by :func:`.preference.edge_costs` (its length stretched by ``exp(criterion_weight *
            shortfall)`` of its worse end, the shortfall scaled by the range over the layers' samples), the plain
            tracking is not taken as the plan, and a refinement that lowers the criterion's minimum over the layer
            waypoints is not kept.
        criterion_weight: ``>= 0``, how strongly the criterion is preferred to a short path (``0``: shortest).

    Returns:
        :class:`ManifoldPlan`; its ``path`` is continuous (periodic joints unwrapped along it from a wrapped start,
        every step the short way round), ``plan.wrapped_path`` the same rows wrapped to ``[-pi, pi)``. ``info``:
        ``start_moved`` (rad), ``route`` (``"tracked"``: the plain tracking was the plan; ``"layers"``: the layer
        programme), ``coverage`` (the level of :func:`.coverage.coverage_levels` that planned), ``skipped_targets``,
        ``samples`` (layer samples drawn, absent on the tracked route), ``repairs``
        and ``forbidden`` (see ``max_repairs``), ``smooth_iterations`` (refinement iterations run), ``smoothed`` (the
        plan is the refined path, which moved the layer samples; False: the layer samples themselves), ``s``
        (``(T,)`` every waypoint's path parameter), ``rounds`` (densification rounds); with a ``criterion``,
        ``criterion_min`` (its smallest value over the returned waypoints) and ``criterion_weight``.

    Raises:
        ManifoldError: bad task, targets, start or options; a criterion that is not callable or returns a wrong
            shape or NaN (the message starts with ``criterion``).
    """
    clock = StageClock()
    with clock("check"):
        task = check_task(task)
        opts = check_options(step=step, max_gap=max_gap, tol=tol, max_jump=max_jump)
        if on_unreachable not in ON_UNREACHABLE:
            raise ManifoldError(f"on_unreachable must be one of {ON_UNREACHABLE}, got {on_unreachable!r}")
        smooth_iterations = check_count(smooth_iterations, "smooth_iterations")
        max_steps = check_count(max_steps, "max_steps", 1)
        max_components = check_count(max_components, "max_components", 1)
        max_repairs = check_count(max_repairs, "max_repairs")
        max_move = check_move_limit(max_endpoint_move, "max_endpoint_move")
        if between_tol is not None:
            between_tol = check_options(between_tol=between_tol)["between_tol"]
        crit = None if criterion is None else check_criterion(criterion)
        weight = check_weight(criterion_weight)
        space = resolve_space(task, periodic, respect_limits)
        fam = task.check_target(targets)
        if fam.shape[0] < 2:
            raise ManifoldError(f"targets must be a family of at least 2 task values (T, {task.value_dim}), "
                                f"got {tuple(torch.as_tensor(targets).shape)}")
        start = check_configuration(task, q_start, "q_start", space)
        clearance = Clearance(collision, collision_margin)
        resolution = opts["max_gap"] / 5 if check_resolution is None else check_options(
            check_resolution=check_resolution)["check_resolution"]
    with clock("onto"):
        end = onto_manifold(task, fam[:1], start, opts["tol"], space)
    info: dict[str, Any] = {"start_moved": end.moved}
    per = space.periodic
    why = (endpoint_problem("q_start", end, opts["tol"]) or moved_problem("q_start", end, max_move, "max_endpoint_move")
           or collision_problem(["q_start"], end.q[None], clearance))
    if why:
        return failed_plan(PLANNER, why, clock, task.n, start, info=info, periodic=per)
    start = end.q
    with clock("track"):
        seeds = track_family(task, fam, start, opts["tol"], space)
        # the plain tracking reached every target with free waypoints inside the limits: try it as it is first
        # (its waypoints stay in the densified path, so one that collides would fail step 6 anyway)
        tracked = seeds.shape[0] == fam.shape[0] and bool((clearance.free(seeds) & space.inside(seeds)).all())
    if tracked and crit is None:  # a criterion wants the layers' choice of the redundancy
        family = align_family(task, fam)
        target_at = family_interpolator(task, family)
        dense, chk, bad = _densify_and_check(task, target_at, seeds, space, clearance, opts, between_tol,
                                             resolution, clock)
        if not bad:
            return _success(dense, chk, target_at, opts, {**info, "route": "tracked", "skipped_targets": [],
                                                           "repairs": 0, "forbidden": []}, clock, per)
    family = align_family(task, fam)
    levels = coverage_levels(opts["step"], max_components, max_steps, opts["max_jump"], max_repairs, bool(grow))
    failed: tuple[str, Tensor | None, dict] = ("", None, {})
    kept: list[int] = []
    for level, cover in enumerate(levels):
        if level == 0:
            with clock("sample"):
                samples, kept, why = sample_family(task, fam, seeds, cover, opts["tol"], clearance, on_unreachable,
                                                    periodic, respect_limits, seed)
            if why:
                return failed_plan(PLANNER, why, clock, task.n, start, info=info, periodic=per)
            info["skipped_targets"] = [t for t in range(fam.shape[0]) if t not in kept]
            target_at = family_interpolator(task, family[kept])
        with clock("sample"):
            sigma, layer_targets, layers, drawn, why = level_layers(
                task, fam, family[kept], seeds, kept, samples, level, cover, start, opts["tol"], clearance, space,
                periodic, respect_limits, seed)
        info.update(samples=drawn, coverage=level)
        if why:
            failed = (why, None, {})
            continue
        with clock("criterion"):
            prefer = None if crit is None else _Preference.of(crit, layers, weight)
        plan, failure = _plan_layers(task, layer_targets, target_at, sigma, layers, space, clearance, opts,
                                     between_tol, resolution, int(smooth_iterations), cover, clock, info, prefer)
        if plan is not None:
            if crit is not None:
                with clock("criterion"):
                    record_minimum(plan, crit, weight)
                plan.timings = clock.timings
            return plan
        failed = failure
    why, attempt, extra = failed
    if len(levels) > 1:
        why = f"no route at any coverage tried (the last: {levels[-1].describe()}): {why}"
    return failed_plan(PLANNER, why, clock, task.n, start, path=attempt, info={**info, **extra}, periodic=per)


def track_family(task, fam: Tensor, start: Tensor, tol: float, space: JointSpace) -> Tensor:
    """Sequential minimum-norm Newton tracking of the family from ``start``: ``(T', n)`` the converged
    solutions in order (the tracking stops at the first target it cannot reach; :func:`.densify.track_rows`)."""
    return track_rows(task, start, fam, tol, space)


@dataclass(frozen=True)
class _Preference:
    """A criterion's values at every layer sample (``values[t]: (N_t,)``) and their range: the layer programme's
    transition costs (:func:`.preference.edge_costs`)."""

    crit: Any
    values: list[Tensor]
    low: float
    high: float
    weight: float

    @classmethod
    def of(cls, crit, layers: list[Tensor], weight: float) -> _Preference:
        values = [criterion_values(crit, q, f"the samples of layer {t}") for t, q in enumerate(layers)]
        return cls(crit, values, *value_range(*values), weight)

    def costs(self, t: int, d: Tensor) -> Tensor:
        """``(N_{t-1}, N_t)``: the transitions into layer ``t`` of lengths ``d``, stretched by their worse end."""
        return edge_costs(d, self.values[t - 1][:, None], self.values[t][None, :], self.low, self.high, self.weight)

    def minimum(self, q: Tensor) -> float:
        return float(criterion_values(self.crit, q, "the route's layer waypoints").min())


def shortest_through_layers(layers: list[Tensor], space: JointSpace,
                            forbidden: set[tuple[int, int, int]] | None = None, max_jump: float = math.inf,
                            costs: Callable[[int, Tensor], Tensor] | None = None) -> tuple[list[int] | None, int]:
    """Index of one sample per layer minimising the summed joint motion (dynamic programming over layers).

    ``forbidden``: transitions ``(t, i, j)`` (sample ``i`` of layer ``t - 1`` to ``j`` of layer ``t``) not allowed;
    transitions longer than ``max_jump`` (rad) neither. ``costs(t, d)``: the cost of the transitions into layer ``t``
    from their lengths ``d (N_{t-1}, N_t)`` (default: the lengths; non-negative). Returns the route and ``-1``, or
    ``None`` and the first layer that no allowed route reaches.
    """
    cost = layers[0].new_zeros(layers[0].shape[0])
    back = []
    for t in range(1, len(layers)):
        d = space.sqdist(layers[t - 1][:, None, :], layers[t][None, :, :]).sqrt()
        total = cost[:, None] + torch.where(d <= max_jump, d if costs is None else costs(t, d), math.inf)
        for (tt, i, j) in forbidden or ():
            if tt == t:
                total[i, j] = math.inf
        cost, arg = total.min(0)
        back.append(arg)
        if not bool(torch.isfinite(cost).any()):
            return None, t
    j = int(cost.argmin())
    route = [j]
    for arg in reversed(back):
        j = int(arg[j])
        route.append(j)
    return route[::-1], -1


def _plan_layers(task, family: Tensor, target_at, sigma: Tensor, layers: list[Tensor], space: JointSpace,
                 clearance: Clearance, opts: dict, between_tol: float | None, resolution: float, iterations: int,
                 cover: Coverage, clock: StageClock, info: dict, prefer: _Preference | None = None
                 ) -> tuple[ManifoldPlan | None, tuple[str, Tensor | None, dict]]:
    """Steps 3-6 with forbidden transitions (module docstring) on the layers at family parameters ``sigma (L,)``
    with targets ``family (L, value_dim)``: the plan, or ``None`` and the failure (reason, attempt, info).
    ``prefer``: the criterion's transition costs, and a refinement lowering its minimum is dropped."""
    forbidden: set[tuple[int, int, int]] = set()
    held = reparametrised(target_at, sigma)
    attempt = None
    dead = -1
    repair = 0
    for repair in range(cover.max_repairs + 1):  # noqa: B007  (the count is reported)
        with clock("layers"):
            route, dead = shortest_through_layers(layers, space, forbidden, cover.max_jump,
                                                  None if prefer is None else prefer.costs)
        if route is None:
            break
        raw = torch.stack([layers[t][i] for t, i in enumerate(route)])
        with clock("refine"):
            smooth, its = smooth_on_manifolds(task, raw, family, space, clearance, opts["tol"], iterations)
        if prefer is not None and prefer.minimum(smooth) < prefer.minimum(raw):
            smooth = raw  # the refinement gave up some of the criterion the route was chosen for
        moved = not torch.equal(smooth, raw)
        for coarse, refined in ((smooth, moved), (raw, False)):  # the smoothed path, else the layer samples
            dense, chk, bad = _densify_and_check(task, held, coarse, space, clearance, opts, between_tol,
                                                 resolution, clock)
            attempt = dense.q
            if not bad:
                return _success(dense, chk, target_at, opts, {**info, "route": "layers", "repairs": repair,
                                                               "forbidden": sorted(forbidden),
                                                               "smooth_iterations": its, "smoothed": refined}, clock,
                                space.periodic, sigma), ("", None, {})
            if not moved or not set(bad) - set(dense.bad_segments):
                break  # nothing smoothed, or only densification failed: the layer samples fail alike
        forbidden |= {(k + 1, route[k], route[k + 1]) for k in bad}
    if dead >= 0:
        jump = (f"farther than max_jump={cover.max_jump:g} rad apart, or " if math.isfinite(cover.max_jump)
                else "")
        blamed = sum(1 for t, _, _ in forbidden if t == dead)
        where = (f"no allowed route reaches {stretch(sigma, dead)} of {len(layers)} layers ({layers[dead].shape[0]} "
                 f"free samples there; {jump}{blamed} transitions into it failed densification or the collision check)")
    else:
        where = f"the {repair + 1} routes tried all failed (max_repairs={cover.max_repairs})"
        worst = max({t for t, _, _ in forbidden}, key=lambda t: sum(1 for f in forbidden if f[0] == t))
        where += f", most often on the stretch into {stretch(sigma, worst)}"
    jump_knob = "max_jump, " if math.isfinite(cover.max_jump) else ""
    reason = (f"no route through the layers passed the checks: {where}; {len(forbidden)} layer transitions failed in "
              f"all; a larger {jump_knob}max_components, max_steps or max_repairs, or a smaller step, gives the layers "
              "more routes")
    return None, (reason, attempt, {"repairs": repair, "forbidden": sorted(forbidden)})


def _densify_and_check(task, target_at, coarse: Tensor, space: JointSpace, clearance: Clearance, opts: dict,
                       between_tol: float | None, resolution: float, clock: StageClock):
    """Steps 5-6 on the layer waypoints ``coarse: (T, n)``: the densified path, its check, the failed layer segments."""
    s = torch.arange(coarse.shape[0], dtype=coarse.dtype, device=coarse.device)
    with clock("densify"):
        dense = densify_path(task, target_at, coarse, s, space, opts["max_gap"], opts["tol"], between_tol)
    with clock("validate"):
        chk = check_path(dense.q, clearance, space, resolution)
    seg = torch.floor(dense.s).long().clamp(max=coarse.shape[0] - 2)
    bad = set(dense.bad_segments) | set(seg[:-1][chk.bad_segments].tolist())
    bad |= set(seg[chk.bad_waypoints | chk.outside_limits].tolist())
    return dense, chk, bad


def _success(dense, chk, target_at, opts: dict, info: dict, clock: StageClock, periodic: Tensor,
             sigma: Tensor | None = None) -> ManifoldPlan:
    """The plan of a densified path that passed the checks (``sigma``: the layers' family parameters, the path's
    parameters ``dense.s`` being layer indices; ``None``: the layers are the targets)."""
    s = dense.s if sigma is None else index_to_parameter(sigma, dense.s)
    max_res = float(dense.residual_norm.max())
    ok = max_res <= opts["tol"] and dense.max_gap <= opts["max_gap"] + 1e-12
    reason = "" if ok else f"a waypoint's residual {max_res:.3g} exceeds tol {opts['tol']:g}"
    T = dense.q.shape[0]
    return ManifoldPlan(path=unwrap_path(dense.q, periodic), success=ok, reason=reason, max_residual=max_res,
                        min_clearance=chk.min_clearance, timings=clock.timings, targets=target_at(s),
                        constrained=torch.ones(T, dtype=torch.bool, device=dense.q.device), max_gap=dense.max_gap,
                        max_between_residual=dense.max_between_residual, planner=PLANNER,
                        info={**info, "s": s, "rounds": dense.rounds}, periodic=periodic)
