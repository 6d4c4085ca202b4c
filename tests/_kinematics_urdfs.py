"""URDF strings, third-party URDF paths and independent SO(3) references for the kinematics tests
(not a test module). The SO(3) references come from scipy, not from the library."""
import numpy as np
import torch

from _example_robot_data import MISSING, ROOT, SKIPPED

# A branched robot with what real files contain: package:// meshes (never loaded), a fixed world
# joint, non-z and unnormalised axes, a prismatic joint, a continuous joint, two fingers (the
# second mimics the first with multiplier and offset) and a second end effector (a camera).
BRANCHED = """<?xml version="1.0"?>
<robot name="branched">
  <link name="world"/>
  <link name="base">
    <visual><geometry><mesh filename="package://fake_description/meshes/base.dae"/></geometry></visual>
    <collision><geometry>
      <mesh filename="package://fake_description/meshes/base.stl" scale="0.001 0.001 0.001"/>
    </geometry></collision>
  </link>
  <link name="l1"/>
  <link name="l2"><visual><geometry><mesh filename="package://fake_description/meshes/l2.obj"/></geometry></visual></link>
  <link name="l3"/>
  <link name="l4"/>
  <link name="palm"/>
  <link name="finger_a"/>
  <link name="finger_b"/>
  <link name="tool"/>
  <link name="camera"/>
  <joint name="world_joint" type="fixed">
    <parent link="world"/><child link="base"/><origin xyz="0.1 -0.2 0.05" rpy="0 0 0.3"/>
  </joint>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/><origin xyz="0 0 0.2" rpy="0.1 -0.2 0.3"/>
    <axis xyz="0 0 1"/><limit lower="-2.0" upper="2.0" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/><origin xyz="0.05 0.1 0.3" rpy="1.5707963267948966 0 0.2"/>
    <axis xyz="0 2 0"/><limit lower="-7" upper="7" effort="1" velocity="1"/>
  </joint>
  <joint name="j3" type="prismatic">
    <parent link="l2"/><child link="l3"/><origin xyz="0.2 0 0" rpy="0 0.4 0"/>
    <axis xyz="1 0 0"/><limit lower="-0.1" upper="0.3" effort="1" velocity="1"/>
  </joint>
  <joint name="j4" type="continuous">
    <parent link="l3"/><child link="l4"/><origin xyz="0 0.1 0.15" rpy="-0.3 0.2 0.1"/>
    <axis xyz="0.6 0 0.8"/>
  </joint>
  <joint name="palm_joint" type="fixed">
    <parent link="l4"/><child link="palm"/><origin xyz="0 0 0.1" rpy="0 0 -0.7853981633974483"/>
  </joint>
  <joint name="finger_a_joint" type="prismatic">
    <parent link="palm"/><child link="finger_a"/><origin xyz="0 0 0.05"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="1" velocity="1"/>
  </joint>
  <joint name="finger_b_joint" type="prismatic">
    <parent link="palm"/><child link="finger_b"/><origin xyz="0 0 0.05"/>
    <axis xyz="0 -1 0"/><limit lower="0" upper="0.04" effort="1" velocity="1"/>
    <mimic joint="finger_a_joint" multiplier="1.5" offset="0.01"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="palm"/><child link="tool"/><origin xyz="0.01 0.02 0.12" rpy="0.5 0 0"/>
  </joint>
  <joint name="camera_joint" type="fixed">
    <parent link="l1"/><child link="camera"/><origin xyz="0 0.05 0.1" rpy="0 1.0 0"/>
  </joint>
</robot>
"""

NO_MOVING_JOINT = """<robot name="r"><link name="a"/><link name="b"/>
<joint name="f" type="fixed"><parent link="a"/><child link="b"/></joint></robot>"""

UNKNOWN_LINK = """<robot name="r"><link name="a"/>
<joint name="j" type="revolute"><parent link="a"/><child link="ghost"/></joint></robot>"""

NOT_A_ROBOT = """<model name="r"><link name="a"/></model>"""

TRUNCATED = """<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="revolute">"""

FLOATING = """<robot name="r"><link name="a"/><link name="b"/>
<joint name="j" type="floating"><parent link="a"/><child link="b"/></joint></robot>"""

# A prismatic joint without <limit>, one with a <limit> but no range, and a continuous joint: the
# joints whose seeds need defaults. urdfdom (pinocchio) refuses this file; yourdfpy reads it.
UNLIMITED = """<robot name="r"><link name="a"/><link name="b"/><link name="c"/><link name="d"/>
<joint name="slide" type="prismatic"><parent link="a"/><child link="b"/><axis xyz="1 0 0"/></joint>
<joint name="lift" type="prismatic"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/>
  <limit effort="1" velocity="1"/></joint>
<joint name="turn" type="continuous"><parent link="c"/><child link="d"/><origin xyz="0 0.2 0"/>
  <axis xyz="0 0 1"/></joint>
</robot>"""

INVERTED = """<robot name="r"><link name="a"/><link name="b"/><link name="c"/>
<joint name="ok" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
  <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
<joint name="elbow" type="{type}"><parent link="b"/><child link="c"/><origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>
  <limit lower="{lower}" upper="{upper}" effort="1" velocity="1"/></joint>
</robot>"""

