"""Sampling at the arithmetic limit: the traversal's fast and general paths beside the seed and random IK.

Table ``single``: one manifold per call (medians, one torch thread). For every case the traversal runs on
the fast path (``backend="auto"``: the loops on numpy arrays and the task's native small-batch kernel where
it has one; with numba installed, the compiled twins of the array kinematics, task error and damped step,
:mod:`torch_manifold.jit`) and on the general path (``backend="torch"``), beside the seed's reported time and our
random IK on the *same* kernels at the *same* sample count (so the ratio compares like with like), batched and with
one IK call per solution (``sequential=True``: the seed's baseline, which its 0.25-0.44 ratios were taken against).

Table ``kd``: manifolds of dimension >= 2: the paper's 2-D example (3-link planar arm, task x = 0.05) at
step 0.1 with the budget raised (its area by quadrature against the sample count) and the Panda position
task (a 4-D manifold) at default settings; wall time and the peak resident memory of a fresh process
(``VmHWM`` of ``/proc/self/status``, which starts afresh at ``exec`` unlike ``getrusage``'s maximum, which
a child inherits from its parent), beside the same figure for a process that only imports the library.

Usage: ``python benchmarks/bench_speed.py [--quick]``
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import time
import warnings
from functools import partial
from pathlib import Path

import torch

from torch_manifold import ChainTask, PlanarArm, random_ik_samples, robots, sample_manifold

try:
    from benchmarks.paper import TABLE_I, TABLE_II
except ImportError:  # run as a script from benchmarks/
    from paper import TABLE_I, TABLE_II  # type: ignore

PLANAR_LINKS = (0.3, 0.25, 0.2)
PLANAR_TARGET = (0.3, 0.4)
PANDA_Q = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.78)
ROOT = Path(__file__).resolve().parents[1]


def third_party_panda() -> Path | None:
    """example-robot-data's Panda URDF, if installed."""
    import site

    for base in site.getsitepackages():
        p = Path(base) / "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf"
        if p.is_file():
            return p
    return None


def _median_pair(fn, baseline, repeats: int) -> tuple[float, float, object, object]:
    """Median seconds of ``fn`` and ``baseline`` run alternately (load hits both alike) and their last results."""
    ta, tb, a, b = [], [], None, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        a = fn()
        ta.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        b = baseline()
        tb.append(time.perf_counter() - t0)
    return statistics.median(ta), statistics.median(tb), a, b


def _cases(quick: bool) -> list[tuple[str, object, torch.Tensor, dict, float | None]]:
    arm = PlanarArm(PLANAR_LINKS)
    planar_target = torch.tensor(PLANAR_TARGET, dtype=torch.float64)
    betas = (0.5,) if quick else (1.5, 1.0, 0.5, 0.1)
    cases = [(f"Table I Newton beta={b}", arm, planar_target, dict(step=b), TABLE_I[("newton", b)]["time_ms"])
             for b in betas]
    if not quick:  # a long walk, where the per-sample costs decide (the seed has no figure for it)
        cases.append(("planar beta=0.01 (fine step)", arm, planar_target, dict(step=0.01), None))
    panda = robots.load("panda", kind="pose")
    q = torch.tensor(PANDA_Q, dtype=torch.float64)
    cases.append(("Table II Panda pose beta=0.5 (ours URDF)", panda, panda(q), dict(step=0.5, periodic=True),
                  TABLE_II["panda"]["sampling_ms"]))
    path = third_party_panda()
    if path is not None:
        other = ChainTask.from_urdf(path, end_link="panda_link8", kind="pose")
        cases.append(("Panda pose beta=0.5 (example-robot-data URDF)", other, other(q),
                      dict(step=0.5, periodic=True), TABLE_II["panda"]["sampling_ms"]))
    return cases


