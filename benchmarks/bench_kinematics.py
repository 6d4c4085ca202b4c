"""Kinematics of the Panda (float64, CPU, no autograd), every alternative measured in the same run.

Table ``fk``: FK + geometric Jacobian, our compiled chain (``CompiledChain.fk_and_jacobian``) against
pytorch-kinematics (``chain.jacobian(q)`` plus ``chain.forward_kinematics(q)``, what a sampler needs
per step, and its fused ``jacobian(q, ret_eef_pose=True)``); the results are checked to agree first
(pk origins are float32-exact).

Table ``linearize``: the pose task's residual + Jacobian (``ChainTask.linearize``, what solvers and
samplers call once per iteration) by each backend, beside the kinematics alone:

* ``torch``: the batched torch path (``backend="torch"``, the reference);
* ``pinocchio``: the small-batch path (``backend="pinocchio"``: pinocchio FK + frame Jacobian per row,
  the task error in Python floats), forced at every batch size;
* ``auto``: what ``ChainTask`` does by default (pinocchio row by row below ``BATCHED_ERROR_ROWS``, array
  kinematics with the error on arrays up to ``PINOCCHIO_MAX_BATCH``, then torch);
* ``public``: the validated ``residual_and_jacobian`` with ``auto`` (shape, finiteness and target
  checks included);
* ``numpy kernel``: ``ChainTask.numpy_kernel()``, the same on numpy arrays (what the samplers' numpy
  loops call: no torch tensors on the way);
* ``pin FK+J``: pinocchio alone, ``computeFrameJacobian`` + the frame placement per row, on a model
  of the same URDF reduced to the arm (the floor any pinocchio-based path pays);
* ``numpy FK+J``: :class:`~torch_manifold.kinematics.numpy_chain.NumpyChain`, the batched numpy twin of the
  compiled chain (same algebra, numpy ops instead of torch ops) that the array path uses;
* ``arrays numpy`` / ``arrays numba``: the array kernel's residual + Jacobian (what ``numpy kernel`` runs for
  the pose kind from ``BATCHED_ERROR_ROWS`` on, or at every size with numba) on numpy alone
  (``ArrayLinearize.numpy_rows``) and as its compiled twin (:mod:`torch_manifold.tasks.fused_kernel`, when
  numba is installed), and ``numba FK+J``, that twin's kinematics alone.

Table ``planar``: the 3-link planar arm's ``PlanarArm.linearize``, torch path against the numpy
small-batch kernel (``auto``), and the numpy kernel alone.

Each cell is the median of several repeats of a timed loop, the alternatives alternating within a
repeat so that load on the machine hits them alike; one torch thread, timed by this process's CPU
time (see ``_clock``: on a shared machine other processes' load then does not inflate the figures).

Usage: ``python benchmarks/bench_kinematics.py [--quick] [--threads N]``
"""
from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
import torch

from torch_manifold import PlanarArm, robots
from torch_manifold.kinematics import CompiledChain, NumpyChain
from torch_manifold.kinematics.pinocchio_chain import pinocchio_available
from torch_manifold.tasks.array_kernel import ArrayLinearize
from torch_manifold.tasks.end_error_numpy import NumpyEndError
from torch_manifold.tasks.fused_kernel import FusedLinearize, numba_available
from torch_manifold.tasks.planar import PLANAR_MAX_BATCH
from torch_manifold.tasks.small_batch import BATCHED_ERROR_ROWS, PINOCCHIO_MAX_BATCH

END_LINK = "panda_link8"


def _clock():
    """CPU time of this process with one torch thread (other processes' load on a shared machine does not
    count; the work is single-threaded, so it equals the wall time of a quiet machine), else wall time."""
    return time.process_time if torch.get_num_threads() == 1 else time.perf_counter


def _loop_seconds(fn, iters: int) -> float:
    clock = _clock()
    t0 = clock()
    for _ in range(iters):
        fn()
    return (clock() - t0) / iters


def _median_times(fns: dict, target_s: float, repeats: int) -> dict:
    """Median seconds per call of each function; iteration counts sized to ~target_s per repeat."""
    iters = {}
    for name, fn in fns.items():
        fn()  # warm-up
        once = max(_loop_seconds(fn, 2), 1e-7)
        iters[name] = max(1, int(target_s / once))
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            samples[name].append(_loop_seconds(fn, iters[name]))
    return {name: statistics.median(v) for name, v in samples.items()}


