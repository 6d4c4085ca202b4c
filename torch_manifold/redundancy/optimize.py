"""Redundancy resolution over the whole manifold: the best configuration for a task by a criterion.

:func:`optimize_on_manifold` traces every component of ``M(p*)`` (or takes given samples), evaluates the criterion
at every sample, takes the local maxima of each component (:mod:`.candidates`), refines them by projected gradient
ascent on the manifold (:mod:`.ascent`: the shared solver, joint limits and clearance kept) and returns the best
(:class:`~.optimum.ManifoldOptimum`), with the best of each component as the evidence. A family ``target (T, d)`` is
one batched call (one trace, one ascent over every target's candidates); a ``k``-D manifold goes through the
frontier sampler. A target no guess reached, or whose samples are all in collision, fails with the reason.
"""
from __future__ import annotations

import time
from typing import Any, Callable

import torch

from ..errors import ManifoldError, ManifoldTypeError, UnreachableTargetError
from ..projection import refine_to_task
from ..sampling import ManifoldSamples, sample_manifold
from ..space import JointSpace, resolve_space
from ..tasks.base import TaskMap
from ..validation import check_positive
from .ascent import AscentResult, AscentSettings, ascend
from .candidates import local_maxima
from .criterion import evaluate
from .free import free_test
from .optimum import ManifoldOptimum
from .pick import result_fields

Tensor = torch.Tensor

RETRIES, RETRY_FACTOR = 1, 4
"""When no initial guess reaches the target (a joint-limited arm's random guesses often miss a pose), the trace is
tried once more with four times the guesses before the target is called unreachable."""


def optimize_on_manifold(task: TaskMap, target: Tensor, criterion: Callable[[Tensor], Tensor], *,
                         samples: ManifoldSamples | None = None, collision: Any = None, step: float = 0.2,
                         periodic: Tensor | bool | None = None, respect_limits: bool | None = None,
                         max_components: int | None = None, n_component_guesses: int | None = None,
                         seed: int | None = 0,
                         candidates_per_component: int = 3, radius: float = 1.5, collision_margin: float = 0.0,
                         tol: float = 1e-10, success_tol: float = 1e-6, max_iterations: int = 60,
                         step_tol: float = 1e-7, value_tol: float = 1e-9,
                         sample_options: dict | None = None) -> ManifoldOptimum:
    """The configuration of ``M(target)`` that maximises ``criterion``, searched over every component.

    Args:
        task: the task map (``task.n > task.m``).
        target: ``(value_dim,)`` one target, or ``(T, value_dim)`` a family (one optimum per target).
        criterion: ``q (B, n) -> (B,)``, larger is better, differentiable (:mod:`torch_manifold.redundancy`'s
            criteria, their sums and minima, or any callable of that shape).
        samples: samples of the manifold(s) to start from (their ``targets`` must be ``target``); default: traced
            here with :func:`~torch_manifold.sample_manifold` at ``step``.
        collision: a :class:`~torch_manifold.collision.CollisionModel` (or a callable ``q -> (B,)``, bools or signed
            distances): only free configurations count, and the ascent keeps them free (clearance above
            ``collision_margin``).
        step: sample spacing of the trace (rad); the ascent starts with half of it.
        periodic, respect_limits: the joint space (:mod:`torch_manifold.space`), as for the sampler.
        max_components, n_component_guesses, seed: the trace's component search; default 16 components from 256
            guesses for one target, 8 from 64 per target for a family (64 / 8 missed a piece of a Panda pose's
            manifold, and the optimum on it, on 5 (inverse condition) and 2 (posture distance) of 197
            benchmark targets; a family's line of targets
            shares its components, and 256 per target made Table III's line 3.5 times slower).
        candidates_per_component: local maxima refined per component, best first.
        radius: a sample is a local maximum when no sample within ``radius * step`` is better.
        tol: residual norm the ascent's solver reaches; ``success_tol`` the residual a success needs.
        max_iterations, step_tol, value_tol: the ascent's budget (:class:`~.ascent.AscentSettings`).
        sample_options: more keywords for :func:`~torch_manifold.sample_manifold` (e.g. ``n_guesses``, default 16;
            a single target no guess reached is tried once more with four times as many, see ``RETRIES``).

    Returns:
        :class:`~torch_manifold.redundancy.ManifoldOptimum`.

    Raises:
        ManifoldError: a bad task, target, criterion (not callable, a wrong shape, NaN values, not
            differentiable), empty ``samples``, or samples of other targets.
    """
    t0 = time.perf_counter()
    if not isinstance(task, TaskMap):
        raise ManifoldTypeError(f"task must be a TaskMap, got {type(task).__name__}")
    if not callable(criterion):
        raise ManifoldTypeError(f"criterion must be callable q (B, n) -> (B,), got {type(criterion).__name__}")
    single = _is_single(target)
    targets = task.check_target(target)
    free = free_test(collision, collision_margin)
    timings: dict[str, float] = {}
    samples, unreachable = _samples(task, targets, samples, collision, collision_margin, dict(
        step=check_positive(step, "step"), periodic=periodic, respect_limits=respect_limits,
        max_components=int(max_components if max_components is not None else (16 if single else 8)),
        n_component_guesses=int(n_component_guesses if n_component_guesses is not None else (256 if single else 64)),
        seed=seed,
        **(sample_options or {})))
    timings["trace"] = time.perf_counter() - t0
    settings = AscentSettings(initial_step=0.5 * _spacing(samples, step), max_step=2.0 * _spacing(samples, step),
                              step_tol=step_tol, value_tol=value_tol, max_iterations=int(max_iterations),
                              tol=tol)
    out = _optimise(task, targets, criterion, samples, unreachable, free, settings, int(candidates_per_component),
                    radius, success_tol, periodic, respect_limits, timings)
    out.elapsed = time.perf_counter() - t0
    return out.for_target(0) if single else out


