"""What a sampling run tells its caller when the result needs a look (budgets, failures, degeneracy)."""
from __future__ import annotations

import warnings

import torch

from ..errors import BudgetExceededError, ManifoldWarning
from .samples import ManifoldSamples

Tensor = torch.Tensor

#: a closed 1-D loop with fewer samples than this was traced with a step that is coarse against it
MIN_LOOP_SAMPLES = 8

#: a start whose Jacobian has ``sigma_min / sigma_max`` below this is near a singular configuration
SINGULAR_RATIO = 1e-3


def emit(message: str, how: str) -> None:
    """``how``: ``"warn"`` (a :class:`ManifoldWarning`), ``"raise"`` or ``"ignore"``."""
    if how == "raise":
        raise BudgetExceededError(message)
    if how == "warn":
        warnings.warn(message, ManifoldWarning, stacklevel=4)


def _listed(items: list[int]) -> str:
    return f"{items[:10]}{'...' if len(items) > 10 else ''}"


def budget_message(run, budget: Tensor) -> str:
    which = budget.nonzero().squeeze(-1).tolist()
    return (f"sample_manifold: the budget (max_steps={run.trace.max_steps} per direction for 1-D, "
            f"max_samples={run.max_samples} for k-D) ran out before the traversal closed for targets "
            f"{_listed(which)}; those samples cover only part of the manifold (raise the budget or the step)")


def _failed_walks(samples: ManifoldSamples) -> int:
    return sum(int(t["failed_walks"].sum()) for t in samples.settings["traversals"] if "failed_walks" in t)


def _short_loops(samples: ManifoldSamples) -> list[tuple[int, int]]:
    """``(target, samples)`` of closed 1-D components with fewer than :data:`MIN_LOOP_SAMPLES` samples."""
    closed = samples.settings.get("closed")
    if closed is None:
        return []
    key = samples.task_index * (samples.n_components + 1) + samples.component
    counts = torch.bincount(key)
    ids = counts.nonzero().squeeze(-1)
    out = []
    for k, c in zip(ids.tolist(), counts[ids].tolist()):
        target = k // (samples.n_components + 1)
        if c < MIN_LOOP_SAMPLES and bool(closed[target]):
            out.append((target, c))
    return out


def _singular_targets(samples: ManifoldSamples) -> list[tuple[int, float]]:
    """Targets whose first start sits where ``sigma_min / sigma_max`` of the Jacobian is below the threshold."""
    ratio = samples.settings.get("start_conditioning")
    if ratio is None:
        return []
    bad = (ratio < SINGULAR_RATIO).nonzero().reshape(-1).tolist()  # NaN (unreached targets) never tests below
    return [(t, float(ratio[t])) for t in bad]


def degeneracy_warnings(run, samples: ManifoldSamples, unreachable: list[int]) -> list[str]:
    """Messages, each with the reason and the knob to turn, for a run that finished but degenerated."""
    out = []
    if unreachable:
        out.append(f"sample_manifold: skipping {len(unreachable)} unreachable targets {_listed(unreachable)}")
    failed = _failed_walks(samples)
    if failed:
        knob = "lower gamma or step" if run.trace.method == "zigzag" else "lower step or raise newton_iter"
        out.append(f"sample_manifold: {failed} walks stopped because their correction did not reach the manifold "
                   f"(step={run.trace.step:g}); the loop may be incomplete: {knob}")
    short = _short_loops(samples) if run.manifold_dim == 1 else []
    if short:
        t, c = short[0]
        out.append(f"sample_manifold: target {t}'s loop closed after only {c} samples: step={run.trace.step:g} is "
                   f"coarse against this manifold (about {c * run.trace.step:.3g} rad long); lower step")
    singular = _singular_targets(samples)
    if singular:
        t, ratio = singular[0]
        out.append(f"sample_manifold: target {t} is reached at a near-singular configuration (sigma_min / sigma_max "
                   f"= {ratio:.2g} of the Jacobian): the solution set degenerates there (e.g. a fully stretched "
                   f"arm), so the samples may cover a tiny or broken manifold; check the target")
    return out
