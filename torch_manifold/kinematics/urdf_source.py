"""Read a serial chain out of a URDF (path or XML string) with yourdfpy, in exact float64.

Meshes are never loaded, so ``package://`` URIs and missing mesh files do not matter for
kinematics. Any tree-shaped URDF works: fixed joints are folded into the neighbouring moving
joints, mimic joints follow their master, and the chain is chosen by ``base_link``/``end_link``.
"""
from __future__ import annotations

import io
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import ManifoldError, ManifoldTypeError
from .spec import ChainSpec, joint_limits

_MOVING = ("revolute", "continuous", "prismatic")


class URDFNotFoundError(ManifoldError, FileNotFoundError):
    """A URDF path that names no file (the library's own error, and a ``FileNotFoundError`` too)."""

_SUPPORTED = _MOVING + ("fixed",)


def read_urdf_text(path_or_string: str | os.PathLike) -> str:
    """Return URDF XML text from a file path or an XML string.

    A ``str`` whose first non-blank character is ``<`` is taken as XML, anything else as a path.
    Raises :class:`URDFNotFoundError` (a ``ManifoldError`` and a ``FileNotFoundError``) for a missing file
    and ``ManifoldTypeError`` for other argument types.
    """
    if isinstance(path_or_string, bytes):
        return path_or_string.decode()
    if not isinstance(path_or_string, (str, os.PathLike)):
        raise ManifoldTypeError(f"expected a URDF path or XML string, got {type(path_or_string).__name__}")
    if isinstance(path_or_string, str) and path_or_string.lstrip().startswith("<"):
        return path_or_string
    path = Path(path_or_string)
    if not path.is_file():
        raise URDFNotFoundError(f"URDF file not found: {str(path)!r}")
    return path.read_text()


