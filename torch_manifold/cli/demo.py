"""The ``torch-manifold demo`` sub-command: the Panda's self-motion manifold, its GP field, a projection of random
configurations, a summary table and the figures (:func:`run_demo`)."""
from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, TypeVar

from ..warmup import DEMO_WARMUP, warm_up
from .common import check_seed, prepare_out, require

#: the demo's pose target: 0.5 m in front of the base, 0.4 m up, gripper pointing down.
DEMO_POSITION = (0.5, 0.0, 0.4)
DEMO_QUATERNION = (0.0, 1.0, 0.0, 0.0)

T = TypeVar("T")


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


def _timed(fn: Callable[..., T], *args: Any, **kwargs: Any) -> tuple[T, float]:
    t0 = time.perf_counter()
    result = fn(*args, **kwargs)
    return result, time.perf_counter() - t0


def _project(task: Any, target: Any, gp: Any, n_random: int, gen: Any) -> _Projection:
    """One field step and field steps + refinement from uniform random configurations, and four field paths."""
    import torch

    from ..projection import path_to_manifold, project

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

    from .. import robots, viz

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
    require("matplotlib", "tqdm", extra="viz")
    folder = prepare_out(out)
    import torch

    from .. import robots
    from ..gp import ManifoldGP
    from ..sampling import sample_manifold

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


def register(sub: Any) -> None:
    """Add ``demo`` to the sub-command parsers ``sub``."""
    demo = sub.add_parser("demo", help="Panda manifold -> GP field -> projection, with figures")
    demo.add_argument("--out", default="torch_manifold_demo", help="folder for the figures (default: %(default)s)")
    demo.add_argument("--quick", action="store_true", help="smaller grids and batches")
    demo.add_argument("--seed", type=int, default=0, help="seed of the sampler and the random configurations")
    demo.add_argument("--no-progress", action="store_true", help="no progress bar")
    demo.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    run_demo(args.out, quick=args.quick, progress=not args.no_progress, seed=args.seed)
    return 0
