"""The automatic allowed-collision matrix and the sphere-cover disk cache on third-party robots (issue 27).

``--mode acm``: per robot, a model built with ``srdf="acm"`` and the matrix computed afresh
(``AcmSettings(cache=False)``, 1000 samples): the build time, the matrix's own time, its method, its counts per
reason and each disabled non-adjacent pair with its collision share.
``--mode build``: per robot, the default build (``srdf="auto"``: the shipped SRDF, else the matrix, both caches
on) timed in this process; run it twice with the same ``TORCH_MANIFOLD_CACHE`` for the first and second process.

``--mode is_free``: per robot, ``is_free`` on 200 random configurations (least of 3) with the matrix decided by
the hulls alone (``AcmSettings(meshes=False)``) and by the meshes (the default): checked pairs, free share, ms.

One JSON line per robot. Usage: ``python benchmarks/bench_collision_caches.py --mode acm|build|is_free
[--robots ...]``
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import torch

from torch_manifold.collision import CollisionModel
from torch_manifold.collision.acm import AcmSettings, random_states

ROBOTS = ("baxter", "tiago", "pr2", "talos", "xarm7", "ur5", "kinova")


def _third_party():
    tests = Path(__file__).resolve().parents[1] / "tests"
    if str(tests) not in sys.path:
        sys.path.insert(0, str(tests))
    import _third_party  # type: ignore[import-not-found]

    return _third_party.ROBOTS


def _is_free(r) -> dict:
    out = {}
    for meshes in (False, True):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = CollisionModel.from_urdf(r.urdf_path, end_link=r.end, base_link=r.base, srdf="acm",
                                             acm=AcmSettings(meshes=meshes))
        q = random_states(model, 200, 42)
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            free = model.is_free(q)
            best = min(best, time.perf_counter() - t0)
        out["meshes" if meshes else "hulls"] = {"pairs": len(model.self_pairs), "free": float(free.double().mean()),
                                                "ms_per_config": round(1e3 * best / len(q), 3)}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", choices=("acm", "build", "is_free"), default="acm")
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    table = _third_party()
    for name in args.robots:
        r = table[name]
        if args.mode == "is_free":
            print(json.dumps({"robot": name, "mode": "is_free", **_is_free(r)}), flush=True)
            continue
        kwargs = {"srdf": "acm", "acm": AcmSettings(cache=False)} if args.mode == "acm" else {}
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = CollisionModel.from_urdf(r.urdf_path, end_link=r.end, base_link=r.base, **kwargs)
        row = {"robot": name, "mode": args.mode, "build_s": round(time.perf_counter() - t0, 2)}
        acm = model.acm
        if acm is not None:
            row.update({"acm_s": round(acm.seconds, 2), "acm_cached": acm.cached, "method": acm.method,
                        "pairs_checked": acm.pairs_checked, "counts": acm.counts(),
                        "disabled": {f"{a} - {b}": [why, acm.shares.get((a, b))] for a, b, why in acm.disabled()
                                     if why != "Adjacent"}})
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
