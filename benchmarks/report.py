"""The reproduction report: every table of the paper beside ours, with peers, in ``RESULTS.md``.

``python -m benchmarks [--quick] [--out PATH]`` runs every benchmark script of this folder once,
builds the paper-vs-ours tables (paper value, ours, ratio ours / paper) from their rows and writes
them, followed by each script's own detailed tables, to ``benchmarks/RESULTS.md`` (``--quick``
writes ``RESULTS-quick.md`` unless ``--out`` is given). Times are medians of repeated runs inside
each script (``--quick``: one run, small sizes; for CI, not for quoting).

Ratios: for times, ``ours / paper`` below 1 means we are faster (different machines: the paper's
is not stated, ours is printed in the header); for counts and coverage, near 1 means reproduced.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import io
import os
import platform
import statistics
import sys
import time
import traceback
from pathlib import Path

import torch

from benchmarks import (
    bench_atlas,
    bench_collision,
    bench_collision_third_party,
    bench_families,
    bench_gp,
    bench_kinematics,
    bench_peers,
    bench_planning,
    bench_projection,
    bench_redundancy,
    bench_sampling,
    bench_speed,
)
from benchmarks.paper import IN_TEXT, TABLE_I, TABLE_II, TABLE_III

HERE = Path(__file__).resolve().parent


# ---------------------------------------------------------------------------- formatting helpers
def _f(x, spec: str = ".3g") -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        if x != x:
            return "nan"
        return format(x, spec)
    return str(x)


def _ratio(ours, paper) -> str:
    try:
        return f"{float(ours) / float(paper):.2f}"
    except (TypeError, ValueError, ZeroDivisionError):
        return "-"


def _md(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_f(c) if not isinstance(c, str) else c for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), cpu)
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{cpu}, {os.cpu_count()} logical CPUs, Python {platform.python_version()}, torch {torch.__version__}, "
            f"load average {load:.1f} at the start")


# ---------------------------------------------------------------------------- our own small measurements
def _gp_fit_ms(task, target, q0, periodic, repeats: int) -> tuple[int, float]:
    """Table II's GP construction: exact fit on the Newton samples at beta = 0.5 (median ms)."""
    from torch_manifold import ManifoldGP, sample_manifold

    s = sample_manifold(task, target, step=0.5, q0=q0, periodic=periodic, seed=0)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        ManifoldGP.fit(s)
        times.append(time.perf_counter() - t0)
    return len(s), 1e3 * statistics.median(times)


def _table_ii_gp(quick: bool) -> dict:
    from torch_manifold import PlanarArm, robots

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        reps = 3 if quick else 21
        planar = PlanarArm(bench_sampling.PLANAR_LINKS)
        panda = robots.load("panda")
        q_panda = torch.tensor(bench_sampling.PANDA_Q, dtype=torch.float64)
        return {
            "planar3": _gp_fit_ms(planar, torch.tensor(bench_sampling.PLANAR_TARGET, dtype=torch.float64), None, None, reps),
            "panda": _gp_fit_ms(panda, panda(q_panda), q_panda, True, reps),
        }
    finally:
        torch.set_num_threads(threads)


# ---------------------------------------------------------------------------- paper-vs-ours tables
def table_i(rows: list[dict]) -> str:
    out = []
    for r in (r for r in rows if r.get("table") == "I"):
        key = (r["method"], r["param"])
        p = TABLE_I.get(key, {})
        out.append([r["method"], r["param"], p.get("time_ms"), r["time_ms"], _ratio(r["time_ms"], p.get("time_ms")),
                    p.get("coverage"), r["coverage_005"], _ratio(r["coverage_005"], p.get("coverage")),
                    _f(p.get("residual"), ".1e"), _f(r["residual"], ".1e"), p.get("count"), r["count"]])
    return _md(["method", "beta / n", "paper ms", "ours ms", "ratio", "paper coverage", "ours coverage (eps 0.05)", "ratio",
                "paper residual", "ours residual", "paper count", "ours count"], out)


