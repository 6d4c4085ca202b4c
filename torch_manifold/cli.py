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

A user error (a bad argument, an ``--out`` that is a file or cannot be written, no benchmarks folder,
a missing optional dependency) prints one line, ``torch-manifold: error: ...``, on stderr and exits
with status 2; an unexpected error inside the library keeps its traceback.
"""
from __future__ import annotations

import argparse
import importlib
import math
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, NoReturn, TypeVar

from .errors import ManifoldError, ManifoldWarning
from .warmup import DEMO_WARMUP, warm_up, warmup_report

PROG = "torch-manifold"
#: exit status of a user error (argparse's own status for a bad command line)
USAGE_ERROR = 2
#: the demo's pose target: 0.5 m in front of the base, 0.4 m up, gripper pointing down.
DEMO_POSITION = (0.5, 0.0, 0.4)
DEMO_QUATERNION = (0.0, 1.0, 0.0, 0.0)

T = TypeVar("T")


class CommandError(ManifoldError):
    """A user error of the command: :func:`main` prints its message on one line and exits with status 2."""


class _Parser(argparse.ArgumentParser):
    """``argparse`` whose errors are one line, ``torch-manifold: error: ...``, instead of a usage block."""

    def error(self, message: str) -> NoReturn:
        self.exit(USAGE_ERROR, f"{PROG}: error: {message} (see '{self.prog} --help')\n")


# ------------------------------------------------------------------------------------------- demo
class _Stages:
    """A tqdm bar over the named stages of a run, recording each stage's wall time."""

    def __init__(self, names: Sequence[str], enabled: bool = True) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=len(names), disable=not enabled, unit="stage", leave=False, file=sys.stderr)
        self.times: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        self.bar.set_description(name)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.times[name] = time.perf_counter() - t0
            self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


@dataclass
class _Projection:
    """What the demo's projection stage measured on ``n_random`` uniform random configurations."""

    n_random: int
    one_step_s: float  # wall time of one field step on the whole batch
    one_step_residual: Any  # (n_random,) task residual norm after one field step
    refined: Any  # ProjectionResult of field steps + exact refinement
    paths: Any  # field paths of the first four configurations


def prepare_out(out: str | Path) -> Path:
    """``out`` as a writable folder, created if missing; a :class:`CommandError` naming the problem otherwise."""
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise CommandError(f"--out {path} is an existing file, not a folder (the figures go into a folder)")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise CommandError(f"cannot write to --out {path}: {exc.strerror or exc}") from None
    return path


def check_seed(seed: int) -> int:
    """``seed`` if it is an integer in ``[0, 2**63)``, else a :class:`CommandError`."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise CommandError(f"--seed must be an integer in [0, 2**63), got {seed!r}")
    return seed


def _require(*modules: str, extra: str) -> None:
    """A :class:`CommandError` that names the pip extra when one of the optional ``modules`` is missing."""
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError:
            raise CommandError(f"this command needs {name}: pip install 'torch-manifold[{extra}]'") from None


def _timed(fn: Callable[..., T], *args: Any, **kwargs: Any) -> tuple[T, float]:
    t0 = time.perf_counter()
    result = fn(*args, **kwargs)
    return result, time.perf_counter() - t0


def _project(task: Any, target: Any, gp: Any, n_random: int, gen: Any) -> _Projection:
    """One field step and field steps + refinement from uniform random configurations, and four field paths."""
    import torch

    from .projection import path_to_manifold, project

    lo, hi = task.lower, task.upper
    q_rand = lo + (hi - lo) * torch.rand(n_random, task.n, generator=gen, dtype=torch.float64)
    one_step, t_project = _timed(project, gp, q_rand, max_steps=1)
    refined = project(gp, q_rand, max_steps=10, task=task, target=target, refine=True)
    residual = task.residual(one_step.q, target).norm(dim=-1)
    paths = path_to_manifold(gp, q_rand[:4], step_size=0.1, max_steps=200)
    return _Projection(n_random, t_project, residual, refined, paths)


def _figures(out: Path, task: Any, target: Any, samples: Any, gp: Any, paths: list, resolution: int,
             gen: Any) -> dict[str, Path]:
    """Draw the demo's figures into ``out``; returns their paths by name (``scene`` if the GLB export worked)."""
    import torch

    from . import robots, viz

    joints = viz.pick_joints(samples.q)
    limits = [(float(task.lower[j]), float(task.upper[j])) for j in joints]
    files = {
        "overview": out / "overview.png",
        "manifold": out / "manifold.png",
        "fields": out / "fields.png",
        "self_motion": out / "self_motion.png",
        "projection": out / "projection_paths.png",
    }
    viz.plot_samples(samples, joints=joints, color_by="component", limits=limits,
                     title=f"Panda self-motion manifold ({len(samples)} samples)", save=files["manifold"])
    grid = viz.field_grid(gp, joints, resolution=resolution, limits=limits, others=samples,
                          n_random=32, generator=gen)  # one max-marginal grid for both figures
    viz.plot_manifold_fields(grid, samples=samples, paths=paths, threshold=0.95, save=files["fields"])
    # six poses evenly spread along the largest piece of the manifold: the elbow's self-motion
    piece = samples.q[samples.component == int(torch.bincount(samples.component).argmax())]
    piece = piece[viz.order_along_curve(piece)]
    poses = piece[torch.linspace(0, len(piece) - 1, min(6, len(piece))).round().long()]
    urdf = robots.urdf_path("panda")
    viz.plot_robot(task, poses, target=target[:3], urdf=urdf,
                   title="poses on the manifold (same end-effector pose)", save=files["self_motion"])
    viz.plot_distance_field(grid, paths=paths, title="distance field and paths to the manifold",
                            save=files["projection"])
    _overview(viz, samples, grid, poses, task, target, paths, limits, files["overview"])
    try:
        viz.robot_scene(task, poses, target=target[:3], urdf=urdf, save=out / "self_motion.glb")
        files["scene"] = out / "self_motion.glb"
    except Exception as exc:  # GLB export needs optional trimesh exporters; the PNGs are the product
        print(f"note: GLB export skipped ({exc})", file=sys.stderr)
    return files