# one tip (the flange), reached through a fixed joint; a second root-side leaf without moving joints
ONE_TIP = """<robot name="r">
<link name="base"/><link name="l1"/><link name="l2"/><link name="flange"/><link name="mount"/>
<joint name="m" type="fixed"><parent link="base"/><child link="mount"/></joint>
<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
  <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
  <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
<joint name="f" type="fixed"><parent link="l2"/><child link="flange"/><origin xyz="0 0 0.2"/></joint>
</robot>"""

THIRD_PARTY = {  # name -> (URDF path in example-robot-data's robots folder, base link, end link)
    "erd_panda": ("panda_description/urdf/panda.urdf", "panda_link0", "panda_link8"),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "base_link", "tool0"),
    "kinova": ("kinova_description/robots/kinova.urdf", "j2s6s200_link_base", "j2s6s200_end_effector"),
}


def chain_cases(extra=None):
    """``{name: (source, end, base)}``: the Panda (flange, hand TCP, a mimic finger), the branched URDF (prismatic
    and mimic joints; from its base and from an inner link), the one-tip URDF and the third-party URDFs present,
    plus ``extra``."""
    from torch_manifold import robots

    panda = robots.urdf_path("panda")
    cases = {"panda": (panda, "panda_link8", None), "panda_tcp": (panda, "panda_hand_tcp", None),
             "panda_rightfinger_mimic": (panda, "panda_rightfinger", None),
             "branched_prismatic_mimic": (BRANCHED, "finger_b", None), "branched_from_l3": (BRANCHED, "finger_b", "l3"),
             "one_tip": (ONE_TIP, "flange", None), **(extra or {})}
    for name in ("erd_panda", "ur5", "kinova"):
        if third_party(name) is not None:
            path, base, end = third_party(name)
            cases[name] = (path, end, base)
    return cases


def random_configurations(chain, B, seed):
    """``(B, n)`` uniform inside the chain's limits clipped to [-pi, pi] (numpy)."""
    import math

    lo = chain.lower.clamp(min=-math.pi).numpy()
    hi = chain.upper.clamp(max=math.pi).numpy()
    return lo + (hi - lo) * np.random.default_rng(seed).random((B, chain.n))


def third_party(name):
    """``(path, base, end)`` of a third-party URDF (paths in ``THIRD_PARTY`` are relative to example-robot-data's
    robots folder). A missing example-robot-data is an error (see ``_example_robot_data``); with
    ``TM_SKIP_ERD=1`` the case is left out (None)."""
    if ROOT is None:
        if SKIPPED:
            return None
        raise RuntimeError(MISSING)
    rel, base, end = THIRD_PARTY[name]
    return ROOT / rel, base, end


def rotation_matrix(rotvec):
    """Rotation matrices ``(..., 3, 3)`` of rotation vectors ``(..., 3)`` (scipy)."""
    from scipy.spatial.transform import Rotation

    w = np.asarray(torch.as_tensor(rotvec, dtype=torch.float64))
    R = Rotation.from_rotvec(w.reshape(-1, 3)).as_matrix()
    return torch.from_numpy(R.reshape(*w.shape[:-1], 3, 3))


def rotation_vector(R):
    """Rotation vectors ``(..., 3)`` of rotation matrices ``(..., 3, 3)`` (scipy)."""
    from scipy.spatial.transform import Rotation

    M = np.asarray(torch.as_tensor(R, dtype=torch.float64))
    return torch.from_numpy(Rotation.from_matrix(M.reshape(-1, 3, 3)).as_rotvec().reshape(*M.shape[:-2], 3))


def quaternion_wxyz(R):
    """Unit quaternions ``(..., 4)`` ``(w, x, y, z)`` with ``w >= 0`` of rotation matrices (scipy)."""
    from scipy.spatial.transform import Rotation

    M = np.asarray(torch.as_tensor(R, dtype=torch.float64))
    xyzw = Rotation.from_matrix(M.reshape(-1, 3, 3)).as_quat()
    wxyz = np.concatenate((xyzw[:, 3:], xyzw[:, :3]), -1)
    wxyz = np.where(wxyz[:, :1] < 0, -wxyz, wxyz)
    return torch.from_numpy(wxyz.reshape(*M.shape[:-2], 4))


def left_jacobian_inverse(w):
    """Inverse left Jacobian of SO(3) ``(..., 3, 3)`` at rotation vectors ``w (..., 3)``, by its textbook
    closed form ``I - W/2 + (1/t^2 - (1 + cos t) / (2 t sin t)) W^2`` with ``(1 + cos t) / sin t`` written
    ``sin t / (1 - cos t)`` (no cancellation near pi; meant for t >= 1e-3)."""
    w = torch.as_tensor(w, dtype=torch.float64)
    t = w.norm(dim=-1, keepdim=True).unsqueeze(-1)
    x, y, z = w.unbind(-1)
    o = torch.zeros_like(x)
    W = torch.stack((torch.stack((o, -z, y), -1), torch.stack((z, o, -x), -1), torch.stack((-y, x, o), -1)), -2)
    coef = 1 / t**2 - torch.sin(t) / (2 * t * (1 - torch.cos(t)))
    return torch.eye(3, dtype=torch.float64) - 0.5 * W + coef * (W @ W)
