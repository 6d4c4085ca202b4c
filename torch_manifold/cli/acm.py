"""The ``torch-manifold acm`` sub-command: the automatic allowed-collision matrix of a chain, printed and written as
an SRDF (:func:`run_acm`, :mod:`torch_manifold.collision.acm`)."""
from __future__ import annotations

import argparse
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import ManifoldError, ManifoldWarning
from .common import CommandError


def run_acm(urdf: str, end: str, base: str | None = None, out: str | Path | None = None, samples: int = 1000,
            always: float = 0.95, never: bool = False, seed: int = 0, package_dirs: Sequence[str] = (),
            cache: bool = True) -> str:
    """The automatic allowed-collision matrix of chain ``base -> end`` of ``urdf``: its report, and the SRDF
    written to ``out`` when given. Raises :class:`CommandError` for a bad URDF, chain or setting."""
    from ..collision import CollisionModel
    from ..collision.acm import AcmSettings

    try:
        settings = AcmSettings(samples=samples, always=always, never=never, seed=seed, cache=cache)
        with warnings.catch_warnings():  # the model's own warnings concern is_free, not the matrix (its notes)
            warnings.simplefilter("ignore", ManifoldWarning)
            model = CollisionModel.from_urdf(urdf, end_link=end, base_link=base, srdf="acm", acm=settings,
                                             package_dirs=list(package_dirs) or None, narrow_phase=False)
    except (ManifoldError, FileNotFoundError) as err:
        raise CommandError(str(err)) from None
    assert model.acm is not None  # srdf="acm" on a model with self pairs
    report = model.acm.report()
    if out is not None:
        path = Path(out)
        if path.is_dir() or not path.parent.is_dir():
            raise CommandError(f"--out {str(path)!r} must be a file in an existing folder")
        model.acm.save(path)
        report += f"\nwritten to {path}"
    return report


def register(sub: Any) -> None:
    """Add ``acm`` to the sub-command parsers ``sub``."""
    acm = sub.add_parser("acm", help="automatic allowed-collision matrix of a chain, written as an SRDF")
    acm.add_argument("urdf", help="the URDF file")
    acm.add_argument("--end", required=True, help="the chain's end link")
    acm.add_argument("--base", default=None, help="the chain's base link (default: the URDF's root)")
    acm.add_argument("--out", default=None, help="SRDF file to write (default: only print the report)")
    acm.add_argument("--samples", type=int, default=1000, help="random configurations (default: %(default)s)")
    acm.add_argument("--always", type=float, default=0.95, help="share that makes a pair Always (default: %(default)s)")
    acm.add_argument("--never", action="store_true", help="also disable pairs never in collision (unsafe)")
    acm.add_argument("--seed", type=int, default=0, help="seed of the random configurations")
    acm.add_argument("--package-dir", action="append", default=[], help="folder holding package:// packages")
    acm.add_argument("--no-cache", action="store_true", help="compute again, and do not store it")
    acm.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    print(run_acm(args.urdf, args.end, args.base, args.out, args.samples, args.always, args.never, args.seed,
                  args.package_dir, not args.no_cache))
    return 0
