"""Drake as the peer planner: the same URDF, the same obstacles, pose constraints and a minimum distance.

The robot (``robots/panda.urdf`` through :func:`benchmarks.collision_reference.drake_urdf`, the fingers
welded at the collision model's held values so the plant's positions are exactly ``q``) and the
obstacles go into one ``MultibodyPlant`` + ``SceneGraph``; the self-collision pairs that count are the
collision model's ``self_pairs`` (every other robot link pair is filtered), so both planners avoid the
same contacts. Problems, per planner of :mod:`torch_manifold.planning`:

* self-motion (:func:`drake_self_motion`): ``KinematicTrajectoryOptimization`` (B-spline) from ``q_start`` to
  ``q_goal`` with the end pose held by ``PositionConstraint`` + ``OrientationConstraint`` and
  ``MinimumDistanceLowerBoundConstraint`` at ``n_path`` evenly spaced path parameters, joint limits, a
  path-length cost; initial guess: the straight joint-space line with each control point projected onto
  the pose by ``InverseKinematics`` (what a Drake user would seed it with);
* task path (:func:`drake_task_path`): the same with the ``k``-th pose of the family at ``s = k / (T - 1)``
  and the collision constraint at ``n_path`` parameters; initial guess: sequential IK along the family from
  ``q_start`` (each solve seeded with the previous);
* reach the manifold (:func:`drake_to_manifold`): ``InverseKinematics`` for a collision-free goal on the
  pose (seeded at the start, then up to 9 random seeds while it fails), then ``KinematicTrajectoryOptimization``
  from the start with the pose at
  ``s = 1`` and the collision constraint at ``n_path`` parameters; initial guess: the straight line to the
  IK goal.

SNOPT (bundled with PyPI ``drake``) solves every program (:data:`SNOPT_OPTIONS`); the time of a plan includes
the seeding IK solves. Each function returns a :class:`PeerResult` whose path is the B-spline sampled at ``samples``
evenly spaced times (the benchmark checks it like our paths).

OMPL (PyPI ``ompl`` 2.0.1) was tried as a second peer: see :func:`ompl_status`.
"""
from __future__ import annotations

import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: SNOPT options of the trajectory programs: Drake's defaults except a looser optimality tolerance (feasibility,
#: which is what a plan needs, keeps its default); with the default 1e-6 most long self-motions hit the
#: iteration limit after seconds.
SNOPT_OPTIONS = {"Major optimality tolerance": 1e-3}


def _snopt_options():
    from pydrake.solvers import SnoptSolver, SolverOptions

    options = SolverOptions()
    for key, value in SNOPT_OPTIONS.items():
        options.SetOption(SnoptSolver.id(), key, value)
    return options


@dataclass
class PeerResult:
    """A peer's plan: ``path (T, n)`` numpy, the solver's ``success``, wall ``seconds`` and the solver ``status``."""

    path: np.ndarray
    success: bool
    seconds: float
    status: str = ""


@dataclass
class DrakePlanningScene:
    """Plant, contexts and frames of the peer's diagram (see the module docstring)."""

    diagram: Any
    plant: Any
    context: Any
    plant_context: Any
    world: Any
    end: Any
    lower: np.ndarray
    upper: np.ndarray
    tmpdir: Any = field(default=None, repr=False)


def _welded_fingers_urdf(model, tmp: Path) -> Path:
    """The Drake copy of the model's URDF with the held (finger) joints fixed at their values."""
    from benchmarks.collision_reference import drake_urdf

    path = drake_urdf(model, tmp)
    root = ET.fromstring(path.read_text())
    for joint in root.findall("joint"):
        name = joint.get("name")
        if name not in model.held_joints:
            continue
        axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()]) if joint.find("axis") is not None \
            else np.zeros(3)
        origin = joint.find("origin")
        xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()]) if origin is not None else np.zeros(3)
        xyz = xyz + axis * float(model.held_joints[name])  # prismatic fingers: the offset along the axis
        if origin is None:
            origin = ET.SubElement(joint, "origin")
        origin.set("xyz", " ".join(f"{v:.12g}" for v in xyz))
        joint.set("type", "fixed")
        for tag in ("axis", "limit", "mimic"):
            for el in joint.findall(tag):
                joint.remove(el)
    path.write_text(ET.tostring(root, encoding="unicode"))
    return path


