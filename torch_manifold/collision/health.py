"""Warnings about a collision model that cannot serve as built (Python ``warnings``, :class:`ManifoldWarning`).

:func:`check_model` runs when a :class:`~.model.CollisionModel` is built and warns when

* its sphere cover reaches past the overshoot bound it was asked for on some links (naming them and their
  overshoot; the knob is ``max_spheres=``, or a larger ``max_overshoot=``);
* every configuration it looks at is in collision (the default state and ``samples`` random configurations
  within the limits, by :meth:`~.model.CollisionModel.is_free`), naming the self pairs in contact on all of them
  (or the links nearest the world) and the knobs that help.
"""
from __future__ import annotations

import warnings

import numpy as np
import torch

from ..errors import ManifoldWarning
from .acm import default_state, sphere_pair_distances


def _states(model, count: int, seed: int) -> torch.Tensor:
    """``(1 + count, n)``: the default state and ``count`` random configurations within the limits (``[-pi, pi]``
    where a joint has none)."""
    lo = model.chain.lower.detach().cpu().double().nan_to_num(-np.pi, -np.pi, -np.pi)
    hi = model.chain.upper.detach().cpu().double().nan_to_num(np.pi, np.pi, np.pi)
    u = torch.from_numpy(np.random.default_rng(seed).random((count, model.n)))
    return torch.cat([default_state(model), lo + u * (hi - lo)])


def overshoot_message(model, max_overshoot: float, max_spheres: int) -> str | None:
    """The warning for links whose cover reaches past ``max_overshoot`` (None when every link meets it)."""
    over = {k: v for k, v in model.overshoot.items() if v > max_overshoot + 1e-9}
    if not over:
        return None
    worst = ", ".join(f"{k} {v:.3f} m" for k, v in sorted(over.items(), key=lambda kv: -kv[1]))
    return (f"the sphere cover reaches past max_overshoot={max_overshoot} m on {len(over)} link(s): {worst}; "
            f"is_free stays conservative but calls more configurations colliding there: raise max_spheres= "
            f"(now {max_spheres}) to tighten it, or pass a larger max_overshoot= to accept it")


def _self_culprits(model, q: torch.Tensor) -> list[tuple[str, str]]:
    """Self pairs whose spheres are in contact on every row of ``q``."""
    if not model.self_pairs:
        return []
    contact = sphere_pair_distances(model, q, list(model.self_pairs)) <= 0
    return [model.self_pairs[int(p)] for p in np.nonzero(contact.all(axis=0))[0]]


def collision_message(model, samples: int = 32, seed: int = 0) -> str | None:
    """The warning for a model in which every configuration collides (None when one is free)."""
    q = _states(model, samples, seed).to(model.dtype)
    with torch.no_grad():  # free by the spheres alone is free; the narrow phase only where none is
        if bool((model(q, smooth=None) > 0).any()) or bool(model.is_free(q).any()):
            return None
        d = model.distances(q)
    head = f"every configuration looked at (the default state and {samples} random ones) is in collision"
    parts = []
    pairs = _self_culprits(model, q)
    if pairs:
        shown = ", ".join(f"{a} - {b}" for a, b in pairs[:8]) + (" ..." if len(pairs) > 8 else "")
        parts.append(f"self pairs in contact on all of them: {shown} (disable them with allowed_collisions= or an "
                     f"SRDF (srdf=), srdf='acm' for the automatic matrix; pairs that only come close need a tighter "
                     f"cover: max_overshoot=, max_spheres=, or the exact narrow phase, narrow_phase=True)")
    elif bool((d.self_ <= 0).all()):
        parts.append("a different self pair collides on each (see explain(q))")
    if bool((d.world <= 0).all()) and len(model.obstacles):
        links = sorted({model.link_names[int(i)] for i in d.world_link.tolist() if int(i) >= 0})
        parts.append(f"links touching the world on all of them: {links} (move the obstacles: set_obstacles)")
    return head + ": " + ("; ".join(parts) or "see explain(q)")


def check_model(model, max_overshoot: float, max_spheres: int, samples: int = 32, seed: int = 0) -> list[str]:
    """Warn (:class:`ManifoldWarning`) about the problems of ``model`` the module docstring lists; returns the
    messages."""
    messages = [m for m in (overshoot_message(model, max_overshoot, max_spheres),
                            collision_message(model, samples, seed)) if m]
    for message in messages:
        warnings.warn(message, ManifoldWarning, stacklevel=3)
    return messages


__all__ = ["check_model", "collision_message", "overshoot_message"]
