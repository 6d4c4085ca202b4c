"""Workspace atlas on the Panda: poses per second (local 1 and 2 workers, ray), memory, and the extrapolation to a
map at Reuleaux's defaults.

Problem (seeded): the Panda pose task (flange ``panda_link8``), Reuleaux's default resolution 0.08 m over a box
around the arm (x, y in [-1.04, 1.04], z in [-0.40, 1.36]), the voxels kept whose centre is within 1.0 m of the
shoulder (0, 0, 0.333): the Panda's reach (0.855 m shoulder to wrist) plus the flange; 50 orientations
(:func:`~torch_manifold.atlas.orientation_pattern`, Reuleaux's 10 azimuths x 5 elevations). ``--voxels`` of those
voxels, drawn at random, are built three times into fresh stores: local engine in-process (1 worker), local engine
with a 2-process pool, ray engine on a 2-CPU local cluster; with the manipulability and joint-limit-margin criteria.

Reported: poses/s of each run (wall, start-up of the pool or cluster included; and per worker-second spent inside
chunks, which leaves the start-up out), the workers' thread CPU milliseconds per pose (what a pose costs on a
shared machine, where wall time also counts the other sessions' load), the speed-up of 2 workers, ray
against local, the peak resident memory per worker, whether the three stores hold identical arrays, the reachable
share, the median time of ``atlas.lookup(position, R)``, and the time the whole map (all voxels x 50 orientations)
would take at the 2-worker rate and on 2 idle cores (the 1-worker thread CPU time per pose, halved).

    python -m benchmarks.bench_atlas [--voxels 8] [--orientations 50] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

RESOLUTION = 0.08
SHOULDER = np.array([0.0, 0.0, 0.333])
REACH = 1.0


def reach_voxels() -> np.ndarray:
    """``(V, 3)`` the voxel centres of Reuleaux's default resolution within the Panda's reach (module docstring)."""
    from torch_manifold.atlas import Grid
    grid = Grid((-1.04, -1.04, -0.40), (1.04, 1.04, 1.36), RESOLUTION)
    pos = grid.positions()
    return pos[np.linalg.norm(pos - SHOULDER, axis=1) <= REACH]


def _arrays(store) -> dict:
    import zarr
    g = zarr.open_group(store, mode="r")
    names = [k for k, v in g.members(max_depth=None) if hasattr(v, "shape")]
    return {n: np.asarray(g[n][:]) for n in names}


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f") for k in a)


def run(quick: bool = True) -> list[dict]:
    """The report's entry (:mod:`benchmarks.report`): one measurement as a row; quick: 2 voxels x 4 orientations (the
    three engines still started, so the quick report sees them agree), full: 16 voxels x 50."""
    return [measure(2, 4) if quick else measure(16, 50)]


def report_table(rows: list[dict]) -> str:
    """:func:`table` of the report's one row."""
    return table(rows[0])