def _settings(quick: bool) -> tuple[float, int]:
    return (0.005, 1) if quick else (0.25, 7)


# ---------------------------------------------------------------------------- fk: ours vs pytorch-kinematics
def fk_rows(quick: bool, batches: tuple[int, ...]) -> list[dict]:
    """Rows ``{table: "fk", B, ours_us, pk_us, ratio, pk_fused_us, ratio_fused, max_abs_diff}``."""
    import pytorch_kinematics as pk

    path = robots.urdf_path("panda")
    ours = CompiledChain.from_urdf(path, END_LINK)
    chain = pk.build_serial_chain_from_urdf(path.read_bytes(), END_LINK).to(dtype=torch.float64)
    gen = torch.Generator().manual_seed(0)
    rows = []
    for B in batches:
        q = (torch.rand(B, 7, generator=gen, dtype=torch.float64) * 2 - 1) * 2.5
        T, J = ours.fk_and_jacobian(q)
        diff = max(float((T - chain.forward_kinematics(q).get_matrix()).abs().max()),
                   float((J - chain.jacobian(q)).abs().max()))
        if diff > 1e-5:
            raise RuntimeError(f"compiled chain and pytorch-kinematics disagree by {diff:.2e} at B={B}")
        times = _median_times({
            "ours": lambda q=q: ours.fk_and_jacobian(q),
            "pk": lambda q=q: (chain.jacobian(q), chain.forward_kinematics(q)),
            "pk_fused": lambda q=q: chain.jacobian(q, ret_eef_pose=True),
        }, *_settings(quick))
        rows.append({"table": "fk", "B": B, "ours_us": times["ours"] * 1e6, "pk_us": times["pk"] * 1e6,
                     "ratio": times["pk"] / times["ours"], "pk_fused_us": times["pk_fused"] * 1e6,
                     "ratio_fused": times["pk_fused"] / times["ours"], "max_abs_diff": diff})
    return rows


# ---------------------------------------------------------------------------- linearize: backends side by side
def _pinocchio_alone():
    """``B -> (q -> None)``: pinocchio's FK + frame Jacobian per row on the Panda reduced to the arm."""
    import pinocchio as pin

    full = pin.buildModelFromXML(robots.urdf_path("panda").read_text())
    fingers = [full.getJointId(name) for name in ("panda_finger_joint1", "panda_finger_joint2")]
    model = pin.buildReducedModel(full, fingers, pin.neutral(full))
    data, frame = model.createData(), model.getFrameId(END_LINK)
    placements, world = data.oMf, pin.LOCAL_WORLD_ALIGNED

    def run(q: np.ndarray) -> None:
        for row in q:
            pin.computeFrameJacobian(model, data, row, frame, world)
            placements[frame].homogeneous  # noqa: B018 (read the pose, as the fast path does)

    return run