def table_ii(rows: list[dict], gp: dict) -> str:
    out = []
    for r in (r for r in rows if r.get("table") == "II"):
        if "max_components" in str(r.get("settings", "")):
            continue
        p = TABLE_II[r["robot"]]
        n_gp, gp_ms = gp.get(r["robot"], (None, None))
        out.append([r["robot"], r["task"], p["samples"], r["samples"], p["sampling_ms"], r["time_ms"],
                    _ratio(r["time_ms"], p["sampling_ms"]), p["gp_ms"], gp_ms, _ratio(gp_ms, p["gp_ms"])])
    return _md(["robot", "task", "paper samples", "ours samples", "paper sampling ms", "ours sampling ms", "ratio",
                "paper GP ms", "ours GP ms", "ratio"], out)


def table_iii(sampling_rows: list[dict], family_rows: list[dict]) -> str:
    fam = {r["task"]: r for r in family_rows}
    out = []
    for r in (r for r in sampling_rows if r.get("table") == "III"):
        p, g = TABLE_III[r["task"]], fam.get(r["task"], {})
        out.append([r["task"], p["samples"], r["samples"], p["sampling_s"], r["time_s"], _ratio(r["time_s"], p["sampling_s"]),
                    p["gp_s"], g.get("gp_exact_s"), g.get("gp_sparse_s"), _ratio(g.get("gp_sparse_s"), p["gp_s"]),
                    _f(p["rmse_m"], ".2e"), _f(g.get("rmse_recovered_m"), ".2e"), _f(g.get("rmse_samples_m"), ".2e")])
    return _md(["task", "paper samples", "ours samples", "paper sampling s", "ours sampling s", "ratio", "paper GP s",
                "ours GP exact s", "ours GP sparse s", "ratio (sparse)", "paper RMSE m", "ours RMSE m (recovered)",
                "ours RMSE m (samples)"], out)


def in_text(gp_rows: list[dict], proj_rows: list[dict], ode_rows: list[dict]) -> str:
    out = []
    acc = [r for r in gp_rows if r.get("table") == "accuracy"]
    key = next((k for r in acc for k in r if k.startswith("rmse d<")), None)
    for r in acc:
        if key is not None:
            out.append([f"distance RMSE, 3-DoF arm ({r.get('kernel')}, {r.get('distance')} distance, {key[5:]})",
                        _f(IN_TEXT["distance_rmse"], ".2e"), _f(r[key], ".2e"), _ratio(r[key], IN_TEXT["distance_rmse"])])
    for r in (r for r in gp_rows if r.get("table") == "latency"):
        out.append([f"one field query (value, distance, gradient), single (n,) call: {r.get('case')}", IN_TEXT["projection_ms"],
                    _f(r.get("ms")), _ratio(r.get("ms"), IN_TEXT["projection_ms"])])
    for r in (r for r in proj_rows if r.get("table") == "latency"):
        if r.get("op") in ("gp.query", "projection_step field (paper)", "projection_step mean_shift"):
            out.append([f"one projection, B = 1: {r['op']} ({r['robot']}, N = {r['samples N']})", IN_TEXT["projection_ms"],
                        _f(r["B=1 ms"]), _ratio(r["B=1 ms"], IN_TEXT["projection_ms"])])
            per = next((1e3 / v for k, v in r.items() if k == "throughput /s"), None)
            if per is not None:
                out.append([f"  per configuration in a batch ({r['op']}, {r['robot']})", IN_TEXT["projection_ms"],
                            _f(per, ".2g"), _ratio(per, IN_TEXT["projection_ms"])])
    for robot in dict.fromkeys(r["robot"] for r in ode_rows):
        for method in dict.fromkeys(r["method"] for r in ode_rows if r["robot"] == robot):
            ok = [r["step"] for r in ode_rows if r["robot"] == robot and r["method"] == method
                  and r["closed"] and r["max_residual"] <= 1e-4]
            out.append([f"largest step that closes the loop with residual <= 1e-4 ({robot}, {method})",
                        IN_TEXT["ode_step"] if method.startswith("ODE") else "1.0 - 0.1", _f(max(ok) if ok else None), "-"])
    return _md(["figure", "paper", "ours", "ratio"], out)