def measure(voxels: int, orientations: int, seed: int = 0) -> dict:
    """Build ``voxels`` random in-reach voxels x ``orientations`` with each engine (module docstring)."""
    import ray

    from torch_manifold import robots
    from torch_manifold.atlas import build_atlas
    from torch_manifold.redundancy import JointLimitMargin, Manipulability
    panda = robots.load("panda", kind="pose")
    criteria = {"manipulability": Manipulability(panda), "margin": JointLimitMargin(panda)}
    allv = reach_voxels()
    rng = np.random.default_rng(seed)
    positions = allv[np.sort(rng.choice(allv.shape[0], size=voxels, replace=False))]
    chunk = max(1, voxels // 4)  # 4 chunks: both workers busy, and a chunk is 2 voxels x O poses
    root = Path(tempfile.mkdtemp(prefix="bench_atlas_"))
    rows, stores = [], {}
    try:
        for name, engine, workers in (("local, 1 worker", "local", None), ("local, 2 workers", "local", 2),
                                      ("ray, 2 workers", "ray", 2)):
            store = root / f"{engine}{workers}.zarr"
            t0 = time.perf_counter()
            atlas = build_atlas(panda, positions, orientations, store, criteria=criteria, engine=engine,
                                workers=workers, chunk=chunk, seed=seed)
            wall = time.perf_counter() - t0
            if engine == "ray":
                ray.shutdown()
            poses = atlas.build_report["poses_computed"]
            busy = atlas.build_report["chunk_seconds"]
            cpu = atlas.build_report.get("chunk_cpu_seconds", float("nan"))
            rows.append(dict(run=name, poses=poses, seconds=wall, poses_per_s=poses / wall,
                             poses_per_worker_s=poses / max(busy, 1e-9), ms_cpu_per_pose=1e3 * cpu / poses,
                             peak_rss_mib=atlas.build_report["peak_rss_per_worker"] / 2**20,
                             reachable_share=float(atlas.reachable.mean()),
                             max_residual=float(np.nanmax(atlas.residual)) if atlas.reachable.any() else None))
            stores[name] = _arrays(store)
            if workers is None:
                lookup_us = _lookup_us(atlas, positions, orientations)
        ref = stores["local, 1 worker"]
        identical = {k: _same(ref, v) for k, v in stores.items()}
    finally:
        shutil.rmtree(root, ignore_errors=True)
    total_poses = allv.shape[0] * orientations
    rate2 = rows[1]["poses_per_s"]
    return dict(voxels_in_reach=int(allv.shape[0]), orientations=orientations, sample_voxels=voxels,
                rows=rows, identical=identical, lookup_us=lookup_us,
                speedup_2_workers=rows[1]["poses_per_s"] / rows[0]["poses_per_s"],
                ray_over_local=rows[2]["poses_per_s"] / rows[1]["poses_per_s"], full_map_poses=int(total_poses),
                full_map_hours_at_2_workers=total_poses / rate2 / 3600.0,
                full_map_minutes_2_idle_cores=total_poses * rows[0]["ms_cpu_per_pose"] / 1e3 / 2 / 60.0,
                commit=_commit())


def _lookup_us(atlas, positions: np.ndarray, orientations: int) -> float:
    """Median microseconds of ``atlas.lookup(position, R)`` at random points near the voxels, random rotations."""
    from torch_manifold.atlas import orientation_pattern
    rng = np.random.default_rng(1)
    R = orientation_pattern(orientations)
    pts = positions[rng.integers(0, positions.shape[0], 2000)] + rng.uniform(-0.03, 0.03, (2000, 3))
    rots = R[rng.integers(0, R.shape[0], 2000)]
    times = []
    for p, r in zip(pts.tolist(), rots):
        t = time.perf_counter()
        atlas.lookup(p, r)
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1e6)


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).resolve().parent, check=True).stdout.strip()
    except Exception:
        return "unknown"


def table(result: dict) -> str:
    lines = ["| run | poses | seconds (wall) | poses/s (wall) | poses per worker-second in chunks | "
             "thread CPU ms per pose | peak memory per worker (MiB) | reachable | max residual |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in result["rows"]:
        res = "-" if r["max_residual"] is None else f"{r['max_residual']:.1e}"
        lines.append(f"| {r['run']} | {r['poses']} | {r['seconds']:.1f} | {r['poses_per_s']:.2f} | "
                     f"{r['poses_per_worker_s']:.2f} | {r['ms_cpu_per_pose']:.2f} | "
                     f"{r['peak_rss_mib']:.0f} | {r['reachable_share']:.1%} | {res} |")
    lines.append("")
    lines.append(f"2 workers / 1: {result['speedup_2_workers']:.2f}x; ray / local (2 workers): "
                 f"{result['ray_over_local']:.2f}x; stores identical to the 1-worker one: {result['identical']}")
    lines.append(f"lookup(position, R): median {result['lookup_us']:.1f} us.")
    lines.append(f"Whole map at Reuleaux's defaults (0.08 m, 50 orientations): {result['voxels_in_reach']} voxels in "
                 f"reach, {result['full_map_poses']} poses, {result['full_map_hours_at_2_workers']:.1f} h at the "
                 f"2-worker rate; {result['full_map_minutes_2_idle_cores']:.0f} min on 2 idle cores at the 1-worker "
                 f"thread CPU time per pose (commit {result['commit']}).")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--voxels", type=int, default=8)
    parser.add_argument("--orientations", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    result = measure(args.voxels, args.orientations, args.seed)
    print(table(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
