"""Manifold sampling: the paper's Tables I, II and III (sampling part), ours beside the paper's.

* Table I - 3-DoF planar arm (links 0.3, 0.25, 0.2 m), 2-D position target p* = (0.3, 0.4)
  (|p*| = 0.5 m: one self-motion loop of length 14.0 rad, the length the paper's 140 samples at
  beta = 0.1 imply). Newton and zigzag traversal at beta in {1.5, 1.0, 0.5, 0.1}, random IK at
  n in {15, 30, 150, 300}: time, coverage volume, mean residual, sample count, and the time
  ratio to random IK (a) at the paper's comparable n and (b) at exactly the same sample count,
  all measured in this run. Coverage: grid spacing s = 0.05 with eps = 0.5 (the paper's text)
  and eps = 0.05 on a finer grid s = 0.01 (the paper's numbers equal N * 4/3 pi 0.05^3, i.e.
  eps = 0.05). Random IK is batched (all seeds in one Gauss-Newton batch); the column
  "seq ms" solves the seeds one by one, as a per-solve IK loop would.
* Table II - Newton sampling at beta = 0.5: the planar arm and the Panda (6-D pose target,
  flange pose at q = (0, -0.3, 0, -2.2, 0, 2.0, 0.78)), both in the paper's wrapped
  configuration space [-pi, pi]^n (``periodic=True`` for the Panda, whose joints are not marked
  periodic); plus the Panda with the component search on (``max_components=8``).
* Table III - the Panda task families, end effector pointing down: the line (30 points) and the
  rectangle (4 x 15 grid, 0.033 m x 0.057 m spacing), Newton at beta = 0.1 (this step reproduces
  the paper's line count: 3444 vs 3532 samples), all targets of a family in one batched run;
  ratio to batched random IK with the same total sample count.

Times are medians of several repeats (each method alternating with its equal-count random-IK
baseline, so load on the shared machine hits both alike), float64 on CPU with ``torch.set_num_threads(1)`` (the
work is small-batch and op-overhead bound; extra threads only add synchronisation).

Usage: ``python benchmarks/bench_sampling.py [--quick]``
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import time

import torch

from torch_manifold import PlanarArm, robots
from torch_manifold.sampling import (
    coverage_volume,
    paper_line_targets,
    paper_rectangle_targets,
    random_ik_samples,
    sample_manifold,
)

try:  # the paper's figures (benchmarks/paper.py)
    from benchmarks.paper import TABLE_I, TABLE_II, TABLE_III
except ImportError:  # run as a script from benchmarks/
    from paper import TABLE_I, TABLE_II, TABLE_III  # type: ignore

PLANAR_LINKS = (0.3, 0.25, 0.2)
PLANAR_TARGET = (0.3, 0.4)
PANDA_Q = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.78)
FAMILY_STEP = 0.1


def _median_pair(fn, baseline, repeats: int):
    """Run ``fn`` and ``baseline`` alternately ``repeats`` times (so machine load hits both
    alike); their last results and median seconds."""
    ta, tb, a, b = [], [], None, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        a = fn()
        ta.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        b = baseline()
        tb.append(time.perf_counter() - t0)
    return a, statistics.median(ta), b, statistics.median(tb)


def _median(fn, repeats: int):
    """Run ``fn`` (returning ManifoldSamples) ``repeats`` times; the last result and the median seconds."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times)


