"""Allowed-collision pairs from an SRDF (MoveIt's semantic robot description).

Only ``<disable_collisions link1="a" link2="b" reason="..."/>`` is read: the pair ``{a, b}`` is never
checked for self-collision. ``srdf`` may be a file path or the XML text itself (a string starting with
``<``).
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

from .errors import CollisionError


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


def disabled_pairs(srdf: str | os.PathLike) -> list[tuple[str, str, str]]:
    """``[(link1, link2, reason), ...]`` of every ``<disable_collisions>`` element."""
    try:
        root = ET.fromstring(srdf_text(srdf))
    except ET.ParseError as err:
        raise CollisionError(f"malformed SRDF: {err}") from None
    out = []
    for el in root.iter("disable_collisions"):
        a, b = el.get("link1"), el.get("link2")
        if not a or not b:
            raise CollisionError(f"SRDF <disable_collisions> needs link1 and link2, got {el.attrib}")
        out.append((a, b, el.get("reason", "")))
    return out


__all__ = ["disabled_pairs", "srdf_text"]
