"""Third-party robots of example-robot-data for the real-robot tests (not a test module).

Each entry is a redundant chain as a user would take it from the package: the URDF, the chain's base and end
links, and the SRDF the package ships (``None`` where it ships none). Paths are relative to example-robot-data's
robots folder (:func:`_example_robot_data.robots_dir`; a missing package fails the test, ``TM_SKIP_ERD=1`` skips).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from _example_robot_data import robots_dir


@dataclass(frozen=True)
class ThirdParty:
    """A chain of an example-robot-data URDF: ``urdf`` and ``srdf`` relative to the robots folder."""

    name: str
    urdf: str
    base: str
    end: str
    srdf: str | None

    @property
    def urdf_path(self) -> Path:
        return robots_dir() / self.urdf

    @property
    def srdf_path(self) -> Path | None:
        return None if self.srdf is None else robots_dir() / self.srdf


ROBOTS = {r.name: r for r in (
    ThirdParty("baxter", "baxter_description/urdf/baxter.urdf", "base", "left_gripper",
               "baxter_description/srdf/baxter_manipulation.srdf"),
    ThirdParty("tiago", "tiago_description/robots/tiago.urdf", "base_footprint", "arm_tool_link", None),
    ThirdParty("pr2", "pr2_description/urdf/pr2.urdf", "base_link", "r_gripper_tool_frame",
               "pr2_description/srdf/pr2.srdf"),
    ThirdParty("talos", "talos_data/robots/talos_reduced.urdf", "torso_2_link", "gripper_left_base_link",
               "talos_data/srdf/talos.srdf"),
    ThirdParty("xarm7", "xarm_description/urdf/xarm7.urdf", "link_base", "link_eef",
               "xarm_description/srdf/xarm7.srdf"),
    ThirdParty("ur5", "ur_description/urdf/ur5_robot.urdf", "base_link", "tool0", "ur_description/srdf/ur5.srdf"),
    ThirdParty("kinova", "kinova_description/robots/kinova.urdf", "j2s6s200_link_base", "j2s6s200_end_effector",
               "kinova_description/srdf/kinova.srdf"),
)}
"""The robots by name (Baxter's left arm from its pedestal, TIAGo's torso and arm, PR2's right arm with its torso,
Talos's left arm from its torso, xArm7, UR5, Kinova Jaco)."""


def robot(name: str) -> ThirdParty:
    """One entry of :data:`ROBOTS` (fails or skips the calling test when example-robot-data is missing)."""
    robots_dir()
    return ROBOTS[name]
