"""``plan_to_manifold``: reach a goal manifold from an arbitrary start around obstacles.

1. *goals* (:mod:`.reach_goals`): free configurations on the manifold to aim at: the given ``goals``, else the
   field's own ``samples`` (a fitted :class:`~torch_manifold.ManifoldGP`'s: points the sampler traced, checked
   nearest to the start first), else (a field without samples, or none free)
   :func:`~torch_manifold.manifold_solutions` (field projection of random starts, exact refinement when a task is
   given); the collision test applied and those clear of the collision hinge preferred; ``n_candidates`` of the
   ``3 n_candidates`` nearest to the start are kept, spread by farthest-point selection from the nearest;
2. *init*: one straight joint-space trajectory of ``horizon`` waypoints from the start to each goal;
3. *optimise*: all candidates at once, the cost of :class:`ReachCost` (field terminal distance, collision
   hinge through the smooth min at the waypoints and the segment midpoints, smoothness, joint-limit hinge)
   minimised (until some candidate is clear of every hinge with its end near the manifold:
   :meth:`ReachCost.ready`) by Levenberg-Marquardt (default, :mod:`.gauss_newton`), the torch.optim
   adapter (LBFGS, :mod:`torch_manifold.integrations.optim`) or rolled out by MPPI
   (:mod:`torch_manifold.integrations.mppi`, ``method="mppi"``);
4. *finish*: per candidate, in order of cost: joints clipped to the enforced limits, the last waypoint
   polished onto the exact manifold (:func:`~torch_manifold.projection.refine_to_task`) when a task is
   given (else, when its field distance exceeds ``field_tol``, projected by the field,
   :func:`~torch_manifold.project`, and then within it), the path resampled so consecutive
   waypoints are at most ``max_gap`` apart, then every waypoint and segment checked for collision; the
   first candidate that passes is the plan. If none passes, 3-4 are resumed from the optimised trajectories
   with the collision and manifold weights raised tenfold (``escalations`` times).

Only the last waypoint is constrained (``plan.constrained``); the others are free joint-space motion.
"""
from __future__ import annotations

import math
from typing import Any

import torch

from ..errors import ManifoldError, ManifoldTypeError
from ..field import check_field, field_dtype, query_finite
from ..space import JointSpace, resolve_space
from ..validation import as_batch
from .collision import Clearance, segment_points
from .common import check_count, check_options, check_path, check_weights, collision_problem
from .plan import ManifoldPlan, StageClock, failed_plan, unwrap_path
from .reach_goals import check_goals, reach_goals

Tensor = torch.Tensor

PLANNER = "to_manifold"
METHODS = ("gauss_newton", "optim", "mppi")


