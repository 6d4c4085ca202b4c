"""Triangle meshes of the collision world and of a model's spheres (for pictures and GLB scenes)."""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from .errors import CollisionError
from .shapes import check_obstacles


def obstacle_meshes(obstacles: Any) -> list:
    """A :class:`trimesh.Trimesh` per obstacle (``None`` -> none)."""
    return [ob.to_trimesh() for ob in check_obstacles(obstacles)]


def sphere_meshes(model: Any, q: Any, subdivisions: int = 1) -> list:
    """One :class:`trimesh.Trimesh` per configuration of ``q: (B, n)``: every sphere of ``model`` there."""
    import trimesh

    if not hasattr(model, "sphere_centres") or not hasattr(model, "radii"):
        raise CollisionError(f"collision= must be a CollisionModel, got {type(model).__name__}")
    q = torch.as_tensor(q)
    q = q.unsqueeze(0) if q.dim() == 1 else q
    if q.dim() != 2 or q.shape[1] != model.n:
        raise CollisionError(f"q must have shape (B, {model.n}) for the collision model, got {tuple(q.shape)}")
    with torch.no_grad():
        centres = model.sphere_centres(q).detach().cpu().double().numpy()
    radii = model.radii.detach().cpu().double().numpy()
    unit = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    nv = len(unit.vertices)
    faces = np.concatenate([unit.faces + i * nv for i in range(len(radii))])
    out = []
    for X in centres:
        V = (unit.vertices[None] * radii[:, None, None] + X[:, None]).reshape(-1, 3)
        out.append(trimesh.Trimesh(vertices=V, faces=faces, process=False))
    return out


__all__ = ["obstacle_meshes", "sphere_meshes"]
