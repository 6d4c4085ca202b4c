"""Collision-aware manifolds: the robot as conservative spheres, the world as shapes, a batched signed distance.

* world objects: :class:`Sphere`, :class:`Box`, :class:`Capsule`, :class:`PointCloud` (:mod:`.shapes`);
* the model: :class:`CollisionModel` (``forward(q) -> (B,)`` signed clearance in metres, ``is_free``,
  ``distances``, ``explain``, ``set_obstacles``), built with :meth:`CollisionModel.from_task` or
  :meth:`CollisionModel.from_urdf`;
* how the robot becomes spheres: :mod:`.robot` (links, held joints, self-collision pairs),
  :mod:`.spheres` (conservative covers and their overshoot bound), :mod:`.urdf_geometry` (collision
  elements and mesh paths), :mod:`.srdf` (``<disable_collisions>``).

Example::

    import torch_manifold as tm
    from torch_manifold.collision import Box, CollisionModel, Sphere

    panda = tm.robots.load("panda")
    model = CollisionModel.from_task(panda, obstacles=[Sphere([0.5, 0, 0.4], 0.1)],
                                     srdf=tm.robots.urdf_path("panda").with_suffix(".srdf"))
    d = model(q)            # (B,) metres, differentiable
    ok = model.is_free(q)   # (B,) bool, conservative
"""
from .errors import CollisionError
from .model import CollisionDistances, CollisionModel
from .robot import RobotSpheres
from .shapes import Box, Capsule, Obstacle, PointCloud, Sphere, box_sdf, capsule_sdf, sphere_sdf
from .spheres import SphereFit
from .srdf import disabled_pairs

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
]
