"""The ``torch-manifold warmup`` sub-command: compile (or load from numba's cache) every compiled loop once and
print the seconds each part took (the work is :mod:`torch_manifold.warmup`)."""
from __future__ import annotations

import argparse
from typing import Any

from ..warmup import warm_up, warmup_report


def register(sub: Any) -> None:
    """Add ``warmup`` to the sub-command parsers ``sub``."""
    warmup = sub.add_parser("warmup",
                            help="compile the compiled loops once (numba's cache), so no later call pays for it")
    warmup.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    print(warmup_report(warm_up()))
    return 0