class ReachCost:
    """Cost ``(B,)`` of trajectories ``traj: (B, H, n)`` after a fixed ``start: (n,)``.

    ``manifold_weight * d(q_H)^2 / 2`` (field distance; rows beyond the field's reach cost ``far`` with no
    gradient) ``+ smoothness_weight * sum |q_t - q_{t-1}|^2 + collision_weight * sum relu(safety - c(x))^2``
    over the waypoints and the midpoints of every segment (``c``: the checker's smooth signed distance)
    ``+ limit_weight * sum relu(q - upper)^2 + relu(lower - q)^2``.
    """

    def __init__(self, field, start: Tensor, clearance: Clearance, space: JointSpace, manifold_weight: float,
                 smoothness_weight: float, collision_weight: float, safety: float, temperature: float | None,
                 limit_weight: float = 1e3, far: float = 1e3) -> None:
        self.field, self.start, self.clearance, self.space = field, start, clearance, space
        self.wm, self.ws, self.wc, self.wl = manifold_weight, smoothness_weight, collision_weight, limit_weight
        self.safety, self.temperature, self.far = safety, temperature, far
        self.reach = 0.05  # field distance (rad) of a last waypoint worth finishing

    def terminal(self, q: Tensor) -> Tensor:
        """``d(q)^2 / 2`` ``(B,)`` with the field's analytic gradient (no autograd through the field)."""
        return self._terminal(q)[0]

    def _terminal(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """:meth:`terminal` and the field distance ``d (B,)`` (NaN or inf beyond the field's reach)."""
        with torch.no_grad():
            res = query_finite(self.field, q.detach())
        d, gd = res.distance, res.distance_gradient
        ok = torch.isfinite(d)
        value = torch.where(ok, 0.5 * d * d, torch.full_like(d, self.far))
        grad = torch.where(ok.unsqueeze(-1), d.unsqueeze(-1) * gd, torch.zeros_like(gd))
        return value + (grad * (q - q.detach())).sum(-1), d

    def collision(self, traj: Tensor) -> Tensor:
        if not self.clearance.active or self.wc == 0.0:
            return traj.new_zeros(traj.shape[0])
        full = torch.cat((self.start.expand(traj.shape[0], 1, -1), traj), 1)
        mids = 0.5 * (full[:, 1:] + full[:, :-1])
        pts = torch.cat((traj, mids), 1)
        c = self.clearance.smooth_distance(pts.reshape(-1, pts.shape[-1]), self.temperature).reshape(pts.shape[:2])
        return torch.relu(self.safety + self.clearance.margin - c).square().sum(-1)

    def limits(self, traj: Tensor) -> Tensor:
        if not self.space.enforces_limits:
            return traj.new_zeros(traj.shape[0])
        over = torch.relu(traj - self.space.upper) + torch.relu(self.space.lower - traj)
        return over.square().sum((-1, -2))

    def ready(self, traj: Tensor) -> bool:
        """Some candidate of ``traj: (B, H, n)`` has no active collision or limit hinge and its last waypoint within
        :attr:`reach` of the manifold by the field: worth finishing (the final checks decide)."""
        with torch.no_grad():
            return bool(self.evaluate(traj)[1].any())

    def evaluate(self, traj: Tensor) -> tuple[Tensor, Tensor]:
        """The cost ``(B,)`` and which candidates are ready ``(B,)`` bool (see :meth:`ready`), from one evaluation."""
        full = torch.cat((self.start.expand(traj.shape[0], 1, -1), traj), 1)
        smooth = torch.diff(full, dim=1).square().sum((-1, -2))
        terminal, d = self._terminal(traj[:, -1])
        collision, limits = self.collision(traj), self.limits(traj)
        value = self.wm * terminal + self.ws * smooth + self.wc * collision + self.wl * limits
        return value, (collision == 0) & (limits == 0) & (d <= self.reach)

    def __call__(self, traj: Tensor) -> Tensor:
        return self.evaluate(traj)[0]


def plan_to_manifold(field, q_start: Tensor, collision: Any = None, task=None, target: Tensor | None = None, *,
                     method: str = "gauss_newton", goals: Tensor | None = None, n_candidates: int = 8,
                     horizon: int = 12,
                     iterations: int = 8, manifold_weight: float = 1e4, smoothness_weight: float = 1.0,
                     collision_weight: float = 1e4, safety: float = 0.03, temperature: float | None = 0.01,
                     max_gap: float = 0.05, tol: float = 1e-6, field_tol: float = 1e-2,
                     collision_margin: float = 0.0, check_resolution: float | None = None,
                     periodic: Tensor | bool | None = None, respect_limits: bool | None = None,
                     escalations: int = 2, seed: int | None = 0, mppi_options: dict | None = None) -> ManifoldPlan:
    """A collision-free path from ``q_start`` to the manifold of ``field`` (module docstring).

    Args:
        field: a fitted field (e.g. ``ManifoldGP.fit(samples.free_samples())``).
        q_start: ``(n,)`` start configuration (anywhere, free).
        collision: ``None``, a ``CollisionModel`` or a differentiable callable ``q (B, n) -> (B,)`` of signed
            distances (m); a bool checker is refused by ``method="optim"`` (no gradient).
        task, target: the exact manifold (together): the last waypoint is polished onto it and ``tol`` holds.
        method: ``"optim"`` (torch.optim LBFGS on the waypoints) or ``"mppi"`` (pytorch-mppi rollouts).
        goals: ``(K, n)`` free configurations on the manifold to aim at (default: the field's samples, else drawn
            from the field).
        n_candidates: trajectories optimised at once (toward the nearest goals).
        horizon: waypoints optimised after the start; iterations: LBFGS steps (MPPI: control steps / 10).
        manifold_weight, smoothness_weight, collision_weight: the cost's weights (:class:`ReachCost`).
        safety: the collision hinge starts ``safety`` metres above ``collision_margin``.
        temperature: smooth-min temperature (m) of a ``CollisionModel`` (``None``: its hard min).
        max_gap: largest joint-space step of the returned path (it is resampled to it).
        tol: residual of the polished last waypoint; field_tol: field distance of the last waypoint without a task.
        collision_margin: free means signed distance ``> collision_margin``.
        check_resolution: spacing of the collision checks inside segments (default ``max_gap / 5``).
        periodic, respect_limits: the joint space (as the sampler; needs ``task`` for limits).
        escalations: times the optimisation is resumed with 10x collision and manifold weights when no candidate
            passed.
        seed: random seed of the goal search from the field (a field without usable samples).
        mppi_options: keywords of :func:`~torch_manifold.integrations.mppi.make_mppi` (``method="mppi"``).

    Returns:
        :class:`ManifoldPlan`, its ``path`` continuous (periodic joints unwrapped along it; ``plan.wrapped_path``
        wrapped). ``info``: ``method``, ``candidates`` (trajectories optimised), ``escalations`` (resumptions run),
        ``candidate`` (the index of the one returned), ``rejected`` (why each candidate tried before it, or every
        candidate of the last round on failure, was refused).

    Raises:
        ManifoldError: bad field, task, start, goals (shape, non-finite) or options (counts below their minimum).
    """
    clock = StageClock()
    with clock("check"):
        n = check_field(field)
        if method not in METHODS:
            raise ManifoldError(f"method must be one of {METHODS}, got {method!r}")
        if (task is None) != (target is None):
            raise ManifoldError("task and target must be given together")
        if task is not None and task.n != n:
            raise ManifoldError(f"task has n={task.n} joints but the field is defined on dimension {n}")
        opts = check_options(max_gap=max_gap, tol=tol, field_tol=field_tol, manifold_weight=manifold_weight,
                             safety=safety)
        horizon, n_candidates = check_count(horizon, "horizon", 1), check_count(n_candidates, "n_candidates", 1)
        weights = check_weights(smoothness_weight=smoothness_weight, collision_weight=collision_weight)
        if temperature is not None:
            temperature = check_options(temperature=temperature)["temperature"]
        if method == "mppi":
            _check_mppi_options(mppi_options)
        iterations, escalations = check_count(iterations, "iterations"), check_count(escalations, "escalations")
        dtype = field_dtype(field)
        space = resolve_space(task, periodic, respect_limits) if task is not None else JointSpace(
            torch.zeros(n, dtype=torch.bool))
        start = _check_start(q_start, n, dtype, space)
        goals = None if goals is None else check_goals(goals, n, start)
        tgt = task.check_target(target) if task is not None else None
        clearance = Clearance(collision, collision_margin)
        resolution = opts["max_gap"] / 5 if check_resolution is None else check_options(
            check_resolution=check_resolution)["check_resolution"]
    why = collision_problem(["q_start"], start[None], clearance)
    if why:
        return failed_plan(PLANNER, why, clock, n, start, periodic=space.periodic)
    with clock("goals"):
        aims, why = reach_goals(field, start, goals, task, tgt, clearance, space, n_candidates, seed,
                           clearance.margin + opts["safety"])
    if why:
        return failed_plan(PLANNER, why, clock, n, start, periodic=space.periodic)
    traj = _straight_lines(start, aims, int(horizon), space)
    cost = ReachCost(field, start, clearance, space, opts["manifold_weight"], weights["smoothness_weight"],
                     weights["collision_weight"], opts["safety"], temperature)
    escalation = 0
    for escalation in range(escalations + 1):  # noqa: B007  (on failure: collision weight x10, warm start)
        with clock("optimise"):
            traj = _run_method(method, cost, traj, field, start, aims, horizon, iterations, mppi_options)
            with torch.no_grad():
                order = torch.argsort(cost(traj)).tolist()
        plan = _finish(traj, order, start, task, tgt, field, clearance, space, opts, resolution, clock)
        if plan.success or method == "mppi":
            break
        cost.wc *= 10.0
        cost.wm *= 10.0  # the end stays held while the obstacles push harder
    plan.info.update(method=method, candidates=len(order), escalations=escalation)
    plan.timings = clock.timings
    return plan


def _run_method(method: str, cost: ReachCost, traj: Tensor, field, start: Tensor, aims: Tensor, horizon: int,
                iterations: int, mppi_options: dict | None) -> Tensor:
    if method == "gauss_newton":
        from .trajectory_lm import gauss_newton_trajectory

        return gauss_newton_trajectory(cost, traj, iterations, stop_when_ready=True)
    if method == "optim":
        return _optimise(cost, traj, iterations)
    return _mppi_rollouts(field, cost, start, aims, horizon, iterations, mppi_options or {})


def _check_start(q: Any, n: int, dtype: torch.dtype, space: JointSpace) -> Tensor:
    if not isinstance(q, torch.Tensor):
        raise ManifoldTypeError(f"q_start must be a torch.Tensor, got {type(q).__name__}")
    if q.dim() != 1:
        raise ManifoldError(f"q_start must be one configuration of shape ({n},), got {tuple(q.shape)}")
    q = as_batch(q, n, "q_start")[0][0].detach().to(dtype)
    if not bool(space.inside(q[None]).all()):
        raise ManifoldError("q_start is outside the joint limits")
    return q


def _check_mppi_options(options: Any) -> None:
    """``mppi_options`` as ``None`` or a dict of keywords :func:`~torch_manifold.integrations.mppi.make_mppi` takes
    (its field, cost, dtype and device are the planner's own)."""
    if options is None:
        return
    if not isinstance(options, dict):
        raise ManifoldTypeError(f"mppi_options must be a dict of make_mppi keywords, got {type(options).__name__}")
    import inspect

    from ..integrations.mppi import make_mppi

    allowed = [k for k in inspect.signature(make_mppi).parameters if k not in ("field", "cost", "dtype", "device")]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ManifoldError(f"mppi_options has unknown keywords {unknown}; make_mppi takes {allowed}")


def _straight_lines(start: Tensor, goals: Tensor, horizon: int, space: JointSpace) -> Tensor:
    """``(K, H, n)``: waypoints ``1..H`` of the straight joint-space line from ``start`` to each goal."""
    frac = torch.arange(1, horizon + 1, dtype=start.dtype, device=start.device) / horizon
    step = space.wrap(goals - start)  # (K, n)
    return start + frac[None, :, None] * step[:, None, :]


def _optimise(cost: ReachCost, init: Tensor, iterations: int) -> Tensor:
    """LBFGS on the waypoints through the torch.optim adapter's loop."""
    from ..integrations.optim import minimise

    traj = init.detach().clone().requires_grad_(True)
    if iterations > 0:
        minimise(lambda: cost(traj), traj, "lbfgs", iterations)
    return traj.detach()


def _mppi_rollouts(field, cost: ReachCost, start: Tensor, goals: Tensor, horizon: int, iterations: int,
                   options: dict) -> Tensor:
    """One MPPI controller per goal candidate, run for ``10 * iterations`` control steps; the visited states
    resampled to ``horizon`` waypoints ``(K, H, n)``."""
    from .mppi import rollout

    return torch.stack([rollout(field, cost, start, horizon, 10 * max(iterations, 1), options)
                        for _ in range(goals.shape[0])])


def resample(path: Tensor, max_gap: float, space: JointSpace) -> Tensor:
    """``path: (T, n)`` with straight-line points inserted so consecutive waypoints are at most ``max_gap`` apart."""
    gaps = torch.linalg.vector_norm(space.wrap(torch.diff(path, dim=0)), dim=-1)
    pieces = torch.ceil(gaps / max_gap).long().clamp_min(1)
    pts, owner = segment_points(path[:-1], path[1:], pieces, space)
    seg = torch.cat((torch.arange(path.shape[0], device=path.device).to(path.dtype), owner.to(path.dtype) + 0.5))
    order = torch.argsort(seg, stable=True)
    return torch.cat((path, pts))[order]


def _finish(traj: Tensor, order: list[int], start: Tensor, task, tgt: Tensor | None, field, clearance: Clearance,
            space: JointSpace, opts: dict, resolution: float, clock: StageClock) -> ManifoldPlan:
    """Step 4 of the module docstring: the first candidate (by cost) that passes every check."""
    from ..projection import refine_to_task

    reasons = []
    path = None
    for b in order:
        with clock("polish"):
            path = torch.cat((start[None], space.constrain(traj[b])))
            if task is not None:
                assert tgt is not None
                ref = refine_to_task(task, tgt, path[-1], tol=opts["tol"])
                path[-1] = space.constrain(ref.q)
                res = float(torch.linalg.vector_norm(task.linearize(path[-1:], tgt)[0], dim=-1)[0])
                if res > opts["tol"]:
                    reasons.append(f"the last waypoint did not reach the manifold (residual {res:.2g} > tol "
                                   f"{opts['tol']:g})")
                    continue
            else:
                from ..projection import project

                res = math.nan
                d = float(query_finite(field, path[-1:]).distance[0])
                if not d <= opts["field_tol"]:  # polish by the field
                    path[-1] = space.constrain(project(field, path[-1:], max_steps=10).q[0])
                    d = float(query_finite(field, path[-1:]).distance[0])
                if not d <= opts["field_tol"]:
                    reasons.append(f"the last waypoint's field distance {d:.2g} exceeds field_tol")
                    continue
            path = resample(path, opts["max_gap"], space)
        with clock("validate"):
            chk = check_path(path, clearance, space, resolution)
        if bool(chk.bad_waypoints.any() | chk.bad_segments.any() | chk.outside_limits.any()):
            k = int((chk.bad_waypoints[:-1] | chk.bad_segments | chk.outside_limits[:-1]).nonzero()[0, 0])
            reasons.append(f"the optimised path collides near waypoint {k} of {path.shape[0]}")
            continue
        T = path.shape[0]
        constrained = torch.zeros(T, dtype=torch.bool, device=path.device)
        constrained[-1] = True
        gaps = torch.linalg.vector_norm(space.wrap(torch.diff(path, dim=0)), dim=-1)
        return ManifoldPlan(path=unwrap_path(path, space.periodic), success=True, max_residual=res,
                            min_clearance=chk.min_clearance,
                            targets=None if tgt is None else tgt.expand(T, -1).clone(), constrained=constrained,
                            max_gap=float(gaps.max()) if gaps.numel() else 0.0, planner=PLANNER,
                            info={"candidate": b, "rejected": reasons}, periodic=space.periodic)
    reason = ("no optimised candidate passed the checks: " + "; ".join(dict.fromkeys(reasons)) +
              " (more escalations, iterations, n_candidates or a longer horizon give the optimisation more room; a "
              "last waypoint off the manifold may also mean the target is out of reach)")
    return failed_plan(PLANNER, reason, clock, start.shape[0], start, path=path, info={"rejected": reasons},
                       periodic=space.periodic)