def _is_single(target) -> bool:
    shape = tuple(torch.as_tensor(target).shape)
    return len(shape) == 1 or shape == (4, 4)


def _spacing(samples: ManifoldSamples | None, step: float) -> float:
    return float(samples.settings.get("step", step)) if samples is not None else float(step)


def _samples(task, targets: Tensor, samples, collision, margin: float, options: dict):
    """The samples to search (traced when None) and the targets that no guess reached."""
    T = targets.shape[0]
    if samples is not None:
        return _checked_samples(task, targets, samples), [t for t in range(T) if not bool(
            (samples.task_index == t).any())]
    if T > 1:
        options.setdefault("on_unreachable", "skip")
    guesses = int(options.pop("n_guesses", 16))
    for attempt in range(RETRIES + 1):  # a target no guess reached gets RETRY_FACTOR times the guesses again
        try:
            traced = sample_manifold(task, targets if T > 1 else targets[0], collision=collision,
                                     collision_margin=margin, n_guesses=guesses * RETRY_FACTOR ** attempt, **options)
        except UnreachableTargetError as err:
            if attempt == RETRIES:
                return None, {t: str(err) for t in range(T)}
            continue
        return traced, list(traced.settings.get("unreachable", []))
    raise AssertionError("unreachable")  # pragma: no cover


def _checked_samples(task, targets: Tensor, samples) -> ManifoldSamples:
    if not isinstance(samples, ManifoldSamples):
        raise ManifoldTypeError(f"samples must be ManifoldSamples, got {type(samples).__name__}")
    if len(samples) == 0:
        raise ManifoldError("samples is empty: no samples of the manifold to optimise over")
    if samples.n != task.n:
        raise ManifoldError(f"samples have {samples.n} joints, the task {task.n}")
    st = samples.targets.to(targets)
    if st.shape != targets.shape or not torch.allclose(st, targets, atol=1e-9):
        raise ManifoldError(f"samples are of other targets ({tuple(st.shape)}) than target ({tuple(targets.shape)})")
    return samples


