"""The ``torch-manifold`` command (also ``python -m torch_manifold``).

``torch-manifold demo [--out DIR] [--quick] [--seed N] [--no-progress]``
    Sample the Panda's self-motion manifold for a default pose target, fit the GP field, project a
    batch of random configurations onto the manifold, print a summary table and write the figures
    (manifold, fields, robot self-motion, projection paths) to ``DIR``.

``torch-manifold bench [--quick] [--no-progress]``
    Run the benchmark suite of a source checkout (``benchmarks/``), printing its tables.

``torch-manifold warmup``
    Compile every compiled loop once (or load it from numba's cache) and print the seconds each part took
    (:mod:`torch_manifold.warmup`); ``scripts/install.sh`` runs it, so no user call pays for the compile.

``torch-manifold acm URDF --end LINK [--base LINK] [--out FILE.srdf] [--samples N] [--always SHARE] [--never]
[--seed N] [--package-dir DIR ...] [--no-cache]``
    Compute the automatic allowed-collision matrix of a chain (:mod:`torch_manifold.collision.acm`), print its
    report and write it as an SRDF (``--out``; MoveIt and ``srdf=`` read it).

``torch-manifold atlas build | info | show | export ...``
    Build (or resume) a workspace atlas, describe it, draw a slice, export it to Reuleaux's HDF5
    (:mod:`torch_manifold.atlas.cli`).

A user error (a bad argument, an ``--out`` that is a file or cannot be written, no benchmarks folder,
a missing optional dependency) prints one line, ``torch-manifold: error: ...``, on stderr and exits
with status 2; an unexpected error inside the library keeps its traceback.

One module per sub-command (:mod:`.demo`, :mod:`.warmup`, :mod:`.bench`, :mod:`.acm`), each with ``register(sub)``
(adds its parser to the sub-parsers and sets ``run``, ``args -> exit status``, as its default) and ``run(args)``;
what they share is in :mod:`.common`. A new sub-command is one more such module, named in :data:`COMMANDS`.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..atlas import cli as atlas
from . import acm, bench, demo, warmup
from .acm import run_acm
from .bench import find_benchmarks, run_bench
from .common import PROG, USAGE_ERROR, CommandError, Parser, check_seed, prepare_out
from .demo import DEMO_POSITION, DEMO_QUATERNION, run_demo

#: The sub-commands, in the order ``--help`` lists them: modules with ``register(sub)`` and ``run(args)``.
#: To add one (say ``atlas``): write ``cli/atlas.py`` with those two functions and name it here.
COMMANDS = (demo, warmup, bench, acm, atlas)


def build_parser() -> argparse.ArgumentParser:
    """The command line: the sub-commands of :data:`COMMANDS`; errors are one line (see
    :class:`~.common.Parser`)."""
    parser = Parser(
        prog=PROG,
        description="Solution manifolds of redundant robots: a Panda demo with figures, and the benchmark suite.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``torch-manifold`` console script; returns its exit status.

    A bad command line exits through argparse (``SystemExit(2)``, one line on stderr); a
    :class:`CommandError` prints one line and returns 2; Ctrl-C returns 130; anything else propagates
    with its traceback.
    """
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except CommandError as exc:
        print(f"{PROG}: error: {' '.join(str(exc).split())}", file=sys.stderr)  # one line, whatever the message
        return USAGE_ERROR
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


__all__ = ["COMMANDS", "DEMO_POSITION", "DEMO_QUATERNION", "PROG", "USAGE_ERROR", "CommandError", "build_parser",
           "check_seed", "find_benchmarks", "main", "prepare_out", "run_acm", "run_bench", "run_demo"]