def _register_obstacle(scene_graph, source, index: int, ob) -> None:
    from pydrake.geometry import Box, Capsule, GeometryInstance, ProximityProperties, Sphere
    from pydrake.math import RigidTransform, RotationMatrix

    from torch_manifold.collision import shapes

    def add(X, shape, name):
        gi = GeometryInstance(X, shape, name)
        gi.set_proximity_properties(ProximityProperties())
        scene_graph.RegisterAnchoredGeometry(source, gi)

    if isinstance(ob, shapes.Sphere):
        add(RigidTransform(ob.center.numpy()), Sphere(ob.radius), f"obstacle{index}")
    elif isinstance(ob, shapes.Box):
        add(RigidTransform(RotationMatrix(ob.rotation.numpy()), ob.center.numpy()),
            Box(*(2 * ob.half_extents).numpy()), f"obstacle{index}")
    elif isinstance(ob, shapes.Capsule):
        a, b = ob.a.numpy(), ob.b.numpy()
        d = b - a
        R = RotationMatrix.MakeFromOneVector(d / np.linalg.norm(d), 2)
        add(RigidTransform(R, (a + b) / 2), Capsule(ob.radius, float(np.linalg.norm(d))), f"obstacle{index}")
    else:
        raise TypeError(f"no Drake shape for {ob!r}")


def build_planning_scene(model, end_link: str = "panda_link8") -> DrakePlanningScene:
    """The peer's diagram for a :class:`~torch_manifold.collision.CollisionModel` (its URDF, obstacles, self pairs)."""
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    tmp = tempfile.TemporaryDirectory(prefix="tm_peer_")
    path = _welded_fingers_urdf(model, Path(tmp.name))
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    Parser(plant).AddModels(str(path))
    plant.WeldFrames(plant.world_frame(), plant.GetBodyByName(model.chain.base_link).body_frame())
    plant.Finalize()
    for i, ob in enumerate(model.obstacles):
        _register_obstacle(scene_graph, plant.get_source_id(), i, ob)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    sg_context = scene_graph.GetMyMutableContextFromRoot(context)
    inspector = scene_graph.model_inspector()
    by_link: dict[str, list] = {}
    for gid in inspector.GetAllGeometryIds():
        body = plant.GetBodyFromFrameId(inspector.GetFrameId(gid))
        if body is not None and body.name() != "world":
            by_link.setdefault(body.name(), []).append(gid)
    pairs = {frozenset(p) for p in model.self_pairs}
    names = sorted(by_link)
    declaration = CollisionFilterDeclaration()
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if frozenset((a, b)) not in pairs:
                declaration.ExcludeBetween(GeometrySet(by_link[a]), GeometrySet(by_link[b]))
    scene_graph.collision_filter_manager(sg_context).Apply(declaration)
    if plant.num_positions() != model.n:
        raise RuntimeError(f"the Drake plant has {plant.num_positions()} positions, the model {model.n}")
    return DrakePlanningScene(diagram, plant, context, plant.GetMyMutableContextFromRoot(context),
                              plant.world_frame(), plant.GetFrameByName(end_link),
                              plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits(), tmp)


def pose_from_target(target) -> tuple[np.ndarray, np.ndarray]:
    """Position ``(3,)`` and rotation ``(3, 3)`` of a pose target ``(7,)`` (position, quaternion ``w, x, y, z``)."""
    t = np.asarray(target, dtype=np.float64).reshape(-1)
    w, x, y, z = t[3:7] / np.linalg.norm(t[3:7])
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return t[:3].copy(), R


def _pose_constraints(scene: DrakePlanningScene, p: np.ndarray, R: np.ndarray, tol: float):
    from pydrake.math import RotationMatrix
    from pydrake.multibody.inverse_kinematics import OrientationConstraint, PositionConstraint

    pc = PositionConstraint(scene.plant, scene.world, p - tol, p + tol, scene.end, np.zeros(3), scene.plant_context)
    oc = OrientationConstraint(scene.plant, scene.world, RotationMatrix(R), scene.end, RotationMatrix(), tol,
                               scene.plant_context)
    return pc, oc


