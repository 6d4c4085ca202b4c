"""``plan_self_motion``: move inside one solution manifold, the task value held all the way.

1. *onto*: start and goal are brought onto ``f(q) = p*`` by minimum-norm Newton (a configuration already
   within ``tol`` is used as it is; one the projection moves farther than ``max_endpoint_move`` is not on the
   manifold: a failure saying so) and checked free;
2. *trace*: the manifold is traced from the start (:func:`~torch_manifold.sample_manifold`, one walk
   start, collision-aware: every sample marked free or not);
3. *graph*: free samples linked along the traversal (1-D: consecutive samples in path order, and the
   two ends of a closed loop; k-D: samples closer than ``link``), start and goal linked to the free
   samples within ``link``;
4. *route*: a shortest route (joint-space length) from start to goal through the graph;
5. *densify*: waypoints inserted and projected by Newton until consecutive ones are at most ``max_gap``
   apart (:mod:`.densify`);
6. *check*: every waypoint free and inside the enforced limits, every straight segment between waypoints
   free at ``check_resolution``. An edge of the route that fails 5 or 6 is removed and 4-6 repeat (a lazy
   roadmap), up to ``max_repairs`` times.

Failures say why: an endpoint in collision or off the manifold, the goal on another component than the
start, or no free route (the blocked stretches of the traced manifold are named). The path is continuous
(:func:`.plan.unwrap_path`: periodic joints unwrapped along it, every step the short way round) and
``plan.wrapped_path`` is its rows wrapped to ``[-pi, pi)``.
"""
from __future__ import annotations

from typing import Any

import torch

