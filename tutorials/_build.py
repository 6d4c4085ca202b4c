"""Build the tutorial notebooks from the cell sources below, executed so they keep their figures.

    python tutorials/_build.py            # full settings, writes tutorials/*.ipynb with outputs
    python tutorials/_build.py 02 04      # only some notebooks
    TM_TUTORIAL_QUICK=1 python tutorials/_build.py --out /tmp/nb   # the small settings the tests use

Each notebook is a list of cells: strings starting with ``"md:"`` are Markdown, the rest code.
The notebooks read ``TM_TUTORIAL_QUICK=1`` to pick small settings, and each ends with an
``assert`` on a real quantity (residuals, distance error), so running them is a test.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

SETUP = '''%matplotlib inline
import math, os, time
import torch
from torch_manifold import robots, viz
QUICK = os.environ.get("TM_TUTORIAL_QUICK") == "1"  # small settings for the test suite
torch.manual_seed(0)'''

TABLE = '''def table(rows, header):
    """Print rows (tuples) under a header as an aligned text table."""
    cells = [header] + [[f"{v:.3g}" if isinstance(v, float) else str(v) for v in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    for k, r in enumerate(cells):
        print("  ".join(c.rjust(w) for c, w in zip(r, widths)))
        if k == 0:
            print("  ".join("-" * w for w in widths))'''

NOTEBOOKS: dict[str, list[str]] = {}

# ---------------------------------------------------------------------------------------------- 01
NOTEBOOKS["01_planar_arm.ipynb"] = [
    """md:# 01 - The planar 3-link arm: sampling a manifold and the fields it induces

