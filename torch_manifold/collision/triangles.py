"""The triangle meshes' decision of a pair whose convex hulls are within the margin (the narrow phase's second test).

A mesh element's hull contains the solid the mesh bounds, so the hull distance is a lower bound of the mesh
distance: hull-free is mesh-free, and only a pair of elements whose hulls are within the margin is asked here.
Such a pair is **free by the meshes** at margin ``m`` when both hold:

* the surfaces are apart by more than ``max(m, 0)``: coal's collision test of the two BVH meshes (or a mesh and
  a primitive, whose solid coal takes whole) with that security margin finds no contact. A BVH mesh has no
  penetration depth (overlapping meshes read 0), so a negative margin asks for more than 0, never less;
* neither solid lies inside the other: surfaces more than ``m`` apart leave every connected component of one
  mesh's surface wholly inside or wholly outside the other's solid, so one vertex per component (a primitive's
  centre) is tested against the other mesh by its generalised winding number (Jacobson et al. 2013: the solid
  angle the triangles subtend over ``4 pi``; 1 inside a closed outward-wound mesh, 0 outside, and near those on
  a mesh with small holes, which several robots' collision meshes have), inside when ``|w| >= 0.5``. A primitive
  inside a mesh is caught there; a mesh inside a primitive is a contact already (coal takes the primitive whole).

Otherwise the pair is in collision (a pair of two primitives is decided by its exact distance alone). The faces
come from trimesh's repaired copy of the mesh coal holds (duplicate vertices merged, winding made consistent and
outward where it can be), computed once per mesh.
"""
from __future__ import annotations

from typing import Any

import numpy as np

WINDING_INSIDE = 0.5
"""``|winding number|`` at or above which a point is inside a mesh's solid."""

_CENTRED = ("Box", "Sphere", "Cylinder", "Capsule", "Cone", "Ellipsoid")
"""coal primitives whose frame origin lies inside them (their containment witness)."""


class TriangleMesh:
    """A BVH mesh's faces ``(F, 3, 3)`` (outward where trimesh can orient them), its axis-aligned bounds, and one
    vertex per connected component of its surface (``witnesses (C, 3)``), in the mesh's own frame."""

    def __init__(self, bvh: Any) -> None:
        import trimesh

        vertices = np.asarray(bvh.vertices(), dtype=np.float64)
        faces = np.array([[t[0], t[1], t[2]] for t in (bvh.tri_indices(k) for k in range(bvh.num_tris))],
                         dtype=np.int64).reshape(-1, 3)
        mesh = trimesh.Trimesh(vertices, faces, process=True)
        trimesh.repair.fix_normals(mesh)  # consistent winding, outward where the mesh is closed enough to tell
        self.faces = np.asarray(mesh.vertices)[np.asarray(mesh.faces)].reshape(-1, 3, 3)
        corners = self.faces.reshape(-1, 3)
        self.lower = corners.min(0) if len(corners) else np.full(3, np.inf)  # no face: nothing is inside
        self.upper = corners.max(0) if len(corners) else np.full(3, -np.inf)
        labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(mesh.faces))
        first = np.unique(labels, return_index=True)[1]
        self.witnesses = self.faces[first, 0]  # the first vertex of each component's first face
        self.watertight = bool(mesh.is_watertight)

    def winding_numbers(self, points: np.ndarray) -> np.ndarray:
        """``(k,)`` generalised winding numbers of ``points (k, 3)`` (this mesh's frame); points outside the
        bounds read 0 without the sum."""
        out = np.zeros(len(points))
        near = np.flatnonzero(((points >= self.lower) & (points <= self.upper)).all(1))
        if near.size:
            out[near] = winding_numbers(self.faces, points[near])
        return out


