"""What a sampling run tells its caller when the result needs a look (budgets, failures, degeneracy)."""
from __future__ import annotations

import warnings
from dataclasses import dataclass

from ..arrays import Array, namespace
from ..errors import BudgetExceededError, ManifoldWarning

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


def budget_message(run, budget: Array) -> str:
    """The message of a run whose budget ran out for the targets flagged in ``budget (T,)``."""
    which = namespace(budget).nonzero(budget).tolist()
    return (f"sample_manifold: the budget (max_steps={run.trace.max_steps} per direction for 1-D, "
            f"max_samples={run.max_samples} for k-D) ran out before the traversal closed for targets "
            f"{_listed(which)}; those samples cover only part of the manifold (raise the budget or the step)")


@dataclass
class Outcome:
    """What the warnings read of a finished run (the kernel's arrays: read before the conversion to torch).

    Attributes:
        task_index, component: ``(N,)`` target row and component of every sample.
        n_components: the largest count of components of a target.
        closed: ``(T,)`` some 1-D walk of the target closed (None for a k-D run).
        conditioning: ``(T,)`` ``sigma_min / sigma_max`` of the Jacobian at the target's first start (NaN: not
            reached).
        failed_walks: walks stopped by a failed correction, over every round.
        unreachable: targets skipped because no guess reached them.
    """

    task_index: Array
    component: Array
    n_components: int
    closed: Array | None
    conditioning: Array
    failed_walks: int
    unreachable: list[int]


def _short_loops(out: Outcome) -> list[tuple[int, int]]:
    """``(target, samples)`` of closed 1-D components with fewer than :data:`MIN_LOOP_SAMPLES` samples."""
    if out.closed is None:
        return []
    xp = namespace(out.task_index)
    counts = xp.bincount(out.task_index * (out.n_components + 1) + out.component)
    ids = xp.nonzero(counts)
    found = []
    for k, c in zip(ids.tolist(), counts[ids].tolist()):
        target = k // (out.n_components + 1)
        if c < MIN_LOOP_SAMPLES and bool(out.closed[target]):
            found.append((target, c))
    return found


def _singular_targets(out: Outcome) -> list[tuple[int, float]]:
    """Targets whose first start sits where ``sigma_min / sigma_max`` of the Jacobian is below the threshold."""
    ratio = out.conditioning
    bad = namespace(ratio).nonzero(ratio < SINGULAR_RATIO).tolist()  # NaN (unreached targets) never tests below
    return [(t, float(ratio[t])) for t in bad]


def degeneracy_warnings(run, out: Outcome) -> list[str]:
    """Messages, each with the reason and the knob to turn, for a run that finished but degenerated."""
    found = []
    if out.unreachable:
        found.append(f"sample_manifold: skipping {len(out.unreachable)} unreachable targets {_listed(out.unreachable)}")
    if out.failed_walks:
        knob = "lower gamma or step" if run.trace.method == "zigzag" else "lower step or raise newton_iter"
        found.append(f"sample_manifold: {out.failed_walks} walks stopped because their correction did not reach the "
                     f"manifold (step={run.trace.step:g}); the loop may be incomplete: {knob}")
    short = _short_loops(out) if run.manifold_dim == 1 else []
    if short:
        t, c = short[0]
        found.append(f"sample_manifold: target {t}'s loop closed after only {c} samples: step={run.trace.step:g} is "
                     f"coarse against this manifold (about {c * run.trace.step:.3g} rad long); lower step")
    singular = _singular_targets(out)
    if singular:
        t, ratio = singular[0]
        found.append(f"sample_manifold: target {t} is reached at a near-singular configuration (sigma_min / "
                     f"sigma_max = {ratio:.2g} of the Jacobian): the solution set degenerates there (e.g. a fully "
                     f"stretched arm), so the samples may cover a tiny or broken manifold; check the target")
    return found
