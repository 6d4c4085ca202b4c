"""The ``torch-manifold`` command (also ``python -m torch_manifold``).

``torch-manifold demo [--out DIR] [--quick]``
    Sample the Panda's self-motion manifold for a default pose target, fit the GP field, project a
    batch of random configurations onto the manifold, print a summary table and write the figures
    (manifold, fields, robot self-motion, projection paths) to ``DIR``.

``torch-manifold bench [--quick]``
    Run the benchmark suite of a source checkout (``benchmarks/``), printing its tables.
"""
from __future__ import annotations

import argparse
import importlib
import math
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Sequence

#: the demo's pose target: 0.5 m in front of the base, 0.4 m up, gripper pointing down.
DEMO_POSITION = (0.5, 0.0, 0.4)
DEMO_QUATERNION = (0.0, 1.0, 0.0, 0.0)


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


def _table(rows: Sequence[tuple[str, str]]) -> str:
    width = max(len(k) for k, _ in rows)
    vw = max(len(v) for _, v in rows)
    lines = [f"| {'quantity'.ljust(width)} | {'value'.ljust(vw)} |", f"|{'-' * (width + 2)}|{'-' * (vw + 2)}|"]
    lines += [f"| {k.ljust(width)} | {v.ljust(vw)} |" for k, v in rows]
    return "\n".join(lines)


def run_demo(out: str | Path = "torch_manifold_demo", quick: bool = False, progress: bool = True,
             seed: int = 0) -> dict:
    """Build, fit, project and draw the Panda demo; return the summary numbers (and figure paths).

    Args:
        out: folder the PNG figures (and ``self_motion.glb``) are written to (created if missing).
        quick: smaller grids and batches (a few seconds of compute).
        progress: show a tqdm progress bar on stderr.
        seed: seed of the random configurations and of the sampler.
    """
    import torch

    from . import robots, viz
    from .gp import ManifoldGP
    from .projection import path_to_manifold, project
    from .sampling import sample_manifold

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n_random = 128 if quick else 512
    resolution = 22 if quick else 34
    stages = _Stages(["robot", "sampling", "GP fit", "projection", "figures"], enabled=progress)
    gen = torch.Generator().manual_seed(seed)
    try:
        with stages.stage("robot"):
            task = robots.load("panda", kind="pose")
            target = torch.tensor(DEMO_POSITION + DEMO_QUATERNION, dtype=torch.float64)
        with stages.stage("sampling"):
            t0 = time.perf_counter()
            samples = sample_manifold(task, target, method="newton", step=0.5, seed=seed,
                                      respect_limits=True, max_components=4)
            t_sample = time.perf_counter() - t0
        with stages.stage("GP fit"):
            t0 = time.perf_counter()
            gp = ManifoldGP.fit(samples)
            t_fit = time.perf_counter() - t0
        with stages.stage("projection"):
            lo, hi = task.lower, task.upper
            q_rand = lo + (hi - lo) * torch.rand(n_random, task.n, generator=gen, dtype=torch.float64)
            t0 = time.perf_counter()
            one_step = project(gp, q_rand, steps=1)
            t_project = time.perf_counter() - t0
            refined = project(gp, q_rand, steps=10, task=task, target=target, refine=True)
            r_field = task.residual(one_step.q, target).norm(dim=-1)
            paths = path_to_manifold(gp, q_rand[:4], step_size=0.1, max_steps=200)
        with stages.stage("figures"):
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
            viz.plot_manifold_fields(grid, samples=samples, paths=paths.as_list(), threshold=0.95,
                                     save=files["fields"])
            # six poses evenly spread along the largest piece of the manifold: the elbow's self-motion
            piece = samples.q[samples.component == int(torch.bincount(samples.component).argmax())]
            piece = piece[viz.order_along_curve(piece)]
            poses = piece[torch.linspace(0, len(piece) - 1, min(6, len(piece))).round().long()]
            viz.plot_robot(task, poses, target=target[:3], urdf=robots.urdf_path("panda"),
                           title="poses on the manifold (same end-effector pose)", save=files["self_motion"])
            viz.plot_distance_field(grid, paths=paths.as_list(),
                                    title="distance field and paths to the manifold", save=files["projection"])
            _overview(viz, samples, grid, poses, task, target, paths.as_list(), limits, files, out)
            try:
                viz.robot_scene(task, poses, target=target[:3], urdf=robots.urdf_path("panda"),
                                save=out / "self_motion.glb")
                files["scene"] = out / "self_motion.glb"
            except Exception as exc:  # GLB export needs optional trimesh exporters; the PNGs are the product
                print(f"note: GLB export skipped ({exc})", file=sys.stderr)
    finally:
        stages.close()

    summary = {
        "samples": len(samples),
        "sampling_s": t_sample,
        "gp_fit_s": t_fit,
        "lengthscale": float(gp.lengthscale),
        "n_random": n_random,
        "project_1step_s": t_project,
        "one_step_residual_median": float(r_field.median()),
        "refined_success": float(refined.converged.double().mean()),
        "refined_residual_max": float(refined.residual_norm[refined.converged].max())
        if bool(refined.converged.any()) else math.nan,
        "files": {k: str(v) for k, v in files.items()},
        "stage_s": dict(stages.times),
    }
    rows = [
        ("robot / task", "Panda, pose (6-D), 1 redundant DoF"),
        ("target", f"xyz {DEMO_POSITION}, gripper down"),
        ("samples (Newton, beta 0.5)", str(summary["samples"])),
        ("sampling time", f"{t_sample * 1e3:.1f} ms"),
        ("GP fit time", f"{t_fit * 1e3:.2f} ms (l = {summary['lengthscale']:.3f})"),
        (f"one-step projection of {n_random} random q", f"{t_project * 1e3:.2f} ms"),
        ("  median task residual after 1 step", f"{summary['one_step_residual_median']:.3g}"),
        ("projection + refinement success", f"{100 * summary['refined_success']:.1f} %"),
        ("  max residual of successes", f"{summary['refined_residual_max']:.2g}"),
    ]
    print(_table(rows))
    print(f"\nfigures written to {out.resolve()}:")
    for v in files.values():
        print(f"  {v.name}")
    return summary


