"""FK + geometric Jacobian of the Panda: compiled chain vs pytorch-kinematics, same URDF, same run.

Baseline: pytorch-kinematics ``chain.jacobian(q)`` plus ``chain.forward_kinematics(q)`` (what a
sampler needs per step), and for reference its fused ``jacobian(q, ret_eef_pose=True)``.
Ours: ``CompiledChain.fk_and_jacobian(q)``. float64, CPU, no autograd. Each cell is the median of
several repeats of a timed loop; the two implementations alternate so load on the machine hits
both alike. Before timing, the results are checked to agree (pk origins are float32-exact).

Usage: ``python benchmarks/bench_kinematics.py [--quick] [--threads N]``
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch

import pytorch_kinematics as pk

from torch_manifold import robots
from torch_manifold.kinematics import CompiledChain

END_LINK = "panda_link8"


def _loop_seconds(fn, iters: int) -> float:
    t0 = time.perf_counter()
    for _ in range(iters):
        fn()
    return (time.perf_counter() - t0) / iters


def _median_times(fns: dict, target_s: float, repeats: int) -> dict:
    """Median seconds per call of each function; iteration counts sized to ~target_s per repeat."""
    iters = {}
    for name, fn in fns.items():
        fn()  # warm-up
        once = max(_loop_seconds(fn, 2), 1e-7)
        iters[name] = max(1, int(target_s / once))
    samples = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            samples[name].append(_loop_seconds(fn, iters[name]))
    return {name: statistics.median(v) for name, v in samples.items()}


def run(quick: bool = False, batches: tuple[int, ...] | None = None) -> list[dict]:
    """Rows ``{B, ours_us, pk_us, ratio, pk_fused_us, ratio_fused, max_abs_diff}``.

    ``quick``: batches ``(1, 100, 1000)`` and one short repeat (seconds, for the test suite);
    otherwise ``(1, 100, 10000)`` with 7 repeats of ~0.25 s each.
    """
    if batches is None:
        batches = (1, 100, 1000) if quick else (1, 100, 10_000)
    path = robots.urdf_path("panda")
    ours = CompiledChain.from_urdf(path, END_LINK)
    chain = pk.build_serial_chain_from_urdf(path.read_bytes(), END_LINK).to(dtype=torch.float64)
    gen = torch.Generator().manual_seed(0)
    rows = []
    target_s, repeats = (0.005, 1) if quick else (0.25, 7)
    with torch.no_grad():
        for B in batches:
            q = (torch.rand(B, 7, generator=gen, dtype=torch.float64) * 2 - 1) * 2.5
            T, J = ours.fk_and_jacobian(q)
            Jp = chain.jacobian(q)
            Tp = chain.forward_kinematics(q).get_matrix()
            diff = max(float((T - Tp).abs().max()), float((J - Jp).abs().max()))
            if diff > 1e-5:
                raise RuntimeError(f"compiled chain and pytorch-kinematics disagree by {diff:.2e} at B={B}")
            times = _median_times(
                {
                    "ours": lambda: ours.fk_and_jacobian(q),
                    "pk": lambda: (chain.jacobian(q), chain.forward_kinematics(q)),
                    "pk_fused": lambda: chain.jacobian(q, ret_eef_pose=True),
                },
                target_s, repeats,
            )
            rows.append({
                "B": B,
                "ours_us": times["ours"] * 1e6,
                "pk_us": times["pk"] * 1e6,
                "ratio": times["pk"] / times["ours"],
                "pk_fused_us": times["pk_fused"] * 1e6,
                "ratio_fused": times["pk_fused"] / times["ours"],
                "max_abs_diff": diff,
            })
    return rows


def table(rows: list[dict]) -> str:
    """Markdown table of :func:`run` rows."""
    lines = [
        "| B | ours fk_and_jacobian (us) | pk jacobian()+FK (us) | ratio | pk jacobian(ret_eef_pose) (us) | ratio | max abs diff |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['B']} | {r['ours_us']:.1f} | {r['pk_us']:.1f} | {r['ratio']:.1f}x | "
            f"{r['pk_fused_us']:.1f} | {r['ratio_fused']:.1f}x | {r['max_abs_diff']:.1e} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short timing loops (a few seconds)")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch intra-op threads (default: torch's choice); 1 gives steadier numbers on a busy machine")
    args = parser.parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    print(f"Panda FK + geometric Jacobian, float64, CPU, torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(table(run(quick=args.quick)))


if __name__ == "__main__":
    main()
