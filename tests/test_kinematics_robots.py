"""Shipped robots: files found through the installed package, loaders, and the URDFs' content."""
import importlib.resources
import math

import pytest
import torch
import yourdfpy

from torch_manifold import ChainTask, PlanarArm, robots


def test_urdf_files_are_package_data():
    files = {p.name for p in importlib.resources.files("torch_manifold.robot_files").iterdir()}
    assert {"panda.urdf", "planar3.urdf"} <= files
    for name in robots.available():
        assert robots.urdf_path(name).is_file()


def test_setup_lists_robot_files_package():
    # torch_manifold.robot_files lives in robots/ and must be listed explicitly for non-editable installs
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1]
    assert '"torch_manifold.robot_files"' in (root / "setup.py").read_text()
    pyproject = (root / "pyproject.toml").read_text()
    assert '"torch_manifold.robot_files" = "robots"' in pyproject
    assert '"torch_manifold.robot_files" = ["*.urdf"' in pyproject


def test_load_panda_defaults_and_options():
    task = robots.load("panda")
    assert isinstance(task, ChainTask) and task.kind == "pose" and task.end_link == "panda_link8"
    assert task.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    tcp = robots.load("panda", kind="position", end_link="panda_hand_tcp")
    assert tcp.m == 3 and tcp.end_link == "panda_hand_tcp"
    zero = torch.zeros(7, dtype=torch.float64)
    torch.testing.assert_close(tcp(zero), torch.tensor([0.088, 0.0, 0.926 - 0.1034], dtype=torch.float64),
                               atol=1e-15, rtol=0)
    chain = robots.compiled_chain("panda")
    assert chain.n == 7 and chain.end_link == "panda_link8"


def test_load_planar3():
    arm = robots.load("planar3", components=("x",))
    assert isinstance(arm, PlanarArm) and arm.m == 1
    torch.testing.assert_close(arm(torch.zeros(3, dtype=torch.float64)), torch.tensor([0.75], dtype=torch.float64))
    chain = robots.compiled_chain("planar3")
    assert chain.end_link == "tip" and bool(chain.periodic.all())


def test_panda_urdf_structure():
    urdf = yourdfpy.URDF.load(str(robots.urdf_path("panda")), load_meshes=False)
    links = set(urdf.link_map)
    assert {f"panda_link{i}" for i in range(9)} | {"panda_hand", "panda_hand_tcp", "panda_leftfinger",
                                                     "panda_rightfinger"} <= links
    assert urdf.actuated_joint_names == [f"panda_joint{i}" for i in range(1, 8)] + ["panda_finger_joint1"]
    assert urdf.joint_map["panda_finger_joint2"].mimic.joint == "panda_finger_joint1"
    hand = urdf.joint_map["panda_hand_joint"]
    assert hand.type == "fixed"
    torch.testing.assert_close(torch.tensor(hand.origin[:2, :2]),
                               torch.tensor([[1.0, 1.0], [-1.0, 1.0]], dtype=torch.float64) * math.cos(math.pi / 4))
    # every link has primitive geometry except the pure frames
    frames = {"panda_link8", "panda_hand_tcp"}
    for name in links - frames:
        assert urdf.link_map[name].visuals, name


@pytest.mark.parametrize("name", ["panda_link0", ""])
def test_unknown_robot_name(name):
    with pytest.raises(ValueError, match="unknown robot"):
        robots.urdf_path(name)


def test_urdf_path_is_remembered_for_files_only():
    task = robots.load("panda")
    assert task.urdf_path == robots.urdf_path("panda")
    text = robots.urdf_path("panda").read_text()
    assert ChainTask.from_urdf(text, "panda_link8").urdf_path is None
