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
gripper) are drawn at ``0``. Resolving the robot and posing its geometry is :mod:`.robot_model`'s job.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from ._figure import figure_and_axes, finish, to_numpy
from .joint_space import configurations
from .robot_model import RobotModel, joint_world_frames, link_positions, posed_meshes, robot_model

Tensor = torch.Tensor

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
            for V, F, rgba in posed_meshes(model, q_np[b]):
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
        for i, (V, F, _) in enumerate(posed_meshes(model, row)):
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


__all__ = ["RobotModel", "link_positions", "plot_planar_arm", "plot_robot", "robot_model", "robot_scene"]
