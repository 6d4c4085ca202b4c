"""Collision-aware manifolds: the robot as conservative spheres, the world as shapes, a batched signed distance.

* world objects: :class:`Sphere`, :class:`Box`, :class:`Capsule`, :class:`PointCloud` (:mod:`.shapes`);
* the model: :class:`CollisionModel` (``forward(q) -> (B,)`` signed clearance in metres, ``is_free``,
  ``distances``, ``explain``, ``set_obstacles``), built with :meth:`CollisionModel.from_task` or
  :meth:`CollisionModel.from_urdf`;
* how the robot becomes spheres: :mod:`.robot` (links, held joints, self-collision pairs),
  :mod:`.spheres` (conservative covers and their overshoot bound), :mod:`.urdf_geometry` (collision
  elements and mesh paths);
* which self pairs are never checked (the model's ``srdf=``): ``"auto"`` (default) takes the SRDF the URDF's
  package ships, found by :func:`find_srdf` (beside the URDF, ``srdf/`` or ``config/`` beside its folder, any
  name; ``model.srdf_choice`` says which and why), and where there is none the automatic allowed-collision
  matrix of :mod:`.acm` (:class:`AllowedCollisionMatrix`: adjacent links, pairs in collision in the default
  state and on nearly all random configurations by exact geometry, cached on disk per robot, ``report()``,
  ``to_srdf()``; ``model.acm``); an SRDF path or text uses that file (:mod:`.srdf`); ``"acm"`` the matrix
  regardless; ``None`` checks every pair but adjacent links. ``torch-manifold acm URDF --end LINK --out x.srdf``
  writes the matrix for MoveIt. :mod:`.health` warns when every configuration collides or a cover exceeds its
  overshoot bound;
* the exact geometry: :class:`MeshGeometry` (:mod:`.exact`: coal through pinocchio's URDF geometry, meshes as
  their hulls; link poses, self and world distances) and the narrow phase (:mod:`.narrow`, :class:`NarrowPhase`):
  where pinocchio and coal are installed ``is_free`` (and collision-aware sampling and the planners) decide the
  configurations the spheres call colliding within their overshoot band by exact distances
  (``CollisionModel(narrow_phase=False)`` keeps the spheres alone; ``model.hard_test`` says which).

Example::

    import torch_manifold as tm
    from torch_manifold.collision import Box, CollisionModel, Sphere

    panda = tm.robots.load("panda")
    model = CollisionModel.from_task(panda, obstacles=[Sphere([0.5, 0, 0.4], 0.1)],
                                     srdf=tm.robots.urdf_path("panda").with_suffix(".srdf"))
    d = model(q)            # (B,) metres, differentiable
    ok = model.is_free(q)   # (B,) bool, conservative
"""
from .acm import AcmSettings, AllowedCollisionMatrix
from .errors import CollisionError
from .exact import MeshGeometry
from .model import CollisionDistances, CollisionModel
from .narrow import NarrowPhase
from .robot import RobotSpheres
from .shapes import Box, Capsule, Obstacle, PointCloud, Sphere, box_sdf, capsule_sdf, sphere_sdf
from .spheres import SphereFit
from .srdf import SrdfChoice, disabled_pairs, find_srdf, write_srdf

__all__ = [
    "CollisionModel",
    "CollisionDistances",
    "CollisionError",
    "Obstacle",
    "Sphere",
    "Box",
    "Capsule",
    "PointCloud",
    "RobotSpheres",
    "SphereFit",
    "box_sdf",
    "capsule_sdf",
    "sphere_sdf",
    "disabled_pairs",
    "find_srdf",
    "write_srdf",
    "SrdfChoice",
    "AcmSettings",
    "AllowedCollisionMatrix",
    "MeshGeometry",
    "NarrowPhase",
]