def _table_i(quick: bool, repeats: int) -> list[dict]:
    arm = PlanarArm(PLANAR_LINKS)
    target = torch.tensor(PLANAR_TARGET, dtype=torch.float64)
    betas = (0.5,) if quick else (1.5, 1.0, 0.5, 0.1)
    ns = (30,) if quick else (15, 30, 150, 300)
    rows = []
    rik_time = {}
    for n in ns:
        s, t = _median(lambda: random_ik_samples(arm, target, n, seed=1), repeats)
        t_seq = None
        if not quick:
            _, t_seq = _median(lambda: random_ik_samples(arm, target, n, seed=1, sequential=True), 3)
        rik_time[n] = t
        rows.append(dict(table="I", method="random_ik", param=n, time_ms=1e3 * t, seq_ms=None if t_seq is None else 1e3 * t_seq,
                         samples=s))
    for method in ("newton", "zigzag"):
        for beta in betas:
            count = len(sample_manifold(arm, target, method=method, step=beta, seed=0))
            s, t, _, t_eq = _median_pair(lambda: sample_manifold(arm, target, method=method, step=beta, seed=0),
                                         lambda: random_ik_samples(arm, target, count, seed=1), repeats)
            comparable = min(ns, key=lambda n: abs(n - len(s)))
            rows.append(dict(table="I", method=method, param=beta, time_ms=1e3 * t, samples=s,
                             ratio_comparable=t / rik_time[comparable], comparable_n=comparable,
                             ratio_equal=t / t_eq))
    for row in rows:
        s = row.pop("samples")
        paper = TABLE_I.get((row["method"], row["param"]), {})
        row.update(count=len(s), residual=float(s.residual_norm.mean()),
                   coverage_05=coverage_volume(s, spacing=0.05, eps=0.5, task=arm),
                   coverage_005=coverage_volume(s, spacing=0.01, eps=0.05, task=arm),
                   paper_time_ms=paper.get("time_ms"), paper_coverage=paper.get("coverage"),
                   paper_residual=paper.get("residual"), paper_count=paper.get("count"))
        if row["method"] != "random_ik":
            base = TABLE_I.get(("random_ik", row["comparable_n"]), {})
            row["paper_ratio"] = paper["time_ms"] / base["time_ms"] if paper and base else None
    return rows


def _table_ii(quick: bool, repeats: int) -> list[dict]:
    rows = []
    arm = PlanarArm(PLANAR_LINKS)
    target = torch.tensor(PLANAR_TARGET, dtype=torch.float64)
    count = len(sample_manifold(arm, target, step=0.5, seed=0))
    s, t, _, t_eq = _median_pair(lambda: sample_manifold(arm, target, step=0.5, seed=0),
                                 lambda: random_ik_samples(arm, target, count, seed=1), repeats)
    rows.append(dict(table="II", robot="planar3", task="position (2D)", settings="beta 0.5", samples=len(s),
                     time_ms=1e3 * t, ratio_equal=t / t_eq, residual=float(s.residual_norm.mean()),
                     paper_samples=TABLE_II["planar3"]["samples"], paper_time_ms=TABLE_II["planar3"]["sampling_ms"]))
    panda = robots.load("panda")
    ptarget = panda(torch.tensor(PANDA_Q, dtype=torch.float64))
    variants = [("beta 0.5, periodic", dict())]
    if not quick:
        variants.append(("beta 0.5, periodic, max_components=8", dict(max_components=8, n_component_guesses=32)))
    for label, extra in variants:
        count = len(sample_manifold(panda, ptarget, step=0.5, periodic=True, seed=0, **extra))
        s, t, _, t_eq = _median_pair(
            lambda: sample_manifold(panda, ptarget, step=0.5, periodic=True, seed=0, **extra),
            lambda: random_ik_samples(panda, ptarget, count, seed=1, periodic=True), repeats)  # the same space
        rows.append(dict(table="II", robot="panda", task="pose (6D)", settings=label, samples=len(s),
                         time_ms=1e3 * t, ratio_equal=t / t_eq, residual=float(s.residual_norm.mean()),
                         components=s.n_components,
                         paper_samples=TABLE_II["panda"]["samples"], paper_time_ms=TABLE_II["panda"]["sampling_ms"]))
    return rows


