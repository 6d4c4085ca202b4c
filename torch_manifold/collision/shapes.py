"""World objects and their exact signed distance functions, batched over points and objects.

Objects (a list of them is the world): :class:`Sphere`, :class:`Box` (oriented), :class:`Capsule`
(a segment swept by a ball) and :class:`PointCloud` (points as small spheres). Each one is
validated when it is made (positive radii and half extents, finite coordinates, the right shapes,
a proper rotation matrix) and raises :class:`~torch_manifold.collision.CollisionError` naming the
problem. They hold float64 CPU tensors; :func:`pack_obstacles` stacks a world into tensors of one
dtype and device for :class:`~torch_manifold.collision.CollisionModel`.

Signed distances (metres, negative inside), for points ``x: (..., 3)`` against ``O`` objects of
one kind, each ``-> (..., O)``:

* :func:`sphere_sdf`: ``|x - c| - r``;
* :func:`box_sdf`: the exact box SDF in the box frame, ``p = R^T (x - c)``, ``e = |p| - h``:
  ``|max(e, 0)| + min(max_i e_i, 0)``;
* :func:`capsule_sdf`: distance to the segment ``[a, b]`` minus the radius.

A robot sphere of radius ``rho`` at ``x`` is then at signed distance ``sdf(x) - rho`` from the object
(exact for a sphere against any of these convex shapes when positive; a penetration depth bound
when negative).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch

from .errors import CollisionError

Tensor = torch.Tensor

KINDS = ("sphere", "box", "capsule")


def as_points(value: Any, name: str, shape: tuple[int | None, ...], empty: bool = False) -> Tensor:
    """``value`` as a finite float64 CPU tensor of ``shape`` (``None``: any size >= 1, or >= 0 with ``empty``, which
    also reads a flat empty ``value`` such as ``[]`` as no rows), else :class:`CollisionError`."""
    try:
        t = torch.as_tensor(value, dtype=torch.float64).detach().cpu().clone()
    except (TypeError, ValueError, RuntimeError) as err:
        raise CollisionError(f"{name} must be numeric with shape {_shape_str(shape)}, got {value!r} ({err})") from None
    if empty and t.dim() == 1 and t.numel() == 0:  # [] : no rows
        t = t.reshape([0 if s is None else s for s in shape])
    least = 0 if empty else 1
    ok = t.dim() == len(shape) and all(s is None and d >= least or d == s for d, s in zip(t.shape, shape))
    if not ok:
        raise CollisionError(f"{name} must have shape {_shape_str(shape)}, got {tuple(t.shape)}")
    if not bool(torch.isfinite(t).all()):
        raise CollisionError(f"{name} contains NaN or inf")
    return t


def _shape_str(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("N" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def finite(value: Any, name: str) -> float:
    """``float(value)`` after checking it is a finite real number (a margin in metres, any sign), else
    :class:`CollisionError` (a NaN margin would otherwise call every configuration in collision)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise CollisionError(f"{name} must be a finite number (metres), got {value!r}") from None
    if not math.isfinite(v):
        raise CollisionError(f"{name} must be a finite number (metres), got {value!r}")
    return v