def single_rows(quick: bool) -> list[dict]:
    """One row per case: fast path, general path, the seed, random IK on the same kernels."""
    repeats = 3 if quick else 15
    rows = []
    for name, task, target, kw, seed_ms in _cases(quick):
        out = {"table": "single", "case": name, "seed_ms": seed_ms}
        for backend in ("auto", "torch"):
            count = len(sample_manifold(task, target, seed=0, backend=backend, **kw))
            rik = partial(random_ik_samples, task, target, count, seed=1, backend=backend, periodic=kw.get("periodic"))
            t, t_rik, s, r = _median_pair(partial(sample_manifold, task, target, seed=0, backend=backend, **kw), rik,
                                          repeats)
            key = "fast" if backend == "auto" else "general"
            out.update({f"{key}_ms": 1e3 * t, f"{key}_rik_ms": 1e3 * t_rik, f"{key}_ratio_rik": t / t_rik,
                        f"{key}_backend": s.settings["backend"], "samples": len(s),
                        f"{key}_residual": float(s.residual_norm.max())})
            if backend == "auto":  # the seed's baseline: one IK call per solution, on the same kernels
                _, t_seq, _, _ = _median_pair(lambda: None, partial(rik, sequential=True), max(3, repeats // 3))
                out.update({"seq_rik_ms": 1e3 * t_seq, "ratio_seq_rik": t / t_seq})
        rows.append(out)
    return rows


def planar_x_task_area(x: float = 0.05, grid: int = 1200) -> float:
    """Area (rad^2) of ``{q in T^3 : tip x = x}`` of the 3-link arm by quadrature over ``(q2, q3)``.

    On each branch ``q1(q2, q3)`` the area element is ``|grad x| / |dx/dq1|``; midpoint rule on a grid.
    """
    l1, l2, l3 = PLANAR_LINKS
    h = 2 * math.pi / grid
    g = -math.pi + h * (torch.arange(grid, dtype=torch.float64) + 0.5)
    q2, q3 = torch.meshgrid(g, g, indexing="ij")
    A = l1 + l2 * torch.cos(q2) + l3 * torch.cos(q2 + q3)
    B = l2 * torch.sin(q2) + l3 * torch.sin(q2 + q3)
    R = torch.sqrt(A * A + B * B)
    ok = R > abs(x)
    # x = R cos(q1 + atan2(B, A)): dx/dq1 = -R sin(.) = -+sqrt(R^2 - x^2) on the two branches
    dx1 = torch.sqrt((R * R - x * x).clamp_min(1e-30))
    # dx/dq2 and dx/dq3 at the solution, from x = A cos q1 - B sin q1
    area = 0.0
    for sign in (1.0, -1.0):
        q1 = -torch.atan2(B, A) + sign * torch.acos((x / R).clamp(-1, 1))
        c1, s1 = torch.cos(q1), torch.sin(q1)
        dA2, dB2 = -l2 * torch.sin(q2) - l3 * torch.sin(q2 + q3), l2 * torch.cos(q2) + l3 * torch.cos(q2 + q3)
        dA3, dB3 = -l3 * torch.sin(q2 + q3), l3 * torch.cos(q2 + q3)
        dx2, dx3 = dA2 * c1 - dB2 * s1, dA3 * c1 - dB3 * s1
        element = torch.sqrt(dx1 * dx1 + dx2 * dx2 + dx3 * dx3) / dx1
        area += float((element * ok).sum()) * h * h
    return area


_KD_SCRIPT = """
import json, resource, time, warnings, sys
import torch
torch.set_num_threads(1)
import torch_manifold as tm
case = sys.argv[1]
warnings.simplefilter("ignore")
if case == "import":
    n, dt, budget = 0, 0.0, False
elif case == "planar":
    task = tm.PlanarArm((0.3, 0.25, 0.2), components=("x",))
    t0 = time.perf_counter()
    s = tm.sample_manifold(task, torch.tensor([0.05]), step=0.1, max_samples=100000, seed=0)
    n, dt, budget = len(s), time.perf_counter() - t0, bool(s.settings["budget_hit"].any())
else:
    panda = tm.robots.load("panda", kind="position")
    t0 = time.perf_counter()
    s = tm.sample_manifold(panda, torch.tensor([0.4, 0.1, 0.5]), seed=0)
    n, dt, budget = len(s), time.perf_counter() - t0, bool(s.settings["budget_hit"].any())
def peak_mb():
    try:  # VmHWM starts afresh at exec; ru_maxrss would carry the parent's peak into this child
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(dict(samples=n, seconds=dt, budget_hit=budget, peak_mb=peak_mb())))
"""


def _subprocess(case: str) -> dict:
    out = subprocess.run([sys.executable, "-c", _KD_SCRIPT, case], capture_output=True, text=True, cwd=ROOT,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def kd_rows(quick: bool) -> list[dict]:
    """The 2-D planar example and the 4-D Panda position manifold, each in a fresh process."""
    base = _subprocess("import")
    rows = []
    cases = [("planar3 x = 0.05 (2-D), step 0.1", "planar")] + ([] if quick else
                                                            [("Panda position (4-D), defaults", "panda")])
    area = planar_x_task_area()
    for name, case in cases:
        r = _subprocess(case)
        row = {"table": "kd", "case": name, **r, "import_peak_mb": base["peak_mb"]}
        if case == "planar":
            row.update(area=area, expected=area / 0.1**2, count_ratio=r["samples"] / (area / 0.1**2))
        rows.append(row)
    return rows


def run(quick: bool = False) -> list[dict]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return single_rows(quick) + kd_rows(quick)
    finally:
        torch.set_num_threads(threads)


def _f(x, spec=".3g") -> str:
    if x is None:
        return "-"
    return format(x, spec) if isinstance(x, float) else str(x)


def tables(rows: list[dict]) -> str:
    """Markdown tables of the rows."""
    out = ["| case | samples | seed ms | fast ms | general ms | fast / seed | RIK (same kernels) ms | "
           "traversal / RIK | sequential RIK ms | traversal / sequential RIK | general RIK ms | general / RIK | "
           "max residual |", "|" + "---|" * 13]
    for r in (r for r in rows if r["table"] == "single"):
        seed = r["seed_ms"]
        out.append(f"| {r['case']} | {r['samples']} | {_f(seed)} | {_f(r['fast_ms'])} ({r['fast_backend']}) | "
                   f"{_f(r['general_ms'])} | {_f(r['fast_ms'] / seed, '.2f') if seed else '-'} | "
                   f"{_f(r['fast_rik_ms'])} | {_f(r['fast_ratio_rik'], '.2f')} | {_f(r['seq_rik_ms'])} | "
                   f"{_f(r['ratio_seq_rik'], '.2f')} | {_f(r['general_rik_ms'])} | "
                   f"{_f(r['general_ratio_rik'], '.2f')} | {_f(r['fast_residual'], '.1e')} |")
    kd = [r for r in rows if r["table"] == "kd"]
    if kd:
        out += ["", "| case | samples | area / step^2 | count ratio | budget hit | seconds | peak MB | "
                "import-only peak MB |", "|" + "---|" * 8]
        for r in kd:
            out.append(f"| {r['case']} | {r['samples']} | {_f(r.get('expected'), '.0f')} | "
                       f"{_f(r.get('count_ratio'), '.2f')} | {'yes' if r['budget_hit'] else 'no'} | "
                       f"{_f(r['seconds'])} | {_f(r['peak_mb'], '.0f')} | {_f(r['import_peak_mb'], '.0f')} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="reduced set, a few seconds")
    args = parser.parse_args(argv)
    print(tables(run(quick=args.quick)))


if __name__ == "__main__":
    main()
