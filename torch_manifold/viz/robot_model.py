"""What drawing a robot needs from it (:class:`RobotModel`): its joint frames, variable names and URDF file, resolved
from a shipped robot name, a URDF path, a ``CompiledChain`` or a task map holding one (:func:`robot_model`), and its
URDF geometry posed at a configuration (:func:`posed_meshes`, through yourdfpy/trimesh). Drawn by
:mod:`torch_manifold.viz.robot`."""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from .joint_space import configurations

Tensor = torch.Tensor

DEFAULT_END_LINK = {"panda": "panda_link8"}


@dataclass
class RobotModel:
    """What drawing needs from a robot: joint frames ``(B, L, 4, 4)``, variable names, the URDF file."""

    frames: Callable[[Tensor], Tensor]
    variable_names: list[str]
    urdf_path: Path | None
    n: int


def find_chain(obj: Any) -> Any:
    if hasattr(obj, "joint_frames"):
        return obj
    for name in ("chain", "compiled", "kinematics", "_chain", "_compiled"):
        inner = getattr(obj, name, None)
        if inner is not None and hasattr(inner, "joint_frames"):
            return inner
    return None


def deepest_link(path: Path) -> str:
    urdf = load_urdf(str(path), False)
    children: dict[str, str] = {}
    for j in urdf.robot.joints:
        children.setdefault(j.parent, j.child)
    child_links = {j.child for j in urdf.robot.joints}
    link = next(l.name for l in urdf.robot.links if l.name not in child_links)
    while link in children:  # follow the first child chain from the root
        link = children[link]
    return link


@lru_cache(maxsize=8)
def load_urdf(path: str, with_meshes: bool = True):
    import yourdfpy

    return yourdfpy.URDF.load(path, build_scene_graph=with_meshes, load_meshes=with_meshes)


def shipped_urdf_for(chain: Any) -> Path | None:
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
            end_link = end_link or DEFAULT_END_LINK.get(robot)
        else:
            urdf_path = urdf_path or Path(robot)
            end_link = end_link or DEFAULT_END_LINK.get(urdf_path.stem)
        if not urdf_path.is_file():
            raise FileNotFoundError(f"no URDF file at {urdf_path}")
        from ..kinematics import CompiledChain

        chain = CompiledChain.from_urdf(str(urdf_path), end_link=end_link or deepest_link(urdf_path))
    else:
        chain = find_chain(robot)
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
        urdf_path = shipped_urdf_for(chain)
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


def posed_meshes(model: RobotModel, q_row: np.ndarray, collision: bool = False):
    """``[(vertices (V, 3), faces (F, 3), rgba or None)]`` of the URDF geometry at one configuration."""
    if model.urdf_path is None:
        return []
    urdf = load_urdf(str(model.urdf_path), True)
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
