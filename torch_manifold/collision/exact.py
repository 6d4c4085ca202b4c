"""Exact collision geometry of a :class:`~torch_manifold.collision.CollisionModel`'s links: coal through pinocchio.

:class:`MeshGeometry` reads the model's URDF with pinocchio (``buildModelFromXML`` for the kinematics,
``buildGeomFromUrdfString`` for the collision elements, whose meshes coal loads) and keeps the elements of the
model's links. Mesh file names are resolved first by the model's own rules
(:func:`~torch_manifold.collision.urdf_geometry.resolve_mesh_path`, with its ``package_dirs``), so pinocchio
reads exactly the files the spheres were fitted to.

Geometry: with ``convex=True`` (the default) every mesh is replaced by its convex hull (coal's
``buildConvexRepresentation``): the shape the sphere cover holds and whose overshoot it bounds
(:mod:`.spheres`), so a sphere clearance and the exact one differ by at most the overshoots, and coal's
GJK/EPA gives a signed distance (negative = penetration depth). ``convex=False`` keeps the triangle meshes
(BVH; tighter for concave links, but the distance of touching meshes is 0, not a depth). Hulls keep the meshes
too: :meth:`MeshGeometry.free_rows` asks them where the hulls are within the margin (:mod:`.triangles`).

Configurations: the chain's ``q (B, n)`` becomes pinocchio's configuration through the chain's joint
names (``theta = multiplier * q[variable] + offset``; a continuous joint is ``(cos, sin)`` there), every
joint outside the chain sits at the model's ``held_joints`` value (pinocchio's neutral value for one the
model does not hold). Poses are in the chain's base frame, as :meth:`CollisionModel.link_poses`.

World obstacles (:meth:`MeshGeometry.set_obstacles`): :class:`Sphere`, :class:`Box`, :class:`Capsule`
become coal shapes in the base frame; a :class:`PointCloud` has no exact geometry here (its index is
refused by :meth:`world_distances`).

One configuration at a time (pinocchio's placement update, then one coal query per element pair), so this
is the slow exact test for the rows a conservative test cannot decide, not a batch kernel.
"""
from __future__ import annotations

import importlib.util
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from .errors import CollisionError
from .shapes import Box, Capsule, Obstacle, Sphere
from .triangles import MeshDecider
from .urdf_geometry import PackageDirs, resolve_mesh_path

if TYPE_CHECKING:
    from .model import CollisionModel

INSTALL = "exact mesh geometry needs pinocchio with coal (pip install pin)"


def _pinocchio() -> Any:
    """The ``pinocchio`` module, or :class:`CollisionError` saying how to install it."""
    try:
        import coal  # type: ignore[import-untyped]  # noqa: F401  (pinocchio's geometry is coal's)
        import pinocchio
    except ImportError as err:
        raise CollisionError(f"{INSTALL}: {err}") from None
    return pinocchio


def exact_available() -> bool:
    """Whether pinocchio and coal are installed, found without importing them (the narrow phase's default)."""
    for name in ("pinocchio", "coal"):
        try:
            if importlib.util.find_spec(name) is None:
                return False
        except (ImportError, ValueError):  # a module set to None in sys.modules, or a broken parent package
            return False
    return True


def _absolute_meshes(text: str, urdf_dir: Path | None, package_dirs: PackageDirs) -> str:
    """URDF ``text`` with every collision mesh file name replaced by the absolute path of the file it names, and
    the visual elements dropped (pinocchio reads them otherwise)."""
    root = ET.fromstring(text)
    for link in root.findall("link"):
        for el in link.findall("visual"):
            link.remove(el)
        for mesh in link.iter("mesh"):
            name = mesh.get("filename")
            if name:
                mesh.set("filename", str(resolve_mesh_path(name, urdf_dir, package_dirs).resolve()))
    return ET.tostring(root, encoding="unicode")