def winding_numbers(faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(k,)`` winding numbers of ``points (k, 3)`` for the triangles ``faces (F, 3, 3)``: the sum of their
    signed solid angles (Van Oosterom and Strackee) over ``4 pi``."""
    d = faces[None, :, :, :] - points[:, None, None, :]  # (k, F, 3 corners, 3)
    a, b, c = d[:, :, 0], d[:, :, 1], d[:, :, 2]
    la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
    numerator = np.einsum("kfi,kfi->kf", a, np.cross(b, c))
    denominator = (la * lb * lc + np.einsum("kfi,kfi->kf", a, b) * lc + np.einsum("kfi,kfi->kf", a, c) * lb
                   + np.einsum("kfi,kfi->kf", b, c) * la)
    return 2.0 * np.arctan2(numerator, denominator).sum(1) / (4.0 * np.pi)


class MeshDecider:
    """The meshes' decision for a :class:`~torch_manifold.collision.exact.MeshGeometry`'s placed elements
    (module docstring). ``meshes[k]``: element ``k``'s BVH mesh, ``None`` for a primitive (its shape is the
    geometry's own, ``shapes[k]``); ``previous``: a decider of the same meshes whose faces are reused."""

    def __init__(self, coal: Any, meshes: list[Any], shapes: list[Any], previous: MeshDecider | None = None) -> None:
        self._coal = coal
        self.meshes = meshes
        self.shapes = shapes
        self._triangles: dict[int, TriangleMesh] = {}
        if previous is not None:
            self._triangles = {k: t for k, t in previous._triangles.items()
                               if k < len(meshes) and meshes[k] is previous.meshes[k]}

    def decidable(self, i: int, j: int) -> bool:
        """Whether the meshes can free the element pair ``(i, j)`` (at least one is a mesh, the other a mesh or a
        primitive with a known inside point)."""
        if self.meshes[i] is None and self.meshes[j] is None:
            return False
        return all(self.meshes[k] is not None or type(self.shapes[k]).__name__ in _CENTRED for k in (i, j))

    def triangles(self, k: int) -> TriangleMesh:
        if k not in self._triangles:
            self._triangles[k] = TriangleMesh(self.meshes[k])
        return self._triangles[k]

    def free(self, i: int, j: int, placements: Any, margin: float) -> bool:
        """Whether the placed elements ``i, j`` (``placements[k]``: coal/pinocchio poses) are free by the meshes at
        ``margin``; False where :meth:`decidable` is False."""
        if not self.decidable(i, j):
            return False
        coal = self._coal
        gi = self.meshes[i] if self.meshes[i] is not None else self.shapes[i]
        gj = self.meshes[j] if self.meshes[j] is not None else self.shapes[j]
        request = coal.CollisionRequest()
        request.security_margin = max(float(margin), 0.0)
        request.num_max_contacts = 1
        if coal.collide(gi, placements[i], gj, placements[j], request, coal.CollisionResult()):
            return False
        Ti, Tj = _matrix(placements[i]), _matrix(placements[j])
        return not (self._inside(i, j, np.linalg.solve(Tj, Ti)) or self._inside(j, i, np.linalg.solve(Ti, Tj)))

    def _inside(self, inner: int, outer: int, T: np.ndarray) -> bool:
        """Whether a witness of element ``inner`` lies in mesh ``outer``'s solid (``T``: inner's frame in outer's)."""
        if self.meshes[outer] is None:
            return False  # a primitive is solid for coal: anything inside it was a contact
        points = self.triangles(inner).witnesses if self.meshes[inner] is not None else np.zeros((1, 3))
        points = points @ T[:3, :3].T + T[:3, 3]
        return bool((np.abs(self.triangles(outer).winding_numbers(points)) >= WINDING_INSIDE).any())


def _matrix(pose: Any) -> np.ndarray:
    """``(4, 4)`` of a pinocchio ``SE3`` or a coal ``Transform3s``."""
    if hasattr(pose, "homogeneous"):
        return np.asarray(pose.homogeneous, dtype=np.float64)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.asarray(pose.getRotation()), np.asarray(pose.getTranslation())
    return T


__all__ = ["MeshDecider", "TriangleMesh", "winding_numbers", "WINDING_INSIDE"]