def positive(value: Any, name: str) -> float:
    """``float(value)`` after checking it is a finite number > 0, else :class:`CollisionError`."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise CollisionError(f"{name} must be a positive number, got {value!r}") from None
    if not (0.0 < v < float("inf")):
        raise CollisionError(f"{name} must be a finite positive number, got {value!r}")
    return v


def check_rotation(R: Tensor, name: str = "rotation", tol: float = 1e-6) -> Tensor:
    """Check ``R: (3, 3)`` is a rotation (``R^T R = I`` within ``tol``, ``det R = +1``)."""
    err = float((R.T @ R - torch.eye(3, dtype=R.dtype)).abs().max())
    if err > tol:
        raise CollisionError(f"{name} is not orthonormal: max |R^T R - I| = {err:.2e} > {tol:g}")
    det = float(torch.linalg.det(R))
    if det < 0:
        raise CollisionError(f"{name} has det {det:.3f}: a reflection, not a rotation (det must be +1)")
    return R


class Obstacle:
    """Base class of world objects: ``kind``, :meth:`sdf` and :meth:`to_trimesh`."""

    kind: str = ""

    def sdf(self, x: Tensor) -> Tensor:
        """Exact signed distance of points ``x: (..., 3)`` to this object -> ``(...)`` (float64 reference)."""
        raise NotImplementedError

    def to_trimesh(self) -> Any:
        """A :class:`trimesh.Trimesh` of the object (for pictures and GLB scenes)."""
        raise NotImplementedError


class Sphere(Obstacle):
    """A ball: ``center (3,)`` in metres, ``radius > 0``."""

    kind = "sphere"

    def __init__(self, center: Any, radius: float) -> None:
        self.center = as_points(center, "Sphere center", (3,))
        self.radius = positive(radius, "Sphere radius")

    def sdf(self, x: Tensor) -> Tensor:
        x = torch.as_tensor(x, dtype=torch.float64)
        return sphere_sdf(x, self.center[None], torch.tensor([self.radius], dtype=torch.float64))[..., 0]

    def to_trimesh(self) -> Any:
        import trimesh

        mesh = trimesh.creation.icosphere(subdivisions=2, radius=self.radius)
        mesh.apply_translation(self.center.numpy())
        return mesh

    def __repr__(self) -> str:
        return f"Sphere(center={self.center.tolist()}, radius={self.radius})"


class Box(Obstacle):
    """An oriented box: ``center (3,)``, ``half_extents (3,) > 0`` along its own axes, ``rotation (3, 3)``
    (box frame -> world, default identity; checked orthonormal with det +1)."""

    kind = "box"

    def __init__(self, center: Any, half_extents: Any, rotation: Any = None) -> None:
        self.center = as_points(center, "Box center", (3,))
        self.half_extents = as_points(half_extents, "Box half_extents", (3,))
        if bool((self.half_extents <= 0).any()):
            raise CollisionError(f"Box half_extents must be > 0, got {self.half_extents.tolist()}")
        R = torch.eye(3, dtype=torch.float64) if rotation is None else as_points(rotation, "Box rotation", (3, 3))
        self.rotation = check_rotation(R, "Box rotation")

    def sdf(self, x: Tensor) -> Tensor:
        x = torch.as_tensor(x, dtype=torch.float64)
        return box_sdf(x, self.center[None], self.rotation[None], self.half_extents[None])[..., 0]

    def to_trimesh(self) -> Any:
        import trimesh

        T = torch.eye(4, dtype=torch.float64)
        T[:3, :3], T[:3, 3] = self.rotation, self.center
        return trimesh.creation.box(extents=(2 * self.half_extents).numpy(), transform=T.numpy())

    def __repr__(self) -> str:
        return f"Box(center={self.center.tolist()}, half_extents={self.half_extents.tolist()})"


class Capsule(Obstacle):
    """A capsule: segment end points ``a, b (3,)`` (may coincide: a ball), ``radius > 0``."""

    kind = "capsule"

    def __init__(self, a: Any, b: Any, radius: float) -> None:
        self.a = as_points(a, "Capsule a", (3,))
        self.b = as_points(b, "Capsule b", (3,))
        self.radius = positive(radius, "Capsule radius")

    def sdf(self, x: Tensor) -> Tensor:
        x = torch.as_tensor(x, dtype=torch.float64)
        r = torch.tensor([self.radius], dtype=torch.float64)
        return capsule_sdf(x, self.a[None], (self.b - self.a)[None], r)[..., 0]

    def to_trimesh(self) -> Any:
        import trimesh

        d = (self.b - self.a).numpy()
        length = float((d**2).sum() ** 0.5)
        mesh = trimesh.creation.capsule(height=max(length, 1e-9), radius=self.radius, count=[16, 16])
        if length > 1e-12:  # trimesh's capsule runs along z from 0 to height
            mesh.apply_transform(trimesh.geometry.align_vectors([0.0, 0.0, 1.0], d / length))
        mesh.apply_translation(self.a.numpy())
        return mesh

    def __repr__(self) -> str:
        return f"Capsule(a={self.a.tolist()}, b={self.b.tolist()}, radius={self.radius})"


class PointCloud(Obstacle):
    """Points ``(N, 3)`` each inflated to a ball of ``radius > 0`` (a sensor cloud with a safety radius).

    ``N = 0`` is a cloud that saw nothing: no obstacle (its :meth:`sdf` is ``+inf`` everywhere)."""

    kind = "sphere"

    def __init__(self, points: Any, radius: float) -> None:
        self.points = as_points(points, "PointCloud points", (None, 3), empty=True)
        self.radius = positive(radius, "PointCloud radius")

    def sdf(self, x: Tensor) -> Tensor:
        x = torch.as_tensor(x, dtype=torch.float64)
        if len(self.points) == 0:
            return torch.full(x.shape[:-1], math.inf, dtype=torch.float64)
        r = torch.full((len(self.points),), self.radius, dtype=torch.float64)
        return sphere_sdf(x, self.points, r).amin(-1)

    def to_trimesh(self) -> Any:
        import trimesh

        if len(self.points) == 0:
            return trimesh.Trimesh()
        ball = trimesh.creation.icosphere(subdivisions=1, radius=self.radius)
        parts = []
        for p in self.points.numpy():
            part = ball.copy()
            part.apply_translation(p)
            parts.append(part)
        return trimesh.util.concatenate(parts)

    def __repr__(self) -> str:
        return f"PointCloud({len(self.points)} points, radius={self.radius})"


# ------------------------------------------------------------------------------ batched SDFs
def sphere_sdf(x: Tensor, centres: Tensor, radii: Tensor) -> Tensor:
    """Signed distance of points ``x: (..., 3)`` to balls ``centres: (O, 3)``, ``radii: (O,)`` -> ``(..., O)``."""
    return torch.linalg.vector_norm(x.unsqueeze(-2) - centres, dim=-1) - radii


def box_sdf(x: Tensor, centres: Tensor, rotations: Tensor, half: Tensor) -> Tensor:
    """Exact signed distance of ``x: (..., 3)`` to boxes ``centres (O, 3)``, ``rotations (O, 3, 3)``,
    ``half (O, 3)`` -> ``(..., O)`` (``p = R^T (x - c)`` as the row ``x R - c R``)."""
    offset = (centres.unsqueeze(1) @ rotations).squeeze(1)  # (O, 3)
    p = torch.einsum("...k,okj->...oj", x, rotations) - offset
    e = p.abs() - half
    outside = torch.linalg.vector_norm(e.clamp_min(0.0), dim=-1)
    return outside + e.amax(-1).clamp_max(0.0)


def capsule_sdf(x: Tensor, a: Tensor, d: Tensor, radii: Tensor) -> Tensor:
    """Signed distance of ``x: (..., 3)`` to capsules ``a + t d`` (``t`` in [0, 1]), ``a, d: (O, 3)``,
    ``radii: (O,)`` -> ``(..., O)``. A zero ``d`` is a ball."""
    v = x.unsqueeze(-2) - a  # (..., O, 3)
    dd = (d * d).sum(-1)
    t = ((v * d).sum(-1) / dd.clamp_min(1e-300)).clamp(0.0, 1.0)
    return torch.linalg.vector_norm(v - t.unsqueeze(-1) * d, dim=-1) - radii


# ------------------------------------------------------------------------------ packing
def check_obstacles(obstacles: Sequence[Obstacle] | Obstacle | None) -> list[Obstacle]:
    """The world as a list (``None`` -> empty; one object -> a list of it); non-objects raise."""
    if obstacles is None:
        return []
    if isinstance(obstacles, Obstacle):
        return [obstacles]
    out = list(obstacles)
    for i, ob in enumerate(out):
        if not isinstance(ob, Obstacle):
            raise CollisionError(
                f"obstacles[{i}] is a {type(ob).__name__}; "
                "use Sphere, Box, Capsule or PointCloud from torch_manifold.collision"
            )
    return out


def pack_obstacles(obstacles: Sequence[Obstacle], dtype: torch.dtype, device: Any = None) -> dict[str, Tensor]:
    """Stack a world into tensors by kind (the buffers of :class:`CollisionModel`).

    Returns ``sphere_c (Ns, 3)``, ``sphere_r (Ns,)``, ``box_c (Nb, 3)``, ``box_R (Nb, 3, 3)``, ``box_h (Nb, 3)``,
    ``capsule_a (Nc, 3)``, ``capsule_d (Nc, 3)``, ``capsule_r (Nc,)`` and ``owner (Ns + Nb + Nc,)``: the index
    in ``obstacles`` of every packed element (point-cloud points map to their cloud), in the order spheres,
    boxes, capsules.
    """
    sc, sr, so, bc, bR, bh, bo, ca, cd, cr, co = ([] for _ in range(11))
    for i, ob in enumerate(check_obstacles(obstacles)):
        if isinstance(ob, Sphere):
            sc.append(ob.center[None])
            sr.append(torch.tensor([ob.radius], dtype=torch.float64))
            so.append(torch.tensor([i]))
        elif isinstance(ob, PointCloud):
            sc.append(ob.points)
            sr.append(torch.full((len(ob.points),), ob.radius, dtype=torch.float64))
            so.append(torch.full((len(ob.points),), i))
        elif isinstance(ob, Box):
            bc.append(ob.center[None])
            bR.append(ob.rotation[None])
            bh.append(ob.half_extents[None])
            bo.append(torch.tensor([i]))
        elif isinstance(ob, Capsule):
            ca.append(ob.a[None])
            cd.append((ob.b - ob.a)[None])
            cr.append(torch.tensor([ob.radius], dtype=torch.float64))
            co.append(torch.tensor([i]))

    def cat(parts: list[Tensor], shape: tuple[int, ...], as_dtype: torch.dtype = dtype) -> Tensor:
        t = torch.cat(parts) if parts else torch.zeros(shape, dtype=torch.float64)
        return t.to(device=device, dtype=as_dtype)

    owner = so + bo + co
    return {
        "sphere_c": cat(sc, (0, 3)), "sphere_r": cat(sr, (0,)),
        "box_c": cat(bc, (0, 3)), "box_R": cat(bR, (0, 3, 3)), "box_h": cat(bh, (0, 3)),
        "capsule_a": cat(ca, (0, 3)), "capsule_d": cat(cd, (0, 3)), "capsule_r": cat(cr, (0,)),
        "owner": (torch.cat(owner) if owner else torch.zeros(0, dtype=torch.long)).to(device=device, dtype=torch.long),
    }


__all__ = ["Obstacle", "Sphere", "Box", "Capsule", "PointCloud", "sphere_sdf", "box_sdf", "capsule_sdf",
           "pack_obstacles", "check_obstacles", "check_rotation"]