def _coal_shape(obstacle: Obstacle) -> tuple[Any, np.ndarray]:
    """coal geometry of a world object and its pose ``(4, 4)`` in the base frame."""
    import coal

    T = np.eye(4)
    if isinstance(obstacle, Sphere):
        T[:3, 3] = obstacle.center.numpy()
        return coal.Sphere(float(obstacle.radius)), T
    if isinstance(obstacle, Box):
        T[:3, :3], T[:3, 3] = obstacle.rotation.numpy(), obstacle.center.numpy()
        return coal.Box(*(2.0 * obstacle.half_extents.numpy()).tolist()), T
    if isinstance(obstacle, Capsule):
        a, b = obstacle.a.numpy(), obstacle.b.numpy()
        axis = b - a
        length = float(np.linalg.norm(axis))
        T[:3, 3] = (a + b) / 2
        if length > 0:
            T[:3, :3] = _frame_with_z(axis / length)
        return coal.Capsule(float(obstacle.radius), length), T
    raise CollisionError(f"no exact geometry for a {type(obstacle).__name__} (spheres, boxes and capsules have one)")


def _hull(mesh: Any) -> Any:
    """coal ``Convex`` hull of a coal triangle mesh's vertices, by qhull (``Qt``).

    Not the mesh's own ``buildConvexRepresentation``: on PR2's ``base_L.stl`` that hull's support search stops at a
    local maximum, so coal put it 0.457 m from the elbow where its vertices are 0.255 m away (a too-large
    distance: unsafe). qhull's hull carries the neighbours the search climbs."""
    import coal

    points = coal.StdVec_Vec3s()
    for v in np.asarray(mesh.vertices(), dtype=np.float64):
        points.append(v)
    try:
        return coal.Convex.convexHull(points, False, "Qt")
    except Exception as err:  # qhull refuses flat or degenerate point sets
        raise CollisionError(f"cannot build the convex hull of a collision mesh ({mesh.num_vertices} vertices): "
                             f"{err}") from None


