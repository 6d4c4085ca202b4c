"""Robot pictures: skeleton positions against yourdfpy's FK, geometry, GLB export, errors."""
import numpy as np
import pytest
import torch
import trimesh
import yourdfpy
from _viz_ground_truth import TARGET, planar_manifold

from torch_manifold.viz import link_positions, plot_planar_arm, plot_robot, robot_scene

PANDA = __import__("pathlib").Path(__file__).resolve().parents[1] / "robots" / "panda.urdf"


def _poses(B=3):
    g = torch.Generator().manual_seed(1)
    return (torch.rand(B, 7, generator=g, dtype=torch.float64) - 0.5) * 2.0 + torch.tensor(
        [0, 0, 0, -1.8, 0, 1.8, 0], dtype=torch.float64)


def test_skeleton_matches_yourdfpy_forward_kinematics():
    q = _poses(3)
    pts = link_positions(str(PANDA), q)
    urdf = yourdfpy.URDF.load(str(PANDA))
    for b in range(3):
        cfg = {f"panda_joint{i + 1}": float(q[b, i]) for i in range(7)}
        urdf.update_cfg(cfg)
        for link, row in (("panda_link0", 0), ("panda_link8", -1)):
            assert np.allclose(pts[b, row].numpy(), urdf.get_transform(link)[:3, 3], atol=1e-9)


def test_plot_robot_draws_geometry_per_pose(tmp_path):
    q = _poses(2)
    fig = plot_robot(str(PANDA), q, target=[0.4, 0.0, 0.5], save=tmp_path / "panda.png")
    ax = fig.axes[0]
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    polys = [c for c in ax.collections if isinstance(c, Poly3DCollection)]
    assert len(polys) == 2
    assert (tmp_path / "panda.png").stat().st_size > 10_000
    bare = plot_robot(str(PANDA), q, geometry=False)
    assert not [c for c in bare.axes[0].collections if isinstance(c, Poly3DCollection)]


def test_robot_scene_exports_a_glb_with_every_pose(tmp_path):
    q = _poses(3)
    target = [0.3, 0.1, 0.4]
    scene = robot_scene(str(PANDA), q, target=target, save=tmp_path / "poses.glb")
    parts = len(yourdfpy.URDF.load(str(PANDA)).scene.graph.nodes_geometry)
    assert len(scene.geometry) == 3 * parts + 1
    back = trimesh.load(tmp_path / "poses.glb")
    lo, hi = back.bounds
    assert np.all(lo <= np.array(target)) and np.all(hi >= np.array(target))


def test_robot_errors_name_the_problem():
    with pytest.raises(ValueError, match="7 columns"):
        link_positions(str(PANDA), torch.zeros(2, 6, dtype=torch.float64))
    with pytest.raises(FileNotFoundError):
        plot_robot("no_such_robot.urdf", torch.zeros(1, 7))
    with pytest.raises(TypeError, match="cannot draw"):
        plot_robot(object(), torch.zeros(1, 7))


def test_planar_arm_tips_reach_the_target():
    task, q = planar_manifold(points=30)
    fig = plot_planar_arm(task, q[::4], target=TARGET)
    arm_lines = [l for l in fig.axes[0].lines if l.get_linestyle() == "-"]
    assert len(arm_lines) == q[::4].shape[0]
    tips = np.array([l.get_xydata()[-1] for l in arm_lines])
    assert np.allclose(tips, np.array(TARGET), atol=1e-9)
    with pytest.raises(TypeError, match="joint_positions"):
        plot_planar_arm(object(), q)


def test_robot_scene_needs_geometry_and_matching_columns():
    from torch_manifold.kinematics import CompiledChain

    # compiled from URDF text with renamed links: neither a file nor a shipped robot to draw from
    text = PANDA.read_text().replace("panda_", "other_")
    chain = CompiledChain.from_urdf(text, end_link="other_link8")
    with pytest.raises(ValueError, match="urdf="):
        robot_scene(chain, _poses(1))
    with pytest.raises(ValueError, match="7 columns"):
        robot_scene(str(PANDA), torch.zeros(1, 5, dtype=torch.float64))


def test_obstacles_and_collision_spheres_are_drawn(tmp_path):
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from torch_manifold.collision import Box, CollisionModel, Sphere

    q = _poses(2)
    world = [Sphere([0.5, 0.0, 0.4], 0.1), Box([0.0, 0.5, 0.3], [0.1, 0.05, 0.2])]
    model = CollisionModel.from_urdf(PANDA, end_link="panda_link8", obstacles=world)
    fig = plot_robot(str(PANDA), q, collision=model, save=tmp_path / "spheres.png")
    polys = [c for c in fig.axes[0].collections if isinstance(c, Poly3DCollection)]
    assert len(polys) == 2 + 1 + 2  # robot per pose, the obstacles, the spheres per pose
    only = plot_robot(str(PANDA), q, geometry=False, obstacles=world)
    assert len([c for c in only.axes[0].collections if isinstance(c, Poly3DCollection)]) == 1
    scene = robot_scene(str(PANDA), q, collision=model, save=tmp_path / "spheres.glb")
    names = set(scene.geometry)
    assert {"obstacle0", "obstacle1", "pose0_spheres", "pose1_spheres"} <= names
    X = model.sphere_centres(q)[1].numpy()
    spheres = scene.geometry["pose1_spheres"]
    r = model.radii.numpy()[:, None]
    assert np.allclose(spheres.bounds, [(X - r).min(0), (X + r).max(0)], atol=2e-2)
    assert np.allclose(scene.geometry["obstacle0"].centroid, [0.5, 0.0, 0.4], atol=1e-3)
    back = trimesh.load(tmp_path / "spheres.glb")
    assert len(back.geometry) == len(scene.geometry)
    with pytest.raises(ValueError, match=r"shape \(B, 4\)"):
        robot_scene(str(PANDA), q, collision=CollisionModel.from_urdf(PANDA, end_link="panda_link4"))
