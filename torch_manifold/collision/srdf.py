"""Allowed-collision pairs from an SRDF (MoveIt's semantic robot description): reading, finding, writing.

Only ``<disable_collisions link1="a" link2="b" reason="..."/>`` is read: the pair ``{a, b}`` (either order) is
never checked for self-collision. ``srdf`` may be a file path or the XML text itself (a string starting with
``<``).

Discovery (:func:`find_srdf`) looks where description packages put their SRDFs: beside the URDF, in ``srdf/``
beside the URDF's folder (``pkg/urdf/x.urdf`` -> ``pkg/srdf/*.srdf``, also for ``robots/``), in ``config/``
there (MoveIt config packages) and in ``srdf/`` inside the URDF's folder. Every ``*.srdf`` found is a
candidate, whatever its name (``baxter.urdf`` ships ``baxter_manipulation.srdf``, ``talos_reduced.urdf``
``talos.srdf``, ``ur5_robot.urdf`` ``ur5.srdf`` beside ``ur5_gripper.srdf``). A candidate is usable when it
parses and disables at least one pair of the model's links; among the usable ones the first of, in order,
its ``<robot name>`` equal to the URDF's, the share of its ``disable_collisions`` links the URDF has, how
close its file name is to the URDF's (:func:`name_closeness`) and how many of the model's pairs it disables
wins. :class:`SrdfChoice` records the pick and why.
"""
from __future__ import annotations

import logging
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Collection, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

from .errors import CollisionError

logger = logging.getLogger(__name__)

REASONS = ("Adjacent", "Default", "Always", "Never", "User")
"""The ``reason`` values MoveIt's setup assistant writes (``User``: set by hand)."""


def srdf_text(srdf: str | os.PathLike) -> str:
    """XML text of an SRDF path or string."""
    if isinstance(srdf, str) and srdf.lstrip().startswith("<"):
        return srdf
    if not isinstance(srdf, (str, os.PathLike)):
        raise CollisionError(f"srdf must be a path or XML text, got {type(srdf).__name__}")
    path = Path(srdf)
    if not path.is_file():
        raise CollisionError(f"SRDF file not found: {str(path)!r}")
    return path.read_text()


def _root(srdf: str | os.PathLike) -> ET.Element:
    try:
        return ET.fromstring(srdf_text(srdf))
    except ET.ParseError as err:
        raise CollisionError(f"malformed SRDF: {err}") from None


def disabled_pairs(srdf: str | os.PathLike) -> list[tuple[str, str, str]]:
    """``[(link1, link2, reason), ...]`` of every ``<disable_collisions>`` element (a pair means both orders)."""
    out = []
    for el in _root(srdf).iter("disable_collisions"):
        a, b = el.get("link1"), el.get("link2")
        if not a or not b:
            raise CollisionError(f"SRDF <disable_collisions> needs link1 and link2, got {el.attrib}")
        out.append((a, b, el.get("reason", "")))
    return out


def pair_key(a: str, b: str) -> tuple[str, str]:
    """The pair ``{a, b}`` as a sorted tuple: the same key for either order."""
    return (a, b) if a <= b else (b, a)


def robot_name(xml: str | os.PathLike) -> str | None:
    """``<robot name=...>`` of a URDF or SRDF (path or text), or None when it has none."""
    return _root(xml).get("name")


def write_srdf(robot: str, pairs: Iterable[tuple[str, str, str]]) -> str:
    """SRDF text disabling ``pairs`` ``[(link1, link2, reason), ...]`` for robot ``robot`` (MoveIt reads it)."""
    lines = ['<?xml version="1.0" ?>', f"<robot name={quoteattr(robot)}>"]
    for a, b, reason in pairs:
        lines.append(f"  <disable_collisions link1={quoteattr(a)} link2={quoteattr(b)} reason={quoteattr(reason)}/>")
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------- discovery
def _tokens(stem: str) -> set[str]:
    return {t for t in re.split(r"[_\-.\s]+", stem.lower()) if t}