# ---------------------------------------------------------------------------- driver
_HEADLINES = (
    ("speed", "## Sampling at the arithmetic limit",
     "One manifold per call, one torch thread: the fast path (numpy loops, native kinematics where the task "
     "has them; with numba, the kinematics, task error and damped steps compiled) and the general torch path, beside the seed's time and batched random IK on the same kernels "
     "at the same sample count; then the k-D runs with their time and peak memory (fresh processes)."),
    ("collision", "## Collision model against Drake",
     "Sphere cover of the URDF collision geometry against Drake's exact signed distances on random "
     "configurations and obstacles: no configuration the model calls free may be in collision (unsafe = 0)."),
    ("collision_third_party", "## Collision on third-party robots: spheres and the exact narrow phase",
     "example-robot-data robots with the SRDF their package ships and with the automatic allowed-collision "
     "matrix: random configurations free by the model against exact distances on every pair it checks, by the "
     "hulls and by the triangle meshes themselves (unsafe must be 0; over-conservative at most 5 %), spheres alone, "
     "the narrow phase on the hulls alone, and the default narrow phase (hulls, then meshes)."),
    ("planning", "## Planning against Drake",
     "Randomised Panda problems with obstacles placed to block the direct route; every path validated by "
     "code independent of the planners (Drake signed distance, dense residual checks between waypoints)."),
    ("redundancy", "## Redundancy resolution",
     "The best configuration by a criterion on random gripper-down Panda poses (a quarter with an obstacle): ours "
     "(trace every component, refine the local maxima) against a dense refined trace, random restarts of our solver "
     "at our time and ten times it, and Drake's InverseKinematics with the criterion as a cost; Table III's line in "
     "one call."),
    ("atlas", "## Workspace atlas",
     "build_atlas on the Panda's flange pose task at Reuleaux's default resolution (0.08 m), 50 orientations: random "
     "in-reach voxels built in-process, with a 2-process pool and on a 2-CPU Ray cluster (stores compared), poses per "
     "second, thread CPU per pose, memory per worker, lookup time, and the whole map extrapolated."),
)
_HEADLINE_NAMES = {name for name, _, _ in _HEADLINES}

SCRIPTS = {
    "kinematics": (bench_kinematics, lambda rows: bench_kinematics.table(rows)),
    "sampling": (bench_sampling, None),
    "families": (bench_families, lambda rows: bench_families.table(rows)),
    "gp": (bench_gp, lambda rows: bench_gp.table(rows)),
    "projection": (bench_projection, None),
    "peers": (bench_peers, lambda rows: bench_peers.table(rows)),
    "speed": (bench_speed, lambda rows: bench_speed.tables(rows)),
    "collision": (bench_collision, lambda rows: bench_collision.tables(rows)),
    "collision_third_party": (bench_collision_third_party, lambda rows: bench_collision_third_party.table(rows)),
    "planning": (bench_planning, lambda rows: bench_planning.table(rows)),
    "redundancy": (bench_redundancy, lambda rows: bench_redundancy.table(rows)),
    "atlas": (bench_atlas, lambda rows: bench_atlas.report_table(rows)),
}


def _details(name: str, module, formatter, rows: list[dict]) -> str:
    if formatter is not None:
        return formatter(rows)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        if name == "sampling":
            bench_sampling.print_tables(rows)
        else:
            for tab in dict.fromkeys(r["table"] for r in rows):
                print(f"\n### {tab}\n")
                print(bench_projection._table([r for r in rows if r["table"] == tab]))
    return buf.getvalue().strip()


