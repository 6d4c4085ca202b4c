"""A collision model's clearances split by kind, with the closest pairs named (:meth:`~.model.CollisionModel.distances`
and :meth:`~.model.CollisionModel.explain`)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from .model import CollisionModel

Tensor = torch.Tensor


@dataclass
class CollisionDistances:
    """Clearances of a batch, split by kind (``+inf`` where there is nothing to check).

    ``world (B,)``, ``self_ (B,)`` signed distances; ``world_link (B,)``, ``world_obstacle (B,)``: the link
    index (into ``model.link_names``) and obstacle index (into ``model.obstacles``) of the closest
    robot-world pair; ``self_links (B, 2)``: link indices of the closest self pair (``-1`` when none).
    """

    world: Tensor
    self_: Tensor
    world_link: Tensor
    world_obstacle: Tensor
    self_links: Tensor

    @property
    def total(self) -> Tensor:
        """``min(world, self_)`` ``(B,)``."""
        return torch.minimum(self.world, self.self_)


def closest_pairs(model: CollisionModel, world: Tensor, self_d: Tensor, wi: Tensor, si: Tensor) -> CollisionDistances:
    """The :class:`CollisionDistances` of the minima ``world, self_d (B,)`` and their argmin indices ``wi`` (world
    row ``element * S + sphere``) and ``si`` (self sphere pair), ``-1`` where nothing is checked."""
    S = model.num_spheres
    has_world = wi >= 0
    element = torch.div(wi.clamp_min(0), S, rounding_mode="floor")
    sphere = wi.clamp_min(0) % S
    owner, self_i, self_j = model._ob_owner, model._self_i, model._self_j
    world_link = torch.where(has_world, model.sphere_link[sphere], -1)
    world_ob = torch.where(has_world, owner[element] if owner.shape[0] else element, -1)
    if self_i.shape[0]:
        pair = si.clamp_min(0)
        links = torch.stack((model.sphere_link[self_i[pair]], model.sphere_link[self_j[pair]]), -1)
        links = torch.where((si >= 0).unsqueeze(-1), links, -1)
    else:
        links = torch.full((world.shape[0], 2), -1, dtype=torch.long, device=world.device)
    return CollisionDistances(world, self_d, world_link, world_ob, links)


def explain_lines(model: CollisionModel, d: CollisionDistances) -> list[str]:
    """One line per configuration of ``d`` naming the closest world pair and self pair (for diagnostics)."""
    lines = []
    for b in range(d.world.shape[0]):
        parts = []
        if int(d.world_link[b]) >= 0:
            ob = model.obstacles[int(d.world_obstacle[b])]
            parts.append(f"world {float(d.world[b]):+.4f} m ({model.link_names[int(d.world_link[b])]} - {ob!r})")
        if int(d.self_links[b, 0]) >= 0:
            a, c = (model.link_names[int(i)] for i in d.self_links[b])
            parts.append(f"self {float(d.self_[b]):+.4f} m ({a} - {c})")
        lines.append("; ".join(parts) or "nothing to check")
    return lines