def _overview(viz: Any, samples: Any, grid: Any, poses: Any, task: Any, target: Any, paths: list, limits: list,
              path: Path) -> None:
    """One 2 x 2 picture for a README: samples, level set, poses on the robot, distance + paths."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.5, 9.0), layout="constrained")
    axes = [fig.add_subplot(2, 2, i + 1, projection="3d") for i in range(4)]
    viz.plot_samples(samples, joints=grid.joints, color_by="component", limits=limits, ax=axes[0],
                     title=f"sampled self-motion manifold ({len(samples)} samples)")
    viz.plot_level_set(grid, threshold=0.95, ax=axes[1], title=r"GP field: $\phi > 0.95$ (7-D, max over 4 joints)")
    viz.plot_robot(task, poses, target=target[:3], ax=axes[2], title="one pose target, six arm configurations")
    viz.plot_distance_field(grid, paths=paths, ax=axes[3], title="distance field, paths to the manifold")
    fig.savefig(path, dpi=110)


def _summary(samples: Any, gp: Any, t_sample: float, t_fit: float, proj: _Projection) -> dict:
    """The demo's numbers (the keys :func:`run_demo` documents), without the file list and stage times."""
    refined = proj.refined
    ok = refined.converged
    return {
        "samples": len(samples),
        "sampling_s": t_sample,
        "gp_fit_s": t_fit,
        "lengthscale": float(gp.lengthscale),
        "n_random": proj.n_random,
        "project_1step_s": proj.one_step_s,
        "one_step_residual_median": float(proj.one_step_residual.median()),
        "refined_success": float(ok.double().mean()),
        "refined_residual_max": float(refined.residual_norm[ok].max()) if bool(ok.any()) else math.nan,
    }


def _table(rows: Sequence[tuple[str, str]]) -> str:
    width = max(len(k) for k, _ in rows)
    vw = max(len(v) for _, v in rows)
    lines = [f"| {'quantity'.ljust(width)} | {'value'.ljust(vw)} |", f"|{'-' * (width + 2)}|{'-' * (vw + 2)}|"]
    lines += [f"| {k.ljust(width)} | {v.ljust(vw)} |" for k, v in rows]
    return "\n".join(lines)


