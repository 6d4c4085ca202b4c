"""Drake as the exact reference for :class:`torch_manifold.collision.CollisionModel`.

Drake (PyPI ``drake``) loads the same URDF into a ``MultibodyPlant`` + ``SceneGraph``, the obstacles
become anchored geometries, and ``QueryObject.ComputeSignedDistancePairwiseClosestPoints`` answers
the signed distances between the TRUE collision geometry (boxes, cylinders, spheres, capsules exactly;
meshes as their convex hulls, as Drake does for point-pair queries). Nothing of the sphere model is
used: only the robot's definition (which URDF, which joints q drives, the held joint values) and the
set of link pairs that count for self-collision (the model's ``self_pairs``, itself the definition of
what "self-collision" means), so Drake's own collision filters are lifted and its pairs filtered by name.

What Drake's URDF parser would refuse is fixed in a temporary copy: ``<mimic>`` tags are dropped (the
joint values are set explicitly), ``<visual>`` elements are dropped, mesh file names are resolved like
the model does (``package://``, relative) and non-OBJ meshes are converted to OBJ with trimesh.

    scene = build_scene(model)                   # model: a CollisionModel (its URDF and obstacles)
    world, self_ = reference_distances(scene, q)  # (B,) numpy each, +inf when nothing to check
    d = reference_distance(scene, q)              # min of both
"""
from __future__ import annotations

import re
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class DrakeScene:
    """A built Drake diagram with its contexts and the bookkeeping to read answers by name."""

    diagram: Any
    plant: Any
    scene_graph: Any
    context: Any
    plant_context: Any
    sg_context: Any
    owner: dict  # GeometryId -> ("link", name) | ("obstacle", index)
    self_pairs: set  # frozenset({link_a, link_b}) counted as self-collision
    joint_positions: dict  # joint name -> index into the plant's positions
    chain: Any  # the model's CompiledChain spec (how q drives the chain joints)
    held: dict  # held joint values outside the chain
    tmpdir: Any = field(default=None, repr=False)


def drake_urdf(model, tmpdir: Path) -> Path:
    """A copy of the model's URDF that Drake parses (see the module docstring)."""
    import trimesh

    from torch_manifold.collision.urdf_geometry import resolve_mesh_path
    from torch_manifold.kinematics.urdf_source import read_urdf_text

    src = model.urdf_source
    text = read_urdf_text(src)
    urdf_dir = None if text is src else Path(src).resolve().parent
    root = ET.fromstring(text)
    for joint in root.findall("joint"):
        for mimic in joint.findall("mimic"):
            joint.remove(mimic)
    for k, link in enumerate(root.findall("link")):
        for vis in link.findall("visual"):
            link.remove(vis)
        for j, col in enumerate(link.findall("collision")):
            mesh = col.find("geometry/mesh")
            if mesh is None:
                continue
            path = resolve_mesh_path(mesh.get("filename", ""), urdf_dir, model.package_dirs)
            if path.suffix.lower() != ".obj":
                out = tmpdir / f"mesh_{k}_{j}.obj"
                trimesh.load(str(path), force="mesh").export(str(out))
                path = out
            mesh.set("filename", str(path.resolve()))
    out = tmpdir / "robot.urdf"
    out.write_text(re.sub(r"^<\?xml[^>]*>", "", ET.tostring(root, encoding="unicode")))
    return out


def _add_obstacle(scene_graph, source_id, index: int, ob) -> list:
    from pydrake.geometry import Box, Capsule, GeometryInstance, ProximityProperties, Sphere
    from pydrake.math import RigidTransform, RotationMatrix

    from torch_manifold.collision import shapes

    def register(X, shape, name):
        gi = GeometryInstance(X, shape, name)
        gi.set_proximity_properties(ProximityProperties())
        return scene_graph.RegisterAnchoredGeometry(source_id, gi)

    if isinstance(ob, shapes.Sphere):
        return [register(RigidTransform(ob.center.numpy()), Sphere(ob.radius), f"obstacle{index}")]
    if isinstance(ob, shapes.PointCloud):
        return [register(RigidTransform(p), Sphere(ob.radius), f"obstacle{index}_{i}")
                for i, p in enumerate(ob.points.numpy())]
    if isinstance(ob, shapes.Box):
        X = RigidTransform(RotationMatrix(ob.rotation.numpy()), ob.center.numpy())
        return [register(X, Box(*(2 * ob.half_extents).numpy()), f"obstacle{index}")]
    if isinstance(ob, shapes.Capsule):
        a, b = ob.a.numpy(), ob.b.numpy()
        d = b - a
        length = float(np.linalg.norm(d))
        R = RotationMatrix.MakeFromOneVector(d / length, 2) if length > 1e-12 else RotationMatrix()
        return [register(RigidTransform(R, (a + b) / 2), Capsule(ob.radius, length), f"obstacle{index}")]
    raise TypeError(f"no Drake shape for {ob!r}")