def _check_xml(text: str) -> None:
    """Reject text that is not well-formed XML with a ``<robot>`` root and named links/joints."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise ManifoldError(f"malformed URDF: not well-formed XML ({err})") from None
    if root.tag != "robot":
        raise ManifoldError(f"malformed URDF: root element must be <robot>, got <{root.tag}>")
    links = {el.get("name") for el in root.findall("link")}
    if not links or None in links:
        raise ManifoldError("malformed URDF: it needs at least one <link name=...>, and every link needs a name")
    for el in root.findall("joint"):
        name, jtype = el.get("name"), el.get("type")
        parent, child = el.find("parent"), el.find("child")
        if name is None or jtype is None or parent is None or child is None:
            raise ManifoldError(f"malformed URDF: joint {name!r} needs name, type, <parent> and <child>")
        for end in (parent.get("link"), child.get("link")):
            if end not in links:
                raise ManifoldError(f"malformed URDF: joint {name!r} refers to unknown link {end!r}")


def load_urdf(path_or_string: str | os.PathLike):
    """Parse a URDF into a ``yourdfpy.URDF`` (no meshes, no scene graph) after checking its XML."""
    import yourdfpy

    text = read_urdf_text(path_or_string)
    _check_xml(text)
    return yourdfpy.URDF.load(io.BytesIO(text.encode()), build_scene_graph=False, load_meshes=False,
                              load_collision_meshes=False)


def _root_links(robot) -> list[str]:
    children = {j.child for j in robot.joints}
    return [link.name for link in robot.links if link.name not in children]


def _resolve_base(robot, base_link: str | None) -> str:
    if base_link is not None:
        return base_link
    roots = _root_links(robot)
    if len(roots) != 1:
        raise ManifoldError(f"URDF must have exactly one root link, found {roots}; pass base_link=")
    return roots[0]


def _joint_path(robot, base_link: str, end_link: str) -> list:
    """Joints from ``base_link`` down to ``end_link`` (raises naming the links when there is no such path)."""
    names = [link.name for link in robot.links]
    for role, link in (("end_link", end_link), ("base_link", base_link)):
        if link not in names:
            raise ManifoldError(f"unknown {role} {link!r}; available links: {names}")
    joint_of_child = {j.child: j for j in robot.joints}
    path: list = []
    link = end_link
    while link != base_link:
        joint = joint_of_child.get(link)
        if joint is None:
            raise ManifoldError(f"end_link {end_link!r} is not below base_link {base_link!r}; available links: {names}")
        path.append(joint)
        link = joint.parent
        if len(path) > len(robot.joints):
            raise ManifoldError("malformed URDF: the joints form a cycle")
    path.reverse()
    return path


def tip_links(path_or_string, base_link: str | None = None) -> list[str]:
    """Leaf links below ``base_link`` (default: the root) with at least one moving joint above them.

    These are the candidate end links of a chain; a URDF of one arm with one flange has exactly one.
    """
    robot = load_urdf(path_or_string).robot
    base_link = _resolve_base(robot, base_link)
    parents = {j.parent for j in robot.joints}
    tips = []
    for link in robot.links:
        if link.name in parents or link.name == base_link:
            continue
        try:
            path = _joint_path(robot, base_link, link.name)
        except ManifoldError:  # not below base_link
            continue
        if any(j.type in _MOVING for j in path):
            tips.append(link.name)
    return tips


def _mimic_master(joint, joints: dict) -> tuple:
    """The commanded joint a (possibly mimic) joint follows and ``(multiplier, offset)`` of the follow."""
    mult, off, master, seen = 1.0, 0.0, joint, set()
    while master.mimic is not None:
        if master.name in seen or master.mimic.joint not in joints:
            raise ManifoldError(
                f"joint {joint.name!r}: mimic refers to a missing or cyclic joint {master.mimic.joint!r}")
        seen.add(master.name)
        m = master.mimic
        m_mult = float(m.multiplier if m.multiplier is not None else 1.0)
        m_off = float(m.offset if m.offset is not None else 0.0)
        mult, off = mult * m_mult, mult * m_off + off
        master = joints[m.joint]
    return master, mult, off


class _Variables:
    """The independent variables met along a path, with their limits."""

    def __init__(self) -> None:
        self.index: dict[str, int] = {}
        self.names: list[str] = []
        self.lower: list[float] = []
        self.upper: list[float] = []
        self.periodic: list[bool] = []

    def of(self, joint) -> int:
        if joint.name not in self.index:
            lim = joint.limit
            lo, hi, per = joint_limits(joint.type, getattr(lim, "lower", None), getattr(lim, "upper", None), joint.name)
            self.index[joint.name] = len(self.names)
            self.names.append(joint.name)
            self.lower.append(lo)
            self.upper.append(hi)
            self.periodic.append(per)
        return self.index[joint.name]


def spec_from_urdf(path_or_string, end_link: str, base_link: str | None = None) -> ChainSpec:
    """Chain ``base_link -> end_link`` of a URDF as a :class:`ChainSpec` (float64 origins).

    ``base_link`` defaults to the URDF's root link. Raises ``ValueError`` naming the available
    links when either link is unknown or ``end_link`` does not hang below ``base_link``, and
    naming the joint when a joint's limits are inverted.
    """
    robot = load_urdf(path_or_string).robot
    base_link = _resolve_base(robot, base_link)
    path = _joint_path(robot, base_link, end_link)
    joints = {j.name: j for j in robot.joints}
    origins, axes, types, jnames = [], [], [], []
    variable, multiplier, offset = [], [], []
    variables = _Variables()
    acc = np.eye(4)
    for joint in path:
        if joint.type not in _SUPPORTED:
            raise ManifoldError(f"joint {joint.name!r} has unsupported type {joint.type!r}; supported: {_SUPPORTED}")
        acc = acc @ (np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=np.float64))
        if joint.type == "fixed":
            continue
        master, mult, off = _mimic_master(joint, joints)  # mimic joints follow the commanded joint
        variable.append(variables.of(master))
        multiplier.append(mult)
        offset.append(off)
        origins.append(acc)
        acc = np.eye(4)
        axes.append(np.asarray(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0), dtype=np.float64))
        types.append("prismatic" if joint.type == "prismatic" else "revolute")
        jnames.append(joint.name)
    return ChainSpec(
        base_link=base_link, end_link=end_link, joint_names=jnames, joint_types=types,
        origins=np.array(origins).reshape(-1, 4, 4), axes=np.array(axes).reshape(-1, 3), tail=acc,
        variable=np.array(variable, dtype=np.int64), multiplier=np.array(multiplier), offset=np.array(offset),
        variable_names=variables.names, lower=np.array(variables.lower), upper=np.array(variables.upper),
        periodic=np.array(variables.periodic),
    )


def link_names(path_or_string) -> list[str]:
    """All link names of a URDF (for error messages and end-link choices)."""
    return [link.name for link in load_urdf(path_or_string).robot.links]