def _print_summary(summary: dict, out: Path) -> None:
    rows = [
        ("robot / task", "Panda, pose (6-D), 1 redundant DoF"),
        ("target", f"xyz {DEMO_POSITION}, gripper down"),
        ("compiled loops, first use (cached after)", f"{summary['compile_s']:.2f} s"),
        ("samples (Newton, beta 0.5)", str(summary["samples"])),
        ("sampling time", f"{summary['sampling_s'] * 1e3:.1f} ms"),
        ("GP fit time", f"{summary['gp_fit_s'] * 1e3:.2f} ms (l = {summary['lengthscale']:.3f})"),
        (f"one-step projection of {summary['n_random']} random q", f"{summary['project_1step_s'] * 1e3:.2f} ms"),
        ("  median task residual after 1 step", f"{summary['one_step_residual_median']:.3g}"),
        ("projection + refinement success", f"{100 * summary['refined_success']:.1f} %"),
        ("  max residual of successes", f"{summary['refined_residual_max']:.2g}"),
    ]
    print(_table(rows))
    print(f"\nfigures written to {out.resolve()}:")
    for v in summary["files"].values():
        print(f"  {Path(v).name}")


def run_demo(out: str | Path = "torch_manifold_demo", quick: bool = False, progress: bool = True,
             seed: int = 0) -> dict:
    """Build, fit, project and draw the Panda demo; return the summary numbers (and figure paths).

    Args:
        out: folder the PNG figures (and ``self_motion.glb``) are written to (created if missing).
        quick: smaller grids and batches (a few seconds of compute).
        progress: show a tqdm progress bar on stderr.
        seed: seed of the random configurations and of the sampler, in ``[0, 2**63)``.

    Raises:
        CommandError: ``out`` is a file or cannot be written, ``seed`` is out of range, or matplotlib or
            tqdm is missing; checked before any computation.
    """
    check_seed(seed)
    _require("matplotlib", "tqdm", extra="viz")
    folder = prepare_out(out)
    import torch

    from . import robots
    from .gp import ManifoldGP
    from .sampling import sample_manifold

    stages = _Stages(["compiled loops", "robot", "sampling", "GP fit", "projection", "figures"], enabled=progress)
    gen = torch.Generator().manual_seed(seed)
    try:
        with stages.stage("compiled loops"):  # compiled (or loaded from the cache) here, never inside a timed call
            compile_s = sum(warm_up(DEMO_WARMUP).values())
        with stages.stage("robot"):
            task = robots.load("panda", kind="pose")
            target = torch.tensor(DEMO_POSITION + DEMO_QUATERNION, dtype=torch.float64)
            task.numpy_kernel()  # the array kernels' one-time check against the torch chain: set-up, not sampling
        with stages.stage("sampling"):
            samples, t_sample = _timed(sample_manifold, task, target, method="newton", step=0.5, seed=seed,
                                       respect_limits=True, max_components=4)
        with stages.stage("GP fit"):
            gp, t_fit = _timed(ManifoldGP.fit, samples)
        with stages.stage("projection"):
            proj = _project(task, target, gp, 128 if quick else 512, gen)
        with stages.stage("figures"):
            files = _figures(folder, task, target, samples, gp, proj.paths.as_list(), 22 if quick else 34, gen)
    finally:
        stages.close()
    summary = dict(_summary(samples, gp, t_sample, t_fit, proj), compile_s=compile_s)
    summary["files"] = {k: str(v) for k, v in files.items()}
    summary["stage_s"] = dict(stages.times)
    _print_summary(summary, folder)
    return summary


# ------------------------------------------------------------------------------------------ bench
def find_benchmarks(roots: Sequence[Path | str] | None = None) -> Path | None:
    """The ``benchmarks/`` folder of a source checkout (a folder holding both ``benchmarks/*.py`` and
    ``torch_manifold/``), searched upwards from each of ``roots`` (default: the current folder, then
    the package's own location, which is inside the checkout for an editable install); ``None`` if
    none is inside a checkout."""
    paths = [Path.cwd(), Path(__file__).resolve().parent] if roots is None else [Path(r) for r in roots]
    for root in paths:
        for d in [root.resolve(), *root.resolve().parents]:
            b = d / "benchmarks"
            if b.is_dir() and (d / "torch_manifold").is_dir() and any(b.glob("*.py")):
                return b
    return None


def _markdown(rows: list[dict]) -> str:
    if not rows:
        return "(no rows)"
    keys = list(dict.fromkeys(k for r in rows for k in r))

    def fmt(v: object) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(fmt(r.get(k, "")) for k in keys) + " |" for r in rows]
    return "\n".join(lines)