def linearize_rows(quick: bool, batches: tuple[int, ...]) -> list[dict]:
    """Rows ``{table: "linearize", B, torch_us, pinocchio_us, auto_us, public_us, numpy_kernel_us, pin_fk_jac_us,
    numpy_fk_jac_us, auto_backend, speedup, pin_ratio, public_pin_ratio, max_abs_diff}`` (``*_ratio``: time /
    pinocchio alone)."""
    if not pinocchio_available():
        return []
    torch_task = robots.load("panda", backend="torch")
    fast_task = robots.load("panda", backend="pinocchio")
    auto_task = robots.load("panda")
    pin_alone = _pinocchio_alone()
    array_kernel = auto_task.numpy_kernel()
    numpy_kernel = NumpyChain(torch_task.chain.spec).fk_and_jacobian
    target = auto_task.pose_target(torch.tensor([0.5, 0.0, 0.4]), torch.diag(torch.tensor([1.0, -1.0, -1.0])))
    checked = auto_task.check_target(target)
    checked_np = checked.numpy()
    error = NumpyEndError("pose", range(6), (0.0, 0.0, 1.0))
    plain = ArrayLinearize(torch_task.chain.spec, error, torch_task.chain.fk_and_jacobian)
    compiled = FusedLinearize(torch_task.chain.spec, error) if numba_available() else None
    prepared = plain.prepared(checked_np)
    gen = torch.Generator().manual_seed(1)
    rows = []
    for B in batches:
        q = (torch.rand(B, 7, generator=gen, dtype=torch.float64) * 2 - 1) * 2.5
        q_np = q.numpy()
        r, J = fast_task.linearize(q, checked)
        r_ref, J_ref = torch_task.linearize(q, checked)
        T_np, J_np = numpy_kernel(q_np)
        T_ref, Jg_ref = torch_task.chain.fk_and_jacobian(q)
        diff = max(float((r - r_ref).abs().max()), float((J - J_ref).abs().max()),
                   float(np.abs(T_np - T_ref.numpy()).max()), float(np.abs(J_np - Jg_ref.numpy()).max()))
        if compiled is not None:
            diff = max(diff, *(float(np.abs(a - b).max()) for a, b in zip(compiled.rows(q_np, prepared),
                                                                            plain.numpy_rows(q_np, prepared))))
        if diff > 1e-9:
            raise RuntimeError(f"the kinematics backends disagree by {diff:.2e} at B={B}")
        extra = {} if compiled is None else {"fused": lambda q_np=q_np: compiled.rows(q_np, prepared),
                                             "fused_fk": lambda q_np=q_np: compiled.fk_and_jacobian(q_np)}
        times = _median_times({
            "torch": lambda q=q: torch_task.linearize(q, checked),
            "pinocchio": lambda q=q: fast_task.linearize(q, checked),
            "auto": lambda q=q: auto_task.linearize(q, checked),
            "public": lambda q=q: auto_task.residual_and_jacobian(q, target),
            "array": lambda q_np=q_np: array_kernel(q_np, checked_np),
            "pin": lambda q_np=q_np: pin_alone(q_np),
            "numpy": lambda q_np=q_np: numpy_kernel(q_np),
            "plain": lambda q_np=q_np: plain.numpy_rows(q_np, prepared),
            **extra,
        }, *_settings(quick))
        us = {name: t * 1e6 for name, t in times.items()}
        rows.append({"table": "linearize", "B": B, "torch_us": us["torch"], "pinocchio_us": us["pinocchio"],
                     "auto_us": us["auto"], "public_us": us["public"], "numpy_kernel_us": us["array"],
                     "pin_fk_jac_us": us["pin"],
                     "numpy_fk_jac_us": us["numpy"], "auto_backend": auto_task.backend_for(q, checked),
                     "speedup": us["torch"] / us["auto"], "pin_ratio": us["auto"] / us["pin"],
                     "public_pin_ratio": us["public"] / us["pin"], "max_abs_diff": diff,
                     "arrays_numpy_us": us["plain"], "arrays_numba_us": us.get("fused", math.nan),
                     "numba_fk_jac_us": us.get("fused_fk", math.nan)})
    return rows


def planar_rows(quick: bool, batches: tuple[int, ...]) -> list[dict]:
    """Rows ``{table: "planar", B, torch_us, auto_us, numpy_kernel_us, speedup, max_abs_diff}`` of the 3-link
    arm's linearize."""
    fast, ref = PlanarArm((0.3, 0.25, 0.2)), PlanarArm((0.3, 0.25, 0.2), backend="torch")
    target = fast.check_target(torch.tensor([0.3, 0.4]))
    array_kernel, target_np = fast.numpy_kernel(), target.numpy()
    gen = torch.Generator().manual_seed(2)
    rows = []
    for B in batches:
        q = (torch.rand(B, 3, generator=gen, dtype=torch.float64) * 2 - 1) * 3
        diff = max(float((a - b).abs().max()) for a, b in zip(fast.linearize(q, target), ref.linearize(q, target)))
        q_np = q.numpy()
        times = _median_times({"torch": lambda q=q: ref.linearize(q, target),
                               "auto": lambda q=q: fast.linearize(q, target),
                               "array": lambda q_np=q_np: array_kernel(q_np, target_np)}, *_settings(quick))
        rows.append({"table": "planar", "B": B, "torch_us": times["torch"] * 1e6, "auto_us": times["auto"] * 1e6,
                     "numpy_kernel_us": times["array"] * 1e6, "speedup": times["torch"] / times["auto"],
                     "max_abs_diff": diff})
    return rows


