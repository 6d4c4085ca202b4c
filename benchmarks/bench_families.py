"""Table III completed: GP construction and RMSE for the Panda task families (line and rectangle).

The sampling benchmark times the families' sampling; this script fits the implicit model on those
samples and measures Table III's RMSE column.

What the RMSE measures (our reading of the paper): the task-space error, in metres, of
configurations *recovered from the model*. We recover configurations the way a user would: start
from configurations off the manifold (each sample moved by a random direction of length ``offset``
times the length-scale) and apply ``steps`` field projection steps (:func:`torch_manifold.project`,
no task refinement), then measure the end-effector position's distance to the task set (the line
segment or the rectangle at z = 0.3) and the angle between the flange z axis and world -z. The
samples' own residual RMSE is reported beside it: it is the other plausible reading of the paper's
figure (its 2e-5 m is of the size of its Table I sampling residuals).

GP construction: the exact dense Cholesky fit (the paper's model) and the scalable sparse fit
(``method="sparse"``), same hyper-parameters, timed in the same run; their distance agreement near
the manifold is reported as ``max |d_sparse - d_exact|`` over the recovered starts.
"""
from __future__ import annotations

import argparse
import warnings

import torch

from torch_manifold import ManifoldGP, project, robots, sample_manifold
from torch_manifold.sampling import paper_line_targets, paper_rectangle_targets

try:
    from benchmarks.bench_sampling import _median as _timed
    from benchmarks.paper import TABLE_III
except ImportError:  # run as a script from benchmarks/
    from bench_sampling import _median as _timed  # type: ignore
    from paper import TABLE_III  # type: ignore

FAMILY_STEP = 0.1  # the sampling benchmark's Table III step (reproduces the paper's line count)


def _segment_distance(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Distance of points ``p: (B, 3)`` to the segment ``[a, b]``."""
    ab = b - a
    s = ((p - a) @ ab / (ab @ ab)).clamp(0.0, 1.0)
    return (p - (a + s[:, None] * ab)).norm(dim=-1)


def _box_distance(p: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Distance of points ``p: (B, 3)`` to the axis-aligned box ``[lo, hi]`` (a rectangle when flat)."""
    return (p - p.clamp(lo, hi)).norm(dim=-1)


def _task_sets():
    f64 = dict(dtype=torch.float64)
    line = lambda p: _segment_distance(p, torch.tensor([-0.5, 0.6, 0.3], **f64), torch.tensor([0.5, 0.6, 0.3], **f64))
    rect = lambda p: _box_distance(p, torch.tensor([0.4, -0.4, 0.3], **f64), torch.tensor([0.5, 0.4, 0.3], **f64))
    return {"line": (paper_line_targets(30), line), "rectangle": (paper_rectangle_targets(4, 15), rect)}


def run(quick: bool = False, offset: float = 0.5, steps: int = 3, seed: int = 0) -> list[dict]:
    """One row per family: samples, GP times (exact, sparse), recovered-configuration RMSE.

    Runs with torch's default thread count: the fits are BLAS-bound (the dense Cholesky is
    ``N^3 / 3`` flops), unlike the op-overhead-bound sampling benchmarks.
    """
    panda = robots.load("panda")
    gen = torch.Generator().manual_seed(seed)
    rows = []
    for name, (targets, set_distance) in _task_sets().items():
        if quick:
            targets = targets[:: max(1, targets.shape[0] // 3)]
        samples = sample_manifold(panda, targets, step=FAMILY_STEP, periodic=True, seed=seed)
        repeats = 1 if quick else 3
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            exact, t_exact = _timed(lambda: ManifoldGP.fit(samples, keep_factor=False), 1 if len(samples) > 5000 else repeats)
            sparse, t_sparse = _timed(lambda: ManifoldGP.fit(samples, method="sparse"), repeats)
        l = float(exact.lengthscale)
        n_rec = min(len(samples), 500 if quick else 4000)
        idx = torch.randperm(len(samples), generator=gen)[:n_rec]
        direction = torch.nn.functional.normalize(torch.randn(n_rec, panda.n, generator=gen, dtype=torch.float64), dim=-1)
        starts = samples.q[idx] + offset * l * direction
        recovered = project(exact, starts, max_steps=steps).q
        T = panda.end_pose(recovered)
        pos_err = set_distance(T[:, :3, 3])
        ang_err = torch.arccos((-T[:, 2, 2]).clamp(-1.0, 1.0))  # flange z axis vs world -z
        near = exact.distance(starts) < 2 * l
        agree = (sparse.distance(starts[near]) - exact.distance(starts[near])).abs().max() if bool(near.any()) else torch.tensor(float("nan"))
        paper = TABLE_III[name]
        rows.append(dict(
            table="III", task=name, targets=int(targets.shape[0]), samples=len(samples), paper_samples=paper["samples"],
            lengthscale=l, gp_exact_s=t_exact, gp_sparse_s=t_sparse, paper_gp_s=paper["gp_s"],
            rmse_recovered_m=float(pos_err.pow(2).mean().sqrt()), rmse_recovered_rad=float(ang_err.pow(2).mean().sqrt()),
            rmse_samples_m=float(samples.residual_norm.pow(2).mean().sqrt()), paper_rmse_m=paper["rmse_m"],
            sparse_vs_exact_max_abs=float(agree), recovered=n_rec, offset=offset, max_steps=steps,
        ))
    return rows


def table(rows: list[dict]) -> str:
    head = ("| task | samples | paper samples | GP exact s | GP sparse s | paper GP s | RMSE recovered m | RMSE recovered rad "
            "| RMSE samples m | paper RMSE m | sparse vs exact max abs d |")
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        lines.append(f"| {r['task']} | {r['samples']} | {r['paper_samples']} | {r['gp_exact_s']:.3f} | {r['gp_sparse_s']:.3f} | "
                     f"{r['paper_gp_s']} | {r['rmse_recovered_m']:.2e} | {r['rmse_recovered_rad']:.2e} | "
                     f"{r['rmse_samples_m']:.2e} | {r['paper_rmse_m']:.2e} | {r['sparse_vs_exact_max_abs']:.1e} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    print(table(run(quick=args.quick)))


if __name__ == "__main__":
    main()