def _run_scripts(bench: Path, quick: bool, progress: bool) -> int:
    """Each ``bench_*.py`` of ``bench`` in turn; a failing script is reported and the others still run."""
    from tqdm.auto import tqdm

    scripts = sorted(bench.glob("bench_*.py"))
    if not scripts:
        raise CommandError(f"no bench_*.py scripts in {bench}")
    sys.path.insert(0, str(bench.parent))
    status = 0
    for path in tqdm(scripts, disable=not progress, unit="script", file=sys.stderr):
        module = importlib.import_module(f"benchmarks.{path.stem}")
        print(f"\n## {path.stem}\n", flush=True)
        try:
            if hasattr(module, "main"):  # the script's own tables (each main takes argv with --quick)
                module.main(["--quick"] if quick else [])
            else:
                print(_markdown(list(module.run(quick))))
        except Exception as exc:  # report and go on with the other scripts
            print(f"failed: {type(exc).__name__}: {exc}")
            status = 1
    return status


def run_bench(quick: bool = False, progress: bool = True, roots: Sequence[Path | str] | None = None) -> int:
    """Run the checkout's benchmark suite; returns an exit status (1 when a script failed).

    ``python -m benchmarks [--quick]`` when the suite has a runner (``benchmarks/__main__.py``),
    else each ``benchmarks/bench_*.py`` in turn: its ``main(["--quick"])`` (or ``main([])``), or
    for a script without ``main`` its ``run(quick)`` rows as a markdown table.

    Raises:
        CommandError: no ``benchmarks/`` folder of a source checkout is found from ``roots``, or it has
            neither a runner nor ``bench_*.py`` scripts.
    """
    bench = find_benchmarks(roots)
    if bench is None:
        raise CommandError("no benchmarks/ folder found: the benchmarks ship with the source checkout, not the "
                           "installed package; run this command from a clone of the repository")
    if (bench / "__main__.py").is_file():
        cmd = [sys.executable, "-m", "benchmarks"] + (["--quick"] if quick else [])
        return subprocess.call(cmd, cwd=bench.parent)
    _require("tqdm", extra="viz")
    return _run_scripts(bench, quick, progress)


# ------------------------------------------------------------------------------------------- acm
def run_acm(urdf: str, end: str, base: str | None = None, out: str | Path | None = None, samples: int = 1000,
            always: float = 0.95, never: bool = False, seed: int = 0, package_dirs: Sequence[str] = (),
            cache: bool = True) -> str:
    """The automatic allowed-collision matrix of chain ``base -> end`` of ``urdf``: its report, and the SRDF
    written to ``out`` when given. Raises :class:`CommandError` for a bad URDF, chain or setting."""
    from .collision import CollisionModel
    from .collision.acm import AcmSettings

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


# ------------------------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    """The command line: ``demo``, ``bench`` and ``acm`` sub-commands; errors are one line (see :class:`_Parser`)."""
    parser = _Parser(
        prog=PROG,
        description="Solution manifolds of redundant robots: a Panda demo with figures, and the benchmark suite.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="Panda manifold -> GP field -> projection, with figures")
    demo.add_argument("--out", default="torch_manifold_demo", help="folder for the figures (default: %(default)s)")
    demo.add_argument("--quick", action="store_true", help="smaller grids and batches")
    demo.add_argument("--seed", type=int, default=0, help="seed of the sampler and the random configurations")
    demo.add_argument("--no-progress", action="store_true", help="no progress bar")
    sub.add_parser("warmup", help="compile the compiled loops once (numba's cache), so no later call pays for it")
    bench = sub.add_parser("bench", help="run the benchmark suite of a source checkout")
    bench.add_argument("--quick", action="store_true", help="a few seconds per benchmark")
    bench.add_argument("--no-progress", action="store_true", help="no progress bar")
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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``torch-manifold`` console script; returns its exit status.

    A bad command line exits through argparse (``SystemExit(2)``, one line on stderr); a
    :class:`CommandError` prints one line and returns 2; Ctrl-C returns 130; anything else propagates
    with its traceback.
    """
    args = build_parser().parse_args(argv)
    try:
        if args.command == "demo":
            run_demo(args.out, quick=args.quick, progress=not args.no_progress, seed=args.seed)
            return 0
        if args.command == "warmup":
            print(warmup_report(warm_up()))
            return 0
        if args.command == "acm":
            print(run_acm(args.urdf, args.end, args.base, args.out, args.samples, args.always, args.never, args.seed,
                          args.package_dir, not args.no_cache))
            return 0
        return run_bench(quick=args.quick, progress=not args.no_progress)
    except CommandError as exc:
        print(f"{PROG}: error: {' '.join(str(exc).split())}", file=sys.stderr)  # one line, whatever the message
        return USAGE_ERROR
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