def drake_ik(scene: DrakePlanningScene, p: np.ndarray, R: np.ndarray, seed: np.ndarray, min_distance: float = 0.0,
             tol: float = 1e-6) -> tuple[bool, np.ndarray]:
    """``InverseKinematics`` for the pose with the minimum-distance constraint, seeded at ``seed``; SNOPT."""
    from pydrake.math import RotationMatrix
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import SnoptSolver

    ik = InverseKinematics(scene.plant, scene.plant_context)
    ik.AddPositionConstraint(scene.end, np.zeros(3), scene.world, p - tol, p + tol)
    ik.AddOrientationConstraint(scene.world, RotationMatrix(R), scene.end, RotationMatrix(), tol)
    if min_distance is not None:
        ik.AddMinimumDistanceLowerBoundConstraint(min_distance, 0.01)
    prog = ik.get_mutable_prog()
    prog.AddQuadraticErrorCost(np.eye(len(seed)), seed, ik.q())
    prog.SetInitialGuess(ik.q(), seed)
    result = SnoptSolver().Solve(prog)
    return bool(result.is_success()), np.asarray(result.GetSolution(ik.q()))


def _trajopt(scene: DrakePlanningScene, guess: np.ndarray, constraints: list[tuple[Any, float]],
             q_start: np.ndarray, q_goal: np.ndarray | None, min_distance: float, n_path: int, samples: int
             ) -> tuple[np.ndarray, bool, str]:
    """``KinematicTrajectoryOptimization`` with ``guess (n, n_control)`` control points, the path constraints
    ``(constraint, s)``, fixed ends, limits, a minimum distance at ``n_path`` parameters; the sampled path."""
    from pydrake.multibody.inverse_kinematics import MinimumDistanceLowerBoundConstraint
    from pydrake.planning import KinematicTrajectoryOptimization
    from pydrake.solvers import SnoptSolver
    from pydrake.trajectories import BsplineTrajectory

    n, n_control = guess.shape
    trajopt = KinematicTrajectoryOptimization(n, n_control, spline_order=4, duration=1.0)
    trajopt.AddDurationCost(1.0)
    trajopt.AddPathLengthCost(1.0)
    trajopt.AddPositionBounds(scene.lower, scene.upper)
    trajopt.AddDurationConstraint(0.1, 10.0)
    trajopt.AddPathPositionConstraint(q_start, q_start, 0.0)
    if q_goal is not None:
        trajopt.AddPathPositionConstraint(q_goal, q_goal, 1.0)
    for constraint, s in constraints:
        trajopt.AddPathPositionConstraint(constraint, s)
    distance = MinimumDistanceLowerBoundConstraint(scene.plant, min_distance, scene.plant_context, None, 0.01)
    for s in np.linspace(0.0, 1.0, n_path):
        trajopt.AddPathPositionConstraint(distance, s)
    trajopt.SetInitialGuess(BsplineTrajectory(trajopt.basis(), guess))
    result = SnoptSolver().Solve(trajopt.prog(), None, _snopt_options())
    traj = trajopt.ReconstructTrajectory(result)
    ts = np.linspace(traj.start_time(), traj.end_time(), samples)
    path = np.stack([np.asarray(traj.value(t)).reshape(-1) for t in ts])
    return path, bool(result.is_success()), str(result.get_solution_result()).split(".")[-1]


def _projected_line(scene: DrakePlanningScene, a: np.ndarray, b: np.ndarray, p: np.ndarray, R: np.ndarray,
                    n_control: int) -> np.ndarray:
    """Control points ``(n, n_control)``: the straight line ``a -> b``, interior points projected by IK."""
    pts = np.linspace(a, b, n_control)
    for k in range(1, n_control - 1):
        ok, q = drake_ik(scene, p, R, pts[k], min_distance=None)
        if ok:
            pts[k] = q
    return pts.T


def drake_self_motion(scene: DrakePlanningScene, target, q_start, q_goal, n_control: int = 16, n_path: int = 40,
                      min_distance: float = 0.0, tol: float = 1e-6, samples: int = 400) -> PeerResult:
    """Hold the pose of ``target`` from ``q_start`` to ``q_goal`` (module docstring)."""
    t0 = time.perf_counter()
    p, R = pose_from_target(target)
    a, b = np.asarray(q_start, dtype=np.float64), np.asarray(q_goal, dtype=np.float64)
    guess = _projected_line(scene, a, b, p, R, n_control)
    pc, oc = _pose_constraints(scene, p, R, tol)
    cons = [(c, s) for s in np.linspace(0.0, 1.0, n_path) for c in (pc, oc)]
    path, ok, status = _trajopt(scene, guess, cons, a, b, min_distance, n_path, samples)
    return PeerResult(path, ok, time.perf_counter() - t0, status)