def _space(task, samples: ManifoldSamples | None, periodic, respect_limits) -> tuple[JointSpace, Any, Any]:
    """The joint space the samples were traced in (their settings), else the one the arguments name."""
    if samples is not None and "periodic" in samples.settings:
        periodic = samples.settings["periodic"].to(task.device)
        respect_limits = samples.settings.get("respect_limits", respect_limits)
    return resolve_space(task, periodic, respect_limits), periodic, respect_limits


def _optimise(task, targets, criterion, samples, unreachable, free, settings: AscentSettings, per_component: int,
              radius: float, success_tol: float, periodic, respect_limits, timings: dict) -> ManifoldOptimum:
    space, periodic, respect_limits = _space(task, samples, periodic, respect_limits)
    if samples is None or len(samples) == 0:
        return _assemble(task, targets, None, None, unreachable, 0, samples, settings, success_tol, timings,
                         free, space)
    t = time.perf_counter()
    q = samples.q.to(task.dtype)
    value = evaluate(criterion, q, "the manifold's samples").detach()
    usable = value > -float("inf")
    if samples.free is not None:
        usable = usable & samples.free
    elif free is not None:
        usable = usable & free(q)[0]
    timings["evaluate"] = time.perf_counter() - t
    t = time.perf_counter()
    C = int(samples.component.max()) + 1
    group = samples.task_index * C + samples.component
    idx, grp = local_maxima(q, torch.where(usable, value, -float("inf")), group, space,
                            radius * _spacing(samples, settings.initial_step * 2), per_component)
    timings["candidates"] = time.perf_counter() - t
    t = time.perf_counter()
    result = _ascend(task, targets, criterion, q[idx], samples.task_index[idx], space, settings, free, periodic,
                     respect_limits)
    timings["ascent"] = time.perf_counter() - t
    picked = (grp, samples.task_index[idx], result)
    return _assemble(task, targets, picked, usable, unreachable, C, samples, settings, success_tol, timings,
                     free, space)


def _ascend(task, targets, criterion, q0: Tensor, owner: Tensor, space, settings: AscentSettings, free, periodic,
            respect_limits) -> tuple[AscentResult, Tensor]:
    """Refine the candidates onto the manifold, then ascend; ``ok (K,)``: exact, inside, free before the ascent."""
    tgt = targets[owner]
    if q0.shape[0] == 0:
        empty = q0.new_zeros(0)
        return AscentResult(q0, empty, empty, 0, owner.new_zeros(0)), owner.new_zeros(0, dtype=torch.bool)
    ref = refine_to_task(task, tgt, q0, tol=settings.tol, max_iterations=settings.solver_iterations,
                         periodic=periodic, respect_limits=respect_limits)
    ok = ref.converged if free is None else ref.converged & free(ref.q)[0]
    q_start = ref.q if bool(ok.all()) else torch.where(ok[:, None], ref.q, q0)  # rows it could not make exact stay
    result = ascend(task, tgt, criterion, q_start, space, settings, free, ref.residual_norm.clone(), periodic,
                    respect_limits, owner) if bool(ok.any()) else None
    if result is None:
        v = evaluate(criterion, q_start, "the candidates")
        result = AscentResult(q_start, v.detach(), ref.residual_norm, 0, owner.new_zeros(q0.shape[0]))
    return result, ok


def _assemble(task, targets, picked, usable, unreachable, C, samples, settings, success_tol, timings, free, space):
    """The :class:`ManifoldOptimum` of a family from the refined candidates (``picked``) and the failures."""
    fields = result_fields(task, targets, picked, usable, unreachable, C, samples, success_tol, free, space)
    return ManifoldOptimum(**fields, step=float(settings.initial_step * 2), samples=samples, timings=timings)


__all__ = ["optimize_on_manifold"]