def _frame_with_z(z: np.ndarray) -> np.ndarray:
    """A rotation ``(3, 3)`` whose third column is the unit vector ``z``."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack((x, np.cross(z, x), z), axis=1)


class MeshGeometry:
    """Exact collision geometry of a CollisionModel's links (coal via pinocchio's URDF geometry).

    Build it with :meth:`from_model`. Attributes: ``link_names`` (the model's links it carries, in the model's
    order), ``n`` (columns of ``q``), ``convex`` (meshes as their hulls), ``elements`` (``{link: [geometry object
    index, ...]}``), ``obstacles`` (the world it holds, see :meth:`set_obstacles`).
    """

    def __init__(self, urdf_text: str, spec, base_link: str, link_names: Sequence[str],
                 held_joints: dict[str, float], package_dirs: PackageDirs = None, urdf_dir: Path | None = None,
                 convex: bool = True) -> None:
        pin = _pinocchio()
        import coal

        self._pin, self._coal = pin, coal
        self._request = coal.DistanceRequest()  # coal's default guess for every query (see _distance)
        self.convex = bool(convex)
        text = _absolute_meshes(urdf_text, urdf_dir, package_dirs)
        try:
            self.model = pin.buildModelFromXML(text)
            geoms = pin.buildGeomFromUrdfString(self.model, text, pin.COLLISION)
        except Exception as err:  # pinocchio raises ValueError/RuntimeError with urdfdom's or assimp's text
            raise CollisionError(f"pinocchio cannot read this URDF's collision geometry: "
                                 f"{str(err).splitlines()[0] if str(err) else type(err).__name__}") from None
        self.data = self.model.createData()
        self.n = int(spec.n)
        self._setup_configuration(spec, held_joints)
        self._base = self._frame(base_link)
        self._robot = self._robot_objects(geoms, list(link_names))
        self.link_names = [name for name in link_names if self.elements.get(name)]
        self.set_obstacles([])

    @classmethod
    def from_model(cls, model: CollisionModel, convex: bool = True) -> MeshGeometry:
        """The exact geometry of ``model``'s links: its URDF, ``package_dirs``, chain and held joints."""
        from ..kinematics.urdf_source import read_urdf_text

        source = model.urdf_source
        text = read_urdf_text(source)
        urdf_dir = None if text is source else Path(os.fspath(source)).resolve().parent
        geometry = cls(text, model.chain.spec, model.chain.base_link, model.link_names, model.held_joints,
                       model.package_dirs, urdf_dir, convex)
        missing = [name for name in model.link_names if name not in geometry.link_names]
        if missing:
            raise CollisionError(f"pinocchio's collision geometry lacks the model's links {missing} (an element "
                                 "type its URDF parser does not read?)")
        return geometry

    # ------------------------------------------------------------------ construction
    def _frame(self, name: str) -> int:
        pin = self._pin
        if self.model.existFrame(name, pin.BODY):
            return int(self.model.getFrameId(name, pin.BODY))
        if self.model.existFrame(name):
            return int(self.model.getFrameId(name))
        raise CollisionError(f"pinocchio's model of this URDF has no frame {name!r}")

    def _setup_configuration(self, spec, held: dict[str, float]) -> None:
        """``q (n,) -> theta (k,) -> pinocchio q (nq,)`` over a template holding every other joint."""
        model, pin = self.model, self._pin
        missing = [name for name in spec.joint_names if not model.existJointName(name)]
        if missing:
            raise CollisionError(f"pinocchio's model of this URDF lacks the chain joints {missing}")
        template = pin.neutral(model)
        for name, value in held.items():
            if model.existJointName(name):
                self._set_joint(template, int(model.getJointId(name)), float(value))
        ids = [int(model.getJointId(name)) for name in spec.joint_names]
        self._template = template
        self._idx = np.array([model.joints[i].idx_q for i in ids], dtype=np.int64)
        self._wide = np.array([model.joints[i].nq == 2 for i in ids])  # continuous joints: (cos, sin)
        self._variable = np.asarray(spec.variable, dtype=np.int64)
        self._multiplier = np.asarray(spec.multiplier, dtype=np.float64)
        self._offset = np.asarray(spec.offset, dtype=np.float64)

    def _set_joint(self, q_pin: np.ndarray, joint: int, value: float) -> None:
        j = self.model.joints[joint]
        if j.nq == 1:
            q_pin[j.idx_q] = value
        elif j.nq == 2:
            q_pin[j.idx_q:j.idx_q + 2] = np.cos(value), np.sin(value)

    def _robot_objects(self, geoms, link_names: list[str]) -> list[Any]:
        """The geometry objects of the model's links (hulls when ``convex``), grouped in ``self.elements``."""
        wanted = set(link_names)
        objects: list[Any] = []
        self._robot_meshes: list[Any] = []  # each object's triangle mesh (BVH), None for a primitive
        self.elements: dict[str, list[int]] = {}
        for obj in geoms.geometryObjects:
            link = self.model.frames[obj.parentFrame].name
            if link not in wanted:
                continue
            obj = self._pin.GeometryObject(obj)
            mesh = obj.geometry if hasattr(obj.geometry, "vertices") else None  # a triangle mesh (BVH)
            self._robot_meshes.append(mesh)
            if self.convex and mesh is not None:  # its hull
                obj.geometry = _hull(mesh)
            self.elements.setdefault(link, []).append(len(objects))
            objects.append(obj)
        return objects

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> MeshGeometry:
        """Hold the world ``obstacles`` (base frame, as the model's); a :class:`PointCloud` is kept without
        geometry. Returns self."""
        pin = self._pin
        gm = pin.GeometryModel()
        for obj in self._robot:
            gm.addGeometryObject(obj)
        self._obstacle_object: dict[int, int] = {}
        base = self._base_placement()
        for i, ob in enumerate(obstacles):
            if not isinstance(ob, (Sphere, Box, Capsule)):  # a PointCloud (its kind is "sphere" too) has none here
                continue
            shape, T = _coal_shape(ob)
            self._obstacle_object[i] = len(gm.geometryObjects)
            gm.addGeometryObject(pin.GeometryObject(f"obstacle_{i}", 0, pin.SE3(base @ T), shape))
        self.obstacles = list(obstacles)
        self.geometry_model = gm
        self._geometry_data = pin.GeometryData(gm)
        self._shapes = [obj.geometry for obj in gm.geometryObjects]
        meshes = self._robot_meshes + [None] * (len(self._shapes) - len(self._robot))
        self._decider = MeshDecider(self._coal, meshes, self._shapes, getattr(self, "_decider", None))
        return self

    def _base_placement(self) -> np.ndarray:
        """The base frame's pose ``(4, 4)`` in pinocchio's world (constant: the joints above it are held)."""
        self._pin.framesForwardKinematics(self.model, self.data, self._template)
        return self.data.oMf[self._base].homogeneous.copy()

    # ------------------------------------------------------------------ configurations and poses
    def configurations(self, q: torch.Tensor | np.ndarray) -> np.ndarray:
        """pinocchio configurations ``(B, nq)`` of the chain's ``q: (B, n)`` (or ``(n,)``)."""
        if isinstance(q, torch.Tensor):
            q = q.detach().cpu().to(torch.float64).numpy()
        q = np.asarray(q, dtype=np.float64)
        q = q.reshape(1, -1) if q.ndim == 1 else q
        if q.ndim != 2 or q.shape[1] != self.n:
            raise CollisionError(f"q must have shape (B, {self.n}), got {tuple(q.shape)}")
        if not np.isfinite(q).all():
            raise CollisionError("q contains NaN or inf")
        theta = q[:, self._variable] * self._multiplier + self._offset
        out = np.repeat(self._template[None], q.shape[0], axis=0)
        narrow, wide = ~self._wide, self._wide
        out[:, self._idx[narrow]] = theta[:, narrow]
        out[:, self._idx[wide]] = np.cos(theta[:, wide])
        out[:, self._idx[wide] + 1] = np.sin(theta[:, wide])
        return out

    def link_poses(self, q: torch.Tensor | np.ndarray) -> np.ndarray:
        """Base-frame poses ``(B, L, 4, 4)`` of ``link_names`` at ``q: (B, n)`` by pinocchio's kinematics."""
        pin = self._pin
        frames = [self._frame(name) for name in self.link_names]
        Q = self.configurations(q)
        out = np.empty((Q.shape[0], len(frames), 4, 4))
        for b, q_pin in enumerate(Q):
            pin.framesForwardKinematics(self.model, self.data, q_pin)
            inv = np.linalg.inv(self.data.oMf[self._base].homogeneous)
            for k, f in enumerate(frames):
                out[b, k] = inv @ self.data.oMf[f].homogeneous
        return out

    # ------------------------------------------------------------------ distances
    def _objects(self, name: str | int) -> list[int]:
        """Geometry objects of a link name, or of a world obstacle index."""
        if isinstance(name, str):
            if name not in self.elements:
                raise CollisionError(f"{name!r} is not one of the links {self.link_names}")
            return self.elements[name]
        if name not in self._obstacle_object:
            kind = "PointCloud" if 0 <= name < len(self.obstacles) else "no obstacle"
            raise CollisionError(f"obstacle {name!r} has no exact geometry ({kind}; obstacles: {self.obstacles})")
        return [self._obstacle_object[name]]

    def _element_pairs(self, pairs: Sequence[tuple[str | int, str | int]]) -> list[list[tuple[int, int]]]:
        """For each pair of links / obstacles, the pairs of their geometry objects."""
        return [[(i, j) for i in self._objects(a) for j in self._objects(b)] for a, b in pairs]

    def _placed(self, q_pin: np.ndarray) -> None:
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, q_pin)
        pin.updateGeometryPlacements(self.model, self.data, self.geometry_model, self._geometry_data)

    def _distance(self, element_pairs: list[tuple[int, int]]) -> float:
        """Smallest signed distance over pairs of placed geometry objects: one ``coal.distance`` each, from coal's
        default guess (pinocchio's ``computeDistance`` starts from the previous query's cached guess, which on
        nearly touching hulls returned -3.8 mm where the hulls are 0.1 mm apart)."""
        shapes, placed, request = self._shapes, self._geometry_data.oMg, self._request
        distance, result = self._coal.distance, self._coal.DistanceResult
        return min(float(distance(shapes[i], placed[i], shapes[j], placed[j], request, result()))
                   for i, j in element_pairs)

    def distances(self, q: torch.Tensor | np.ndarray, pairs: Sequence[tuple[str | int, str | int]]) -> np.ndarray:
        """``(B, P)`` float64 signed distances (m) of ``pairs`` at ``q: (B, n)``: a pair names two links, or a link
        and a world obstacle's index into :attr:`obstacles` (min over their elements; ``<= 0`` in contact)."""
        element_pairs = self._element_pairs(pairs)
        Q = self.configurations(q)
        out = np.empty((Q.shape[0], len(element_pairs)))
        for b, q_pin in enumerate(Q):
            self._placed(q_pin)
            for p, ks in enumerate(element_pairs):
                out[b, p] = self._distance(ks)
        return out

    def self_distances(self, q: torch.Tensor | np.ndarray, pairs: Sequence[tuple[str, str]]) -> np.ndarray:
        """``(B, P)`` float64 signed distances (m) between the two links of each pair at ``q: (B, n)`` (min over
        their collision elements; ``<= 0`` in contact or penetration)."""
        for pair in pairs:
            if len(pair) != 2 or not all(isinstance(name, str) for name in pair):
                raise CollisionError(f"self pair {pair!r} must name two links of {self.link_names}")
        return self.distances(q, pairs)

    def world_distances(self, q: torch.Tensor | np.ndarray, pairs: Sequence[tuple[str, int]]) -> np.ndarray:
        """``(B, P)`` float64 signed distances (m) of ``(link, obstacle index)`` pairs at ``q: (B, n)``."""
        for pair in pairs:
            if len(pair) != 2 or not isinstance(pair[0], str) or isinstance(pair[1], (str, bool)):
                raise CollisionError(f"world pair {pair!r} must be (link name, obstacle index)")
        return self.distances(q, [(a, int(b)) for a, b in pairs])

    def pair_distances(self, q: torch.Tensor | np.ndarray,
                       wanted: Sequence[Sequence[tuple[str | int, str | int]]]) -> list[np.ndarray]:
        """Per configuration its own pairs: ``wanted[b]`` the pairs of row ``b`` of ``q: (B, n)``; returns one
        ``(P_b,)`` array of signed distances per row (the narrow phase asks only the pairs a row needs)."""
        Q = self.configurations(q)
        if len(wanted) != Q.shape[0]:
            raise CollisionError(f"pair_distances: {len(wanted)} pair lists for {Q.shape[0]} configurations")
        out = []
        for q_pin, pairs in zip(Q, wanted):
            element_pairs = self._element_pairs(pairs)
            self._placed(q_pin)
            out.append(np.array([self._distance(ks) for ks in element_pairs]))
        return out

    def free_rows(self, q: torch.Tensor | np.ndarray, wanted: Sequence[Sequence[tuple[str | int, str | int]]],
                  margin: float, meshes: bool = True) -> tuple[list[bool], int]:
        """Per row of ``q: (B, n)``, whether every pair of ``wanted[b]`` is free at ``margin``: its elements' exact
        distances (hulls) above it, or (``meshes``, where :attr:`convex`) the element pairs within it free by the
        triangle meshes (:mod:`.triangles`), asked in ``wanted``'s order after every hull and stopping at the first
        contact. Returns the rows' answers and the number of element pairs the meshes were asked."""
        Q = self.configurations(q)
        if len(wanted) != Q.shape[0]:
            raise CollisionError(f"free_rows: {len(wanted)} pair lists for {Q.shape[0]} configurations")
        meshes = meshes and self.convex
        out, asked = [], 0
        shapes, request, decider = self._shapes, self._request, self._decider
        distance, result = self._coal.distance, self._coal.DistanceResult
        for q_pin, pairs in zip(Q, wanted):
            self._placed(q_pin)
            placed = self._geometry_data.oMg
            close = [(i, j) for ks in self._element_pairs(pairs) for i, j in ks
                     if float(distance(shapes[i], placed[i], shapes[j], placed[j], request, result())) <= margin]
            free = not close or (meshes and all(decider.decidable(i, j) for i, j in close))
            for i, j in close if free else ():
                asked += 1
                if not decider.free(i, j, placed, margin):
                    free = False
                    break
            out.append(free)
        return out, asked

    def __repr__(self) -> str:
        count = sum(len(v) for v in self.elements.values())
        return (f"MeshGeometry(links={len(self.link_names)}, elements={count}, convex={self.convex}, "
                f"obstacles={len(self._obstacle_object)})")


__all__ = ["MeshGeometry", "exact_available"]
