"""Robots drawn at sets of configurations: the self-motion along a manifold, seen in task space.

* :func:`plot_planar_arm` - the planar arm as coloured polylines (uses ``PlanarArm.joint_positions``);
* :func:`plot_robot` - a URDF chain (the Panda) in 3-D matplotlib: skeleton through the joint
  frames of the compiled kinematics, end-effector frame axes, and the URDF's visual geometry
  (primitives or meshes, through yourdfpy/trimesh) shaded per configuration;
* :func:`robot_scene` - the same geometry as a :class:`trimesh.Scene` (``.export("poses.glb")``)
  for an interactive viewer.

Both take ``obstacles=`` (world objects of :mod:`torch_manifold.collision`, drawn grey) and
``collision=`` (a :class:`~torch_manifold.collision.CollisionModel`: its conservative spheres are
drawn per pose, and its obstacles when ``obstacles`` is not given).

A *robot* argument may be a shipped robot name (``"panda"``), a URDF path, a
``CompiledChain`` or a task map holding one (``ChainTask``). For a chain or task the geometry
comes from ``urdf=``, else from the shipped robot whose links the chain runs between. Configurations
``q: (B, n)`` follow the chain's variable order (``variable_names``); joints of the URDF outside the chain (the
gripper) are drawn at ``0``.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from ._figure import figure_and_axes, finish, to_numpy
from .joint_space import configurations

Tensor = torch.Tensor

_DEFAULT_END_LINK = {"panda": "panda_link8"}


# ---------------------------------------------------------------------------------------- planar arm
def plot_planar_arm(
    task: Any,
    q: Any,
    target: Any = None,
    ax: Any = None,
    cmap: str = "viridis",
    title: str | None = None,
    linewidth: float = 2.0,
    save: str | Path | None = None,
):
    """Draw a planar arm at configurations ``q: (B, n)`` (e.g. ordered samples of its manifold).

    Each configuration is a polyline base -> joints -> tip, coloured by its index in ``q`` so an
    ordered sweep along the self-motion manifold reads as a colour gradient. ``target`` (2 values,
    or 1 for an x-only task, drawn as a vertical line) marks the task.
    """
    if not hasattr(task, "joint_positions"):
        raise TypeError("plot_planar_arm needs a task with joint_positions(q) -> (B, n + 1, 2), e.g. PlanarArm")
    q = configurations(q)
    pts = to_numpy(task.joint_positions(q))  # (B, n + 1, 2)
    fig, ax = figure_and_axes(ax, three_d=False, size=4.6)
    from matplotlib import colormaps

    colors = colormaps[cmap](np.linspace(0.0, 1.0, max(len(pts), 2)))
    for b, p in enumerate(pts):
        ax.plot(p[:, 0], p[:, 1], "-", color=colors[b], linewidth=linewidth, alpha=0.85)
        ax.plot(p[1:-1, 0], p[1:-1, 1], "o", color=colors[b], markersize=3)
    ax.plot([0], [0], "ks", markersize=7, label="base")
    if target is not None:
        t = to_numpy(torch.as_tensor(target)).reshape(-1)
        if t.size >= 2:
            ax.plot([t[0]], [t[1]], "*", color="red", markersize=14, label="target", zorder=6)
        else:
            ax.axvline(float(t[0]), color="red", linestyle="--", label=f"target x = {float(t[0]):.2f}")
    reach = float(to_numpy(getattr(task, "link_lengths", torch.ones(q.shape[1]))).sum()) * 1.08
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="lower left", fontsize=7)
    if title:
        ax.set_title(title)
    return finish(fig, save)


# ---------------------------------------------------------------------------------------- URDF chains
@dataclass
class RobotModel:
    """What drawing needs from a robot: joint frames ``(B, L, 4, 4)``, variable names, the URDF file."""

    frames: Callable[[Tensor], Tensor]
    variable_names: list[str]
    urdf_path: Path | None
    n: int


def _find_chain(obj: Any) -> Any:
    if hasattr(obj, "joint_frames"):
        return obj
    for name in ("chain", "compiled", "kinematics", "_chain", "_compiled"):
        inner = getattr(obj, name, None)
        if inner is not None and hasattr(inner, "joint_frames"):
            return inner
    return None


def _deepest_link(path: Path) -> str:
    urdf = _load_urdf(str(path), False)
    children: dict[str, str] = {}
    for j in urdf.robot.joints:
        children.setdefault(j.parent, j.child)
    child_links = {j.child for j in urdf.robot.joints}
    link = next(l.name for l in urdf.robot.links if l.name not in child_links)
    while link in children:  # follow the first child chain from the root
        link = children[link]
    return link


@lru_cache(maxsize=8)
def _load_urdf(path: str, with_meshes: bool = True):
    import yourdfpy

    return yourdfpy.URDF.load(path, build_scene_graph=with_meshes, load_meshes=with_meshes)


def _shipped_urdf_for(chain: Any) -> Path | None:
    """The shipped robot file whose links include the chain's base and end links, if any."""
    from .. import robots
    from ..kinematics import urdf_source

    links = {getattr(chain, "base_link", None), getattr(chain, "end_link", None)} - {None}
    if not links:
        return None
    for name in robots.available():
        try:
            path = robots.urdf_path(name)
            if links <= set(urdf_source.link_names(str(path))):
                return path
        except (OSError, ValueError):
            continue
    return None


