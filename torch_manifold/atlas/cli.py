"""``torch-manifold atlas build | info | show | export``: the atlas from the command line.

* ``build STORE --robot panda --lower X Y Z --upper X Y Z --resolution R --orientations 50 [--criteria
  manipulability joint_limit_margin] [--engine local|ray] [--workers K] [--chunk C] [--seed S] [--address A]
  [--set name=value ...]``: build or resume (:func:`~.build.build_atlas`); ``--robot planar3`` takes 2-D corners
  and no orientations;
* ``info STORE``: sizes, completeness, reachability (:meth:`~.atlas.Atlas.info`);
* ``show STORE --out slice.png [--z Z] [--criterion NAME]``: a slice of the reachability index (and of a
  criterion's voxel mean) at the grid layer nearest ``z``;
* ``export STORE OUT.h5``: HDF5 in Reuleaux's layout (:mod:`.export`).

:func:`register` adds ``atlas`` to the main parser's sub-parsers (:data:`torch_manifold.cli.COMMANDS` names this
module) with :func:`run` as its ``run`` default; :func:`run` executes parsed arguments and returns the exit status (a
``ManifoldError`` is one line on stderr and status 2).
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from ..errors import ManifoldError

CRITERIA = ("manipulability", "inverse_condition", "joint_limit_margin")
USAGE_ERROR = 2


def add_subcommand(sub) -> argparse.ArgumentParser:
    """Add ``atlas`` (with ``build``, ``info``, ``show``, ``export``) to an ``add_subparsers()`` object."""
    atlas = sub.add_parser("atlas", help="workspace atlas: reachability and capability maps (build, info, show, "
                                         "export)")
    verbs = atlas.add_subparsers(dest="atlas_command", required=True)
    b = verbs.add_parser("build", help="build or resume an atlas into a zarr store")
    b.add_argument("store", help="zarr store folder (or fsspec URL)")
    b.add_argument("--robot", default="panda", choices=("panda", "planar3"), help="shipped robot (%(default)s)")
    b.add_argument("--kind", default="pose", help="Panda task kind (default: %(default)s)")
    b.add_argument("--lower", type=float, nargs="+", required=True, help="grid lower corner (m)")
    b.add_argument("--upper", type=float, nargs="+", required=True, help="grid upper corner (m)")
    b.add_argument("--resolution", type=float, default=0.08, help="voxel edge (m, default %(default)s)")
    b.add_argument("--orientations", type=int, default=50, help="orientation count (default %(default)s; "
                                                                 "ignored for position tasks)")
    b.add_argument("--criteria", nargs="*", default=[], choices=CRITERIA, help="criteria to store")
    b.add_argument("--engine", default="local", choices=("local", "ray"))
    b.add_argument("--workers", type=int, default=None, help="processes (local) or Ray CPUs")
    b.add_argument("--chunk", type=int, default=None, help="positions per chunk")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--address", default=None, help="Ray cluster address (default: a local cluster)")
    b.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a per-pose setting")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    i = verbs.add_parser("info", help="what an atlas holds")
    i.add_argument("store")
    s = verbs.add_parser("show", help="a slice of the reachability index as a figure")
    s.add_argument("store")
    s.add_argument("--out", required=True, help="image file to write (png, pdf, svg)")
    s.add_argument("--z", type=float, default=None, help="height of the slice (default: the middle layer)")
    s.add_argument("--criterion", default=None, help="also show this criterion's voxel mean")
    e = verbs.add_parser("export", help="HDF5 in Reuleaux's layout")
    e.add_argument("store")
    e.add_argument("out", help="the .h5 file to write")
    return atlas


def register(sub) -> None:
    """Add ``atlas`` to the sub-command parsers ``sub`` (the main CLI's protocol: ``args.run(args)`` runs it)."""
    add_subcommand(sub).set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Execute parsed ``atlas`` arguments; the exit status."""
    try:
        print(_dispatch(args))
        return 0
    except ManifoldError as err:
        print(f"torch-manifold atlas: error: {' '.join(str(err).split())}", file=sys.stderr)
        return USAGE_ERROR


def _dispatch(args: argparse.Namespace) -> str:
    from .atlas import open_atlas
    if args.atlas_command == "build":
        return _build(args)
    if args.atlas_command == "info":
        return open_atlas(args.store).info()
    if args.atlas_command == "export":
        from .export import export_hdf5
        return f"written to {export_hdf5(open_atlas(args.store), args.out)}"
    return _show(open_atlas(args.store), args.out, args.z, args.criterion)


def _build(args: argparse.Namespace) -> str:
    from .. import robots
    from ..redundancy import InverseCondition, JointLimitMargin, Manipulability
    from .build import DEFAULT_CHUNK, build_atlas
    from .grid import Grid
    task = robots.load("planar3") if args.robot == "planar3" else robots.load("panda", kind=args.kind)
    make = {"manipulability": Manipulability, "inverse_condition": InverseCondition,
            "joint_limit_margin": JointLimitMargin}
    criteria = {name: make[name](task) for name in args.criteria}
    grid = Grid(tuple(args.lower), tuple(args.upper), args.resolution)
    orientations = None if args.robot == "planar3" or args.kind == "position" else args.orientations
    atlas = build_atlas(task, grid, orientations, args.store, criteria=criteria, engine=args.engine,
                        workers=args.workers, chunk=args.chunk or DEFAULT_CHUNK, seed=args.seed,
                        settings=_settings(args.set), address=args.address, progress=not args.no_progress)
    r = atlas.build_report
    return (f"{atlas.info()}\n  this run: {r['poses_computed']} poses in {r['seconds']:.1f} s "
            f"({r['poses_computed'] / max(r['seconds'], 1e-9):.1f} poses/s), peak memory per worker "
            f"{r['peak_rss_per_worker'] / 2**20:.0f} MiB")


def _settings(pairs: Sequence[str]) -> dict:
    out: dict = {}
    for pair in pairs:
        if "=" not in pair:
            raise ManifoldError(f"--set {pair!r}: expected NAME=VALUE")
        name, text = pair.split("=", 1)
        value: object = text
        for cast in (int, float):
            try:
                value = cast(text)
                break
            except ValueError:
                continue
        if text.lower() in ("true", "false"):
            value = text.lower() == "true"
        out[name] = value
    return out


def _show(atlas, out: str, z: float | None, criterion: str | None) -> str:
    if atlas.grid is None:
        raise ManifoldError("show needs an atlas built on a Grid")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    shape = atlas.grid.shape
    maps = [("reachability index", atlas.reachability())]
    if criterion is not None:
        maps.append((f"{criterion} (voxel mean)", atlas.capability(criterion)))
    fig, axes = plt.subplots(1, len(maps), figsize=(5 * len(maps), 4.2), squeeze=False)
    lo, res = np.asarray(atlas.grid.lower), atlas.grid.resolution
    for ax, (title, values) in zip(axes[0], maps):
        vol = values.reshape(shape)
        if len(shape) == 3:
            k = shape[2] // 2 if z is None else int(np.clip(np.rint((z - lo[2]) / res), 0, shape[2] - 1))
            img, title = vol[:, :, k], f"{title}, z = {lo[2] + k * res:.3f} m"
        else:
            img = vol
        extent = (lo[0] - res / 2, lo[0] + (shape[0] - 0.5) * res, lo[1] - res / 2, lo[1] + (shape[1] - 0.5) * res)
        im = ax.imshow(img.T, origin="lower", extent=extent, cmap="viridis")
        ax.set(title=title, xlabel="x [m]", ylabel="y [m]")
        fig.colorbar(im, ax=ax)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return f"written to {out}"


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m torch_manifold.atlas.cli ...``: the ``atlas`` sub-command on its own."""
    parser = argparse.ArgumentParser(prog="torch-manifold")
    add_subcommand(parser.add_subparsers(dest="command", required=True))
    return run(parser.parse_args(argv))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