from ..errors import ManifoldError
from ..sampling import sample_manifold
from ..space import resolve_space
from .collision import Clearance
from .common import (
    PathCheck,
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
from .densify import Densified, densify_path
from .graph import Graph, path_edges, radius_edges
from .plan import ManifoldPlan, StageClock, failed_plan, unwrap_path
from .preference import DEFAULT_WEIGHT, check_criterion, check_weight, criterion_values, edge_costs, record_minimum

Tensor = torch.Tensor

PLANNER = "self_motion"


def plan_self_motion(task, target: Tensor, q_start: Tensor, q_goal: Tensor, collision: Any = None, *,
                     step: float = 0.1, max_gap: float = 0.05, tol: float = 1e-6, collision_margin: float = 0.0,
                     check_resolution: float | None = None, between_tol: float | None = 1e-4,
                     link: float | None = None, periodic: Tensor | bool | None = None,
                     respect_limits: bool | None = None, max_repairs: int = 20, max_steps: int = 1000,
                     max_samples: int = 20000, max_endpoint_move: float | None = 0.1,
                     seed: int | None = 0, criterion: Any = None,
                     criterion_weight: float = DEFAULT_WEIGHT) -> ManifoldPlan:
    """A path from ``q_start`` to ``q_goal`` on which ``f(q) = target`` holds at every waypoint (module docstring).

    Args:
        task: a redundant task map; target: ``(value_dim,)`` the task value held.
        q_start, q_goal: ``(n,)`` configurations on (or near) the manifold, inside the enforced joint limits.
        collision: ``None``, a ``CollisionModel`` or a callable ``q (B, n) -> (B,)`` (signed distance in metres,
            or bools: free); see :mod:`torch_manifold.planning.collision`.
        step: tracing step ``beta`` (rad) of the samples the route runs through.
        max_gap: largest joint-space distance between consecutive waypoints of the result.
        tol: residual norm every waypoint meets (the samples, the endpoints' projection, the inserted waypoints).
        collision_margin: free means signed distance ``> collision_margin`` (m).
        check_resolution: joint-space spacing of the collision checks inside segments (default ``max_gap / 5``).
        between_tol: a segment is also cut while the residual at its chord midpoint exceeds it (``None``: gaps
            only).
        link: radius (rad) of the graph edges of k-D manifolds and of the endpoints' links (default ``1.5 step``).
        periodic, respect_limits: the joint space, as in :func:`~torch_manifold.sample_manifold`.
        max_repairs: routes tried after edges fail densification or the collision check.
        max_steps, max_samples: tracing budgets (1-D steps per direction, k-D samples).
        max_endpoint_move: the most (rad, joint-space norm, periodic joints wrapped) start or goal may move when
            they are brought onto the manifold; one that must move farther is not on the manifold and the plan
            fails saying so (``None``: any move is accepted; ``info["start_moved"]``, ``info["goal_moved"]``).
        seed: random seed of the tracer's initial search (only used if the start cannot seed it).
        criterion: ``None`` (shortest route) or a :class:`~torch_manifold.redundancy.Criterion` / callable
            ``q (B, n) -> (B,)``, larger is better, to keep high along the path: the graph's edges are weighted by
            :func:`.preference.edge_costs` (length stretched by ``exp(criterion_weight * shortfall)`` of the edge's
            worse end, the shortfall scaled by the range over the graph's nodes).
        criterion_weight: ``>= 0``, how strongly the criterion is preferred to a short path (``0``: shortest).

    Returns:
        :class:`ManifoldPlan` (``success=False`` with ``reason`` when no route exists or the checks fail). Its
        ``path`` is continuous (periodic joints unwrapped along it from a wrapped start, every step the short way
        round); ``plan.wrapped_path`` holds the same configurations wrapped to ``[-pi, pi)``. ``info``:
        ``start_moved``, ``goal_moved`` (rad the projection moved them), ``samples`` (traced), ``closed`` (the trace
        closed a loop), ``blocked`` (the sampler's blocked stretches), ``repairs`` (route edges removed and routes
        tried again), ``route_nodes`` (start, samples and goal of the final coarse route), ``rounds`` (densification
        rounds); with a ``criterion``, ``criterion_min`` (its smallest value over the returned waypoints) and
        ``criterion_weight``.

    Raises:
        ManifoldError: bad task, target, configurations (shape, NaN, outside the limits) or options; a criterion
            that is not callable or returns a wrong shape or NaN (the message starts with ``criterion``).
    """
    clock = StageClock()
    with clock("check"):
        task = check_task(task)
        opts = check_options(step=step, max_gap=max_gap, tol=tol)
        space = resolve_space(task, periodic, respect_limits)
        tgt = task.check_target(target)
        if tgt.shape[0] != 1:
            raise ManifoldError(f"target must be one task value of shape ({task.value_dim},), got {tuple(tgt.shape)}")
        start = check_configuration(task, q_start, "q_start", space)
        goal = check_configuration(task, q_goal, "q_goal", space)
        clearance = Clearance(collision, collision_margin)
        resolution = opts["max_gap"] / 5 if check_resolution is None else check_options(
            check_resolution=check_resolution)["check_resolution"]
        link = 1.5 * opts["step"] if link is None else check_options(link=link)["link"]
        max_repairs = check_count(max_repairs, "max_repairs")
        max_steps = check_count(max_steps, "max_steps", 1)
        max_samples = check_count(max_samples, "max_samples", 1)
        max_move = check_move_limit(max_endpoint_move, "max_endpoint_move")
        if between_tol is not None:
            between_tol = check_options(between_tol=between_tol)["between_tol"]
        crit = None if criterion is None else check_criterion(criterion)
        weight = check_weight(criterion_weight)
    with clock("onto"):
        ends = [onto_manifold(task, tgt, q, opts["tol"], space) for q in (start, goal)]
    info: dict[str, Any] = {"start_moved": ends[0].moved, "goal_moved": ends[1].moved}
    per = space.periodic
    for name, end in zip(("q_start", "q_goal"), ends):
        why = endpoint_problem(name, end, opts["tol"]) or moved_problem(name, end, max_move, "max_endpoint_move")
        if why:
            return failed_plan(PLANNER, why, clock, task.n, start, info=info, periodic=per)
    start, goal = ends[0].q, ends[1].q
    why = collision_problem(["q_start", "q_goal"], torch.stack((start, goal)), clearance)
    if why:
        return failed_plan(PLANNER, why, clock, task.n, start, info=info, periodic=per)
    with clock("trace"):
        samples = sample_manifold(task, tgt[0], step=opts["step"], tol=opts["tol"], q0=start[None], n_walk_starts=1,
                                  max_components=1, periodic=periodic, respect_limits=respect_limits,
                                  max_steps=max_steps, max_samples=max_samples, on_budget="ignore", seed=seed,
                                  collision=clearance.fn, collision_margin=clearance.margin)
    info.update(samples=len(samples), closed=bool(samples.settings["closed"][0]) if samples.settings.get("closed")
                is not None else False, blocked=samples.settings.get("blocked", []))
    with clock("graph"):
        graph, why = _sample_graph(samples, start, goal, space, link)
    if why:
        return failed_plan(PLANNER, why, clock, task.n, start, info=info, periodic=per)
    if crit is not None:
        with clock("criterion"):
            _prefer(graph, crit, torch.cat((start[None], goal[None], samples.q)), weight)
    plan = _route_densify_check(task, tgt, graph, samples, start, goal, space, clearance, opts, resolution,
                                between_tol, max_repairs, clock, info)
    if crit is not None:
        with clock("criterion"):
            record_minimum(plan, crit, weight)
    plan.timings = clock.timings
    return plan


def _prefer(graph: Graph, crit, nodes: Tensor, weight: float) -> None:
    """Reweight every edge of ``graph`` (on ``nodes: (N, n)``) by :func:`.preference.edge_costs`, the shortfall
    scaled by the criterion's range over the nodes that have an edge."""
    values = criterion_values(crit, nodes, "the start, goal and traced samples")
    linked = [a for a in range(graph.N) if graph.adj[a]]
    if not linked:
        return
    used = values[linked]
    low, high = float(used.min()), float(used.max())
    pairs = [(a, b, length) for a in linked for b, length in graph.adj[a].items() if b > a]
    i = torch.tensor([p[0] for p in pairs], device=values.device)
    j = torch.tensor([p[1] for p in pairs], device=values.device)
    lengths = values.new_tensor([p[2] for p in pairs])
    costs = edge_costs(lengths, values[i], values[j], low, high, weight)
    for a, b, cost in zip(i.tolist(), j.tolist(), costs.tolist()):
        graph.adj[a][b] = graph.adj[b][a] = cost


def _sample_graph(samples, start: Tensor, goal: Tensor, space, link: float) -> tuple[Graph, str | None]:
    """Graph on nodes ``[start, goal, samples...]`` (module docstring, step 3) or the reason there is none."""
    q = samples.q
    free = samples.free if samples.free is not None else torch.ones(q.shape[0], dtype=torch.bool, device=q.device)
    graph = Graph(q.shape[0] + 2)
    if samples.settings["manifold_dim"] == 1:
        closed = samples.settings.get("closed")
        i, j, w = path_edges(q, free, bool(closed[0]) if closed is not None else False, space, link)
    else:
        fidx = free.nonzero().reshape(-1)
        i, j, w = radius_edges(q[fidx], q[fidx], link, space)
        i, j = fidx[i], fidx[j]
    graph.add_edges(i + 2, j + 2, w)
    fidx = free.nonzero().reshape(-1)
    for node, qe in ((0, start), (1, goal)):
        _, j, w = radius_edges(qe[None], q[fidx], link, space)
        graph.add_edges(torch.full_like(j, node), fidx[j] + 2, w)
    d_direct = float(space.sqdist(start, goal).sqrt())
    if d_direct <= link:
        graph.add_edges(torch.tensor([0]), torch.tensor([1]), torch.tensor([d_direct]))
    nearest = float(space.sqdist(goal[None], q).min().sqrt()) if q.shape[0] else float("inf")
    if nearest > link and d_direct > link:
        where = (f"q_goal is not on the part of the manifold traced from q_start (nearest of {q.shape[0]} traced "
                 f"samples is {nearest:.3g} rad away, link {link:.3g} rad)")
        budget = samples.settings.get("budget_hit")
        if budget is not None and bool(budget.any()):
            return graph, (f"{where}: the trace stopped at its budget (max_steps={samples.settings['max_steps']}, "
                           f"max_samples={samples.settings['max_samples']} for k-D manifolds); raise it, or start and "
                           "goal lie on different components")
        return graph, f"{where}: start and goal lie on different components"
    return graph, None


def _edge_failures(unsmooth: int, colliding: int, between_tol: float | None) -> str:
    """What the removed route edges failed: densification (``unsmooth``, with its knobs) and the collision check."""
    parts = []
    if unsmooth:
        parts.append(f"{unsmooth} route edges could not be densified (a chord point's Newton projection did not "
                     f"converge or jumped, or between_tol={between_tol} was not met within the rounds: a smaller step "
                     "gives shorter edges, a larger between_tol or None a looser midpoint test)")
    if colliding:
        parts.append(f"{colliding} route edges failed the dense collision check")
    return " and ".join(parts)


def _no_route_reason(samples, unsmooth: int, colliding: int, between_tol: float | None) -> str:
    """Why no route is left: the blocked stretches of the trace, and the route edges removed because they could not
    be densified (``unsmooth``) or failed the collision check (``colliding``), with the knobs that would help."""
    blocked = samples.settings.get("blocked", [])
    edges = _edge_failures(unsmooth, colliding, between_tol)
    if not blocked and not colliding and unsmooth:
        return f"no route could be densified: {edges}"
    stretches = ", ".join(f"samples {a}-{b - 1}" for _, _, a, b in blocked[:4]) or "none recorded"
    return (f"start and goal are on the same component but no free route joins them: the free arcs around them "
            f"are separated by blocked stretches ({stretches}){'; ' + edges if edges else ''}; a smaller "
            "collision_margin or step may open a passage")


def _route_densify_check(task, tgt: Tensor, graph: Graph, samples, start: Tensor, goal: Tensor, space,
                         clearance: Clearance, opts: dict, resolution: float, between_tol: float | None,
                         max_repairs: int, clock: StageClock, info: dict) -> ManifoldPlan:
    """Steps 4-6 of the module docstring with lazy edge removal."""
    nodes = torch.cat((start[None], goal[None], samples.q))
    target_at = lambda s: tgt  # noqa: E731  (one task value held all along)
    attempt: Tensor | None = None
    unsmooth = colliding = 0
    for repair in range(max_repairs + 1):
        with clock("route"):
            route = graph.shortest_route(0, 1)
        if route is None:
            return failed_plan(PLANNER, _no_route_reason(samples, unsmooth, colliding, between_tol), clock, task.n,
                               start, path=attempt, info={**info, "repairs": repair}, periodic=space.periodic)
        coarse = nodes[route]
        with clock("densify"):
            s = torch.arange(len(route), dtype=coarse.dtype, device=coarse.device)
            dense = densify_path(task, target_at, coarse, s, space, opts["max_gap"], opts["tol"], between_tol)
        if dense.bad_segments:
            for k in dense.bad_segments:
                graph.remove_edge(route[k], route[k + 1])
            unsmooth += len(dense.bad_segments)
            continue
        with clock("validate"):
            chk = check_path(dense.q, clearance, space, resolution)
        attempt = dense.q
        bad = _bad_coarse_segments(dense, chk)
        if bad:
            for k in bad:
                graph.remove_edge(route[k], route[k + 1])
            colliding += len(bad)
            continue
        return _success(dense, chk, tgt, opts, info, repair, route, clock, space.periodic)
    reason = (f"no route passed the dense checks after {max_repairs} repairs (max_repairs): "
              f"{_edge_failures(unsmooth, colliding, between_tol)}")
    return failed_plan(PLANNER, reason, clock, task.n, start, path=attempt, info={**info, "repairs": max_repairs},
                       periodic=space.periodic)


def _bad_coarse_segments(dense: Densified, chk: PathCheck) -> list[int]:
    """Coarse segments (``floor(s)``) holding a waypoint or a segment that failed the final check."""
    seg = torch.floor(dense.s).long()
    bad_wp = seg[chk.bad_waypoints | chk.outside_limits]
    right = seg[:-1][chk.bad_segments]
    left = (torch.ceil(dense.s) - 1).long().clamp_min(0)[chk.bad_waypoints]  # a bad coarse node hurts both sides
    return sorted(set(bad_wp.tolist()) | set(right.tolist()) | set(left.tolist()))


def _success(dense: Densified, chk: PathCheck, tgt: Tensor, opts: dict, info: dict, repairs: int,
             route: list[int], clock: StageClock, periodic: Tensor) -> ManifoldPlan:
    max_res = float(dense.residual_norm.max())
    T = dense.q.shape[0]
    ok = max_res <= opts["tol"] and dense.max_gap <= opts["max_gap"] + 1e-12
    reason = "" if ok else (f"a waypoint's residual {max_res:.3g} exceeds tol {opts['tol']:g} or a gap "
                            f"{dense.max_gap:.3g} exceeds max_gap")
    return ManifoldPlan(path=unwrap_path(dense.q, periodic), success=ok, reason=reason, max_residual=max_res,
                        min_clearance=chk.min_clearance, timings=clock.timings,
                        targets=tgt.expand(T, -1).clone(),
                        constrained=torch.ones(T, dtype=torch.bool, device=dense.q.device),
                        max_gap=dense.max_gap, max_between_residual=dense.max_between_residual, planner=PLANNER,
                        info={**info, "repairs": repairs, "route_nodes": len(route), "rounds": dense.rounds},
                        periodic=periodic)