def _overview(viz, samples, grid, poses, task, target, paths, limits, files, out) -> None:
    """One 2 x 2 picture for a README: samples, level set, poses on the robot, distance + paths."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.5, 9.0), layout="constrained")
    axes = [fig.add_subplot(2, 2, i + 1, projection="3d") for i in range(4)]
    viz.plot_samples(samples, joints=grid.joints, color_by="component", limits=limits, ax=axes[0],
                     title=f"sampled self-motion manifold ({len(samples)} samples)")
    viz.plot_level_set(grid, threshold=0.95, ax=axes[1], title=r"GP field: $\phi > 0.95$ (7-D, max over 4 joints)")
    viz.plot_robot(task, poses, target=target[:3], ax=axes[2], title="one pose target, six arm configurations")
    viz.plot_distance_field(grid, paths=paths, ax=axes[3], title="distance field, paths to the manifold")
    fig.savefig(files["overview"], dpi=110)


# ------------------------------------------------------------------------------------------ bench
def find_benchmarks(roots: Sequence[Path | str] | None = None) -> Path | None:
    """The ``benchmarks/`` folder of a source checkout (a folder holding both ``benchmarks/*.py`` and
    ``torch_manifold/``), searched upwards from each of ``roots`` (default: the current folder, then
    the package's own location, which is inside the checkout for an editable install); ``None`` if
    none is inside a checkout."""
    roots = [Path.cwd(), Path(__file__).resolve().parent] if roots is None else [Path(r) for r in roots]
    for root in roots:
        for d in [root.resolve(), *root.resolve().parents]:
            b = d / "benchmarks"
            if b.is_dir() and (d / "torch_manifold").is_dir() and any(b.glob("*.py")):
                return b
    return None


def _markdown(rows: list[dict]) -> str:
    if not rows:
        return "(no rows)"
    keys = list(dict.fromkeys(k for r in rows for k in r))
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)  # noqa: E731
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(fmt(r.get(k, "")) for k in keys) + " |" for r in rows]
    return "\n".join(lines)


def run_bench(quick: bool = False, progress: bool = True, roots: Sequence[Path | str] | None = None) -> int:
    """Run the checkout's benchmark suite; returns an exit status.

    ``python -m benchmarks [--quick]`` when the suite has a runner (``benchmarks/__main__.py``),
    else each ``benchmarks/bench_*.py`` in turn: its ``main(["--quick"])`` (or ``main([])``), or
    for a script without ``main`` its ``run(quick)`` rows as a markdown table.
    """
    bench = find_benchmarks(roots)
    if bench is None:
        print(
            "torch-manifold bench: no benchmarks/ folder found. The benchmarks ship with the source "
            "checkout, not the installed package: run this command from a clone of the repository.",
            file=sys.stderr,
        )
        return 2
    repo = bench.parent
    if (bench / "__main__.py").is_file():
        cmd = [sys.executable, "-m", "benchmarks"] + (["--quick"] if quick else [])
        return subprocess.call(cmd, cwd=repo)
    from tqdm.auto import tqdm

    scripts = sorted(p for p in bench.glob("bench_*.py"))
    if not scripts:
        print(f"torch-manifold bench: no bench_*.py scripts in {bench}", file=sys.stderr)
        return 2
    sys.path.insert(0, str(repo))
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


# ------------------------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="torch-manifold",
        description="Solution manifolds of redundant robots: a Panda demo with figures, and the benchmark suite.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="Panda manifold -> GP field -> projection, with figures")
    demo.add_argument("--out", default="torch_manifold_demo", help="folder for the figures (default: %(default)s)")
    demo.add_argument("--quick", action="store_true", help="smaller grids and batches")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--no-progress", action="store_true", help="no progress bar")
    bench = sub.add_parser("bench", help="run the benchmark suite of a source checkout")
    bench.add_argument("--quick", action="store_true", help="a few seconds per benchmark")
    bench.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``torch-manifold`` console script."""
    args = build_parser().parse_args(argv)
    if args.command == "demo":
        run_demo(args.out, quick=args.quick, progress=not args.no_progress, seed=args.seed)
        return 0
    return run_bench(quick=args.quick, progress=not args.no_progress)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