def _table_iii(quick: bool, repeats: int) -> list[dict]:
    panda = robots.load("panda")
    families = [("line", paper_line_targets(30) if not quick else paper_line_targets(30)[::10])]
    if not quick:
        families.append(("rectangle", paper_rectangle_targets()))
    rows = []
    for name, targets in families:
        per = len(sample_manifold(panda, targets, step=FAMILY_STEP, periodic=True, seed=0)) // targets.shape[0]
        s, t, _, t_eq = _median_pair(
            lambda: sample_manifold(panda, targets, step=FAMILY_STEP, periodic=True, seed=0),
            lambda: random_ik_samples(panda, targets, per, seed=1, periodic=True), repeats)  # the same space
        closed = sum(int(tr["closed"].sum()) for tr in s.settings["traversals"])
        rows.append(dict(table="III", task=name, targets=targets.shape[0], samples=len(s), time_s=t,
                         ratio_equal=t / t_eq, residual=float(s.residual_norm.mean()), closed=closed,
                         paper_samples=TABLE_III[name]["samples"], paper_time_s=TABLE_III[name]["sampling_s"]))
    return rows


def run(quick: bool = False) -> list[dict]:
    """All rows of the three tables (``quick``: a reduced set that runs in a few seconds)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        repeats = 1 if quick else 7
        return _table_i(quick, repeats) + _table_ii(quick, repeats) + _table_iii(quick, repeats)
    finally:
        torch.set_num_threads(threads)


def _fmt(x, spec: str = ".3g") -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and math.isnan(x):
        return "nan"
    return format(x, spec) if isinstance(x, (int, float)) else str(x)


def print_tables(rows: list[dict]) -> None:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"torch {torch.__version__}, {os.cpu_count()} CPUs, 1 torch thread, load average {load:.1f} at the end of the run")
    print("\n### Table I - 3-DoF planar arm, p* = (0.3, 0.4), ours | paper\n")
    print("| method | beta / n | time ms | paper ms | ratio vs RIK (comparable n) | paper ratio | ratio vs RIK (equal count) "
          "| seq ms | coverage eps 0.5 | coverage eps 0.05 | paper coverage | mean residual | paper residual | count | paper count |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in (r for r in rows if r["table"] == "I"):
        ratio = f"{r['ratio_comparable']:.2f} (n={r['comparable_n']})" if "ratio_comparable" in r else "-"
        print(f"| {r['method']} | {r['param']} | {_fmt(r['time_ms'])} | {_fmt(r['paper_time_ms'])} | {ratio} | "
              f"{_fmt(r.get('paper_ratio'), '.2f')} | {_fmt(r.get('ratio_equal'), '.2f')} | {_fmt(r.get('seq_ms'))} | "
              f"{_fmt(r['coverage_05'], '.4f')} | {_fmt(r['coverage_005'], '.4f')} | {_fmt(r['paper_coverage'])} | "
              f"{_fmt(r['residual'], '.2e')} | {_fmt(r['paper_residual'], '.1e')} | {r['count']} | {_fmt(r['paper_count'])} |")
    print("\n### Table II - Newton sampling at beta = 0.5\n")
    print("| robot | task | settings | samples | paper samples | time ms | paper ms | ratio vs RIK (equal count) | mean residual |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in (r for r in rows if r["table"] == "II"):
        print(f"| {r['robot']} | {r['task']} | {r['settings']} | {r['samples']} | {r['paper_samples']} | {_fmt(r['time_ms'])} | "
              f"{r['paper_time_ms']} | {r['ratio_equal']:.2f} | {r['residual']:.2e} |")
    print(f"\n### Table III - Panda families, pointing down, Newton beta = {FAMILY_STEP}\n")
    print("| task | targets | samples | paper samples | time s | paper s | ratio vs RIK (equal count) | mean residual | closed loops |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in (r for r in rows if r["table"] == "III"):
        print(f"| {r['task']} | {r['targets']} | {r['samples']} | {r['paper_samples']} | {r['time_s']:.3f} | {r['paper_time_s']} | "
              f"{r['ratio_equal']:.2f} | {r['residual']:.2e} | {r['closed']}/{r['targets']} |")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="reduced set, a few seconds")
    args = parser.parse_args(argv)
    print_tables(run(quick=args.quick))


if __name__ == "__main__":
    main()