def run(quick: bool = False, batches: tuple[int, ...] | None = None,
        small_batches: tuple[int, ...] | None = None) -> list[dict]:
    """Rows of the three tables (key ``table``: ``fk``, ``linearize``, ``planar``).

    ``batches`` (table ``fk``): default ``(1, 100, 1000)`` quick, ``(1, 100, 10000)`` full.
    ``small_batches`` (tables ``linearize`` and ``planar``): default ``(1, 8, 64, 1000)`` quick,
    ``(1, 2, 4, 8, 16, 32, 64, 128, 10000)`` full. ``quick``: one short repeat (seconds, for the
    test suite); otherwise 7 repeats of ~0.25 s. Without pinocchio the ``linearize`` table is empty.
    """
    if batches is None:
        batches = (1, 100, 1000) if quick else (1, 100, 10_000)
    if small_batches is None:
        small_batches = (1, 8, 64, 1000) if quick else (1, 2, 4, 8, 16, 32, 64, 128, 10_000)
    with torch.no_grad():
        return fk_rows(quick, batches) + linearize_rows(quick, small_batches) + planar_rows(quick, small_batches)


def table(rows: list[dict]) -> str:
    """Markdown tables of :func:`run` rows."""
    fk = [r for r in rows if r.get("table", "fk") == "fk"]
    lines = [
        "| B | ours fk_and_jacobian (us) | pk jacobian()+FK (us) | ratio | pk jacobian(ret_eef_pose) (us) | ratio "
        "| max abs diff |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [f"| {r['B']} | {r['ours_us']:.1f} | {r['pk_us']:.1f} | {r['ratio']:.1f}x | {r['pk_fused_us']:.1f} | "
              f"{r['ratio_fused']:.1f}x | {r['max_abs_diff']:.1e} |" for r in fk]
    lin = [r for r in rows if r.get("table") == "linearize"]
    if lin:
        lines += ["", f"Pose task residual + Jacobian by backend (auto: the pinocchio backend up to B = "
                  f"{PINOCCHIO_MAX_BATCH}, pinocchio row by row below B = {BATCHED_ERROR_ROWS}, array kinematics from "
                  "there); us per call; ratios: torch / auto and auto (or public) / pinocchio alone.", "",
                  "| B | torch linearize | pinocchio linearize | auto linearize | auto backend "
                  "| public residual_and_jacobian | numpy kernel | pinocchio FK+J alone | numpy FK+J | arrays numpy "
                  "| arrays numba | numba FK+J | torch / auto | auto / pin | public / pin | max abs diff |",
                  "|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        lines += [f"| {r['B']} | {r['torch_us']:.1f} | {r['pinocchio_us']:.1f} | {r['auto_us']:.1f} "
                  f"| {r['auto_backend']} | {r['public_us']:.1f} | {r['numpy_kernel_us']:.1f} "
                  f"| {r['pin_fk_jac_us']:.1f} "
                  f"| {r['numpy_fk_jac_us']:.1f} | {r['arrays_numpy_us']:.1f} | {r['arrays_numba_us']:.1f} "
                  f"| {r['numba_fk_jac_us']:.1f} | {r['speedup']:.1f}x | {r['pin_ratio']:.1f}x "
                  f"| {r['public_pin_ratio']:.1f}x | {r['max_abs_diff']:.1e} |" for r in lin]
    planar = [r for r in rows if r.get("table") == "planar"]
    if planar:
        lines += ["", f"3-link planar arm linearize (auto: numpy kernel up to B = {PLANAR_MAX_BATCH}); us per call.",
                  "", "| B | torch | auto | numpy kernel | torch / auto | max abs diff |",
                  "|---:|---:|---:|---:|---:|---:|"]
        lines += [f"| {r['B']} | {r['torch_us']:.1f} | {r['auto_us']:.1f} | {r['numpy_kernel_us']:.1f} "
                  f"| {r['speedup']:.1f}x | {r['max_abs_diff']:.1e} |" for r in planar]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short timing loops (a few seconds)")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch intra-op threads (default 1: steadier on a busy machine)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"Panda kinematics, float64, CPU, torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(table(run(quick=args.quick)))


if __name__ == "__main__":
    main()
