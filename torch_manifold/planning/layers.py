"""The layers of :func:`~torch_manifold.planning.plan_task_path` at one coverage level: the family's manifolds
sampled (one batched collision-aware :func:`~torch_manifold.sample_manifold` call, each target's walk from its own
solution of the start's Newton tracking), the unreachable targets handled as ``on_unreachable`` says, and the free
samples of each target (or of each intermediate layer) as a layer, with the sentence naming a layer that has none.
"""
from __future__ import annotations

import warnings
from typing import Any

import torch

from ..errors import ManifoldWarning, UnreachableTargetError
from ..sampling import sample_manifold
from ..space import JointSpace
from .collision import Clearance
from .coverage import Coverage, layer_parameters
from .densify import track_rows
from .targets import family_interpolator

Tensor = torch.Tensor

def own_seeds(seeds: Tensor, fam: Tensor) -> Tensor:
    """``(T, 1, n)``: each target's first guess is its own tracked solution (the last one past the tracking's end)."""
    idx = torch.arange(fam.shape[0], device=seeds.device).clamp(max=seeds.shape[0] - 1)
    return seeds[idx][:, None]


def draw(task, fam: Tensor, q0: Tensor, cover: Coverage, tol: float, clearance: Clearance, periodic,
          respect_limits, seed):
    """One collision-aware sampling of the manifolds of ``fam: (L, value_dim)`` at ``cover``'s settings, each walk
    from its own first guess ``q0: (L, 1, n)``; unreachable rows are left out and listed in ``settings``."""
    with warnings.catch_warnings():  # the planner reports skipped targets itself
        warnings.filterwarnings("ignore", message=".*unreachable", category=ManifoldWarning)
        return sample_manifold(task, fam, step=cover.step, tol=tol, q0=q0, max_components=cover.max_components,
                               periodic=periodic, respect_limits=respect_limits, on_budget="ignore",
                               on_unreachable="skip", seed=seed, collision=clearance.fn,
                               collision_margin=clearance.margin, max_steps=cover.max_steps)


def sample_family(task, fam: Tensor, seeds: Tensor, cover: Coverage, tol: float, clearance: Clearance,
                   on_unreachable: str, periodic, respect_limits, seed) -> tuple[Any, list[int], str | None]:
    """The family's samples, the kept target rows and a failure sentence (see ``on_unreachable``)."""
    try:
        samples = draw(task, fam, own_seeds(seeds, fam), cover, tol, clearance, periodic, respect_limits, seed)
    except UnreachableTargetError as err:  # no target at all was reached
        if on_unreachable == "fail":
            return None, [], f"the family is unreachable: {err}"
        raise
    bad = list(samples.settings.get("unreachable", []))
    if bad and on_unreachable == "raise":
        raise UnreachableTargetError(f"targets {bad} of the family look unreachable (no guess converged to "
                                     f"tol {tol:g}); pass on_unreachable='fail' or 'skip' to plan anyway")
    ends = {0, fam.shape[0] - 1} & set(bad)
    if bad and (on_unreachable == "fail" or ends):
        why = f"targets {bad} of the family are unreachable (no guess converged to tol {tol:g})"
        if on_unreachable == "skip":  # the path would start or end elsewhere than the family does
            why += f"; on_unreachable='skip' leaves out inner targets only, not the family's ends {sorted(ends)}"
        return None, [], why
    if bad:
        warnings.warn(f"plan_task_path: unreachable targets {bad} left out of the path", ManifoldWarning,
                      stacklevel=3)
    kept = [t for t in range(fam.shape[0]) if t not in bad]
    return samples, kept, None


def level_layers(task, fam: Tensor, kept_family: Tensor, seeds: Tensor, kept: list[int], samples, level: int,
                  cover: Coverage, start: Tensor, tol: float, clearance: Clearance, space: JointSpace, periodic,
                  respect_limits, seed) -> tuple[Tensor, Tensor, list[Tensor], int, str | None]:
    """The layers of one coverage level: their family parameters ``sigma (L,)``, targets ``(L, value_dim)``, the
    layers ``[start (1, n), free samples (N_l, n), ...]``, the samples drawn and why a layer is empty (``None``).

    Level 0 uses the family's own sampling (``samples``); a level with one layer per target samples the family again
    at its settings; one with intermediate layers samples the task path at ``split`` parameters per segment, each
    walk from the start's tracking of those targets (unreachable intermediate targets are left out)."""
    if cover.split == 1:
        if level > 0:
            samples = draw(task, fam, own_seeds(seeds, fam), cover, tol, clearance, periodic, respect_limits, seed)
        sigma = torch.arange(len(kept), dtype=start.dtype, device=start.device)
        layers, why = free_layers(samples, kept, start, cover, sigma)
        return sigma, kept_family, layers, len(samples), why
    sigma = layer_parameters(len(kept), cover.split, start)
    targets = family_interpolator(task, kept_family)(sigma)
    own = track_rows(task, start, targets, tol, space)
    samples = draw(task, targets, own_seeds(own, targets), cover, tol, clearance, periodic, respect_limits, seed)
    rows = [t for t in range(targets.shape[0]) if t not in set(samples.settings.get("unreachable", []))]
    if rows[0] != 0 or rows[-1] != targets.shape[0] - 1:
        why = "the family's ends were not reached by the intermediate-layer sampling"
        return sigma, targets, [start[None]], len(samples), why
    layers, why = free_layers(samples, rows, start, cover, sigma)
    return sigma[rows], targets[rows], layers, len(samples), why


def free_layers(samples, rows: list[int], start: Tensor, cover: Coverage, sigma: Tensor
            ) -> tuple[list[Tensor], str | None]:
    """``[start (1, n), free samples of row rows[1] (N_1, n), ...]`` or why a layer is empty (naming the knobs
    that sample more of the target's manifold)."""
    free = samples.free if samples.free is not None else torch.ones(len(samples), dtype=torch.bool)
    layers = [start[None]]
    for t in rows[1:]:
        mine = samples.task_index == t
        q = samples.q[mine & free]
        if q.shape[0] == 0:
            comps = int(samples.component[mine].unique().numel())
            where = f"target {t}" if cover.split == 1 else f"the layer at family parameter s = {float(sigma[t]):g}"
            return layers, (f"no free configuration reaches {where}: all {int(mine.sum())} samples of the {comps} "
                            f"component(s) of its manifold sampled are in collision; other components may be free: "
                            f"raise max_components (now {cover.max_components}), or max_steps (now "
                            f"{cover.max_steps}) to trace farther along the sampled one, or a smaller step (now "
                            f"{cover.step:g}) for free stretches narrower than it")
        layers.append(q)
    return layers, None
