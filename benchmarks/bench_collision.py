"""CollisionModel against Drake: conservativeness, over-conservativeness, distance error, and throughput.

Exactness (rows ``table="exactness"``): random configurations inside the joint limits, in scenes of random
obstacles (spheres, oriented boxes, capsules, point clouds) around the robot; per configuration the
model's world and self minima against Drake's exact signed distances on the true collision geometry
(``benchmarks/collision_reference.py``; meshes as convex hulls). Counted:

* ``unsafe``: the model says free (> 0) where Drake says collision (< -1e-6): must be 0;
* ``above_truth``: Drake free but the model's distance above Drake's (+1e-6): must be 0 (a lower bound);
* ``over_conservative_rate``: among configurations Drake calls free, the share the model rejects;
* ``err_*``: ``drake - model`` where both say free, for the world and self minima separately; bounded by
  ``max_overshoot`` (world) and ``2 max_overshoot`` (self).

Throughput (``table="throughput"``): ``CollisionModel.forward`` (no autograd, and with a backward pass) for
the Panda, 10 obstacles, self-collision, ``B = 10^4``, one torch thread; median of repeats of the wall
time and of the process CPU time (the cost on a machine shared with other work); beside Drake's wall time
per configuration measured in the same run (one distance query per configuration, all pairs).

Usage: ``python benchmarks/bench_collision.py [--quick]``
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from torch_manifold import robots
from torch_manifold.collision import Box, Capsule, CollisionModel, PointCloud, Sphere

try:
    from benchmarks import collision_reference as ref
except ImportError:  # run as a script: benchmarks/ is on sys.path
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import collision_reference as ref  # type: ignore[no-redef]

TOL = 1e-6  # Drake's GJK accuracy on cylinders and boxes


def random_world(rng: np.random.Generator, count: int = 10, lo=(-0.8, -0.8, 0.0), hi=(0.8, 0.8, 1.1)) -> list:
    """``count`` obstacles cycling sphere, box, capsule, point cloud (6 points), uniform in the box ``lo..hi``."""
    out = []
    for i in range(count):
        c = rng.uniform(lo, hi)
        kind = i % 4
        if kind == 0:
            out.append(Sphere(c, rng.uniform(0.03, 0.12)))
        elif kind == 1:
            R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
            out.append(Box(c, rng.uniform(0.02, 0.12, 3), R if np.linalg.det(R) > 0 else -R))
        elif kind == 2:
            out.append(Capsule(c, c + rng.uniform(-0.3, 0.3, 3), rng.uniform(0.02, 0.06)))
        else:
            out.append(PointCloud(c + rng.uniform(-0.1, 0.1, (6, 3)), 0.02))
    return out


def _configs(model: CollisionModel, B: int, gen: torch.Generator) -> torch.Tensor:
    lo, hi = model.chain.lower.clamp(-3.0, 3.0), model.chain.upper.clamp(-3.0, 3.0)
    return lo + (hi - lo) * torch.rand(B, model.n, generator=gen, dtype=torch.float64)


def _stats(x: np.ndarray, name: str) -> dict:
    if len(x) == 0:
        return {f"{name}_median": float("nan"), f"{name}_p95": float("nan"), f"{name}_max": float("nan")}
    return {f"{name}_median": float(np.median(x)), f"{name}_p95": float(np.percentile(x, 95)),
            f"{name}_max": float(x.max())}


def exactness(robot: str, model: CollisionModel, scenes: int, per_scene: int, seed: int = 0) -> dict:
    """One exactness row (see the module docstring) over ``scenes * per_scene`` configurations."""
    rng, gen = np.random.default_rng(seed), torch.Generator().manual_seed(seed)
    W, S, MW, MS = [], [], [], []
    ref_seconds = 0.0
    for _ in range(scenes):
        model.set_obstacles(random_world(rng))
        scene = ref.build_scene(model)
        q = _configs(model, per_scene, gen)
        t0 = time.perf_counter()
        w, s = ref.reference_distances(scene, q.numpy())
        ref_seconds += time.perf_counter() - t0
        d = model.distances(q)
        W.append(w), S.append(s), MW.append(d.world.numpy()), MS.append(d.self_.numpy())
    w, s, mw, ms = (np.concatenate(v) for v in (W, S, MW, MS))
    true_min, model_min = np.minimum(w, s), np.minimum(mw, ms)
    ref_free, model_free = true_min > 0, model_min > 0
    both_w, both_s = (w > 0) & (mw > 0), np.isfinite(s) & (s > 0) & (ms > 0)
    row = {
        "table": "exactness", "robot": robot, "configs": len(w), "obstacles": len(model.obstacles),
        "spheres": model.num_spheres, "self_pairs": model.num_self_pairs, "max_overshoot": model.max_overshoot,
        "unsafe_world": int(((mw > 0) & (w < -TOL)).sum()), "unsafe_self": int(((ms > 0) & (s < -TOL)).sum()),
        "unsafe": int((model_free & (true_min < -TOL)).sum()),
        "above_truth": int((((w >= 0) & (mw > w + TOL)) | ((s >= 0) & np.isfinite(s) & (ms > s + TOL))).sum()),
        "ref_collision_rate": float((~ref_free).mean()), "model_collision_rate": float((~model_free).mean()),
        "over_conservative": int((~model_free & ref_free).sum()),
        "over_conservative_rate": float((~model_free & ref_free).sum() / max(ref_free.sum(), 1)),
        **_stats(w[both_w] - mw[both_w], "err_world"), **_stats(s[both_s] - ms[both_s], "err_self"),
        "drake_us_per_query": ref_seconds / len(w) * 1e6,
    }
    return row


def _median_seconds(fn, repeats: int) -> tuple[float, float]:
    """Median wall-clock and process (CPU) seconds of ``fn()``; on a shared machine the CPU time is the cost."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def throughput(model: CollisionModel, B: int, repeats: int, drake_us: float) -> list[dict]:
    """Forward (and forward + backward) rates at batch ``B`` on one thread, float64 and float32."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    rows = []
    try:
        model.set_obstacles(random_world(np.random.default_rng(123)))
        q64 = _configs(model, B, torch.Generator().manual_seed(1))
        for dtype in (torch.float64, torch.float32):
            m = model.to(dtype)
            q = q64.to(dtype)
            qg = q.clone().requires_grad_(True)
            with torch.no_grad():
                sec, cpu = _median_seconds(lambda m=m, q=q: m(q), repeats)
            sec_grad, cpu_grad = _median_seconds(lambda m=m, qg=qg: m(qg).sum().backward(), max(1, repeats // 2))
            rows.append({"table": "throughput", "dtype": str(dtype).replace("torch.", ""), "B": B, "threads": 1,
                         "obstacles": len(m.obstacles), "spheres": m.num_spheres, "self_pairs": m.num_self_pairs,
                         "forward_ms": sec * 1e3, "forward_cpu_ms": cpu * 1e3, "configs_per_s": B / sec,
                         "configs_per_cpu_s": B / cpu, "grad_configs_per_s": B / sec_grad,
                         "grad_configs_per_cpu_s": B / cpu_grad, "target_configs_per_s": 1e5,
                         "drake_us_per_query": drake_us, "speedup_vs_drake": drake_us * 1e-6 * B / sec})
        model.to(torch.float64)
    finally:
        torch.set_num_threads(threads)
    return rows


def run(quick: bool = False) -> list[dict]:
    """Rows of both tables. ``quick``: 2 scenes x 50 configurations, B = 2000 (seconds); otherwise 10 x 1000
    Panda configurations (10^4), 4 x 500 for the UR5 mesh robot (with example-robot-data's ``ur5.srdf``) if
    example-robot-data is installed, B = 10^4 (about a minute on 2 cores)."""
    panda = CollisionModel.from_task(robots.load("panda"))
    scenes, per = (2, 50) if quick else (10, 1000)
    rows = [exactness("panda (primitives)", panda, scenes, per)]
    ur5 = _ur5_path()
    if ur5 is not None and not quick:
        srdf = ur5.parents[1] / "srdf" / "ur5.srdf"  # example-robot-data's allowed-collision pairs for the UR5
        model = CollisionModel.from_urdf(ur5, end_link="tool0", srdf=srdf if srdf.is_file() else None)
        rows.append(exactness("ur5 (meshes)", model, 4, 500, seed=1))
    rows += throughput(panda, 2000 if quick else 10_000, 3 if quick else 9, rows[0]["drake_us_per_query"])
    return rows


def _ur5_path() -> Path | None:
    import site
    import sysconfig

    for base in [*site.getsitepackages(), sysconfig.get_paths()["purelib"]]:
        path = Path(base) / "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
        if path.is_file():
            return path
    return None


def tables(rows: list[dict]) -> str:
    """Markdown tables of :func:`run` rows."""
    ex = [r for r in rows if r["table"] == "exactness"]
    th = [r for r in rows if r["table"] == "throughput"]
    lines = [
        "| robot | configs | spheres | max overshoot (m) | unsafe (world / self) | above truth | Drake collision rate |"
        " model collision rate | over-conservative rate | world err median / p95 / max (m) |"
        " self err median / p95 / max (m) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in ex:
        lines.append(
            f"| {r['robot']} | {r['configs']} | {r['spheres']} | {r['max_overshoot']:.4f} | {r['unsafe']} "
            f"({r['unsafe_world']} / {r['unsafe_self']}) | {r['above_truth']} | {r['ref_collision_rate']:.3f} | "
            f"{r['model_collision_rate']:.3f} | {r['over_conservative_rate']:.3f} | "
            f"{r['err_world_median']:.4f} / {r['err_world_p95']:.4f} / {r['err_world_max']:.4f} | "
            f"{r['err_self_median']:.4f} / {r['err_self_p95']:.4f} / {r['err_self_max']:.4f} |")
    lines += ["", "| dtype | B | threads | obstacles | forward wall / CPU (ms) | configs/s wall / CPU | "
              "with backward, configs/s wall / CPU | Drake (us/config, wall) | speed-up vs Drake (wall) |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in th:
        lines.append(f"| {r['dtype']} | {r['B']} | {r['threads']} | {r['obstacles']} | {r['forward_ms']:.1f} / "
                     f"{r['forward_cpu_ms']:.1f} | {r['configs_per_s']:.3g} / {r['configs_per_cpu_s']:.3g} | "
                     f"{r['grad_configs_per_s']:.3g} / {r['grad_configs_per_cpu_s']:.3g} | "
                     f"{r['drake_us_per_query']:.0f} | {r['speedup_vs_drake']:.0f}x |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (seconds)")
    args = parser.parse_args(argv)
    print(f"CollisionModel vs Drake, CPU, torch {torch.__version__}")
    print(tables(run(quick=args.quick)))


if __name__ == "__main__":
    main()
