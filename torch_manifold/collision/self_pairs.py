"""Which link pairs a collision model never checks for self-collision: its ``srdf=`` and ``allowed_collisions=``.

:func:`srdf_source` resolves ``srdf=`` (``"auto"``: the SRDF the URDF's package ships, found by
:func:`~.srdf.find_srdf`; ``"acm"``: none, the automatic matrix instead; a path or XML text as given),
:func:`wants_matrix` says whether the automatic allowed-collision matrix (:mod:`.acm`) is asked for, and
:func:`disabled_links` gathers the pairs the SRDF disables and the user allows.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .errors import CollisionError
from .srdf import SrdfChoice, disabled_pairs, find_srdf


def srdf_source(srdf: Any, urdf: Path | None, links: Sequence[str]) -> tuple[Any, SrdfChoice | None]:
    """``(the SRDF to read or None, the discovery's choice or None)`` for the model's ``srdf=`` argument;
    ``urdf``: the URDF file (None for XML text, where there is nothing to look beside)."""
    if isinstance(srdf, str) and srdf in ("auto", "acm"):
        if srdf == "acm" or urdf is None:
            return None, None
        choice = find_srdf(urdf, links)
        return choice.path, choice
    return srdf, None


def wants_matrix(srdf: Any, used: Any) -> bool:
    """Whether ``srdf=`` asks for the automatic allowed-collision matrix: ``"acm"``, or ``"auto"`` with no SRDF."""
    return isinstance(srdf, str) and (srdf == "acm" or (srdf == "auto" and used is None))


def disabled_links(srdf: Any, allowed: Sequence[tuple[str, str]], links: Sequence[str]) -> list[tuple[str, ...]]:
    """The link pairs never checked: the ``<disable_collisions>`` pairs of ``srdf`` (the SRDF read, None for none)
    and the ``allowed`` pairs, each of which must name two of ``links``."""
    disabled: list[tuple[str, ...]] = []
    if srdf is not None:
        disabled += [(a, b) for a, b, _ in disabled_pairs(srdf)]
    for pair in allowed:
        if len(pair) != 2 or any(name not in links for name in pair):
            raise CollisionError(f"allowed_collisions pair {pair!r} must name two of the model's links {list(links)}")
        disabled.append((pair[0], pair[1]))
    return disabled