A three-link planar arm has three joint angles but its tip position has only two coordinates, so
every reachable tip target is met by a whole **curve** of configurations: its self-motion
manifold. This notebook samples that curve three ways (the paper's Table I and Fig. 3), fits the
GP implicit surface to the samples and draws the field, its level set and the distance field it
induces (Fig. 4), and finishes with the 2-D manifold of an x-only task (Fig. 5).""",
    SETUP,
    TABLE,
    """task = robots.load("planar3")          # link lengths 0.3, 0.25, 0.2 m; all joints wrap at +-pi
target = torch.tensor([0.35, 0.25], dtype=torch.float64)
print(task, "target", target.tolist())""",
    """md:## Three ways to sample the manifold (Table I)

*Newton* walks along the null space of the Jacobian with step `beta` and projects back onto the
manifold after every step; *zigzag* overshoots the manifold on purpose and stops correcting as soon
as the correction direction flips; *random IK* solves the task from random seeds. The coverage volume counts grid
points near the samples (spacing 0.05); the residual says how far the samples are from the task.""",
    """from torch_manifold.sampling import coverage_volume, random_ik_samples, sample_manifold

steps = (1.5, 1.0, 0.5, 0.1)
counts = (15, 30, 150) if QUICK else (15, 30, 150, 300)
runs, rows = {}, []
for method in ("newton", "zigzag"):
    for beta in steps:
        s = sample_manifold(task, target, method=method, step=beta, seed=0)
        runs[method, beta] = s
        rows.append((method, beta, s.elapsed * 1e3, coverage_volume(s, eps=0.05), float(s.residual_norm.mean()), len(s)))
for n in counts:
    s = random_ik_samples(task, target, n, seed=0)
    runs["random", n] = s
    rows.append(("random IK", "-", s.elapsed * 1e3, coverage_volume(s, eps=0.05), float(s.residual_norm.mean()), len(s)))
table(rows, ["method", "beta", "time [ms]", "coverage V", "mean |r| [m]", "N"])""",
    """md:Small steps give more samples, more coverage and more time. Zigzag's samples sit further from the
manifold (it never converges on purpose); random IK pays a full solve per sample and leaves gaps.
(The paper's coverage numbers are reproduced with a neighbourhood of 0.05, see `coverage_volume`.)

## The samples in joint space (Fig. 3)""",
    """fig = viz.plot_sampling_comparison(
    [{"Newton": runs["newton", 0.1], "Zigzag": runs["zigzag", 0.1], "Random IK": runs["random", 150]},
     {"Newton": runs["newton", 1.0], "Zigzag": runs["zigzag", 1.0], "Random IK": runs["random", 15]}],
    titles=["beta = 0.1 vs 150 random IK", "beta = 1.0 vs 15 random IK"])
fig""",
    """md:The same manifold seen in the workspace: every configuration puts the tip on the target, the
colour runs along the curve.""",
    """fine = runs["newton", 0.1]
ordered = fine.q[viz.order_along_curve(fine.q)]
fig = viz.plot_planar_arm(task, ordered[:: max(1, len(ordered) // 14)], target=target,
                          title="self-motion of the planar arm")
fig""",
    """md:## The GP implicit surface and its fields (Fig. 4)

The GP is fitted with value 1 at every Newton sample (`beta = 0.5`, as in the paper). Its mean
`phi(q)` is close to 1 on the manifold and decays away from it; grid points with `phi > 0.995`
reconstruct the curve, and inverting the kernel turns `phi` into a distance `d(q)`.""",
    """from torch_manifold.gp import ManifoldGP

samples = runs["newton", 0.5]
t0 = time.perf_counter()
gp = ManifoldGP.fit(samples)
print(f"{len(samples)} samples, GP fitted in {(time.perf_counter() - t0) * 1e3:.2f} ms, lengthscale {gp.lengthscale:.3f}")
resolution = 32 if QUICK else 96          # the paper uses a 0.05 rad grid (126 points per axis)
threshold = 0.98 if QUICK else 0.995
grid = viz.field_grid(gp, (0, 1, 2), resolution=resolution)
fig = viz.plot_manifold_fields(grid, threshold=threshold, samples=samples)
fig""",
    """md:### How good is the distance?

Ground truth: a dense Newton sampling (`beta = 0.01`) and the wrapped Euclidean distance to its
nearest point. We compare at random configurations within 0.3 rad of the manifold, where the
kernel inversion is meant to be accurate.""",
    """dense = sample_manifold(task, target, step=0.02 if QUICK else 0.01, seed=0)
g = torch.Generator().manual_seed(1)
q = (torch.rand(4000 if QUICK else 20000, 3, generator=g, dtype=torch.float64) * 2 - 1) * math.pi
diff = torch.remainder(q[:, None] - dense.q[None] + math.pi, 2 * math.pi) - math.pi
d_true = diff.norm(dim=-1).min(-1).values
near = d_true < 0.3
rmse = float((gp.distance(q[near]) - d_true[near]).pow(2).mean().sqrt())
print(f"{int(near.sum())} test points, distance RMSE {rmse:.4f} rad (paper: 7.67e-3)")""",
    """md:## A 2-D manifold: the x-only task (Fig. 5)

Asking only for the tip's x coordinate (`x = 0.05`) leaves two redundant degrees of freedom: the
solution set is a surface in joint space. The sampler grows a frontier over the 2-D null space.""",
    """task_x = robots.load("planar3", components=("x",))
surface = sample_manifold(task_x, torch.tensor([0.05], dtype=torch.float64), step=0.8 if QUICK else 0.3, seed=0)
gp_x = ManifoldGP.fit(surface)
print(f"{len(surface)} samples in {surface.elapsed:.2f} s, max |r| {float(surface.residual_norm.max()):.1e}")
from matplotlib.figure import Figure
fig = Figure(figsize=(10, 4.4), layout="constrained")
viz.plot_samples(surface, color_by=surface.q[:, 0], color_label="$q_1$", ax=fig.add_subplot(1, 2, 1, projection="3d"), size=3,
                 title="2-D null-space manifold (colour: q1)")
viz.plot_distance_field(gp_x, (0, 1, 2), resolution=24 if QUICK else 40, ax=fig.add_subplot(1, 2, 2, projection="3d"),
                        title="distance field")
fig""",
    """md:## Checks""",
    """assert float(runs["newton", 0.5].residual_norm.max()) < 1e-5      # Newton samples solve the task
inside = grid.points[grid.phi.reshape(-1) > threshold]
err = (task(inside) - target).norm(dim=-1)
print(f"level-set points: {len(inside)}, task error mean {float(err.mean()):.3f} m")
assert len(inside) > 10 and float(err.mean()) < 0.05                  # the level set is the manifold
assert rmse < 0.1                                                       # the distance is locally right
assert float(surface.residual_norm.max()) < 1e-5""",
]

# ---------------------------------------------------------------------------------------------- 02
NOTEBOOKS["02_panda_pose.ipynb"] = [
    """md:# 02 - The Panda and a full pose target

The Franka Panda has 7 joints; fixing the flange's position *and* orientation (6 numbers) leaves
one redundant degree of freedom, so again the solutions form curves, now in a 7-D joint space and
cut into pieces by the joint limits. We sample them, compare the cost with the planar arm
(Table II), view the field in three chosen joints with the other four maximised out (Fig. 7 a-c),
and draw poses taken from the manifold (Fig. 6).""",
    SETUP,
    TABLE,
    """from torch_manifold.gp import ManifoldGP
from torch_manifold.sampling import sample_manifold

panda = robots.load("panda", kind="pose")           # flange panda_link8, residual: position + rotation
target = torch.tensor([0.5, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0], dtype=torch.float64)  # xyz, quaternion wxyz: pointing down
planar = robots.load("planar3")
rows = []
for name, task, tgt, kw in (("3 DoF arm", planar, torch.tensor([0.35, 0.25], dtype=torch.float64), {}),
                            ("7 DoF Panda", panda, target, dict(respect_limits=True, max_components=4))):
    s = sample_manifold(task, tgt, step=0.5, seed=0, **kw)
    t0 = time.perf_counter(); g = ManifoldGP.fit(s); t_fit = time.perf_counter() - t0
    rows.append((name, f"{task.m}-D", task.n - task.m, len(s), s.elapsed * 1e3, t_fit * 1e3))
table(rows, ["robot", "task", "redundant DoF", "samples", "sampling [ms]", "GP fit [ms]"])
samples, gp = s, g""",
    """md:Within the joint limits the Panda's self-motion is not one closed loop: the walk stops at a
limit in both directions, and random restarts find the other pieces (`component`).""",
    """joints = viz.pick_joints(samples.q)      # the three joints along which the manifold moves most
limits = [(float(panda.lower[j]), float(panda.upper[j])) for j in joints]
fig = viz.plot_samples(samples, joints=joints, limits=limits, title=f"{len(samples)} samples, {samples.n_components} pieces")
fig""",
    """md:## The 7-D field seen in three joints (Fig. 7 a-c)

For each grid point of the three chosen joints the other four take a set of candidate values (the
samples' own values plus random ones) and we keep the largest `phi`, the smallest distance.""",
    """grid = viz.field_grid(gp, joints, resolution=18 if QUICK else 40, limits=limits,
                      others=samples, n_random=16 if QUICK else 128, generator=torch.Generator().manual_seed(0))
fig = viz.plot_manifold_fields(grid, threshold=0.95, samples=samples)
fig""",
    """md:## Poses from the manifold (Fig. 6)

`manifold_solutions` projects random configurations with the field, keeps those that land on the
manifold, polishes them to exact solutions and returns a well-spread subset. All of them put the
flange at the same pose.""",
    """from torch_manifold.projection import manifold_solutions

sols = manifold_solutions(gp, 6, task=panda, target=target, generator=torch.Generator().manual_seed(0))
print(f"{sols.n_valid} of {sols.n_candidates} random starts reached the manifold; max residual {float(sols.residual_norm.max()):.1e}")
fig = viz.plot_robot(panda, sols.q, target=target[:3], title="six solutions of one pose target")
fig""",
    """md:For an interactive look, the same poses as a trimesh scene: `scene.export("poses.glb")` writes
a file any glTF viewer opens (or `scene.show()` in a desktop session).""",
    """scene = viz.robot_scene(panda, sols.q, target=target[:3])
print(scene)""",
    """md:## Checks""",
    """res = panda.residual(sols.q, target).norm(dim=-1)
print("residual of the solutions:", res.max().item())
assert len(sols) >= 3 and float(res.max()) < 1e-8
assert float(samples.residual_norm.max()) < 1e-5""",
]

# ---------------------------------------------------------------------------------------------- 03
NOTEBOOKS["03_projection_planning.ipynb"] = [
    """md:# 03 - Projection and planning with the field

Once fitted, the field answers "how far is the manifold and which way" in one kernel evaluation.
This notebook uses it three ways on the Panda pose task: a one-step projection of random
configurations, a path that follows the field to the manifold (the red lines of Fig. 7) and a
short trajectory optimised with a manifold cost, checked by executing it on the robot.""",
    SETUP,
    """from torch_manifold.gp import ManifoldGP
from torch_manifold.projection import path_to_manifold, project, refine_to_task
from torch_manifold.sampling import sample_manifold

panda = robots.load("panda", kind="pose")
target = torch.tensor([0.5, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0], dtype=torch.float64)
samples = sample_manifold(panda, target, step=0.5, seed=0, respect_limits=True, max_components=4)
gp = ManifoldGP.fit(samples)
g = torch.Generator().manual_seed(0)
q0 = panda.lower + (panda.upper - panda.lower) * torch.rand(128 if QUICK else 1024, 7, generator=g, dtype=torch.float64)""",
    """md:## One step

The step moves along the field's gradient by the field's own distance estimate: no iteration, no
Jacobian of the robot. Far from every sample the field is flat and the step cannot help; near the
manifold one step lands close to it.""",
    """t0 = time.perf_counter()
one = project(gp, q0, steps=1)
elapsed = time.perf_counter() - t0
r_before = panda.residual(q0, target).norm(dim=-1)
r_after = panda.residual(one.q, target).norm(dim=-1)
print(f"{len(q0)} configurations projected in {elapsed * 1e3:.2f} ms")
print(f"median task error: {float(r_before.median()):.3f} -> {float(r_after.median()):.3f}")
from matplotlib.figure import Figure
fig = Figure(figsize=(6, 3.2), layout="constrained")
ax = fig.add_subplot()
bins = torch.logspace(-4, 0.5, 40).numpy()
ax.hist(r_before.numpy(), bins=bins, alpha=0.6, label="random q")
ax.hist(r_after.numpy(), bins=bins, alpha=0.6, label="after one step")
ax.set_xscale("log"); ax.set_xlabel("task error |r| (position m + rotation rad)"); ax.legend()
fig""",
    """md:Adding a few field steps and an exact Gauss-Newton polish (`refine=True`) turns these into
solutions of the task:""",
    """full = project(gp, q0, steps=10, task=panda, target=target, refine=True)
print(f"success {float(full.converged.double().mean()) * 100:.1f} %, max residual {float(full.residual_norm[full.converged].max()):.1e}")""",
    """md:## A path to the manifold (Fig. 7)

`path_to_manifold` follows the field with bounded joint-space steps: the waypoints form a
joint-space motion from an arbitrary configuration onto the manifold.""",
    """start = q0[full.converged][:4]
paths = path_to_manifold(gp, start, step_size=0.1, max_steps=200)
print("steps per path:", paths.steps.tolist(), " final distance:", [f"{d:.1e}" for d in paths.distance.tolist()])
joints = viz.pick_joints(samples.q)
limits = [(float(panda.lower[j]), float(panda.upper[j])) for j in joints]
grid = viz.field_grid(gp, joints, resolution=16 if QUICK else 36, limits=limits, others=samples, n_random=16 if QUICK else 32)
fig = viz.plot_distance_field(grid, paths=paths.as_list(), title="paths to the manifold (red)")
fig""",
    """path = paths.path(0)
fig = viz.plot_robot(panda, path[torch.linspace(0, len(path) - 1, 5).round().long()], target=target[:3],
                     title="the robot along the first path (purple -> yellow)")
fig""",
    """md:## A trajectory optimised with a manifold cost

`optimize_trajectory` treats the waypoints as parameters of a torch optimiser (LBFGS) and
minimises the squared field distance of the last waypoint plus a smoothness term: a small
trajectory-optimisation problem in which the manifold is just a differentiable cost. Far from all
samples the field is flat (the distance saturates at its cap), so the starts here lie within a few
length-scales of the manifold.""",
    """from torch_manifold.integrations import optimize_trajectory

# the cost has a useful gradient where the field is informative: start a few length-scales away
g = torch.Generator().manual_seed(2)
start = samples.q[torch.randint(len(samples), (2,), generator=g)] + 0.6 * torch.randn(2, 7, generator=g, dtype=torch.float64)
print("start field distance:", [f"{d:.2f}" for d in gp.distance(start).tolist()])
opt = optimize_trajectory(gp, start, horizon=8, manifold_weight=100.0, smoothness_weight=1.0,
                          iterations=10 if QUICK else 30)
print("terminal field distance:", [f"{d:.2e}" for d in opt.terminal_distance.tolist()])
final = refine_to_task(panda, target, opt.trajectory[:, -1])
print("task error after an exact polish of the last waypoint:", [f"{r:.1e}" for r in final.residual_norm.tolist()])
traj = torch.cat([start[:, None], opt.trajectory], 1)
fig = viz.plot_distance_field(grid, paths=traj, title="optimised trajectories (red)")
fig""",
    """md:## Checks""",
    """assert float(r_after.median()) < 0.5 * float(r_before.median())     # one step helps
assert float(full.converged.double().mean()) > 0.5 and float(full.residual_norm[full.converged].max()) < 1e-8
assert bool((paths.distance < 1e-2).all())
assert float(opt.terminal_distance.max()) < 0.05 and float(final.residual_norm.max()) < 1e-8""",
]

# ---------------------------------------------------------------------------------------------- 04
NOTEBOOKS["04_task_families.ipynb"] = [
    """md:# 04 - Task families: a line and a rectangle

A single target gives a 1-D self-motion manifold. Let the target move along a line (a 1-D task
family) and the manifolds of all targets together form a 2-D surface in joint space; let it sweep a
rectangle and they form a 3-D volume. These are the paper's Section IV-D tasks (Figs. 8-9,
Table III): the flange points down at `z = 0.3` while its position follows the line
`y = 0.6, -0.5 <= x <= 0.5` or covers the rectangle `0.4 <= x <= 0.5, -0.4 <= y <= 0.4`.""",
    SETUP,
    TABLE,
    """from torch_manifold.gp import ManifoldGP
from torch_manifold.sampling import paper_line_targets, paper_rectangle_targets, sample_manifold

panda = robots.load("panda", kind="pose")
families = {
    "line": paper_line_targets(8 if QUICK else 30),
    "rectangle": paper_rectangle_targets(3, 5) if QUICK else paper_rectangle_targets(5, 17),
}
step = 0.3 if QUICK else 0.1
runs, rows = {}, []
for name, targets in families.items():
    s = sample_manifold(panda, targets, step=step, seed=0, respect_limits=True)
    t0 = time.perf_counter(); gp = ManifoldGP.fit(s, method="auto"); t_fit = time.perf_counter() - t0
    rmse = float(s.residual_norm.pow(2).mean().sqrt())
    runs[name] = (targets, s, gp)
    rows.append((name, len(targets), len(s), s.elapsed, t_fit, rmse))
table(rows, ["task", "targets", "samples", "sampling [s]", "GP fit [s]", "RMSE |r| [m]"])""",
    """md:## The task definitions (Fig. 8)

The targets in the workspace, with the robot at one solution for a few of them.""",
    """from matplotlib.figure import Figure
fig = Figure(figsize=(10, 4.8), layout="constrained")
for k, (name, (targets, s, _)) in enumerate(runs.items()):
    ax = fig.add_subplot(1, 2, k + 1, projection="3d")
    picks = torch.linspace(0, len(targets) - 1, 3).round().long()
    poses = torch.stack([s.q[s.task_index == int(i)][0] for i in picks])
    viz.plot_robot(panda, poses, ax=ax, frames=False, title=f"{name} task")
    p = targets[:, :3].numpy()
    ax.scatter(p[:, 0], p[:, 1], p[:, 2], color="red", s=8, depthshade=False)
fig""",
    """md:## The manifolds of the families (Fig. 9)

All samples in three joints, coloured by where along the task they belong: for the line the
target's x, for the rectangle its y. Colours overlap because a 7-D object is squashed into 3-D.""",
    """fig = Figure(figsize=(10, 4.6), layout="constrained")
for k, (name, axis) in enumerate((("line", 0), ("rectangle", 1))):
    targets, s, _ = runs[name]
    viz.plot_samples(s, joints=(0, 1, 3), color_by=targets[s.task_index, axis], size=4,
                     ax=fig.add_subplot(1, 2, k + 1, projection="3d"),
                     limits=[(float(panda.lower[j]), float(panda.upper[j])) for j in (0, 1, 3)],
                     color_label=f"target {'xy'[axis]} [m]", title=f"{name} task: manifolds of all targets")
fig""",
    """md:## One field for the whole family

The family's GP is high wherever *some* target of the family is met. Projecting a configuration
onto it and polishing against the nearest target of the family gives an exact solution for that
target: here for random configurations near the line's manifolds.""",
    """from torch_manifold.projection import project, refine_to_task

targets, s, gp = runs["line"]
g = torch.Generator().manual_seed(0)
idx = torch.randint(len(s), (64,), generator=g)
q0 = s.q[idx] + 0.15 * torch.randn(64, 7, generator=g, dtype=torch.float64)
proj = project(gp, q0, steps=5)
# the target each projected configuration is closest to: the nearest sample's task
nearest = torch.cdist(proj.q, s.q).argmin(-1)
polished = refine_to_task(panda, targets[s.task_index[nearest]], proj.q)
print(f"field distance after projection: median {float(proj.distance.median()):.1e}; "
      f"after polishing: max task error {float(polished.residual_norm.max()):.1e}")""",
    """md:## Checks""",
    """for name, (targets, s, _) in runs.items():
    assert float(s.residual_norm.max()) < 1e-5, name
    assert set(s.task_index.tolist()) == set(range(len(targets))), name   # every target has samples
assert float(polished.converged.double().mean()) > 0.9""",
]

# ---------------------------------------------------------------------------------------------- 05
NOTEBOOKS["05_custom_task.ipynb"] = [
    """md:# 05 - Your own task map: the centre of mass of the planar arm

Nothing in the pipeline needs forward kinematics. Any differentiable `f(q)` defines manifolds
`f(q) = p*`; `FunctionTask` wraps a plain torch function and takes its Jacobian from
`torch.func`. Here the task is the **centre of mass** of the three-link arm (uniform links,
different masses): hold the centre of mass still and the arm still has a curve of configurations
to move along. We sample it, fit the field, project random configurations onto it and check the
answers against the task itself.""",
    SETUP,
    """from torch_manifold import FunctionTask, PlanarArm

lengths = torch.tensor([0.3, 0.25, 0.2], dtype=torch.float64)
masses = torch.tensor([2.0, 1.5, 1.0], dtype=torch.float64)

def centre_of_mass(q):
    \"\"\"(3,) joint angles -> (2,) centre of mass of three uniform rods.\"\"\"
    a = torch.cumsum(q, -1)
    ends = torch.cumsum(torch.stack((lengths * torch.cos(a), lengths * torch.sin(a)), -1), 0)
    starts = torch.cat((torch.zeros(1, 2, dtype=q.dtype), ends[:-1]), 0)
    return (masses[:, None] * (starts + ends) / 2).sum(0) / masses.sum()

task = FunctionTask(centre_of_mass, n=3, m=2)
target = torch.tensor([0.15, 0.12], dtype=torch.float64)
print(task, "  f(0) =", task(torch.zeros(3, dtype=torch.float64)).tolist())""",
    """md:Sampling and fitting are the same calls as for a robot:""",
    """from torch_manifold.gp import ManifoldGP
from torch_manifold.sampling import sample_manifold

samples = sample_manifold(task, target, step=0.3, seed=0, max_components=4)
gp = ManifoldGP.fit(samples)
print(f"{len(samples)} samples in {samples.elapsed * 1e3:.1f} ms, {samples.n_components} piece(s), "
      f"max |r| {float(samples.residual_norm.max()):.1e}")
grid = viz.field_grid(gp, (0, 1, 2), resolution=24 if QUICK else 72)
fig = viz.plot_manifold_fields(grid, threshold=0.98 if QUICK else 0.99, samples=samples)
fig""",
    """md:What the manifold means physically: the arm moves, its centre of mass (the dots) does not.""",
    """arm = PlanarArm(lengths)        # only used to draw the links
piece = samples.q[samples.component == 0]
ordered = piece[viz.order_along_curve(piece)][:: max(1, len(piece) // 10)]
fig = viz.plot_planar_arm(arm, ordered, title="centre of mass held at the red cross")
ax = fig.axes[0]
com = task(ordered).numpy()
ax.plot(com[:, 0], com[:, 1], "ko", markersize=3, label="centre of mass")
ax.plot(*target.numpy(), "rx", markersize=12, markeredgewidth=2)
ax.set_xlim(-0.3, 0.7); ax.set_ylim(-0.35, 0.55)
fig""",
    """md:## Projecting onto the custom manifold

Start near the manifold, project with the field, polish with the task's own Gauss-Newton, and
compare the distance the field predicted with the distance actually travelled.""",
    """from torch_manifold.projection import project

g = torch.Generator().manual_seed(0)
q0 = samples.q[torch.randint(len(samples), (200,), generator=g)] + 0.2 * torch.randn(200, 3, generator=g, dtype=torch.float64)
res = project(gp, q0, steps=5, task=task, target=target, refine=True)
moved = (res.q - q0).norm(dim=-1)
print(f"success {float(res.converged.double().mean()) * 100:.0f} %, max residual {float(res.residual_norm.max()):.1e}")
print(f"field distance at the start vs distance moved: median {float(gp.distance(q0).median()):.3f} vs {float(moved.median()):.3f} rad")""",
    """md:## Checks""",
    """assert float(samples.residual_norm.max()) < 1e-5
assert float(res.converged.double().mean()) > 0.9
assert float(res.residual_norm[res.converged].max()) < 1e-8
assert torch.allclose(task(res.q[res.converged]), target.expand(int(res.converged.sum()), 2), atol=1e-8)""",
]


# ---------------------------------------------------------------------------------------------- build
def notebook(cells: list[str]):
    """An ``nbformat`` notebook from the cell sources (``"md:"`` prefix for Markdown)."""
    import nbformat

    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbformat.v4.new_markdown_cell(c[3:]) if c.startswith("md:") else nbformat.v4.new_code_cell(c)
                for c in cells]
    return nb


def execute(nb, timeout: int = 600, cwd: Path = HERE):
    """Run every cell in a fresh ``python3`` kernel (outputs are stored in ``nb``)."""
    from nbclient import NotebookClient

    NotebookClient(nb, kernel_name="python3", timeout=timeout, resources={"metadata": {"path": str(cwd)}}).execute()
    return nb


def build(names: list[str] | None = None, out: Path = HERE, run: bool = True) -> list[Path]:
    """Write (and by default execute) the selected notebooks into ``out``; returns their paths."""
    import nbformat

    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, cells in NOTEBOOKS.items():
        if names and not any(name.startswith(n) for n in names):
            continue
        nb = notebook(cells)
        t0 = time.perf_counter()
        path = out / name
        try:
            if run:
                execute(nb)
        finally:  # a failed notebook is still written, with the error in its outputs
            nbformat.write(nb, path)
        print(f"{path}  ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
        written.append(path)
    return written


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help="notebook prefixes, e.g. 01 03 (default: all)")
    parser.add_argument("--out", type=Path, default=HERE, help="output folder (default: tutorials/)")
    parser.add_argument("--no-execute", action="store_true", help="write the notebooks without outputs")
    args = parser.parse_args()
    build(args.names, args.out, run=not args.no_execute)