def name_closeness(urdf_stem: str, srdf_stem: str) -> tuple[int, int, int, int]:
    """How close an SRDF file name is to the URDF's (larger is closer), on ``_``/``-`` separated words:
    ``(same name, -words of the SRDF's name the URDF's lacks, shared words, -words of the URDF's name the SRDF's
    lacks)``. An SRDF word the URDF lacks names another variant (``ur5_gripper`` for ``ur5_robot``), so it
    counts first; ``ur5_robot`` -> ``ur5`` beats ``ur5_joint_limited_robot``."""
    u, s = _tokens(urdf_stem), _tokens(srdf_stem)
    return (int(urdf_stem.lower() == srdf_stem.lower()), -len(s - u), len(u & s), -len(u - s))


@dataclass
class SrdfCandidate:
    """One SRDF file considered by :func:`find_srdf`: its robot name, how many of the model's pairs it disables
    (``carried``), the share of its links the URDF has (``known``), and why it was passed over (``rejected``)."""

    path: Path
    robot: str | None = None
    carried: int = 0
    known: float = 0.0
    closeness: tuple[int, int, int, int] = (0, 0, 0, 0)
    name_match: bool = False
    rejected: str = ""

    def rank(self) -> tuple:
        return (self.name_match, round(self.known, 3), self.closeness, self.carried)


@dataclass
class SrdfChoice:
    """What :func:`find_srdf` took (``path``, None when nothing usable was found), why (``reason``) and every
    candidate it looked at."""

    path: Path | None
    reason: str
    candidates: list[SrdfCandidate] = field(default_factory=list)


def srdf_folders(urdf: Path) -> list[Path]:
    """Folders that may hold the SRDF of URDF file ``urdf`` (module docstring), existing ones, in search order."""
    here = urdf.resolve().parent
    found = []
    for d in (here, here.parent / "srdf", here.parent / "config", here / "srdf"):
        if d.is_dir() and d not in found:
            found.append(d)
    return found


def _candidate(path: Path, urdf_stem: str, urdf_robot: str | None, urdf_links: Collection[str],
               model_links: Collection[str]) -> SrdfCandidate:
    c = SrdfCandidate(path, closeness=name_closeness(urdf_stem, path.stem))
    try:
        c.robot = robot_name(path)
        pairs = disabled_pairs(path)
    except CollisionError as err:
        c.rejected = str(err)
        return c
    links = {x for a, b, _ in pairs for x in (a, b)}
    c.known = len(links & set(urdf_links)) / len(links) if links else 0.0
    model = set(model_links)
    c.carried = len({pair_key(a, b) for a, b, _ in pairs if a in model and b in model and a != b})
    c.name_match = c.robot is not None and c.robot == urdf_robot
    if not c.carried:
        c.rejected = "disables no pair of the model's links"
    return c


def find_srdf(urdf: str | os.PathLike, model_links: Collection[str]) -> SrdfChoice:
    """The SRDF that goes with URDF file ``urdf`` for a model carrying ``model_links`` (module docstring)."""
    from ..kinematics.urdf_source import read_urdf_text

    urdf = Path(urdf)
    root = ET.fromstring(read_urdf_text(urdf))
    urdf_links = [el.get("name", "") for el in root.findall("link")]
    paths = [p for d in srdf_folders(urdf) for p in sorted(d.glob("*.srdf"))]
    cands = [_candidate(p, urdf.stem, root.get("name"), urdf_links, model_links) for p in paths]
    usable = sorted((c for c in cands if not c.rejected), key=SrdfCandidate.rank, reverse=True)
    if not usable:
        where = ", ".join(str(d) for d in srdf_folders(urdf)) or str(urdf.parent)
        why = "; ".join(f"{c.path.name}: {c.rejected}" for c in cands) or "no *.srdf file"
        return SrdfChoice(None, f"no usable SRDF in {where} ({why})", cands)
    best = usable[0]
    parts = [f"robot name {best.robot!r}" + (" matches the URDF's" if best.name_match else " differs from the URDF's"),
             f"disables {best.carried} of the model's link pairs", f"{best.known:.0%} of its links are in the URDF"]
    others = [c.path.name for c in usable[1:]]
    if others:
        parts.append(f"closest name / best match among {[best.path.name, *others]}")
    return SrdfChoice(best.path, f"took {best.path}: " + ", ".join(parts), cands)


__all__ = ["REASONS", "SrdfCandidate", "SrdfChoice", "disabled_pairs", "find_srdf", "name_closeness", "pair_key",
           "robot_name", "srdf_folders", "srdf_text", "write_srdf"]
