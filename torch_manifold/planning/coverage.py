"""How densely :func:`~torch_manifold.planning.plan_task_path` samples its layers, and how it grows that coverage.

A *coverage* is one sampling of the layers: the tracing step, the components looked for per target, the tracing
budget, how many layers each family segment gets (``split``: 1 = the targets only; ``k`` adds ``k - 1``
intermediate targets of the task path between consecutive targets) and the longest joint-space transition the
layer programme tries. :func:`coverage_levels` lists them in the order the planner tries them when the one before
found no route: the caller's own settings, then every component (more components, a longer trace), then finer
steps (passages narrower than the step), then intermediate layers (a transition that must bend between targets).
The second and third levels allow transitions twice ``max_jump`` long, the last one transitions of any length: there
a transition is judged only by the densification (can its chord be corrected onto the intermediate targets, free),
and failed ones are forbidden.

A layer sits at a family parameter ``sigma`` (``(L,)``, ``0 .. K - 1`` over the ``K`` kept targets);
:func:`layer_parameters` gives them and :func:`reparametrised` the held value as a function of the layer index, the
form :func:`.densify.densify_path` takes (its coarse waypoints at ``0, 1, ..., L - 1``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch

Tensor = torch.Tensor
TargetAt = Callable[[Tensor], Tensor]

GROWN_COMPONENTS = 4  # components per target from the second level on (the Panda's pose manifolds have up to 4 here)
GROWN_STEPS = 100  # tracing steps per direction from the second level on
FINER = 4  # the finer levels trace at step / FINER, FINER times as many steps (the same length of manifold)
SPLIT = 4  # layers per family segment at the intermediate-layer level


@dataclass(frozen=True)
class Coverage:
    """One sampling of the layers (module docstring); ``max_repairs``: failed routes the layer programme may retry."""

    step: float
    max_components: int
    max_steps: int
    split: int
    max_jump: float
    max_repairs: int

    def describe(self) -> str:
        jump = "any length" if math.isinf(self.max_jump) else f"max_jump={self.max_jump:g}"
        return (f"step={self.step:g}, max_components={self.max_components}, max_steps={self.max_steps}, "
                f"{self.split} layer(s) per target segment, transitions of {jump}, max_repairs={self.max_repairs}")


def coverage_levels(step: float, max_components: int, max_steps: int, max_jump: float, max_repairs: int,
                    grow: bool) -> list[Coverage]:
    """The coverages tried in order: the caller's, then (``grow``) every component, finer steps, intermediate layers."""
    first = Coverage(step, max_components, max_steps, 1, max_jump, max_repairs)
    if not grow:
        return [first]
    comps, steps = max(max_components, GROWN_COMPONENTS), max(max_steps, GROWN_STEPS)
    return [first,
            Coverage(step, comps, steps, 1, 2 * max_jump, max_repairs),
            Coverage(step / FINER, comps, steps * FINER, 1, 2 * max_jump, max_repairs),
            Coverage(step, comps, steps, SPLIT, math.inf, max_repairs)]


def layer_parameters(kept: int, split: int, like: Tensor) -> Tensor:
    """``((kept - 1) * split + 1,)``: the family parameters of the layers, ``split`` per segment of ``kept`` targets."""
    return torch.linspace(0, kept - 1, (kept - 1) * split + 1, dtype=like.dtype, device=like.device)


def index_to_parameter(sigma: Tensor, u: Tensor) -> Tensor:
    """The family parameter ``(P,)`` at layer-index parameters ``u: (P,)`` (piecewise linear through ``sigma (L,)``)."""
    if sigma.shape[0] == 1:
        return sigma.expand(u.shape[0])
    k = torch.floor(u).long().clamp(0, sigma.shape[0] - 2)
    w = (u - k.to(u.dtype)).clamp(0, 1)
    return sigma[k] + w * (sigma[k + 1] - sigma[k])


def reparametrised(target_at: TargetAt, sigma: Tensor) -> TargetAt:
    """``u -> target_at(index_to_parameter(sigma, u))``: the held value by layer index."""
    return lambda u: target_at(index_to_parameter(sigma, u))


def stretch(sigma: Tensor, layer: int) -> str:
    """Where layer ``layer`` and the stretch into it lie on the family (``sigma``: the layers' parameters)."""
    here = float(sigma[layer])
    if layer == 0:
        return f"layer 0 (the start, s = {here:g})"
    return f"layer {layer} (family parameter s = {here:g}; the stretch s = {float(sigma[layer - 1]):g} .. {here:g})"
