"""Mesh collision geometry: example-robot-data's UR5 (STL meshes behind package:// URIs) loads, and its spheres
contain every mesh vertex (meshes read by trimesh, posed by yourdfpy: neither through the model's code);
relative and package paths, capsules, missing meshes."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
import yourdfpy

from torch_manifold.collision import CollisionError, CollisionModel

from _example_robot_data import robots_dir


@pytest.fixture(scope="module")
def ur5():
    path = robots_dir() / "ur_description" / "urdf" / "ur5_robot.urdf"
    return path, CollisionModel.from_urdf(path, end_link="tool0")


def _mesh_vertices(urdf_path: Path, link) -> list[np.ndarray]:
    """Every collision mesh vertex of ``link`` in its link frame (trimesh, scale and origin applied)."""
    out = []
    for col in link.collisions:
        mesh = col.geometry.mesh
        if mesh is None:
            continue
        name = mesh.filename.replace("package://example-robot-data/robots/", "")
        V = np.asarray(trimesh.load(str(robots_dir() / name), force="mesh").vertices)
        V = V * (np.ones(3) if mesh.scale is None else np.asarray(mesh.scale))
        T = np.eye(4) if col.origin is None else col.origin
        out.append(V @ T[:3, :3].T + T[:3, 3])
    return out


def test_ur5_spheres_contain_every_mesh_vertex(ur5):
    path, model = ur5
    kinds = {s.kind for shapes in model.geometry.shapes.values() for s in shapes}
    assert kinds == {"mesh", "box"}  # ee_link carries a small box
    assert all(s.path.is_file() for shapes in model.geometry.shapes.values() for s in shapes if s.kind == "mesh")
    assert model.max_overshoot <= 0.03 and "world" in model.skipped_links
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=True)
    g = torch.Generator().manual_seed(0)
    q = (torch.rand(3, model.n, generator=g, dtype=torch.float64) * 2 - 1) * 3.0
    X = model.sphere_centres(q).numpy()
    radii = model.radii.numpy()
    link_of = model.sphere_link.numpy()
    checked = 0
    for b, row in enumerate(q.numpy()):
        urdf.update_cfg(dict(zip(model.chain.variable_names, row)))
        for i, name in enumerate(model.link_names):
            T = urdf.get_transform(name, urdf.base_link)
            mine = link_of == i
            for V in _mesh_vertices(path, urdf.link_map[name]):
                W = V @ T[:3, :3].T + T[:3, 3]
                gap = (np.linalg.norm(W[:, None] - X[b, mine][None], axis=-1) - radii[mine]).min(1)
                assert gap.max() <= 1e-9, name
                checked += len(W)
    assert checked > 1000


def _write(tmp_path: Path, geometry: str) -> Path:
    path = tmp_path / "robot" / "urdf" / "bot.urdf"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"""<robot name="bot">
  <link name="base"/>
  <link name="arm"><collision><origin xyz="0 0 0.2" rpy="0.3 0 0"/><geometry>{geometry}</geometry></collision></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>""")
    return path


def test_relative_and_package_mesh_paths(tmp_path):
    box = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    (tmp_path / "robot" / "meshes").mkdir(parents=True)
    box.export(tmp_path / "robot" / "meshes" / "box.stl")
    for name in ("../meshes/box.stl", "package://robot/meshes/box.stl", f"file://{tmp_path}/robot/meshes/box.stl"):
        path = _write(tmp_path, f'<mesh filename="{name}" scale="1 1 2"/>')
        model = CollisionModel.from_urdf(path, end_link="arm", max_overshoot=0.06)
        assert model.geometry.shapes["arm"][0].path.samefile(tmp_path / "robot" / "meshes" / "box.stl")
        T = model.link_poses(torch.zeros(1, 1, dtype=torch.float64))[0, 0].numpy()
        origin = yourdfpy.URDF.load(str(path), load_meshes=False).link_map["arm"].collisions[0].origin
        V = (box.vertices * [1, 1, 2]) @ origin[:3, :3].T + origin[:3, 3]
        V = V @ T[:3, :3].T + T[:3, 3]
        X = model.sphere_centres(torch.zeros(1, 1, dtype=torch.float64))[0].numpy()
        gap = (np.linalg.norm(V[:, None] - X[None], axis=-1) - model.radii.numpy()).min(1)
        assert gap.max() <= 1e-9


def test_capsule_geometry_and_missing_meshes(tmp_path):
    model = CollisionModel.from_urdf(_write(tmp_path, '<capsule radius="0.05" length="0.3"/>'), end_link="arm")
    assert model.geometry.shapes["arm"][0].kind == "capsule" and model.overshoot["arm"] <= 0.03
    with pytest.raises(CollisionError, match="not found"):
        CollisionModel.from_urdf(_write(tmp_path, '<mesh filename="package://nopkg/none.stl"/>'), end_link="arm")
    with pytest.raises(CollisionError, match="unsupported geometry"):
        CollisionModel.from_urdf(_write(tmp_path, '<cone radius="1"/>'), end_link="arm")
    with pytest.raises(CollisionError, match="radius"):
        CollisionModel.from_urdf(_write(tmp_path, '<cylinder radius="-1" length="1"/>'), end_link="arm")