def drake_task_path(scene: DrakePlanningScene, targets, q_start, n_control: int | None = None, n_path: int = 40,
                    min_distance: float = 0.0, tol: float = 1e-6, samples: int = 400) -> PeerResult:
    """Follow the family ``targets (T, 7)`` from ``q_start`` (module docstring)."""
    t0 = time.perf_counter()
    targets = np.asarray(targets, dtype=np.float64)
    T = targets.shape[0]
    n_control = max(T, 8) if n_control is None else n_control
    poses = [pose_from_target(t) for t in targets]
    seeds = [np.asarray(q_start, dtype=np.float64)]
    for p, R in poses[1:]:
        ok, q = drake_ik(scene, p, R, seeds[-1], min_distance=min_distance)
        seeds.append(q if ok else seeds[-1])
    seeds_arr = np.stack(seeds)
    idx = np.linspace(0, T - 1, n_control)
    guess = np.stack([np.interp(idx, np.arange(T), seeds_arr[:, j]) for j in range(seeds_arr.shape[1])])
    cons = []
    for k, (p, R) in enumerate(poses):
        pc, oc = _pose_constraints(scene, p, R, tol)
        cons += [(pc, k / (T - 1)), (oc, k / (T - 1))]
    path, ok, status = _trajopt(scene, guess, cons, seeds[0], None, min_distance, n_path, samples)
    return PeerResult(path, ok, time.perf_counter() - t0, status)


def drake_to_manifold(scene: DrakePlanningScene, target, q_start, n_control: int = 10, n_path: int = 30,
                      min_distance: float = 0.0, tol: float = 1e-6, samples: int = 400, ik_attempts: int = 10
                      ) -> PeerResult:
    """From ``q_start`` to any configuration with the pose of ``target`` (module docstring)."""
    t0 = time.perf_counter()
    p, R = pose_from_target(target)
    a = np.asarray(q_start, dtype=np.float64)
    rng = np.random.default_rng(0)
    for attempt in range(ik_attempts):  # the start first, then random seeds inside the limits
        seed = a if attempt == 0 else rng.uniform(scene.lower, scene.upper)
        ok, goal = drake_ik(scene, p, R, seed, min_distance=min_distance)
        if ok:
            break
    if not ok:
        return PeerResult(a[None], False, time.perf_counter() - t0, "ik_failed")
    guess = np.linspace(a, goal, n_control).T
    pc, oc = _pose_constraints(scene, p, R, tol)
    path, ok, status = _trajopt(scene, guess, [(pc, 1.0), (oc, 1.0)], a, None, min_distance, n_path, samples)
    return PeerResult(path, ok, time.perf_counter() - t0, status)


def ompl_status() -> str:
    """What the installed OMPL Python bindings offer for constrained planning (one line for the report).

    Probes a unit-sphere constraint in R^3: ``ProjectedStateSpace`` and ``ConstrainedSpaceInformation``
    construct, but a constrained state (``allocState()``) exposes no element access and
    ``copyFromReals`` refuses it, so start and goal states cannot be set from Python.
    """
    try:
        from ompl import base as ob
    except ImportError as err:
        return f"OMPL not importable ({err})"
    have = [name for name in ("ProjectedStateSpace", "AtlasStateSpace", "Constraint") if hasattr(ob, name)]
    ambient = ob.RealVectorStateSpace(3)

    class Sphere(ob.Constraint):
        def __init__(self):
            super().__init__(3, 1)

        def function(self, x, out):
            out[0] = np.linalg.norm(x) - 1.0

    try:
        space = ob.ProjectedStateSpace(ambient, Sphere())
        ob.ConstrainedSpaceInformation(space)
        state = space.allocState()
    except Exception as err:  # noqa: BLE001  (any failure of the bindings is the finding)
        return f"OMPL: constrained spaces do not construct from Python ({type(err).__name__}: {err})"
    problems = []
    try:
        state[0] = 1.0
    except Exception as err:  # noqa: BLE001
        problems.append(f"no element access on {type(state).__name__} ({type(err).__name__})")
    try:
        space.copyFromReals(state, [1.0, 0.0, 0.0])
    except Exception as err:  # noqa: BLE001
        problems.append(f"copyFromReals refuses it ({type(err).__name__})")
    if not problems:
        return f"OMPL ({', '.join(have)}): constrained states are usable from Python"
    return (f"OMPL has {', '.join(have)}, but a constrained state cannot be set from Python: " + "; ".join(problems)
            + " (so no start or goal state can be given to a constrained planner)")


__all__ = ["PeerResult", "DrakePlanningScene", "build_planning_scene", "pose_from_target", "drake_ik",
           "drake_self_motion", "drake_task_path", "drake_to_manifold", "ompl_status"]