def robot_model(robot: Any, urdf: str | Path | None = None, end_link: str | None = None) -> RobotModel:
    """Resolve ``robot`` (name, URDF path, ``CompiledChain`` or a task holding one) into a :class:`RobotModel`."""
    from .. import robots

    urdf_path = Path(urdf) if urdf is not None else None
    chain = None
    if isinstance(robot, (str, Path)):
        if isinstance(robot, str) and robot in robots.available():
            urdf_path = urdf_path or robots.urdf_path(robot)
            end_link = end_link or _DEFAULT_END_LINK.get(robot)
        else:
            urdf_path = urdf_path or Path(robot)
            end_link = end_link or _DEFAULT_END_LINK.get(urdf_path.stem)
        if not urdf_path.is_file():
            raise FileNotFoundError(f"no URDF file at {urdf_path}")
        from ..kinematics import CompiledChain

        chain = CompiledChain.from_urdf(str(urdf_path), end_link=end_link or _deepest_link(urdf_path))
    else:
        chain = _find_chain(robot)
        if chain is None:
            raise TypeError(
                f"cannot draw a {type(robot).__name__}: pass a robot name, a URDF path, a CompiledChain "
                "or a task map that holds one"
            )
        for holder in (robot, chain):
            p = getattr(holder, "urdf_path", None)
            if urdf_path is None and p is not None and Path(str(p)).is_file():
                urdf_path = Path(str(p))
    if urdf_path is None:
        urdf_path = _shipped_urdf_for(chain)
    names = list(getattr(chain, "variable_names", []))
    n = int(chain.n)
    return RobotModel(chain.joint_frames, names, urdf_path, n)


def joint_world_frames(model: RobotModel, q: Tensor) -> Tensor:
    """World transforms of base, joints and end link ``(B, L, 4, 4)`` for ``q: (B, n)``."""
    q = configurations(q)
    if q.shape[1] != model.n:
        raise ValueError(f"q must have {model.n} columns for this robot, got {tuple(q.shape)}")
    with torch.no_grad():
        return model.frames(q.to(torch.float64))


def link_positions(robot: Any, q: Any, urdf: str | Path | None = None) -> Tensor:
    """Positions ``(B, L, 3)`` of the base, every moving joint and the end link (the skeleton)."""
    model = robot if isinstance(robot, RobotModel) else robot_model(robot, urdf)
    return joint_world_frames(model, q)[..., :3, 3]


def _posed_meshes(model: RobotModel, q_row: np.ndarray, collision: bool = False):
    """``[(vertices (V, 3), faces (F, 3), rgba or None)]`` of the URDF geometry at one configuration."""
    if model.urdf_path is None:
        return []
    urdf = _load_urdf(str(model.urdf_path), True)
    cfg = {name: 0.0 for name in urdf.actuated_joint_names}
    for name, value in zip(model.variable_names, q_row):
        if name in cfg:
            cfg[name] = float(value)
    urdf.update_cfg(cfg)
    scene = urdf.collision_scene if collision and urdf.collision_scene is not None else urdf.scene
    out = []
    for node in scene.graph.nodes_geometry:
        T, geom_name = scene.graph[node]
        mesh = scene.geometry[geom_name]
        V = np.asarray(mesh.vertices) @ T[:3, :3].T + T[:3, 3]
        rgba = None
        vis = getattr(mesh, "visual", None)
        if vis is not None and getattr(vis, "kind", None) == "face":
            rgba = np.asarray(vis.face_colors[0], dtype=float) / 255.0
        out.append((V, np.asarray(mesh.faces), rgba))
    return out


