"""Peer: ODE null-space tracing (no projection) against our projected Newton traversal.

For each step size, the trace-based peer integrates the unit null vector with a fixed-step
explicit Runge-Kutta scheme (Euler, midpoint, RK4; :mod:`benchmarks.ode_tracer`), and our
:func:`torch_manifold.sample_manifold` walks with the same step and projects back. Reported: does
the loop close, the maximum and mean task residual along it, points, time. The paper's claim to
check: projection stays accurate for steps 1.0 to 0.1 where an ODE tracer needs about 0.05.
"""
from __future__ import annotations

import argparse
import time

import torch

from torch_manifold import PlanarArm, robots, sample_manifold

try:
    from benchmarks.ode_tracer import trace_null_space_ode
except ImportError:  # run as a script from benchmarks/
    from ode_tracer import trace_null_space_ode  # type: ignore

PANDA_Q = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.78)
PLANAR_Q = (0.3, 1.2, 1.0)


def _cases():
    planar = PlanarArm((0.3, 0.25, 0.2))
    panda = robots.load("panda")
    return {
        "planar3": (planar, torch.tensor(PLANAR_Q, dtype=torch.float64)),
        "panda": (panda, torch.tensor(PANDA_Q, dtype=torch.float64)),
    }


def run(quick: bool = False) -> list[dict]:
    """Rows: robot, method, step, closed, max/mean residual, points, time."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        steps = (1.0, 0.1) if quick else (1.0, 0.5, 0.1, 0.05)
        orders = (1, 4) if quick else (1, 2, 4)
        budget = 300 if quick else 1500
        rows = []
        for robot, (task, q0) in _cases().items():
            target = task(q0)
            for h in steps:
                t0 = time.perf_counter()
                s = sample_manifold(task, target, step=h, q0=q0, periodic=True, max_steps=budget, on_budget="ignore")
                elapsed = time.perf_counter() - t0
                res = task.residual(s.q, target).norm(dim=-1)
                rows.append(dict(table="ode", robot=robot, method="ours: Newton + projection", step=h,
                                 closed=not bool(torch.as_tensor(s.settings["budget_hit"]).any()),
                                 max_residual=float(res.max()), mean_residual=float(res.mean()), points=len(s), time_ms=1e3 * elapsed))
                for order in orders:
                    tr = trace_null_space_ode(task, target, q0, step=h, order=order, max_steps=budget, periodic=True)
                    rows.append(dict(table="ode", robot=robot, method=f"ODE RK{order}" if order > 1 else "ODE Euler", step=h,
                                     closed=tr.closed, max_residual=float(tr.residual_norm.max()),
                                     mean_residual=float(tr.residual_norm.mean()), points=len(tr.q), time_ms=1e3 * tr.elapsed))
        return rows
    finally:
        torch.set_num_threads(threads)


def table(rows: list[dict]) -> str:
    lines = ["| robot | method | step | loop closed | max residual | mean residual | points | time ms |", "|" + "---|" * 8]
    for r in rows:
        lines.append(f"| {r['robot']} | {r['method']} | {r['step']} | {'yes' if r['closed'] else 'no'} | {r['max_residual']:.1e} | "
                     f"{r['mean_residual']:.1e} | {r['points']} | {r['time_ms']:.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    print(table(run(quick=parser.parse_args(argv).quick)))


if __name__ == "__main__":
    main()