def build_scene(model, obstacles=None) -> DrakeScene:
    """Drake diagram of ``model``'s robot (base link welded to the world) and its obstacles (or ``obstacles``)."""
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    tmp = tempfile.TemporaryDirectory(prefix="tm_drake_")
    path = drake_urdf(model, Path(tmp.name))
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    Parser(plant).AddModels(str(path))
    root = ET.fromstring(path.read_text())
    if any(el.get("link") == model.chain.base_link for el in root.iterfind("joint/child")):
        raise NotImplementedError("the Drake reference welds the chain's base to the world: it must be the URDF root")
    if model.chain.base_link != "world":  # Drake's parser makes a URDF link named "world" the world itself
        plant.WeldFrames(plant.world_frame(), plant.GetBodyByName(model.chain.base_link).body_frame())
    plant.Finalize()
    source = plant.get_source_id()
    owner: dict = {}
    for i, ob in enumerate(model.obstacles if obstacles is None else obstacles):
        for gid in _add_obstacle(scene_graph, source, i, ob):
            owner[gid] = ("obstacle", i)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    sg_context = scene_graph.GetMyMutableContextFromRoot(context)
    inspector = scene_graph.model_inspector()
    ids = list(inspector.GetAllGeometryIds())
    for gid in ids:
        if gid not in owner:
            owner[gid] = ("link", plant.GetBodyFromFrameId(inspector.GetFrameId(gid)).name())
    scene_graph.collision_filter_manager(sg_context).Apply(CollisionFilterDeclaration().AllowWithin(GeometrySet(ids)))
    names = set(model.chain.spec.joint_names) | set(model.held_joints)
    positions = {n: plant.GetJointByName(n).position_start() for n in names if plant.HasJointNamed(n)}
    return DrakeScene(diagram, plant, scene_graph, context, plant.GetMyMutableContextFromRoot(context), sg_context,
                      owner, {frozenset(p) for p in model.self_pairs}, positions, model.chain.spec,
                      dict(model.held_joints), tmp)


def set_configuration(scene: DrakeScene, q: np.ndarray) -> None:
    """Plant positions for one configuration ``q (n,)`` of the model's variables, held joints at their values."""
    spec = scene.chain
    x = np.zeros(scene.plant.num_positions())
    for name, value in scene.held.items():
        if name in scene.joint_positions:
            x[scene.joint_positions[name]] = value
    theta = spec.multiplier * q[spec.variable] + spec.offset
    for name, value in zip(spec.joint_names, theta):
        x[scene.joint_positions[name]] = value
    scene.plant.SetPositions(scene.plant_context, x)


def reference_distances(scene: DrakeScene, q: Any, max_distance: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Exact robot-world and self-collision minima ``(B,)`` each (``+inf`` when nothing is within ``max_distance``)."""
    q = np.asarray(q, dtype=np.float64).reshape(-1, scene.chain.n)
    port = scene.scene_graph.get_query_output_port()
    world = np.full(len(q), np.inf)
    self_ = np.full(len(q), np.inf)
    owner, pairs = scene.owner, scene.self_pairs
    for b, row in enumerate(q):
        set_configuration(scene, row)
        query = port.Eval(scene.sg_context)
        for r in query.ComputeSignedDistancePairwiseClosestPoints(max_distance):
            (ka, na), (kb, nb) = owner[r.id_A], owner[r.id_B]
            if ka != kb:
                world[b] = min(world[b], r.distance)
            elif ka == "link" and frozenset((na, nb)) in pairs:
                self_[b] = min(self_[b], r.distance)
    return world, self_


def reference_distance(scene: DrakeScene, q: Any) -> np.ndarray:
    """``min(world, self)`` signed distance ``(B,)`` per configuration."""
    world, self_ = reference_distances(scene, q)
    return np.minimum(world, self_)


__all__ = ["DrakeScene", "build_scene", "drake_urdf", "reference_distances", "reference_distance", "set_configuration"]