def _shade(normals: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    light = np.array([0.4, -0.5, 0.75])
    light = light / np.linalg.norm(light)
    lam = 0.45 + 0.55 * np.abs(normals @ light)
    return np.clip(rgb[None, :3] * lam[:, None], 0.0, 1.0)


# ---------------------------------------------------------------------------------------- collision geometry
def _world_meshes(obstacles: Any, collision: Any) -> list:
    """Trimesh meshes of the obstacles (``obstacles``, else the collision model's)."""
    from ..collision.meshes import obstacle_meshes

    return obstacle_meshes(obstacles if obstacles is not None or collision is None else collision.obstacles)


def _sphere_meshes(collision: Any, q: Tensor) -> list:
    """One trimesh per configuration: the collision model's spheres at ``q: (B, n)``."""
    from ..collision.meshes import sphere_meshes

    return [] if collision is None else sphere_meshes(collision, q)


def _add_meshes(ax: Any, meshes: list, rgb: np.ndarray, alpha: float, all_pts: list) -> None:
    """Shaded, translucent meshes in a 3-D axes (one collection)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    if not meshes:
        return
    tri = np.concatenate([np.asarray(m.vertices)[np.asarray(m.faces)] for m in meshes])
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True) + 1e-12
    fc = _shade(nrm, np.asarray(rgb, dtype=float))
    ax.add_collection3d(Poly3DCollection(tri, facecolors=np.c_[fc, np.full(len(fc), alpha)], edgecolors="none"))
    all_pts.append(tri.reshape(-1, 3))


def plot_robot(
    robot: Any,
    q: Any,
    target: Any = None,
    ax: Any = None,
    geometry: bool = True,
    skeleton: bool = True,
    frames: bool = True,
    urdf: str | Path | None = None,
    cmap: str = "viridis",
    alpha: float | None = None,
    view: tuple[float, float] = (15.0, -100.0),
    title: str | None = None,
    save: str | Path | None = None,
    obstacles: Any = None,
    collision: Any = None,
    sphere_alpha: float = 0.2,
):
    """Draw a URDF robot at configurations ``q: (B, n)`` in one 3-D matplotlib axes.

    Args:
        robot: robot name (``"panda"``), URDF path, ``CompiledChain`` or a task holding one.
        q: ``(B, n)`` configurations (e.g. a few samples of one self-motion manifold).
        target: optional ``(3,)`` position (or a 7-value pose, its first 3 used) drawn as a red dot.
        geometry: draw the URDF visual geometry (needs the URDF file; skipped when unknown).
        skeleton: draw the polyline through the joint origins and the joint dots.
        frames: draw the end-link frame axes (x red, y green, z blue).
        urdf: URDF file for the geometry when ``robot`` is a chain or task that does not know it.
        alpha: opacity of the geometry (default shrinks with ``B`` so overlapping poses stay readable).
        view: ``(elevation, azimuth)`` of the camera in degrees.
        obstacles: world objects (:mod:`torch_manifold.collision` shapes) drawn in grey.
        collision: a ``CollisionModel`` whose spheres are drawn per pose (opacity ``sphere_alpha``);
            its obstacles are drawn when ``obstacles`` is not given.
    """
    from matplotlib import colormaps
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    model = robot if isinstance(robot, RobotModel) else robot_model(robot, urdf)
    q = configurations(q)
    T = to_numpy(joint_world_frames(model, q))  # (B, L, 4, 4)
    B = T.shape[0]
    colors = colormaps[cmap](np.linspace(0.05, 0.95, B)) if B > 1 else colormaps[cmap]([0.5])
    alpha = alpha if alpha is not None else max(0.12, min(0.9, 1.6 / B))
    fig, ax = figure_and_axes(ax, three_d=True, size=5.4)
    q_np = to_numpy(q)
    all_pts = [T[..., :3, 3].reshape(-1, 3)]
    if geometry:
        for b in range(B):
            polys, facecolors = [], []
            for V, F, rgba in _posed_meshes(model, q_np[b]):
                tri = V[F]  # (F, 3, 3)
                nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
                nrm /= np.linalg.norm(nrm, axis=1, keepdims=True) + 1e-12
                base = 0.85 * colors[b][:3] + 0.15 * (rgba[:3] if rgba is not None else np.ones(3) * 0.8)
                polys.append(tri)
                facecolors.append(_shade(nrm, base))
                all_pts.append(V)
            if polys:
                fc = np.concatenate(facecolors)
                coll = Poly3DCollection(np.concatenate(polys), facecolors=np.c_[fc, np.full(len(fc), alpha)],
                                        edgecolors="none")
                ax.add_collection3d(coll)
    for b in range(B):
        p = T[b, :, :3, 3]
        if skeleton:
            ax.plot(*p.T, "-", color=colors[b][:3] * 0.6, linewidth=1.8)
            ax.scatter(*p[1:-1].T, s=8, color=colors[b], depthshade=False)
        if frames:
            E = T[b, -1]
            for axis, c in zip(range(3), ("red", "green", "blue")):
                tip = E[:3, 3] + 0.08 * E[:3, axis]
                ax.plot(*np.stack([E[:3, 3], tip]).T, color=c, linewidth=1.4)
    _add_meshes(ax, _world_meshes(obstacles, collision), np.array([0.55, 0.55, 0.6]), 0.35, all_pts)
    for b, mesh in enumerate(_sphere_meshes(collision, q)):
        _add_meshes(ax, [mesh], colors[b][:3], sphere_alpha, all_pts)
    if target is not None:
        t = to_numpy(torch.as_tensor(target)).reshape(-1)[:3]
        ax.scatter(*t[:, None], s=60, color="red", depthshade=False, label="target", zorder=10)
        all_pts.append(t[None])
    pts = np.concatenate(all_pts)
    lo, hi = pts.min(0), pts.max(0)
    centre, half = (lo + hi) / 2, float((hi - lo).max()) / 2 * 1.05
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(max(0.0, centre[2] - half) if lo[2] >= -1e-6 else centre[2] - half,
                max(0.0, centre[2] - half) + 2 * half if lo[2] >= -1e-6 else centre[2] + half)
    ax.set_box_aspect((1, 1, 1), zoom=0.9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.view_init(*view)
    if title:
        ax.set_title(title)
    return finish(fig, save)


def robot_scene(
    robot: Any,
    q: Any,
    target: Any = None,
    urdf: str | Path | None = None,
    cmap: str = "viridis",
    save: str | Path | None = None,
    obstacles: Any = None,
    collision: Any = None,
):
    """The robot's URDF geometry at configurations ``q: (B, n)`` as one :class:`trimesh.Scene`.

    Each pose is tinted by its index; ``target`` adds a small red sphere. ``save`` exports the
    scene (``.glb`` for a web viewer, or any format trimesh supports). Raises ``ValueError``
    when the URDF file is unknown (pass ``urdf=``). ``obstacles`` adds grey meshes
    ``obstacle{i}``; ``collision`` (a ``CollisionModel``) adds each pose's spheres as
    ``pose{b}_spheres`` (translucent) and its obstacles when ``obstacles`` is not given.
    """
    import trimesh
    from matplotlib import colormaps

    model = robot if isinstance(robot, RobotModel) else robot_model(robot, urdf)
    if model.urdf_path is None:
        raise ValueError("robot_scene needs the URDF file for the geometry: pass urdf=")
    q = configurations(q)
    if q.shape[1] != model.n:
        raise ValueError(f"q must have {model.n} columns for this robot, got {tuple(q.shape)}")
    B = q.shape[0]
    colors = colormaps[cmap](np.linspace(0.05, 0.95, B)) if B > 1 else colormaps[cmap]([0.5])
    scene = trimesh.Scene()
    for b, row in enumerate(to_numpy(q)):
        for i, (V, F, _) in enumerate(_posed_meshes(model, row)):
            mesh = trimesh.Trimesh(vertices=V, faces=F, process=False)
            mesh.visual.face_colors = (np.asarray(colors[b]) * 255).astype(np.uint8)  # type: ignore[union-attr]
            scene.add_geometry(mesh, geom_name=f"pose{b}_part{i}")
    for i, mesh in enumerate(_world_meshes(obstacles, collision)):
        mesh.visual.face_colors = [140, 140, 150, 160]
        scene.add_geometry(mesh, geom_name=f"obstacle{i}")
    for b, mesh in enumerate(_sphere_meshes(collision, q)):
        rgba = (np.asarray(colors[b]) * 255).astype(np.uint8)
        rgba[3] = 70
        mesh.visual.face_colors = rgba
        scene.add_geometry(mesh, geom_name=f"pose{b}_spheres")
    if target is not None:
        t = to_numpy(torch.as_tensor(target)).reshape(-1)[:3]
        ball = trimesh.creation.icosphere(radius=0.02)
        ball.apply_translation(t)
        ball.visual.face_colors = [255, 0, 0, 255]
        scene.add_geometry(ball, geom_name="target")
    if save is not None:
        path = Path(save)
        path.parent.mkdir(parents=True, exist_ok=True)
        scene.export(str(path))
    return scene