def build(quick: bool = False, only: tuple[str, ...] | None = None, log=print) -> tuple[str, dict[str, list[dict]]]:
    """Run the scripts and return the report's markdown and every script's rows."""
    results: dict[str, list[dict]] = {}
    details, errors, seconds = {}, {}, {}
    for name, (module, formatter) in SCRIPTS.items():
        if only and name not in only:
            continue
        log(f"[report] {name} ...")
        t0 = time.perf_counter()
        try:
            results[name] = module.run(quick=quick)
            details[name] = _details(name, module, formatter, results[name])
        except Exception:  # a failing script is reported, the others still run
            errors[name] = traceback.format_exc()
            results[name] = []
        seconds[name] = time.perf_counter() - t0
        log(f"[report] {name} done in {seconds[name]:.1f} s")
    gp_ii = _table_ii_gp(quick) if (not only or "sampling" in only) else {}
    mode = "quick (small sizes, single runs: for CI, not for quoting)" if quick else "full (medians of repeated runs)"
    parts = [
        "# torch-manifold: reproduction report",
        "",
        f"Generated by `python -m benchmarks{' --quick' if quick else ''}` on {_dt.datetime.now().strftime('%Y-%m-%d %H:%M')}"
        f" ({mode}).",
        "",
        f"Machine: {_machine()}. Benchmarks run with one torch thread unless a table says otherwise.",
        "",
        "Ratios are ours / paper. For times below 1 means faster than the paper's (unstated) machine;",
        "for counts and coverage near 1 means reproduced.",
        "",
    ]
    if results.get("sampling"):
        parts += ["## Table I - sampling methods, 3-DoF planar arm", "", table_i(results["sampling"]), "",
                  "Coverage: the paper's numbers match an eps = 0.05 neighbourhood (N x 4/3 pi 0.05^3), not the",
                  "0.5 its text states; the sampling details below give both.", "",
                  "## Table II - Newton sampling (beta = 0.5) and GP construction", "",
                  table_ii(results["sampling"], gp_ii), ""]
    if results.get("sampling") or results.get("families"):
        parts += ["## Table III - Panda task families (pointing down)", "",
                  table_iii(results.get("sampling", []), results.get("families", [])), "",
                  "RMSE, our reading: task-space position error (m) of configurations recovered from the model",
                  "(samples moved off the manifold, then projected by the field only); `samples` is the RMSE of the",
                  "samples' own residual. See `bench_families.py`.", ""]
    if results.get("gp") or results.get("projection") or results.get("peers"):
        parts += ["## Figures in the text", "",
                  in_text(results.get("gp", []), results.get("projection", []), results.get("peers", [])), ""]
    for name, heading, note in _HEADLINES:
        if results.get(name):
            parts += [heading, "", note, "", details[name], ""]
    parts += ["## Details and peers", ""]
    titles = {
        "kinematics": "Kinematics: ours vs pytorch-kinematics (Panda FK + Jacobian)",
        "sampling": "Sampling (Tables I-III, all columns; random IK batched and sequential)",
        "families": "Task families: GP construction (exact dense vs sparse) and RMSE",
        "gp": "Implicit model: construction (exact dense reference vs scalable), throughput, latency, accuracy",
        "projection": "Projection vs IK from scratch (ours and pytorch-kinematics' PseudoInverseIK)",
        "peers": "ODE null-space tracer (no projection) vs our projected traversal",
        "speed": "Sampling speed: fast and general paths, the seed, random IK on the same kernels, k-D runs",
        "collision": "Collision model: conservativeness and distance error against Drake, throughput",
        "collision_third_party": "Collision on third-party robots: spheres alone and with the narrow phase",
        "planning": "Planning: ours against Drake on randomised Panda problems",
        "redundancy": "Redundancy resolution: ours against the truth, random restarts and Drake IK with a cost",
        "atlas": "Workspace atlas: poses per second by engine, memory, the map at Reuleaux's defaults",
    }
    for name in results:
        if name in _HEADLINE_NAMES:  # shown in full above
            parts += [f"### {titles[name]}", "", f"_{seconds[name]:.1f} s; tables above_", ""]
            continue
        parts += [f"### {titles[name]}", "", f"_{seconds[name]:.1f} s_", ""]
        parts += [details[name] if name in details else f"**failed**:\n\n```\n{errors[name]}\n```", ""]
    return "\n".join(parts), results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, single runs (CI)")
    parser.add_argument("--out", default=None, help="output path (default benchmarks/RESULTS.md, or RESULTS-quick.md)")
    parser.add_argument("--only", default="", help="comma-separated subset of " + ",".join(SCRIPTS))
    args = parser.parse_args(argv)
    only = tuple(s for s in args.only.split(",") if s) or None
    t0 = time.perf_counter()
    text, results = build(args.quick, only, log=lambda m: print(m, file=sys.stderr, flush=True))
    out = Path(args.out) if args.out else HERE / ("RESULTS-quick.md" if args.quick else "RESULTS.md")
    out.write_text(text + f"\n_Total: {time.perf_counter() - t0:.0f} s._\n")
    print(text)
    print(f"\nwrote {out}", file=sys.stderr)
    return 1 if any(not rows for rows in results.values()) else 0


if __name__ == "__main__":
    raise SystemExit(main())
