"""Validated settings of one :func:`~torch_manifold.sample_manifold` run."""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import torch

from ..arrays import Kernel, kernel_for
from ..errors import ManifoldError, ManifoldTypeError, ManifoldWarning
from ..space import JointSpace, resolve_space
from ..validation import as_batch, check_finite, check_positive
from .tracer import METHODS, PREDICTORS, TraceOptions

Tensor = torch.Tensor

#: old keyword -> new keyword (accepted for one release with a DeprecationWarning)
RENAMED = {"n_seeds": "n_guesses", "n_restarts": "n_component_guesses", "n_starts": "n_walk_starts"}


@dataclass(frozen=True)
class Run:
    """Everything a sampling run needs, resolved once: the task, targets (torch and the kernel's arrays), space and
    settings."""

    task: Any
    kernel: Kernel
    targets: Tensor
    target_array: Any
    q0: Tensor | None
    trace: TraceOptions
    space: JointSpace
    generator: torch.Generator | None
    n_guesses: int
    init_iter: int
    max_components: int
    n_component_guesses: int
    n_walk_starts: int
    max_samples: int
    dedup: float
    damping: float
    on_budget: str
    on_unreachable: str
    seed: int | None
    progress: bool

    @property
    def manifold_dim(self) -> int:
        return self.task.n - self.task.m


def apply_renames(kwargs: dict[str, Any]) -> dict[str, Any]:
    """Map deprecated keyword names onto the current ones (warning once per name)."""
    out = dict(kwargs)
    for old, new in RENAMED.items():
        if old in out:
            warnings.warn(f"sample_manifold({old}=...) is deprecated; use {new}=", DeprecationWarning, stacklevel=3)
            out[new] = out.pop(old)
    return out


def _choice(value: Any, allowed: tuple, name: str) -> Any:
    if value not in allowed:
        raise ManifoldError(f"{name} must be one of {allowed}, got {value!r}")
    return value


def _at_least_one(values: dict[str, Any]) -> None:
    for name, val in values.items():
        if int(val) < 1:
            raise ManifoldError(f"{name} must be >= 1, got {val!r}")


def _generator(seed: int | None, device: torch.device) -> torch.Generator | None:
    if seed is None:
        return None
    g = torch.Generator(device=device)
    g.manual_seed(int(seed))
    return g


def _check_tol(tol: float, task) -> None:
    """Warn when ``tol`` is below what the task's dtype can resolve (no solver can reach it)."""
    floor = 64.0 * torch.finfo(task.dtype).eps
    if tol < floor:
        warnings.warn(f"sample_manifold: tol={tol:g} is below the floating-point resolution of this task "
                      f"(~{floor:.1g} in {task.dtype}); residuals cannot reach it, so targets will look "
                      f"unreachable: raise tol", ManifoldWarning, stacklevel=4)


def resolve_run(task, target: Tensor, method: str, step: float, options: dict[str, Any]) -> Run:
    """Validate the arguments of :func:`~torch_manifold.sample_manifold` into a :class:`Run`."""
    from ..tasks.base import TaskMap

    if not isinstance(task, TaskMap):
        raise ManifoldTypeError(f"task must be a TaskMap, got {type(task).__name__}")
    o = options
    _choice(method, METHODS, "method")
    _choice(o["predictor"], PREDICTORS, "predictor")
    _choice(o["on_unreachable"], ("raise", "skip"), "on_unreachable")
    _choice(o["on_budget"], ("warn", "raise", "ignore"), "on_budget")
    beta = check_positive(step, "step (beta)")
    tol = check_positive(o["tol"], "tol")
    _check_tol(tol, task)
    if task.n <= task.m:
        raise ManifoldError(f"the task has no redundancy (n={task.n} joints, m={task.m} task dimensions): "
                            f"the solution set is not a manifold to traverse")
    gamma = float(o["gamma"])
    if method == "zigzag" and not 1.0 < gamma < 2.0:
        raise ManifoldError(f"gamma must be in (1, 2) for the zigzag method, got {gamma!r}: one zigzag step maps a "
                            f"linear residual r to (1 - gamma) r, which grows for gamma >= 2")
    _at_least_one({k: o[k] for k in ("n_guesses", "max_components", "max_steps", "max_samples", "n_walk_starts",
                                     "newton_iter", "zigzag_iter", "init_iter")})
    targets = task.check_target(target)
    if targets.shape[0] == 0:
        raise ManifoldError("target holds no rows: pass at least one target (value_dim,) or (T, value_dim)")
    q0 = o["q0"]
    if q0 is not None:
        q0 = _check_guesses(q0, task.n, targets.shape[0]).to(device=task.device, dtype=task.dtype)
    space = resolve_space(task, o["periodic"], o["respect_limits"])
    trace = TraceOptions(step=beta, method=method, tol=tol, max_steps=int(o["max_steps"]),
                         newton_iter=int(o["newton_iter"]), gamma=gamma, zigzag_iter=int(o["zigzag_iter"]),
                         respect_limits=space.enforces_limits, closure_skip=int(o["closure_skip"]),
                         predictor=o["predictor"], damping=float(o["damping"]))
    k = task.n - task.m
    dedup = float(o["dedup"])
    if not 0.0 < dedup <= 2.0 or math.isnan(dedup):
        raise ManifoldError(f"dedup must be in (0, 2] (a fraction of the step), got {o['dedup']!r}")
    kernel = kernel_for(task, o["backend"])
    return Run(task=task, kernel=kernel, targets=targets, target_array=kernel.array(targets), q0=q0, trace=trace,
               space=space,
               generator=_generator(o["seed"], task.device), n_guesses=int(o["n_guesses"]),
               init_iter=int(o["init_iter"]), max_components=int(o["max_components"]),
               n_component_guesses=int(o["n_component_guesses"]),
               n_walk_starts=int(o["n_walk_starts"]) if k == 1 else 1, max_samples=int(o["max_samples"]),
               dedup=dedup, damping=float(o["damping"]), on_budget=o["on_budget"],
               on_unreachable=o["on_unreachable"], seed=o["seed"], progress=bool(o["progress"]))


def _check_guesses(q0: Tensor, n: int, T: int) -> Tensor:
    """``q0`` as ``(S, n)`` guesses shared by every target or ``(T, S, n)`` guesses per target (validated)."""
    if isinstance(q0, Tensor) and q0.dim() == 3:
        if q0.shape[0] != T or q0.shape[2] != n or q0.shape[1] == 0:
            raise ManifoldError(f"q0 of guesses per target must have shape ({T}, S, {n}) for {T} targets, got "
                                f"{tuple(q0.shape)}")
        check_finite(q0, "q0")
        return q0
    return as_batch(q0, n, "q0")[0]
